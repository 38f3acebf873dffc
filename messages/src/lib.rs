//! # messages — the localgames wire protocol
//!
//! The `#[repr(C)]` payloads exchanged over iceoryx2 shared memory between the
//! `coordinator` and the `agent` processes, the protocol version, and the one place where
//! every service name and the per-run iceoryx2 configuration are built
//! ([`service_name`], [`iceoryx_config`]). No serialization happens on the hot path: the
//! payloads derive iceoryx2's [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend) and are written into shared memory as they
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
//! **Provenance.** Every message carries the run's secret (over shared memory; over Zenoh the
//! secret field is zero and [`auth`] authenticates each payload under per-robot keys
//! instead); a message without it, of another protocol version, or (a control) from another
//! publisher than its robot's bound one is discarded and counted, never applied and never
//! fatal. Agents take tick states only from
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

pub mod auth;
pub mod clock;
mod control;
pub mod logging;
mod names;
mod plan;
mod run;
pub mod signals;
mod tick;
pub mod wire;

// One module per direction of the protocol (and one for what names a run); the types are
// used as `messages::X`, so every module's items are re-exported here.
pub use control::{
    ControlHeader, ControlKind, ControlMsg, ControlStatus, FilterCode, PhaseTimings, SelectedPlayer,
};
pub use names::{
    Topic, iceoryx_config, iceoryx_prefix, service_name, service_name_string, zenoh_alive_key,
    zenoh_key,
};
pub use plan::{PlanEntry, plan_key, plan_keys};
pub use run::{RunId, RunSecret};
pub use tick::{INERT_AFTER_MISSES, RobotTick, TickCommand, TickHeader, TickState};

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

#[cfg(test)]
mod tests;
