//! The pair rows of the braking barrier (formulas in the parent module's docs) and their
//! exact evaluation: a control is checked on the exact `Phi`, not on the convex bound the
//! conic program uses.

use super::FilterParams;

/// Roundoff allowed when a control is checked against a row, metres (see the module docs:
/// the only erosion of the barrier, per tick).
pub(super) const ROW_SLACK: f64 = 1e-12;

/// Relative margin below the speed limit of an accepted control.
const SPEED_MARGIN: f64 = 1e-9;

/// Bisection steps when a solution is pulled toward the brake (2^-40 of the segment).
const PULL_STEPS: usize = 40;

/// One robot as the filter sees it: position, velocity and brake.
#[derive(Debug, Clone, Copy)]
pub(super) struct Robot {
    pub p: [f64; 2],
    pub v: [f64; 2],
    pub brake: [f64; 2],
}

impl Robot {
    /// Distance from this robot to the position of state `x`.
    pub fn distance(&self, x: &[f64]) -> f64 {
        (self.p[0] - x[0]).hypot(self.p[1] - x[1])
    }

    /// The velocity after a tick of control `u`.
    pub fn next_velocity(&self, u: &[f64], dt: f64) -> [f64; 2] {
        [self.v[0] + u[0] * dt, self.v[1] + u[1] * dt]
    }

    /// The bound `e = v (|v| / (2 alpha) + dt/2)` of its braking displacement.
    fn braking_reach(&self, alpha: f64, dt: f64) -> [f64; 2] {
        let y = reach_per_speed(norm(self.v), alpha, dt);
        [self.v[0] * y, self.v[1] * y]
    }
}

/// How the conic program bounds `Phi` of one row (both bounds are tight at the brake).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Bound {
    /// The brake still closes in (`c = x_b / s_b > 0`):
    /// `Phi <= (x^2 / c + c |w|^2) / (4 alpha) + x dt / 2`.
    Closing(f64),
    /// The brake does not close in: `Phi <= x (v_max / (2 alpha) + dt / 2)`.
    Opening,
}

/// One pair's constraint on the ego control `u`, `w = v + u dt`:
/// `Phi(w) - (dt^2/2) m'u <= rhs` with `Phi(w) = (-m'w)_+ (|w| / (2 alpha) + dt/2)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct PairRow {
    /// Unit normal `m`, pointing from the other robot's braking reach to the ego's.
    pub m: [f64; 2],
    /// The convex bound of `Phi` in the conic program.
    pub bound: Bound,
    /// Right-hand side: the ego's brake value plus its share of the pair's slack.
    pub rhs: f64,
}

/// `sigma(s) / s = s / (2 alpha) + dt / 2`: braking reach per unit of speed.
fn reach_per_speed(speed: f64, alpha: f64, dt: f64) -> f64 {
    speed / (2.0 * alpha) + 0.5 * dt
}

/// The braking distance bound `sigma(s) = s^2 / (2 alpha) + s dt / 2`.
pub(super) fn sigma(speed: f64, alpha: f64, dt: f64) -> f64 {
    speed * reach_per_speed(speed, alpha, dt)
}

fn norm(a: [f64; 2]) -> f64 {
    a[0].hypot(a[1])
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// `Phi_m(w) = (-m'w)_+ (|w| / (2 alpha) + dt/2)`: how far a robot with velocity `w` can
/// still move against `m` while it brakes.
pub(super) fn phi(m: [f64; 2], w: [f64; 2], alpha: f64, dt: f64) -> f64 {
    (-dot(m, w)).max(0.0) * reach_per_speed(norm(w), alpha, dt)
}

/// The point nearest the origin of the segment `a + lambda d`, `lambda in [0, 1]`.
fn nearest_on_segment(a: [f64; 2], d: [f64; 2]) -> [f64; 2] {
    let dd = dot(d, d);
    let lambda = if dd > 0.0 {
        (-dot(a, d) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    [a[0] + lambda * d[0], a[1] + lambda * d[1]]
}

/// The separating normal `n` of the two robots' braking segments `[p, p + e]` and the
/// barrier `h_n = n'dp - D_s - Phi_n(v_i) - Phi_{-n}(v_j)`, which is the segments' distance
/// less `D_s` when they are apart. `n` is the direction of the point nearest the origin of
/// the parallelogram `dp + lambda_i e_i - lambda_j e_j`; when it contains the origin (the
/// barrier is violated) `n` is the direction of `dp`.
pub(super) fn separation(
    ego: &Robot,
    other: &Robot,
    params: &FilterParams,
    dt: f64,
) -> ([f64; 2], f64) {
    let alpha = params.braking();
    let (ei, ej) = (ego.braking_reach(alpha, dt), other.braking_reach(alpha, dt));
    let dp = [ego.p[0] - other.p[0], ego.p[1] - other.p[1]];
    let minus_ej = [-ej[0], -ej[1]];
    let corner_i = [dp[0] + ei[0], dp[1] + ei[1]];
    let corner_j = [dp[0] - ej[0], dp[1] - ej[1]];
    let edges = [
        nearest_on_segment(dp, ei),
        nearest_on_segment(corner_j, ei),
        nearest_on_segment(dp, minus_ej),
        nearest_on_segment(corner_i, minus_ej),
    ];
    let mut z = edges[0];
    for e in &edges[1..] {
        if norm(*e) < norm(z) {
            z = *e;
        }
    }
    // The origin is inside when dp = -lambda_i e_i + lambda_j e_j with both in [0, 1].
    let det = ei[0] * ej[1] - ei[1] * ej[0];
    let inside = det.abs() > 1e-15 && {
        let li = (-dp[0] * ej[1] + dp[1] * ej[0]) / det;
        let lj = (ei[0] * dp[1] - ei[1] * dp[0]) / det;
        (0.0..=1.0).contains(&li) && (0.0..=1.0).contains(&lj)
    };
    let n = if !inside && norm(z) > 1e-12 {
        [z[0] / norm(z), z[1] / norm(z)]
    } else if norm(dp) > 1e-12 {
        [dp[0] / norm(dp), dp[1] / norm(dp)]
    } else {
        [1.0, 0.0]
    };
    let h = dot(n, dp)
        - params.radius
        - phi(n, ego.v, alpha, dt)
        - phi([-n[0], -n[1]], other.v, alpha, dt);
    (n, h)
}

/// The ego's row against `other`, taking `share` of the pair's slack `S`.
pub(super) fn pair_row(
    ego: &Robot,
    other: &Robot,
    share: f64,
    params: &FilterParams,
    dt: f64,
) -> PairRow {
    let alpha = params.braking();
    let (n, h) = separation(ego, other, params, dt);
    let minus_n = [-n[0], -n[1]];
    let half = 0.5 * dt * dt;
    let braked = |r: &Robot| {
        [
            r.p[0] + r.v[0] * dt + r.brake[0] * half,
            r.p[1] + r.v[1] * dt + r.brake[1] * half,
        ]
    };
    let (pi, pj) = (braked(ego), braked(other));
    let (wi, wj) = (
        ego.next_velocity(&ego.brake, dt),
        other.next_velocity(&other.brake, dt),
    );
    let (phi_i, phi_j) = (phi(n, wi, alpha, dt), phi(minus_n, wj, alpha, dt));
    // h_n after a tick of braking by both: at least h (braking never decreases h_n).
    let after = dot(n, [pi[0] - pj[0], pi[1] - pj[1]]) - params.radius - phi_i - phi_j;
    let slack = (after - (1.0 - params.kappa * dt) * h).max(0.0);
    let bound = closing_bound(n, wi);
    PairRow {
        m: n,
        bound,
        rhs: phi_i - half * dot(n, ego.brake) + share * slack,
    }
}

/// Whether the ego's braking velocity `wi` closes on the half-plane of normal `n` (and how
/// steeply: the cosine of the angle, at most 1) or opens from it.
fn closing_bound(n: [f64; 2], wi: [f64; 2]) -> Bound {
    let closing = (-dot(n, wi)).max(0.0);
    if closing > 0.0 {
        Bound::Closing((closing / norm(wi)).min(1.0))
    } else {
        Bound::Opening
    }
}

/// The ego's row against a static convex obstacle (parent module, *Static obstacles*): the
/// supporting half-plane at the obstacle point `q` with outward normal `n`, distance `d_o`.
/// The obstacle never moves, so the ego takes the whole slack.
pub(super) fn obstacle_row(
    ego: &Robot,
    n: [f64; 2],
    q: [f64; 2],
    d_o: f64,
    params: &FilterParams,
    dt: f64,
) -> PairRow {
    let alpha = params.braking();
    let half = 0.5 * dt * dt;
    let h = dot(n, [ego.p[0] - q[0], ego.p[1] - q[1]]) - d_o - phi(n, ego.v, alpha, dt);
    let pi = [
        ego.p[0] + ego.v[0] * dt + ego.brake[0] * half,
        ego.p[1] + ego.v[1] * dt + ego.brake[1] * half,
    ];
    let wi = ego.next_velocity(&ego.brake, dt);
    let phi_i = phi(n, wi, alpha, dt);
    // h_n after a tick of braking: at least h (braking never decreases h_n).
    let after = dot(n, [pi[0] - q[0], pi[1] - q[1]]) - d_o - phi_i;
    let slack = (after - (1.0 - params.kappa * dt) * h).max(0.0);
    let bound = closing_bound(n, wi);
    PairRow {
        m: n,
        bound,
        rhs: phi_i - half * dot(n, ego.brake) + slack,
    }
}

/// The point of the ego's braking segment `[p, p + e]` nearest the convex obstacle `o` and
/// the obstacle's outward normal there: a golden-section search of the signed distance
/// along the segment (convex in the segment parameter, as the obstacle is convex). Any
/// point of the segment gives a valid row (the half-plane at its closest obstacle point
/// contains the obstacle); the nearest gives the tightest.
pub(super) fn nearest_obstacle_point(
    ego: &Robot,
    o: &crate::obstacle::Obstacle,
    params: &FilterParams,
    dt: f64,
) -> ([f64; 2], [f64; 2]) {
    let e = ego.braking_reach(params.braking(), dt);
    let at = |l: f64| [ego.p[0] + l * e[0], ego.p[1] + l * e[1]];
    let (mut a, mut b) = (0.0_f64, 1.0_f64);
    if dot(e, e) > 0.0 {
        let g = 0.5 * (5f64.sqrt() - 1.0);
        let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
        let (mut fc, mut fd) = (o.distance(&at(c)), o.distance(&at(d)));
        for _ in 0..GOLDEN_STEPS {
            if fc <= fd {
                b = d;
                (d, fd) = (c, fc);
                c = b - g * (b - a);
                fc = o.distance(&at(c));
            } else {
                a = c;
                (c, fc) = (d, fd);
                d = a + g * (b - a);
                fd = o.distance(&at(d));
            }
        }
        // The end points too: the minimum of a convex function on [0, 1] may sit there.
        for l in [0.0, 1.0] {
            if o.distance(&at(l)) < o.distance(&at(0.5 * (a + b))) {
                (a, b) = (l, l);
            }
        }
    } else {
        b = 0.0;
    }
    let y = at(0.5 * (a + b));
    let prox = o.proximity(&y);
    let q = prox.closest(&y);
    ([prox.normal[0], prox.normal[1]], [q[0], q[1]])
}

/// Golden-section steps of [`nearest_obstacle_point`] (0.618^60: 3e-13 of the segment).
const GOLDEN_STEPS: usize = 60;

/// Whether `u` lies in the box, meets the speed limit and every row (exactly, to
/// [`ROW_SLACK`]).
pub(super) fn satisfies(
    ego: &Robot,
    rows: &[PairRow],
    params: &FilterParams,
    dt: f64,
    u: &[f64],
) -> bool {
    let (lo, hi) = &params.control_bounds;
    if (0..2).any(|c| !(u[c] >= lo[c] && u[c] <= hi[c])) {
        return false;
    }
    let w = ego.next_velocity(u, dt);
    // A hair below the limit, so that the coordinator's own speed check (which rounds
    // differently) never clips a filtered control.
    if norm(w) > params.speed_limit * (1.0 - SPEED_MARGIN) {
        return false;
    }
    let alpha = params.braking();
    let half = 0.5 * dt * dt;
    rows.iter()
        .all(|r| phi(r.m, w, alpha, dt) - half * dot(r.m, [u[0], u[1]]) <= r.rhs + ROW_SLACK)
}

/// Writes into `out` the point of the segment from the brake to `u` (clamped into the box)
/// nearest `u` that meets every row: `u` itself when it does, the brake at worst (it meets
/// them all).
pub(super) fn pull_toward_brake(
    ego: &Robot,
    rows: &[PairRow],
    params: &FilterParams,
    dt: f64,
    u: &[f64; 2],
    out: &mut [f64],
) {
    let (lo, hi) = &params.control_bounds;
    let target = [u[0].clamp(lo[0], hi[0]), u[1].clamp(lo[1], hi[1])];
    let at = |lambda: f64| {
        [
            ego.brake[0] + lambda * (target[0] - ego.brake[0]),
            ego.brake[1] + lambda * (target[1] - ego.brake[1]),
        ]
    };
    if satisfies(ego, rows, params, dt, &target) {
        out.copy_from_slice(&target);
        return;
    }
    let (mut ok, mut bad) = (0.0, 1.0);
    for _ in 0..PULL_STEPS {
        let mid = 0.5 * (ok + bad);
        if satisfies(ego, rows, params, dt, &at(mid)) {
            ok = mid;
        } else {
            bad = mid;
        }
    }
    out.copy_from_slice(&at(ok));
}
