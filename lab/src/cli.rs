//! The command line of the `coordinator` binary (clap derive) and its `main`.

use std::process::ExitCode;

use std::net::SocketAddr;

use clap::{Args, Parser, Subcommand};
use coordinator::cli::RunArgs;
use coordinator::{EXIT_COLLISION, EXIT_INTERRUPTED, EXIT_NO_AGENT, EXIT_NON_FINITE};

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
    Run(LabRunArgs),
    /// Run every (method, p, seed) of an experiment, resumable; results.csv, summary.csv, figures.
    Sweep(crate::sweep::SweepArgs),
    /// Draw the figures of a run or sweep directory from its saved data (nothing is rerun).
    Plot(crate::plot::PlotArgs),
    /// Run a scenario for p = 1..4 (and the full game): solve time vs p, local/full ratio.
    Profile(crate::profile::ProfileArgs),
    /// Tick round trip vs N with the trivial planner (method none): the transport's cost.
    BenchTransport(crate::profile::BenchTransportArgs),
    /// Write a run's (or a sweep's) trajectories, controls, statuses and selections as CSV,
    /// JSON lines or MCAP (opens in Foxglove).
    Export(crate::export::ExportArgs),
    /// Serve a recorded run to Foxglove over its WebSocket protocol at real-time pace.
    Replay(crate::viz::live::ReplayArgs),
    /// Start the agents of a `run --transport zenoh --remote-agents` run on the hosts of a
    /// hosts file (ssh, an exec prefix, or this machine), or print the commands (--dry-run).
    Launch(crate::launch::LaunchArgs),
    /// Write a scenario of a standard family (grid, circle, box, streams) with the shipped
    /// settings of its model.
    Generate(crate::generate::GenerateArgs),
}

/// `coordinator run`: the runtime's options and the live view.
#[derive(Debug, Clone, Args)]
pub struct LabRunArgs {
    /// The run's options.
    #[command(flatten)]
    pub run: RunArgs,
    /// Serve the run live to Foxglove over its WebSocket protocol on ADDR [default:
    /// 127.0.0.1:8765] (the same channels as `export --format mcap`; log.bin is unchanged).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::viz::live::DEFAULT_ADDR)]
    pub live: Option<SocketAddr>,
}

/// The coordinator's `main`: parses the command line, runs, prints, maps the exit.
pub fn main_entry() -> ExitCode {
    let cli = Cli::parse();
    init_logging();
    // iceoryx2's own logging only when asked for (IOX2_LOG_LEVEL): its warnings (e.g. "No
    // config file was loaded") are not the user's concern, and errors reach the user
    // through this program's messages.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Fatal);
    match cli.command {
        Command::Run(args) => main_run(&args),
        Command::Sweep(args) => match crate::sweep::main_sweep(&args) {
            Ok(true) => ExitCode::from(EXIT_INTERRUPTED),
            r => exit_of(r.map(|_| ())),
        },
        Command::Plot(args) => exit_of(crate::plot::main_plot(&args)),
        Command::Profile(args) => exit_of(crate::profile::main_profile(&args)),
        Command::BenchTransport(args) => exit_of(crate::profile::main_bench_transport(&args)),
        Command::Export(args) => exit_of(crate::export::main_export(&args)),
        Command::Replay(args) => exit_of(crate::viz::live::main_replay(&args)),
        Command::Launch(args) => exit_of(crate::launch::main_launch(&args)),
        Command::Generate(args) => exit_of(crate::generate::main_generate(&args)),
    }
}

/// The run, observed by the live view with `--live`.
fn run_maybe_live(args: &LabRunArgs) -> anyhow::Result<coordinator::RunOutcome> {
    let opts = args.run.options();
    let Some(addr) = args.live else {
        return coordinator::run(&opts);
    };
    let server = crate::viz::live::LiveServer::start(addr, "localgames run")?;
    let mut observer = crate::viz::live::LiveObserver::new(server);
    let outcome = coordinator::run_observed(&opts, &mut observer);
    observer.finish();
    outcome
}

fn main_run(lab_args: &LabRunArgs) -> ExitCode {
    let args = &lab_args.run;
    // First of all: a signal from now on ends the run cleanly (exit 130), even during startup.
    if let Err(e) = coordinator::signals::install() {
        eprintln!("coordinator: error: {e}");
        return ExitCode::FAILURE;
    }
    match run_maybe_live(lab_args) {
        Ok(outcome) => {
            print!("{}", outcome.summary.table(&outcome.out_dir));
            if args.profile
                && let Err(e) = crate::profile::print_run_profile(&outcome.out_dir)
            {
                eprintln!("coordinator: error: profile: {e:#}");
                return ExitCode::FAILURE;
            }
            let s = &outcome.summary;
            // Continuous-time collisions (between the tick samples) where measured.
            let (collisions, closest, pair, when) = match &s.continuous {
                Some(c) => (
                    c.collisions,
                    c.min_distance,
                    c.min_distance_pair,
                    format!("t = {:.2} s", c.min_distance_time_s),
                ),
                None => (
                    s.collisions,
                    s.min_distance,
                    s.min_distance_pair,
                    format!("tick {}", s.min_distance_tick),
                ),
            };
            if collisions > 0 {
                eprintln!(
                    "coordinator: WARNING: the run ended with {collisions} robot pair(s) closer \
                     than the collision radius {} m (closest {closest:.3} m, robots {} and {}, \
                     {when})",
                    s.collision_radius, pair[0], pair[1],
                );
            }
            if let Some(e) = &outcome.error {
                eprintln!("coordinator: error: {e}");
                return ExitCode::from(match s.end_reason {
                    runlog::EndReason::NoAgentAlive => EXIT_NO_AGENT,
                    _ => EXIT_NON_FINITE,
                });
            }
            if outcome.interrupted() {
                eprintln!("coordinator: interrupted; the log is complete up to the last tick");
                ExitCode::from(EXIT_INTERRUPTED)
            } else if args.fail_on_collision && collisions > 0 {
                ExitCode::from(EXIT_COLLISION)
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e) => {
            eprintln!("coordinator: error: {e:#}");
            ExitCode::FAILURE
        }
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
    messages::logging::init_stderr_logging("warn");
}
