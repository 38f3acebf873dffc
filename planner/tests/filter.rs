//! The safety filter against closed forms and closed-loop simulation.

use planner::{
    DoubleIntegrator, Dynamics, FilterOutcome, FilterParams, Model, Quadrotor, SafetyFilter,
};

fn params() -> FilterParams {
    FilterParams {
        radius: 0.25,
        kappa: 5.0,
        sensing_radius: 2.0,
        control_bounds: None,
        speed_limit: None,
        speed_gain: 5.0,
    }
}

fn di() -> Model {
    Model::DoubleIntegrator(DoubleIntegrator::new(0.1))
}

#[test]
fn far_robots_leave_the_control_unchanged() -> Result<(), planner::PlannerError> {
    let mut f = SafetyFilter::new(di(), params())?;
    let states = [0.0, 0.0, 1.0, 0.0, 5.0, 0.0, -1.0, 0.0];
    let mut out = [0.0; 2];
    let r = f.filter(0, &states, &[0.3, -0.2], &mut out)?;
    assert_eq!(r.outcome, FilterOutcome::Unchanged);
    assert_eq!(r.neighbours, 0);
    assert_eq!(out, [0.3, -0.2]);
    Ok(())
}

#[test]
fn one_neighbour_gives_the_closed_form_projection() -> Result<(), planner::PlannerError> {
    // Robot 0 at the origin moving +x at 1 m/s, robot 1 at (0.6, 0.1) moving -x at 1 m/s.
    let states = [0.0, 0.0, 1.0, 0.0, 0.6, 0.1, -1.0, 0.0];
    let u_des = [0.5, 0.2];
    let mut f = SafetyFilter::new(di(), params())?;
    let mut out = [0.0; 2];
    let r = f.filter(0, &states, &u_des, &mut out)?;
    assert_eq!(r.outcome, FilterOutcome::Modified);
    // Row g'u <= h: g = -2 dp, h = |dv|^2 + kappa hdot + kappa^2 h_0 / 2.
    let (dp, dv) = ([-0.6, -0.1], [2.0, 0.0]);
    let (k, rs) = (5.0, 0.25);
    let h0 = dp[0] * dp[0] + dp[1] * dp[1] - rs * rs;
    let hdot = 2.0 * (dp[0] * dv[0] + dp[1] * dv[1]);
    let g = [-2.0 * dp[0], -2.0 * dp[1]];
    let h = dv[0] * dv[0] + dv[1] * dv[1] + k * hdot + 0.5 * k * k * h0;
    let viol = g[0] * u_des[0] + g[1] * u_des[1] - h;
    assert!(
        viol > 0.0,
        "the constraint must be active for the test to mean anything"
    );
    let g2 = g[0] * g[0] + g[1] * g[1];
    let expect = [u_des[0] - viol / g2 * g[0], u_des[1] - viol / g2 * g[1]];
    for c in 0..2 {
        assert!((out[c] - expect[c]).abs() < 1e-6, "{out:?} vs {expect:?}");
    }
    assert!((r.change - viol / g2.sqrt()).abs() < 1e-6);
    Ok(())
}

/// Two robots swapping head-on (slightly offset) whose desired control ignores each other;
/// each filters its own control. Returns the smallest distance over a fine sampling of the
/// exact double-integrator motion.
fn head_on(filtered: bool) -> Result<f64, planner::PlannerError> {
    let model = di();
    let mut states: Vec<f64> = vec![-2.0, 0.02, 0.0, 0.0, 2.0, -0.02, 0.0, 0.0];
    let goals = [[2.0, 0.02], [-2.0, -0.02]];
    // The paper's kappa = 5 asks for more deceleration than 3 m/s^2 late in the approach;
    // a gentler kappa and a sensing radius of 4 m are consistent with the limits (see
    // scenario::SafetyConfig).
    let mut p = params();
    p.kappa = 2.0;
    p.sensing_radius = 4.0;
    p.speed_limit = Some(1.5);
    p.control_bounds = Some((vec![-3.0, -3.0], vec![3.0, 3.0]));
    let mut filter = SafetyFilter::new(model.clone(), p)?;
    let mut min_d = f64::INFINITY;
    for _tick in 0..100 {
        let mut controls = [[0.0; 2]; 2];
        for i in 0..2 {
            let x = &states[i * 4..i * 4 + 4];
            // A PD law straight to the goal, blind to the other robot.
            let mut u = [0.0; 2];
            for a in 0..2 {
                u[a] = (2.0 * (goals[i][a] - x[a]) - 2.5 * x[2 + a]).clamp(-3.0, 3.0);
            }
            if filtered {
                let r = filter.filter(i, &states, &u, &mut controls[i])?;
                assert_ne!(r.outcome, FilterOutcome::Infeasible);
            } else {
                controls[i] = u;
            }
        }
        // Exact motion over the tick, sampled finely.
        for s in 1..=50 {
            let tau = 0.1 * f64::from(s) / 50.0;
            let pos = |i: usize, a: usize| {
                let x = &states[i * 4..];
                x[a] + x[2 + a] * tau + 0.5 * controls[i][a] * tau * tau
            };
            let d = ((pos(0, 0) - pos(1, 0)).powi(2) + (pos(0, 1) - pos(1, 1)).powi(2)).sqrt();
            min_d = min_d.min(d);
        }
        let mut next = vec![0.0; 8];
        for i in 0..2 {
            model.step(
                &states[i * 4..i * 4 + 4],
                &controls[i],
                &mut next[i * 4..i * 4 + 4],
            );
        }
        states = next;
    }
    Ok(min_d)
}

#[test]
fn the_filter_keeps_a_blind_head_on_pair_apart() -> Result<(), planner::PlannerError> {
    let blind = head_on(false)?;
    assert!(
        blind < 0.1,
        "without the filter they must collide, min {blind}"
    );
    let safe = head_on(true)?;
    assert!(
        safe >= 0.2,
        "filtered pair came within {safe} m (collision radius 0.2)"
    );
    Ok(())
}

/// The barrier rows `g'u <= h` of robot `me` against every other robot (the module's formula,
/// written out independently of the filter), double integrators `[x, y, vx, vy]`.
fn barrier_rows(me: usize, states: &[f64], rs: f64, k: f64) -> Vec<([f64; 2], f64)> {
    let xi = &states[me * 4..me * 4 + 4];
    (0..states.len() / 4)
        .filter(|&j| j != me)
        .map(|j| {
            let xj = &states[j * 4..j * 4 + 4];
            let dp = [xi[0] - xj[0], xi[1] - xj[1]];
            let dv = [xi[2] - xj[2], xi[3] - xj[3]];
            let h0 = dp[0] * dp[0] + dp[1] * dp[1] - rs * rs;
            let hdot = 2.0 * (dp[0] * dv[0] + dp[1] * dv[1]);
            let h = dv[0] * dv[0] + dv[1] * dv[1] + k * hdot + 0.5 * k * k * h0;
            ([-2.0 * dp[0], -2.0 * dp[1]], h)
        })
        .collect()
}

/// Sum of squared distances of `u` from the rows' half-planes.
fn squared_distance(rows: &[([f64; 2], f64)], u: [f64; 2]) -> f64 {
    rows.iter()
        .map(|(g, h)| ((g[0] * u[0] + g[1] * u[1] - h).max(0.0) / g[0].hypot(g[1])).powi(2))
        .sum()
}

#[test]
fn infeasible_constraints_give_the_braking_fallback() -> Result<(), planner::PlannerError> {
    // Closing at 1.5 m/s, 0.4 m apart, with at most 0.1 m/s^2: the row asks for
    // a_x <= -3.2 m/s^2, no admissible control is safe. Braking (against the velocity, into
    // the box) is also what the barrier wants: full deceleration, nothing sideways.
    let mut p = params();
    p.control_bounds = Some((vec![-0.1, -0.1], vec![0.1, 0.1]));
    let mut f = SafetyFilter::new(di(), p)?;
    let states = [0.0, 0.0, 1.5, 0.0, 0.4, 0.0, -1.5, 0.0];
    let mut out = [0.0; 2];
    let r = f.filter(0, &states, &[0.1, 0.05], &mut out)?;
    assert_eq!(r.outcome, FilterOutcome::Infeasible);
    assert!((out[0] - -0.1).abs() < 1e-9, "{out:?}");
    assert!(out[1].abs() < 1e-6, "{out:?}");
    Ok(())
}

#[test]
fn infeasible_fallback_bends_the_brake_toward_the_barriers() -> Result<(), planner::PlannerError> {
    // Robot 0 between robot 1 (0.22 m above, still) and robot 2 (0.3 m below, coming up at
    // 1 m/s), itself moving up at 0.3 m/s, box |a| <= 1: no control satisfies both rows.
    // Plain braking (a = -v/dt, into the box: (0, -1)) accelerates it toward robot 2.
    let (rs, k) = (0.25, 5.0);
    let mut p = params();
    p.control_bounds = Some((vec![-1.0, -1.0], vec![1.0, 1.0]));
    let mut f = SafetyFilter::new(di(), p)?;
    let states = [
        0.0, 0.0, 0.0, 0.3, //
        0.0, 0.22, 0.0, 0.0, //
        0.02, -0.3, 0.0, 1.0,
    ];
    let mut out = [0.0; 2];
    let r = f.filter(0, &states, &[0.0, 0.5], &mut out)?;
    assert_eq!(r.outcome, FilterOutcome::Infeasible);
    let rows = barrier_rows(0, &states, rs, k);
    let brake = [0.0, -1.0];
    // The relaxed objective ||u - u_brake||^2 + sum of squared distances from the rows'
    // half-planes, minimized over a fine grid of the box: the filter's control must match.
    let objective = |u: [f64; 2]| {
        (u[0] - brake[0]).powi(2) + (u[1] - brake[1]).powi(2) + squared_distance(&rows, u)
    };
    let mut best = f64::INFINITY;
    for ix in 0..=400 {
        for iy in 0..=400 {
            best = best.min(objective([
                -1.0 + ix as f64 * 0.005,
                -1.0 + iy as f64 * 0.005,
            ]));
        }
    }
    let got = objective([out[0], out[1]]);
    assert!(
        got <= best + 1e-4,
        "objective {got} vs grid minimum {best}, u = {out:?}"
    );
    assert!(
        squared_distance(&rows, brake) > 0.0,
        "the brake must violate a row for the test to mean anything"
    );
    let (dist, braked) = (
        squared_distance(&rows, [out[0], out[1]]),
        squared_distance(&rows, brake),
    );
    assert!(dist < braked, "distance {dist}, braking {braked}");
    Ok(())
}

#[test]
fn the_speed_barrier_stops_acceleration_at_the_limit() -> Result<(), planner::PlannerError> {
    let mut p = params();
    p.speed_limit = Some(1.0);
    let mut f = SafetyFilter::new(di(), p)?;
    let states = [0.0, 0.0, 1.0, 0.0, 9.0, 9.0, 0.0, 0.0];
    let mut out = [0.0; 2];
    let r = f.filter(0, &states, &[2.0, 1.0], &mut out)?;
    assert_eq!(r.outcome, FilterOutcome::Modified);
    // At the limit, h_v = 0: the row is 2 v'a <= 0, i.e. a_x <= 0; a_y is free.
    assert!(
        out[0].abs() < 1e-6 && (out[1] - 1.0).abs() < 1e-6,
        "{out:?}"
    );
    Ok(())
}

#[test]
fn quadrotor_rows_use_the_thrust_direction() -> Result<(), planner::PlannerError> {
    // A hovering quadrotor 0.5 m below another that descends fast: only thrust can help,
    // and the filter must lower it (all four motors down) to drop out of the way.
    let model = Model::Quadrotor(Quadrotor::new(0.1));
    let mut f = SafetyFilter::new(model, params())?;
    let mut states = vec![0.0; 24];
    states[12 + 2] = 0.5;
    states[12 + 8] = -2.0;
    let mut out = [0.0; 4];
    let r = f.filter(0, &states, &[0.0; 4], &mut out)?;
    assert_eq!(r.outcome, FilterOutcome::Modified);
    assert!(
        out.iter().all(|&u| u < 0.0),
        "descending away needs less thrust: {out:?}"
    );
    Ok(())
}
