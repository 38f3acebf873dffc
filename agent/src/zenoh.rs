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
//!
//! Security ([`messages::auth`], `coordinator::pki`): the link is mutual TLS with this robot's
//! certificate of the run, trusting only the run's coordinator CA (plain TCP only with
//! `--insecure`); every payload is authenticated under this robot's key, never the run
//! secret, which this agent does not know: a tick state by this robot's tag, a plan by its
//! digest in the authenticated tick state after it, a control by this robot's tag. Tick
//! states are taken only in increasing tick order, so a replayed one is refused.

use std::cell::{Cell, RefCell};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow, bail};
use messages::auth::{NO_PLAN, RobotAuth, TlsIdentity, TlsRole, digest_at, plan_digest};
use messages::wire::Wire;
use messages::{
    ControlMsg, PlanEntry, RunSecret, TickCommand, TickState, Topic, plan_key, plan_keys,
    zenoh_alive_key, zenoh_key,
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
    /// The coordinator's Zenoh endpoint, e.g. `tls/192.168.1.5:7447`.
    pub endpoint: String,
    /// How long to keep trying to reach it (and to see the run's coordinator there).
    pub timeout: Duration,
    /// This robot's TLS identity (from its credentials).
    pub tls: Option<TlsIdentity>,
    /// `--insecure`: plain TCP.
    pub insecure: bool,
}

impl Connect {
    /// The endpoint's link protocol must be the one the credentials and `--insecure` say:
    /// `tls/` with a TLS identity, `tcp/` with `--insecure`.
    pub fn validate(&self) -> Result<()> {
        let scheme = self.endpoint.split_once('/').map_or("", |(s, _)| s);
        match (scheme, self.insecure, self.tls.is_some()) {
            ("tls", false, true) | ("tcp", true, _) => Ok(()),
            ("tls", false, false) => bail!(
                "--connect {}: TLS needs this robot's certificate in its credentials (--secret-stdin or --secret-file, as the coordinator wrote them)",
                self.endpoint
            ),
            ("tcp", false, _) => bail!(
                "--connect {}: plain TCP only with --insecure (for a coordinator run with --insecure); use the tls/ endpoint of agent-commands.txt",
                self.endpoint
            ),
            (_, true, _) => bail!(
                "--connect {}: --insecure connects over tcp/HOST:PORT only",
                self.endpoint
            ),
            _ => bail!(
                "--connect {}: expected tls/HOST:PORT (or tcp/HOST:PORT with --insecure)",
                self.endpoint
            ),
        }
    }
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
    n_robots: usize,
    parent_pid: Option<u32>,
    /// This robot's key (its [`Seat::secret`] over Zenoh), set on plans that verified for
    /// the provenance check they share with shared memory.
    secret: RunSecret,
    auth: RobotAuth,
    /// The plan digests of the tick state in the caller's buffer (robot by robot).
    digests: RefCell<Vec<u8>>,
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
/// gossip), so an agent talks to exactly the coordinator it was told about; over TLS with
/// this robot's certificate.
fn client_config(endpoint: &str, tls: Option<&TlsIdentity>) -> Result<zenoh::Config> {
    let tls = tls.map_or(String::new(), |t| {
        format!(", tls: {}", t.zenoh_tls_json(TlsRole::Connect))
    });
    let json = format!(
        r#"{{ mode: "client",
             connect: {{ endpoints: [{endpoint:?}], timeout_ms: 0, exit_on_failure: true }},
             scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
             transport: {{ link: {{ tx: {{ queue: {{ size: {{ data: 16 }} }} }}{tls} }} }} }}"#
    );
    zenoh::Config::from_json5(&json)
        .map_err(|e| anyhow!("--connect {endpoint}: not a usable Zenoh endpoint: {e}"))
}

impl ZenohAgent {
    /// Connects to the coordinator (retrying until `connect.timeout`), declares every port
    /// and waits until the run's coordinator is seen (its liveliness token).
    pub fn open(seat: Seat, connect: &Connect) -> Result<Self> {
        let (run, robot, n_robots) = (&seat.run, seat.robot, seat.n_robots);
        let cfg = client_config(&connect.endpoint, connect.tls.as_ref())?;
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
            n_robots,
            parent_pid: seat.parent_pid,
            secret: seat.secret,
            auth: RobotAuth::new(run, robot, &seat.secret),
            digests: RefCell::new(vec![0; n_robots * messages::auth::DIGEST_LEN]),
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
                "discarded a {what} ({why}; not authentic, another protocol or not a payload); counted"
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
        let open = match self.auth.open_tick(&bytes, self.n_robots) {
            Ok(open) => open,
            Err(e) => {
                self.reject("tick state", &e);
                return None;
            }
        };
        if let Err(e) = TickState::decode_into(open.encoding, &mut ts) {
            self.reject("tick state", &e);
            return None;
        }
        if ts.protocol != messages::PROTOCOL_VERSION {
            self.reject("tick state", &"another protocol");
            return None;
        }
        match ts.command() {
            Some(TickCommand::Stop) => Some(Wake::Stop),
            Some(TickCommand::Tick) => {
                let after_last = after.is_none_or(|t| ts.tick > t);
                if after_last && (!*have_new || ts.tick > buf.tick) {
                    buf.clone_from(&ts);
                    buf.head.secret = self.secret.0;
                    self.digests.borrow_mut().copy_from_slice(open.digests);
                    *have_new = true;
                } else if !after_last {
                    // Authentic but not after the last tick taken: a replay.
                    self.reject("tick state", &"not after the last tick");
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
            // Authenticated when used (its digest in the next tick state); newest per key.
            if let Some(slot) = plans.get_mut(plan_key(entry.robot, entry.tick) as usize)
                && (slot.protocol != messages::PROTOCOL_VERSION || slot.tick <= entry.tick)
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
        // The plan the coordinator put is the one whose digest the current (authenticated)
        // tick state carries; its public encoding is reproduced exactly by encoding what was
        // decoded.
        let want = digest_at(&self.digests.borrow(), robot);
        if want == NO_PLAN || value.tick != tick || value.robot != robot {
            return false;
        }
        let mut bytes = self.bytes.borrow_mut();
        value.encode_public(&mut bytes);
        if plan_digest(self.auth.run(), &bytes) != want {
            drop(bytes);
            self.reject("plan entry", &"digest differs from the tick state's");
            return false;
        }
        let mut authentic = *value;
        authentic.secret = self.secret.0;
        authentic.copy_plan_of(robot, tick, &self.secret, (t, m), out)
    }

    fn send_control(&self, msg_in: &ControlMsg) -> Result<()> {
        let mut msg = self.outgoing.borrow_mut();
        msg.clone_from(msg_in);
        msg.rejected_inputs = self.rejected.get();
        let mut bytes = self.bytes.borrow_mut();
        msg.encode_public(&mut bytes);
        self.auth.seal_control(&mut bytes);
        self.control_pub
            .put(&bytes[..])
            .wait()
            .map_err(zerr("publishing the control"))
    }

    fn rejected(&self) -> u32 {
        self.rejected.get()
    }
}
