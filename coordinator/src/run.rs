//! `coordinator run`: one lockstep simulation with N agent processes. [`run`] sets up the
//! run directory and the [`Session`], runs the tick loop (`crate::lockstep`: publish,
//! collect, [`crate::sim::Simulator`] step, log) and writes `summary.json`.

use planner::RobotModel;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::progress::Progress;
use anyhow::{Context, Result, anyhow, bail, ensure};
use messages::{PROTOCOL_VERSION, RunId, RunSecret, iceoryx_config, iceoryx_prefix};
use planner::Dynamics;
use runlog::{
    AgentStatus, AgentSummary, ContinuousSummary, EndReason, FORMAT_VERSION, FaultLog, LogHeader,
    LogWriter, Summary, TimingHeader,
    files::{AGENT_LOG_DIR, SCENARIO_FILE, SUMMARY_FILE},
    summary::count_statuses,
};
use scenario::{Overrides, Scenario};

use crate::capacity;
use crate::children::Agents;
use crate::cleanup;
use crate::faults::FaultInjection;
use crate::ipc::CoordinatorPorts;
use crate::lockstep::{SimResult, simulate};
use crate::observer::TickObserver;
use crate::outdir::{self, OutDir};
use crate::session::Session;
use crate::transport::{CoordinatorLink, TransportKind, TransportOptions};

/// Options of one run (the command line of `coordinator run`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunOptions {
    /// The scenario file.
    pub scenario: PathBuf,
    /// Command-line overrides of the scenario.
    pub overrides: Overrides,
    /// Run directory; default a fresh `runs/<name>-<method>-p<p>-s<seed>` (numbered `-2`,
    /// `-3`, ... when that exists).
    pub out: Option<PathBuf>,
    /// No progress line.
    pub quiet: bool,
    /// Agent executable; default: `agent` beside the coordinator's executable.
    pub agent_bin: Option<PathBuf>,
    /// Tick on the wall clock at `dt` ([`crate::realtime`]); not reproducible.
    pub realtime: bool,
    /// Fault injection (`--kill-agent`, `--slow-agent`, `--nan-agent`); none by default.
    pub faults: FaultInjection,
    /// Run into a non-empty `out`, replacing the files a run writes there (others are kept).
    pub force: bool,
    /// The transport (`--transport`, `--listen`, `--remote-agents`, `--startup-timeout`).
    pub transport: TransportOptions,
}

/// The result of a finished run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutcome {
    /// The summary (also written to `summary.json`).
    pub summary: Summary,
    /// The run directory.
    pub out_dir: PathBuf,
    /// Why the run failed although its files are complete (a non-finite true state, no
    /// agent alive): the command line prints it and exits non-zero.
    pub error: Option<String>,
}

impl RunOutcome {
    /// Whether SIGINT/SIGTERM ended the run.
    pub fn interrupted(&self) -> bool {
        self.summary.end_reason == EndReason::Interrupted
    }
}

/// The default run directory of a resolved scenario.
pub fn default_out_dir(s: &Scenario) -> PathBuf {
    PathBuf::from("runs").join(format!(
        "{}-{}-p{}-s{}",
        s.name, s.planning.method, s.planning.players, s.seed
    ))
}

/// The agent executable: `explicit`, else `agent` beside the current executable.
pub fn agent_binary(explicit: Option<&Path>) -> Result<PathBuf> {
    let path = match explicit {
        Some(p) => p.to_path_buf(),
        None => {
            let exe = std::env::current_exe().context("locating the coordinator executable")?;
            exe.parent()
                .map(|d| d.join("agent"))
                .ok_or_else(|| anyhow!("executable has no directory"))?
        }
    };
    ensure!(
        path.is_file(),
        "agent executable not found at {} (build it with `cargo build --release -p agent`, or pass --agent-bin)",
        path.display()
    );
    Ok(path)
}

/// Options that only make sense with Zenoh, and faults that need local agents.
fn validate_transport(t: &TransportOptions, faults: &FaultInjection) -> Result<()> {
    if t.kind != TransportKind::Zenoh {
        ensure!(
            t.listen.is_none() && !t.remote_agents && !t.insecure,
            "--listen, --remote-agents and --insecure need --transport zenoh"
        );
    }
    t.validate_listen().map_err(anyhow::Error::msg)?;
    ensure!(
        !t.remote_agents
            || (faults.kill_agent.is_none()
                && faults.slow_agent.is_none()
                && faults.nan_agent.is_none()),
        "fault injection (--kill-agent, --slow-agent, --nan-agent) needs agents this coordinator starts, not --remote-agents"
    );
    if let Some(d) = t.startup_timeout {
        ensure!(!d.is_zero(), "--startup-timeout must be positive");
    }
    Ok(())
}

/// Claims the run directory ([`crate::outdir`]: a fresh default directory, or `--out`,
/// refused when not empty unless `--force`), creates the agents' log directory and writes
/// the resolved scenario the agents read. The returned [`OutDir`] holds the directory's lock.
fn prepare_out_dir(opts: &RunOptions, scenario: &Scenario) -> Result<OutDir> {
    let out = outdir::claim(opts.out.as_deref(), &default_out_dir(scenario), opts.force)?;
    let out_dir = &out.path;
    let agent_logs = out_dir.join(AGENT_LOG_DIR);
    runlog::output::ensure_dir(&agent_logs)
        .with_context(|| format!("creating {}", agent_logs.display()))?;
    let scenario_file = out_dir.join(SCENARIO_FILE);
    let resolved = format!(
        "# Resolved by `coordinator run` from {} (overrides applied, goals drawn).\n# The agents of the run read this file.\n{}",
        opts.scenario.display(),
        scenario.to_toml()?
    );
    runlog::output::write_regular(&scenario_file, resolved)
        .with_context(|| format!("writing {}", scenario_file.display()))?;
    Ok(out)
}

fn progress_bar(quiet: bool, sc: &Scenario) -> Progress {
    let progress = Progress::new(
        quiet,
        sc.sim.max_ticks,
        "ticks",
        format!(
            "{} ({} robots, {})",
            sc.name,
            sc.n_robots(),
            sc.planning.method
        ),
        "{prefix} tick {pos}/{len} [{elapsed_precise}] {msg}",
    );
    progress.update(0, "starting agents");
    progress
}

/// Agents this coordinator does not spawn, for [`run_in_process`]: reached through `link`
/// (any [`CoordinatorLink`]) and started by `start` once the run directory, the log and
/// the ports exist. Made for tests that run the whole tick protocol in one process (the
/// agents on threads over `localgames-tests`' in-process link): the provenance checks, the
/// handshake, the deadlines and the fault handling are the ones agent processes get.
pub struct InProcessAgents<'a> {
    /// The link the agents are reached through.
    pub link: Box<dyn CoordinatorLink>,
    /// Starts the agents; each must then report ready over `link` within the startup
    /// timeout.
    pub start: StartAgents<'a>,
}

/// Starts the agents of a run given what they are told ([`InProcessAgents::start`]).
pub type StartAgents<'a> = Box<dyn FnOnce(&AgentLaunch<'_>) -> Result<()> + 'a>;

/// What the agents of a run are told when they start (a spawned agent gets it on its
/// command line and its stdin).
#[derive(Debug, Clone, Copy)]
pub struct AgentLaunch<'a> {
    /// The run id.
    pub run_id: &'a RunId,
    /// The resolved scenario the agents read (`<run dir>/scenario.toml`).
    pub scenario_file: &'a Path,
    /// The run's secret.
    pub secret: RunSecret,
    /// The id of the tick publisher the agents accept tick states from.
    pub tick_publisher: u128,
}

/// Runs one scenario end to end (see the crate documentation).
pub fn run(opts: &RunOptions) -> Result<RunOutcome> {
    run_with(opts, None, None)
}

/// [`run`] with an observer that sees every record as it is logged (a live viewer; see
/// [`TickObserver`]); the run and its files are the same as without it.
pub fn run_observed(opts: &RunOptions, observer: &mut dyn TickObserver) -> Result<RunOutcome> {
    run_with(opts, None, Some(observer))
}

/// Runs one scenario end to end with agents this coordinator does not spawn (see
/// [`InProcessAgents`]); `opts.transport` and `opts.agent_bin` are not used.
pub fn run_in_process(opts: &RunOptions, agents: InProcessAgents<'_>) -> Result<RunOutcome> {
    run_with(opts, Some(agents), None)
}

fn run_with(
    opts: &RunOptions,
    in_process: Option<InProcessAgents<'_>>,
    mut observer: Option<&mut dyn TickObserver>,
) -> Result<RunOutcome> {
    let mut opts = opts.clone();
    opts.transport
        .per_run_port()
        .context("choosing the run's Zenoh port")?;
    let opts = &opts;
    let wall = Instant::now();
    crate::signals::install().context("installing the signal handlers")?;
    let mut scenario = Scenario::load(&opts.scenario)?;
    scenario.apply(&opts.overrides)?;
    if in_process.is_none() {
        // Before the scenario is resolved (a huge grid takes long to place) and before
        // anything is claimed or spawned. Agents on other hosts need no processes here;
        // every agent of a shared-memory run maps its segments.
        let local = if opts.transport.remote_agents {
            0
        } else {
            scenario.n_robots()
        };
        let shm = opts.transport.kind == TransportKind::Shm;
        capacity::check(local, shm, Path::new(cleanup::SHM_DIR))?;
    }
    let scenario = scenario.resolve();
    let n = scenario.n_robots();
    // Agents started by the caller need no executable.
    let agent_bin = match in_process {
        None => Some(agent_binary(opts.agent_bin.as_deref())?),
        Some(_) => None,
    };
    opts.faults.validate(n)?;
    validate_transport(&opts.transport, &opts.faults)?;
    let run_id = RunId::generate()?;
    let secret = RunSecret::generate()?;
    let (link, start) = match in_process {
        Some(a) => (Some(a.link), Some(a.start)),
        None => (None, None),
    };
    // The transport first: a run that cannot open it (a Zenoh port in use) leaves no run
    // directory behind to block a retry with the same --out.
    let mut session = open_session(opts, &scenario, &run_id, secret, link)?;
    let claimed = prepare_out_dir(opts, &scenario)?;
    let out_dir = claimed.path.clone();
    let (mut writer, header) = create_log(&out_dir, &scenario, &run_id)?;
    if let Some(o) = observer.as_deref_mut() {
        o.start(&header);
    }
    let scenario_file = out_dir.join(SCENARIO_FILE);
    match (start, agent_bin) {
        (Some(start), _) => {
            start(&AgentLaunch {
                run_id: &run_id,
                scenario_file: &scenario_file,
                secret,
                tick_publisher: session.ports()?.tick_publisher_id(),
            })?;
            session.wait_ready()?;
        }
        (None, Some(bin)) => session.start_agents(
            &run_id,
            &bin,
            &scenario_file,
            &out_dir.join(AGENT_LOG_DIR),
            &secret,
        )?,
        (None, None) => bail!("no agent executable and no in-process agents"),
    }
    let progress = progress_bar(opts.quiet, &scenario);
    let sim = simulate(
        &scenario,
        &mut session,
        &mut writer,
        &progress,
        opts.realtime,
        observer,
    )?;
    progress.finish();
    finish_run(&scenario, sim, session, &run_id, wall, out_dir)
}

/// The run's [`Session`] with its ports: over `link` when given (agents this coordinator
/// does not spawn, no iceoryx2 files), else over the transport of `opts`.
fn open_session(
    opts: &RunOptions,
    scenario: &Scenario,
    run_id: &RunId,
    secret: RunSecret,
    link: Option<Box<dyn CoordinatorLink>>,
) -> Result<Session> {
    let n = scenario.n_robots();
    let cfg = iceoryx_config(run_id)?;
    if link.is_none() {
        let stale = cleanup::remove_stale_runs(&cleanup::root_path(&cfg));
        if !stale.is_empty() {
            tracing::info!(?stale, "removed the iceoryx2 files of dead earlier runs");
        }
    }
    let mut session = Session {
        ports: None,
        agents: Agents::new(),
        prefix: iceoryx_prefix(run_id),
        root: cleanup::root_path(&cfg),
        last_tick: 0,
        faults: opts.faults.clone(),
        live: vec![true; n],
        control_dim: scenario.control_dim(),
        fault_log: FaultLog::default(),
        killed_at: None,
        transport: opts.transport.clone(),
        agent_tls: Vec::new(),
    };
    session.ports = Some(match (link, opts.transport.kind) {
        (Some(link), _) => CoordinatorPorts::over(link, n, secret),
        (None, TransportKind::Shm) => CoordinatorPorts::create(run_id, &cfg, n, secret)?,
        (None, TransportKind::Zenoh) => {
            let link = open_zenoh(opts, run_id, secret, n, &mut session.agent_tls)?;
            CoordinatorPorts::over(Box::new(link), n, secret)
        }
    });
    Ok(session)
}

/// The Zenoh router of the run: its keys and, unless `--insecure`, the run's certificates
/// (the agents' identities go into `agent_tls`).
fn open_zenoh(
    opts: &RunOptions,
    run_id: &RunId,
    secret: RunSecret,
    n: usize,
    agent_tls: &mut Vec<messages::auth::TlsIdentity>,
) -> Result<crate::zenoh::ZenohLink> {
    let listen = opts.transport.listen();
    let tls = if opts.transport.insecure {
        tracing::warn!(
            listen,
            "--insecure: plain TCP; anyone who can reach {listen} reads every state, plan and control and can connect (messages stay authenticated)"
        );
        None
    } else {
        let pki =
            crate::pki::RunPki::create(run_id, n).context("creating the run's certificates")?;
        *agent_tls = pki.agents;
        Some(pki.coordinator)
    };
    let security = crate::zenoh::LinkSecurity {
        secret,
        keys: messages::auth::RunKeys::new(&secret, run_id, n),
        tls,
    };
    let link = crate::zenoh::ZenohLink::create(run_id, listen, n, security)?;
    tracing::info!(listen, zid = %link.zid(), "Zenoh router open");
    Ok(link)
}

/// Creates `log.bin` and `timings.bin` with their headers; also returns the log's header.
fn create_log(
    out_dir: &Path,
    scenario: &Scenario,
    run_id: &RunId,
) -> Result<(LogWriter, LogHeader)> {
    let model = scenario.model();
    let n = scenario.n_robots();
    let header = LogHeader {
        format_version: FORMAT_VERSION,
        protocol_version: PROTOCOL_VERSION,
        scenario_toml: scenario.to_toml()?,
        n_robots: n,
        state_dim: model.state_dim(),
        control_dim: model.control_dim(),
        pos_dim: model.pos_dim(),
        dt: scenario.dynamics.dt,
    };
    let timing_header = TimingHeader {
        format_version: FORMAT_VERSION,
        n_robots: n,
        run_id: run_id.to_string(),
    };
    let writer = LogWriter::create(out_dir, &header, &timing_header)?;
    Ok((writer, header))
}

/// After the tick loop: the message counters, the teardown of the session (stop, reap,
/// clean up) and `summary.json`.
fn finish_run(
    scenario: &Scenario,
    sim: SimResult,
    mut session: Session,
    run_id: &RunId,
    wall: Instant,
    out_dir: PathBuf,
) -> Result<RunOutcome> {
    let discarded = session.ports.as_ref().map_or(0, |p| p.discarded);
    let rejected = session
        .ports
        .as_ref()
        .map(|p| {
            let mut counts = p.rejected.to_counts();
            let by_agents: u64 = p.agent_rejected.iter().map(|&c| u64::from(c)).sum();
            if by_agents > 0 {
                counts.insert(runlog::RejectKind::ByAgents, by_agents);
            }
            counts
        })
        .unwrap_or_default();
    let killed = session.close();
    report_killed(&killed, &sim.statuses);
    let fault_log = std::mem::take(&mut session.fault_log);
    drop(session);

    let mut summary = summarize(scenario, &sim, fault_log, discarded, run_id, wall);
    summary.rejected_messages = rejected;
    let json = serde_json::to_string_pretty(&summary).context("encoding summary.json")?;
    let summary_path = out_dir.join(SUMMARY_FILE);
    runlog::output::write_regular(&summary_path, json + "\n")
        .with_context(|| format!("writing {}", summary_path.display()))?;
    Ok(RunOutcome {
        summary,
        out_dir,
        error: sim.error,
    })
}

/// Says why agents had to be killed at the end (see [`killed_messages`]).
fn report_killed(killed: &[u32], statuses: &[Vec<AgentStatus>]) {
    for m in killed_messages(killed, statuses) {
        tracing::warn!("{m}");
    }
}

/// The warnings about agents killed at the end of a run. An agent reads the stop command
/// between ticks only, so one whose control of the last tick missed the deadline is usually
/// still solving that tick (the full game of many robots takes seconds): it is killed after
/// [`crate::session::stop_grace`], which is expected, not a hang; any other killed agent did
/// not react to the stop command.
pub fn killed_messages(killed: &[u32], statuses: &[Vec<AgentStatus>]) -> Vec<String> {
    let busy = |r: &u32| {
        statuses
            .get(*r as usize)
            .and_then(|s| s.last())
            .is_some_and(|&s| s == AgentStatus::Missed)
    };
    let (late, hung): (Vec<u32>, Vec<u32>) = killed.iter().partition(|r| busy(r));
    let grace = crate::session::stop_grace(statuses.len()).as_secs_f64();
    let mut out = Vec::new();
    if !late.is_empty() {
        out.push(format!(
            "agents {late:?} were still computing a control past the last tick's deadline when \
             the run ended; stopped (killed after the {grace} s grace), their late controls \
             were not applied"
        ));
    }
    if !hung.is_empty() {
        out.push(format!(
            "agents {hung:?} did not exit within {grace} s of the stop command and were killed"
        ));
    }
    out
}

fn summarize(
    scenario: &Scenario,
    sim: &SimResult,
    fault_log: FaultLog,
    discarded: u64,
    run_id: &RunId,
    wall: Instant,
) -> Summary {
    let n = scenario.n_robots();
    Summary {
        scenario: scenario.name.clone(),
        method: scenario.planning.method,
        players: scenario.planning.players,
        seed: scenario.seed,
        robots: n,
        ticks: sim.ticks,
        simulated_time_s: sim.ticks as f64 * scenario.dynamics.dt,
        end_reason: sim.reason,
        goals_reached: sim.reached.iter().filter(|&&r| r).count(),
        all_reached: sim.reached.iter().all(|&r| r),
        collisions: sim.safety.collision_pairs.len(),
        collision_pairs: sim
            .safety
            .collision_pairs
            .iter()
            .map(|&(a, b)| [a, b])
            .collect(),
        collision_ticks: sim.safety.collision_ticks,
        collision_radius: scenario.sim.collision_radius,
        min_distance: sim.safety.min_distance,
        min_distance_pair: [sim.safety.min_pair.0, sim.safety.min_pair.1],
        min_distance_tick: sim.safety.min_tick,
        repulsion_radius: scenario.cost.radius,
        min_distance_normalized: sim.safety.min_distance / scenario.cost.radius,
        statuses: count_statuses(sim.statuses.iter().flatten().copied()),
        discarded_messages: discarded,
        rejected_messages: Default::default(),
        latency: sim.latency_all.stats(),
        tick_round_trip: sim.round_trip.stats(),
        agents: (0..n)
            .map(|i| AgentSummary {
                robot: i as u32,
                reached: sim.reached[i],
                first_reached_tick: sim.first_reached[i],
                latency: sim.latency_agent[i].stats(),
                statuses: count_statuses(sim.statuses[i].iter().copied()),
                longest_stuck_s: sim.stuck.longest_s[i],
            })
            .collect(),
        wall_time_s: wall.elapsed().as_secs_f64(),
        run_id: run_id.to_string(),
        kept_realtime: sim.realtime.as_ref().map(|r| r.kept_realtime),
        realtime: sim.realtime.clone(),
        fault_counts: fault_log.counts,
        faults: fault_log.records,
        continuous: Some(ContinuousSummary {
            method: if scenario.model().quadratic_within_tick() {
                "exact".into()
            } else {
                "sampled".into()
            },
            min_distance: sim.continuous.min_distance,
            min_distance_normalized: sim.continuous.min_distance / scenario.cost.radius,
            min_distance_pair: [sim.continuous.min_pair.0, sim.continuous.min_pair.1],
            min_distance_tick: sim.continuous.min_tick,
            min_distance_time_s: sim.continuous.min_time_s,
            collisions: sim.continuous.collision_pairs.len(),
            collision_pairs: sim
                .continuous
                .collision_pairs
                .iter()
                .map(|&(a, b)| [a, b])
                .collect(),
        }),
        clipped_controls: sim.clipped,
        filter: scenario.filter_on().then_some(sim.filter),
        compute_cpu: sim.compute_cpu.stats(),
        comms: sim.comms.as_ref().map(|c| c.summary(scenario)),
        obstacles: sim.obstacles.as_ref().map(|o| o.summary()),
        stuck: Some(sim.stuck.summary()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn killed_agents_are_explained() {
        let conv = AgentStatus::Converged;
        let statuses = vec![
            vec![conv, AgentStatus::Missed],
            vec![conv, conv],
            vec![AgentStatus::Missed, conv],
        ];
        assert!(killed_messages(&[], &statuses).is_empty());
        let m = killed_messages(&[0], &statuses);
        assert_eq!(m.len(), 1);
        assert!(
            m[0].contains(
                "agents [0] were still computing a control past the last tick's deadline"
            ),
            "{m:?}"
        );
        let m = killed_messages(&[0, 1, 2], &statuses);
        assert_eq!(m.len(), 2);
        assert!(
            m[1].contains("agents [1, 2] did not exit within 3 s"),
            "{m:?}"
        );
        // 30 ms per agent beyond 100 agents.
        let many = vec![vec![conv]; 256];
        let m = killed_messages(&[5], &many);
        assert!(m[0].contains("within 7.68 s"), "{m:?}");
    }
}
