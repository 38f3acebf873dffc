//! The quadrotor's brake and its backup-set safety filter against what they promise: the
//! brake is exactly hover at rest and settles from tilted, fast, spinning states with a
//! tail below a millimetre; the filter keeps every pair of quadrotors at least the
//! guaranteed clearance apart at every finely sampled instant, whatever the desired
//! controls (aggressive, random, tilted starts, dead neighbours).

mod common;
use common::{Lcg, assert_acted_and_safe, feasible};
use planner::{Dynamics, FilterParams, Model, Quadrotor, SafetyFilter};

const DT: f64 = 0.1;
const SUBSTEPS: u32 = 2;
const BOX: f64 = 1.0;

fn params() -> FilterParams {
    FilterParams {
        radius: 0.3,
        kappa: 5.0,
        sensing_radius: 3.0,
        control_bounds: (vec![-BOX; 4], vec![BOX; 4]),
        speed_limit: 1.5,
        substeps: SUBSTEPS,
    }
}

fn quad() -> Model {
    Model::Quadrotor(Quadrotor::new(DT))
}

/// The brake as the coordinator applies it (scaled into the box).
fn brake(x: &[f64]) -> [f64; 4] {
    let mut u = [0.0; 4];
    quad().fallback_control(x, &mut u);
    planner::filter::scale_into_box(&mut u, &[-BOX; 4], &[BOX; 4]);
    u
}

#[test]
fn the_brake_is_hover_at_rest() {
    let mut x = [0.0; 12];
    x[0] = 1.0;
    x[2] = 2.0;
    let mut u = [1.0; 4];
    quad().fallback_control(&x, &mut u);
    assert_eq!(u, [0.0; 4]);
    assert!(u.iter().all(|c| c.is_sign_positive()));
}

/// Runs the brake from `x` for `ticks` ticks with the substep model; returns the final
/// state and the largest speed seen.
fn run_brake(x: &mut [f64; 12], ticks: usize) {
    let truth = Quadrotor::new(DT / f64::from(SUBSTEPS));
    let mut next = [0.0; 12];
    for _ in 0..ticks {
        let u = brake(x);
        for _ in 0..SUBSTEPS {
            truth.step(x, &u, &mut next);
            *x = next;
        }
    }
}

#[test]
fn the_brake_settles_from_tilted_fast_spinning_states_and_then_stays_put() {
    let mut rng = Lcg(3);
    for case in 0..200 {
        let mut x = [0.0; 12];
        for c in 3..5 {
            x[c] = 0.4 * rng.next();
        }
        x[5] = 0.5 * rng.next();
        for c in 6..9 {
            x[c] = 1.5 * rng.next();
        }
        for c in 9..12 {
            x[c] = 2.0 * rng.next();
        }
        let start = x;
        run_brake(&mut x, 80);
        let speed = (x[6] * x[6] + x[7] * x[7] + x[8] * x[8]).sqrt();
        assert!(
            speed < 1e-3,
            "case {case}: from {start:?} speed {speed} after 8 s"
        );
        assert!(
            x[3].abs() < 1e-3 && x[4].abs() < 1e-3,
            "case {case}: tilt {x:?}"
        );
        // The tail the filter allows for (`SETTLED_TAIL`): below 1 mm over 20 more seconds.
        let settled = x;
        run_brake(&mut x, 200);
        let moved = ((x[0] - settled[0]).powi(2)
            + (x[1] - settled[1]).powi(2)
            + (x[2] - settled[2]).powi(2))
        .sqrt();
        assert!(moved < 1e-3, "case {case}: moved {moved} m after settling");
    }
}

/// Closed loop of `n` quadrotors: each applies its filtered desired control (or the brake
/// when `dead(i, tick)`); returns the smallest distance over all pairs at every fine sample
/// (8 per substep, by a finer RK4).
fn closed_loop(
    states: &mut [f64],
    ticks: usize,
    mut desired: impl FnMut(usize, usize, &[f64]) -> [f64; 4],
    dead: impl Fn(usize, usize) -> bool,
) -> Result<(f64, usize), planner::PlannerError> {
    let n = states.len() / 12;
    let mut filter = SafetyFilter::new(quad(), params())?;
    let fine = Quadrotor::new(DT / f64::from(SUBSTEPS * 8));
    let mut min = f64::INFINITY;
    let mut modified = 0;
    let mut next = [0.0; 12];
    for tick in 0..ticks {
        let inert: Vec<bool> = (0..n).map(|i| dead(i, tick)).collect();
        let mut controls = vec![[0.0; 4]; n];
        for i in 0..n {
            let x = &states[i * 12..(i + 1) * 12];
            if inert[i] {
                controls[i] = brake(x);
                continue;
            }
            let want = desired(i, tick, x);
            let out = &mut controls[i];
            modified += feasible(&mut filter, i, tick, states, &inert, &want, out)?;
        }
        for _ in 0..SUBSTEPS * 8 {
            for i in 0..n {
                let x = &mut states[i * 12..(i + 1) * 12];
                fine.step(x, &controls[i], &mut next);
                x.copy_from_slice(&next);
            }
            for i in 0..n {
                for j in i + 1..n {
                    let d = (0..3)
                        .map(|c| (states[i * 12 + c] - states[j * 12 + c]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    min = min.min(d);
                }
            }
        }
    }
    Ok((min, modified))
}

/// A velocity-tracking control toward `target` at `speed` (the brake's law applied to the
/// velocity error): what a planner rushing robots together would ask for.
fn toward(x: &[f64], target: [f64; 3], speed: f64) -> [f64; 4] {
    let d: Vec<f64> = (0..3).map(|c| target[c] - x[c]).collect();
    let l = d.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-9);
    let mut shifted = [0.0; 12];
    shifted.copy_from_slice(&x[..12]);
    for c in 0..3 {
        shifted[6 + c] -= speed * d[c] / l;
    }
    let mut u = [0.0; 4];
    quad().fallback_control(&shifted, &mut u);
    u
}

/// Hovering quadrotors at `positions`.
fn hovering(positions: &[[f64; 3]]) -> Vec<f64> {
    positions
        .iter()
        .flat_map(|p| {
            let mut x = [0.0; 12];
            x[..3].copy_from_slice(p);
            x
        })
        .collect()
}

/// Full pitch toward `+x` (robot 0) or `-x` (robot 1): motors 1 and 3 differ, thrust up.
fn charge(i: usize) -> [f64; 4] {
    if i == 0 {
        [-0.3, 0.3, 0.5, 0.3]
    } else {
        [0.5, 0.3, -0.3, 0.3]
    }
}

#[test]
fn two_quadrotors_charging_head_on_keep_the_clearance() -> Result<(), planner::PlannerError> {
    let clearance = params().guaranteed_clearance(&quad());
    assert!(clearance > 0.25, "clearance {clearance}");
    let mut states = hovering(&[[0.0, 0.0, 1.0], [2.0, 0.05, 1.0]]);
    // Without the filter they meet.
    let mut blind = states.clone();
    let truth = Quadrotor::new(DT / f64::from(SUBSTEPS));
    let mut next = [0.0; 12];
    let mut blind_min = f64::INFINITY;
    for _ in 0..30 {
        for i in 0..2 {
            let x = &mut blind[i * 12..(i + 1) * 12];
            for _ in 0..SUBSTEPS {
                truth.step(x, &charge(i), &mut next);
                x.copy_from_slice(&next);
            }
        }
        blind_min = blind_min.min((blind[0] - blind[12]).abs());
    }
    assert!(blind_min < 0.2, "blind robots should meet: {blind_min}");
    let (min, modified) = closed_loop(&mut states, 60, |i, _, _| charge(i), |_, _| false)?;
    assert!(min >= clearance, "min {min} < clearance {clearance}");
    assert!(modified > 0);
    Ok(())
}

#[test]
fn tilted_fast_starts_and_random_desires_keep_the_clearance() -> Result<(), planner::PlannerError> {
    let clearance = params().guaranteed_clearance(&quad());
    for seed in 1..=4_u64 {
        let mut rng = Lcg(seed);
        // Six robots on a ring of radius 1.2 m, tilted toward the centre (at rest in
        // velocity: the barrier holds at the start), each desiring random motor inputs
        // biased toward the centre.
        let mut states = Vec::new();
        for k in 0..6 {
            let a = std::f64::consts::TAU * f64::from(k) / 6.0;
            let mut x = [0.0; 12];
            x[0] = 1.2 * a.cos();
            x[1] = 1.2 * a.sin();
            x[2] = 1.0 + 0.2 * rng.next();
            x[3] = 0.2 * rng.next();
            x[4] = 0.2 * rng.next();
            states.extend_from_slice(&x);
        }
        let mut noise = Lcg(seed + 100);
        let (min, modified) = closed_loop(
            &mut states,
            50,
            |_, _, x| {
                let u = toward(x, [0.0, 0.0, 1.0], 1.5);
                std::array::from_fn(|c| u[c] + 0.3 * noise.next())
            },
            |i, tick| seed == 4 && i == 2 && tick >= 5,
        )?;
        assert_acted_and_safe(seed, modified, min, clearance);
    }
    Ok(())
}

#[test]
fn a_dead_quadrotor_is_avoided_with_the_whole_margin() -> Result<(), planner::PlannerError> {
    let clearance = params().guaranteed_clearance(&quad());
    let mut states = hovering(&[[0.0, 0.0, 1.0], [1.5, 0.0, 1.0]]);
    let (min, modified) = closed_loop(&mut states, 60, |i, _, _| charge(i), |i, _| i == 1)?;
    assert!(min >= clearance, "min {min}");
    assert!(modified > 0);
    Ok(())
}

#[test]
fn the_quadrotor_margins_follow_the_box() {
    let p = params();
    // thrust_max = g + (k_f / m) 4 BOX, h = dt / 2: (thrust_max + g) h^2 / 4 + 2 mm.
    let h = DT / 2.0;
    let want = (9.81 + 8.0 + 9.81) * h * h / 4.0 + 2e-3;
    assert!((p.intra_tick_margin(&quad()) - want).abs() < 1e-12);
    // The sensing radius covers twice the brake's path from 1.5 m/s.
    let need = p.min_sensing_radius(&quad());
    assert!(need > 0.3 + 2.0 * 0.5 && need < 0.3 + 2.0 * 1.5, "{need}");
    let mut small = params();
    small.sensing_radius = need - 0.01;
    assert!(SafetyFilter::new(quad(), small).is_err());
}

/// The signs of roll and pitch that accelerate a hovering quadrotor (zero control) toward
/// `+y` and `+x`: found by simulating one tick, so the test does not restate the model's
/// attitude convention.
fn tilt_signs() -> (f64, f64) {
    let truth = Quadrotor::new(DT);
    let mut next = [0.0; 12];
    let mut x = [0.0; 12];
    x[3] = 0.1;
    truth.step(&x, &[0.0; 4], &mut next);
    let roll = next[7].signum();
    let mut x = [0.0; 12];
    x[4] = 0.1;
    truth.step(&x, &[0.0; 4], &mut next);
    let pitch = next[6].signum();
    assert!(
        roll != 0.0 && pitch != 0.0,
        "a tilt must accelerate sideways"
    );
    (roll, pitch)
}

/// A quadrotor at `p` flying at `speed` along the unit planar direction `dir` and tilted by
/// `tilt` rad so that its thrust accelerates it further along `dir`: its brake must first
/// level it, while it keeps drifting on.
fn tilted_moving(p: [f64; 3], dir: [f64; 2], speed: f64, tilt: f64) -> [f64; 12] {
    let (roll, pitch) = tilt_signs();
    let mut x = [0.0; 12];
    x[..3].copy_from_slice(&p);
    x[3] = roll * tilt * dir[1];
    x[4] = pitch * tilt * dir[0];
    x[6] = speed * dir[0];
    x[7] = speed * dir[1];
    x
}

/// A closed-loop case: the robots' start states and the targets they rush at.
type Case = (Vec<[f64; 12]>, Vec<[f64; 3]>);

#[test]
fn tilted_quadrotors_flying_at_each_other_keep_the_clearance() -> Result<(), planner::PlannerError>
{
    let clearance = params().guaranteed_clearance(&quad());
    // Head-on pairs, tilted and flying toward each other, and rings of four closing in on
    // their centre; each robot keeps asking to rush at its target. The starts are inside the
    // filter's invariant (it is never infeasible), the closest pair with a few centimetres
    // to spare: 1.6 m apart at 1 m/s, the brakes' paths nearly meet.
    let mut cases: Vec<Case> = Vec::new();
    for &(gap, speed, tilt) in &[(1.6, 1.0, 0.2), (1.6, 0.8, 0.3), (2.0, 0.8, 0.3)] {
        let a = [0.0, 0.0, 1.0];
        let b = [gap, 0.05, 1.0];
        cases.push((
            vec![
                tilted_moving(a, [1.0, 0.0], speed, tilt),
                tilted_moving(b, [-1.0, 0.0], speed, tilt),
            ],
            vec![b, a],
        ));
    }
    for radius in [1.1, 1.5] {
        let ring: Vec<[f64; 12]> = (0..4)
            .map(|k| {
                let a = std::f64::consts::TAU * f64::from(k) / 4.0 + 0.1;
                let (c, s) = (a.cos(), a.sin());
                tilted_moving([radius * c, radius * s, 1.0], [-c, -s], 0.8, 0.3)
            })
            .collect();
        cases.push((ring, vec![[0.0, 0.0, 1.0]; 4]));
    }
    for (case, (starts, targets)) in cases.into_iter().enumerate() {
        let mut states: Vec<f64> = starts.iter().flatten().copied().collect();
        let (min, modified) = closed_loop(
            &mut states,
            50,
            |i, _, x| toward(x, targets[i], 1.5),
            |_, _| false,
        )?;
        assert!(modified > 0, "case {case}: the filter should act");
        assert!(
            min >= clearance,
            "case {case}: min {min} < clearance {clearance}"
        );
    }
    Ok(())
}
