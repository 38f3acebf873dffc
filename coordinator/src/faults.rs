//! Faults during a run: what the coordinator records about them (`summary.json`'s `faults`)
//! and the fault-injection options of `coordinator run` used to test them.
//!
//! | fault | detection | fallback |
//! |---|---|---|
//! | an agent process exits (crash, `kill -9`, `--kill-agent`) | the coordinator reaps the child (`waitpid`, checked at least every [`LIVENESS_PERIOD`] while it waits for controls), then removes the dead node's iceoryx2 resources | from that tick on the robot gets the model's fallback control (double integrator: brake to rest; quadrotor: hover), status `dead`; its true state is still published every tick, marked inert from the next tick on (`messages::RobotTick::inert`), so the others keep avoiding it as a static obstacle |
//! | an agent misses the tick deadline (`--deadline-ms`, `--slow-agent`) | the deadline passes without its control of that tick | fallback control for that tick, status `missed`; the late control names an older tick and is discarded; after `messages::INERT_AFTER_MISSES` ticks in a row without an accepted control the robot is marked inert until one is accepted again |
//! | the agent's solver fails, returns non-finite values, or stops unconverged with a residual worse than its warm start | the agent itself (`agent::planning::judge_solve`) | the agent applies its previous plan shifted by one step (status `shifted_plan`), or brakes/hovers when it has none (status `fallback`) |
//!
//! A robot whose agent died cannot reach its goal (unless it already rests there), so such a
//! run usually ends at the tick limit; `goals_reached` counts the others.
//!
//! The records of `summary.json` are [`runlog::faults`].

use std::ffi::OsString;
use std::time::Duration;

use anyhow::{Result, ensure};

/// Longest interval between two checks for exited agents while the coordinator waits for
/// controls (it bounds the detection latency of a dead agent).
pub const LIVENESS_PERIOD: Duration = Duration::from_millis(20);

/// Fault injection of `coordinator run` (for tests and demonstrations).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FaultInjection {
    /// `--kill-agent ID`: the coordinator SIGKILLs this robot's agent right before it
    /// publishes tick [`FaultInjection::at_tick`].
    pub kill_agent: Option<u32>,
    /// `--slow-agent ID`: this robot's agent sleeps [`FaultInjection::slow_ms`] before
    /// publishing its control at the faulty ticks.
    pub slow_agent: Option<u32>,
    /// `--slow-ms MS`.
    pub slow_ms: u64,
    /// `--nan-agent ID`: this robot's solver output is replaced by NaN at the faulty ticks.
    pub nan_agent: Option<u32>,
    /// `--at-tick K`: the (first) faulty tick.
    pub at_tick: u64,
    /// `--fault-ticks C`: number of faulty ticks of `--slow-agent` / `--nan-agent`.
    pub fault_ticks: u64,
}

impl FaultInjection {
    /// Checks the robot ids against the run's `n` robots (errors name the option).
    pub fn validate(&self, n: usize) -> Result<()> {
        for (opt, id) in [
            ("--kill-agent", self.kill_agent),
            ("--slow-agent", self.slow_agent),
            ("--nan-agent", self.nan_agent),
        ] {
            if let Some(id) = id {
                ensure!(
                    (id as usize) < n,
                    "{opt} {id}: the scenario has {n} robots (ids 0..={})",
                    n.saturating_sub(1)
                );
            }
        }
        ensure!(
            self.slow_agent.is_none() || self.slow_ms > 0,
            "--slow-agent needs --slow-ms MS > 0"
        );
        Ok(())
    }

    /// Whether any fault is injected.
    pub fn any(&self) -> bool {
        self.kill_agent.is_some() || self.slow_agent.is_some() || self.nan_agent.is_some()
    }

    /// The hidden agent options that make robot `robot` faulty (empty for a healthy robot).
    pub fn agent_args(&self, robot: u32) -> Vec<OsString> {
        let mut args: Vec<OsString> = Vec::new();
        if self.slow_agent == Some(robot) {
            args.extend(["--inject-slow-ms".into(), self.slow_ms.to_string().into()]);
        }
        if self.nan_agent == Some(robot) {
            args.push("--inject-nan".into());
        }
        if !args.is_empty() {
            args.extend([
                "--inject-at-tick".into(),
                self.at_tick.to_string().into(),
                "--inject-ticks".into(),
                self.fault_ticks.max(1).to_string().into(),
            ]);
        }
        args
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn injection_is_validated_and_passed_to_the_faulty_agent_only() {
        let f = FaultInjection {
            slow_agent: Some(2),
            slow_ms: 500,
            at_tick: 3,
            fault_ticks: 2,
            ..FaultInjection::default()
        };
        assert!(f.validate(9).is_ok());
        assert!(f.validate(2).is_err());
        assert!(f.agent_args(1).is_empty());
        let args: Vec<String> = f
            .agent_args(2)
            .iter()
            .map(|a| a.to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            args,
            [
                "--inject-slow-ms",
                "500",
                "--inject-at-tick",
                "3",
                "--inject-ticks",
                "2"
            ]
        );
        let zero = FaultInjection {
            slow_agent: Some(0),
            ..FaultInjection::default()
        };
        assert!(zero.validate(9).is_err());
        let kill = FaultInjection {
            kill_agent: Some(9),
            ..FaultInjection::default()
        };
        let msg = format!(
            "{:#}",
            kill.validate(9)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        );
        assert!(msg.contains("--kill-agent 9"), "{msg}");
    }
}
