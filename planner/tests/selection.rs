//! Player selection (Sec. IV): hand-computed scores and orders for every scheme, the paper's
//! motivating case, finite differences against analytic derivatives, tie-breaking, input
//! validation and method names.

#![allow(clippy::unwrap_used)]

use nalgebra::DMatrix;
use planner::selection::{
    MAX_CONTROL_DIM, Method, Observation, ParseMethodError, Ranked, SelectionParams, score, select,
};
use planner::{Dims, DoubleIntegrator, Dynamics, PlannerError};

/// A robot with a double-integrator state `[px, py, vx, vy]`, its previous state and control.
#[derive(Debug, Clone)]
struct Robot {
    id: u32,
    x: Vec<f64>,
    prev: Option<Vec<f64>>,
    u: Vec<f64>,
}

impl Robot {
    fn new(id: u32, p: [f64; 2], v: [f64; 2]) -> Self {
        Self {
            id,
            x: vec![p[0], p[1], v[0], v[1]],
            prev: None,
            u: vec![0.0, 0.0],
        }
    }
    /// The ego robot of most cases: id 0, at rest at the origin.
    fn ego() -> Self {
        Self::new(0, [0.0, 0.0], [0.0, 0.0])
    }
    /// Robot `id` at rest at `p`.
    fn rest(id: u32, p: [f64; 2]) -> Self {
        Self::new(id, p, [0.0, 0.0])
    }
    fn prev(mut self, p: [f64; 2]) -> Self {
        self.prev = Some(vec![p[0], p[1], self.x[2], self.x[3]]);
        self
    }
    fn control(mut self, u: [f64; 2]) -> Self {
        self.u = u.to_vec();
        self
    }
    fn obs(&self) -> Observation<'_> {
        Observation {
            id: self.id,
            state: &self.x,
            prev_state: self.prev.as_deref(),
            control: &self.u,
        }
    }
}

fn run<D: Dynamics>(
    method: Method,
    dynamics: &D,
    params: &SelectionParams,
    ego: &Robot,
    others: &[Robot],
    p: usize,
) -> Vec<Ranked> {
    let obs: Vec<Observation<'_>> = others.iter().map(Robot::obs).collect();
    let mut out = Vec::new();
    select(method, dynamics, params, &ego.obs(), &obs, p, &mut out).unwrap();
    out
}

fn ids(r: &[Ranked]) -> Vec<u32> {
    r.iter().map(|x| x.id).collect()
}

fn assert_close(got: f64, want: f64, rel: f64) {
    let tol = rel * want.abs().max(1e-300);
    assert!(
        (got - want).abs() <= tol,
        "got {got:e}, want {want:e} (relative error {:e})",
        ((got - want) / want).abs()
    );
}

fn assert_scores(r: &[Ranked], want: &[(u32, f64)]) {
    assert_eq!(
        ids(r),
        want.iter().map(|w| w.0).collect::<Vec<_>>(),
        "{r:?}"
    );
    for (got, &(_, s)) in r.iter().zip(want) {
        assert_close(got.score, s, 1e-12);
    }
}

fn di() -> DoubleIntegrator {
    DoubleIntegrator::new(0.1)
}

fn params(mu: f64, radius: f64, kappa: f64) -> SelectionParams {
    SelectionParams { mu, radius, kappa }
}

// ---------------------------------------------------------------- nearest neighbour, full game

#[test]
fn nearest_neighbor_keeps_the_p_closest_in_ascending_distance() {
    let ego = Robot::rest(0, [1.0, 1.0]);
    let others = [
        Robot::rest(1, [4.0, 5.0]),            // 5
        Robot::new(2, [2.0, 1.0], [9.0, 9.0]), // 1
        Robot::rest(3, [1.0, -1.0]),           // 2
        Robot::rest(4, [-2.0, 1.0]),           // 3
    ];
    let pr = params(1.0, 1.0, 5.0);
    let out = run(Method::NearestNeighbor, &di(), &pr, &ego, &others, 2);
    assert_scores(&out, &[(2, 1.0), (3, 2.0)]);
    let pr = params(1.0, 1.0, 5.0);
    let out = run(Method::NearestNeighbor, &di(), &pr, &ego, &others, 10);
    assert_scores(&out, &[(2, 1.0), (3, 2.0), (4, 3.0), (1, 5.0)]);
}

#[test]
fn full_game_returns_everyone_by_distance_whatever_p() {
    let ego = Robot::ego();
    let others = [
        Robot::rest(1, [4.0, 3.0]),
        Robot::rest(2, [0.0, 1.0]),
        Robot::rest(3, [-2.0, 0.0]),
    ];
    for p in [0, 1, 2, 3, 100] {
        let pr = SelectionParams::default();
        let out = run(Method::FullGame, &di(), &pr, &ego, &others, p);
        assert_scores(&out, &[(2, 1.0), (3, 2.0), (1, 5.0)]);
    }
    let pr = SelectionParams::default();
    let out = run(Method::FullGame, &di(), &pr, &ego, &[], 3);
    assert!(out.is_empty());
}

// ------------------------------------------------------------------------------ cost evolution

#[test]
fn cost_evolution_approaching_outranks_receding_nearer() {
    let mu = 2.0;
    let ego = Robot::ego().prev([0.0, 0.0]);
    let others = [
        // approaching: distance 2 -> 1: 2/1 - 2/4 = 1.5
        Robot::rest(1, [1.0, 0.0]).prev([2.0, 0.0]),
        // nearer but receding: 0.25 -> 0.5: 2/0.25 - 2/0.0625 = 8 - 32 = -24
        Robot::rest(2, [0.5, 0.0]).prev([0.25, 0.0]),
        // constant distance 2: 0
        Robot::rest(3, [0.0, 2.0]).prev([0.0, 2.0]),
    ];
    let pr = params(mu, 1.0, 5.0);
    let out = run(Method::CostEvolution, &di(), &pr, &ego, &others, 3);
    assert_scores(&out, &[(1, 1.5), (3, 0.0), (2, -24.0)]);
    let out = run(Method::CostEvolution, &di(), &pr, &ego, &others, 1);
    assert_scores(&out, &[(1, 1.5)]);
    // Nearest neighbour ranks the receding robot first.
    let nn = run(Method::NearestNeighbor, &di(), &pr, &ego, &others, 3);
    assert_eq!(ids(&nn), [2, 1, 3]);
}

#[test]
fn cost_evolution_uses_both_previous_states() {
    // Ego and robot 1 translate together by (-1, 0): the relative position is unchanged, so
    // f_CE = 0 exactly (it would not be if only one previous state were used).
    let ego = Robot::ego().prev([1.0, 0.0]);
    let others = [
        Robot::rest(1, [0.0, 2.0]).prev([1.0, 2.0]),
        // d_k = (0, 0) - (2, 0) = (-2, 0), d_{k-1} = (1, 0) - (2, 0) = (-1, 0):
        // 1/4 - 1/1 = -0.75
        Robot::rest(2, [2.0, 0.0]).prev([2.0, 0.0]),
    ];
    let pr = params(1.0, 1.0, 5.0);
    let out = run(Method::CostEvolution, &di(), &pr, &ego, &others, 2);
    assert_scores(&out, &[(1, 0.0), (2, -0.75)]);
}

#[test]
fn cost_evolution_first_step_is_mu_over_distance_squared() {
    let mu = 2.0;
    let pr = params(mu, 1.0, 5.0);
    let others = [
        Robot::rest(1, [1.0, 0.0]).prev([2.0, 0.0]),
        Robot::rest(2, [0.5, 0.0]).prev([0.25, 0.0]),
        Robot::rest(3, [0.0, 2.0]),
    ];
    let expected = [(2, 8.0), (1, 2.0), (3, 0.5)];
    // Ego without history: every pair is on its first step.
    let ego = Robot::ego();
    let out = run(Method::CostEvolution, &di(), &pr, &ego, &others, 3);
    assert_scores(&out, &expected);
    // Ranks like nearest neighbour.
    assert_eq!(
        ids(&out),
        ids(&run(Method::NearestNeighbor, &di(), &pr, &ego, &others, 3))
    );
    // Ego with history, robot 3 without: only robot 3 is on its first step.
    let ego = ego.prev([0.0, 0.0]);
    let out = run(Method::CostEvolution, &di(), &pr, &ego, &others, 3);
    assert_scores(&out, &[(1, 1.5), (3, 0.5), (2, -24.0)]);
}

// ---------------------------------------------------------------------------------- BF and CBF

/// The paper's motivating case: robot 1 enters the radius fast, head-on toward the ego;
/// robot 2 is nearer (inside the radius) but moving away; robot 3 is far and at rest.
fn motivating() -> (Robot, [Robot; 3]) {
    let ego = Robot::ego().control([1.0, 0.0]);
    let others = [
        Robot::new(1, [1.2, 0.0], [-4.0, 0.0]).control([-2.0, 0.5]),
        Robot::new(2, [0.0, 0.8], [0.0, 1.0]).control([0.0, 2.0]),
        Robot::rest(3, [5.0, 0.0]),
    ];
    (ego, others)
}

#[test]
fn barrier_function_hand_computed() {
    // R = 1, kappa = 5, h = |d|^2 - 1, hdot = 2 d'(v_i - v_j):
    // 1: d = (-1.2, 0), dv = (4, 0):  h = 0.44,  hdot = -9.6, f = -9.6 + 2.2 = -7.4
    // 2: d = (0, -0.8), dv = (0, -1): h = -0.36, hdot = 1.6,  f = 1.6 - 1.8 = -0.2
    // 3: d = (-5, 0),   dv = 0:       h = 24,    hdot = 0,    f = 120
    let (ego, others) = motivating();
    let pr = params(1.0, 1.0, 5.0);
    let out = run(Method::BarrierFunction, &di(), &pr, &ego, &others, 3);
    assert_scores(&out, &[(1, -7.4), (2, -0.2), (3, 120.0)]);
    // The fast head-on robot outranks the nearer receding one; nearest neighbour disagrees.
    assert_eq!(
        ids(&run(Method::BarrierFunction, &di(), &pr, &ego, &others, 1)),
        [1]
    );
    assert_eq!(
        ids(&run(Method::NearestNeighbor, &di(), &pr, &ego, &others, 1)),
        [2]
    );
}

#[test]
fn control_barrier_function_hand_computed() {
    // hddot = 2 [dv'dv + d'(a_i - a_j)], a = u; ego a = (1, 0):
    // 1: da = (3, -0.5): hddot = 2 (16 - 3.6) = 24.8; f = 24.8 - 96 + 11 = -60.2
    // 2: da = (1, -2):   hddot = 2 (1 + 1.6) = 5.2;   f = 5.2 + 16 - 9 = 12.2
    // 3: da = (1, 0):    hddot = 2 (0 - 5) = -10;     f = -10 + 0 + 600 = 590
    let (ego, others) = motivating();
    let pr = params(1.0, 1.0, 5.0);
    let out = run(Method::ControlBarrierFunction, &di(), &pr, &ego, &others, 3);
    assert_scores(&out, &[(1, -60.2), (2, 12.2), (3, 590.0)]);
    assert_eq!(
        ids(&run(
            Method::ControlBarrierFunction,
            &di(),
            &pr,
            &ego,
            &others,
            1
        )),
        [1]
    );
    // With zero controls: 1: 32 - 96 + 11 = -53; 2: 2 + 16 - 9 = 9.
    let ego = Robot::ego();
    let others = [
        Robot::new(1, [1.2, 0.0], [-4.0, 0.0]),
        Robot::new(2, [0.0, 0.8], [0.0, 1.0]),
    ];
    let out = run(Method::ControlBarrierFunction, &di(), &pr, &ego, &others, 2);
    assert_scores(&out, &[(1, -53.0), (2, 9.0)]);
    // kappa enters: kappa = 1: 1: 32 - 19.2 + 0.44 = 13.24; 2: 2 + 3.2 - 0.36 = 4.84.
    let pr = params(1.0, 1.0, 1.0);
    let out = run(Method::ControlBarrierFunction, &di(), &pr, &ego, &others, 2);
    assert_scores(&out, &[(2, 4.84), (1, 13.24)]);
}

// --------------------------------------------------------------------------- Jacobian, Hessian

/// Analytic derivatives of `mu / ||P_i - P_j||^2` for a double integrator whose one-step
/// position is `p + dt v + b u` (`b = dt^2 / 2` times `gain`, a per-robot diagonal control
/// gain): returns `(dC/du_j, d^2C/du_i du_j)` (the latter row-major `[a * dim + b]`).
fn analytic(
    mu: f64,
    next_i: &[f64],
    next_j: &[f64],
    gain_i: &[f64],
    gain_j: &[f64],
) -> (Vec<f64>, Vec<f64>) {
    let dim = next_i.len();
    let d: Vec<f64> = next_i.iter().zip(next_j).map(|(a, b)| a - b).collect();
    let r2: f64 = d.iter().map(|x| x * x).sum();
    // dC/dP_j = 2 mu d / r^4; d^2C/dP_i dP_j = -mu (8 d d'/r^6 - 2 I/r^4).
    let grad: Vec<f64> = (0..dim)
        .map(|a| gain_j[a] * 2.0 * mu * d[a] / (r2 * r2))
        .collect();
    let mut hess = vec![0.0; dim * dim];
    for a in 0..dim {
        for b in 0..dim {
            let eye = if a == b { 1.0 } else { 0.0 };
            let g = -mu * (8.0 * d[a] * d[b] / (r2 * r2 * r2) - 2.0 * eye / (r2 * r2));
            hess[a * dim + b] = gain_i[a] * g * gain_j[b];
        }
    }
    (grad, hess)
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn next_pos(dynamics: &impl Dynamics, r: &Robot) -> Vec<f64> {
    let mut x = vec![0.0; dynamics.state_dim()];
    dynamics.step(&r.x, &r.u, &mut x);
    x.truncate(dynamics.pos_dim());
    x
}

#[test]
fn jacobian_and_hessian_hand_computed() {
    // dt = 0.1, b = 0.005, both at rest, no control: r = 2 after the step.
    // f_J = 2 mu b / r^3 = 0.00125; f_H = b^2 mu sqrt(6^2 + 2^2) / r^4.
    let ego = Robot::ego();
    let others = [Robot::rest(1, [2.0, 0.0])];
    let pr = params(1.0, 1.0, 5.0);
    let j = run(Method::Jacobian, &di(), &pr, &ego, &others, 1);
    assert_eq!(ids(&j), [1]);
    assert_close(j[0].score, 0.00125, 1e-6);
    let h = run(Method::Hessian, &di(), &pr, &ego, &others, 1);
    assert_close(h[0].score, 0.005f64.powi(2) * 40f64.sqrt() / 16.0, 1e-6);
    // mu scales both linearly.
    let pr3 = params(3.0, 1.0, 5.0);
    assert_close(
        run(Method::Jacobian, &di(), &pr3, &ego, &others, 1)[0].score,
        0.00375,
        1e-6,
    );
}

#[test]
fn jacobian_ranks_by_the_propagated_distance() {
    // Robot 1 is nearer now (1.0) but leaves fast: after one step it is at 1.5;
    // robot 2 at rest at 1.3. Jacobian/Hessian rank robot 2 first, nearest neighbour robot 1.
    let dt = 0.1;
    let b: f64 = 0.5 * dt * dt;
    let ego = Robot::ego();
    let others = [
        Robot::new(1, [1.0, 0.0], [5.0, 0.0]),
        Robot::rest(2, [0.0, 1.3]),
    ];
    let pr = params(1.0, 1.0, 5.0);
    let dynamics = DoubleIntegrator::new(dt);
    let j = run(Method::Jacobian, &dynamics, &pr, &ego, &others, 2);
    assert_eq!(ids(&j), [2, 1]);
    assert_close(j[0].score, 2.0 * b / 1.3f64.powi(3), 1e-6);
    assert_close(j[1].score, 2.0 * b / 1.5f64.powi(3), 1e-6);
    let h = run(Method::Hessian, &dynamics, &pr, &ego, &others, 2);
    assert_eq!(ids(&h), [2, 1]);
    assert_close(h[0].score, b * b * 40f64.sqrt() / 1.3f64.powi(4), 1e-5);
    assert_close(h[1].score, b * b * 40f64.sqrt() / 1.5f64.powi(4), 1e-5);
    assert_eq!(
        ids(&run(
            Method::NearestNeighbor,
            &dynamics,
            &pr,
            &ego,
            &others,
            2
        )),
        [1, 2]
    );
}

#[test]
fn finite_differences_match_analytic_derivatives_double_integrator() {
    let pr = params(1.7, 1.0, 5.0);
    // Several time steps, propagated distances from 1 cm to 50 m, near and far (500 m) from
    // the origin, with velocities and controls.
    for dt in [0.02, 0.1, 0.5] {
        let dynamics = DoubleIntegrator::new(dt);
        let b = 0.5 * dt * dt;
        for (k, scale) in [0.01, 0.05, 0.7, 3.0, 50.0].into_iter().enumerate() {
            for base in [0.0, 500.0] {
                let ego = Robot::new(0, [base + 10.0, -4.0], [0.3, -1.2]).control([2.5, -0.7]);
                let mut other = Robot::new(1, [base, 0.0], [-0.4, 0.9]).control([-1.0, 3.0]);
                // Place the other so that the propagated offset is `scale` at angle 0.7 k.
                let ni = next_pos(&dynamics, &ego);
                let nj0 = next_pos(&dynamics, &other);
                let ang = 0.7 * k as f64;
                let off = [scale * ang.cos(), scale * ang.sin()];
                other.x[0] += ni[0] - off[0] - nj0[0];
                other.x[1] += ni[1] - off[1] - nj0[1];
                let nj = next_pos(&dynamics, &other);
                let (grad, hess) = analytic(pr.mu, &ni, &nj, &[b, b], &[b, b]);
                let (e, o) = (ego.obs(), other.obs());
                let fj = score(Method::Jacobian, &dynamics, &pr, &e, &o).unwrap();
                let fh = score(Method::Hessian, &dynamics, &pr, &e, &o).unwrap();
                assert_close(fj, norm(&grad), 1e-5);
                assert_close(fh, norm(&hess), 1e-5);
                // Closed forms: 2 mu b / r^3 and mu b^2 sqrt(40) / r^4.
                let r = scale;
                assert_close(norm(&grad), 2.0 * pr.mu * b / r.powi(3), 1e-6);
                assert_close(norm(&hess), pr.mu * b * b * 40f64.sqrt() / r.powi(4), 1e-6);
            }
        }
    }
}

/// A 3-D double integrator whose acceleration is `gain * tanh(u)`: nonlinear in the control,
/// and `pos_dim = 3`, to exercise the trait-generic code paths.
#[derive(Debug, Clone, Copy)]
struct Tanh3 {
    dt: f64,
}

impl Dynamics for Tanh3 {
    fn dims(&self) -> Dims {
        Dims::new(6, 3, 3, self.dt)
    }
    fn step(&self, x: &[f64], u: &[f64], x_next: &mut [f64]) {
        let dt = self.dt;
        for d in 0..3 {
            let a = 2.0 * u[d].tanh();
            x_next[d] = x[d] + dt * x[3 + d] + 0.5 * dt * dt * a;
            x_next[3 + d] = x[3 + d] + dt * a;
        }
    }
    fn jacobians(&self, _x: &[f64], u: &[f64], a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
        let dt = self.dt;
        a.fill(0.0);
        b.fill(0.0);
        for d in 0..3 {
            let s = 2.0 * (1.0 - u[d].tanh().powi(2));
            a[(d, d)] = 1.0;
            a[(3 + d, 3 + d)] = 1.0;
            a[(d, 3 + d)] = dt;
            b[(d, d)] = 0.5 * dt * dt * s;
            b[(3 + d, d)] = dt * s;
        }
    }
    fn velocity(&self, x: &[f64], out: &mut [f64]) {
        out[..3].copy_from_slice(&x[3..6]);
    }
    fn speed_coords(&self) -> (usize, usize) {
        (3, 3)
    }
    fn acceleration(&self, _x: &[f64], u: &[f64], out: &mut [f64]) {
        for d in 0..3 {
            out[d] = 2.0 * u[d].tanh();
        }
    }
    fn fallback_control(&self, _x: &[f64], out: &mut [f64]) {
        out[..3].fill(0.0);
    }
}

fn obs3<'a>(id: u32, x: &'a [f64], u: &'a [f64]) -> Observation<'a> {
    Observation {
        id,
        state: x,
        prev_state: None,
        control: u,
    }
}

#[test]
fn finite_differences_match_analytic_derivatives_nonlinear_3d() {
    let dynamics = Tanh3 { dt: 0.1 };
    let pr = params(0.9, 1.0, 5.0);
    let xi = [0.1, 0.2, 1.0, 0.5, -0.3, 0.2];
    let ui = [0.4, -1.1, 0.8];
    let xj = [1.3, -0.4, 1.7, -0.6, 0.1, 0.0];
    let uj = [-0.2, 0.9, -1.6];
    let step = |x: &[f64], u: &[f64]| {
        let mut n = [0.0; 6];
        dynamics.step(x, u, &mut n);
        n[..3].to_vec()
    };
    let gain = |u: &[f64]| -> Vec<f64> {
        u.iter()
            .map(|&c| 0.5 * 0.01 * 2.0 * (1.0 - c.tanh().powi(2)))
            .collect()
    };
    let (grad, hess) = analytic(
        pr.mu,
        &step(&xi, &ui),
        &step(&xj, &uj),
        &gain(&ui),
        &gain(&uj),
    );
    let (ego, other) = (obs3(0, &xi, &ui), obs3(1, &xj, &uj));
    let fj = score(Method::Jacobian, &dynamics, &pr, &ego, &other).unwrap();
    let fh = score(Method::Hessian, &dynamics, &pr, &ego, &other).unwrap();
    // A moderate configuration (no saturation, r ~ 1.5 m): the curvature of tanh in the
    // control adds an O(h^2) error to the differences, still below 1e-5 here.
    assert_close(fj, norm(&grad), 1e-5);
    assert_close(fh, norm(&hess), 1e-5);
    // BF in 3-D: d = (-1.2, 0.6, -0.7), dv = (1.1, -0.4, 0.2):
    // h = 1.44 + 0.36 + 0.49 - 1 = 1.29; hdot = 2 (-1.32 - 0.24 - 0.14) = -3.4;
    // f = -3.4 + 5 * 1.29 = 3.05.
    let fbf = score(Method::BarrierFunction, &dynamics, &pr, &ego, &other).unwrap();
    assert_close(fbf, 3.05, 1e-12);
}

#[test]
fn select_reports_the_same_scores_as_score() {
    let (ego, others) = motivating();
    let pr = params(1.3, 0.8, 4.0);
    for method in Method::ALL {
        let out = run(method, &di(), &pr, &ego, &others, 3);
        assert_eq!(out.len(), 3, "{method}");
        for r in &out {
            let o = others.iter().find(|o| o.id == r.id).unwrap();
            let s = score(method, &di(), &pr, &ego.obs(), &o.obs()).unwrap();
            assert_eq!(s.to_bits(), r.score.to_bits(), "{method}");
        }
    }
}

// ------------------------------------------------------------------------------- degeneracies

#[test]
fn coincident_robots_are_maximally_critical_and_finite() {
    let pr = params(1.0, 1.0, 5.0);
    // Robot 1 coincides with the ego (same state, same control): also after one step.
    let ego = Robot::new(0, [1.0, 1.0], [0.5, 0.0]).prev([0.95, 1.0]);
    let others = [
        Robot::new(1, [1.0, 1.0], [0.5, 0.0]).prev([0.95, 1.0]),
        Robot::rest(2, [1.5, 1.0]).prev([1.6, 1.0]),
    ];
    for method in Method::ALL {
        let out = run(method, &di(), &pr, &ego, &others, 2);
        assert!(out.iter().all(|r| !r.score.is_nan()), "{method}: {out:?}");
        assert_eq!(out[0].id, 1, "{method}: {out:?}");
    }
    for method in [Method::CostEvolution, Method::Jacobian, Method::Hessian] {
        let out = run(method, &di(), &pr, &ego, &others, 1);
        assert_eq!(out[0].score, f64::MAX, "{method}");
    }
    // BF at coincidence: h = -R^2, hdot = 0: f = -kappa R^2.
    let bf = run(Method::BarrierFunction, &di(), &pr, &ego, &others, 1);
    assert_scores(&bf, &[(1, -5.0)]);
}

#[test]
fn ties_are_broken_by_distance_then_id_independently_of_order() {
    // BF with R = 1, kappa = 6, ego at rest at the origin:
    // id 5 at (2, 0) at rest:           h = 3, hdot = 0,                    f = 18, dist 2
    // id 2 at (3, 0) moving (-5, 0):    h = 8, hdot = 2 (-3)(0 + 5) = -30,  f = 18, dist 3
    // id 1 at (0, 2) at rest:           f = 18, dist 2 (ties with 5 on both: smaller id first)
    // id 9 at (0, 4) at rest:           h = 15, f = 90
    let (pr, ego) = (params(1.0, 1.0, 6.0), Robot::ego());
    let base = [
        Robot::rest(5, [2.0, 0.0]),
        Robot::new(2, [3.0, 0.0], [-5.0, 0.0]),
        Robot::rest(1, [0.0, 2.0]),
        Robot::rest(9, [0.0, 4.0]),
    ];
    let want = [(1, 18.0), (5, 18.0), (2, 18.0), (9, 90.0)];
    // Every permutation of the four, and every p.
    let mut idx = [0, 1, 2, 3];
    let mut count = 0;
    permutations(&mut idx, 0, &mut |perm| {
        count += 1;
        let others: Vec<Robot> = perm.iter().map(|&k| base[k].clone()).collect();
        for p in 1..=4 {
            let out = run(Method::BarrierFunction, &di(), &pr, &ego, &others, p);
            assert_scores(&out, &want[..p]);
        }
        // Nearest neighbour: 1 and 5 tie on distance 2 -> id order.
        let out = run(Method::NearestNeighbor, &di(), &pr, &ego, &others, 4);
        assert_eq!(ids(&out), [1, 5, 2, 9]);
    });
    assert_eq!(count, 24);
}

fn permutations(v: &mut [usize; 4], k: usize, f: &mut impl FnMut(&[usize; 4])) {
    if k == v.len() {
        f(v);
        return;
    }
    for i in k..v.len() {
        v.swap(k, i);
        permutations(v, k + 1, f);
        v.swap(k, i);
    }
}

#[test]
fn higher_first_methods_break_ties_by_distance_too() {
    // Cost evolution first step with mu = 0: every score is 0, so the order is distance, id.
    let (pr, ego) = (params(0.0, 1.0, 5.0), Robot::ego());
    let others = [
        Robot::rest(4, [3.0, 0.0]),
        Robot::rest(8, [0.0, 1.0]),
        Robot::rest(6, [-1.0, 0.0]),
    ];
    for method in [Method::CostEvolution, Method::Jacobian, Method::Hessian] {
        let out = run(method, &di(), &pr, &ego, &others, 3);
        assert_eq!(ids(&out), [6, 8, 4], "{method}");
        assert!(out.iter().all(|r| r.score == 0.0));
    }
}

// ------------------------------------------------------------------------------------- errors

fn select_err(
    method: Method,
    pr: &SelectionParams,
    ego: &Observation<'_>,
    others: &[Observation<'_>],
    p: usize,
) -> PlannerError {
    let mut out = vec![Ranked { id: 77, score: 1.0 }];
    let e = select(method, &di(), pr, ego, others, p, &mut out).unwrap_err();
    assert!(out.is_empty(), "out must be cleared on error");
    e
}

fn is_dim(e: &PlannerError, name: &str) -> bool {
    matches!(e, PlannerError::Dimension { what, .. } if *what == name)
}

fn is_nonfinite(e: &PlannerError, name: &str) -> bool {
    matches!(e, PlannerError::NonFinite { what } if *what == name)
}

fn is_invalid(e: &PlannerError, name: &str) -> bool {
    matches!(e, PlannerError::InvalidParameter { what, .. } if *what == name)
}

/// `select` (method `m`, `p = 1`) rejects `ego` and `others` with an error that `kind` finds is
/// about `name`.
fn assert_rejects(
    kind: fn(&PlannerError, &str) -> bool,
    m: Method,
    pr: &SelectionParams,
    ego: &Observation<'_>,
    others: &[Observation<'_>],
    name: &str,
) {
    let e = select_err(m, pr, ego, others, 1);
    assert!(kind(&e, name), "{name}: {e}");
}

fn with_state<'a>(o: Observation<'a>, state: &'a [f64]) -> Observation<'a> {
    Observation { state, ..o }
}

fn with_control<'a>(o: Observation<'a>, control: &'a [f64]) -> Observation<'a> {
    Observation { control, ..o }
}

fn with_prev<'a>(o: Observation<'a>, prev: &'a [f64]) -> Observation<'a> {
    Observation {
        prev_state: Some(prev),
        ..o
    }
}

#[test]
fn invalid_input_is_rejected() {
    let (pr, ego) = (params(1.0, 1.0, 5.0), Robot::ego());
    let a = Robot::rest(1, [1.0, 0.0]);
    let b = Robot::rest(2, [2.0, 0.0]);
    let good = [a.obs(), b.obs()];
    let m = Method::CostEvolution;

    // Each case differs from the valid input in one item.
    let short = [0.0; 3];
    let nan_state = [0.0, f64::NAN, 0.0, 0.0];
    let inf_u = [f64::INFINITY, 0.0];
    type Check = fn(&PlannerError, &str) -> bool;
    let cases: [(Check, Observation<'_>, Vec<Observation<'_>>, &str); 8] = [
        (
            is_dim,
            with_state(ego.obs(), &short),
            good.to_vec(),
            "ego.state",
        ),
        (
            is_dim,
            ego.obs(),
            vec![a.obs(), with_state(b.obs(), &short)],
            "others.state",
        ),
        (
            is_dim,
            ego.obs(),
            vec![with_control(a.obs(), &short)],
            "others.control",
        ),
        (
            is_dim,
            with_control(ego.obs(), &[0.0]),
            good.to_vec(),
            "ego.control",
        ),
        (
            is_dim,
            ego.obs(),
            vec![with_prev(a.obs(), &short)],
            "others.prev_state",
        ),
        (
            is_nonfinite,
            with_state(ego.obs(), &nan_state),
            good.to_vec(),
            "ego.state",
        ),
        (
            is_nonfinite,
            ego.obs(),
            vec![a.obs(), with_control(b.obs(), &inf_u)],
            "others.control",
        ),
        (
            is_nonfinite,
            with_prev(ego.obs(), &nan_state),
            good.to_vec(),
            "ego.prev_state",
        ),
    ];
    for (kind, ego, others, name) in &cases {
        assert_rejects(*kind, m, &pr, ego, others, name);
    }
    // Controls are validated even for a method that does not read them.
    let bad_other = [with_control(a.obs(), &inf_u)];
    let e = select_err(Method::NearestNeighbor, &pr, &ego.obs(), &bad_other, 1);
    assert!(is_nonfinite(&e, "others.control"));

    // parameters
    assert!(is_invalid(&select_err(m, &pr, &ego.obs(), &good, 0), "p"));
    for kappa in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = select_err(m, &params(1.0, 1.0, kappa), &ego.obs(), &good, 1);
        assert!(is_invalid(&e, "SelectionParams::kappa"), "{kappa}: {e}");
    }
    for radius in [0.0, -2.0, f64::NAN] {
        let e = select_err(m, &params(1.0, radius, 5.0), &ego.obs(), &good, 1);
        assert!(is_invalid(&e, "SelectionParams::radius"), "{radius}: {e}");
    }
    for mu in [-1.0, f64::NAN] {
        let e = select_err(m, &params(mu, 1.0, 5.0), &ego.obs(), &good, 1);
        assert!(is_invalid(&e, "SelectionParams::mu"), "{mu}: {e}");
    }

    // ids
    let dup = [a.obs(), b.obs(), Observation { id: 1, ..b.obs() }];
    let e = select_err(m, &pr, &ego.obs(), &dup, 1);
    assert!(is_invalid(&e, "others"), "{e}");
    assert!(e.to_string().contains("duplicate"), "{e}");
    let with_ego = [a.obs(), Observation { id: 0, ..b.obs() }];
    let e = select_err(m, &pr, &ego.obs(), &with_ego, 1);
    assert!(is_invalid(&e, "others"), "{e}");
    assert!(e.to_string().contains("ego"), "{e}");
    let e = score(m, &di(), &pr, &ego.obs(), &Observation { id: 0, ..a.obs() }).unwrap_err();
    assert!(is_invalid(&e, "other"), "{e}");

    // The same valid input succeeds (the error cases above differ from it in one item only).
    let mut out = Vec::new();
    select(m, &di(), &pr, &ego.obs(), &good, 1, &mut out).unwrap();
    assert_eq!(ids(&out), [1]);
}

#[derive(Debug, Clone, Copy)]
struct Huge;

impl Dynamics for Huge {
    fn dims(&self) -> Dims {
        Dims::new(4, MAX_CONTROL_DIM + 1, 2, 0.1).affine()
    }
    fn step(&self, _: &[f64], _: &[f64], _: &mut [f64]) {}
    fn jacobians(&self, _: &[f64], _: &[f64], _: &mut DMatrix<f64>, _: &mut DMatrix<f64>) {}
    fn velocity(&self, _: &[f64], _: &mut [f64]) {}
    fn speed_coords(&self) -> (usize, usize) {
        (2, 2)
    }
    fn acceleration(&self, _: &[f64], _: &[f64], _: &mut [f64]) {}
    fn fallback_control(&self, _: &[f64], _: &mut [f64]) {}
}

#[test]
fn oversized_models_are_rejected() {
    let x = [0.0; 4];
    let u = [0.0; MAX_CONTROL_DIM + 1];
    let ego = obs3(0, &x, &u);
    let mut out = Vec::new();
    let e = select(
        Method::NearestNeighbor,
        &Huge,
        &SelectionParams::default(),
        &ego,
        &[],
        1,
        &mut out,
    )
    .unwrap_err();
    assert!(is_invalid(&e, "dynamics"), "{e}");
}

// -------------------------------------------------------------------------------------- names

#[test]
fn method_names_round_trip() {
    let names = ["nn", "ce", "jacobian", "hessian", "bf", "cbf", "full"];
    assert_eq!(Method::ALL.len(), names.len());
    for (m, name) in Method::ALL.into_iter().zip(names) {
        assert_eq!(m.name(), name);
        assert_eq!(m.to_string(), name);
        assert_eq!(name.parse::<Method>().unwrap(), m);
        assert_eq!(name.to_uppercase().parse::<Method>().unwrap(), m);
        // serde uses the same names.
        let de: Method = serde::Deserialize::deserialize(serde::de::IntoDeserializer::<
            serde::de::value::Error,
        >::into_deserializer(name))
        .unwrap();
        assert_eq!(de, m);
    }
    for (alias, m) in [
        ("nearest", Method::NearestNeighbor),
        ("nearest-neighbor", Method::NearestNeighbor),
        ("Nearest_Neighbour", Method::NearestNeighbor),
        ("cost-evolution", Method::CostEvolution),
        ("cost_evolution", Method::CostEvolution),
        ("barrier-function", Method::BarrierFunction),
        ("control-barrier-function", Method::ControlBarrierFunction),
        ("CBF", Method::ControlBarrierFunction),
        ("full-game", Method::FullGame),
        (" hessian ", Method::Hessian),
    ] {
        assert_eq!(alias.parse::<Method>().unwrap(), m, "{alias}");
    }
    let e: ParseMethodError = "nearst".parse::<Method>().unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("\"nearst\""), "{msg}");
    for name in names {
        assert!(msg.contains(name), "{msg}");
    }
    assert!("".parse::<Method>().is_err());
    assert!(
        "a-very-long-name-that-is-not-a-method-at-all"
            .parse::<Method>()
            .is_err()
    );
    assert!("ccbf".parse::<Method>().is_err());
}

#[test]
fn method_directions_and_defaults() {
    let higher: Vec<Method> = Method::ALL
        .into_iter()
        .filter(|m| m.higher_is_more_significant())
        .collect();
    assert_eq!(
        higher,
        [Method::CostEvolution, Method::Jacobian, Method::Hessian]
    );
    let d = SelectionParams::default();
    assert_eq!(d.kappa, 5.0);
    assert!(d.validate().is_ok());
    assert_eq!(SelectionParams::new(2.0, 0.5), params(2.0, 0.5, 5.0));
}
