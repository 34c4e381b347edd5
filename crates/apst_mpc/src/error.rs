use thiserror::Error;

/// Errors of the apst_mpc crate: bad configuration or an unusable model. A solver outcome
/// (infeasible, iteration or time limit) is never an error: it is a [`crate::SolveStatus`].
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MpcError {
    /// A configuration value is outside its allowed range.
    #[error("invalid `{field}` = {value}: allowed {allowed}")]
    InvalidConfig {
        /// The field, with its table path (e.g. `trigger.epsilon`).
        field: String,
        /// The rejected value, formatted.
        value: String,
        /// The allowed range in words.
        allowed: String,
    },
    /// The model steps over another sample time than the controller's `Ts`
    /// (docs/design.md#sample-time).
    #[error(
        "the model's sample time is {model_dt} s but the controller runs at Ts = {ts} s; \
         a lifted model is tied to its step: fit it on data at Ts"
    )]
    SampleTimeMismatch {
        /// The model's `dt` (s).
        model_dt: f64,
        /// The controller's `Ts` (s).
        ts: f64,
    },
    /// The model failed its own checks.
    #[error("model: {0}")]
    Model(#[from] koopman::KoopmanError),
    /// The observer's configuration (`observer.eso`) is invalid or its gains are unstable.
    #[error("observer.eso: {0}")]
    Observer(#[from] eso::EsoError),
    /// The reference could not be built or sampled (its configuration, or a duration at `Ts`
    /// too long to hold).
    #[error("reference: {0}")]
    Reference(#[from] sim::SimError),
    /// The reference window passed to a step is empty.
    #[error("the reference window is empty: pass at least the point at the current step")]
    EmptyReference,
}

impl MpcError {
    /// The error of a field of the table `table`: a value out of range names the field with
    /// its full path once (``invalid `controller.limits.v_max` = -1: allowed (0, 10]``); an
    /// [`MpcError::Observer`] range error comes out the same way. Other errors are unchanged.
    pub fn in_table(self, table: &str) -> Self {
        match self {
            MpcError::InvalidConfig {
                field,
                value,
                allowed,
            } => MpcError::InvalidConfig {
                field: format!("{table}.{field}"),
                value,
                allowed,
            },
            MpcError::Observer(eso::EsoError::InvalidConfig {
                field,
                value,
                allowed,
            }) => MpcError::InvalidConfig {
                field: format!("{table}.{field}"),
                value,
                allowed,
            },
            other => other,
        }
    }

    /// Shorthand for [`MpcError::InvalidConfig`].
    pub fn invalid(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        MpcError::InvalidConfig {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

/// Checks `lo ≤ value ≤ hi` (and finiteness), naming `field` otherwise.
pub(crate) fn check_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<(), MpcError> {
    Ok(sim::invalid::check_range(field, value, lo, hi)?)
}

/// Checks `0 < value ≤ hi` (and finiteness), naming `field` otherwise.
pub(crate) fn check_positive(field: &str, value: f64, hi: f64) -> Result<(), MpcError> {
    Ok(sim::invalid::check_positive(field, value, hi)?)
}

impl From<sim::invalid::InvalidValue> for MpcError {
    fn from(e: sim::invalid::InvalidValue) -> Self {
        MpcError::InvalidConfig {
            field: e.field,
            value: e.value,
            allowed: e.allowed,
        }
    }
}
