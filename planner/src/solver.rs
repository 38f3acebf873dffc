//! ALGAMES-style open-loop generalized Nash equilibrium solver. (implementation in progress)

use crate::dynamics::Dynamics;
use crate::error::PlannerError;
use crate::game::{GameParams, PlayerCost};
use std::time::Duration;

/// Solver settings. Every field has a documented default ([`Settings::default`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// Stop when the infinity norm of the stacked first-order conditions is below this.
    /// Default `1e-6`.
    pub tolerance: f64,
    /// Newton iterations per augmented-Lagrangian outer iteration. Default `30`.
    pub max_newton_iterations: usize,
    /// Augmented-Lagrangian outer iterations (only used when a hard constraint is active).
    /// Default `8`.
    pub max_outer_iterations: usize,
    /// Largest allowed constraint violation at convergence. Default `1e-4`.
    pub constraint_tolerance: f64,
    /// Initial augmented-Lagrangian penalty. Default `10`.
    pub penalty_initial: f64,
    /// Penalty growth factor per outer iteration. Default `10`.
    pub penalty_growth: f64,
    /// Penalty cap. Default `1e8`.
    pub penalty_max: f64,
    /// Backtracking factor of the line search. Default `0.5`.
    pub line_search_beta: f64,
    /// Sufficient-decrease constant on the residual norm. Default `1e-4`.
    pub line_search_c: f64,
    /// Backtracking steps before the regularization is raised. Default `12`.
    pub line_search_max_steps: usize,
    /// Initial regularization added to the control Hessian blocks. Default `1e-8`.
    pub regularization_initial: f64,
    /// Regularization at which the solve gives up (line search stalled). Default `1e4`.
    pub regularization_max: f64,
    /// Optional wall-clock budget for one solve; `None` (default) means no budget.
    pub time_budget: Option<Duration>,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            tolerance: 1e-6,
            max_newton_iterations: 30,
            max_outer_iterations: 8,
            constraint_tolerance: 1e-4,
            penalty_initial: 10.0,
            penalty_growth: 10.0,
            penalty_max: 1e8,
            line_search_beta: 0.5,
            line_search_c: 1e-4,
            line_search_max_steps: 12,
            regularization_initial: 1e-8,
            regularization_max: 1e4,
            time_budget: None,
        }
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SolveStatus {
    /// First-order conditions and constraints within tolerance.
    Converged,
    /// Iteration cap reached.
    MaxIterations,
    /// Wall-clock budget exhausted.
    OutOfTime,
    /// No step decreased the residual, even at the largest regularization.
    LineSearchStalled,
}

/// Result of one solve (the solution itself is written into the caller's control buffer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveReport {
    /// How it ended.
    pub status: SolveStatus,
    /// Newton iterations in total.
    pub iterations: usize,
    /// Augmented-Lagrangian outer iterations.
    pub outer_iterations: usize,
    /// Infinity norm of the stacked first-order conditions at the returned point.
    pub residual: f64,
    /// Largest hard-constraint violation at the returned point (0 when none are set).
    pub constraint_violation: f64,
    /// Wall-clock time of the solve.
    pub elapsed: Duration,
}

/// One game instance: initial states, player costs, shared parameters.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// Initial joint state, layout `[j * n + s]`.
    pub x0: &'a [f64],
    /// One cost per player (player 0 is the ego).
    pub costs: &'a [PlayerCost],
    /// Shared parameters (collision weight, radius, hard constraints).
    pub params: &'a GameParams,
    /// Optional per-player flag: a fixed player's controls are held at their given values
    /// (used for best responses). `None`: everyone optimizes.
    pub fixed: Option<&'a [bool]>,
}

/// A reusable solver for games of `n_players` players, horizon `horizon`, one dynamics model.
#[derive(Debug, Clone)]
pub struct Solver<D: Dynamics> {
    dynamics: D,
    settings: Settings,
    n_players: usize,
    horizon: usize,
}

impl<D: Dynamics> Solver<D> {
    /// Allocates the workspace for `n_players` players and horizon `horizon`.
    pub fn new(dynamics: D, n_players: usize, horizon: usize, settings: Settings) -> Result<Self, PlannerError> {
        Ok(Self { dynamics, settings, n_players, horizon })
    }

    /// Solves the game in place: `controls` (layout `[(i * T + k) * m + c]`) is the warm start
    /// on entry and the equilibrium (or best point found) on return.
    pub fn solve(&mut self, problem: &Problem<'_>, controls: &mut [f64]) -> Result<SolveReport, PlannerError> {
        let _ = (problem, controls);
        todo!()
    }

    /// Joint state trajectory of the last solve, layout `[(i * (T + 1) + k) * n + s]`.
    pub fn states(&self) -> &[f64] {
        todo!()
    }

    /// Dynamics model.
    pub fn dynamics(&self) -> &D {
        &self.dynamics
    }
    /// Settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }
    /// Mutable settings (e.g. to change the time budget between solves).
    pub fn settings_mut(&mut self) -> &mut Settings {
        &mut self.settings
    }
    /// Number of players.
    pub fn n_players(&self) -> usize {
        self.n_players
    }
    /// Horizon `T`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }
}

/// Shifts a warm start by one step in place: `u_k <- u_{k+1}`, the last step repeats.
pub fn shift_controls(controls: &mut [f64], n_players: usize, horizon: usize, m: usize) {
    for i in 0..n_players {
        let block = &mut controls[i * horizon * m..(i + 1) * horizon * m];
        block.copy_within(m.., 0);
    }
}
