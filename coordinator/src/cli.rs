//! The command line of the `coordinator` binary (clap derive).

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use scenario::{Overrides, PlanMethod};

use crate::run::RunOptions;

/// Launches localgames agents, integrates the true dynamics, logs safety metrics.
#[derive(Debug, Clone, Parser)]
#[command(name = "coordinator", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Clone, Subcommand)]
pub enum Command {
    /// Run one scenario: spawn one agent process per robot and simulate in lockstep.
    Run(RunArgs),
    /// Run every (method, p, seed) of an experiment, resumable; results.csv, summary.csv, figures.
    Sweep(crate::sweep::SweepArgs),
    /// Draw the figures of a run or sweep directory from its saved data (nothing is rerun).
    Plot(crate::plot::PlotArgs),
    /// Run a scenario for p = 1..4 (and the full game): solve time vs p, local/full ratio.
    Profile(crate::profile::ProfileArgs),
    /// Tick round trip vs N with the trivial planner (method none): the transport's cost.
    BenchTransport(crate::profile::BenchTransportArgs),
}

/// `coordinator run` options. Options override the scenario file.
#[derive(Debug, Clone, Parser)]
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
    /// Run directory [default: runs/<name>-<method>-p<p>-s<seed>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress line.
    #[arg(long, short)]
    pub quiet: bool,
    /// Agent executable [default: `agent` beside this executable].
    #[arg(long)]
    pub agent_bin: Option<PathBuf>,
    /// Tick limit (overrides sim.max_ticks).
    #[arg(long)]
    pub max_ticks: Option<u64>,
    /// Per-tick deadline for all controls, ms (overrides sim.deadline_ms).
    #[arg(long)]
    pub deadline_ms: Option<u64>,
    /// After the run, print per-phase and per-agent latency and the transport cost per tick;
    /// write latency.csv, profile.json and the latency figures into the run directory.
    #[arg(long)]
    pub profile: bool,
    /// Tick on the wall clock at dt, waiting at most min(dt, deadline) for the controls;
    /// misses get the fallback. Not reproducible.
    #[arg(long)]
    pub realtime: bool,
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
    #[arg(long, value_name = "MS", requires = "slow_agent", value_parser = clap::value_parser!(u64).range(1..), help_heading = "Fault injection")]
    pub slow_ms: Option<u64>,
    /// Fault injection: this robot's solver returns NaN at the faulty ticks.
    #[arg(long, value_name = "ID", help_heading = "Fault injection")]
    pub nan_agent: Option<u32>,
    /// First faulty tick of the injected faults.
    #[arg(
        long,
        value_name = "K",
        default_value_t = 5,
        help_heading = "Fault injection"
    )]
    pub at_tick: u64,
    /// Number of faulty ticks of --slow-agent and --nan-agent.
    #[arg(long, value_name = "C", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..), help_heading = "Fault injection")]
    pub fault_ticks: u64,
}

impl RunArgs {
    /// The options of [`crate::run::run`].
    pub fn options(&self) -> RunOptions {
        RunOptions {
            scenario: self.scenario.clone(),
            overrides: Overrides {
                method: self.method,
                players: self.players,
                seed: self.seed,
                max_ticks: self.max_ticks,
                deadline_ms: self.deadline_ms,
            },
            out: self.out.clone(),
            quiet: self.quiet,
            agent_bin: self.agent_bin.clone(),
            realtime: self.realtime,
            faults: crate::faults::FaultInjection {
                kill_agent: self.kill_agent,
                slow_agent: self.slow_agent,
                slow_ms: self.slow_ms.unwrap_or(0),
                nan_agent: self.nan_agent,
                at_tick: self.at_tick,
                fault_ticks: self.fault_ticks,
            },
        }
    }
}
