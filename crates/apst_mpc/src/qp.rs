//! The condensed problem of eqs. 32 and 40 for one horizon length, as Clarabel data, and its
//! solver.
//!
//! Decision variables `x = [W; s]`: the stacked model inputs `W` (`2N`) and, with a soft
//! terminal set, a slack `s`. With `c = F z₀ + o − Y_r` (the free response's error),
//! `Q̄ = blkdiag(τ1, …, τ1, τ3)` and the input terms `Wᵀ H W + 2 gᵀ W + c_u` (the robot's
//! `u − u_r` under `τ2`, and optionally its rate: [`crate::input_cost`]), the cost of eq. 32 is
//!
//! ```text
//! J = ‖y_e(0)‖²_τ1 + (M W + c)ᵀ Q̄ (M W + c) + Wᵀ H W + 2 gᵀ W + c_u  (+ ρ s)
//!   = ½ Wᵀ P W + qᵀ W + const,   P = 2 (Mᵀ Q̄ M + H),   q = 2 (Mᵀ Q̄ c + g)
//! ```
//!
//! With the cost in model units and no rate term, `H = R̄ = blkdiag(τ2, …)` and
//! `g = −R̄ W_r`: the paper's eq. 32 on `w`.
//!
//! Constraints `A x + s_c = b`, `s_c ∈ K` (Clarabel's form), rows in this order:
//!
//! | rows | meaning | cone |
//! |---|---|---|
//! | `4N` | `G w_i ≤ h` (the stage set 𝕌, see [`crate::InputSet`]) | nonnegative |
//! | `4N` (optional) | `±(w_i − w_{i−1}) ≤ Δ`, `w_{−1}` the last applied input | nonnegative |
//! | 1 (soft) | `−s ≤ 0` | nonnegative |
//! | 4 | `(Γ + s, P^{1/2} y_e(N))`, i.e. `‖P^{1/2}(M_N W + c_N)‖ ≤ Γ + s` | second-order |
//!
//! The sparsity patterns are fixed per horizon length, explicit zeros included (built here,
//! column by column, never through `CscMatrix::from(&dense)`, which drops zeros), so that a
//! solver is created once per horizon and then updated in place with `update_P`, `update_q`,
//! `update_A` and `update_b` (presolve off).
use crate::InputSet;
use crate::config::{SolverConfig, TerminalMode, Weights};
use crate::input_cost::InputCost;
use crate::prediction::Prediction;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DMatrixView, DVector, DVectorView, Vector2};

mod active_set;
mod terminal;

/// A right-hand side standing in for "no bound" (rate limit at the very first step).
const UNBOUNDED: f64 = 1e6;

/// What the problem contains, fixed per horizon length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpShape {
    /// Horizon `N`.
    pub n: usize,
    /// Rate limits `Δ` per step, if any.
    pub rate_limit: Option<[f64; 2]>,
    /// Terminal constraint mode.
    pub terminal: TerminalMode,
}

impl QpShape {
    /// Number of decision variables.
    pub fn variables(&self) -> usize {
        2 * self.n + usize::from(self.terminal == TerminalMode::Soft)
    }

    fn rate_rows(&self) -> usize {
        if self.rate_limit.is_some() {
            4 * self.n
        } else {
            0
        }
    }

    /// Rows of the nonnegative cone.
    pub fn nonneg_rows(&self) -> usize {
        4 * self.n + self.rate_rows() + usize::from(self.terminal == TerminalMode::Soft)
    }

    /// Rows of the second-order cone (0 or 4).
    pub fn soc_rows(&self) -> usize {
        if self.terminal == TerminalMode::Off {
            0
        } else {
            4
        }
    }

    /// All constraint rows.
    pub fn rows(&self) -> usize {
        self.nonneg_rows() + self.soc_rows()
    }
}

/// The per-instance data of eq. 32 that is not in Clarabel's form: the cost's constant and the
/// error of the free response.
#[derive(Debug, Clone)]
pub struct QpData {
    shape: QpShape,
    /// `2 (Mᵀ Q̄ M + R̄)`, dense (`2N × 2N`).
    pub hessian: DMatrix<f64>,
    /// `2 (Mᵀ Q̄ c − R̄ W_r)` (`2N`).
    pub gradient: DVector<f64>,
    /// `J − (½ Wᵀ P W + qᵀ W)`.
    pub constant: f64,
    /// `c = F z₀ + o − Y_r` (`3N`).
    pub free_error: DVector<f64>,
    qm: DMatrix<f64>,
    // Clarabel's data, fixed patterns
    p_colptr: Vec<usize>,
    p_rowval: Vec<usize>,
    p_nz: Vec<f64>,
    q: Vec<f64>,
    a_colptr: Vec<usize>,
    a_rowval: Vec<usize>,
    a_nz: Vec<f64>,
    /// Index in `a_nz` of the first SOC tail entry of each `W` column.
    a_soc_tail: Vec<usize>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
}

/// `P`'s pattern (column pointers, row indices): the dense upper triangle of the `W` block;
/// no entries for the slack (its cost is linear).
fn hessian_pattern(shape: &QpShape) -> (Vec<usize>, Vec<usize>) {
    let nw = 2 * shape.n;
    let nv = shape.variables();
    let mut colptr = Vec::with_capacity(nv + 1);
    let mut rowval = Vec::with_capacity(nw * (nw + 1) / 2);
    colptr.push(0);
    for col in 0..nv {
        if col < nw {
            rowval.extend(0..=col);
        }
        colptr.push(rowval.len());
    }
    (colptr, rowval)
}

/// `A`'s pattern and fixed entries, column by column, rows increasing: the input set's rows,
/// the rate limits', the terminal cone's tail (filled per instance), the slack's.
struct ConstraintPattern {
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    nz: Vec<f64>,
    /// Index in `nz` of the first SOC tail entry of each `W` column.
    soc_tail: Vec<usize>,
}

impl ConstraintPattern {
    fn new(shape: &QpShape, set: &InputSet) -> Self {
        let n = shape.n;
        let nw = 2 * n;
        let rate0 = 4 * n;
        let slack_row = rate0 + shape.rate_rows();
        let soc0 = shape.nonneg_rows();
        let mut a = Self {
            colptr: Vec::with_capacity(shape.variables() + 1),
            rowval: Vec::new(),
            nz: Vec::new(),
            soc_tail: Vec::with_capacity(nw),
        };
        a.colptr.push(0);
        let g = set.g();
        for col in 0..nw {
            let (i, j) = (col / 2, col % 2);
            for (r, g_row) in g.iter().enumerate() {
                a.push(4 * i + r, g_row[j]);
            }
            if shape.rate_limit.is_some() {
                a.push(rate0 + 4 * i + 2 * j, 1.0);
                a.push(rate0 + 4 * i + 2 * j + 1, -1.0);
                if i + 1 < n {
                    let base = rate0 + 4 * (i + 1) + 2 * j;
                    a.push(base, -1.0);
                    a.push(base + 1, 1.0);
                }
            }
            if shape.terminal != TerminalMode::Off {
                a.soc_tail.push(a.nz.len());
                for r in 0..3 {
                    a.push(soc0 + 1 + r, 0.0); // filled per instance
                }
            }
            a.colptr.push(a.rowval.len());
        }
        if shape.terminal == TerminalMode::Soft {
            a.push(slack_row, -1.0);
            a.push(soc0, -1.0);
            a.colptr.push(a.rowval.len());
        }
        a
    }

    fn push(&mut self, row: usize, value: f64) {
        self.rowval.push(row);
        self.nz.push(value);
    }
}

/// `b`: the input set's `h` per stage, the rate limits, the terminal radius `Γ`.
fn constraint_bounds(shape: &QpShape, set: &InputSet, radius: f64) -> Vec<f64> {
    let n = shape.n;
    let rate0 = 4 * n;
    let mut b = vec![0.0; shape.rows()];
    for i in 0..n {
        b[4 * i..4 * i + 4].copy_from_slice(set.h());
    }
    if let Some(d) = shape.rate_limit {
        for i in 0..n {
            for j in 0..2 {
                b[rate0 + 4 * i + 2 * j] = d[j];
                b[rate0 + 4 * i + 2 * j + 1] = d[j];
            }
        }
    }
    if shape.terminal != TerminalMode::Off {
        b[shape.nonneg_rows()] = radius;
    }
    b
}

impl QpData {
    /// The fixed structure for `shape` and the stage set `set`.
    pub fn new(shape: QpShape, set: &InputSet, radius: f64, slack_penalty: f64) -> Self {
        let n = shape.n;
        let nw = 2 * n;
        let (p_colptr, p_rowval) = hessian_pattern(&shape);
        let p_nz = vec![0.0; p_rowval.len()];
        let mut q = vec![0.0; shape.variables()];
        if shape.terminal == TerminalMode::Soft {
            q[nw] = slack_penalty;
        }
        let a = ConstraintPattern::new(&shape, set);
        let mut cones = vec![SupportedConeT::NonnegativeConeT(shape.nonneg_rows())];
        if shape.terminal != TerminalMode::Off {
            cones.push(SupportedConeT::SecondOrderConeT(4));
        }
        Self {
            shape,
            hessian: DMatrix::zeros(nw, nw),
            gradient: DVector::zeros(nw),
            constant: 0.0,
            free_error: DVector::zeros(3 * n),
            qm: DMatrix::zeros(3 * n, nw),
            p_colptr,
            p_rowval,
            p_nz,
            q,
            a_colptr: a.colptr,
            a_rowval: a.rowval,
            a_nz: a.nz,
            a_soc_tail: a.soc_tail,
            b: constraint_bounds(&shape, set, radius),
            cones,
        }
    }

    /// The shape.
    pub fn shape(&self) -> QpShape {
        self.shape
    }

    /// Fills the instance from the prediction `pred` (built for this horizon); see
    /// [`QpData::fill_condensed`].
    #[allow(clippy::too_many_arguments)]
    pub fn fill(
        &mut self,
        pred: &Prediction,
        y_ref: &[f64],
        input: &InputCost,
        e0: &nalgebra::Vector3<f64>,
        w_prev: Option<&Vector2<f64>>,
        weights: &Weights,
        terminal_weight: &[f64; 3],
    ) {
        let n = self.shape.n;
        self.fill_condensed(
            pred.m(n),
            pred.free(n),
            y_ref,
            input,
            e0,
            w_prev,
            weights,
            terminal_weight,
        );
    }

    /// Fills the instance: the condensed prediction `Y = free + M W` of this horizon, the
    /// reference outputs `y_ref = [y_r(1); …; y_r(N)]` (at least `3N`, heading already shifted
    /// next to the robot's), the input terms of the cost (built for this horizon, in the
    /// robot's units: [`InputCost`]), the current error `e0 = y₀ − y_r(0)`, the last applied
    /// input `w_prev` (for the rate limits), the tracking weights and the terminal set's `P`
    /// diagonal.
    #[allow(clippy::too_many_arguments)]
    pub fn fill_condensed(
        &mut self,
        m: DMatrixView<'_, f64>,
        free: DVectorView<'_, f64>,
        y_ref: &[f64],
        input: &InputCost,
        e0: &nalgebra::Vector3<f64>,
        w_prev: Option<&Vector2<f64>>,
        weights: &Weights,
        terminal_weight: &[f64; 3],
    ) {
        let n = self.shape.n;
        let nw = 2 * n;
        debug_assert_eq!(input.n(), n, "input cost built for another horizon");
        self.free_error.copy_from(&free);
        for (e, r) in self.free_error.iter_mut().zip(y_ref) {
            *e -= r;
        }
        // Q̄ M and Q̄-weighted constant
        self.qm.copy_from(&m);
        let mut constant = 0.0;
        for i in 0..n {
            let tau = if i + 1 == n {
                &weights.terminal
            } else {
                &weights.tracking
            };
            for r in 0..3 {
                self.qm.row_mut(3 * i + r).scale_mut(tau[r]);
                constant += tau[r] * self.free_error[3 * i + r].powi(2);
            }
        }
        for r in 0..3 {
            constant += weights.tracking[r] * e0[r] * e0[r];
        }
        // P = 2 (Mᵀ Q̄ M + R̄) and q = 2 (Mᵀ Q̄ c − R̄ W_r). Column `a` of M (input stage ⌊a/2⌋)
        // is zero above row 3⌊a/2⌋ (causality), so for a ≤ b the sum starts at row 3⌊b/2⌋:
        // about a sixth of the products of a dense Mᵀ (Q̄ M).
        let rows = 3 * n;
        let mut idx = 0;
        for b in 0..nw {
            let r0 = 3 * (b / 2);
            let qm_b = self.qm.view((r0, b), (rows - r0, 1));
            for a in 0..=b {
                let v = 2.0 * m.view((r0, a), (rows - r0, 1)).dot(&qm_b)
                    + 2.0 * input.hessian_entry(a, b);
                self.hessian[(a, b)] = v;
                self.hessian[(b, a)] = v;
                // Clarabel's P: upper triangle, column-major
                self.p_nz[idx] = v;
                idx += 1;
            }
            let g =
                2.0 * qm_b.dot(&self.free_error.rows(r0, rows - r0)) + 2.0 * input.gradient()[b];
            self.gradient[b] = g;
            self.q[b] = g;
        }
        self.constant = constant + input.constant();
        // rate limits at the first stage
        if let Some(d) = self.shape.rate_limit {
            let rate0 = 4 * n;
            for j in 0..2 {
                let (up, down) = match w_prev {
                    Some(w) => (d[j] + w[j], d[j] - w[j]),
                    None => (UNBOUNDED, UNBOUNDED),
                };
                self.b[rate0 + 2 * j] = up;
                self.b[rate0 + 2 * j + 1] = down;
            }
        }
        // terminal cone: s = b − A x = P^{1/2} (c_N + M_N W)
        if self.shape.terminal != TerminalMode::Off {
            let soc0 = self.shape.nonneg_rows();
            let last = 3 * (n - 1);
            for r in 0..3 {
                let sp = terminal_weight[r].sqrt();
                self.b[soc0 + 1 + r] = sp * self.free_error[last + r];
                for col in 0..nw {
                    self.a_nz[self.a_soc_tail[col] + r] = -sp * m[(last + r, col)];
                }
            }
        }
    }

    /// True when every number of the instance is finite.
    pub fn is_finite(&self) -> bool {
        self.p_nz.iter().all(|v| v.is_finite())
            && self.q.iter().all(|v| v.is_finite())
            && self.a_nz.iter().all(|v| v.is_finite())
            && self.b.iter().all(|v| v.is_finite())
            && self.constant.is_finite()
    }

    /// Clarabel's `P` (upper triangle).
    pub fn p_csc(&self) -> CscMatrix<f64> {
        let nv = self.shape.variables();
        CscMatrix::new(
            nv,
            nv,
            self.p_colptr.clone(),
            self.p_rowval.clone(),
            self.p_nz.clone(),
        )
    }

    /// Clarabel's `A`.
    pub fn a_csc(&self) -> CscMatrix<f64> {
        let nv = self.shape.variables();
        CscMatrix::new(
            self.shape.rows(),
            nv,
            self.a_colptr.clone(),
            self.a_rowval.clone(),
            self.a_nz.clone(),
        )
    }

    /// `q`.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// `b`.
    pub fn b(&self) -> &[f64] {
        &self.b
    }

    /// The cones, in row order.
    pub fn cones(&self) -> &[SupportedConeT<f64>] {
        &self.cones
    }

    /// `A` as a dense matrix (tests).
    pub fn a_dense(&self) -> DMatrix<f64> {
        csc_to_dense(
            self.shape.rows(),
            self.shape.variables(),
            &self.a_colptr,
            &self.a_rowval,
            &self.a_nz,
        )
    }

    /// `P` as a dense symmetric matrix (tests).
    pub fn p_dense(&self) -> DMatrix<f64> {
        let nv = self.shape.variables();
        let upper = csc_to_dense(nv, nv, &self.p_colptr, &self.p_rowval, &self.p_nz);
        let mut full = &upper + upper.transpose();
        for k in 0..nv {
            full[(k, k)] = upper[(k, k)];
        }
        full
    }
}

fn csc_to_dense(
    m: usize,
    n: usize,
    colptr: &[usize],
    rowval: &[usize],
    nz: &[f64],
) -> DMatrix<f64> {
    let mut d = DMatrix::zeros(m, n);
    for c in 0..n {
        for k in colptr[c]..colptr[c + 1] {
            d[(rowval[k], c)] += nz[k];
        }
    }
    d
}

/// Outcome of one solve, as the controller reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SolveStatus {
    /// No solve this step.
    NotRun,
    /// Clarabel: solved.
    Solved,
    /// Clarabel: solved to reduced accuracy.
    AlmostSolved,
    /// Clarabel: primal infeasible (e.g. a hard terminal set out of reach).
    Infeasible,
    /// Clarabel: dual infeasible.
    DualInfeasible,
    /// Clarabel: iteration cap.
    MaxIterations,
    /// Clarabel: time limit.
    MaxTime,
    /// Clarabel: numerical error or no progress.
    NumericalError,
    /// The data of the solve (state, reference, model, estimate) were not finite: not solved.
    NonFiniteData,
    /// Clarabel returned a non-finite solution.
    NonFiniteSolution,
    /// Clarabel refused the data (setup or update error).
    SetupFailed,
}

impl SolveStatus {
    /// True for the statuses whose plans are used.
    pub fn is_usable(self) -> bool {
        matches!(self, SolveStatus::Solved | SolveStatus::AlmostSolved)
    }

    fn from_clarabel(s: SolverStatus) -> Self {
        match s {
            SolverStatus::Solved => SolveStatus::Solved,
            SolverStatus::AlmostSolved => SolveStatus::AlmostSolved,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                SolveStatus::Infeasible
            }
            SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
                SolveStatus::DualInfeasible
            }
            SolverStatus::MaxIterations => SolveStatus::MaxIterations,
            SolverStatus::MaxTime => SolveStatus::MaxTime,
            _ => SolveStatus::NumericalError,
        }
    }

    /// Short name.
    pub fn name(self) -> &'static str {
        match self {
            SolveStatus::NotRun => "not-run",
            SolveStatus::Solved => "solved",
            SolveStatus::AlmostSolved => "almost-solved",
            SolveStatus::Infeasible => "infeasible",
            SolveStatus::DualInfeasible => "dual-infeasible",
            SolveStatus::MaxIterations => "max-iterations",
            SolveStatus::MaxTime => "max-time",
            SolveStatus::NumericalError => "numerical-error",
            SolveStatus::NonFiniteData => "non-finite-data",
            SolveStatus::NonFiniteSolution => "non-finite-solution",
            SolveStatus::SetupFailed => "setup-failed",
        }
    }
}

/// A Clarabel solver for one horizon length, created on first use with that instance's data
/// and updated in place afterwards.
pub struct HorizonSolver {
    /// The problem data.
    pub data: QpData,
    solver: Option<DefaultSolver<f64>>,
    settings: DefaultSettings<f64>,
    /// The unconstrained minimizer's step ([`SolverConfig::unconstrained_first`]), with its
    /// buffers allocated once.
    direct: Option<Direct>,
}

/// The direct solution of the problem, where it exists, in preallocated buffers: the
/// Cholesky factor `L` of `P` (`2N × 2N`), `x = [W; s]`, `s_c = b − A x`, and for the
/// terminal cone `Jᵀ` (`2N × 3`; `J`, `d` the cone's tail rows of `A` and `b`, negated / as
/// they are, so that `J W + d = P^{1/2} y_e(N)`).
///
/// First the unconstrained minimizer `W₀ = −P⁻¹ q` (`s = 0`). Where it violates a row or the
/// cone, the active-set solve ([`active_set`]) from it, which takes the cone's exact step
/// ([`terminal`]) on the active rows' null space: binding bounds, a binding cone, or both.
/// Where the result satisfies every row (`b − A x` in the cones) it is the exact optimum of
/// the convex problem (its KKT conditions hold). Otherwise Clarabel solves.
struct Direct {
    factor: DMatrix<f64>,
    x: DVector<f64>,
    s: Vec<f64>,
    jt: DMatrix<f64>,
    active: active_set::ActiveSet,
    /// True when the last solve's solution is `x` (Clarabel was not run).
    used: bool,
}

impl Direct {
    fn new(data: &QpData) -> Self {
        let nw = 2 * data.shape.n;
        Self {
            factor: DMatrix::zeros(nw, nw),
            x: DVector::zeros(data.shape.variables()),
            s: vec![0.0; data.shape.rows()],
            jt: DMatrix::zeros(nw, 3),
            active: active_set::ActiveSet::new(data),
            used: false,
        }
    }

    /// The direct solution (type docs) when `P` is positive definite and it lies in every cone;
    /// `false` (and `x` not to be used) otherwise. Allocates only if a factorization fails.
    fn try_solve(&mut self, data: &QpData) -> bool {
        self.used = false;
        let nw = 2 * data.shape.n;
        self.factor.copy_from(&data.hessian);
        let m = std::mem::replace(&mut self.factor, DMatrix::zeros(0, 0));
        let Some(chol) = m.cholesky() else {
            self.factor = DMatrix::zeros(nw, nw);
            return false;
        };
        self.factor = chol.unpack();
        self.x.fill(0.0);
        {
            let mut w = self.x.rows_mut(0, nw);
            w.copy_from(&data.gradient);
            w.neg_mut();
        }
        if !self.cholesky_solve_w() {
            return false;
        }
        if self.feasible(data) {
            self.used = true;
            return true;
        }
        let cone = (data.shape.soc_rows() > 0).then(|| self.cone(data));
        let cone = cone.map(|(d, radius, slack_cost)| active_set::Cone {
            jt: &self.jt,
            d,
            radius,
            slack_cost,
        });
        self.used = self
            .active
            .solve(data, &self.factor, cone.as_ref(), &mut self.x)
            && self.feasible(data);
        self.used
    }

    /// `x[..2N] ← P⁻¹ x[..2N]` with the factor `L`; false on a non-finite result.
    fn cholesky_solve_w(&mut self) -> bool {
        let nw = self.factor.nrows();
        let mut w = self.x.rows_mut(0, nw);
        let ok = self.factor.solve_lower_triangular_mut(&mut w)
            && self.factor.tr_solve_lower_triangular_mut(&mut w);
        ok && w.iter().all(|v| v.is_finite())
    }

    /// The cone's `Jᵀ` into its buffer; `(d, Γ, ρ for a soft cone)`.
    fn cone(&mut self, data: &QpData) -> (nalgebra::Vector3<f64>, f64, Option<f64>) {
        let nw = 2 * data.shape.n;
        let soc0 = data.shape.nonneg_rows();
        for r in 0..3 {
            for col in 0..nw {
                self.jt[(col, r)] = -data.a_nz[data.a_soc_tail[col] + r];
            }
        }
        let d = nalgebra::Vector3::from_fn(|r, _| data.b[soc0 + 1 + r]);
        let soft = (data.shape.terminal == TerminalMode::Soft).then(|| data.q[nw]);
        (d, data.b[soc0], soft)
    }

    /// `s_c = b − A x` over `A`'s fixed pattern; true when it lies in every cone (the second-order
    /// cone to a relative `1e-9`: the cone's step puts `x` on its boundary).
    fn feasible(&mut self, data: &QpData) -> bool {
        self.s.copy_from_slice(&data.b);
        for (col, x) in self.x.iter().enumerate() {
            for k in data.a_colptr[col]..data.a_colptr[col + 1] {
                self.s[data.a_rowval[k]] -= data.a_nz[k] * x;
            }
        }
        let nonneg = data.shape.nonneg_rows();
        let soc_ok = match data.shape.soc_rows() {
            0 => true,
            _ => {
                let t = &self.s[nonneg..];
                let norm = (t[1] * t[1] + t[2] * t[2] + t[3] * t[3]).sqrt();
                t[0] >= norm - 1e-9 * t[0].abs().max(1e-9)
            }
        };
        let rows_ok = self.s[..nonneg]
            .iter()
            .zip(&data.b)
            .all(|(&s, b)| s >= -active_set::VIOLATION * (1.0 + b.abs()));
        soc_ok && self.x.iter().all(|v| v.is_finite()) && rows_ok
    }
}

impl std::fmt::Debug for HorizonSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HorizonSolver")
            .field("shape", &self.data.shape())
            .field("created", &self.solver.is_some())
            .finish()
    }
}

/// Clarabel's settings for the controller: quiet, capped, presolve off (so that data can be
/// updated in place), with the tolerance, equilibration and refinement of `config`.
pub fn solver_settings(config: &SolverConfig) -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        max_iter: config.max_iter,
        time_limit: config.time_limit,
        presolve_enable: false,
        input_sparse_dropzeros: false,
        tol_gap_abs: config.tolerance,
        tol_gap_rel: config.tolerance,
        tol_feas: config.tolerance,
        equilibrate_enable: config.equilibrate,
        iterative_refinement_enable: config.iterative_refinement,
        ..DefaultSettings::default()
    }
}

/// Result of [`HorizonSolver::solve`].
#[derive(Debug, Clone, Copy)]
pub struct SolveInfo {
    /// Status.
    pub status: SolveStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Clarabel's own solve time (s).
    pub solver_time: f64,
}

impl HorizonSolver {
    /// A solver for `data`'s shape; Clarabel is set up at the first [`HorizonSolver::solve`].
    pub fn new(data: QpData, settings: DefaultSettings<f64>) -> Self {
        Self {
            data,
            solver: None,
            settings,
            direct: None,
        }
    }

    /// With `on`, each [`HorizonSolver::solve`] first tries the direct solution
    /// ([`SolverConfig::unconstrained_first`]): the unconstrained minimizer, and where it
    /// violates a row or the terminal cone (hard or soft), the active-set solve with the
    /// cone's exact step.
    pub fn with_unconstrained_first(mut self, on: bool) -> Self {
        self.direct = on.then(|| Direct::new(&self.data));
        self
    }

    /// True once Clarabel's solver exists.
    pub fn is_created(&self) -> bool {
        self.solver.is_some()
    }

    /// Creates Clarabel's solver from the filled data (its equilibration is computed from
    /// them) if it does not exist yet.
    pub fn setup(&mut self) -> Result<(), SolveStatus> {
        if self.solver.is_some() {
            return Ok(());
        }
        if !self.data.is_finite() {
            return Err(SolveStatus::NonFiniteData);
        }
        let p = self.data.p_csc();
        let a = self.data.a_csc();
        match DefaultSolver::new(
            &p,
            &self.data.q,
            &a,
            &self.data.b,
            &self.data.cones,
            self.settings.clone(),
        ) {
            Ok(s) => {
                self.solver = Some(s);
                Ok(())
            }
            Err(_) => Err(SolveStatus::SetupFailed),
        }
    }

    /// Solves the filled instance. The solution is in [`HorizonSolver::solution`].
    pub fn solve(&mut self) -> SolveInfo {
        let not_solved = |status| SolveInfo {
            status,
            iterations: 0,
            solver_time: 0.0,
        };
        if !self.data.is_finite() {
            return not_solved(SolveStatus::NonFiniteData);
        }
        // once Clarabel exists (set up, its first solve done: nothing allocated later)
        if let (Some(direct), Some(_)) = (&mut self.direct, &self.solver) {
            let t0 = std::time::Instant::now();
            if direct.try_solve(&self.data) {
                return SolveInfo {
                    status: SolveStatus::Solved,
                    iterations: 0,
                    solver_time: t0.elapsed().as_secs_f64(),
                };
            }
        }
        match &mut self.solver {
            None => {
                if let Err(status) = self.setup() {
                    return not_solved(status);
                }
            }
            Some(s) => {
                let ok = s.update_P(&self.data.p_nz).is_ok()
                    && s.update_q(&self.data.q).is_ok()
                    && s.update_A(&self.data.a_nz).is_ok()
                    && s.update_b(&self.data.b).is_ok();
                if !ok {
                    return not_solved(SolveStatus::SetupFailed);
                }
            }
        }
        let s = self.solver.as_mut().expect("created above");
        s.solve();
        let mut status = SolveStatus::from_clarabel(s.solution.status);
        if status.is_usable() && s.solution.x.iter().any(|v| !v.is_finite()) {
            status = SolveStatus::NonFiniteSolution;
        }
        SolveInfo {
            status,
            iterations: s.solution.iterations,
            solver_time: s.solution.solve_time,
        }
    }

    /// The last solution `x = [W; s]` (empty before the first solve).
    pub fn solution(&self) -> &[f64] {
        if let Some(direct) = self.direct.as_ref().filter(|d| d.used) {
            return direct.x.as_slice();
        }
        self.solver
            .as_ref()
            .map(|s| s.solution.x.as_slice())
            .unwrap_or(&[])
    }
}
