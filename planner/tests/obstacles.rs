//! The game's static-obstacle terms (issue 27) against mathematics: the first-order
//! conditions against finite differences of the separately evaluated player costs
//! (`game::player_cost`, which has its own obstacle sum), the banded Newton direction (its
//! exact obstacle Hessian) against a dense solve with a finite-difference Jacobian, and the
//! hard clearance of the augmented Lagrangian.
#![allow(clippy::unwrap_used, missing_docs)]

use nalgebra::{DMatrix, DVector};
use planner::game::{player_cost, rollout};
use planner::solver::Problem;
use planner::{
    DoubleIntegrator, Dynamics, GameParams, Obstacle, ObstacleParams, PlayerCost, Quadrotor,
    Settings, SolveStatus, Solver,
};

mod common;

/// Two robots swapping along x past a pillar, a wall and a box (all within reach of the
/// penalty along the straight paths).
fn planar_game() -> (Vec<f64>, Vec<PlayerCost>, GameParams) {
    let x0 = vec![-1.5, 0.1, 1.0, 0.0, 1.5, -0.1, -1.0, 0.0];
    let costs = vec![
        common::di_cost([1.5, -0.1], 5.0, 0.5),
        common::di_cost([-1.5, 0.1], 5.0, 0.5),
    ];
    let mut params = GameParams::new(20.0, 0.6);
    params.obstacles = ObstacleParams {
        list: vec![
            Obstacle::Disc {
                center: vec![0.0, 0.45],
                radius: 0.2,
            },
            Obstacle::Wall {
                from: vec![-1.0, -0.5],
                to: vec![0.5, -0.45],
                thickness: 0.1,
            },
            Obstacle::Box {
                min: vec![0.8, 0.3],
                max: vec![1.2, 0.9],
            },
        ],
        mu: 50.0,
        radius: 0.4,
        clearance: None,
    };
    (x0, costs, params)
}

fn controls(len: usize, amp: f64, seed: u64) -> Vec<f64> {
    let mut lcg = common::Lcg(seed);
    (0..len).map(|_| amp * lcg.next()).collect()
}

/// Each player's `G` against central differences of its own cost in its own controls, and
/// that the obstacle penalty is active somewhere (or this checks nothing).
fn assert_foc_match_fd<D: Dynamics + Clone>(d: &D, problem: &Problem<'_>, t: usize, u: &[f64]) {
    let (np, n, m, pd) = (
        problem.costs.len(),
        d.state_dim(),
        d.control_dim(),
        d.pos_dim(),
    );
    let mut solver = Solver::new(d.clone(), np, t, Settings::default()).unwrap();
    let mut g = vec![0.0; u.len()];
    solver.first_order_conditions(problem, u, &mut g).unwrap();
    let mut x = vec![0.0; np * (t + 1) * n];
    let cost = |up: &[f64], x: &mut [f64], i: usize| {
        rollout(d, np, t, problem.x0, up, x);
        player_cost(d, problem.params, problem.costs, i, t, x, up)
    };
    for i in 0..np {
        for idx in i * t * m..(i + 1) * t * m {
            let h = 1e-6;
            let mut up = u.to_vec();
            up[idx] += h;
            let jp = cost(&up, &mut x, i);
            up[idx] -= 2.0 * h;
            let jm = cost(&up, &mut x, i);
            let fd = (jp - jm) / (2.0 * h);
            assert!(
                (fd - g[idx]).abs() <= 1e-5 * fd.abs().max(1.0),
                "G[{idx}] = {} vs fd {fd}",
                g[idx]
            );
        }
    }
    rollout(d, np, t, problem.x0, u, &mut x);
    let obs = &problem.params.obstacles;
    let active = (0..np).any(|i| {
        (1..=t).any(|k| {
            let p = &x[(i * (t + 1) + k) * n..][..pd];
            obs.list.iter().any(|o| o.distance(p) < obs.radius)
        })
    });
    assert!(active, "no obstacle within the penalty radius");
}

#[test]
fn first_order_conditions_with_obstacles_match_finite_differences() {
    let t = 15;
    let (x0, costs, params) = planar_game();
    let problem = common::problem(&x0, &costs, &params);
    let u = controls(2 * t * 2, 0.3, 7);
    assert_foc_match_fd(&DoubleIntegrator::new(0.1), &problem, t, &u);
}

#[test]
fn quadrotor_first_order_conditions_with_obstacles_match_finite_differences() {
    let t = 10;
    let mut x0 = vec![0.0; 24];
    x0[0] = -1.0;
    x0[2] = 1.0;
    x0[6] = 1.0;
    x0[12] = 1.0;
    x0[12 + 2] = 1.1;
    x0[12 + 6] = -1.0;
    let cost = |goal: [f64; 3]| {
        let mut g = vec![0.0; 12];
        g[..3].copy_from_slice(&goal);
        let (q, qf) = common::grid3x3x3_weights();
        PlayerCost {
            goal: g,
            q,
            qf,
            r: vec![1.0; 4],
        }
    };
    let costs = vec![cost([1.0, 0.0, 1.0]), cost([-1.0, 0.0, 1.1])];
    let mut params = GameParams::new(20.0, 0.6);
    params.obstacles = ObstacleParams {
        list: vec![
            Obstacle::Sphere {
                center: vec![0.0, 0.3, 1.0],
                radius: 0.15,
            },
            Obstacle::Cylinder {
                center: vec![-0.3, -0.35],
                radius: 0.1,
            },
            Obstacle::Box {
                min: vec![0.2, -0.6, 0.0],
                max: vec![0.6, -0.3, 2.0],
            },
        ],
        mu: 50.0,
        radius: 0.4,
        clearance: None,
    };
    let problem = common::problem(&x0, &costs, &params);
    let u = controls(2 * t * 4, 0.02, 3);
    assert_foc_match_fd(&Quadrotor::new(0.1), &problem, t, &u);
}

#[test]
fn banded_newton_direction_with_obstacles_solves_the_dense_system() {
    // The exact phase's direction uses the exact obstacle Hessian `mu [n n' - (R - d) H_d]`:
    // against the finite-difference Jacobian of G it is right only if that Hessian is.
    let t = 12;
    let (x0, costs, params) = planar_game();
    let problem = common::problem(&x0, &costs, &params);
    let u = controls(2 * t * 2, 0.3, 11);
    let mut solver = Solver::new(DoubleIntegrator::new(0.1), 2, t, Settings::default()).unwrap();
    let dim = u.len();
    let mut g = vec![0.0; dim];
    solver.first_order_conditions(&problem, &u, &mut g).unwrap();
    let mut jac = DMatrix::zeros(dim, dim);
    let (mut gp, mut gm) = (vec![0.0; dim], vec![0.0; dim]);
    for c in 0..dim {
        let mut up = u.clone();
        up[c] += 1e-6;
        solver
            .first_order_conditions(&problem, &up, &mut gp)
            .unwrap();
        up[c] -= 2e-6;
        solver
            .first_order_conditions(&problem, &up, &mut gm)
            .unwrap();
        for r in 0..dim {
            jac[(r, c)] = (gp[r] - gm[r]) / 2e-6;
        }
    }
    let mut du = vec![0.0; dim];
    assert!(solver.newton_direction(&problem, &u, &mut du).unwrap());
    let lhs = &jac * DVector::from_column_slice(&du);
    let err = lhs
        .iter()
        .zip(&g)
        .map(|(a, b)| (a + b).abs())
        .fold(0.0, f64::max);
    let scale = g.iter().fold(0.0_f64, |s, v| s.max(v.abs()));
    assert!(
        err <= 1e-5 * scale.max(1.0),
        "J du + G = {err} (|G| = {scale})"
    );
    // Without the obstacles the direction differs: the check sees their terms.
    let bare = GameParams::new(params.mu, params.radius);
    let mut du0 = vec![0.0; dim];
    let p0 = common::problem(&x0, &costs, &bare);
    assert!(solver.newton_direction(&p0, &u, &mut du0).unwrap());
    let diff = du
        .iter()
        .zip(&du0)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(
        diff > 1e-3,
        "obstacles did not change the Newton direction ({diff})"
    );
}

/// The smallest signed distance of any planned position to any obstacle.
fn min_clearance(states: &[f64], np: usize, t: usize, params: &GameParams) -> f64 {
    let mut worst = f64::INFINITY;
    for i in 0..np {
        for k in 1..=t {
            let p = &states[(i * (t + 1) + k) * 4..][..2];
            for o in &params.obstacles.list {
                worst = worst.min(o.distance(p));
            }
        }
    }
    worst
}

#[test]
fn hard_obstacle_clearance_is_respected() {
    // One robot whose straight path crosses a pillar; a weak penalty alone lets it cut
    // through the pillar's margin, the clearance constraint holds it out.
    let t = 20;
    let x0 = vec![-1.5, 0.05, 0.0, 0.0];
    let costs = vec![common::di_cost([1.5, 0.0], 5.0, 0.5)];
    let mut params = GameParams::new(20.0, 0.6);
    params.obstacles = ObstacleParams {
        list: vec![Obstacle::Disc {
            center: vec![0.0, 0.0],
            radius: 0.3,
        }],
        mu: 1.0,
        radius: 0.3,
        clearance: Some(0.2),
    };
    let mut solver = Solver::new(DoubleIntegrator::new(0.1), 1, t, Settings::default()).unwrap();
    let mut u = vec![0.0; t * 2];
    let problem = common::problem(&x0, &costs, &params);
    let report = solver.solve(&problem, &mut u).unwrap();
    assert_eq!(report.status, SolveStatus::Converged, "{report:?}");
    let d = min_clearance(solver.states(), 1, t, &params);
    assert!(d >= 0.2 - 1e-4, "clearance {d}");
    let soft = GameParams {
        obstacles: ObstacleParams {
            clearance: None,
            ..params.obstacles.clone()
        },
        ..params.clone()
    };
    let mut free = vec![0.0; t * 2];
    let problem = common::problem(&x0, &costs, &soft);
    solver.solve(&problem, &mut free).unwrap();
    let d = min_clearance(solver.states(), 1, t, &soft);
    assert!(d < 0.15, "the constraint would not bind ({d})");
}
