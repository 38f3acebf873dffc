//! Unit tests of the local planner: selection, the game, the filter, inert robots.

use super::*;
use std::path::Path;

fn scenario(method: &str) -> Result<Scenario, Box<dyn std::error::Error>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid3x3.toml");
    let mut s = Scenario::load(&path)?;
    s.apply(&scenario::Overrides {
        method: Some(method.parse()?),
        ..Default::default()
    })?;
    s.planning.horizon = 10;
    Ok(s.resolve())
}

fn start_states(s: &Scenario) -> Vec<f64> {
    (0..s.n_robots()).flat_map(|i| s.start_state(i)).collect()
}

/// The input of tick `tick` without the previous states, plans or inert robots.
pub(super) fn plain_input<'a>(
    tick: u64,
    states: &'a [f64],
    last_controls: &'a [f64],
) -> TickInput<'a> {
    TickInput {
        tick,
        states,
        last_controls,
        prev_states: None,
        plans: &no_plans,
        heard: None,
        inert: &[],
    }
}

#[test]
fn pd_moves_toward_the_goal() -> Result<(), Box<dyn std::error::Error>> {
    let s = scenario("none")?;
    let mut lp = LocalPlanner::new(&s, 0)?;
    let states = start_states(&s);
    let controls = vec![0.0; s.n_robots() * 2];
    let out = lp.plan(&plain_input(0, &states, &controls))?;
    assert_eq!(out.status, AgentStatus::NoGame);
    let goal = s.goal_state(0);
    let dir = [goal[0] - states[0], goal[1] - states[1]];
    assert!(out.control[0] * dir[0] + out.control[1] * dir[1] >= 0.0);
    assert!(out.selected.is_empty());
    Ok(())
}

fn plan_once(
    s: &Scenario,
    me: usize,
    states: &[f64],
) -> Result<TickOutput, Box<dyn std::error::Error>> {
    let mut lp = LocalPlanner::new(s, me)?;
    let controls = vec![0.0; s.n_robots() * 2];
    Ok(lp.plan(&plain_input(0, states, &controls))?)
}

#[test]
fn control_limits_reach_the_game() -> Result<(), Box<dyn std::error::Error>> {
    let free = scenario("cbf")?;
    let states = start_states(&free);
    // Robot 0's unconstrained first control is well above 0.2 m/s^2 in some axis.
    let u_free = plan_once(&free, 0, &states)?.control;
    assert!(u_free.iter().any(|u| u.abs() > 0.3), "{u_free:?}");
    let mut bounded = free.clone();
    bounded.limits = Some(scenario::LimitsConfig {
        control_min: Some(vec![-0.2; 2]),
        control_max: Some(vec![0.2; 2]),
        speed_max: None,
        game_speed_limit: true,
        min_separation: None,
        obstacle_clearance: None,
    });
    let out = plan_once(&bounded, 0, &states)?;
    assert!(
        out.status.source() != runlog::ControlSource::Fallback(runlog::FallbackCause::Rejected)
    );
    // The game's own control respects the bounds (to the augmented Lagrangian's
    // constraint tolerance), with no filter in between.
    assert_eq!(out.filter, FilterRecord::Off);
    for u in &out.control {
        assert!(u.abs() <= 0.2 + 1e-3, "{:?}", out.control);
    }
    Ok(())
}

#[test]
fn a_pair_that_cannot_stop_apart_brakes_and_says_so() -> Result<(), Box<dyn std::error::Error>> {
    let mut s = scenario("none")?;
    s.limits = Some(scenario::LimitsConfig {
        control_min: Some(vec![-3.0; 2]),
        control_max: Some(vec![3.0; 2]),
        speed_max: Some(1.5),
        game_speed_limit: true,
        min_separation: None,
        obstacle_clearance: None,
    });
    s.safety = Some(scenario::SafetyConfig {
        filter: scenario::FilterKind::Cbf,
        kappa: 10.0,
        ..scenario::SafetyConfig::default()
    });
    // Robot 0 rushes at robot 1, 0.4 m ahead, at 1.5 m/s: it needs 0.45 m to stop, so
    // the pair is outside the barrier's safe set and only the brake meets its row.
    let mut states = start_states(&s);
    states[4] = states[0] + 0.4;
    states[5] = states[1];
    states[2] = 1.5;
    let out = plan_once(&s, 0, &states)?;
    let FilterRecord::Modified { change } = out.filter else {
        panic!("expected a modified control, got {:?}", out.filter);
    };
    assert!(change > 0.0);
    // Full braking against the velocity; sideways only what the grid's other rows allow.
    assert!((out.control[0] + 3.0).abs() < 1e-6, "{:?}", out.control);
    assert!(out.control[1].abs() < 0.05, "{:?}", out.control);
    Ok(())
}

/// Robot 0's plan with robot `j` at its start with velocity `v` and last control `u`,
/// marked inert or not.
fn plan_with(
    s: &Scenario,
    j: usize,
    v: [f64; 2],
    u: [f64; 2],
    inert: bool,
) -> Result<TickOutput, Box<dyn std::error::Error>> {
    let mut states = start_states(s);
    states[j * 4 + 2..j * 4 + 4].copy_from_slice(&v);
    let mut controls = vec![0.0; s.n_robots() * 2];
    controls[j * 2..j * 2 + 2].copy_from_slice(&u);
    plan_masked(s, &states, &controls, j, inert)
}

/// Robot 0's first plan from `states` and `controls`, robot `j` marked inert or not.
fn plan_masked(
    s: &Scenario,
    states: &[f64],
    controls: &[f64],
    j: usize,
    inert: bool,
) -> Result<TickOutput, Box<dyn std::error::Error>> {
    let mut mask = vec![false; s.n_robots()];
    mask[j] = inert;
    Ok(LocalPlanner::new(s, 0)?.plan(&TickInput {
        tick: 0,
        states,
        last_controls: controls,
        prev_states: Some(states),
        plans: &no_plans,
        heard: None,
        inert: &mask,
    })?)
}

#[test]
fn a_goal_near_an_inert_robot_stays_in_reach() -> Result<(), Box<dyn std::error::Error>> {
    // Robot 0 at rest on its goal, robot j at rest 0.4 m from it: inside the repulsion
    // radius R = 0.6 m, outside the inert margin (no filter: collision radius + 0.1 m).
    let s = scenario("cbf")?;
    let mut states = start_states(&s);
    let goal = s.goal_state(0);
    // Robot j is the one starting on robot 0's goal (moved aside below).
    let j = (1..s.n_robots())
        .min_by(|&a, &b| {
            let d = |k: usize| (states[k * 4] - goal[0]).hypot(states[k * 4 + 1] - goal[1]);
            d(a).total_cmp(&d(b))
        })
        .ok_or("no robots")?;
    states[..2].copy_from_slice(&goal[..2]);
    states[j * 4] = goal[0] + 0.4;
    states[j * 4 + 1] = goal[1];
    states[j * 4 + 2..j * 4 + 4].fill(0.0);
    let controls = vec![0.0; s.n_robots() * 2];
    let live = plan_masked(&s, &states, &controls, j, false)?;
    let dead = plan_masked(&s, &states, &controls, j, true)?;
    let norm = |u: &[f64]| u[0].hypot(u[1]);
    // Live, robot j pushes robot 0 off its goal (away from j, along -x); inert, robot 0
    // stays where it is.
    assert!(live.control[0] < -0.1, "{:?}", live.control);
    assert!(
        norm(&dead.control) < 0.1 * norm(&live.control),
        "{:?}",
        dead.control
    );
    Ok(())
}

#[test]
fn an_inert_robot_is_planned_as_a_static_obstacle() -> Result<(), Box<dyn std::error::Error>> {
    let s = scenario("cbf")?;
    let states = start_states(&s);
    // Robot 0's nearest neighbour, rushing at robot 0 at 1 m/s.
    let j = (1..s.n_robots())
        .min_by(|&a, &b| {
            let d = |k: usize| (states[k * 4] - states[0]).hypot(states[k * 4 + 1] - states[1]);
            d(a).total_cmp(&d(b))
        })
        .ok_or("no robots")?;
    let (dx, dy) = (states[0] - states[j * 4], states[1] - states[j * 4 + 1]);
    let d = dx.hypot(dy);
    let v = [dx / d, dy / d];
    let moving = plan_with(&s, j, v, [0.5, 0.5], true)?;
    let resting = plan_with(&s, j, [0.0, 0.0], [0.0, 0.0], true)?;
    // Marked inert, its velocity and last control do not matter: it is at rest.
    assert!(moving.selected.iter().any(|&(id, _)| id as usize == j));
    assert_eq!(moving.control, resting.control);
    assert_eq!(moving.selected, resting.selected);
    assert_eq!(moving.iterations, resting.iterations);
    assert!(!moving.status.is_fallback(), "{:?}", moving.status);
    // Unmarked, the same robot is a player moving at robot 0 (and dodging it).
    let live = plan_with(&s, j, v, [0.5, 0.5], false)?;
    assert_ne!(live.control, moving.control);
    // An empty mask is "none inert", the ego's own mark is ignored.
    let mut lp = LocalPlanner::new(&s, 0)?;
    let controls = vec![0.0; s.n_robots() * 2];
    let mut own = vec![false; s.n_robots()];
    own[0] = true;
    let input = TickInput {
        tick: 0,
        states: &states,
        last_controls: &controls,
        prev_states: Some(&states),
        plans: &no_plans,
        heard: None,
        inert: &own,
    };
    let marked_self = lp.plan(&input)?;
    let none = LocalPlanner::new(&s, 0)?.plan(&TickInput {
        inert: &[],
        ..input
    })?;
    assert_eq!(marked_self.control, none.control);
    Ok(())
}

#[test]
fn rejects_bad_robot_id() -> Result<(), Box<dyn std::error::Error>> {
    let s = scenario("none")?;
    assert!(LocalPlanner::new(&s, 9).is_err());
    Ok(())
}
