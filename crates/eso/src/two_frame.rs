//! The disturbance's position part in two frames at once (`frame = "both"`): a push fixed in
//! the world (the paper's attack: wind, a slope) and a model mismatch that turns with the
//! robot (slip, wheelbase, understeer on a turn),
//!
//! ```text
//! d_xy(k) = d_w + R(θ(k)) d_b,     p = [d_w; d_b] ∈ ℝ⁴,     H(θ) = [I₂  R(θ)]
//! ```
//!
//! The observer's integrator cannot split the two. A correction that keeps the total right at
//! the current heading leaves the split's error in the null space of `H(θ)`, and a fast
//! observer only turns that error with the heading instead of removing it
//! (docs/design.md#observer). This estimator remembers what earlier headings showed: a Kalman
//! filter on `p`, a random walk with per-step variances `q_w` (world) and `q_b` (body), measured
//! through the one-step disturbance
//!
//! ```text
//! z(k) = y_xy(k+1) − y_n,xy(k) = H(θ(k)) p + v(k),     v ~ N(0, r I₂)
//! ```
//!
//! (`y_n(k)` is the model's one-step prediction for the applied input, as for the observer).
//! Once the heading has turned by a fraction of a radian both parts are known; on a straight
//! line only their sum at the current heading is, which is what the prediction needs there.
//! Fixed size, no allocation.
use nalgebra::{Matrix2, Matrix2x4, Matrix4, Matrix4x2, Vector2, Vector4};

/// The Kalman filter of the two-frame split; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoFrameFilter {
    p: Vector4<f64>,
    cov: Matrix4<f64>,
    q: Vector4<f64>,
    r: f64,
    initial_var: f64,
}

/// `H(θ) = [I₂  R(θ)]`.
fn regressor(heading: f64) -> Matrix2x4<f64> {
    let (s, c) = heading.sin_cos();
    Matrix2x4::new(1.0, 0.0, c, -s, 0.0, 1.0, s, c)
}

impl TwoFrameFilter {
    /// A filter at `p = 0` with covariance `initial_var · I`, random-walk variances
    /// `q_world`, `q_body` per step and measurement variance `r` (all positive).
    pub fn new(q_world: f64, q_body: f64, r: f64, initial_var: f64) -> Self {
        Self {
            p: Vector4::zeros(),
            cov: Matrix4::identity() * initial_var,
            q: Vector4::new(q_world, q_world, q_body, q_body),
            r,
            initial_var,
        }
    }

    /// Back to `p = 0` and the initial covariance.
    pub fn reset(&mut self) {
        self.p = Vector4::zeros();
        self.cov = Matrix4::identity() * self.initial_var;
    }

    /// One measurement `z` of the world-frame position disturbance of a step taken at
    /// `heading`. Returns false (and changes nothing) when the update would not be finite.
    pub fn update(&mut self, z: &Vector2<f64>, heading: f64) -> bool {
        let h = regressor(heading);
        let mut cov = self.cov;
        for i in 0..4 {
            cov[(i, i)] += self.q[i];
        }
        let s: Matrix2<f64> = h * cov * h.transpose() + Matrix2::identity() * self.r;
        let Some(s_inv) = s.try_inverse() else {
            return false;
        };
        let gain: Matrix4x2<f64> = cov * h.transpose() * s_inv;
        let p = self.p + gain * (z - h * self.p);
        // Joseph form: stays symmetric and positive semi-definite
        let i_kh = Matrix4::identity() - gain * h;
        let cov = i_kh * cov * i_kh.transpose() + gain * gain.transpose() * self.r;
        if !(p.iter().all(|v| v.is_finite()) && cov.iter().all(|v| v.is_finite())) {
            return false;
        }
        self.p = p;
        self.cov = 0.5 * (cov + cov.transpose());
        true
    }

    /// `d_w`, the world-frame part.
    pub fn world(&self) -> Vector2<f64> {
        Vector2::new(self.p[0], self.p[1])
    }

    /// `d_b`, the body-frame part.
    pub fn body(&self) -> Vector2<f64> {
        Vector2::new(self.p[2], self.p[3])
    }

    /// The total at `heading`, `d_w + R(heading) d_b`.
    pub fn at(&self, heading: f64) -> Vector2<f64> {
        regressor(heading) * self.p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Noise-free measurements at headings a little apart pin both parts down; at one heading
    /// only the sum at that heading is known, and the filter gets that right.
    #[test]
    fn two_headings_split_the_parts_and_one_heading_gives_the_sum() {
        let (w, b) = (Vector2::new(0.01, -0.02), Vector2::new(0.003, 0.004));
        let truth = |heading: f64| regressor(heading) * Vector4::new(w[0], w[1], b[0], b[1]);
        let mut straight = TwoFrameFilter::new(1e-10, 1e-10, 1e-9, 1.0);
        for _ in 0..50 {
            assert!(straight.update(&truth(0.3), 0.3));
        }
        assert!((straight.at(0.3) - truth(0.3)).norm() < 1e-6);
        assert!(
            (straight.world() - w).norm() > 1e-3,
            "not identifiable on a line"
        );
        let mut turning = TwoFrameFilter::new(1e-10, 1e-10, 1e-9, 1.0);
        for k in 0..50 {
            let heading = 0.3 + 0.05 * k as f64;
            assert!(turning.update(&truth(heading), heading));
        }
        assert!((turning.world() - w).norm() < 1e-6, "{:?}", turning.world());
        assert!((turning.body() - b).norm() < 1e-6, "{:?}", turning.body());
        turning.reset();
        assert_eq!(turning.at(1.0), Vector2::zeros());
    }

    #[test]
    fn a_non_finite_measurement_changes_nothing() {
        let mut f = TwoFrameFilter::new(1e-8, 1e-8, 1e-6, 1e-2);
        assert!(f.update(&Vector2::new(0.01, 0.0), 0.0));
        let before = f.clone();
        assert!(!f.update(&Vector2::new(f64::NAN, 0.0), 0.5));
        assert_eq!(f, before);
    }
}
