//! An in-process transport: both seams of the tick protocol,
//! [`coordinator::transport::CoordinatorLink`] and [`agent::transport::AgentTransport`],
//! over one [`Bus`] (a mutex and two condition variables), so that a whole run — the
//! coordinator's lockstep loop on the calling thread, each agent's tick loop on a thread of
//! its own — happens in one test process ([`run`]). The coordinator's checks (provenance,
//! handshake, deadlines, dead agents) are its real code: only the bytes' path is replaced.
//!
//! It keeps what shared memory promises and nothing more: each agent's tick queue holds
//! the two newest tick states (the subscriber buffer of 2 with safe overflow), tick states
//! carry the coordinator's publisher id, controls carry their sender's id (robot `r`'s
//! agent: [`agent_origin`]), plans are a table of one entry per robot and tick parity
//! written before the next tick is published, and an agent whose transport is dropped (its
//! thread ended) is reported gone, as Zenoh reports a dropped liveliness token.
//!
//! A [`Script`] makes the bugs the protocol must survive happen at exact points of a run,
//! without sleeping: forged messages put on the control topic at startup, after a robot's
//! ready message or right after a tick is published; a robot's control of a tick held back
//! until the next tick is published (a late control); an agent that ends at a tick (a
//! killed agent).

use std::cell::Cell;
use std::collections::VecDeque;
use std::path::Path;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

use agent::transport::{AgentTransport, Wake};
use anyhow::{Context, Result, anyhow};
use coordinator::run::{AgentLaunch, InProcessAgents, RunOptions, RunOutcome};
use coordinator::transport::{CoordinatorLink, Incoming};
use messages::{
    ControlKind, ControlMsg, MAX_CONTROL, PROTOCOL_VERSION, PlanEntry, RunSecret, TickCommand,
    TickState, plan_key, plan_keys,
};

/// The tick publisher id of the in-process coordinator.
pub const TICK_ORIGIN: u128 = 0x7100;
/// Sender ids of messages no agent of the run sends.
pub const FOREIGN_ORIGIN: u128 = 0xf0_0000;
/// Tick states an agent's queue holds (the iceoryx2 subscriber buffer of the tick service).
const TICK_QUEUE: usize = 2;
/// Longest wait of an agent for a tick; between waits it checks whether the coordinator's
/// link is gone.
const WAIT_SLICE: Duration = Duration::from_millis(200);

/// The sender id of robot `robot`'s agent.
pub fn agent_origin(robot: u32) -> u128 {
    0x1_0000 + u128::from(robot)
}

/// When a forged message is put on the control topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum When {
    /// Before any agent starts (during the startup handshake).
    Startup,
    /// Right after robot `r`'s ready message.
    AfterReady(u32),
    /// Right after tick `k` is published, before any agent has seen it.
    Published(u64),
}

/// A message put on the control topic by the script, not by an agent.
#[derive(Debug, Clone)]
pub struct Forged {
    /// When.
    pub when: When,
    /// The message as sent (its `secret` field is replaced by the run's when `run_secret`).
    pub msg: ControlMsg,
    /// The sender id it arrives with.
    pub origin: u128,
    /// Whether it carries the run's secret.
    pub run_secret: bool,
}

/// What goes wrong in a run, and when.
#[derive(Debug, Clone, Default)]
pub struct Script {
    /// Forged messages.
    pub forged: Vec<Forged>,
    /// `(robot, tick)`: that control is held back and delivered right after the next tick
    /// is published (late by a deadline).
    pub hold: Vec<(u32, u64)>,
    /// `(robot, tick)`: that robot's agent ends when tick `tick` arrives, before planning it.
    pub kill: Vec<(u32, u64)>,
}

/// A control an agent sent: robot, tick and the control's entries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sent {
    /// The robot.
    pub robot: u32,
    /// The tick it is the control of.
    pub tick: u64,
    /// The control.
    pub control: [f64; MAX_CONTROL],
}

#[derive(Debug)]
struct State {
    script: Script,
    secret: RunSecret,
    /// The control topic: messages and their sender ids, in arrival order.
    controls: VecDeque<(ControlMsg, u128)>,
    held: Vec<ControlMsg>,
    /// Per robot: its tick queue (`None` until its agent attaches).
    ticks: Vec<Option<VecDeque<(TickState, u128)>>>,
    plans: Vec<PlanEntry>,
    gone: Vec<u32>,
    /// The coordinator's link was dropped.
    closed: bool,
    sent: Vec<Sent>,
}

/// What the coordinator's link and the agents' transports share.
#[derive(Debug)]
pub struct Bus {
    state: Mutex<State>,
    /// Signalled when a control arrives.
    to_coordinator: Condvar,
    /// Signalled when a tick state is published or the link is closed.
    to_agents: Condvar,
}

impl Bus {
    /// A bus for `n` robots and what goes wrong on it.
    pub fn new(n: usize, script: Script) -> Arc<Self> {
        Arc::new(Self {
            state: Mutex::new(State {
                script,
                secret: RunSecret::default(),
                controls: VecDeque::new(),
                held: Vec::new(),
                ticks: vec![None; n],
                plans: vec![PlanEntry::empty(); plan_keys(n) as usize],
                gone: Vec::new(),
                closed: false,
                sent: Vec::new(),
            }),
            to_coordinator: Condvar::new(),
            to_agents: Condvar::new(),
        })
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A panicking test thread must not hide the coordinator's result behind a poison.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Every control the agents sent so far.
    pub fn sent(&self) -> Vec<Sent> {
        self.lock().sent.clone()
    }
}

impl State {
    /// Puts the forged messages due `when` on the control topic.
    fn forge(&mut self, when: When) {
        let secret = self.secret;
        let due: Vec<(ControlMsg, u128)> = self
            .script
            .forged
            .iter()
            .filter(|f| f.when == when)
            .map(|f| {
                let mut msg = f.msg.clone();
                if f.run_secret {
                    msg.secret = secret.0;
                }
                (msg, f.origin)
            })
            .collect();
        self.controls.extend(due);
    }
}

/// The coordinator's end of a [`Bus`].
#[derive(Debug)]
pub struct InProcLink {
    bus: Arc<Bus>,
    n: usize,
}

impl InProcLink {
    /// The link over `bus` of a run of `n` robots.
    pub fn new(bus: Arc<Bus>, n: usize) -> Self {
        Self { bus, n }
    }
}

impl Drop for InProcLink {
    fn drop(&mut self) {
        self.bus.lock().closed = true;
        self.bus.to_agents.notify_all();
    }
}

impl CoordinatorLink for InProcLink {
    fn publish_tick(&mut self, ts: &TickState) -> Result<usize> {
        let mut st = self.bus.lock();
        let mut reached = 0;
        for queue in st.ticks.iter_mut().flatten() {
            queue.push_back((ts.clone(), TICK_ORIGIN));
            if queue.len() > TICK_QUEUE {
                queue.pop_front();
            }
            reached += 1;
        }
        if ts.command() == Some(TickCommand::Tick) {
            // Late controls arrive now, before any agent can answer the new tick.
            for msg in std::mem::take(&mut st.held) {
                let origin = agent_origin(msg.robot);
                st.controls.push_back((msg, origin));
            }
            st.forge(When::Published(ts.tick));
        }
        drop(st);
        self.bus.to_agents.notify_all();
        self.bus.to_coordinator.notify_all();
        Ok(reached)
    }

    fn drain_controls(&mut self, f: &mut dyn FnMut(Incoming<'_>)) -> Result<()> {
        let pending = std::mem::take(&mut self.bus.lock().controls);
        for (msg, origin) in &pending {
            // As over shared memory: the selection has the announced length and at most
            // N - 1 players.
            if msg.selected.len() != msg.n_selected as usize || msg.selected.len() >= self.n.max(1)
            {
                f(Incoming::Undecodable);
            } else {
                f(Incoming::Msg(msg, *origin));
            }
        }
        Ok(())
    }

    fn wait_controls(&mut self, slice: Duration) -> Result<usize> {
        let st = self.bus.lock();
        let (st, _) = self
            .bus
            .to_coordinator
            .wait_timeout_while(st, slice, |st| st.controls.is_empty())
            .unwrap_or_else(|e| e.into_inner());
        Ok(st.controls.len())
    }

    fn write_plan(&mut self, entry: &PlanEntry) -> Result<()> {
        let mut st = self.bus.lock();
        if let Some(e) = st.plans.get_mut(plan_key(entry.robot, entry.tick) as usize) {
            *e = *entry;
        }
        Ok(())
    }

    fn gone_robots(&mut self) -> Vec<u32> {
        std::mem::take(&mut self.bus.lock().gone)
    }

    fn tick_publisher_id(&self) -> u128 {
        TICK_ORIGIN
    }
}

/// An agent's end of a [`Bus`], with the checks of the shared-memory transport.
#[derive(Debug)]
pub struct InProcAgent {
    bus: Arc<Bus>,
    robot: u32,
    n: usize,
    secret: RunSecret,
    coordinator: u128,
    /// The tick at which this agent ends (the script's kill).
    kill_at: Option<u64>,
    rejected: Cell<u32>,
}

impl InProcAgent {
    /// Attaches robot `robot`'s agent to `bus` (its tick queue exists from now on).
    pub fn attach(bus: Arc<Bus>, robot: u32, launch: &AgentLaunch<'_>) -> Self {
        let mut st = bus.lock();
        let n = st.ticks.len();
        if let Some(q) = st.ticks.get_mut(robot as usize) {
            *q = Some(VecDeque::new());
        }
        let kill_at = st
            .script
            .kill
            .iter()
            .find(|&&(r, _)| r == robot)
            .map(|&(_, k)| k);
        drop(st);
        Self {
            bus,
            robot,
            n,
            secret: launch.secret,
            coordinator: launch.tick_publisher,
            kill_at,
            rejected: Cell::new(0),
        }
    }

    /// Whether a queued tick state is of this run (protocol, secret) and from the
    /// coordinator's publisher; counts it as rejected if not.
    fn authentic(&self, ts: &TickState, origin: u128) -> bool {
        let ok = ts.protocol == PROTOCOL_VERSION
            && self.secret.matches(&ts.secret)
            && origin == self.coordinator;
        if !ok {
            self.reject();
        }
        ok
    }

    fn reject(&self) {
        self.rejected.set(self.rejected.get().saturating_add(1));
    }
}

impl Drop for InProcAgent {
    fn drop(&mut self) {
        let mut st = self.bus.lock();
        if let Some(q) = st.ticks.get_mut(self.robot as usize) {
            *q = None;
        }
        st.gone.push(self.robot);
        drop(st);
        self.bus.to_coordinator.notify_all();
    }
}

impl AgentTransport for InProcAgent {
    fn send_ready(&self) -> Result<()> {
        self.send_control(&ControlMsg::ready(self.robot))
    }

    fn wait_tick(&self, after: Option<u64>, buf: &mut TickState) -> Result<Wake> {
        let mut st = self.bus.lock();
        loop {
            let queue = st
                .ticks
                .get_mut(self.robot as usize)
                .and_then(Option::as_mut)
                .ok_or_else(|| anyhow!("robot {} is not attached", self.robot))?;
            let mut have_new = false;
            // The order of `AgentPorts::wait_tick`: provenance, then the command; only the
            // newest new tick is kept.
            while let Some((ts, origin)) = queue.pop_front() {
                if !self.authentic(&ts, origin) {
                    continue;
                }
                match ts.command() {
                    Some(TickCommand::Stop) => return Ok(Wake::Stop),
                    Some(TickCommand::Tick) => {
                        if ts.robots.len() != self.n || ts.n_robots as usize != self.n {
                            self.reject();
                        } else if after.is_none_or(|t| ts.tick > t)
                            && (!have_new || ts.tick > buf.tick)
                        {
                            buf.assign(&ts.head, &ts.robots);
                            have_new = true;
                        }
                    }
                    None => self.reject(),
                }
            }
            if have_new {
                if self.kill_at.is_some_and(|k| buf.tick >= k) {
                    return Ok(Wake::Terminated);
                }
                return Ok(Wake::Tick);
            }
            if st.closed {
                return Ok(Wake::ParentGone);
            }
            st = self
                .bus
                .to_agents
                .wait_timeout(st, WAIT_SLICE)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    fn read_plan(&self, robot: u32, tick: u64, t: usize, m: usize, out: &mut [f64]) -> bool {
        let st = self.bus.lock();
        let Some(entry) = st.plans.get(plan_key(robot, tick) as usize) else {
            return false;
        };
        if entry.protocol == PROTOCOL_VERSION && !self.secret.matches(&entry.secret) {
            self.reject();
            return false;
        }
        entry.copy_plan_of(robot, tick, &self.secret, (t, m), out)
    }

    fn send_control(&self, msg: &ControlMsg) -> Result<()> {
        let mut msg = msg.clone();
        msg.n_selected = u32::try_from(msg.selected.len()).context("selection length")?;
        msg.secret = self.secret.0;
        msg.rejected_inputs = self.rejected.get();
        let mut st = self.bus.lock();
        let ready = msg.kind() == Some(ControlKind::Ready);
        if !ready {
            st.sent.push(Sent {
                robot: msg.robot,
                tick: msg.tick,
                control: msg.control,
            });
        }
        if !ready && st.script.hold.contains(&(self.robot, msg.tick)) {
            st.held.push(msg);
        } else {
            st.controls.push_back((msg, agent_origin(self.robot)));
        }
        if ready {
            st.forge(When::AfterReady(self.robot));
        }
        drop(st);
        self.bus.to_coordinator.notify_all();
        Ok(())
    }

    fn rejected(&self) -> u32 {
        self.rejected.get()
    }
}

/// What an in-process run produced.
#[derive(Debug)]
pub struct InProcRun {
    /// The coordinator's outcome (its run directory holds `log.bin` and `summary.json`).
    pub outcome: RunOutcome,
    /// Every control the agents sent.
    pub sent: Vec<Sent>,
    /// How each agent's thread ended (`Err`: its error or panic, as text).
    pub exits: Vec<std::result::Result<agent::Exit, String>>,
}

/// The command line of robot `robot`'s agent (what a coordinator would spawn, without the
/// secret and the parent: the transport carries them).
fn agent_args(launch: &AgentLaunch<'_>, robot: u32) -> Result<agent::Args> {
    use clap::Parser as _;
    let robot = robot.to_string();
    let protocol = PROTOCOL_VERSION.to_string();
    let argv: [&std::ffi::OsStr; 9] = [
        "agent".as_ref(),
        "--run-id".as_ref(),
        launch.run_id.as_str().as_ref(),
        "--robot".as_ref(),
        robot.as_ref(),
        "--scenario".as_ref(),
        launch.scenario_file.as_os_str(),
        "--protocol".as_ref(),
        protocol.as_ref(),
    ];
    agent::Args::try_parse_from(argv).context("the agent's command line")
}

/// Runs `opts` (its scenario, overrides and run directory) in this process: the
/// coordinator on this thread, one agent per robot on threads, over a [`Bus`] with
/// `script`.
pub fn run(opts: &RunOptions, script: Script) -> Result<InProcRun> {
    let n = scenario::Scenario::load(&opts.scenario)?.n_robots();
    let bus = Bus::new(n, script);
    let link = InProcLink::new(Arc::clone(&bus), n);
    std::thread::scope(|scope| {
        let handles = Mutex::new(Vec::new());
        let start = |launch: &AgentLaunch<'_>| -> Result<()> {
            {
                let mut st = bus.lock();
                st.secret = launch.secret;
                st.forge(When::Startup);
            }
            for robot in 0..n as u32 {
                let args = agent_args(launch, robot)?;
                let transport = InProcAgent::attach(Arc::clone(&bus), robot, launch);
                let handle = std::thread::Builder::new()
                    .name(format!("agent-{robot}"))
                    .spawn_scoped(scope, move || agent::run_over(&args, Box::new(transport)))
                    .context("spawning an agent thread")?;
                handles
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push(handle);
            }
            Ok(())
        };
        let outcome = coordinator::run::run_in_process(
            opts,
            InProcessAgents {
                link: Box::new(link),
                start: Box::new(start),
            },
        );
        let exits = handles
            .into_inner()
            .unwrap_or_else(|e| e.into_inner())
            .into_iter()
            .map(|h| match h.join() {
                Ok(r) => r.map_err(|e| format!("{e:#}")),
                Err(_) => Err("the agent thread panicked".to_owned()),
            })
            .collect();
        Ok(InProcRun {
            outcome: outcome?,
            sent: bus.sent(),
            exits,
        })
    })
}

/// [`RunOptions`] of a quiet run of `scenario` into `out`.
pub fn options(scenario: &Path, out: &Path) -> RunOptions {
    RunOptions {
        scenario: scenario.to_path_buf(),
        out: Some(out.to_path_buf()),
        quiet: true,
        ..RunOptions::default()
    }
}
