//! The tick protocol in one process (issue 26 items 3 and 4), through the in-process
//! transport (`localgames_tests::inproc`): the coordinator's real checks and loop, the
//! agents' real tick loops on threads, and a script that makes a message late, forged or
//! orphaned at an exact point of the run.
//!
//! Lockstep runs of one scenario and seed are byte-identical, so "nothing forged was
//! applied" is checked by comparing `log.bin` with a clean in-process run, which is in turn
//! checked against a shared-memory run of the real binaries. Each test also checks the
//! counter of exactly the rejection it provokes, and nothing else.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use anyhow::{Result, anyhow, ensure};
use localgames_tests::inproc::{self, FOREIGN_ORIGIN, Forged, InProcRun, Script, When};
use localgames_tests::{ensure_dead_from, exclusive, scenario_variant, start_run, temp_dir};
use messages::{ControlKind, ControlMsg};
use runlog::{AgentStatus, FaultKind, RejectKind, RunLog, Summary};

/// Ticks of every run here (no robot can reach its goal this early).
const TICKS: u64 = 6;
/// The robots of grid3x3.
const N: u32 = 9;

/// A directory removed when the test ends, passed or failed.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Result<Self> {
        Ok(Self(temp_dir(name)?))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// grid3x3 (horizon 10: fast solves) for exactly [`TICKS`] ticks (tolerances no robot meets).
fn fixed_ticks(dir: &Path) -> Result<PathBuf> {
    scenario_variant("grid3x3.toml", dir, |s| {
        s.planning.horizon = 10;
        s.sim.goal_tolerance = 1e-12;
        s.sim.speed_tolerance = 1e-12;
        s.sim.max_ticks = TICKS;
    })
}

/// An in-process run of [`fixed_ticks`] with `script`, `deadline_ms` overriding the
/// scenario's deadline when given; every agent must have ended cleanly (stopped, or
/// terminated by the script's kill).
fn run(dir: &Path, script: Script, deadline_ms: Option<u64>) -> Result<(InProcRun, Vec<u8>)> {
    let scenario = fixed_ticks(dir)?;
    let mut opts = inproc::options(&scenario, &dir.join("run"));
    opts.overrides.deadline_ms = deadline_ms;
    let done = inproc::run(&opts, script)?;
    for (robot, exit) in done.exits.iter().enumerate() {
        ensure!(exit.is_ok(), "agent {robot}: {exit:?}");
    }
    ensure!(
        done.outcome.error.is_none(),
        "run error: {:?}",
        done.outcome.error
    );
    let log = std::fs::read(done.outcome.out_dir.join(runlog::LOG_FILE))?;
    Ok((done, log))
}

/// `log.bin` of a clean in-process run (made once per test binary).
fn clean_log() -> Result<&'static [u8]> {
    static CLEAN: OnceLock<std::result::Result<Vec<u8>, String>> = OnceLock::new();
    let log = CLEAN.get_or_init(|| {
        let dir = TempDir::new("protocol-clean").map_err(|e| format!("{e:#}"))?;
        let (done, log) = run(&dir.0, Script::default(), None).map_err(|e| format!("{e:#}"))?;
        if !done.outcome.summary.rejected_messages.is_empty() {
            return Err(format!(
                "the clean run rejected messages: {:?}",
                done.outcome.summary.rejected_messages
            ));
        }
        Ok(log)
    });
    log.as_deref().map_err(|e| anyhow!("the clean run: {e}"))
}

/// The rejection counters of `s` other than `kinds` are all zero, and each of `kinds` has its
/// count.
fn only_rejected(s: &Summary, kinds: &[(RejectKind, u64)]) -> Result<()> {
    for k in RejectKind::ALL {
        let want = kinds.iter().find(|(kind, _)| *kind == k).map_or(0, |c| c.1);
        let got = s.rejected_messages.get(&k).copied().unwrap_or(0);
        ensure!(
            got == want,
            "{} rejected as {}, expected {want} (all: {:?})",
            got,
            k.name(),
            s.rejected_messages
        );
    }
    Ok(())
}

fn same_as_clean(log: &[u8]) -> Result<()> {
    ensure!(
        log == clean_log()?,
        "log.bin differs from the clean run: a forged or late message was applied"
    );
    Ok(())
}

/// A control of `robot` for `tick` with the values `u` (no players), sent `when` from
/// `origin`.
fn forged(when: When, robot: u32, tick: u64, origin: u128, run_secret: bool) -> Forged {
    let mut msg = ControlMsg::zeroed();
    msg.kind = ControlKind::Control as u32;
    msg.robot = robot;
    msg.tick = tick;
    msg.control_dim = 2;
    msg.control[..2].copy_from_slice(&[5.0, -5.0]);
    Forged {
        when,
        msg,
        origin,
        run_secret,
    }
}

fn ready(when: When, robot: u32, origin: u128, run_secret: bool) -> Forged {
    let mut f = forged(when, robot, u64::MAX, origin, run_secret);
    f.msg.kind = ControlKind::Ready as u32;
    f
}

/// The in-process transport changes nothing: its `log.bin` is byte-identical to the one of
/// a shared-memory run of the real binaries (same scenario and seed).
#[test]
fn in_process_log_is_byte_identical_to_shared_memory() -> Result<()> {
    let _x = exclusive();
    let dir = TempDir::new("protocol-shm")?;
    let scenario = fixed_ticks(&dir.0)?;
    let shm = start_run(&scenario, &dir.0.join("shm"), &[])?.finish(Duration::from_secs(120))?;
    ensure!(shm.summary()?.ticks == TICKS, "{}", shm.stderr);
    ensure!(
        shm.log_bytes()? == clean_log()?,
        "log.bin of the in-process run differs from the shared-memory run's"
    );
    Ok(())
}

/// docs/errors.md: a late control "is discarded, never applied to a later tick". Robot 2's
/// control of tick 3 is held back until tick 4 is published: tick 3 gets the fallback
/// (`missed`), and tick 4 applies robot 2's control of tick 4, not the stale one, which
/// arrived first.
#[test]
fn a_late_control_is_never_applied_to_a_later_tick() -> Result<()> {
    let _x = exclusive();
    let dir = TempDir::new("protocol-late")?;
    let script = Script {
        hold: vec![(2, 3)],
        ..Script::default()
    };
    let (done, _) = run(&dir.0, script, Some(1000))?;
    let s = &done.outcome.summary;
    let log = RunLog::read(&done.outcome.out_dir)?;
    let m = log.header.control_dim;
    let status = |k: usize| log.ticks[k].agents[2].status;
    let applied = |k: usize| log.ticks[k].controls[2 * m..3 * m].to_vec();
    let sent = |k: u64| -> Result<Vec<f64>> {
        done.sent
            .iter()
            .find(|c| c.robot == 2 && c.tick == k)
            .map(|c| c.control[..m].to_vec())
            .ok_or_else(|| anyhow!("robot 2 sent no control for tick {k}"))
    };
    ensure!(status(3) == AgentStatus::Missed, "tick 3: {:?}", status(3));
    ensure!(
        s.faults
            .iter()
            .any(|f| f.kind == FaultKind::DeadlineMissed && f.robot == 2 && f.tick == 3),
        "no deadline_missed fault of robot 2 at tick 3: {:?}",
        s.faults
    );
    ensure!(sent(3)? != sent(4)?, "the two controls are the same");
    ensure!(
        applied(4) == sent(4)?,
        "tick 4 applied {:?} to robot 2: its control of tick 4 is {:?}, the late one of tick 3 {:?}",
        applied(4),
        sent(4)?,
        sent(3)?
    );
    ensure!(status(4) != AgentStatus::Missed, "tick 4: {:?}", status(4));
    ensure!(
        s.discarded_messages >= 1,
        "the late control was not discarded"
    );
    only_rejected(s, &[])
}

/// Ready messages forged during the startup handshake bind nothing: one without the run's
/// secret, before any agent exists, for robot 0 (had it bound robot 0, its agent's controls
/// would be rejected from then on), and one with the secret from another sender right after
/// robot 1's own.
#[test]
fn forged_ready_messages_during_startup_bind_nothing() -> Result<()> {
    let _x = exclusive();
    let dir = TempDir::new("protocol-ready")?;
    let script = Script {
        forged: vec![
            ready(When::Startup, 0, FOREIGN_ORIGIN, false),
            ready(When::AfterReady(1), 1, FOREIGN_ORIGIN + 1, true),
        ],
        ..Script::default()
    };
    let (done, log) = run(&dir.0, script, None)?;
    only_rejected(
        &done.outcome.summary,
        &[(RejectKind::BadSecret, 1), (RejectKind::DuplicateReady, 1)],
    )?;
    same_as_clean(&log)
}

/// A control with the run's secret, of the tick being collected, for a live robot, from a
/// sender no ready message bound (a second process that has the secret).
#[test]
fn a_control_with_the_secret_from_an_unbound_sender_is_rejected() -> Result<()> {
    let _x = exclusive();
    let dir = TempDir::new("protocol-publisher")?;
    let script = Script {
        forged: vec![forged(When::Published(2), 1, 2, FOREIGN_ORIGIN, true)],
        ..Script::default()
    };
    let (done, log) = run(&dir.0, script, None)?;
    only_rejected(&done.outcome.summary, &[(RejectKind::UnknownPublisher, 1)])?;
    same_as_clean(&log)
}

/// The secret check on its own: a control that is valid in every other respect (protocol,
/// kind, robot, tick, the robot's own bound sender), sent before the robot's own control,
/// but without the run's secret.
#[test]
fn a_control_without_the_secret_is_rejected_for_the_secret_alone() -> Result<()> {
    let _x = exclusive();
    let dir = TempDir::new("protocol-secret")?;
    let script = Script {
        forged: vec![forged(
            When::Published(2),
            1,
            2,
            inproc::agent_origin(1),
            false,
        )],
        ..Script::default()
    };
    let (done, log) = run(&dir.0, script, None)?;
    only_rejected(&done.outcome.summary, &[(RejectKind::BadSecret, 1)])?;
    same_as_clean(&log)
}

/// A robot id outside the run and an unknown message kind, each with the secret and from a
/// bound sender.
#[test]
fn a_robot_outside_the_run_and_an_unknown_kind_are_rejected() -> Result<()> {
    let _x = exclusive();
    let dir = TempDir::new("protocol-robot-kind")?;
    let mut unknown_kind = forged(When::Published(3), 0, 3, inproc::agent_origin(0), true);
    unknown_kind.msg.kind = 7;
    let script = Script {
        forged: vec![
            forged(When::Published(2), N, 2, inproc::agent_origin(0), true),
            unknown_kind,
        ],
        ..Script::default()
    };
    let (done, log) = run(&dir.0, script, None)?;
    only_rejected(
        &done.outcome.summary,
        &[(RejectKind::BadRobot, 1), (RejectKind::UnknownKind, 1)],
    )?;
    same_as_clean(&log)
}

/// A robot whose agent ended stays dead: its agent is gone at tick 2 (fault `agent_exited`,
/// status `dead` from then on), and a later control for it from its own bound sender, with
/// the secret, is rejected as `dead_robot`, not applied.
#[test]
fn a_control_of_a_dead_robot_is_rejected() -> Result<()> {
    let _x = exclusive();
    let dir = TempDir::new("protocol-dead")?;
    let script = Script {
        kill: vec![(3, 2)],
        forged: vec![forged(
            When::Published(4),
            3,
            4,
            inproc::agent_origin(3),
            true,
        )],
        ..Script::default()
    };
    let (done, _) = run(&dir.0, script, None)?;
    let s = &done.outcome.summary;
    only_rejected(s, &[(RejectKind::DeadRobot, 1)])?;
    ensure!(
        s.faults
            .iter()
            .any(|f| f.kind == FaultKind::AgentExited && f.robot == 3 && f.tick == 2),
        "no agent_exited fault of robot 3 at tick 2: {:?}",
        s.faults
    );
    let log = RunLog::read(&done.outcome.out_dir)?;
    ensure!(
        log.ticks[2].tick == 2,
        "the log starts at tick {}",
        log.ticks[0].tick
    );
    ensure_dead_from(&log, 3, 2)?;
    ensure!(
        done.exits[3] == Ok(agent::Exit::Terminated),
        "{:?}",
        done.exits[3]
    );
    Ok(())
}
