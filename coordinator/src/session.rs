//! A run's processes and ports: the [`Session`] owns the agents and the iceoryx2 services
//! and tears both down in order on every exit path; [`collect_controls`] is the per-tick
//! wait for the agents' controls with liveness checks.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow, bail};
use messages::auth::{Credentials, TlsIdentity, robot_key};
use messages::{ControlKind, ControlMsg, PROTOCOL_VERSION, RunId, RunSecret};
use runlog::files::{COMMANDS_FILE, CREDENTIALS_DIR, LAUNCH_FILE, credentials_file};
use runlog::{FaultKind, FaultLog, MAX_CONTROL_MAGNITUDE, RejectKind};

use crate::children::Agents;
use crate::cleanup;
use crate::faults::{FaultInjection, LIVENESS_PERIOD};
use crate::ipc::{Collected, CoordinatorPorts};
use crate::transport::{TransportKind, TransportOptions};

/// How long all agents together may take to start and report ready.
pub const STARTUP_TIMEOUT: Duration = Duration::from_secs(60);
/// How long agents get to exit after the stop command before they are killed, at least
/// (see [`stop_grace`]).
pub const STOP_GRACE: Duration = Duration::from_secs(3);

/// How long the agents of a run of `n` robots get to exit after the stop command:
/// [`STOP_GRACE`], or 30 ms per agent when that is longer (from N = 101 on): N processes
/// exit on the same cores at once. Measured when exiting agents still ran iceoryx2's
/// dead-node scan (every node of the machine): at N = 200-256 on 2 cores they needed more
/// than 3 s and were all killed. The agents no longer scan (`AgentPorts::open`), and a
/// 256-agent stop now takes well under a second; the scaled grace stays as a margin.
pub fn stop_grace(n: usize) -> Duration {
    STOP_GRACE.max(Duration::from_millis(30).saturating_mul(u32::try_from(n).unwrap_or(u32::MAX)))
}

// The scenario format's limits must fit the wire format's (N: the Zenoh encoding's u32
// body length; T: a plan entry's fixed array); with this the limits are checked once, when a
// scenario is validated.
const _: () = assert!(
    scenario::MAX_ROBOTS <= messages::MAX_ROBOTS && scenario::MAX_HORIZON <= messages::MAX_HORIZON
);

/// Records a fault and logs it.
pub fn record_fault(
    log: &mut FaultLog,
    kind: FaultKind,
    robot: u32,
    tick: u64,
    detail: String,
    detection_ms: Option<f64>,
) {
    // A rejected solve is the agent's own routine decision (it publishes its fallback and
    // says why): counted in the summary's faults, one line each only at LOCALGAMES_LOG=info
    // (a 1,024-robot run printed 249 of them under --quiet). A missed deadline or a dead
    // agent is the operator's business: a warning.
    if kind == FaultKind::SolverFallback {
        tracing::info!(kind = kind.name(), robot, tick, "fault: {detail}");
    } else {
        tracing::warn!(
            kind = kind.name(),
            robot,
            tick,
            ?detection_ms,
            "fault: {detail}"
        );
    }
    log.push(kind, robot, tick, detail, detection_ms);
}

/// Everything that must be torn down in order on every exit path: stop the agents, reap
/// them (killing stragglers), clean dead nodes, drop the ports, remove the run's files.
pub struct Session {
    /// The ports (`None` once closed).
    pub ports: Option<CoordinatorPorts>,
    /// The agent processes.
    pub agents: Agents,
    /// The run's iceoryx2 file prefix.
    pub prefix: String,
    /// iceoryx2's root directory.
    pub root: PathBuf,
    /// The last tick published (named in the stop command).
    pub last_tick: u64,
    /// Injected faults of this run.
    pub faults: FaultInjection,
    /// `live[i]`: robot `i`'s agent process is still running. Once `false` it stays so: a
    /// dead robot is never revived (its controls are rejected as `dead_robot`).
    pub live: Vec<bool>,
    /// The model's control dimension `m` (the valid entries of a control).
    pub control_dim: usize,
    /// The faults noticed so far.
    pub fault_log: FaultLog,
    /// When the injected kill was sent (to measure its detection latency).
    pub killed_at: Option<(u32, Instant)>,
    /// The transport and where the agents run.
    pub transport: TransportOptions,
    /// Over Zenoh with TLS: robot `j`'s TLS identity at index `j` (else empty).
    pub agent_tls: Vec<TlsIdentity>,
}

impl Session {
    /// Idempotent teardown; returns the robots that had to be killed.
    pub fn close(&mut self) -> Vec<u32> {
        if let Some(p) = &mut self.ports
            && let Err(e) = p.publish_stop(self.last_tick)
        {
            tracing::warn!(error = %e, "cannot publish the stop command");
        }
        let killed = self.agents.shutdown(stop_grace(self.live.len()));
        if let Some(p) = self.ports.take() {
            p.cleanup_dead_nodes();
            drop(p);
        }
        let failed = cleanup::remove_run_files(&self.prefix, &self.root);
        if !failed.is_empty() {
            tracing::warn!(
                count = failed.len(),
                "some iceoryx2 files of the run could not be removed"
            );
        }
        killed
    }

    /// The ports, unless closed.
    pub fn ports(&mut self) -> Result<&mut CoordinatorPorts> {
        self.ports
            .as_mut()
            .ok_or_else(|| anyhow!("ports already closed"))
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        self.close();
    }
}

/// An error naming an agent that exited early, with the end of its stderr.
fn agent_died(
    agents: &Agents,
    robot: u32,
    status: std::process::ExitStatus,
    when: &str,
) -> anyhow::Error {
    let tail = agents.stderr_tail(robot, 10);
    let path = agents
        .stderr_path(robot)
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    anyhow!("agent {robot} exited {when} ({status}); the end of {path}:\n{tail}")
}

impl Session {
    /// Spawns one agent per robot (`agent --run-id R --robot I --scenario FILE ...`, stderr
    /// into `agent_logs`; with `--remote-agents` none: their command lines go into
    /// `agent-commands.txt`) and waits until all of them reported ready.
    pub fn start_agents(
        &mut self,
        run_id: &RunId,
        agent_bin: &Path,
        scenario_file: &Path,
        agent_logs: &Path,
        secret: &RunSecret,
    ) -> Result<()> {
        let n = self.live.len();
        let parent = std::process::id().to_string();
        let publisher = self.ports()?.tick_publisher_id();
        let credentials: Vec<Credentials> = (0..n as u32)
            .map(|robot| self.credentials(run_id, secret, robot, publisher))
            .collect();
        let mut zenoh_args: Vec<OsString> = match self.transport.kind {
            TransportKind::Shm => Vec::new(),
            TransportKind::Zenoh => vec![
                "--transport".into(),
                "zenoh".into(),
                "--connect".into(),
                crate::zenoh::local_connect_endpoint(self.transport.listen()).into(),
            ],
        };
        if self.transport.insecure {
            zenoh_args.push("--insecure".into());
        }
        if self.transport.remote_agents {
            let run_dir = scenario_file.parent().unwrap_or(Path::new("."));
            write_remote_launch(
                run_dir,
                run_id,
                scenario_file,
                &credentials,
                &self.transport,
            )?;
        } else {
            for (robot, creds) in (0..n as u32).zip(&credentials) {
                let args: Vec<OsString> = vec![
                    "--run-id".into(),
                    run_id.as_str().into(),
                    "--robot".into(),
                    robot.to_string().into(),
                    "--scenario".into(),
                    scenario_file.into(),
                    "--protocol".into(),
                    PROTOCOL_VERSION.to_string().into(),
                    "--parent-pid".into(),
                    parent.clone().into(),
                    "--secret-stdin".into(),
                ]
                .into_iter()
                .chain(zenoh_args.iter().cloned())
                .chain(self.faults.agent_args(robot))
                .collect();
                let stderr = agent_logs.join(runlog::files::agent_log(robot));
                let stdin = creds.to_text();
                self.agents
                    .spawn(robot, agent_bin, &args, &stderr, Some(stdin.as_bytes()))?;
            }
        }
        self.wait_ready()
    }

    /// What agent `robot` is handed (its stdin, or its credentials file): over shared memory
    /// the run secret and the tick publisher's id; over Zenoh its robot key (never the
    /// secret) and, with TLS, its certificate and key.
    fn credentials(
        &self,
        run_id: &RunId,
        secret: &RunSecret,
        robot: u32,
        publisher: u128,
    ) -> Credentials {
        match self.transport.kind {
            TransportKind::Shm => Credentials {
                key: *secret,
                publisher: Some(publisher),
                tls: None,
            },
            TransportKind::Zenoh => Credentials {
                key: robot_key(secret, run_id, robot),
                publisher: None,
                tls: self.agent_tls.get(robot as usize).cloned(),
            },
        }
    }

    /// Waits until every agent reported ready (the startup handshake; an agent process
    /// that exits meanwhile ends the startup with its stderr), within the startup timeout.
    /// Separate from [`Session::start_agents`] for agents this coordinator does not spawn
    /// ([`crate::run::run_in_process`]).
    pub fn wait_ready(&mut self) -> Result<()> {
        let n = self.live.len();
        let timeout = self.transport.startup_timeout.unwrap_or(STARTUP_TIMEOUT);
        let Session { ports, agents, .. } = self;
        let ports = ports.as_mut().ok_or_else(|| anyhow!("no ports"))?;
        let ready = ports.wait_ready(Instant::now() + timeout, || {
            if let Some((robot, status)) = agents.poll().into_iter().next() {
                return Err(agent_died(agents, robot, status, "during startup"));
            }
            Ok(())
        })?;
        match ready {
            Collected::Complete => {}
            Collected::Deadline => bail!(
                "not all {n} agents reported ready within {} s; missing robots: {}",
                timeout.as_secs_f64(),
                robot_list(&ports.missing_ready())
            ),
            // Not an error: the tick loop sees the latched signal before its first tick and
            // ends the run as interrupted (log closed, summary written, exit 130).
            Collected::Interrupted => {
                tracing::warn!("interrupted during startup");
                return Ok(());
            }
        }
        // Robots seen gone during startup are reported by the first tick's check.
        if let Some(counts) = ports.port_counts()
            && counts != (n, n, n)
        {
            tracing::warn!(?counts, "unexpected port counts after startup");
        }
        Ok(())
    }
}

/// `0, 3, 7` (at most 20 ids, then `... (N in all)`).
fn robot_list(robots: &[u32]) -> String {
    let mut s: Vec<String> = robots.iter().take(20).map(u32::to_string).collect();
    if robots.len() > 20 {
        s.push(format!("... ({} in all)", robots.len()));
    }
    s.join(", ")
}

/// What a launcher (`coordinator launch`) needs to start the agents of a `--remote-agents`
/// run: written into the run directory as [`runlog::files::LAUNCH_FILE`] last, after the
/// scenario copy and the credentials, so that its presence means the run waits for its
/// agents.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteLaunch {
    /// The run id (`agent --run`).
    pub run: String,
    /// Number of robots `N`: robots `0..N` must each get one agent.
    pub robots: u32,
    /// The wire protocol version the coordinator speaks (`agent --protocol`).
    pub protocol: u32,
    /// Zenoh endpoint the coordinator listens on, as reachable from this machine
    /// (`tls/...`, or `tcp/...` with `insecure`).
    pub connect: String,
    /// Plain TCP (`coordinator run --insecure`): the agents need `agent --insecure`.
    pub insecure: bool,
    /// The run's scenario copy (`agent --scenario` on this machine).
    pub scenario: PathBuf,
    /// The owner-only directory of the per-robot credentials: robot `j`'s is
    /// [`runlog::files::credentials_file`]`(j)` in it (`agent --secret-file`, or its stdin).
    pub credentials: PathBuf,
}

impl RemoteLaunch {
    /// Robot `robot`'s credentials file.
    pub fn credentials_of(&self, robot: u32) -> PathBuf {
        self.credentials.join(credentials_file(robot))
    }
}

/// Creates `<run dir>/credentials/` owner-only (mode 0700; an existing one must be a
/// directory, not a link, and is made owner-only) and robot `j`'s credentials in it (mode
/// 0600 from creation, `O_NOFOLLOW`, never readable by others, not even briefly).
fn write_credentials(run_dir: &Path, credentials: &[Credentials]) -> Result<PathBuf> {
    use std::io::Write as _;
    use std::os::unix::fs::{DirBuilderExt as _, OpenOptionsExt as _, PermissionsExt as _};
    let dir = run_dir.join(CREDENTIALS_DIR);
    match std::fs::DirBuilder::new().mode(0o700).create(&dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            runlog::output::ensure_dir(&dir).map_err(|e| anyhow!("{}: {e}", dir.display()))?;
            std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700))
                .map_err(|e| anyhow!("making {} owner-only: {e}", dir.display()))?;
        }
        Err(e) => bail!("creating {}: {e}", dir.display()),
    }
    for (robot, creds) in credentials.iter().enumerate() {
        let path = dir.join(credentials_file(robot as u32));
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(|e| anyhow!("creating {}: {e}", path.display()))?;
        f.write_all(creds.to_text().as_bytes())
            .map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    }
    Ok(dir)
}

/// For agents started elsewhere: writes each robot's credentials (its key and TLS identity,
/// never the run secret) into `<run dir>/credentials/` and one command line per robot into
/// `<run dir>/agent-commands.txt`, and says so on stderr. A launcher copies `scenario.toml`
/// and robot `j`'s credentials to its host (e.g. with scp, or on the agent's stdin as
/// `coordinator launch` does) and runs the robot's line there; `HOST` in the lines is this
/// machine's address.
fn write_remote_launch(
    run_dir: &Path,
    run_id: &RunId,
    scenario_file: &Path,
    credentials: &[Credentials],
    transport: &TransportOptions,
) -> Result<()> {
    let n = credentials.len();
    let dir = write_credentials(run_dir, credentials)?;
    let connect = crate::zenoh::local_connect_endpoint(transport.listen());
    let insecure = if transport.insecure {
        " --insecure"
    } else {
        ""
    };
    let lines: String = (0..n as u32)
        .map(|robot| {
            format!(
                "agent --transport zenoh --connect {connect}{insecure} --run {run_id} --robot {robot} --protocol {PROTOCOL_VERSION} --scenario {} --secret-file {}\n",
                scenario_file.display(),
                dir.join(credentials_file(robot)).display()
            )
        })
        .collect();
    let commands = run_dir.join(COMMANDS_FILE);
    runlog::output::write_regular(&commands, lines)
        .map_err(|e| anyhow!("writing {}: {e}", commands.display()))?;
    let launch = RemoteLaunch {
        run: run_id.as_str().to_owned(),
        robots: u32::try_from(n).map_err(|_| anyhow!("{n} robots"))?,
        protocol: PROTOCOL_VERSION,
        connect,
        insecure: transport.insecure,
        // Absolute, so that a launcher started from any directory finds them.
        scenario: std::fs::canonicalize(scenario_file)
            .map_err(|e| anyhow!("resolving {}: {e}", scenario_file.display()))?,
        credentials: std::fs::canonicalize(&dir)
            .map_err(|e| anyhow!("resolving {}: {e}", dir.display()))?,
    };
    let launch_path = run_dir.join(LAUNCH_FILE);
    let json = serde_json::to_string_pretty(&launch)?;
    // Written to a temporary name and renamed: a launcher polling for the file never reads
    // half of it.
    let tmp = run_dir.join(format!("{LAUNCH_FILE}.tmp"));
    runlog::output::write_regular(&tmp, json + "\n")
        .map_err(|e| anyhow!("writing {}: {e}", tmp.display()))?;
    runlog::output::replace_regular(&tmp, &launch_path).map_err(|e| {
        anyhow!(
            "renaming {} to {}: {e}",
            tmp.display(),
            launch_path.display()
        )
    })?;
    eprintln!(
        "waiting for {n} agents of run {run_id} on {}: start them with `coordinator launch --hosts HOSTS.toml {}`, or by hand with the lines of {} (on another host, copy {} and the robot's file of {} there and replace the address by this host's)",
        transport.listen(),
        run_dir.display(),
        commands.display(),
        scenario_file.display(),
        dir.display()
    );
    Ok(())
}

/// The per-tick deadline of the tick loop: collects the controls of tick `tick` into
/// `slots` (cleared first) until every live agent's control is in or `deadline` passes
/// (lockstep: publish time + `sim.deadline_ms`; `--realtime` passes its own deadline).
/// What [`collect_controls`] does with one authenticated message while it collects `tick`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Admission {
    /// Counted as rejected (a ready message after the handshake, a message of a dead robot).
    Reject(RejectKind),
    /// Fills the robot's slot.
    Accept,
    /// Counted as discarded: a control of another tick, a duplicate, an unknown robot.
    Discard,
}

/// The one rule of which message fills which slot (see [`collect_controls`]): a control of
/// exactly `tick`, of a live robot whose slot is still empty. A late control of an earlier
/// tick is discarded, never applied to a later tick.
fn admission(
    msg: &ControlMsg,
    tick: u64,
    live: &[bool],
    slots: &[Option<Box<ControlMsg>>],
) -> Admission {
    let id = msg.robot as usize;
    let n = slots.len();
    if msg.kind() == Some(ControlKind::Ready) {
        Admission::Reject(RejectKind::DuplicateReady)
    } else if id < n && !live[id] {
        Admission::Reject(RejectKind::DeadRobot)
    } else if msg.kind() == Some(ControlKind::Control)
        && msg.tick == tick
        && id < n
        && slots[id].is_none()
    {
        Admission::Accept
    } else {
        Admission::Discard
    }
}

/// Only a control message of exactly this tick fills a slot: anything else (a late control
/// of an earlier tick, a duplicate) is counted as discarded, so a late control is never
/// applied to a later tick. A robot without a slot afterwards gets the fallback control.
///
/// While waiting, the agents are checked for exit at least every [`LIVENESS_PERIOD`]: an agent
/// that exited is reaped, marked dead in `session.live`, recorded as a fault (with the time
/// from an injected kill to now) and no longer awaited, and its iceoryx2 resources are
/// removed (dead-node cleanup), so the run goes on without it.
pub fn collect_controls(
    session: &mut Session,
    tick: u64,
    deadline: Instant,
    slots: &mut [Option<Box<ControlMsg>>],
) -> Result<Collected> {
    let n = slots.len();
    slots.fill(None);
    let Session {
        ports,
        agents,
        live,
        fault_log,
        killed_at,
        control_dim,
        ..
    } = session;
    let m = (*control_dim).min(messages::MAX_CONTROL);
    let live = std::cell::RefCell::new(live);
    let ports = ports.as_mut().ok_or_else(|| anyhow!("no ports"))?;
    let got = std::cell::Cell::new(0usize);
    let expected = std::cell::Cell::new(live.borrow().iter().filter(|&&l| l).count());
    let slots = std::cell::RefCell::new(slots);
    let mut discarded = 0;
    let mut died = false;
    let result = ports.collect_checked(
        deadline,
        |msg, rejected| {
            let id = msg.robot as usize;
            let mut slots = slots.borrow_mut();
            let admission = admission(msg, tick, &live.borrow(), &slots);
            if let Admission::Reject(kind) = admission {
                rejected.count(kind);
            } else if admission == Admission::Accept {
                let mut msg = Box::new(msg.clone());
                // Values checked at the boundary: a non-finite or absurd control gets the
                // fallback (the simulator applies it for any non-finite entry).
                let u = &mut msg.control[..m];
                if u.iter().any(|v| !v.is_finite()) {
                    rejected.count(RejectKind::NonFiniteControl);
                } else if u.iter().any(|v| v.abs() > MAX_CONTROL_MAGNITUDE) {
                    rejected.count(RejectKind::ControlOutOfRange);
                    u.fill(f64::NAN);
                }
                slots[id] = Some(msg);
                got.set(got.get() + 1);
            } else {
                discarded += 1;
            }
            got.get() >= expected.get()
        },
        |gone: &[u32]| {
            let mut live = live.borrow_mut();
            let exited = agents.poll().into_iter().map(|(r, st)| (r, format!("agent process exited ({st})")));
            let vanished = gone
                .iter()
                .map(|&r| (r, "agent disconnected (its Zenoh liveliness token is gone: process, host or network)".to_owned()));
            for (robot, what) in exited.chain(vanished) {
                let r = robot as usize;
                if r >= n || !live[r] {
                    continue;
                }
                live[r] = false;
                died = true;
                let latency = killed_at
                    .filter(|&(k, _)| k == robot)
                    .map(|(_, at)| at.elapsed().as_secs_f64() * 1e3);
                let stderr = agents
                    .stderr_path(robot)
                    .map(|p| p.display().to_string())
                    .unwrap_or_default();
                record_fault(
                    fault_log,
                    FaultKind::AgentExited,
                    robot,
                    tick,
                    format!("{what}; brake/hover fallback from now on; its stderr: {stderr}"),
                    latency,
                );
                // A control of this tick that arrived before the exit still counts.
                if slots.borrow()[r].is_none() {
                    expected.set(expected.get().saturating_sub(1));
                }
            }
            Ok(got.get() >= expected.get())
        },
        LIVENESS_PERIOD,
    );
    ports.discarded += discarded;
    if died {
        let cleaned = ports.cleanup_dead_nodes();
        tracing::info!(cleaned, "removed the iceoryx2 resources of dead agents");
    }
    result
}

#[cfg(test)]
mod tests {
    use planner::Dynamics;

    use super::*;

    /// With the compile-time assertion above, the one check that every scenario the format
    /// accepts fits the wire format's arrays.
    #[test]
    fn every_model_fits_the_wire_format() {
        for kind in scenario::ModelKind::ALL {
            let m = kind.model(0.1);
            assert!(
                m.state_dim() <= messages::MAX_STATE && m.control_dim() <= messages::MAX_CONTROL,
                "{}",
                kind.name()
            );
        }
    }

    fn control(robot: u32, tick: u64) -> ControlMsg {
        let mut c = ControlMsg::zeroed();
        c.kind = ControlKind::Control as u32;
        c.robot = robot;
        c.tick = tick;
        c
    }

    /// The rule docs/errors.md promises: only a control of exactly the tick being collected
    /// fills a slot; a late control of an earlier tick (robot 2's control of tick 4 while
    /// tick 5 is collected) is discarded, never applied to tick 5, and so is one of a later
    /// tick.
    #[test]
    fn only_a_control_of_this_tick_fills_a_slot() {
        let live = [true, true, true, false];
        let mut slots: Vec<Option<Box<ControlMsg>>> = vec![None; 4];
        assert_eq!(
            admission(&control(2, 5), 5, &live, &slots),
            Admission::Accept
        );
        assert_eq!(
            admission(&control(2, 4), 5, &live, &slots),
            Admission::Discard
        );
        assert_eq!(
            admission(&control(2, 0), 5, &live, &slots),
            Admission::Discard
        );
        assert_eq!(
            admission(&control(2, 6), 5, &live, &slots),
            Admission::Discard
        );
        // A duplicate of an accepted control, a robot out of range, a dead robot, a ready.
        slots[1] = Some(Box::new(control(1, 5)));
        assert_eq!(
            admission(&control(1, 5), 5, &live, &slots),
            Admission::Discard
        );
        assert_eq!(
            admission(&control(9, 5), 5, &live, &slots),
            Admission::Discard
        );
        assert_eq!(
            admission(&control(3, 5), 5, &live, &slots),
            Admission::Reject(RejectKind::DeadRobot)
        );
        let mut ready = control(0, 5);
        ready.kind = ControlKind::Ready as u32;
        assert_eq!(
            admission(&ready, 5, &live, &slots),
            Admission::Reject(RejectKind::DuplicateReady)
        );
    }
}
