//! The one wording of a rejected configuration value, shared by every crate of the workspace
//! and the daemon: ``invalid `field` = value: allowed range``, with the field's full path as it
//! is written in the TOML file (`plant.dt`, `trigger.epsilon`, `safety.max_jump`).
//!
//! Each library crate's error enum has an `InvalidConfig { field, value, allowed }` variant
//! whose message is [`InvalidValue`]'s and that converts from it, so that the range checks here
//! serve every crate.
use std::fmt;

/// A configuration value outside its allowed range.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InvalidValue {
    /// The field, with its table path (e.g. `plant.dt`).
    pub field: String,
    /// The rejected value, formatted.
    pub value: String,
    /// The allowed range in words (e.g. `(0, 10]`, `1 ..= 64`).
    pub allowed: String,
}

impl InvalidValue {
    /// The error of `field` = `value` outside `allowed`.
    pub fn new(
        field: impl Into<String>,
        value: impl fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Self {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

impl fmt::Display for InvalidValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "invalid `{}` = {}: allowed {}",
            self.field, self.value, self.allowed
        )
    }
}

impl std::error::Error for InvalidValue {}

/// Checks that `value` is finite and inside `[lo, hi]`.
pub fn check_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<(), InvalidValue> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(InvalidValue::new(field, value, format!("[{lo}, {hi}]")))
    }
}

/// Checks that `value` is finite and strictly positive, and at most `hi`.
pub fn check_positive(field: &str, value: f64, hi: f64) -> Result<(), InvalidValue> {
    if value.is_finite() && value > 0.0 && value <= hi {
        Ok(())
    } else {
        Err(InvalidValue::new(field, value, format!("(0, {hi}]")))
    }
}

/// Checks that the count `value` is inside `lo ..= hi`.
pub fn check_count(field: &str, value: usize, lo: usize, hi: usize) -> Result<(), InvalidValue> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(InvalidValue::new(field, value, format!("{lo} ..= {hi}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_check_names_the_field_the_value_and_the_range() {
        assert_eq!(
            check_range("plant.dt", 20.0, 0.001, 10.0)
                .unwrap_err()
                .to_string(),
            "invalid `plant.dt` = 20: allowed [0.001, 10]"
        );
        assert_eq!(
            check_positive("trigger.epsilon", f64::NAN, 1.0)
                .unwrap_err()
                .to_string(),
            "invalid `trigger.epsilon` = NaN: allowed (0, 1]"
        );
        assert_eq!(
            check_count("bus.max_subscribers", 0, 1, 64)
                .unwrap_err()
                .to_string(),
            "invalid `bus.max_subscribers` = 0: allowed 1 ..= 64"
        );
        assert!(check_range("x", 1.0, 1.0, 1.0).is_ok());
        assert!(check_positive("x", 0.0, 1.0).is_err());
        assert!(check_count("x", 64, 1, 64).is_ok());
    }
}
