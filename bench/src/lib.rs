//! # bench — `bench-wake`: how the coordinator wakes N agent processes, and how an agent reads the
//! plans of its selected players, measured with real processes and nothing else in the
//! way (no planner, no simulation, no run log), so that the variants differ only in the
//! iceoryx2 mechanism.
//!
//! A separate crate and binary rather than a flag on `coordinator bench-transport`: the variants
//! that lost would otherwise have to live in the production agent and coordinator, and a
//! full run adds the simulation and the log writer to every number. The bench's processes
//! re-execute this binary (`bench-wake child ...`), one per agent; each run has its own
//! iceoryx2 prefix (from [`messages::RunId::generate`]) and removes its files afterwards.
//!
//! Per tick the bench coordinator writes the N plans of the previous tick, publishes a
//! tick sample of the size of today's `TickState`, wakes the agents and waits (event
//! driven) for one reply per agent. Each agent, once awake, reads the plan of one other
//! robot (p = 2: one selected player; a grid neighbour that changes every 5 ticks) and
//! replies with its timings.
//!
//! Wake-up variants (`--wake`):
//! - `listener` (production): one event service, one notifier, N listeners; the agents wait
//!   in `Listener::timed_wait` slices. One `notify()` sends one datagram per listener.
//! - `waitset`: the same event, but every agent waits in a `WaitSet` with its listener
//!   attached (plus an interval, the slice). iceoryx2 0.10 cannot attach a subscriber to a
//!   WaitSet (only listeners, deadlines and intervals: `SynchronousMultiplexing`), so this
//!   is the WaitSet form that exists.
//! - `tree`: the coordinator notifies G = ceil(sqrt N) group leaders only; each leader
//!   relays with one `notify()` on its group's own event service to the rest of its
//!   group. The coordinator's sends drop from N to G, at the price of a second hop.
//!
//! Plan-read variants (`--plans`):
//! - `blackboard` (production): one blackboard of `PlanEntry` (2 entries per robot, by
//!   tick parity), every entry handle opened at startup; a read is `EntryHandle::get()`.
//! - `services`: one publish-subscribe service of `PlanEntry` per robot (history 1), which
//!   an agent opens when it first selects that robot and then keeps (a cache); a read
//!   drains the subscriber and keeps the newest sample.
//!
//! Modules: [`wire`] (what both sides share), `run` (the coordinator side), `agent` (the
//! agent side), [`report`] (the JSON lines and the tables).

mod agent;
pub mod report;
mod run;
pub mod wire;

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};
use iceoryx2::prelude::*;

pub use report::{RunResult, table};
pub use wire::{BenchReply, BenchTick, Plans, Wake};

/// Command line.
#[derive(Debug, Parser)]
#[command(
    name = "bench-wake",
    about = "Wake-up and plan-read variants with real processes"
)]
pub struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Runs every (N, wake, plans) combination `--repeats` times, alternating.
    Run(RunArgs),
    /// One agent (started by `run`).
    #[command(hide = true)]
    Child(ChildArgs),
}

#[derive(Debug, Clone, clap::Args)]
struct RunArgs {
    /// Robot counts.
    #[arg(long, value_delimiter = ',', default_value = "9,25,100")]
    robots: Vec<usize>,
    /// Wake-up variants.
    #[arg(long, value_delimiter = ',', default_value = "listener,waitset,tree")]
    wake: Vec<Wake>,
    /// Plan-read variants.
    #[arg(long, value_delimiter = ',', default_value = "blackboard")]
    plans: Vec<Plans>,
    /// Ticks per run (the first 10 are left out).
    #[arg(long, default_value_t = 300)]
    ticks: u64,
    /// Rounds; each round runs every combination once (A B A B).
    #[arg(long, default_value_t = 2)]
    repeats: usize,
    /// Output: one JSON object per run, appended.
    #[arg(long, default_value = "runs/bench-wake/results.jsonl")]
    out: PathBuf,
}

#[derive(Debug, Clone, clap::Args)]
struct ChildArgs {
    #[arg(long)]
    run_id: String,
    #[arg(long)]
    robot: u32,
    #[arg(long)]
    robots: usize,
    #[arg(long)]
    wake: Wake,
    #[arg(long)]
    plans: Plans,
    /// The run's secret, hex.
    #[arg(long)]
    secret: String,
}

/// Entry point of the `bench-wake` binary.
pub fn main() -> Result<()> {
    let cli = Cli::parse();
    // iceoryx2's own warnings (e.g. that no config file was loaded) only when asked for.
    set_log_level_from_env_or(LogLevel::Fatal);
    match cli.cmd {
        Cmd::Run(a) => run::run_all(&a),
        Cmd::Child(a) => agent::child(&a),
    }
}
