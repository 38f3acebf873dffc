//! The coordinator's side of the lockstep protocol behind one small interface,
//! [`CoordinatorLink`], with two implementations: iceoryx2 shared memory
//! ([`crate::ipc::ShmLink`], the default, zero-copy) and Zenoh ([`crate::zenoh::ZenohLink`],
//! `--transport zenoh`, agents on other hosts). What is the same for both — the provenance
//! checks, the startup handshake, the per-tick collection with deadlines — is
//! [`crate::ipc::CoordinatorPorts`], written once over a link. A third link, for tests,
//! is the in-process one of `localgames-tests` (`tests/src/inproc.rs`, through
//! [`crate::run::run_in_process`]): the whole protocol in one process, agents on threads.
//!
//! The operations: publish a tick state (or the stop command), hand over the pending
//! controls, wait until more may have arrived, write an accepted plan where the agents read
//! it, and report agents the transport saw go away.

use std::time::Duration;

use anyhow::Result;
use messages::{ControlMsg, PlanEntry, TickState};

/// One message taken from the control topic.
#[derive(Debug, Clone, Copy)]
pub enum Incoming<'a> {
    /// A control message and the id of the sender the transport names (iceoryx2: its
    /// publisher id; Zenoh: derived from the per-robot key it was published on).
    Msg(&'a ControlMsg, u128),
    /// Bytes that are not a control message of this protocol (Zenoh only).
    Undecodable,
}

/// The transport of the coordinator. All methods run on the coordinator's main thread.
pub trait CoordinatorLink {
    /// Publishes `ts` (secret already set) to every agent and wakes them; returns the number
    /// of agents reached when the transport knows it.
    fn publish_tick(&mut self, ts: &TickState) -> Result<usize>;

    /// Hands every pending control message to `f`, without waiting.
    fn drain_controls(&mut self, f: &mut dyn FnMut(Incoming<'_>)) -> Result<()>;

    /// Waits up to `slice` until control messages may have arrived; returns `0` when the
    /// slice passed silently.
    fn wait_controls(&mut self, slice: Duration) -> Result<usize>;

    /// Whether the transport itself captured SIGINT/SIGTERM (iceoryx2's node does; by
    /// default none did).
    fn signal_seen(&self) -> bool {
        false
    }

    /// Removes the resources of dead agents; returns how many were cleaned up (by default
    /// none: the transport keeps no such resources).
    fn cleanup_dead(&self) -> u64 {
        0
    }

    /// `(agents subscribed to ticks, agents publishing controls, plan readers)`, when the
    /// transport counts ports (by default it does not).
    fn port_counts(&self) -> Option<(usize, usize, usize)> {
        None
    }

    /// Makes `entry` (robot `entry.robot`'s accepted plan of tick `entry.tick`, stamped with
    /// the secret) readable by the agents before the next tick is published: iceoryx2's
    /// blackboard entry `plan_key(robot, tick)`, or a Zenoh put that precedes the next tick
    /// on every agent's link.
    fn write_plan(&mut self, entry: &PlanEntry) -> Result<()>;

    /// Robots whose agent the transport saw disappear since the last call (Zenoh: a dropped
    /// liveliness token, e.g. its host went away). Shared memory reports none: the
    /// coordinator sees its child processes exit.
    fn gone_robots(&mut self) -> Vec<u32>;

    /// The id agents accept tick states from (written into their stdin with the secret).
    fn tick_publisher_id(&self) -> u128;
}

/// The address `coordinator run --transport zenoh` listens on by default, on a port of its
/// own ([`TransportOptions::per_run_port`]): a fixed default port (Zenoh's 7447) let any
/// local user block every default run by holding connections to it. Here, not in
/// [`crate::zenoh`], because the run options need it and `zenoh` implements this module's
/// [`CoordinatorLink`]: defined there, the two modules would import each other.
pub const DEFAULT_LISTEN_HOST: &str = "127.0.0.1";

/// Which transport a run uses (`coordinator run --transport`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum TransportKind {
    /// iceoryx2 shared memory: every agent on this machine, zero-copy.
    #[default]
    Shm,
    /// Zenoh over TCP: the coordinator is a Zenoh router, agents connect to it.
    Zenoh,
}

impl TransportKind {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Shm => "shm",
            Self::Zenoh => "zenoh",
        }
    }
}

/// How a run's agents are reached.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TransportOptions {
    /// The transport.
    pub kind: TransportKind,
    /// Zenoh: the endpoint the router listens on (a free port on [`DEFAULT_LISTEN_HOST`],
    /// chosen when the run starts, when `None`).
    pub listen: Option<String>,
    /// Zenoh: spawn no agents; they are started elsewhere (see `agent-commands.txt` in the
    /// run directory) and connect to `listen`.
    pub remote_agents: bool,
    /// How long all agents together may take to report ready ([`crate::session::STARTUP_TIMEOUT`]
    /// when `None`).
    pub startup_timeout: Option<Duration>,
    /// Zenoh: plain TCP instead of mutual TLS (`--insecure`; payloads stay authenticated,
    /// but anyone on the network reads every state, plan and control, and may connect).
    pub insecure: bool,
}

impl TransportOptions {
    /// The listen endpoint of a Zenoh run (after [`TransportOptions::per_run_port`]; empty
    /// before, which no router accepts).
    pub fn listen(&self) -> &str {
        self.listen.as_deref().unwrap_or_default()
    }

    /// Without `--listen`, a Zenoh run listens on a port of its own: one the kernel reports
    /// free on [`DEFAULT_LISTEN_HOST`] now. Another process could take it before the router
    /// binds it; the run then fails at once with "is the port in use" (nothing is claimed
    /// yet) and a retry gets another port.
    pub fn per_run_port(&mut self) -> std::io::Result<()> {
        if self.kind == TransportKind::Zenoh && self.listen.is_none() {
            let probe = std::net::TcpListener::bind((DEFAULT_LISTEN_HOST, 0))?;
            let port = probe.local_addr()?.port();
            self.listen = Some(format!("{}/{DEFAULT_LISTEN_HOST}:{port}", self.scheme()));
        }
        Ok(())
    }

    /// The Zenoh link protocol of the run: `tls`, or `tcp` with `--insecure`.
    pub fn scheme(&self) -> &'static str {
        if self.insecure { "tcp" } else { "tls" }
    }

    /// Checks that `--listen` uses the run's link protocol (a `tcp/` endpoint without
    /// `--insecure` would silently drop the encryption the user did not opt out of).
    pub fn validate_listen(&self) -> Result<(), String> {
        let Some(listen) = &self.listen else {
            return Ok(());
        };
        let scheme = listen.split_once('/').map_or("", |(s, _)| s);
        match (scheme, self.insecure) {
            ("tls", false) | ("tcp", true) => Ok(()),
            ("tcp", false) => Err(format!(
                "--listen {listen}: plain TCP carries every state, plan and control in the clear and lets anyone connect; use tls/HOST:PORT (mutual TLS with this run's own certificates, the default) or add --insecure"
            )),
            ("tls", true) => Err(format!(
                "--listen {listen}: --insecure runs plain TCP; use tcp/HOST:PORT, or drop --insecure"
            )),
            _ => Err(format!(
                "--listen {listen}: expected tls/HOST:PORT (or tcp/HOST:PORT with --insecure)"
            )),
        }
    }
}
