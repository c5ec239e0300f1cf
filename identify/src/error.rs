//! The one error type of the numerical core.

use thiserror::Error;

/// Everything that can go wrong in `identify`.
///
/// Every variant names the offending field (or row) and says what was
/// expected, so that the service and the CLI can pass the message on as is.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Error {
    /// A parameter is outside its physical domain.
    #[error("invalid {field}: expected {expected}, got {got}")]
    InvalidParameter {
        field: &'static str,
        expected: &'static str,
        got: String,
    },
    /// A row of measured data is unusable (0-based row index).
    #[error("row {row}, field {field}: {message}")]
    InvalidRow {
        row: usize,
        field: &'static str,
        message: String,
    },
    /// An evaluation budget too small to report even one model.
    #[error("invalid {field}: expected more than {minimum} ({why}), got {got}")]
    BudgetTooSmall {
        field: &'static str,
        minimum: u64,
        why: String,
        got: u64,
    },
    /// A data set as a whole cannot support the computation.
    #[error("insufficient data: {0}")]
    InsufficientData(String),
    /// The search was cancelled by its caller before it produced a result.
    #[error("cancelled")]
    Cancelled,
    /// The optimiser itself failed (should not happen with a finite cost).
    #[error("optimiser failed: {0}")]
    Optimizer(String),
}

impl Error {
    pub(crate) fn param(field: &'static str, expected: &'static str, got: impl ToString) -> Self {
        Error::InvalidParameter {
            field,
            expected,
            got: got.to_string(),
        }
    }
}

/// Checks that `value` is finite; names `field` otherwise.
pub(crate) fn finite(field: &'static str, value: f64) -> Result<f64, Error> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Error::param(field, "a finite number", value))
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
