//! Observer configuration: form, gain design, feedback nonlinearity (docs/design.md#eso-gains).
//!
//! # Gain design by pole placement
//!
//! Per channel the linear error system (see [`crate::observer`]) is `e⁺ = Φ e + ξ` with
//!
//! ```text
//! integrating (ours):     Φ = [[−E1, 1], [−E2, 1]],  det(λI − Φ) = λ² − (1 − E1) λ + (E2 − E1)
//! paper (eq. 23, 24):     Φ = [[−E1, 1], [−E2, 0]],  det(λI − Φ) = λ² + E1 λ + E2
//! ```
//!
//! Matching either polynomial with `(λ − ω)² = λ² − 2ωλ + ω²` puts both poles at `ω`:
//!
//! ```text
//! integrating:  E1 = 1 − 2ω,  E2 = (1 − ω)²
//! paper:        E1 = −2ω,     E2 = ω²
//! ```
//!
//! `ω ∈ (0, 1)` is the pole radius: an error decays like `k ωᵏ` (a double pole), so a
//! per-sample `ω` corresponds to a time constant `−dt / ln ω`. With the paper's form, a constant
//! disturbance is estimated with the DC gain `d̂/d = E2 / (1 + E1 + E2) = ω² / (1 − ω)²`, which is
//! 1 only at `ω = 1/2` (see [`crate::observer`]); so the [`EsoConfig::paper`] preset uses
//! `ω = 1/2`.
use crate::EsoError;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Which disturbance update the observer uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EsoForm {
    /// Ours (docs/design.md#observer, default): `d̂(k+1) = d̂(k) − E2 g(e1(k))`; holds a constant
    /// disturbance with zero error.
    #[default]
    Integrating,
    /// The paper's eq. 23: `d̂(k+1) = −E2 g(e1(k))`; a constant disturbance is estimated with the
    /// DC gain `ω²/(1 − ω)²` (bandwidth design).
    Paper,
}

/// How the gains `E1`, `E2` (diagonal, one value per channel X, Y, θ) are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum GainDesign {
    /// Both poles of each channel's error system at `omega[i] ∈ (0, 1)` (module docs).
    Bandwidth {
        /// Pole radius per channel (X, Y, θ).
        omega: [f64; 3],
    },
    /// The gains themselves; stability is checked when the observer is built.
    Direct {
        /// `E1` per channel.
        e1: [f64; 3],
        /// `E2` per channel.
        e2: [f64; 3],
    },
}

impl Default for GainDesign {
    fn default() -> Self {
        GainDesign::Bandwidth { omega: [0.8; 3] }
    }
}

/// The feedback nonlinearity `g` of eq. 22.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Feedback {
    /// `g(e) = e`: the linear ESO (eq. 23).
    #[default]
    Linear,
    /// The ADRC `fal` function, scaled to unit slope at the origin:
    /// `g(e) = e` for `|e| ≤ δ` and `δ^(1−α) |e|^α sign(e)` beyond (continuous at `δ`).
    /// With `α < 1` large errors are fed back less than linearly (less peaking); inside `|e| ≤ δ`
    /// the observer is the linear one, so the gain design and the certificate hold there.
    Fal {
        /// Exponent `α ∈ (0, 1]` (1 gives the linear ESO).
        alpha: f64,
        /// Width `δ > 0` of the linear zone, in output units.
        delta: f64,
    },
}

impl Feedback {
    /// `g(e)`, satisfying `e g(e) > 0` for `e ≠ 0` (the condition under eq. 22).
    #[inline]
    pub fn apply(&self, e: f64) -> f64 {
        match *self {
            Feedback::Linear => e,
            Feedback::Fal { alpha, delta } => {
                let a = e.abs();
                if a <= delta {
                    e
                } else {
                    delta.powf(1.0 - alpha) * a.powf(alpha) * e.signum()
                }
            }
        }
    }

    /// The width of the zone in which `g(e) = e` (infinite for the linear feedback).
    pub fn linear_zone(&self) -> f64 {
        match *self {
            Feedback::Linear => f64::INFINITY,
            Feedback::Fal { delta, .. } => delta,
        }
    }
}

/// The diagonal observer gains, one value per channel (X, Y, θ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// `E1`: output-error feedback into `ŷ`.
    pub e1: Vector3<f64>,
    /// `E2`: output-error feedback into `d̂`.
    pub e2: Vector3<f64>,
}

/// The frame in which the disturbance estimate is integrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DisturbanceFrame {
    /// `d̂` in the world frame (the paper's; a constant push on `[Ẋ, Ẏ]` is estimated without
    /// bias).
    #[default]
    World,
    /// The position part of `d̂` in the robot's frame (heading of the measurement): a model
    /// mismatch that turns with the robot (slip, wheelbase, understeer on a turn) is constant
    /// there, and estimated without bias; in the world frame it rotates and the integrator lags
    /// behind it (docs/design.md, "Observer").
    Body,
    /// Both at once, `d_xy = d_w + R(θ) d_b`: a push fixed in the world *and* a mismatch that
    /// turns with the robot, split by a Kalman filter on the one-step disturbance
    /// ([`crate::two_frame`]) that remembers the headings seen. The heading channel is the
    /// observer's, as in the other frames.
    Both,
}

/// Configuration of the extended state observer (one TOML table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EsoConfig {
    /// The disturbance update: integrating (docs/design.md#observer) or the paper's eq. 23.
    pub form: EsoForm,
    /// Gains by pole placement or given directly.
    pub gains: GainDesign,
    /// Feedback nonlinearity `g`.
    pub feedback: Feedback,
    /// Relative tolerance of the pseudo-inverse `(CB)†`: singular values at or below
    /// `pinv_tolerance · σ_max` are treated as zero.
    pub pinv_tolerance: f64,
    /// World or body frame of `d̂`'s position part.
    pub frame: DisturbanceFrame,
    /// The pose measurement's noise, standard deviations `[σ_p (m), σ_θ (rad)]`; `[0, 0]` (the
    /// default) for an exact pose. With [`DisturbanceFrame::Both`] the filter's measurement
    /// variance of the one-step disturbance grows by `2 σ_p²` (two noisy poses,
    /// `y(k+1) − y_n(k)` with `y_n` the model's step from the noisy `y(k)`), so that its gain
    /// follows the noise level instead of passing the noise into `d̂`.
    pub measurement_noise: [f64; 2],
}

impl Default for EsoConfig {
    fn default() -> Self {
        Self {
            form: EsoForm::Integrating,
            gains: GainDesign::default(),
            feedback: Feedback::Linear,
            pinv_tolerance: 1e-6,
            frame: DisturbanceFrame::World,
            measurement_noise: [0.0, 0.0],
        }
    }
}

impl EsoConfig {
    /// The integrating form with all three poles at `omega`.
    pub fn bandwidth(omega: f64) -> Self {
        Self {
            gains: GainDesign::Bandwidth { omega: [omega; 3] },
            ..Self::default()
        }
    }

    /// The paper's preset: eq. 23 with linear feedback and both poles at `ω = 1/2`, the one
    /// bandwidth at which its constant-disturbance estimate is unbiased.
    pub fn paper() -> Self {
        Self {
            form: EsoForm::Paper,
            gains: GainDesign::Bandwidth { omega: [0.5; 3] },
            ..Self::default()
        }
    }

    /// Checks every field: `omega[i] ∈ (0, 1)`, finite direct gains, `fal.alpha ∈ (0, 1]`,
    /// `fal.delta ∈ (0, 1e6]`, `pinv_tolerance ∈ [0, 1)`. Stability of direct gains is checked by
    /// [`crate::Eso::new`].
    pub fn validate(&self) -> Result<(), EsoError> {
        match self.gains {
            GainDesign::Bandwidth { omega } => {
                for (i, w) in omega.iter().enumerate() {
                    if !(w.is_finite() && *w > 0.0 && *w < 1.0) {
                        return Err(EsoError::invalid(
                            format!("gains.omega[{i}]"),
                            w,
                            "(0, 1) (pole radius per sample)",
                        ));
                    }
                }
            }
            GainDesign::Direct { e1, e2 } => {
                for (name, g) in [("e1", e1), ("e2", e2)] {
                    for (i, v) in g.iter().enumerate() {
                        if !v.is_finite() {
                            return Err(EsoError::invalid(
                                format!("gains.{name}[{i}]"),
                                v,
                                "a finite number",
                            ));
                        }
                    }
                }
            }
        }
        if let Feedback::Fal { alpha, delta } = self.feedback {
            if !(alpha.is_finite() && alpha > 0.0 && alpha <= 1.0) {
                return Err(EsoError::invalid("feedback.alpha", alpha, "(0, 1]"));
            }
            if !(delta.is_finite() && delta > 0.0 && delta <= 1e6) {
                return Err(EsoError::invalid("feedback.delta", delta, "(0, 1e6]"));
            }
        }
        let tol = self.pinv_tolerance;
        if !(tol.is_finite() && (0.0..1.0).contains(&tol)) {
            return Err(EsoError::invalid("pinv_tolerance", tol, "[0, 1)"));
        }
        for (i, sigma) in self.measurement_noise.iter().enumerate() {
            if !(sigma.is_finite() && (0.0..=1.0).contains(sigma)) {
                return Err(EsoError::invalid(
                    format!("measurement_noise[{i}]"),
                    sigma,
                    "[0, 1] (a standard deviation: m, then rad)",
                ));
            }
        }
        Ok(())
    }

    /// The gains this configuration describes (pole placement per the module docs).
    pub fn gains(&self) -> Gains {
        match self.gains {
            GainDesign::Direct { e1, e2 } => Gains {
                e1: Vector3::from(e1),
                e2: Vector3::from(e2),
            },
            GainDesign::Bandwidth { omega } => {
                let w = Vector3::from(omega);
                match self.form {
                    EsoForm::Integrating => Gains {
                        e1: w.map(|w| 1.0 - 2.0 * w),
                        e2: w.map(|w| (1.0 - w) * (1.0 - w)),
                    },
                    EsoForm::Paper => Gains {
                        e1: w.map(|w| -2.0 * w),
                        e2: w.map(|w| w * w),
                    },
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_round_trips_through_json() {
        let c = EsoConfig::default();
        c.validate().unwrap();
        EsoConfig::paper().validate().unwrap();
        let text = serde_json::to_string(&c).unwrap();
        let back: EsoConfig = serde_json::from_str(&text).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn unknown_fields_are_refused() {
        let text =
            r#"{"form": "integrating", "gain": {"type": "bandwidth", "omega": [0.5, 0.5, 0.5]}}"#;
        assert!(serde_json::from_str::<EsoConfig>(text).is_err());
        let text = r#"{"feedback": {"type": "fal", "alpha": 0.5, "delta": 0.1, "beta": 1}}"#;
        assert!(serde_json::from_str::<EsoConfig>(text).is_err());
        let text = r#"{"form": "paper", "feedback": {"type": "fal", "alpha": 0.5, "delta": 0.1}}"#;
        let c: EsoConfig = serde_json::from_str(text).unwrap();
        assert_eq!(c.form, EsoForm::Paper);
        assert_eq!(c.gains, GainDesign::default());
    }

    #[test]
    fn validate_names_the_bad_field_and_range() {
        let bad = [
            (EsoConfig::bandwidth(1.0), "gains.omega[0]"),
            (
                EsoConfig {
                    gains: GainDesign::Bandwidth {
                        omega: [0.5, f64::NAN, 0.5],
                    },
                    ..EsoConfig::default()
                },
                "gains.omega[1]",
            ),
            (
                EsoConfig {
                    gains: GainDesign::Direct {
                        e1: [0.0; 3],
                        e2: [0.0, 0.0, f64::INFINITY],
                    },
                    ..EsoConfig::default()
                },
                "gains.e2[2]",
            ),
            (
                EsoConfig {
                    feedback: Feedback::Fal {
                        alpha: 1.5,
                        delta: 0.1,
                    },
                    ..EsoConfig::default()
                },
                "feedback.alpha",
            ),
            (
                EsoConfig {
                    feedback: Feedback::Fal {
                        alpha: 0.5,
                        delta: 0.0,
                    },
                    ..EsoConfig::default()
                },
                "feedback.delta",
            ),
            (
                EsoConfig {
                    pinv_tolerance: -1e-3,
                    ..EsoConfig::default()
                },
                "pinv_tolerance",
            ),
        ];
        for (config, field) in bad {
            match config.validate() {
                Err(EsoError::InvalidConfig {
                    field: f, allowed, ..
                }) => {
                    assert_eq!(f, field);
                    assert!(!allowed.is_empty());
                }
                other => panic!("{field}: expected InvalidConfig, got {other:?}"),
            }
        }
    }

    #[test]
    fn bandwidth_design_places_both_poles_at_omega() {
        for form in [EsoForm::Integrating, EsoForm::Paper] {
            let config = EsoConfig {
                form,
                gains: GainDesign::Bandwidth {
                    omega: [0.3, 0.6, 0.9],
                },
                ..EsoConfig::default()
            };
            let g = config.gains();
            for (i, w) in [0.3, 0.6, 0.9].into_iter().enumerate() {
                let c = if form == EsoForm::Integrating {
                    1.0
                } else {
                    0.0
                };
                // det(λI − Φ) = λ² − tr λ + det for Φ = [[−E1, 1], [−E2, c]]
                let tr = c - g.e1[i];
                let det = -g.e1[i] * c + g.e2[i];
                assert!((tr - 2.0 * w).abs() < 1e-15, "{form:?} trace");
                assert!((det - w * w).abs() < 1e-15, "{form:?} det");
            }
        }
    }

    #[test]
    fn fal_is_odd_continuous_and_in_the_sector() {
        let g = Feedback::Fal {
            alpha: 0.5,
            delta: 0.04,
        };
        assert_eq!(g.apply(0.01), 0.01);
        assert!((g.apply(0.04 + 1e-12) - 0.04).abs() < 1e-11);
        assert!((g.apply(1.0) - 0.2).abs() < 1e-15); // 0.04^0.5 · 1^0.5
        for e in [-3.0, -0.5, -0.04, -1e-9, 1e-9, 0.02, 0.7, 10.0] {
            assert_eq!(g.apply(-e), -g.apply(e));
            assert!(e * g.apply(e) > 0.0);
        }
        assert_eq!(g.apply(0.0), 0.0);
        assert_eq!(Feedback::Linear.apply(-2.5), -2.5);
    }
}
