//! The crate's error type.
use thiserror::Error;

/// Everything that can go wrong when configuring or certifying an observer, or building a
/// compensator. A rejected sample is not an error: see [`crate::EsoStatus`].
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EsoError {
    /// A configuration value outside its allowed range (the workspace's one wording,
    /// `sim::invalid::InvalidValue`'s; this crate does not depend on `sim`).
    #[error("invalid `{field}` = {value}: allowed {allowed}")]
    InvalidConfig {
        /// The field, as named in the configuration file.
        field: String,
        /// The offending value.
        value: String,
        /// The allowed range.
        allowed: String,
    },
    /// The observer gains make the error system (eq. 24) unstable.
    #[error(
        "unstable observer gains in channel {channel} (E1 = {e1}, E2 = {e2}): the error matrix \
         has spectral radius {spectral_radius} ≥ 1"
    )]
    UnstableGains {
        /// Channel 0 = X, 1 = Y, 2 = θ.
        channel: usize,
        /// Spectral radius of that channel's 2×2 error matrix.
        spectral_radius: f64,
        /// The channel's gain `E1`.
        e1: f64,
        /// The channel's gain `E2`.
        e2: f64,
    },
    /// The Lyapunov equation has no (unique, positive) solution: `Φ` is not Schur stable.
    #[error("Φ is not Schur stable (spectral radius {spectral_radius} ≥ 1): no Lyapunov solution")]
    NotSchurStable {
        /// Spectral radius of `Φ`.
        spectral_radius: f64,
    },
    /// A matrix that must be positive definite is not.
    #[error("{what} is not positive definite (smallest eigenvalue {lambda_min})")]
    NotPositiveDefinite {
        /// Which matrix.
        what: String,
        /// Its smallest eigenvalue (of the symmetric part).
        lambda_min: f64,
    },
    /// Shapes that do not fit together.
    #[error("dimension mismatch for {what}: expected {expected}, got {got}")]
    Dimension {
        /// What was being checked.
        what: String,
        /// The expected shape.
        expected: String,
        /// The shape received.
        got: String,
    },
    /// NaN or infinity where a finite number is needed.
    #[error("{what} contains a non-finite value")]
    NonFinite {
        /// Which input.
        what: String,
    },
    /// An iteration that did not converge (only for pathological inputs).
    #[error("{what} did not converge in {iterations} iterations")]
    NoConvergence {
        /// Which iteration.
        what: String,
        /// Iterations done.
        iterations: usize,
    },
}

impl EsoError {
    pub(crate) fn invalid(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        EsoError::InvalidConfig {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    pub(crate) fn dimension(
        what: impl Into<String>,
        expected: impl std::fmt::Display,
        got: impl std::fmt::Display,
    ) -> Self {
        EsoError::Dimension {
            what: what.into(),
            expected: expected.to_string(),
            got: got.to_string(),
        }
    }
}
