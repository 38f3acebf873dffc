//! # messages — the localgames wire protocol
//!
//! The `#[repr(C)]` payloads exchanged over iceoryx2 shared memory between the
//! `coordinator` and the `agent` processes, the protocol version, and the one place where
//! every service name and the per-run iceoryx2 configuration are built
//! ([`service_name`], [`iceoryx_config`]). No serialization happens on the hot path: the
//! payloads derive iceoryx2's [`ZeroCopySend`] and are written into shared memory as they
//! are. Every payload carries [`PROTOCOL_VERSION`]; the type names registered with iceoryx2
//! contain it too, so a binary of another protocol version cannot even open the services.
//!
//! **Sized per run** (protocol v6). The two per-tick payloads whose size grows with N are
//! iceoryx2 *slices with a user header*: a tick state is a [`TickHeader`] and exactly N
//! [`RobotTick`]s, a control a [`ControlHeader`] and its selection of `n_selected`
//! [`SelectedPlayer`]s (at most N - 1, the full game's). The coordinator creates the tick
//! publisher with room for N entries and each agent its control publisher with room for
//! N - 1, so N is limited by memory and time, not by a constant of the payload type (v5 had
//! fixed arrays of 128). [`TickState`] and [`ControlMsg`] are the owned forms (header and a
//! `Vec`); a receiver copies a sample into one (one copy of the entries) after checking
//! that the slice's length agrees with the header ([`MAX_ROBOTS`] is only the formats'
//! real limit, about 31.6 million).
//!
//! ## Services (all names built by [`service_name`])
//!
//! | topic | pattern | publishers → subscribers | payload |
//! |---|---|---|---|
//! | [`Topic::Tick`] | publish-subscribe + event | coordinator → N agents | [`TickState`]: `[RobotTick]` (N) with a [`TickHeader`] |
//! | [`Topic::Control`] | publish-subscribe + event | N agents → coordinator | [`ControlMsg`]: `[SelectedPlayer]` (`n_selected`) with a [`ControlHeader`] |
//! | [`Topic::Plans`] | blackboard, key [`plan_key`] | coordinator (the one writer) → N agents (readers) | [`PlanEntry`] |
//!
//! The event service of a topic has the same name as its publish-subscribe service (iceoryx2
//! keeps messaging patterns apart). Names look like `localgames/v7/<run-id>/tick`, and the
//! iceoryx2 file prefix is `lg_<run-id>_` ([`iceoryx_prefix`]), so two runs on one machine
//! never see each other's traffic and a run's shared-memory files can be found (and removed)
//! by prefix.
//!
//! ## Lockstep tick protocol
//!
//! 1. **Startup.** The coordinator draws the run's [`RunSecret`], creates every service
//!    (sized for the run's N robots plus spare ports for foreign tools), then spawns the
//!    agents, writing the secret into each agent's stdin. Each agent opens the services,
//!    creates all its ports and sends one [`ControlMsg`] of kind [`ControlKind::Ready`]; the
//!    coordinator waits for N of them and binds each robot to the publisher its ready
//!    message came from (`Sample::origin()`).
//!
//! **Provenance.** Every message carries the run's secret; a message without it, of another
//! protocol version, or (a control) from another publisher than its robot's bound one is
//! discarded and counted, never applied and never fatal. Agents take tick states only from
//! the coordinator's tick publisher, whose id the coordinator writes into their stdin after
//! the secret (`<secret hex> <publisher id hex>`).
//! 2. **Tick `k`.** The coordinator publishes a [`TickState`] (command
//!    [`TickCommand::Tick`]) holding every robot's true state at tick `k`, the control applied
//!    to every robot over tick `k-1`, and a flag per robot saying whether its tick-`k-1`
//!    control was accepted (`reported`), N entries in all, and notifies the tick event.
//! 3. **Wake all agents for tick `k`**: each agent reads the newest [`TickState`], selects
//!    its `p` players among the robots within its communication radius (positions and last
//!    controls come from the [`TickState`], the previous positions from the previous
//!    [`TickState`]), then **reads the plan of robot `j` for tick `k-1`** for its `p` selected
//!    players only (entry [`plan_key`]`(j, k-1)` of the plan blackboard), builds and solves
//!    its local game, and publishes its [`ControlMsg`] for tick `k` (which carries its planned
//!    control trajectory) and notifies the control event.
//! 4. The coordinator collects the N controls of tick `k` (event driven, with a deadline;
//!    a message of an older tick is discarded, never applied to a later tick), **writes the
//!    plan of every robot whose control it accepted for tick `k`** into the blackboard entry
//!    [`plan_key`]`(j, k)`, integrates the true dynamics, logs, and continues with tick `k+1`.
//!    At the end it publishes a [`TickState`] with command [`TickCommand::Stop`] and the
//!    agents exit.
//!
//! Why the coordinator relays the plans instead of every agent publishing to every other
//! (protocol v4 and earlier): an agent then reads `p` entries per tick instead of draining
//! `N-1` broadcasts (O(N p) instead of O(N^2) work per tick), and the blackboard has exactly
//! one writer, created with the service before any agent exists, so no other process can
//! write a plan; the coordinator writes robot `j`'s entries only from controls of `j`'s bound
//! publisher. The two entries per robot (tick parity) keep the tick-`k-1` plans intact while
//! the tick-`k` ones are written. Over another transport (Zenoh) the same two operations are
//! a put and a get on a key per robot and parity.
//!
//! ## Determinism
//!
//! An agent uses for tick `k` exactly: the [`TickState`] of tick `k`, the [`TickState`] of
//! tick `k-1` (for previous positions), and the plans **of tick `k-1`** of those of its
//! selected players whose tick-`k-1` control the coordinator accepted (`robots[j].reported == 1`);
//! those plans only seed the warm start of the neighbours' controls. This set is fixed by
//! causality, not by timing: the coordinator writes every accepted tick-`k-1` plan before it
//! publishes tick `k`, and does not touch those entries again before it has collected tick
//! `k`'s controls (it then writes tick `k+1`'s entries, the other parity, only after tick
//! `k+1`). So when an agent sees `TickState` `k`, every plan it is allowed to use is in the
//! blackboard, and a lockstep run with the same seed reproduces the same log byte for byte.
//!
//! ## Inert robots (protocol v7)
//!
//! The coordinator marks robot `j` inert in tick state `k` ([`RobotTick::inert`]) when its
//! agent was found dead at a tick before `k` (status `dead` in the log), or when none of
//! `j`'s controls of ticks `k - K .. k - 1` was accepted, `K` = [`INERT_AFTER_MISSES`]
//! (missed deadlines, non-finite controls). Both are the coordinator's own records of earlier
//! ticks, so the mark is as deterministic as the log's statuses. Over those ticks `j` got the
//! brake / hover fallback, so it is (nearly) at rest; the agents treat it as a static
//! obstacle: in the game a fixed player at its position with zero velocity and zero controls,
//! in the selection a robot at rest, and in broadcast dead reckoning not extrapolated; the
//! safety filter gets the mark with the true state (it brakes). A dead robot stays marked. An
//! unresponsive one is unmarked in the tick state after the first of its controls the
//! coordinator accepts again: over that one tick the others still assumed it at rest while it
//! applied its own control (from near rest, it moves at most `a_max dt^2 / 2`).
//!
//! Over Zenoh (`--transport zenoh`) the same structs travel as bytes ([`wire`]) on the keys
//! [`zenoh_key`] builds, and the coordinator's two blackboard operations become a put of
//! robot `j`'s accepted plan (`.../plans/<j>`) and a local table in each agent that keeps
//! the newest entry per [`plan_key`]. The coordinator puts the accepted tick-`k-1` plans
//! before it publishes tick `k`, from one session and with one priority, so each agent's
//! link delivers them before the tick: when it sees tick `k`, they are in its queue.

use core::fmt;

pub mod clock;
pub mod wire;

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, SemanticString, ServiceName, ZeroCopySend};
use thiserror::Error;

/// Version of this wire protocol. Bump on any change of a payload's layout or meaning.
pub const PROTOCOL_VERSION: u32 = 7;
/// Largest number of robots the protocol can carry. Not a capacity (no payload is sized by
/// it: each run's tick and control services are created for its own N); it is the real limit
/// of the formats: the Zenoh encoding of a tick state ([`wire`]) has a u32 body length and
/// [`wire::TICK_PER_ROBOT`] bytes per robot, which allows about 31.6 million robots; robot
/// ids (u32) and plan keys (`2N`, u32) fit far beyond. Memory and time limit a run long
/// before (a 256-robot run's tick state is 35 KB).
pub const MAX_ROBOTS: usize = (u32::MAX as usize - wire::TICK_FIXED) / wire::TICK_PER_ROBOT;
/// Largest state dimension (the quadrotor has 12).
pub const MAX_STATE: usize = 12;
/// Largest control dimension (the quadrotor has 4).
pub const MAX_CONTROL: usize = 4;
/// Largest planning horizon `T` whose control trajectory fits into a [`PlanEntry`].
pub const MAX_HORIZON: usize = 40;
/// Longest run id accepted by [`RunId::new`].
pub const MAX_RUN_ID_LEN: usize = 32;

/// Errors of this crate.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum MessagesError {
    /// A run id was empty, too long or contained characters other than `[a-z0-9-]`.
    #[error("invalid run id {id:?}: {reason}")]
    InvalidRunId {
        /// The rejected id.
        id: String,
        /// Why.
        reason: &'static str,
    },
    /// The OS random source failed.
    #[error("cannot read the OS random source: {0}")]
    Random(String),
    /// A run secret was not 32 hex digits.
    #[error("invalid run secret: {0}")]
    InvalidSecret(&'static str),
    /// iceoryx2 rejected a name built from a valid run id (should not happen).
    #[error("iceoryx2 rejected the name {name:?}: {reason}")]
    InvalidName {
        /// The rejected name.
        name: String,
        /// iceoryx2's error, formatted.
        reason: String,
    },
}

/// The id of one run: lower-case ASCII letters, digits and `-`, at most [`MAX_RUN_ID_LEN`]
/// characters. It makes every service name and shared-memory file of a run unique.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunId(String);

impl RunId {
    /// Validates `id`.
    pub fn new(id: &str) -> Result<Self, MessagesError> {
        let bad = |reason| MessagesError::InvalidRunId {
            id: id.to_owned(),
            reason,
        };
        if id.is_empty() {
            return Err(bad("must not be empty"));
        }
        if id.len() > MAX_RUN_ID_LEN {
            return Err(bad("longer than 32 characters"));
        }
        if !id
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
        {
            return Err(bad("only a-z, 0-9 and '-' are allowed"));
        }
        Ok(Self(id.to_owned()))
    }

    /// A fresh, unguessable id for this process: its pid (so that the files of a dead run
    /// can be attributed to it) and 64 bits from the OS random source (`<pid>-<random>` in
    /// hex, at most 25 characters). Nobody can create a run's files before the run does.
    pub fn generate() -> Result<Self, MessagesError> {
        let mut bytes = [0u8; 8];
        getrandom::fill(&mut bytes).map_err(|e| MessagesError::Random(e.to_string()))?;
        Ok(Self(format!(
            "{:x}-{:016x}",
            std::process::id(),
            u64::from_le_bytes(bytes)
        )))
    }

    /// The id as a string.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// The per-run secret: 128 bits from the OS random source, drawn by the coordinator, handed
/// to each agent through its stdin (an inherited pipe: not in argv or the environment, which
/// other processes can read in `/proc`), and carried in every message of the run. A message
/// without it is from outside the run and is discarded (and counted).
#[derive(Clone, Copy, PartialEq, Eq, Default)]
pub struct RunSecret(pub [u64; 2]);

impl fmt::Debug for RunSecret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Never printed.
        f.write_str("RunSecret(..)")
    }
}

impl RunSecret {
    /// Length of [`RunSecret::to_hex`].
    pub const HEX_LEN: usize = 32;

    /// A fresh secret from the OS random source.
    pub fn generate() -> Result<Self, MessagesError> {
        let mut bytes = [0u8; 16];
        getrandom::fill(&mut bytes).map_err(|e| MessagesError::Random(e.to_string()))?;
        let (a, b) = bytes.split_at(8);
        let word = |s: &[u8]| {
            let mut w = [0u8; 8];
            w.copy_from_slice(s);
            u64::from_le_bytes(w)
        };
        Ok(Self([word(a), word(b)]))
    }

    /// 32 lower-case hex digits (what the coordinator writes into an agent's stdin).
    pub fn to_hex(&self) -> String {
        format!("{:016x}{:016x}", self.0[0], self.0[1])
    }

    /// Parses [`RunSecret::to_hex`] (surrounding whitespace ignored).
    pub fn from_hex(s: &str) -> Result<Self, MessagesError> {
        let s = s.trim();
        if s.len() != Self::HEX_LEN || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(MessagesError::InvalidSecret("needs exactly 32 hex digits"));
        }
        let word = |t: &str| {
            u64::from_str_radix(t, 16).map_err(|_| MessagesError::InvalidSecret("not hex"))
        };
        Ok(Self([word(&s[..16])?, word(&s[16..])?]))
    }

    /// Whether `wire` (a message's `secret` field) is this secret (compared without an early
    /// exit).
    pub fn matches(&self, wire: &[u64; 2]) -> bool {
        ((self.0[0] ^ wire[0]) | (self.0[1] ^ wire[1])) == 0
    }
}

/// The topics of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// Coordinator → agents: [`TickState`] (publish-subscribe) and its wake-up event.
    Tick,
    /// Agents → coordinator: [`ControlMsg`] (publish-subscribe) and its wake-up event.
    Control,
    /// Coordinator → agents: the accepted plans, a blackboard of [`PlanEntry`] keyed by
    /// [`plan_key`].
    Plans,
}

impl Topic {
    /// The last component of the service name.
    pub fn as_str(self) -> &'static str {
        match self {
            Topic::Tick => "tick",
            Topic::Control => "control",
            Topic::Plans => "plans",
        }
    }
}

/// The service-name string of `topic` in run `run`: `localgames/v<PROTOCOL_VERSION>/<run>/<topic>`.
pub fn service_name_string(run: &RunId, topic: Topic) -> String {
    format!(
        "localgames/v{PROTOCOL_VERSION}/{}/{}",
        run.as_str(),
        topic.as_str()
    )
}

/// The iceoryx2 service name of `topic` in run `run` (see [`service_name_string`]). This is
/// the only function that builds service names.
pub fn service_name(run: &RunId, topic: Topic) -> Result<ServiceName, MessagesError> {
    let name = service_name_string(run, topic);
    ServiceName::new(&name).map_err(|e| MessagesError::InvalidName {
        name,
        reason: format!("{e:?}"),
    })
}

/// The Zenoh key of a topic's messages about robot `robot` (`.../control/3`,
/// `.../plans/3`), or, for `None`, the topic's key (`.../tick`; with `/*` appended, the
/// wildcard of every robot's key). Built from [`service_name_string`], so both transports
/// name a run's traffic the same way.
pub fn zenoh_key(run: &RunId, topic: Topic, robot: Option<u32>) -> String {
    let base = service_name_string(run, topic);
    match robot {
        Some(r) => format!("{base}/{r}"),
        None => base,
    }
}

/// The Zenoh liveliness token of robot `robot`'s agent (`Some`) or of the coordinator
/// (`None`): `localgames/v7/<run-id>/alive/agent/3`, `.../alive/coordinator`.
pub fn zenoh_alive_key(run: &RunId, robot: Option<u32>) -> String {
    let base = format!("localgames/v{PROTOCOL_VERSION}/{}/alive", run.as_str());
    match robot {
        Some(r) => format!("{base}/agent/{r}"),
        None => format!("{base}/coordinator"),
    }
}

/// The iceoryx2 file prefix of run `run`: `lg_<run>_`. Every shared-memory segment of the run
/// is `/dev/shm/<prefix>...`, every other file under the iceoryx2 root path starts with it.
pub fn iceoryx_prefix(run: &RunId) -> String {
    format!("lg_{}_", run.as_str())
}

/// The iceoryx2 configuration of run `run`: [`Config::default`] (no configuration files are
/// read) with the per-run file prefix [`iceoryx_prefix`].
pub fn iceoryx_config(run: &RunId) -> Result<Config, MessagesError> {
    let prefix = iceoryx_prefix(run);
    let mut cfg = Config::default();
    cfg.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|e| MessagesError::InvalidName {
            name: prefix.clone(),
            reason: format!("{e:?}"),
        })?;
    Ok(cfg)
}

/// What a [`TickState`] asks the agents to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum TickCommand {
    /// Plan tick [`TickState::tick`].
    Tick = 0,
    /// The run is over: exit.
    Stop = 1,
}

impl TickCommand {
    /// Decodes a wire value.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Tick),
            1 => Some(Self::Stop),
            _ => None,
        }
    }
}

/// The fixed part of a tick-service sample (its iceoryx2 user header): everything but the
/// per-robot entries, which follow as a slice of exactly `n_robots` [`RobotTick`]s.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("localgames.v7.TickHeader")]
pub struct TickHeader {
    /// [`PROTOCOL_VERSION`].
    pub protocol: u32,
    /// A [`TickCommand`] code.
    pub command: u32,
    /// Tick number `k` (0-based).
    pub tick: u64,
    /// Number of robots `N` of the run (and of [`RobotTick`] entries in the sample).
    pub n_robots: u32,
    /// State dimension `n`.
    pub state_dim: u32,
    /// Control dimension `m`.
    pub control_dim: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The run's [`RunSecret`] (agents discard a tick state without it).
    pub secret: [u64; 2],
}

/// One robot's entry of a tick state (an element of the tick service's slice payload).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("localgames.v7.RobotTick")]
pub struct RobotTick {
    /// True state at tick `k` (`state_dim` valid entries).
    pub state: [f64; MAX_STATE],
    /// Control applied over tick `k-1` (`control_dim` valid entries; zeros at tick 0).
    pub last_control: [f64; MAX_CONTROL],
    /// 1 when the coordinator accepted this robot's control for tick `k-1` (so its
    /// [`PlanEntry`] of tick `k-1` exists and may be used), else 0. Always 0 at tick 0.
    pub reported: u32,
    /// 1 when the robot is *inert* (protocol v7): its agent is dead, or the coordinator
    /// accepted none of its controls over the last [`INERT_AFTER_MISSES`] ticks; it then gets
    /// the model's fallback control (brake / hover) and the other agents plan with it as a
    /// static obstacle (see *Inert robots* in the crate documentation). Else 0.
    pub inert: u32,
}

impl RobotTick {
    /// Whether [`RobotTick::inert`] is set.
    pub fn is_inert(&self) -> bool {
        self.inert == 1
    }
}

/// A robot is marked [`RobotTick::inert`] when the coordinator accepted none of its controls
/// over this many consecutive ticks (its agent is alive but unresponsive), or at once when its
/// agent is dead.
pub const INERT_AFTER_MISSES: u32 = 3;

/// Coordinator → agents, once per tick: the true state of every robot. Over shared memory
/// it is one sample of the tick service: [`TickState::head`] as the user header and
/// [`TickState::robots`] as the slice payload, sized by the run's N (the publisher is created
/// with room for exactly N entries), so N is not bounded by the payload type.
///
/// Robot `j`'s state is `robots[j].state[..state_dim]`; its control applied over the previous
/// tick is `robots[j].last_control[..control_dim]`. The header's fields are reachable
/// directly (`ts.tick`) through `Deref`.
#[derive(Debug, Clone, Default)]
pub struct TickState {
    /// The fixed part.
    pub head: TickHeader,
    /// One entry per robot (`head.n_robots` of them in every tick state that is sent).
    pub robots: Vec<RobotTick>,
}

impl core::ops::Deref for TickState {
    type Target = TickHeader;
    fn deref(&self) -> &TickHeader {
        &self.head
    }
}

impl core::ops::DerefMut for TickState {
    fn deref_mut(&mut self) -> &mut TickHeader {
        &mut self.head
    }
}

impl TickState {
    /// A tick-0 message of the current protocol version without robots.
    pub fn zeroed() -> Self {
        Self {
            head: TickHeader {
                protocol: PROTOCOL_VERSION,
                command: TickCommand::Tick as u32,
                ..TickHeader::default()
            },
            robots: Vec::new(),
        }
    }

    /// A tick-0 message of `n` all-zero robots (`n_robots = n`).
    pub fn with_robots(n: usize) -> Self {
        let mut ts = Self::zeroed();
        ts.set_robots(n);
        ts
    }

    /// Resizes [`TickState::robots`] to `n` entries (new ones zero) and sets `n_robots`.
    pub fn set_robots(&mut self, n: usize) {
        self.robots.resize(n, RobotTick::default());
        self.head.n_robots = u32::try_from(n).unwrap_or(u32::MAX);
    }

    /// Replaces this tick state by `head` and `robots` (one copy of the entries, no
    /// allocation once the buffer has grown to the run's N).
    pub fn assign(&mut self, head: &TickHeader, robots: &[RobotTick]) {
        self.head = *head;
        self.robots.clear();
        self.robots.extend_from_slice(robots);
    }

    /// The decoded command, `None` for an unknown code.
    pub fn command(&self) -> Option<TickCommand> {
        self.head.command()
    }
}

impl TickHeader {
    /// The decoded command, `None` for an unknown code.
    pub fn command(&self) -> Option<TickCommand> {
        TickCommand::from_code(self.command)
    }
}

/// The blackboard key of robot `robot`'s plan of tick `tick`: `2 * robot + tick % 2`. Two
/// entries per robot, by tick parity, so that writing tick `k`'s plans never touches the
/// tick-`k-1` plans agents may still be reading (see the protocol above).
pub fn plan_key(robot: u32, tick: u64) -> u32 {
    robot.saturating_mul(2).saturating_add((tick % 2) as u32)
}

/// Number of blackboard entries of a run of `n_robots` robots.
pub fn plan_keys(n_robots: usize) -> u32 {
    u32::try_from(2 * n_robots.min(MAX_ROBOTS)).unwrap_or(u32::MAX)
}

/// Coordinator → agents, one blackboard entry per robot and tick parity ([`plan_key`]): the
/// planned control trajectory robot [`PlanEntry::robot`] sent with its accepted control of
/// tick [`PlanEntry::tick`]. Readers check robot, tick, protocol and secret, so a stale entry
/// (of tick `k-2`) or a never-written one is never taken for a tick-`k-1` plan.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("localgames.v7.PlanEntry")]
pub struct PlanEntry {
    /// [`PROTOCOL_VERSION`] (0 in an entry never written).
    pub protocol: u32,
    /// Robot whose plan this is.
    pub robot: u32,
    /// Tick the plan belongs to.
    pub tick: u64,
    /// Control dimension `m`.
    pub control_dim: u32,
    /// Number of valid steps in [`PlanEntry::plan`] (the horizon `T`, 0 when there is no plan).
    pub plan_len: u32,
    /// The run's [`RunSecret`].
    pub secret: [u64; 2],
    /// The planned control trajectory `u_k..u_{k+T-1}`, step-major.
    pub plan: [[f64; MAX_CONTROL]; MAX_HORIZON],
}

impl PlanEntry {
    /// An entry that was never written (protocol 0: no reader accepts it).
    pub fn empty() -> Self {
        Self {
            protocol: 0,
            robot: 0,
            tick: 0,
            control_dim: 0,
            plan_len: 0,
            secret: [0; 2],
            plan: [[0.0; MAX_CONTROL]; MAX_HORIZON],
        }
    }

    /// The entry of `msg`'s plan (robot, tick, plan as sent), stamped with the run's secret.
    pub fn from_control(msg: &ControlHeader, secret: &RunSecret) -> Self {
        Self {
            protocol: PROTOCOL_VERSION,
            robot: msg.robot,
            tick: msg.tick,
            control_dim: msg.control_dim,
            plan_len: msg.plan_len.min(MAX_HORIZON as u32),
            secret: secret.0,
            plan: msg.plan,
        }
    }

    /// Whether this entry is robot `robot`'s plan of tick `tick` in the run with `secret`.
    pub fn is_plan_of(&self, robot: u32, tick: u64, secret: &RunSecret) -> bool {
        self.protocol == PROTOCOL_VERSION
            && self.robot == robot
            && self.tick == tick
            && secret.matches(&self.secret)
    }

    /// Copies robot `robot`'s plan of tick `tick` (`t` steps of `m` controls, step-major) into
    /// `out` if this entry is that plan ([`PlanEntry::is_plan_of`]) with exactly that shape;
    /// returns whether it did (`out` is untouched otherwise).
    pub fn copy_plan_of(
        &self,
        robot: u32,
        tick: u64,
        secret: &RunSecret,
        (t, m): (usize, usize),
        out: &mut [f64],
    ) -> bool {
        if !self.is_plan_of(robot, tick, secret)
            || self.plan_len as usize != t
            || self.control_dim as usize != m
            || t > MAX_HORIZON
            || m > MAX_CONTROL
            || out.len() != t * m
        {
            return false;
        }
        for (step, src) in out.chunks_exact_mut(m).zip(&self.plan) {
            step.copy_from_slice(&src[..m]);
        }
        true
    }
}

/// What a [`ControlMsg`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ControlKind {
    /// The agent has created all its ports and waits for tick 0.
    Ready = 0,
    /// A control for [`ControlMsg::tick`].
    Control = 1,
}

impl ControlKind {
    /// Decodes a wire value.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Ready),
            1 => Some(Self::Control),
            _ => None,
        }
    }
}

/// How the control of a [`ControlMsg`] was obtained: the wire codes of the statuses an agent
/// reports. The typed status the rest of the system uses is `runlog::AgentStatus`, which maps
/// to and from these codes; a new status needs a new code here (the next free number) and
/// its arm in [`ControlStatus::from_code`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ControlStatus {
    /// The local game converged.
    Converged = 0,
    /// Iteration cap reached; the finite best point was applied
    /// (its residual is no worse than the warm start's).
    MaxIterations = 1,
    /// Time budget exhausted; the finite best point was applied
    /// (its residual is no worse than the warm start's).
    OutOfTime = 2,
    /// The line search stalled; the finite best point was applied
    /// (its residual is no worse than the warm start's).
    LineSearchStalled = 3,
    /// The solve was rejected (see [`ControlStatus::ShiftedPlan`]) and the agent had no
    /// previous plan: the model's safe fallback control (brake / hover) was applied.
    Fallback = 4,
    /// No game was solved: the `none` method's PD controller toward the goal.
    NoGame = 5,
    /// The solve was rejected (error, non-finite values, or not converged with a residual
    /// worse than the warm start's): the agent's previous plan shifted by one step was
    /// applied (the brake/hover fallback, [`ControlStatus::Fallback`], when it had none).
    ShiftedPlan = 6,
    /// The first-order conditions hold but the second-order Nash certificate failed (a
    /// saddle: some player could lower its cost by deviating alone); judged like a
    /// non-converged solve, and here applied (its residual is no worse than the warm start's).
    Saddle = 7,
}

/// What the agent's safety filter did ([`ControlMsg::filter`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum FilterCode {
    /// No filter in this scenario.
    Off = 0,
    /// The game's control satisfied every constraint.
    Unchanged = 1,
    /// The control is the filter QP's solution.
    Modified = 2,
    /// The QP was infeasible: the braking fallback was published.
    Infeasible = 3,
}

impl FilterCode {
    /// Decodes a wire value.
    pub fn from_code(code: u32) -> Option<Self> {
        Some(match code {
            0 => Self::Off,
            1 => Self::Unchanged,
            2 => Self::Modified,
            3 => Self::Infeasible,
            _ => return None,
        })
    }
}

impl ControlStatus {
    /// Decodes a wire value.
    pub fn from_code(code: u32) -> Option<Self> {
        Some(match code {
            0 => Self::Converged,
            1 => Self::MaxIterations,
            2 => Self::OutOfTime,
            3 => Self::LineSearchStalled,
            4 => Self::Fallback,
            5 => Self::NoGame,
            6 => Self::ShiftedPlan,
            7 => Self::Saddle,
            _ => return None,
        })
    }
}

/// Wall-clock durations (nanoseconds, `std::time::Instant`) of the phases of one agent tick.
/// The run log stores it as it arrives (serde: `timings.bin`), so the phases are named once.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[repr(C)]
#[type_name("localgames.v7.PhaseTimings")]
pub struct PhaseTimings {
    /// Idle: from sending the previous control until this tick's [`TickState`] was read.
    pub wait_tick_ns: u64,
    /// Reading the selected players' plans of the previous tick from the plan blackboard.
    pub wait_neighbours_ns: u64,
    /// Player selection.
    pub selection_ns: u64,
    /// Building the local game (initial states, costs, warm start).
    pub build_ns: u64,
    /// The game solve (or the PD law for method `none`).
    pub solve_ns: u64,
    /// Packing this tick's [`ControlMsg`] (sending it follows immediately).
    pub publish_ns: u64,
    /// CPU time of the agent's thread during the solve (`CLOCK_THREAD_CPUTIME_ID`): with more
    /// agents than cores, `solve_ns - solve_cpu_ns` is time spent preempted.
    pub solve_cpu_ns: u64,
    /// CPU time of the agent's thread from reading the [`TickState`] until the control was
    /// ready (plan reads, selection, build, solve, filter).
    pub compute_cpu_ns: u64,
    /// The safety filter (0 when it is off).
    pub filter_ns: u64,
    /// [`clock::monotonic_ns`] when the agent had read this tick's [`TickState`] (the same
    /// clock as the coordinator's publish time, so their difference is the wake-up latency).
    pub received_at_ns: u64,
    /// [`clock::monotonic_ns`] right before the [`ControlMsg`] was sent.
    pub sent_at_ns: u64,
    /// CPU time of the agent's thread for the whole tick apart from sending the control:
    /// waking up, reading the [`TickState`], the plan reads and the compute. Summed over the
    /// agents it is the CPU a tick costs on the machine (besides the coordinator's).
    pub tick_cpu_ns: u64,
}

/// The fixed part of a control-service sample (its iceoryx2 user header): everything of a
/// [`ControlMsg`] but the selection, which follows as a slice of exactly `n_selected`
/// [`SelectedPlayer`]s.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("localgames.v7.ControlHeader")]
pub struct ControlHeader {
    /// [`PROTOCOL_VERSION`].
    pub protocol: u32,
    /// A [`ControlKind`] code.
    pub kind: u32,
    /// Sending robot's id.
    pub robot: u32,
    /// A [`ControlStatus`] code.
    pub status: u32,
    /// Tick the control belongs to; the coordinator discards a control of any other tick.
    pub tick: u64,
    /// The run's [`RunSecret`] (the coordinator discards a message without it).
    pub secret: [u64; 2],
    /// Messages this agent has discarded so far (tick states and plan entries without the
    /// run's secret or from another publisher than the coordinator's); the coordinator adds
    /// the last count of each agent to `summary.json` `rejected_messages`.
    pub rejected_inputs: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Newton iterations of the solve.
    pub iterations: u32,
    /// Number of selected players (entries of [`ControlMsg::selected`], and of the sample's
    /// slice: a sample whose slice has another length is rejected).
    pub n_selected: u32,
    /// Robots within the communication radius (the selection's candidates).
    pub n_candidates: u32,
    /// Selected players whose warm start came from their broadcast plan.
    pub n_warm_started: u32,
    /// Infinity norm of the first-order conditions at the returned point (0 for `none`).
    pub residual: f64,
    /// Control to apply over this tick (`control_dim` valid entries), after the safety filter.
    pub control: [f64; MAX_CONTROL],
    /// A [`FilterCode`]: what the safety filter did to the game's control.
    pub filter: u32,
    /// `||control - game control||`, the filter's change (0 unless it modified the control).
    pub filter_change: f64,
    /// From reading the [`TickState`] until the control was ready (before publishing), ns.
    pub latency_ns: u64,
    /// Phase breakdown of this tick.
    pub timings: PhaseTimings,
    /// Control dimension `m` of [`ControlMsg::plan`].
    pub control_dim: u32,
    /// Number of valid steps in [`ControlMsg::plan`] (the horizon `T`, 0 when there is none).
    pub plan_len: u32,
    /// The agent's planned control trajectory `u_k..u_{k+T-1}`, step-major: the coordinator
    /// writes it into the plan blackboard when it accepts this control.
    pub plan: [[f64; MAX_CONTROL]; MAX_HORIZON],
}

/// One selected player of a [`ControlMsg`] (an element of the control service's slice
/// payload).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("localgames.v7.SelectedPlayer")]
pub struct SelectedPlayer {
    /// The player's robot id.
    pub id: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Its selection score.
    pub score: f64,
}

/// Agent → coordinator, once per tick: the control to apply and how it was obtained. Over
/// shared memory it is one sample of the control service: [`ControlMsg::head`] as the user
/// header and [`ControlMsg::selected`] as the slice payload (at most N - 1 players, the full
/// game's). The header's fields are reachable directly (`msg.robot`) through `Deref`.
#[derive(Debug, Clone)]
pub struct ControlMsg {
    /// The fixed part (`head.n_selected == selected.len()` in every message an agent sends).
    pub head: ControlHeader,
    /// The selected players, most significant first.
    pub selected: Vec<SelectedPlayer>,
}

impl core::ops::Deref for ControlMsg {
    type Target = ControlHeader;
    fn deref(&self) -> &ControlHeader {
        &self.head
    }
}

impl core::ops::DerefMut for ControlMsg {
    fn deref_mut(&mut self) -> &mut ControlHeader {
        &mut self.head
    }
}

impl Default for ControlHeader {
    fn default() -> Self {
        Self::zeroed()
    }
}

impl ControlMsg {
    /// An all-zero message of the current protocol version without players.
    pub fn zeroed() -> Self {
        Self {
            head: ControlHeader::zeroed(),
            selected: Vec::new(),
        }
    }

    /// Resets this message to [`ControlMsg::zeroed`], keeping the selection's buffer.
    pub fn reset(&mut self) {
        self.head = ControlHeader::zeroed();
        self.selected.clear();
    }

    /// Replaces this message by `head` and `selected` (no allocation once the buffer has
    /// grown).
    pub fn assign(&mut self, head: &ControlHeader, selected: &[SelectedPlayer]) {
        self.head = *head;
        self.selected.clear();
        self.selected.extend_from_slice(selected);
    }

    /// Sets the selection (and `n_selected`).
    pub fn set_selection(&mut self, players: impl IntoIterator<Item = (u32, f64)>) {
        self.selected.clear();
        self.selected
            .extend(players.into_iter().map(|(id, score)| SelectedPlayer {
                id,
                reserved: 0,
                score,
            }));
        self.head.n_selected = u32::try_from(self.selected.len()).unwrap_or(u32::MAX);
    }

    /// The ids of the selected players.
    pub fn selected_ids(&self) -> Vec<u32> {
        self.selected.iter().map(|p| p.id).collect()
    }

    /// The selection score of each selected player.
    pub fn selected_scores(&self) -> Vec<f64> {
        self.selected.iter().map(|p| p.score).collect()
    }
}

impl ControlHeader {
    /// An all-zero header of the current protocol version.
    pub fn zeroed() -> Self {
        Self {
            protocol: PROTOCOL_VERSION,
            kind: ControlKind::Control as u32,
            robot: 0,
            status: ControlStatus::Fallback as u32,
            tick: 0,
            secret: [0; 2],
            rejected_inputs: 0,
            reserved: 0,
            iterations: 0,
            n_selected: 0,
            n_candidates: 0,
            n_warm_started: 0,
            residual: 0.0,
            control: [0.0; MAX_CONTROL],
            filter: FilterCode::Off as u32,
            filter_change: 0.0,
            latency_ns: 0,
            timings: PhaseTimings::default(),
            control_dim: 0,
            plan_len: 0,
            plan: [[0.0; MAX_CONTROL]; MAX_HORIZON],
        }
    }

    /// The decoded kind, `None` for an unknown code.
    pub fn kind(&self) -> Option<ControlKind> {
        ControlKind::from_code(self.kind)
    }

    /// The decoded status, `None` for an unknown code.
    pub fn status(&self) -> Option<ControlStatus> {
        ControlStatus::from_code(self.status)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_validated() {
        assert!(RunId::new("abc-123").is_ok());
        assert!(RunId::new("").is_err());
        assert!(RunId::new("ABC").is_err());
        assert!(RunId::new("a/b").is_err());
        assert!(RunId::new(&"a".repeat(33)).is_err());
        let generated = RunId::generate().expect("OS random source");
        assert!(RunId::new(generated.as_str()).is_ok(), "{generated}");
        assert_ne!(RunId::generate().ok(), RunId::generate().ok());
    }

    #[test]
    fn names_contain_run_and_version() -> Result<(), MessagesError> {
        let run = RunId::new("r1")?;
        assert_eq!(
            service_name_string(&run, Topic::Tick),
            "localgames/v7/r1/tick"
        );
        service_name(&run, Topic::Plans)?;
        assert_eq!(plan_key(3, 7), 7);
        assert_eq!(plan_key(3, 8), 6);
        let cfg = iceoryx_config(&run)?;
        assert_eq!(cfg.global.prefix.as_bytes(), b"lg_r1_");
        assert_eq!(
            zenoh_key(&run, Topic::Control, Some(3)),
            "localgames/v7/r1/control/3"
        );
        assert_eq!(zenoh_key(&run, Topic::Tick, None), "localgames/v7/r1/tick");
        assert_eq!(
            zenoh_alive_key(&run, Some(2)),
            "localgames/v7/r1/alive/agent/2"
        );
        assert_eq!(
            zenoh_alive_key(&run, None),
            "localgames/v7/r1/alive/coordinator"
        );
        Ok(())
    }

    #[test]
    fn secrets_are_random_and_round_trip_through_hex() -> Result<(), MessagesError> {
        let a = RunSecret::generate()?;
        let b = RunSecret::generate()?;
        assert_ne!(a, b);
        assert_ne!(a, RunSecret::default());
        assert_eq!(RunSecret::from_hex(&format!("{}\n", a.to_hex()))?, a);
        assert!(a.matches(&a.0) && !a.matches(&b.0) && !a.matches(&[0, 0]));
        assert!(RunSecret::from_hex("abc").is_err());
        assert!(RunSecret::from_hex(&"g".repeat(32)).is_err());
        assert_eq!(format!("{a:?}"), "RunSecret(..)");
        Ok(())
    }

    #[test]
    fn codes_round_trip() {
        for s in [
            ControlStatus::Converged,
            ControlStatus::MaxIterations,
            ControlStatus::OutOfTime,
            ControlStatus::LineSearchStalled,
            ControlStatus::Fallback,
            ControlStatus::NoGame,
            ControlStatus::ShiftedPlan,
            ControlStatus::Saddle,
        ] {
            assert_eq!(ControlStatus::from_code(s as u32), Some(s));
        }
        assert_eq!(ControlStatus::from_code(99), None);
        assert_eq!(TickCommand::from_code(1), Some(TickCommand::Stop));
        assert_eq!(ControlKind::from_code(1), Some(ControlKind::Control));
    }
}
