//! The plain QP `min ½ wᵀ P w + qᵀ w` s.t. `A w ≤ b` (the relaxed problem: input and rate
//! rows, no cone) by a primal-dual active-set method from the unconstrained minimizer
//! `w₀ = −P⁻¹ q`, on the Cholesky factor `P = L Lᵀ`.
//!
//! With the rows `A_a` of the active set held as equalities, the stationarity
//! `P w + q + A_aᵀ μ = 0` and `A_a w = b_a` give `w = w₀ − P⁻¹ A_aᵀ μ` with
//! `S μ = A_a w₀ − b_a`, `S = A_a P⁻¹ A_aᵀ = Yᵀ Y`, `Y = L⁻¹ A_aᵀ` (one column per active row,
//! kept across changes). Each change adds the most violated row; while a multiplier is
//! negative the most negative one's row is dropped. The result is accepted only where every
//! `μ ≥ 0` and every row holds: the KKT conditions of the convex problem, so it is its exact
//! optimum. Dependent active rows (a singular `S`) or too many changes: not solved (Clarabel
//! then solves).
use super::QpData;
use nalgebra::{DMatrix, DVector};

/// Most changes of the active set (additions and removals) before giving up.
const MAX_CHANGES: usize = 60;

/// A row counts as violated below `−VIOLATION · (1 + |b_j|)` (the active rows hold to
/// rounding).
pub(super) const VIOLATION: f64 = 1e-9;

/// The active-set solver's buffers, allocated once per horizon.
pub(super) struct ActiveSet {
    /// The nonnegative rows of `A` by row: `entries[ptr[j]..ptr[j + 1]]` = (column, index in
    /// `a_nz`).
    ptr: Vec<usize>,
    entries: Vec<(usize, usize)>,
    active: Vec<usize>,
    /// `Y = L⁻¹ A_aᵀ`, column `j` for `active[j]` (`2N × 2N`, the first columns used).
    y: DMatrix<f64>,
    /// The Cholesky factor of `S` (its top-left block used).
    schur: DMatrix<f64>,
    mu: DVector<f64>,
    w0: DVector<f64>,
    t: DVector<f64>,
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
        Self {
            ptr,
            entries,
            active: Vec::with_capacity(nw),
            y: DMatrix::zeros(nw, nw),
            schur: DMatrix::zeros(nw, nw),
            mu: DVector::zeros(nw),
            w0: DVector::zeros(nw),
            t: DVector::zeros(nw),
            changes: 0,
        }
    }

    /// `b_j − a_jᵀ w`.
    fn residual(&self, data: &QpData, j: usize, w: &DVector<f64>) -> f64 {
        let row = &self.entries[self.ptr[j]..self.ptr[j + 1]];
        data.b[j] - row.iter().map(|&(c, k)| data.a_nz[k] * w[c]).sum::<f64>()
    }

    /// Solves from `w₀` in `x[..2N]` with the factor `l` of `P`; on success `x` is the
    /// optimum. False where it is not found (module docs).
    pub(super) fn solve(&mut self, data: &QpData, l: &DMatrix<f64>, x: &mut DVector<f64>) -> bool {
        let nw = 2 * data.shape.n;
        let rows = data.shape.nonneg_rows();
        self.w0.copy_from(&x.rows(0, nw));
        self.active.clear();
        self.changes = 0;
        while self.changes < MAX_CHANGES {
            // the most violated inactive row
            let mut worst = None;
            let mut worst_s = 0.0;
            for j in 0..rows {
                let s = self.residual(data, j, x) / (1.0 + data.b[j].abs());
                if s < -VIOLATION && s < worst_s && !self.active.contains(&j) {
                    worst = Some(j);
                    worst_s = s;
                }
            }
            let Some(j) = worst else {
                return true;
            };
            if self.active.len() == nw {
                return false;
            }
            self.add(data, l, j);
            self.changes += 1;
            loop {
                if !self.multipliers(data) {
                    return false;
                }
                let m = self.active.len();
                let drop = (0..m)
                    .filter(|&i| self.mu[i] < 0.0)
                    .min_by(|&a, &b| self.mu[a].total_cmp(&self.mu[b]));
                match drop {
                    Some(i) if self.changes < MAX_CHANGES => {
                        self.remove(i);
                        self.changes += 1;
                    }
                    Some(_) => return false,
                    None => break,
                }
            }
            // x = w₀ − L⁻ᵀ (Y μ)
            let m = self.active.len();
            self.t
                .gemv(1.0, &self.y.columns(0, m), &self.mu.rows(0, m), 0.0);
            if !l.tr_solve_lower_triangular_mut(&mut self.t) {
                return false;
            }
            let mut w = x.rows_mut(0, nw);
            w.copy_from(&self.w0);
            w -= &self.t;
        }
        false
    }

    /// Row `j` joins the active set: its column `L⁻¹ a_j` of `Y`.
    fn add(&mut self, data: &QpData, l: &DMatrix<f64>, j: usize) {
        let m = self.active.len();
        self.active.push(j);
        let mut col = self.y.column_mut(m);
        col.fill(0.0);
        for &(c, k) in &self.entries[self.ptr[j]..self.ptr[j + 1]] {
            col[c] = data.a_nz[k];
        }
        l.solve_lower_triangular_mut(&mut col);
    }

    /// The active set's `i`-th row leaves it (the last one takes its place).
    fn remove(&mut self, i: usize) {
        let last = self.active.len() - 1;
        self.active.swap_remove(i);
        if i != last {
            self.y.swap_columns(i, last);
        }
    }

    /// `μ = S⁻¹ (A_a w₀ − b_a)` through the Cholesky factor of `S = Yᵀ Y`; false where `S` is
    /// (numerically) singular.
    fn multipliers(&mut self, data: &QpData) -> bool {
        let m = self.active.len();
        for a in 0..m {
            for b in 0..=a {
                let mut v = self.y.column(a).dot(&self.y.column(b));
                for k in 0..b {
                    v -= self.schur[(a, k)] * self.schur[(b, k)];
                }
                if a == b {
                    let scale = self.y.column(a).norm_squared();
                    if v.is_nan() || v <= 1e-12 * scale {
                        return false;
                    }
                    self.schur[(a, a)] = v.sqrt();
                } else {
                    self.schur[(a, b)] = v / self.schur[(b, b)];
                }
            }
        }
        for a in 0..m {
            let j = self.active[a];
            let rhs = -self.residual(data, j, &self.w0);
            let mut v = rhs;
            for k in 0..a {
                v -= self.schur[(a, k)] * self.mu[k];
            }
            self.mu[a] = v / self.schur[(a, a)];
        }
        for a in (0..m).rev() {
            let mut v = self.mu[a];
            for k in a + 1..m {
                v -= self.schur[(k, a)] * self.mu[k];
            }
            self.mu[a] = v / self.schur[(a, a)];
        }
        self.mu.rows(0, m).iter().all(|v| v.is_finite())
    }
}
