//! Unit tests of parsing, validation and resolution, one module per theme; the helpers
//! every theme uses are here.

use super::*;

mod obstacles;
mod parsing;
mod resolution;
mod tables;
mod validation;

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
