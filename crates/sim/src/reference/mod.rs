//! Reference trajectories: `x_r(t)` with a continuous heading and the nominal feed-forward
//! `u_r(t)` (docs/design.md#references).
//!
//! Each reference is a smooth path `p(t) = (X(t), Y(t))` with known first and second
//! derivatives ([`Path`]). From them, with the parameters `ℓ, ℓr, K` the reference is sampled
//! for (the nominal ones for the learned controller; `K = 0` there):
//!
//! ```text
//! v_r = |ṗ|,   κ = (Ẋ Ÿ − Ẏ Ẍ) / |ṗ|³,   g = 1 + K v_r²,   β_r = asin(ℓr κ g),
//! δ_r = atan(ℓ κ g / cos β_r),   θ_r = atan2(Ẏ, Ẋ) − β_r   (unwrapped)
//! ```
//!
//! These follow from the plant of docs/design.md#plant: the velocity points along `θ + β`, and in a
//! steady turn the path curvature is `θ̇ / v = cos β tan δ / (ℓ g)`, so `tan δ = ℓ κ g / cos β`;
//! with `tan β = ℓr tan δ / ℓ` that is `tan β = ℓr κ g / cos β`, i.e. `sin β = ℓr κ g`. For `K = 0`
//! (`g = 1` exactly) the numbers are bit for bit those of the nominal (docs/design.md#references)
//! `β_r = asin(ℓr κ)`, `δ_r = atan(ℓ κ / cos β_r)`.
pub mod csv;
mod paths;
mod points;

pub use paths::{Circle, DoubleLaneChange, FigureEight, Square};
pub use points::{PointsPath, parse_points_csv};

use crate::error::{check_positive, check_range};
use crate::{BicycleParams, Input, InputLimits, SimError, State, unwrap_angle};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// Position and its first two time derivatives at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSample {
    /// Position `p` (m).
    pub position: Vector2<f64>,
    /// Velocity `ṗ` (m/s).
    pub velocity: Vector2<f64>,
    /// Acceleration `p̈` (m/s²).
    pub acceleration: Vector2<f64>,
}

/// A planar path parametrized by time.
pub trait Path {
    /// The path at time `t ≥ 0`.
    fn sample(&self, t: f64) -> PathSample;
}

/// One point of a reference trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferencePoint {
    /// Time (s).
    pub t: f64,
    /// Reference state `x_r = [X_r, Y_r, θ_r]`, heading unwrapped.
    pub state: State,
    /// Feed-forward input `u_r = [v_r, δ_r]` of the nominal model.
    pub input: Input,
    /// Path curvature `κ` (1/m).
    pub curvature: f64,
}

impl ReferencePoint {
    /// The point held after the reference ends: the same pose, zero speed, steering and
    /// curvature (time unchanged).
    pub fn held(&self) -> Self {
        Self {
            input: Input::zeros(),
            curvature: 0.0,
            ..*self
        }
    }
}

/// Point `i` of a controller's reference window, or past its end the last point held
/// ([`ReferencePoint::held`]): what every controller and the trajectory itself read beyond the
/// end. `window` must not be empty.
pub fn window_point(window: &[ReferencePoint], i: usize) -> ReferencePoint {
    match window.get(i) {
        Some(p) => *p,
        None => window[window.len() - 1].held(),
    }
}

/// A reference sampled at a fixed step, ready for a controller.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceTrajectory {
    /// Sample time (s).
    pub dt: f64,
    /// Points at `t = k dt`, `k = 0, 1, …`.
    pub points: Vec<ReferencePoint>,
}

impl ReferenceTrajectory {
    /// Point `k`; beyond the end the last point is held with zero speed and steering.
    pub fn at(&self, k: usize) -> ReferencePoint {
        match self.points.get(k) {
            Some(p) => *p,
            None => ReferencePoint {
                t: k as f64 * self.dt,
                ..window_point(&self.points, k)
            },
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// Which reference to follow, with its geometry (one TOML table, `kind = "circle"`, …).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ReferenceConfig {
    /// A circle driven counter-clockwise at constant speed.
    Circle(Circle),
    /// The paper's "double-shift": two smooth lane changes.
    DoubleLaneChange(DoubleLaneChange),
    /// A square with rounded corners (not in the training distribution).
    Square(Square),
    /// A figure eight (lemniscate of Gerono).
    FigureEight(FigureEight),
    /// A path through `(t, X, Y)` points: a centripetal Catmull–Rom curve timed by a monotone
    /// cubic ([`PointsPath`]).
    Points {
        /// The points, times strictly increasing.
        points: Vec<[f64; 3]>,
    },
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        ReferenceConfig::Circle(Circle::default())
    }
}

impl ReferenceConfig {
    /// The reference named on the command line: `circle`, `double-lane-change`, `square` or
    /// `figure-eight`, with default geometry. (Points come from [`parse_points_csv`].)
    pub fn by_name(name: &str) -> Result<Self, SimError> {
        Ok(match name {
            "circle" => ReferenceConfig::Circle(Circle::default()),
            "double-lane-change" | "lane-change" => {
                ReferenceConfig::DoubleLaneChange(DoubleLaneChange::default())
            }
            "square" => ReferenceConfig::Square(Square::default()),
            "figure-eight" => ReferenceConfig::FigureEight(FigureEight::default()),
            other => {
                return Err(SimError::invalid(
                    "reference",
                    format!("`{other}`"),
                    "circle, double-lane-change, square, figure-eight or csv:PATH",
                ));
            }
        })
    }

    /// The reference `name` ([`ReferenceConfig::by_name`]) sampled at `dt` for `duration` with
    /// the nominal parameters and the default limits: what the controllers' tests and benchmarks
    /// follow.
    pub fn nominal_trajectory(
        name: &str,
        dt: f64,
        duration: f64,
    ) -> Result<ReferenceTrajectory, SimError> {
        Self::by_name(name)?.build()?.sample(
            dt,
            duration,
            &BicycleParams::nominal(),
            &InputLimits::default(),
        )
    }

    /// Checks the geometry.
    pub fn validate(&self) -> Result<(), SimError> {
        self.build().map(|_| ())
    }

    /// Builds the path.
    pub fn build(&self) -> Result<Reference, SimError> {
        let path: Box<dyn Path + Send + Sync> = match self {
            ReferenceConfig::Circle(c) => {
                c.validate()?;
                Box::new(*c)
            }
            ReferenceConfig::DoubleLaneChange(c) => {
                c.validate()?;
                Box::new(*c)
            }
            ReferenceConfig::Square(c) => {
                c.validate()?;
                Box::new(*c)
            }
            ReferenceConfig::FigureEight(c) => {
                c.validate()?;
                Box::new(*c)
            }
            ReferenceConfig::Points { points } => Box::new(PointsPath::new(points)?),
        };
        Ok(Reference { path })
    }
}

/// A reference path, to be sampled into a [`ReferenceTrajectory`].
pub struct Reference {
    path: Box<dyn Path + Send + Sync>,
}

impl std::fmt::Debug for Reference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Reference")
    }
}

impl Reference {
    /// The raw path sample at `t`.
    pub fn path_sample(&self, t: f64) -> PathSample {
        self.path.sample(t)
    }

    /// Where the path asks for more than the input box `limits` gives, sampled at `t = k dt`
    /// for `t ∈ [0, duration]` as [`Reference::sample`] does: a speed `|ṗ| > v_max`, or a
    /// steering `δ = atan(ℓ κ g / cos β)` beyond `delta_max` for the curvature `κ` at the
    /// (clamped) speed (an impossible slip `|ℓr κ g| > 1` counts as `δ = π/2`). One sentence for
    /// each, with the first time and the largest demand; empty when the box suffices. The
    /// sampled reference clamps both, so a robot that follows it falls behind or cuts the turn.
    pub fn input_box_warnings(
        &self,
        dt: f64,
        duration: f64,
        nominal: &BicycleParams,
        limits: &InputLimits,
    ) -> Result<Vec<String>, SimError> {
        check_positive("dt", dt, 10.0)?;
        check_range("duration", duration, 0.0, 1e6)?;
        let n = (duration / dt).round() as usize + 1;
        // (first time, time of the largest, largest, curvature and speed there)
        let mut speed: Option<(f64, f64, f64)> = None;
        let mut steer: Option<(f64, f64, f64, f64, f64)> = None;
        for k in 0..n {
            let t = k as f64 * dt;
            let s = self.path.sample(t);
            let v = s.velocity.norm();
            if v > limits.v_max * (1.0 + 1e-9) {
                let e = speed.get_or_insert((t, t, v));
                if v > e.2 * (1.0 + 1e-9) {
                    (e.1, e.2) = (t, v);
                }
            }
            if v <= 1e-9 {
                continue;
            }
            let kappa =
                (s.velocity.x * s.acceleration.y - s.velocity.y * s.acceleration.x) / v.powi(3);
            let v_r = v.min(limits.v_max);
            let g = 1.0 + nominal.understeer_gain * v_r * v_r;
            let slip = nominal.rear_axle_distance * kappa * g;
            let delta = if slip.abs() > 1.0 {
                std::f64::consts::FRAC_PI_2
            } else {
                (nominal.wheelbase * kappa * g / slip.asin().cos())
                    .atan()
                    .abs()
            };
            if delta > limits.delta_max * (1.0 + 1e-9) {
                let e = steer.get_or_insert((t, t, delta, kappa, v_r));
                if delta > e.2 * (1.0 + 1e-9) {
                    *e = (e.0, t, delta, kappa, v_r);
                }
            }
        }
        let mut out = Vec::new();
        if let Some((first, t, v)) = speed {
            out.push(format!(
                "the reference asks for more speed than v_max = {} m/s from t = {first:.2} s, up to {v:.3} m/s at t = {t:.2} s: the speed is clamped and the robot falls behind",
                limits.v_max
            ));
        }
        if let Some((first, t, delta, kappa, v)) = steer {
            out.push(format!(
                "the reference asks for more steering than delta_max = {} rad from t = {first:.2} s, up to {delta:.3} rad at t = {t:.2} s (curvature {kappa:.3} 1/m at {v:.3} m/s): the steering is clamped and the robot cuts the turn",
                limits.delta_max
            ));
        }
        Ok(out)
    }

    /// Samples `x_r`, `u_r` at `t = k dt` for `t ∈ [0, duration]`, consistent with the bicycle
    /// of parameters `nominal` (module docs; the understeer gain `K` enters through
    /// `g = 1 + K v_r²` at the commanded speed `v_r`), the speed and the steering clamped to
    /// the limits.
    ///
    /// The heading is unwrapped against the previous point; at a standstill (`v_r ≈ 0`) the
    /// heading and steering of the previous point are held.
    pub fn sample(
        &self,
        dt: f64,
        duration: f64,
        nominal: &BicycleParams,
        limits: &InputLimits,
    ) -> Result<ReferenceTrajectory, SimError> {
        check_positive("dt", dt, 10.0)?;
        check_range("duration", duration, 0.0, 1e6)?;
        let n = (duration / dt).round() as usize + 1;
        let mut points = Vec::with_capacity(n);
        let mut prev_heading: Option<f64> = None;
        let mut prev_delta = 0.0;
        for k in 0..n {
            let t = k as f64 * dt;
            let s = self.path.sample(t);
            let speed = s.velocity.norm();
            let (heading, delta, curvature) = if speed > 1e-9 {
                let kappa = (s.velocity.x * s.acceleration.y - s.velocity.y * s.acceleration.x)
                    / speed.powi(3);
                // understeer: g = 1 exactly for K = 0, so that x · g = x bit for bit
                let v_r = speed.min(limits.v_max);
                let g = 1.0 + nominal.understeer_gain * v_r * v_r;
                let beta = (nominal.rear_axle_distance * kappa * g)
                    .clamp(-1.0, 1.0)
                    .asin();
                let delta = (nominal.wheelbase * kappa * g / beta.cos())
                    .atan()
                    .clamp(-limits.delta_max, limits.delta_max);
                let path_angle = s.velocity.y.atan2(s.velocity.x);
                let heading = match prev_heading {
                    Some(p) => unwrap_angle(p, path_angle - beta),
                    None => path_angle - beta,
                };
                (heading, delta, kappa)
            } else {
                (prev_heading.unwrap_or(0.0), prev_delta, 0.0)
            };
            prev_heading = Some(heading);
            prev_delta = delta;
            points.push(ReferencePoint {
                t,
                state: State::new(s.position.x, s.position.y, heading),
                input: Input::new(speed.min(limits.v_max), delta),
                curvature,
            });
        }
        Ok(ReferenceTrajectory { dt, points })
    }
}

#[cfg(test)]
mod tests;
