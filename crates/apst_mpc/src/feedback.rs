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
//! (`A_i`, `B_i` the relifted prediction's stage linearization at the plan's `(y_i, w_i)`,
//! [`crate::relifted::StageLinearization`]: `∂φ/∂y` in closed form for a dictionary),
//! `R_i = J_iᵀ (τ2 + τ2') J_i` the input
//! weights in model units and `σ` the feedback's `tracking_scale`: the plan is optimal for
//! the model, so a deviation from it is what the model did not predict, and is corrected
//! harder than the plan trades tracking against input (`J_i` the inverse input map's Jacobian at the plan,
//! [`crate::input_cost`]). The gains are computed once per solve; a step without a solve adds
//! one 2 × 3 product.
use crate::Weights;
use crate::input_cost::StageMap;
use crate::relifted::{Stage, StageLinearization};
use koopman::KoopmanModel;
use nalgebra::{Matrix2, Matrix2x3, Matrix3, Matrix3x2, Vector2, Vector3};
use sim::{State, wrap_angle};

/// The gains `K_i` along one plan, with their workspace.
#[derive(Debug, Clone)]
pub struct PlanFeedback {
    gains: Vec<Matrix2x3<f64>>,
    a_y: Vec<Matrix3<f64>>,
    b_y: Vec<Matrix3x2<f64>>,
    n: usize,
    stage: StageLinearization,
}

impl PlanFeedback {
    /// Buffers for plans up to `n_max` stages of `model`.
    pub fn new(model: &KoopmanModel, n_max: usize) -> Self {
        Self {
            gains: vec![Matrix2x3::zeros(); n_max],
            a_y: vec![Matrix3::zeros(); n_max],
            b_y: vec![Matrix3x2::zeros(); n_max],
            n: 0,
            stage: StageLinearization::new(model),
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

    /// The gains of the plan `y[0 … n]`, `w[0 … n−1]` with `n = w.len()` (module docs);
    /// `maps[i]` is the inverse input map's expansion at stage `i`.
    pub fn compute(
        &mut self,
        model: &KoopmanModel,
        y: &[State],
        w: &[Vector2<f64>],
        maps: &[StageMap],
        weights: &Weights,
        tracking_scale: f64,
    ) {
        let n = w.len();
        assert!(n <= self.gains.len() && y.len() > n && maps.len() >= n);
        for i in 0..n {
            let Stage { a, b, .. } = self.stage.at(model, &y[i], &w[i]);
            self.a_y[i] = a;
            self.b_y[i] = b;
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
        fb.compute(&model, &y, &w, &maps, &Weights::tracking(), 1.0);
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
