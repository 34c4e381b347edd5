//! The controller with its reference: one [`Tracker::step`] per accepted state. The daemon and
//! `kmpc replay --verify` both step through this, so a replay reproduces what the daemon did.
//! [`load_model`] and [`build_tracker`] make one from a configuration.
use crate::config::DaemonConfig;
use anyhow::{Context, Result, anyhow};
use apst_mpc::closed_loop::{TrackingController, fill_window};
use apst_mpc::{Controller, FallbackKind, SolveStatus, StepReport};
use kmpc_bus::messages::{ControllerStatus, ReferencePoint, solver_status};
use koopman::KoopmanModel;
use sim::{ReferenceTrajectory, State};

/// The model of a configuration and its file bytes (logged as an attachment).
pub fn load_model(config: &DaemonConfig) -> Result<(KoopmanModel, Vec<u8>)> {
    match &config.model.path {
        Some(path) => {
            let bytes = std::fs::read(path)
                .with_context(|| format!("cannot read model file `{}`", path.display()))?;
            let model = koopman::format::from_bytes(&bytes)
                .with_context(|| format!("invalid model file `{}`", path.display()))?;
            Ok((model, bytes))
        }
        None => {
            let builtin =
                koopman::BuiltinModel::from_name(&config.model.builtin).context("model.builtin")?;
            let model = builtin
                .load(config.controller.ts, config.model.harmonics)
                .with_context(|| format!("built-in model `{}`", builtin.name()))?;
            let bytes = match builtin.file_bytes() {
                Some(bytes) => bytes.to_vec(),
                None => koopman::format::to_bytes(&model),
            };
            Ok((model, bytes))
        }
    }
}

/// Where a configuration's model comes from, in words: `` `path` `` or `built-in `name``.
pub fn model_source(config: &DaemonConfig) -> String {
    match &config.model.path {
        Some(path) => format!("`{}`", path.display()),
        None => format!("built-in `{}`", config.model.builtin),
    }
}

/// The start-up warning when `model`'s free prediction is unstable over the configured horizon
/// (`KoopmanModel::unstable_prediction_warning`), as one line naming where the model came from.
pub fn model_warning(config: &DaemonConfig, model: &KoopmanModel) -> Option<String> {
    model
        .unstable_prediction_warning(config.controller.horizon)
        .map(|w| format!("kmpcd: warning: model {}: {w}", model_source(config)))
}

/// The controller and reference of a configuration, on `model`.
pub fn build_tracker(config: &DaemonConfig, model: KoopmanModel) -> Result<Tracker> {
    let controller = Controller::new(config.controller.clone(), model)
        .map_err(|e| anyhow!("cannot build the controller: {e}"))?;
    let reference = config
        .reference
        .trajectory(&config.controller)
        .context("cannot sample the reference")?;
    Tracker::new(controller, reference)
}

/// The controller and the sampled reference it tracks.
pub struct Tracker {
    controller: Controller,
    reference: ReferenceTrajectory,
    window: Vec<sim::ReferencePoint>,
    stepped: bool,
    /// The step at which `reference` starts (0 for the configured one; a path switched to at
    /// run time starts at the step of the switch).
    origin: usize,
}

impl Tracker {
    /// A tracker; the reference must be sampled at the controller's `Ts`.
    pub fn new(controller: Controller, reference: ReferenceTrajectory) -> Result<Self> {
        let ts = controller.config().ts;
        if (reference.dt - ts).abs() > 1e-9 * ts || reference.is_empty() {
            return Err(anyhow!(
                "the reference must be sampled at the controller's Ts = {ts} s (got {} s, {} points)",
                reference.dt,
                reference.len()
            ));
        }
        let len = controller.window_len();
        let mut window = Vec::with_capacity(len);
        fill_window(&mut window, &reference, 0, len);
        let mut tracker = Self {
            controller,
            window,
            reference,
            stepped: false,
            origin: 0,
        };
        // every horizon's solvers are set up now, at the reference's start, so that the first
        // state does not wait for it (about 30 ms). With the default solver settings (no
        // equilibration) a solver's setup does not depend on the instance, so this gives the
        // bits of `kmpc run`, which prepares at the robot's initial state. Optional: a solver
        // that fails here is set up at its first solve.
        let start = tracker.reference.at(0).state;
        let _ = tracker.controller.prepare(&start, &tracker.window);
        Ok(tracker)
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The reference point of step `k` (held with zero input past the end; the first point
    /// before the reference's start step).
    pub fn reference_at(&self, k: usize) -> sim::ReferencePoint {
        self.reference.at(k.saturating_sub(self.origin))
    }

    /// Tracks `reference` from step `origin` on (its point 0 is step `origin`'s): a path
    /// switched to at run time. It must be sampled at the controller's `Ts` and not be empty.
    pub fn switch_reference(&mut self, reference: ReferenceTrajectory, origin: usize) {
        debug_assert!(!reference.is_empty());
        self.reference = reference;
        self.origin = origin;
    }

    /// The whole reference path `[X, Y]`, one point per sample (allocates: for the setup).
    pub fn reference_path(&self) -> Vec<[f64; 2]> {
        (0..self.reference.len())
            .map(|i| {
                let s = self.reference.at(i).state;
                [s[0], s[1]]
            })
            .collect()
    }

    /// True once a step ran since the last reset.
    pub fn has_stepped(&self) -> bool {
        self.stepped
    }

    /// Forgets the plan, the observer and the schedule.
    pub fn reset(&mut self) {
        self.controller.reset();
        self.stepped = false;
    }

    /// The robot's reported actuators `v, δ` (its state message) before [`Tracker::step`]:
    /// a controller with an actuation model (`[controller.actuation]`) takes them for its
    /// actuators' estimate; non-finite values are ignored.
    pub fn observe_actuators(&mut self, v: f64, delta: f64) {
        self.controller
            .observe_actuators(&sim::Input::new(v, delta));
    }

    /// One control step at sample `k` from the measured state `x`, with the reference window
    /// `(x_r, u_r)(k … k + N0)` exactly as the closed-loop runner builds it.
    pub fn step(&mut self, k: usize, x: &State) -> Result<StepReport> {
        let len = self.controller.window_len();
        fill_window(
            &mut self.window,
            &self.reference,
            k.saturating_sub(self.origin),
            len,
        );
        self.stepped = true;
        self.controller
            .step(k, x, &self.window)
            .map_err(|e| anyhow!("controller step {k}: {e}"))
    }
}

/// The bus code of a solver status.
pub fn status_code(s: SolveStatus) -> u64 {
    match s {
        SolveStatus::NotRun => solver_status::NOT_SOLVED,
        SolveStatus::Solved => solver_status::SOLVED,
        SolveStatus::AlmostSolved => solver_status::ALMOST_SOLVED,
        SolveStatus::MaxIterations => solver_status::MAX_ITERATIONS,
        SolveStatus::MaxTime => solver_status::MAX_TIME,
        SolveStatus::Infeasible | SolveStatus::DualInfeasible => solver_status::INFEASIBLE,
        SolveStatus::NumericalError | SolveStatus::NonFiniteSolution | SolveStatus::SetupFailed => {
            solver_status::NUMERICAL_ERROR
        }
        SolveStatus::NonFiniteData => solver_status::NON_FINITE_INPUT,
    }
}

/// The bus message of a step report.
pub fn status_message(
    report: &StepReport,
    stamp_ns: u64,
    sequence: u64,
    state_sequence: u64,
    faults: u64,
) -> ControllerStatus {
    let d = report.disturbance.unwrap_or([0.0; 3]);
    ControllerStatus {
        stamp_ns,
        sequence,
        state_sequence,
        solved: report.solved as u64,
        horizon: report.horizon as u64,
        interval: report.interval as u64,
        solver_status: status_code(report.solver_status),
        iterations: report.iterations as u64,
        solve_time_ns: (report.solve_time * 1e9).round() as u64,
        cost: report.cost.unwrap_or(f64::NAN),
        fallback: match report.fallback.map(|f| f.kind) {
            None => 0,
            Some(FallbackKind::PreviousPlan) => 1,
            Some(FallbackKind::SafeStop) => 2,
        },
        estimate_x: d[0],
        estimate_y: d[1],
        estimate_theta: d[2],
        faults,
        log: 0,
        log_dropped: 0,
    }
}

/// The bus message of reference point `k`.
pub fn reference_message(p: &sim::ReferencePoint, k: usize, stamp_ns: u64) -> ReferencePoint {
    ReferencePoint {
        stamp_ns,
        sequence: k as u64,
        time: p.t,
        x: p.state[0],
        y: p.state[1],
        theta: p.state[2],
        v: p.input[0],
        delta: p.input[1],
        curvature: p.curvature,
    }
}
