//! The command-line options of a run (clap derive): [`RunFlags`], shared by every subcommand
//! that runs the simulation (`run`, `sweep`, `profile`, `bench-transport`, each flattens
//! it), [`RunArgs`] (`coordinator run`), and [`PlayerList`], the one syntax of a list of `p`.

use std::ffi::OsString;
use std::path::PathBuf;
use std::str::FromStr;

use clap::Args;
use scenario::{Overrides, PlanMethod};

use crate::faults::FaultInjection;
use crate::run::RunOptions;
use crate::transport::{TransportKind, TransportOptions};

/// Default of `--at-tick`: the first faulty tick of an injected fault.
pub const DEFAULT_AT_TICK: u64 = 5;

/// Options of every command that runs the simulation.
#[derive(Debug, Clone, Default, PartialEq, Eq, Args)]
pub struct RunFlags {
    /// Agent executable [default: `agent` beside this executable].
    #[arg(long)]
    pub agent_bin: Option<PathBuf>,
    /// Tick limit of every run (overrides sim.max_ticks).
    #[arg(long)]
    pub max_ticks: Option<u64>,
    /// Per-tick deadline for all controls, ms (overrides sim.deadline_ms).
    #[arg(long)]
    pub deadline_ms: Option<u64>,
    /// No progress line.
    #[arg(long, short)]
    pub quiet: bool,
    /// Leave the agents' plans out of log.bin (overrides sim.log_plans; smaller logs).
    #[arg(long)]
    pub no_plans: bool,
    /// The paper's configuration: drop the scenario's [limits] and [safety] (no actuator or
    /// speed limits, no safety filter), e.g. to compare a shipped safe scene with the paper.
    #[arg(long)]
    pub paper: bool,
}

/// Parses a range `a..b` (inclusive), `a..=b`, a list `a,b,c` or one number into sorted
/// values without duplicates, each at most `max` (checked before a range is expanded:
/// `1..18446744073709551615` must not allocate); `too_large` says why a value is refused.
fn parse_values(s: &str, max: u64, too_large: &dyn Fn(u64) -> String) -> Result<Vec<u64>, String> {
    let s = s.trim();
    let number = |t: &str| {
        let v = t
            .trim()
            .parse::<u64>()
            .map_err(|_| format!("`{}` is not a number", t.trim()))?;
        if v > max {
            return Err(too_large(v));
        }
        Ok(v)
    };
    let mut out = Vec::new();
    if let Some((a, b)) = s.split_once("..") {
        let (a, b) = (number(a)?, number(b.strip_prefix('=').unwrap_or(b))?);
        if a > b {
            return Err(format!("{s}: empty range"));
        }
        if b - a >= MAX_LIST_VALUES {
            return Err(format!("{s}: more than {MAX_LIST_VALUES} values"));
        }
        out.extend(a..=b);
    } else {
        for part in s.split(',').filter(|p| !p.trim().is_empty()) {
            out.push(number(part)?);
        }
    }
    if out.is_empty() {
        return Err(format!("{s}: no value"));
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// The most values a list of seeds or players may expand to.
pub const MAX_LIST_VALUES: u64 = 100_000;

/// Values of `p`: a range `1..4` (inclusive), `1..=4`, a list `1,2,4`, or one number; sorted,
/// without duplicates. Every command that takes several values of `p` parses them here.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlayerList(pub Vec<usize>);

impl FromStr for PlayerList {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        // p < N <= MAX_ROBOTS.
        let max = scenario::MAX_ROBOTS - 1;
        let too_large = |v| {
            format!(
                "p = {v} is too large: a scenario has at most {} robots, so p <= {max}",
                scenario::MAX_ROBOTS
            )
        };
        let values = parse_values(s, max as u64, &too_large)?;
        if values.contains(&0) {
            return Err(format!("{}: p must be at least 1", s.trim()));
        }
        Ok(Self(values.into_iter().map(|v| v as usize).collect()))
    }
}

/// Seeds in the syntax of [`PlayerList`]: `101..120`, `1,5,9` or one number (any u64).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SeedList(pub Vec<u64>);

impl FromStr for SeedList {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        parse_values(s, u64::MAX, &|v| format!("seed {v} is too large")).map(Self)
    }
}

/// `coordinator run` options. Options override the scenario file.
#[derive(Debug, Clone, Default, PartialEq, Eq, Args)]
pub struct RunArgs {
    /// Scenario file (TOML), e.g. scenarios/grid5x5.toml.
    pub scenario: PathBuf,
    /// Player selection: nn, ce, jacobian, hessian, bf, cbf, full, or none (PD, no game).
    #[arg(long)]
    pub method: Option<PlanMethod>,
    /// Number p of other players in each local game.
    #[arg(long)]
    pub players: Option<usize>,
    /// Seed of the goal permutation.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run directory [default: runs/<name>-<method>-p<p>-s<seed>, numbered -2, -3, ... when
    /// that exists]. Must be empty or new unless --force.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run into a non-empty --out: remove the files a run writes there first (log.bin,
    /// timings.bin, summary.json, scenario.toml, agents/agent-NNN.log, profile outputs,
    /// exports, run figures); every other file is kept.
    #[arg(long)]
    pub force: bool,
    /// Options of every run.
    #[command(flatten)]
    pub flags: RunFlags,
    /// After the run, print per-phase and per-agent latency and the transport cost per tick;
    /// write latency.csv, profile.json and the latency figures into the run directory.
    #[arg(long)]
    pub profile: bool,
    /// Tick on the wall clock at dt, waiting at most min(dt, deadline) for the controls;
    /// misses get the fallback. Not reproducible.
    #[arg(long)]
    pub realtime: bool,
    /// Exit with code 3 (instead of 0) when the run ends with robot pairs closer than the
    /// collision radius (a WARNING line is printed either way).
    #[arg(long)]
    pub fail_on_collision: bool,
    /// Fault injection: SIGKILL this robot's agent right before tick --at-tick.
    #[arg(long, value_name = "ID", help_heading = "Fault injection")]
    pub kill_agent: Option<u32>,
    /// Fault injection: this robot's agent sleeps --slow-ms before sending its control at
    /// ticks --at-tick .. --at-tick + --fault-ticks.
    #[arg(
        long,
        value_name = "ID",
        requires = "slow_ms",
        help_heading = "Fault injection"
    )]
    pub slow_agent: Option<u32>,
    /// How long the slow agent sleeps, ms.
    #[arg(long, value_name = "MS", requires = "slow_agent", value_parser = clap::value_parser!(u64).range(1..=3_600_000), help_heading = "Fault injection")]
    pub slow_ms: Option<u64>,
    /// Fault injection: this robot's solver returns NaN at the faulty ticks.
    #[arg(long, value_name = "ID", help_heading = "Fault injection")]
    pub nan_agent: Option<u32>,
    /// First faulty tick of the injected faults.
    #[arg(
        long,
        value_name = "K",
        default_value_t = DEFAULT_AT_TICK,
        help_heading = "Fault injection"
    )]
    pub at_tick: u64,
    /// Number of faulty ticks of --slow-agent and --nan-agent.
    #[arg(long, value_name = "C", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..), help_heading = "Fault injection")]
    pub fault_ticks: u64,
    /// Transport between coordinator and agents: shm (iceoryx2 shared memory, this machine)
    /// or zenoh (TCP; agents may run on other hosts).
    #[arg(long, value_enum, default_value_t = TransportKind::Shm, help_heading = "Transport")]
    pub transport: TransportKind,
    /// Zenoh endpoint the coordinator listens on [default: a free port of 127.0.0.1, chosen
    /// per run and written into agent-commands.txt]; use tcp/0.0.0.0:PORT (or this host's
    /// address) for agents on other hosts.
    #[arg(long, value_name = "ENDPOINT", help_heading = "Transport")]
    pub listen: Option<String>,
    /// Start no agents: write each robot's credentials (credentials/robot-NNN.txt, owner-only)
    /// and agent-commands.txt into the run directory and wait for the N agents to connect
    /// (started by hand, ssh or a launcher).
    #[arg(long, help_heading = "Transport")]
    pub remote_agents: bool,
    /// Zenoh over plain TCP instead of mutual TLS (messages stay authenticated, but anyone on
    /// the network reads them and can connect); --listen then takes tcp/HOST:PORT.
    #[arg(long, help_heading = "Transport")]
    pub insecure: bool,
    /// How long all agents together may take to report ready, s [default: 60]; the error
    /// names the missing robots.
    #[arg(long, value_name = "SECONDS", value_parser = clap::value_parser!(u64).range(1..), help_heading = "Transport")]
    pub startup_timeout: Option<u64>,
}

impl RunArgs {
    /// `coordinator run SCENARIO` with the defaults of the command line.
    pub fn new(scenario: PathBuf) -> Self {
        Self {
            scenario,
            at_tick: DEFAULT_AT_TICK,
            fault_ticks: 1,
            ..Self::default()
        }
    }

    /// The options of [`crate::run::run`].
    pub fn options(&self) -> RunOptions {
        RunOptions {
            scenario: self.scenario.clone(),
            overrides: Overrides {
                method: self.method,
                players: self.players,
                seed: self.seed,
                max_ticks: self.flags.max_ticks,
                deadline_ms: self.flags.deadline_ms,
                log_plans: self.flags.no_plans.then_some(false),
                paper: self.flags.paper,
            },
            out: self.out.clone(),
            quiet: self.flags.quiet,
            agent_bin: self.flags.agent_bin.clone(),
            realtime: self.realtime,
            faults: FaultInjection {
                kill_agent: self.kill_agent,
                slow_agent: self.slow_agent,
                slow_ms: self.slow_ms.unwrap_or(0),
                nan_agent: self.nan_agent,
                at_tick: self.at_tick,
                fault_ticks: self.fault_ticks,
            },
            force: self.force,
            transport: TransportOptions {
                kind: self.transport,
                listen: self.listen.clone(),
                remote_agents: self.remote_agents,
                insecure: self.insecure,
                startup_timeout: self.startup_timeout.map(std::time::Duration::from_secs),
            },
        }
    }

    /// The arguments of `coordinator run` that parse back into `self` (the sweep starts its
    /// runs as child processes with them; a test checks the round trip).
    pub fn to_argv(&self) -> Vec<OsString> {
        let mut a: Vec<OsString> = vec!["run".into(), self.scenario.clone().into()];
        let mut opt = |name: &str, v: Option<String>| {
            if let Some(v) = v {
                a.push(format!("--{name}").into());
                a.push(v.into());
            }
        };
        opt("method", self.method.map(|m| m.to_string()));
        opt("players", self.players.map(|p| p.to_string()));
        opt("seed", self.seed.map(|s| s.to_string()));
        opt("max-ticks", self.flags.max_ticks.map(|t| t.to_string()));
        opt("deadline-ms", self.flags.deadline_ms.map(|d| d.to_string()));
        opt("kill-agent", self.kill_agent.map(|r| r.to_string()));
        opt("slow-agent", self.slow_agent.map(|r| r.to_string()));
        opt("slow-ms", self.slow_ms.map(|r| r.to_string()));
        opt("nan-agent", self.nan_agent.map(|r| r.to_string()));
        opt("at-tick", Some(self.at_tick.to_string()));
        opt("fault-ticks", Some(self.fault_ticks.to_string()));
        opt("transport", Some(self.transport.name().to_owned()));
        opt("listen", self.listen.clone());
        opt(
            "startup-timeout",
            self.startup_timeout.map(|t| t.to_string()),
        );
        for (name, path) in [("out", &self.out), ("agent-bin", &self.flags.agent_bin)] {
            if let Some(p) = path {
                a.push(format!("--{name}").into());
                a.push(p.clone().into());
            }
        }
        for (name, on) in [
            ("quiet", self.flags.quiet),
            ("no-plans", self.flags.no_plans),
            ("paper", self.flags.paper),
            ("profile", self.profile),
            ("realtime", self.realtime),
            ("fail-on-collision", self.fail_on_collision),
            ("force", self.force),
            ("remote-agents", self.remote_agents),
            ("insecure", self.insecure),
        ] {
            if on {
                a.push(format!("--{name}").into());
            }
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cmd {
        #[command(subcommand)]
        run: Sub,
    }

    #[derive(Debug, clap::Subcommand)]
    enum Sub {
        Run(RunArgs),
    }

    #[test]
    fn player_lists_have_one_syntax() {
        let p = |s: &str| s.parse::<PlayerList>().map(|l| l.0);
        assert_eq!(p("1..4"), Ok(vec![1, 2, 3, 4]));
        assert_eq!(p("1..=2"), Ok(vec![1, 2]));
        assert_eq!(p("1,2,3,4"), Ok(vec![1, 2, 3, 4]));
        assert_eq!(p("4,2,2"), Ok(vec![2, 4]));
        assert_eq!(p("3"), Ok(vec![3]));
        assert!(p("0..2").is_err());
        assert!(p("1..18446744073709551615").is_err());
        // p < N <= scenario::MAX_ROBOTS (2^24; no 128-robot cap since protocol v6).
        assert!(p("16777216").is_err());
        assert_eq!(p("16777215").map(|v| v.len()), Ok(1));
        assert_eq!(p("255").map(|v| v.len()), Ok(1));
        assert!(p("3..1").is_err());
        assert!(p("x").is_err());
        assert!(p("").is_err());
        // Seeds: the same syntax, any u64, at most MAX_LIST_VALUES of them.
        let s = |t: &str| t.parse::<SeedList>().map(|l| l.0);
        assert_eq!(s("101..120"), Ok((101..=120).collect::<Vec<u64>>()));
        assert_eq!(s("7,3,7"), Ok(vec![3, 7]));
        assert_eq!(s("0"), Ok(vec![0]));
        assert_eq!(s("18446744073709551615"), Ok(vec![u64::MAX]));
        assert!(s("1..18446744073709551615").is_err_and(|e| e.contains("more than")));
        assert!(s("1..").is_err() && s("a,b").is_err() && s("").is_err());
    }

    #[test]
    fn run_args_round_trip_through_argv() -> Result<(), clap::Error> {
        let mut args = RunArgs::new("s.toml".into());
        args.method = Some(
            "jacobian"
                .parse()
                .map_err(|_| clap::Error::new(clap::error::ErrorKind::InvalidValue))?,
        );
        args.players = Some(3);
        args.seed = Some(7);
        args.out = Some("runs/x".into());
        args.flags = RunFlags {
            agent_bin: Some("bin/agent".into()),
            max_ticks: Some(12),
            deadline_ms: Some(300),
            quiet: true,
            no_plans: true,
            paper: true,
        };
        args.slow_agent = Some(2);
        args.slow_ms = Some(40);
        args.fault_ticks = 3;
        args.fail_on_collision = true;
        args.force = true;
        args.transport = TransportKind::Zenoh;
        args.listen = Some("tcp/0.0.0.0:7448".into());
        args.remote_agents = true;
        args.insecure = true;
        args.startup_timeout = Some(90);
        for a in [RunArgs::new("t.toml".into()), args] {
            let argv = std::iter::once(OsString::from("coordinator")).chain(a.to_argv());
            let Sub::Run(parsed) = Cmd::try_parse_from(argv)?.run;
            assert_eq!(parsed, a);
        }
        Ok(())
    }
}
