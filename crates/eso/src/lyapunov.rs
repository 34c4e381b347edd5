//! The discrete Lyapunov equation of the certificate (eq. 27), by Smith's doubling.
use crate::EsoError;
use nalgebra::DMatrix;

/// Largest eigenvalue magnitude of a square matrix.
pub fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .fold(0.0, f64::max)
}

/// Solves `Φᵀ S Φ − S = −D` (eq. 27) for `S`.
///
/// The solution of a Schur-stable `Φ` (spectral radius `< 1`) is the series
/// `S = Σₖ (Φᵀ)ᵏ D Φᵏ`. Smith's doubling sums it in `O(log k)` steps:
///
/// ```text
/// S₀ = D,  Φ₀ = Φ;    S_{j+1} = S_j + Φ_jᵀ S_j Φ_j,   Φ_{j+1} = Φ_j²
/// ```
///
/// so that `S_j` holds the first `2ʲ` terms. It stops when the last increment is below
/// `1e-17 ‖S_j‖` (relative, in the max norm) or `Φ_j` vanishes, at most 100 doublings. For a
/// symmetric `D` the solution is symmetric and is returned exactly symmetric.
///
/// Errors: non-square or mismatched shapes, non-finite entries, and a `Φ` that is not Schur
/// stable (the spectral radius in the error).
pub fn solve_discrete_lyapunov(
    phi: &DMatrix<f64>,
    d: &DMatrix<f64>,
) -> Result<DMatrix<f64>, EsoError> {
    let n = phi.nrows();
    if phi.ncols() != n || n == 0 {
        return Err(EsoError::dimension(
            "Φ (Lyapunov)",
            "a non-empty square matrix",
            format!("{}×{}", phi.nrows(), phi.ncols()),
        ));
    }
    if d.shape() != (n, n) {
        return Err(EsoError::dimension(
            "D (Lyapunov)",
            format!("{n}×{n}"),
            format!("{}×{}", d.nrows(), d.ncols()),
        ));
    }
    if phi.iter().any(|v| !v.is_finite()) {
        return Err(EsoError::NonFinite { what: "Φ".into() });
    }
    if d.iter().any(|v| !v.is_finite()) {
        return Err(EsoError::NonFinite { what: "D".into() });
    }
    let rho = spectral_radius(phi);
    if rho.is_nan() || rho >= 1.0 {
        return Err(EsoError::NotSchurStable {
            spectral_radius: rho,
        });
    }
    let symmetric = (0..n).all(|i| (0..i).all(|j| d[(i, j)] == d[(j, i)]));
    let mut s = d.clone();
    let mut a = phi.clone();
    let mut tmp = DMatrix::zeros(n, n);
    let mut inc = DMatrix::zeros(n, n);
    let mut a2 = DMatrix::zeros(n, n);
    const MAX_DOUBLINGS: usize = 100;
    for _ in 0..MAX_DOUBLINGS {
        // inc = Aᵀ S A
        s.mul_to(&a, &mut tmp);
        a.tr_mul_to(&tmp, &mut inc);
        s += &inc;
        let inc_max = inc.amax();
        let s_max = s.amax();
        a.mul_to(&a, &mut a2);
        std::mem::swap(&mut a, &mut a2);
        if inc_max <= 1e-17 * s_max || a.amax() == 0.0 {
            if symmetric {
                let st = s.transpose();
                s += st;
                s *= 0.5;
            }
            return Ok(s);
        }
    }
    Err(EsoError::NoConvergence {
        what: "Smith doubling (Lyapunov)".into(),
        iterations: MAX_DOUBLINGS,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn residual(phi: &DMatrix<f64>, d: &DMatrix<f64>, s: &DMatrix<f64>) -> f64 {
        (phi.transpose() * s * phi - s + d).amax()
    }

    #[test]
    fn scalar_case_is_the_geometric_series() {
        let phi = DMatrix::from_element(1, 1, 0.9);
        let d = DMatrix::from_element(1, 1, 2.0);
        let s = solve_discrete_lyapunov(&phi, &d).unwrap();
        assert!((s[(0, 0)] - 2.0 / (1.0 - 0.81)).abs() < 1e-12);
    }

    #[test]
    fn nilpotent_and_non_normal_matrices_solve_with_small_residual() {
        let nil = DMatrix::from_row_slice(2, 2, &[-1.0, 1.0, -1.0, 1.0]);
        let d = DMatrix::identity(2, 2);
        let s = solve_discrete_lyapunov(&nil, &d).unwrap();
        assert!(residual(&nil, &d, &s) < 1e-14);
        let jordan =
            DMatrix::from_row_slice(3, 3, &[0.99, 5.0, 0.0, 0.0, 0.99, 5.0, 0.0, 0.0, 0.99]);
        let d = DMatrix::from_diagonal_element(3, 3, 0.5);
        let s = solve_discrete_lyapunov(&jordan, &d).unwrap();
        assert!(
            residual(&jordan, &d, &s) < 1e-9 * s.amax(),
            "{}",
            residual(&jordan, &d, &s)
        );
        assert_eq!(s, s.transpose());
    }

    #[test]
    fn unstable_nonsquare_and_nonfinite_inputs_are_errors() {
        let unstable = DMatrix::from_row_slice(2, 2, &[1.0, 0.1, 0.0, 0.5]);
        let d = DMatrix::identity(2, 2);
        match solve_discrete_lyapunov(&unstable, &d) {
            Err(EsoError::NotSchurStable { spectral_radius }) => {
                assert!((spectral_radius - 1.0).abs() < 1e-12)
            }
            other => panic!("{other:?}"),
        }
        let rect = DMatrix::zeros(2, 3);
        assert!(matches!(
            solve_discrete_lyapunov(&rect, &d),
            Err(EsoError::Dimension { .. })
        ));
        let small = DMatrix::from_element(2, 2, 0.1);
        assert!(matches!(
            solve_discrete_lyapunov(&small, &DMatrix::identity(3, 3)),
            Err(EsoError::Dimension { .. })
        ));
        let mut nan = small.clone();
        nan[(1, 0)] = f64::NAN;
        assert!(matches!(
            solve_discrete_lyapunov(&nan, &d),
            Err(EsoError::NonFinite { .. })
        ));
    }
}
