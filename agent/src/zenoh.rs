//! The Zenoh [`AgentTransport`] (`agent --transport zenoh --connect tcp/HOST:PORT`): the same
//! protocol and payloads as shared memory, as bytes ([`messages::wire`]) over a Zenoh client
//! session connected to the coordinator (which runs a Zenoh router, see
//! `coordinator::zenoh`). Every publisher is reliable with `CongestionControl::Block` (a
//! lockstep run must not lose a message) and of one priority (so a link keeps the order
//! broadcast → control of each agent).
//!
//! Keys (`messages::zenoh_key`): the tick states on `localgames/v4/<run>/tick`, this robot's
//! controls on `.../control/<robot>` and broadcasts on `.../broadcast/<robot>`; every
//! agent subscribes to `.../broadcast/*`. Liveliness tokens (`.../alive/agent/<robot>`,
//! `.../alive/coordinator`) tell each side that the other is gone: a host that disappears
//! drops its agents' tokens, and the coordinator handles them like dead agents.

use std::cell::{Cell, RefCell};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow, bail};
use messages::wire::Wire;
use messages::{
    Broadcast, ControlKind, ControlMsg, PROTOCOL_VERSION, RunId, RunSecret, TickCommand, TickState,
    Topic, zenoh_alive_key, zenoh_key,
};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};

use crate::transport::{AgentTransport, Wake, store_broadcast};

/// Longest single wait; between waits the agent checks for signals, its parent and the
/// coordinator's liveliness.
const WAIT_SLICE: Duration = Duration::from_millis(200);
/// Pause between two attempts to reach the coordinator.
const RETRY: Duration = Duration::from_millis(250);

/// zenoh's error type (a boxed error) into anyhow, with what was being done.
pub(crate) fn zerr(what: &'static str) -> impl Fn(zenoh::Error) -> anyhow::Error {
    move |e| anyhow!("{what}: {e}")
}

/// How to reach the coordinator.
#[derive(Debug, Clone)]
pub struct Connect {
    /// The coordinator's Zenoh endpoint, e.g. `tcp/192.168.1.5:7447`.
    pub endpoint: String,
    /// How long to keep trying to reach it (and to see the run's coordinator there).
    pub timeout: Duration,
}

/// The Zenoh ports of one agent.
pub struct ZenohAgent {
    tick_sub: Subscriber<FifoChannelHandler<Sample>>,
    bcast_sub: Subscriber<FifoChannelHandler<Sample>>,
    coordinator_alive: Subscriber<FifoChannelHandler<Sample>>,
    control_pub: Publisher<'static>,
    bcast_pub: Publisher<'static>,
    _token: LivelinessToken,
    // Declared last: dropped after the ports above.
    _session: zenoh::Session,
    robot: u32,
    parent_pid: Option<u32>,
    secret: RunSecret,
    rejected: Cell<u32>,
    coordinator_gone: Cell<bool>,
    /// Scratch buffers (one encode, one decoded tick state, one decoded broadcast).
    bytes: RefCell<Vec<u8>>,
    tick_scratch: RefCell<Box<TickState>>,
    bcast_scratch: RefCell<Box<Broadcast>>,
}

impl std::fmt::Debug for ZenohAgent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohAgent")
            .field("robot", &self.robot)
            .finish_non_exhaustive()
    }
}

/// The client configuration: only the given endpoint, no scouting (no multicast, no
/// gossip), so an agent talks to exactly the coordinator it was told about.
fn client_config(endpoint: &str) -> Result<zenoh::Config> {
    let json = format!(
        r#"{{ mode: "client",
             connect: {{ endpoints: [{endpoint:?}], timeout_ms: 0, exit_on_failure: true }},
             scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
             transport: {{ link: {{ tx: {{ queue: {{ size: {{ data: 16 }} }} }} }} }} }}"#
    );
    zenoh::Config::from_json5(&json)
        .map_err(|e| anyhow!("--connect {endpoint}: not a usable Zenoh endpoint: {e}"))
}

impl ZenohAgent {
    /// Connects to the coordinator (retrying until `connect.timeout`), declares every port
    /// and waits until the run's coordinator is seen (its liveliness token).
    pub fn open(
        run: &RunId,
        robot: u32,
        parent_pid: Option<u32>,
        secret: RunSecret,
        connect: &Connect,
    ) -> Result<Self> {
        let cfg = client_config(&connect.endpoint)?;
        let deadline = Instant::now() + connect.timeout;
        let session = loop {
            match zenoh::open(cfg.clone()).wait() {
                Ok(s) => break s,
                Err(e) if Instant::now() >= deadline => bail!(
                    "no coordinator reachable at {} within {} s (is `coordinator run --transport zenoh --listen ...` running there?): {e}",
                    connect.endpoint,
                    connect.timeout.as_secs_f64()
                ),
                Err(_) => {
                    if crate::signals::requested() {
                        bail!("interrupted while connecting to {}", connect.endpoint);
                    }
                    std::thread::sleep(RETRY);
                }
            }
        };
        let fifo = |n| zenoh::handlers::FifoChannel::new(n);
        let tick_sub = session
            .declare_subscriber(zenoh_key(run, Topic::Tick, None))
            .with(fifo(16))
            .wait()
            .map_err(zerr("declaring the tick subscriber"))?;
        let bcast_sub = session
            .declare_subscriber(format!("{}/*", zenoh_key(run, Topic::Broadcast, None)))
            .with(fifo(4 * messages::MAX_ROBOTS))
            .wait()
            .map_err(zerr("declaring the broadcast subscriber"))?;
        // Controls are sent at once (express); broadcasts may be batched, so the router can
        // pack the N broadcasts of a tick into few writes per agent link.
        let publisher = |topic| {
            session
                .declare_publisher(zenoh_key(run, topic, Some(robot)))
                .congestion_control(CongestionControl::Block)
                .express(topic == Topic::Control)
                .wait()
        };
        let control_pub =
            publisher(Topic::Control).map_err(zerr("declaring the control publisher"))?;
        let bcast_pub =
            publisher(Topic::Broadcast).map_err(zerr("declaring the broadcast publisher"))?;
        let coordinator_alive = session
            .liveliness()
            .declare_subscriber(zenoh_alive_key(run, None))
            .history(true)
            .with(fifo(16))
            .wait()
            .map_err(zerr("declaring the coordinator's liveliness subscriber"))?;
        let token = session
            .liveliness()
            .declare_token(zenoh_alive_key(run, Some(robot)))
            .wait()
            .map_err(zerr("declaring this agent's liveliness token"))?;

        // The endpoint may be a router of another run (or another program): wait for this
        // run's coordinator.
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match coordinator_alive
                .recv_timeout(left.min(WAIT_SLICE))
                .map_err(zerr("waiting for the coordinator's liveliness token"))?
            {
                Some(s) if s.kind() == SampleKind::Put => break,
                _ if left.is_zero() => bail!(
                    "connected to {}, but no coordinator of run {run} there within {} s",
                    connect.endpoint,
                    connect.timeout.as_secs_f64()
                ),
                _ if crate::signals::requested() => {
                    bail!("interrupted while waiting for the coordinator")
                }
                _ => {}
            }
        }

        Ok(Self {
            tick_sub,
            bcast_sub,
            coordinator_alive,
            control_pub,
            bcast_pub,
            _token: token,
            _session: session,
            robot,
            parent_pid,
            secret,
            rejected: Cell::new(0),
            coordinator_gone: Cell::new(false),
            bytes: RefCell::new(Vec::with_capacity(2048)),
            tick_scratch: RefCell::new(Box::new(TickState::zeroed())),
            bcast_scratch: RefCell::new(Box::new(Broadcast::zeroed())),
        })
    }

    fn reject(&self, what: &str, why: &dyn std::fmt::Display) {
        if self.rejected.get() == 0 {
            tracing::warn!(
                "discarded a {what} ({why}; no run secret, another protocol or not a payload); counted"
            );
        }
        self.rejected.set(self.rejected.get().saturating_add(1));
    }

    fn coordinator_gone(&self) -> bool {
        while let Ok(Some(s)) = self.coordinator_alive.try_recv() {
            self.coordinator_gone.set(s.kind() == SampleKind::Delete);
        }
        self.coordinator_gone.get()
            || self
                .parent_pid
                .is_some_and(|p| std::os::unix::process::parent_id() != p)
    }

    /// Takes one tick-topic sample: `Some(Wake::Stop)` for the stop command; a tick newer
    /// than `after` (and than what `buf` already holds, when `have_new`) goes into `buf`.
    fn take_tick(
        &self,
        sample: &Sample,
        after: Option<u64>,
        buf: &mut TickState,
        have_new: &mut bool,
    ) -> Option<Wake> {
        let mut ts = self.tick_scratch.borrow_mut();
        let bytes = sample.payload().to_bytes();
        if let Err(e) = TickState::decode_into(&bytes, &mut ts) {
            self.reject("tick state", &e);
            return None;
        }
        if ts.protocol != PROTOCOL_VERSION || !self.secret.matches(&ts.secret) {
            self.reject("tick state", &"wrong secret or protocol");
            return None;
        }
        match ts.command() {
            Some(TickCommand::Stop) => Some(Wake::Stop),
            Some(TickCommand::Tick) => {
                if after.is_none_or(|t| ts.tick > t) && (!*have_new || ts.tick > buf.tick) {
                    *buf = **ts;
                    *have_new = true;
                }
                None
            }
            None => {
                self.reject("tick state", &"unknown command");
                None
            }
        }
    }

    fn put(
        &self,
        publisher: &Publisher<'static>,
        msg: &impl Wire,
        what: &'static str,
    ) -> Result<()> {
        let mut bytes = self.bytes.borrow_mut();
        msg.encode(&mut bytes);
        publisher.put(&bytes[..]).wait().map_err(zerr(what))
    }
}

impl AgentTransport for ZenohAgent {
    fn send_ready(&self) -> Result<()> {
        let mut msg = ControlMsg::zeroed();
        msg.kind = ControlKind::Ready as u32;
        msg.robot = self.robot;
        msg.tick = u64::MAX;
        self.send_control(&msg)
    }

    fn wait_tick(&self, after: Option<u64>, buf: &mut TickState) -> Result<Wake> {
        let mut have_new = false;
        loop {
            while let Some(sample) = self
                .tick_sub
                .try_recv()
                .map_err(zerr("receiving the tick"))?
            {
                if let Some(w) = self.take_tick(&sample, after, buf, &mut have_new) {
                    return Ok(w);
                }
            }
            if have_new {
                return Ok(Wake::Tick);
            }
            if let Some(sample) = self
                .tick_sub
                .recv_timeout(WAIT_SLICE)
                .map_err(zerr("waiting for the tick"))?
            {
                if let Some(w) = self.take_tick(&sample, after, buf, &mut have_new) {
                    return Ok(w);
                }
                // Drain what came with it before returning (only the newest tick is kept).
                continue;
            }
            if crate::signals::requested() {
                return Ok(Wake::Terminated);
            }
            if self.coordinator_gone() {
                return Ok(Wake::ParentGone);
            }
        }
    }

    fn send_broadcast(&self, msg: &Broadcast) -> Result<()> {
        let mut msg = *msg;
        msg.secret = self.secret.0;
        self.put(&self.bcast_pub, &msg, "publishing the broadcast")
    }

    fn drain_broadcasts(&self, slots: &mut [Option<Box<Broadcast>>]) -> Result<()> {
        let mut b = self.bcast_scratch.borrow_mut();
        while let Some(sample) = self
            .bcast_sub
            .try_recv()
            .map_err(zerr("receiving broadcasts"))?
        {
            let bytes = sample.payload().to_bytes();
            if let Err(e) = Broadcast::decode_into(&bytes, &mut b) {
                self.reject("broadcast", &e);
                continue;
            }
            if b.protocol != PROTOCOL_VERSION
                || !self.secret.matches(&b.secret)
                || !store_broadcast(slots, &b)
            {
                self.reject("broadcast", &"wrong secret, protocol or robot");
            }
        }
        Ok(())
    }

    fn send_control(&self, msg: &ControlMsg) -> Result<()> {
        let mut msg = *msg;
        msg.secret = self.secret.0;
        msg.rejected_inputs = self.rejected.get();
        self.put(&self.control_pub, &msg, "publishing the control")
    }

    fn rejected(&self) -> u32 {
        self.rejected.get()
    }

    fn broadcast_grace(&self) -> Duration {
        // Each neighbour sent its broadcast before its control, and the coordinator published
        // this tick only after it had that control; over the network the broadcast can still
        // be on its way (another path through the router). Zenoh delivers it reliably, so
        // waiting for it keeps the run deterministic; the bound only ends a wait for a
        // neighbour whose host vanished right after its control.
        Duration::from_secs(5)
    }
}
