//! The coordinator's ports: [`CoordinatorPorts`] publishes tick states, collects controls
//! (event driven, with deadlines, with the provenance checks) and hands the accepted plans
//! on, over a [`CoordinatorLink`]; [`ShmLink`] is the iceoryx2 link, which creates every
//! service of the run (sized for N robots), including the plan blackboard, whose only writer
//! it is. All ports live on the coordinator's main thread.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::writer::{EntryHandleMut, Writer};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::blackboard::PortFactory as BlackboardFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use messages::{
    ControlHeader, ControlKind, ControlMsg, PROTOCOL_VERSION, PlanEntry, RobotTick, RunId,
    RunSecret, SelectedPlayer, TickCommand, TickHeader, TickState, Topic, plan_key, plan_keys,
    service_name,
};
use runlog::{RejectKind, Rejections};

use crate::transport::{CoordinatorLink, Incoming};

/// Longest single event wait: a safety net against a missed wake-up, and the period at which
/// signals and child processes are checked while waiting.
pub const WAIT_SLICE: Duration = Duration::from_millis(100);

/// Ports (and nodes) every service has room for beyond the run's own: a foreign process that
/// opens a run's service (a monitoring tool, or a hostile one of the same user; other users
/// cannot open the owner-only files at all) takes a spare slot instead of an agent's, so it
/// cannot make the startup fail. More than this many foreign ports per service can.
pub const SPARE_PORTS: usize = 8;

/// How a wait for agent messages ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Collected {
    /// Every expected message arrived.
    Complete,
    /// The deadline passed first.
    Deadline,
    /// SIGINT/SIGTERM.
    Interrupted,
}

/// The iceoryx2 ports and services of the coordinator (the shared-memory link).
pub struct ShmLink {
    /// Tick states: the header and a slice of the run's N robot entries (the publisher has
    /// room for exactly N).
    tick_pub: Publisher<ipc::Service, [RobotTick], TickHeader>,
    tick_notifier: Notifier<ipc::Service>,
    /// Controls: the header and the selection as a slice.
    control_sub: Subscriber<ipc::Service, [SelectedPlayer], ControlHeader>,
    control_listener: Listener<ipc::Service>,
    tick_service: PubSubFactory<ipc::Service, [RobotTick], TickHeader>,
    control_service: PubSubFactory<ipc::Service, [SelectedPlayer], ControlHeader>,
    /// The received control being screened (header and selection copied out of the sample).
    scratch: ControlMsg,
    n_robots: usize,
    /// One entry per robot and tick parity ([`plan_key`]), in key order. Declared before the
    /// writer: an entry handle must be dropped before its writer.
    plan_entries: Vec<EntryHandleMut<ipc::Service, u32, PlanEntry>>,
    _plan_writer: Writer<ipc::Service, u32>,
    plan_service: BlackboardFactory<ipc::Service, u32>,
    node: Node<ipc::Service>,
}

/// Who may send controls: the robot each sender is bound to by its ready message.
#[derive(Debug)]
struct Binding {
    n_robots: usize,
    secret: RunSecret,
    /// Per robot: the sender (publisher id) of its (first) ready message with the run's
    /// secret; only its controls are accepted.
    bound: Vec<Option<u128>>,
    /// Whether ready messages may still bind a sender (until startup is complete).
    open: bool,
}

/// The coordinator's ports.
pub struct CoordinatorPorts {
    link: Box<dyn CoordinatorLink>,
    n_robots: usize,
    /// Late or stray messages discarded so far.
    pub discarded: u64,
    /// Messages rejected so far (foreign, forged, invalid), per kind; never fatal.
    pub rejected: Rejections,
    /// Per robot: the latest count of messages its agent discarded (`rejected_inputs`).
    pub agent_rejected: Vec<u32>,
    secret: RunSecret,
    binding: Binding,
    /// Robots whose ready message has arrived.
    ready: Vec<bool>,
    /// Robots the link saw disappear, not yet handed to a `check`.
    gone: Vec<u32>,
    interrupted: bool,
}

impl CoordinatorPorts {
    /// Creates the node and every service of run `run` for `n` robots (capacities for `n`
    /// agents plus spare ports for tools), and the coordinator's shared-memory ports.
    pub fn create(run: &RunId, cfg: &Config, n: usize, secret: RunSecret) -> Result<Self> {
        Ok(Self::over(
            Box::new(ShmLink::create(run, cfg, n)?),
            n,
            secret,
        ))
    }

    /// The ports of a run of `n` robots over `link`.
    pub fn over(link: Box<dyn CoordinatorLink>, n: usize, secret: RunSecret) -> Self {
        Self {
            link,
            n_robots: n,
            discarded: 0,
            rejected: Rejections::default(),
            agent_rejected: vec![0; n],
            secret,
            binding: Binding {
                n_robots: n,
                secret,
                bound: vec![None; n],
                open: true,
            },
            ready: vec![false; n],
            gone: Vec::new(),
            interrupted: false,
        }
    }

    /// The robots whose ready message has not arrived (yet).
    pub fn missing_ready(&self) -> Vec<u32> {
        (0..self.n_robots as u32)
            .filter(|&r| !self.ready[r as usize])
            .collect()
    }
}

impl ShmLink {
    /// Creates the node and every service of run `run` for `n` robots.
    pub fn create(run: &RunId, cfg: &Config, n: usize) -> Result<Self> {
        let node = NodeBuilder::new()
            .name(&NodeName::new("coordinator").context("node name")?)
            .config(cfg)
            .create::<ipc::Service>()
            .context("creating the coordinator's iceoryx2 node")?;
        // Install iceoryx2's SIGINT/SIGTERM capture now so that Ctrl-C ends the run cleanly.
        let _ = node.wait(Duration::ZERO);
        close_global_segment(&messages::iceoryx_prefix(run));
        let spare = SPARE_PORTS;
        let nodes = n + 2 + spare;
        let name = |t| service_name(run, t);

        let tick_service = node
            .service_builder(&name(Topic::Tick)?)
            .publish_subscribe::<[RobotTick]>()
            .user_header::<TickHeader>()
            .max_publishers(1)
            .max_subscribers(n + 1 + spare)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(2)
            .history_size(0)
            .enable_safe_overflow(true)
            .create()
            .context("creating the tick service")?;
        let tick_event = node
            .service_builder(&name(Topic::Tick)?)
            .event()
            .max_notifiers(1)
            .max_listeners(n + 1 + spare)
            .max_nodes(nodes)
            .create()
            .context("creating the tick event")?;
        let control_service = node
            .service_builder(&name(Topic::Control)?)
            .publish_subscribe::<[SelectedPlayer]>()
            .user_header::<ControlHeader>()
            .max_publishers(n + spare)
            .max_subscribers(2 + spare)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(4)
            .history_size(0)
            .enable_safe_overflow(true)
            .create()
            .context("creating the control service")?;
        let control_event = node
            .service_builder(&name(Topic::Control)?)
            .event()
            .max_notifiers(n + spare)
            .max_listeners(2 + spare)
            .max_nodes(nodes)
            .create()
            .context("creating the control event")?;
        // The plan blackboard: its single writer is created right here, before any agent
        // exists, so no other process can ever write a plan.
        let plan_service = (0..plan_keys(n))
            .fold(
                node.service_builder(&name(Topic::Plans)?)
                    .blackboard_creator::<u32>()
                    .max_readers(n + 1 + spare)
                    .max_nodes(nodes),
                |b, key| b.add::<PlanEntry>(key, PlanEntry::empty()),
            )
            .create()
            .context("creating the plan blackboard")?;
        let plan_writer = plan_service
            .writer_builder()
            .create()
            .context("plan blackboard writer")?;
        let plan_entries = (0..plan_keys(n))
            .map(|key| {
                plan_writer
                    .entry::<PlanEntry>(&key)
                    .with_context(|| format!("plan blackboard entry {key}"))
            })
            .collect::<Result<Vec<_>>>()?;

        Ok(ShmLink {
            tick_pub: tick_service
                .publisher_builder()
                .initial_max_slice_len(n)
                .create()
                .context("tick publisher")?,
            tick_notifier: tick_event
                .notifier_builder()
                .create()
                .context("tick notifier")?,
            control_sub: control_service
                .subscriber_builder()
                .create()
                .context("control subscriber")?,
            control_listener: control_event
                .listener_builder()
                .create()
                .context("control listener")?,
            tick_service,
            control_service,
            scratch: ControlMsg::zeroed(),
            n_robots: n,
            plan_entries,
            _plan_writer: plan_writer,
            plan_service,
            node,
        })
    }
}

impl CoordinatorLink for ShmLink {
    fn publish_tick(&mut self, ts: &TickState) -> Result<usize> {
        let mut sample = self
            .tick_pub
            .loan_slice_uninit(ts.robots.len())
            .context("loaning the tick sample")?;
        *sample.user_header_mut() = ts.head;
        let reached = sample
            .write_from_slice(&ts.robots)
            .send()
            .context("publishing the tick state")?;
        self.tick_notifier
            .notify()
            .context("notifying the agents")?;
        Ok(reached)
    }

    fn drain_controls(&mut self, f: &mut dyn FnMut(Incoming<'_>)) -> Result<()> {
        while let Some(sample) = self.control_sub.receive().context("receiving controls")? {
            let (head, players) = (sample.user_header(), sample.payload());
            // The selection has exactly the announced length and at most N - 1 players (no
            // robot selects itself); anything else is not a control of this protocol.
            if players.len() != head.n_selected as usize || players.len() >= self.n_robots.max(1) {
                f(Incoming::Undecodable);
                continue;
            }
            self.scratch.assign(head, players);
            f(Incoming::Msg(&self.scratch, sample.origin().value()));
        }
        Ok(())
    }

    fn wait_controls(&mut self, slice: Duration) -> Result<usize> {
        match self.control_listener.timed_wait(|_| {}, slice) {
            Ok(events) => Ok(usize::try_from(events).unwrap_or(usize::MAX)),
            Err(ListenerWaitError::InterruptSignal) => Ok(1),
            Err(e) => bail!("waiting for the control event: {e:?}"),
        }
    }

    fn signal_seen(&self) -> bool {
        matches!(
            self.node.wait(Duration::ZERO),
            Err(NodeWaitFailure::Interrupt | NodeWaitFailure::TerminationRequest)
        )
    }

    /// Removes the resources of dead nodes (e.g. a killed agent) so that the counts of the
    /// services are right again.
    fn cleanup_dead(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }

    fn port_counts(&self) -> Option<(usize, usize, usize)> {
        Some((
            self.tick_service.dynamic_config().number_of_subscribers(),
            self.control_service.dynamic_config().number_of_publishers(),
            self.plan_service.dynamic_config().number_of_readers(),
        ))
    }

    fn write_plan(&mut self, entry: &PlanEntry) -> Result<()> {
        if let Some(e) = self
            .plan_entries
            .get(plan_key(entry.robot, entry.tick) as usize)
        {
            e.update_with_copy(*entry);
        }
        Ok(())
    }

    fn gone_robots(&mut self) -> Vec<u32> {
        Vec::new()
    }

    fn tick_publisher_id(&self) -> u128 {
        self.tick_pub.id().value()
    }
}

impl CoordinatorPorts {
    /// The id of the tick publisher (handed to the agents with the secret: they accept tick
    /// states from it only).
    pub fn tick_publisher_id(&self) -> u128 {
        self.link.tick_publisher_id()
    }

    /// Whether SIGINT/SIGTERM/SIGHUP arrived (latched): iceoryx2's capture or the
    /// coordinator's own handler ([`crate::signals`]).
    pub fn interrupted(&mut self) -> bool {
        if !self.interrupted && (crate::signals::requested().is_some() || self.link.signal_seen()) {
            self.interrupted = true;
        }
        self.interrupted
    }

    /// Publishes a tick state (with the run's secret) and wakes the agents; returns the number
    /// of subscribers reached.
    pub fn publish_tick(&mut self, ts: &mut TickState) -> Result<usize> {
        ts.secret = self.secret.0;
        self.link.publish_tick(ts)
    }

    /// Publishes the stop command.
    pub fn publish_stop(&mut self, tick: u64) -> Result<()> {
        let mut ts = TickState::zeroed();
        ts.command = TickCommand::Stop as u32;
        ts.tick = tick;
        ts.n_robots = self.n_robots as u32;
        self.publish_tick(&mut ts).map(|_| ())
    }

    /// Removes the resources of dead nodes (e.g. a killed agent) so that the counts of the
    /// services are right again; returns the number of nodes cleaned up.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.link.cleanup_dead()
    }

    /// `(agents subscribed to ticks, agents publishing controls, plan readers)`, when the
    /// transport counts ports.
    pub fn port_counts(&self) -> Option<(usize, usize, usize)> {
        self.link.port_counts()
    }

    /// Robots whose agent the transport saw disappear (and that no `check` was told about
    /// yet); see [`CoordinatorLink::gone_robots`].
    pub fn take_gone(&mut self) -> Vec<u32> {
        self.gone.extend(self.link.gone_robots());
        std::mem::take(&mut self.gone)
    }

    /// Writes the plan of every robot whose control of tick `tick` was accepted (`slots[j]`
    /// holds it) into its blackboard entry for `tick`, before tick `tick + 1` is published:
    /// exactly the robots the next [`TickState`] flags as `reported`.
    pub fn write_plans(&mut self, tick: u64, slots: &[Option<Box<ControlMsg>>]) -> Result<()> {
        for (j, msg) in slots.iter().enumerate() {
            if let Some(msg) = msg
                && msg.robot == j as u32
                && msg.tick == tick
            {
                self.link
                    .write_plan(&PlanEntry::from_control(msg, &self.secret))?;
            }
        }
        Ok(())
    }

    /// Waits (event driven) until `accept` has taken every expected message or `deadline`
    /// passes. `accept` gets every received message and returns whether all expected ones are
    /// now in. `on_idle` runs whenever a wait slice passed without any event (child checks);
    /// an error from it aborts the wait.
    pub fn collect(
        &mut self,
        deadline: Instant,
        accept: impl FnMut(&ControlMsg, &mut Rejections) -> bool,
        mut on_idle: impl FnMut() -> Result<()>,
    ) -> Result<Collected> {
        // Robots the link saw go are kept for the next `collect_checked` (the tick loop's
        // liveness check), not dropped here.
        let mut gone = Vec::new();
        let r = self.collect_checked(
            deadline,
            accept,
            |g| {
                gone.extend_from_slice(g);
                on_idle().map(|()| false)
            },
            WAIT_SLICE,
        );
        self.gone.extend(gone);
        r
    }

    /// Like [`CoordinatorPorts::collect`], but `check` runs at least every `period` while
    /// waiting (not only after a silent slice) and may itself complete the collection by
    /// returning `true` (e.g. when it found that an awaited agent died).
    ///
    /// Before `accept` sees a message it is checked here: a message of another protocol
    /// version, of an unknown kind or naming a robot outside the run is rejected (counted in
    /// [`CoordinatorPorts::rejected`], never fatal, never blamed on the robot it names).
    pub fn collect_checked(
        &mut self,
        deadline: Instant,
        mut accept: impl FnMut(&ControlMsg, &mut Rejections) -> bool,
        mut check: impl FnMut(&[u32]) -> Result<bool>,
        period: Duration,
    ) -> Result<Collected> {
        let mut done = false;
        let mut last_check = Instant::now();
        loop {
            self.drain(&mut |msg, rejected| done = accept(msg, rejected))?;
            if done {
                return Ok(Collected::Complete);
            }
            if self.interrupted() {
                return Ok(Collected::Interrupted);
            }
            let now = Instant::now();
            if now >= deadline {
                self.cleanup_dead_nodes();
                return Ok(Collected::Deadline);
            }
            let slice = (deadline - now).min(WAIT_SLICE).min(period);
            let woke = self.link.wait_controls(slice)?;
            if woke == 0 || last_check.elapsed() >= period {
                last_check = Instant::now();
                let gone = self.take_gone();
                if check(&gone)? {
                    // Drain what arrived meanwhile; `check` says nothing more is awaited.
                    self.drain(&mut |msg, rejected| {
                        accept(msg, rejected);
                    })?;
                    return Ok(Collected::Complete);
                }
            }
        }
    }

    /// Screens every pending control message and hands the accepted ones to `accept`.
    fn drain(&mut self, accept: &mut dyn FnMut(&ControlMsg, &mut Rejections)) -> Result<()> {
        let Self {
            link,
            binding,
            rejected,
            agent_rejected,
            ..
        } = self;
        link.drain_controls(&mut |incoming| match incoming {
            Incoming::Msg(msg, origin) => match binding.screen(msg, origin, agent_rejected) {
                Some(kind) => reject(rejected, kind, msg),
                None => accept(msg, rejected),
            },
            Incoming::Undecodable => {
                if rejected.get(RejectKind::WrongProtocol) == 0 {
                    tracing::warn!(
                        "rejected bytes on the control topic that are not a control message of this protocol (counted in summary.json rejected_messages)"
                    );
                }
                rejected.count(RejectKind::WrongProtocol);
            }
        })
    }

    /// Ends the startup handshake: no ready message binds a publisher any more.
    pub fn close_binding(&mut self) {
        self.binding.open = false;
    }

    /// Waits until every robot `0..n` has sent its ready message.
    pub fn wait_ready(
        &mut self,
        deadline: Instant,
        on_idle: impl FnMut() -> Result<()>,
    ) -> Result<Collected> {
        let mut ready = std::mem::take(&mut self.ready);
        let mut count = ready.iter().filter(|&&r| r).count();
        let n = self.n_robots;
        let mut discarded = 0;
        let r = self.collect(
            deadline,
            |msg, rejected| {
                let id = msg.robot as usize;
                if msg.kind() == Some(ControlKind::Ready) && id < n && !ready[id] {
                    ready[id] = true;
                    count += 1;
                } else if msg.kind() == Some(ControlKind::Ready) {
                    rejected.count(RejectKind::DuplicateReady);
                } else {
                    discarded += 1;
                }
                count == n
            },
            on_idle,
        );
        self.ready = ready;
        self.discarded += discarded;
        if matches!(r, Ok(Collected::Complete)) {
            self.close_binding();
        }
        r
    }
}

impl Binding {
    /// Why a received message is rejected before it is looked at, if it is (provenance):
    /// another protocol version, no run secret, an unknown kind, a robot outside the run, a
    /// second ready message, or a control from another publisher than the one that sent the
    /// robot's ready message. A ready message with the secret binds its publisher to its
    /// robot, once, during startup.
    fn screen(
        &mut self,
        msg: &ControlMsg,
        origin: u128,
        agent_rejected: &mut [u32],
    ) -> Option<RejectKind> {
        if msg.protocol != PROTOCOL_VERSION {
            return Some(RejectKind::WrongProtocol);
        }
        if !self.secret.matches(&msg.secret) {
            return Some(RejectKind::BadSecret);
        }
        let Some(kind) = msg.kind() else {
            return Some(RejectKind::UnknownKind);
        };
        let id = msg.robot as usize;
        if id >= self.n_robots {
            return Some(RejectKind::BadRobot);
        }
        match kind {
            ControlKind::Ready => {
                if self.open && self.bound[id].is_none() {
                    self.bound[id] = Some(origin);
                    None
                } else {
                    Some(RejectKind::DuplicateReady)
                }
            }
            ControlKind::Control => {
                if self.bound[id] != Some(origin) {
                    return Some(RejectKind::UnknownPublisher);
                }
                agent_rejected[id] = msg.rejected_inputs;
                None
            }
        }
    }
}

/// Counts a rejected message (and says so at debug level; the first of each kind at warn).
fn reject(rejected: &mut Rejections, kind: RejectKind, msg: &ControlMsg) {
    if rejected.get(kind) == 0 {
        tracing::warn!(
            kind = kind.name(),
            protocol = msg.protocol,
            claimed_robot = msg.robot,
            "rejected a control-service message (counted in summary.json rejected_messages; further ones of this kind are logged at debug level)"
        );
    } else {
        tracing::debug!(
            kind = kind.name(),
            claimed_robot = msg.robot,
            "rejected a message"
        );
    }
    rejected.count(kind);
}

/// iceoryx2 creates the `<prefix>…global_mgmt` segment world-writable (0666) by design; a
/// write into it by another user corrupts the node counter every new node of the run reads,
/// and aborted runs. The coordinator creates it (with its node, before any agent exists) and
/// makes it owner-only right away; the agents run as the same user and still open it.
/// Failures are logged, not fatal (the run works, it is just not closed to others).
pub fn close_global_segment(prefix: &str) {
    use std::os::unix::fs::PermissionsExt as _;
    let Ok(entries) = std::fs::read_dir(crate::cleanup::SHM_DIR) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with(prefix) && name.ends_with("global_mgmt") {
            let path = e.path();
            if let Err(err) =
                std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
            {
                tracing::warn!(path = %path.display(), error = %err, "cannot make the global management segment owner-only");
            }
        }
    }
}
