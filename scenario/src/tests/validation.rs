//! Validation: every field error names the file, the field and the reason; the
//! documented bad-input classes and the physical ranges.

use super::*;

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
    for budget in ["1e300", "1e-300", "0.0009"] {
        let msg = error_of(&format!("{MINIMAL}\n[solver]\ntime_budget_ms = {budget}\n"));
        assert!(
            msg.contains("test.toml") && msg.contains("time_budget_ms") && msg.contains("3600000"),
            "{budget}: {msg}"
        );
    }
    // The smallest budget survives the round trip through the resolved scenario the agents
    // read (a budget that rounded to zero was refused by every agent after the spawn).
    let tiny = parse(&format!("{MINIMAL}\n[solver]\ntime_budget_ms = 0.001\n")).expect("1 us");
    let text = tiny.to_toml().expect("to_toml");
    assert_eq!(parse(&text).expect("the resolved text"), tiny);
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
