//! The agent's iceoryx2 ports, the shared-memory [`AgentTransport`]. All of them live on
//! the agent's one thread (`ipc::Service` ports are `!Send`).

use std::time::Duration;

use std::cell::Cell;

use anyhow::{Context, Result, bail};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use messages::{
    Broadcast, ControlKind, ControlMsg, PROTOCOL_VERSION, RunId, RunSecret, TickCommand, TickState,
    Topic, iceoryx_config, service_name,
};

pub use crate::transport::Wake;
use crate::transport::{AgentTransport, store_broadcast};

/// Longest single event wait; between waits the agent checks for signals and for its parent.
const WAIT_SLICE: Duration = Duration::from_millis(200);

/// The ports of one agent.
pub struct AgentPorts {
    node: Node<ipc::Service>,
    tick_sub: Subscriber<ipc::Service, TickState, ()>,
    tick_listener: Listener<ipc::Service>,
    control_pub: Publisher<ipc::Service, ControlMsg, ()>,
    control_notifier: Notifier<ipc::Service>,
    bcast_pub: Publisher<ipc::Service, Broadcast, ()>,
    bcast_sub: Subscriber<ipc::Service, Broadcast, ()>,
    robot: u32,
    parent_pid: Option<u32>,
    secret: RunSecret,
    /// The coordinator's tick publisher id, as the coordinator sent it with the secret.
    coordinator_id: Option<u128>,
    /// The coordinator's tick publisher: the first tick-service sample with the run's secret
    /// (from `coordinator_id`, when known) binds it; tick states from any other publisher are
    /// discarded.
    coordinator: Cell<Option<UniquePublisherId>>,
    /// Tick states and broadcasts discarded so far (reported in every control message).
    rejected: Cell<u32>,
}

impl std::fmt::Debug for AgentPorts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AgentPorts")
            .field("robot", &self.robot)
            .finish_non_exhaustive()
    }
}

impl AgentPorts {
    /// Opens the run's services (created by the coordinator) and creates all ports.
    pub fn open(
        run: &RunId,
        robot: u32,
        parent_pid: Option<u32>,
        secret: RunSecret,
        coordinator_id: Option<u128>,
    ) -> Result<Self> {
        let cfg = iceoryx_config(run)?;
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
            .publish_subscribe::<TickState>()
            .open()
            .with_context(|| open_err(Topic::Tick))?;
        let tick_event = node
            .service_builder(&name(Topic::Tick)?)
            .event()
            .open()
            .with_context(|| open_err(Topic::Tick))?;
        let control = node
            .service_builder(&name(Topic::Control)?)
            .publish_subscribe::<ControlMsg>()
            .open()
            .with_context(|| open_err(Topic::Control))?;
        let control_event = node
            .service_builder(&name(Topic::Control)?)
            .event()
            .open()
            .with_context(|| open_err(Topic::Control))?;
        let bcast = node
            .service_builder(&name(Topic::Broadcast)?)
            .publish_subscribe::<Broadcast>()
            .open()
            .with_context(|| open_err(Topic::Broadcast))?;

        Ok(Self {
            tick_sub: tick
                .subscriber_builder()
                .create()
                .context("tick subscriber")?,
            tick_listener: tick_event
                .listener_builder()
                .create()
                .context("tick listener")?,
            control_pub: control
                .publisher_builder()
                .create()
                .context("control publisher")?,
            control_notifier: control_event
                .notifier_builder()
                .create()
                .context("control notifier")?,
            bcast_pub: bcast
                .publisher_builder()
                .create()
                .context("broadcast publisher")?,
            bcast_sub: bcast
                .subscriber_builder()
                .create()
                .context("broadcast subscriber")?,
            node,
            robot,
            parent_pid,
            secret,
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
        let mut msg = ControlMsg::zeroed();
        msg.kind = ControlKind::Ready as u32;
        msg.robot = self.robot;
        msg.tick = u64::MAX;
        self.send_control(&msg)
    }

    /// Publishes a control message and wakes the coordinator.
    pub fn send_control(&self, msg: &ControlMsg) -> Result<()> {
        let mut msg = *msg;
        msg.secret = self.secret.0;
        msg.rejected_inputs = self.rejected.get();
        self.control_pub
            .send_copy(msg)
            .context("publishing the control")?;
        self.control_notifier
            .notify()
            .context("notifying the coordinator")?;
        Ok(())
    }

    /// Publishes this agent's broadcast.
    pub fn send_broadcast(&self, msg: &Broadcast) -> Result<()> {
        let mut msg = *msg;
        msg.secret = self.secret.0;
        self.bcast_pub
            .send_copy(msg)
            .context("publishing the broadcast")?;
        Ok(())
    }

    /// Moves every pending broadcast into `slots` ([`store_broadcast`]).
    pub fn drain_broadcasts(&self, slots: &mut [Option<Box<Broadcast>>]) -> Result<()> {
        while let Some(sample) = self.bcast_sub.receive().context("receiving broadcasts")? {
            if sample.protocol != PROTOCOL_VERSION
                || !self.secret.matches(&sample.secret)
                || !store_broadcast(slots, &sample)
            {
                self.reject("broadcast");
            }
        }
        Ok(())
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
                if sample.protocol != PROTOCOL_VERSION
                    || !self.secret.matches(&sample.secret)
                    || self.coordinator_id.is_some_and(|id| id != origin.value())
                    || self.coordinator.get().is_some_and(|c| c != origin)
                {
                    self.reject("tick state");
                    continue;
                }
                self.coordinator.set(Some(origin));
                match sample.command() {
                    Some(TickCommand::Stop) => return Ok(Wake::Stop),
                    Some(TickCommand::Tick) => {
                        if after.is_none_or(|t| sample.tick > t)
                            && (!have_new || sample.tick > buf.tick)
                        {
                            *buf = *sample;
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

    fn send_broadcast(&self, msg: &Broadcast) -> Result<()> {
        AgentPorts::send_broadcast(self, msg)
    }

    fn drain_broadcasts(&self, slots: &mut [Option<Box<Broadcast>>]) -> Result<()> {
        AgentPorts::drain_broadcasts(self, slots)
    }

    fn send_control(&self, msg: &ControlMsg) -> Result<()> {
        AgentPorts::send_control(self, msg)
    }

    fn rejected(&self) -> u32 {
        AgentPorts::rejected(self)
    }

    fn broadcast_grace(&self) -> Duration {
        // iceoryx2 delivers into every queue inside `send()`: the broadcasts are there when
        // the tick is; this only guards against a protocol violation.
        Duration::from_millis(50)
    }
}
