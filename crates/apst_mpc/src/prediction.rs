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
//! eq. 31. The offset `o` carries the ESO's estimate `d̂` in the offset-free mode: the ESO's
//! model adds `d̂` to every one-step output prediction, so with `Δz_i = φ(y_i + d̂_i) − φ(y_i)`
//! it accumulates as `e₁ = Δz_0`, `e_{i+1} = A e_i + Δz_i`, `o_i = C e_i` (`d̂_i = d̂` in the
//! world frame; rotated with the heading in the body frame).
//!
//! A bilinear model `z⁺ = A z + B w + Σ_m w_m N_m z` is linearized along a nominal trajectory
//! `z̄` (docs/design.md#bilinear): the nominal inputs `w̄` (the previous plan's) rolled out from
//! the measured lifted state, `Δz_i` included. Its first-order expansion there is
//!
//! ```text
//! z_{i+1} ≈ z̄_{i+1} + Ā_i (z_i − z̄_i) + B_i (w_i − w̄_i),
//! Ā_i = A + Σ_m w̄_{i,m} N_m,   B_i = B + [N₁ z̄_i, N₂ z̄_i]
//! ```
//!
//! so `M_{ij} = C Ā_i Ā_{i−1} … Ā_{j+1} B_j` and the free response is the nominal output minus
//! what the nominal inputs contribute, `free = C Z̄ − M W̄` (the offsets are in `z̄`). Along the
//! nominal inputs the prediction is the model's rollout exactly, and `M` is the model's true
//! sensitivity: a steering change turns the heading and with it the direction of every later
//! step (`Ā_i`'s `w̄₁ N₁` part), which `A` alone, in the place of `Ā_i`, leaves out.
//! [`BilinearPrediction::Frozen`] keeps `A` and one `B(z₀)`, the paper's single linearization.
//!
//! Every buffer is sized for the largest horizon at construction; a horizon `N ≤ N_max` uses
//! the leading rows and columns (the blocks of `M` do not depend on `N`).
use crate::config::BilinearPrediction;
use crate::relifted::{OutputDisturbance, ReliftedExpansion};
use koopman::{KoopmanModel, Structure};
use nalgebra::{DMatrix, DMatrixView, DVector, DVectorView, Vector2, Vector3};
use sim::State;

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
    /// `Ā_j = A + Σ_m w̄_{j,m} N_m` along the plan, `j = 0 … N_max − 1`.
    a_stage: Vec<DMatrix<f64>>,
    /// `Ā_i … Ā_{j+1} B_j` while a block column of `M` is built, and its next value.
    sens: DMatrix<f64>,
    sens_next: DMatrix<f64>,
    /// The nominal inputs `W̄` stacked (`2 N_max`).
    w_bar: DVector<f64>,
    /// The columns where `A + Σ N_m` may be nonzero, row by row (`a_start[r]..a_start[r+1]`
    /// indexes `a_cols`), and the same for `C`: rebuilt at every expansion within their
    /// capacity (no allocation), so that the products skip the lift's zeros.
    a_cols: Vec<usize>,
    a_start: Vec<usize>,
    c_cols: Vec<usize>,
    c_start: Vec<usize>,
    /// Nominal lifted trajectory `z̄_0 … z̄_{N_max}`.
    zbar: Vec<DVector<f64>>,
    m: DMatrix<f64>,
    free: DVector<f64>,
    e: DVector<f64>,
    e_next: DVector<f64>,
    /// [`BilinearPrediction::Relifted`]'s expansion.
    relifted: ReliftedExpansion,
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
            a_stage: if model.structure() == Structure::Linear {
                Vec::new()
            } else {
                vec![model.a.clone(); n_max]
            },
            sens: DMatrix::zeros(l, 2),
            sens_next: DMatrix::zeros(l, 2),
            w_bar: DVector::zeros(2 * n_max),
            a_cols: Vec::with_capacity(l * l),
            a_start: Vec::with_capacity(l + 1),
            c_cols: Vec::with_capacity(3 * l),
            c_start: Vec::with_capacity(4),
            zbar: vec![DVector::zeros(l); n_max + 1],
            m: DMatrix::zeros(3 * n_max, 2 * n_max),
            free: DVector::zeros(3 * n_max),
            e: DVector::zeros(l),
            e_next: DVector::zeros(l),
            relifted: ReliftedExpansion::new(model, n_max),
        }
    }

    /// Builds `M` and `free` for horizon `n` with [`BilinearPrediction::Relifted`]: the model's
    /// one-step map lifted again at every stage from the measured `x0`, expanded along
    /// `nominal` (length ≥ `n`), the observer's `disturbance` added to every step.
    pub fn update_relifted(
        &mut self,
        model: &KoopmanModel,
        x0: &State,
        n: usize,
        nominal: &[Vector2<f64>],
        disturbance: Option<&OutputDisturbance>,
    ) {
        self.check_horizon(n);
        // the lifted linear model's cached M is overwritten here
        self.linear_built = false;
        self.relifted.update(model, x0, n, nominal, disturbance);
        self.relifted
            .condense(n, nominal, &mut self.m, &mut self.free);
    }

    /// Panics unless `1 ≤ n ≤ N_max` (the buffers' size).
    fn check_horizon(&self, n: usize) {
        assert!(
            n >= 1 && n <= self.n_max,
            "horizon {n} outside 1..={}",
            self.n_max
        );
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
        self.check_horizon(n);
        self.zbar[0].copy_from(z0);
        if !self.linear && mode == BilinearPrediction::AlongPlan {
            self.update_along_plan(model, n, nominal, offset_steps);
            return;
        }
        if !self.linear {
            // Frozen: B(z₀) at every stage
            model.input_matrix_at(z0, &mut self.b_stage[0]);
            let (first, rest) = self.b_stage.split_at_mut(1);
            for b in rest.iter_mut().take(n - 1) {
                b.copy_from(&first[0]);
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

    /// The bilinear model's expansion along the nominal inputs (module docs): the nominal
    /// trajectory `z̄`, `Ā_j`, `B_j`, `M_{ij} = C Ā_i … Ā_{j+1} B_j` and `free = C Z̄ − M W̄`.
    fn update_along_plan(
        &mut self,
        model: &KoopmanModel,
        n: usize,
        nominal: &[Vector2<f64>],
        offset_steps: Option<&[DVector<f64>]>,
    ) {
        assert!(
            nominal.len() >= n,
            "nominal inputs shorter than the horizon"
        );
        if let Some(dz) = offset_steps {
            assert!(dz.len() >= n, "offsets shorter than the horizon");
        }
        for j in 0..n {
            model.input_matrix_at(&self.zbar[j], &mut self.b_stage[j]);
            let a_j = &mut self.a_stage[j];
            a_j.copy_from(&model.a);
            for (m, n_m) in model.n.iter().enumerate() {
                let w_m = nominal[j][m];
                a_j.zip_apply(n_m, |a, b| *a += w_m * b);
            }
            let (head, tail) = self.zbar.split_at_mut(j + 1);
            // z̄_{j+1} = A z̄_j + B(z̄_j) w̄_j (+ Δz_j): the nominal trajectory is the
            // prediction itself, disturbance included, so that B_j is evaluated where the
            // robot is predicted to be
            tail[0].gemv(1.0, &model.a, &head[j], 0.0);
            tail[0].gemv(1.0, &self.b_stage[j], &nominal[j], 1.0);
            if let Some(dz) = offset_steps {
                tail[0] += &dz[j];
            }
            self.w_bar[2 * j] = nominal[j][0];
            self.w_bar[2 * j + 1] = nominal[j][1];
        }
        // block column j: M_{jj} = C B_j, then M_{i+1,j} = C Ā_{i+1} (Ā_i … B_j): N²/2
        // products of L × L by L × 2, written out on the column-major storage (nalgebra's
        // general product costs more than the arithmetic at these sizes) and over the
        // entries that can be nonzero only (a lift's `A` and `N_m` are mostly zeros)
        let l = model.lifted_dim();
        self.sparsity(model);
        let c = model.c.as_slice();
        for j in 0..n {
            self.sens.copy_from(&self.b_stage[j]);
            for i in j..n {
                let (p0, p1) = self.sens.as_slice().split_at(l);
                let mut block = [[0.0; 3]; 2];
                for r in 0..3 {
                    let (mut acc0, mut acc1) = (0.0, 0.0);
                    for &k in &self.c_cols[self.c_start[r]..self.c_start[r + 1]] {
                        let c_rk = c[3 * k + r];
                        acc0 += c_rk * p0[k];
                        acc1 += c_rk * p1[k];
                    }
                    block[0][r] = acc0;
                    block[1][r] = acc1;
                }
                for (col, values) in block.iter().enumerate() {
                    for (r, v) in values.iter().enumerate() {
                        self.m[(3 * i + r, 2 * j + col)] = *v;
                    }
                }
                if i + 1 < n {
                    let a = self.a_stage[i + 1].as_slice();
                    let (n0, n1) = self.sens_next.as_mut_slice().split_at_mut(l);
                    for r in 0..l {
                        let (mut acc0, mut acc1) = (0.0, 0.0);
                        for &k in &self.a_cols[self.a_start[r]..self.a_start[r + 1]] {
                            let a_rk = a[k * l + r];
                            acc0 += a_rk * p0[k];
                            acc1 += a_rk * p1[k];
                        }
                        n0[r] = acc0;
                        n1[r] = acc1;
                    }
                    std::mem::swap(&mut self.sens, &mut self.sens_next);
                }
            }
        }
        // free = C Z̄ − M W̄ (M is lower block triangular; its upper blocks are not read)
        for i in 0..n {
            let mut y = self.free.rows_mut(3 * i, 3);
            y.gemv(1.0, &model.c, &self.zbar[i + 1], 0.0);
            y.gemv(
                -1.0,
                &self.m.view((3 * i, 0), (3, 2 * (i + 1))),
                &self.w_bar.rows(0, 2 * (i + 1)),
                1.0,
            );
        }
    }

    /// The nonzero patterns of `A + Σ N_m` (a superset of every `Ā_i`'s) and of `C`, row by
    /// row, into the buffers sized at construction.
    fn sparsity(&mut self, model: &KoopmanModel) {
        let l = model.lifted_dim();
        self.a_cols.clear();
        self.a_start.clear();
        self.c_cols.clear();
        self.c_start.clear();
        for r in 0..l {
            self.a_start.push(self.a_cols.len());
            for k in 0..l {
                if model.a[(r, k)] != 0.0 || model.n.iter().any(|n_m| n_m[(r, k)] != 0.0) {
                    self.a_cols.push(k);
                }
            }
        }
        self.a_start.push(self.a_cols.len());
        for r in 0..3 {
            self.c_start.push(self.c_cols.len());
            for k in 0..l {
                if model.c[(r, k)] != 0.0 {
                    self.c_cols.push(k);
                }
            }
        }
        self.c_start.push(self.c_cols.len());
    }

    /// `M` for horizon `n` (`3n × 2n`).
    pub fn m(&self, n: usize) -> DMatrixView<'_, f64> {
        self.m.view((0, 0), (3 * n, 2 * n))
    }

    /// `F z₀ + o` for horizon `n` (`3n`).
    pub fn free(&self, n: usize) -> DVectorView<'_, f64> {
        self.free.rows(0, 3 * n)
    }

    /// The predicted output of stage `i` of horizon `n` for the stacked inputs `w` (at least
    /// `2 (i + 1)` of them; a solution `[W; s]` will do): `y_{i+1} = free_i + Σ_{j ≤ i} M_{ij}
    /// w_j`, the block row `i` of eq. 31.
    pub fn output(&self, n: usize, i: usize, w: &[f64]) -> Vector3<f64> {
        assert!(i < n && n <= self.n_max && w.len() >= 2 * (i + 1));
        let mut y = Vector3::new(self.free[3 * i], self.free[3 * i + 1], self.free[3 * i + 2]);
        for (c, wc) in w.iter().enumerate().take(2 * (i + 1)) {
            for r in 0..3 {
                y[r] += self.m[(3 * i + r, c)] * wc;
            }
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analytic::{kinematic_bilinear, random_model};
    use nalgebra::Vector3;
    use std::ops::AddAssign;

    /// Rolls the model's first-order expansion at the nominal inputs forward stage by stage
    /// (no condensing): `z_{j+1} = Ā_j z_j + B_j w_j − Σ_m w̄_{j,m} N_m z̄_j`, with `z̄`, `Ā_j`
    /// and `B_j` built here from the model.
    fn rollout_expansion(
        model: &KoopmanModel,
        z0: &DVector<f64>,
        nominal: &[Vector2<f64>],
        w: &[Vector2<f64>],
    ) -> Vec<Vector3<f64>> {
        let mut zbar = z0.clone();
        let mut z = z0.clone();
        let mut out = Vec::new();
        for (wbar, wj) in nominal.iter().zip(w) {
            let mut b = model.b.clone();
            let mut a = model.a.clone();
            let mut c = DVector::zeros(z0.len());
            for (m, nm) in model.n.iter().enumerate() {
                let col = nm * &zbar;
                b.column_mut(m).add_assign(&col);
                a += nm * wbar[m];
                c -= col * wbar[m];
            }
            z = &a * &z + &b * wj + c;
            zbar = model.step(&zbar, wbar);
            let y = &model.c * &z;
            out.push(Vector3::new(y[0], y[1], y[2]));
        }
        out
    }

    #[test]
    fn condensed_prediction_equals_a_rollout_of_the_expansion() {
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
            let reference = rollout_expansion(&model, &z0, &nominal[..n], &w);
            for i in 0..n {
                let d = (y.rows(3 * i, 3) - reference[i]).norm();
                assert!(d < 1e-10, "stage {i}: {d}");
            }
        }
    }

    /// The analytic model of the nominal robot expanded along a steering sweep of `n` stages
    /// from a pose off the origin: the model, `z₀`, the nominal inputs and the prediction.
    fn kinematic_along_plan(
        n: usize,
    ) -> (KoopmanModel, DVector<f64>, Vec<Vector2<f64>>, Prediction) {
        let model = kinematic_bilinear(2, 0.05, &sim::BicycleParams::nominal());
        let mut p = Prediction::new(&model, n);
        let z0 = model.lift(&sim::State::new(0.3, -0.2, 2.5));
        let nominal: Vec<_> = (0..n)
            .map(|i| Vector2::new(1.0, 0.8 * (0.3 * i as f64).sin()))
            .collect();
        p.update(
            &model,
            &z0,
            n,
            &nominal,
            BilinearPrediction::AlongPlan,
            None,
        );
        (model, z0, nominal, p)
    }

    #[test]
    fn along_the_plan_m_is_the_derivative_of_the_bilinear_rollout() {
        // a steering change turns the heading and with it every later step: central
        // differences of the model's own rollout at the nominal inputs give M
        let n = 12;
        let (model, z0, nominal, p) = kinematic_along_plan(n);
        let rollout = |w: &[Vector2<f64>]| {
            let mut z = z0.clone();
            let mut y = DVector::zeros(3 * n);
            for (i, wi) in w.iter().enumerate() {
                z = model.step(&z, wi);
                y.rows_mut(3 * i, 3).copy_from(&model.output(&z));
            }
            y
        };
        let h = 1e-6;
        for col in 0..2 * n {
            let mut plus = nominal.clone();
            let mut minus = nominal.clone();
            plus[col / 2][col % 2] += h;
            minus[col / 2][col % 2] -= h;
            let fd = (rollout(&plus) - rollout(&minus)) / (2.0 * h);
            let d = (p.m(n).column(col) - fd).amax();
            assert!(d < 1e-7, "column {col}: {d}");
        }
        // the yaw rate's effect on a later position is there (A alone leaves it out)
        assert!(p.m(n)[(3 * (n - 1) + 1, 1)].abs() > 1e-3);
    }

    #[test]
    fn along_the_nominal_plan_the_bilinear_prediction_is_exact() {
        let n = 20;
        let (model, z0, w, p) = kinematic_along_plan(n);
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
