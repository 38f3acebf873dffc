//! The second-order certificate of a local Nash equilibrium, and the escape from stationary
//! points that fail it.
//!
//! ## What is certified
//! A point where every player's first-order conditions hold is a strict local Nash
//! equilibrium if, for every player `i`, the Hessian of `J_i` with respect to `i`'s own
//! controls, through `i`'s dynamics and with the others' controls fixed (the *reduced*
//! Hessian `H_ii`), is positive definite: then no unilateral deviation lowers `J_i`. Because
//! `dPhi/du^i = dJ_i/du^i`, `H_ii` is also the `i`-th diagonal block of the potential's
//! Hessian, so a point that fails the check for player `i` is a saddle of `Phi` that can be
//! left by moving player `i` alone.
//!
//! ## How it is checked
//! `H_ii` is never formed. It is the Hessian of a single-player linear-quadratic problem in
//! `du^i` whose stage Hessians are `i`'s own block of the *exact* stage Hessian (tracking,
//! exact collision Hessian, augmented-Lagrangian terms), the curvature of `lambda_i' f`
//! (second derivatives of the dynamics) and `2 R_i` (plus active control-bound terms). The
//! backward Riccati recursion of that problem,
//!
//! ```text
//! Quu_k = Rtilde_k + B'P B + L_uu,  Qux_k = B'P A + L_ux,  K_k = -Quu_k^{-1} Qux_k,
//! P_k   = M_k + L_xx + A'P A + Qux_k' K_k,
//! ```
//!
//! is a block LDL' factorization of `H_ii` in reverse time order, so `H_ii` is positive
//! definite exactly when every `Quu_k` is: one `m x m` Cholesky factorization per (player,
//! step), `O(T n^3)` per player, no eigen-decomposition of the `T m x T m` matrix.
//!
//! ## Escaping a saddle
//! Where `Quu_k` is not positive definite, let `v` be a unit eigenvector of its smallest
//! eigenvalue `lambda`. The direction `du_j = 0` for `j < k`, `du_k = v` and `du_j = K_j dx_j`
//! for `j > k` (the recursion's own feedback, `dx` propagated by the linearized dynamics)
//! satisfies `du' H_ii du = v' Quu_k v = lambda <= 0` exactly: a direction of non-positive
//! curvature for player `i` alone. The solver orients it downhill (`G_i' du <= 0`; at an
//! exactly symmetric point, where the slope is zero, the eigenvector's own sign is kept, which
//! is deterministic), scales it to unit infinity norm, backtracks on the potential until
//! `Phi` decreases by the model `alpha G' du + alpha^2/2 du' H du`, and resumes Newton from
//! there. Since every accepted step lowers `Phi`, the iteration cannot return to the saddle.

use super::{Problem, Solver};
use crate::dynamics::Dynamics;
use crate::linalg::{cholesky_factor, cholesky_solve};
use nalgebra::SymmetricEigen;

/// Outcome of the second-order check at a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SecondOrder {
    /// Every optimizing player's reduced Hessian is positive definite (with the margin of
    /// [`Settings::certificate_tolerance`](super::Settings::certificate_tolerance)).
    Certified,
    /// The reduced Hessian of `player` is not: its recursion failed at step `stage`, whose
    /// stage matrix has smallest eigenvalue `curvature`.
    Indefinite {
        /// The first player (by index) whose check failed.
        player: usize,
        /// The step `k` whose `Quu_k` is not positive definite (the latest such step).
        stage: usize,
        /// Smallest eigenvalue of that `Quu_k`: the curvature `du' H_ii du` along the unit
        /// direction built from its eigenvector.
        curvature: f64,
    },
}

impl SecondOrder {
    /// Whether the point is certified.
    pub fn is_certified(&self) -> bool {
        matches!(self, SecondOrder::Certified)
    }
}

impl<D: Dynamics> Solver<D> {
    /// The second-order check at the current point (`self.cur` must be evaluated). When a
    /// player fails it, `self.du` holds the direction of non-positive curvature of the module
    /// docs (non-zero only in that player's block).
    pub(super) fn certify(&mut self, problem: &Problem<'_>) -> SecondOrder {
        let np = self.n_players;
        let linear = self.dynamics.is_linear();
        // With linear dynamics a player none of whose pairs is ever inside the collision
        // radius (or at an active separation constraint) has the reduced Hessian of a convex
        // quadratic with `R > 0`: positive definite, no recursion needed. Only the collision
        // and separation terms can bring negative curvature there.
        self.mark_coupled_players(problem);
        if linear
            && !self
                .cert
                .coupled
                .iter()
                .zip(&self.fixed)
                .any(|(&c, &f)| c && !f)
        {
            return SecondOrder::Certified;
        }
        self.build_hessians_with(problem, true, true, false);
        for i in 0..np {
            if self.fixed[i] || (linear && !self.cert.coupled[i]) {
                continue;
            }
            if let Some(k) = self.first_indefinite_stage(i) {
                let curvature = self.negative_curvature_direction(i, k);
                return SecondOrder::Indefinite {
                    player: i,
                    stage: k,
                    curvature,
                };
            }
        }
        SecondOrder::Certified
    }

    /// Player `i`'s reduced-Hessian recursion (module docs), backward from `T - 1`: the step
    /// whose `Quu_k` fails the Cholesky test (its matrix left in `cert.quu_saved`, the later
    /// steps' feedback in `cert.k`), or `None` when every `Quu_k` is positive definite.
    #[inline]
    fn first_indefinite_stage(&mut self, i: usize) -> Option<usize> {
        let (t, n) = (self.horizon, self.n);
        let tol = self.settings.certificate_tolerance;
        self.cert
            .p
            .copy_from(&self.hess[t].view((i * n, i * n), (n, n)));
        for k in (0..t).rev() {
            self.cert_stage_q(i, k);
            let c = &mut self.cert;
            c.quu_saved.copy_from(&c.quu);
            if !cholesky_factor(&mut c.quu, tol) {
                return Some(k);
            }
            let kk = &mut c.k[k];
            kk.copy_from(&c.qux);
            cholesky_solve(&c.quu, kk);
            kk.neg_mut();
            if k == 0 {
                break;
            }
            self.cert_value_update(i, k);
        }
        None
    }

    /// Player `i`'s `Quu_k = Rtilde_k + B'P B + L_uu` (made exactly symmetric) and `Qux_k =
    /// B'P A + L_ux` from `cert.p` (`P_{k+1}`), with `cert.pa = P A` and `cert.pb = P B`.
    #[inline]
    fn cert_stage_q(&mut self, i: usize, k: usize) {
        let (t, n, m) = (self.horizon, self.n, self.m);
        let linear = self.dynamics.is_linear();
        let jac = |i: usize, k: usize| if linear { 0 } else { i * t + k };
        let c = &mut self.cert;
        let ik = i * t + k;
        // Column-major slices; the matrices are small (n <= 12, m <= 4), where plain
        // loops beat nalgebra's general products by their per-call overhead.
        let a = self.cur.a[jac(i, k)].as_slice();
        let b = self.cur.b[jac(i, k)].as_slice();
        let p = c.p.as_slice();
        let pa = c.pa.as_mut_slice();
        let pb = c.pb.as_mut_slice();
        for col in 0..n {
            for r in 0..n {
                pa[col * n + r] = (0..n).map(|q| p[q * n + r] * a[col * n + q]).sum();
            }
        }
        for col in 0..m {
            for r in 0..n {
                pb[col * n + r] = (0..n).map(|q| p[q * n + r] * b[col * n + q]).sum();
            }
        }
        let quu = c.quu.as_mut_slice();
        let qux = c.qux.as_mut_slice();
        for col in 0..m {
            for r in 0..m {
                quu[col * m + r] = (0..n).map(|q| b[r * n + q] * pb[col * n + q]).sum();
            }
            quu[col * m + col] += self.rhat[ik * m + col];
        }
        for col in 0..n {
            for r in 0..m {
                qux[col * m + r] = (0..n).map(|q| b[r * n + q] * pa[col * n + q]).sum();
            }
        }
        if self.second_order {
            c.quu += &self.curv[ik].uu;
            for r in 0..m {
                for s in 0..n {
                    c.qux[(r, s)] += self.curv[ik].xu[(s, r)];
                }
            }
        }
        for r in 0..m {
            for s in r + 1..m {
                let v = 0.5 * (c.quu[(r, s)] + c.quu[(s, r)]);
                c.quu[(r, s)] = v;
                c.quu[(s, r)] = v;
            }
        }
    }

    /// Player `i`'s `P_k = M_k + L_xx + A'PA + Qux' K`, kept exactly symmetric, into
    /// `cert.p`.
    #[inline]
    fn cert_value_update(&mut self, i: usize, k: usize) {
        let (t, n, m) = (self.horizon, self.n, self.m);
        let linear = self.dynamics.is_linear();
        let ik = i * t + k;
        let a = self.cur.a[if linear { 0 } else { ik }].as_slice();
        let c = &mut self.cert;
        c.p.copy_from(&self.hess[k].view((i * n, i * n), (n, n)));
        if self.second_order {
            c.p += &self.curv[ik].xx;
        }
        let (pa, qux, kk) = (c.pa.as_slice(), c.qux.as_slice(), c.k[k].as_slice());
        let p = c.p.as_mut_slice();
        for col in 0..n {
            for r in col..n {
                let apa: f64 = (0..n).map(|q| a[r * n + q] * pa[col * n + q]).sum();
                let qk: f64 = (0..m).map(|q| qux[r * m + q] * kk[col * m + q]).sum();
                let v = 0.5 * (p[col * n + r] + p[r * n + col]) + apa + qk;
                p[col * n + r] = v;
                p[r * n + col] = v;
            }
        }
    }

    /// Marks in `self.cert.coupled` the players with a pair inside the (smoothed) collision
    /// radius, or at an active separation constraint, at some step of the current point.
    fn mark_coupled_players(&mut self, problem: &Problem<'_>) {
        let (np, t, n) = (self.n_players, self.horizon, self.n);
        let pd = self.dynamics.pos_dim();
        let params = problem.params;
        let pairs = np * (np - 1) / 2;
        let coupled = &mut self.cert.coupled;
        coupled.fill(false);
        let mut d = [0.0; 3];
        for k in 1..=t {
            let mut pair = 0;
            for i in 0..np {
                for j in i + 1..np {
                    let xi = &self.cur.x[(i * (t + 1) + k) * n..][..pd];
                    let xj = &self.cur.x[(j * (t + 1) + k) * n..][..pd];
                    for a in 0..pd {
                        d[a] = xi[a] - xj[a];
                    }
                    let mut active = params.mu > 0.0
                        && crate::game::collision_penalty(1.0, params.radius, &d[..pd]) > 0.0;
                    if let Some(rmin) = params.min_separation {
                        let d2: f64 = d[..pd].iter().map(|v| v * v).sum();
                        active |= self.al.sep[(k - 1) * pairs + pair]
                            + self.al.rho * (rmin * rmin - d2)
                            > 0.0;
                    }
                    if active {
                        coupled[i] = true;
                        coupled[j] = true;
                    }
                    pair += 1;
                }
            }
            // An obstacle term is not quadratic either (own terms: no coupling, but the
            // player's reduced Hessian is no longer the LQ one).
            let obs = &params.obstacles;
            for i in 0..np {
                let p = &self.cur.x[(i * (t + 1) + k) * n..][..pd];
                for (o, shape) in obs.list.iter().enumerate() {
                    let d = shape.distance(p);
                    coupled[i] |= obs.mu > 0.0 && d < obs.radius;
                    if let Some(clear) = obs.clearance {
                        let nu = self.al.obstacle[((k - 1) * np + i) * obs.list.len() + o];
                        coupled[i] |= nu + self.al.rho * (clear - d) > 0.0;
                    }
                }
            }
        }
    }

    /// Writes the direction of non-positive curvature for player `i` failing at step `k` into
    /// `self.du` and returns its curvature (the smallest eigenvalue of `Quu_k`). Allocates
    /// (one small eigen-decomposition): it runs only when a check has failed.
    fn negative_curvature_direction(&mut self, i: usize, k: usize) -> f64 {
        let (t, m) = (self.horizon, self.m);
        let linear = self.dynamics.is_linear();
        let jac = |j: usize| if linear { 0 } else { i * t + j };
        let eig = SymmetricEigen::new(self.cert.quu_saved.clone());
        let mut best = 0;
        for r in 1..m {
            if eig.eigenvalues[r] < eig.eigenvalues[best] {
                best = r;
            }
        }
        let v = eig.eigenvectors.column(best).into_owned();
        self.du.fill(0.0);
        self.du[(i * t + k) * m..(i * t + k + 1) * m].copy_from_slice(v.as_slice());
        let c = &mut self.cert;
        c.dx.gemv(1.0, &self.cur.b[jac(k)], &v, 0.0);
        for j in k + 1..t {
            c.duj.gemv(1.0, &c.k[j], &c.dx, 0.0);
            self.du[(i * t + j) * m..(i * t + j + 1) * m].copy_from_slice(c.duj.as_slice());
            c.dx_next.gemv(1.0, &self.cur.a[jac(j)], &c.dx, 0.0);
            c.dx_next.gemv(1.0, &self.cur.b[jac(j)], &c.duj, 1.0);
            std::mem::swap(&mut c.dx, &mut c.dx_next);
        }
        eig.eigenvalues[best]
    }

    /// Moves player `player` along the direction in `self.du` (curvature `curvature` for its
    /// unit eigenvector) until the potential decreases; returns `false` if it never does.
    pub(super) fn escape(&mut self, problem: &Problem<'_>, curvature: f64) -> bool {
        let mut slope: f64 = self.cur.g.iter().zip(&self.du).map(|(g, d)| g * d).sum();
        if slope > 0.0 {
            self.du.iter_mut().for_each(|d| *d = -*d);
            slope = -slope;
        }
        let size = self.du.iter().fold(0.0_f64, |s, d| s.max(d.abs()));
        if !(size > 0.0 && size.is_finite()) {
            return false;
        }
        // Unit infinity norm: `du' H du` scales with the square of the factor (the
        // eigenvector itself has unit 2-norm).
        let scale = 1.0 / size;
        self.du.iter_mut().for_each(|d| *d *= scale);
        slope *= scale;
        let curv = curvature.min(0.0) * scale * scale;
        let (beta, c) = (self.settings.line_search_beta, self.settings.line_search_c);
        let mut alpha = 1.0;
        for _ in 0..ESCAPE_STEPS {
            for (tu, (u, du)) in self.trial.u.iter_mut().zip(self.cur.u.iter().zip(&self.du)) {
                *tu = u + alpha * du;
            }
            self.evaluate_trial(problem, true);
            let model = alpha * slope + 0.5 * alpha * alpha * curv;
            if self.trial.potential.is_finite()
                && self.trial.norm2.is_finite()
                && self.trial.potential < self.cur.potential
                && self.trial.potential <= self.cur.potential + c * model
            {
                std::mem::swap(&mut self.cur, &mut self.trial);
                // Away from the saddle: back to the Gauss-Newton phase.
                self.full_step = false;
                return true;
            }
            alpha *= beta;
        }
        false
    }
}

/// Backtracking steps of an escape (`0.5^40`: far below any useful step).
const ESCAPE_STEPS: usize = 40;
