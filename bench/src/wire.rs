//! What the bench's coordinator and agents share: the sample types, the variants, the
//! service names and which plan an agent reads at a tick.

use anyhow::Result;
use clap::ValueEnum;
use iceoryx2::prelude::*;
use messages::{PROTOCOL_VERSION, PlanEntry, RunId, RunSecret, Topic, service_name_string};
use serde::{Deserialize, Serialize};

/// The agents' longest single wait (as in production).
pub(crate) const WAIT_SLICE: std::time::Duration = std::time::Duration::from_millis(200);
/// Horizon and control dimension of the plans read (grid10x10's T = 20, double integrator).
pub(crate) const PLAN_T: usize = 20;
pub(crate) const PLAN_M: usize = 2;
/// Ticks left out at the start of every run (caches, page faults).
pub(crate) const WARMUP: u64 = 10;
/// The robot of a ready reply's tick field.
pub(crate) const READY: u64 = u64::MAX;

/// The tick sample: the size of today's `TickState` at 128 robots (16.5 kB), so that the
/// copy an agent makes of it costs what it costs in production.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("localgames.bench.Tick")]
pub struct BenchTick {
    /// Tick number.
    pub tick: u64,
    /// 1: stop.
    pub stop: u64,
    /// `CLOCK_MONOTONIC` just before the publish, ns.
    pub pub_ns: u64,
    /// Payload ballast.
    pub ballast: [u8; 16_544],
}

impl BenchTick {
    pub(crate) fn zeroed() -> Self {
        Self {
            tick: 0,
            stop: 0,
            pub_ns: 0,
            ballast: [0; 16_544],
        }
    }
}

/// An agent's reply (the size of a `ControlMsg`, about 2.3 kB).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("localgames.bench.Reply")]
pub struct BenchReply {
    /// Robot.
    pub robot: u32,
    /// Whether the plan read found the plan of the previous tick (1) or not (0).
    pub found: u32,
    /// Tick, or [`READY`].
    pub tick: u64,
    /// `CLOCK_MONOTONIC` when the tick sample was in hand, ns.
    pub wake_ns: u64,
    /// Thread CPU from entering the wait to holding the sample (the leaders' relay
    /// included), ns.
    pub wake_cpu_ns: u64,
    /// Wall time of the plan read (an open included), ns.
    pub read_ns: u64,
    /// Thread CPU of the plan read (an open included), ns.
    pub read_cpu_ns: u64,
    /// Wall time of opening a plan service this tick (0: none opened), ns.
    pub open_ns: u64,
    /// Thread CPU of the whole tick but the reply's send, ns.
    pub tick_cpu_ns: u64,
    /// Payload ballast.
    pub ballast: [u8; 2_240],
}

impl BenchReply {
    pub(crate) fn zeroed() -> Self {
        Self {
            robot: 0,
            found: 0,
            tick: 0,
            wake_ns: 0,
            wake_cpu_ns: 0,
            read_ns: 0,
            read_cpu_ns: 0,
            open_ns: 0,
            tick_cpu_ns: 0,
            ballast: [0; 2_240],
        }
    }
}

/// How the coordinator wakes the agents.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Wake {
    /// One notifier, N listeners, `Listener::timed_wait` (production).
    Listener,
    /// The same event, waited for in a `WaitSet`.
    Waitset,
    /// Coordinator → sqrt(N) leaders → their groups.
    Tree,
}

/// How an agent reads the plans.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Plans {
    /// One blackboard, all entry handles opened at startup (production).
    Blackboard,
    /// One publish-subscribe service per robot, opened on first use and cached.
    Services,
}

pub(crate) fn wake_name(w: Wake) -> &'static str {
    match w {
        Wake::Listener => "listener",
        Wake::Waitset => "waitset",
        Wake::Tree => "tree",
    }
}

pub(crate) fn plans_name(p: Plans) -> &'static str {
    match p {
        Plans::Blackboard => "blackboard",
        Plans::Services => "services",
    }
}

/// Name of a bench service: under the run's plans/tick service names (from `messages`).
pub(crate) fn sub_name(run: &RunId, topic: Topic, suffix: &str) -> Result<ServiceName> {
    let s = format!("{}/bench/{suffix}", service_name_string(run, topic));
    ServiceName::new(&s).map_err(|e| anyhow::anyhow!("service name {s}: {e:?}"))
}

/// The event service of group `g` of the `tree` variant.
pub(crate) fn group_name(run: &RunId, g: usize) -> Result<ServiceName> {
    sub_name(run, Topic::Tick, &format!("group{g}"))
}

/// The plan service of robot `j` of the `services` variant.
pub(crate) fn plan_service_name(run: &RunId, j: usize) -> Result<ServiceName> {
    sub_name(run, Topic::Plans, &j.to_string())
}

/// Number of groups of the `tree` variant.
pub(crate) fn groups(n: usize) -> usize {
    (n as f64).sqrt().ceil() as usize
}

/// The robot whose plan `robot` reads at `tick`: one of its grid neighbours (up to 8), a
/// new one every 5 ticks, so that an agent's cache of opened services grows to a few.
pub(crate) fn neighbour(robot: usize, tick: u64, n: usize) -> usize {
    let [rows, cols] = lab::profile::transport::grid_for(n);
    let (r, c) = (robot / cols, robot % cols);
    let mut nb = Vec::with_capacity(8);
    for dr in -1i64..=1 {
        for dc in -1i64..=1 {
            let (rr, cc) = (r as i64 + dr, c as i64 + dc);
            if (dr, dc) != (0, 0)
                && (0..rows as i64).contains(&rr)
                && (0..cols as i64).contains(&cc)
            {
                nb.push(rr as usize * cols + cc as usize);
            }
        }
    }
    let h = (robot as u64)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((tick / 5).wrapping_mul(0xBF58_476D_1CE4_E5B9));
    nb[((h >> 33) % nb.len() as u64) as usize]
}

pub(crate) fn plan_for(robot: u32, tick: u64, secret: &RunSecret) -> PlanEntry {
    let mut e = PlanEntry::empty();
    e.protocol = PROTOCOL_VERSION;
    e.robot = robot;
    e.tick = tick;
    e.control_dim = PLAN_M as u32;
    e.plan_len = PLAN_T as u32;
    e.secret = secret.0;
    e.plan[0][0] = tick as f64;
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_are_adjacent_and_vary() {
        let n = 100;
        let mut seen = std::collections::BTreeSet::new();
        for tick in 0..200 {
            let j = neighbour(55, tick, n);
            let (dr, dc) = ((j / 10) as i64 - 5, (j % 10) as i64 - 5);
            assert!(dr.abs() <= 1 && dc.abs() <= 1 && j != 55, "{j}");
            seen.insert(j);
        }
        assert!(seen.len() > 3, "{seen:?}");
        // A corner has 3 neighbours.
        for tick in 0..50 {
            assert!([1, 10, 11].contains(&neighbour(0, tick, n)));
        }
        assert_eq!(groups(100), 10);
        assert_eq!(groups(9), 3);
        assert_eq!(groups(25), 5);
    }
}
