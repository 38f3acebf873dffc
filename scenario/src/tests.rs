//! Unit tests of parsing, validation and resolution.

use super::*;

const MINIMAL: &str = r#"
name = "mini"
[grid]
size = [2, 2]
spacing = 1.0
[dynamics]
model = "double_integrator"
dt = 0.1
[cost]
q = [1.0, 1.0, 0.1, 0.1]
qf = [10.0, 10.0, 1.0, 1.0]
r = [0.1, 0.1]
mu = 30.0
radius = 0.6
"#;

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::parse(text, Path::new("test.toml"))
}

/// The error message of parsing `text`, which must fail.
fn error_of(text: &str) -> String {
    match parse(text) {
        Ok(s) => panic!("expected an error, parsed {s:?}"),
        Err(e) => e.to_string(),
    }
}

fn assert_invalid(text: &str, field: &str, reason_part: &str) {
    match parse(text) {
        Err(ScenarioError::Invalid {
            file,
            field: f,
            reason,
        }) => {
            assert_eq!(file, Path::new("test.toml"));
            assert_eq!(f, field, "reason: {reason}");
            assert!(
                reason.contains(reason_part),
                "reason {reason:?} lacks {reason_part:?}"
            );
        }
        other => panic!("expected Invalid({field}), got {other:?}"),
    }
}

#[test]
fn minimal_scenario_gets_documented_defaults() -> Result<(), ScenarioError> {
    let s = parse(MINIMAL)?;
    assert_eq!(s.seed, 0);
    assert_eq!(s.dynamics.substeps, 1);
    assert_eq!(
        s.planning.method,
        PlanMethod::Game(Method::ControlBarrierFunction)
    );
    assert_eq!(s.planning.players, 2);
    assert_eq!(s.planning.horizon, 20);
    assert_eq!(s.planning.kappa, 5.0);
    assert_eq!(s.planning.comm_radius, None);
    assert_eq!(s.sim, SimConfig::default());
    assert_eq!(s.sim.deadline_ms, 10_000);
    assert_eq!(s.solver_settings(), Settings::default());
    assert_eq!(s.n_robots(), 4);
    Ok(())
}

#[test]
fn shipped_scenarios_are_valid() -> Result<(), ScenarioError> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    for (file, robots, model) in [
        ("grid3x3.toml", 9, ModelKind::DoubleIntegrator),
        ("grid5x5.toml", 25, ModelKind::DoubleIntegrator),
        ("grid3x3x3.toml", 27, ModelKind::Quadrotor),
        ("grid3x3x3_safe.toml", 27, ModelKind::Quadrotor),
        ("grid16x16.toml", 256, ModelKind::DoubleIntegrator),
    ] {
        let s = Scenario::load(&dir.join(file))?;
        assert_eq!(s.n_robots(), robots, "{file}");
        assert_eq!(s.dynamics.model, model, "{file}");
        // Resolving gives a permutation of the grid positions.
        let r = s.clone().resolve();
        let robots_section = r
            .robots
            .clone()
            .ok_or_else(|| ScenarioError::Serialize("no robots".into()))?;
        let mut starts = s.grid_positions();
        let mut goals = robots_section.goal.clone();
        let key = |p: &Vec<f64>| {
            p.iter()
                .map(|v| (v * 1000.0).round() as i64)
                .collect::<Vec<_>>()
        };
        starts.sort_by_key(key);
        goals.sort_by_key(key);
        assert_eq!(
            starts, goals,
            "{file}: goals must be a permutation of the starts"
        );
    }
    Ok(())
}

/// No robot-count cap of the old fixed-size wire format (128): a run's payloads are sized
/// for its N.
#[test]
fn more_than_128_robots_are_accepted() -> Result<(), ScenarioError> {
    for (size, n) in [("[13, 10]", 130), ("[16, 16]", 256), ("[100, 100]", 10_000)] {
        let s = parse(&MINIMAL.replace("size = [2, 2]", &format!("size = {size}")))?;
        assert_eq!(s.n_robots(), n);
        assert_eq!(s.resolve().robots.map(|r| r.start.len()), Some(n));
    }
    Ok(())
}

#[test]
fn unknown_fields_are_rejected() {
    let msg = error_of(&format!("{MINIMAL}\nbogus = 1\n"));
    assert!(msg.contains("test.toml") && msg.contains("bogus"), "{msg}");
    let msg = error_of(&MINIMAL.replace("spacing = 1.0", "spacing = 1.0\nspcing = 2.0"));
    assert!(msg.contains("spcing"), "{msg}");
    let msg = error_of(&format!("{MINIMAL}\n[sim]\nmax_tick = 3\n"));
    assert!(msg.contains("max_tick"), "{msg}");
}

#[test]
fn syntax_and_type_errors_name_the_file() {
    let msg = error_of("name = ");
    assert!(msg.contains("cannot parse scenario test.toml"), "{msg}");
    let msg = error_of(&MINIMAL.replace("dt = 0.1", "dt = \"fast\""));
    assert!(msg.contains("test.toml") && msg.contains("dt"), "{msg}");
}

#[test]
fn unknown_method_is_rejected_with_the_valid_names() {
    let msg = error_of(&format!("{MINIMAL}\n[planning]\nmethod = \"magic\"\n"));
    assert!(
        msg.contains("magic") && msg.contains("cbf") && msg.contains("none"),
        "{msg}"
    );
}

#[test]
fn methods_parse_including_none() -> Result<(), ScenarioError> {
    for (name, want) in [
        ("none", PlanMethod::None),
        ("nn", PlanMethod::Game(Method::NearestNeighbor)),
        ("full", PlanMethod::Game(Method::FullGame)),
        ("bf", PlanMethod::Game(Method::BarrierFunction)),
    ] {
        let s = parse(&format!("{MINIMAL}\n[planning]\nmethod = \"{name}\"\n"))?;
        assert_eq!(s.planning.method, want);
        assert_eq!(want.name(), name);
    }
    Ok(())
}

#[test]
fn field_errors_name_field_and_reason() {
    assert_invalid(
        &MINIMAL.replace("dt = 0.1", "dt = -0.1"),
        "dynamics.dt",
        "> 0",
    );
    assert_invalid(
        &MINIMAL.replace("size = [2, 2]", "size = [2, 2, 2]"),
        "grid.size",
        "needs 2 entries",
    );
    assert_invalid(
        &MINIMAL.replace("size = [2, 2]", "size = [1, 1]"),
        "grid.size",
        "number of robots",
    );
    assert_invalid(
        &MINIMAL.replace("size = [2, 2]", "size = [8192, 8192]"),
        "grid.size",
        "2..=16777216",
    );
    assert_invalid(
        &MINIMAL.replace("q = [1.0, 1.0, 0.1, 0.1]", "q = [1.0, 1.0]"),
        "cost.q",
        "needs 4 entries",
    );
    assert_invalid(
        &MINIMAL.replace("r = [0.1, 0.1]", "r = [0.1, 0.0]"),
        "cost.r[1]",
        "> 0",
    );
    assert_invalid(
        &MINIMAL.replace("mu = 30.0", "mu = -1.0"),
        "cost.mu",
        ">= 0",
    );
    assert_invalid(
        &MINIMAL.replace("radius = 0.6", "radius = 0.0"),
        "cost.radius",
        "> 0",
    );
    assert_invalid(
        &format!("{MINIMAL}\n[planning]\nplayers = 4\n"),
        "planning.players",
        "at least 5 robots",
    );
    assert_invalid(
        &format!("{MINIMAL}\n[planning]\nhorizon = 41\n"),
        "planning.horizon",
        "1..=40",
    );
    assert_invalid(
        &format!("{MINIMAL}\n[planning]\ncomm_radius = 0.0\n"),
        "planning.comm_radius",
        "> 0",
    );
    assert_invalid(
        &format!("{MINIMAL}\n[sim]\ncollision_radius = 0.6\n"),
        "sim.collision_radius",
        "below the repulsion radius",
    );
    assert_invalid(
        &format!("{MINIMAL}\n[sim]\nmax_ticks = 0\n"),
        "sim.max_ticks",
        ">= 1",
    );
    assert_invalid(
        &format!("{MINIMAL}\n[sim]\ndeadline_ms = 0\n"),
        "sim.deadline_ms",
        ">= 1",
    );
    assert_invalid(
        &format!("{MINIMAL}\n[solver]\nmax_newton_iterations = 0\n"),
        "solver.max_newton_iterations",
        ">= 1",
    );
    assert_invalid(
        &MINIMAL.replace("name = \"mini\"", "name = \"a b\""),
        "name",
        "characters",
    );
    assert_invalid(
        &MINIMAL.replace("model = \"double_integrator\"", "model = \"quadrotor\""),
        "grid.size",
        "needs 3 entries",
    );
}

#[test]
fn explicit_robots_are_checked() -> Result<(), ScenarioError> {
    let base = MINIMAL.replace("[grid]\nsize = [2, 2]\nspacing = 1.0\n", "");
    let ok = format!(
        "{base}\n[robots]\nstart = [[0.0, 0.0], [2.0, 0.0]]\ngoal = [[2.0, 0.0], [0.0, 0.0]]\n"
    );
    let mut s = parse(&format!("{ok}\n[planning]\nplayers = 1\n"))?;
    assert_eq!(s.n_robots(), 2);
    s = s.resolve();
    assert_eq!(s.goal_state(0), vec![2.0, 0.0, 0.0, 0.0]);
    assert_eq!(s.start_state(1), vec![2.0, 0.0, 0.0, 0.0]);

    let bad = format!(
        "{base}\n[planning]\nplayers = 1\n[robots]\nstart = [[0.0, 0.0], [2.0, 0.0]]\ngoal = [[2.0, 0.0]]\n"
    );
    assert_invalid(&bad, "robots.goal", "one entry per robot");
    let bad = format!(
        "{base}\n[planning]\nplayers = 1\n[robots]\nstart = [[0.0, 0.0], [2.0]]\ngoal = [[2.0, 0.0], [0.0, 0.0]]\n"
    );
    assert_invalid(&bad, "robots.start[1]", "2 finite coordinates");
    assert_invalid(&base, "grid", "[grid] or a [robots]");
    Ok(())
}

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
    })?;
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

/// One case per class of bad input listed in `docs/errors.md`: each is an error that names
/// the file and the field (or the parser's line and column).
#[test]
fn every_documented_bad_input_class_is_rejected() {
    // Not TOML at all / broken syntax: the parser's position.
    let msg = error_of("this is not toml");
    assert!(msg.contains("test.toml") && msg.contains("line 1"), "{msg}");
    let msg = error_of(&MINIMAL.replace("[cost]", "[cost"));
    assert!(msg.contains("test.toml") && msg.contains("line"), "{msg}");
    // Unknown field.
    let msg = error_of(&MINIMAL.replace("mu = 30.0", "mu = 30.0\nmuu = 1.0"));
    assert!(msg.contains("unknown field `muu`"), "{msg}");
    // Missing field.
    let msg = error_of(&MINIMAL.replace("dt = 0.1\n", ""));
    assert!(msg.contains("missing field `dt`"), "{msg}");
    // Wrong type.
    let msg = error_of(&MINIMAL.replace("spacing = 1.0", "spacing = \"wide\""));
    assert!(msg.contains("test.toml") && msg.contains("line"), "{msg}");
    let msg = error_of(&format!("{MINIMAL}\n[planning]\nhorizon = -3\n"));
    assert!(
        msg.contains("test.toml") && msg.contains("horizon"),
        "{msg}"
    );
    // dt <= 0, NaN, infinite.
    for dt in ["0.0", "-0.1", "nan", "inf"] {
        assert_invalid(
            &MINIMAL.replace("dt = 0.1", &format!("dt = {dt}")),
            "dynamics.dt",
            "> 0",
        );
    }
    // Horizon 0.
    assert_invalid(
        &format!("{MINIMAL}\n[planning]\nhorizon = 0\n"),
        "planning.horizon",
        "1..=40",
    );
    // p >= N and p < 1.
    assert_invalid(
        &format!("{MINIMAL}\n[planning]\nplayers = 4\n"),
        "planning.players",
        "at least 5 robots",
    );
    assert_invalid(
        &format!("{MINIMAL}\n[planning]\nplayers = 0\n"),
        "planning.players",
        ">= 1",
    );
    // Unknown selection method.
    let msg = error_of(&format!("{MINIMAL}\n[planning]\nmethod = \"closest\"\n"));
    assert!(msg.contains("closest") && msg.contains("line"), "{msg}");
    // Negative weights.
    assert_invalid(
        &MINIMAL.replace("q = [1.0, 1.0, 0.1, 0.1]", "q = [1.0, -1.0, 0.1, 0.1]"),
        "cost.q[1]",
        ">= 0",
    );
    assert_invalid(
        &MINIMAL.replace(
            "qf = [10.0, 10.0, 1.0, 1.0]",
            "qf = [10.0, 10.0, 1.0, -1.0]",
        ),
        "cost.qf[3]",
        ">= 0",
    );
    assert_invalid(
        &MINIMAL.replace("r = [0.1, 0.1]", "r = [-0.1, 0.1]"),
        "cost.r[0]",
        "> 0",
    );
    // Radius <= 0.
    assert_invalid(
        &MINIMAL.replace("radius = 0.6", "radius = -0.6"),
        "cost.radius",
        "> 0",
    );
    // Grid of zero robots.
    assert_invalid(
        &MINIMAL.replace("size = [2, 2]", "size = [0, 2]"),
        "grid.size",
        ">= 1",
    );
    assert_invalid(
        &MINIMAL.replace("size = [2, 2]", "size = []"),
        "grid.size",
        "needs 2 entries",
    );
    // Goals (or starts) outside the grid.
    let robots = "\n[robots]\nstart = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]\n";
    let ok = format!("{MINIMAL}{robots}goal = [[1.0, 1.0], [0.0, 1.0], [1.0, 0.0], [0.0, 0.0]]\n");
    assert!(parse(&ok).is_ok());
    assert_invalid(
        &format!("{MINIMAL}{robots}goal = [[1.0, 1.0], [0.0, 1.0], [1.0, 0.0], [5.0, 0.0]]\n"),
        "robots.goal[3]",
        "outside the grid",
    );
    // Duplicate positions (and positions closer than the collision radius).
    assert_invalid(
        &format!("{MINIMAL}{robots}goal = [[1.0, 1.0], [0.0, 1.0], [1.0, 1.0], [0.0, 0.0]]\n"),
        "robots.goal[2]",
        "duplicate position",
    );
    let close = MINIMAL.replace("[grid]\nsize = [2, 2]\nspacing = 1.0\n", "");
    assert_invalid(
        &format!(
            "{close}\n[robots]\nstart = [[0.0, 0.0], [0.1, 0.0], [3.0, 0.0], [4.0, 0.0]]\ngoal = [[4.0, 0.0], [3.0, 0.0], [0.0, 0.0], [1.0, 0.0]]\n"
        ),
        "robots.start[1]",
        "closer than sim.collision_radius",
    );
    assert_invalid(
        &MINIMAL.replace("spacing = 1.0", "spacing = 0.1"),
        "grid.spacing",
        "collision_radius",
    );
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

#[test]
fn limits_and_safety_reach_the_game_and_bad_values_name_the_field() -> Result<(), ScenarioError> {
    // Absent: the paper's unconstrained game.
    let plain = parse(MINIMAL)?;
    assert_eq!(plain.game_params().control_bounds, None);
    assert_eq!(plain.game_params().speed_limit, None);
    assert!(!plain.filter_on());
    let with = format!(
        "{MINIMAL}[limits]\ncontrol_min = [-2.0, -2.0]\ncontrol_max = [2.0, 1.5]\nspeed_max = 1.2\nmin_separation = 0.3\n[safety]\nfilter = \"cbf\"\n"
    );
    let s = parse(&with)?;
    let g = s.game_params();
    assert_eq!(g.control_bounds, Some((vec![-2.0, -2.0], vec![2.0, 1.5])));
    assert_eq!(g.speed_limit, Some(1.2));
    assert_eq!(g.min_separation, Some(0.3));
    assert!(s.filter_on());
    assert_eq!(s.safety_config().radius, 0.25);
    // Round trip through the resolved file the agents read.
    let back = Scenario::parse(&s.clone().resolve().to_toml()?, Path::new("r.toml"))?;
    assert_eq!(back.limits, s.limits);
    assert_eq!(back.safety, s.safety);

    let bad = |from: &str, to: &str| with.replace(from, to);
    assert_invalid(
        &bad("control_min = [-2.0, -2.0]", "control_min = [-2.0, nan]"),
        "limits.control_min[1]",
        "finite",
    );
    assert_invalid(
        &bad("control_max = [2.0, 1.5]", "control_max = [2.0, -0.5]"),
        "limits.control_max[1]",
        ">= 0",
    );
    assert_invalid(
        &bad("control_min = [-2.0, -2.0]", "control_min = [-2.0]"),
        "limits.control_min",
        "needs 2 entries",
    );
    assert_invalid(
        &bad("control_max = [2.0, 1.5]", "control_max = [2.0, 0.0]\n")
            .replace("control_min = [-2.0, -2.0]", "control_min = [-2.0, 0.0]"),
        "limits.control_min[1]",
        "below limits.control_max[1]",
    );
    assert_invalid(
        &bad("control_max = [2.0, 1.5]\n", ""),
        "limits.control_max",
        "together",
    );
    assert_invalid(
        &bad("speed_max = 1.2", "speed_max = -1.0"),
        "limits.speed_max",
        "(0,",
    );
    assert_invalid(
        &bad("speed_max = 1.2", "speed_max = nan"),
        "limits.speed_max",
        "finite",
    );
    assert_invalid(
        &bad("min_separation = 0.3", "min_separation = 0.7"),
        "limits.min_separation",
        "repulsion radius",
    );
    assert_invalid(
        &format!("{with}radius = 0.1\n"),
        "safety.radius",
        "collision_radius",
    );
    assert_invalid(&format!("{with}kappa = inf\n"), "safety.kappa", "finite");
    // What the filter's guarantee needs (planner::filter docs).
    assert_invalid(
        &format!("{with}radius = 0.21\n"),
        "safety.radius",
        "between ticks",
    );
    assert_invalid(
        &format!("{with}sensing_radius = 1.0\n"),
        "safety.sensing_radius",
        "at least 1.598 m",
    );
    assert_invalid(
        &format!("{with}kappa = 11.0\n"),
        "safety.kappa",
        "at most 1",
    );
    assert_invalid(&bad("speed_max = 1.2\n", ""), "safety.filter", "speed_max");
    Ok(())
}

#[test]
fn the_filter_is_refused_where_it_has_no_guarantee() -> Result<(), ScenarioError> {
    let with = format!(
        "{MINIMAL}[limits]\ncontrol_min = [-3.0, -3.0]\ncontrol_max = [3.0, 3.0]\nspeed_max = 1.5\n[safety]\nfilter = \"cbf\"\n"
    );
    parse(&with)?;
    // Starts closer than the radius: the barrier does not hold at tick 0.
    assert_invalid(
        &format!("{with}radius = 1.5\nsensing_radius = 10.0\n"),
        "safety.radius",
        "start",
    );
    // The quadrotor's filter: shipped on; a sensing radius below radius + 2 reach is refused.
    let quad = include_str!("../../scenarios/grid3x3x3_safe.toml");
    parse(quad)?;
    assert_invalid(
        &quad.replace("sensing_radius = 2.0", "sensing_radius = 1.5"),
        "safety.sensing_radius",
        "braking path",
    );
    assert!(error_of(&with.replace("filter = \"cbf\"", "filter = \"magic\"")).contains("filter"));
    Ok(())
}

/// Issue 11: every numeric field has a physical range, and counts are derived with checked
/// arithmetic (a grid whose size product wraps around, or `p` near `usize::MAX`, is refused).
#[test]
fn out_of_range_values_and_wrapping_counts_are_rejected() {
    let planning = |extra: &str| format!("{MINIMAL}\n[planning]\n{extra}\n");
    let sim = |extra: &str| format!("{MINIMAL}\n[sim]\n{extra}\n");
    let cases: Vec<(String, &str, &str)> = vec![
        (
            MINIMAL.replace("dt = 0.1", "dt = 1e300"),
            "dynamics.dt",
            "at most 10 s",
        ),
        (
            MINIMAL.replace("dt = 0.1", "dt = 11.0"),
            "dynamics.dt",
            "at most 10 s",
        ),
        (
            MINIMAL.replace("dt = 0.1", "dt = 1e-300"),
            "dynamics.dt",
            "at least",
        ),
        (
            MINIMAL.replace("dt = 0.1", "dt = 0.001\nsubsteps = 1000"),
            "dynamics.dt",
            "dt / substeps",
        ),
        (
            MINIMAL.replace("spacing = 1.0", "spacing = 1e308"),
            "grid.spacing",
            "at most 1000 m",
        ),
        (
            MINIMAL.replace("size = [2, 2]", "size = [4611686018427387905, 4]"),
            "grid.size",
            "<= 16777216",
        ),
        (
            MINIMAL.replace("size = [2, 2]", "size = [8192, 8192]"),
            "grid.size",
            "2..=16777216, got 67108864",
        ),
        (
            MINIMAL.replace("spacing = 1.0", "spacing = 1.0\norigin = [9999.5, 0.0]"),
            "grid.origin",
            "within +-10000 m",
        ),
        (
            MINIMAL.replace("q = [1.0, 1.0, 0.1, 0.1]", "q = [1.0, 1e7, 0.1, 0.1]"),
            "cost.q[1]",
            "at most 1000000",
        ),
        (
            MINIMAL.replace("r = [0.1, 0.1]", "r = [0.1, 1e300]"),
            "cost.r[1]",
            "at most",
        ),
        (
            MINIMAL.replace("mu = 30.0", "mu = 1e12"),
            "cost.mu",
            "at most",
        ),
        (
            MINIMAL.replace("radius = 0.6", "radius = 1e300"),
            "cost.radius",
            "at most 10000 m",
        ),
        (
            planning("players = 18446744073709551615"),
            "planning.players",
            "at least 18446744073709551615 robots",
        ),
        (planning("kappa = 1e300"), "planning.kappa", "at most"),
        (
            planning("comm_radius = 1e300"),
            "planning.comm_radius",
            "at most",
        ),
        (
            sim("max_ticks = 18446744073709551615"),
            "sim.max_ticks",
            "at most 10000000",
        ),
        (
            sim("deadline_ms = 18446744073709551615"),
            "sim.deadline_ms",
            "at most 3600000",
        ),
        (
            sim("goal_tolerance = 1e300"),
            "sim.goal_tolerance",
            "at most",
        ),
        (sim("speed_tolerance = inf"), "sim.speed_tolerance", "> 0"),
        (
            format!("{MINIMAL}\n[solver]\nregularization_max = inf\n"),
            "solver.regularization_max",
            "> 0",
        ),
        (
            format!("{MINIMAL}\n[solver]\npenalty_max = 1e300\n"),
            "solver.penalty_max",
            "at most",
        ),
        (
            format!("{MINIMAL}\n[solver]\ntolerance = 1e300\n"),
            "solver.tolerance",
            "at most",
        ),
    ];
    for (text, field, reason) in &cases {
        assert_invalid(text, field, reason);
    }
    // Explicit positions far away.
    let far = MINIMAL.replace("[grid]\nsize = [2, 2]\nspacing = 1.0\n", "");
    assert_invalid(
        &format!(
            "{far}\n[robots]\nstart = [[0.0, 0.0], [1e300, 0.0], [3.0, 0.0], [4.0, 0.0]]\ngoal = [[4.0, 0.0], [3.0, 0.0], [0.0, 0.0], [1.0, 0.0]]\n"
        ),
        "robots.start[1]",
        "within +-10000 m",
    );
    // The solver's budget is bounded by the planner's own deserializer (a parse error that
    // names the file and the line).
    let msg = error_of(&format!("{MINIMAL}\n[solver]\ntime_budget_ms = 1e300\n"));
    assert!(
        msg.contains("test.toml") && msg.contains("time_budget_ms") && msg.contains("3600000"),
        "{msg}"
    );
    // The largest values inside the ranges are accepted.
    let edge = MINIMAL
        .replace("dt = 0.1", "dt = 10.0")
        .replace("mu = 30.0", "mu = 1e6");
    assert!(
        parse(&format!(
            "{edge}\n[sim]\nmax_ticks = 10000000\ndeadline_ms = 3600000\n"
        ))
        .is_ok()
    );
}

#[test]
fn overrides_with_huge_counts_are_rejected() -> Result<(), ScenarioError> {
    let mut s = parse(MINIMAL)?;
    let e = s
        .apply(&Overrides {
            players: Some(usize::MAX),
            ..Overrides::default()
        })
        .map(|_| ())
        .map_err(|e| e.to_string());
    let msg = e.err().unwrap_or_default();
    assert!(
        msg.contains("<command line overrides>") && msg.contains("planning.players"),
        "{msg}"
    );
    let mut s = parse(MINIMAL)?;
    assert!(
        s.apply(&Overrides {
            max_ticks: Some(u64::MAX),
            ..Overrides::default()
        })
        .is_err()
    );
    assert_eq!(grid_count(&[4_611_686_018_427_387_905, 4]), usize::MAX);
    assert_eq!(grid_count(&[3, 3, 3]), 27);
    Ok(())
}

/// A unique scratch directory below the system temp directory.
fn scratch(name: &str) -> std::io::Result<PathBuf> {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let dir = std::env::temp_dir().join(format!(
        "scenario-test-{name}-{}-{nanos}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

/// Issue 11: a scenario must be a regular file below 1 MiB; a FIFO, `/dev/urandom`,
/// `/dev/zero` and a directory are refused at once (the FIFO without a writer: opening it
/// must not block), and a file above the limit is never read to its end.
#[test]
fn only_regular_files_below_the_size_limit_are_read() -> std::io::Result<()> {
    let dir = scratch("files")?;
    let fifo = dir.join("fifo.toml");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status()?;
    assert!(made.success(), "mkfifo failed");
    let big = dir.join("big.toml");
    std::fs::write(&big, vec![b'#'; (MAX_SCENARIO_BYTES + 1) as usize])?;
    let cases: [(&Path, &str); 5] = [
        (&fifo, "a FIFO"),
        (Path::new("/dev/urandom"), "a character device"),
        (Path::new("/dev/zero"), "a character device"),
        (&dir, "a directory"),
        (&big, "at most 1048576 bytes"),
    ];
    for (path, want) in cases {
        let start = std::time::Instant::now();
        let msg = match Scenario::load(path) {
            Ok(_) => panic!("{} was accepted", path.display()),
            Err(e) => e.to_string(),
        };
        assert!(
            msg.contains(&path.display().to_string()) && msg.contains(want),
            "{}: {msg}",
            path.display()
        );
        assert!(
            start.elapsed() < std::time::Duration::from_secs(2),
            "{} took {:?}",
            path.display(),
            start.elapsed()
        );
    }
    // Exactly at the limit: read (and then a parse error, not a size error).
    let edge = dir.join("edge.toml");
    let mut text = MINIMAL.as_bytes().to_vec();
    text.resize(MAX_SCENARIO_BYTES as usize, b' ');
    std::fs::write(&edge, &text)?;
    assert!(Scenario::load(&edge).is_ok());
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn comms_defaults_round_trip_and_bad_values_name_the_field() -> Result<(), ScenarioError> {
    // Absent: global, and not written back (resolved files of old scenarios are unchanged).
    let s = parse(MINIMAL)?;
    assert_eq!(s.comms, None);
    assert_eq!(s.comms_config(), CommsConfig::default());
    assert_eq!(s.comms_config().mode, CommsMode::Global);
    assert!(!s.clone().resolve().to_toml()?.contains("comms"));
    // A partial section takes the defaults for the rest.
    let b = parse(&format!(
        "{MINIMAL}[comms]\nmode = \"broadcast\"\ndrop = 0.3\n"
    ))?;
    let c = b.comms_config();
    assert_eq!(
        (c.mode, c.delay_ticks, c.drop),
        (CommsMode::Broadcast, 0, 0.3)
    );
    assert!(!c.predict);
    let back = Scenario::parse(&b.clone().resolve().to_toml()?, Path::new("back.toml"))?;
    assert_eq!(back.comms, b.comms);
    parse(&format!(
        "{MINIMAL}[comms]\nmode = \"broadcast\"\ndrop = 1.0\ndelay_ticks = 3\n"
    ))?;

    let bc = format!("{MINIMAL}[comms]\nmode = \"broadcast\"\n");
    assert_invalid(
        &format!("{bc}drop = 1.5\n"),
        "comms.drop",
        "between 0 and 1",
    );
    assert_invalid(
        &format!("{bc}drop = -0.1\n"),
        "comms.drop",
        "between 0 and 1",
    );
    assert_invalid(
        &format!("{bc}drop = nan\n"),
        "comms.drop",
        "between 0 and 1",
    );
    assert_invalid(
        &format!("{bc}delay_ticks = 1001\n"),
        "comms.delay_ticks",
        "at most 1000",
    );
    // Global mode with channel parameters would silently ignore them.
    assert_invalid(
        &format!("{MINIMAL}[comms]\ndrop = 0.1\n"),
        "comms.drop",
        "no effect with mode = \"global\"",
    );
    assert_invalid(
        &format!("{MINIMAL}[comms]\nmode = \"global\"\ndelay_ticks = 2\n"),
        "comms.delay_ticks",
        "no effect",
    );
    assert_invalid(
        &format!("{MINIMAL}[comms]\npredict = true\n"),
        "comms.predict",
        "no effect",
    );
    // Unknown fields and modes are parse errors naming them.
    assert!(error_of(&format!("{bc}radius = 3.0\n")).contains("radius"));
    assert!(error_of(&format!("{MINIMAL}[comms]\nmode = \"gossip\"\n")).contains("gossip"));
    Ok(())
}
