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
//! separation, speed limit) enter every involved player's cost through an augmented Lagrangian
//! `psi(c) = (max(0, nu + rho c)^2 - nu^2) / (2 rho)`, with the usual outer updates (and the
//! multipliers warm-started from the previous solve, shifted, see
//! [`Settings::warm_multipliers`])

mod al;
mod certificate;
mod evaluate;
mod geometry;
mod newton;
mod settings;

pub use settings::{Curvature, Merit, Settings, SolveReport, SolveStatus};

use crate::dynamics::{Dynamics, StepHessian};
use crate::error::{PlannerError, check_finite, check_len};
use crate::game::{GameParams, PlayerCost};
use al::Multipliers;
use evaluate::evaluate;
use nalgebra::{DMatrix, DVector};
use newton::StepOutcome;

pub use certificate::SecondOrder;
use settings::validate_settings;
use std::time::Instant;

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

impl<'a> Problem<'a> {
    /// The same game with the shared parameters `params`.
    fn with_params<'s>(&self, params: &'s GameParams) -> Problem<'s>
    where
        'a: 's,
    {
        Problem { params, ..*self }
    }
}

/// Primal point with everything derived from it.
#[derive(Debug, Clone)]
struct Point {
    u: Vec<f64>,
    x: Vec<f64>,
    /// Jacobians per (player, step); a single entry when the dynamics are linear.
    a: Vec<DMatrix<f64>>,
    b: Vec<DMatrix<f64>>,
    lam: Vec<f64>,
    g: Vec<f64>,
    norm2: f64,
    norm_inf: f64,
    /// The largest magnitude of the two terms each first-order condition is the difference
    /// of, `|2 r u|` and `|B' lambda|` (the scale of the relative stop, `Settings::tolerance`).
    scale: f64,
    /// The game's potential `Phi` (see the module docs), including augmented-Lagrangian terms.
    potential: f64,
}

/// Buffers of the per-player Riccati recursion of the second-order certificate.
#[derive(Debug, Clone)]
struct CertWorkspace {
    p: DMatrix<f64>,
    pa: DMatrix<f64>,
    pb: DMatrix<f64>,
    quu: DMatrix<f64>,
    quu_saved: DMatrix<f64>,
    qux: DMatrix<f64>,
    /// Feedback `K_k` (`m x n`) per step.
    k: Vec<DMatrix<f64>>,
    dx: DVector<f64>,
    dx_next: DVector<f64>,
    duj: DVector<f64>,
    /// Players with an active collision pair or separation constraint.
    coupled: Vec<bool>,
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
    /// Whether `al` holds the multipliers of a constrained solve (to warm-start the next).
    al_warm: bool,
    /// Per-player state-gradient of the stage cost, `[(i*(T+1) + k)*n + s]`.
    stage_grad: Vec<f64>,
    /// Joint-state Hessian `M_k` of the stage potential, `k in 0..=T` (index 0 unused).
    hess: Vec<DMatrix<f64>>,
    /// Control-Hessian diagonal `[(i*T + k)*m + c]` (before regularization).
    rhat: Vec<f64>,
    /// Value-function Hessian `P_k` and gradient `s_k` of the backward pass, `k in 0..=T`.
    p: Vec<DMatrix<f64>>,
    s: Vec<DVector<f64>>,
    /// Feedback `K_k`, transposed (`Nn x Nm`), and feedforward `d_k` (`Nm`) of the Newton step.
    gains_t: Vec<DMatrix<f64>>,
    feedforward: Vec<DVector<f64>>,
    /// Stage scratch: `P B`, `P A`, `Quu`, `Qux'`, `qu`.
    pb: DMatrix<f64>,
    pa: DMatrix<f64>,
    quu: DMatrix<f64>,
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
    curv: Vec<StepHessian>,
    /// Workspace of the per-player second-order check.
    cert: CertWorkspace,
}

impl<D: Dynamics> Solver<D> {
    /// Allocates the workspace for `n_players` players and horizon `horizon`.
    pub fn new(
        dynamics: D,
        n_players: usize,
        horizon: usize,
        settings: Settings,
    ) -> Result<Self, PlannerError> {
        check_game_size(n_players, horizon, dynamics.dt())?;
        validate_settings(&settings)?;
        let n = dynamics.state_dim();
        let m = dynamics.control_dim();
        let t = horizon;
        let nn = n * n_players;
        let nm = m * n_players;
        let linear = dynamics.is_linear();
        let point = Point::zeros(n, m, n_players, t, linear);
        // Hessians of the dynamics per (player, step); none for linear dynamics.
        let n_curv = if linear { 0 } else { n_players * t };
        let mut solver = Self {
            settings,
            n_players,
            horizon,
            n,
            m,
            cur: point.clone(),
            trial: point,
            al_warm: false,
            al: Multipliers::zeros(n_players, t, m),
            stage_grad: vec![0.0; n_players * (t + 1) * n],
            hess: vec![DMatrix::zeros(nn, nn); t + 1],
            rhat: vec![0.0; n_players * t * m],
            p: vec![DMatrix::zeros(nn, nn); t + 1],
            s: vec![DVector::zeros(nn); t + 1],
            gains_t: vec![DMatrix::zeros(nn, nm); t],
            feedforward: vec![DVector::zeros(nm); t],
            pb: DMatrix::zeros(nn, nm),
            pa: DMatrix::zeros(nn, nn),
            quu: DMatrix::zeros(nm, nm),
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
            curv: vec![StepHessian::zeros(n, m); n_curv],
            cert: CertWorkspace::zeros(n, m, n_players, t),
            dynamics,
        };
        if solver.dynamics.is_linear() {
            let (x, u) = (vec![0.0; n], vec![0.0; m]);
            solver
                .dynamics
                .jacobians(&x, &u, &mut solver.cur.a[0], &mut solver.cur.b[0]);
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
        let constrained = problem.params.is_constrained();
        // The obstacles' multipliers follow the game's obstacle count (which the agent's
        // sensing radius changes); a new count starts them from zero.
        let obstacle_len = self.horizon * self.n_players * problem.params.obstacles.list.len();
        if self.al.obstacle.len() != obstacle_len {
            self.al.obstacle.clear();
            self.al.obstacle.resize(obstacle_len, 0.0);
        }
        self.start_multipliers(constrained);
        self.cur.u.copy_from_slice(controls);
        self.full_step = false;
        self.slow = false;
        self.evaluate_cur(problem);
        let initial_residual = self.cur.norm_inf;
        let mut count = Counts {
            iterations: 0,
            outer: 1,
            inner: 0,
            escapes: 0,
        };
        let status = self.iterate(problem, constrained, started, &mut count);
        controls.copy_from_slice(&self.cur.u);
        Ok(SolveReport {
            status,
            iterations: count.iterations,
            outer_iterations: count.outer,
            escapes: count.escapes,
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

    /// The multipliers and penalty a solve starts from: the previous solve's, shifted, when
    /// warm-starting a constrained game ([`Settings::warm_multipliers`]), else zero.
    fn start_multipliers(&mut self, constrained: bool) {
        let warm = constrained && self.settings.warm_multipliers && self.al_warm;
        let last_rho = self.al.rho;
        if warm {
            self.shift_multipliers();
        } else {
            self.reset_multipliers();
        }
        self.al_warm = constrained;
        self.al.rho = if warm {
            // One growth step below the penalty the multipliers came with: restarting from
            // `penalty_initial` costs an outer iteration per factor `penalty_growth`, keeping
            // the full penalty makes Newton's iterations harder (a receding-horizon run of
            // 60 ticks, three players, speed limit active: 382 Newton iterations from
            // `penalty_initial`, 666 at the full penalty, 282 one step below it).
            (last_rho / self.settings.penalty_growth).max(self.settings.penalty_initial)
        } else if constrained {
            self.settings.penalty_initial
        } else {
            0.0
        };
    }

    /// The solve's iterations from the evaluated warm start: Newton steps until the
    /// first-order conditions hold, then the multiplier updates (constrained games) and the
    /// second-order check with its escapes. Returns how the solve ended.
    fn iterate(
        &mut self,
        problem: &Problem<'_>,
        constrained: bool,
        started: Instant,
        count: &mut Counts,
    ) -> SolveStatus {
        let mut reg = self.settings.regularization_initial;
        let max_outer = if constrained {
            self.settings.max_outer_iterations.max(1)
        } else {
            1
        };
        // The line search made no more progress at the current point.
        let mut stalled = false;
        loop {
            let tol = self.settings.tolerance;
            // Where Newton stops without reaching `tol` (stalled, or at the iteration cap), the
            // residual is judged relative to the scale of the terms it is the difference of
            // (a rounding floor; `Settings::tolerance`).
            let capped = count.inner >= self.settings.max_newton_iterations;
            let floor = (stalled || capped) && self.cur.norm_inf <= tol * self.cur.scale.max(1.0);
            if self.cur.norm_inf > tol && !floor {
                if stalled {
                    return SolveStatus::LineSearchStalled;
                }
                if let Some(budget) = self.settings.time_budget
                    && started.elapsed() >= budget
                {
                    return SolveStatus::OutOfTime;
                }
                if capped {
                    return SolveStatus::MaxIterations;
                }
                count.inner += 1;
                count.iterations += 1;
                stalled = matches!(self.newton_step(problem, &mut reg), StepOutcome::Stalled);
                continue;
            }
            stalled = false;
            // First-order conditions hold: constraints next, then the second-order check.
            if constrained && self.violation(problem) > self.settings.constraint_tolerance {
                if count.outer >= max_outer {
                    return SolveStatus::MaxIterations;
                }
                self.update_multipliers(problem);
                self.evaluate_cur(problem);
                count.outer += 1;
                count.inner = 0;
                continue;
            }
            match self.certify(problem) {
                SecondOrder::Certified => return SolveStatus::Converged,
                SecondOrder::Indefinite { curvature, .. } => {
                    // An escape costs an iteration; a point that stays uncertified is a saddle.
                    if count.escapes >= self.settings.max_escapes
                        || count.inner >= self.settings.max_newton_iterations
                        || !self.escape(problem, curvature)
                    {
                        return SolveStatus::Saddle;
                    }
                    count.escapes += 1;
                    count.inner += 1;
                    count.iterations += 1;
                }
            }
        }
    }

    /// Forgets the augmented-Lagrangian multipliers of earlier solves (see
    /// [`Settings::warm_multipliers`]).
    pub fn reset_multipliers(&mut self) {
        self.al.upper.fill(0.0);
        self.al.lower.fill(0.0);
        self.al.sep.fill(0.0);
        self.al.speed.fill(0.0);
        self.al.obstacle.fill(0.0);
        self.al_warm = false;
    }

    /// Shifts every multiplier by one step (step `k + 1` becomes step `k`, the last repeats),
    /// as the receding horizon shifts the controls.
    fn shift_multipliers(&mut self) {
        let (np, t, m) = (self.n_players, self.horizon, self.m);
        for i in 0..np {
            for v in [&mut self.al.upper, &mut self.al.lower] {
                v[i * t * m..(i + 1) * t * m].copy_within(m.., 0);
            }
        }
        let pairs = np * (np - 1) / 2;
        if pairs > 0 {
            self.al.sep.copy_within(pairs.., 0);
        }
        self.al.speed.copy_within(np.., 0);
        let per_step = self.al.obstacle.len() / t.max(1);
        if per_step > 0 {
            self.al.obstacle.copy_within(per_step.., 0);
        }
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
        self.at_check_point(problem, controls, "out", out.len(), |s, p| {
            s.trial.u.copy_from_slice(controls);
            s.evaluate_trial(p, true);
            out.copy_from_slice(&s.trial.g);
            s.trial.norm_inf
        })
    }

    /// The second-order check of the certificate ([`SecondOrder`], module `certificate`) at
    /// `controls`, hard constraints left out as in [`Solver::first_order_conditions`]. When a
    /// player fails it, `direction` receives the unit-eigenvector direction of non-positive
    /// curvature for that player alone (zero elsewhere); otherwise it is zeroed. Uses the
    /// solver's workspace: [`Solver::states`] then returns this point's states.
    pub fn second_order_conditions(
        &mut self,
        problem: &Problem<'_>,
        controls: &[f64],
        direction: &mut [f64],
    ) -> Result<SecondOrder, PlannerError> {
        self.at_check_point(problem, controls, "direction", direction.len(), |s, p| {
            s.cur.u.copy_from_slice(controls);
            s.evaluate_cur(p);
            let result = s.certify(p);
            if result.is_certified() {
                direction.fill(0.0);
            } else {
                direction.copy_from_slice(&s.du);
            }
            result
        })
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
        let unconstrained = without_hard_constraints(problem.params);
        let p = problem.with_params(&unconstrained);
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

    /// Runs the point check `check` on the game without its hard constraints, after the
    /// common setting: validates `controls` (and an output of `out_len`), sets the fixed
    /// players and drops the multipliers.
    fn at_check_point<R>(
        &mut self,
        problem: &Problem<'_>,
        controls: &[f64],
        what: &'static str,
        out_len: usize,
        check: impl FnOnce(&mut Self, &Problem<'_>) -> R,
    ) -> Result<R, PlannerError> {
        self.validate(problem, controls)?;
        check_len(what, controls.len(), out_len)?;
        match problem.fixed {
            Some(f) => self.fixed.copy_from_slice(f),
            None => self.fixed.fill(false),
        }
        self.al.rho = 0.0;
        let unconstrained = without_hard_constraints(problem.params);
        Ok(check(self, &problem.with_params(&unconstrained)))
    }

    /// Evaluates `self.cur` in full (rollout, Jacobians, costates, `G`, potential).
    fn evaluate_cur(&mut self, problem: &Problem<'_>) {
        evaluate(
            &self.dynamics,
            problem,
            &self.fixed,
            &self.al,
            self.horizon,
            &mut self.cur,
            &mut self.stage_grad,
            true,
        );
    }

    /// Evaluates `self.trial` in full (`derivatives`) or its potential only.
    fn evaluate_trial(&mut self, problem: &Problem<'_>, derivatives: bool) {
        evaluate(
            &self.dynamics,
            problem,
            &self.fixed,
            &self.al,
            self.horizon,
            &mut self.trial,
            &mut self.stage_grad,
            derivatives,
        );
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
}

/// Iteration counts of a solve (see [`SolveReport`]); `inner` restarts with every outer
/// (multiplier) iteration.
struct Counts {
    iterations: usize,
    outer: usize,
    inner: usize,
    escapes: usize,
}

/// The checks of [`Solver::new`] on the game's size and the dynamics' time step.
fn check_game_size(n_players: usize, horizon: usize, dt: f64) -> Result<(), PlannerError> {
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
    if !(dt.is_finite() && dt > 0.0) {
        return Err(PlannerError::InvalidParameter {
            what: "dt",
            reason: format!("must be finite and > 0, got {dt}"),
        });
    }
    Ok(())
}

impl Point {
    /// A zero point of `n_players` players, horizon `t`; one Jacobian pair for linear
    /// dynamics, one per (player, step) otherwise.
    fn zeros(n: usize, m: usize, n_players: usize, t: usize, linear: bool) -> Self {
        let n_jac = if linear { 1 } else { n_players * t };
        Point {
            u: vec![0.0; n_players * t * m],
            x: vec![0.0; n_players * (t + 1) * n],
            a: vec![DMatrix::zeros(n, n); n_jac],
            b: vec![DMatrix::zeros(n, m); n_jac],
            lam: vec![0.0; n_players * (t + 1) * n],
            g: vec![0.0; n_players * t * m],
            norm2: 0.0,
            norm_inf: 0.0,
            scale: 0.0,
            potential: 0.0,
        }
    }
}

impl CertWorkspace {
    /// Buffers for one player's recursion (`n x n`, `m` controls, horizon `t`) and the
    /// coupling flags of `n_players`.
    fn zeros(n: usize, m: usize, n_players: usize, t: usize) -> Self {
        CertWorkspace {
            p: DMatrix::zeros(n, n),
            pa: DMatrix::zeros(n, n),
            pb: DMatrix::zeros(n, m),
            quu: DMatrix::zeros(m, m),
            quu_saved: DMatrix::zeros(m, m),
            qux: DMatrix::zeros(m, n),
            k: vec![DMatrix::zeros(m, n); t],
            dx: DVector::zeros(n),
            dx_next: DVector::zeros(n),
            duj: DVector::zeros(m),
            coupled: vec![false; n_players],
        }
    }
}

/// The same game without its hard constraints (whose multipliers only exist inside a solve).
fn without_hard_constraints(params: &GameParams) -> GameParams {
    GameParams {
        control_bounds: None,
        min_separation: None,
        speed_limit: None,
        obstacles: crate::game::ObstacleParams {
            clearance: None,
            ..params.obstacles.clone()
        },
        ..params.clone()
    }
}

/// Shifts a warm start by one step in place: `u_k <- u_{k+1}`, the last step repeats.
pub fn shift_controls(controls: &mut [f64], n_players: usize, horizon: usize, m: usize) {
    for i in 0..n_players {
        let block = &mut controls[i * horizon * m..(i + 1) * horizon * m];
        block.copy_within(m.., 0);
    }
}
