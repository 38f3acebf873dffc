//! Resolution (seeded goals, idempotent), round trips, overrides, the goal test, the
//! solver table and the full game.

use super::*;

#[test]
fn resolution_is_seeded_and_idempotent() -> Result<(), ScenarioError> {
    let text = MINIMAL.replace("size = [2, 2]", "size = [3, 3]");
    let s = parse(&text)?;
    let a = s.clone().resolve();
    let b = s.clone().resolve();
    assert_eq!(a, b, "same seed, same goals");
    let mut other = s.clone();
    other.apply(&Overrides {
        seed: Some(12345),
        ..Overrides::default()
    })?;
    assert_ne!(
        a.robots,
        other.resolve().robots,
        "another seed permutes differently"
    );
    assert_eq!(a.clone().resolve(), a, "resolving twice changes nothing");
    // Jitter moves the starts (deterministically, within bounds) but not the goals.
    let mut jittered = s.clone();
    if let Some(g) = &mut jittered.grid {
        g.jitter = 0.05;
    }
    let j = jittered.clone().resolve();
    let (plain, moved) = (a.robots.clone(), j.robots.clone());
    let (plain, moved) = (
        plain.ok_or_else(|| ScenarioError::Serialize("robots".into()))?,
        moved.ok_or_else(|| ScenarioError::Serialize("robots".into()))?,
    );
    assert_eq!(plain.goal, moved.goal);
    assert_ne!(plain.start, moved.start);
    for (p, q) in plain.start.iter().zip(&moved.start) {
        assert!(p.iter().zip(q).all(|(a, b)| (a - b).abs() <= 0.05));
    }
    assert_eq!(jittered.resolve(), j);
    assert_invalid(
        &text.replace("spacing = 1.0", "spacing = 1.0\njitter = 0.3"),
        "grid.jitter",
        "quarter",
    );
    // Grid order: x fastest.
    assert_eq!(s.grid_positions()[1], vec![1.0, 0.0]);
    assert_eq!(s.grid_positions()[3], vec![0.0, 1.0]);
    Ok(())
}

#[test]
fn resolved_toml_round_trips() -> Result<(), ScenarioError> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    for file in ["grid3x3.toml", "grid5x5.toml", "grid3x3x3.toml"] {
        let s = Scenario::load(&dir.join(file))?.resolve();
        let text = s.to_toml()?;
        let back = Scenario::parse(&text, Path::new("resolved.toml"))?;
        assert_eq!(back, s, "{file}:\n{text}");
    }
    Ok(())
}

#[test]
fn overrides_are_validated() -> Result<(), ScenarioError> {
    let mut s = parse(MINIMAL)?;
    s.apply(&Overrides {
        method: Some(PlanMethod::Game(Method::NearestNeighbor)),
        players: Some(1),
        seed: Some(9),
        max_ticks: Some(5),
        deadline_ms: Some(100),
        log_plans: Some(false),
        paper: false,
    })?;
    assert!(!s.sim.log_plans && parse(MINIMAL)?.sim.log_plans);
    assert_eq!(s.planning.players, 1);
    assert_eq!(s.seed, 9);
    assert_eq!(s.sim.max_ticks, 5);
    assert_eq!(s.sim.deadline_ms, 100);
    match s.apply(&Overrides {
        players: Some(7),
        ..Overrides::default()
    }) {
        Err(ScenarioError::Invalid { file, field, .. }) => {
            assert_eq!(field, "planning.players");
            assert!(file.to_string_lossy().contains("command line"));
        }
        other => panic!("expected an invalid override, got {other:?}"),
    }
    Ok(())
}

#[test]
fn goal_test_uses_both_tolerances() -> Result<(), ScenarioError> {
    let s = parse(MINIMAL)?;
    let goal = [1.0, 1.0, 0.0, 0.0];
    assert!(s.at_goal(&[1.05, 1.0, 0.0, 0.05], &goal));
    assert!(!s.at_goal(&[1.2, 1.0, 0.0, 0.0], &goal));
    assert!(!s.at_goal(&[1.0, 1.0, 0.5, 0.0], &goal));
    Ok(())
}

#[test]
fn solver_table_is_the_planner_settings() -> Result<(), ScenarioError> {
    let s = parse(&format!(
        "{MINIMAL}\n[solver]\nmax_newton_iterations = 40\ndynamics_curvature = \"never\"\ntime_budget_ms = 5.0\n"
    ))?;
    let settings = s.solver_settings();
    assert_eq!(settings.max_newton_iterations, 40);
    assert_eq!(settings.dynamics_curvature, planner::Curvature::Never);
    assert_eq!(
        settings.time_budget,
        Some(std::time::Duration::from_millis(5))
    );
    // Everything left out is the planner's default.
    assert_eq!(settings.tolerance, Settings::default().tolerance);
    // Unknown solver fields are errors that name the field, and planner ranges are checked.
    let e = error_of(&format!("{MINIMAL}\n[solver]\nnewton_iterations = 4\n"));
    assert!(e.contains("newton_iterations"), "{e}");
    assert_invalid(
        &format!("{MINIMAL}\n[solver]\nline_search_beta = 2.0\n"),
        "solver.line_search_beta",
        "(0, 1)",
    );
    Ok(())
}

#[test]
fn the_full_game_is_recorded_as_p_equals_n_minus_1() -> Result<(), ScenarioError> {
    let mut s = parse(MINIMAL)?;
    s.apply(&Overrides {
        method: Some(PlanMethod::Game(Method::FullGame)),
        ..Default::default()
    })?;
    assert_eq!(s.planning.players, 2);
    let r = s.resolve();
    assert_eq!(r.planning.players, r.n_robots() - 1);
    assert_eq!(r.clone().resolve(), r);
    Ok(())
}

/// `--paper` turns a shipped safe scene into the paper's configuration: no `[limits]`, no
/// `[safety]`, everything else as in the file.
#[test]
fn the_paper_override_drops_limits_and_the_filter() -> Result<(), ScenarioError> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid5x5_safe.toml");
    let safe = Scenario::load(&path)?;
    assert!(safe.limits.is_some() && safe.safety.is_some());
    let mut paper = safe.clone();
    paper.apply(&Overrides {
        paper: true,
        ..Overrides::default()
    })?;
    assert!(paper.limits.is_none() && paper.safety.is_none());
    assert_eq!(paper.cost, safe.cost);
    assert_eq!(paper.planning, safe.planning);
    assert_eq!(paper.grid, safe.grid);
    Ok(())
}
