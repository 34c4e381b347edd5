//! The analytic reference paths. The robot starts at the origin facing +X; every reference
//! starts elsewhere, so that every run has a transient (paper §5.2).
use super::{Path, PathSample};
use crate::SimError;
use crate::error::{check_positive, check_range};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, TAU};

/// A circle of radius `radius` around `center`, driven counter-clockwise at `speed`, starting
/// at its lowest point `(cx, cy − r)` heading +X.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Circle {
    /// Centre (m).
    pub center: [f64; 2],
    /// Radius (m).
    pub radius: f64,
    /// Speed along the path (m/s).
    pub speed: f64,
}

impl Default for Circle {
    fn default() -> Self {
        Self {
            center: [0.0, 3.0],
            radius: 2.0,
            speed: 1.0,
        }
    }
}

impl Circle {
    /// Checks `radius ∈ (0, 1e4]`, `speed ∈ (0, 100]` and a finite centre.
    pub fn validate(&self) -> Result<(), SimError> {
        check_range("reference.center[0]", self.center[0], -1e6, 1e6)?;
        check_range("reference.center[1]", self.center[1], -1e6, 1e6)?;
        check_positive("reference.radius", self.radius, 1e4)?;
        check_positive("reference.speed", self.speed, 100.0)
    }
}

impl Path for Circle {
    fn sample(&self, t: f64) -> PathSample {
        let w = self.speed / self.radius;
        let a = w * t - FRAC_PI_2;
        let (s, c) = a.sin_cos();
        let r = self.radius;
        PathSample {
            position: Vector2::new(self.center[0] + r * c, self.center[1] + r * s),
            velocity: Vector2::new(-r * w * s, r * w * c),
            acceleration: Vector2::new(-r * w * w * c, -r * w * w * s),
        }
    }
}

/// The paper's "double-shift": `X = x0 + v t`, and `Y` shifts by `offset` around `X = x0 + s1`
/// and back around `X = x0 + s2`, each shift a `tanh` of width `width`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DoubleLaneChange {
    /// Start point (m).
    pub start: [f64; 2],
    /// Forward speed `Ẋ` (m/s).
    pub speed: f64,
    /// Lateral offset of the shifted lane (m).
    pub offset: f64,
    /// Distances along X of the two shifts from the start (m).
    pub shifts: [f64; 2],
    /// Width of each shift (m): larger is gentler.
    pub width: f64,
}

impl Default for DoubleLaneChange {
    fn default() -> Self {
        Self {
            start: [1.0, 1.0],
            speed: 1.2,
            offset: 1.0,
            shifts: [8.0, 16.0],
            width: 1.5,
        }
    }
}

impl DoubleLaneChange {
    /// Checks `speed ∈ (0, 100]`, `width ∈ (0, 1e3]`, `|offset| ≤ 1e3`, `shifts` increasing.
    pub fn validate(&self) -> Result<(), SimError> {
        check_range("reference.start[0]", self.start[0], -1e6, 1e6)?;
        check_range("reference.start[1]", self.start[1], -1e6, 1e6)?;
        check_positive("reference.speed", self.speed, 100.0)?;
        check_positive("reference.width", self.width, 1e3)?;
        check_range("reference.offset", self.offset, -1e3, 1e3)?;
        check_range("reference.shifts[0]", self.shifts[0], 0.0, 1e6)?;
        check_range("reference.shifts[1]", self.shifts[1], self.shifts[0], 1e6)
    }

    /// `Y − y0` and its first two derivatives in `X` at distance `s` from the start.
    fn lateral(&self, s: f64) -> (f64, f64, f64) {
        let mut y = (0.0, 0.0, 0.0);
        for (centre, sign) in [(self.shifts[0], 1.0), (self.shifts[1], -1.0)] {
            let z = (s - centre) / self.width;
            let th = z.tanh();
            let sech2 = 1.0 - th * th;
            let a = sign * self.offset / 2.0;
            y.0 += a * (1.0 + th);
            y.1 += a * sech2 / self.width;
            y.2 += a * (-2.0 * th * sech2) / (self.width * self.width);
        }
        y
    }
}

impl Path for DoubleLaneChange {
    fn sample(&self, t: f64) -> PathSample {
        let v = self.speed;
        let s = v * t;
        let (y, dy, ddy) = self.lateral(s);
        PathSample {
            position: Vector2::new(self.start[0] + s, self.start[1] + y),
            velocity: Vector2::new(v, dy * v),
            acceleration: Vector2::new(0.0, ddy * v * v),
        }
    }
}

/// A square of side `side` with corners rounded to `corner_radius`, its lower-left corner at
/// `corner`, driven counter-clockwise at `speed`, starting on the bottom side at `start_offset`
/// from the corner.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Square {
    /// Lower-left corner of the (unrounded) square (m).
    pub corner: [f64; 2],
    /// Side length (m).
    pub side: f64,
    /// Radius of the rounded corners (m).
    pub corner_radius: f64,
    /// Speed (m/s).
    pub speed: f64,
    /// Start on the bottom side, measured from the lower-left corner (m).
    pub start_offset: f64,
}

impl Default for Square {
    fn default() -> Self {
        Self {
            corner: [-1.0, 1.0],
            side: 4.0,
            corner_radius: 1.0,
            speed: 0.8,
            start_offset: 1.0,
        }
    }
}

impl Square {
    /// Checks `side > 0`, `corner_radius ∈ (0, side/2]`, `speed ∈ (0, 100]`,
    /// `start_offset ∈ [corner_radius, side − corner_radius]`.
    pub fn validate(&self) -> Result<(), SimError> {
        check_range("reference.corner[0]", self.corner[0], -1e6, 1e6)?;
        check_range("reference.corner[1]", self.corner[1], -1e6, 1e6)?;
        check_positive("reference.side", self.side, 1e4)?;
        check_positive(
            "reference.corner_radius",
            self.corner_radius,
            self.side / 2.0,
        )?;
        check_positive("reference.speed", self.speed, 100.0)?;
        check_range(
            "reference.start_offset",
            self.start_offset,
            self.corner_radius,
            self.side - self.corner_radius,
        )
    }
}

impl Path for Square {
    fn sample(&self, t: f64) -> PathSample {
        let r = self.corner_radius;
        let straight = self.side - 2.0 * r;
        let arc = FRAC_PI_2 * r;
        let edge = straight + arc; // one straight and the corner after it
        let perimeter = 4.0 * edge;
        let s = (self.start_offset - r + self.speed * t).rem_euclid(perimeter);
        let side_index = ((s / edge).floor() as usize).min(3);
        let along = s - side_index as f64 * edge;
        // local frame of the bottom side, rotated by side_index · 90°
        let (lp, lv, la) = if along < straight {
            (
                Vector2::new(r + along, 0.0),
                Vector2::new(self.speed, 0.0),
                Vector2::zeros(),
            )
        } else {
            let phi = (along - straight) / r; // 0..π/2 around the corner centre (side − r, r)
            let w = self.speed / r;
            let (sn, cs) = (phi - FRAC_PI_2).sin_cos();
            (
                Vector2::new(self.side - r + r * cs, r + r * sn),
                Vector2::new(-r * w * sn, r * w * cs),
                Vector2::new(-r * w * w * cs, -r * w * w * sn),
            )
        };
        let rot = nalgebra::Rotation2::new(side_index as f64 * FRAC_PI_2);
        // rotating the bottom side's frame about the square's centre gives the other sides
        let centre = Vector2::new(self.side / 2.0, self.side / 2.0);
        let p = rot * (lp - centre) + centre;
        PathSample {
            position: p + Vector2::new(self.corner[0], self.corner[1]),
            velocity: rot * lv,
            acceleration: rot * la,
        }
    }
}

/// A figure eight (lemniscate of Gerono) centred at `center`:
/// `X = cx + a sin(ω t)`, `Y = cy + (a/2) sin(2 ω t)`, with `ω` set so that the mean speed is
/// about `speed`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FigureEight {
    /// Centre (m).
    pub center: [f64; 2],
    /// Half-width `a` (m).
    pub half_width: f64,
    /// Approximate mean speed (m/s).
    pub speed: f64,
}

impl Default for FigureEight {
    fn default() -> Self {
        Self {
            center: [1.0, 1.0],
            half_width: 5.0,
            speed: 1.0,
        }
    }
}

impl FigureEight {
    /// Checks `half_width ∈ (0, 1e4]`, `speed ∈ (0, 100]`.
    pub fn validate(&self) -> Result<(), SimError> {
        check_range("reference.center[0]", self.center[0], -1e6, 1e6)?;
        check_range("reference.center[1]", self.center[1], -1e6, 1e6)?;
        check_positive("reference.half_width", self.half_width, 1e4)?;
        check_positive("reference.speed", self.speed, 100.0)
    }

    /// Angular rate `ω` of the parametrization (rad/s).
    pub fn omega(&self) -> f64 {
        // the lemniscate's length is about 6.1 a per period 2π/ω
        const LENGTH_PER_HALF_WIDTH: f64 = 6.097;
        TAU * self.speed / (LENGTH_PER_HALF_WIDTH * self.half_width)
    }
}

impl Path for FigureEight {
    fn sample(&self, t: f64) -> PathSample {
        let a = self.half_width;
        let w = self.omega();
        let (s1, c1) = (w * t).sin_cos();
        let (s2, c2) = (2.0 * w * t).sin_cos();
        PathSample {
            position: Vector2::new(self.center[0] + a * s1, self.center[1] + a / 2.0 * s2),
            velocity: Vector2::new(a * w * c1, a * w * c2),
            acceleration: Vector2::new(-a * w * w * s1, -2.0 * a * w * w * s2),
        }
    }
}
