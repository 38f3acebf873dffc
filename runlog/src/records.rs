//! The records of `log.bin` and `timings.bin` (see the crate documentation for the files).

use std::path::Path;

use messages::PhaseTimings;
use scenario::Scenario;
use serde::{Deserialize, Serialize};

use crate::AgentStatus;

/// First frame of `log.bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogHeader {
    /// [`crate::FORMAT_VERSION`].
    pub format_version: u32,
    /// The wire protocol version of the run.
    pub protocol_version: u32,
    /// The resolved scenario (explicit starts and goals, overrides applied) as TOML text
    /// (text, because bincode cannot encode every serde feature a scenario may use); see
    /// [`LogHeader::scenario`].
    pub scenario_toml: String,
    /// Number of robots `N`.
    pub n_robots: usize,
    /// State dimension `n`.
    pub state_dim: usize,
    /// Control dimension `m`.
    pub control_dim: usize,
    /// Position dimension.
    pub pos_dim: usize,
    /// Tick length, seconds.
    pub dt: f64,
}

impl LogHeader {
    /// The resolved scenario.
    pub fn scenario(&self) -> Result<Scenario, scenario::ScenarioError> {
        Scenario::parse(&self.scenario_toml, Path::new("<log header>"))
    }
}

/// One agent's part of a [`TickRecord`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentRecord {
    /// Status of the control that was applied.
    pub status: AgentStatus,
    /// Newton iterations.
    pub iterations: u32,
    /// Residual of the first-order conditions at the returned point.
    pub residual: f64,
    /// Selected players, most significant first.
    pub selected: Vec<u32>,
    /// Their selection scores.
    pub scores: Vec<f64>,
    /// Robots within the communication radius.
    pub candidates: u32,
    /// Selected players warm-started from their previous-tick plan.
    pub warm_started: u32,
    /// What the agent's safety filter did to the game's control.
    pub filter: FilterRecord,
    /// Whether the coordinator clipped the control to the actuator limits (`[limits]`) or
    /// reduced it to respect the speed limit before applying it.
    pub clipped: bool,
    /// The agent's planned control trajectory of this tick, `u_k..u_{k+T-1}` step-major
    /// (`T * m` values, its own part of the equilibrium it solved; `u_k` is the control it
    /// published before the filter): empty when no control was accepted, or with
    /// `sim.log_plans = false` (format 7).
    pub plan: Vec<f64>,
}

impl AgentRecord {
    /// The record of a robot for which nothing was solved, filtered or clipped (a fallback,
    /// a missed or dead agent): `status`, no iterations, residual NaN, no players, no plan.
    pub const fn unsolved(status: AgentStatus) -> Self {
        Self {
            status,
            iterations: 0,
            residual: f64::NAN,
            selected: Vec::new(),
            scores: Vec::new(),
            candidates: 0,
            warm_started: 0,
            filter: FilterRecord::Off,
            clipped: false,
            plan: Vec::new(),
        }
    }
}

/// The agent record of a final-state [`TrajectoryRow`]: nothing was solved after the end.
pub static AFTER_END: AgentRecord = AgentRecord::unsolved(AgentStatus::NoGame);

/// One record of a run's trajectory, in the order `coordinator export` writes them (and
/// `Run.to_pandas` in Python reads them): robot `robot` at the start of tick `tick`, one per
/// (tick, robot), then per robot its final state after the last tick (no control, the agent
/// record [`AFTER_END`]).
#[derive(Debug, Clone, Copy)]
pub struct TrajectoryRow<'a> {
    /// The tick (the number of ticks run for a final state).
    pub tick: u64,
    /// The robot.
    pub robot: usize,
    /// Its state (`n` values).
    pub state: &'a [f64],
    /// Its control over the tick (`m` values); `None` for the final state.
    pub control: Option<&'a [f64]>,
    /// Its agent's record of the tick.
    pub agent: &'a AgentRecord,
}

impl TrajectoryRow<'_> {
    /// The status name of the row: the agent's, `end` for the final state.
    pub fn status_name(&self) -> &'static str {
        match self.control {
            Some(_) => self.agent.status.name(),
            None => "end",
        }
    }
}

impl crate::RunLog {
    /// The log's [`TrajectoryRow`]s: every (tick, robot), then every robot's final state
    /// when the log has its end record.
    pub fn trajectory(&self) -> impl Iterator<Item = TrajectoryRow<'_>> + '_ {
        let (robots, n, m) = (
            self.header.n_robots,
            self.header.state_dim,
            self.header.control_dim,
        );
        let ticks = self.ticks.iter().flat_map(move |t| {
            (0..robots).map(move |r| TrajectoryRow {
                tick: t.tick,
                robot: r,
                state: &t.states[r * n..(r + 1) * n],
                control: Some(&t.controls[r * m..(r + 1) * m]),
                agent: &t.agents[r],
            })
        });
        let end = self.end.iter().flat_map(move |e| {
            (0..robots).map(move |r| TrajectoryRow {
                tick: e.ticks,
                robot: r,
                state: &e.final_states[r * n..(r + 1) * n],
                control: None,
                agent: &AFTER_END,
            })
        });
        ticks.chain(end)
    }
}

/// What the agent's safety filter did (per agent-tick, in [`AgentRecord`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum FilterRecord {
    /// No filter (scenario without `[safety]`, or no control from the agent).
    Off,
    /// The game's control satisfied every constraint and was published unchanged.
    Unchanged,
    /// The filter's QP changed the control by `change` (Euclidean norm).
    Modified {
        /// `||u_published - u_game||`.
        change: f64,
    },
    /// The QP was infeasible: the braking fallback was published, `change` away from the
    /// game's control.
    Infeasible {
        /// `||u_published - u_game||`.
        change: f64,
    },
}

impl FilterRecord {
    /// From the wire code and change of a control message; an unknown code reads as `Off`.
    pub fn from_wire(code: u32, change: f64) -> Self {
        match messages::FilterCode::from_code(code) {
            Some(messages::FilterCode::Unchanged) => Self::Unchanged,
            Some(messages::FilterCode::Modified) => Self::Modified { change },
            Some(messages::FilterCode::Infeasible) => Self::Infeasible { change },
            Some(messages::FilterCode::Off) | None => Self::Off,
        }
    }

    /// The wire code and change of a control message ([`FilterRecord::from_wire`]'s inverse).
    pub fn to_wire(self) -> (u32, f64) {
        use messages::FilterCode as C;
        let code = match self {
            Self::Off => C::Off,
            Self::Unchanged => C::Unchanged,
            Self::Modified { .. } => C::Modified,
            Self::Infeasible { .. } => C::Infeasible,
        };
        (code as u32, self.change())
    }

    /// `off`, `unchanged`, `modified` or `infeasible`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Off => "off",
            Self::Unchanged => "unchanged",
            Self::Modified { .. } => "modified",
            Self::Infeasible { .. } => "infeasible",
        }
    }

    /// The change of the control (0 when unchanged or off).
    pub fn change(self) -> f64 {
        match self {
            Self::Modified { change } | Self::Infeasible { change } => change,
            Self::Off | Self::Unchanged => 0.0,
        }
    }
}

/// One tick of `log.bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TickRecord {
    /// Tick number `k`.
    pub tick: u64,
    /// True states at the start of the tick, `N * n`, robot-major.
    pub states: Vec<f64>,
    /// Controls applied over the tick, `N * m`.
    pub controls: Vec<f64>,
    /// One entry per robot.
    pub agents: Vec<AgentRecord>,
    /// Per robot: whether this tick's state marked it inert (`messages::RobotTick::inert`:
    /// its agent dead, or no control of it accepted over the last
    /// `messages::INERT_AFTER_MISSES` ticks), so the other agents planned with it as a
    /// static obstacle (format 6).
    pub inert: Vec<bool>,
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// Every robot was at its goal.
    AllReached,
    /// The tick limit was reached.
    MaxTicks,
    /// SIGINT/SIGTERM/SIGHUP.
    Interrupted,
    /// Every agent process had exited: nothing was planning any more (appended after the
    /// earlier variants, so their encoding in `log.bin` is unchanged).
    NoAgentAlive,
    /// A robot's true state became non-finite (NaN or infinite): the run was stopped, its
    /// metrics are those of the ticks before (the coordinator exits non-zero).
    NonFiniteState,
}

/// Last frame of `log.bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EndRecord {
    /// Number of ticks run.
    pub ticks: u64,
    /// True states after the last tick, `N * n`.
    pub final_states: Vec<f64>,
    /// Whether each robot is at its goal at the end.
    pub reached: Vec<bool>,
    /// First tick at which each robot was at its goal.
    pub first_reached: Vec<Option<u64>>,
    /// Why the run ended.
    pub reason: EndReason,
}

/// A frame of `log.bin` after the header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum LogRecord {
    /// A tick.
    Tick(TickRecord),
    /// The end of the run.
    End(EndRecord),
}

/// First frame of `timings.bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingHeader {
    /// [`crate::FORMAT_VERSION`].
    pub format_version: u32,
    /// Number of robots.
    pub n_robots: usize,
    /// The run id (differs between runs).
    pub run_id: String,
}

/// One agent's timings of a tick (nanoseconds): its latency and the phase timings it sent
/// in its [`messages::ControlMsg`] (the wire's [`PhaseTimings`], stored as they are).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct AgentTiming {
    /// From reading the tick state to the control being ready.
    pub latency_ns: u64,
    /// The phases of the tick, as the agent measured them.
    pub phases: PhaseTimings,
}

impl From<&messages::ControlMsg> for AgentTiming {
    fn from(c: &messages::ControlMsg) -> Self {
        Self {
            latency_ns: c.latency_ns,
            phases: c.timings,
        }
    }
}

/// One tick of `timings.bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingRecord {
    /// Tick number.
    pub tick: u64,
    /// Coordinator: from publishing the tick state until all controls were in (or the deadline).
    pub round_trip_ns: u64,
    /// Coordinator: `CLOCK_MONOTONIC` right before publishing the tick state (compare with
    /// [`PhaseTimings::received_at_ns`]).
    pub published_at_ns: u64,
    /// Realtime mode: how late the tick was published after its wall-clock boundary
    /// `t0 + k dt` (0 in lockstep).
    pub start_lag_ns: u64,
    /// Per robot; `None` when its control was missed.
    pub agents: Vec<Option<AgentTiming>>,
}
