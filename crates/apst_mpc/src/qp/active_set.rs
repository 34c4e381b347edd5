//! The QP `min ½ wᵀ P w + qᵀ w` s.t. `A w ≤ b` (input and rate rows) and, optionally, the
//! terminal cone `‖J w + d‖ ≤ Γ (+ s)`, by a primal-dual active-set method from the
//! unconstrained minimizer `w₀ = −P⁻¹ q`, on the Cholesky factor `P = L Lᵀ`.
//!
//! With the rows `A_a` of the active set held as equalities, the stationarity
//! `P w + q + A_aᵀ μ = 0` and `A_a w = b_a` give `w = w₀ − P⁻¹ A_aᵀ μ` with
//! `S μ = A_a w₀ − b_a`, `S = A_a P⁻¹ A_aᵀ = Yᵀ Y`, `Y = L⁻¹ A_aᵀ` (one column per active row)
//! and `S`'s Cholesky factor, both kept across changes (a row added: one more row of the
//! factor; a row removed: a rank-one update by rotations). With the cone, the step of
//! [`super::terminal`] on the active rows' null space follows from that point, and moves `μ`
//! by the cone's share of the stationarity `P w + q + A_aᵀ μ + λ Jᵀ r = 0`; what it needs
//! of the active rows is `B = Yᵀ V` (`V = L⁻¹ Jᵀ`, a row per active row, kept across
//! changes) and `F = L_S⁻¹ B`, so a change costs `O(m² + m·2N)` for `m` active rows.
//!
//! The rows `w₀` violates start active (where the plan saturates most of them bind). Then
//! each change drops the row of the most negative multiplier, or else adds the most violated
//! row; a row that depends on the active ones replaces the one whose multiplier reaches zero
//! first as the new row's grows (the dual method's partial step). The result is accepted only
//! where every `μ ≥ 0`, every row holds, and the cone holds with `λ ≥ 0` (on its boundary where
//! `λ > 0`): the KKT conditions of the convex problem, so it is its exact optimum. A singular
//! `S`, a cone out of reach, or too many changes: not solved (Clarabel then solves).
use super::QpData;
use super::terminal::ConeStep;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// Without the cone: most changes of the active set (removals, additions, exchanges).
const MAX_CHANGES: usize = 60;

/// With the cone, a plan that saturates over the horizon (tens of changes, each with the
/// cone's step on the active rows' null space) costs the active set about as much as the
/// interior-point method, and its attempts that fail cost both: where `w₀` violates more rows
/// than one in this many decision variables (at least [`CONE_MIN_START`]), the solve is left
/// to Clarabel at once, and it is given up after more than one change in
/// [`CONE_CHANGES_DIVISOR`] variables (at least [`MAX_CHANGES`] / 6). Measured over `kmpc experiment paper` (docs/benchmarks.md, "The cone
/// and the bounds together").
const CONE_START_DIVISOR: usize = 10;
/// See [`CONE_START_DIVISOR`].
const CONE_MIN_START: usize = 5;
/// See [`CONE_START_DIVISOR`].
const CONE_CHANGES_DIVISOR: usize = 2;

/// A row counts as violated below `−VIOLATION · (1 + |b_j|)` (the active rows hold to
/// rounding).
pub(super) const VIOLATION: f64 = 1e-9;

/// The terminal cone for [`ActiveSet::solve`]: `Jᵀ` (`2N × 3`), `d`, `Γ`, and the slack's
/// cost `ρ` where it is soft.
pub(super) struct Cone<'a> {
    pub jt: &'a DMatrix<f64>,
    pub d: Vector3<f64>,
    pub radius: f64,
    pub slack_cost: Option<f64>,
}

/// The active-set solver's buffers, allocated once per horizon.
pub(super) struct ActiveSet {
    /// The nonnegative rows of `A` by row: `entries[ptr[j]..ptr[j + 1]]` = (column, index in
    /// `a_nz`).
    ptr: Vec<usize>,
    entries: Vec<(usize, usize)>,
    active: Vec<usize>,
    /// `is_active[j]`: row `j` is in `active`.
    is_active: Vec<bool>,
    /// `1 / (1 + |b_j|)`: a row's violation is measured relative to its bound.
    inv_scale: Vec<f64>,
    /// `Y = L⁻¹ A_aᵀ`, column `j` for `active[j]` (`2N × 2N`, the first columns used).
    y: DMatrix<f64>,
    /// The Cholesky factor of `S` (its top-left block used).
    schur: DMatrix<f64>,
    mu: DVector<f64>,
    w0: DVector<f64>,
    t: DVector<f64>,
    /// A row of `S`'s factor being computed.
    row: DVector<f64>,
    /// With the cone: `V = L⁻¹ Jᵀ`, `B = Yᵀ V` (a row per active row, kept across changes),
    /// `F = L_S⁻¹ B` (per change), `K₀ = Vᵀ V` and `r₀ = J w₀ + d`.
    v: DMatrix<f64>,
    b: DMatrix<f64>,
    f: DMatrix<f64>,
    k0: Matrix3<f64>,
    r0: Vector3<f64>,
    cone_on: bool,
    /// Changes of the active set in the last solve.
    pub(super) changes: usize,
}

impl ActiveSet {
    /// Buffers for `data`'s shape.
    pub(super) fn new(data: &QpData) -> Self {
        let nw = 2 * data.shape.n;
        let rows = data.shape.nonneg_rows();
        let mut lists: Vec<Vec<(usize, usize)>> = vec![Vec::new(); rows];
        for col in 0..nw {
            for k in data.a_colptr[col]..data.a_colptr[col + 1] {
                if data.a_rowval[k] < rows {
                    lists[data.a_rowval[k]].push((col, k));
                }
            }
        }
        let mut ptr = vec![0];
        let mut entries = Vec::new();
        for l in lists {
            entries.extend(l);
            ptr.push(entries.len());
        }
        Self::from_rows(ptr, entries, nw)
    }

    /// Buffers for `nw` variables and the rows `entries[ptr[j]..ptr[j + 1]]`.
    fn from_rows(ptr: Vec<usize>, entries: Vec<(usize, usize)>, nw: usize) -> Self {
        let rows = ptr.len() - 1;
        Self {
            ptr,
            entries,
            active: Vec::with_capacity(nw),
            is_active: vec![false; rows],
            inv_scale: vec![1.0; rows],
            y: DMatrix::zeros(nw, nw),
            schur: DMatrix::zeros(nw, nw),
            mu: DVector::zeros(nw),
            w0: DVector::zeros(nw),
            t: DVector::zeros(nw),
            row: DVector::zeros(nw),
            v: DMatrix::zeros(nw, 3),
            b: DMatrix::zeros(nw, 3),
            f: DMatrix::zeros(nw, 3),
            k0: Matrix3::zeros(),
            r0: Vector3::zeros(),
            cone_on: false,
            changes: 0,
        }
    }

    /// `b_j − a_jᵀ w`.
    fn residual(&self, data: &QpData, j: usize, w: &DVector<f64>) -> f64 {
        let row = &self.entries[self.ptr[j]..self.ptr[j + 1]];
        data.b[j] - row.iter().map(|&(c, k)| data.a_nz[k] * w[c]).sum::<f64>()
    }

    /// Solves from `w₀` in `x[..2N]` with the factor `l` of `P`, with the terminal `cone` if
    /// any; on success `x` is the optimum (with a soft cone, its slack in `x[2N]`). False where
    /// it is not found (module docs).
    pub(super) fn solve(
        &mut self,
        data: &QpData,
        l: &DMatrix<f64>,
        cone: Option<&Cone<'_>>,
        x: &mut DVector<f64>,
    ) -> bool {
        let nw = 2 * data.shape.n;
        self.cone_on = false;
        if let Some(cone) = cone
            && !self.set_cone(l, cone, x)
        {
            return false;
        }
        self.start(data, l, x);
        let max_changes = match cone {
            None => MAX_CHANGES,
            Some(_) if self.active.len() > (nw / CONE_START_DIVISOR).max(CONE_MIN_START) => {
                return false;
            }
            Some(_) => (nw / CONE_CHANGES_DIVISOR).max(MAX_CHANGES / 6),
        };
        loop {
            if !self.multipliers(data) {
                return false;
            }
            let step = match cone {
                Some(cone) => match self.cone_step(cone) {
                    Some(step) => step,
                    None => return false,
                },
                None => ConeStep::NONE,
            };
            if !self.point(l, &step, x) {
                return false;
            }
            if cone.is_some_and(|c| c.slack_cost.is_some()) {
                x[nw] = step.slack;
            }
            let m = self.active.len();
            let drop = (0..m)
                .filter(|&i| self.mu[i] < 0.0)
                .min_by(|&a, &b| self.mu[a].total_cmp(&self.mu[b]));
            if let Some(i) = drop {
                if !self.remove(i) {
                    return false;
                }
            } else {
                let Some(j) = self.most_violated(data, x) else {
                    return true;
                };
                if m == nw {
                    return false;
                }
                if !self.add(data, l, j) && !self.replace_dependent(data, l, j) {
                    return false;
                }
            }
            self.changes += 1;
            if self.changes > max_changes {
                return false;
            }
        }
    }

    /// The first active set from `w₀` in `x`: every row it violates, in row order, but one
    /// that depends on those before it.
    fn start(&mut self, data: &QpData, l: &DMatrix<f64>, x: &DVector<f64>) {
        let nw = 2 * data.shape.n;
        self.w0.copy_from(&x.rows(0, nw));
        for &j in &self.active {
            self.is_active[j] = false;
        }
        self.active.clear();
        self.changes = 0;
        for (scale, b) in self.inv_scale.iter_mut().zip(&data.b) {
            *scale = 1.0 / (1.0 + b.abs());
        }
        for j in 0..data.shape.nonneg_rows() {
            let s = self.residual(data, j, x) * self.inv_scale[j];
            if s < -VIOLATION && self.active.len() < nw && !self.add(data, l, j) {
                self.is_active[j] = false;
                self.active.pop();
            }
        }
    }

    /// The inactive row violated the most at `x`, if any.
    fn most_violated(&self, data: &QpData, x: &DVector<f64>) -> Option<usize> {
        let mut worst = None;
        let mut worst_s = 0.0;
        for j in 0..data.shape.nonneg_rows() {
            let s = self.residual(data, j, x) * self.inv_scale[j];
            if s < -VIOLATION && s < worst_s && !self.is_active[j] {
                worst = Some(j);
                worst_s = s;
            }
        }
        worst
    }

    /// The cone's `V = L⁻¹ Jᵀ`, `K₀ = Vᵀ V` and `r₀ = J w₀ + d` for a solve from `w₀` in `x`;
    /// false where `L` has a zero diagonal.
    fn set_cone(&mut self, l: &DMatrix<f64>, cone: &Cone<'_>, x: &DVector<f64>) -> bool {
        let nw = self.w0.len();
        self.cone_on = true;
        self.v.copy_from(cone.jt);
        if !l.solve_lower_triangular_mut(&mut self.v) {
            return false;
        }
        self.k0 = Matrix3::from_fn(|r, c| self.v.column(r).dot(&self.v.column(c)));
        self.r0 = cone.d;
        for c in 0..3 {
            self.r0[c] += cone.jt.column(c).dot(&x.rows(0, nw));
        }
        true
    }

    /// `x[..2N] = w₀ − L⁻ᵀ (Y μ + λ V r(λ))`: the minimizer with the active rows as
    /// equalities, moved by the cone's step (stationarity with the multipliers `μ` of after
    /// the step).
    fn point(&mut self, l: &DMatrix<f64>, step: &ConeStep, x: &mut DVector<f64>) -> bool {
        let nw = self.w0.len();
        let m = self.active.len();
        self.t
            .gemv(1.0, &self.y.columns(0, m), &self.mu.rows(0, m), 0.0);
        if step.lambda > 0.0 {
            self.t.gemv(step.lambda, &self.v, &step.v, 1.0);
        }
        if !l.tr_solve_lower_triangular_mut(&mut self.t) {
            return false;
        }
        let mut w = x.rows_mut(0, nw);
        w.copy_from(&self.w0);
        w -= &self.t;
        true
    }

    /// The cone's step ([`super::terminal`]) on the active rows' null space, from the
    /// multipliers `μ` of the equality-constrained minimizer: there `r_eq = r₀ − Bᵀ μ`; with
    /// `F = L_S⁻¹ B`, `K = K₀ − Fᵀ F` (`J G Jᵀ`), and the step moves `μ` by
    /// `−λ S⁻¹ B r(λ) = −λ L_S⁻ᵀ F r(λ)`. `None` where it has no step.
    fn cone_step(&mut self, cone: &Cone<'_>) -> Option<ConeStep> {
        let m = self.active.len();
        let mut r_eq = self.r0;
        for a in 0..m {
            for c in 0..3 {
                r_eq[c] -= self.b[(a, c)] * self.mu[a];
            }
        }
        if r_eq.norm() <= cone.radius {
            return Some(ConeStep {
                v: r_eq,
                ..ConeStep::NONE
            });
        }
        let mut f = self.f.rows_mut(0, m);
        f.copy_from(&self.b.rows(0, m));
        if !self
            .schur
            .view((0, 0), (m, m))
            .solve_lower_triangular_mut(&mut f)
        {
            return None;
        }
        let k = self.k0 - Matrix3::from_fn(|r, c| f.column(r).dot(&f.column(c)));
        let step = super::terminal::cone_step(&k, &r_eq, cone.radius, cone.slack_cost)?;
        if step.lambda > 0.0 && m > 0 {
            for a in 0..m {
                self.t[a] = (0..3).map(|c| self.f[(a, c)] * step.v[c]).sum::<f64>();
            }
            if !self
                .schur
                .view((0, 0), (m, m))
                .tr_solve_lower_triangular_mut(&mut self.t.rows_mut(0, m))
            {
                return None;
            }
            for a in 0..m {
                self.mu[a] -= step.lambda * self.t[a];
            }
        }
        Some(step)
    }

    /// Row `j` joins the active set: its column `L⁻¹ a_j` of `Y`, and the new last row of
    /// `S`'s factor; false where it depends on the active rows (`S` numerically singular).
    fn add(&mut self, data: &QpData, l: &DMatrix<f64>, j: usize) -> bool {
        let m = self.active.len();
        self.active.push(j);
        self.is_active[j] = true;
        let mut col = self.y.column_mut(m);
        col.fill(0.0);
        for &(c, k) in &self.entries[self.ptr[j]..self.ptr[j + 1]] {
            col[c] = data.a_nz[k];
        }
        l.solve_lower_triangular_mut(&mut col);
        if self.cone_on {
            for c in 0..3 {
                self.b[(m, c)] = self.y.column(m).dot(&self.v.column(c));
            }
        }
        self.factor_row(m)
    }

    /// Row `j`, just added as the last active row, depends on the rows before it
    /// (`a_j = A_aᵀ r`, `S r = Yᵀ y_j`): as its multiplier `t` grows at a fixed `w`, the others
    /// become `μ − t r`, and the first to reach zero, `argmin μ_i / r_i` over `r_i > 0`,
    /// leaves for it (the dual method's partial step). False where no `r_i > 0` (the rows
    /// cannot all hold) or the exchange fails.
    fn replace_dependent(&mut self, data: &QpData, l: &DMatrix<f64>, j: usize) -> bool {
        let m = self.active.len() - 1;
        // r = L_S⁻ᵀ (L_S⁻¹ Yᵀ y_j): the forward part is row m of the factor's attempt
        for a in 0..m {
            self.t[a] = self.schur[(m, a)];
        }
        if !self
            .schur
            .view((0, 0), (m, m))
            .tr_solve_lower_triangular_mut(&mut self.t.rows_mut(0, m))
        {
            return false;
        }
        let leaving = (0..m)
            .filter(|&i| self.t[i] > 1e-12)
            .min_by(|&a, &b| (self.mu[a] / self.t[a]).total_cmp(&(self.mu[b] / self.t[b])));
        self.is_active[j] = false;
        self.active.pop();
        match leaving {
            Some(i) => self.remove(i) && self.add(data, l, j),
            None => false,
        }
    }

    /// The active set's `i`-th row leaves it (the rows after it move up), and `S`'s factor
    /// follows: without row and column `i` of `L_S`, the rows below are the factor of
    /// `L₂₂ L₂₂ᵀ + l lᵀ` (`l` the old column `i` below the diagonal), a rank-one update by
    /// rotations. False where a diagonal is not positive.
    fn remove(&mut self, i: usize) -> bool {
        let m = self.active.len();
        self.is_active[self.active[i]] = false;
        self.active.remove(i);
        for a in i + 1..m {
            self.row[a - i - 1] = self.schur[(a, i)];
        }
        for a in i..m - 1 {
            self.y.swap_columns(a, a + 1);
            self.b.swap_rows(a, a + 1);
            for b in 0..=a {
                let from = if b < i { b } else { b + 1 };
                self.schur[(a, b)] = self.schur[(a + 1, from)];
            }
        }
        // rank-one update of rows/columns i.. with x = row[..m − 1 − i]
        for k in i..m - 1 {
            let (d, x) = (self.schur[(k, k)], self.row[k - i]);
            let r = d.hypot(x);
            if !(r > 0.0 && r.is_finite() && d > 0.0) {
                return false;
            }
            let (c, s) = (r / d, x / d);
            self.schur[(k, k)] = r;
            for a in k + 1..m - 1 {
                let l = (self.schur[(a, k)] + s * self.row[a - i]) / c;
                self.row[a - i] = c * self.row[a - i] - s * l;
                self.schur[(a, k)] = l;
            }
        }
        true
    }

    /// Row `a` of the Cholesky factor of `S = Yᵀ Y` from its rows above: the forward
    /// substitution `L_S l = Y[:, ..a]ᵀ y_a` and the diagonal `√(‖y_a‖² − ‖l‖²)`; false where
    /// `S` is (numerically) singular (row `a` then holds `l`).
    fn factor_row(&mut self, a: usize) -> bool {
        let mut row = self.row.rows_mut(0, a);
        row.gemv_tr(1.0, &self.y.columns(0, a), &self.y.column(a), 0.0);
        if !self
            .schur
            .view((0, 0), (a, a))
            .solve_lower_triangular_mut(&mut row)
        {
            return false;
        }
        let scale = self.y.column(a).norm_squared();
        let v = scale - row.norm_squared();
        for (b, &l) in row.iter().enumerate() {
            self.schur[(a, b)] = l;
        }
        if v.is_nan() || v <= 1e-12 * scale {
            return false;
        }
        self.schur[(a, a)] = v.sqrt();
        true
    }

    /// `μ = S⁻¹ (A_a w₀ − b_a)` through the factor of `S`; false on a non-finite result.
    fn multipliers(&mut self, data: &QpData) -> bool {
        let m = self.active.len();
        for a in 0..m {
            let j = self.active[a];
            self.mu[a] = -self.residual(data, j, &self.w0);
        }
        solve_factored(&self.schur, m, &mut self.mu.rows_mut(0, m))
            && self.mu.rows(0, m).iter().all(|v| v.is_finite())
    }
}

/// `v ← S⁻¹ v` for `S = L_S L_Sᵀ`, `L_S` the top-left `m × m` lower triangle of `schur`.
fn solve_factored<C: nalgebra::Dim, S: nalgebra::StorageMut<f64, nalgebra::Dyn, C>>(
    schur: &DMatrix<f64>,
    m: usize,
    v: &mut nalgebra::Matrix<f64, nalgebra::Dyn, C, S>,
) -> bool {
    let l = schur.view((0, 0), (m, m));
    l.solve_lower_triangular_mut(v) && l.tr_solve_lower_triangular_mut(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analytic::TestRng;

    /// `S`'s factor, grown row by row and shrunk by removals anywhere, is the Cholesky factor
    /// of `Yᵀ Y` for the columns left (checked against nalgebra's, computed afresh), and a
    /// dependent column is refused.
    #[test]
    fn the_schur_factor_follows_additions_and_removals() {
        let (nw, m) = (12, 8);
        let mut rng = TestRng::new(7);
        let mut set = ActiveSet::from_rows(vec![0; m + 2], Vec::new(), nw);
        for a in 0..m {
            set.active.push(a);
            set.is_active[a] = true;
            for r in 0..nw {
                set.y[(r, a)] = rng.next();
            }
            assert!(set.factor_row(a));
        }
        for (step, i) in [3usize, 0, 4, 2].into_iter().enumerate() {
            assert!(set.remove(i));
            let k = m - 1 - step;
            assert_eq!(set.active.len(), k);
            let y = set.y.columns(0, k).into_owned();
            let reference = (y.transpose() * &y).cholesky().unwrap().unpack();
            let ours = set.schur.view((0, 0), (k, k)).lower_triangle();
            assert!((ours - reference).amax() < 1e-12, "after removing {i}");
        }
        // a column in the span of the others
        let k = set.active.len();
        let dependent = set.y.column(0) * 2.0 - set.y.column(1);
        set.y.set_column(k, &dependent);
        set.active.push(m);
        assert!(!set.factor_row(k));
    }
}
