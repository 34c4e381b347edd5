//! A reference through given `(t, X, Y)` points, e.g. from a CSV file.
//!
//! `X(t)` and `Y(t)` are natural cubic splines through the points (two points: a straight line),
//! which gives continuous velocity and curvature. Beyond the last point the path stops there.
use super::{Path, PathSample};
use crate::SimError;
use nalgebra::Vector2;

/// Parses CSV text with rows `t,X,Y`. A first row that is not numeric is taken as a header;
/// blank lines and lines starting with `#` are skipped.
pub fn parse_points_csv(text: &str) -> Result<Vec<[f64; 3]>, SimError> {
    let mut points = Vec::new();
    let mut seen_row = false;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let parsed: Result<Vec<f64>, _> = fields.iter().map(|f| f.parse::<f64>()).collect();
        match parsed {
            Ok(v) if v.len() == 3 => points.push([v[0], v[1], v[2]]),
            Ok(v) => {
                return Err(SimError::BadPoints {
                    line: i + 1,
                    message: format!("expected 3 columns t,X,Y, found {}", v.len()),
                });
            }
            Err(_) if !seen_row => {} // header
            Err(e) => {
                return Err(SimError::BadPoints {
                    line: i + 1,
                    message: format!("not a number ({e}): `{line}`"),
                });
            }
        }
        seen_row = true;
    }
    Ok(points)
}

/// Natural cubic spline of one coordinate.
#[derive(Debug, Clone)]
struct Spline {
    t: Vec<f64>,
    y: Vec<f64>,
    /// second derivatives at the knots
    m: Vec<f64>,
}

impl Spline {
    fn new(t: &[f64], y: &[f64]) -> Self {
        let n = t.len();
        let mut m = vec![0.0; n];
        if n > 2 {
            // tridiagonal system for the interior second derivatives (Thomas algorithm)
            let mut c_prime = vec![0.0; n];
            let mut d_prime = vec![0.0; n];
            for i in 1..n - 1 {
                let h0 = t[i] - t[i - 1];
                let h1 = t[i + 1] - t[i];
                let a = h0;
                let b = 2.0 * (h0 + h1);
                let c = h1;
                let d = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0);
                let denom = b - a * c_prime[i - 1];
                c_prime[i] = c / denom;
                d_prime[i] = (d - a * d_prime[i - 1]) / denom;
            }
            for i in (1..n - 1).rev() {
                m[i] = d_prime[i] - c_prime[i] * m[i + 1];
            }
        }
        Self {
            t: t.to_vec(),
            y: y.to_vec(),
            m,
        }
    }

    /// value, first and second derivative at `t` (clamped to the knots' range)
    fn eval(&self, t: f64) -> (f64, f64, f64) {
        let n = self.t.len();
        if t >= self.t[n - 1] {
            return (self.y[n - 1], 0.0, 0.0);
        }
        let t = t.max(self.t[0]);
        let i = match self.t.binary_search_by(|k| k.total_cmp(&t)) {
            Ok(i) => i.min(n - 2),
            Err(i) => i.saturating_sub(1).min(n - 2),
        };
        let h = self.t[i + 1] - self.t[i];
        let a = (self.t[i + 1] - t) / h;
        let b = (t - self.t[i]) / h;
        let (m0, m1) = (self.m[i], self.m[i + 1]);
        let (y0, y1) = (self.y[i], self.y[i + 1]);
        let value = a * y0 + b * y1 + ((a.powi(3) - a) * m0 + (b.powi(3) - b) * m1) * h * h / 6.0;
        let d1 = (y1 - y0) / h + (-(3.0 * a * a - 1.0) * m0 + (3.0 * b * b - 1.0) * m1) * h / 6.0;
        let d2 = a * m0 + b * m1;
        (value, d1, d2)
    }
}

/// A path through points, interpolated by natural cubic splines in time.
#[derive(Debug, Clone)]
pub struct PointsPath {
    x: Spline,
    y: Spline,
    t0: f64,
}

impl PointsPath {
    /// Checks the points (at least two, finite, times strictly increasing) and builds the splines.
    /// Times are shifted so that the path starts at `t = 0`.
    pub fn new(points: &[[f64; 3]]) -> Result<Self, SimError> {
        if points.len() < 2 {
            return Err(SimError::BadPoints {
                line: points.len(),
                message: format!("need at least 2 points, found {}", points.len()),
            });
        }
        for (i, p) in points.iter().enumerate() {
            if p.iter().any(|v| !v.is_finite()) {
                return Err(SimError::BadPoints {
                    line: i + 1,
                    message: "non-finite value".into(),
                });
            }
            if i > 0 && p[0] <= points[i - 1][0] {
                return Err(SimError::BadPoints {
                    line: i + 1,
                    message: format!(
                        "time {} does not increase (previous {})",
                        p[0],
                        points[i - 1][0]
                    ),
                });
            }
        }
        let t: Vec<f64> = points.iter().map(|p| p[0]).collect();
        let xs: Vec<f64> = points.iter().map(|p| p[1]).collect();
        let ys: Vec<f64> = points.iter().map(|p| p[2]).collect();
        Ok(Self {
            x: Spline::new(&t, &xs),
            y: Spline::new(&t, &ys),
            t0: t[0],
        })
    }
}

impl Path for PointsPath {
    fn sample(&self, t: f64) -> PathSample {
        let (x, dx, ddx) = self.x.eval(t + self.t0);
        let (y, dy, ddy) = self.y.eval(t + self.t0);
        PathSample {
            position: Vector2::new(x, y),
            velocity: Vector2::new(dx, dy),
            acceleration: Vector2::new(ddx, ddy),
        }
    }
}
