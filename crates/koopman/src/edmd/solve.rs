//! The least-squares solution of eq. 7, `Θ = V Gᵀ (G Gᵀ)†`, from the moments.
//!
//! The regressors are first scaled to unit mean square (`D = diag(1/√Rᵢᵢ)`), which makes the
//! ridge and the pseudo-inverse's cut-off independent of units:
//! `Θ = Q D (D R D + λ I)† D`, `R = G Gᵀ / M`, `Q = V Gᵀ / M`. Singular values below
//! `rcond · σ_max` are treated as zero (Moore–Penrose). A regressor that is zero on every sample
//! gets a zero coefficient. The same solve serves the instrumental-variable estimator, whose
//! `R = E[s ζᵀ]` is square but not symmetric (`Θ = Q R⁻¹` where it is invertible).
use nalgebra::DMatrix;

/// `Θ` and the numerical rank of the scaled Gram matrix.
pub fn least_squares(
    r: &DMatrix<f64>,
    q: &DMatrix<f64>,
    ridge: f64,
    rcond: f64,
) -> (DMatrix<f64>, usize) {
    let p = r.nrows();
    let d: Vec<f64> = (0..p)
        .map(|i| {
            // |·|: an instrumental-variable R = E[s ζᵀ] is not symmetric; for a Gram matrix
            // the diagonal is ≥ 0 and this is the same
            let v = r[(i, i)].abs();
            if v > 0.0 { 1.0 / v.sqrt() } else { 0.0 }
        })
        .collect();
    let mut scaled = DMatrix::from_fn(p, p, |i, j| d[i] * r[(i, j)] * d[j]);
    for i in 0..p {
        scaled[(i, i)] += ridge;
    }
    let svd = scaled.svd(true, true);
    let smax = svd.singular_values.max();
    let cut = rcond * smax;
    let rank = svd.singular_values.iter().filter(|s| **s > cut).count();
    let pinv = if smax > 0.0 {
        svd.pseudo_inverse(cut).expect("u and v were computed")
    } else {
        DMatrix::zeros(p, p)
    };
    let p_mat = DMatrix::from_fn(p, p, |i, j| d[i] * pinv[(i, j)] * d[j]);
    (q * p_mat, rank)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_well_posed_system_and_handles_a_duplicate_regressor() {
        // regressors g = [a, b, a] (third duplicates the first): minimum-norm solution splits
        let r = DMatrix::from_row_slice(3, 3, &[2.0, 0.5, 2.0, 0.5, 1.0, 0.5, 2.0, 0.5, 2.0]);
        // target t = 3 a − b: Q = E[t gᵀ]
        let q = DMatrix::from_row_slice(1, 3, &[3.0 * 2.0 - 0.5, 3.0 * 0.5 - 1.0, 3.0 * 2.0 - 0.5]);
        let (theta, rank) = least_squares(&r, &q, 0.0, 1e-12);
        assert_eq!(rank, 2);
        assert!((theta[0] - 1.5).abs() < 1e-12 && (theta[2] - 1.5).abs() < 1e-12);
        assert!((theta[1] + 1.0).abs() < 1e-12);
        // a ridge shrinks the coefficients
        let (shrunk, _) = least_squares(&r, &q, 0.1, 1e-12);
        assert!(shrunk.norm() < theta.norm());
    }
}
