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
        }
    }
}
