//! Ornstein–Uhlenbeck input processes, clipped to the input box: random inputs that are smooth
//! enough to look like driving (docs/design.md#ou-process).
//!
//! Exact discretization of `dx = (μ − x)/τ dt + σ √(2/τ) dW` (stationary standard deviation `σ`):
//! `x⁺ = μ + (x − μ) a + σ √(1 − a²) ξ`, `a = exp(−dt/τ)`, `ξ ~ N(0, 1)`.
use crate::SimError;
use crate::error::{check_positive, check_range};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Parameters of one clipped Ornstein–Uhlenbeck process.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OuProcess {
    /// Smallest and largest per-trajectory mean `μ` (drawn uniformly).
    pub mean_range: [f64; 2],
    /// Stationary standard deviation `σ`.
    pub std: f64,
    /// Correlation time `τ` (s): larger is smoother.
    pub time_constant: f64,
}

impl OuProcess {
    /// Checks the fields, prefixing their names with `prefix`.
    pub fn validate(&self, prefix: &str) -> Result<(), SimError> {
        check_range(
            &format!("{prefix}.mean_range[0]"),
            self.mean_range[0],
            -100.0,
            self.mean_range[1],
        )?;
        check_range(
            &format!("{prefix}.mean_range[1]"),
            self.mean_range[1],
            self.mean_range[0],
            100.0,
        )?;
        check_range(&format!("{prefix}.std"), self.std, 0.0, 100.0)?;
        check_positive(&format!("{prefix}.time_constant"), self.time_constant, 1e4)
    }

    /// Fills `out` with one sample path at step `dt`, clipped to `[−limit, limit]`; the first
    /// value is drawn from the stationary distribution.
    pub fn sample_path<R: Rng + ?Sized>(&self, rng: &mut R, dt: f64, limit: f64, out: &mut [f64]) {
        let mean = if self.mean_range[1] > self.mean_range[0] {
            self.mean_range[0] + (self.mean_range[1] - self.mean_range[0]) * unit(rng)
        } else {
            self.mean_range[0]
        };
        let a = (-dt / self.time_constant).exp();
        let b = self.std * (1.0 - a * a).sqrt();
        let mut value = mean + self.std * normal(rng);
        for slot in out.iter_mut() {
            *slot = value.clamp(-limit, limit);
            value = mean + (value - mean) * a + b * normal(rng);
        }
    }
}

fn normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    StandardNormal.sample(rng)
}

fn unit<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    // 53 random bits to [0, 1)
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}
