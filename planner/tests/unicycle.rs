//! The unicycle model against mathematics: closed-form straight and circular motion, exact
//! Jacobians and Hessian of `lambda' f` against finite differences, the acceleration as the
//! time derivative of the velocity, its brake, speed clamp, pose and baseline controller;
//! and its backup-set safety filter keeping every pair apart at finely sampled instants.

mod common;
use common::{Lcg, assert_acted_and_safe, feasible};
use nalgebra::DMatrix;
use planner::{Dynamics, FilterParams, Model, RobotModel, SafetyFilter, StepHessian, Unicycle};

const DT: f64 = 0.1;
const SUBSTEPS: u32 = 2;
const A_MAX: f64 = 2.0;
const W_MAX: f64 = 2.0;

fn step(d: &Unicycle, x: &[f64], u: &[f64]) -> [f64; 4] {
    let mut out = [0.0; 4];
    d.step(x, u, &mut out);
    out
}

fn random_state(rng: &mut Lcg) -> [f64; 4] {
    [
        3.0 * rng.next(),
        3.0 * rng.next(),
        4.0 * rng.next(),
        1.5 * rng.next(),
    ]
}

/// A random state and a random control in the box.
fn random_input(rng: &mut Lcg) -> ([f64; 4], [f64; 2]) {
    let x = random_state(rng);
    (x, [A_MAX * rng.next(), W_MAX * rng.next()])
}

#[test]
fn straight_motion_is_exact_and_zero_control_keeps_the_speed() {
    let d = Unicycle::new(DT);
    let (theta, v, a) = (0.7_f64, 0.8, -1.3);
    let x = [1.0, -2.0, theta, v];
    let next = step(&d, &x, &[a, 0.0]);
    // theta constant, v linear in t: the position is quadratic and RK4 is exact for it.
    let s = v * DT + 0.5 * a * DT * DT;
    let want = [
        1.0 + s * theta.cos(),
        -2.0 + s * theta.sin(),
        theta,
        v + a * DT,
    ];
    for c in 0..4 {
        assert!(
            (next[c] - want[c]).abs() < 1e-14,
            "{c}: {next:?} vs {want:?}"
        );
    }
    let coast = step(&d, &x, &[0.0, 0.0]);
    assert_eq!(coast[3], v);
    assert_eq!(
        step(&d, &[1.0, 2.0, 0.3, 0.0], &[0.0, 0.0]),
        [1.0, 2.0, 0.3, 0.0]
    );
}

#[test]
fn constant_turn_follows_the_circle_to_rk4_accuracy() {
    let d = Unicycle::new(DT);
    let (theta, v, w) = (0.4_f64, 1.2, 1.7);
    let next = step(&d, &[0.0, 0.0, theta, v], &[0.0, w]);
    // The axle turns on a circle of radius v / w; the reference point is `l` ahead of it.
    let (r, l, t1) = (v / w, d.offset, theta + w * DT);
    let want = [
        -l * theta.cos() + r * (t1.sin() - theta.sin()) + l * t1.cos(),
        -l * theta.sin() - r * (t1.cos() - theta.cos()) + l * t1.sin(),
    ];
    // RK4's local error is O((w dt)^5 v dt): about 1e-7 here.
    for c in 0..2 {
        assert!(
            (next[c] - want[c]).abs() < 1e-6,
            "{c}: {next:?} vs {want:?}"
        );
    }
    assert!((next[2] - (theta + w * DT)).abs() < 1e-15);
}

/// Central differences with step `h` of the `rows` values of `f` with respect to
/// `z = (x, u)`: column `c` is `d f / d z_c`.
fn central_differences(
    x: &[f64; 4],
    u: &[f64; 2],
    h: f64,
    rows: usize,
    f: impl Fn(&[f64; 4], &[f64; 2]) -> Vec<f64>,
) -> DMatrix<f64> {
    let mut j = DMatrix::zeros(rows, 6);
    for c in 0..6 {
        let (mut xp, mut xm, mut up, mut um) = (*x, *x, *u, *u);
        if c < 4 {
            xp[c] += h;
            xm[c] -= h;
        } else {
            up[c - 4] += h;
            um[c - 4] -= h;
        }
        let (fp, fm) = (f(&xp, &up), f(&xm, &um));
        for r in 0..rows {
            j[(r, c)] = (fp[r] - fm[r]) / (2.0 * h);
        }
    }
    j
}

/// Central differences of the step with respect to `(x, u)`: columns of `[A B]`.
fn fd_jacobian(d: &Unicycle, x: &[f64; 4], u: &[f64; 2], h: f64) -> DMatrix<f64> {
    central_differences(x, u, h, 4, |x, u| step(d, x, u).to_vec())
}

fn jacobian(d: &Unicycle, x: &[f64], u: &[f64]) -> DMatrix<f64> {
    let mut a = DMatrix::from_element(4, 4, f64::NAN);
    let mut b = DMatrix::from_element(4, 2, f64::NAN);
    d.jacobians(x, u, &mut a, &mut b);
    let mut j = DMatrix::zeros(4, 6);
    j.view_mut((0, 0), (4, 4)).copy_from(&a);
    j.view_mut((0, 4), (4, 2)).copy_from(&b);
    j
}

#[test]
fn turning_in_place_moves_the_reference_point_sideways() {
    // At rest, the goal-tracking games need a first-order effect of the turn rate.
    let d = Unicycle::new(DT);
    let j = jacobian(&d, &[0.0, 0.0, 0.0, 0.0], &[0.0, 0.0]);
    assert!((j[(1, 5)] - d.offset * DT).abs() < 1e-15, "{j}");
    let next = step(&d, &[0.0, 0.0, 0.0, 0.0], &[0.0, 1.0]);
    let want = [d.offset * (DT.cos() - 1.0), d.offset * DT.sin()];
    assert!((next[0] - want[0]).abs() < 1e-9 && (next[1] - want[1]).abs() < 1e-9);
}

#[test]
fn jacobians_match_finite_differences() {
    let d = Unicycle::new(DT);
    let mut rng = Lcg(11);
    for case in 0..50 {
        let (x, u) = random_input(&mut rng);
        let got = jacobian(&d, &x, &u);
        let want = fd_jacobian(&d, &x, &u, 1e-6);
        let err = (&got - &want).abs().max();
        assert!(err < 1e-8, "case {case}: {err}\n{got}\n{want}");
    }
}

#[test]
fn lagrangian_hessian_matches_finite_differences_of_the_jacobians() {
    let d = Unicycle::new(DT);
    let mut rng = Lcg(12);
    for case in 0..50 {
        let (x, u) = random_input(&mut rng);
        let lambda: Vec<f64> = (0..4).map(|_| 2.0 * rng.next()).collect();
        let mut hess = StepHessian {
            xx: DMatrix::from_element(4, 4, f64::NAN),
            xu: DMatrix::from_element(4, 2, f64::NAN),
            uu: DMatrix::from_element(2, 2, f64::NAN),
        };
        d.lagrangian_hessian(&x, &u, &lambda, &mut hess);
        let StepHessian {
            xx: hxx,
            xu: hxu,
            uu: huu,
        } = hess;
        // Column c of the Hessian: d/dz_c of J(z)' lambda, by central differences.
        let h = 1e-5;
        let lam = DMatrix::from_column_slice(4, 1, &lambda);
        let want = central_differences(&x, &u, h, 6, |x, u| {
            (jacobian(&d, x, u).transpose() * &lam).as_slice().to_vec()
        });
        let mut got = DMatrix::zeros(6, 6);
        got.view_mut((0, 0), (4, 4)).copy_from(&hxx);
        got.view_mut((0, 4), (4, 2)).copy_from(&hxu);
        got.view_mut((4, 0), (2, 4)).copy_from(&hxu.transpose());
        got.view_mut((4, 4), (2, 2)).copy_from(&huu);
        let err = (&got - &want).abs().max();
        assert!(err < 1e-7, "case {case}: {err}\n{got}\n{want}");
    }
}

#[test]
fn acceleration_is_the_time_derivative_of_the_velocity() {
    let mut rng = Lcg(13);
    let h = 1e-5;
    let (fwd, back) = (Unicycle::new(h), Unicycle::new(-h));
    for case in 0..20 {
        let (x, u) = random_input(&mut rng);
        let (xp, xm) = (step(&fwd, &x, &u), step(&back, &x, &u));
        let (mut vp, mut vm, mut acc) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        fwd.velocity(&xp, &mut vp);
        fwd.velocity(&xm, &mut vm);
        fwd.acceleration(&x, &u, &mut acc);
        for c in 0..2 {
            let fd = (vp[c] - vm[c]) / (2.0 * h);
            assert!(
                (fd - acc[c]).abs() < 1e-6,
                "case {case} axis {c}: {fd} vs {acc:?}"
            );
        }
        let (o, l) = fwd.speed_coords();
        let speed = x[o..o + l].iter().map(|v| v * v).sum::<f64>().sqrt();
        let mut v = [0.0; 2];
        fwd.velocity(&x, &mut v);
        assert!((speed - v[0].hypot(v[1])).abs() < 1e-12);
    }
}

/// The brake as the coordinator applies it (scaled into the box).
fn brake(x: &[f64]) -> [f64; 2] {
    let mut u = [0.0; 2];
    Unicycle::new(DT).fallback_control(x, &mut u);
    planner::filter::scale_into_box(&mut u, &[-A_MAX, -W_MAX], &[A_MAX, W_MAX]);
    u
}

#[test]
fn the_brake_stops_on_a_straight_line_in_v_over_a_max_seconds() {
    let d = Unicycle::new(DT);
    let mut x = [0.5, 0.5, 2.0, -1.5];
    let start = x;
    let mut ticks = 0;
    while !d.at_rest(&x, 1e-12) {
        x = step(&d, &x, &brake(&x));
        ticks += 1;
        assert!(ticks <= 10, "not at rest after {ticks} ticks: {x:?}");
    }
    // 1.5 m/s at 2 m/s^2: 0.75 s.
    assert!((7..=8).contains(&ticks), "{ticks}");
    assert_eq!(x[2], start[2], "the heading is held");
    let travelled = (x[0] - start[0]).hypot(x[1] - start[1]);
    assert!(
        (travelled - 1.5 * 1.5 / (2.0 * A_MAX)).abs() < 0.08,
        "{travelled}"
    );
    // Behind the robot: it was reversing.
    assert!((x[0] - start[0]) * start[2].cos() + (x[1] - start[1]) * start[2].sin() < 0.0);
    assert!(brake(&x).iter().all(|c| c.abs() < 1e-12), "{:?}", brake(&x));
}

#[test]
fn the_speed_clamp_lands_on_the_limit_and_leaves_slow_controls() {
    let d = Unicycle::new(DT);
    let mut u = [2.0, 1.0];
    assert!(d.limit_speed(&[0.0, 0.0, 0.0, 0.95], &mut u, 1.0));
    assert!((0.95 + u[0] * DT - 1.0).abs() < 1e-12 && u[1] == 1.0);
    let mut u = [-2.0, 0.0];
    assert!(d.limit_speed(&[0.0, 0.0, 0.0, -0.9], &mut u, 1.0));
    assert!((-0.9 + u[0] * DT + 1.0).abs() < 1e-12);
    let mut u = [1.0, -2.0];
    assert!(!d.limit_speed(&[0.0, 0.0, 0.0, 0.5], &mut u, 1.0));
    assert_eq!(u, [1.0, -2.0]);
}

#[test]
fn pose_names_and_rest_state() {
    let d = Unicycle::new(DT);
    let (p, q) = d.pose(&[1.0, 2.0, std::f64::consts::FRAC_PI_2, 0.3]);
    assert_eq!(p, [1.0, 2.0, 0.0]);
    let h = std::f64::consts::FRAC_PI_4;
    assert!((q[2] - h.sin()).abs() < 1e-15 && (q[3] - h.cos()).abs() < 1e-15);
    assert_eq!(d.state_names().len(), d.state_dim());
    assert_eq!(d.control_names().len(), d.control_dim());
    let mut c = [9.0; 4];
    d.cruising_state(1.5, &mut c);
    assert_eq!(c, [0.0, 0.0, 0.0, 1.5]);
    assert!(
        (Unicycle::heading(&[0.0, 0.0, 7.0, 0.0]) - (7.0 - std::f64::consts::TAU)).abs() < 1e-15
    );
}

#[test]
fn the_baseline_controller_reaches_goals_in_every_direction() {
    let d = Unicycle::new(DT);
    for k in 0..8 {
        let a = std::f64::consts::TAU * f64::from(k) / 8.0 + 0.1;
        let goal = [2.0 * a.cos(), 2.0 * a.sin(), 0.0, 0.0];
        let mut x = [0.0; 4];
        for _ in 0..400 {
            let mut u = [0.0; 2];
            d.baseline_control(&x, &goal, &mut u);
            for (c, lim) in [A_MAX, W_MAX].into_iter().enumerate() {
                u[c] = u[c].clamp(-lim, lim);
            }
            x = step(&d, &x, &u);
        }
        let miss = (x[0] - goal[0]).hypot(x[1] - goal[1]);
        assert!(miss < 0.05 && x[3].abs() < 0.05, "goal {k}: {x:?}");
    }
}

fn params() -> FilterParams {
    FilterParams {
        radius: 0.25,
        kappa: 5.0,
        sensing_radius: 2.0,
        control_bounds: (vec![-A_MAX, -W_MAX], vec![A_MAX, W_MAX]),
        speed_limit: 1.0,
        substeps: SUBSTEPS,
    }
}

/// Closed loop of unicycles applying their filtered desires (the brake when `dead`), with
/// the coordinator's speed clamp; returns the smallest pair distance over 8 RK4 samples per
/// substep and how many controls the filter changed.
fn closed_loop(
    states: &mut [f64],
    ticks: usize,
    mut desired: impl FnMut(usize, &[f64]) -> [f64; 2],
    dead: impl Fn(usize) -> bool,
) -> Result<(f64, usize), planner::PlannerError> {
    let model = Model::Unicycle(Unicycle::new(DT));
    let n = states.len() / 4;
    let mut filter = SafetyFilter::new(model.clone(), params())?;
    let fine = Unicycle::new(DT / f64::from(SUBSTEPS * 8));
    let inert: Vec<bool> = (0..n).map(&dead).collect();
    let (mut min, mut modified) = (f64::INFINITY, 0);
    for tick in 0..ticks {
        let mut controls = vec![[0.0; 2]; n];
        for i in 0..n {
            let x = &states[i * 4..(i + 1) * 4];
            if inert[i] {
                controls[i] = brake(x);
                continue;
            }
            let want = desired(i, x);
            let out = &mut controls[i];
            modified += feasible(&mut filter, i, tick, states, &inert, &want, out)?;
            let before = controls[i];
            model.limit_speed(x, &mut controls[i], 1.0);
            assert!(
                (before[0] - controls[i][0]).abs() < 1e-9,
                "the filter kept the limit"
            );
        }
        for _ in 0..SUBSTEPS * 8 {
            for i in 0..n {
                let next = step(&fine, &states[i * 4..(i + 1) * 4], &controls[i]);
                states[i * 4..(i + 1) * 4].copy_from_slice(&next);
            }
            for i in 0..n {
                for j in i + 1..n {
                    let d = (states[i * 4] - states[j * 4])
                        .hypot(states[i * 4 + 1] - states[j * 4 + 1]);
                    min = min.min(d);
                }
            }
        }
    }
    Ok((min, modified))
}

/// Full throttle toward `target`, turning toward it.
fn rush(x: &[f64], target: [f64; 2]) -> [f64; 2] {
    let bearing = (target[1] - x[1]).atan2(target[0] - x[0]);
    let err = Unicycle::heading(&[0.0, 0.0, bearing - x[2], 0.0]);
    [A_MAX, (3.0 * err).clamp(-W_MAX, W_MAX)]
}

#[test]
fn two_unicycles_charging_head_on_keep_the_clearance() -> Result<(), planner::PlannerError> {
    let model = Model::Unicycle(Unicycle::new(DT));
    let clearance = params().guaranteed_clearance(&model);
    assert!(clearance > 0.23, "clearance {clearance}");
    let start = [0.0, 0.0, 0.0, 0.0, 2.0, 0.05, std::f64::consts::PI, 0.0];
    let targets = [[3.0, 0.0], [-1.0, 0.0]];
    // Without the filter they meet.
    let (mut blind, mut blind_min) = (start, f64::INFINITY);
    let d = Unicycle::new(DT);
    for _ in 0..30 {
        for i in 0..2 {
            let mut u = rush(&blind[i * 4..i * 4 + 4], targets[i]);
            d.limit_speed(&blind[i * 4..i * 4 + 4], &mut u, 1.0);
            let next = step(&d, &blind[i * 4..i * 4 + 4], &u);
            blind[i * 4..i * 4 + 4].copy_from_slice(&next);
        }
        blind_min = blind_min.min((blind[0] - blind[4]).hypot(blind[1] - blind[5]));
    }
    assert!(blind_min < 0.2, "blind robots should meet: {blind_min}");
    let mut states = start;
    let (min, modified) = closed_loop(&mut states, 60, |i, x| rush(x, targets[i]), |_| false)?;
    assert!(min >= clearance, "min {min} < clearance {clearance}");
    assert!(modified > 0);
    Ok(())
}

#[test]
fn random_headings_and_desires_keep_the_clearance() -> Result<(), planner::PlannerError> {
    let model = Model::Unicycle(Unicycle::new(DT));
    let clearance = params().guaranteed_clearance(&model);
    for seed in 1..=4_u64 {
        let mut rng = Lcg(seed);
        // Eight robots on a ring of radius 1.5 m, random headings, all rushing across it.
        let mut states = Vec::new();
        let mut targets = Vec::new();
        for k in 0..8 {
            let a = std::f64::consts::TAU * f64::from(k) / 8.0;
            states.extend_from_slice(&[1.5 * a.cos(), 1.5 * a.sin(), 3.0 * rng.next(), 0.0]);
            targets.push([-1.5 * a.cos(), -1.5 * a.sin()]);
        }
        let mut noise = Lcg(seed + 100);
        let (min, modified) = closed_loop(
            &mut states,
            60,
            |i, x| {
                let u = rush(x, targets[i]);
                [u[0] + noise.next(), u[1] + noise.next()]
            },
            |i| seed == 4 && i == 2,
        )?;
        assert_acted_and_safe(seed, modified, min, clearance);
    }
    Ok(())
}
