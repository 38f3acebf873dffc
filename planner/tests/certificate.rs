//! The second-order Nash certificate against mathematics: the per-player check against dense
//! finite-difference Hessians, and returned points of exactly symmetric head-on games against
//! an independent unilateral-deviation check (each player re-optimized alone by a BFGS on
//! finite differences of its separately evaluated cost, `game::player_cost`).
#![allow(clippy::unwrap_used, missing_docs)]

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use planner::game::{player_cost, rollout};
use planner::solver::{Problem, SecondOrder};
use planner::{
    DoubleIntegrator, Dynamics, GameParams, PlayerCost, Quadrotor, Settings, SolveStatus, Solver,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod common;

const T: usize = 20;

/// The weights of `scenarios/grid5x5.toml`.
fn di_cost(goal: [f64; 2]) -> PlayerCost {
    common::di_cost(goal, 5.0, 0.5)
}

/// The weights of `scenarios/grid3x3x3.toml`.
fn quad_cost(goal: [f64; 3]) -> PlayerCost {
    let mut g = vec![0.0; 12];
    g[..3].copy_from_slice(&goal);
    let (q, qf) = common::grid3x3x3_weights();
    PlayerCost {
        goal: g,
        q,
        qf,
        r: vec![8.0; 4],
    }
}

/// `np` robots on a circle of radius 1.5 m swapping to the antipodes, no angle offset: the
/// game is exactly symmetric and its straight-line stationary point is a saddle.
fn head_on<D: Dynamics>(d: &D, np: usize) -> (Vec<f64>, Vec<PlayerCost>) {
    let n = d.state_dim();
    let mut x0 = vec![0.0; np * n];
    let mut costs = Vec::new();
    for i in 0..np {
        let a = 2.0 * std::f64::consts::PI * i as f64 / np as f64;
        let (c, s) = (1.5 * a.cos(), 1.5 * a.sin());
        x0[i * n] = c;
        x0[i * n + 1] = s;
        if n == 4 {
            costs.push(di_cost([-c, -s]));
        } else {
            x0[i * n + 2] = 1.0;
            costs.push(quad_cost([-c, -s, 1.0]));
        }
    }
    (x0, costs)
}

fn cost_of<D: Dynamics>(
    d: &D,
    params: &GameParams,
    costs: &[PlayerCost],
    x0: &[f64],
    i: usize,
    u: &[f64],
) -> f64 {
    let np = costs.len();
    let mut x = vec![0.0; np * (T + 1) * d.state_dim()];
    rollout(d, np, T, x0, u, &mut x);
    player_cost(d, params, costs, i, T, &x, u)
}

/// Player `i` alone minimizes its cost from `start` (others fixed at `start`): BFGS with an
/// Armijo line search on central finite differences of `player_cost`. Returns the best cost.
fn best_response_cost<D: Dynamics>(
    d: &D,
    params: &GameParams,
    costs: &[PlayerCost],
    x0: &[f64],
    i: usize,
    start: &[f64],
) -> f64 {
    let m = d.control_dim();
    let dim = T * m;
    let off = i * T * m;
    let mut u = start.to_vec();
    let f = |u: &[f64]| cost_of(d, params, costs, x0, i, u);
    let grad = |u: &mut Vec<f64>| -> DVector<f64> {
        let h = 1e-6;
        DVector::from_fn(dim, |r, _| {
            let v = u[off + r];
            u[off + r] = v + h;
            let fp = f(u);
            u[off + r] = v - h;
            let fm = f(u);
            u[off + r] = v;
            (fp - fm) / (2.0 * h)
        })
    };
    let mut fx = f(&u);
    let mut g = grad(&mut u);
    let mut hinv = DMatrix::<f64>::identity(dim, dim) * 0.01;
    for _ in 0..300 {
        if g.norm() < 1e-7 {
            break;
        }
        let mut p = -(&hinv * &g);
        if p.dot(&g) >= 0.0 {
            hinv = DMatrix::identity(dim, dim) * 0.01;
            p = -(&hinv * &g);
        }
        let mut alpha = 1.0;
        let mut trial = u.clone();
        let mut accepted = false;
        for _ in 0..40 {
            for r in 0..dim {
                trial[off + r] = u[off + r] + alpha * p[r];
            }
            let ft = f(&trial);
            if ft <= fx + 1e-4 * alpha * p.dot(&g) {
                accepted = true;
                fx = ft;
                break;
            }
            alpha *= 0.5;
        }
        if !accepted {
            break;
        }
        let s = DVector::from_fn(dim, |r, _| trial[off + r] - u[off + r]);
        u = trial;
        let g_new = grad(&mut u);
        let y = &g_new - &g;
        let sy = s.dot(&y);
        if sy > 1e-12 {
            let rho = 1.0 / sy;
            let eye = DMatrix::<f64>::identity(dim, dim);
            let a = &eye - rho * &s * y.transpose();
            hinv = &a * &hinv * a.transpose() + rho * &s * s.transpose();
        }
        g = g_new;
    }
    fx
}

/// The unilateral-deviation check: every player, re-optimized alone from several perturbed
/// starts, cannot lower its cost by more than `1e-6` relative. Returns the largest relative
/// improvement found.
fn largest_unilateral_improvement<D: Dynamics>(
    d: &D,
    params: &GameParams,
    costs: &[PlayerCost],
    x0: &[f64],
    u: &[f64],
    seed: u64,
) -> f64 {
    let m = d.control_dim();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut worst = f64::NEG_INFINITY;
    for i in 0..costs.len() {
        let j_eq = cost_of(d, params, costs, x0, i, u);
        for scale in [0.0, 0.05, 0.2] {
            let mut start = u.to_vec();
            for v in &mut start[i * T * m..(i + 1) * T * m] {
                *v += scale * rng.random_range(-1.0..1.0);
            }
            let j = best_response_cost(d, params, costs, x0, i, &start);
            worst = worst.max((j_eq - j) / j_eq.abs().max(1.0));
        }
    }
    worst
}

fn solve_head_on<D: Dynamics + Clone>(
    d: D,
    np: usize,
    settings: Settings,
) -> (Vec<f64>, Vec<PlayerCost>, Vec<f64>, SolveStatus) {
    let (x0, costs) = head_on(&d, np);
    let params = GameParams::new(1000.0, 0.6);
    let mut solver = Solver::new(d.clone(), np, T, settings).unwrap();
    let mut u = vec![0.0; np * T * d.control_dim()];
    let problem = common::problem(&x0, &costs, &params);
    let report = solver.solve(&problem, &mut u).unwrap();
    (x0, costs, u, report.status)
}

fn assert_certified_equilibrium<D: Dynamics + Clone>(d: D, np: usize, settings: Settings) {
    let params = GameParams::new(1000.0, 0.6);
    let (x0, costs, u, status) = solve_head_on(d.clone(), np, settings);
    assert_eq!(status, SolveStatus::Converged);
    // Certified again, independently of the solve's own check.
    let mut solver = Solver::new(d.clone(), np, T, Settings::default()).unwrap();
    let problem = common::problem(&x0, &costs, &params);
    let mut dir = vec![0.0; u.len()];
    let check = solver
        .second_order_conditions(&problem, &u, &mut dir)
        .unwrap();
    assert_eq!(check, SecondOrder::Certified);
    // And by the dense finite-difference Hessians of every player.
    for i in 0..np {
        let h = dense_own_hessian(&mut solver, &problem, &u, i, d.control_dim());
        let e = SymmetricEigen::new(h).eigenvalues.min();
        assert!(
            e > 0.0,
            "player {i}: smallest eigenvalue {e} at the equilibrium"
        );
    }
    let worst = largest_unilateral_improvement(&d, &params, &costs, &x0, &u, 11);
    assert!(
        worst <= 1e-6,
        "a player lowers its cost by {worst:.3e} (relative) by deviating alone"
    );
}

#[test]
fn symmetric_di_head_on_swap_ends_on_a_certified_equilibrium() {
    assert_certified_equilibrium(DoubleIntegrator::new(0.1), 2, Settings::default());
}

#[test]
fn the_symmetric_stationary_point_is_a_saddle_the_deviation_check_exposes() {
    // With no escapes allowed the solver stops on the straight-line stationary point: the
    // status says so, and the independent check finds a profitable unilateral deviation
    // (the check is not one that cannot fail).
    let d = DoubleIntegrator::new(0.1);
    let settings = Settings {
        max_escapes: 0,
        ..Settings::default()
    };
    let (x0, costs, u, status) = solve_head_on(d, 2, settings);
    assert_eq!(status, SolveStatus::Saddle);
    let params = GameParams::new(1000.0, 0.6);
    let worst = largest_unilateral_improvement(&d, &params, &costs, &x0, &u, 3);
    assert!(
        worst > 1e-2,
        "a saddle must let a player improve alone: {worst:.3e}"
    );
}

#[test]
fn two_quadrotors_head_on_end_on_a_certified_equilibrium() {
    assert_certified_equilibrium(Quadrotor::new(0.1), 2, Settings::default());
}

#[test]
fn four_quadrotors_head_on_end_on_a_certified_equilibrium() {
    // Four robots meeting in the centre from rest is the hardest cold start here; it needs
    // more Newton iterations than the default cap (see the solve benchmark's head-on case).
    let settings = Settings {
        max_newton_iterations: 200,
        ..Settings::default()
    };
    assert_certified_equilibrium(Quadrotor::new(0.1), 4, settings);
}

/// Dense Hessian of player `i`'s cost with respect to its own controls, by central
/// differences of the first-order conditions `G_i` (themselves checked against finite
/// differences of the cost in `tests/solver.rs`).
fn dense_own_hessian<D: Dynamics>(
    solver: &mut Solver<D>,
    problem: &Problem<'_>,
    u: &[f64],
    i: usize,
    m: usize,
) -> DMatrix<f64> {
    let dim = T * m;
    let off = i * T * m;
    let mut h = DMatrix::zeros(dim, dim);
    let (mut gp, mut gm) = (vec![0.0; u.len()], vec![0.0; u.len()]);
    let mut up = u.to_vec();
    let step = 1e-6;
    for c in 0..dim {
        up[off + c] = u[off + c] + step;
        solver
            .first_order_conditions(problem, &up, &mut gp)
            .unwrap();
        up[off + c] = u[off + c] - step;
        solver
            .first_order_conditions(problem, &up, &mut gm)
            .unwrap();
        up[off + c] = u[off + c];
        for r in 0..dim {
            h[(r, c)] = (gp[off + r] - gm[off + r]) / (2.0 * step);
        }
    }
    0.5 * (&h + h.transpose())
}

/// At random points, the certificate agrees with the eigenvalues of the dense Hessians, and a
/// reported direction has the reported curvature.
fn certificate_matches_dense_hessians<D: Dynamics + Clone>(d: D, np: usize, seed: u64) {
    let (n, m) = (d.state_dim(), d.control_dim());
    let (far, costs) = head_on(&d, np);
    // Hovering / resting at their goals: tiny costates, the reduced Hessians are those of a
    // nearly linear-quadratic problem (positive definite). Away from the goal a quadrotor's own
    // Hessian is often indefinite (thrust couples roll and yaw into lateral acceleration at
    // second order, weighted by the costate), which the dense Hessians confirm.
    let mut at_goal = far.clone();
    for i in 0..np {
        at_goal[i * n] = costs[i].goal[0];
        at_goal[i * n + 1] = costs[i].goal[1];
    }
    // The same robots 0.2 m from the centre, approaching it at 1 m/s: their straight paths
    // meet inside the collision radius, where the exact collision Hessian is indefinite.
    let mut near = far.clone();
    for i in 0..np {
        let (c, s) = (far[i * n] / 1.5, far[i * n + 1] / 1.5);
        near[i * n] = 0.2 * c;
        near[i * n + 1] = 0.2 * s;
        let v = if n == 4 { 2 } else { 6 };
        near[i * n + v] = -c;
        near[i * n + v + 1] = -s;
    }
    let params = GameParams::new(1000.0, 0.6);
    let mut solver = Solver::new(d.clone(), np, T, Settings::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut certified, mut indefinite) = (0, 0);
    for trial in 0..8 {
        let x0 = if trial % 2 == 0 { &at_goal } else { &near };
        let problem = common::problem(x0, &costs, &params);
        // Quadrotor attitude is very sensitive to differential thrust (0.02 on one motor tilts
        // it by radians within the horizon), so its perturbations are much smaller.
        let amp = if n == 4 { 0.02 } else { 1e-4 };
        let u: Vec<f64> = (0..np * T * m)
            .map(|_| amp * rng.random_range(-1.0..1.0))
            .collect();
        let mut dir = vec![0.0; u.len()];
        let check = solver
            .second_order_conditions(&problem, &u, &mut dir)
            .unwrap();
        let min_eigs: Vec<f64> = (0..np)
            .map(|i| {
                let h = dense_own_hessian(&mut solver, &problem, &u, i, m);
                SymmetricEigen::new(h).eigenvalues.min()
            })
            .collect();
        let scale: f64 = 2.0 * costs[0].r[0];
        match check {
            SecondOrder::Certified => {
                certified += 1;
                for (i, e) in min_eigs.iter().enumerate() {
                    assert!(
                        *e > -1e-6 * scale,
                        "player {i}: certified but eigenvalue {e}"
                    );
                }
            }
            SecondOrder::Indefinite {
                player, curvature, ..
            } => {
                indefinite += 1;
                assert!(
                    min_eigs[player] < 1e-6 * scale,
                    "player {player} flagged but its smallest eigenvalue is {}",
                    min_eigs[player]
                );
                // Earlier players passed.
                for (i, e) in min_eigs.iter().enumerate().take(player) {
                    assert!(*e > -1e-6 * scale, "player {i} passed with eigenvalue {e}");
                }
                // The direction lives in that player's block and has the reported curvature.
                let off = player * T * m;
                for (k, v) in dir.iter().enumerate() {
                    if k < off || k >= off + T * m {
                        assert_eq!(*v, 0.0);
                    }
                }
                let h = dense_own_hessian(&mut solver, &problem, &u, player, m);
                let dv = DVector::from_column_slice(&dir[off..off + T * m]);
                let dhd = (dv.transpose() * &h * &dv)[(0, 0)];
                assert!(
                    (dhd - curvature).abs() <= 1e-4 * curvature.abs().max(1.0),
                    "d'Hd = {dhd} vs reported {curvature}"
                );
                assert!(curvature <= 0.0);
            }
        }
    }
    assert!(
        certified > 0 && indefinite > 0,
        "both outcomes must be exercised: {certified} certified, {indefinite} indefinite"
    );
}

#[test]
fn double_integrator_certificate_matches_dense_hessians() {
    certificate_matches_dense_hessians(DoubleIntegrator::new(0.1), 2, 5);
}

#[test]
fn quadrotor_certificate_matches_dense_hessians() {
    certificate_matches_dense_hessians(Quadrotor::new(0.1), 2, 6);
}

/// The certificate's positive-definiteness test at its threshold. Two resting double
/// integrators 0.5 m apart along x (inside the radius `R = 1`), one step of `dt = 0.5`, no
/// tracking weights: each player's reduced Hessian is the single stage matrix
/// `Quu = 2 r I + c^2 H` (`c = dt^2 / 2` the position row of `B`, `H` the exact collision
/// Hessian), diagonal, with the perpendicular (y) entry `2 r - kappa`, `kappa = c^2 mu gap /
/// r_s` (`r_s` the smoothed distance, `gap = R - r_s`: the negative curvature of the exact
/// collision Hessian across the line of centres). With `r = kappa / 2 (1 + delta)` that
/// pivot is `kappa delta`, about `delta / 2` of the largest diagonal entry, so `delta` puts
/// the pivot on either side of the margin `Settings::certificate_tolerance` (1e-9) and of 0.
fn certificate_at_pivot(delta: f64, tolerance: f64) -> (SecondOrder, f64) {
    let (dt, mu, radius, gap_along_x) = (0.5, 1.0, 1.0, 0.5);
    let c = 0.5 * dt * dt;
    let eps = planner::game::SMOOTHING * radius;
    let r_s = (gap_along_x * gap_along_x + eps * eps).sqrt();
    let kappa = c * c * mu * (radius - r_s) / r_s;
    let r = 0.5 * kappa * (1.0 + delta);
    let cost = |x: f64| PlayerCost {
        goal: vec![x, 0.0, 0.0, 0.0],
        q: vec![0.0; 4],
        qf: vec![0.0; 4],
        r: vec![r, r],
    };
    let costs = [cost(0.0), cost(gap_along_x)];
    let x0 = [0.0, 0.0, 0.0, 0.0, gap_along_x, 0.0, 0.0, 0.0];
    let params = GameParams::new(mu, radius);
    let settings = Settings {
        certificate_tolerance: tolerance,
        ..Settings::default()
    };
    let mut solver = Solver::new(DoubleIntegrator::new(dt), 2, 1, settings).unwrap();
    let problem = common::problem(&x0, &costs, &params);
    let u = [0.0; 4];
    let mut dir = [0.0; 4];
    let check = solver
        .second_order_conditions(&problem, &u, &mut dir)
        .unwrap();
    (check, kappa * delta)
}

/// Refused at step 0 for player 0 (the first checked), with the pivot as its curvature.
fn assert_refused(delta: f64, tolerance: f64) {
    let (check, pivot) = certificate_at_pivot(delta, tolerance);
    match check {
        SecondOrder::Indefinite {
            player,
            stage,
            curvature,
        } => {
            assert_eq!((player, stage), (0, 0), "delta {delta}");
            assert!(
                (curvature - pivot).abs() <= 1e-15,
                "delta {delta}: curvature {curvature}, pivot {pivot}"
            );
        }
        SecondOrder::Certified => panic!(
            "delta {delta}, tolerance {tolerance}: pivot {pivot:.3e} certified as positive definite"
        ),
    }
}

#[test]
fn the_certificate_refuses_a_pivot_below_its_margin_and_accepts_one_above() {
    let tol = Settings::default().certificate_tolerance;
    // Comfortably positive definite (pivot 5e-7 of the scale): certified.
    assert_eq!(certificate_at_pivot(1e-6, tol).0, SecondOrder::Certified);
    // Positive, but below the margin (5e-11 of the scale): refused.
    assert_refused(1e-10, tol);
    // Singular up to rounding, and slightly indefinite: refused.
    assert_refused(0.0, tol);
    assert_refused(-1e-10, tol);
    // Without a margin the same small positive pivot passes (the margin, not roundoff,
    // refused it above), and the indefinite one still fails.
    assert_eq!(certificate_at_pivot(1e-10, 0.0).0, SecondOrder::Certified);
    assert_refused(-1e-10, 0.0);
}

/// Two robots swapping through a door (two wall segments, 1.2 m apart) with the obstacle
/// terms in both costs: the solve ends on an equilibrium that the certificate, the dense
/// finite-difference Hessians and the unilateral-deviation check all confirm (obstacles are
/// own terms: the game stays a potential game).
#[test]
fn swap_through_a_door_ends_on_a_certified_equilibrium() {
    let d = DoubleIntegrator::new(0.1);
    let x0 = vec![-1.5, 0.1, 0.0, 0.0, 1.5, -0.05, 0.0, 0.0];
    let costs = vec![di_cost([1.5, -0.1]), di_cost([-1.5, 0.05])];
    let mut params = GameParams::new(1000.0, 0.6);
    params.obstacles = planner::ObstacleParams {
        list: vec![
            planner::Obstacle::Wall {
                from: vec![0.0, 0.6],
                to: vec![0.0, 3.0],
                thickness: 0.2,
            },
            planner::Obstacle::Wall {
                from: vec![0.0, -0.6],
                to: vec![0.0, -3.0],
                thickness: 0.2,
            },
        ],
        mu: 1000.0,
        radius: 0.3,
        clearance: None,
    };
    let mut solver = Solver::new(d, 2, T, Settings::default()).unwrap();
    let mut u = vec![0.0; 2 * T * 2];
    let problem = common::problem(&x0, &costs, &params);
    let report = solver.solve(&problem, &mut u).unwrap();
    assert_eq!(report.status, SolveStatus::Converged, "{report:?}");
    // The walls matter here: some planned position is within their penalty radius.
    let x = solver.states().to_vec();
    let near = (0..2).any(|i| {
        (1..=T).any(|k| {
            let p = &x[(i * (T + 1) + k) * 4..][..2];
            params.obstacles.list.iter().any(|o| o.distance(p) < 0.3)
        })
    });
    assert!(near, "the door's walls are never within the penalty radius");
    let mut dir = vec![0.0; u.len()];
    let check = solver
        .second_order_conditions(&problem, &u, &mut dir)
        .unwrap();
    assert_eq!(check, SecondOrder::Certified);
    for i in 0..2 {
        let h = dense_own_hessian(&mut solver, &problem, &u, i, 2);
        let e = SymmetricEigen::new(h).eigenvalues.min();
        assert!(e > 0.0, "player {i}: smallest eigenvalue {e}");
    }
    let worst = largest_unilateral_improvement(&d, &params, &costs, &x0, &u, 5);
    assert!(
        worst <= 1e-6,
        "a player lowers its cost by {worst:.3e} (relative) by deviating alone"
    );
}

/// Near a pillar the exact obstacle Hessian has negative curvature (`-mu_o (R_o - d) H_d`,
/// tangent to the pillar): at random points the certificate agrees with the dense
/// finite-difference Hessians, both ways.
#[test]
fn certificate_near_a_pillar_matches_dense_hessians() {
    let d = DoubleIntegrator::new(0.1);
    let costs = vec![di_cost([1.5, 0.0])];
    let mut params = GameParams::new(1000.0, 0.6);
    params.obstacles = planner::ObstacleParams {
        list: vec![planner::Obstacle::Disc {
            center: vec![0.0, 0.0],
            radius: 0.05,
        }],
        mu: 4000.0,
        radius: 0.5,
        clearance: None,
    };
    let mut solver = Solver::new(d, 1, T, Settings::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut certified, mut indefinite) = (0, 0);
    for trial in 0..12 {
        // Approaching the pillar head-on (its tangent is the indefinite direction) or
        // resting far from it.
        let x0 = if trial % 3 == 0 {
            vec![-3.0, 1.0, 0.0, 0.0]
        } else {
            vec![-0.3, 0.01 * trial as f64, 1.0, 0.0]
        };
        let problem = common::problem(&x0, &costs, &params);
        let u: Vec<f64> = (0..T * 2)
            .map(|_| 0.02 * rng.random_range(-1.0..1.0))
            .collect();
        let mut dir = vec![0.0; u.len()];
        let check = solver
            .second_order_conditions(&problem, &u, &mut dir)
            .unwrap();
        let h = dense_own_hessian(&mut solver, &problem, &u, 0, 2);
        let e = SymmetricEigen::new(h).eigenvalues.min();
        if check.is_certified() {
            certified += 1;
            assert!(e > -1e-6, "trial {trial}: certified but eigenvalue {e}");
        } else {
            indefinite += 1;
            assert!(e < 1e-6, "trial {trial}: flagged but eigenvalue {e}");
        }
    }
    assert!(
        certified > 0 && indefinite > 0,
        "both outcomes: {certified} certified, {indefinite} indefinite"
    );
}
