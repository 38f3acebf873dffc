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

use super::evaluate::evaluate;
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
        let (np, t, n, m) = (self.n_players, self.horizon, self.n, self.m);
        self.build_hessians_with(problem, true, true);
        let linear = self.dynamics.is_linear();
        let jac = |i: usize, k: usize| if linear { 0 } else { i * t + k };
        let tol = self.settings.certificate_tolerance;
        let second = self.second_order;
        for i in (0..np).filter(|&i| !self.fixed[i]) {
            let c = &mut self.cert;
            c.p.copy_from(&self.hess[t].view((i * n, i * n), (n, n)));
            for k in (0..t).rev() {
                let ik = i * t + k;
                let (a, b) = (&self.cur.a[jac(i, k)], &self.cur.b[jac(i, k)]);
                let (at, bt) = (&self.cur.at[jac(i, k)], &self.cur.bt[jac(i, k)]);
                c.pb.gemm(1.0, &c.p, b, 0.0);
                c.pa.gemm(1.0, &c.p, a, 0.0);
                c.quu.gemm(1.0, bt, &c.pb, 0.0);
                c.qux.gemm(1.0, bt, &c.pa, 0.0);
                for r in 0..m {
                    c.quu[(r, r)] += self.rhat[ik * m + r];
                }
                if second {
                    c.quu += &self.luu[ik];
                    for r in 0..m {
                        for s in 0..n {
                            c.qux[(r, s)] += self.lxu[ik][(s, r)];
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
                c.quu_saved.copy_from(&c.quu);
                if !cholesky_factor(&mut c.quu, tol) {
                    let curvature = self.negative_curvature_direction(i, k);
                    return SecondOrder::Indefinite {
                        player: i,
                        stage: k,
                        curvature,
                    };
                }
                let kk = &mut c.k[k];
                kk.copy_from(&c.qux);
                cholesky_solve(&c.quu, kk);
                kk.neg_mut();
                if k == 0 {
                    break;
                }
                c.p.copy_from(&self.hess[k].view((i * n, i * n), (n, n)));
                c.p.gemm(1.0, at, &c.pa, 1.0);
                c.p.gemm_tr(1.0, &c.qux, &c.k[k], 1.0);
                if second {
                    c.p += &self.lxx[ik];
                }
                for r in 0..n {
                    for s in r + 1..n {
                        let v = 0.5 * (c.p[(r, s)] + c.p[(s, r)]);
                        c.p[(r, s)] = v;
                        c.p[(s, r)] = v;
                    }
                }
            }
        }
        SecondOrder::Certified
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
            evaluate(
                &self.dynamics,
                problem,
                &self.fixed,
                &self.al,
                self.horizon,
                &mut self.trial,
                &mut self.stage_grad,
            );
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
