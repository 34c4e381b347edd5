//! A steady-state Kalman filter of the measured pose (docs/design.md, "The pose filter").
//!
//! A noisy pose `y_k = x_k + v_k`, `v_k ~ N(0, diag(σ_p², σ_p², σ_θ²))`, reaches the plan
//! through the state its prediction starts from, and the self-trigger's tube check through the
//! distance to the plan. The controller knows more than `y_k`: the model's one-step prediction
//! from the previous estimate with the actuators' value that acted, plus the observer's `d̂`,
//!
//! ```text
//! x̂⁻_k = C(A φ(x̂_{k−1}) + B w_{k−1}) + d̂_{k−1}
//! ```
//!
//! Per channel (X, Y, θ) the filter blends the two with the steady-state Kalman gain of a
//! random walk `x_{k+1} = x̂⁻-step + w_k`, `w_k ~ N(0, q)`, measured as `y_k = x_k + v_k`,
//! `v_k ~ N(0, r)`:
//!
//! ```text
//! x̂_k = x̂⁻_k + L (y_k − x̂⁻_k)            (θ: the innovation wrapped to [−π, π))
//! P⁻  = (q + √(q² + 4 q r)) / 2,   L = P⁻ / (P⁻ + r),   equivalently  L² / (1 − L) = q / r
//! ```
//!
//! (`P⁻` is the Riccati equation's fixed point, `P⁻ = P + q` with `P = P⁻ r / (P⁻ + r)`.) The
//! estimate's error variance is `P = (1 − L) P⁻ = L r`: with `r = (1 cm)²` and `q = (1 mm)²`,
//! `L = 0.095` and the error falls from 10 to 3.1 mm. A channel with `r = 0` (an exact
//! measurement) passes `y_k` through bit for bit, and so does a filter that is switched off or
//! has no prediction yet (the first sample, or after a non-finite one).
//! Fixed size, no allocation.
use crate::EsoError;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// `[observer.filter]`: the pose filter. It acts on the channels whose measurement noise
/// (`[observer.eso] measurement_noise`) is non-zero; with the default (an exact pose) it does
/// nothing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseFilterConfig {
    /// Filter the pose when its noise is known (default); false passes the measured pose on.
    pub enabled: bool,
    /// What the one-step prediction `x̂⁻` misses per step, standard deviations
    /// `[q_p (m), q_θ (rad)]`: the process noise of the module docs (`q = q_p²`, `q_θ²`).
    pub process_noise: [f64; 2],
    /// Estimate the disturbance together with the pose in one Kalman filter
    /// ([`crate::joint`], default): the observer's `d̂` then comes from the innovation of the
    /// measured pose itself, with jumps detected; false filters the pose first and lets the
    /// observer read the filtered pose (the cascade, slower after a step in the disturbance).
    /// Used when the observer is on and both noise levels are non-zero.
    pub joint: bool,
}

/// The default process noise: 1 mm and 1 mrad per step. The observer's `d̂` takes up what
/// the model misses on average; what is left is how fast that changes, and the two-frame
/// filter's world part assumes a random walk of 1 mm per step too
/// (`observer::TWO_FRAME_WORLD_NOISE`). The runs that chose it are in docs/results.md.
pub const DEFAULT_PROCESS_NOISE: [f64; 2] = [1e-3, 1e-3];

impl Default for PoseFilterConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            process_noise: DEFAULT_PROCESS_NOISE,
            joint: true,
        }
    }
}

impl PoseFilterConfig {
    /// Checks `process_noise[i] ∈ (0, 1]`, naming the field.
    pub fn validate(&self) -> Result<(), EsoError> {
        for (i, q) in self.process_noise.iter().enumerate() {
            if !(q.is_finite() && *q > 0.0 && *q <= 1.0) {
                return Err(EsoError::invalid(
                    format!("filter.process_noise[{i}]"),
                    q,
                    "(0, 1] (a standard deviation per step: m, then rad)",
                ));
            }
        }
        Ok(())
    }
}

/// The steady-state Kalman gain `L = P⁻ / (P⁻ + r)` of a random walk with process variance
/// `q > 0` measured with variance `r ≥ 0` (module docs); 1 for `r = 0`.
pub fn steady_state_gain(q: f64, r: f64) -> f64 {
    if r <= 0.0 {
        return 1.0;
    }
    let p_prior = 0.5 * (q + (q * q + 4.0 * q * r).sqrt());
    p_prior / (p_prior + r)
}

/// `a` wrapped to `[−π, π)`.
fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// The pose filter's state: the gains per channel and the prediction for the next sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseFilter {
    /// `L` per channel (X, Y, θ); 1 passes the measurement through.
    gain: Vector3<f64>,
    /// `x̂⁻` for the next sample, when there is one.
    prior: Option<Vector3<f64>>,
}

impl PoseFilter {
    /// The filter of `config` for a pose measured with the standard deviations
    /// `measurement_noise = [σ_p, σ_θ]`.
    pub fn new(config: &PoseFilterConfig, measurement_noise: [f64; 2]) -> Result<Self, EsoError> {
        config.validate()?;
        let [qp, qt] = config.process_noise;
        let [sp, st] = measurement_noise;
        let gain = if config.enabled {
            let lp = steady_state_gain(qp * qp, sp * sp);
            Vector3::new(lp, lp, steady_state_gain(qt * qt, st * st))
        } else {
            Vector3::from_element(1.0)
        };
        Ok(Self { gain, prior: None })
    }

    /// The gains `L` (X, Y, θ).
    pub fn gain(&self) -> &Vector3<f64> {
        &self.gain
    }

    /// True when some channel is filtered (a gain below 1).
    pub fn is_active(&self) -> bool {
        self.gain.iter().any(|l| *l < 1.0)
    }

    /// Forgets the prediction: the next sample passes through.
    pub fn reset(&mut self) {
        self.prior = None;
    }

    /// The estimate `x̂_k` from the measured `y` (heading continuous) and the prediction
    /// handed to [`PoseFilter::predict`] at the last step, which it uses up. Without one, or
    /// for a non-finite `y`, `y` itself.
    pub fn correct(&mut self, y: &Vector3<f64>) -> Vector3<f64> {
        let Some(prior) = self.prior.take() else {
            return *y;
        };
        if !y.iter().all(|v| v.is_finite()) {
            return *y;
        }
        let mut x = *y;
        for i in 0..3 {
            let l = self.gain[i];
            if l < 1.0 {
                let innovation = if i == 2 {
                    wrap(y[i] - prior[i])
                } else {
                    y[i] - prior[i]
                };
                x[i] = prior[i] + l * innovation;
            }
        }
        x
    }

    /// The prediction `x̂⁻_{k+1}` for the next sample (module docs); a non-finite one is
    /// ignored (the next sample then passes through). Does nothing when the filter is off.
    pub fn predict(&mut self, prior: &Vector3<f64>) {
        self.prior = (self.is_active() && prior.iter().all(|v| v.is_finite())).then_some(*prior);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filter(q: [f64; 2], sigma: [f64; 2]) -> PoseFilter {
        let config = PoseFilterConfig {
            enabled: true,
            process_noise: q,
            joint: false,
        };
        PoseFilter::new(&config, sigma).unwrap()
    }

    /// By hand: q = 1e-6, r = 1e-4 gives P⁻ = (1e-6 + √(1e-12 + 4e-10))/2 = 1.0512492e-5,
    /// L = 0.0951249; q/r = 2 gives L² = 2 (1 − L), L = √3 − 1.
    #[test]
    fn the_gain_is_the_riccati_fixed_points() {
        let l = steady_state_gain(1e-6, 1e-4);
        assert!((l - 0.095_124_921_972_503_9).abs() < 1e-12, "{l}");
        assert!((l * l / (1.0 - l) - 1e-2).abs() < 1e-12);
        assert!((steady_state_gain(2.0, 1.0) - (3f64.sqrt() - 1.0)).abs() < 1e-15);
        assert_eq!(steady_state_gain(1e-6, 0.0), 1.0);
        // the fixed point: P⁻ = P + q with P = P⁻ r / (P⁻ + r)
        let (q, r) = (4e-7, 2.5e-5);
        let l = steady_state_gain(q, r);
        let p_prior = l * r / (1.0 - l);
        let p = p_prior * r / (p_prior + r);
        assert!((p + q - p_prior).abs() < 1e-18);
    }

    /// One step by hand: prediction (1, 2, 0.5), measurement (1.1, 1.9, 0.6), gains
    /// L_p = √3 − 1 (q/r = 2), L_θ = 1/2 (q/r = 1/2: L² = (1 − L)/2).
    #[test]
    fn one_step_blends_the_prediction_and_the_measurement() {
        let mut f = filter([2f64.sqrt() * 0.01, 0.01], [0.01, 2f64.sqrt() * 0.01]);
        let lp = 3f64.sqrt() - 1.0;
        assert!((f.gain()[0] - lp).abs() < 1e-12 && (f.gain()[2] - 0.5).abs() < 1e-12);
        let y = Vector3::new(1.1, 1.9, 0.6);
        assert_eq!(f.correct(&y), y, "no prediction yet: the measurement");
        f.predict(&Vector3::new(1.0, 2.0, 0.5));
        let x = f.correct(&y);
        let want = Vector3::new(1.0 + 0.1 * lp, 2.0 - 0.1 * lp, 0.55);
        assert!((x - want).norm() < 1e-12, "{x:?}");
        // the prediction is used once
        assert_eq!(f.correct(&y), y);
    }

    /// The innovation of the heading is wrapped: a measurement 2π away from the continuous
    /// one gives the same estimate, next to the prediction.
    #[test]
    fn the_heading_survives_the_wrap() {
        let mut f = filter([1e-3, 1e-3], [0.01, 0.01]);
        let prior = Vector3::new(0.0, 0.0, 3.13);
        f.predict(&prior);
        let continuous = f.correct(&Vector3::new(0.0, 0.0, 3.15));
        f.predict(&prior);
        let wrapped = f.correct(&Vector3::new(0.0, 0.0, 3.15 - 2.0 * PI));
        assert!((continuous[2] - wrapped[2]).abs() < 1e-12);
        let l = f.gain()[2];
        assert!((continuous[2] - (3.13 + 0.02 * l)).abs() < 1e-12);
    }

    #[test]
    fn an_exact_or_disabled_or_non_finite_measurement_passes_through() {
        let y = Vector3::new(0.3, -0.2, 7.0);
        let prior = Vector3::new(0.0, 0.0, 7.1);
        let mut exact = filter([1e-3, 1e-3], [0.0, 0.0]);
        assert!(!exact.is_active());
        exact.predict(&prior);
        assert_eq!(exact.correct(&y), y);
        let off = PoseFilterConfig {
            enabled: false,
            ..PoseFilterConfig::default()
        };
        let mut off = PoseFilter::new(&off, [0.01, 0.01]).unwrap();
        off.predict(&prior);
        assert_eq!(off.correct(&y), y);
        // only the noisy channel is filtered
        let mut heading_only = filter([1e-3, 1e-3], [0.0, 0.01]);
        heading_only.predict(&prior);
        let x = heading_only.correct(&y);
        assert_eq!((x[0], x[1]), (y[0], y[1]));
        assert!(x[2] > y[2]);
        let mut f = filter([1e-3, 1e-3], [0.01, 0.01]);
        f.predict(&prior);
        let bad = Vector3::new(f64::NAN, 0.0, 0.0);
        assert!(f.correct(&bad)[0].is_nan());
        f.predict(&Vector3::new(f64::INFINITY, 0.0, 0.0));
        assert_eq!(f.correct(&y), y);
    }

    /// Noise about a path the prediction follows: the estimate's error is about √(L r).
    #[test]
    fn the_error_falls_to_the_steady_state_variance() {
        let (q, sigma) = (1e-3, 0.01);
        let mut f = filter([q, q], [sigma, sigma]);
        let l = f.gain()[0];
        // a deterministic, roughly white sequence of ± σ √3 (uniform variance σ²)
        let mut seed: u64 = 12345;
        let mut noise = || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * sigma * 3f64.sqrt()
        };
        let (mut sum, mut sum_raw, n) = (0.0, 0.0, 20_000);
        for k in 0..n {
            let truth = Vector3::new(0.01 * k as f64, 1.0, 0.001 * k as f64);
            let y = truth + Vector3::new(noise(), noise(), noise());
            let x = f.correct(&y);
            f.predict(&(truth + Vector3::new(0.01, 0.0, 0.001) + (x - truth)));
            sum += (x[0] - truth[0]).powi(2);
            sum_raw += (y[0] - truth[0]).powi(2);
        }
        let (rms, raw) = ((sum / n as f64).sqrt(), (sum_raw / n as f64).sqrt());
        // the prediction carries the estimate's own error forward, the process is exact:
        // the error is an AR(1) with pole 1 − L, variance L² r / (1 − (1 − L)²)
        let want = (l * l * sigma * sigma / (1.0 - (1.0 - l).powi(2))).sqrt();
        assert!((rms / want - 1.0).abs() < 0.05, "{rms} vs {want}");
        assert!(rms < 0.3 * raw, "{rms} vs {raw}");
    }

    #[test]
    fn validate_names_the_field() {
        PoseFilterConfig::default().validate().unwrap();
        let bad = PoseFilterConfig {
            process_noise: [1e-3, 0.0],
            ..PoseFilterConfig::default()
        };
        let e = bad.validate().unwrap_err().to_string();
        assert!(
            e.contains("filter.process_noise[1]") && e.contains("(0, 1]"),
            "{e}"
        );
        let text = r#"{"enabled": true, "process_noise": [0.001, 0.001], "gain": 1}"#;
        assert!(serde_json::from_str::<PoseFilterConfig>(text).is_err());
    }
}
