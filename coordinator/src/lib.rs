//! # coordinator — the runtime of a localgames run
//!
//! [`run`] reads and validates the scenario (command-line options override it), checks that
//! the machine can hold the run ([`capacity`]: processes, memory, shared memory), creates the
//! run's transport ([`transport`]: iceoryx2 shared memory by default, or a Zenoh router with
//! `--transport zenoh`, [`zenoh`]), spawns one `agent` process per robot (or, with
//! `--remote-agents`, lets them be started on other hosts), waits until all are ready,
//! and then runs lockstep ticks: publish the true states, wait (event driven, with a
//! per-tick deadline) for all N controls, apply them with the fallback policy and integrate
//! the true dynamics ([`sim::Simulator`], free of processes), record, until every robot is at
//! its goal or the tick limit. It then stops the agents, reaps every child, removes the run's
//! shared-memory files and writes the run directory:
//!
//! - `scenario.toml`: the scenario as resolved (explicit starts and goals, overrides applied;
//!   the agents read exactly this file),
//! - `log.bin` / `timings.bin`: the per-tick log, `summary.json`: the metrics (both
//!   defined by the `runlog` crate),
//! - `agents/agent-NNN.log`: each agent's stderr.
//!
//! The directory is claimed for the run by [`outdir`] (fresh by default; an explicit `--out`
//! must be empty unless `--force`, which replaces only a run's own files; locked while in use);
//! every file in it is written through `runlog::output`, which follows no link and replaces
//! nothing but a regular file.
//!
//! This crate is the runtime only: the analysis (sweeps, tables, figures, profiles) is the
//! `lab` crate, which also holds the `coordinator` binary's command line. The wire protocol,
//! the tick sequence and the determinism rule are documented in the `messages` crate.

pub mod acl;
pub mod capacity;
pub mod children;
pub mod cleanup;
pub mod cli;
pub mod faults;
pub mod ipc;
mod lockstep;
pub mod metrics;
pub mod observer;
pub mod outdir;
pub mod pki;
pub mod progress;
pub mod realtime;
pub mod run;
pub mod session;
pub mod signals;
pub mod sim;
pub mod transport;
pub mod zenoh;

pub use observer::TickObserver;
pub use run::{RunOptions, RunOutcome, run, run_observed};

/// Exit code of a run ended by SIGINT/SIGTERM (128 + SIGINT).
pub const EXIT_INTERRUPTED: u8 = 130;
/// Exit code of `coordinator run --fail-on-collision` when the run ended with collisions.
pub const EXIT_COLLISION: u8 = 3;
/// Exit code of a run stopped because a robot's true state became non-finite.
pub const EXIT_NON_FINITE: u8 = 4;
/// Exit code of a run that ended because no agent process was alive any more.
pub const EXIT_NO_AGENT: u8 = 5;
