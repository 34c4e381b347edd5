//! The ISS certificate of Theorem 1 (eqs. 25–28) with an explicit ultimate bound.
//!
//! # Derivation
//!
//! The error system is `e⁺ = Φ e + G w` (eq. 24) with `G = [0; I]` (`6 × 3`) and `w = −Δd`
//! (integrating form) or `w = −d(k+1)` (paper form); see [`crate::observer`]. Let `δ` bound
//! `‖w‖` (Euclidean, over the three channels). For a Schur-stable `Φ` and `D ≻ 0`, eq. 27
//! `Φᵀ S Φ − S = −D` has a unique solution `S ≻ 0`, and `X(e) = eᵀ S e` (eq. 28) satisfies
//! eq. 25 with `λmin(S) ‖e‖² ≤ X(e) ≤ λmax(S) ‖e‖²`. Along the error system
//!
//! ```text
//! X(e⁺) − X(e) = −eᵀ D e + 2 eᵀ Φᵀ S G w + wᵀ Gᵀ S G w
//!              ≤ −λmin(D) ‖e‖² + 2 ‖ΦᵀSG‖ ‖e‖ ‖w‖ + ‖GᵀSG‖ ‖w‖²
//!              ≤ −α3 ‖e‖² + γ ‖w‖²,            (Young: 2ab ≤ ½λmin(D) a² + 2b²/λmin(D))
//! α3 = ½ λmin(D),   γ = 2 ‖ΦᵀSG‖² / λmin(D) + ‖GᵀSG‖
//! ```
//!
//! which is eq. 26 with the paper's `α3`; our `γ` is at most the paper's
//! `2‖(CA_i)ᵀS_i‖²/λmin(D_i) + ‖S_i‖` (the paper prints `‖S_i‖²`, which does not scale with
//! `X`; `ξᵀSξ ≤ ‖S‖ ‖ξ‖²`), because `‖G‖ = 1`. With `‖e‖² ≥ X/λmax(S)`:
//!
//! ```text
//! X(k+1) ≤ ρ_X X(k) + γ δ²,        ρ_X = 1 − α3 / λmax(S) ∈ [0, 1)
//! ```
//!
//! (`λmax(S) ≥ λmax(D) > α3` since `S = D + ΦᵀSΦ ⪰ D`). By induction
//! `X(k) ≤ ρ_Xᵏ X(0) + (1 − ρ_Xᵏ) X*` with `X* = γ δ² / (1 − ρ_X) = γ δ² λmax(S) / α3`; the
//! sublevel set `{X ≤ X*}` is forward invariant and attracts every trajectory. Hence the ultimate
//! bound (Remark 1: a neighbourhood of the origin, not the origin)
//!
//! ```text
//! limsup ‖e(k)‖ ≤ b = δ √(γ λmax(S) / (α3 λmin(S))),
//! ‖e(k)‖ ≤ √((ρ_Xᵏ λmax(S) ‖e(0)‖² + (1 − ρ_Xᵏ) X*) / λmin(S))      for every k,
//! ```
//!
//! and `‖e(k)‖ ≤ b` for all `k` when `X(e(0)) ≤ X*` (e.g. `e(0) = 0`). With the `fal` feedback the
//! certificate holds while every `|e1_i| ≤ δ_fal` ([`CertificateRegion::LinearZone`]).
//!
//! # A tighter peak bound (beyond the paper)
//!
//! The Lyapunov bound carries the condition number of `S` and is conservative (two orders of
//! magnitude for a ramp with poles near 1). From `e(0) = 0`, `e(k) = Σⱼ Φʲ G w(k−1−j)`, so
//! `‖e(k)‖ ≤ δ Σⱼ ‖ΦʲG‖₂ =: δ T`. The sum is truncated at the first `J` with `‖Φᴶ‖₂ ≤ 1e-6` and
//! the tail bounded rigorously: `Σ_{j≥J} ‖ΦʲG‖ ≤ ‖Φᴶ‖ T`, hence `T ≤ P_J / (1 − ‖Φᴶ‖)` with the
//! partial sum `P_J`. [`Certificate::peak_bound`] is `δ` times that; it also bounds
//! `limsup ‖e‖` from any start.
use crate::EsoError;
use crate::lyapunov::{solve_discrete_lyapunov, spectral_radius};
use nalgebra::DMatrix;

/// What the bound `δ` of a certificate bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DisturbanceInput {
    /// `‖Δd(k)‖ = ‖d(k+1) − d(k)‖ ≤ δ` (integrating form).
    Increment,
    /// `‖d(k)‖ ≤ δ` (paper form, eq. 24's `ξ = [0; −χ]`).
    Level,
}

/// Where the certificate holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CertificateRegion {
    /// Everywhere (linear feedback).
    Global,
    /// While `|e1_i| ≤ delta` in every channel (the `fal` feedback is linear there).
    LinearZone {
        /// The `fal` width.
        delta: f64,
    },
}

/// The outcome of Theorem 1's check; see the module docs for the symbols.
#[derive(Debug, Clone, PartialEq)]
pub struct Certificate {
    /// The error matrix `Φ` (eq. 24).
    pub phi: DMatrix<f64>,
    /// Spectral radius of `Φ` (`< 1`).
    pub spectral_radius: f64,
    /// `D ≻ 0` of eq. 27.
    pub d: DMatrix<f64>,
    /// `S ≻ 0` solving eq. 27.
    pub s: DMatrix<f64>,
    /// Largest entry of `|Φᵀ S Φ − S + D|`.
    pub residual: f64,
    /// `λmin(S)`.
    pub lambda_min_s: f64,
    /// `λmax(S)`.
    pub lambda_max_s: f64,
    /// `λmin(D)`.
    pub lambda_min_d: f64,
    /// `‖Φᵀ S G‖₂`.
    pub phi_t_s_g_norm: f64,
    /// `‖Gᵀ S G‖₂`.
    pub gt_s_g_norm: f64,
    /// `α3 = ½ λmin(D)` (eq. 26).
    pub alpha3: f64,
    /// `γ` of eq. 26 (coefficient of `‖w‖²`).
    pub gamma: f64,
    /// Contraction of `X` per sample, `ρ_X = 1 − α3/λmax(S)`.
    pub lyapunov_decay: f64,
    /// The bound `δ` on the disturbance input.
    pub delta_d_bound: f64,
    /// What `δ` bounds.
    pub input: DisturbanceInput,
    /// Where the certificate holds.
    pub region: CertificateRegion,
    /// The invariant level `X* = γ δ² λmax(S) / α3`.
    pub level: f64,
    /// The ultimate bound `b` on `‖e‖ = ‖[ŷ − y; d̂ − d]‖` (Theorem 1, module docs).
    pub ultimate_bound: f64,
    /// `δ Σⱼ ‖ΦʲG‖₂`: the peak of `‖e‖` from `e(0) = 0`, and an ultimate bound from any start
    /// (module docs; tighter than [`Certificate::ultimate_bound`], not part of Theorem 1).
    pub peak_bound: f64,
}

/// `Σⱼ ‖ΦʲG‖₂` with the rigorous tail bound of the module docs.
fn impulse_l1_gain(phi: &DMatrix<f64>, n: usize) -> Result<f64, EsoError> {
    const MAX_TERMS: usize = 1_000_000;
    let n2 = phi.nrows();
    let mut power = DMatrix::<f64>::identity(n2, n2);
    let mut next = DMatrix::<f64>::zeros(n2, n2);
    let mut partial = 0.0;
    for _ in 0..MAX_TERMS {
        partial += spectral_norm(&power.columns(n, n).into_owned());
        phi.mul_to(&power, &mut next);
        std::mem::swap(&mut power, &mut next);
        let norm = spectral_norm(&power);
        if norm <= 1e-6 {
            return Ok(partial / (1.0 - norm));
        }
    }
    Err(EsoError::NoConvergence {
        what: "impulse-response sum".into(),
        iterations: MAX_TERMS,
    })
}

fn spectral_norm(m: &DMatrix<f64>) -> f64 {
    m.singular_values().iter().copied().fold(0.0, f64::max)
}

fn symmetric_extremes(m: &DMatrix<f64>) -> (f64, f64) {
    let sym = (m + m.transpose()) * 0.5;
    let eig = sym.symmetric_eigenvalues();
    let min = eig.iter().copied().fold(f64::INFINITY, f64::min);
    let max = eig.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (min, max)
}

impl Certificate {
    /// Checks and certifies the error system `e⁺ = Φ e + [0; I] w` (`Φ` is `2n × 2n`) for
    /// `‖w‖ ≤ delta_d_bound` with the chosen `D`.
    pub fn compute(
        phi: &DMatrix<f64>,
        d: &DMatrix<f64>,
        delta_d_bound: f64,
        input: DisturbanceInput,
        region: CertificateRegion,
    ) -> Result<Certificate, EsoError> {
        if !(delta_d_bound.is_finite() && delta_d_bound >= 0.0) {
            return Err(EsoError::invalid("delta_d_bound", delta_d_bound, "[0, ∞)"));
        }
        let n2 = phi.nrows();
        if phi.ncols() != n2 || n2 == 0 || !n2.is_multiple_of(2) {
            return Err(EsoError::dimension(
                "Φ (certificate)",
                "2n × 2n",
                format!("{}×{}", phi.nrows(), phi.ncols()),
            ));
        }
        if d.shape() != (n2, n2) {
            return Err(EsoError::dimension(
                "D (certificate)",
                format!("{n2}×{n2}"),
                format!("{}×{}", d.nrows(), d.ncols()),
            ));
        }
        if d.iter().any(|v| !v.is_finite()) {
            return Err(EsoError::NonFinite { what: "D".into() });
        }
        let asym = (d - d.transpose()).amax();
        if asym > 1e-12 * d.amax().max(1.0) {
            return Err(EsoError::invalid(
                "D",
                format!("asymmetry {asym:e}"),
                "a symmetric matrix",
            ));
        }
        let (lambda_min_d, _) = symmetric_extremes(d);
        if lambda_min_d.is_nan() || lambda_min_d <= 0.0 {
            return Err(EsoError::NotPositiveDefinite {
                what: "D".into(),
                lambda_min: lambda_min_d,
            });
        }
        let rho = spectral_radius(phi);
        let s = solve_discrete_lyapunov(phi, d)?;
        let residual = (phi.transpose() * &s * phi - &s + d).amax();
        let (lambda_min_s, lambda_max_s) = symmetric_extremes(&s);
        if lambda_min_s.is_nan() || lambda_min_s <= 0.0 {
            return Err(EsoError::NotPositiveDefinite {
                what: "S".into(),
                lambda_min: lambda_min_s,
            });
        }
        let n = n2 / 2;
        let phi_t_s = phi.transpose() * &s;
        let phi_t_s_g = phi_t_s.columns(n, n).into_owned();
        let gt_s_g = s.view((n, n), (n, n)).into_owned();
        let phi_t_s_g_norm = spectral_norm(&phi_t_s_g);
        let (_, gt_s_g_norm) = symmetric_extremes(&gt_s_g);
        let alpha3 = 0.5 * lambda_min_d;
        let gamma = 2.0 * phi_t_s_g_norm * phi_t_s_g_norm / lambda_min_d + gt_s_g_norm;
        let lyapunov_decay = 1.0 - alpha3 / lambda_max_s;
        let delta2 = delta_d_bound * delta_d_bound;
        let level = gamma * delta2 * lambda_max_s / alpha3;
        let ultimate_bound = (level / lambda_min_s).sqrt();
        let peak_bound = delta_d_bound * impulse_l1_gain(phi, n)?;
        Ok(Certificate {
            phi: phi.clone(),
            spectral_radius: rho,
            d: d.clone(),
            s,
            residual,
            lambda_min_s,
            lambda_max_s,
            lambda_min_d,
            phi_t_s_g_norm,
            gt_s_g_norm,
            alpha3,
            gamma,
            lyapunov_decay,
            delta_d_bound,
            input,
            region,
            level,
            ultimate_bound,
            peak_bound,
        })
    }

    /// `X(e) = eᵀ S e` (eq. 28).
    pub fn lyapunov(&self, e: &[f64]) -> f64 {
        let n = self.s.nrows();
        assert_eq!(e.len(), n, "error vector of length {n}");
        let mut x = 0.0;
        for i in 0..n {
            for j in 0..n {
                x += e[i] * self.s[(i, j)] * e[j];
            }
        }
        x
    }

    /// The bound on `‖e(k)‖` after `k` samples from an error of norm `e0_norm`:
    /// `√((ρ_Xᵏ λmax(S) ‖e(0)‖² + (1 − ρ_Xᵏ) X*) / λmin(S))`.
    pub fn bound_at(&self, k: u32, e0_norm: f64) -> f64 {
        let r = self.lyapunov_decay.powi(k as i32);
        ((r * self.lambda_max_s * e0_norm * e0_norm + (1.0 - r) * self.level) / self.lambda_min_s)
            .sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_pair_bound_matches_hand_computation() {
        // n = 1, Φ = [[0, 1], [0, 0]] (deadbeat paper-form channel with E1 = E2 = 0), D = I:
        // S = I + ΦᵀSΦ ⇒ S = diag(1, 2); ΦᵀS = [[0, 0], [1, 0]] ⇒ ΦᵀSG = 0, GᵀSG = 2.
        let phi = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let c = Certificate::compute(
            &phi,
            &DMatrix::identity(2, 2),
            0.1,
            DisturbanceInput::Level,
            CertificateRegion::Global,
        )
        .unwrap();
        assert!((&c.s - DMatrix::from_diagonal(&nalgebra::dvector![1.0, 2.0])).amax() < 1e-15);
        assert!(c.phi_t_s_g_norm.abs() < 1e-12);
        assert!((c.gt_s_g_norm - 2.0).abs() < 1e-12);
        assert_eq!(c.alpha3, 0.5);
        assert!((c.gamma - 2.0).abs() < 1e-12);
        assert!((c.lyapunov_decay - 0.75).abs() < 1e-12);
        // b = δ √(γ λmax / (α3 λmin)) = 0.1 √(2 · 2 / 0.5) = 0.1 √8
        assert!((c.ultimate_bound - 0.1 * 8f64.sqrt()).abs() < 1e-12);
        assert!((c.bound_at(0, 0.0)).abs() < 1e-15);
        assert!((c.bound_at(1000, 3.0) - c.ultimate_bound).abs() < 1e-9);
        // e(k) = Σ Φʲ G w: ‖G‖ = 1, ‖ΦG‖ = 1, Φ² = 0 ⇒ peak δ (1 + 1)
        assert!((c.peak_bound - 0.2).abs() < 1e-15);
    }

    #[test]
    fn bad_d_and_bound_are_errors() {
        let phi = DMatrix::from_element(2, 2, 0.1);
        let cert = |d: &DMatrix<f64>, delta| {
            Certificate::compute(
                &phi,
                d,
                delta,
                DisturbanceInput::Increment,
                CertificateRegion::Global,
            )
        };
        let id = DMatrix::identity(2, 2);
        assert!(matches!(
            cert(&id, -1.0),
            Err(EsoError::InvalidConfig { .. })
        ));
        assert!(matches!(
            cert(&id, f64::NAN),
            Err(EsoError::InvalidConfig { .. })
        ));
        let indefinite = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        assert!(matches!(
            cert(&indefinite, 0.1),
            Err(EsoError::NotPositiveDefinite { .. })
        ));
        let asym = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
        assert!(matches!(
            cert(&asym, 0.1),
            Err(EsoError::InvalidConfig { .. })
        ));
        assert!(matches!(
            cert(&DMatrix::identity(3, 3), 0.1),
            Err(EsoError::Dimension { .. })
        ));
    }
}
