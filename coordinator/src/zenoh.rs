//! The Zenoh link (`coordinator run --transport zenoh [--listen tcp/127.0.0.1:7447]`): the
//! coordinator opens a Zenoh session in **router** mode listening on the given endpoint; the
//! agents (`agent --transport zenoh --connect ...`, on this or other hosts) connect to it as
//! clients. The coordinator puts every accepted plan (`.../plans/<robot>`) before the next
//! tick state; each agent keeps the newest per robot and tick parity. No scouting (multicast
//! and gossip are off): only agents told the endpoint take part.
//!
//! Payloads are the protocol's structs as bytes ([`messages::wire`], version and length
//! checked on receipt); publishers are reliable with `CongestionControl::Block` and all
//! traffic has one priority, so each link keeps the order in which it was sent.
//!
//! Security (see [`messages::auth`] and [`crate::pki`]): mutual TLS with the run's own CAs
//! (plain TCP only with `--insecure`), so only holders of one of this run's robot
//! certificates can open a session; and every payload authenticated under per-robot keys,
//! with the secret field zero: no key is ever on the wire. A control verified under robot
//! `j`'s key is marked as of this run (the secret is set locally) and passes the same
//! provenance checks as over shared memory; one that does not verify keeps a zero secret and
//! is rejected as such. Zenoh's stable API does not name a message's publisher, so the
//! sender id bound at startup is the per-robot key a control came on
//! (`.../control/<robot>`); a control whose payload names another robot than its key is
//! rejected as coming from an unknown publisher.
//!
//! Liveness: each agent holds a liveliness token (`.../alive/agent/<robot>`); when it goes
//! away (the agent exited, or its host or network vanished and the session timed out) the
//! robot is reported by [`CoordinatorLink::gone_robots`] and handled like a dead agent. The
//! coordinator's own token tells agents that it is gone.

use std::time::Duration;

use anyhow::{Result, anyhow, bail};
use messages::auth::{NO_PLAN, PlanDigest, RunKeys, TlsIdentity, TlsRole, plan_digest};
use messages::wire::Wire;
use messages::{
    ControlMsg, PlanEntry, RunId, RunSecret, TickState, Topic, zenoh_alive_key, zenoh_key,
};
use zenoh::Wait;
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};

use crate::transport::{CoordinatorLink, Incoming};

/// Sender ids of Zenoh controls: this tag plus the robot of the key (never an iceoryx2
/// publisher id of the same run: the two transports are never mixed in one run).
const KEY_ORIGIN: u128 = 1 << 100;

fn zerr(what: &'static str) -> impl Fn(zenoh::Error) -> anyhow::Error {
    move |e| anyhow!("{what}: {e}")
}

/// The endpoint local agents connect to for a listen endpoint: a wildcard address
/// (`0.0.0.0`, `[::]`) is reached through loopback.
pub fn local_connect_endpoint(listen: &str) -> String {
    listen
        .replace("/0.0.0.0:", "/127.0.0.1:")
        .replace("/[::]:", "/[::1]:")
}

/// How long a connection may take from accept to an open session, ms (Zenoh's default is
/// 10,000): a held connection that never completes its handshake is dropped after this.
const ACCEPT_TIMEOUT_MS: u64 = 3_000;
/// Sessions beyond the run's agents the router admits (tools, a reconnect in progress).
const SPARE_SESSIONS: usize = 16;

/// How the link authenticates.
pub struct LinkSecurity {
    /// The run secret (set on controls that verify, for the provenance checks above the link).
    pub secret: RunSecret,
    /// Every robot's key.
    pub keys: RunKeys,
    /// The coordinator's TLS identity; `None` with `--insecure` (plain TCP).
    pub tls: Option<TlsIdentity>,
}

impl std::fmt::Debug for LinkSecurity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LinkSecurity")
            .field("tls", &self.tls.is_some())
            .finish_non_exhaustive()
    }
}

/// The router's configuration (JSON5): the listen endpoint, no scouting, the handshake and
/// session limits, and mutual TLS with access control ([`crate::acl`]) unless insecure.
fn router_config(run: &RunId, listen: &str, n: usize, tls: Option<&TlsIdentity>) -> String {
    let (tls, acl) = tls.map_or((String::new(), String::new()), |t| {
        (
            format!(", tls: {}", t.zenoh_tls_json(TlsRole::Listen)),
            format!("access_control: {},", crate::acl::access_control(run, n)),
        )
    });
    let sessions = n + SPARE_SESSIONS;
    format!(
        r#"{{ mode: "router", {acl}
             listen: {{ endpoints: [{listen:?}] }},
             scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
             transport: {{
               unicast: {{ accept_timeout: {ACCEPT_TIMEOUT_MS}, max_sessions: {sessions} }},
               link: {{ tx: {{ queue: {{ size: {{ data: 16 }} }} }}{tls} }} }} }}"#
    )
}

/// The coordinator's Zenoh session and ports.
pub struct ZenohLink {
    tick_pub: Publisher<'static>,
    /// One plan publisher per robot (`.../plans/<robot>`), not express: the plans of a tick
    /// go out batched with (and before) the next tick state, which is express.
    plan_pubs: Vec<Publisher<'static>>,
    control_sub: Subscriber<FifoChannelHandler<Sample>>,
    alive_sub: Subscriber<FifoChannelHandler<Sample>>,
    _token: LivelinessToken,
    // Declared last: dropped after the ports above.
    session: zenoh::Session,
    /// The key prefix of the controls (`.../control/`).
    control_prefix: String,
    /// The key prefix of the agents' liveliness tokens (`.../alive/agent/`).
    alive_prefix: String,
    /// A sample taken by `wait_controls`, handed out by the next `drain_controls`.
    pending: Option<Sample>,
    bytes: Vec<u8>,
    scratch: Box<ControlMsg>,
    /// Agents whose token has been seen (so a drop of it means they are gone).
    seen: Vec<bool>,
    gone: Vec<u32>,
    security: LinkSecurity,
    /// The digest of each robot's plan put since the last tick state (carried by the next).
    digests: Vec<PlanDigest>,
}

impl std::fmt::Debug for ZenohLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohLink")
            .field("control_prefix", &self.control_prefix)
            .finish_non_exhaustive()
    }
}

impl ZenohLink {
    /// Opens the router session on `listen` and declares the ports of run `run` for `n`
    /// robots.
    pub fn create(run: &RunId, listen: &str, n: usize, security: LinkSecurity) -> Result<Self> {
        let json = router_config(run, listen, n, security.tls.as_ref());
        let cfg = zenoh::Config::from_json5(&json)
            .map_err(|e| anyhow!("--listen {listen}: not a usable Zenoh endpoint: {e}"))?;
        let session = zenoh::open(cfg).wait().map_err(|e| {
            anyhow!(
                "opening the Zenoh router on {listen} (is the port in use by another run?): {e}"
            )
        })?;
        let tick_pub = session
            .declare_publisher(zenoh_key(run, Topic::Tick, None))
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(zerr("declaring the tick publisher"))?;
        let plan_pubs = (0..n as u32)
            .map(|r| {
                session
                    .declare_publisher(zenoh_key(run, Topic::Plans, Some(r)))
                    .congestion_control(CongestionControl::Block)
                    .express(false)
                    .wait()
                    .map_err(zerr("declaring a plan publisher"))
            })
            .collect::<Result<Vec<_>>>()?;
        let control_prefix = format!("{}/", zenoh_key(run, Topic::Control, None));
        // Room for every robot's control of a tick plus ready messages and strays; when full
        // the receiving task waits (backpressure), it never drops.
        let control_sub = session
            .declare_subscriber(format!("{control_prefix}*"))
            .with(FifoChannel::new((4 * n).max(256)))
            .wait()
            .map_err(zerr("declaring the control subscriber"))?;
        let alive_prefix = format!("{}/", zenoh_alive_key(run, Some(0)).trim_end_matches("/0"));
        let alive_sub = session
            .liveliness()
            .declare_subscriber(format!("{alive_prefix}*"))
            .history(true)
            .with(FifoChannel::new((2 * n).max(64)))
            .wait()
            .map_err(zerr("declaring the agents' liveliness subscriber"))?;
        let token = session
            .liveliness()
            .declare_token(zenoh_alive_key(run, None))
            .wait()
            .map_err(zerr("declaring the coordinator's liveliness token"))?;
        Ok(Self {
            tick_pub,
            plan_pubs,
            control_sub,
            alive_sub,
            _token: token,
            session,
            control_prefix,
            alive_prefix,
            pending: None,
            bytes: Vec::with_capacity(16 * 1024),
            scratch: Box::new(ControlMsg::zeroed()),
            seen: vec![false; n],
            gone: Vec::new(),
            security,
            digests: vec![NO_PLAN; n],
        })
    }

    /// The robot a per-robot key names, if it is one of this run's.
    fn robot_of(key: &str, prefix: &str, n: usize) -> Option<u32> {
        let r: u32 = key.strip_prefix(prefix)?.parse().ok()?;
        ((r as usize) < n).then_some(r)
    }

    fn handle(&mut self, sample: &Sample, f: &mut dyn FnMut(Incoming<'_>)) {
        let Some(robot) = Self::robot_of(
            sample.key_expr().as_str(),
            &self.control_prefix,
            self.seen.len(),
        ) else {
            f(Incoming::Undecodable);
            return;
        };
        let bytes = sample.payload().to_bytes();
        // A control that does not verify under its key's robot is decoded without its tag and
        // keeps the zero secret of the wire: rejected above as without the run's secret.
        let (body, authentic) = match self.security.keys.open_control(robot, &bytes) {
            Ok(body) => (body, true),
            Err(_) => (
                &bytes[..bytes.len().saturating_sub(messages::auth::TAG_LEN)],
                false,
            ),
        };
        match ControlMsg::decode_into(body, &mut self.scratch) {
            // At most N - 1 players (no robot selects itself), as over shared memory.
            Ok(()) if self.scratch.selected.len() >= self.seen.len().max(1) => {
                tracing::debug!(
                    players = self.scratch.selected.len(),
                    "control with too many players"
                );
                f(Incoming::Undecodable);
            }
            Ok(()) => {
                self.scratch.secret = if authentic {
                    self.security.secret.0
                } else {
                    [0; 2]
                };
                // A payload naming another robot than its key gets an id no ready message
                // of that robot bound: rejected as an unknown publisher.
                let origin = if self.scratch.robot == robot {
                    KEY_ORIGIN + u128::from(robot)
                } else {
                    KEY_ORIGIN - 1
                };
                f(Incoming::Msg(&self.scratch, origin));
            }
            Err(e) => {
                tracing::debug!(error = %e, "undecodable control");
                f(Incoming::Undecodable);
            }
        }
    }

    fn poll_liveliness(&mut self) {
        while let Ok(Some(s)) = self.alive_sub.try_recv() {
            let Some(r) =
                Self::robot_of(s.key_expr().as_str(), &self.alive_prefix, self.seen.len())
            else {
                continue;
            };
            match s.kind() {
                SampleKind::Put => self.seen[r as usize] = true,
                SampleKind::Delete => {
                    if std::mem::take(&mut self.seen[r as usize]) {
                        self.gone.push(r);
                    }
                }
            }
        }
    }

    /// The Zenoh id of the router session (for log lines).
    pub fn zid(&self) -> String {
        self.session.zid().to_string()
    }
}

impl CoordinatorLink for ZenohLink {
    fn publish_tick(&mut self, ts: &TickState) -> Result<usize> {
        // The count of agents reached is the count of live tokens: bring it up to date.
        self.poll_liveliness();
        ts.encode_public(&mut self.bytes);
        self.security.keys.seal_tick(&mut self.bytes, &self.digests);
        self.digests.fill(NO_PLAN);
        self.tick_pub
            .put(&self.bytes[..])
            .wait()
            .map_err(zerr("publishing the tick state"))?;
        Ok(self.seen.iter().filter(|&&s| s).count())
    }

    fn drain_controls(&mut self, f: &mut dyn FnMut(Incoming<'_>)) -> Result<()> {
        if let Some(s) = self.pending.take() {
            self.handle(&s, f);
        }
        while let Some(s) = self
            .control_sub
            .try_recv()
            .map_err(zerr("receiving controls"))?
        {
            self.handle(&s, f);
        }
        Ok(())
    }

    fn wait_controls(&mut self, slice: Duration) -> Result<usize> {
        if self.pending.is_some() || !self.control_sub.is_empty() {
            return Ok(1);
        }
        match self.control_sub.recv_timeout(slice) {
            Ok(Some(s)) => {
                self.pending = Some(s);
                Ok(1)
            }
            Ok(None) => Ok(0),
            Err(e) => bail!("waiting for controls: {e}"),
        }
    }

    fn write_plan(&mut self, entry: &PlanEntry) -> Result<()> {
        let Some(publisher) = self.plan_pubs.get(entry.robot as usize) else {
            bail!(
                "a plan of robot {} in a run of {} robots",
                entry.robot,
                self.plan_pubs.len()
            );
        };
        entry.encode_public(&mut self.bytes);
        self.digests[entry.robot as usize] = plan_digest(self.security.keys.run(), &self.bytes);
        publisher
            .put(&self.bytes[..])
            .wait()
            .map_err(zerr("publishing a plan"))
    }

    fn gone_robots(&mut self) -> Vec<u32> {
        self.poll_liveliness();
        std::mem::take(&mut self.gone)
    }

    fn tick_publisher_id(&self) -> u128 {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_robot_keys_name_only_robots_of_the_run() {
        let p = "localgames/v4/r/control/";
        assert_eq!(
            ZenohLink::robot_of("localgames/v4/r/control/3", p, 9),
            Some(3)
        );
        assert_eq!(ZenohLink::robot_of("localgames/v4/r/control/9", p, 9), None);
        assert_eq!(ZenohLink::robot_of("localgames/v4/r/control/x", p, 9), None);
        assert_eq!(ZenohLink::robot_of("localgames/v4/q/control/1", p, 9), None);
    }

    #[test]
    fn wildcard_listen_addresses_are_reached_through_loopback() {
        assert_eq!(
            local_connect_endpoint("tcp/0.0.0.0:7447"),
            "tcp/127.0.0.1:7447"
        );
        assert_eq!(local_connect_endpoint("tcp/[::]:7447"), "tcp/[::1]:7447");
        assert_eq!(
            local_connect_endpoint("tcp/10.0.0.1:7447"),
            "tcp/10.0.0.1:7447"
        );
    }
}
