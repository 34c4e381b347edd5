//! The pose and the disturbance estimated together from a noisy pose (`[observer.filter]
//! joint = true`, docs/design.md "The pose filter").
//!
//! # Why one filter
//!
//! The pose filter of [`crate::pose_filter`] blends the measured pose with the prediction
//! `x̂⁻ = y_n + d̂` at a fixed gain `L`, and the observer then reads its output: the observer's
//! measurement `x̂_{k+1} − y_n(k) = d̂ + L ν` carries only the fraction `L` (0.095 at σ = 1 cm)
//! of the innovation `ν = y − x̂⁻`. After a step in the disturbance `d` the estimate `d̂`
//! follows ten times slower than its own gains say, and meanwhile the filtered pose lags the
//! true one by `(d − d̂)(1 − L)/L`, nine times the estimate's error. Both are one observer with
//! integral action, `x̂ += L ν`, `d̂ += L_d ν`; this module chooses `L` and `L_d` together, as a
//! Kalman filter of the pose and the disturbance.
//!
//! # Model
//!
//! Per step, with the model's one-step prediction `y_n(k) = C(A φ(x̂_k) + B w_k)` for the input
//! that acted, the heading `θ̂_k` and the disturbance in two frames
//! (as [`crate::two_frame`]: a push fixed in the world, a mismatch turning with the robot):
//!
//! ```text
//! p_{k+1} = y_n,xy(k) + d_w + R(θ̂_k) d_b + w_p,     d_w, d_b random walks (w_d)
//! θ_{k+1} = y_n,θ(k)  + d_θ + w_θ,                  d_θ a random walk
//! y_k     = x_k + v_k,                              v ~ N(0, diag(σ_p², σ_p², σ_θ²))
//! ```
//!
//! Two linear Kalman filters: the position block `s = [X, Y, d_w, d_b]` (6 states,
//! `F = [[I₂, I₂, R(θ̂_k)], [0, I₄]]`) and the heading block `[θ, d_θ]` (`F = [[1, 1], [0, 1]]`),
//! measured through `H = [I, 0]`. The position is taken not to depend on the heading's error
//! within one step (a heading error of 3 mrad moves the next position by `v Ts · 3 mrad`, 0.2 mm
//! at 1.2 m/s), so the blocks are independent. The process noise of the pose is
//! `[observer.filter] process_noise` (`q_p²`, `q_θ²`); that of the disturbance, `w_d`, is small
//! ([`DISTURBANCE_WALK`]): the disturbance is mostly constant, and a slow filter keeps the noise
//! out of `d̂`, which the MPC adds at every step of its horizon.
//!
//! # Jumps
//!
//! A disturbance that jumps (the paper's attack at t = 9 s, a corner of the square that
//! changes the model's mismatch) is not a slow random walk. The filter watches its innovation:
//! an exponentially weighted mean `m ← (1 − β) m + β ν` has, while the model holds, the
//! covariance `β/(2 − β) S` (`S = H P⁻ Hᵀ + R`, white innovations), and the statistic
//! `T = (2 − β)/β · mᵀ S⁻¹ m` is χ²-distributed (2 degrees of freedom for the position, 1 for
//! the heading). When it passes [`JUMP_THRESHOLD`] (or [`JUMP_THRESHOLD_HEADING`]) the
//! disturbance's variances grow by [`JUMP_VARIANCE`], the pose's by [`JUMP_POSE_VARIANCE`],
//! and `m` restarts: the
//! filter then re-estimates `d` from the samples after the jump, at the gains of a fresh
//! start, and both `L` and `L_d` shrink back as the estimate settles. Fixed size, no allocation.
use nalgebra::{Matrix2, Matrix2x6, Matrix6, Matrix6x2, Vector2, Vector3, Vector6};
use std::f64::consts::PI;

/// The disturbance's random walk per step, a standard deviation (m per step per step for the
/// position parts, rad for the heading's): 0.03 mm. Chosen on the 1-D version of this filter
/// (docs/results.md, "The pose and the disturbance together"): 0.1 mm leaves 15 % more
/// position error without a disturbance, and the jump detection takes up the steps.
pub const DISTURBANCE_WALK: f64 = 3e-5;
/// The variance of the disturbance's parts at the start and added at a detected jump: (3.2 mm
/// per step)², a little below the paper's push (up to 5 mm per step: 0.1 m/s at Ts = 0.05 s).
/// (5 mm)² follows the paper's jump as well, but takes up more of the model's transient error
/// on the way from the origin to the reference (docs/results.md, "The pose and the
/// disturbance together").
pub const JUMP_VARIANCE: f64 = 1e-5;
/// The variance added to the pose's at a detected jump: (5 mm)², so that the pose follows the
/// samples after the jump as well.
pub const JUMP_POSE_VARIANCE: f64 = 2.5e-5;
/// `β` of the innovation's weighted mean (module docs): about five samples.
pub const JUMP_WEIGHT: f64 = 0.2;
/// The position's detection threshold on `T` (χ², 2 degrees of freedom: exceeded with
/// probability `e^{−6}` = 0.25 % by an independent sample while the model holds).
pub const JUMP_THRESHOLD: f64 = 12.0;
/// The heading's detection threshold (χ², 1 degree of freedom: 0.27 %).
pub const JUMP_THRESHOLD_HEADING: f64 = 9.0;

/// `a` wrapped to `[−π, π)`.
fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// The joint Kalman filter of the pose and the disturbance (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct JointFilter {
    /// `[X, Y, d_wX, d_wY, d_bX, d_bY]`.
    s: Vector6<f64>,
    p: Matrix6<f64>,
    /// `[θ, d_θ]`.
    h: Vector2<f64>,
    ph: Matrix2<f64>,
    /// Process noise of the pose (`q_p²`, `q_θ²`) and measurement noise (`σ_p²`, `σ_θ²`).
    q: [f64; 2],
    r: [f64; 2],
    /// The innovations' weighted means (position, heading).
    m: Vector2<f64>,
    mh: f64,
    /// A prediction for the next sample is pending.
    prior: bool,
    /// The disturbance has been initialized by a first sample.
    started: bool,
    jumps: u64,
}

impl JointFilter {
    /// The filter of a pose with process noise `process_noise = [q_p, q_θ]` per step and
    /// measurement noise `measurement_noise = [σ_p, σ_θ]` (standard deviations, both positive).
    pub fn new(process_noise: [f64; 2], measurement_noise: [f64; 2]) -> Self {
        Self {
            s: Vector6::zeros(),
            p: Matrix6::zeros(),
            h: Vector2::zeros(),
            ph: Matrix2::zeros(),
            q: process_noise.map(|v| v * v),
            r: measurement_noise.map(|v| v * v),
            m: Vector2::zeros(),
            mh: 0.0,
            prior: false,
            started: false,
            jumps: 0,
        }
    }

    /// Forgets everything: the next sample starts the pose, the disturbance restarts at zero.
    pub fn reset(&mut self) {
        *self = Self {
            q: self.q,
            r: self.r,
            ..Self::new([0.0; 2], [0.0; 2])
        };
    }

    /// Jumps detected since construction.
    pub fn jumps(&self) -> u64 {
        self.jumps
    }

    /// The estimate `x̂_k` from the measured `y` (heading continuous or wrapped: the innovation
    /// is wrapped), which also updates the disturbance. Without a prediction (the first sample,
    /// or after a non-finite one) the pose restarts at `y` and the disturbance is kept; a
    /// non-finite `y` is passed through and changes nothing.
    pub fn correct(&mut self, y: &Vector3<f64>) -> Vector3<f64> {
        if !y.iter().all(|v| v.is_finite()) {
            self.prior = false;
            return *y;
        }
        if !self.prior {
            self.restart_pose(y);
            return *y;
        }
        self.prior = false;
        self.correct_position(&Vector2::new(y[0] - self.s[0], y[1] - self.s[1]));
        self.correct_heading(wrap(y[2] - self.h[0]));
        Vector3::new(self.s[0], self.s[1], self.h[0])
    }

    fn restart_pose(&mut self, y: &Vector3<f64>) {
        if !self.started {
            self.p = Matrix6::zeros();
            self.ph = Matrix2::zeros();
            for i in 2..6 {
                self.p[(i, i)] = JUMP_VARIANCE;
            }
            self.ph[(1, 1)] = JUMP_VARIANCE;
            self.started = true;
        }
        // the pose from the sample alone, uncorrelated with the disturbance
        for i in 0..6 {
            self.p[(0, i)] = 0.0;
            self.p[(1, i)] = 0.0;
            self.p[(i, 0)] = 0.0;
            self.p[(i, 1)] = 0.0;
        }
        self.p[(0, 0)] = self.r[0];
        self.p[(1, 1)] = self.r[0];
        self.ph[(0, 1)] = 0.0;
        self.ph[(1, 0)] = 0.0;
        self.ph[(0, 0)] = self.r[1];
        (self.s[0], self.s[1], self.h[0]) = (y[0], y[1], y[2]);
        self.m = Vector2::zeros();
        self.mh = 0.0;
    }

    fn correct_position(&mut self, nu: &Vector2<f64>) {
        let b = JUMP_WEIGHT;
        let r = Matrix2::identity() * self.r[0];
        let mut s = self.p.fixed_view::<2, 2>(0, 0) + r;
        self.m = self.m * (1.0 - b) + nu * b;
        if let Some(s_inv) = s.try_inverse() {
            let t = (self.m.transpose() * s_inv * self.m)[0] * (2.0 - b) / b;
            if t > JUMP_THRESHOLD {
                for i in 0..6 {
                    self.p[(i, i)] += if i < 2 {
                        JUMP_POSE_VARIANCE
                    } else {
                        JUMP_VARIANCE
                    };
                }
                s = self.p.fixed_view::<2, 2>(0, 0) + r;
                self.m = Vector2::zeros();
                self.jumps += 1;
            }
        }
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let ht: Matrix6x2<f64> = self.p.fixed_view::<6, 2>(0, 0).into();
        let k: Matrix6x2<f64> = ht * s_inv;
        let s_new = self.s + k * nu;
        let mut hm = Matrix2x6::zeros();
        hm[(0, 0)] = 1.0;
        hm[(1, 1)] = 1.0;
        let i_kh = Matrix6::identity() - k * hm;
        // Joseph form: stays symmetric and positive semi-definite
        let p = i_kh * self.p * i_kh.transpose() + k * r * k.transpose();
        if s_new.iter().all(|v| v.is_finite()) && p.iter().all(|v| v.is_finite()) {
            self.s = s_new;
            self.p = 0.5 * (p + p.transpose());
        }
    }

    fn correct_heading(&mut self, nu: f64) {
        let b = JUMP_WEIGHT;
        let mut s = self.ph[(0, 0)] + self.r[1];
        self.mh = self.mh * (1.0 - b) + nu * b;
        if s > 0.0 && self.mh * self.mh / s * (2.0 - b) / b > JUMP_THRESHOLD_HEADING {
            self.ph[(0, 0)] += JUMP_POSE_VARIANCE;
            self.ph[(1, 1)] += JUMP_VARIANCE;
            s = self.ph[(0, 0)] + self.r[1];
            self.mh = 0.0;
            self.jumps += 1;
        }
        if s.is_nan() || s <= 0.0 {
            return;
        }
        let k = Vector2::new(self.ph[(0, 0)], self.ph[(1, 0)]) / s;
        let h = self.h + k * nu;
        let i_kh = Matrix2::new(1.0 - k[0], 0.0, -k[1], 1.0);
        let p = i_kh * self.ph * i_kh.transpose() + k * k.transpose() * self.r[1];
        if h.iter().all(|v| v.is_finite()) && p.iter().all(|v| v.is_finite()) {
            self.h = h;
            self.ph = 0.5 * (p + p.transpose());
        }
    }

    /// The prediction for the next sample from the model's one-step prediction `y_nominal`
    /// for the input that acts over the step, at the current estimate's heading `heading`
    /// (module docs). A non-finite one is ignored: the next sample then restarts the pose.
    pub fn predict(&mut self, y_nominal: &Vector3<f64>, heading: f64) {
        if !(self.started && y_nominal.iter().all(|v| v.is_finite()) && heading.is_finite()) {
            self.prior = false;
            return;
        }
        let (sn, c) = heading.sin_cos();
        let mut f = Matrix6::identity();
        f[(0, 2)] = 1.0;
        f[(1, 3)] = 1.0;
        f[(0, 4)] = c;
        f[(0, 5)] = -sn;
        f[(1, 4)] = sn;
        f[(1, 5)] = c;
        let d = self.disturbance_at(heading);
        self.s[0] = y_nominal[0] + d[0];
        self.s[1] = y_nominal[1] + d[1];
        self.h[0] = y_nominal[2] + d[2];
        let walk = DISTURBANCE_WALK * DISTURBANCE_WALK;
        let mut p = f * self.p * f.transpose();
        for i in 0..6 {
            p[(i, i)] += if i < 2 { self.q[0] } else { walk };
        }
        self.p = p;
        let fh = Matrix2::new(1.0, 1.0, 0.0, 1.0);
        let mut ph = fh * self.ph * fh.transpose();
        ph[(0, 0)] += self.q[1];
        ph[(1, 1)] += walk;
        self.ph = ph;
        self.prior = true;
    }

    /// The disturbance's parts: the world frame's `[d_wX, d_wY, d_θ]` and the body frame's
    /// `[d_bX, d_bY]`.
    pub fn disturbance_parts(&self) -> (Vector3<f64>, Vector2<f64>) {
        (
            Vector3::new(self.s[2], self.s[3], self.h[1]),
            Vector2::new(self.s[4], self.s[5]),
        )
    }

    /// The disturbance in the world frame for a robot at `heading`: `d_w + R(heading) d_b`.
    pub fn disturbance_at(&self, heading: f64) -> Vector3<f64> {
        let (w, b) = self.disturbance_parts();
        let (s, c) = heading.sin_cos();
        w + Vector3::new(c * b[0] - s * b[1], s * b[0] + c * b[1], 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic, roughly white sequence of uniform noise with standard deviation `sigma`.
    fn noise(seed: &mut u64, sigma: f64) -> f64 {
        *seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * sigma * 3f64.sqrt()
    }

    /// A robot that stands still under a world push that jumps at step 200; returns the RMS of
    /// the filtered position's error over steps 100..400 and the filter.
    fn run_push(d0: [f64; 3], d1: [f64; 3], sigma: f64) -> (f64, JointFilter) {
        let mut f = JointFilter::new([1e-3, 1e-3], [sigma, sigma]);
        let mut x = Vector3::new(0.0, 0.0, 0.5);
        let mut seed = 99;
        let (mut sum, mut n) = (0.0, 0);
        for k in 0..400 {
            let y = x + Vector3::new(
                noise(&mut seed, sigma),
                noise(&mut seed, sigma),
                noise(&mut seed, sigma),
            );
            let e = f.correct(&y);
            if k >= 100 {
                sum += (e[0] - x[0]).powi(2) + (e[1] - x[1]).powi(2);
                n += 1;
            }
            let d = Vector3::from(if k < 200 { d0 } else { d1 });
            // the model predicts "stay put"; the plant moves by the push
            f.predict(&e, e[2]);
            x += d;
        }
        ((sum / n as f64).sqrt(), f)
    }

    /// The first sample passes through; with an exact prediction and a zero-mean innovation
    /// the disturbance stays near zero and the pose filter's noise falls well below the raw.
    #[test]
    fn without_a_disturbance_the_pose_is_filtered() {
        let (rms, f) = run_push([0.0; 3], [0.0; 3], 0.01);
        assert!(rms < 0.005, "{rms}");
        let (w, b) = f.disturbance_parts();
        assert!(w.norm() < 2e-3 && b.norm() < 2e-3, "{w:?} {b:?}");
        let mut g = JointFilter::new([1e-3, 1e-3], [0.01, 0.01]);
        let y = Vector3::new(1.0, 2.0, 3.0);
        assert_eq!(g.correct(&y), y);
    }

    /// A constant push is estimated, and after it jumps the detector restarts the estimate:
    /// the new push is found within a few dozen samples.
    #[test]
    fn a_jump_of_the_push_is_detected_and_followed() {
        let (d0, d1) = ([0.003, -0.002, 0.004], [-0.004, 0.003, -0.003]);
        let (rms, f) = run_push(d0, d1, 0.01);
        let (w, b) = f.disturbance_parts();
        let total = f.disturbance_at(0.5);
        assert!(f.jumps() >= 1, "no jump detected");
        assert!(
            (total.xy() - Vector2::new(d1[0], d1[1])).norm() < 1.5e-3,
            "{w:?} {b:?}"
        );
        assert!((w[2] - d1[2]).abs() < 1.5e-3, "{w:?}");
        // the 1-D analysis of the module docs: about 4 mm at this noise, where the cascade
        // of the pose filter and the observer leaves about 11 mm
        assert!(rms < 0.007, "{rms}");
    }

    /// The heading's innovation is wrapped: a measurement 2π away gives the same estimate.
    #[test]
    fn the_heading_survives_the_wrap() {
        let mut a = JointFilter::new([1e-3, 1e-3], [0.01, 0.01]);
        a.correct(&Vector3::new(0.0, 0.0, 3.13));
        let mut b = a.clone();
        a.predict(&Vector3::new(0.0, 0.0, 3.13), 3.13);
        b.predict(&Vector3::new(0.0, 0.0, 3.13), 3.13);
        let ea = a.correct(&Vector3::new(0.0, 0.0, 3.15));
        let eb = b.correct(&Vector3::new(0.0, 0.0, 3.15 - 2.0 * PI));
        assert!((ea - eb).norm() < 1e-12, "{ea:?} {eb:?}");
    }

    /// A non-finite sample passes through and the next one restarts the pose, keeping the
    /// disturbance.
    #[test]
    fn a_non_finite_sample_restarts_the_pose() {
        let (_, mut f) = run_push([0.003, 0.0, 0.0], [0.003, 0.0, 0.0], 0.01);
        let before = f.disturbance_parts();
        let bad = Vector3::new(f64::NAN, 0.0, 0.0);
        assert!(f.correct(&bad)[0].is_nan());
        f.predict(&Vector3::new(f64::INFINITY, 0.0, 0.0), 0.0);
        let y = Vector3::new(1.0, 2.0, 0.5);
        assert_eq!(f.correct(&y), y);
        assert_eq!(f.disturbance_parts(), before);
    }
}
