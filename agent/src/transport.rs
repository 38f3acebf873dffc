//! The agent's side of the lockstep protocol (see the `messages` crate) behind one small
//! interface, [`AgentTransport`], with two implementations: iceoryx2 shared memory
//! ([`crate::ipc::AgentPorts`], the default, zero-copy) and Zenoh
//! ([`crate::zenoh::ZenohAgent`], `--transport zenoh`, for agents on other hosts); tests
//! add an in-process one (`localgames-tests`' `inproc`, run through [`crate::run_over`]).
//!
//! The operations are the protocol's, not a transport's: announce readiness, wait for tick
//! `k`, read the plan of robot `j` for tick `k-1`, publish the control (which carries this
//! robot's plan). Provenance (the run's secret, the protocol version) is checked by each
//! implementation before a message reaches the planner.

use anyhow::Result;
use messages::{ControlMsg, RunId, RunSecret, TickState};

/// Who this agent is, in which run: what every transport needs to open its ports.
#[derive(Debug)]
pub struct Seat {
    /// The run (its id names every service and key).
    pub run: RunId,
    /// This robot's index.
    pub robot: u32,
    /// Robots in the run.
    pub n_robots: usize,
    /// The coordinator's pid, when it is this process's parent (`--parent-pid`).
    pub parent_pid: Option<u32>,
    /// The key from this agent's credentials: over shared memory the run secret, which every
    /// message of the run carries; over Zenoh this robot's own key
    /// ([`messages::auth::robot_key`]), which authenticates its messages and is never sent.
    pub secret: RunSecret,
}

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

    /// Reads the plan of robot `robot` for tick `tick` into `out` (`t * m` values,
    /// step-major) and returns whether there was one: exactly that robot and tick, of this
    /// run (secret) and protocol, with `t` steps of `m` controls. `out` is untouched
    /// otherwise.
    fn read_plan(&self, robot: u32, tick: u64, t: usize, m: usize, out: &mut [f64]) -> bool;

    /// Publishes a control message (with the run's secret) and wakes the coordinator.
    fn send_control(&self, msg: &ControlMsg) -> Result<()>;

    /// Messages discarded so far (reported in every control message).
    fn rejected(&self) -> u32;
}
