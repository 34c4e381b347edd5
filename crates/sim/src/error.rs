use thiserror::Error;

/// Errors of the simulator crate: every one names the offending field or item.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SimError {
    /// A configuration value is outside its allowed range.
    #[error("invalid `{field}` = {value}: allowed {allowed}")]
    InvalidConfig {
        /// Dotted path of the field, e.g. `plant.dt`.
        field: String,
        /// The rejected value, formatted.
        value: String,
        /// The allowed range in words.
        allowed: String,
    },
    /// A reference path given as points is malformed.
    #[error("reference points, line {line}: {message}")]
    BadPoints {
        /// 1-based line (or point) number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

impl SimError {
    /// Shorthand for [`SimError::InvalidConfig`].
    pub fn invalid(field: &str, value: impl std::fmt::Display, allowed: &str) -> Self {
        SimError::InvalidConfig {
            field: field.to_string(),
            value: value.to_string(),
            allowed: allowed.to_string(),
        }
    }
}

/// Checks that `value` is finite and inside `[lo, hi]`.
pub(crate) fn check_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<(), SimError> {
    Ok(crate::invalid::check_range(field, value, lo, hi)?)
}

/// Checks that `value` is finite and strictly positive (and at most `hi`).
pub(crate) fn check_positive(field: &str, value: f64, hi: f64) -> Result<(), SimError> {
    Ok(crate::invalid::check_positive(field, value, hi)?)
}

impl From<crate::invalid::InvalidValue> for SimError {
    fn from(e: crate::invalid::InvalidValue) -> Self {
        SimError::InvalidConfig {
            field: e.field,
            value: e.value,
            allowed: e.allowed,
        }
    }
}
