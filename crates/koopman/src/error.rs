use thiserror::Error;

/// Errors of the koopman crate.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum KoopmanError {
    /// Matrix or vector dimensions do not agree.
    #[error("dimension mismatch in `{what}`: expected {expected}, found {found}")]
    Dimension {
        /// Which matrix, vector or layer.
        what: String,
        /// Expected shape, in words.
        expected: String,
        /// Found shape, in words.
        found: String,
    },
    /// A value that must be finite is not.
    #[error("non-finite value in `{what}`")]
    NonFinite {
        /// Which matrix, vector or layer.
        what: String,
    },
    /// A configuration value is outside its allowed range.
    #[error("invalid `{field}` = {value}: allowed {allowed}")]
    InvalidConfig {
        /// The field.
        field: String,
        /// The rejected value, formatted.
        value: String,
        /// The allowed range in words.
        allowed: String,
    },
    /// A model file (or its bytes) is malformed.
    #[error("model file field `{field}`: {reason}")]
    Format {
        /// The header key, metadata key or tensor at fault.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

impl KoopmanError {
    /// Shorthand for [`KoopmanError::Dimension`].
    pub fn dimension(
        what: impl Into<String>,
        expected: impl std::fmt::Display,
        found: impl std::fmt::Display,
    ) -> Self {
        KoopmanError::Dimension {
            what: what.into(),
            expected: expected.to_string(),
            found: found.to_string(),
        }
    }
}

impl From<sim::invalid::InvalidValue> for KoopmanError {
    fn from(e: sim::invalid::InvalidValue) -> Self {
        KoopmanError::InvalidConfig {
            field: e.field,
            value: e.value,
            allowed: e.allowed,
        }
    }
}
