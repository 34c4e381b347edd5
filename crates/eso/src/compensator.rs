//! Input compensation `u_d = (CB)† d̂` (eqs. 20, 29, 41).
//!
//! The paper writes `(CB)⁻¹`, but `CB` is `3 × m` (`m = 2` inputs for three outputs), so the
//! Moore–Penrose pseudo-inverse is used (docs/design.md#eso-compensation). `CB u_d = P d̂` with `P`
//! the orthogonal projector onto `range(CB)`: the part of `d̂` in the range is cancelled exactly by
//! `u = u_n − u_d`, the orthogonal part (at most one direction for `m = 2`, e.g. sideways for a
//! car-like robot) is left — to the feedback, or to the MPC's offset-free prediction.
//!
//! The pseudo-inverse comes from a one-sided (Hestenes) Jacobi SVD on preallocated buffers, so
//! [`Compensator::update`] (the bilinear model's `C B_k` every sample) does not allocate.
use crate::EsoError;
use nalgebra::{DMatrix, DVector, Vector3};

/// `u_d = (CB)† d̂` with an SVD pseudo-inverse (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Compensator {
    tolerance: f64,
    /// `(CB)†`, `m × 3`.
    pinv: DMatrix<f64>,
    /// Working copy, then `CB V` (columns orthogonal), `3 × m`.
    w: DMatrix<f64>,
    /// Right singular vectors, `m × m`.
    v: DMatrix<f64>,
    /// Singular values in column order of `w` (not sorted).
    sigma: DVector<f64>,
    rank: usize,
    sigma_max: f64,
}

const MAX_SWEEPS: usize = 60;
/// Columns count as orthogonal when `|γ| ≤ ORTHOGONALITY · √(αβ)`. The rounding of the dot
/// product of two 3-vectors is up to about `3ε` of `√(αβ)`, so a bound of `ε` can rotate the same
/// pair back and forth forever; `3ε` (LAPACK's `dgesvj` uses rows · ε) ends the sweeps.
const ORTHOGONALITY: f64 = 3.0 * f64::EPSILON;

impl Compensator {
    /// Builds the pseudo-inverse of `cb` (`3 × m`, `m ≥ 1`); singular values at or below
    /// `tolerance · σ_max` count as zero (`tolerance ∈ [0, 1)`).
    pub fn new(cb: &DMatrix<f64>, tolerance: f64) -> Result<Self, EsoError> {
        if !(tolerance.is_finite() && (0.0..1.0).contains(&tolerance)) {
            return Err(EsoError::invalid("pinv_tolerance", tolerance, "[0, 1)"));
        }
        if cb.nrows() != 3 || cb.ncols() == 0 {
            return Err(EsoError::dimension(
                "CB",
                "3×m with m ≥ 1",
                format!("{}×{}", cb.nrows(), cb.ncols()),
            ));
        }
        let m = cb.ncols();
        let mut c = Compensator {
            tolerance,
            pinv: DMatrix::zeros(m, 3),
            w: DMatrix::zeros(3, m),
            v: DMatrix::identity(m, m),
            sigma: DVector::zeros(m),
            rank: 0,
            sigma_max: 0.0,
        };
        c.update(cb)?;
        Ok(c)
    }

    /// Recomputes the pseudo-inverse for a new `cb` of the same shape, in place (no allocation).
    /// On error (shape, non-finite entries) the previous pseudo-inverse is kept.
    pub fn update(&mut self, cb: &DMatrix<f64>) -> Result<(), EsoError> {
        let m = self.pinv.nrows();
        if cb.shape() != (3, m) {
            return Err(EsoError::dimension(
                "CB",
                format!("3×{m}"),
                format!("{}×{}", cb.nrows(), cb.ncols()),
            ));
        }
        if cb.iter().any(|x| !x.is_finite()) {
            return Err(EsoError::NonFinite { what: "CB".into() });
        }
        self.w.copy_from(cb);
        self.v.fill_with_identity();
        // columns below this squared norm are zero to rounding (wide or rank-deficient CB)
        let negligible = (f64::EPSILON * cb.norm()).powi(2);
        let mut converged = false;
        for _ in 0..MAX_SWEEPS {
            let mut rotated = false;
            for p in 0..m {
                for q in (p + 1)..m {
                    rotated |= self.rotate(p, q, negligible);
                }
            }
            if !rotated {
                converged = true;
                break;
            }
        }
        if !converged {
            return Err(EsoError::NoConvergence {
                what: "Jacobi SVD of CB".into(),
                iterations: MAX_SWEEPS,
            });
        }
        for j in 0..m {
            self.sigma[j] = self.w.column(j).norm();
        }
        self.sigma_max = self.sigma.iter().copied().fold(0.0, f64::max);
        let cut = self.tolerance * self.sigma_max;
        self.pinv.fill(0.0);
        self.rank = 0;
        for j in 0..m {
            let s = self.sigma[j];
            if s > cut && s > 0.0 {
                self.rank += 1;
                // (CB)† = Σ_j v_j (CB v_j)ᵀ / σ_j²
                let scale = 1.0 / (s * s);
                for r in 0..m {
                    let vr = self.v[(r, j)] * scale;
                    for c in 0..3 {
                        self.pinv[(r, c)] += vr * self.w[(c, j)];
                    }
                }
            }
        }
        Ok(())
    }

    /// One Jacobi rotation making columns `p` and `q` of `w` orthogonal; false if they already
    /// are (to rounding).
    fn rotate(&mut self, p: usize, q: usize, negligible: f64) -> bool {
        let (mut alpha, mut beta, mut gamma) = (0.0, 0.0, 0.0);
        for r in 0..3 {
            let (a, b) = (self.w[(r, p)], self.w[(r, q)]);
            alpha += a * a;
            beta += b * b;
            gamma += a * b;
        }
        if alpha <= negligible
            || beta <= negligible
            || gamma.abs() <= ORTHOGONALITY * (alpha * beta).sqrt()
        {
            return false;
        }
        let zeta = (beta - alpha) / (2.0 * gamma);
        let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
        let c = 1.0 / (1.0 + t * t).sqrt();
        let s = c * t;
        for r in 0..3 {
            let (a, b) = (self.w[(r, p)], self.w[(r, q)]);
            self.w[(r, p)] = c * a - s * b;
            self.w[(r, q)] = s * a + c * b;
        }
        for r in 0..self.v.nrows() {
            let (a, b) = (self.v[(r, p)], self.v[(r, q)]);
            self.v[(r, p)] = c * a - s * b;
            self.v[(r, q)] = s * a + c * b;
        }
        true
    }

    /// `u_d = (CB)† d̂` (eq. 29); apply as `u = u_n − u_d` (eq. 41).
    pub fn compensation(&self, d_hat: &Vector3<f64>) -> DVector<f64> {
        &self.pinv * d_hat
    }

    /// [`Compensator::compensation`] into `out` (length `m`) without allocating.
    pub fn compensation_into(
        &self,
        d_hat: &Vector3<f64>,
        out: &mut DVector<f64>,
    ) -> Result<(), EsoError> {
        if out.len() != self.pinv.nrows() {
            return Err(EsoError::dimension("u_d", self.pinv.nrows(), out.len()));
        }
        out.gemv(1.0, &self.pinv, d_hat, 0.0);
        Ok(())
    }

    /// The part of `d̂` the compensation cancels: `CB (CB)† d̂`, the projection onto `range(CB)`.
    pub fn cancelled(&self, d_hat: &Vector3<f64>) -> Vector3<f64> {
        let mut out = Vector3::zeros();
        for j in 0..self.sigma.len() {
            let s = self.sigma[j];
            if s > self.tolerance * self.sigma_max && s > 0.0 {
                let col = self.w.column(j);
                let coef = col.dot(d_hat) / (s * s);
                out += col * coef;
            }
        }
        out
    }

    /// The part of `d̂` left uncancelled: `d̂ − CB (CB)† d̂` (orthogonal to `range(CB)`).
    pub fn residual(&self, d_hat: &Vector3<f64>) -> Vector3<f64> {
        d_hat - self.cancelled(d_hat)
    }

    /// `(CB)†` (`m × 3`).
    pub fn pseudo_inverse(&self) -> &DMatrix<f64> {
        &self.pinv
    }

    /// Numerical rank of `CB` at the tolerance.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Singular values of `CB`, largest first.
    pub fn singular_values(&self) -> Vec<f64> {
        let mut s: Vec<f64> = self.sigma.iter().copied().collect();
        s.sort_by(|a, b| b.total_cmp(a));
        s
    }

    /// Number of inputs `m`.
    pub fn input_dim(&self) -> usize {
        self.pinv.nrows()
    }

    /// The relative tolerance.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference_pinv(a: &DMatrix<f64>) -> DMatrix<f64> {
        a.clone().pseudo_inverse(1e-12).unwrap()
    }

    #[test]
    fn matches_nalgebra_svd_for_full_rank_and_wide_matrices() {
        let cases = [
            DMatrix::from_row_slice(3, 2, &[0.02, 0.0, 0.001, 0.0, 0.0, 0.04]),
            DMatrix::from_row_slice(3, 2, &[1.0, 2.0, -0.5, 0.3, 4.0, -1.0]),
            DMatrix::from_row_slice(
                3,
                4,
                &[1.0, 2.0, 0.0, 1.0, 0.0, 1.0, 3.0, -1.0, 2.0, 0.0, 1.0, 0.5],
            ),
            DMatrix::from_row_slice(3, 1, &[0.0, 3.0, 4.0]),
        ];
        for cb in cases {
            let c = Compensator::new(&cb, 1e-9).unwrap();
            let diff = (c.pseudo_inverse() - reference_pinv(&cb)).amax();
            assert!(diff < 1e-10 * reference_pinv(&cb).amax(), "{diff}");
            let mut expected: Vec<f64> = cb.singular_values().iter().copied().collect();
            expected.sort_by(|a, b| b.total_cmp(a));
            let got = c.singular_values();
            for (e, g) in expected.iter().zip(&got) {
                assert!((e - g).abs() < 1e-12 * expected[0], "{e} vs {g}");
            }
            assert_eq!(c.rank(), cb.ncols().min(3));
        }
    }

    #[test]
    fn rank_deficient_cb_is_handled_by_the_tolerance() {
        // second column nearly parallel to the first
        let cb = DMatrix::from_row_slice(3, 2, &[1.0, 2.0, 1.0, 2.0 + 1e-10, 0.0, 0.0]);
        let c = Compensator::new(&cb, 1e-6).unwrap();
        assert_eq!(c.rank(), 1);
        let d = Vector3::new(1.0, 1.0, 0.0);
        assert!(
            (cb.clone() * c.compensation(&d) - DVector::from_column_slice(d.as_slice())).amax()
                < 1e-9
        );
        assert!(Compensator::new(&cb, 0.0).unwrap().rank() == 2);
        let zero = DMatrix::zeros(3, 2);
        let c = Compensator::new(&zero, 1e-6).unwrap();
        assert_eq!(c.rank(), 0);
        assert_eq!(c.compensation(&d), DVector::zeros(2));
    }

    #[test]
    fn update_keeps_shape_and_rejects_bad_input() {
        let cb = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        let mut c = Compensator::new(&cb, 1e-6).unwrap();
        let before = c.clone();
        assert!(matches!(
            c.update(&DMatrix::zeros(3, 3)),
            Err(EsoError::Dimension { .. })
        ));
        let mut nan = cb.clone();
        nan[(2, 1)] = f64::NAN;
        assert!(matches!(c.update(&nan), Err(EsoError::NonFinite { .. })));
        assert_eq!(c, before);
        assert!(matches!(
            Compensator::new(&DMatrix::zeros(2, 2), 1e-6),
            Err(EsoError::Dimension { .. })
        ));
        assert!(matches!(
            Compensator::new(&DMatrix::zeros(3, 0), 1e-6),
            Err(EsoError::Dimension { .. })
        ));
        assert!(matches!(
            Compensator::new(&cb, 1.0),
            Err(EsoError::InvalidConfig { .. })
        ));
        let mut out = DVector::zeros(3);
        assert!(matches!(
            c.compensation_into(&Vector3::zeros(), &mut out),
            Err(EsoError::Dimension { .. })
        ));
        let rotated = DMatrix::from_row_slice(3, 2, &[0.0, 1.0, 1.0, 0.0, 0.0, 2.0]);
        c.update(&rotated).unwrap();
        assert!((c.pseudo_inverse() - reference_pinv(&rotated)).amax() < 1e-12);
    }
}
