//! The Newton step: Hessian blocks at the current point, the time-banded (Riccati)
//! elimination of the Newton system, and the backtracking line search on the merit.

use super::geometry::speed2;
use super::{Curvature, Merit, Problem, Solver};
use crate::dynamics::Dynamics;
use crate::game::{collision_derivatives, obstacle_derivatives};
use crate::linalg::{
    gemm_nt_acc, gemv_acc, lu_factor, lu_solve_right_t, lu_solve_vec, mul_block_cols,
    mul_block_rows_t,
};

/// A full step that leaves more than this share of the residual norm: Gauss-Newton is
/// converging only linearly (switches `Curvature::Adaptive` to exact Newton).
const SLOW_RATIO: f64 = 0.25;
/// Regularization factor after an accepted step (trust the model more).
const REG_DECAY: f64 = 0.1;
/// Regularization factor after a failed line search (move toward gradient play).
const REG_GROWTH: f64 = 100.0;
/// Smallest regularization after a failed line search: from the tiny initial value, growth
/// alone would take several failed searches to matter.
const REG_RESTART: f64 = 1e-6;

pub(super) enum StepOutcome {
    Accepted,
    Stalled,
}

impl<D: Dynamics> Solver<D> {
    /// One regularized Newton step with backtracking; raises `reg` until a step is accepted.
    pub(super) fn newton_step(&mut self, problem: &Problem<'_>, reg: &mut f64) -> StepOutcome {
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
                    // With nonlinear dynamics, trials are judged on the potential alone where
                    // it decides (no Jacobians); the accepted one is then evaluated in full.
                    // With linear dynamics a full evaluation is barely dearer than the
                    // potential, and a second one would cost more than it saves.
                    let cheap = merit == Merit::Potential && !self.dynamics.is_linear();
                    self.evaluate_trial(problem, !cheap);
                    let mut ok = match merit {
                        Merit::Residual => self.trial.norm2 <= (1.0 - c * alpha) * base,
                        Merit::Potential => {
                            self.trial.potential <= self.cur.potential + c * alpha * slope
                        }
                    };
                    // Near convergence the predicted decrease of Phi drops below its rounding
                    // error; the residual then decides.
                    let roundoff = slope.abs() <= 1e-10 * self.cur.potential.abs().max(1.0);
                    if cheap && (ok || roundoff) {
                        self.evaluate_trial(problem, true);
                        ok = ok || self.trial.norm2 <= (1.0 - c * alpha) * base;
                    }
                    if self.trial.norm2.is_finite() && ok {
                        self.full_step = alpha == 1.0;
                        // A full step that removed less than three quarters of the residual:
                        // Gauss-Newton is converging only linearly here.
                        if self.full_step && self.trial.norm2 > SLOW_RATIO * base {
                            self.slow = true;
                        }
                        std::mem::swap(&mut self.cur, &mut self.trial);
                        *reg = (*reg * REG_DECAY).max(reg_init);
                        return StepOutcome::Accepted;
                    }
                    alpha *= beta;
                }
            }
            if *reg >= reg_max {
                // Leave `cur` (and its derived quantities) as the best point found.
                self.evaluate_cur(problem);
                return StepOutcome::Stalled;
            }
            *reg = (*reg * REG_GROWTH).max(REG_RESTART).min(reg_max);
        }
    }

    /// Builds `M_k` (row block `i`: Hessian of player `i`'s stage cost w.r.t. its own state and
    /// every state) and the control Hessian diagonal at the current point.
    pub(super) fn build_hessians(&mut self, problem: &Problem<'_>) {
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
        self.build_hessians_with(problem, exact, exact && curvature, true);
    }

    /// Builds the Hessian blocks with the exact collision Hessian (`exact`) or its
    /// Gauss-Newton part, and with or without the second derivatives of the dynamics. With
    /// `joint == false` only the players' own (diagonal) blocks of `M_k` are written, which is
    /// all the second-order certificate reads; the off-diagonal blocks are then stale.
    pub(super) fn build_hessians_with(
        &mut self,
        problem: &Problem<'_>,
        exact: bool,
        dynamics_curvature: bool,
        joint: bool,
    ) {
        self.second_order = dynamics_curvature && !self.dynamics.is_linear();
        if self.second_order {
            self.build_dynamics_curvature();
        }
        for k in 1..=self.horizon {
            let np = self.n_players;
            let n = self.n;
            let mk = &mut self.hess[k];
            if joint {
                mk.fill(0.0);
            } else {
                for i in 0..np {
                    mk.view_mut((i * n, i * n), (n, n)).fill(0.0);
                }
            }
            self.add_own_stage_hessians(problem, k);
            if !problem.params.obstacles.list.is_empty() {
                self.add_obstacle_hessians(problem, k, exact);
            }
            self.add_pair_stage_hessians(problem, k, exact, joint);
        }
        self.build_control_hessians(problem);
    }

    /// The Hessian blocks `L_xx`, `L_ux`, `L_uu` of `lambda_{i,k+1}' f(x_k^i, u_k^i)` of every
    /// optimizing player.
    #[inline]
    fn build_dynamics_curvature(&mut self) {
        let (np, t, n, m) = (self.n_players, self.horizon, self.n, self.m);
        for i in (0..np).filter(|&i| !self.fixed[i]) {
            for k in 0..t {
                let ik = i * t + k;
                let x = &self.cur.x[(i * (t + 1) + k) * n..][..n];
                let u = &self.cur.u[ik * m..][..m];
                let lam = &self.cur.lam[(i * (t + 1) + k + 1) * n..][..n];
                self.dynamics
                    .lagrangian_hessian(x, u, lam, &mut self.curv[ik]);
            }
        }
    }

    /// Adds to `M_k` each player's own terms: tracking (`2 Q` or `2 Q_f`) and the speed
    /// limit's `psi`.
    #[inline]
    fn add_own_stage_hessians(&mut self, problem: &Problem<'_>, k: usize) {
        let (np, t, n) = (self.n_players, self.horizon, self.n);
        let (vo, vl) = self.dynamics.speed_coords();
        let params = problem.params;
        let rho = self.al.rho;
        let mk = &mut self.hess[k];
        for i in 0..np {
            let w = if k == t {
                &problem.costs[i].qf
            } else {
                &problem.costs[i].q
            };
            for sidx in 0..n {
                mk[(i * n + sidx, i * n + sidx)] = 2.0 * w[sidx];
            }
            if let Some(vmax) = params.speed_limit {
                // psi(c), c = ||v||^2 - v_max^2: hess = rho 4 v v' + psi' 2 I on the
                // velocity block (positive semidefinite: the constraint is convex).
                let vb = (i * (t + 1) + k) * n + vo;
                let v = &self.cur.x[vb..vb + vl];
                let v2 = speed2(&self.cur.x, i, k, t, n, vo, vl);
                let lin = self.al.speed[(k - 1) * np + i] + rho * (v2 - vmax * vmax);
                if lin > 0.0 {
                    let o = i * n + vo;
                    for a in 0..vl {
                        for b in 0..vl {
                            mk[(o + a, o + b)] += rho * 4.0 * v[a] * v[b];
                        }
                        mk[(o + a, o + a)] += 2.0 * lin;
                    }
                }
            }
        }
    }

    /// Adds to each player's own block of `M_k` its obstacle terms: the penalty (exact or
    /// Gauss-Newton Hessian) and the clearance's `psi(c)`, `c = clearance - d`:
    /// `rho n n' - psi' H_d` (the curvature term only when `exact`: it is negative
    /// semidefinite outside a convex obstacle).
    #[inline]
    fn add_obstacle_hessians(&mut self, problem: &Problem<'_>, k: usize, exact: bool) {
        let (np, t, n) = (self.n_players, self.horizon, self.n);
        let pd = self.dynamics.pos_dim();
        let obs = &problem.params.obstacles;
        let rho = self.al.rho;
        let mut grad = [0.0; 3];
        let mut h = [0.0; 9];
        let mk = &mut self.hess[k];
        for i in 0..np {
            let base = (i * (t + 1) + k) * n;
            for (o, shape) in obs.list.iter().enumerate() {
                let prox = shape.proximity(&self.cur.x[base..base + pd]);
                let mut active =
                    obstacle_derivatives(obs.mu, obs.radius, &prox, pd, &mut grad, &mut h, exact);
                if let Some(clear) = obs.clearance {
                    let nu = self.al.obstacle[((k - 1) * np + i) * obs.list.len() + o];
                    let lin = nu + rho * (clear - prox.distance);
                    if lin > 0.0 {
                        if !active {
                            h.fill(0.0);
                            active = true;
                        }
                        for a in 0..pd {
                            for b in 0..pd {
                                let curv = if exact { prox.hessian[a * pd + b] } else { 0.0 };
                                h[a * pd + b] += rho * prox.normal[a] * prox.normal[b] - lin * curv;
                            }
                        }
                    }
                }
                if active {
                    for a in 0..pd {
                        for b in 0..pd {
                            mk[(i * n + a, i * n + b)] += h[a * pd + b];
                        }
                    }
                }
            }
        }
    }

    /// Adds to `M_k` the pairwise terms: the collision penalty (exact or Gauss-Newton
    /// Hessian) and the minimum separation's `psi`, on both players' own blocks and, with
    /// `joint`, with opposite sign on their cross blocks.
    #[inline]
    fn add_pair_stage_hessians(
        &mut self,
        problem: &Problem<'_>,
        k: usize,
        exact: bool,
        joint: bool,
    ) {
        let (np, t, n) = (self.n_players, self.horizon, self.n);
        let pd = self.dynamics.pos_dim();
        let params = problem.params;
        let rho = self.al.rho;
        let mut dvec = [0.0; 3];
        let mut grad = [0.0; 3];
        let mut h = [0.0; 9];
        let pairs = np * (np - 1) / 2;
        let mk = &mut self.hess[k];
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
                        mk[(j * n + a, j * n + b)] += v;
                        if joint {
                            mk[(i * n + a, j * n + b)] -= v;
                            mk[(j * n + a, i * n + b)] -= v;
                        }
                    }
                }
            }
        }
    }

    /// The control Hessian diagonal `Rhat = 2 R` plus `rho` per active control bound.
    #[inline]
    fn build_control_hessians(&mut self, problem: &Problem<'_>) {
        let (np, t, m) = (self.n_players, self.horizon, self.m);
        let params = problem.params;
        let rho = self.al.rho;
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
    ///
    /// `A` and `B` are block diagonal (one block per robot), so every product with them is
    /// done block by block ([`mul_block_cols`], [`mul_block_rows_t`]); only `Qux' K` is a
    /// dense product. The gain is kept transposed (`K'`, `N n x N m`) so that its solve and
    /// its products run along the long dimension.
    pub(super) fn direction(&mut self, reg: f64) -> bool {
        let t = self.horizon;
        self.p[t].copy_from(&self.hess[t]);
        self.s[t].fill(0.0);
        for k in (0..t).rev() {
            self.stage_q(k, reg);
            if !self.stage_gains(k) {
                return false;
            }
            if k == 0 {
                break;
            }
            self.value_update(k);
        }
        self.forward_pass();
        self.du.iter().all(|v| v.is_finite())
    }

    /// Step `k`'s `Quu = blkdiag(Rtilde) + B'PB + reg I`, `qu = G + B's` and `Qux'` from
    /// `P_{k+1}`, `s_{k+1}`; a fixed player's rows and columns are those of a zero step.
    #[inline]
    fn stage_q(&mut self, k: usize, reg: f64) {
        let (np, t, n, m) = (self.n_players, self.horizon, self.n, self.m);
        let linear = self.dynamics.is_linear();
        let second = self.second_order;
        let jac = |i: usize, k: usize| if linear { 0 } else { i * t + k };
        let (pk1, sk1) = (&self.p[k + 1], &self.s[k + 1]);
        // PB = P blkdiag(B), PA = P blkdiag(A): column block j only meets robot j.
        for j in 0..np {
            mul_block_cols(&mut self.pb, j * m, pk1, j * n, &self.cur.b[jac(j, k)]);
            mul_block_cols(&mut self.pa, j * n, pk1, j * n, &self.cur.a[jac(j, k)]);
        }
        // Quu = blkdiag(Rtilde) + B'PB, qu = G + B's, and Qux' = blkdiag(L_ux)' + A'PB
        // (P is symmetric; `Qux = B'PA` itself is never formed).
        for i in 0..np {
            let (a, b) = (&self.cur.a[jac(i, k)], &self.cur.b[jac(i, k)]);
            mul_block_rows_t(&mut self.quu, i * m, b, &self.pb, i * n, false);
            mul_block_rows_t(&mut self.quxt, i * n, a, &self.pb, i * n, false);
            let ik = i * t + k;
            let si = &sk1.as_slice()[i * n..(i + 1) * n];
            for (c, bcol) in b.as_slice().chunks_exact(n).enumerate() {
                self.quu[(i * m + c, i * m + c)] += self.rhat[ik * m + c] + reg;
                let bs: f64 = bcol.iter().zip(si).map(|(x, y)| x * y).sum();
                self.qu[i * m + c] = self.cur.g[ik * m + c] + bs;
            }
            if second {
                let mut blk = self.quu.view_mut((i * m, i * m), (m, m));
                blk += &self.curv[ik].uu;
                let mut blk = self.quxt.view_mut((i * n, i * m), (n, m));
                blk += &self.curv[ik].xu;
            }
        }
        // A fixed player's controls do not move: its rows of the step are zero.
        for i in (0..np).filter(|&i| self.fixed[i]) {
            self.quu.rows_mut(i * m, m).fill(0.0);
            self.quu.columns_mut(i * m, m).fill(0.0);
            self.quxt.columns_mut(i * m, m).fill(0.0);
            for c in 0..m {
                self.quu[(i * m + c, i * m + c)] = 1.0;
                self.qu[i * m + c] = 0.0;
            }
        }
    }

    /// Step `k`'s gain `K'` and feedforward `d` from the LU factors of `Quu`; `false` when
    /// `Quu` is singular.
    #[inline]
    fn stage_gains(&mut self, k: usize) -> bool {
        if lu_factor(&mut self.quu, &mut self.piv_u).is_err() {
            return false;
        }
        // K' = -Qux' Quu^{-T} (stored transposed: its solve works on long columns),
        // d = -Quu^{-1} qu.
        let kt = &mut self.gains_t[k];
        kt.copy_from(&self.quxt);
        lu_solve_right_t(&self.quu, &self.piv_u, kt);
        kt.neg_mut();
        let dd = &mut self.feedforward[k];
        dd.copy_from(&self.qu);
        lu_solve_vec(&self.quu, &self.piv_u, dd);
        dd.neg_mut();
        true
    }

    /// The value function's `P_k = M_k + blkdiag(L_xx) + A'PA + Qux' K` and `s_k = A's +
    /// Qux' d` from step `k`'s products and gains.
    #[inline]
    fn value_update(&mut self, k: usize) {
        let (np, t, n) = (self.n_players, self.horizon, self.n);
        let linear = self.dynamics.is_linear();
        let second = self.second_order;
        let jac = |i: usize, k: usize| if linear { 0 } else { i * t + k };
        let pk = &mut self.p[k];
        pk.copy_from(&self.hess[k]);
        gemm_nt_acc(pk, &self.quxt, &self.gains_t[k]);
        let (shead, stail) = self.s.split_at_mut(k + 1);
        let sk = shead[k].as_mut_slice();
        gemv_acc(sk, &self.quxt, self.feedforward[k].as_slice(), false);
        let s1 = stail[0].as_slice();
        for i in 0..np {
            let a = &self.cur.a[jac(i, k)];
            mul_block_rows_t(pk, i * n, a, &self.pa, i * n, true);
            for (r, acol) in a.as_slice().chunks_exact(n).enumerate() {
                let v: f64 = acol.iter().zip(&s1[i * n..]).map(|(x, y)| x * y).sum();
                sk[i * n + r] += v;
            }
            if second {
                let mut blk = pk.view_mut((i * n, i * n), (n, n));
                blk += &self.curv[i * t + k].xx;
            }
        }
        // Keep P exactly symmetric, as the Hessian of a value function is.
        let nn = pk.nrows();
        let ps = pk.as_mut_slice();
        for c in 0..nn {
            for r in c + 1..nn {
                let v = 0.5 * (ps[c * nn + r] + ps[r * nn + c]);
                ps[c * nn + r] = v;
                ps[r * nn + c] = v;
            }
        }
    }

    /// Forward pass: `du_k = K_k dx_k + d_k`, `dx_{k+1} = A dx_k + B du_k` from `dx_0 = 0`.
    #[inline]
    fn forward_pass(&mut self) {
        let (np, t, n, m) = (self.n_players, self.horizon, self.n, self.m);
        let linear = self.dynamics.is_linear();
        let jac = |i: usize, k: usize| if linear { 0 } else { i * t + k };
        self.dx.fill(0.0);
        for k in 0..t {
            let duk = self.duk.as_mut_slice();
            duk.copy_from_slice(self.feedforward[k].as_slice());
            let nn = self.dx.len();
            for (d, kcol) in duk
                .iter_mut()
                .zip(self.gains_t[k].as_slice().chunks_exact(nn))
            {
                *d += kcol
                    .iter()
                    .zip(self.dx.as_slice())
                    .map(|(a, b)| a * b)
                    .sum::<f64>();
            }
            let (dx, xn) = (self.dx.as_slice(), self.dx_next.as_mut_slice());
            for i in 0..np {
                let ik = i * t + k;
                let dui = &duk[i * m..(i + 1) * m];
                self.du[ik * m..(ik + 1) * m].copy_from_slice(dui);
                let xi = &mut xn[i * n..(i + 1) * n];
                xi.fill(0.0);
                for (a, &v) in self.cur.a[jac(i, k)]
                    .as_slice()
                    .chunks_exact(n)
                    .zip(&dx[i * n..(i + 1) * n])
                    .chain(self.cur.b[jac(i, k)].as_slice().chunks_exact(n).zip(dui))
                {
                    if v != 0.0 {
                        for (o, s) in xi.iter_mut().zip(a) {
                            *o += v * s;
                        }
                    }
                }
            }
            std::mem::swap(&mut self.dx, &mut self.dx_next);
        }
    }
}
