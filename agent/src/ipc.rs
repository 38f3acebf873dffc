//! The agent's iceoryx2 ports, the shared-memory [`AgentTransport`]. All of them live on
//! the agent's one thread (`ipc::Service` ports are `!Send`).

use std::time::Duration;

use std::cell::Cell;

use anyhow::{Context, Result, anyhow, bail, ensure};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::reader::{EntryHandle, Reader};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use messages::{
    ControlHeader, ControlMsg, PROTOCOL_VERSION, PlanEntry, RobotTick, RunId, RunSecret,
    SelectedPlayer, TickCommand, TickHeader, TickState, Topic, iceoryx_config, plan_key, plan_keys,
    service_name,
};

pub use crate::transport::Wake;
use crate::transport::{AgentTransport, Seat};

/// Longest single event wait; between waits the agent checks for signals and for its parent.
const WAIT_SLICE: Duration = Duration::from_millis(200);

/// The ports of one agent.
pub struct AgentPorts {
    node: Node<ipc::Service>,
    /// Tick states: the header, then a slice of exactly N robot entries.
    tick_sub: Subscriber<ipc::Service, [RobotTick], TickHeader>,
    tick_listener: Listener<ipc::Service>,
    /// Controls: the header, then the selection (at most N - 1 players).
    control_pub: Publisher<ipc::Service, [SelectedPlayer], ControlHeader>,
    control_notifier: Notifier<ipc::Service>,
    /// The plan blackboard's entries, in key order ([`plan_key`]); declared before the
    /// reader, which must outlive them.
    plan_entries: Vec<EntryHandle<ipc::Service, u32, PlanEntry>>,
    _plan_reader: Reader<ipc::Service, u32>,
    robot: u32,
    n_robots: usize,
    parent_pid: Option<u32>,
    secret: RunSecret,
    /// The coordinator's tick publisher id, as the coordinator sent it with the secret.
    coordinator_id: Option<u128>,
    /// The coordinator's tick publisher: the first tick-service sample with the run's secret
    /// (from `coordinator_id`, when known) binds it; tick states from any other publisher are
    /// discarded.
    coordinator: Cell<Option<UniquePublisherId>>,
    /// Tick states and plan entries discarded so far (reported in every control message).
    rejected: Cell<u32>,
}

impl std::fmt::Debug for AgentPorts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AgentPorts")
            .field("robot", &self.robot)
            .finish_non_exhaustive()
    }
}

/// Refuses a run this machine does not hold (an agent started by hand with a wrong or
/// finished run id) before a node exists: iceoryx2 creates a world-writable management
/// segment with the first node of a prefix, which would stay behind.
fn ensure_run_exists(run: &RunId, cfg: &iceoryx2::config::Config) -> Result<()> {
    let tick_service = service_name(run, Topic::Tick)?;
    let exists = <ipc::Service as iceoryx2::service::Service>::does_exist(
        &tick_service,
        cfg,
        iceoryx2::service::messaging_pattern::MessagingPattern::PublishSubscribe,
    )
    .map_err(|e| anyhow!("looking for run {run}'s services: {e}"))?;
    ensure!(
        exists,
        "no run {run} on this machine: its coordinator is not running, or the run id is \
         wrong (agents are started by `coordinator run`, or by the lines of a run's \
         agent-commands.txt)"
    );
    Ok(())
}

impl AgentPorts {
    /// Opens the run's services (created by the coordinator for `n_robots` robots) and
    /// creates all ports.
    pub fn open(seat: Seat, coordinator_id: Option<u128>) -> Result<Self> {
        let (run, robot, n_robots) = (&seat.run, seat.robot, seat.n_robots);
        let mut cfg = iceoryx_config(run)?;
        // No dead-node scans in the agents: each one lists every node of the run (a file
        // open and a lock probe per node), on node creation, on every service open and on
        // node drop, so N agents did O(N²) of them at startup and again at teardown (about
        // half the agents' startup CPU at N = 100; EXPERIMENTS.md, "Wake-ups and plan
        // reads"). Cleaning up after a dead process is the coordinator's job, which it does
        // on every deadline and liveness check; a run's prefix is new, so there is nothing
        // of earlier runs to clean.
        cfg.global.node.cleanup_dead_nodes_on_creation = false;
        cfg.global.node.cleanup_dead_nodes_on_destruction = false;
        cfg.global.service.cleanup_dead_nodes_on_open = false;
        ensure_run_exists(run, &cfg)?;
        let node_name = NodeName::new(&format!("agent-{robot}")).context("node name")?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&cfg)
            .create::<ipc::Service>()
            .with_context(|| {
                format!(
                    "creating the iceoryx2 node (if iceoryx2 cannot generate a node id, the run's /dev/shm/{}…global_mgmt segment was modified by another process)",
                    messages::iceoryx_prefix(run)
                )
            })?;
        // Installs iceoryx2's SIGINT/SIGTERM capture now, so that a termination request
        // (e.g. the parent-death signal) is seen by `wait_tick` instead of killing the process
        // with its shared-memory resources still registered.
        let _ = node.wait(Duration::ZERO);

        let name = |t| service_name(run, t);
        let open_err = |t: Topic| {
            format!(
                "opening service {} (is the coordinator of run {run} running?)",
                t.as_str()
            )
        };
        let tick = node
            .service_builder(&name(Topic::Tick)?)
            .publish_subscribe::<[RobotTick]>()
            .user_header::<TickHeader>()
            .open()
            .with_context(|| open_err(Topic::Tick))?;
        let tick_event = node
            .service_builder(&name(Topic::Tick)?)
            .event()
            .open()
            .with_context(|| open_err(Topic::Tick))?;
        let control = node
            .service_builder(&name(Topic::Control)?)
            .publish_subscribe::<[SelectedPlayer]>()
            .user_header::<ControlHeader>()
            .open()
            .with_context(|| open_err(Topic::Control))?;
        let control_event = node
            .service_builder(&name(Topic::Control)?)
            .event()
            .open()
            .with_context(|| open_err(Topic::Control))?;
        let plans = node
            .service_builder(&name(Topic::Plans)?)
            .blackboard_opener::<u32>()
            .open()
            .with_context(|| open_err(Topic::Plans))?;
        let plan_reader = plans
            .reader_builder()
            .create()
            .context("plan blackboard reader")?;
        // Every entry handle now (a key lookup each), so that a tick only copies values.
        let plan_entries = (0..plan_keys(n_robots))
            .map(|key| {
                plan_reader
                    .entry::<PlanEntry>(&key)
                    .with_context(|| format!("plan blackboard entry {key}"))
            })
            .collect::<Result<Vec<_>>>()?;

        Ok(Self {
            tick_sub: tick
                .subscriber_builder()
                .create()
                .context("tick subscriber")?,
            tick_listener: tick_event
                .listener_builder()
                .create()
                .context("tick listener")?,
            // Room for the full game's selection (N - 1 players; at least 1).
            control_pub: control
                .publisher_builder()
                .initial_max_slice_len(n_robots.max(2) - 1)
                .create()
                .context("control publisher")?,
            control_notifier: control_event
                .notifier_builder()
                .create()
                .context("control notifier")?,
            plan_entries,
            _plan_reader: plan_reader,
            node,
            robot,
            n_robots,
            parent_pid: seat.parent_pid,
            secret: seat.secret,
            coordinator_id,
            coordinator: Cell::new(None),
            rejected: Cell::new(0),
        })
    }

    /// Messages discarded so far.
    pub fn rejected(&self) -> u32 {
        self.rejected.get()
    }

    fn reject(&self, what: &str) {
        if self.rejected.get() == 0 {
            tracing::warn!(
                "discarded a {what} (no run secret, another protocol or a foreign publisher); counted"
            );
        }
        self.rejected.set(self.rejected.get().saturating_add(1));
    }

    /// Announces that every port exists.
    pub fn send_ready(&self) -> Result<()> {
        self.send_control(&ControlMsg::ready(self.robot))
    }

    /// Publishes a control message and wakes the coordinator.
    pub fn send_control(&self, msg: &ControlMsg) -> Result<()> {
        let mut sample = self
            .control_pub
            .loan_slice_uninit(msg.selected.len())
            .context("loaning the control sample")?;
        let head = sample.user_header_mut();
        *head = msg.head;
        head.n_selected = msg.selected.len() as u32;
        head.secret = self.secret.0;
        head.rejected_inputs = self.rejected.get();
        sample
            .write_from_slice(&msg.selected)
            .send()
            .context("publishing the control")?;
        self.control_notifier
            .notify()
            .context("notifying the coordinator")?;
        Ok(())
    }

    /// Reads the plan of robot `robot` for tick `tick` into `out` (`T * m` values, step-major)
    /// and returns whether there was one: an entry of exactly that robot and tick, of this
    /// run (secret) and protocol, with `T` steps of `m` controls. `out` is untouched
    /// otherwise. An entry without the run's secret is counted as rejected; a stale one (an
    /// older tick) is not, it is just not a plan of `tick`.
    pub fn read_plan(&self, robot: u32, tick: u64, t: usize, m: usize, out: &mut [f64]) -> bool {
        let Some(entry) = self.plan_entries.get(plan_key(robot, tick) as usize) else {
            return false;
        };
        let value = entry.get();
        if value.protocol == PROTOCOL_VERSION && !self.secret.matches(&value.secret) {
            self.reject("plan entry");
            return false;
        }
        value.copy_plan_of(robot, tick, &self.secret, (t, m), out)
    }

    /// Whether SIGINT/SIGTERM arrived (checked without sleeping).
    fn terminated(&self) -> bool {
        matches!(
            self.node.wait(Duration::ZERO),
            Err(NodeWaitFailure::Interrupt | NodeWaitFailure::TerminationRequest)
        )
    }

    fn parent_gone(&self) -> bool {
        self.parent_pid
            .is_some_and(|p| std::os::unix::process::parent_id() != p)
    }

    /// Waits (event driven) until a [`TickState`] newer than `after` (or a stop command) is
    /// in `buf`. Only the newest pending tick is kept.
    pub fn wait_tick(&self, after: Option<u64>, buf: &mut TickState) -> Result<Wake> {
        let mut have_new = false;
        loop {
            while let Some(sample) = self.tick_sub.receive().context("receiving the tick")? {
                // Provenance: the run's secret, then the publisher that first sent it.
                let origin = sample.origin();
                let head = sample.user_header();
                if head.protocol != PROTOCOL_VERSION
                    || !self.secret.matches(&head.secret)
                    || self.coordinator_id.is_some_and(|id| id != origin.value())
                    || self.coordinator.get().is_some_and(|c| c != origin)
                {
                    self.reject("tick state");
                    continue;
                }
                self.coordinator.set(Some(origin));
                match head.command() {
                    Some(TickCommand::Stop) => return Ok(Wake::Stop),
                    Some(TickCommand::Tick) => {
                        // Exactly the run's N entries, as the header says (the coordinator
                        // sends nothing else; anything else is not a tick state of this run).
                        if sample.payload().len() != self.n_robots
                            || head.n_robots as usize != self.n_robots
                        {
                            self.reject("tick state");
                            continue;
                        }
                        if after.is_none_or(|t| head.tick > t)
                            && (!have_new || head.tick > buf.tick)
                        {
                            // The one copy of the tick: header and N entries out of shared
                            // memory into the agent's buffer (sized for N, no allocation).
                            buf.assign(head, sample.payload());
                            have_new = true;
                        }
                    }
                    None => self.reject("tick state"),
                }
            }
            if have_new {
                return Ok(Wake::Tick);
            }
            match self.tick_listener.timed_wait(|_| {}, WAIT_SLICE) {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => bail!("waiting for the tick event: {e:?}"),
            }
            if self.terminated() {
                return Ok(Wake::Terminated);
            }
            if self.parent_gone() {
                return Ok(Wake::ParentGone);
            }
        }
    }
}

impl AgentTransport for AgentPorts {
    fn send_ready(&self) -> Result<()> {
        AgentPorts::send_ready(self)
    }

    fn wait_tick(&self, after: Option<u64>, buf: &mut TickState) -> Result<Wake> {
        AgentPorts::wait_tick(self, after, buf)
    }

    fn read_plan(&self, robot: u32, tick: u64, t: usize, m: usize, out: &mut [f64]) -> bool {
        AgentPorts::read_plan(self, robot, tick, t, m, out)
    }

    fn send_control(&self, msg: &ControlMsg) -> Result<()> {
        AgentPorts::send_control(self, msg)
    }

    fn rejected(&self) -> u32 {
        AgentPorts::rejected(self)
    }
}
