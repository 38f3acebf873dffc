//! Coordinator → agents, through the plan blackboard: each accepted robot's plan of the
//! previous tick ([`PlanEntry`] under [`plan_key`]).

use iceoryx2::prelude::ZeroCopySend;

use crate::{ControlHeader, MAX_CONTROL, MAX_HORIZON, MAX_ROBOTS, PROTOCOL_VERSION, RunSecret};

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
