//! The `[limits]`, `[safety]` and `[comms]` tables: defaults, what reaches the game, bad
//! values.

use super::*;

/// [`MINIMAL`] with a `[limits]` table of every field and the CBF filter on.
fn with_limits() -> String {
    format!(
        "{MINIMAL}[limits]\ncontrol_min = [-2.0, -2.0]\ncontrol_max = [2.0, 1.5]\nspeed_max = 1.2\nmin_separation = 0.3\n[safety]\nfilter = \"cbf\"\n"
    )
}

#[test]
fn limits_and_safety_reach_the_game_and_round_trip() -> Result<(), ScenarioError> {
    // Absent: the paper's unconstrained game.
    let plain = parse(MINIMAL)?;
    assert_eq!(plain.game_params().control_bounds, None);
    assert_eq!(plain.game_params().speed_limit, None);
    assert!(!plain.filter_on());
    let s = parse(&with_limits())?;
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
    Ok(())
}

#[test]
fn bad_limits_and_safety_values_name_the_field() {
    let with = with_limits();
    let bad = |from: &str, to: &str| with.replace(from, to);
    // (text replaced, its replacement, field named, part of the reason)
    for (from, to, field, reason) in [
        (
            "control_min = [-2.0, -2.0]",
            "control_min = [-2.0, nan]",
            "limits.control_min[1]",
            "finite",
        ),
        (
            "control_max = [2.0, 1.5]",
            "control_max = [2.0, -0.5]",
            "limits.control_max[1]",
            ">= 0",
        ),
        (
            "control_min = [-2.0, -2.0]",
            "control_min = [-2.0]",
            "limits.control_min",
            "needs 2 entries",
        ),
        (
            "control_max = [2.0, 1.5]\n",
            "",
            "limits.control_max",
            "together",
        ),
        (
            "speed_max = 1.2",
            "speed_max = -1.0",
            "limits.speed_max",
            "(0,",
        ),
        (
            "speed_max = 1.2",
            "speed_max = nan",
            "limits.speed_max",
            "finite",
        ),
        (
            "min_separation = 0.3",
            "min_separation = 0.7",
            "limits.min_separation",
            "repulsion radius",
        ),
        ("speed_max = 1.2\n", "", "safety.filter", "speed_max"),
    ] {
        assert_invalid(&bad(from, to), field, reason);
    }
    assert_invalid(
        &bad("control_max = [2.0, 1.5]", "control_max = [2.0, 0.0]\n")
            .replace("control_min = [-2.0, -2.0]", "control_min = [-2.0, 0.0]"),
        "limits.control_min[1]",
        "below limits.control_max[1]",
    );
    // (lines appended, field named, part of the reason)
    for (extra, field, reason) in [
        ("radius = 0.1\n", "safety.radius", "collision_radius"),
        ("kappa = inf\n", "safety.kappa", "finite"),
        // What the filter's guarantee needs (planner::filter docs).
        ("radius = 0.21\n", "safety.radius", "between ticks"),
        (
            "sensing_radius = 1.0\n",
            "safety.sensing_radius",
            "at least 1.598 m",
        ),
        ("kappa = 11.0\n", "safety.kappa", "at most 1"),
    ] {
        assert_invalid(&format!("{with}{extra}"), field, reason);
    }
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
    let quad = include_str!("../../../scenarios/grid3x3x3_safe.toml");
    parse(quad)?;
    assert_invalid(
        &quad.replace("sensing_radius = 2.0", "sensing_radius = 1.5"),
        "safety.sensing_radius",
        "braking path",
    );
    assert!(error_of(&with.replace("filter = \"cbf\"", "filter = \"magic\"")).contains("filter"));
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
    let global = format!("{MINIMAL}[comms]\n");
    // (text, field named, part of the reason)
    for (text, field, reason) in [
        (format!("{bc}drop = 1.5\n"), "comms.drop", "between 0 and 1"),
        (
            format!("{bc}drop = -0.1\n"),
            "comms.drop",
            "between 0 and 1",
        ),
        (format!("{bc}drop = nan\n"), "comms.drop", "between 0 and 1"),
        (
            format!("{bc}delay_ticks = 1001\n"),
            "comms.delay_ticks",
            "at most 1000",
        ),
        // Global mode with channel parameters would silently ignore them.
        (
            format!("{global}drop = 0.1\n"),
            "comms.drop",
            "no effect with mode = \"global\"",
        ),
        (
            format!("{global}mode = \"global\"\ndelay_ticks = 2\n"),
            "comms.delay_ticks",
            "no effect",
        ),
        (
            format!("{global}predict = true\n"),
            "comms.predict",
            "no effect",
        ),
    ] {
        assert_invalid(&text, field, reason);
    }
    // Unknown fields and modes are parse errors naming them.
    assert!(error_of(&format!("{bc}radius = 3.0\n")).contains("radius"));
    assert!(error_of(&format!("{MINIMAL}[comms]\nmode = \"gossip\"\n")).contains("gossip"));
    Ok(())
}
