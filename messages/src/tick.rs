//! Coordinator → agents, once per tick: the [`TickState`] (the true states, the last
//! controls, which were accepted, which robots are inert) and the command it carries.

use iceoryx2::prelude::ZeroCopySend;

use crate::{MAX_CONTROL, MAX_STATE, PROTOCOL_VERSION};

/// What a [`TickState`] asks the agents to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum TickCommand {
    /// Plan tick [`TickState::tick`](crate::TickState::tick).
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
    /// The run's [`RunSecret`](crate::RunSecret) (agents discard a tick state without it).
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
    /// [`PlanEntry`](crate::PlanEntry) of tick `k-1` exists and may be used), else 0. Always 0 at tick 0.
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
