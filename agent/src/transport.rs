//! The agent's side of the lockstep protocol (see the `messages` crate) behind one small
//! interface, [`AgentTransport`], with two implementations: iceoryx2 shared memory
//! ([`crate::ipc::AgentPorts`], the default, zero-copy) and Zenoh
//! ([`crate::zenoh::ZenohAgent`], `--transport zenoh`, for agents on other hosts).
//!
//! The operations are the protocol's, not a transport's: announce readiness, wait for tick
//! `k`, publish this robot's broadcast, collect the neighbours' broadcasts of tick `k-1`,
//! publish the control. Provenance (the run's secret, the protocol version) is checked by
//! each implementation before a message reaches the planner.

use std::time::{Duration, Instant};

use anyhow::Result;
use messages::{Broadcast, ControlMsg, TickState};

/// Why [`AgentTransport::wait_tick`] returned without a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// A new tick is in the buffer.
    Tick,
    /// The coordinator asked to stop.
    Stop,
    /// SIGINT/SIGTERM (e.g. the parent-death signal).
    Terminated,
    /// The coordinator is gone (its process, or, over Zenoh, its liveliness token).
    ParentGone,
}

/// The agent's view of the protocol. All methods run on the agent's one thread.
pub trait AgentTransport {
    /// Announces that every port exists (the coordinator waits for N of these).
    fn send_ready(&self) -> Result<()>;

    /// Waits until a [`TickState`] newer than `after` (or a stop command) is in `buf`. Only
    /// the newest pending tick is kept.
    fn wait_tick(&self, after: Option<u64>, buf: &mut TickState) -> Result<Wake>;

    /// Publishes this agent's broadcast (before its control: the determinism rule).
    fn send_broadcast(&self, msg: &Broadcast) -> Result<()>;

    /// Moves every pending broadcast into `slots` (see [`store_broadcast`]) without waiting.
    fn drain_broadcasts(&self, slots: &mut [Option<Box<Broadcast>>]) -> Result<()>;

    /// Publishes a control message (with the run's secret) and wakes the coordinator.
    fn send_control(&self, msg: &ControlMsg) -> Result<()>;

    /// Messages discarded so far (reported in every control message).
    fn rejected(&self) -> u32;

    /// How long [`AgentTransport::collect_broadcasts`] waits for a broadcast that the
    /// protocol says has been sent. Shared memory delivers inside `send()`, so a short guard
    /// suffices; a network delivers it reliably but later.
    fn broadcast_grace(&self) -> Duration;

    /// Drains broadcasts until every robot `j` with `expected(j)` has one of tick `tick`, or
    /// [`AgentTransport::broadcast_grace`] has passed. Returns the number still missing.
    fn collect_broadcasts(
        &self,
        slots: &mut [Option<Box<Broadcast>>],
        tick: u64,
        expected: &dyn Fn(usize) -> bool,
    ) -> Result<usize> {
        let start = Instant::now();
        let grace = self.broadcast_grace();
        loop {
            self.drain_broadcasts(slots)?;
            let missing = (0..slots.len() / 2)
                .filter(|&j| expected(j) && broadcast_of(slots, j, tick).is_none())
                .count();
            if missing == 0 || start.elapsed() >= grace {
                return Ok(missing);
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

/// Stores a received broadcast (already checked for protocol and secret) in `slots`: two
/// slots per robot, indexed by tick parity (`slots[2 * robot + tick % 2]`). While an agent
/// handles tick `k` only broadcasts of ticks `k-1` and `k` can be in flight (tick `k+1` is
/// not published before this agent's control of tick `k`), so the broadcast of `k-1` is
/// never overwritten by a fast neighbour's broadcast of `k`. Returns `false` (reject) for a
/// robot outside the run.
pub fn store_broadcast(slots: &mut [Option<Box<Broadcast>>], sample: &Broadcast) -> bool {
    let idx = (sample.robot as usize)
        .saturating_mul(2)
        .saturating_add((sample.tick % 2) as usize);
    if idx >= slots.len() {
        return false;
    }
    match &mut slots[idx] {
        Some(b) if b.tick >= sample.tick => {}
        Some(b) => **b = *sample,
        slot @ None => *slot = Some(Box::new(*sample)),
    }
    true
}

/// The broadcast of robot `robot` for tick `tick`, if it is in `slots`.
pub fn broadcast_of(
    slots: &[Option<Box<Broadcast>>],
    robot: usize,
    tick: u64,
) -> Option<&Broadcast> {
    slots
        .get(2 * robot + (tick % 2) as usize)?
        .as_deref()
        .filter(|b| b.tick == tick)
}
