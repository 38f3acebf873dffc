//! The safety filter's obstacle rows (issue 27) in closed loop: robots driven hard into
//! walls, a box and pillars, and into each other next to them, keep the guaranteed
//! obstacle clearance and the pairs' clearance at every instant (the motion within each tick
//! sampled), and the filter is never infeasible.
#![allow(clippy::unwrap_used, missing_docs)]

mod common;
use common::Lcg;
use planner::{
    DoubleIntegrator, Dynamics, FilterOutcome, FilterParams, Model, Obstacle, SafetyFilter,
};

const DT: f64 = 0.1;

fn params() -> FilterParams {
    FilterParams {
        radius: 0.25,
        kappa: 10.0,
        sensing_radius: 2.0,
        control_bounds: (vec![-3.0, -3.0], vec![3.0, 3.0]),
        speed_limit: 1.5,
        substeps: 1,
    }
}

fn di() -> Model {
    Model::DoubleIntegrator(DoubleIntegrator::new(DT))
}

/// A 6 m corridor between two walls 1.6 m apart, a box in the middle of one side and a
/// pillar at the far end.
fn scene() -> Vec<Obstacle> {
    vec![
        Obstacle::Wall {
            from: vec![-3.0, 0.8],
            to: vec![3.0, 0.8],
            thickness: 0.1,
        },
        Obstacle::Wall {
            from: vec![-3.0, -0.8],
            to: vec![3.0, -0.8],
            thickness: 0.1,
        },
        Obstacle::Box {
            min: vec![-0.3, 0.2],
            max: vec![0.3, 0.75],
        },
        Obstacle::Disc {
            center: vec![2.2, -0.2],
            radius: 0.15,
        },
    ]
}

/// The smallest clearance of any robot to any obstacle, and of any pair, over the motion of
/// one tick from `states` under `controls` (sampled at 50 instants).
fn clearances_within_tick(states: &[f64], controls: &[[f64; 2]], obs: &[Obstacle]) -> (f64, f64) {
    let n = controls.len();
    let (mut obstacle, mut pair) = (f64::INFINITY, f64::INFINITY);
    for s in 0..=50 {
        let tau = DT * s as f64 / 50.0;
        let pos: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                let x = &states[i * 4..i * 4 + 4];
                let u = controls[i];
                [
                    x[0] + x[2] * tau + 0.5 * u[0] * tau * tau,
                    x[1] + x[3] * tau + 0.5 * u[1] * tau * tau,
                ]
            })
            .collect();
        for (i, p) in pos.iter().enumerate() {
            for o in obs {
                obstacle = obstacle.min(o.distance(p));
            }
            for q in &pos[i + 1..] {
                pair = pair.min((p[0] - q[0]).hypot(p[1] - q[1]));
            }
        }
    }
    (obstacle, pair)
}

/// Robots start at rest in the corridor and each is pulled toward a goal beyond a wall or
/// through the others (a proportional law with noise, saturated), for 300 ticks.
fn run(seed: u64, robots: usize) {
    let p = params();
    let obs = scene();
    let mut filter = SafetyFilter::new(di(), p.clone())
        .unwrap()
        .with_obstacles(obs.clone())
        .unwrap();
    let mut rng = Lcg(seed);
    let mut states = Vec::new();
    let starts_x = [-2.5, -1.6, -0.8, 0.8, 1.6, 2.6];
    for i in 0..robots {
        states.extend([starts_x[i % 6], 0.45 * rng.next() - 0.1, 0.0, 0.0]);
    }
    let model = di();
    let (mut min_obs, mut min_pair, mut modified) = (f64::INFINITY, f64::INFINITY, 0);
    let goals: Vec<[f64; 2]> = (0..robots)
        .map(|i| [-starts_x[i % 6], if i % 2 == 0 { 3.0 } else { -3.0 }])
        .collect();
    for tick in 0..300 {
        let mut controls = Vec::new();
        for i in 0..robots {
            let x = &states[i * 4..i * 4 + 4];
            let want = [
                (3.0 * (goals[i][0] - x[0]) - 2.0 * x[2] + 2.0 * rng.next()).clamp(-6.0, 6.0),
                (3.0 * (goals[i][1] - x[1]) - 2.0 * x[3] + 2.0 * rng.next()).clamp(-6.0, 6.0),
            ];
            let mut out = [0.0; 2];
            let r = filter.filter(i, &states, &[], &want, &mut out).unwrap();
            assert_ne!(
                r.outcome,
                FilterOutcome::Infeasible,
                "tick {tick} robot {i}"
            );
            modified += usize::from(r.outcome != FilterOutcome::Unchanged);
            controls.push(out);
        }
        let (o, pr) = clearances_within_tick(&states, &controls, &obs);
        min_obs = min_obs.min(o);
        min_pair = min_pair.min(pr);
        let mut next = vec![0.0; states.len()];
        for (i, u) in controls.iter().enumerate() {
            model.step(&states[i * 4..i * 4 + 4], u, &mut next[i * 4..i * 4 + 4]);
        }
        states = next;
    }
    let guaranteed = p.guaranteed_obstacle_clearance(&model);
    // D_o = 0.125 less dt^2 (u_max/2 + alpha/8) = 0.025: the robot's own 0.1 m (half of
    // the shipped collision radius) is kept.
    assert!(
        (guaranteed - 0.100_04).abs() < 1e-4,
        "guaranteed obstacle clearance {guaranteed}"
    );
    common::assert_acted_and_safe(seed, modified, min_obs, guaranteed);
    assert!(
        min_pair >= p.guaranteed_clearance(&model),
        "seed {seed}: pairs {min_pair}"
    );
    // The goals are behind the walls: robots end pressed against them, so the bound is
    // approached, not met with room to spare (or the test would not test the rows).
    assert!(
        min_obs < guaranteed + 0.05,
        "seed {seed}: min clearance {min_obs}"
    );
}

#[test]
fn one_robot_driven_into_walls_keeps_the_guaranteed_clearance() {
    for seed in 1..4 {
        run(seed, 1);
    }
}

#[test]
fn a_crowd_driven_into_walls_and_each_other_keeps_both_clearances() {
    for seed in 1..4 {
        run(seed, 6);
    }
}

#[test]
fn the_backup_set_filter_refuses_obstacles() {
    let quad = Model::Quadrotor(planner::Quadrotor::new(DT));
    let mut p = params();
    p.control_bounds = (vec![-1.0; 4], vec![1.0; 4]);
    p.sensing_radius = 20.0;
    let f = SafetyFilter::new(quad, p).unwrap();
    assert!(f.with_obstacles(scene()).is_err());
}
