//! `coordinator run`: one lockstep simulation with N agent processes.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail, ensure};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use messages::{
    ControlKind, ControlMsg, MAX_CONTROL, MAX_HORIZON, MAX_ROBOTS, MAX_STATE, PROTOCOL_VERSION,
    RunId, TickState, iceoryx_config, iceoryx_prefix,
};
use planner::{Dynamics, Model};
use scenario::{Overrides, Scenario};

use crate::children::Agents;
use crate::cleanup;
use crate::faults::{FaultInjection, FaultKind, FaultLog, LIVENESS_PERIOD};
use crate::ipc::{Collected, CoordinatorPorts};
use crate::log::{
    AgentRecord, AgentStatus, AgentTiming, EndReason, EndRecord, FORMAT_VERSION, LogHeader,
    LogWriter, TickRecord, TimingHeader, TimingRecord,
};
use crate::metrics::{AgentSummary, Latency, SafetyMetrics, Summary, count_statuses};

/// How long all agents together may take to start and report ready.
pub const STARTUP_TIMEOUT: Duration = Duration::from_secs(60);
/// How long agents get to exit after the stop command before they are killed.
pub const STOP_GRACE: Duration = Duration::from_secs(3);
/// Name of the resolved scenario inside the run directory.
pub const SCENARIO_FILE: &str = "scenario.toml";
/// Name of the summary inside the run directory.
pub const SUMMARY_FILE: &str = "summary.json";
/// Directory of the agents' stderr logs inside the run directory.
pub const AGENT_LOG_DIR: &str = "agents";

/// Options of one run (the command line of `coordinator run`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunOptions {
    /// The scenario file.
    pub scenario: PathBuf,
    /// Command-line overrides of the scenario.
    pub overrides: Overrides,
    /// Run directory; default `runs/<name>-<method>-p<p>-s<seed>`.
    pub out: Option<PathBuf>,
    /// No progress line.
    pub quiet: bool,
    /// Agent executable; default: `agent` beside the coordinator's executable.
    pub agent_bin: Option<PathBuf>,
    /// Tick on the wall clock at `dt` ([`crate::profile::realtime`]); not reproducible.
    pub realtime: bool,
    /// Fault injection (`--kill-agent`, `--slow-agent`, `--nan-agent`); none by default.
    pub faults: FaultInjection,
}

/// The result of a finished run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutcome {
    /// The summary (also written to `summary.json`).
    pub summary: Summary,
    /// The run directory.
    pub out_dir: PathBuf,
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

/// Everything that must be torn down in order on every exit path: stop the agents, reap
/// them (killing stragglers), clean dead nodes, drop the ports, remove the run's files.
struct Session {
    ports: Option<CoordinatorPorts>,
    agents: Agents,
    prefix: String,
    root: PathBuf,
    last_tick: u64,
    /// Injected faults of this run.
    faults: FaultInjection,
    /// `live[i]`: robot `i`'s agent process is still running.
    live: Vec<bool>,
    /// The faults noticed so far.
    fault_log: FaultLog,
    /// When the injected kill was sent (to measure its detection latency).
    killed_at: Option<(u32, Instant)>,
}

impl Session {
    /// Idempotent teardown; returns the robots that had to be killed.
    fn close(&mut self) -> Vec<u32> {
        if let Some(p) = &self.ports
            && let Err(e) = p.publish_stop(self.last_tick)
        {
            tracing::warn!(error = %e, "cannot publish the stop command");
        }
        let killed = self.agents.shutdown(STOP_GRACE);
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

    fn ports(&mut self) -> Result<&mut CoordinatorPorts> {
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

/// What the tick loop produced.
struct SimResult {
    ticks: u64,
    reason: EndReason,
    safety: SafetyMetrics,
    reached: Vec<bool>,
    first_reached: Vec<Option<u64>>,
    statuses: Vec<Vec<AgentStatus>>,
    latency_all: Latency,
    latency_agent: Vec<Latency>,
    round_trip: Latency,
    realtime: Option<crate::profile::RealtimeSummary>,
}

fn integrate(model: &Model, substeps: u32, x: &mut [f64], u: &[f64], scratch: &mut [f64]) {
    for _ in 0..substeps {
        model.step(x, u, scratch);
        x.copy_from_slice(scratch);
    }
}

/// Runs one scenario end to end (see the crate documentation).
pub fn run(opts: &RunOptions) -> Result<RunOutcome> {
    let wall = Instant::now();
    let mut scenario = Scenario::load(&opts.scenario)?;
    scenario.apply(&opts.overrides)?;
    let scenario = scenario.resolve();
    let n = scenario.n_robots();
    let (nx, m, pd) = (
        scenario.state_dim(),
        scenario.control_dim(),
        scenario.pos_dim(),
    );
    ensure!(
        n <= MAX_ROBOTS
            && nx <= MAX_STATE
            && m <= MAX_CONTROL
            && scenario.planning.horizon <= MAX_HORIZON,
        "scenario exceeds the wire limits"
    );
    let agent_bin = agent_binary(opts.agent_bin.as_deref())?;
    opts.faults.validate(n)?;

    // Run directory.
    let out_dir = opts
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&scenario));
    std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let out_dir = std::path::absolute(&out_dir).context("absolute run directory")?;
    let agent_logs = out_dir.join(AGENT_LOG_DIR);
    if agent_logs.exists() {
        std::fs::remove_dir_all(&agent_logs)
            .with_context(|| format!("clearing {}", agent_logs.display()))?;
    }
    std::fs::create_dir_all(&agent_logs)
        .with_context(|| format!("creating {}", agent_logs.display()))?;
    let scenario_file = out_dir.join(SCENARIO_FILE);
    let resolved = format!(
        "# Resolved by `coordinator run` from {} (overrides applied, goals drawn).\n# The agents of the run read this file.\n{}",
        opts.scenario.display(),
        scenario.to_toml()?
    );
    std::fs::write(&scenario_file, resolved)
        .with_context(|| format!("writing {}", scenario_file.display()))?;

    let run_id = RunId::generate();
    let cfg = iceoryx_config(&run_id)?;
    let stale = cleanup::remove_stale_runs(&cleanup::root_path(&cfg));
    if !stale.is_empty() {
        tracing::info!(?stale, "removed the iceoryx2 files of dead earlier runs");
    }
    let mut session = Session {
        ports: None,
        agents: Agents::new(),
        prefix: iceoryx_prefix(&run_id),
        root: cleanup::root_path(&cfg),
        last_tick: 0,
        faults: opts.faults.clone(),
        live: vec![true; n],
        fault_log: FaultLog::default(),
        killed_at: None,
    };
    session.ports = Some(CoordinatorPorts::create(&run_id, &cfg, n)?);

    let header = LogHeader {
        format_version: FORMAT_VERSION,
        protocol_version: PROTOCOL_VERSION,
        scenario_toml: scenario.to_toml()?,
        n_robots: n,
        state_dim: nx,
        control_dim: m,
        pos_dim: pd,
        dt: scenario.dynamics.dt,
    };
    let timing_header = TimingHeader {
        format_version: FORMAT_VERSION,
        n_robots: n,
        run_id: run_id.to_string(),
    };
    let mut writer = LogWriter::create(&out_dir, &header, &timing_header)?;

    // Spawn the agents and wait until all of them are ready.
    let parent = std::process::id().to_string();
    for robot in 0..n as u32 {
        let args: Vec<OsString> = vec![
            "--run-id".into(),
            run_id.as_str().into(),
            "--robot".into(),
            robot.to_string().into(),
            "--scenario".into(),
            scenario_file.clone().into(),
            "--protocol".into(),
            PROTOCOL_VERSION.to_string().into(),
            "--parent-pid".into(),
            parent.clone().into(),
        ]
        .into_iter()
        .chain(opts.faults.agent_args(robot))
        .collect();
        let stderr = agent_logs.join(format!("agent-{robot:03}.log"));
        session.agents.spawn(robot, &agent_bin, &args, &stderr)?;
    }
    let progress = if opts.quiet {
        ProgressBar::hidden()
    } else {
        let bar = ProgressBar::with_draw_target(
            Some(scenario.sim.max_ticks),
            ProgressDrawTarget::stderr(),
        );
        if let Ok(style) =
            ProgressStyle::with_template("{prefix} tick {pos}/{len} [{elapsed_precise}] {msg}")
        {
            bar.set_style(style);
        }
        bar.set_prefix(format!(
            "{} ({} robots, {})",
            scenario.name, n, scenario.planning.method
        ));
        bar.set_message("starting agents");
        bar
    };

    let ready = {
        let Session { ports, agents, .. } = &mut session;
        let ports = ports.as_mut().ok_or_else(|| anyhow!("no ports"))?;
        ports.wait_ready(Instant::now() + STARTUP_TIMEOUT, || {
            if let Some((robot, status)) = agents.poll().into_iter().next() {
                return Err(agent_died(agents, robot, status, "during startup"));
            }
            Ok(())
        })?
    };
    match ready {
        Collected::Complete => {}
        Collected::Deadline => bail!(
            "not all {n} agents reported ready within {} s",
            STARTUP_TIMEOUT.as_secs()
        ),
        Collected::Interrupted => bail!("interrupted during startup"),
    }
    let counts = session.ports()?.port_counts();
    if counts != (n, n, n, n) {
        tracing::warn!(?counts, "unexpected port counts after startup");
    }

    let sim = simulate(
        &scenario,
        &mut session,
        &mut writer,
        &progress,
        opts.realtime,
    )?;
    progress.finish_and_clear();
    let discarded = session.ports.as_ref().map_or(0, |p| p.discarded);
    let killed = session.close();
    if !killed.is_empty() {
        tracing::warn!(
            ?killed,
            "agents did not exit after the stop command and were killed"
        );
    }
    let fault_log = std::mem::take(&mut session.fault_log);
    drop(session);

    let all_statuses = count_statuses(sim.statuses.iter().flatten().copied());
    let summary = Summary {
        scenario: scenario.name.clone(),
        method: scenario.planning.method.to_string(),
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
        statuses: all_statuses,
        discarded_messages: discarded,
        latency: sim.latency_all.stats(),
        tick_round_trip: sim.round_trip.stats(),
        agents: (0..n)
            .map(|i| AgentSummary {
                robot: i as u32,
                reached: sim.reached[i],
                first_reached_tick: sim.first_reached[i],
                latency: sim.latency_agent[i].stats(),
                statuses: count_statuses(sim.statuses[i].iter().copied()),
            })
            .collect(),
        wall_time_s: wall.elapsed().as_secs_f64(),
        run_id: run_id.to_string(),
        kept_realtime: sim.realtime.as_ref().map(|r| r.kept_realtime),
        realtime: sim.realtime,
        fault_counts: fault_log.counts,
        faults: fault_log.records,
    };
    let json = serde_json::to_string_pretty(&summary).context("encoding summary.json")?;
    let summary_path = out_dir.join(SUMMARY_FILE);
    std::fs::write(&summary_path, json + "\n")
        .with_context(|| format!("writing {}", summary_path.display()))?;
    Ok(RunOutcome { summary, out_dir })
}

/// The per-tick deadline of the tick loop: collects the controls of tick `tick` into
/// `slots` (cleared first) until every live agent's control is in or `deadline` passes
/// (lockstep: publish time + `sim.deadline_ms`; `--realtime` passes its own deadline).
/// Only a control message of exactly this tick fills a slot: anything else (a late control
/// of an earlier tick, a duplicate) is counted as discarded, so a late control is never
/// applied to a later tick. A robot without a slot afterwards gets the fallback control.
///
/// While waiting, the agents are checked for exit at least every [`LIVENESS_PERIOD`]: an agent
/// that exited is reaped, marked dead in `session.live`, recorded as a fault (with the time
/// from an injected kill to now) and no longer awaited, and its iceoryx2 resources are
/// removed (dead-node cleanup), so the run goes on without it.
fn collect_controls(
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
        ..
    } = session;
    let ports = ports.as_mut().ok_or_else(|| anyhow!("no ports"))?;
    let got = std::cell::Cell::new(0usize);
    let expected = std::cell::Cell::new(live.iter().filter(|&&l| l).count());
    let slots = std::cell::RefCell::new(slots);
    let mut discarded = 0;
    let mut died = false;
    let result = ports.collect_checked(
        deadline,
        |msg| {
            let id = msg.robot as usize;
            let mut slots = slots.borrow_mut();
            if msg.kind() == Some(ControlKind::Control)
                && msg.tick == tick
                && id < n
                && slots[id].is_none()
            {
                slots[id] = Some(Box::new(*msg));
                got.set(got.get() + 1);
            } else {
                discarded += 1;
            }
            got.get() >= expected.get()
        },
        || {
            for (robot, status) in agents.poll() {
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
                fault_log.push(
                    FaultKind::AgentExited,
                    robot,
                    tick,
                    format!("agent process exited ({status}); brake/hover fallback from now on; its stderr: {stderr}"),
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

/// The lockstep tick loop.
fn simulate(
    sc: &Scenario,
    session: &mut Session,
    writer: &mut LogWriter,
    progress: &ProgressBar,
    realtime: bool,
) -> Result<SimResult> {
    let n = sc.n_robots();
    let (nx, m, pd) = (sc.state_dim(), sc.control_dim(), sc.pos_dim());
    let plan_model = sc.model();
    let true_model = sc.substep_model();
    let substeps = sc.dynamics.substeps;
    let deadline = Duration::from_millis(sc.sim.deadline_ms);
    let goals: Vec<Vec<f64>> = (0..n).map(|i| sc.goal_state(i)).collect();

    let mut states: Vec<f64> = (0..n).flat_map(|i| sc.start_state(i)).collect();
    let mut controls = vec![0.0; n * m];
    let mut reported = vec![false; n];
    let mut scratch = vec![0.0; nx];
    let mut safety = SafetyMetrics::new(nx, pd, sc.sim.collision_radius);
    safety.observe(0, &states);
    let mut reached = vec![false; n];
    let mut first_reached: Vec<Option<u64>> = vec![None; n];
    let mut statuses: Vec<Vec<AgentStatus>> = vec![Vec::new(); n];
    let mut latency_all = Latency::default();
    let mut latency_agent = vec![Latency::default(); n];
    let mut round_trip = Latency::default();
    let mut ts = Box::new(TickState::zeroed());
    let mut slots: Vec<Option<Box<ControlMsg>>> = vec![None; n];
    let mut tick: u64 = 0;
    let mut clock = realtime.then(|| crate::profile::RealtimeClock::new(sc.dynamics.dt, deadline));

    let update_reached =
        |tick: u64, states: &[f64], reached: &mut [bool], first: &mut [Option<u64>]| {
            for i in 0..n {
                reached[i] = sc.at_goal(&states[i * nx..(i + 1) * nx], &goals[i]);
                if reached[i] && first[i].is_none() {
                    first[i] = Some(tick);
                }
            }
        };

    let reason = loop {
        update_reached(tick, &states, &mut reached, &mut first_reached);
        if reached.iter().all(|&r| r) {
            break EndReason::AllReached;
        }
        if tick >= sc.sim.max_ticks {
            break EndReason::MaxTicks;
        }

        // Publish the true states of tick k.
        ts.tick = tick;
        ts.n_robots = n as u32;
        ts.state_dim = nx as u32;
        ts.control_dim = m as u32;
        for j in 0..n {
            ts.states[j][..nx].copy_from_slice(&states[j * nx..(j + 1) * nx]);
            ts.last_controls[j][..m].copy_from_slice(&controls[j * m..(j + 1) * m]);
            ts.reported[j] = u8::from(reported[j]);
        }
        session.last_tick = tick;
        // Realtime: publish at the tick's wall-clock boundary, collect until
        // min(dt, deadline) after it.
        let (boundary, start_lag_ns) = match &mut clock {
            Some(c) => {
                let (b, lag) = c.wait_for_tick(tick);
                (Some(b), lag)
            }
            None => (None, 0),
        };
        let published_at_ns = messages::clock::monotonic_ns();
        let sent = Instant::now();
        let tick_deadline = match (&clock, boundary) {
            (Some(c), Some(b)) => c.deadline(b, sent + deadline),
            _ => sent + deadline,
        };
        if let Some(robot) = session.faults.kill_agent
            && tick == session.faults.at_tick
            && session.agents.kill_robot(robot)
        {
            tracing::warn!(robot, tick, "fault injection: SIGKILL sent to the agent");
            session.killed_at = Some((robot, Instant::now()));
        }
        let reached_subs = session.ports()?.publish_tick(&ts)?;
        if reached_subs < n {
            tracing::warn!(
                tick,
                reached_subs,
                "tick state reached fewer agents than expected"
            );
        }

        // Collect the controls of tick k; anything of another tick is discarded.
        let collected = collect_controls(session, tick, tick_deadline, &mut slots)?;
        let rt = u64::try_from(sent.elapsed().as_nanos()).unwrap_or(u64::MAX);
        round_trip.record(rt);
        let interrupted = collected == Collected::Interrupted;
        if collected == Collected::Deadline {
            let missing: Vec<usize> = (0..n).filter(|&i| slots[i].is_none()).collect();
            tracing::warn!(
                tick,
                ?missing,
                "deadline passed; fallback controls for the missing robots"
            );
        }
        if interrupted {
            break EndReason::Interrupted;
        }

        // Apply: the agent's control if it arrived and is finite, the fallback otherwise.
        let mut agent_records = Vec::with_capacity(n);
        let mut timing = TimingRecord {
            tick,
            round_trip_ns: rt,
            published_at_ns,
            start_lag_ns,
            agents: Vec::with_capacity(n),
        };
        for i in 0..n {
            let x = &states[i * nx..(i + 1) * nx];
            let u = &mut controls[i * m..(i + 1) * m];
            let rec = match &slots[i] {
                Some(msg) if msg.control[..m].iter().all(|v| v.is_finite()) => {
                    u.copy_from_slice(&msg.control[..m]);
                    latency_all.record(msg.latency_ns);
                    latency_agent[i].record(msg.latency_ns);
                    timing.agents.push(Some(AgentTiming::from(&**msg)));
                    AgentRecord {
                        status: msg
                            .status()
                            .map_or(AgentStatus::Fallback, AgentStatus::from_wire),
                        iterations: msg.iterations,
                        residual: msg.residual,
                        selected: msg.selected_ids().to_vec(),
                        scores: msg.selected_scores().to_vec(),
                        candidates: msg.n_candidates,
                        warm_started: msg.n_warm_started,
                    }
                }
                other => {
                    plan_model.fallback_control(x, u);
                    timing
                        .agents
                        .push(other.as_ref().map(|msg| AgentTiming::from(&**msg)));
                    let status = if other.is_some() {
                        AgentStatus::Fallback
                    } else if session.live[i] {
                        session.fault_log.push(
                            FaultKind::DeadlineMissed,
                            i as u32,
                            tick,
                            format!(
                                "no control within the {} ms deadline; fallback control applied",
                                sc.sim.deadline_ms
                            ),
                            Some(tick_deadline.saturating_duration_since(sent).as_secs_f64() * 1e3),
                        );
                        AgentStatus::Missed
                    } else {
                        AgentStatus::Dead
                    };
                    AgentRecord {
                        status,
                        iterations: 0,
                        residual: f64::NAN,
                        selected: Vec::new(),
                        scores: Vec::new(),
                        candidates: 0,
                        warm_started: 0,
                    }
                }
            };
            if matches!(rec.status, AgentStatus::ShiftedPlan | AgentStatus::Fallback) {
                session.fault_log.push(
                    FaultKind::SolverFallback,
                    i as u32,
                    tick,
                    format!("solve rejected by the agent: {}", rec.status.name()),
                    None,
                );
            }
            reported[i] = slots[i].is_some();
            statuses[i].push(rec.status);
            agent_records.push(rec);
        }
        writer.tick(
            &TickRecord {
                tick,
                states: states.clone(),
                controls: controls.clone(),
                agents: agent_records,
            },
            &timing,
        )?;

        // Integrate the true dynamics over the tick.
        for i in 0..n {
            integrate(
                &true_model,
                substeps,
                &mut states[i * nx..(i + 1) * nx],
                &controls[i * m..(i + 1) * m],
                &mut scratch,
            );
        }
        if let (Some(c), Some(b)) = (&mut clock, boundary) {
            c.end_tick(b, slots.iter().filter(|s| s.is_none()).count() as u64);
        }
        tick += 1;
        safety.observe(tick, &states);
        progress.set_position(tick);
        progress.set_message(format!(
            "{} at goal, min d/R {:.2}",
            reached.iter().filter(|&&r| r).count(),
            safety.min_distance / sc.cost.radius
        ));
    };
    if reason != EndReason::AllReached {
        update_reached(tick, &states, &mut reached, &mut first_reached);
    }
    writer.end(&EndRecord {
        ticks: tick,
        final_states: states.clone(),
        reached: reached.clone(),
        first_reached: first_reached.clone(),
        reason,
    })?;
    Ok(SimResult {
        ticks: tick,
        reason,
        safety,
        reached,
        first_reached,
        statuses,
        latency_all,
        latency_agent,
        round_trip,
        realtime: clock.map(|c| c.summary()),
    })
}
