//! The safety filter of a model whose control is not its acceleration (the quadrotor, the
//! unicycle): a *backup-set* filter. Every robot's fallback is a time-invariant brake (its model's
//! `fallback_control`, scaled into the box as the coordinator applies it); the filter
//! predicts where a braking robot goes by simulating that brake with the coordinator's own
//! integration (the same model, the same substeps), so the prediction is the true motion.
//!
//! # The sets
//! `B(x)`: the positions of the brake's trajectory from state `x` at every substep end, until
//! it settles (`RobotModel::at_rest` within [`SETTLED`]: for the quadrotor speed, tilt and
//! rates, for the unicycle its speed) or [`HORIZON_TICKS`] pass. Because
//! the brake is time-invariant, the trajectory from the next state of a braking robot is the
//! tail of the one from this state: **braking never leaves `B`**, `B(x+) ⊂ B(x)`. A robot
//! that applies `u` for one tick and then brakes commits to `E(x, u)`: the substep positions
//! of that tick, then `B(x+)`; `E(x, brake) = B(x)`.
//!
//! # The rows (one per robot within the sensing radius)
//! For the pair `i, j`, `n` is the unit direction that best separates the hulls of `B_i` and
//! `B_j` (module `gjk`, computed in the order lower id first so that both robots get exactly
//! opposite directions), `m_i = min_{B_i} n'q`, `M_j = max_{B_j} n'q`, and the pair's barrier
//! is `h = m_i - M_j - D_s`. Robot `i` keeps its candidate set on its side:
//!
//! `min_{q in E_i(u)} n'q >= m_i - w_i S`,  `S = kappa dt max(h, 0)`,  `w_i + w_j = 1`,
//!
//! (`w_i = 1/2`, all of it against an inert robot, which brakes), so that when both do the
//! hulls of `E_i` and `E_j` are at least `D_s + h - S >= D_s` apart along `n` (`h >= 0`),
//! and `h` decays by at most `(1 - kappa dt)` per tick. The brake meets every row (`E = B`).
//!
//! # The reach cap
//! Rows bind only robots within the sensing radius. Every candidate set is also capped in
//! path length at `L` (the brake's path from `RobotModel::cruising_state` at the speed
//! limit: level flight, or straight driving): the brake's
//! set is the tail of the last accepted one, so it is never longer, and every committed
//! position stays within `L` of the robot. A pair farther apart than `D_s + 2 L` (the least
//! sensing radius) is then separated whatever it commits to.
//!
//! # Continuous time
//! While `h >= 0` for every pair at a tick, the hulls of the committed sets are `D_s` apart
//! until the next one, and each robot's path between two sampled positions stays within
//! `a_max h_s^2 / 8` of their chord (`h_s` the substep, `a_max` the largest acceleration the
//! box allows), so every pair stays `D_s - a_max h_s^2 / 4` apart at every instant, less the
//! motion left when the brake is called settled (below 1 mm, tested). The search: the game's
//! control (clipped into the box) if it meets every row and the cap, otherwise the point
//! closest to it on the segment toward the brake (bisection; the brake end always passes).

use crate::dynamics::{Dynamics, Model, RobotModel};

use super::gjk::{P3, separating_direction};
use super::{FilterOutcome, FilterParams, scale_into_box};

/// Longest brake simulated, ticks (a settled brake takes 2-4 s from 1.5 m/s).
pub(super) const HORIZON_TICKS: usize = 120;
/// Speed (m/s), tilt (rad) and body rates (rad/s) below which the brake counts as settled.
pub(super) const SETTLED: f64 = 1e-3;
/// Bound on how far a settled brake still moves, m (tested: `planner/tests/filter.rs`).
pub(super) const SETTLED_TAIL: f64 = 1e-3;
/// Largest state and control dimensions of a model the filter takes (the quadrotor's).
const MAX_N: usize = 12;
const MAX_M: usize = 4;
/// Bisection steps toward the brake (2^-12 of the segment).
const SEARCH_STEPS: usize = 12;
/// Roundoff allowed in a row, metres.
const ROW_SLACK: f64 = 1e-12;

/// A committed set: sampled positions and the path length through them.
#[derive(Debug, Clone, Default)]
pub(super) struct Committed {
    pub points: Vec<P3>,
    pub length: f64,
    pub settled: bool,
}

/// One pair's row: `min_{E(u)} n'q >= bound`.
#[derive(Debug, Clone, Copy)]
struct Row {
    n: P3,
    bound: f64,
}

/// The backup-set filter's model, integration and buffers.
#[derive(Debug)]
pub(super) struct BackupFilter {
    /// State, control and position dimensions of the model.
    n: usize,
    m: usize,
    pd: usize,
    /// The tick model (its brake).
    plan: Model,
    /// The coordinator's substep model (the true motion).
    truth: Model,
    substeps: u32,
    bounds: (Vec<f64>, Vec<f64>),
    /// The reach cap `L`, m.
    pub reach: f64,
    rows: Vec<Row>,
    ego_brake: Committed,
    other: Committed,
    candidate: Committed,
}

/// Euclidean distance of two points.
fn distance(a: &P3, b: &P3) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn dot(a: &P3, b: &P3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl BackupFilter {
    /// The filter of `model` (the tick model) with the coordinator's `substeps`.
    pub(super) fn new(model: &Model, params: &FilterParams) -> Self {
        let sub = model.dt() / f64::from(params.substeps);
        let (n, m, pd) = (model.state_dim(), model.control_dim(), model.pos_dim());
        debug_assert!(n <= MAX_N && m <= MAX_M && pd <= 3);
        let mut f = Self {
            n,
            m,
            pd,
            plan: model.clone(),
            truth: model.with_dt(sub),
            substeps: params.substeps,
            bounds: params.control_bounds.clone(),
            reach: 0.0,
            rows: Vec::new(),
            ego_brake: Committed::default(),
            other: Committed::default(),
            candidate: Committed::default(),
        };
        let mut cruising = [0.0; MAX_N];
        model.cruising_state(params.speed_limit, &mut cruising[..n]);
        let mut set = Committed::default();
        f.commit(&cruising[..n], None, &mut set);
        f.reach = set.length;
        f
    }

    /// The brake at `x`, scaled into the box as the coordinator applies a fallback.
    pub(super) fn brake(&self, x: &[f64], out: &mut [f64]) {
        self.plan.fallback_control(x, out);
        scale_into_box(out, &self.bounds.0, &self.bounds.1);
    }

    /// `E(x, first)`: one tick of `first` (the brake when `None`), then the brake.
    fn commit(&self, x0: &[f64], first: Option<&[f64]>, set: &mut Committed) {
        let (n, m) = (self.n, self.m);
        set.points.clear();
        set.points.push(self.point(x0));
        set.length = 0.0;
        set.settled = false;
        let mut xb = [0.0; MAX_N];
        let x = &mut xb[..n];
        x.copy_from_slice(&x0[..n]);
        let mut next = [0.0; MAX_N];
        let mut ub = [0.0; MAX_M];
        let u = &mut ub[..m];
        for tick in 0..HORIZON_TICKS {
            if tick > 0 && self.plan.at_rest(x, SETTLED) {
                set.settled = true;
                return;
            }
            match (tick, first) {
                (0, Some(f)) => u.copy_from_slice(&f[..m]),
                _ => self.brake(x, u),
            }
            for _ in 0..self.substeps {
                self.truth.step(x, u, &mut next[..n]);
                x.copy_from_slice(&next[..n]);
                let p = self.point(x);
                let last = set.points[set.points.len() - 1];
                set.length += distance(&p, &last);
                set.points.push(p);
            }
            if !x.iter().all(|v| v.is_finite()) {
                return;
            }
        }
        set.settled = self.plan.at_rest(x, SETTLED);
    }

    /// The position of state `x` as a 3-D point (`z = 0` for a planar model).
    #[inline]
    fn point(&self, x: &[f64]) -> P3 {
        std::array::from_fn(|a| if a < self.pd { x[a] } else { 0.0 })
    }

    /// Filters `u_des` (see the module docs); returns the outcome and the row count.
    pub(super) fn filter(
        &mut self,
        me: usize,
        states: &[f64],
        inert: &[bool],
        params: &FilterParams,
        u_des: &[f64],
        out: &mut [f64],
    ) -> (FilterOutcome, u32) {
        let (n, m) = (self.n, self.m);
        let x = &states[me * n..(me + 1) * n];
        let mut brake_buf = [0.0; MAX_M];
        let brake = &mut brake_buf[..m];
        self.brake(x, brake);
        if inert.get(me).copied().unwrap_or(false) {
            out.copy_from_slice(brake);
            return (changed(u_des, out), 0);
        }
        self.collect_rows(me, states, inert, params);
        let (lo, hi) = &self.bounds;
        let mut clipped_buf = [0.0; MAX_M];
        let clipped = &mut clipped_buf[..m];
        clipped.copy_from_slice(&u_des[..m]);
        // What the coordinator will apply, so that the set checked is the motion applied (the
        // brake only slows down, so every blend toward it keeps the speed limit too).
        super::actuate(
            &self.plan,
            x,
            clipped,
            Some((lo, hi)),
            Some(params.speed_limit),
        );
        let mut cand_buf = [0.0; MAX_M];
        let cand = &mut cand_buf[..m];
        if self.passes(x, clipped) {
            out.copy_from_slice(clipped);
            return (changed(u_des, out), self.rows.len() as u32);
        }
        // The brake commits to `B(x)`, already simulated for the rows (`E(x, brake) = B(x)`).
        if !self.admits(&self.ego_brake) {
            // The invariant was broken from outside (a pair that started too close, or a
            // neighbour whose control is not filtered): the brake is the safest choice.
            out.copy_from_slice(brake);
            return (FilterOutcome::Infeasible, self.rows.len() as u32);
        }
        let (mut good, mut bad) = (1.0_f64, 0.0_f64);
        for _ in 0..SEARCH_STEPS {
            let mid = 0.5 * (good + bad);
            blend(clipped, brake, mid, cand);
            if self.passes(x, cand) {
                good = mid;
            } else {
                bad = mid;
            }
        }
        blend(clipped, brake, good, out);
        (FilterOutcome::Modified, self.rows.len() as u32)
    }

    /// The rows against every robot within the sensing radius with a finite state.
    fn collect_rows(&mut self, me: usize, states: &[f64], inert: &[bool], params: &FilterParams) {
        let n = self.n;
        let x = &states[me * n..(me + 1) * n];
        let (pi, mut ego) = (self.point(x), std::mem::take(&mut self.ego_brake));
        let mut other = std::mem::take(&mut self.other);
        self.commit(x, None, &mut ego);
        self.rows.clear();
        for j in (0..states.len() / n).filter(|&j| j != me) {
            let xj = &states[j * n..(j + 1) * n];
            let pj = self.point(xj);
            let d = distance(&pi, &pj);
            if !xj.iter().all(|v| v.is_finite()) || d > params.sensing_radius {
                continue;
            }
            self.commit(xj, None, &mut other);
            // Lower id first, so both robots of the pair get exactly opposite directions.
            let n = if me < j {
                separating_direction(&ego.points, &other.points)
            } else {
                separating_direction(&other.points, &ego.points).map(|n| n.map(|c| -c))
            };
            // Touching hulls: no separating direction; the pair's line of centres keeps the
            // ego from closing in further (the brake meets it, `S = 0`).
            let n = n.unwrap_or_else(|| {
                let v = [pi[0] - pj[0], pi[1] - pj[1], pi[2] - pj[2]];
                let l = dot(&v, &v).sqrt().max(1e-12);
                v.map(|c| c / l)
            });
            let m_i = min_along(&ego.points, &n);
            let big_m = -min_along(&other.points, &n.map(|c| -c));
            let h = m_i - big_m - params.radius;
            let share = if inert.get(j).copied().unwrap_or(false) {
                1.0
            } else {
                0.5
            };
            let slack = params.kappa * self.plan.dt() * h.max(0.0);
            self.rows.push(Row {
                n,
                bound: m_i - share * slack,
            });
        }
        self.ego_brake = ego;
        self.other = other;
    }

    /// Whether `u` commits to a set that [`Self::admits`].
    fn passes(&mut self, x: &[f64], u: &[f64]) -> bool {
        let mut cand = std::mem::take(&mut self.candidate);
        self.commit(x, Some(u), &mut cand);
        let ok = self.admits(&cand);
        self.candidate = cand;
        ok
    }

    /// Whether a committed set is settled, within the reach cap and meets every row.
    fn admits(&self, set: &Committed) -> bool {
        set.settled
            && set.length <= self.reach * (1.0 + 1e-12) + 1e-12
            && self
                .rows
                .iter()
                .all(|r| min_along(&set.points, &r.n) >= r.bound - ROW_SLACK)
    }
}

fn min_along(points: &[P3], n: &P3) -> f64 {
    points
        .iter()
        .map(|p| dot(p, n))
        .fold(f64::INFINITY, f64::min)
}

/// `(1 - t) a + t b`.
fn blend(a: &[f64], b: &[f64], t: f64, out: &mut [f64]) {
    for c in 0..a.len() {
        out[c] = (1.0 - t) * a[c] + t * b[c];
    }
}

fn changed(u_des: &[f64], out: &[f64]) -> FilterOutcome {
    if out == u_des {
        FilterOutcome::Unchanged
    } else {
        FilterOutcome::Modified
    }
}
