//! A reference through given `(t, X, Y)` points, e.g. from a CSV file.
//!
//! The interpolation preserves the shape of the points: the **geometry** is a centripetal
//! Catmull–Rom curve through the points (knots spaced by the square root of the distance
//! between points: no cusps or loops, and it stays close to the polygon of the points, where a
//! natural cubic spline swings wide of sparse corners), and the **timing** is a monotone cubic
//! (Fritsch–Carlson, PCHIP) of the curve's parameter against the points' times, so that the path
//! is at each point at its time and moves forward between them. Both are C¹: the position, the
//! velocity (hence the speed and the heading `atan2(Ẏ, Ẋ)`) are continuous; the curvature is
//! continuous between points and may jump at a point. The two end segments continue straight
//! (mirrored end points); two points give a straight line. Beyond the last point the path stops
//! there.
use super::csv::{CsvError, CsvTable};
use super::{Path, PathSample};
use crate::SimError;
use nalgebra::Vector2;

/// Parses CSV text of `(t, X, Y)` points by the rules of [`super::csv`]: the header names the
/// columns `t`, `X` (or `x`) and `Y` (or `y`), in any order, other columns ignored. A file whose
/// first line is all numbers has no header and is read as `t,X,Y`. Times must increase
/// strictly. An error names the line of the file.
pub fn parse_points_csv(text: &str) -> Result<Vec<[f64; 3]>, SimError> {
    let bad = |e: CsvError| SimError::BadPoints {
        line: e.line,
        message: e.message,
    };
    let table = CsvTable::parse(text).map_err(bad)?;
    let headerless = table.header_is_numeric();
    let (ct, cx, cy) = if headerless {
        if table.header.len() != 3 {
            return Err(SimError::BadPoints {
                line: table.header_line,
                message: format!(
                    "expected 3 columns t,X,Y (or a header naming them), found {}",
                    table.header.len()
                ),
            });
        }
        (0, 1, 2)
    } else {
        (
            table.column(&["t"]).map_err(bad)?,
            table.column(&["X", "x"]).map_err(bad)?,
            table.column(&["Y", "y"]).map_err(bad)?,
        )
    };
    let first_row = headerless.then(|| (table.header_line, table.header.clone()));
    let mut points: Vec<[f64; 3]> = Vec::with_capacity(table.rows.len() + 1);
    for (line, fields) in first_row.iter().chain(table.rows.iter()) {
        let point = [
            table.number(*line, fields, ct).map_err(bad)?,
            table.number(*line, fields, cx).map_err(bad)?,
            table.number(*line, fields, cy).map_err(bad)?,
        ];
        if let Some(prev) = points.last()
            && point[0] <= prev[0]
        {
            return Err(SimError::BadPoints {
                line: *line,
                message: format!("time {} does not increase (previous {})", point[0], prev[0]),
            });
        }
        points.push(point);
    }
    Ok(points)
}

/// A cubic Hermite curve through values `y` at increasing knots `u` with slopes `m`: value,
/// first and second derivative at `x`, clamped to the knots' range.
fn hermite<const D: usize>(
    u: &[f64],
    y: &[[f64; D]],
    m: &[[f64; D]],
    x: f64,
) -> ([f64; D], [f64; D], [f64; D]) {
    let (i, h, s) = segment(u, x);
    let (s2, s3) = (s * s, s * s * s);
    // the Hermite basis and its derivatives in s
    let b = [
        2.0 * s3 - 3.0 * s2 + 1.0,
        s3 - 2.0 * s2 + s,
        -2.0 * s3 + 3.0 * s2,
        s3 - s2,
    ];
    let db = [
        6.0 * s2 - 6.0 * s,
        3.0 * s2 - 4.0 * s + 1.0,
        -6.0 * s2 + 6.0 * s,
        3.0 * s2 - 2.0 * s,
    ];
    let ddb = [
        12.0 * s - 6.0,
        6.0 * s - 4.0,
        -12.0 * s + 6.0,
        6.0 * s - 2.0,
    ];
    let mut out = ([0.0; D], [0.0; D], [0.0; D]);
    for d in 0..D {
        let c = [y[i][d], h * m[i][d], y[i + 1][d], h * m[i + 1][d]];
        let dot = |w: &[f64; 4]| w.iter().zip(&c).map(|(a, b)| a * b).sum::<f64>();
        out.0[d] = dot(&b);
        out.1[d] = dot(&db) / h;
        out.2[d] = dot(&ddb) / (h * h);
    }
    out
}

/// The segment of increasing knots `u` that holds `x` (clamped) and the position in it.
fn segment(u: &[f64], x: f64) -> (usize, f64, f64) {
    let n = u.len();
    let x = x.clamp(u[0], u[n - 1]);
    let i = match u.binary_search_by(|k| k.total_cmp(&x)) {
        Ok(i) => i.min(n - 2),
        Err(i) => i.saturating_sub(1).min(n - 2),
    };
    let h = u[i + 1] - u[i];
    (i, h, (x - u[i]) / h)
}

/// A quintic Hermite curve through `p` at the knots `u` with first derivatives `m` and second
/// derivatives `a` there (so C²: the curvature is continuous): position, first and second
/// derivative in `u` at `x`, clamped to the knots' range.
fn quintic(
    u: &[f64],
    p: &[[f64; 2]],
    m: &[[f64; 2]],
    a: &[[f64; 2]],
    x: f64,
) -> ([f64; 2], [f64; 2], [f64; 2]) {
    let (i, h, s) = segment(u, x);
    let (s2, s3, s4, s5) = (s * s, s.powi(3), s.powi(4), s.powi(5));
    // the basis of p₀, h m₀, h² a₀, h² a₁, h m₁, p₁ and its derivatives in s
    let b = [
        1.0 - 10.0 * s3 + 15.0 * s4 - 6.0 * s5,
        s - 6.0 * s3 + 8.0 * s4 - 3.0 * s5,
        0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5,
        0.5 * s3 - s4 + 0.5 * s5,
        -4.0 * s3 + 7.0 * s4 - 3.0 * s5,
        10.0 * s3 - 15.0 * s4 + 6.0 * s5,
    ];
    let db = [
        -30.0 * s2 + 60.0 * s3 - 30.0 * s4,
        1.0 - 18.0 * s2 + 32.0 * s3 - 15.0 * s4,
        s - 4.5 * s2 + 6.0 * s3 - 2.5 * s4,
        1.5 * s2 - 4.0 * s3 + 2.5 * s4,
        -12.0 * s2 + 28.0 * s3 - 15.0 * s4,
        30.0 * s2 - 60.0 * s3 + 30.0 * s4,
    ];
    let ddb = [
        -60.0 * s + 180.0 * s2 - 120.0 * s3,
        -36.0 * s + 96.0 * s2 - 60.0 * s3,
        1.0 - 9.0 * s + 18.0 * s2 - 10.0 * s3,
        3.0 * s - 12.0 * s2 + 10.0 * s3,
        -24.0 * s + 84.0 * s2 - 60.0 * s3,
        60.0 * s - 180.0 * s2 + 120.0 * s3,
    ];
    let mut out = ([0.0; 2], [0.0; 2], [0.0; 2]);
    for d in 0..2 {
        let c = [
            p[i][d],
            h * m[i][d],
            h * h * a[i][d],
            h * h * a[i + 1][d],
            h * m[i + 1][d],
            p[i + 1][d],
        ];
        let dot = |w: &[f64; 6]| w.iter().zip(&c).map(|(x, y)| x * y).sum::<f64>();
        out.0[d] = dot(&b);
        out.1[d] = dot(&db) / h;
        out.2[d] = dot(&ddb) / (h * h);
    }
    out
}

/// Second derivatives at the knots for [`quintic`]: at each point the mean of those of the
/// cubic Hermite segments on either side (the one segment at an end), so that the curve bends
/// like the cubic one and its curvature is continuous.
fn second_derivatives(u: &[f64], p: &[[f64; 2]], m: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let n = u.len();
    // (at the segment's start, at its end) of segment i
    let ends = |i: usize| {
        let h = u[i + 1] - u[i];
        let mut start = [0.0; 2];
        let mut end = [0.0; 2];
        for d in 0..2 {
            let (p0, p1, m0, m1) = (p[i][d], p[i + 1][d], h * m[i][d], h * m[i + 1][d]);
            start[d] = (-6.0 * p0 - 4.0 * m0 + 6.0 * p1 - 2.0 * m1) / (h * h);
            end[d] = (6.0 * p0 + 2.0 * m0 - 6.0 * p1 + 4.0 * m1) / (h * h);
        }
        (start, end)
    };
    (0..n)
        .map(|i| {
            match (
                i.checked_sub(1).map(|j| ends(j).1),
                (i + 1 < n).then(|| ends(i).0),
            ) {
                (Some(l), Some(r)) => [0.5 * (l[0] + r[0]), 0.5 * (l[1] + r[1])],
                (Some(e), None) | (None, Some(e)) => e,
                (None, None) => [0.0; 2],
            }
        })
        .collect()
}

/// The smallest knot step of the curve: points that coincide (a robot waiting) still get
/// increasing knots.
const MIN_KNOT_STEP: f64 = 1e-9;

/// Centripetal Catmull–Rom through `p`: knots `u` (`u₀ = 0`, `Δu = |Δp|^½`) and the tangents
/// `dp/du` at the points (the Barry–Goldman curve written in Hermite form), the ends mirrored.
fn catmull_rom(p: &[[f64; 2]]) -> (Vec<f64>, Vec<[f64; 2]>) {
    let n = p.len();
    let dist = |a: [f64; 2], b: [f64; 2]| ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    let mirror = |a: [f64; 2], b: [f64; 2]| [2.0 * a[0] - b[0], 2.0 * a[1] - b[1]];
    // the points with a mirrored one before the first and after the last
    let mut q = Vec::with_capacity(n + 2);
    q.push(mirror(p[0], p[1]));
    q.extend_from_slice(p);
    q.push(mirror(p[n - 1], p[n - 2]));
    let mut knots = vec![0.0];
    for w in q.windows(2) {
        let last = knots[knots.len() - 1];
        knots.push(last + dist(w[0], w[1]).sqrt().max(MIN_KNOT_STEP));
    }
    let tangents = (1..=n)
        .map(|j| {
            let (t0, t1, t2) = (knots[j - 1], knots[j], knots[j + 1]);
            let mut m = [0.0; 2];
            for (d, md) in m.iter_mut().enumerate() {
                let (a, b, c) = (q[j - 1][d], q[j][d], q[j + 1][d]);
                *md = (b - a) / (t1 - t0) - (c - a) / (t2 - t0) + (c - b) / (t2 - t1);
            }
            let scale = corner_scale(q[j - 1], q[j], q[j + 1]);
            [m[0] * scale, m[1] * scale]
        })
        .collect();
    let u0 = knots[1];
    (knots[1..=n].iter().map(|k| k - u0).collect(), tangents)
}

/// The factor on the tangent at `b` between `a` and `c`: `cos²(φ/2)` for the turning angle `φ`
/// (1 on a straight or gently bent run, ½ at a right angle, 0 where the path turns back), so
/// that a sharp corner of sparse points is rounded tightly instead of swinging wide of the
/// edges beside it (a right-angle corner of a square with 4-m sides: 0.25 m outside instead
/// of 0.5 m). Coincident points leave the tangent as it is.
fn corner_scale(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let (u, v) = ([b[0] - a[0], b[1] - a[1]], [c[0] - b[0], c[1] - b[1]]);
    let (nu, nv) = (u[0].hypot(u[1]), v[0].hypot(v[1]));
    if !(nu > 0.0 && nv > 0.0 && (nu * nv).is_finite()) {
        return 1.0;
    }
    // cos(φ/2) = √((1 + cos φ) / 2)
    let cos = ((u[0] * v[0] + u[1] * v[1]) / (nu * nv)).clamp(-1.0, 1.0);
    (0.5 * (1.0 + cos)).sqrt()
}

/// Fritsch–Carlson slopes of a monotone cubic through the increasing `y` at the increasing `x`:
/// the weighted harmonic mean of the neighbouring secants inside, the secant at the ends.
fn monotone_slopes(x: &[f64], y: &[f64]) -> Vec<[f64; 1]> {
    let n = x.len();
    let h: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
    let d: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
    (0..n)
        .map(|i| {
            [if i == 0 {
                d[0]
            } else if i == n - 1 {
                d[n - 2]
            } else {
                let (w1, w2) = (2.0 * h[i] + h[i - 1], h[i] + 2.0 * h[i - 1]);
                (w1 + w2) / (w1 / d[i - 1] + w2 / d[i])
            }]
        })
        .collect()
}

/// A path through points: centripetal Catmull–Rom in space, timed by a monotone cubic
/// (module docs).
#[derive(Debug, Clone)]
pub struct PointsPath {
    /// The points' times, shifted to start at 0.
    t: Vec<f64>,
    /// The curve's parameter at each point and its slope `du/dt` there.
    u: Vec<[f64; 1]>,
    du: Vec<[f64; 1]>,
    /// The curve's knots (the same values as `u`), its points and tangents `dp/du`.
    knots: Vec<f64>,
    p: Vec<[f64; 2]>,
    dp: Vec<[f64; 2]>,
    /// Its second derivatives `d²p/du²` at the points.
    ddp: Vec<[f64; 2]>,
}

impl PointsPath {
    /// Checks the points (at least two, finite, times strictly increasing) and builds the curve.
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
        let t0 = points[0][0];
        let t: Vec<f64> = points.iter().map(|p| p[0] - t0).collect();
        if let Some(i) = (1..t.len()).find(|&i| t[i] <= t[i - 1]) {
            return Err(SimError::BadPoints {
                line: i + 1,
                message: format!(
                    "time {} is too close to the previous {} to tell apart from the first {t0}",
                    points[i][0],
                    points[i - 1][0]
                ),
            });
        }
        let p: Vec<[f64; 2]> = points.iter().map(|q| [q[1], q[2]]).collect();
        let (knots, dp) = catmull_rom(&p);
        let ddp = second_derivatives(&knots, &p, &dp);
        // coordinates so large that the curve's knots or tangents overflow (1e183 m: the
        // fuzzer's) cannot be interpolated; refused at the first point where it happens
        let overflow = (0..p.len()).find(|&i| {
            !knots[i].is_finite()
                || dp[i].iter().chain(&ddp[i]).any(|v| !v.is_finite())
                || (i > 0 && knots[i] < knots[i - 1])
        });
        if let Some(i) = overflow {
            return Err(SimError::BadPoints {
                line: i + 1,
                message: "coordinates too large to interpolate".into(),
            });
        }
        let du = monotone_slopes(&t, &knots);
        Ok(Self {
            t,
            u: knots.iter().map(|k| [*k]).collect(),
            du,
            knots,
            p,
            dp,
            ddp,
        })
    }
}

impl Path for PointsPath {
    fn sample(&self, t: f64) -> PathSample {
        let end = self.t[self.t.len() - 1];
        if t >= end {
            let q = self.p[self.p.len() - 1];
            return PathSample {
                position: Vector2::new(q[0], q[1]),
                velocity: Vector2::zeros(),
                acceleration: Vector2::zeros(),
            };
        }
        let ([u], [ud], [udd]) = hermite(&self.t, &self.u, &self.du, t.max(0.0));
        let (q, dq, ddq) = quintic(&self.knots, &self.p, &self.dp, &self.ddp, u);
        let (dq, ddq) = (Vector2::new(dq[0], dq[1]), Vector2::new(ddq[0], ddq[1]));
        PathSample {
            position: Vector2::new(q[0], q[1]),
            velocity: dq * ud,
            acceleration: ddq * (ud * ud) + dq * udd,
        }
    }
}
