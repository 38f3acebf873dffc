//! # coordinator — runs a localgames experiment
//!
//! `coordinator run scenarios/grid5x5.toml` reads and validates the scenario (command-line
//! options override it), creates the run's iceoryx2 services, spawns one `agent` process per
//! robot, waits until all are ready, and then runs lockstep ticks: publish the true states,
//! wait (event driven, with a per-tick deadline) for all N controls, integrate the true
//! dynamics with the planner's models, record, until every robot is at its goal or the tick
//! limit. It then stops the agents, reaps every child, removes the run's shared-memory files
//! and writes the run directory:
//!
//! - `scenario.toml`: the scenario as resolved (explicit starts and goals, overrides applied;
//!   the agents read exactly this file),
//! - `log.bin` / `timings.bin`: the per-tick log ([`log`]),
//! - `summary.json`: the metrics ([`metrics::Summary`]),
//! - `agents/agent-NNN.log`: each agent's stderr.
//!
//! The wire protocol, the tick sequence and the determinism rule are documented in the
//! `messages` crate.

pub mod children;
pub mod cleanup;
pub mod cli;
pub mod faults;
pub mod ipc;
pub mod log;
pub mod metrics;
pub mod plot;
pub mod profile;
pub mod run;
pub mod sweep;

pub use run::{RunOptions, RunOutcome, run};

use std::process::ExitCode;

use clap::Parser;

/// Exit code of a run ended by SIGINT/SIGTERM (128 + SIGINT).
pub const EXIT_INTERRUPTED: u8 = 130;

/// The coordinator's `main`: parses the command line, runs, prints the table, maps the exit.
pub fn main_entry() -> ExitCode {
    let cli = cli::Cli::parse();
    init_logging();
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
    match cli.command {
        cli::Command::Run(args) => match run(&args.options()) {
            Ok(outcome) => {
                print!("{}", outcome.summary.table(&outcome.out_dir));
                if args.profile
                    && let Err(e) = profile::print_run_profile(&outcome.out_dir)
                {
                    eprintln!("coordinator: error: profile: {e:#}");
                    return ExitCode::FAILURE;
                }
                if outcome.interrupted() {
                    eprintln!("coordinator: interrupted; the log is complete up to the last tick");
                    ExitCode::from(EXIT_INTERRUPTED)
                } else {
                    ExitCode::SUCCESS
                }
            }
            Err(e) => {
                eprintln!("coordinator: error: {e:#}");
                ExitCode::FAILURE
            }
        },
        cli::Command::Sweep(args) => exit_of(sweep::main_sweep(&args)),
        cli::Command::Plot(args) => exit_of(plot::main_plot(&args)),
        cli::Command::Profile(args) => exit_of(profile::main_profile(&args)),
        cli::Command::BenchTransport(args) => exit_of(profile::main_bench_transport(&args)),
    }
}

fn exit_of(r: anyhow::Result<()>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("coordinator: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("LOCALGAMES_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
}
