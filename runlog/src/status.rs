//! How each robot's control of a tick was obtained: [`AgentStatus`], the one classification
//! of statuses ([`ControlSource`], [`AgentStatus::is_fallback`]) that every writer and reader
//! uses, and the mappings from the planner's and the wire's statuses.
//!
//! **Fallback** (the one definition): a tick whose applied control is *not* the result of
//! that tick's planning (neither a solve the agent accepted nor the `none` method's PD law):
//!
//! | status | who decided | control applied |
//! |---|---|---|
//! | `shifted_plan` | the agent rejected its solve | its previous plan shifted by one step |
//! | `fallback` | the agent rejected its solve and had no plan | brake / hover |
//! | `missed` | the coordinator: no control before the deadline | brake / hover |
//! | `dead` | the coordinator: the agent process is gone | brake / hover |
//!
//! [`FallbackCause`] says which of these it was; the `solver_fallback` fault of
//! `summary.json` is [`FallbackCause::Rejected`], the `fallbacks` column of a sweep's
//! `results.csv` counts every fallback.
//!
//! Adding a solver status (a new [`planner::SolveStatus`] variant) means: a variant here, its
//! arms in the `match`es of this file (the compiler lists them), and its wire code in
//! `messages::ControlStatus`.

use messages::ControlStatus;
use planner::SolveStatus;
use serde::{Deserialize, Serialize};

/// How an agent's control for a tick was obtained (or that it was missing).
///
/// The variant order is part of the `log.bin` format (bincode writes the index): append new
/// variants at the end and bump [`crate::FORMAT_VERSION`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentStatus {
    /// The local game converged.
    Converged,
    /// Iteration cap; the finite best point was applied.
    MaxIterations,
    /// Time budget; the finite best point was applied.
    OutOfTime,
    /// Line search stalled; the finite best point was applied.
    LineSearchStalled,
    /// The agent rejected its solve and had no previous plan: it sent the brake/hover control.
    Fallback,
    /// Method `none` (PD law, no game).
    NoGame,
    /// No control arrived before the deadline: the coordinator applied the fallback control.
    Missed,
    /// The agent rejected its solve (error, non-finite, or not converged and worse than the
    /// warm start) and applied its previous plan shifted by one step.
    ShiftedPlan,
    /// The robot's agent process is gone (it died earlier): the coordinator applied the
    /// fallback control (brake / hover) and keeps publishing the robot's true state.
    Dead,
    /// The solve ended on a stationary point that failed the second-order Nash certificate
    /// (`planner::SolveStatus::Saddle`); judged like a non-converged solve and applied.
    Saddle,
}

/// Where the applied control came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ControlSource {
    /// A solve of this tick's game that the agent accepted.
    Game {
        /// The solver reported convergence.
        converged: bool,
    },
    /// The `none` method's PD law (no game).
    Pd,
    /// A fallback (see the module documentation).
    Fallback(FallbackCause),
}

/// Why a fallback control was applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FallbackCause {
    /// The agent rejected its solve (`shifted_plan`, or `fallback` without a plan).
    Rejected,
    /// The control missed the tick deadline.
    Missed,
    /// The agent process is gone.
    Dead,
}

impl AgentStatus {
    /// Every status, in the order of the enum (and of tables).
    pub const ALL: [AgentStatus; 10] = [
        AgentStatus::Converged,
        AgentStatus::MaxIterations,
        AgentStatus::OutOfTime,
        AgentStatus::LineSearchStalled,
        AgentStatus::Fallback,
        AgentStatus::NoGame,
        AgentStatus::Missed,
        AgentStatus::ShiftedPlan,
        AgentStatus::Dead,
        AgentStatus::Saddle,
    ];

    /// Snake-case name (as in `summary.json` and `latency.csv`).
    pub fn name(self) -> &'static str {
        match self {
            AgentStatus::Converged => "converged",
            AgentStatus::MaxIterations => "max_iterations",
            AgentStatus::OutOfTime => "out_of_time",
            AgentStatus::LineSearchStalled => "line_search_stalled",
            AgentStatus::Fallback => "fallback",
            AgentStatus::NoGame => "no_game",
            AgentStatus::Missed => "missed",
            AgentStatus::ShiftedPlan => "shifted_plan",
            AgentStatus::Dead => "dead",
            AgentStatus::Saddle => "saddle",
        }
    }

    /// The classification of the module documentation.
    pub fn source(self) -> ControlSource {
        match self {
            AgentStatus::Converged => ControlSource::Game { converged: true },
            AgentStatus::MaxIterations
            | AgentStatus::OutOfTime
            | AgentStatus::LineSearchStalled
            | AgentStatus::Saddle => ControlSource::Game { converged: false },
            AgentStatus::NoGame => ControlSource::Pd,
            AgentStatus::Fallback | AgentStatus::ShiftedPlan => {
                ControlSource::Fallback(FallbackCause::Rejected)
            }
            AgentStatus::Missed => ControlSource::Fallback(FallbackCause::Missed),
            AgentStatus::Dead => ControlSource::Fallback(FallbackCause::Dead),
        }
    }

    /// Whether the applied control was a fallback (the one definition; module docs).
    pub fn is_fallback(self) -> bool {
        matches!(self.source(), ControlSource::Fallback(_))
    }

    /// Whether the tick did not end with a converged game: every status but `converged` and
    /// `no_game` (a fallback counts as not converged).
    pub fn is_non_converged(self) -> bool {
        !matches!(
            self.source(),
            ControlSource::Game { converged: true } | ControlSource::Pd
        )
    }

    /// The status of a solve the agent accepted.
    pub fn from_solve(s: SolveStatus) -> Self {
        match s {
            SolveStatus::Converged => AgentStatus::Converged,
            SolveStatus::MaxIterations => AgentStatus::MaxIterations,
            SolveStatus::OutOfTime => AgentStatus::OutOfTime,
            SolveStatus::LineSearchStalled => AgentStatus::LineSearchStalled,
            SolveStatus::Saddle => AgentStatus::Saddle,
        }
    }

    /// From the wire status an agent sent.
    pub fn from_wire(s: ControlStatus) -> Self {
        match s {
            ControlStatus::Converged => Self::Converged,
            ControlStatus::MaxIterations => Self::MaxIterations,
            ControlStatus::OutOfTime => Self::OutOfTime,
            ControlStatus::LineSearchStalled => Self::LineSearchStalled,
            ControlStatus::Fallback => Self::Fallback,
            ControlStatus::NoGame => Self::NoGame,
            ControlStatus::ShiftedPlan => Self::ShiftedPlan,
            ControlStatus::Saddle => Self::Saddle,
        }
    }

    /// The wire status an agent sends for this status; `None` for the statuses only the
    /// coordinator assigns (`missed`, `dead`).
    pub fn to_wire(self) -> Option<ControlStatus> {
        Some(match self {
            Self::Converged => ControlStatus::Converged,
            Self::MaxIterations => ControlStatus::MaxIterations,
            Self::OutOfTime => ControlStatus::OutOfTime,
            Self::LineSearchStalled => ControlStatus::LineSearchStalled,
            Self::Fallback => ControlStatus::Fallback,
            Self::NoGame => ControlStatus::NoGame,
            Self::ShiftedPlan => ControlStatus::ShiftedPlan,
            Self::Saddle => ControlStatus::Saddle,
            Self::Missed | Self::Dead => return None,
        })
    }
}

impl std::fmt::Display for AgentStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_statuses_round_trip_and_names_match_serde() -> Result<(), serde_json::Error> {
        for s in AgentStatus::ALL {
            if let Some(w) = s.to_wire() {
                assert_eq!(AgentStatus::from_wire(w), s);
            }
            assert_eq!(serde_json::to_string(&s)?, format!("\"{}\"", s.name()));
        }
        Ok(())
    }

    #[test]
    fn one_definition_of_fallback() {
        let fallbacks: Vec<&str> = AgentStatus::ALL
            .iter()
            .filter(|s| s.is_fallback())
            .map(|s| s.name())
            .collect();
        assert_eq!(fallbacks, ["fallback", "missed", "shifted_plan", "dead"]);
        let non_converged = AgentStatus::ALL
            .iter()
            .filter(|s| s.is_non_converged())
            .count();
        assert_eq!(non_converged, 8);
        assert_eq!(
            AgentStatus::from_solve(SolveStatus::Converged).source(),
            ControlSource::Game { converged: true }
        );
    }
}
