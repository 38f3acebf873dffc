//! # lab — the analysis of localgames runs, and the `coordinator` command line
//!
//! Everything that reads finished run directories (the `runlog` files) or orchestrates many
//! runs, none of which the runtime needs:
//!
//! - [`sweep`]: the paper's experiments, every (method, p, seed) as a child run, resumable;
//! - [`tables`]: `results.csv`, `summary.csv`, `summary.md` of a sweep;
//! - [`plot`]: figures of sweeps and runs, the animated GIF (plotters, gif);
//! - [`profile`]: latency profiles of runs, solve time versus p, the transport benchmark;
//! - [`export`]: trajectories as CSV, JSON lines or MCAP (Foxglove);
//! - [`viz`]: runs in Foxglove (the official SDK): the scene of a tick, the MCAP writer of
//!   the export, the live WebSocket view of `run --live` and `replay`;
//! - [`generate`]: scenario files of the standard families (grid, circle, box, streams) with
//!   the shipped settings of their model;
//! - [`launch`]: starts (or prints) the agents of a `--remote-agents` run on the hosts of a
//!   hosts file (ssh, any exec prefix, or this machine).
//!
//! The `coordinator` binary is this crate's: its [`cli`] dispatches `run` to the runtime
//! (`coordinator::run`) and every other subcommand here, so that the runtime library links no
//! plotting. Module arrows: `sweep -> tables, plot`; `plot -> tables`; `profile -> coordinator`; `export -> tables, viz`;
//! `generate -> scenario` (nothing else of the workspace);
//! `cli -> everything`; nothing points back.

pub mod cli;
pub mod export;
pub mod generate;
pub mod launch;
pub mod plot;
pub mod profile;
pub mod sweep;
pub mod tables;
pub mod viz;

pub use cli::main_entry;
