//! The condensed output prediction of eq. 31, `Y = F z₀ + M W (+ o)`, on a time-varying
//! linear model.
//!
//! Stacking `Y = [y(k+1|k); …; y(k+N|k)]` and `W = [w(k|k); …; w(k+N−1|k)]`, the model
//! `z_{i+1} = A z_i + B_i w_i`, `y = C z` gives
//!
//! ```text
//! y_{i+1} = C A^{i+1} z₀ + Σ_{j ≤ i} C A^{i−j} B_j w_j (+ o_{i+1})
//! F = [C A; …; C A^N],   M_{ij} = C A^{i−j} B_j  (j ≤ i, else 0)
//! ```
//!
//! With the paper's input-linear model `B_j = B` and `M` is the block-Toeplitz matrix of
//! eq. 31. With a bilinear model `z⁺ = A z + B w + Σ_m w_m N_m z`, `B_j = B + [N₁ z̄_j, N₂ z̄_j]`
//! along a nominal trajectory `z̄` (docs/design.md#bilinear): the previous plan's inputs from the
//! measured lifted state, so the prediction is exact along that plan. The offset `o` carries the
//! ESO's estimate `d̂` in the offset-free mode: the ESO's model adds `d̂` to every one-step output
//! prediction, so with `Δz_i = φ(y_i + d̂_i) − φ(y_i)` it accumulates as `e₁ = Δz_0`,
//! `e_{i+1} = A e_i + Δz_i`, `o_i = C e_i` (`d̂_i = d̂` in the world frame; rotated with the
//! heading in the body frame).
//!
//! Every buffer is sized for the largest horizon at construction; a horizon `N ≤ N_max` uses
//! the leading rows and columns (the blocks of `M` do not depend on `N`).
use crate::config::BilinearPrediction;
use koopman::{KoopmanModel, Structure};
use nalgebra::{DMatrix, DMatrixView, DVector, DVectorView, Vector2};

/// Workspace and result of the condensed prediction.
#[derive(Debug, Clone)]
pub struct Prediction {
    n_max: usize,
    linear: bool,
    linear_built: bool,
    /// `Φ = [C; C A; …; C A^{N_max}]` (`3 (N_max + 1) × L`): block `k` is `C A^k`.
    phi: DMatrix<f64>,
    /// `B_j`, `j = 0 … N_max − 1`.
    b_stage: Vec<DMatrix<f64>>,
    /// Nominal lifted trajectory `z̄_0 … z̄_{N_max}`.
    zbar: Vec<DVector<f64>>,
    m: DMatrix<f64>,
    free: DVector<f64>,
    e: DVector<f64>,
    e_next: DVector<f64>,
}

impl Prediction {
    /// Buffers for horizons up to `n_max` with `model`'s dimensions.
    pub fn new(model: &KoopmanModel, n_max: usize) -> Self {
        let l = model.lifted_dim();
        let mut phi = DMatrix::zeros(3 * (n_max + 1), l);
        let mut ca = model.c.clone();
        for k in 0..=n_max {
            phi.rows_mut(3 * k, 3).copy_from(&ca);
            ca = &ca * &model.a;
        }
        Self {
            n_max,
            linear: model.structure() == Structure::Linear,
            linear_built: false,
            phi,
            b_stage: vec![model.b.clone(); n_max],
            zbar: vec![DVector::zeros(l); n_max + 1],
            m: DMatrix::zeros(3 * n_max, 2 * n_max),
            free: DVector::zeros(3 * n_max),
            e: DVector::zeros(l),
            e_next: DVector::zeros(l),
        }
    }

    /// The largest horizon.
    pub fn n_max(&self) -> usize {
        self.n_max
    }

    /// Builds `M` and `F z₀ + o` for horizon `n` from the lifted state `z0`.
    ///
    /// `nominal` (length ≥ `n`) are the inputs of the nominal trajectory (used by a bilinear
    /// model with [`BilinearPrediction::AlongPlan`]); `offset_steps[i]` is `Δz_i` of the
    /// offset-free mode at stage `i` (length ≥ `n`; the same at every stage when the
    /// disturbance is held in the world frame), or `None`.
    pub fn update(
        &mut self,
        model: &KoopmanModel,
        z0: &DVector<f64>,
        n: usize,
        nominal: &[Vector2<f64>],
        mode: BilinearPrediction,
        offset_steps: Option<&[DVector<f64>]>,
    ) {
        assert!(
            n >= 1 && n <= self.n_max,
            "horizon {n} outside 1..={}",
            self.n_max
        );
        self.zbar[0].copy_from(z0);
        if !self.linear {
            match mode {
                BilinearPrediction::AlongPlan => {
                    assert!(
                        nominal.len() >= n,
                        "nominal inputs shorter than the horizon"
                    );
                    for j in 0..n {
                        model.input_matrix_at(&self.zbar[j], &mut self.b_stage[j]);
                        let (head, tail) = self.zbar.split_at_mut(j + 1);
                        // z̄_{j+1} = A z̄_j + B(z̄_j) w̄_j (+ Δz_j): the nominal trajectory is the
                        // prediction itself, disturbance included, so that B_j is evaluated
                        // where the robot is predicted to be
                        tail[0].gemv(1.0, &model.a, &head[j], 0.0);
                        tail[0].gemv(1.0, &self.b_stage[j], &nominal[j], 1.0);
                        if let Some(dz) = offset_steps {
                            tail[0] += &dz[j];
                        }
                    }
                }
                BilinearPrediction::Frozen => {
                    model.input_matrix_at(z0, &mut self.b_stage[0]);
                    let (first, rest) = self.b_stage.split_at_mut(1);
                    for b in rest.iter_mut().take(n - 1) {
                        b.copy_from(&first[0]);
                    }
                }
            }
        }
        if !(self.linear && self.linear_built) {
            // block column j below the diagonal: [M_{jj}; …; M_{n−1,j}] = Φ_{0…n−1−j} B_j
            // (M_{ij} = C A^{i−j} B_j), one product per stage
            let rows = if self.linear { self.n_max } else { n };
            for j in 0..rows {
                let height = 3 * (rows - j);
                self.m.view_mut((3 * j, 2 * j), (height, 2)).gemm(
                    1.0,
                    &self.phi.rows(0, height),
                    &self.b_stage[j],
                    0.0,
                );
            }
            self.linear_built = self.linear;
        }
        // F z₀ = [C A; …; C A^n] z₀
        self.free
            .rows_mut(0, 3 * n)
            .gemv(1.0, &self.phi.rows(3, 3 * n), z0, 0.0);
        if let Some(dz) = offset_steps {
            assert!(dz.len() >= n, "offsets shorter than the horizon");
            self.e.copy_from(&dz[0]);
            for i in 0..n {
                let mut y = self.free.rows_mut(3 * i, 3);
                y.gemv(1.0, &model.c, &self.e, 1.0);
                if i + 1 < n {
                    self.e_next.gemv(1.0, &model.a, &self.e, 0.0);
                    self.e_next += &dz[i + 1];
                    std::mem::swap(&mut self.e, &mut self.e_next);
                }
            }
        }
    }

    /// `M` for horizon `n` (`3n × 2n`).
    pub fn m(&self, n: usize) -> DMatrixView<'_, f64> {
        self.m.view((0, 0), (3 * n, 2 * n))
    }

    /// `F z₀ + o` for horizon `n` (`3n`).
    pub fn free(&self, n: usize) -> DVectorView<'_, f64> {
        self.free.rows(0, 3 * n)
    }

    /// The input matrix `B_j` used at stage `j`.
    pub fn stage_input_matrix(&self, j: usize) -> &DMatrix<f64> {
        &self.b_stage[j]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analytic::{kinematic_bilinear, random_model};
    use nalgebra::Vector3;

    /// Rolls the time-varying linear model forward input by input: an independent way to get
    /// `Y` for given `W` (no condensing).
    fn rollout_ltv(
        model: &KoopmanModel,
        z0: &DVector<f64>,
        b: &[DMatrix<f64>],
        w: &[Vector2<f64>],
    ) -> Vec<Vector3<f64>> {
        let mut z = z0.clone();
        let mut out = Vec::new();
        for (bj, wj) in b.iter().zip(w) {
            z = &model.a * &z + bj * wj;
            let y = &model.c * &z;
            out.push(Vector3::new(y[0], y[1], y[2]));
        }
        out
    }

    #[test]
    fn condensed_prediction_equals_a_rollout_of_the_ltv_model() {
        for (seed, model) in [
            (1u64, random_model(7, true, 3)),
            (2, random_model(5, false, 4)),
        ] {
            let n = 9;
            let mut p = Prediction::new(&model, 12);
            let z0 = DVector::from_fn(model.lifted_dim(), |i, _| ((i as f64) * 0.37).sin());
            let nominal: Vec<_> = (0..12)
                .map(|i| Vector2::new(0.5 + 0.1 * i as f64, (seed as f64 + i as f64).cos()))
                .collect();
            p.update(
                &model,
                &z0,
                n,
                &nominal,
                BilinearPrediction::AlongPlan,
                None,
            );
            let w: Vec<_> = (0..n)
                .map(|i| Vector2::new((i as f64).sin(), 0.3 - 0.05 * i as f64))
                .collect();
            let wv = DVector::from_iterator(2 * n, w.iter().flat_map(|v| [v[0], v[1]]));
            let y = p.free(n) + p.m(n) * wv;
            let b: Vec<_> = (0..n).map(|j| p.stage_input_matrix(j).clone()).collect();
            let reference = rollout_ltv(&model, &z0, &b, &w);
            for i in 0..n {
                let d = (y.rows(3 * i, 3) - reference[i]).norm();
                assert!(d < 1e-10, "stage {i}: {d}");
            }
        }
    }

    #[test]
    fn along_the_nominal_plan_the_bilinear_prediction_is_exact() {
        let model = kinematic_bilinear(2, 0.05, &sim::BicycleParams::nominal());
        let n = 20;
        let mut p = Prediction::new(&model, n);
        let z0 = model.lift(&sim::State::new(0.3, -0.2, 2.5));
        let w: Vec<_> = (0..n)
            .map(|i| Vector2::new(1.0, 0.8 * (0.3 * i as f64).sin()))
            .collect();
        p.update(&model, &z0, n, &w, BilinearPrediction::AlongPlan, None);
        let wv = DVector::from_iterator(2 * n, w.iter().flat_map(|v| [v[0], v[1]]));
        let y = p.free(n) + p.m(n) * wv;
        let mut z = z0.clone();
        for i in 0..n {
            z = model.step(&z, &w[i]);
            let truth = model.output(&z);
            assert!((y.rows(3 * i, 3) - truth).norm() < 1e-10);
        }
    }

    #[test]
    fn offset_accumulates_the_one_step_disturbance() {
        // identity lift, A = I: the offset of step i is i · d̂
        let mut model = random_model(3, false, 9);
        model.a = DMatrix::identity(3, 3);
        model.c = DMatrix::identity(3, 3);
        let mut p = Prediction::new(&model, 5);
        let d = DVector::from_vec(vec![0.01, -0.02, 0.003]);
        p.update(
            &model,
            &DVector::zeros(3),
            5,
            &[],
            BilinearPrediction::AlongPlan,
            Some(&vec![d.clone(); 5]),
        );
        for i in 0..5 {
            let expect = &d * (i as f64 + 1.0);
            assert!((p.free(5).rows(3 * i, 3) - expect).norm() < 1e-14);
        }
    }
}
