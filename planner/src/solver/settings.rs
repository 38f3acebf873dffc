//! Solver settings, statuses and the report of a solve (the settings struct is also the
//! `[solver]` section of a scenario file: every field has a serde default, defined once in
//! [`Settings::default`]).

use crate::error::PlannerError;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Solver settings. Every field has a documented default ([`Settings::default`]); as a
/// serde struct (the `[solver]` table of a scenario) every field is optional and unknown
/// fields are an error. Checked by [`Settings::validate`] (also at every solve).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Settings {
    /// Stop when the infinity norm of the stacked first-order conditions is below this.
    /// Where Newton stops short of it (the line search can make no more progress, or the
    /// iteration cap), the residual is instead judged relative to the scale `s` of the two
    /// terms each condition is the difference of (`|2 r u|` and `|B' lambda|`): below
    /// `tolerance * max(1, s)` it counts as converged (like IPOPT's scaled and acceptable
    /// stops); the second-order certificate is still required. Dense games with the stiff
    /// collision penalty (`mu = 1000`) sit on a rounding floor just above `1e-6` (circle of
    /// 64: 3.3 % of solves stalled at a median residual of 2.6e-6). Default `1e-6`.
    pub tolerance: f64,
    /// Newton iterations per augmented-Lagrangian outer iteration (escapes from saddles
    /// included). Default `150`: warm-started solves need a handful, but cold quadrotor swaps
    /// from hover need many (5 quadrotors on a circle, jittered starts, scenario weights:
    /// 26-52 iterations for 17 of 20 seeds, 86, 117 and 174 for the others, measured with the
    /// solve benchmark's `cold` case; IPOPT and fatrop take about 74 on the same game).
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
    /// Warm-start the augmented-Lagrangian multipliers: a constrained solve that follows a
    /// constrained solve of the same solver starts from the previous multipliers shifted by
    /// one step (the receding horizon's shift of the controls), with the penalty reset to
    /// `penalty_initial`. Default `true`: without it every receding-horizon solve rebuilds
    /// its multipliers from zero through several outer iterations (on `crossing.toml` with
    /// `[limits]`: a median of 12 Newton iterations per solve against 1 unconstrained).
    /// [`crate::Solver::reset_multipliers`] forgets them.
    pub warm_multipliers: bool,
    /// Backtracking factor of the line search. Default `0.5`.
    pub line_search_beta: f64,
    /// Sufficient-decrease constant on the residual norm. Default `1e-4`.
    pub line_search_c: f64,
    /// Backtracking steps before the regularization is raised. Default `20`.
    pub line_search_max_steps: usize,
    /// Initial regularization added to the control Hessian blocks. Default `1e-8`.
    pub regularization_initial: f64,
    /// Regularization at which the solve gives up (line search stalled). Default `1e4`.
    pub regularization_max: f64,
    /// Optional wall-clock budget for one solve; `None` (default) means no budget. In a file:
    /// `time_budget_ms` (milliseconds). **Setting it makes runs timing dependent, i.e. not
    /// reproducible.**
    #[serde(
        rename = "time_budget_ms",
        with = "budget_ms",
        skip_serializing_if = "Option::is_none"
    )]
    pub time_budget: Option<Duration>,
    /// Line-search merit function. Default [`Merit::Potential`].
    pub merit: Merit,
    /// When to include the second derivatives of nonlinear dynamics in the Newton matrix
    /// (near the solution only, see [`Curvature`]). Default [`Curvature::Always`]: with the
    /// Hessian of `lambda' f` by the second-order adjoint of RK4 (a few microseconds per
    /// player and step) exact Newton converges quadratically where Gauss-Newton converged
    /// linearly (rate about 0.6 per iteration on the quadrotor swaps with the scenario
    /// weights, hitting the iteration cap); the solve benchmark compares the modes side by
    /// side (`LG_BENCH_CURVATURE`). No effect for linear dynamics.
    pub dynamics_curvature: Curvature,
    /// Margin of the second-order certificate: at every step of a player's reduced-Hessian
    /// recursion, each Cholesky pivot of `Quu_k` must exceed this times the largest diagonal
    /// entry of `Quu_k` (see the `certificate` module). Default `1e-9`.
    pub certificate_tolerance: f64,
    /// Escapes along directions of negative curvature per solve before the solver gives up
    /// with [`SolveStatus::Saddle`]. Default `8`.
    pub max_escapes: usize,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            tolerance: 1e-6,
            max_newton_iterations: 150,
            max_outer_iterations: 8,
            constraint_tolerance: 1e-4,
            penalty_initial: 10.0,
            penalty_growth: 10.0,
            penalty_max: 1e8,
            warm_multipliers: true,
            line_search_beta: 0.5,
            line_search_c: 1e-4,
            line_search_max_steps: 20,
            regularization_initial: 1e-8,
            regularization_max: 1e4,
            time_budget: None,
            dynamics_curvature: Curvature::Always,
            merit: Merit::Potential,
            certificate_tolerance: 1e-9,
            max_escapes: 8,
        }
    }
}

/// When the Newton matrix includes the curvature of nonlinear dynamics (the Hessian of
/// `lambda' f`). Far from the solution it never does (Gauss-Newton is positive definite there).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Curvature {
    /// Gauss-Newton in the dynamics throughout: linear local convergence.
    Never,
    /// Once a full Gauss-Newton step removed less than 75 % of the residual (linear
    /// convergence observed), switch to exact Newton for the rest of the solve. For the
    /// quadrotor the Hessian costs about 56 us per (player, step) against 2.6 us for the
    /// Jacobians (measured on the 2-core development machine), so it pays only when
    /// Gauss-Newton is slow.
    Adaptive,
    /// Exact Newton whenever near the solution: quadratic local convergence.
    Always,
}

/// The function the backtracking line search must decrease.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Merit {
    /// The norm of the stacked first-order conditions `||G||_2` (ALGAMES' choice; valid for
    /// any game, but it can stall where the Newton matrix is indefinite).
    Residual,
    /// The game's potential `Phi` (exact for the costs of eq. `costex`, see the module docs):
    /// Armijo on `Phi`, and directions that do not descend it are regularized until they do,
    /// so every accepted step makes progress toward a local minimizer of `Phi`, which is a
    /// Nash equilibrium.
    Potential,
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SolveStatus {
    /// A certified local Nash equilibrium: first-order conditions and constraints within
    /// tolerance, **and** every player's own reduced Hessian positive definite (the
    /// second-order certificate of the `certificate` module).
    Converged,
    /// Iteration cap reached.
    MaxIterations,
    /// Wall-clock budget exhausted.
    OutOfTime,
    /// No step decreased the residual, even at the largest regularization.
    LineSearchStalled,
    /// The first-order conditions hold but the point is not certified: some player's own
    /// reduced Hessian is not positive definite (a saddle of the potential, where that player
    /// could lower its cost by deviating alone), and escaping along negative curvature
    /// failed or ran out of escapes or iterations. Not an equilibrium; treat it like a
    /// non-converged solve.
    Saddle,
}

impl SolveStatus {
    /// Whether the solve ended on a certified local Nash equilibrium.
    pub fn is_converged(self) -> bool {
        self == SolveStatus::Converged
    }

    /// Whether the returned point satisfies the first-order conditions (a certified
    /// equilibrium or a saddle).
    pub fn is_stationary(self) -> bool {
        matches!(self, SolveStatus::Converged | SolveStatus::Saddle)
    }

    /// Stable lower-case name (`converged`, `max_iterations`, `out_of_time`,
    /// `line_search_stalled`, `saddle`).
    pub fn name(self) -> &'static str {
        match self {
            SolveStatus::Converged => "converged",
            SolveStatus::MaxIterations => "max_iterations",
            SolveStatus::OutOfTime => "out_of_time",
            SolveStatus::LineSearchStalled => "line_search_stalled",
            SolveStatus::Saddle => "saddle",
        }
    }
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
    /// Escapes from uncertified stationary points along directions of negative curvature.
    pub escapes: usize,
    /// Infinity norm of the stacked first-order conditions at the returned point.
    pub residual: f64,
    /// The same norm at the warm start (the point `solve` was given), so a caller can judge a
    /// non-converged result without evaluating the warm start again.
    pub initial_residual: f64,
    /// Largest hard-constraint violation at the returned point (0 when none are set).
    pub constraint_violation: f64,
    /// Wall-clock time of the solve.
    pub elapsed: Duration,
}

impl Settings {
    /// Checks every field's range; `Err` names the field.
    pub fn validate(&self) -> Result<(), PlannerError> {
        validate_settings(self)
    }
}

/// `Option<Duration>` as milliseconds (a float) in files.
mod budget_ms {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    use std::time::Duration;

    pub fn serialize<S: Serializer>(v: &Option<Duration>, s: S) -> Result<S::Ok, S::Error> {
        v.map(|d| d.as_secs_f64() * 1e3).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Duration>, D::Error> {
        let ms: Option<f64> = Option::deserialize(d)?;
        match ms {
            None => Ok(None),
            // At least 1 us: a smaller budget rounds to a zero Duration, which would be
            // written back into the resolved scenario as 0 and refused by every agent.
            Some(v) if v.is_finite() && (1e-3..=3.6e6).contains(&v) => {
                Ok(Some(Duration::from_secs_f64(v / 1e3)))
            }
            Some(v) => Err(serde::de::Error::custom(format!(
                "time_budget_ms must be in [0.001, 3600000] milliseconds (1 us to 1 h), got {v}"
            ))),
        }
    }
}

pub(super) fn validate_settings(s: &Settings) -> Result<(), PlannerError> {
    let bad = |what: &'static str, reason: &str| {
        Err(PlannerError::InvalidParameter {
            what,
            reason: reason.into(),
        })
    };
    if !(s.tolerance.is_finite() && s.tolerance > 0.0) {
        return bad("Settings::tolerance", "must be finite and > 0");
    }
    if s.max_newton_iterations == 0 || s.max_newton_iterations > 100_000 {
        return bad(
            "Settings::max_newton_iterations",
            "must be >= 1 and <= 100000",
        );
    }
    if s.max_outer_iterations == 0 || s.max_outer_iterations > 1_000 {
        return bad("Settings::max_outer_iterations", "must be >= 1 and <= 1000");
    }
    if !(s.constraint_tolerance.is_finite() && s.constraint_tolerance > 0.0) {
        return bad("Settings::constraint_tolerance", "must be finite and > 0");
    }
    if s.line_search_max_steps == 0 || s.line_search_max_steps > 200 {
        return bad("Settings::line_search_max_steps", "must be >= 1 and <= 200");
    }
    if !(s.certificate_tolerance >= 0.0 && s.certificate_tolerance < 1.0) {
        return bad("Settings::certificate_tolerance", "must be in [0, 1)");
    }
    if !(s.line_search_beta > 0.0 && s.line_search_beta < 1.0) {
        return bad("Settings::line_search_beta", "must be in (0, 1)");
    }
    if !(s.line_search_c >= 0.0 && s.line_search_c < 1.0) {
        return bad("Settings::line_search_c", "must be in [0, 1)");
    }
    if !(s.regularization_initial > 0.0 && s.regularization_max >= s.regularization_initial) {
        return bad("Settings::regularization_*", "need 0 < initial <= max");
    }
    if !(s.penalty_initial > 0.0 && s.penalty_growth >= 1.0 && s.penalty_max >= s.penalty_initial) {
        return bad(
            "Settings::penalty_*",
            "need initial > 0, growth >= 1, max >= initial",
        );
    }
    Ok(())
}
