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
pub mod transport;
pub mod zenoh;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use clap::Parser;
use messages::{ControlMsg, PROTOCOL_VERSION, PhaseTimings, RunId, RunSecret, TickState};
use scenario::Scenario;

use crate::comms::Knowledge;
use crate::ipc::AgentPorts;
use crate::pack::{Inbox, pack_control};
use crate::planning::{Heard, LocalPlanner, TickInput};
use crate::transport::{AgentTransport, Wake};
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
    /// Read the run's secret (32 hex digits) from stdin, a pipe the coordinator writes. Without
    /// it the agent has no secret and the coordinator discards all its messages.
    #[arg(long, conflicts_with = "secret_file")]
    pub secret_stdin: bool,
    /// Read the run's secret (32 hex digits) from this file, which must be readable by its
    /// owner only (mode 0600 or 0400): for agents on other hosts, which get the file
    /// `agent-secret` of the coordinator's run directory from their launcher (scp, ssh).
    #[arg(long, value_name = "FILE")]
    pub secret_file: Option<PathBuf>,
    /// `shm` (iceoryx2, same machine) or `zenoh` (network; needs `--connect`).
    #[arg(long, value_enum, default_value_t = Transport::Shm)]
    pub transport: Transport,
    /// The coordinator's Zenoh endpoint (`--transport zenoh`), e.g. `tcp/192.168.1.5:7447`.
    #[arg(long, value_name = "ENDPOINT", required_if_eq("transport", "zenoh"))]
    pub connect: Option<String>,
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

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// Runs one agent until the coordinator stops it.
pub fn run(args: &Args) -> Result<Exit> {
    if let Some(parent) = args.parent_pid {
        set_parent_death_signal(parent)?;
    }
    ensure!(
        args.protocol == PROTOCOL_VERSION,
        "protocol version mismatch: the coordinator speaks v{}, this agent v{PROTOCOL_VERSION} (rebuild both binaries)",
        args.protocol
    );
    let run_id = RunId::new(&args.run_id).context("--run-id")?;
    let scenario = Scenario::load(&args.scenario)?.resolve();
    let n_robots = scenario.n_robots();
    let me = args.robot as usize;
    ensure!(
        me < n_robots,
        "--robot {me} is out of range: the scenario has {n_robots} robots"
    );
    let (n, m) = (scenario.state_dim(), scenario.control_dim());
    let horizon = scenario.planning.horizon;
    let mut planner = LocalPlanner::new(&scenario, me).context("setting up the planner")?;
    if args.inject_nan {
        planner.inject_non_finite(args.fault_ticks());
    }

    let (secret, coordinator) = if args.secret_stdin {
        read_secret()?
    } else if let Some(path) = &args.secret_file {
        (read_secret_file(path)?, None)
    } else {
        tracing::warn!(
            "no --secret-stdin or --secret-file: the coordinator will discard this agent's messages"
        );
        (RunSecret::default(), None)
    };
    let ports: Box<dyn AgentTransport> = match args.transport {
        Transport::Shm => Box::new(AgentPorts::open(
            &run_id,
            args.robot,
            n_robots,
            args.parent_pid,
            secret,
            coordinator,
        )?),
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
            };
            Box::new(ZenohAgent::open(
                &run_id,
                args.robot,
                n_robots,
                args.parent_pid,
                secret,
                &connect,
            )?)
        }
    };
    ports.send_ready()?;
    tracing::info!(robot = me, run = %run_id, method = %scenario.planning.method, transport = args.transport.name(), "agent ready");

    let mut tick_state = TickState::with_robots(n_robots);
    let mut inbox = Inbox::new(n_robots, n, m);
    // Broadcast mode: the channel model between the tick state and the planner (see `comms`).
    let mut knowledge = scenario.broadcast_channel().map(|channel| {
        let kn = Knowledge::new(
            me,
            n_robots,
            (n, m, scenario.pos_dim()),
            scenario.planning.comm_radius,
            channel,
        );
        if scenario.comms_config().predict {
            kn.with_prediction(scenario.model())
        } else {
            kn
        }
    });
    let mut reported = vec![false; n_robots];
    let mut control = Box::new(ControlMsg::zeroed());
    let mut last_tick: Option<u64> = None;
    let mut idle_since = Instant::now();

    loop {
        let cpu_at_wait = messages::clock::thread_cpu_ns();
        match ports.wait_tick(last_tick, &mut tick_state)? {
            Wake::Tick => {}
            Wake::Stop => return Ok(Exit::Stopped),
            Wake::Terminated => return Ok(Exit::Terminated),
            Wake::ParentGone => return Ok(Exit::ParentGone),
        }
        let received = Instant::now();
        let received_at_ns = messages::clock::monotonic_ns();
        let cpu_at_receive = messages::clock::thread_cpu_ns();
        let wait_tick_ns = nanos(received - idle_since);
        let ts = &tick_state;
        if ts.n_robots as usize != n_robots
            || ts.robots.len() != n_robots
            || ts.state_dim as usize != n
            || ts.control_dim as usize != m
        {
            bail!(
                "tick {} has {} robots, n = {}, m = {}; the scenario says {n_robots}, {n}, {m}",
                ts.tick,
                ts.n_robots,
                ts.state_dim,
                ts.control_dim
            );
        }
        let k = ts.tick;
        // Debug logging (LOCALGAMES_LOG=debug): a span per tick, an event per phase. Disabled
        // (the default), each macro is one check of a cached level; nothing is formatted.
        let _tick_span = tracing::debug_span!("tick", robot = me, tick = k).entered();
        tracing::debug!(wait_tick_us = wait_tick_ns / 1000, "tick state received");
        let have_prev = last_tick.is_some_and(|t| t + 1 == k);
        inbox.read_tick(ts);
        if let Some(kn) = &mut knowledge {
            for (j, r) in reported.iter_mut().enumerate() {
                *r = ts.robots.get(j).is_some_and(|t| t.reported == 1);
            }
            kn.receive(
                k,
                &inbox.states,
                &inbox.last_controls,
                &reported,
                &inbox.inert,
            );
            let r = kn.receptions;
            tracing::debug!(
                heard = r.heard,
                dropped = r.dropped,
                out_of_range = r.out_of_range,
                known = r.known,
                "broadcasts received"
            );
        }
        let knowledge = knowledge.as_ref();

        // The plan of robot j for tick k-1, read when the planner asks for it (its selected
        // players only), and only of robots whose tick-(k-1) control was accepted.
        let reading_ns = std::cell::Cell::new(0u64);
        let missing = std::cell::Cell::new(0u32);
        let read_plan = |j: usize, out: &mut [f64]| {
            if j == me || k == 0 || j >= n_robots || ts.robots[j].reported != 1 {
                return false;
            }
            if knowledge.is_some_and(|kn| !kn.plan_heard[j]) {
                return false;
            }
            let start = Instant::now();
            let found = ports.read_plan(j as u32, k - 1, horizon, m, out);
            missing.set(missing.get() + u32::from(!found));
            reading_ns.set(reading_ns.get() + nanos(start.elapsed()));
            found
        };
        let input = match knowledge {
            None => TickInput {
                tick: k,
                states: &inbox.states,
                last_controls: &inbox.last_controls,
                prev_states: have_prev.then_some(&inbox.prev_states[..]),
                plans: &read_plan,
                heard: None,
                inert: &inbox.inert,
            },
            Some(kn) => TickInput {
                tick: k,
                states: kn.planning_states(),
                last_controls: &kn.last_controls,
                prev_states: Some(&kn.prev_states),
                plans: &read_plan,
                heard: Some(Heard {
                    known: &kn.known,
                    prev_known: &kn.prev_known,
                    sensed_states: &inbox.states,
                }),
                inert: &inbox.inert,
            },
        };
        let out = planner.plan(&input)?;
        let latency_ns = nanos(received.elapsed());
        let wait_neighbours_ns = reading_ns.get();
        if missing.get() > 0 {
            // By the protocol an accepted robot's plan is in the blackboard before the tick
            // state; only a violation (or a coordinator that moved on past a deadline) gets here.
            tracing::warn!(
                tick = k,
                missing = missing.get(),
                "plans of the previous tick missing for accepted robots"
            );
        }
        tracing::debug!(
            phase = "selection",
            us = out.selection_ns / 1000,
            candidates = out.candidates,
            selected = ?out.selected.iter().map(|&(j, _)| j).collect::<Vec<_>>(),
            "players selected"
        );
        tracing::debug!(
            phase = "solve",
            build_us = out.build_ns / 1000,
            us = out.solve_ns / 1000,
            cpu_us = out.solve_cpu_ns / 1000,
            status = out.status.name(),
            iterations = out.iterations,
            residual = out.residual,
            warm_started = out.warm_started,
            "game solved"
        );
        let compute_cpu_ns = messages::clock::thread_cpu_ns().saturating_sub(cpu_at_receive);
        if let Some(ms) = args.inject_slow_ms
            && args.fault_ticks().contains(&k)
        {
            tracing::warn!(tick = k, ms, "fault injection: slow agent, sleeping");
            std::thread::sleep(Duration::from_millis(ms));
        }

        let publish_start = Instant::now();
        // A fresh message each tick (no stale entries beyond this tick's lengths), written
        // into the same box.
        control.reset();

        let timings = PhaseTimings {
            wait_tick_ns,
            wait_neighbours_ns,
            selection_ns: out.selection_ns,
            build_ns: out.build_ns,
            solve_ns: out.solve_ns,
            publish_ns: nanos(publish_start.elapsed()),
            solve_cpu_ns: out.solve_cpu_ns,
            compute_cpu_ns,
            filter_ns: out.filter_ns,
            received_at_ns,
            sent_at_ns: 0,
            tick_cpu_ns: 0,
        };
        pack_control(
            &mut control,
            args.robot,
            k,
            &out,
            planner.own_plan(),
            latency_ns,
            timings,
        );
        if let Some(v) = args.inject_control
            && args.fault_ticks().contains(&k)
        {
            tracing::warn!(tick = k, v, "fault injection: raw control value sent");
            let m = out.control.len().min(control.control.len());
            control.control[..m].fill(v);
        }
        control.timings.tick_cpu_ns = messages::clock::thread_cpu_ns().saturating_sub(cpu_at_wait);
        control.timings.sent_at_ns = messages::clock::monotonic_ns();
        ports.send_control(&control)?;
        tracing::debug!(
            phase = "publish",
            us = timings.publish_ns / 1000,
            latency_us = latency_ns / 1000,
            "control sent"
        );
        idle_since = Instant::now();
        last_tick = Some(k);
    }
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

/// The run secret from stdin: at most 128 bytes are read (a line of 32 hex digits, the secret,
/// and, after a space, the id of the coordinator's tick publisher (32 hex digits), whose tick
/// states alone the agent accepts.
fn read_secret() -> Result<(RunSecret, Option<u128>)> {
    use std::io::Read as _;
    let mut buf = Vec::with_capacity(128);
    std::io::stdin()
        .lock()
        .take(128)
        .read_to_end(&mut buf)
        .context("reading the run secret from stdin")?;
    let text = std::str::from_utf8(&buf)
        .map_err(|_| anyhow::anyhow!("the run secret on stdin is not text"))?;
    let mut words = text.split_whitespace();
    let secret = RunSecret::from_hex(words.next().unwrap_or_default())
        .context("the run secret on stdin (--secret-stdin)")?;
    let publisher = words
        .next()
        .map(|w| u128::from_str_radix(w, 16))
        .transpose()
        .context("the coordinator's publisher id on stdin (--secret-stdin)")?;
    Ok((secret, publisher))
}

/// The run secret from `path` (`--secret-file`): the file must not be readable by group or
/// others (it authenticates every message of the run), and holds 32 hex digits.
fn read_secret_file(path: &std::path::Path) -> Result<RunSecret> {
    use std::io::Read as _;
    use std::os::unix::fs::PermissionsExt as _;
    let file = std::fs::File::open(path)
        .with_context(|| format!("opening the secret file {}", path.display()))?;
    let mode = file
        .metadata()
        .with_context(|| format!("reading the mode of {}", path.display()))?
        .permissions()
        .mode();
    ensure!(
        mode & 0o077 == 0,
        "the secret file {} is readable by others (mode {:o}); make it owner-only with `chmod 600`",
        path.display(),
        mode & 0o777
    );
    let mut text = String::new();
    file.take(128)
        .read_to_string(&mut text)
        .with_context(|| format!("reading the secret file {}", path.display()))?;
    RunSecret::from_hex(text.split_whitespace().next().unwrap_or_default())
        .with_context(|| format!("the secret file {}", path.display()))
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
    let filter = tracing_subscriber::EnvFilter::try_from_env("LOCALGAMES_LOG")
        // Zenoh's own info lines (session ids, opened and closed sessions) are not the
        // agent's; its warnings and errors are.
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        // The agent's stderr is a file in the run directory: on a full disk its writes fail,
        // which must not turn into a panic (exit 101); the agent goes on without its log.
        .log_internal_errors(false)
        .try_init();
}
