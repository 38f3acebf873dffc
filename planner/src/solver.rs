//! ALGAMES-style solver for the open-loop generalized Nash equilibrium problem (eq. `gnep`).
//!
//! ## The stacked first-order conditions
//! Robots have their own dynamics, so player `i`'s trajectory depends only on its own controls
//! and the states can be eliminated by the dynamics (shooting). With the costate
//! `lambda_{i,k} = dJ_i/dx_k^i` of player `i` with respect to its *own* state,
//!
//! ```text
//! lambda_{i,T} = grad_{x^i} l_{i,T}(x_T)
//! lambda_{i,k} = grad_{x^i} l_{i,k}(x_k) + A_{i,k}' lambda_{i,k+1}        k = T-1 .. 1
//! G_{i,k}      = 2 R_i u_{i,k} + B_{i,k}' lambda_{i,k+1} (+ AL terms)     k = 0 .. T-1
//! ```
//!
//! and the equilibrium is a root of `G = [G_1; ...; G_N]` (player `i` differentiates only
//! with respect to its own controls; the other players' controls enter through the
//! collision term of eq. `costex`).
//!
//! ## The Newton step, time-banded
//! Because the game is a potential game (below), the Jacobian of `G` is the Hessian of the
//! potential `Phi`, and the Newton step is the solution of a joint linear-quadratic
//! problem over the joint state (`N n`) and joint control (`N m`):
//!
//! ```text
//! minimize  sum_k [ G_k' du_k + 1/2 du_k' Rtilde_k du_k + du_k' L_ux dx_k ] + sum_k 1/2 dx_k' M_k dx_k
//! s.t.      dx_{k+1} = A_k dx_k + B_k du_k,  dx_0 = 0
//! ```
//!
//! where `M_k` is the joint-state Hessian of the stage potential (tracking + collision),
//! `Rtilde = 2R (+ AL terms)` and, when the curvature of the dynamics is included, `L` the
//! Hessian of `lambda' f`. A backward Riccati recursion (`A`, `B` block diagonal per robot)
//!
//! ```text
//! Quu = Rtilde + B'PB,  Qux = L_ux + B'PA,  qu = G + B's
//! K = -Quu^{-1} Qux,    d = -Quu^{-1} qu
//! P <- M + L_xx + A'PA + Qux' K,   s <- A's + Qux' d
//! ```
//!
//! and a forward pass `du_k = K_k dx_k + d_k` give the step in `O(T (N n)^2 (N n + N m))`
//! instead of `O((N m T)^3)` for the dense system. A test checks it against a dense solve with
//! a finite-difference Jacobian of `G`.
//!
//! A backtracking line search accepts the step; when it fails the regularization added to
//! `Rhat` grows (Levenberg style). The merit is selectable ([`Merit`]): the residual norm
//! `||G||_2`, or the game's potential (default, below).
//!
//! ## The potential
//! With the costs of eq. `costex` (own tracking and control terms, plus a pairwise penalty
//! that is the same for both robots of a pair) the game is an exact potential game:
//! `Phi = sum_i [tracking_i + control_i] + sum_{i<j} sum_k mu/2 max(0, R - ||p_i - p_j||)^2`
//! satisfies `dPhi/du^i = dJ_i/du^i`, so `G = grad Phi` and every local minimizer of `Phi` is a
//! Nash equilibrium (a local minimizer is also a *local* Nash equilibrium in the strict sense:
//! a unilateral deviation changes `J_i` exactly as it changes `Phi`). With the potential as
//! merit, the exact Newton direction is used where it descends `Phi` and regularized toward
//! gradient play where it does not, which makes cold starts of the quadrotor converge, where
//! the residual merit alternates between growing `Phi` and growing `||G||`. Hard constraints (control bounds, minimum
//! separation) enter every involved player's cost through an augmented Lagrangian
//! `psi(c) = (max(0, nu + rho c)^2 - nu^2) / (2 rho)`, with the usual outer updates
//! `nu <- max(0, nu + rho c)`, `rho <- growth * rho`.

use crate::dynamics::Dynamics;
use crate::error::{PlannerError, check_finite, check_len};
use crate::game::{
    GameParams, MIN_DIST, PlayerCost, collision_derivatives, collision_penalty, rollout,
};
use crate::linalg::{lu_factor, lu_solve, lu_solve_vec};
use nalgebra::{DMatrix, DVector};
use std::time::{Duration, Instant};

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
    /// Backtracking steps before the regularization is raised. Default `20`.
    pub line_search_max_steps: usize,
    /// Initial regularization added to the control Hessian blocks. Default `1e-8`.
    pub regularization_initial: f64,
    /// Regularization at which the solve gives up (line search stalled). Default `1e4`.
    pub regularization_max: f64,
    /// Optional wall-clock budget for one solve; `None` (default) means no budget.
    pub time_budget: Option<Duration>,
    /// Line-search merit function. Default [`Merit::Potential`].
    pub merit: Merit,
    /// When to include the second derivatives of nonlinear dynamics in the Newton matrix
    /// (near the solution only, see [`Curvature`]). Default [`Curvature::Never`]: in the solve
    /// benchmark (`cargo bench -p planner --bench solve`, which runs the three modes side by
    /// side) Gauss-Newton had the lowest median and p99 for 2, 3 and 5 quadrotors, because the
    /// Hessian of the RK4 step costs more than the iterations it saves. No effect for linear
    /// dynamics.
    pub dynamics_curvature: Curvature,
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
            line_search_max_steps: 20,
            regularization_initial: 1e-8,
            regularization_max: 1e4,
            time_budget: None,
            dynamics_curvature: Curvature::Never,
            merit: Merit::Potential,
        }
    }
}

/// When the Newton matrix includes the curvature of nonlinear dynamics (the Hessian of
/// `lambda' f`). Far from the solution it never does (Gauss-Newton is positive definite there).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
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
    /// The same norm at the warm start (the point `solve` was given), so a caller can judge a
    /// non-converged result without evaluating the warm start again.
    pub initial_residual: f64,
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
    /// and its first-order conditions are dropped (used for best responses). `None`: everyone
    /// optimizes.
    pub fixed: Option<&'a [bool]>,
}

/// Primal point with everything derived from it.
#[derive(Debug, Clone)]
struct Point {
    u: Vec<f64>,
    x: Vec<f64>,
    /// Jacobians per (player, step); a single entry when the dynamics are linear.
    a: Vec<DMatrix<f64>>,
    b: Vec<DMatrix<f64>>,
    /// Their transposes (the Newton step multiplies by them; nalgebra's transposed products
    /// are much slower than plain ones).
    at: Vec<DMatrix<f64>>,
    bt: Vec<DMatrix<f64>>,
    lam: Vec<f64>,
    g: Vec<f64>,
    norm2: f64,
    norm_inf: f64,
    /// The game's potential `Phi` (see the module docs), including augmented-Lagrangian terms.
    potential: f64,
}

/// Augmented-Lagrangian state.
#[derive(Debug, Clone)]
struct Multipliers {
    /// Control bounds: `[(i*T + k)*m + c]` for the upper and lower bound.
    upper: Vec<f64>,
    lower: Vec<f64>,
    /// Minimum separation: `[(k - 1) * pairs + pair]` for `k in 1..=T`.
    sep: Vec<f64>,
    rho: f64,
}

/// A reusable solver for games of `n_players` players, horizon `horizon`, one dynamics model.
///
/// All buffers are allocated in [`Solver::new`]; [`Solver::solve`] does not allocate.
#[derive(Debug, Clone)]
pub struct Solver<D: Dynamics> {
    dynamics: D,
    settings: Settings,
    n_players: usize,
    horizon: usize,
    n: usize,
    m: usize,
    cur: Point,
    trial: Point,
    al: Multipliers,
    /// Per-player state-gradient of the stage cost, `[(i*(T+1) + k)*n + s]`.
    stage_grad: Vec<f64>,
    /// Joint-state Hessian `M_k` of the stage potential, `k in 0..=T` (index 0 unused).
    hess: Vec<DMatrix<f64>>,
    /// Control-Hessian diagonal `[(i*T + k)*m + c]` (before regularization).
    rhat: Vec<f64>,
    /// Value-function Hessian `P_k` and gradient `s_k` of the backward pass, `k in 0..=T`.
    p: Vec<DMatrix<f64>>,
    s: Vec<DVector<f64>>,
    /// Feedback `K_k` (`Nm x Nn`) and feedforward `d_k` (`Nm`) of the Newton step.
    kff: Vec<DMatrix<f64>>,
    dff: Vec<DVector<f64>>,
    /// Stage scratch: `P B`, `P A`, `Quu`, `Qux`, `qu`.
    pb: DMatrix<f64>,
    pa: DMatrix<f64>,
    quu: DMatrix<f64>,
    qux: DMatrix<f64>,
    quxt: DMatrix<f64>,
    qu: DVector<f64>,
    piv_u: Vec<usize>,
    dx: DVector<f64>,
    dx_next: DVector<f64>,
    duk: DVector<f64>,
    du: Vec<f64>,
    fixed: Vec<bool>,
    /// Whether the second derivatives of the dynamics enter the Newton matrix.
    second_order: bool,
    /// Whether the last accepted step was a full step (`alpha = 1`).
    full_step: bool,
    /// Whether Gauss-Newton was seen converging slowly in this solve.
    slow: bool,
    /// Hessian blocks of `lambda_{i,k+1}' f(x_k^i, u_k^i)` per (player, step).
    lxx: Vec<DMatrix<f64>>,
    lxu: Vec<DMatrix<f64>>,
    luu: Vec<DMatrix<f64>>,
}

impl<D: Dynamics> Solver<D> {
    /// Allocates the workspace for `n_players` players and horizon `horizon`.
    pub fn new(
        dynamics: D,
        n_players: usize,
        horizon: usize,
        settings: Settings,
    ) -> Result<Self, PlannerError> {
        if n_players == 0 {
            return Err(PlannerError::InvalidParameter {
                what: "n_players",
                reason: "need at least one player".into(),
            });
        }
        if horizon == 0 {
            return Err(PlannerError::InvalidParameter {
                what: "horizon",
                reason: "must be >= 1".into(),
            });
        }
        let dt = dynamics.dt();
        if !(dt.is_finite() && dt > 0.0) {
            return Err(PlannerError::InvalidParameter {
                what: "dt",
                reason: format!("must be finite and > 0, got {dt}"),
            });
        }
        validate_settings(&settings)?;
        let n = dynamics.state_dim();
        let m = dynamics.control_dim();
        let t = horizon;
        let nn = n * n_players;
        let nm = m * n_players;
        let linear = dynamics.is_linear();
        let n_jac = if linear { 1 } else { n_players * t };
        let point = Point {
            u: vec![0.0; n_players * t * m],
            x: vec![0.0; n_players * (t + 1) * n],
            a: vec![DMatrix::zeros(n, n); n_jac],
            b: vec![DMatrix::zeros(n, m); n_jac],
            at: vec![DMatrix::zeros(n, n); n_jac],
            bt: vec![DMatrix::zeros(m, n); n_jac],
            lam: vec![0.0; n_players * (t + 1) * n],
            g: vec![0.0; n_players * t * m],
            norm2: 0.0,
            norm_inf: 0.0,
            potential: 0.0,
        };
        let pairs = n_players * (n_players - 1) / 2;
        let mut solver = Self {
            settings,
            n_players,
            horizon,
            n,
            m,
            cur: point.clone(),
            trial: point,
            al: Multipliers {
                upper: vec![0.0; n_players * t * m],
                lower: vec![0.0; n_players * t * m],
                sep: vec![0.0; t * pairs],
                rho: 0.0,
            },
            stage_grad: vec![0.0; n_players * (t + 1) * n],
            hess: vec![DMatrix::zeros(nn, nn); t + 1],
            rhat: vec![0.0; n_players * t * m],
            p: vec![DMatrix::zeros(nn, nn); t + 1],
            s: vec![DVector::zeros(nn); t + 1],
            kff: vec![DMatrix::zeros(nm, nn); t],
            dff: vec![DVector::zeros(nm); t],
            pb: DMatrix::zeros(nn, nm),
            pa: DMatrix::zeros(nn, nn),
            quu: DMatrix::zeros(nm, nm),
            qux: DMatrix::zeros(nm, nn),
            quxt: DMatrix::zeros(nn, nm),
            qu: DVector::zeros(nm),
            piv_u: vec![0; nm],
            dx: DVector::zeros(nn),
            dx_next: DVector::zeros(nn),
            duk: DVector::zeros(nm),
            du: vec![0.0; n_players * t * m],
            fixed: vec![false; n_players],
            second_order: false,
            full_step: false,
            slow: false,
            lxx: vec![DMatrix::zeros(n, n); if linear { 0 } else { n_players * t }],
            lxu: vec![DMatrix::zeros(n, m); if linear { 0 } else { n_players * t }],
            luu: vec![DMatrix::zeros(m, m); if linear { 0 } else { n_players * t }],
            dynamics,
        };
        if solver.dynamics.is_linear() {
            let (x, u) = (vec![0.0; n], vec![0.0; m]);
            solver
                .dynamics
                .jacobians(&x, &u, &mut solver.cur.a[0], &mut solver.cur.b[0]);
            solver.cur.a[0].transpose_to(&mut solver.cur.at[0]);
            solver.cur.b[0].transpose_to(&mut solver.cur.bt[0]);
            solver.trial = solver.cur.clone();
        }
        Ok(solver)
    }

    /// Solves the game in place: `controls` (layout `[(i * T + k) * m + c]`) is the warm start
    /// on entry and the equilibrium (or the best point found) on return.
    ///
    /// Non-convergence is reported in [`SolveReport::status`]; `Err` only for invalid input.
    pub fn solve(
        &mut self,
        problem: &Problem<'_>,
        controls: &mut [f64],
    ) -> Result<SolveReport, PlannerError> {
        let started = Instant::now();
        self.validate(problem, controls)?;
        match problem.fixed {
            Some(f) => self.fixed.copy_from_slice(f),
            None => self.fixed.fill(false),
        }
        let constrained =
            problem.params.control_bounds.is_some() || problem.params.min_separation.is_some();
        self.al.upper.fill(0.0);
        self.al.lower.fill(0.0);
        self.al.sep.fill(0.0);
        self.al.rho = if constrained {
            self.settings.penalty_initial
        } else {
            0.0
        };

        self.cur.u.copy_from_slice(controls);
        self.full_step = false;
        self.slow = false;
        evaluate(
            &self.dynamics,
            problem,
            &self.fixed,
            &self.al,
            self.horizon,
            &mut self.cur,
            &mut self.stage_grad,
        );
        let initial_residual = self.cur.norm_inf;

        let mut iterations = 0;
        let mut outer = 0;
        let mut reg = self.settings.regularization_initial;
        let max_outer = if constrained {
            self.settings.max_outer_iterations.max(1)
        } else {
            1
        };
        let mut status = SolveStatus::MaxIterations;
        'outer: while outer < max_outer {
            outer += 1;
            let mut inner = 0;
            loop {
                if self.cur.norm_inf <= self.settings.tolerance {
                    break;
                }
                if let Some(budget) = self.settings.time_budget
                    && started.elapsed() >= budget
                {
                    status = SolveStatus::OutOfTime;
                    break 'outer;
                }
                if inner >= self.settings.max_newton_iterations {
                    status = SolveStatus::MaxIterations;
                    break 'outer;
                }
                inner += 1;
                iterations += 1;
                match self.newton_step(problem, &mut reg) {
                    StepOutcome::Accepted => {}
                    StepOutcome::Stalled => {
                        status = SolveStatus::LineSearchStalled;
                        break 'outer;
                    }
                }
            }
            let violation = self.violation(problem);
            if !constrained || violation <= self.settings.constraint_tolerance {
                status = SolveStatus::Converged;
                break;
            }
            if outer >= max_outer {
                status = SolveStatus::MaxIterations;
                break;
            }
            self.update_multipliers(problem);
            evaluate(
                &self.dynamics,
                problem,
                &self.fixed,
                &self.al,
                self.horizon,
                &mut self.cur,
                &mut self.stage_grad,
            );
        }
        controls.copy_from_slice(&self.cur.u);
        Ok(SolveReport {
            status,
            iterations,
            outer_iterations: outer,
            residual: self.cur.norm_inf,
            initial_residual,
            constraint_violation: if constrained {
                self.violation(problem)
            } else {
                0.0
            },
            elapsed: started.elapsed(),
        })
    }

    /// Evaluates the stacked first-order conditions `G` (layout of the controls) at `controls`
    /// without solving, and returns `||G||_inf`. Hard constraints are not included (their
    /// multipliers are zero outside a solve). Used to check a solution independently.
    pub fn first_order_conditions(
        &mut self,
        problem: &Problem<'_>,
        controls: &[f64],
        out: &mut [f64],
    ) -> Result<f64, PlannerError> {
        self.validate(problem, controls)?;
        check_len("out", controls.len(), out.len())?;
        match problem.fixed {
            Some(f) => self.fixed.copy_from_slice(f),
            None => self.fixed.fill(false),
        }
        let al = Multipliers {
            upper: Vec::new(),
            lower: Vec::new(),
            sep: Vec::new(),
            rho: 0.0,
        };
        let unconstrained = GameParams {
            control_bounds: None,
            min_separation: None,
            ..problem.params.clone()
        };
        let p = Problem {
            params: &unconstrained,
            ..*problem
        };
        self.trial.u.copy_from_slice(controls);
        evaluate(
            &self.dynamics,
            &p,
            &self.fixed,
            &al,
            self.horizon,
            &mut self.trial,
            &mut self.stage_grad,
        );
        out.copy_from_slice(&self.trial.g);
        Ok(self.trial.norm_inf)
    }

    /// The (unregularized, unconstrained) Newton direction at `controls`, written into `out`:
    /// the solution of `J_G du = -G` computed by the time-banded elimination (exact Newton if
    /// [`Settings::dynamics_curvature`] is [`Curvature::Always`] or the dynamics are linear, else
    /// Gauss-Newton in the dynamics). Exposed so the
    /// elimination can be checked against a dense solve with a finite-difference Jacobian.
    /// Returns `false` when a stage matrix was singular.
    pub fn newton_direction(
        &mut self,
        problem: &Problem<'_>,
        controls: &[f64],
        out: &mut [f64],
    ) -> Result<bool, PlannerError> {
        let mut g = vec![0.0; controls.len()];
        self.first_order_conditions(problem, controls, &mut g)?;
        let unconstrained = GameParams {
            control_bounds: None,
            min_separation: None,
            ..problem.params.clone()
        };
        let p = Problem {
            params: &unconstrained,
            ..*problem
        };
        self.al.rho = 0.0;
        std::mem::swap(&mut self.cur, &mut self.trial);
        // The exact phase (when enabled in the settings), as near a solution.
        self.full_step = true;
        self.build_hessians(&p);
        let ok = self.direction(0.0);
        std::mem::swap(&mut self.cur, &mut self.trial);
        out.copy_from_slice(&self.du);
        Ok(ok)
    }

    /// Infinity norm of the stacked first-order conditions of the last evaluated point
    /// (including augmented-Lagrangian terms when constraints are active).
    pub fn residual(&self) -> f64 {
        self.cur.norm_inf
    }

    /// Joint state trajectory of the last solve, layout `[(i * (T + 1) + k) * n + s]`.
    pub fn states(&self) -> &[f64] {
        &self.cur.x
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

    fn validate(&self, problem: &Problem<'_>, controls: &[f64]) -> Result<(), PlannerError> {
        let (np, t, n, m) = (self.n_players, self.horizon, self.n, self.m);
        validate_settings(&self.settings)?;
        check_len("Problem::x0", np * n, problem.x0.len())?;
        check_finite("Problem::x0", problem.x0)?;
        check_len("Problem::costs", np, problem.costs.len())?;
        check_len("controls", np * t * m, controls.len())?;
        check_finite("controls", controls)?;
        for c in problem.costs {
            c.validate(n, m)?;
        }
        problem.params.validate(m)?;
        if let Some(f) = problem.fixed {
            check_len("Problem::fixed", np, f.len())?;
        }
        Ok(())
    }

    fn violation(&self, problem: &Problem<'_>) -> f64 {
        let (np, t, n, m) = (self.n_players, self.horizon, self.n, self.m);
        let pd = self.dynamics.pos_dim();
        let mut worst = 0.0_f64;
        if let Some((lo, hi)) = &problem.params.control_bounds {
            for i in 0..np {
                for k in 0..t {
                    for c in 0..m {
                        let u = self.cur.u[(i * t + k) * m + c];
                        worst = worst.max(u - hi[c]).max(lo[c] - u);
                    }
                }
            }
        }
        if let Some(rmin) = problem.params.min_separation {
            for k in 1..=t {
                for i in 0..np {
                    for j in i + 1..np {
                        let d = dist(&self.cur.x, i, j, k, t, n, pd);
                        worst = worst.max(rmin - d);
                    }
                }
            }
        }
        worst
    }

    fn update_multipliers(&mut self, problem: &Problem<'_>) {
        let (np, t, n, m) = (self.n_players, self.horizon, self.n, self.m);
        let pd = self.dynamics.pos_dim();
        let rho = self.al.rho;
        if let Some((lo, hi)) = &problem.params.control_bounds {
            for i in 0..np {
                for k in 0..t {
                    for c in 0..m {
                        let idx = (i * t + k) * m + c;
                        let u = self.cur.u[idx];
                        self.al.upper[idx] = (self.al.upper[idx] + rho * (u - hi[c])).max(0.0);
                        self.al.lower[idx] = (self.al.lower[idx] + rho * (lo[c] - u)).max(0.0);
                    }
                }
            }
        }
        if let Some(rmin) = problem.params.min_separation {
            let pairs = np * (np - 1) / 2;
            for k in 1..=t {
                let mut pair = 0;
                for i in 0..np {
                    for j in i + 1..np {
                        let d = dist(&self.cur.x, i, j, k, t, n, pd);
                        let c = rmin * rmin - d * d;
                        let idx = (k - 1) * pairs + pair;
                        self.al.sep[idx] = (self.al.sep[idx] + rho * c).max(0.0);
                        pair += 1;
                    }
                }
            }
        }
        self.al.rho = (rho * self.settings.penalty_growth).min(self.settings.penalty_max);
    }

    /// One regularized Newton step with backtracking; raises `reg` until a step is accepted.
    fn newton_step(&mut self, problem: &Problem<'_>, reg: &mut f64) -> StepOutcome {
        let s = &self.settings;
        let (beta, c, max_ls, reg_max, reg_init, merit) = (
            s.line_search_beta,
            s.line_search_c,
            s.line_search_max_steps,
            s.regularization_max,
            s.regularization_initial,
            s.merit,
        );
        self.build_hessians(problem);
        loop {
            if self.direction(*reg) {
                let base = self.cur.norm2;
                let slope: f64 = self.cur.g.iter().zip(&self.du).map(|(g, d)| g * d).sum();
                // A direction that does not descend the potential is regularized further.
                let descent = merit == Merit::Residual || slope < 0.0;
                if !descent && self.full_step {
                    // Leave the exact phase rather than regularizing an indefinite matrix.
                    self.full_step = false;
                    self.build_hessians(problem);
                    continue;
                }
                let mut alpha = 1.0;
                for _ in 0..if descent { max_ls } else { 0 } {
                    for (tu, (u, du)) in
                        self.trial.u.iter_mut().zip(self.cur.u.iter().zip(&self.du))
                    {
                        *tu = u + alpha * du;
                    }
                    evaluate(
                        &self.dynamics,
                        problem,
                        &self.fixed,
                        &self.al,
                        self.horizon,
                        &mut self.trial,
                        &mut self.stage_grad,
                    );
                    let ok = match merit {
                        Merit::Residual => self.trial.norm2 <= (1.0 - c * alpha) * base,
                        Merit::Potential => {
                            // Near convergence the predicted decrease of Phi drops below its
                            // rounding error; the residual then decides.
                            let roundoff = slope.abs() <= 1e-10 * self.cur.potential.abs().max(1.0);
                            self.trial.potential <= self.cur.potential + c * alpha * slope
                                || (roundoff && self.trial.norm2 <= (1.0 - c * alpha) * base)
                        }
                    };
                    if self.trial.norm2.is_finite() && ok {
                        self.full_step = alpha == 1.0;
                        // A full step that removed less than three quarters of the residual:
                        // Gauss-Newton is converging only linearly here.
                        if self.full_step && self.trial.norm2 > 0.25 * base {
                            self.slow = true;
                        }
                        std::mem::swap(&mut self.cur, &mut self.trial);
                        *reg = (*reg * 0.1).max(reg_init);
                        return StepOutcome::Accepted;
                    }
                    alpha *= beta;
                }
            }
            if *reg >= reg_max {
                // Leave `cur` (and its derived quantities) as the best point found.
                evaluate(
                    &self.dynamics,
                    problem,
                    &self.fixed,
                    &self.al,
                    self.horizon,
                    &mut self.cur,
                    &mut self.stage_grad,
                );
                return StepOutcome::Stalled;
            }
            *reg = (*reg * 100.0).max(1e-6).min(reg_max);
        }
    }

    /// Builds `M_k` (row block `i`: Hessian of player `i`'s stage cost w.r.t. its own state and
    /// every state) and the control Hessian diagonal at the current point.
    fn build_hessians(&mut self, problem: &Problem<'_>) {
        let (np, t, n, m) = (self.n_players, self.horizon, self.n, self.m);
        // Exact Newton (exact collision Hessian, and the dynamics' curvature when enabled) only
        // inside its region of attraction, recognised by a full step having been accepted;
        // elsewhere Gauss-Newton (no curvature of the dynamics, convexified
        // collision and separation terms), whose matrix is positive definite, so its direction
        // always descends the potential. Far from the solution the exact matrix is indefinite
        // (curvature down to -mu R / eps near contact) and its steps are short.
        let exact = self.full_step;
        let curvature = match self.settings.dynamics_curvature {
            Curvature::Never => false,
            Curvature::Adaptive => self.slow,
            Curvature::Always => true,
        };
        self.second_order = exact && curvature && !self.dynamics.is_linear();
        if self.second_order {
            for i in (0..np).filter(|&i| !self.fixed[i]) {
                for k in 0..t {
                    let ik = i * t + k;
                    let x = &self.cur.x[(i * (t + 1) + k) * n..][..n];
                    let u = &self.cur.u[ik * m..][..m];
                    let lam = &self.cur.lam[(i * (t + 1) + k + 1) * n..][..n];
                    self.dynamics.lagrangian_hessian(
                        x,
                        u,
                        lam,
                        &mut self.lxx[ik],
                        &mut self.lxu[ik],
                        &mut self.luu[ik],
                    );
                }
            }
        }
        let pd = self.dynamics.pos_dim();
        let params = problem.params;
        let rho = self.al.rho;
        let mut dvec = [0.0; 3];
        let mut grad = [0.0; 3];
        let mut h = [0.0; 9];
        let pairs = np * (np - 1) / 2;
        for k in 1..=t {
            let mk = &mut self.hess[k];
            mk.fill(0.0);
            for i in 0..np {
                let w = if k == t {
                    &problem.costs[i].qf
                } else {
                    &problem.costs[i].q
                };
                for sidx in 0..n {
                    mk[(i * n + sidx, i * n + sidx)] = 2.0 * w[sidx];
                }
            }
            let mut pair = 0;
            for i in 0..np {
                for j in i + 1..np {
                    let xi = &self.cur.x[(i * (t + 1) + k) * n..][..n];
                    let xj = &self.cur.x[(j * (t + 1) + k) * n..][..n];
                    for a in 0..pd {
                        dvec[a] = xi[a] - xj[a];
                    }
                    let mut active = collision_derivatives(
                        params.mu,
                        params.radius,
                        &dvec[..pd],
                        &mut grad,
                        &mut h,
                        exact,
                    );
                    if let Some(rmin) = params.min_separation {
                        // psi(c), c = rmin^2 - |d|^2: hess = psi'' grad_c grad_c' + psi' hess_c,
                        // grad_c = -2 d, hess_c = -2 I.
                        let d2: f64 = dvec[..pd].iter().map(|v| v * v).sum();
                        let cval = rmin * rmin - d2;
                        let nu = self.al.sep[(k - 1) * pairs + pair];
                        let lin = nu + rho * cval;
                        if lin > 0.0 {
                            if !active {
                                h.fill(0.0);
                                active = true;
                            }
                            for a in 0..pd {
                                for b in 0..pd {
                                    h[a * pd + b] += rho * 4.0 * dvec[a] * dvec[b];
                                }
                                h[a * pd + a] -= 2.0 * lin;
                            }
                        }
                    }
                    pair += 1;
                    if !active {
                        continue;
                    }
                    // Player i: d = p_i - p_j; player j sees -d, same Hessian (phi is even).
                    for a in 0..pd {
                        for b in 0..pd {
                            let v = h[a * pd + b];
                            mk[(i * n + a, i * n + b)] += v;
                            mk[(i * n + a, j * n + b)] -= v;
                            mk[(j * n + a, j * n + b)] += v;
                            mk[(j * n + a, i * n + b)] -= v;
                        }
                    }
                }
            }
        }
        for i in 0..np {
            let r = &problem.costs[i].r;
            for k in 0..t {
                for cidx in 0..m {
                    let idx = (i * t + k) * m + cidx;
                    let mut hh = 2.0 * r[cidx];
                    if let Some((lo, hi)) = &params.control_bounds {
                        let u = self.cur.u[idx];
                        if self.al.upper[idx] + rho * (u - hi[cidx]) > 0.0 {
                            hh += rho;
                        }
                        if self.al.lower[idx] + rho * (lo[cidx] - u) > 0.0 {
                            hh += rho;
                        }
                    }
                    self.rhat[idx] = hh;
                }
            }
        }
    }

    /// Computes the Newton direction into `self.du` by the backward Riccati-like elimination
    /// and a forward pass. Returns `false` when a stage matrix is singular.
    fn direction(&mut self, reg: f64) -> bool {
        let (np, t, n, m) = (self.n_players, self.horizon, self.n, self.m);
        let linear = self.dynamics.is_linear();
        let second = self.second_order;
        let jac = |i: usize, k: usize| if linear { 0 } else { i * t + k };

        self.p[t].copy_from(&self.hess[t]);
        self.s[t].fill(0.0);
        for k in (0..t).rev() {
            let (pk1, sk1) = (&self.p[k + 1], &self.s[k + 1]);
            // PB = P blkdiag(B), PA = P blkdiag(A): column block j only meets robot j.
            for j in 0..np {
                let pj = pk1.columns(j * n, n);
                self.pb
                    .columns_mut(j * m, m)
                    .gemm(1.0, &pj, &self.cur.b[jac(j, k)], 0.0);
                self.pa
                    .columns_mut(j * n, n)
                    .gemm(1.0, &pj, &self.cur.a[jac(j, k)], 0.0);
            }
            // Quu = blkdiag(Rtilde) + B'PB, Qux = blkdiag(L_ux) + B'PA, qu = G + B's.
            for i in 0..np {
                let b = &self.cur.b[jac(i, k)];
                let (at, bt) = (&self.cur.at[jac(i, k)], &self.cur.bt[jac(i, k)]);
                self.quu
                    .rows_mut(i * m, m)
                    .gemm(1.0, bt, &self.pb.rows(i * n, n), 0.0);
                self.qux
                    .rows_mut(i * m, m)
                    .gemm(1.0, bt, &self.pa.rows(i * n, n), 0.0);
                // Qux' = A'PB (P is symmetric), kept separately so the products below are
                // plain (fast) matrix products.
                self.quxt
                    .rows_mut(i * n, n)
                    .gemm(1.0, at, &self.pb.rows(i * n, n), 0.0);
                let ik = i * t + k;
                for c in 0..m {
                    self.quu[(i * m + c, i * m + c)] += self.rhat[ik * m + c] + reg;
                    self.qu[i * m + c] =
                        self.cur.g[ik * m + c] + b.column(c).dot(&sk1.rows(i * n, n));
                }
                if second {
                    let mut blk = self.quu.view_mut((i * m, i * m), (m, m));
                    blk += &self.luu[ik];
                    let mut blk = self.qux.view_mut((i * m, i * n), (m, n));
                    blk += self.lxu[ik].transpose();
                    let mut blk = self.quxt.view_mut((i * n, i * m), (n, m));
                    blk += &self.lxu[ik];
                }
            }
            // A fixed player's controls do not move: its rows of the step are zero.
            for i in (0..np).filter(|&i| self.fixed[i]) {
                self.quu.rows_mut(i * m, m).fill(0.0);
                self.quu.columns_mut(i * m, m).fill(0.0);
                self.qux.rows_mut(i * m, m).fill(0.0);
                self.quxt.columns_mut(i * m, m).fill(0.0);
                for c in 0..m {
                    self.quu[(i * m + c, i * m + c)] = 1.0;
                    self.qu[i * m + c] = 0.0;
                }
            }
            if lu_factor(&mut self.quu, &mut self.piv_u).is_err() {
                return false;
            }
            // K = -Quu^{-1} Qux, d = -Quu^{-1} qu.
            let kk = &mut self.kff[k];
            kk.copy_from(&self.qux);
            lu_solve(&self.quu, &self.piv_u, kk);
            *kk *= -1.0;
            let dd = &mut self.dff[k];
            dd.copy_from(&self.qu);
            lu_solve_vec(&self.quu, &self.piv_u, dd);
            *dd *= -1.0;
            if k == 0 {
                break;
            }
            // P_k = M_k + blkdiag(L_xx) + A'PA + Qux' K ; s_k = A's + Qux' d.
            let pk = &mut self.p[k];
            pk.copy_from(&self.hess[k]);
            pk.gemm(1.0, &self.quxt, &self.kff[k], 1.0);
            let (shead, stail) = self.s.split_at_mut(k + 1);
            let sk = &mut shead[k];
            sk.gemv(1.0, &self.quxt, &self.dff[k], 0.0);
            for i in 0..np {
                let at = &self.cur.at[jac(i, k)];
                pk.rows_mut(i * n, n)
                    .gemm(1.0, at, &self.pa.rows(i * n, n), 1.0);
                sk.rows_mut(i * n, n)
                    .gemv(1.0, at, &stail[0].rows(i * n, n), 1.0);
                if second {
                    let mut blk = pk.view_mut((i * n, i * n), (n, n));
                    blk += &self.lxx[i * t + k];
                }
            }
            // Keep P exactly symmetric, as the Hessian of a value function is.
            for r in 0..pk.nrows() {
                for c in r + 1..pk.ncols() {
                    let v = 0.5 * (pk[(r, c)] + pk[(c, r)]);
                    pk[(r, c)] = v;
                    pk[(c, r)] = v;
                }
            }
        }
        // Forward pass: du_k = K_k dx_k + d_k, dx_{k+1} = A dx_k + B du_k.
        self.dx.fill(0.0);
        for k in 0..t {
            self.duk.copy_from(&self.dff[k]);
            self.duk.gemv(1.0, &self.kff[k], &self.dx, 1.0);
            for i in 0..np {
                let ik = i * t + k;
                self.du[ik * m..(ik + 1) * m].copy_from_slice(self.duk.rows(i * m, m).as_slice());
                let mut xn = self.dx_next.rows_mut(i * n, n);
                xn.gemv(1.0, &self.cur.a[jac(i, k)], &self.dx.rows(i * n, n), 0.0);
                xn.gemv(1.0, &self.cur.b[jac(i, k)], &self.duk.rows(i * m, m), 1.0);
            }
            std::mem::swap(&mut self.dx, &mut self.dx_next);
        }
        self.du.iter().all(|v| v.is_finite())
    }
}

enum StepOutcome {
    Accepted,
    Stalled,
}

fn validate_settings(s: &Settings) -> Result<(), PlannerError> {
    let bad = |what: &'static str, reason: &str| {
        Err(PlannerError::InvalidParameter {
            what,
            reason: reason.into(),
        })
    };
    if !(s.tolerance.is_finite() && s.tolerance > 0.0) {
        return bad("Settings::tolerance", "must be finite and > 0");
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

fn dist(x: &[f64], i: usize, j: usize, k: usize, t: usize, n: usize, pd: usize) -> f64 {
    let xi = &x[(i * (t + 1) + k) * n..][..pd];
    let xj = &x[(j * (t + 1) + k) * n..][..pd];
    xi.iter()
        .zip(xj)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt()
        .max(0.0)
}

/// Rolls out `pt.u`, evaluates Jacobians (nonlinear dynamics), costates and the stacked
/// first-order conditions `G` with their norms.
fn evaluate<D: Dynamics>(
    dynamics: &D,
    problem: &Problem<'_>,
    fixed: &[bool],
    al: &Multipliers,
    t: usize,
    pt: &mut Point,
    stage_grad: &mut [f64],
) {
    let n = dynamics.state_dim();
    let m = dynamics.control_dim();
    let pd = dynamics.pos_dim();
    let np = problem.costs.len();
    let params = problem.params;
    rollout(dynamics, np, t, problem.x0, &pt.u, &mut pt.x);
    if !dynamics.is_linear() {
        for i in 0..np {
            for k in 0..t {
                let x = &pt.x[(i * (t + 1) + k) * n..][..n];
                let u = &pt.u[(i * t + k) * m..][..m];
                let ik = i * t + k;
                dynamics.jacobians(x, u, &mut pt.a[ik], &mut pt.b[ik]);
                pt.a[ik].transpose_to(&mut pt.at[ik]);
                pt.b[ik].transpose_to(&mut pt.bt[ik]);
            }
        }
    }
    // Stage-cost gradients with respect to each player's own state, and the potential.
    let pairs = np * (np.max(1) - 1) / 2;
    let mut potential = 0.0;
    let mut dvec = [0.0; 3];
    let mut grad = [0.0; 3];
    let mut h = [0.0; 9];
    for k in 1..=t {
        for i in 0..np {
            let c = &problem.costs[i];
            let w = if k == t { &c.qf } else { &c.q };
            let base = (i * (t + 1) + k) * n;
            for s in 0..n {
                let e = pt.x[base + s] - c.goal[s];
                stage_grad[base + s] = 2.0 * w[s] * e;
                potential += w[s] * e * e;
            }
        }
        let mut pair = 0;
        for i in 0..np {
            for j in i + 1..np {
                let bi = (i * (t + 1) + k) * n;
                let bj = (j * (t + 1) + k) * n;
                for a in 0..pd {
                    dvec[a] = pt.x[bi + a] - pt.x[bj + a];
                }
                potential += collision_penalty(params.mu, params.radius, &dvec[..pd]);
                if collision_derivatives(
                    params.mu,
                    params.radius,
                    &dvec[..pd],
                    &mut grad,
                    &mut h,
                    false,
                ) {
                    for a in 0..pd {
                        stage_grad[bi + a] += grad[a];
                        stage_grad[bj + a] -= grad[a];
                    }
                }
                if let Some(rmin) = params.min_separation {
                    let d2: f64 = dvec[..pd]
                        .iter()
                        .map(|v| v * v)
                        .sum::<f64>()
                        .max(MIN_DIST * MIN_DIST);
                    let nu = al.sep[(k - 1) * pairs + pair];
                    let lin = nu + al.rho * (rmin * rmin - d2);
                    potential += al_penalty(nu, lin, al.rho);
                    if lin > 0.0 {
                        for a in 0..pd {
                            stage_grad[bi + a] += -2.0 * lin * dvec[a];
                            stage_grad[bj + a] -= -2.0 * lin * dvec[a];
                        }
                    }
                }
                pair += 1;
            }
        }
    }
    // Costates and first-order conditions.
    let linear = dynamics.is_linear();
    let mut norm2 = 0.0;
    let mut norm_inf = 0.0_f64;
    for i in 0..np {
        let lb = |k: usize| (i * (t + 1) + k) * n;
        pt.lam[lb(t)..lb(t) + n].copy_from_slice(&stage_grad[lb(t)..lb(t) + n]);
        for k in (1..t).rev() {
            let a = &pt.a[if linear { 0 } else { i * t + k }];
            for r in 0..n {
                let mut v = stage_grad[lb(k) + r];
                for q in 0..n {
                    v += a[(q, r)] * pt.lam[lb(k + 1) + q];
                }
                pt.lam[lb(k) + r] = v;
            }
        }
        let cost = &problem.costs[i];
        for k in 0..t {
            let b = &pt.b[if linear { 0 } else { i * t + k }];
            for c in 0..m {
                let idx = (i * t + k) * m + c;
                if fixed[i] {
                    pt.g[idx] = 0.0;
                    continue;
                }
                let u = pt.u[idx];
                potential += cost.r[c] * u * u;
                if let Some((lo, hi)) = &params.control_bounds {
                    potential +=
                        al_penalty(al.upper[idx], al.upper[idx] + al.rho * (u - hi[c]), al.rho);
                    potential +=
                        al_penalty(al.lower[idx], al.lower[idx] + al.rho * (lo[c] - u), al.rho);
                }
                let mut g = 2.0 * cost.r[c] * u;
                for q in 0..n {
                    g += b[(q, c)] * pt.lam[lb(k + 1) + q];
                }
                if let Some((lo, hi)) = &params.control_bounds {
                    g += (al.upper[idx] + al.rho * (u - hi[c])).max(0.0);
                    g -= (al.lower[idx] + al.rho * (lo[c] - u)).max(0.0);
                }
                pt.g[idx] = g;
                norm2 += g * g;
                norm_inf = norm_inf.max(g.abs());
            }
        }
    }
    pt.norm2 = norm2.sqrt();
    pt.potential = potential;
    pt.norm_inf = if norm2.is_finite() {
        norm_inf
    } else {
        f64::INFINITY
    };
}

/// Augmented-Lagrangian term `psi = (max(0, nu + rho c)^2 - nu^2) / (2 rho)` given
/// `lin = nu + rho c`.
fn al_penalty(nu: f64, lin: f64, rho: f64) -> f64 {
    if rho <= 0.0 {
        return 0.0;
    }
    let l = lin.max(0.0);
    (l * l - nu * nu) / (2.0 * rho)
}

/// Shifts a warm start by one step in place: `u_k <- u_{k+1}`, the last step repeats.
pub fn shift_controls(controls: &mut [f64], n_players: usize, horizon: usize, m: usize) {
    for i in 0..n_players {
        let block = &mut controls[i * horizon * m..(i + 1) * horizon * m];
        block.copy_within(m.., 0);
    }
}
