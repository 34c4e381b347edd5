//! Feedback between triggers (beyond the paper): time-varying LQR gains along the plan.
//!
//! The paper applies the plan `w*(k_j + i | k_j)` open loop until the next trigger
//! (Algorithm 2). Here, between triggers,
//!
//! ```text
//! w(k_j + i) = w*(k_j + i | k_j) − K_i (y(k_j + i) − y*(k_j + i | k_j))
//! ```
//!
//! (heading difference wrapped), with the gains of the finite-horizon LQR of the plan's
//! linearization in output space:
//!
//! ```text
//! δy_{i+1} = A_i δy_i + B_i δw_i,   A_i = ∂y_{i+1}/∂y_i,   B_i = C B(φ(y_i))
//! P_N = σ τ3,   K_i = (R_i + B_iᵀ P_{i+1} B_i)⁻¹ B_iᵀ P_{i+1} A_i,
//! P_i = σ τ1 + A_iᵀ P_{i+1} (A_i − B_i K_i)
//! ```
//!
//! where `y_{i+1} = C (A φ(y_i) + B(φ(y_i)) w_i)` is one model step from the plan's output
//! (`A_i` by forward differences of the lift), `R_i = J_iᵀ (τ2 + τ2') J_i` the input
//! weights in model units and `σ` the feedback's `tracking_scale`: the plan is optimal for
//! the model, so a deviation from it is what the model did not predict, and is corrected
//! harder than the plan trades tracking against input (`J_i` the inverse input map's Jacobian at the plan,
//! [`crate::input_cost`]). The gains are computed once per solve; a step without a solve adds
//! one 2 × 3 product.
use crate::Weights;
use crate::input_cost::StageMap;
use koopman::KoopmanModel;
use koopman::model::ModelWorkspace;
use nalgebra::{DMatrix, DVector, Matrix2, Matrix2x3, Matrix3, Matrix3x2, Vector2, Vector3};
use sim::{State, wrap_angle};

/// Step of the forward differences of the lift.
const LIFT_STEP: f64 = 1e-6;

/// The gains `K_i` along one plan, with their workspace.
#[derive(Debug, Clone)]
pub struct PlanFeedback {
    gains: Vec<Matrix2x3<f64>>,
    a_y: Vec<Matrix3<f64>>,
    b_y: Vec<Matrix3x2<f64>>,
    n: usize,
    z: DVector<f64>,
    z_next: DVector<f64>,
    y_next: DVector<f64>,
    b: DMatrix<f64>,
}

impl PlanFeedback {
    /// Buffers for plans up to `n_max` stages of `model`.
    pub fn new(model: &KoopmanModel, n_max: usize) -> Self {
        let l = model.lifted_dim();
        Self {
            gains: vec![Matrix2x3::zeros(); n_max],
            a_y: vec![Matrix3::zeros(); n_max],
            b_y: vec![Matrix3x2::zeros(); n_max],
            n: 0,
            z: DVector::zeros(l),
            z_next: DVector::zeros(l),
            y_next: DVector::zeros(3),
            b: DMatrix::zeros(l, 2),
        }
    }

    /// Forgets the gains.
    pub fn clear(&mut self) {
        self.n = 0;
    }

    /// Stages with a gain.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True without gains.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The gain of stage `i`, if any.
    pub fn gain(&self, i: usize) -> Option<&Matrix2x3<f64>> {
        (i < self.n).then(|| &self.gains[i])
    }

    fn one_step(
        &mut self,
        model: &KoopmanModel,
        ws: &mut ModelWorkspace,
        y: &State,
        w: &Vector2<f64>,
    ) -> Vector3<f64> {
        model.lift_into(y, ws, &mut self.z);
        model.input_matrix_at(&self.z, &mut self.b);
        self.z_next.gemv(1.0, &model.a, &self.z, 0.0);
        self.z_next.gemv(1.0, &self.b, w, 1.0);
        self.y_next.gemv(1.0, &model.c, &self.z_next, 0.0);
        Vector3::new(self.y_next[0], self.y_next[1], self.y_next[2])
    }

    /// The gains of the plan `y[0 … n]`, `w[0 … n−1]` (module docs); `maps[i]` is the
    /// inverse input map's expansion at stage `i`.
    #[allow(clippy::too_many_arguments)]
    pub fn compute(
        &mut self,
        model: &KoopmanModel,
        ws: &mut ModelWorkspace,
        y: &[State],
        w: &[Vector2<f64>],
        maps: &[StageMap],
        weights: &Weights,
        tracking_scale: f64,
        n: usize,
    ) {
        assert!(n <= self.gains.len() && y.len() > n && w.len() >= n && maps.len() >= n);
        for i in 0..n {
            let base = self.one_step(model, ws, &y[i], &w[i]);
            // B(φ(y_i)) of the base point is still in `self.b`: B_i = C B(φ(y_i))
            let (cm, bm) = (&model.c, &self.b);
            self.b_y[i] =
                Matrix3x2::from_fn(|r, c| (0..cm.ncols()).map(|j| cm[(r, j)] * bm[(j, c)]).sum());
            for c in 0..3 {
                let mut yc = y[i];
                yc[c] += LIFT_STEP;
                let col = (self.one_step(model, ws, &yc, &w[i]) - base) / LIFT_STEP;
                self.a_y[i].set_column(c, &col);
            }
        }
        let q = Matrix3::from_diagonal(&Vector3::from(weights.tracking)) * tracking_scale;
        let mut p = Matrix3::from_diagonal(&Vector3::from(weights.terminal)) * tracking_scale;
        let tr = Matrix2::from_diagonal(&Vector2::new(
            weights.input[0] + weights.input_rate[0],
            weights.input[1] + weights.input_rate[1],
        ));
        for i in (0..n).rev() {
            let (a, b) = (&self.a_y[i], &self.b_y[i]);
            let r = maps[i].j.transpose() * tr * maps[i].j;
            let bp = b.transpose() * p;
            let s = r + bp * b;
            let k = match s.try_inverse() {
                Some(si) => si * bp * a,
                None => Matrix2x3::zeros(),
            };
            if !k.iter().all(|v| v.is_finite()) {
                self.n = 0;
                return;
            }
            self.gains[i] = k;
            p = q + a.transpose() * p * (a - b * k);
            p = (p + p.transpose()) * 0.5;
        }
        self.n = n;
    }

    /// `w*_i − K_i (y − y*_i)`, heading difference wrapped; `w_plan` without a gain.
    pub fn input(
        &self,
        i: usize,
        w_plan: &Vector2<f64>,
        y: &State,
        y_plan: &State,
    ) -> Vector2<f64> {
        match self.gain(i) {
            Some(k) => {
                let e = Vector3::new(
                    y[0] - y_plan[0],
                    y[1] - y_plan[1],
                    wrap_angle(y[2] - y_plan[2]),
                );
                w_plan - k * e
            }
            None => *w_plan,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analytic::kinematic_bilinear;
    use sim::BicycleParams;

    #[test]
    fn gains_stabilise_the_linearization_along_a_straight_plan() {
        let model = kinematic_bilinear(3, 0.05, &BicycleParams::nominal());
        let n = 25;
        let w = vec![Vector2::new(1.0, 0.0); n];
        let y: Vec<State> = (0..=n)
            .map(|i| State::new(0.05 * i as f64, 0.0, 0.0))
            .collect();
        let maps = vec![StageMap::linearize(&model.input_map, &w[0]); n];
        let mut fb = PlanFeedback::new(&model, n);
        let mut ws = model.workspace();
        fb.compute(&model, &mut ws, &y, &w, &maps, &Weights::tracking(), 1.0, n);
        assert_eq!(fb.len(), n);
        // a lateral offset to the left asks for a turn to the right (negative yaw rate), and
        // the closed loop of the first stage contracts
        let k = fb.gain(0).unwrap();
        let w_fb = fb.input(0, &w[0], &State::new(0.0, 0.1, 0.0), &y[0]);
        assert!(w_fb[1] < 0.0, "{w_fb}");
        let a_cl = fb.a_y[0] - fb.b_y[0] * k;
        let rho = a_cl
            .complex_eigenvalues()
            .iter()
            .map(|e| e.norm())
            .fold(0.0, f64::max);
        assert!(rho < 1.0, "ρ = {rho}");
        // exactly on the plan the input is the plan's
        assert_eq!(fb.input(3, &w[3], &y[3], &y[3]), w[3]);
    }
}
