//! Input limits of the robot, `|v| ≤ 1.5 m/s`, `|δ| ≤ δmax ≈ 0.6 rad`
//! (docs/design.md#input-limits).
use crate::error::check_positive;
use crate::{Input, SimError};
use serde::{Deserialize, Serialize};

/// Box limits on the inputs `u = [v, δ]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputLimits {
    /// Largest speed magnitude `|v|` (m/s).
    pub v_max: f64,
    /// Largest steering magnitude `|δ|` (rad).
    pub delta_max: f64,
}

impl Default for InputLimits {
    fn default() -> Self {
        Self {
            v_max: 1.5,
            delta_max: 0.6,
        }
    }
}

impl InputLimits {
    /// Checks both limits: `v_max ∈ (0, 10]`, `delta_max ∈ (0, 1.5]`.
    pub fn validate(&self) -> Result<(), SimError> {
        check_positive("limits.v_max", self.v_max, 10.0)?;
        check_positive("limits.delta_max", self.delta_max, 1.5)
    }

    /// Clamps an input into the box (the actuators saturate).
    pub fn clamp(&self, u: &Input) -> Input {
        Input::new(
            u[0].clamp(-self.v_max, self.v_max),
            u[1].clamp(-self.delta_max, self.delta_max),
        )
    }

    /// True when `u` is finite and inside the box (with a tolerance `tol`).
    pub fn contains(&self, u: &Input, tol: f64) -> bool {
        u.iter().all(|c| c.is_finite())
            && u[0].abs() <= self.v_max + tol
            && u[1].abs() <= self.delta_max + tol
    }
}
