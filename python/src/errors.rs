//! Errors as Python exceptions: invalid input is a `ValueError` whose message starts with
//! the field it names (as the CLI's messages do), a run that fails is a [`RunError`] with the
//! CLI's message, a file that cannot be read an `OSError`.

use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::{PyErr, create_exception};

create_exception!(
    localgames,
    RunError,
    PyRuntimeError,
    "A run of the coordinator failed: the message is the coordinator's own (its stderr), \
     `exit_code` its exit status."
);

/// `ValueError("field `FIELD`: REASON")`.
pub fn invalid(field: &str, reason: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("field `{field}`: {reason}"))
}

/// A planner error (dimension, non-finite value, invalid parameter) with the planner's name
/// of the field (`PlayerCost::q`, `GameParams::mu`, `Settings::tolerance`) translated to the
/// Python argument (`weights.q`, `mu`, `settings.tolerance`); `prefix` (e.g. `weights[2]`)
/// replaces `weights` for one player's costs.
pub fn planner_field(prefix: &str, e: planner::PlannerError) -> PyErr {
    use planner::PlannerError as E;
    let what = match &e {
        E::Dimension { what, .. } | E::NonFinite { what } | E::InvalidParameter { what, .. } => {
            *what
        }
    };
    invalid(&python_field(prefix, what), e)
}

/// The Python name of the planner's field `what`.
fn python_field(prefix: &str, what: &str) -> String {
    let player = if prefix.is_empty() { "weights" } else { prefix };
    if let Some(f) = what.strip_prefix("PlayerCost::") {
        return if f == "goal" {
            "goals".into()
        } else {
            format!("{player}.{f}")
        };
    }
    if let Some(f) = what.strip_prefix("Settings::") {
        return format!("settings.{f}");
    }
    let bare = what.strip_prefix("GameParams::");
    match bare
        .or(what.strip_prefix("SelectionParams::"))
        .unwrap_or(what)
    {
        "control_bounds" | "control_bounds.lower" => "limits.control_min".into(),
        "control_bounds.upper" => "limits.control_max".into(),
        "speed_limit" => "limits.speed_max".into(),
        "min_separation" => "limits.min_separation".into(),
        f => f.into(),
    }
}

/// A scenario error: `ValueError` for invalid or unparsable content (its message names the
/// file and the field), `OSError` when the file cannot be read.
pub fn scenario(e: scenario::ScenarioError) -> PyErr {
    match e {
        scenario::ScenarioError::Io { .. } | scenario::ScenarioError::File { .. } => {
            PyOSError::new_err(e.to_string())
        }
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// A run-log error: `OSError` for a file that cannot be read, `ValueError` for a file that is
/// not a log of this format.
pub fn log(e: runlog::LogError) -> PyErr {
    match e {
        runlog::LogError::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}
