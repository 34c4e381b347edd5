//! The admissible set `𝕌` of the model input `w` at one stage (eq. 40), as four linear
//! inequalities `G w ≤ h`.
//!
//! * Without an input map (`w = u = [v, δ]`): the box `|v| ≤ v_max`, `|δ| ≤ δmax`.
//! * With the input map `w = [v, v tan δ / ℓ]` (docs/design.md#input-map): `0 ≤ v ≤ v_max` and
//!   `|ω| ≤ v tan δmax / ℓ`, i.e. `−k v ± ω ≤ 0` with `k = tan δmax / ℓ`. The steering limit is
//!   linear only for forward speed, so the map restricts the robot to driving forward.
//! * With the map `w = [v cos β, v cos β tan δ / ℓ]`: the same steering cone `−k w₁ ± w₂ ≤ 0`
//!   (`δ = atan(ℓ w₂ / w₁)` as above; the cone implies `w₁ ≥ 0`), and the speed
//!   `v = √(w₁² + ℓr² w₂²) ≤ v_max`, a disc in `(w₁, ℓr w₂)` cut by the cone to the sector
//!   `|φ| ≤ βmax = atan(ℓr tan δmax / ℓ)`. Its two chords from `φ = 0` to `±βmax`,
//!   `cos(βmax/2) w₁ ± sin(βmax/2) ℓr w₂ ≤ v_max cos(βmax/2)`, are an inner polygon: exact
//!   straight ahead and at full lock, at most `1 − cos(βmax/2)` (1.4 % with the defaults) of
//!   the top speed lost in between.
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
            InputMap::RearSpeedYawRate {
                wheelbase,
                rear_axle_distance,
            } => {
                let k = limits.delta_max.tan() / wheelbase;
                let half = 0.5 * (rear_axle_distance * k).atan();
                let (c, s) = (half.cos(), half.sin() * rear_axle_distance);
                (
                    [[c, s], [c, -s], [-k, 1.0], [-k, -1.0]],
                    [limits.v_max * c, limits.v_max * c, 0.0, 0.0],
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
            InputMap::RearSpeedYawRate { .. } => {
                let v = w0.clamp(0.0, self.limits.v_max);
                let k = -self.g[2][0];
                let w = Vector2::new(v, w1.clamp(-k * v, k * v));
                // then scaled into the speed chords (a scaling stays in the cone)
                let (c, s) = (self.g[0][0], self.g[0][1]);
                let load = c * w[0] + s * w[1].abs();
                if load > self.h[0] {
                    w * (self.h[0] / load)
                } else {
                    w
                }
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

    #[test]
    fn rear_speed_map_keeps_the_box_to_within_the_chords() {
        let limits = InputLimits::default();
        let map = InputMap::RearSpeedYawRate {
            wheelbase: 0.5,
            rear_axle_distance: 0.25,
        };
        let s = InputSet::new(&limits, map);
        // the corners of the box: full speed straight and at full lock lie on the boundary
        for delta in [-limits.delta_max, 0.0, limits.delta_max] {
            let w = s.to_model(&Input::new(limits.v_max, delta));
            assert!(
                s.violation(&w).abs() < 1e-12,
                "δ = {delta}: {}",
                s.violation(&w)
            );
        }
        // every physical input of the box, shrunk by the chords' 1.4 %, is inside
        let mut lost: f64 = 0.0;
        for i in 0..=20 {
            let delta = limits.delta_max * (i as f64 / 10.0 - 1.0);
            let inside = s.to_model(&Input::new(0.986 * limits.v_max, delta));
            assert_eq!(s.violation(&inside), 0.0, "δ = {delta}");
            // and the largest admissible speed at that steering is within 1.5 % of v_max
            let w = s.to_model(&Input::new(1.0, delta));
            let scale = (0..4)
                .filter(|&r| s.h()[r] > 0.0)
                .map(|r| s.h()[r] / (s.g()[r][0] * w[0] + s.g()[r][1] * w[1]))
                .fold(f64::INFINITY, f64::min);
            lost = lost.max(1.0 - scale / limits.v_max);
            // steering past the limit is outside
            if i == 0 || i == 20 {
                let out = s.to_model(&Input::new(1.0, 1.05 * delta));
                assert!(s.violation(&out) > 0.0, "δ = {delta}");
            }
        }
        assert!(lost > 0.0 && lost < 0.015, "{lost}");
        // the clamp lands inside, with the steering's sign kept
        for w in [
            Vector2::new(3.0, 1.0),
            Vector2::new(1.5, -9.0),
            Vector2::new(-1.0, 0.2),
        ] {
            let c = s.clamp(&w);
            assert!(s.violation(&c) < 1e-12, "{w:?} → {c:?}");
            assert!(c[1] * w[1] >= 0.0);
        }
        // the physical input of a clamped point is in the box
        let u = s.to_physical(&s.clamp(&Vector2::new(2.0, 9.0)), 0.0, 1e-3);
        assert!(u[0] <= limits.v_max + 1e-12 && u[1] <= limits.delta_max + 1e-12);
    }
}
