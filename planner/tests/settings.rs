//! `Settings` as a file format: serde defaults are `Settings::default()`, unknown fields are
//! rejected, the time budget is read in milliseconds, and `validate` names bad fields.
#![allow(clippy::unwrap_used, missing_docs)]

use planner::{Curvature, Merit, Settings};
use std::time::Duration;

#[test]
fn an_empty_table_is_the_default() {
    let s: Settings = toml::from_str("").unwrap();
    assert_eq!(s, Settings::default());
    assert!(s.validate().is_ok());
}

#[test]
fn fields_parse_and_round_trip() {
    let s: Settings = toml::from_str(
        "max_newton_iterations = 50\ntime_budget_ms = 2.5\ndynamics_curvature = \"adaptive\"\nmerit = \"residual\"\nmax_escapes = 3",
    )
    .unwrap();
    assert_eq!(s.max_newton_iterations, 50);
    assert_eq!(s.time_budget, Some(Duration::from_micros(2500)));
    assert_eq!(s.dynamics_curvature, Curvature::Adaptive);
    assert_eq!(s.merit, Merit::Residual);
    assert_eq!(s.max_escapes, 3);
    let back: Settings = toml::from_str(&toml::to_string(&s).unwrap()).unwrap();
    assert_eq!(back, s);
}

#[test]
fn unknown_fields_and_bad_values_are_errors() {
    let e = toml::from_str::<Settings>("max_newton_iteration = 5").unwrap_err();
    assert!(e.to_string().contains("max_newton_iteration"), "{e}");
    let e = toml::from_str::<Settings>("time_budget_ms = -1.0").unwrap_err();
    assert!(e.to_string().contains("time_budget_ms"), "{e}");
    let e = toml::from_str::<Settings>("dynamics_curvature = \"sometimes\"").unwrap_err();
    assert!(e.to_string().contains("sometimes"), "{e}");
    for (text, field) in [
        ("tolerance = 0.0", "tolerance"),
        ("max_newton_iterations = 0", "max_newton_iterations"),
        ("line_search_beta = 1.5", "line_search_beta"),
        ("certificate_tolerance = -1.0", "certificate_tolerance"),
    ] {
        let s: Settings = toml::from_str(text).unwrap();
        let e = s.validate().unwrap_err();
        assert!(e.to_string().contains(field), "{text}: {e}");
    }
}
