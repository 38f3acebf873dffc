//! # agent — one localgames robot process
//!
//! Started by the coordinator (`agent --run-id R --robot I --scenario RUN_DIR/scenario.toml
//! --protocol V --parent-pid P`). Each tick it reads the true states from the coordinator's
//! [`TickState`](messages::TickState), selects `p` players with the scenario's method among
//! the robots within the communication radius, reads the previous-tick plans of those `p`
//! players only (from the coordinator's plan blackboard), solves its local `(p+1)`-player
//! game warm-started, and publishes the first control of its equilibrium trajectory with the
//! whole planned trajectory, its solve statistics and phase timings
//! ([`ControlMsg`](messages::ControlMsg)). The protocol and its determinism rule are
//! documented in the `messages` crate.
//!
//! With `[comms] mode = "broadcast"` the tick state passes through the agent's channel
//! model first ([`comms`]): the planner then sees only what this robot heard.
//!
//! Transport ([`transport::AgentTransport`]): iceoryx2 shared memory by default ([`ipc`]),
//! or Zenoh with `--transport zenoh --connect tcp/HOST:PORT` ([`zenoh`]) for an agent on
//! another host than its coordinator (secret from `--secret-file`, a coordinator that never
//! appears ends the agent after `--connect-timeout`).
//!
//! Robustness: the agent asks the kernel for `SIGTERM` when its parent dies
//! (`PR_SET_PDEATHSIG`), handles SIGINT/SIGTERM by leaving its loop and dropping its ports
//! cleanly, and exits when its parent pid changes.

pub mod comms;
pub mod detour;
pub mod ipc;
pub mod pack;
pub mod planning;
pub mod signals;
mod tick;
pub mod transport;
pub mod zenoh;

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, ensure};
use clap::Parser;
use messages::auth::{Credentials, MAX_CREDENTIALS_LEN};
use messages::{PROTOCOL_VERSION, RunId, RunSecret};
use scenario::Scenario;

use crate::ipc::AgentPorts;
use crate::planning::LocalPlanner;
use crate::tick::TickLoop;
use crate::transport::{AgentTransport, Seat};
use crate::zenoh::{Connect, ZenohAgent};

/// The transport between this agent and its coordinator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// iceoryx2 shared memory (same machine; zero-copy).
    #[default]
    Shm,
    /// Zenoh over the network (`--connect`).
    Zenoh,
}

impl Transport {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Shm => "shm",
            Self::Zenoh => "zenoh",
        }
    }
}

/// Command line of the agent (normally written by the coordinator).
#[derive(Debug, Clone, Parser)]
#[command(
    name = "agent",
    version,
    about = "One localgames robot (started by `coordinator run`)."
)]
pub struct Args {
    /// Run id chosen by the coordinator (selects the run's services or Zenoh keys).
    #[arg(long, visible_alias = "run")]
    pub run_id: String,
    /// This robot's id, `0..N`.
    #[arg(long)]
    pub robot: u32,
    /// The resolved scenario written by the coordinator into the run directory.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Protocol version the coordinator speaks; must equal this agent's.
    #[arg(long)]
    pub protocol: u32,
    /// The coordinator's pid: the agent exits when its parent is no longer this process.
    #[arg(long)]
    pub parent_pid: Option<u32>,
    /// Read this agent's credentials from stdin, a pipe the coordinator writes: the run's
    /// secret (shared memory) or this robot's key (Zenoh), and over TLS its certificate.
    /// Without them the coordinator discards all its messages.
    #[arg(long, conflicts_with = "secret_file")]
    pub secret_stdin: bool,
    /// Read this agent's credentials from this file, which must be readable by its owner only
    /// (mode 0600 or 0400): for agents on other hosts, which get the file
    /// `credentials/robot-NNN.txt` of the coordinator's run directory from their launcher
    /// (scp, ssh).
    #[arg(long, value_name = "FILE")]
    pub secret_file: Option<PathBuf>,
    /// `shm` (iceoryx2, same machine) or `zenoh` (network; needs `--connect`).
    #[arg(long, value_enum, default_value_t = Transport::Shm)]
    pub transport: Transport,
    /// The coordinator's Zenoh endpoint (`--transport zenoh`), e.g. `tcp/192.168.1.5:7447`.
    #[arg(long, value_name = "ENDPOINT", required_if_eq("transport", "zenoh"))]
    pub connect: Option<String>,
    /// Zenoh over plain TCP (`--connect tcp/...`), for a coordinator started with
    /// `--insecure`; otherwise the agent connects only over mutual TLS (`tls/...`) with the
    /// certificate of its credentials.
    #[arg(long)]
    pub insecure: bool,
    /// How long a Zenoh agent keeps trying to reach its coordinator before it gives up.
    #[arg(long, value_name = "SECONDS", default_value_t = 30.0)]
    pub connect_timeout: f64,
    /// Fault injection (tests, `coordinator run --slow-agent`): sleep this long before
    /// publishing the control of each faulty tick.
    #[arg(long, hide = true, value_name = "MS")]
    pub inject_slow_ms: Option<u64>,
    /// Fault injection (`coordinator run --nan-agent`): replace the solver's output by NaN
    /// at each faulty tick.
    #[arg(long, hide = true)]
    pub inject_nan: bool,
    /// Fault injection (tests of the coordinator's boundary checks): send this value (e.g.
    /// `nan`, `1e124`) as every control entry at each faulty tick, bypassing the agent's own
    /// checks.
    #[arg(long, hide = true, value_name = "V")]
    pub inject_control: Option<f64>,
    /// First faulty tick of the injected faults.
    #[arg(long, hide = true, value_name = "K", default_value_t = 0)]
    pub inject_at_tick: u64,
    /// Number of faulty ticks from `--inject-at-tick` on.
    #[arg(long, hide = true, value_name = "C", default_value_t = 1)]
    pub inject_ticks: u64,
}

impl Args {
    /// The ticks at which injected faults act.
    pub fn fault_ticks(&self) -> std::ops::Range<u64> {
        self.inject_at_tick..self.inject_at_tick.saturating_add(self.inject_ticks)
    }
}

/// How the agent ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// The coordinator sent the stop command.
    Stopped,
    /// SIGINT or SIGTERM.
    Terminated,
    /// The coordinator process is gone.
    ParentGone,
}

/// Sets `PR_SET_PDEATHSIG` to SIGTERM (Linux), then checks the parent is still `parent`.
#[cfg(target_os = "linux")]
#[allow(unsafe_code)]
fn set_parent_death_signal(parent: u32) -> Result<()> {
    // SAFETY: prctl(PR_SET_PDEATHSIG, signal) only sets an attribute of the calling process;
    // no pointers are passed.
    let rc = unsafe {
        libc::prctl(
            libc::PR_SET_PDEATHSIG,
            libc::SIGTERM as libc::c_ulong,
            0,
            0,
            0,
        )
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error()).context("prctl(PR_SET_PDEATHSIG)");
    }
    // The parent may have died before the prctl call took effect.
    ensure!(
        std::os::unix::process::parent_id() == parent,
        "the coordinator (pid {parent}) is already gone"
    );
    Ok(())
}

#[cfg(not(target_os = "linux"))]
fn set_parent_death_signal(_parent: u32) -> Result<()> {
    Ok(())
}

/// Runs one agent until the coordinator stops it.
pub fn run(args: &Args) -> Result<Exit> {
    if let Some(parent) = args.parent_pid {
        set_parent_death_signal(parent)?;
    }
    check_protocol(args)?;
    let run_id = RunId::new(&args.run_id).context("--run-id")?;
    let (scenario, planner) = prepare(args)?;
    let ports = open_transport(args, &run_id, scenario.n_robots())?;
    serve(args, &scenario, planner, ports)
}

/// Runs one agent over a transport the caller opened (no parent-death signal, no secret
/// read: the transport carries the secret), until the coordinator stops it. For an agent
/// on a thread of a test process, over an in-process link (`localgames-tests`); `args`
/// names the scenario, the robot and the fault injections as for [`run`].
pub fn run_over(args: &Args, transport: Box<dyn AgentTransport>) -> Result<Exit> {
    check_protocol(args)?;
    let (scenario, planner) = prepare(args)?;
    serve(args, &scenario, planner, transport)
}

fn check_protocol(args: &Args) -> Result<()> {
    ensure!(
        args.protocol == PROTOCOL_VERSION,
        "protocol version mismatch: the coordinator speaks v{}, this agent v{PROTOCOL_VERSION} (rebuild both binaries)",
        args.protocol
    );
    Ok(())
}

/// The resolved scenario and this robot's planner (with the injected NaN fault, if any).
fn prepare(args: &Args) -> Result<(Scenario, LocalPlanner)> {
    let scenario = Scenario::load(&args.scenario)?.resolve();
    let n_robots = scenario.n_robots();
    let me = args.robot as usize;
    ensure!(
        me < n_robots,
        "--robot {me} is out of range: the scenario has {n_robots} robots"
    );
    let mut planner = LocalPlanner::new(&scenario, me).context("setting up the planner")?;
    if args.inject_nan {
        planner.inject_non_finite(args.fault_ticks());
    }
    Ok((scenario, planner))
}

/// Announces readiness and ticks until the coordinator stops the agent.
fn serve(
    args: &Args,
    scenario: &Scenario,
    planner: LocalPlanner,
    ports: Box<dyn AgentTransport>,
) -> Result<Exit> {
    let me = args.robot as usize;
    ports.send_ready()?;
    tracing::info!(robot = me, run = %args.run_id, method = %scenario.planning.method, transport = args.transport.name(), "agent ready");
    TickLoop::new(args, scenario, me, planner, ports).run()
}

/// The credentials (`--secret-stdin`, `--secret-file` or none) and the transport they
/// authenticate.
fn open_transport(args: &Args, run_id: &RunId, n_robots: usize) -> Result<Box<dyn AgentTransport>> {
    let creds = if args.secret_stdin {
        read_credentials_stdin()?
    } else if let Some(path) = &args.secret_file {
        read_credentials_file(path)?
    } else {
        tracing::warn!(
            "no --secret-stdin or --secret-file: the coordinator will discard this agent's messages"
        );
        Credentials {
            key: RunSecret::default(),
            publisher: None,
            tls: None,
        }
    };
    let seat = Seat {
        run: run_id.clone(),
        robot: args.robot,
        n_robots,
        parent_pid: args.parent_pid,
        secret: creds.key,
    };
    Ok(match args.transport {
        Transport::Shm => Box::new(AgentPorts::open(seat, creds.publisher)?),
        Transport::Zenoh => {
            signals::install().context("installing the signal handlers")?;
            ensure!(
                args.connect_timeout.is_finite() && args.connect_timeout >= 0.0,
                "--connect-timeout {}: must be a non-negative number of seconds",
                args.connect_timeout
            );
            let connect = Connect {
                endpoint: args.connect.clone().unwrap_or_default(),
                timeout: Duration::from_secs_f64(args.connect_timeout),
                tls: creds.tls,
                insecure: args.insecure,
            };
            connect.validate()?;
            Box::new(ZenohAgent::open(seat, &connect)?)
        }
    })
}

/// The agent's `main`: parses the command line, sets up logging, runs, maps the exit.
pub fn main_entry() -> std::process::ExitCode {
    let args = Args::parse();
    ignore_sighup();
    init_logging();
    // iceoryx2's own logging only when asked for (IOX2_LOG_LEVEL); errors reach the user
    // through this program's messages.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Fatal);
    match run(&args) {
        Ok(Exit::Stopped) | Ok(Exit::Terminated) => std::process::ExitCode::SUCCESS,
        Ok(Exit::ParentGone) => {
            say(&format!(
                "agent {}: the coordinator is gone, exiting",
                args.robot
            ));
            std::process::ExitCode::FAILURE
        }
        Err(e) => {
            say(&format!("agent {}: error: {e:#}", args.robot));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The credentials from stdin (at most [`MAX_CREDENTIALS_LEN`] bytes).
fn read_credentials_stdin() -> Result<Credentials> {
    use std::io::Read as _;
    let mut buf = Vec::with_capacity(4096);
    std::io::stdin()
        .lock()
        .take(MAX_CREDENTIALS_LEN as u64)
        .read_to_end(&mut buf)
        .context("reading the credentials from stdin")?;
    let text = std::str::from_utf8(&buf)
        .map_err(|_| anyhow::anyhow!("the credentials on stdin are not text"))?;
    Credentials::parse(text).context("the credentials on stdin (--secret-stdin)")
}

/// The credentials from `path` (`--secret-file`): the file must not be readable by group or
/// others (it authenticates this robot's messages), and holds what the coordinator wrote.
fn read_credentials_file(path: &std::path::Path) -> Result<Credentials> {
    use std::io::Read as _;
    use std::os::unix::fs::PermissionsExt as _;
    let file = std::fs::File::open(path)
        .with_context(|| format!("opening the secret file {}", path.display()))?;
    let meta = file
        .metadata()
        .with_context(|| format!("reading the mode of {}", path.display()))?;
    ensure!(
        meta.is_file(),
        "the secret file {} is not a regular file",
        path.display()
    );
    let mode = meta.permissions().mode();
    ensure!(
        mode & 0o077 == 0,
        "the secret file {} is readable by others (mode {:o}); make it owner-only with `chmod 600`",
        path.display(),
        mode & 0o777
    );
    let mut text = String::new();
    file.take(MAX_CREDENTIALS_LEN as u64)
        .read_to_string(&mut text)
        .with_context(|| format!("reading the secret file {}", path.display()))?;
    Credentials::parse(&text).with_context(|| format!("the secret file {}", path.display()))
}

/// A line on stderr; a failing stderr (a full disk) is ignored instead of panicking.
fn say(line: &str) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// SIGHUP (a closed terminal reaches the whole process group) is ignored: the coordinator
/// handles it like SIGTERM and stops the agents itself.
#[allow(unsafe_code)]
fn ignore_sighup() {
    // SAFETY: setting a signal's disposition to SIG_IGN passes no pointers.
    unsafe {
        libc::signal(libc::SIGHUP, libc::SIG_IGN);
    }
}

fn init_logging() {
    // Zenoh's own info lines (session ids, opened and closed sessions) are not the agent's;
    // its warnings and errors are, except the TLS link's warning that it skips the server's
    // name, which it does by design (the run's own CA names the server: coordinator::pki).
    messages::logging::init_stderr_logging("info,zenoh=warn,zenoh_link_tls=error");
}
