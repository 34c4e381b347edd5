//! Bicycle parameters: the simulated robot's and the controller's belief.
use crate::SimError;
use crate::error::{check_positive, check_range};
use serde::{Deserialize, Serialize};

/// Geometric and handling parameters of the kinematic bicycle of docs/design.md#plant-parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BicycleParams {
    /// Wheelbase `ℓ` (m).
    pub wheelbase: f64,
    /// Distance `ℓr` from the rear axle to the reference point (m); sets the slip angle
    /// `β = atan(ℓr tan δ / ℓ)`.
    pub rear_axle_distance: f64,
    /// Understeer gain `K` (s²/m²): yaw rate `v cos β tan δ / (ℓ (1 + K v²))`.
    pub understeer_gain: f64,
}

impl BicycleParams {
    /// The simulated robot's true parameters, which the controller is not told.
    pub const fn plant() -> Self {
        Self {
            wheelbase: 0.55,
            rear_axle_distance: 0.30,
            understeer_gain: 0.05,
        }
    }

    /// The parameters the controller believes (used for references and linearization).
    pub const fn nominal() -> Self {
        Self {
            wheelbase: 0.50,
            rear_axle_distance: 0.25,
            understeer_gain: 0.0,
        }
    }

    /// Checks `wheelbase ∈ (0, 10]`, `rear_axle_distance ∈ [0, wheelbase]`,
    /// `understeer_gain ∈ [0, 10]`.
    pub fn validate(&self, prefix: &str) -> Result<(), SimError> {
        check_positive(&format!("{prefix}.wheelbase"), self.wheelbase, 10.0)?;
        check_range(
            &format!("{prefix}.rear_axle_distance"),
            self.rear_axle_distance,
            0.0,
            self.wheelbase,
        )?;
        check_range(
            &format!("{prefix}.understeer_gain"),
            self.understeer_gain,
            0.0,
            10.0,
        )
    }

    /// Slip angle `β = atan(ℓr tan δ / ℓ)`.
    pub fn slip_angle(&self, delta: f64) -> f64 {
        (self.rear_axle_distance * delta.tan() / self.wheelbase).atan()
    }

    /// Yaw rate `θ̇ = v cos β tan δ / (ℓ (1 + K v²))`.
    pub fn yaw_rate(&self, v: f64, delta: f64) -> f64 {
        let beta = self.slip_angle(delta);
        v * beta.cos() * delta.tan() / (self.wheelbase * (1.0 + self.understeer_gain * v * v))
    }
}

impl Default for BicycleParams {
    fn default() -> Self {
        Self::plant()
    }
}
