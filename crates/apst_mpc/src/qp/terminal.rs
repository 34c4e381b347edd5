//! The terminal cone's exact step for a fixed set of equality rows: the scalar problem in the
//! cone's multiplier.
//!
//! With the rows held as equalities, the cone's residual `r = J W + d = P^{1/2} y_e(N)` at
//! the equality-constrained minimizer `W_eq` is `r_eq`, and moving along the directions the
//! equalities leave free, the stationarity `P W + q + A_aᵀ μ + λ Jᵀ r = 0` (`λ ≥ 0`, the
//! multiplier of `‖r‖² ≤ Γ²` halved) gives `r(λ) = (I + λK)⁻¹ r_eq`, where `K = J G Jᵀ`
//! (3 × 3, positive semidefinite) and `G` is the inverse of `P` on the equalities' null space
//! (`P⁻¹` without equalities). With `K = U diag(κ) Uᵀ` and `a = Uᵀ r_eq`,
//! `g(λ)² = ‖r(λ)‖² = Σ aᵢ² / (1 + λκᵢ)²` falls monotonically. Hard: `g(λ) = Γ`. Soft
//! (slack cost `ρ`): the same `λ` when its multiplier `λΓ ≤ ρ` (then `s = 0`), else
//! `λ g(λ) = ρ` (increasing in `λ`) and `s = g(λ) − Γ`. Each is a root of a monotone scalar
//! function, found by Newton's method safeguarded by bisection.
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// Most steps of a scalar root's search (bisection alone shrinks the bracket to 2⁻⁸⁰ of its
/// start in as many: below rounding for any bracket that fits an `f64`).
const ROOT_STEPS: usize = 80;

/// The cone's step: its multiplier, the slack, and `v = (I + λK)⁻¹ r_eq` (the residual there).
#[derive(Debug, Clone, Copy)]
pub(super) struct ConeStep {
    /// `λ ≥ 0` (0 where the cone holds at `W_eq`).
    pub lambda: f64,
    /// The soft cone's slack `s ≥ 0` (0 for a hard cone).
    pub slack: f64,
    /// `r(λ)`.
    pub v: Vector3<f64>,
}

impl ConeStep {
    /// No step (the cone absent or not binding; `v` then unused).
    pub const NONE: Self = Self {
        lambda: 0.0,
        slack: 0.0,
        v: Vector3::new(0.0, 0.0, 0.0),
    };
}

/// The step for the residual `r_eq` at the equality-constrained minimizer, `K` (module
/// docs), the radius `Γ` and, for a soft cone, the slack's cost `ρ`; `None` where it has no
/// root (the equalities leave the cone out of reach).
pub(super) fn cone_step(
    k: &Matrix3<f64>,
    r_eq: &Vector3<f64>,
    radius: f64,
    slack_cost: Option<f64>,
) -> Option<ConeStep> {
    if r_eq.norm() <= radius {
        return Some(ConeStep {
            lambda: 0.0,
            slack: 0.0,
            v: *r_eq,
        });
    }
    let eig = SymmetricEigen::new((k + k.transpose()) * 0.5);
    let kappa = eig.eigenvalues.map(|v| v.max(0.0));
    let a = eig.eigenvectors.transpose() * r_eq;
    // g(λ) and its derivative g'(λ) = −(1/g) Σ aᵢ² κᵢ / (1 + λκᵢ)³
    let g = |lambda: f64| {
        let (mut g2, mut dg2) = (0.0, 0.0);
        for i in 0..3 {
            let t = a[i] / (1.0 + lambda * kappa[i]);
            g2 += t * t;
            dg2 -= 2.0 * t * t * kappa[i] / (1.0 + lambda * kappa[i]);
        }
        let g = g2.sqrt();
        (g, if g > 0.0 { 0.5 * dg2 / g } else { 0.0 })
    };
    let on_boundary = root_of_decreasing(|l| {
        let (g, dg) = g(l);
        (g - radius, dg)
    });
    let (lambda, slack) = match (slack_cost, on_boundary) {
        (None, Some(l)) => (l, 0.0),
        (None, None) => return None,
        (Some(rho), Some(l)) if l * radius <= rho => (l, 0.0),
        (Some(rho), _) => {
            let l = root_of_decreasing(|l| {
                let (g, dg) = g(l);
                (rho - l * g, -(g + l * dg))
            })?;
            (l, (g(l).0 - radius).max(0.0))
        }
    };
    if !(lambda.is_finite() && lambda >= 0.0) {
        return None;
    }
    let v = eig.eigenvectors * Vector3::from_fn(|i, _| a[i] / (1.0 + lambda * kappa[i]));
    Some(ConeStep { lambda, slack, v })
}

/// The root `λ ≥ 0` of a function that falls monotonically in `λ` and is positive at 0,
/// given with its derivative: bracketed by doubling, then Newton's steps where they stay in the
/// bracket, else bisection, to a step below rounding; `None` when it is not positive at 0 or
/// has no root below `1e15`.
fn root_of_decreasing(f: impl Fn(f64) -> (f64, f64)) -> Option<f64> {
    let (f0, _) = f(0.0);
    if f0.is_nan() || f0 <= 0.0 {
        return None;
    }
    let mut hi = 1.0;
    while f(hi).0 > 0.0 {
        hi *= 2.0;
        if hi > 1e15 {
            return None;
        }
    }
    let mut lo = 0.0;
    let (mut x, (mut fx, mut dfx)) = (lo, f(lo));
    for _ in 0..ROOT_STEPS {
        let newton = x - fx / dfx;
        let next = if newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        let (fn_, dfn) = f(next);
        if fn_ > 0.0 {
            lo = next;
        } else {
            hi = next;
        }
        if fn_ == 0.0
            || (next - x).abs() <= 4.0 * f64::EPSILON * next
            || hi - lo <= 4.0 * f64::EPSILON * hi
        {
            return Some(next);
        }
        (x, fx, dfx) = (next, fn_, dfn);
    }
    Some(hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hard cone: `‖r(λ)‖ = Γ` at the root, and `r(λ) = (I + λK)⁻¹ r_eq` by a direct solve.
    #[test]
    fn a_hard_step_lands_on_the_boundary() {
        let k = Matrix3::new(2.0, 0.3, 0.0, 0.3, 1.0, 0.1, 0.0, 0.1, 0.5);
        let r = Vector3::new(1.0, -2.0, 0.5);
        let step = cone_step(&k, &r, 0.4, None).unwrap();
        assert!((step.v.norm() - 0.4).abs() < 1e-12, "{}", step.v.norm());
        let direct = (Matrix3::identity() + k * step.lambda)
            .lu()
            .solve(&r)
            .unwrap();
        assert!((direct - step.v).amax() < 1e-12);
        assert_eq!(step.slack, 0.0);
    }

    /// Inside the cone the step is zero.
    #[test]
    fn inside_the_cone_nothing_moves() {
        let r = Vector3::new(0.1, 0.1, 0.0);
        let step = cone_step(&Matrix3::identity(), &r, 1.0, Some(1.0)).unwrap();
        assert_eq!((step.lambda, step.slack, step.v), (0.0, 0.0, r));
    }

    /// A soft cone with a cheap slack: `λ g(λ) = ρ` and `s = g(λ) − Γ > 0`.
    #[test]
    fn a_cheap_slack_takes_part_of_the_violation() {
        let k = Matrix3::from_diagonal(&Vector3::new(1.0, 2.0, 3.0));
        let r = Vector3::new(3.0, 0.0, 0.0);
        let step = cone_step(&k, &r, 1.0, Some(0.5)).unwrap();
        let g = step.v.norm();
        assert!((step.lambda * g - 0.5).abs() < 1e-12);
        assert!((step.slack - (g - 1.0)).abs() < 1e-12 && step.slack > 0.0);
        // with a dear slack the step is the hard one
        let hard = cone_step(&k, &r, 1.0, None).unwrap();
        let dear = cone_step(&k, &r, 1.0, Some(1e6)).unwrap();
        assert_eq!((dear.lambda, dear.slack), (hard.lambda, 0.0));
    }

    /// Where the equalities fix the residual (`K = 0`), a hard cone has no step.
    #[test]
    fn a_cone_out_of_reach_has_no_step() {
        let r = Vector3::new(2.0, 0.0, 0.0);
        assert!(cone_step(&Matrix3::zeros(), &r, 1.0, None).is_none());
    }
}
