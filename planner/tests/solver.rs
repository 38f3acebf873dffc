//! Solver tests against mathematics: decoupled LQ games against the single-player optimum,
//! the Nash definition checked by best responses, symmetry, first-order conditions against
//! finite differences of the player costs, constraints, and invalid input.
#![allow(clippy::unwrap_used, missing_docs)]

use nalgebra::{DMatrix, DVector};
use planner::game::{player_cost, rollout};
use planner::solver::{Problem, shift_controls};
use planner::{
    DoubleIntegrator, Dynamics, GameParams, PlannerError, PlayerCost, Settings, SolveReport,
    SolveStatus, Solver,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod common;

fn di_cost(goal: [f64; 2]) -> PlayerCost {
    common::di_cost(goal, 10.0, 0.1)
}

/// Dense single-player LQ optimum: x = Phi x0 + Gamma U, minimize the quadratic directly.
fn lq_optimum(dynamics: &DoubleIntegrator, t: usize, x0: &[f64], cost: &PlayerCost) -> Vec<f64> {
    let (n, m) = (4, 2);
    let mut a = DMatrix::zeros(n, n);
    let mut b = DMatrix::zeros(n, m);
    dynamics.jacobians(x0, &[0.0, 0.0], &mut a, &mut b);
    // Stack x_1..x_T.
    let mut phi = DMatrix::zeros(n * t, n);
    let mut gamma = DMatrix::zeros(n * t, m * t);
    let mut apow = DMatrix::identity(n, n);
    for k in 0..t {
        apow = &a * &apow;
        phi.view_mut((k * n, 0), (n, n)).copy_from(&apow);
        for j in 0..=k {
            let mut blk = b.clone();
            for _ in j..k {
                blk = &a * blk;
            }
            gamma.view_mut((k * n, j * m), (n, m)).copy_from(&blk);
        }
    }
    let mut qbar = DMatrix::zeros(n * t, n * t);
    let mut goal = DVector::zeros(n * t);
    for k in 0..t {
        for s in 0..n {
            qbar[(k * n + s, k * n + s)] = if k == t - 1 { cost.qf[s] } else { cost.q[s] };
            goal[k * n + s] = cost.goal[s];
        }
    }
    let mut rbar = DMatrix::zeros(m * t, m * t);
    for k in 0..t {
        for c in 0..m {
            rbar[(k * m + c, k * m + c)] = cost.r[c];
        }
    }
    let x0v = DVector::from_column_slice(x0);
    let h = gamma.transpose() * &qbar * &gamma + rbar;
    let rhs = -(gamma.transpose() * &qbar * (&phi * x0v - goal));
    h.lu().solve(&rhs).unwrap().iter().copied().collect()
}

/// Solves `problem` from and into `u`, which must converge; the report.
fn solve_converged<D: Dynamics>(
    solver: &mut Solver<D>,
    problem: &Problem<'_>,
    u: &mut [f64],
) -> SolveReport {
    let report = solver.solve(problem, u).unwrap();
    assert_eq!(report.status, SolveStatus::Converged, "{report:?}");
    report
}

#[test]
fn decoupled_game_equals_single_player_lq_optimum() {
    let t = 20;
    let dynamics = DoubleIntegrator::new(0.1);
    let costs = vec![
        di_cost([1.0, 2.0]),
        di_cost([-1.0, 0.5]),
        di_cost([0.3, -2.0]),
    ];
    let x0 = vec![0.0, 0.0, 0.5, 0.0, 2.0, 0.0, 0.0, -1.0, 0.1, 0.1, 0.0, 0.0];
    let params = GameParams::new(0.0, 1.0);
    let settings = Settings {
        tolerance: 1e-10,
        ..Settings::default()
    };
    let mut solver = Solver::new(dynamics, 3, t, settings).unwrap();
    let mut u = vec![0.0; 3 * t * 2];
    let problem = common::problem(&x0, &costs, &params);
    let report = solve_converged(&mut solver, &problem, &mut u);
    // A linear FOC system: one Newton step solves it exactly.
    assert!(report.iterations <= 2, "{report:?}");
    for i in 0..3 {
        let opt = lq_optimum(&dynamics, t, &x0[i * 4..(i + 1) * 4], &costs[i]);
        let mine = &u[i * t * 2..(i + 1) * t * 2];
        let err = opt
            .iter()
            .zip(mine)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-8, "player {i}: max deviation {err}");
    }
}

/// `len` controls drawn uniformly from `(-amp, amp)` by a ChaCha8 generator seeded with `seed`.
fn random_controls(seed: u64, len: usize, amp: f64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..len).map(|_| rng.random_range(-amp..amp)).collect()
}

/// Three robots whose straight paths cross near the origin, so the collision term is active.
fn crossing_game() -> (Vec<f64>, Vec<PlayerCost>, GameParams) {
    // Coasting, the closest approaches would be 0.4 (0-1), 0.35 (0-2) and 0.5 (1-2) metres.
    let x0 = vec![
        -1.5, 0.0, 1.0, 0.0, //
        1.5, 0.4, -1.0, 0.0, //
        0.0, -2.0, 0.0, 1.0,
    ];
    let costs = vec![
        di_cost([1.5, 0.0]),
        di_cost([-1.5, 0.4]),
        di_cost([0.0, 1.5]),
    ];
    (x0, costs, GameParams::new(20.0, 0.8))
}

/// The crossing game of [`crossing_game`] for the double integrator (dt = 0.1): the
/// dynamics, `x0`, the costs, the parameters, the number of players and a solver of default
/// settings for horizon `t`.
type Crossing = (
    DoubleIntegrator,
    Vec<f64>,
    Vec<PlayerCost>,
    GameParams,
    usize,
    Solver<DoubleIntegrator>,
);

fn crossing(t: usize) -> Crossing {
    let dynamics = DoubleIntegrator::new(0.1);
    let (x0, costs, params) = crossing_game();
    let np = costs.len();
    let solver = Solver::new(dynamics, np, t, Settings::default()).unwrap();
    (dynamics, x0, costs, params, np, solver)
}

fn min_pair_distance(states: &[f64], np: usize, t: usize) -> f64 {
    let mut best = f64::INFINITY;
    for k in 0..=t {
        for i in 0..np {
            for j in i + 1..np {
                let a = &states[(i * (t + 1) + k) * 4..];
                let b = &states[(j * (t + 1) + k) * 4..];
                best = best.min(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt());
            }
        }
    }
    best
}

#[test]
fn coupled_game_is_a_nash_equilibrium() {
    let t = 20;
    let (dynamics, x0, costs, params, np, mut solver) = crossing(t);
    let mut u = vec![0.0; np * t * 2];
    let problem = common::problem(&x0, &costs, &params);
    let report = solve_converged(&mut solver, &problem, &mut u);
    assert!(report.residual <= 1e-6);
    // The residual at the returned point, evaluated independently of the solve.
    let mut g = vec![0.0; u.len()];
    let r = solver.first_order_conditions(&problem, &u, &mut g).unwrap();
    assert!(
        r <= Settings::default().tolerance,
        "residual {r} at the returned point"
    );
    assert_eq!(r, g.iter().fold(0.0_f64, |a, v| a.max(v.abs())));
    let mut states = vec![0.0; np * (t + 1) * 4];
    rollout(&dynamics, np, t, &x0, &u, &mut states);
    let d_min = min_pair_distance(&states, np, t);
    assert!(
        d_min < 0.8,
        "the collision term must be active for this test to mean anything: {d_min}"
    );

    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for i in 0..np {
        let j_eq = player_cost(&dynamics, &params, &costs, i, t, &states, &u);
        let mut fixed = vec![true; np];
        fixed[i] = false;
        let br_problem = Problem {
            fixed: Some(&fixed),
            ..problem
        };
        // Best responses from several starts: the equilibrium itself, zero controls for i,
        // and random perturbations of i's controls.
        for start in 0..6 {
            let mut ub = u.clone();
            let block = &mut ub[i * t * 2..(i + 1) * t * 2];
            match start {
                0 => {}
                1 => block.fill(0.0),
                _ => block
                    .iter_mut()
                    .for_each(|v| *v += rng.random_range(-0.5..0.5)),
            }
            let r = solver.solve(&br_problem, &mut ub).unwrap();
            // From the equilibrium and from nearby points the best response must converge;
            // from zero controls it may stall in the non-smooth cone of the penalty, and is
            // then only checked if it converged.
            if start != 1 {
                assert!(
                    r.status == SolveStatus::Converged,
                    "best response {i}/{start}: {r:?}"
                );
            } else if r.status != SolveStatus::Converged {
                continue;
            }
            // The others' controls must not have moved.
            for j in (0..np).filter(|&j| j != i) {
                assert_eq!(
                    &ub[j * t * 2..(j + 1) * t * 2],
                    &u[j * t * 2..(j + 1) * t * 2]
                );
            }
            let mut sb = vec![0.0; states.len()];
            rollout(&dynamics, np, t, &x0, &ub, &mut sb);
            let j_br = player_cost(&dynamics, &params, &costs, i, t, &sb, &ub);
            assert!(
                j_br >= j_eq - 1e-7 * j_eq.abs().max(1.0),
                "player {i} improves by deviating alone: {j_eq} -> {j_br} (start {start})"
            );
        }
        // Direct unilateral perturbations never help either.
        for _ in 0..20 {
            let mut up = u.clone();
            up[i * t * 2..(i + 1) * t * 2]
                .iter_mut()
                .for_each(|v| *v += 1e-3 * rng.random_range(-1.0..1.0));
            let mut sp = vec![0.0; states.len()];
            rollout(&dynamics, np, t, &x0, &up, &mut sp);
            assert!(player_cost(&dynamics, &params, &costs, i, t, &sp, &up) >= j_eq - 1e-10);
        }
    }
}

/// Each player's first-order conditions `g` at `u` against central finite differences of its
/// own cost (`game::player_cost`, evaluated separately) in its own controls, to relative
/// tolerance `rtol`.
fn assert_foc_match_player_cost_fd<D: Dynamics>(
    dynamics: &D,
    problem: &Problem<'_>,
    t: usize,
    u: &[f64],
    g: &[f64],
    rtol: f64,
) {
    let (np, m) = (problem.costs.len(), dynamics.control_dim());
    let mut states = vec![0.0; np * (t + 1) * dynamics.state_dim()];
    for i in 0..np {
        for idx in i * t * m..(i + 1) * t * m {
            let h = 1e-6;
            let mut up = u.to_vec();
            up[idx] += h;
            rollout(dynamics, np, t, problem.x0, &up, &mut states);
            let jp = player_cost(dynamics, problem.params, problem.costs, i, t, &states, &up);
            up[idx] -= 2.0 * h;
            rollout(dynamics, np, t, problem.x0, &up, &mut states);
            let jm = player_cost(dynamics, problem.params, problem.costs, i, t, &states, &up);
            let fd = (jp - jm) / (2.0 * h);
            assert!(
                (fd - g[idx]).abs() <= rtol * fd.abs().max(1.0),
                "G[{idx}] = {} vs fd {fd}",
                g[idx]
            );
        }
    }
}

#[test]
fn first_order_conditions_match_finite_differences_of_player_costs() {
    let t = 12;
    let (dynamics, x0, costs, params, np, mut solver) = crossing(t);
    let u = random_controls(3, np * t * 2, 0.3);
    let problem = common::problem(&x0, &costs, &params);
    let mut g = vec![0.0; u.len()];
    solver.first_order_conditions(&problem, &u, &mut g).unwrap();
    let mut states = vec![0.0; np * (t + 1) * 4];
    let mut active = false;
    assert_foc_match_player_cost_fd(&dynamics, &problem, t, &u, &g, 1e-6);
    rollout(&dynamics, np, t, &x0, &u, &mut states);
    for k in 0..=t {
        let d = ((states[k * 4] - states[(t + 1 + k) * 4]).powi(2)
            + (states[k * 4 + 1] - states[(t + 1 + k) * 4 + 1]).powi(2))
        .sqrt();
        active |= d < params.radius;
    }
    assert!(
        active || min_pair_distance(&states, np, t) < params.radius,
        "collision term inactive: test would not check it"
    );
}

#[test]
fn symmetric_head_on_swap_gives_symmetric_clear_solution() {
    let t = 30;
    let dynamics = DoubleIntegrator::new(0.1);
    // Point-symmetric about the origin: robot 1 is robot 0 rotated by 180 degrees.
    let x0 = vec![-2.0, 0.05, 0.0, 0.0, 2.0, -0.05, 0.0, 0.0];
    let costs = vec![di_cost([2.0, 0.05]), di_cost([-2.0, -0.05])];
    let params = GameParams::new(200.0, 0.8);
    let mut solver = Solver::new(dynamics, 2, t, Settings::default()).unwrap();
    let mut u = vec![0.0; 2 * t * 2];
    let problem = common::problem(&x0, &costs, &params);
    solve_converged(&mut solver, &problem, &mut u);
    for k in 0..t {
        for c in 0..2 {
            let a = u[k * 2 + c];
            let b = u[(t + k) * 2 + c];
            assert!(
                (a + b).abs() < 1e-6,
                "not point-symmetric at step {k}: {a} vs {b}"
            );
        }
    }
    // Keep clear: well outside a 0.25 m physical collision radius, and they did pass
    // (each ends past the other's start side), not just stop in front of each other.
    let d = min_pair_distance(solver.states(), 2, t);
    assert!(d > 0.3, "robots came within {d} m");
    let end0 = solver.states()[t * 4];
    assert!(
        end0 > 1.0,
        "robot 0 did not get past the other: x_T = {end0}"
    );
}

#[test]
fn warm_start_from_shifted_solution_needs_fewer_iterations() {
    let t = 20;
    let (dynamics, x0, costs, params, np, mut solver) = crossing(t);
    let mut u = vec![0.0; np * t * 2];
    let problem = common::problem(&x0, &costs, &params);
    let cold = solver.solve(&problem, &mut u).unwrap();
    // Advance every robot one step along its plan, shift, and re-solve.
    let mut x1 = vec![0.0; x0.len()];
    for i in 0..np {
        dynamics.step(
            &x0[i * 4..(i + 1) * 4],
            &u[i * t * 2..i * t * 2 + 2],
            &mut x1[i * 4..(i + 1) * 4],
        );
    }
    shift_controls(&mut u, np, t, 2);
    let p1 = Problem { x0: &x1, ..problem };
    let mut g = vec![0.0; u.len()];
    let r0 = solver.first_order_conditions(&p1, &u, &mut g).unwrap();
    let warm = solver.solve(&p1, &mut u).unwrap();
    assert_eq!(
        warm.initial_residual, r0,
        "reported residual of the warm start"
    );
    let mut u_cold = vec![0.0; np * t * 2];
    let cold1 = solver.solve(&p1, &mut u_cold).unwrap();
    assert_eq!(warm.status, SolveStatus::Converged);
    assert!(
        warm.iterations < cold1.iterations,
        "warm {warm:?} cold {cold1:?} (first {cold:?})"
    );
}

/// Solves `problem` with `params` in place of its own, from and into `u`.
fn solve_with_params<D: Dynamics>(
    solver: &mut Solver<D>,
    problem: &Problem<'_>,
    params: &GameParams,
    u: &mut [f64],
) -> SolveReport {
    solver.solve(&Problem { params, ..*problem }, u).unwrap()
}

#[test]
fn control_bounds_are_respected() {
    let t = 20;
    let (_, x0, costs, mut params, np, mut solver) = crossing(t);
    params.control_bounds = Some((vec![-1.0, -1.0], vec![1.0, 1.0]));
    let mut u = vec![0.0; np * t * 2];
    let problem = common::problem(&x0, &costs, &params);
    solve_converged(&mut solver, &problem, &mut u);
    let worst = u.iter().fold(0.0_f64, |w, v| w.max(v.abs() - 1.0));
    assert!(worst <= 1e-4, "bound violated by {worst}");
    // The bound must actually bind, or the test checks nothing.
    let mut free = vec![0.0; u.len()];
    let unconstrained = GameParams {
        control_bounds: None,
        ..params.clone()
    };
    solve_with_params(&mut solver, &problem, &unconstrained, &mut free);
    assert!(free.iter().any(|v| v.abs() > 1.1), "bound would not bind");
}

#[test]
fn hard_minimum_separation_is_respected() {
    let t = 20;
    let dynamics = DoubleIntegrator::new(0.1);
    let (x0, costs, _) = crossing_game();
    // Weak soft penalty so that only the hard constraint keeps them apart.
    let mut params = GameParams::new(1.0, 0.8);
    params.min_separation = Some(0.5);
    let np = costs.len();
    let mut solver = Solver::new(dynamics, np, t, Settings::default()).unwrap();
    let mut u = vec![0.0; np * t * 2];
    let problem = common::problem(&x0, &costs, &params);
    solve_converged(&mut solver, &problem, &mut u);
    let d = min_pair_distance(solver.states(), np, t);
    assert!(d >= 0.5 - 1e-4, "min distance {d}");
    let soft = GameParams {
        min_separation: None,
        ..params.clone()
    };
    let mut free = vec![0.0; u.len()];
    solve_with_params(&mut solver, &problem, &soft, &mut free);
    assert!(
        min_pair_distance(solver.states(), np, t) < 0.45,
        "constraint would not bind"
    );
}

/// Largest speed over every player and step of a rollout (velocity at `vo..vo + pd`).
fn max_speed(states: &[f64], np: usize, t: usize, n: usize, vo: usize, pd: usize) -> f64 {
    let mut best = 0.0_f64;
    for i in 0..np {
        for k in 0..=t {
            let b = (i * (t + 1) + k) * n + vo;
            best = best.max(states[b..b + pd].iter().map(|v| v * v).sum::<f64>().sqrt());
        }
    }
    best
}

#[test]
fn speed_limit_is_respected_double_integrator() {
    let t = 20;
    let (_, x0, costs, soft, np, mut solver) = crossing(t);
    let mut free = vec![0.0; np * t * 2];
    let problem = common::problem(&x0, &costs, &soft);
    solver.solve(&problem, &mut free).unwrap();
    let unlimited = max_speed(solver.states(), np, t, 4, 2, 2);
    // The start speed is 1 m/s, so a limit of 0.8 binds from the first step on.
    assert!(unlimited > 1.0, "limit would not bind: {unlimited}");
    let params = GameParams {
        speed_limit: Some(0.8),
        ..soft.clone()
    };
    let mut u = vec![0.0; np * t * 2];
    let report = solve_with_params(&mut solver, &problem, &params, &mut u);
    assert_eq!(report.status, SolveStatus::Converged, "{report:?}");
    // Step 0 is the given start state (1 m/s); every planned state obeys the limit.
    let mut later = 0.0_f64;
    for i in 0..np {
        for k in 1..=t {
            let b = (i * (t + 1) + k) * 4 + 2;
            let x = solver.states();
            later = later.max((x[b] * x[b] + x[b + 1] * x[b + 1]).sqrt());
        }
    }
    assert!(later <= 0.8 + 1e-4, "speed {later} above the 0.8 m/s limit");
    assert!(
        later >= 0.8 - 1e-2,
        "the limit should bind, max speed {later}"
    );
}

#[test]
fn speed_limit_is_respected_quadrotor() {
    let t = 15;
    let dynamics = planner::Quadrotor::new(0.1);
    let (x0, costs, soft) = quad_crossing();
    let np = costs.len();
    let mut solver = Solver::new(dynamics, np, t, Settings::default()).unwrap();
    let problem = common::problem(&x0, &costs, &soft);
    let mut free = vec![0.0; np * t * 4];
    solver.solve(&problem, &mut free).unwrap();
    let unlimited = max_speed(solver.states(), np, t, 12, 6, 3);
    // Both start at 1 m/s: a limit just above it is feasible (a quadrotor cannot brake
    // sideways within one step) and must bind later.
    let limit = 1.05;
    assert!(
        unlimited > limit + 0.05,
        "limit would not bind: {unlimited}"
    );
    let params = GameParams {
        speed_limit: Some(limit),
        ..soft.clone()
    };
    let mut u = vec![0.0; np * t * 4];
    let report = solve_with_params(&mut solver, &problem, &params, &mut u);
    assert!(report.status.is_converged(), "{report:?}");
    let speed = max_speed(solver.states(), np, t, 12, 6, 3);
    assert!(
        speed <= limit + 1e-4,
        "speed {speed} above the {limit} m/s limit"
    );
}

#[test]
fn invalid_input_is_an_error() {
    let dynamics = DoubleIntegrator::new(0.1);
    let mut solver = Solver::new(dynamics, 2, 10, Settings::default()).unwrap();
    let costs = vec![di_cost([1.0, 0.0]), di_cost([0.0, 1.0])];
    let params = GameParams::new(1.0, 0.5);
    let x0 = vec![0.0; 8];
    let mut u = vec![0.0; 40];
    let ok = common::problem(&x0, &costs, &params);
    assert!(solver.solve(&ok, &mut u).is_ok());
    let mut short = vec![0.0; 39];
    assert!(matches!(
        solver.solve(&ok, &mut short),
        Err(PlannerError::Dimension {
            what: "controls",
            ..
        })
    ));
    let bad_x0 = vec![0.0; 7];
    assert!(matches!(
        solver.solve(&Problem { x0: &bad_x0, ..ok }, &mut u),
        Err(PlannerError::Dimension { .. })
    ));
    let one_cost = vec![di_cost([1.0, 0.0])];
    assert!(
        solver
            .solve(
                &Problem {
                    costs: &one_cost,
                    ..ok
                },
                &mut u
            )
            .is_err()
    );
    let nan_x0 = vec![f64::NAN; 8];
    assert!(matches!(
        solver.solve(&Problem { x0: &nan_x0, ..ok }, &mut u),
        Err(PlannerError::NonFinite { .. })
    ));
    let bad_params = GameParams::new(1.0, -0.5);
    assert!(matches!(
        solver.solve(
            &Problem {
                params: &bad_params,
                ..ok
            },
            &mut u
        ),
        Err(PlannerError::InvalidParameter { .. })
    ));
    assert!(Solver::new(dynamics, 0, 10, Settings::default()).is_err());
    assert!(Solver::new(dynamics, 2, 0, Settings::default()).is_err());
    assert!(Solver::new(DoubleIntegrator::new(0.0), 2, 10, Settings::default()).is_err());
}

#[test]
fn out_of_time_and_iteration_cap_are_statuses() {
    let t = 20;
    let dynamics = DoubleIntegrator::new(0.1);
    let (x0, costs, params) = crossing_game();
    let np = costs.len();
    let settings = Settings {
        max_newton_iterations: 1,
        ..Settings::default()
    };
    let mut solver = Solver::new(dynamics, np, t, settings).unwrap();
    let mut u = vec![0.0; np * t * 2];
    let problem = common::problem(&x0, &costs, &params);
    let r = solver.solve(&problem, &mut u).unwrap();
    assert_eq!(r.status, SolveStatus::MaxIterations);
    solver.settings_mut().max_newton_iterations = 30;
    solver.settings_mut().time_budget = Some(std::time::Duration::ZERO);
    let mut u = vec![0.0; np * t * 2];
    let r = solver.solve(&problem, &mut u).unwrap();
    assert_eq!(r.status, SolveStatus::OutOfTime);
}

/// The stacked first-order conditions at `u` and their Jacobian by central differences.
fn foc_and_fd_jacobian<D: Dynamics>(
    solver: &mut Solver<D>,
    problem: &Problem<'_>,
    u: &[f64],
) -> (Vec<f64>, DMatrix<f64>) {
    let dim = u.len();
    let mut g = vec![0.0; dim];
    solver.first_order_conditions(problem, u, &mut g).unwrap();
    let mut jac = DMatrix::zeros(dim, dim);
    let (mut gp, mut gm) = (vec![0.0; dim], vec![0.0; dim]);
    for c in 0..dim {
        let h = 1e-6;
        let mut up = u.to_vec();
        up[c] += h;
        solver
            .first_order_conditions(problem, &up, &mut gp)
            .unwrap();
        up[c] -= 2.0 * h;
        solver
            .first_order_conditions(problem, &up, &mut gm)
            .unwrap();
        for r in 0..dim {
            jac[(r, c)] = (gp[r] - gm[r]) / (2.0 * h);
        }
    }
    (g, jac)
}

/// `max |J du + G|` for the solver's Newton direction `du`, and `max |G|`.
fn newton_residual<D: Dynamics>(
    solver: &mut Solver<D>,
    problem: &Problem<'_>,
    u: &[f64],
    g: &[f64],
    jac: &DMatrix<f64>,
) -> (f64, f64) {
    let mut du = vec![0.0; u.len()];
    assert!(solver.newton_direction(problem, u, &mut du).unwrap());
    let lhs = jac * DVector::from_column_slice(&du);
    let err = lhs
        .iter()
        .zip(g)
        .map(|(a, b)| (a + b).abs())
        .fold(0.0, f64::max);
    (err, g.iter().fold(0.0_f64, |s, v| s.max(v.abs())))
}

#[test]
fn banded_newton_direction_solves_the_dense_linearized_system() {
    let t = 15;
    let (_, x0, costs, params, np, mut solver) = crossing(t);
    let u = random_controls(11, np * t * 2, 0.3);
    let problem = common::problem(&x0, &costs, &params);
    let dim = u.len();
    let (g, jac) = foc_and_fd_jacobian(&mut solver, &problem, &u);
    // The players must be coupled (off-diagonal blocks), or this checks only decoupled LQ.
    let coupling = (0..t * 2)
        .flat_map(|r| (t * 2..dim).map(move |c| (r, c)))
        .map(|rc| jac[rc].abs())
        .fold(0.0, f64::max);
    assert!(coupling > 1e-3, "no coupling between players: {coupling}");
    let (err, scale) = newton_residual(&mut solver, &problem, &u, &g, &jac);
    assert!(
        err <= 1e-5 * scale.max(1.0),
        "J du + G = {err} (|G| = {scale})"
    );
}

fn quad_cost(goal: [f64; 3]) -> PlayerCost {
    let mut g = vec![0.0; 12];
    g[..3].copy_from_slice(&goal);
    let mut q = vec![0.1; 12];
    q[..3].fill(1.0);
    let mut qf = vec![1.0; 12];
    qf[..3].fill(10.0);
    PlayerCost {
        goal: g,
        q,
        qf,
        r: vec![0.1; 4],
    }
}

fn quad_crossing() -> (Vec<f64>, Vec<PlayerCost>, GameParams) {
    let mut x0 = vec![0.0; 24];
    x0[0] = -1.0;
    x0[6] = 1.0;
    x0[12 + 1] = -1.2;
    x0[12 + 2] = 0.1;
    x0[12 + 7] = 1.0;
    let costs = vec![quad_cost([1.0, 0.0, 0.0]), quad_cost([0.0, 1.0, 0.1])];
    (x0, costs, GameParams::new(20.0, 0.8))
}

#[test]
fn quadrotor_first_order_conditions_match_finite_differences() {
    let t = 10;
    let dynamics = planner::Quadrotor::new(0.1);
    let (x0, costs, params) = quad_crossing();
    let mut solver = Solver::new(dynamics, 2, t, Settings::default()).unwrap();
    let u = random_controls(5, 2 * t * 4, 0.05);
    let problem = common::problem(&x0, &costs, &params);
    let mut g = vec![0.0; u.len()];
    solver.first_order_conditions(&problem, &u, &mut g).unwrap();
    assert_foc_match_player_cost_fd(&dynamics, &problem, t, &u, &g, 1e-5);
}

#[test]
fn quadrotor_game_converges_to_a_nash_equilibrium() {
    let t = 20;
    let dynamics = planner::Quadrotor::new(0.1);
    let (x0, costs, params) = quad_crossing();
    let mut solver = Solver::new(dynamics, 2, t, Settings::default()).unwrap();
    let mut u = vec![0.0; 2 * t * 4];
    let problem = common::problem(&x0, &costs, &params);
    solve_converged(&mut solver, &problem, &mut u);
    let states = solver.states().to_vec();
    let mut dmin = f64::INFINITY;
    for k in 0..=t {
        let a = &states[k * 12..];
        let b = &states[(t + 1 + k) * 12..];
        dmin = dmin
            .min(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt());
    }
    assert!(dmin < 0.8, "collision term inactive ({dmin})");
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    // Gauss-Newton in the dynamics converges linearly: give the best responses room.
    solver.settings_mut().max_newton_iterations = 300;
    for i in 0..2 {
        let j_eq = player_cost(&dynamics, &params, &costs, i, t, &states, &u);
        let mut fixed = vec![true; 2];
        fixed[i] = false;
        for start in 0..3 {
            let mut ub = u.clone();
            if start > 0 {
                ub[i * t * 4..(i + 1) * t * 4]
                    .iter_mut()
                    .for_each(|v| *v += rng.random_range(-0.1..0.1));
            }
            let r = solver
                .solve(
                    &Problem {
                        fixed: Some(&fixed),
                        ..problem
                    },
                    &mut ub,
                )
                .unwrap();
            assert_eq!(r.status, SolveStatus::Converged, "{r:?}");
            let j_br = player_cost(&dynamics, &params, &costs, i, t, solver.states(), &ub);
            assert!(
                j_br >= j_eq - 1e-7 * j_eq.abs().max(1.0),
                "player {i}: {j_eq} -> {j_br}"
            );
        }
    }
}

#[test]
fn quadrotor_exact_newton_direction_solves_the_dense_linearized_system() {
    let t = 6;
    let dynamics = planner::Quadrotor::new(0.1);
    let (x0, costs, params) = quad_crossing();
    let settings = Settings {
        dynamics_curvature: planner::Curvature::Always,
        ..Settings::default()
    };
    let mut solver = Solver::new(dynamics, 2, t, settings).unwrap();
    let u = random_controls(21, 2 * t * 4, 0.2);
    let problem = common::problem(&x0, &costs, &params);
    let (g, jac) = foc_and_fd_jacobian(&mut solver, &problem, &u);
    let (err, scale) = newton_residual(&mut solver, &problem, &u, &g, &jac);
    assert!(
        err <= 1e-4 * scale.max(1.0),
        "J du + G = {err} (|G| = {scale})"
    );
}
