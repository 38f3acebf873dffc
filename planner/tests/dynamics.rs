//! Tests of the dynamics models: the exactly discretized double integrator, the RK4 quadrotor
//! (equilibrium, exact Jacobians, signs of thrust/torques, Euler kinematics) and the `Model`
//! enum delegation.

#![allow(clippy::unwrap_used)]

use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};
use planner::{DoubleIntegrator, Dynamics, Model, Quadrotor, QuadrotorParams, StepHessian};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

// ---------------------------------------------------------------- helpers

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn uniform(rng: &mut ChaCha8Rng, n: usize, lo: f64, hi: f64) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(lo..hi)).collect()
}

/// `|a - b| <= tol * max(1, |b|)`: relative for large entries, absolute for small ones.
fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}

fn step_vec<D: Dynamics>(d: &D, x: &[f64], u: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; d.state_dim()];
    d.step(x, u, &mut out);
    out
}

fn jacobians<D: Dynamics>(d: &D, x: &[f64], u: &[f64]) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (d.state_dim(), d.control_dim());
    // Fill with garbage to check that every entry is written.
    let mut a = DMatrix::from_element(n, n, f64::NAN);
    let mut b = DMatrix::from_element(n, m, f64::NAN);
    d.jacobians(x, u, &mut a, &mut b);
    (a, b)
}

/// Central finite differences of `step` w.r.t. `x` and `u` with step `h`.
fn fd_jacobians<D: Dynamics>(d: &D, x: &[f64], u: &[f64], h: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (d.state_dim(), d.control_dim());
    let mut a = DMatrix::zeros(n, n);
    let mut b = DMatrix::zeros(n, m);
    for c in 0..n {
        let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
        xp[c] += h;
        xm[c] -= h;
        let (fp, fm) = (step_vec(d, &xp, u), step_vec(d, &xm, u));
        for r in 0..n {
            a[(r, c)] = (fp[r] - fm[r]) / (2.0 * h);
        }
    }
    for c in 0..m {
        let (mut up, mut um) = (u.to_vec(), u.to_vec());
        up[c] += h;
        um[c] -= h;
        let (fp, fm) = (step_vec(d, x, &up), step_vec(d, x, &um));
        for r in 0..n {
            b[(r, c)] = (fp[r] - fm[r]) / (2.0 * h);
        }
    }
    (a, b)
}

fn assert_matrix_close(name: &str, got: &DMatrix<f64>, want: &DMatrix<f64>, tol: f64) {
    assert_eq!(got.shape(), want.shape(), "{name}: shape");
    for r in 0..want.nrows() {
        for c in 0..want.ncols() {
            let (g, w) = (got[(r, c)], want[(r, c)]);
            assert!(
                close(g, w, tol),
                "{name}[({r}, {c})]: exact {g:e} vs finite difference {w:e}"
            );
        }
    }
}

/// A random non-trivial quadrotor state: angles up to 0.5 rad, nonzero rates and velocities.
/// The Jacobians A and B at `(x, u)` against central differences with step `h`, to 1e-6.
fn assert_jacobians_match_fd<D: Dynamics>(d: &D, x: &[f64], u: &[f64], h: f64) {
    let (a, b) = jacobians(d, x, u);
    let (fa, fb) = fd_jacobians(d, x, u, h);
    assert_matrix_close("A", &a, &fa, 1e-6);
    assert_matrix_close("B", &b, &fb, 1e-6);
}

fn random_quad_state(rng: &mut ChaCha8Rng) -> Vec<f64> {
    let mut x = uniform(rng, 3, -5.0, 5.0);
    x.extend(uniform(rng, 3, -0.5, 0.5));
    x.extend(uniform(rng, 3, -2.0, 2.0));
    x.extend(uniform(rng, 3, -2.0, 2.0));
    x
}

/// Body-to-world rotation `Rz(psi) Ry(theta) Rx(phi)`, built independently with nalgebra.
fn rotation(x: &[f64]) -> Matrix3<f64> {
    *Rotation3::from_euler_angles(x[3], x[4], x[5]).matrix()
}

fn quad_derivative(q: &Quadrotor, x: &[f64], u: &[f64]) -> Vec<f64> {
    let mut d = vec![0.0; 12];
    q.state_derivative(x, u, &mut d);
    d
}

// ---------------------------------------------------------------- double integrator

/// A double integrator with a step drawn from `[0.01, dt_max)`, a state in `[-10, 10)` and a
/// control in `[-3, 3)`, drawn in that order.
fn random_double_integrator(
    r: &mut ChaCha8Rng,
    dt_max: f64,
) -> (f64, DoubleIntegrator, Vec<f64>, Vec<f64>) {
    let dt = r.random_range(0.01..dt_max);
    let x = uniform(r, 4, -10.0, 10.0);
    let u = uniform(r, 2, -3.0, 3.0);
    (dt, DoubleIntegrator::new(dt), x, u)
}

/// `x` is the closed form of constant acceleration `u` for time `t` from `x0`, to `tol`.
fn assert_constant_acceleration(x0: &[f64], u: &[f64], t: f64, x: &[f64], tol: f64, at: &str) {
    for c in 0..2 {
        let p = x0[c] + x0[2 + c] * t + u[c] * t * t / 2.0;
        let v = x0[2 + c] + u[c] * t;
        assert!(close(x[c], p, tol), "{at} position {c}: {} vs {p}", x[c]);
        assert!(
            close(x[2 + c], v, tol),
            "{at} velocity {c}: {} vs {v}",
            x[2 + c]
        );
    }
}

#[test]
fn double_integrator_dimensions_and_linearity() {
    let d = DoubleIntegrator::new(0.1);
    assert_eq!((d.state_dim(), d.control_dim(), d.pos_dim()), (4, 2, 2));
    assert_eq!(d.dt(), 0.1);
    assert!(d.is_linear());
}

#[test]
fn double_integrator_step_matches_closed_form() {
    let mut r = rng(1);
    for _ in 0..200 {
        let (dt, d, x, u) = random_double_integrator(&mut r, 0.5);
        let next = step_vec(&d, &x, &u);
        assert_constant_acceleration(&x, &u, dt, &next, 1e-12, "one step");
    }
}

#[test]
fn double_integrator_rollout_matches_closed_form_over_k_steps() {
    let mut r = rng(2);
    for _ in 0..50 {
        let (dt, d, x0, u) = random_double_integrator(&mut r, 0.3);
        let mut x = x0.clone();
        for k in 1..=60 {
            x = step_vec(&d, &x, &u);
            let t = k as f64 * dt;
            assert_constant_acceleration(&x0, &u, t, &x, 1e-10, &format!("k={k}"));
        }
    }
}

#[test]
fn double_integrator_jacobians_match_finite_differences() {
    let mut r = rng(3);
    for _ in 0..20 {
        let (_, d, x, u) = random_double_integrator(&mut r, 0.5);
        assert_jacobians_match_fd(&d, &x, &u, 1e-5);
    }
}

#[test]
fn double_integrator_velocity_acceleration_and_braking_fallback() {
    let d = DoubleIntegrator::new(0.2);
    let x = [1.0, -2.0, 0.7, -1.3];
    let u = [0.4, -0.9];
    let mut v = [0.0; 2];
    d.velocity(&x, &mut v);
    assert_eq!(v, [0.7, -1.3]);
    let mut a = [0.0; 2];
    d.acceleration(&x, &u, &mut a);
    assert_eq!(a, u);
    // The fallback brakes to rest in one step.
    let mut f = [0.0; 2];
    d.fallback_control(&x, &mut f);
    let next = step_vec(&d, &x, &f);
    assert!(next[2].abs() < 1e-12 && next[3].abs() < 1e-12, "{next:?}");
}

// ---------------------------------------------------------------- quadrotor

#[test]
fn quadrotor_dimensions_defaults_and_hover_input() {
    let q = Quadrotor::new(0.05);
    assert_eq!((q.state_dim(), q.control_dim(), q.pos_dim()), (12, 4, 3));
    assert_eq!(q.dt(), 0.05);
    assert!(!q.is_linear());
    let p = QuadrotorParams::default();
    assert_eq!(q.params, p);
    assert_eq!(p.mass, 0.5);
    assert_eq!(p.inertia, [0.0023, 0.0023, 0.004]);
    assert_eq!(p.arm, 0.175);
    assert_eq!((p.k_f, p.k_m, p.gravity), (1.0, 0.0245, 9.81));
    assert!((q.hover_input() - 0.5 * 9.81 / 4.0).abs() < 1e-15);
    let custom = QuadrotorParams {
        mass: 1.3,
        k_f: 2.5,
        ..p
    };
    let qc = Quadrotor::with_params(custom, 0.1);
    assert_eq!((qc.params, qc.dt), (custom, 0.1));
    assert!((qc.hover_input() - 1.3 * 9.81 / (4.0 * 2.5)).abs() < 1e-15);

    let x = random_quad_state(&mut rng(4));
    // The fallback is the brake (not hover: a tilted quadrotor at hover thrust accelerates).
    let mut f = [1.0; 4];
    q.fallback_control(&x, &mut f);
    let mut b = [0.0; 4];
    q.brake_control(&x, &mut b);
    assert_eq!(f, b);
    assert_ne!(f, [0.0; 4]);
    let mut v = [0.0; 3];
    q.velocity(&x, &mut v);
    assert_eq!(v, [x[6], x[7], x[8]]);
}

#[test]
fn quadrotor_hover_is_an_equilibrium() {
    let mut r = rng(5);
    for trial in 0..10 {
        let q = Quadrotor::new(r.random_range(0.01..0.2));
        let mut x0 = vec![0.0; 12];
        x0[..3].copy_from_slice(&uniform(&mut r, 3, -10.0, 10.0));
        if trial % 2 == 1 {
            // A level attitude with any heading is an equilibrium too.
            x0[5] = r.random_range(-3.0..3.0);
        }
        let mut x = x0.clone();
        // Hover, the zero control (the brake would also turn the heading to zero).
        let f = [0.0; 4];
        for _ in 0..100 {
            x = step_vec(&q, &x, &f);
        }
        for i in 0..12 {
            assert!(
                (x[i] - x0[i]).abs() <= 1e-12,
                "state {i} drifted: {} -> {}",
                x0[i],
                x[i]
            );
        }
        let mut a = [1.0; 3];
        q.acceleration(&x0, &[0.0; 4], &mut a);
        assert!(a.iter().all(|ai| ai.abs() <= 1e-12), "{a:?}");
    }
}

#[test]
fn quadrotor_jacobians_match_finite_differences() {
    let mut r = rng(6);
    for dt in [0.02, 0.05, 0.1] {
        let q = Quadrotor::new(dt);
        for _ in 0..8 {
            let x = random_quad_state(&mut r);
            let u = uniform(&mut r, 4, -0.6, 0.6);
            assert_jacobians_match_fd(&q, &x, &u, 1e-6);
        }
    }
    // Non-default parameters (k_f != 1, asymmetric inertia) as well.
    let p = QuadrotorParams {
        mass: 1.2,
        inertia: [0.01, 0.015, 0.02],
        k_f: 2.0,
        k_m: 0.05,
        arm: 0.25,
        gravity: 9.81,
    };
    let q = Quadrotor::with_params(p, 0.05);
    for _ in 0..8 {
        let x = random_quad_state(&mut r);
        let u = uniform(&mut r, 4, -0.6, 0.6);
        assert_jacobians_match_fd(&q, &x, &u, 1e-6);
    }
}

#[test]
fn quadrotor_jacobians_at_hover_have_the_expected_structure() {
    let dt = 0.05;
    let q = Quadrotor::new(dt);
    let x = [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let (a, b) = jacobians(&q, &x, &[0.0; 4]);
    // Position does not influence the dynamics; d x+/d v = dt I for the position rows.
    for r in 0..12 {
        for c in 0..3 {
            let want = if r == c { 1.0 } else { 0.0 };
            assert!(
                (a[(r, c)] - want).abs() < 1e-14,
                "A[({r}, {c})] = {}",
                a[(r, c)]
            );
        }
    }
    for i in 0..3 {
        assert!((a[(i, 6 + i)] - dt).abs() < 1e-14);
    }
    // Collective thrust: d vz+ / d u_i = dt k_f / m, d z+ / d u_i = dt^2/2 k_f / m.
    let p = q.params;
    for c in 0..4 {
        assert!(
            (b[(8, c)] - dt * p.k_f / p.mass).abs() < 1e-12,
            "{}",
            b[(8, c)]
        );
        assert!((b[(2, c)] - 0.5 * dt * dt * p.k_f / p.mass).abs() < 1e-12);
    }
}

#[test]
fn quadrotor_collective_thrust_accelerates_upward() {
    let params = [
        QuadrotorParams::default(),
        QuadrotorParams {
            mass: 1.3,
            k_f: 2.5,
            ..QuadrotorParams::default()
        },
    ];
    for p in params {
        let dt = 1e-3;
        let q = Quadrotor::with_params(p, dt);
        let du = 0.3;
        let u = [du; 4];
        let want = 4.0 * p.k_f * du / p.mass;
        let x0 = [0.5, -1.0, 2.0, 0.0, 0.0, 0.7, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];

        let mut acc = [0.0; 3];
        q.acceleration(&x0, &u, &mut acc);
        assert!(acc[0].abs() < 1e-12 && acc[1].abs() < 1e-12, "{acc:?}");
        assert!((acc[2] - want).abs() < 1e-12, "{} vs {want}", acc[2]);

        let x1 = step_vec(&q, &x0, &u);
        let a_fd = (x1[8] - x0[8]) / dt;
        assert!((a_fd - want).abs() <= 1e-9 * want, "{a_fd} vs {want}");
        assert!((x1[2] - x0[2] - 0.5 * want * dt * dt).abs() < 1e-12);
        // No torque: attitude, rates and horizontal motion unchanged.
        for i in [0, 1, 3, 4, 5, 6, 7, 9, 10, 11] {
            assert!(
                (x1[i] - x0[i]).abs() < 1e-15,
                "state {i}: {} -> {}",
                x0[i],
                x1[i]
            );
        }
    }
}

#[test]
fn quadrotor_acceleration_matches_independent_rotation() {
    let mut r = rng(7);
    let q = Quadrotor::new(0.05);
    let p = q.params;
    for _ in 0..50 {
        let x = random_quad_state(&mut r);
        let u = uniform(&mut r, 4, -0.6, 0.6);
        let thrust = p.k_f * u.iter().map(|ui| q.hover_input() + ui).sum::<f64>();
        let want = rotation(&x) * Vector3::new(0.0, 0.0, thrust) / p.mass
            - Vector3::new(0.0, 0.0, p.gravity);
        let mut acc = [0.0; 3];
        q.acceleration(&x, &u, &mut acc);
        for i in 0..3 {
            assert!(
                (acc[i] - want[i]).abs() < 1e-12,
                "axis {i}: {} vs {}",
                acc[i],
                want[i]
            );
        }
        let d = quad_derivative(&q, &x, &u);
        assert_eq!(&d[6..9], &acc[..]);
        assert_eq!(&d[0..3], &x[6..9]);
    }
}

#[test]
fn quadrotor_differential_inputs_give_torques_of_the_right_sign() {
    let q = Quadrotor::new(0.01);
    let p = q.params;
    let x0 = [0.0; 12];
    let d = 0.2;

    // Roll: u2 > u4 with unchanged total thrust.
    let u = [0.0, d, 0.0, -d];
    let xd = quad_derivative(&q, &x0, &u);
    let want = p.arm * p.k_f * 2.0 * d / p.inertia[0];
    assert!((xd[9] - want).abs() < 1e-12, "{} vs {want}", xd[9]);
    assert!(xd[10].abs() < 1e-15 && xd[11].abs() < 1e-15);
    let x1 = step_vec(&q, &x0, &u);
    assert!(
        x1[9] > 0.0 && x1[3] > 0.0,
        "roll rate {} roll {}",
        x1[9],
        x1[3]
    );
    // Positive roll tilts the thrust towards -y.
    let mut x = x0.to_vec();
    for _ in 0..20 {
        x = step_vec(&q, &x, &u);
    }
    assert!(x[7] < 0.0 && x[3] > 0.0, "vy {} roll {}", x[7], x[3]);

    // Pitch: u3 > u1 gives positive pitch acceleration, and positive pitch tilts towards +x.
    let u = [-d, 0.0, d, 0.0];
    let xd = quad_derivative(&q, &x0, &u);
    let want = p.arm * p.k_f * 2.0 * d / p.inertia[1];
    assert!((xd[10] - want).abs() < 1e-12, "{} vs {want}", xd[10]);
    let mut x = x0.to_vec();
    for _ in 0..20 {
        x = step_vec(&q, &x, &u);
    }
    assert!(x[6] > 0.0 && x[4] > 0.0, "vx {} pitch {}", x[6], x[4]);

    // Yaw: u1 + u3 > u2 + u4 gives positive yaw acceleration k_m (u1 - u2 + u3 - u4) / I3.
    let u = [d, -d, d, -d];
    let xd = quad_derivative(&q, &x0, &u);
    let want = p.k_m * 4.0 * d / p.inertia[2];
    assert!((xd[11] - want).abs() < 1e-12, "{} vs {want}", xd[11]);
    assert!(xd[9].abs() < 1e-15 && xd[10].abs() < 1e-15 && xd[8].abs() < 1e-15);
}

#[test]
fn quadrotor_pure_yaw_rate_turns_heading_linearly() {
    let dt = 0.05;
    let q = Quadrotor::new(dt);
    let rate = 0.8;
    let mut x0 = [0.0; 12];
    x0[0..3].copy_from_slice(&[1.0, 2.0, 3.0]);
    x0[5] = 0.3;
    x0[11] = rate;
    let mut x = x0.to_vec();
    for k in 1..=40 {
        x = step_vec(&q, &x, &[0.0; 4]);
        let psi = x0[5] + rate * dt * k as f64;
        assert!((x[5] - psi).abs() < 1e-12, "k={k}: psi {} vs {psi}", x[5]);
        for i in [0, 1, 2, 3, 4, 6, 7, 8, 9, 10] {
            assert!((x[i] - x0[i]).abs() < 1e-12, "k={k}: state {i} = {}", x[i]);
        }
        assert!((x[11] - rate).abs() < 1e-15);
    }
}

#[test]
fn quadrotor_euler_rates_are_consistent_with_body_rates() {
    // For ZYX Euler angles and body rates omega, qdot = W(q) omega must satisfy
    // d/dt R(q(t)) = R(q) [omega]_x. Check by a central difference along qdot.
    let mut r = rng(8);
    let q = Quadrotor::new(0.05);
    let h = 1e-6;
    for _ in 0..50 {
        let x = random_quad_state(&mut r);
        let d = quad_derivative(&q, &x, &[0.0; 4]);
        let (mut xp, mut xm) = (x.clone(), x.clone());
        for i in 3..6 {
            xp[i] += h * d[i];
            xm[i] -= h * d[i];
        }
        let r_dot = (rotation(&xp) - rotation(&xm)) / (2.0 * h);
        let w = Vector3::new(x[9], x[10], x[11]);
        let want = rotation(&x) * w.cross_matrix();
        for i in 0..3 {
            for j in 0..3 {
                assert!(
                    (r_dot[(i, j)] - want[(i, j)]).abs() < 1e-7,
                    "Rdot[({i}, {j})] = {} vs {}",
                    r_dot[(i, j)],
                    want[(i, j)]
                );
            }
        }
    }
}

#[test]
fn quadrotor_gyroscopic_term_matches_euler_equation() {
    let p = QuadrotorParams {
        inertia: [0.01, 0.015, 0.02],
        ..QuadrotorParams::default()
    };
    let q = Quadrotor::with_params(p, 0.05);
    let mut r = rng(9);
    for _ in 0..20 {
        let x = random_quad_state(&mut r);
        let u = uniform(&mut r, 4, -0.6, 0.6);
        let w = Vector3::new(x[9], x[10], x[11]);
        let i = Matrix3::from_diagonal(&Vector3::from(p.inertia));
        let tau = Vector3::new(
            p.arm * p.k_f * (u[1] - u[3]),
            p.arm * p.k_f * (u[2] - u[0]),
            p.k_m * (u[0] - u[1] + u[2] - u[3]),
        );
        let want = i.try_inverse().unwrap() * (tau - w.cross(&(i * w)));
        let d = quad_derivative(&q, &x, &u);
        for k in 0..3 {
            assert!(
                (d[9 + k] - want[k]).abs() < 1e-10,
                "{} vs {}",
                d[9 + k],
                want[k]
            );
        }
    }
}

#[test]
fn quadrotor_rk4_step_converges_at_fourth_order() {
    // Over a fixed horizon, RK4 is fourth-order accurate: halving dt must shrink the error
    // against a fine-step reference by ~2^4 = 16 (a second/third-order scheme gives 4/8).
    let mut r = rng(10);
    let x = random_quad_state(&mut r);
    let u = uniform(&mut r, 4, -0.6, 0.6);
    let t = 0.1;
    let reference = {
        let fine = Quadrotor::new(t / 1000.0);
        let mut y = x.clone();
        for _ in 0..1000 {
            y = step_vec(&fine, &y, &u);
        }
        y
    };
    let err = |dt: f64| {
        let qd = Quadrotor::new(dt);
        let mut y = x.clone();
        for _ in 0..(t / dt).round() as usize {
            y = step_vec(&qd, &y, &u);
        }
        y.iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    };
    let (e1, e2) = (err(t), err(t / 2.0));
    assert!(e1 > 0.0 && e1 < 1e-2, "single-step error {e1}");
    assert!(
        e1 / e2 > 12.0 && e1 / e2 < 24.0,
        "error ratio {} (e1 {e1}, e2 {e2})",
        e1 / e2
    );
}

// ---------------------------------------------------------------- Model enum

fn assert_delegates<D: Dynamics>(inner: &D, model: &Model, seed: u64) {
    let (n, m, p) = (inner.state_dim(), inner.control_dim(), inner.pos_dim());
    assert_eq!(
        (model.state_dim(), model.control_dim(), model.pos_dim()),
        (n, m, p)
    );
    assert_eq!(model.dt(), inner.dt());
    assert_eq!(model.is_linear(), inner.is_linear());
    let mut r = rng(seed);
    let x = uniform(&mut r, n, -0.5, 0.5);
    let u = uniform(&mut r, m, -0.5, 0.5);
    assert_eq!(step_vec(model, &x, &u), step_vec(inner, &x, &u));
    assert_eq!(jacobians(model, &x, &u), jacobians(inner, &x, &u));
    let (mut a, mut b) = (vec![0.0; p], vec![1.0; p]);
    model.velocity(&x, &mut a);
    inner.velocity(&x, &mut b);
    assert_eq!(a, b);
    model.acceleration(&x, &u, &mut a);
    inner.acceleration(&x, &u, &mut b);
    assert_eq!(a, b);
    let (mut a, mut b) = (vec![0.0; m], vec![1.0; m]);
    model.fallback_control(&x, &mut a);
    inner.fallback_control(&x, &mut b);
    assert_eq!(a, b);
}

#[test]
fn model_enum_delegates_to_both_models() {
    let di = DoubleIntegrator::new(0.1);
    assert_delegates(&di, &Model::DoubleIntegrator(di), 11);
    let q = Quadrotor::new(0.05);
    assert_delegates(&q, &Model::Quadrotor(q), 12);
    // The two variants really are different models.
    assert_ne!(
        Model::DoubleIntegrator(di).state_dim(),
        Model::Quadrotor(q).state_dim()
    );
}

// ---------------------------------------------------------------- second derivatives

#[test]
fn quadrotor_lagrangian_hessian_matches_duals_and_finite_differences() {
    // The closed-form second-order adjoint against (a) second-order duals over the whole RK4
    // step and (b) central differences of the exact Jacobians: d/dw (lambda' [A B]) e_c.
    let q = Quadrotor::new(0.1);
    let mut r = rng(21);
    for _ in 0..5 {
        let x = random_quad_state(&mut r);
        let u = uniform(&mut r, 4, -0.8, 0.8);
        let lambda = uniform(&mut r, 12, -3.0, 3.0);
        let z = |n: usize, m: usize| DMatrix::from_element(n, m, f64::NAN);
        let nan = || StepHessian {
            xx: z(12, 12),
            xu: z(12, 4),
            uu: z(4, 4),
        };
        let mut closed = nan();
        q.lagrangian_hessian(&x, &u, &lambda, &mut closed);
        let mut duals = nan();
        q.lagrangian_hessian_duals(&x, &u, &lambda, &mut duals);
        let StepHessian {
            xx: hxx,
            xu: hxu,
            uu: huu,
        } = closed;
        let StepHessian {
            xx: rxx,
            xu: rxu,
            uu: ruu,
        } = duals;
        for (a, b) in [(&hxx, &rxx), (&hxu, &rxu), (&huu, &ruu)] {
            for (va, vb) in a.iter().zip(b.iter()) {
                assert!(close(*va, *vb, 1e-11), "closed form {va} vs duals {vb}");
            }
        }
        // Gradient of lambda' f with respect to w = (x, u): [A' lambda; B' lambda].
        let grad = |x: &[f64], u: &[f64]| -> Vec<f64> {
            let (a, b) = jacobians(&q, x, u);
            let lv = nalgebra::DVector::from_column_slice(&lambda);
            let mut g = (a.transpose() * &lv).as_slice().to_vec();
            g.extend_from_slice((b.transpose() * &lv).as_slice());
            g
        };
        let h = 1e-6;
        for c in 0..16 {
            let (mut xp, mut up) = (x.clone(), u.clone());
            let (mut xm, mut um) = (x.clone(), u.clone());
            if c < 12 {
                xp[c] += h;
                xm[c] -= h;
            } else {
                up[c - 12] += h;
                um[c - 12] -= h;
            }
            let (gp, gm) = (grad(&xp, &up), grad(&xm, &um));
            for rr in 0..16 {
                let fd = (gp[rr] - gm[rr]) / (2.0 * h);
                let exact = match (rr < 12, c < 12) {
                    (true, true) => hxx[(rr, c)],
                    (true, false) => hxu[(rr, c - 12)],
                    (false, true) => hxu[(c, rr - 12)],
                    (false, false) => huu[(rr - 12, c - 12)],
                };
                assert!(close(exact, fd, 1e-6), "H[{rr}][{c}] = {exact} vs fd {fd}");
            }
        }
    }
}
