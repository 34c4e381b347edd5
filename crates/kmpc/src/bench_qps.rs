//! `kmpc bench --export-qps FILE`: the QPs that periodic MPC solves on the 20-s circle, written
//! out so that another solver can take the same problems (`scripts/second_solver.py` hands
//! them to DAQP and OSQP in the same run). Each is terminal screening's relaxed problem of
//! eq. 32 — the plain QP `min ½ wᵀ P w + qᵀ w  s.t.  A w ≤ b` over the `2N` inputs, the input
//! box and the rate rows — as the controller last filled it at that step, with Clarabel's
//! time on it here: the controller's in-place path (update `P, q, A, b`, then solve), the
//! median of `repeats` solves. Also the time of a step between triggers
//! ([`steps_between_triggers`]), which needs the same wrapping of the controller.
use crate::scenario::NamedModel;
use anyhow::{Context, Result, bail};
use apst_mpc::closed_loop::{TrackingController, horizon_extended_reference};
use apst_mpc::config::SolverConfig;
use apst_mpc::qp::{HorizonSolver, QpData, solver_settings};
use apst_mpc::{Controller, ControllerConfig, MpcError, RunConfig, StepReport, TriggerReason};
use serde::Serialize;
use sim::{Plant, PlantConfig, ReferenceConfig, ReferencePoint, State};
use std::time::Instant;

/// One exported QP.
#[derive(Debug, Serialize)]
pub struct ExportedQp {
    /// The control step it was solved at.
    pub k: usize,
    /// Horizon `N` (`2N` variables).
    pub horizon: usize,
    /// `P`, dense, row-major (`2N × 2N`).
    pub p: Vec<Vec<f64>>,
    /// `q` (`2N`).
    pub q: Vec<f64>,
    /// `A`, dense, row-major (rows of `A w ≤ b`).
    pub a: Vec<Vec<f64>>,
    /// `b`.
    pub b: Vec<f64>,
    /// Clarabel's solution `w*` here (`unconstrained_first` off).
    pub solution: Vec<f64>,
    /// `½ w*ᵀ P w* + qᵀ w*`.
    pub objective: f64,
    /// Clarabel's interior-point iterations.
    pub iterations: u32,
    /// Clarabel's status name.
    pub status: &'static str,
    /// Clarabel alone ([`apst_mpc::config::SolverConfig::unconstrained_first`] off): the
    /// median wall-clock time of one in-place update and solve (s).
    pub clarabel_s: f64,
    /// The controller's solve (the unconstrained minimizer first): its median time (s).
    pub ours_s: f64,
    /// True when the unconstrained minimizer was feasible: the controller did not run Clarabel.
    pub unconstrained: bool,
    /// The largest `|w_i|` difference between the controller's solution and Clarabel's.
    /// Where bounds bind, Clarabel's solution is as close as its tolerance makes it, and the
    /// direct solve's is exact: their difference is Clarabel's inaccuracy, not an error.
    pub ours_max_difference: f64,
    /// The objective at the controller's solution: at most Clarabel's, up to Clarabel's
    /// tolerance, where both solved.
    pub ours_objective: f64,
    /// The largest `(A w − b)_i` at the controller's solution (≤ 0: feasible).
    pub ours_max_violation: f64,
}

/// The file `--export-qps` writes.
#[derive(Debug, Serialize)]
pub struct QpExport {
    /// Where the problems come from.
    pub source: String,
    /// Clarabel's settings (the controller's `[solver]`): tolerance on the gaps.
    pub clarabel_tolerance: f64,
    /// Solves per problem behind each `clarabel_s`.
    pub repeats: usize,
    /// The problems, in step order.
    pub qps: Vec<ExportedQp>,
}

/// The Koopman controller with a hook after every step: the controller, the step's report
/// and its wall-clock time.
struct Observed<F: FnMut(&Controller, &StepReport, f64)> {
    inner: Controller,
    after_step: F,
}

impl<F: FnMut(&Controller, &StepReport, f64)> TrackingController for Observed<F> {
    fn ts(&self) -> f64 {
        TrackingController::ts(&self.inner)
    }
    fn window_len(&self) -> usize {
        TrackingController::window_len(&self.inner)
    }
    fn prepare(&mut self, x: &State, reference: &[ReferencePoint]) -> Result<usize, MpcError> {
        self.inner.prepare(x, reference)
    }
    fn step(
        &mut self,
        k: usize,
        x: &State,
        reference: &[ReferencePoint],
    ) -> Result<StepReport, MpcError> {
        let t0 = Instant::now();
        let report = self.inner.step(k, x, reference)?;
        let elapsed = t0.elapsed().as_secs_f64();
        (self.after_step)(&self.inner, &report, elapsed);
        Ok(report)
    }
}

/// The 20-s circle from the origin on the ideal robot with `config` on `model`, calling
/// `after_step` after every step.
fn run_circle(
    config: &ControllerConfig,
    model: &NamedModel,
    after_step: impl FnMut(&Controller, &StepReport, f64),
) -> Result<()> {
    let reference = ReferenceConfig::by_name("circle")?;
    let trajectory = horizon_extended_reference(&reference, config, 20.0)?;
    let plant = Plant::new(PlantConfig::default(), config.ts)?;
    let mut observed = Observed {
        inner: Controller::new(config.clone(), model.model.clone())
            .context("building the controller")?,
        after_step,
    };
    apst_mpc::run_closed_loop(&plant, &trajectory, &mut observed, &RunConfig::default())?;
    Ok(())
}

/// The wall-clock time of `Controller::step` at the steps between triggers (the plan's next
/// input, the feedback, the observer and the tube check; no solve) of the self-triggered
/// default (ε = 0.6) on `model` along the 20-s circle from the origin, `repeats` runs: every
/// such step's time, sorted.
pub fn steps_between_triggers(model: &NamedModel, repeats: usize) -> Result<Vec<f64>> {
    let config = ControllerConfig::apst(0.6);
    let mut times = Vec::new();
    for _ in 0..repeats.max(1) {
        run_circle(&config, model, |_, report, elapsed| {
            if report.trigger == TriggerReason::None {
                times.push(elapsed);
            }
        })?;
    }
    times.sort_by(f64::total_cmp);
    Ok(times)
}

/// Runs periodic MPC on `model` along the 20-s circle from the origin and times Clarabel on
/// each of its relaxed QPs, `repeats` solves each.
pub fn export(model: &NamedModel, repeats: usize) -> Result<QpExport> {
    let config = ControllerConfig::mpc();
    if !config.terminal.screening {
        bail!("the periodic preset does not screen its terminal constraint: no relaxed QP");
    }
    let mut recorded = Vec::new();
    run_circle(&config, model, |controller, report, _| {
        if report.trigger != TriggerReason::None
            && let Some(data) = controller.qp_data(report.horizon, true)
        {
            recorded.push((report.k, data.clone()));
        }
    })?;
    let qps = recorded
        .into_iter()
        .map(|(k, data)| time_one(k, data, &config.solver, repeats.max(1)))
        .collect();
    Ok(QpExport {
        source: format!(
            "periodic MPC (N = {}), model {}, 20 s circle from the origin: the relaxed QP of \
             every solve",
            config.horizon, model.name
        ),
        clarabel_tolerance: config.solver.tolerance,
        repeats: repeats.max(1),
        qps,
    })
}

/// Clarabel on one problem: set up once, then `repeats` in-place updates and solves.
fn time_one(k: usize, data: QpData, settings: &SolverConfig, repeats: usize) -> ExportedQp {
    let (p, a) = (data.p_dense(), data.a_dense());
    let (q, b) = (data.q().to_vec(), data.b().to_vec());
    let horizon = data.shape().n;
    let time = |direct: bool| {
        let mut solver = HorizonSolver::new(data.clone(), solver_settings(settings))
            .with_unconstrained_first(direct);
        let mut info = solver.solve();
        let mut times = Vec::with_capacity(repeats);
        for _ in 0..repeats {
            let t0 = Instant::now();
            info = solver.solve();
            times.push(t0.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        (solver, info, times[times.len() / 2])
    };
    let (solver, info, clarabel_s) = time(false);
    let (ours, ours_info, ours_s) = time(true);
    let direct = ours_info.iterations == 0;
    let gap = solver
        .solution()
        .iter()
        .zip(ours.solution())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let w = solver.solution().to_vec();
    let objective_at = |w: &[f64]| {
        let pw = &p * nalgebra::DVector::from_column_slice(w);
        0.5 * w.iter().zip(pw.iter()).map(|(a, b)| a * b).sum::<f64>()
            + q.iter().zip(w).map(|(a, b)| a * b).sum::<f64>()
    };
    let objective = objective_at(&w);
    let ours_objective = objective_at(ours.solution());
    let aw = &a * nalgebra::DVector::from_column_slice(ours.solution());
    let ours_max_violation = aw
        .iter()
        .zip(&b)
        .map(|(aw, b)| aw - b)
        .fold(f64::NEG_INFINITY, f64::max);
    let rows = |m: &nalgebra::DMatrix<f64>| {
        (0..m.nrows())
            .map(|i| m.row(i).iter().copied().collect())
            .collect()
    };
    ExportedQp {
        k,
        horizon,
        p: rows(&p),
        q,
        a: rows(&a),
        b,
        solution: w,
        objective,
        iterations: info.iterations,
        status: info.status.name(),
        clarabel_s,
        ours_s,
        unconstrained: direct,
        ours_max_difference: gap,
        ours_objective,
        ours_max_violation,
    }
}
