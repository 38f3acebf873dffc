//! The decentralized safety filter: the smallest change of a robot's control (the first
//! control of its game plan) that satisfies pairwise high-order control-barrier-function
//! constraints against *every* robot within a sensing radius, a speed-limit barrier and the
//! actuator limits, solved as a QP with Clarabel.
//!
//! Player selection keeps the game small, so the game ignores the robots it did not select;
//! the filter does not. With the paper's barrier (Sec. IV-D) `h = ||p_i - p_j||^2 - r_s^2`,
//! `hdot = 2 (p_i - p_j)'(v_i - v_j)` and
//! `hddot = 2 [ ||v_i - v_j||^2 + (p_i - p_j)'(a_i - a_j) ]`, safety needs
//! `f^CBF = hddot + 2 kappa hdot + kappa^2 h >= 0`. Robot `i` cannot choose `a_j`, so the
//! responsibility is shared: each robot of a pair guarantees half of the constraint,
//!
//! `2 (p_i - p_j)' a_i >= -(1/2) (2 ||v_i - v_j||^2 + 2 kappa hdot + kappa^2 h)`,
//!
//! and the two halves (robot `j` writes the same with `p_j - p_i`) add up to
//! `f^CBF >= 0`. The acceleration is affine in the control for both models,
//! `a_i = a0(x_i) + B(x_i) u` (the quadrotor's thrust direction is its attitude's), so every
//! constraint is linear in `u`. The speed limit is the first-order barrier
//! `h_v = v_max^2 - ||v_i||^2`, `hdot_v = -2 v_i' a_i >= -gamma h_v`.
//!
//! The QP is `min ||u - u_game||^2` subject to those rows and the control box. When
//! `u_game` already satisfies every row the QP is skipped (the common case far from others).
//! When the QP is infeasible (e.g. boxed in between two robots, or a quadrotor whose thrust
//! points away from the pair) the filter falls back to braking, bent toward the barriers:
//! `min ||u - u_brake||^2 + sum_r s_r^2` within the hard box, where `s_r` is the distance of
//! `u` from barrier row `r`'s half-plane (both terms in m/s^2, weighted alike), and says so
//! in its report, so the caller can count it. `u_brake` is the model's brake (double
//! integrator: the acceleration that stops it, scaled into the box; quadrotor: hover), which
//! is also returned as it is if Clarabel fails on the relaxed QP (never seen). Plain braking
//! points along the robot's velocity whatever is around it; in `scenarios/crossing.toml` a
//! braking robot was closed in on to 0.197 m by a neighbour that assumed it would take its
//! half of their pair's constraint. Measured on that scenario (one run each): plain brake 1
//! colliding pair; least violation alone (slack weight 1e6, the game's control as the
//! tie-breaking anchor instead of the brake) 5 pairs, min 0.152 m, 396 infeasible QPs; the
//! blend 0 pairs, min 0.239 m, 163 infeasible QPs.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus,
};

use crate::PlannerError;
use crate::dynamics::{Dynamics, Model};

/// Largest control dimension the filter handles (the quadrotor's 4).
const MAX_M: usize = 4;

/// Parameters of the filter.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterParams {
    /// Safety radius `r_s` of the barrier `h`, metres.
    pub radius: f64,
    /// Class-K gain `kappa` (1/s).
    pub kappa: f64,
    /// Robots within this distance are constrained against, metres.
    pub sensing_radius: f64,
    /// Control bounds `(lower, upper)`, each of length `m`, if any.
    pub control_bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// Speed limit, m/s, if any.
    pub speed_limit: Option<f64>,
    /// Gain `gamma` of the speed barrier (1/s).
    pub speed_gain: f64,
}

impl FilterParams {
    /// Checks signs, finiteness and lengths.
    pub fn validate(&self, m: usize) -> Result<(), PlannerError> {
        let positive = |what: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(PlannerError::InvalidParameter {
                    what,
                    reason: format!("must be finite and > 0, got {v}"),
                })
            }
        };
        positive("FilterParams::radius", self.radius)?;
        positive("FilterParams::kappa", self.kappa)?;
        positive("FilterParams::sensing_radius", self.sensing_radius)?;
        positive("FilterParams::speed_gain", self.speed_gain)?;
        if let Some(v) = self.speed_limit {
            positive("FilterParams::speed_limit", v)?;
        }
        if m > MAX_M {
            return Err(PlannerError::InvalidParameter {
                what: "FilterParams (control dimension)",
                reason: format!("at most {MAX_M} controls, got {m}"),
            });
        }
        if let Some((lo, hi)) = &self.control_bounds
            && (lo.len() != m
                || hi.len() != m
                || lo
                    .iter()
                    .zip(hi)
                    .any(|(l, h)| !(l.is_finite() && h.is_finite() && l <= h)))
        {
            return Err(PlannerError::InvalidParameter {
                what: "FilterParams::control_bounds",
                reason: format!("need {m} finite pairs with lower <= upper"),
            });
        }
        Ok(())
    }
}

/// What the filter did to a control.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FilterOutcome {
    /// The control satisfied every constraint; published as it was.
    Unchanged,
    /// The QP's solution, which differs from the input.
    Modified,
    /// The QP was infeasible (or failed numerically): the brake bent toward the barriers
    /// (the relaxed QP of the module docs), or the plain brake/hover if that failed too.
    Infeasible,
}

/// The result of one filter call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterReport {
    /// What was done.
    pub outcome: FilterOutcome,
    /// `||u_out - u_in||`.
    pub change: f64,
    /// Pairwise barrier rows (robots within the sensing radius).
    pub neighbours: u32,
}

/// The filter of one robot, with its reusable buffers.
#[derive(Debug)]
pub struct SafetyFilter {
    model: Model,
    params: FilterParams,
    settings: DefaultSettings<f64>,
    /// Rows of `G u <= h`, row-major `rows x m`.
    g: Vec<f64>,
    h: Vec<f64>,
}

/// Weight of the squared barrier distances against `||u - u_brake||^2` in the relaxed QP
/// (both in m/s^2: equal weights; a weight of 1e6 anchored at the game's control, i.e. the
/// least violation alone, collided more, see the module docs).
const RELAX_WEIGHT: f64 = 1.0;

/// Slack allowed when checking that a control already satisfies a row (absorbs roundoff, so
/// that a control on a constraint's boundary is not re-solved every tick).
const FEASIBLE_SLACK: f64 = 1e-9;

impl SafetyFilter {
    /// A filter for robots of `model`.
    pub fn new(model: Model, params: FilterParams) -> Result<Self, PlannerError> {
        params.validate(model.control_dim())?;
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .tol_gap_abs(1e-10)
            .tol_gap_rel(1e-10)
            .tol_feas(1e-10)
            .max_iter(100)
            .build()
            .map_err(|e| PlannerError::InvalidParameter {
                what: "SafetyFilter (QP settings)",
                reason: e.to_string(),
            })?;
        Ok(Self {
            model,
            params,
            settings,
            g: Vec::new(),
            h: Vec::new(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &FilterParams {
        &self.params
    }

    /// Filters `u_des` of robot `me` given every robot's state (`states`, `N * n`,
    /// robot-major) and writes the control to publish into `out`.
    pub fn filter(
        &mut self,
        me: usize,
        states: &[f64],
        u_des: &[f64],
        out: &mut [f64],
    ) -> Result<FilterReport, PlannerError> {
        let (n, m, pd) = (
            self.model.state_dim(),
            self.model.control_dim(),
            self.model.pos_dim(),
        );
        if u_des.len() != m
            || out.len() != m
            || !states.len().is_multiple_of(n)
            || me >= states.len() / n
        {
            return Err(PlannerError::Dimension {
                what: "SafetyFilter::filter",
                expected: m,
                got: u_des.len(),
            });
        }
        let robots = states.len() / n;
        let xi = &states[me * n..(me + 1) * n];
        // a(u) = a0 + B u, B column c = a(e_c) - a0 (exact: the acceleration is affine in u).
        let zero = [0.0; MAX_M];
        let mut a0 = [0.0; 3];
        self.model.acceleration(xi, &zero[..m], &mut a0[..pd]);
        let mut bmat = [[0.0; MAX_M]; 3];
        for c in 0..m {
            let mut e = [0.0; MAX_M];
            e[c] = 1.0;
            let mut a = [0.0; 3];
            self.model.acceleration(xi, &e[..m], &mut a[..pd]);
            for r in 0..pd {
                bmat[r][c] = a[r] - a0[r];
            }
        }
        let mut vi = [0.0; 3];
        self.model.velocity(xi, &mut vi[..pd]);

        self.g.clear();
        self.h.clear();
        let (rs, kappa) = (self.params.radius, self.params.kappa);
        let mut neighbours = 0;
        for j in 0..robots {
            if j == me {
                continue;
            }
            let xj = &states[j * n..(j + 1) * n];
            let mut dp = [0.0; 3];
            let mut dv = [0.0; 3];
            let mut vj = [0.0; 3];
            self.model.velocity(xj, &mut vj[..pd]);
            for a in 0..pd {
                dp[a] = xi[a] - xj[a];
                dv[a] = vi[a] - vj[a];
            }
            let d2: f64 = dp[..pd].iter().map(|v| v * v).sum();
            if d2.sqrt() > self.params.sensing_radius {
                continue;
            }
            neighbours += 1;
            let h = d2 - rs * rs;
            let hdot = 2.0 * dot(&dp[..pd], &dv[..pd]);
            let v2 = dot(&dv[..pd], &dv[..pd]);
            // -2 dp' (a0 + B u) <= |dv|^2 + kappa hdot + kappa^2 h / 2.
            for c in 0..m {
                self.g
                    .push(-2.0 * (0..pd).map(|r| dp[r] * bmat[r][c]).sum::<f64>());
            }
            self.h.push(
                v2 + kappa * hdot + 0.5 * kappa * kappa * h + 2.0 * dot(&dp[..pd], &a0[..pd]),
            );
        }
        if let Some(vmax) = self.params.speed_limit {
            // 2 v' (a0 + B u) <= gamma (v_max^2 - |v|^2).
            for c in 0..m {
                self.g
                    .push(2.0 * (0..pd).map(|r| vi[r] * bmat[r][c]).sum::<f64>());
            }
            let hv = vmax * vmax - dot(&vi[..pd], &vi[..pd]);
            self.h
                .push(self.params.speed_gain * hv - 2.0 * dot(&vi[..pd], &a0[..pd]));
        }
        // The barrier rows come first, the box last; only the barrier rows may be relaxed.
        let soft = self.h.len();
        if let Some((lo, hi)) = &self.params.control_bounds {
            for c in 0..m {
                for (sign, bound) in [(1.0, hi[c]), (-1.0, -lo[c])] {
                    for cc in 0..m {
                        self.g.push(if cc == c { sign } else { 0.0 });
                    }
                    self.h.push(bound);
                }
            }
        }
        let rows = self.h.len();
        let satisfied = (0..rows).all(|r| {
            let lhs: f64 = (0..m).map(|c| self.g[r * m + c] * u_des[c]).sum();
            lhs <= self.h[r] + FEASIBLE_SLACK * (1.0 + self.h[r].abs())
        });
        if satisfied {
            out.copy_from_slice(u_des);
            return Ok(FilterReport {
                outcome: FilterOutcome::Unchanged,
                change: 0.0,
                neighbours,
            });
        }
        let outcome = if self.solve_qp(u_des, m, rows, 0, out) {
            FilterOutcome::Modified
        } else {
            let mut brake = [0.0; MAX_M];
            self.brake(xi, &mut brake[..m]);
            if !self.solve_qp(&brake[..m], m, rows, soft, out) {
                out.copy_from_slice(&brake[..m]);
            }
            FilterOutcome::Infeasible
        };
        let change = u_des
            .iter()
            .zip(out.iter())
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        Ok(FilterReport {
            outcome,
            change,
            neighbours,
        })
    }

    /// `min 1/2 ||u - u_des||^2` s.t. `G u <= h`; `false` unless Clarabel solved it.
    ///
    /// With `soft > 0` the first `soft` rows (the barriers) get slacks `s >= 0`,
    /// `G_r u - ||G_r|| s_r <= h_r` (so `s_r` is the distance from the row's half-plane),
    /// weighted by [`RELAX_WEIGHT`] in the objective.
    fn solve_qp(&self, u_des: &[f64], m: usize, rows: usize, soft: usize, out: &mut [f64]) -> bool {
        let nv = m + soft;
        let nr = rows + soft;
        let mut diag = vec![1.0; m];
        diag.resize(nv, RELAX_WEIGHT);
        let p = CscMatrix::new(nv, nv, (0..=nv).collect(), (0..nv).collect(), diag);
        let mut q: Vec<f64> = u_des.iter().map(|v| -v).collect();
        q.resize(nv, 0.0);
        // CSC of [G -I_soft; 0 -I_soft] (the second block: s >= 0), G kept dense (small).
        let mut colptr = Vec::with_capacity(nv + 1);
        let (mut rowval, mut nzval) = (Vec::new(), Vec::new());
        colptr.push(0);
        for c in 0..m {
            for r in 0..rows {
                rowval.push(r);
                nzval.push(self.g[r * m + c]);
            }
            colptr.push(rowval.len());
        }
        for r in 0..soft {
            // The slack is scaled by the row's norm: s_r is then the distance of u from the
            // row's half-plane (m/s^2), so near and far robots count alike (unscaled, a far
            // robot's row, with its large `2 (p_i - p_j)`, would outweigh a near one's).
            let norm = self.g[r * m..(r + 1) * m]
                .iter()
                .map(|v| v * v)
                .sum::<f64>()
                .sqrt()
                .max(f64::MIN_POSITIVE);
            rowval.extend([r, rows + r]);
            nzval.extend([-norm, -1.0]);
            colptr.push(rowval.len());
        }
        let a = CscMatrix::new(nr, nv, colptr, rowval, nzval);
        let mut b = self.h.clone();
        b.resize(nr, 0.0);
        let cones = [NonnegativeConeT(nr)];
        let Ok(mut solver) = DefaultSolver::new(&p, &q, &a, &b, &cones, self.settings.clone())
        else {
            return false;
        };
        solver.solve();
        let ok = matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) && solver.solution.x.iter().all(|v| v.is_finite());
        if !ok {
            return false;
        }
        out.copy_from_slice(&solver.solution.x[..m]);
        // The interior-point solution sits within tolerance of the box; make it exact.
        if let Some((lo, hi)) = &self.params.control_bounds {
            for c in 0..m {
                out[c] = out[c].clamp(lo[c], hi[c]);
            }
        }
        true
    }

    /// The model's brake/hover control, scaled (direction kept) into the control box: the
    /// anchor of the relaxed QP and the last resort.
    fn brake(&self, x: &[f64], out: &mut [f64]) {
        self.model.fallback_control(x, out);
        if let Some((lo, hi)) = &self.params.control_bounds {
            scale_into_box(out, lo, hi);
        }
    }
}

/// Scales `u` toward zero (keeping its direction) until it lies in `[lo, hi]`; needs
/// `lo <= 0 <= hi` (then zero is inside and the scaled vector exists).
pub fn scale_into_box(u: &mut [f64], lo: &[f64], hi: &[f64]) {
    let mut s = 1.0_f64;
    for c in 0..u.len() {
        if u[c] > hi[c] && u[c] > 0.0 {
            s = s.min(hi[c].max(0.0) / u[c]);
        } else if u[c] < lo[c] && u[c] < 0.0 {
            s = s.min(lo[c].min(0.0) / u[c]);
        }
    }
    for (c, v) in u.iter_mut().enumerate() {
        *v = (*v * s).clamp(lo[c].min(0.0), hi[c].max(0.0));
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
