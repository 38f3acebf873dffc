//! `[[obstacles]]`: parsing, the round trip through the resolved TOML, and validation (the
//! obstacle index and field in every error).

#![allow(clippy::unwrap_used)] // a failed unwrap is the test failure

use super::*;

/// MINIMAL (a 2x2 grid from the origin, spacing 1) with `extra` appended.
fn with(extra: &str) -> String {
    format!("{MINIMAL}{extra}")
}

const PILLAR: &str = r#"
[[obstacles]]
kind = "disc"
center = [0.5, 0.5]
radius = 0.3
[[obstacles]]
kind = "wall"
from = [-1.0, -1.0]
to = [2.0, -1.0]
thickness = 0.2
[[obstacles]]
kind = "box"
min = [1.5, 0.0]
max = [2.5, 1.0]
"#;

#[test]
fn obstacles_parse_and_survive_resolution() {
    let s = parse(&with(PILLAR)).unwrap();
    assert_eq!(s.obstacles.len(), 3);
    assert_eq!(s.obstacles[1].kind(), "wall");
    let params = s.game_params();
    assert_eq!(params.obstacles.list, s.obstacles);
    // The documented defaults: mu_o = mu, R_o = R / 2, no hard clearance.
    assert_eq!(params.obstacles.mu, 30.0);
    assert_eq!(params.obstacles.radius, 0.3);
    assert_eq!(params.obstacles.clearance, None);
    let resolved = s.clone().resolve();
    let text = resolved.to_toml().unwrap();
    assert_eq!(parse(&text).unwrap(), resolved);
}

#[test]
fn a_scenario_without_obstacles_writes_no_obstacle_field() {
    let text = parse(MINIMAL).unwrap().resolve().to_toml().unwrap();
    assert!(!text.contains("obstacle"), "{text}");
}

#[test]
fn unknown_obstacle_fields_and_kinds_are_refused() {
    let e = error_of(&with(
        "[[obstacles]]\nkind = \"disc\"\ncenter = [5.0, 5.0]\nradius = 0.3\nheight = 1.0\n",
    ));
    assert!(e.contains("height"), "{e}");
    let e = error_of(&with(
        "[[obstacles]]\nkind = \"cone\"\ncenter = [5.0, 5.0]\nradius = 0.3\n",
    ));
    assert!(e.contains("cone"), "{e}");
}

#[test]
fn obstacle_errors_name_the_obstacle_and_the_field() {
    let disc = |body: &str| with(&format!("[[obstacles]]\nkind = \"disc\"\n{body}\n"));
    assert_invalid(
        &disc("center = [5.0, 5.0]\nradius = -0.3"),
        "obstacles[0].radius",
        "> 0",
    );
    assert_invalid(
        &disc("center = [5.0, 5.0]\nradius = nan"),
        "obstacles[0].radius",
        "finite",
    );
    assert_invalid(
        &disc("center = [5.0, 5.0, 1.0]\nradius = 0.3"),
        "obstacles[0].center",
        "2 coordinates",
    );
    assert_invalid(
        &disc("center = [5.0, inf]\nradius = 0.3"),
        "obstacles[0].center[1]",
        "finite",
    );
    assert_invalid(
        &with(&format!(
            "{PILLAR}[[obstacles]]\nkind = \"box\"\nmin = [3.0, 3.0]\nmax = [4.0, 3.0]\n"
        )),
        "obstacles[3].max[1]",
        "above min[1]",
    );
    assert_invalid(
        &with(
            "[[obstacles]]\nkind = \"wall\"\nfrom = [0.0, 5.0]\nto = [1.0, 5.0]\nthickness = 0.0\n",
        ),
        "obstacles[0].thickness",
        "> 0",
    );
    assert_invalid(
        &with("[[obstacles]]\nkind = \"sphere\"\ncenter = [5.0, 5.0, 1.0]\nradius = 0.3\n"),
        "obstacles[0].kind",
        "use a disc",
    );
    assert_invalid(
        &MINIMAL.replace("radius = 0.6\n", "radius = 0.6\nobstacle_radius = 0.0\n"),
        "cost.obstacle_radius",
        "> 0",
    );
}

#[test]
fn starts_and_goals_must_be_clear_of_every_obstacle() {
    // A pillar 0.25 m from grid point [1, 1] (collision radius 0.2: clear) is accepted; 0.15 m
    // is not, and the error names the obstacle and the position.
    let at = |x: f64| {
        with(&format!(
            "[[obstacles]]\nkind = \"disc\"\ncenter = [{x}, 1.0]\nradius = 0.1\n"
        ))
    };
    assert!(parse(&at(1.35)).is_ok());
    assert_invalid(&at(1.25), "obstacles[0]", "grid[3] = [1.0, 1.0] is 0.150 m");
    assert_invalid(&at(1.0), "obstacles[0]", "inside it");
    // Explicit robots: each list by name.
    let robots = "[robots]\nstart = [[0.0, 0.0], [3.0, 0.0], [1.5, 1.5]]\ngoal = [[3.0, 0.0], [0.0, 3.0], [1.5, 1.0]]\n";
    let text = MINIMAL.replace("[grid]\nsize = [2, 2]\nspacing = 1.0\n", robots);
    let wall =
        "[[obstacles]]\nkind = \"wall\"\nfrom = [-1.0, 3.1]\nto = [1.0, 3.1]\nthickness = 0.1\n";
    assert_invalid(
        &format!("{text}{wall}"),
        "obstacles[0]",
        "robots.goal[1] = [0.0, 3.0] is 0.050 m",
    );
}

#[test]
fn an_obstacle_that_swallows_the_arena_is_refused() {
    assert_invalid(
        &with("[[obstacles]]\nkind = \"box\"\nmin = [-1.0, -1.0]\nmax = [2.0, 2.0]\n"),
        "obstacles[0]",
        "covers the whole arena",
    );
}

#[test]
fn obstacles_with_the_backup_set_filter_are_refused() {
    // The quadrotor's filter has no obstacle rows: obstacles with it on are an error that
    // says so; with the filter off they are accepted.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid3x3x3_safe.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let sphere = "\n[[obstacles]]\nkind = \"sphere\"\ncenter = [10.0, 10.0, 1.0]\nradius = 0.3\n";
    assert_invalid(
        &format!("{text}{sphere}"),
        "safety.filter",
        "no obstacle rows",
    );
    let off = text.replace("filter = \"cbf\"", "filter = \"none\"");
    assert!(off != text, "the scene's filter line moved");
    parse(&format!("{off}{sphere}")).unwrap();
}
