//! What a real robot reports of its pose (docs/design.md#a-realistic-robot): the true pose plus
//! Gaussian noise, the heading either continuous or wrapped to (−π, π], and now and then an
//! outlier, as when a localizer re-converges:
//!
//! ```text
//! y_k = x_k + N(0, diag(σ_p², σ_p², σ_θ²))   (+ an outlier with probability p)
//! ```
//!
//! Seeded: the same seed gives the same noise, sample for sample.
use crate::error::check_range;
use crate::{SimError, State, wrap_angle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// How the heading is reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HeadingReport {
    /// Continuous (unwrapped), as the simulated plant integrates it.
    #[default]
    Continuous,
    /// Wrapped to (−π, π], as a yaw taken from a quaternion.
    Wrapped,
}

/// Outliers: with probability `probability` per sample, the reported position jumps by
/// `position_jump` (m) in a random direction and the heading by `± heading_jump` (rad), for
/// that one sample.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutlierConfig {
    /// Probability of an outlier per sample, in [0, 1] (0: none).
    pub probability: f64,
    /// Size of the position jump (m).
    pub position_jump: f64,
    /// Size of the heading jump (rad).
    pub heading_jump: f64,
}

/// The measurement model; the default reports the true pose exactly.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeasurementConfig {
    /// Standard deviation `σ_p` of the noise on `X` and on `Y` (m).
    pub position_std: f64,
    /// Standard deviation `σ_θ` of the noise on `θ` (rad).
    pub heading_std: f64,
    /// Continuous or wrapped heading.
    pub heading: HeadingReport,
    /// Occasional jumps.
    pub outliers: OutlierConfig,
}

impl MeasurementConfig {
    /// Checks `position_std ∈ [0, 10]` m, `heading_std ∈ [0, 1]` rad, the outliers'
    /// `probability ∈ [0, 1]`, `position_jump ∈ [0, 100]` m, `heading_jump ∈ [0, π]` rad.
    pub fn validate(&self, prefix: &str) -> Result<(), SimError> {
        let f = |name: &str| format!("{prefix}.{name}");
        check_range(&f("position_std"), self.position_std, 0.0, 10.0)?;
        check_range(&f("heading_std"), self.heading_std, 0.0, 1.0)?;
        let o = &self.outliers;
        check_range(&f("outliers.probability"), o.probability, 0.0, 1.0)?;
        check_range(&f("outliers.position_jump"), o.position_jump, 0.0, 100.0)?;
        check_range(
            &f("outliers.heading_jump"),
            o.heading_jump,
            0.0,
            std::f64::consts::PI,
        )
    }

    /// True when the reported pose is the true one.
    pub fn is_exact(&self) -> bool {
        *self == Self::default()
    }
}

/// A seeded measurement: one call of [`Measurement::measure`] per sample.
#[derive(Debug, Clone)]
pub struct Measurement {
    config: MeasurementConfig,
    noise: ChaCha8Rng,
    outliers: ChaCha8Rng,
}

impl Measurement {
    /// The measurement of `config` with the random streams of `seed` (noise and outliers on
    /// streams of their own, so that turning outliers on leaves the noise as it was).
    pub fn new(config: MeasurementConfig, seed: u64) -> Self {
        let stream = |s: u64| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(s);
            rng
        };
        Self {
            config,
            noise: stream(1),
            outliers: stream(2),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &MeasurementConfig {
        &self.config
    }

    /// The pose reported for the true pose `x`. Without noise, outliers or wrapping it is `x`
    /// itself, bit for bit.
    pub fn measure(&mut self, x: &State) -> State {
        let c = &self.config;
        let mut y = *x;
        if c.position_std > 0.0 || c.heading_std > 0.0 {
            let n: [f64; 3] = std::array::from_fn(|_| StandardNormal.sample(&mut self.noise));
            y += State::new(
                c.position_std * n[0],
                c.position_std * n[1],
                c.heading_std * n[2],
            );
        }
        let o = &c.outliers;
        if o.probability > 0.0 && unit(&mut self.outliers) < o.probability {
            let direction = std::f64::consts::TAU * unit(&mut self.outliers);
            let sign = if unit(&mut self.outliers) < 0.5 {
                -1.0
            } else {
                1.0
            };
            y += State::new(
                o.position_jump * direction.cos(),
                o.position_jump * direction.sin(),
                sign * o.heading_jump,
            );
        }
        if c.heading == HeadingReport::Wrapped {
            y[2] = wrap_angle(y[2]);
        }
        y
    }
}

/// A uniform draw in [0, 1) from 53 random bits.
fn unit<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn the_default_reports_the_true_pose_bit_for_bit() {
        let mut m = Measurement::new(MeasurementConfig::default(), 3);
        let x = State::new(1.25, -0.5, 7.0);
        assert_eq!(m.measure(&x), x);
        assert!(MeasurementConfig::default().is_exact());
    }

    #[test]
    fn a_wrapped_heading_is_in_range_and_the_same_angle() {
        let config = MeasurementConfig {
            heading: HeadingReport::Wrapped,
            ..MeasurementConfig::default()
        };
        let mut m = Measurement::new(config, 0);
        let y = m.measure(&State::new(1.0, 2.0, 3.0 * PI + 0.25));
        assert_eq!((y[0], y[1]), (1.0, 2.0));
        assert!((y[2] - (-PI + 0.25)).abs() < 1e-12, "{}", y[2]);
    }

    #[test]
    fn the_noise_has_the_configured_spread_and_is_seeded() {
        let config = MeasurementConfig {
            position_std: 0.01,
            heading_std: 0.02,
            ..MeasurementConfig::default()
        };
        let mut a = Measurement::new(config, 5);
        let mut b = Measurement::new(config, 5);
        let mut c = Measurement::new(config, 6);
        let n = 20_000;
        let mut sq = [0.0; 3];
        let mut mean = [0.0; 3];
        for _ in 0..n {
            let y = a.measure(&State::zeros());
            assert_eq!(y, b.measure(&State::zeros()));
            for i in 0..3 {
                sq[i] += y[i] * y[i];
                mean[i] += y[i];
            }
            c.measure(&State::zeros());
        }
        let std: Vec<f64> = sq.iter().map(|s| (s / n as f64).sqrt()).collect();
        assert!((std[0] / 0.01 - 1.0).abs() < 0.03, "{std:?}");
        assert!((std[1] / 0.01 - 1.0).abs() < 0.03, "{std:?}");
        assert!((std[2] / 0.02 - 1.0).abs() < 0.03, "{std:?}");
        assert!(mean.iter().all(|m| (m / n as f64).abs() < 5e-4), "{mean:?}");
        assert_ne!(
            a.measure(&State::zeros()),
            c.measure(&State::zeros()),
            "another seed, other noise"
        );
    }

    #[test]
    fn outliers_jump_by_the_given_size_at_the_given_rate() {
        let config = MeasurementConfig {
            outliers: OutlierConfig {
                probability: 0.1,
                position_jump: 0.5,
                heading_jump: 0.2,
            },
            ..MeasurementConfig::default()
        };
        let mut m = Measurement::new(config, 1);
        let n = 10_000;
        let mut jumps = 0;
        for _ in 0..n {
            let y = m.measure(&State::zeros());
            if y != State::zeros() {
                jumps += 1;
                assert!(((y[0].powi(2) + y[1].powi(2)).sqrt() - 0.5).abs() < 1e-12);
                assert!((y[2].abs() - 0.2).abs() < 1e-15);
            }
        }
        assert!((jumps as f64 / n as f64 - 0.1).abs() < 0.01, "{jumps}");
    }

    #[test]
    fn bad_values_name_the_field() {
        let bad = MeasurementConfig {
            position_std: -0.1,
            ..MeasurementConfig::default()
        };
        let e = bad.validate("plant.measurement").unwrap_err().to_string();
        assert!(e.contains("plant.measurement.position_std"), "{e}");
        let bad = MeasurementConfig {
            outliers: OutlierConfig {
                probability: 1.5,
                ..OutlierConfig::default()
            },
            ..MeasurementConfig::default()
        };
        let e = bad.validate("plant.measurement").unwrap_err().to_string();
        assert!(
            e.contains("outliers.probability") && e.contains("[0, 1]"),
            "{e}"
        );
    }
}
