//! Errors for invalid input. Non-convergence is never an error: it is a
//! [`SolveStatus`](crate::SolveStatus) inside `Ok`.

use thiserror::Error;

/// Invalid input to a planner function.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlannerError {
    /// A slice or matrix had the wrong length or shape.
    #[error("dimension mismatch for {what}: expected {expected}, got {got}")]
    Dimension {
        /// Which argument.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// An input contained NaN or infinity.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Which argument.
        what: &'static str,
    },
    /// A parameter was outside its valid range.
    #[error("invalid parameter {what}: {reason}")]
    InvalidParameter {
        /// Which parameter.
        what: &'static str,
        /// Why it is invalid.
        reason: String,
    },
}

/// Checks `got == expected`, naming the argument otherwise.
pub(crate) fn check_len(
    what: &'static str,
    expected: usize,
    got: usize,
) -> Result<(), PlannerError> {
    if expected == got {
        Ok(())
    } else {
        Err(PlannerError::Dimension {
            what,
            expected,
            got,
        })
    }
}

/// Checks every value is finite.
pub(crate) fn check_finite(what: &'static str, v: &[f64]) -> Result<(), PlannerError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(PlannerError::NonFinite { what })
    }
}
