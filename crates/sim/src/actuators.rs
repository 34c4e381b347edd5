//! The actuators of a real robot (docs/design.md#a-realistic-robot): the commands reach the
//! wheels late, through a first-order lag and a rate limit.
//!
//! Per input (v, δ), with `α = 1 − exp(−Ts/τ)`:
//!
//! ```text
//! a_{k+1} = a_k + clip(α ⊙ (target_k − a_k), ± rate · Ts)
//! ```
//!
//! With `τ = 0` and no rate limit, `a_{k+1} = target_k` exactly: today's plant. The delay
//! before the target is [`crate::delay`].
use crate::error::check_range;
use crate::{Input, SimError};
use serde::{Deserialize, Serialize};

/// The lag and rate limit of the two actuators (speed, steering).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorConfig {
    /// Time constants `τ = [τ_v, τ_δ]` (s) of the first-order lags; 0 acts at once.
    pub time_constant: [f64; 2],
    /// Rate limits `[dv/dt, dδ/dt]` (m/s², rad/s); none when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_limit: Option<[f64; 2]>,
}

impl ActuatorConfig {
    /// Checks `time_constant ∈ [0, 10]` s and `rate_limit ∈ (0, 1000]`.
    pub fn validate(&self, prefix: &str) -> Result<(), SimError> {
        for (i, name) in ["v", "delta"].iter().enumerate() {
            check_range(
                &format!("{prefix}.time_constant[{i}] ({name})"),
                self.time_constant[i],
                0.0,
                10.0,
            )?;
            if let Some(r) = self.rate_limit {
                crate::error::check_positive(
                    &format!("{prefix}.rate_limit[{i}] ({name})"),
                    r[i],
                    1000.0,
                )?;
            }
        }
        Ok(())
    }

    /// True when the actuators act at once and in full.
    pub fn is_instant(&self) -> bool {
        self.time_constant == [0.0; 2] && self.rate_limit.is_none()
    }
}

/// The two actuators' state `a_k` and their lag and rate limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuators {
    alpha: [f64; 2],
    max_step: [f64; 2],
    value: Input,
}

impl Actuators {
    /// The actuators of `config` sampled at `ts`, starting at `initial`.
    pub fn new(config: &ActuatorConfig, ts: f64, initial: Input) -> Self {
        let alpha = config.time_constant.map(|tau| lag_gain(ts, tau));
        let max_step = match config.rate_limit {
            Some(r) => [r[0] * ts, r[1] * ts],
            None => [f64::INFINITY; 2],
        };
        Self {
            alpha,
            max_step,
            value: initial,
        }
    }

    /// `α = 1 − exp(−Ts/τ)` per input (1 for τ = 0).
    pub fn alpha(&self) -> [f64; 2] {
        self.alpha
    }

    /// The actuators' present value `a_k` (what the wheel and steering encoders report).
    pub fn value(&self) -> Input {
        self.value
    }

    /// One step towards `target`: `a ← a + clip(α (target − a), ± rate · Ts)` per input;
    /// returns the new value. A step that is neither lagged nor clipped lands on `target`
    /// exactly.
    pub fn step(&mut self, target: &Input) -> Input {
        for i in 0..2 {
            let full = target[i] - self.value[i];
            let step = (self.alpha[i] * full).clamp(-self.max_step[i], self.max_step[i]);
            self.value[i] = if self.alpha[i] == 1.0 && step == full {
                target[i]
            } else {
                self.value[i] + step
            };
        }
        self.value
    }
}

/// `α = 1 − exp(−Ts/τ)`, 1 for `τ = 0`.
pub fn lag_gain(ts: f64, tau: f64) -> f64 {
    if tau == 0.0 {
        1.0
    } else {
        -(-ts / tau).exp_m1()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alpha_is_one_minus_the_exponential() {
        // hand computation: Ts = 0.05, τ = 0.2: 1 − e^(−0.25) = 0.221199216928595
        assert!((lag_gain(0.05, 0.2) - 0.221_199_216_928_595).abs() < 1e-15);
        // τ = 0.1: 1 − e^(−0.5) = 0.393469340287367
        assert!((lag_gain(0.05, 0.1) - 0.393_469_340_287_367).abs() < 1e-15);
        assert_eq!(lag_gain(0.05, 0.0), 1.0);
    }

    #[test]
    fn the_lag_and_the_clip_by_hand() {
        let config = ActuatorConfig {
            time_constant: [0.2, 0.1],
            rate_limit: Some([2.0, 2.0]),
        };
        let mut a = Actuators::new(&config, 0.05, Input::zeros());
        // v: α (1.0 − 0) = 0.2212 > 2 · 0.05 = 0.1: clipped to 0.1
        // δ: α (0.2 − 0) = 0.0787 < 0.1: the lag alone
        let v1 = a.step(&Input::new(1.0, 0.2));
        assert_eq!(v1[0], 0.1);
        assert!((v1[1] - 0.2 * 0.393_469_340_287_367).abs() < 1e-15);
        // again: v: 0.2212 · 0.9 = 0.1991 → clipped, 0.2; δ: 0.0787 + α (0.2 − 0.0787)
        let v2 = a.step(&Input::new(1.0, 0.2));
        assert!((v2[0] - 0.2).abs() < 1e-15);
        let d1 = 0.2 * 0.393_469_340_287_367;
        assert!((v2[1] - (d1 + 0.393_469_340_287_367 * (0.2 - d1))).abs() < 1e-15);
        // downwards the clip is symmetric
        let v3 = a.step(&Input::new(-1.0, 0.2));
        assert!((v3[0] - 0.1).abs() < 1e-15);
        assert_eq!(a.value(), v3);
    }

    #[test]
    fn instant_actuators_land_on_the_target_bit_for_bit() {
        let mut a = Actuators::new(&ActuatorConfig::default(), 0.05, Input::zeros());
        for target in [Input::new(0.1, 0.3), Input::new(1.0 / 3.0, -0.123_456_789)] {
            assert_eq!(a.step(&target), target);
        }
        assert!(ActuatorConfig::default().is_instant());
    }

    #[test]
    fn bad_values_name_the_field() {
        let bad = ActuatorConfig {
            time_constant: [0.2, -0.1],
            rate_limit: None,
        };
        let e = bad.validate("plant.actuators").unwrap_err().to_string();
        assert!(e.contains("plant.actuators.time_constant[1]"), "{e}");
        let bad = ActuatorConfig {
            time_constant: [0.0; 2],
            rate_limit: Some([0.0, 1.0]),
        };
        let e = bad.validate("plant.actuators").unwrap_err().to_string();
        assert!(
            e.contains("rate_limit[0]") && e.contains("(0, 1000]"),
            "{e}"
        );
    }
}
