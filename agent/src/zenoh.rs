//! The Zenoh [`AgentTransport`] (`agent --transport zenoh --connect tcp/HOST:PORT`): the same
//! protocol and payloads as shared memory, as bytes ([`messages::wire`]) over a Zenoh client
//! session connected to the coordinator (which runs a Zenoh router, see
//! `coordinator::zenoh`). Every publisher is reliable with `CongestionControl::Block` (a
//! lockstep run must not lose a message), and all traffic has one priority, so the
//! coordinator's plans of tick `k-1` reach an agent before its tick `k`.
//!
//! Keys (`messages::zenoh_key`): the tick states on `localgames/v7/<run>/tick`, this robot's
//! controls on `.../control/<robot>`; the coordinator puts each accepted plan on
//! `.../plans/<robot>`, and every agent keeps the newest entry per robot and tick parity
//! (the blackboard of shared memory, as a local table). Liveliness tokens (`.../alive/agent/<robot>`,
//! `.../alive/coordinator`) tell each side that the other is gone: a host that disappears
//! drops its agents' tokens, and the coordinator handles them like dead agents.

use std::cell::{Cell, RefCell};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow, bail};
use messages::wire::Wire;
use messages::{
    ControlMsg, PROTOCOL_VERSION, PlanEntry, RunSecret, TickCommand, TickState, Topic, plan_key,
    plan_keys, zenoh_alive_key, zenoh_key,
};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};

use crate::transport::{AgentTransport, Seat, Wake};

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
    plan_sub: Subscriber<FifoChannelHandler<Sample>>,
    coordinator_alive: Subscriber<FifoChannelHandler<Sample>>,
    control_pub: Publisher<'static>,
    _token: LivelinessToken,
    // Declared last: dropped after the ports above.
    _session: zenoh::Session,
    robot: u32,
    parent_pid: Option<u32>,
    secret: RunSecret,
    rejected: Cell<u32>,
    coordinator_gone: Cell<bool>,
    /// Scratch buffers (one encode, one decoded tick state).
    bytes: RefCell<Vec<u8>>,
    tick_scratch: RefCell<TickState>,
    /// The control being sent (a copy stamped with the secret; its buffer is reused).
    outgoing: RefCell<ControlMsg>,
    /// The newest plan entry per [`plan_key`] (robot and tick parity), as received.
    plans: RefCell<Vec<PlanEntry>>,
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
    pub fn open(seat: Seat, connect: &Connect) -> Result<Self> {
        let (run, robot, n_robots) = (&seat.run, seat.robot, seat.n_robots);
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
        // Room for two ticks' plans of every robot; when full, the receiving task waits
        // (backpressure), it never drops.
        let plan_sub = session
            .declare_subscriber(format!("{}/*", zenoh_key(run, Topic::Plans, None)))
            .with(fifo((4 * n_robots).max(64)))
            .wait()
            .map_err(zerr("declaring the plan subscriber"))?;
        let control_pub = session
            .declare_publisher(zenoh_key(run, Topic::Control, Some(robot)))
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(zerr("declaring the control publisher"))?;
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
            plan_sub,
            coordinator_alive,
            control_pub,
            _token: token,
            _session: session,
            robot,
            parent_pid: seat.parent_pid,
            secret: seat.secret,
            rejected: Cell::new(0),
            coordinator_gone: Cell::new(false),
            bytes: RefCell::new(Vec::with_capacity(2048)),
            tick_scratch: RefCell::new(TickState::with_robots(n_robots)),
            outgoing: RefCell::new(ControlMsg::zeroed()),
            plans: RefCell::new(vec![PlanEntry::empty(); plan_keys(n_robots) as usize]),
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
                    buf.clone_from(&ts);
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

    /// Moves every received plan into the table (the newest per robot and parity).
    fn drain_plans(&self) {
        let mut plans = self.plans.borrow_mut();
        let mut entry = PlanEntry::empty();
        while let Ok(Some(sample)) = self.plan_sub.try_recv() {
            let bytes = sample.payload().to_bytes();
            if let Err(e) = PlanEntry::decode_into(&bytes, &mut entry) {
                self.reject("plan entry", &e);
                continue;
            }
            if !self.secret.matches(&entry.secret) {
                self.reject("plan entry", &"wrong secret");
                continue;
            }
            if let Some(slot) = plans.get_mut(plan_key(entry.robot, entry.tick) as usize)
                && (slot.protocol != PROTOCOL_VERSION || slot.tick <= entry.tick)
            {
                *slot = entry;
            }
        }
    }
}

impl AgentTransport for ZenohAgent {
    fn send_ready(&self) -> Result<()> {
        self.send_control(&ControlMsg::ready(self.robot))
    }

    fn wait_tick(&self, after: Option<u64>, buf: &mut TickState) -> Result<Wake> {
        let mut have_new = false;
        loop {
            // Plans arrive every tick whether or not this agent reads any (method `none`
            // reads none): keep their queue empty, or the full queue would stall this
            // session's receive task, ticks included.
            self.drain_plans();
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

    fn read_plan(&self, robot: u32, tick: u64, t: usize, m: usize, out: &mut [f64]) -> bool {
        // The plans of tick k-1 came before tick k on the coordinator's link: they are in
        // the subscriber's queue by now.
        self.drain_plans();
        let plans = self.plans.borrow();
        let Some(value) = plans.get(plan_key(robot, tick) as usize) else {
            return false;
        };
        value.copy_plan_of(robot, tick, &self.secret, (t, m), out)
    }

    fn send_control(&self, msg_in: &ControlMsg) -> Result<()> {
        let mut msg = self.outgoing.borrow_mut();
        msg.clone_from(msg_in);
        msg.secret = self.secret.0;
        msg.rejected_inputs = self.rejected.get();
        let mut bytes = self.bytes.borrow_mut();
        msg.encode(&mut bytes);
        self.control_pub
            .put(&bytes[..])
            .wait()
            .map_err(zerr("publishing the control"))
    }

    fn rejected(&self) -> u32 {
        self.rejected.get()
    }
}
