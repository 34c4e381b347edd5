//! The admissible set `𝕌` of the model input `w` at one stage (eq. 40), as four linear
//! inequalities `G w ≤ h`.
//!
//! * Without an input map (`w = u = [v, δ]`): the box `|v| ≤ v_max`, `|δ| ≤ δmax`.
//! * With the input map `w = [v, v tan δ / ℓ]` (docs/design.md#input-map): `0 ≤ v ≤ v_max` and
//!   `|ω| ≤ v tan δmax / ℓ`, i.e. `−k v ± ω ≤ 0` with `k = tan δmax / ℓ`. The steering limit is
//!   linear only for forward speed, so the map restricts the robot to driving forward.
use koopman::InputMap;
use nalgebra::Vector2;
use sim::{Input, InputLimits};

/// `𝕌 = {w : G w ≤ h}` (four rows) and the maps between `w` and the physical `u`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputSet {
    g: [[f64; 2]; 4],
    h: [f64; 4],
    map: InputMap,
    limits: InputLimits,
}

impl InputSet {
    /// The set for the physical `limits` seen through the model's input map.
    pub fn new(limits: &InputLimits, map: InputMap) -> Self {
        let (g, h) = match map {
            InputMap::Identity => (
                [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]],
                [
                    limits.v_max,
                    limits.v_max,
                    limits.delta_max,
                    limits.delta_max,
                ],
            ),
            InputMap::SpeedYawRate { wheelbase } => {
                let k = limits.delta_max.tan() / wheelbase;
                (
                    [[1.0, 0.0], [-1.0, 0.0], [-k, 1.0], [-k, -1.0]],
                    [limits.v_max, 0.0, 0.0, 0.0],
                )
            }
        };
        Self {
            g,
            h,
            map,
            limits: *limits,
        }
    }

    /// Rows of `G`.
    pub fn g(&self) -> &[[f64; 2]; 4] {
        &self.g
    }

    /// `h`.
    pub fn h(&self) -> &[f64; 4] {
        &self.h
    }

    /// The largest violation `max(G w − h, 0)`.
    pub fn violation(&self, w: &Vector2<f64>) -> f64 {
        (0..4)
            .map(|r| self.g[r][0] * w[0] + self.g[r][1] * w[1] - self.h[r])
            .fold(0.0, f64::max)
    }

    /// A point of `𝕌` near `w`: speed clamped first, then the second component into the
    /// interval the speed allows. Non-finite components become 0.
    pub fn clamp(&self, w: &Vector2<f64>) -> Vector2<f64> {
        let f = |v: f64| if v.is_finite() { v } else { 0.0 };
        let (w0, w1) = (f(w[0]), f(w[1]));
        match self.map {
            InputMap::Identity => Vector2::new(
                w0.clamp(-self.limits.v_max, self.limits.v_max),
                w1.clamp(-self.limits.delta_max, self.limits.delta_max),
            ),
            InputMap::SpeedYawRate { .. } => {
                let v = w0.clamp(0.0, self.limits.v_max);
                let k = -self.g[2][0];
                Vector2::new(v, w1.clamp(-k * v, k * v))
            }
        }
    }

    /// The model input of a physical input, `w = g(u)`.
    pub fn to_model(&self, u: &Input) -> Vector2<f64> {
        self.map.to_model(u)
    }

    /// The physical input of a model input, `u = g⁻¹(w)` (holding `previous_delta` below
    /// `speed_epsilon`), clamped to the physical limits.
    pub fn to_physical(&self, w: &Vector2<f64>, previous_delta: f64, speed_epsilon: f64) -> Input {
        self.limits
            .clamp(&self.map.to_physical(w, previous_delta, speed_epsilon))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_without_a_map() {
        let s = InputSet::new(&InputLimits::default(), InputMap::Identity);
        assert_eq!(s.violation(&Vector2::new(1.5, -0.6)), 0.0);
        assert!((s.violation(&Vector2::new(-1.7, 0.0)) - 0.2).abs() < 1e-12);
        assert_eq!(s.clamp(&Vector2::new(3.0, -1.0)), Vector2::new(1.5, -0.6));
    }

    #[test]
    fn steering_cone_with_the_map_matches_the_steering_limit() {
        let limits = InputLimits::default();
        let l = 0.5;
        let s = InputSet::new(&limits, InputMap::SpeedYawRate { wheelbase: l });
        for v in [0.1, 0.7, 1.5] {
            // steering exactly at the limit lies on the boundary
            let w = s.to_model(&Input::new(v, limits.delta_max));
            assert!(s.violation(&w).abs() < 1e-12);
            let w_in = s.to_model(&Input::new(v, 0.9 * limits.delta_max));
            assert_eq!(s.violation(&w_in), 0.0);
            let w_out = s.to_model(&Input::new(v, -1.1 * limits.delta_max));
            assert!(s.violation(&w_out) > 0.0);
            // and maps back
            let u = s.to_physical(&w, 0.0, 1e-3);
            assert!((u[1] - limits.delta_max).abs() < 1e-12);
        }
        assert!(s.violation(&Vector2::new(-0.1, 0.0)) > 0.0, "forward only");
        let c = s.clamp(&Vector2::new(1.0, 50.0));
        assert!(s.violation(&c) < 1e-12 && c[1] > 0.0);
        // a standstill holds the steering
        assert_eq!(s.to_physical(&Vector2::new(0.0, 0.0), 0.3, 1e-3)[1], 0.3);
    }
}
