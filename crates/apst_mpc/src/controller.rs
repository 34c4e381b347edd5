//! The controller: periodic MPC or APST-MPC (paper §4, Algorithm 2), either with the ESO.
//!
//! One [`Controller::step`] per sample `k`:
//!
//! 1. `d̂(k)` from the observer (if any).
//! 2. Solve when due: always for the periodic schedule; for the self-triggered one at the
//!    trigger time `k_{j+1} = k_j + I` (eq. 34), when the plan is used up, after a failed
//!    solve, or early when the measured position leaves the tube around the plan.
//!    After a solve at `k_j`, eq. 37 gives the interval `I` and eqs. 38–39 the next horizon.
//! 3. The input: the plan's `w*(k|k_j)` (open loop between triggers); with input compensation
//!    `w = w_n − (C B_k)† d̂` (eq. 41) every step; clamped to `𝕌`, mapped to `u = [v, δ]`.
//! 4. The observer update with `y_n(k) = C(A φ(y(k)) + B(z_k) w(k))` for the applied `w(k)`.
//!
//! A failed solve (any status but `Solved`/`AlmostSolved`, non-finite data or solution) falls
//! back to the rest of the previous plan, then to a safe stop (`v = 0`, steering held), and is
//! reported; the next step solves again. Time enters only as the step index `k` (and the
//! measured solve time, which nothing else depends on), so runs are reproducible bit for bit
//! apart from the timing fields.
use crate::config::{
    BilinearPrediction, ControllerConfig, FeedbackMode, Feedforward, InputSpace, ObserverMode,
    Schedule, TerminalMode,
};
use crate::feedback::PlanFeedback;
use crate::input_cost::{InputCost, StageMap, stage_input_costs};
use crate::prediction::Prediction;
use crate::qp::{HorizonSolver, QpData, QpShape, SolveStatus, solver_settings};
use crate::relifted::OutputDisturbance;
use crate::targets::{ModelTargets, StepTarget};
use crate::trigger::{
    TriggerState, clamp_interval, decide_trigger, first_entry_into_terminal_set, next_horizon,
    self_trigger_interval, terminal_norm2,
};
use crate::{InputSet, MpcError};
use eso::DisturbanceFrame;
use koopman::KoopmanModel;
use koopman::model::ModelWorkspace;
use nalgebra::{DMatrix, DVector, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use sim::{Input, ReferencePoint, State};
use std::f64::consts::TAU;
use std::time::Instant;

/// Why a step solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TriggerReason {
    /// No solve: the plan is applied open loop.
    None,
    /// No plan yet.
    Initial,
    /// Periodic MPC: every step.
    Periodic,
    /// The self-triggered time `k_{j+1} = k_j + I` (eq. 34).
    Scheduled,
    /// The measured position left the tube around the plan.
    Tube,
    /// The previous solve failed.
    Retry,
    /// The plan has no inputs left.
    PlanExhausted,
    /// The measured state is not finite: the attempt reports it and falls back.
    InvalidState,
}

/// What the applied input came from when the step's solve failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FallbackKind {
    /// The rest of the previous plan.
    PreviousPlan,
    /// No plan left: `v = 0`, the steering held.
    SafeStop,
}

/// A fallback and its cause.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fallback {
    /// Previous plan or safe stop.
    pub kind: FallbackKind,
    /// The status of the failed solve.
    pub cause: SolveStatus,
}

/// Everything one step did, for logs and metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// Step index `k`.
    pub k: usize,
    /// The physical command `u = [v, δ]`: finite and within the limits.
    pub u: [f64; 2],
    /// The model input `w = g(u)` of the command.
    pub w: [f64; 2],
    /// True when this step solved and its plan is used.
    pub solved: bool,
    /// Why this step solved (or `None`).
    pub trigger: TriggerReason,
    /// Horizon of the plan in use (of this step's solve when it solved).
    pub horizon: usize,
    /// Interval `I` of the plan in use (1 for periodic MPC).
    pub interval: usize,
    /// Solver status (`NotRun` without a solve).
    pub solver_status: SolveStatus,
    /// Clarabel solves this step: 0 without a solve, 1, or 2 when terminal screening solved
    /// the relaxation and then the full problem.
    #[serde(default)]
    pub qp_solves: u32,
    /// Interior-point iterations (of all the step's solves).
    pub iterations: u32,
    /// Optimization time (s): building the condensed problem and solving it; 0 without a solve.
    pub solve_time: f64,
    /// Clarabel's own solve time (s).
    pub solver_time: f64,
    /// The optimal cost `J*` of eq. 32 (without the slack penalty), when this step solved.
    pub cost: Option<f64>,
    /// The terminal slack of a soft terminal set, when this step solved.
    pub terminal_slack: Option<f64>,
    /// Set when the solve failed and a fallback produced the input.
    pub fallback: Option<Fallback>,
    /// The observer's `d̂(k)` used this step (output space, per step).
    pub disturbance: Option<[f64; 3]>,
    /// The input compensation `(C B_k)† d̂` subtracted (model-input space).
    pub compensation: [f64; 2],
}

impl StepReport {
    /// The command as a [`sim::Input`].
    pub fn input(&self) -> Input {
        Input::new(self.u[0], self.u[1])
    }
}

/// The optimal plan of the last successful solve.
#[derive(Debug, Clone)]
struct Plan {
    valid: bool,
    start: usize,
    n: usize,
    interval: usize,
    /// `w*(k_j + i | k_j)`, `i < n`.
    w: Vec<Vector2<f64>>,
    /// Predicted positions and heading `y*(k_j + i | k_j)`, `i ≤ n` (`y[0]` measured).
    y: Vec<State>,
    /// The robot's inputs `u*(k_j + i | k_j)` of `w`.
    u: Vec<Vector2<f64>>,
}

/// The last plan, borrowed from the controller ([`Controller::plan`]).
#[derive(Debug, Clone, Copy)]
pub struct PlanView<'a> {
    /// The step `k_j` it was solved at.
    pub start: usize,
    /// Its interval `I` (eq. 37).
    pub interval: usize,
    /// The model inputs `w*(k_j + i | k_j)`, `i < N`.
    pub w: &'a [Vector2<f64>],
    /// The robot's inputs `u* = g⁻¹(w*)` (model units with the cost in model units).
    pub u: &'a [Vector2<f64>],
    /// The predicted outputs `y*(k_j + i | k_j)`, `i ≤ N` (`y[0]` the measured state).
    pub y: &'a [State],
}

/// Periodic MPC or APST-MPC on a lifted model, with an optional ESO (module docs).
pub struct Controller {
    config: ControllerConfig,
    model: KoopmanModel,
    set: InputSet,
    ws: ModelWorkspace,
    prediction: Prediction,
    /// Per horizon: the problem with the configured terminal constraint.
    solvers: Vec<Option<HorizonSolver>>,
    /// Per horizon: the problem without it (terminal screening).
    relaxed: Vec<Option<HorizonSolver>>,
    /// The terminal constraint was binding at the last solve: solve the full problem first.
    terminal_binding: bool,
    z0: DVector<f64>,
    z_shift: DVector<f64>,
    dz: DVector<f64>,
    z_next: DVector<f64>,
    y_next: Vector3<f64>,
    b_at: DMatrix<f64>,
    cb: DMatrix<f64>,
    u_d: DVector<f64>,
    y_ref: Vec<f64>,
    w_ref: Vec<f64>,
    /// The robot's reference inputs of the stages (or `w_ref` with the cost in model units).
    u_ref: Vec<Vector2<f64>>,
    /// The reference heading at the window's points `0 … n` (the model's, or the nominal).
    ref_heading: Vec<f64>,
    targets: Option<ModelTargets>,
    step_targets: Vec<Option<StepTarget>>,
    stage_maps: Vec<StageMap>,
    input_cost: InputCost,
    /// Offset-free prediction: `Δz_i` per stage.
    dz_stage: Vec<DVector<f64>>,
    z_base: DVector<f64>,
    /// The observer's `d̂(k)`: world part and body part.
    d_world: Vector3<f64>,
    d_body: Vector2<f64>,
    feedback: PlanFeedback,
    /// The robot input applied last (model units with the cost in model units).
    last_u: Option<Vector2<f64>>,
    nominal: Vec<Vector2<f64>>,
    stage_costs: Vec<f64>,
    errors: Vec<Vector3<f64>>,
    plan: Plan,
    eso: Option<eso::Eso>,
    compensator: Option<eso::Compensator>,
    last_w: Option<Vector2<f64>>,
    last_delta: f64,
    next_trigger: usize,
    horizon: usize,
    retry: bool,
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("schedule", &self.config.schedule)
            .field("horizon", &self.horizon)
            .field("next_trigger", &self.next_trigger)
            .finish()
    }
}

/// `2π · round((θ − θ_r) / 2π)`: the whole turns that bring the reference heading next to the
/// robot's, so that the heading error is wrapped to `(−π, π]` (docs/design.md#references).
pub fn heading_shift(theta: f64, theta_ref: f64) -> f64 {
    TAU * ((theta - theta_ref) / TAU).round()
}

impl Controller {
    /// Builds the controller; refuses an invalid configuration, an invalid model, a model
    /// whose `dt` is not `Ts`, or one whose output is not the 3-dimensional state.
    pub fn new(config: ControllerConfig, model: KoopmanModel) -> Result<Self, MpcError> {
        config.validate()?;
        model.validate()?;
        if (model.dt - config.ts).abs() > 1e-9 * config.ts.max(1.0) {
            return Err(MpcError::SampleTimeMismatch {
                model_dt: model.dt,
                ts: config.ts,
            });
        }
        let n0 = config.horizon;
        let l = model.lifted_dim();
        let set = InputSet::new(&config.limits, model.input_map);
        let (eso, compensator) = match config.observer.mode {
            ObserverMode::Off => (None, None),
            mode => {
                let e = eso::Eso::new(&config.observer.eso).map_err(MpcError::Observer)?;
                let c = if mode == ObserverMode::Compensation {
                    Some(
                        eso::Compensator::new(&model.cb(), config.observer.eso.pinv_tolerance)
                            .map_err(MpcError::Observer)?,
                    )
                } else {
                    None
                };
                (Some(e), c)
            }
        };
        let targets = (config.feedforward == Feedforward::Model).then(|| ModelTargets::new(&model));
        Ok(Self {
            set,
            u_ref: vec![Vector2::zeros(); n0],
            ref_heading: vec![0.0; n0 + 1],
            targets,
            step_targets: vec![None; n0],
            stage_maps: vec![StageMap::identity(); n0],
            input_cost: InputCost::new(n0),
            dz_stage: vec![DVector::zeros(l); n0],
            z_base: DVector::zeros(l),
            d_world: Vector3::zeros(),
            d_body: Vector2::zeros(),
            feedback: PlanFeedback::new(&model, n0),
            last_u: None,
            ws: model.workspace(),
            prediction: Prediction::new(&model, n0),
            solvers: (0..=n0).map(|_| None).collect(),
            relaxed: (0..=n0).map(|_| None).collect(),
            terminal_binding: false,
            z0: DVector::zeros(l),
            z_shift: DVector::zeros(l),
            dz: DVector::zeros(l),
            z_next: DVector::zeros(l),
            y_next: Vector3::zeros(),
            b_at: DMatrix::zeros(l, 2),
            cb: DMatrix::zeros(3, 2),
            u_d: DVector::zeros(2),
            y_ref: vec![0.0; 3 * n0],
            w_ref: vec![0.0; 2 * n0],
            nominal: vec![Vector2::zeros(); n0],
            stage_costs: vec![0.0; n0],
            errors: vec![Vector3::zeros(); n0],
            plan: Plan {
                valid: false,
                start: 0,
                n: 0,
                interval: 1,
                w: vec![Vector2::zeros(); n0],
                y: vec![State::zeros(); n0 + 1],
                u: vec![Vector2::zeros(); n0],
            },
            eso,
            compensator,
            last_w: None,
            last_delta: 0.0,
            next_trigger: 0,
            horizon: n0,
            retry: false,
            config,
            model,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// The prediction model.
    pub fn model(&self) -> &KoopmanModel {
        &self.model
    }

    /// The admissible input set.
    pub fn input_set(&self) -> &InputSet {
        &self.set
    }

    /// The horizon the next solve will use.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The plan of the last successful solve, if any: for logs, plots and tests.
    pub fn plan(&self) -> Option<PlanView<'_>> {
        self.plan.valid.then(|| PlanView {
            start: self.plan.start,
            interval: self.plan.interval,
            w: &self.plan.w[..self.plan.n],
            u: &self.plan.u[..self.plan.n],
            y: &self.plan.y[..=self.plan.n],
        })
    }

    /// Forgets the plan, the observer's state and the schedule. The solvers stay set up: without
    /// equilibration (the default) the next run is then bit for bit that of a new controller.
    pub fn reset(&mut self) {
        self.plan.valid = false;
        self.feedback.clear();
        self.last_u = None;
        self.last_w = None;
        self.last_delta = 0.0;
        self.next_trigger = 0;
        self.horizon = self.config.horizon;
        self.retry = false;
        self.terminal_binding = false;
        if let Some(e) = &mut self.eso {
            e.reset(&Vector3::from_element(f64::NAN)); // uninitialized until the next sample
        }
    }

    /// One control step at sample `k` from the measured state `x` and the reference window
    /// `reference[i] = (x_r, u_r)(k + i)`, `i = 0 … N0` (shorter windows hold the last point,
    /// with zero input). See the module docs.
    pub fn step(
        &mut self,
        k: usize,
        x: &State,
        reference: &[ReferencePoint],
    ) -> Result<StepReport, MpcError> {
        if reference.is_empty() {
            return Err(MpcError::EmptyReference);
        }
        let finite = x.iter().all(|v| v.is_finite());
        let d_hat = self.observe(x, finite);
        let plan_index = if self.plan.valid {
            k.checked_sub(self.plan.start).filter(|i| *i < self.plan.n)
        } else {
            None
        };
        let trigger = decide_trigger(&TriggerState {
            has_plan: self.plan.valid,
            schedule: self.config.schedule,
            retry: self.retry,
            due: k >= self.next_trigger,
            finite,
            plan_left: plan_index.is_some(),
            leaves_tube: self.leaves_tube(x, plan_index),
        });
        let mut report = StepReport {
            k,
            u: [0.0; 2],
            w: [0.0; 2],
            solved: false,
            trigger,
            horizon: self.plan.n,
            interval: self.plan.interval,
            solver_status: SolveStatus::NotRun,
            qp_solves: 0,
            iterations: 0,
            solve_time: 0.0,
            solver_time: 0.0,
            cost: None,
            terminal_slack: None,
            fallback: None,
            disturbance: d_hat.map(|d| [d[0], d[1], d[2]]),
            compensation: [0.0; 2],
        };
        let w_nominal = if trigger == TriggerReason::None {
            plan_index.map(|i| self.plan_input(i, x, finite))
        } else {
            self.solve_or_fall_back(k, x, reference, finite, d_hat, plan_index, &mut report)
        };
        let w_applied = self.apply_input(w_nominal, d_hat, finite, &mut report);
        self.update_observer(x, finite, &w_applied);
        Ok(report)
    }

    /// Algorithm 2's first step: `d̂(k)` in the world frame (a body-frame estimate turned to
    /// the measured heading; its parts kept for the prediction and the targets) and the lifted
    /// state `z₀ = φ(x)`. The observer starts at the first finite state.
    fn observe(&mut self, x: &State, finite: bool) -> Option<Vector3<f64>> {
        if let Some(e) = self.eso.as_mut().filter(|e| !e.is_initialized() && finite) {
            e.reset(x);
        }
        if let Some(e) = &self.eso {
            (self.d_world, self.d_body) = e.disturbance_parts();
        }
        let d_hat = self.eso.as_ref().map(|e| {
            if finite {
                e.disturbance_at(x[2])
            } else {
                *e.disturbance()
            }
        });
        if finite {
            self.model.lift_into(x, &mut self.ws, &mut self.z0);
        }
        d_hat
    }

    /// A triggered step: solve at the scheduled horizon (eqs. 37–39 update the schedule), or,
    /// when the solve fails, fall back to the rest of the previous plan, then to a safe stop
    /// (`None`). Returns the model input of the plan in use.
    #[allow(clippy::too_many_arguments)]
    fn solve_or_fall_back(
        &mut self,
        k: usize,
        x: &State,
        reference: &[ReferencePoint],
        finite: bool,
        d_hat: Option<Vector3<f64>>,
        plan_index: Option<usize>,
        report: &mut StepReport,
    ) -> Option<Vector2<f64>> {
        let n = match self.config.schedule {
            Schedule::Periodic => self.config.horizon,
            Schedule::SelfTriggered => self.horizon,
        };
        let started = Instant::now();
        let status = if finite && d_hat.is_none_or(|d| d.iter().all(|v| v.is_finite())) {
            self.solve(k, x, reference, n, d_hat.as_ref(), report)
        } else {
            SolveStatus::NonFiniteData
        };
        report.solve_time = started.elapsed().as_secs_f64();
        report.solver_status = status;
        if status.is_usable() {
            report.solved = true;
            report.horizon = self.plan.n;
            report.interval = self.plan.interval;
            self.retry = false;
            return Some(self.plan.w[0]);
        }
        self.retry = true;
        let (kind, w) = match plan_index {
            Some(i) => (
                FallbackKind::PreviousPlan,
                Some(self.plan_input(i, x, finite)),
            ),
            None => (FallbackKind::SafeStop, None),
        };
        report.fallback = Some(Fallback {
            kind,
            cause: status,
        });
        w
    }

    /// The applied input: the plan's `w` with the input compensation `w − (C B_k)† d̂`
    /// (eq. 41) when configured, rate-limited, clamped to `𝕌` and mapped to the robot's
    /// `u = g⁻¹(w)`; a safe stop (`v = 0`, the steering held) without a plan. Returns the model
    /// input of the command actually sent.
    fn apply_input(
        &mut self,
        w_nominal: Option<Vector2<f64>>,
        d_hat: Option<Vector3<f64>>,
        finite: bool,
        report: &mut StepReport,
    ) -> Vector2<f64> {
        let w = match w_nominal {
            Some(mut w) => {
                if let (Some(comp), Some(d), true) = (&mut self.compensator, d_hat, finite) {
                    self.model.input_matrix_at(&self.z0, &mut self.b_at);
                    self.cb.gemm(1.0, &self.model.c, &self.b_at, 0.0);
                    // on a degenerate C B_k the previous pseudo-inverse is kept
                    let _ = comp.update(&self.cb);
                    if comp.compensation_into(&d, &mut self.u_d).is_ok()
                        && self.u_d.iter().all(|v| v.is_finite())
                    {
                        report.compensation = [self.u_d[0], self.u_d[1]];
                        w -= Vector2::new(self.u_d[0], self.u_d[1]);
                    }
                }
                if let (Some(rate), Some(prev)) = (self.config.rate_limit, self.last_w) {
                    for j in 0..2 {
                        w[j] = w[j].clamp(prev[j] - rate[j], prev[j] + rate[j]);
                    }
                }
                self.set.clamp(&w)
            }
            None => self.set.to_model(&Input::new(0.0, self.last_delta)),
        };
        let u = self
            .set
            .to_physical(&w, self.last_delta, self.config.speed_epsilon);
        let w_applied = self.set.to_model(&u);
        report.u = [u[0], u[1]];
        report.w = [w_applied[0], w_applied[1]];
        self.last_u = Some(match self.config.weights.input_space {
            InputSpace::Robot => u,
            InputSpace::Model => w_applied,
        });
        self.last_w = Some(w_applied);
        self.last_delta = u[1];
        w_applied
    }

    /// The observer's update (eqs. 21–23) with `y_n(k) = C(A φ(y(k)) + B(z_k) w(k))` for the
    /// input actually applied.
    fn update_observer(&mut self, x: &State, finite: bool, w_applied: &Vector2<f64>) {
        if let (Some(e), true) = (&mut self.eso, finite) {
            self.model.step_into(&self.z0, w_applied, &mut self.z_next);
            self.y_next.gemv(1.0, &self.model.c, &self.z_next, 0.0);
            let _ = e.update(x, &self.y_next);
        }
    }

    /// The plan's input at index `i`, with the feedback between triggers when it is on
    /// ([`crate::feedback`]).
    fn plan_input(&self, i: usize, x: &State, finite: bool) -> Vector2<f64> {
        if finite && self.config.feedback.mode == FeedbackMode::Lqr {
            self.feedback.input(i, &self.plan.w[i], x, &self.plan.y[i])
        } else {
            self.plan.w[i]
        }
    }

    fn leaves_tube(&self, x: &State, plan_index: Option<usize>) -> bool {
        let tube = self.config.trigger.tube;
        match plan_index {
            Some(i) if tube > 0.0 && x.iter().all(|v| v.is_finite()) => {
                let p = &self.plan.y[i];
                ((x[0] - p[0]).powi(2) + (x[1] - p[1]).powi(2)).sqrt() > tube
            }
            _ => false,
        }
    }

    /// Creates the Clarabel solvers of every horizon the schedule can use (`N0` for periodic
    /// MPC, `N_min … N0` for APST-MPC; with terminal screening, with and without the terminal
    /// cone) from the problem at the state `x` and the reference window, and solves each once,
    /// so that no solver is set up (and nothing allocated) inside the control loop. Without
    /// equilibration (the default) where this runs does not change any later solve.
    /// The plan and the schedule are not touched. Optional: without it each horizon's solver is
    /// created at its first solve (a few milliseconds once). Returns how many were created.
    pub fn prepare(&mut self, x: &State, reference: &[ReferencePoint]) -> Result<usize, MpcError> {
        if reference.is_empty() {
            return Err(MpcError::EmptyReference);
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(MpcError::invalid(
                "prepare state",
                format!("{x:?}"),
                "finite",
            ));
        }
        self.model.lift_into(x, &mut self.ws, &mut self.z0);
        let n0 = self.config.horizon;
        let lo = match self.config.schedule {
            Schedule::Periodic => n0,
            Schedule::SelfTriggered => self.config.adaptive_horizon.min,
        };
        let mut created = 0;
        for n in lo..=n0 {
            for relaxed in [false, true] {
                if relaxed && !self.screens_terminal() {
                    continue;
                }
                if self.cached(n, relaxed).is_some_and(|s| s.is_created()) {
                    continue;
                }
                if let Ok(e0) = self.build(self.plan.start, x, reference, n, None, false) {
                    self.fill(n, relaxed, &e0);
                    if let Some(s) = self.cached_mut(n, relaxed)
                        && s.setup().is_ok()
                    {
                        // one throw-away solve: Clarabel allocates its timers at a solver's
                        // first solve
                        let _ = s.solve();
                        created += 1;
                    }
                }
            }
        }
        Ok(created)
    }

    /// True when the previous plan is a fresh nominal for a solve at `k`: valid and at most
    /// one step old.
    fn plan_is_fresh(&self, k: usize) -> bool {
        self.plan.valid && k.checked_sub(self.plan.start).is_some_and(|age| age <= 1)
    }

    /// True when the terminal constraint is screened (module docs of
    /// [`crate::config::TerminalConfig::screening`]).
    fn screens_terminal(&self) -> bool {
        self.config.terminal.screening && self.config.terminal.mode != TerminalMode::Off
    }

    fn cached(&self, n: usize, relaxed: bool) -> Option<&HorizonSolver> {
        if relaxed {
            self.relaxed[n].as_ref()
        } else {
            self.solvers[n].as_ref()
        }
    }

    fn cached_mut(&mut self, n: usize, relaxed: bool) -> Option<&mut HorizonSolver> {
        if relaxed {
            self.relaxed[n].as_mut()
        } else {
            self.solvers[n].as_mut()
        }
    }

    /// Fills the reference windows and the prediction of horizon `n`; returns the current
    /// error `e0`. [`Controller::fill`] then writes a problem.
    fn build(
        &mut self,
        k: usize,
        x: &State,
        reference: &[ReferencePoint],
        n: usize,
        d_hat: Option<&Vector3<f64>>,
        keep_nominal: bool,
    ) -> Result<Vector3<f64>, SolveStatus> {
        let at = |i: usize| sim::window_point(reference, i);
        // the model's targets per step (feed-forward and heading), else the reference's own
        // offset-free: the targets of the model with the disturbance, in each step's frame
        // (the world part turned into the step's frame; the body part, which turns with the
        // robot, is the same in every step's frame)
        let (dw, db) = (self.d_world, self.d_body);
        let d_frame = |heading: f64| -> Vector3<f64> {
            match (self.config.observer.mode, d_hat) {
                (ObserverMode::OffsetFree, Some(_)) => {
                    let (s, c) = heading.sin_cos();
                    Vector3::new(
                        c * dw[0] + s * dw[1] + db[0],
                        -s * dw[0] + c * dw[1] + db[1],
                        dw[2],
                    )
                }
                _ => Vector3::zeros(),
            }
        };
        for j in 0..n {
            let (a, b) = (at(j), at(j + 1));
            let d = d_frame(a.state[2]);
            self.step_targets[j] = self
                .targets
                .as_mut()
                .and_then(|t| t.step(&self.model, &a, &b, &d));
        }
        for p in 0..=n {
            self.ref_heading[p] = match (self.step_targets.get(p).copied().flatten(), p) {
                (Some(t), _) if p < n => t.heading,
                (_, p) if p > 0 => match self.step_targets[p - 1] {
                    Some(t) => t.heading + t.heading_change,
                    None => at(p).state[2],
                },
                _ => at(p).state[2],
            };
        }
        let r0 = at(0);
        let shift = heading_shift(x[2], self.ref_heading[0]);
        let e0 = x - Vector3::new(r0.state[0], r0.state[1], self.ref_heading[0] + shift);
        for i in 0..n {
            let r = at(i + 1);
            self.y_ref[3 * i] = r.state[0];
            self.y_ref[3 * i + 1] = r.state[1];
            self.y_ref[3 * i + 2] = self.ref_heading[i + 1] + shift;
            let ri = at(i);
            let (wr, ur) = match self.step_targets[i] {
                Some(t) => {
                    let w = self.set.clamp(&t.w);
                    let u = self
                        .set
                        .to_physical(&w, ri.input[1], self.config.speed_epsilon);
                    (w, u)
                }
                None => (self.set.to_model(&ri.input), ri.input),
            };
            self.w_ref[2 * i] = wr[0];
            self.w_ref[2 * i + 1] = wr[1];
            self.u_ref[i] = match self.config.weights.input_space {
                InputSpace::Robot => ur,
                InputSpace::Model => wr,
            };
        }
        if self.y_ref[..3 * n]
            .iter()
            .chain(&self.w_ref[..2 * n])
            .any(|v| !v.is_finite())
        {
            return Err(SolveStatus::NonFiniteData);
        }
        // nominal inputs of the time-varying model: the rest of a fresh previous plan, then the
        // targets w_r (a second linearization pass keeps the first pass's solution)
        let fresh = self.plan_is_fresh(k);
        for i in (0..n).filter(|_| !keep_nominal) {
            let from_plan = if self.plan.valid {
                k.checked_sub(self.plan.start)
                    .map(|s| s + i)
                    .filter(|j| *j < self.plan.n)
            } else {
                None
            };
            let from_plan = from_plan.filter(|_| !self.config.relinearize || fresh);
            self.nominal[i] = match from_plan {
                Some(j) => self.plan.w[j],
                None => Vector2::new(self.w_ref[2 * i], self.w_ref[2 * i + 1]),
            };
        }
        let offset_free = self.config.observer.mode == ObserverMode::OffsetFree;
        match (self.config.prediction, d_hat.filter(|_| offset_free)) {
            (BilinearPrediction::Relifted, d) => {
                let d = d.map(|_| OutputDisturbance {
                    world: self.d_world,
                    body: self.d_body,
                });
                self.prediction
                    .update_relifted(&self.model, x, n, &self.nominal[..n], d.as_ref());
            }
            (mode, d) => {
                if let Some(d) = d {
                    self.offset_steps(x, d, n);
                }
                self.prediction.update(
                    &self.model,
                    &self.z0,
                    n,
                    &self.nominal[..n],
                    mode,
                    d.map(|_| &self.dz_stage[..n]),
                );
            }
        }
        // the input terms of the cost, expanded at the nominal inputs (robot units)
        let wt = &self.config.weights;
        for i in 0..n {
            self.stage_maps[i] = match wt.input_space {
                InputSpace::Robot => StageMap::linearize(&self.model.input_map, &self.nominal[i]),
                InputSpace::Model => StageMap::identity(),
            };
        }
        self.input_cost.build(
            n,
            &self.stage_maps[..n],
            &self.u_ref[..n],
            &wt.input,
            &wt.input_rate,
            self.last_u.as_ref(),
        );
        Ok(e0)
    }

    /// `Δz_i = φ(x_i + d̂_i) − φ(x_i)` of the offset-free prediction (docs/design.md#prediction,
    /// beyond the paper): in the world frame `x_i = x`, `d̂_i = d̂`; in the body frame (and the
    /// body part of both frames) the position part of `d̂` and the heading of `x_i` turn with
    /// the reference heading along the horizon.
    fn offset_steps(&mut self, x: &State, d: &Vector3<f64>, n: usize) {
        debug_assert!(d.iter().all(|v| v.is_finite()));
        match self.config.observer.eso.frame {
            DisturbanceFrame::World => {
                self.model
                    .lift_into(&(x + d), &mut self.ws, &mut self.z_shift);
                self.dz.copy_from(&self.z_shift);
                self.dz -= &self.z0;
                for dz in &mut self.dz_stage[..n] {
                    dz.copy_from(&self.dz);
                }
            }
            DisturbanceFrame::Body | DisturbanceFrame::Both => {
                let (w, b) = (self.d_world, self.d_body);
                for i in 0..n {
                    let turn = self.ref_heading[i] - self.ref_heading[0];
                    let (s, c) = (x[2] + turn).sin_cos();
                    let base = State::new(x[0], x[1], x[2] + turn);
                    let di =
                        Vector3::new(w[0] + c * b[0] - s * b[1], w[1] + s * b[0] + c * b[1], w[2]);
                    self.model.lift_into(&base, &mut self.ws, &mut self.z_base);
                    self.model
                        .lift_into(&(base + di), &mut self.ws, &mut self.z_shift);
                    self.dz_stage[i].copy_from(&self.z_shift);
                    self.dz_stage[i] -= &self.z_base;
                }
            }
        }
    }

    /// Fills the problem of horizon `n` from the last [`Controller::build`], with the
    /// configured terminal constraint or without it (`relaxed`), creating its
    /// [`HorizonSolver`] on first use.
    fn fill(&mut self, n: usize, relaxed: bool, e0: &Vector3<f64>) {
        let cfg = &self.config;
        let cache = if relaxed {
            &mut self.relaxed[n]
        } else {
            &mut self.solvers[n]
        };
        let solver = cache.get_or_insert_with(|| {
            let shape = QpShape {
                n,
                rate_limit: cfg.rate_limit,
                terminal: if relaxed {
                    TerminalMode::Off
                } else {
                    cfg.terminal.mode
                },
            };
            HorizonSolver::new(
                QpData::new(
                    shape,
                    &self.set,
                    cfg.terminal.radius,
                    cfg.terminal.slack_penalty,
                ),
                solver_settings(&cfg.solver),
            )
        });
        solver.data.fill(
            &self.prediction,
            &self.y_ref,
            &self.input_cost,
            e0,
            self.last_w.as_ref(),
            &cfg.weights,
            &cfg.terminal.weight,
        );
    }

    /// Fills and solves horizon `n`'s problem (relaxed or full), adding to the report's solve
    /// count, iterations and solver time.
    fn fill_and_solve(
        &mut self,
        n: usize,
        relaxed: bool,
        e0: &Vector3<f64>,
        report: &mut StepReport,
    ) -> SolveStatus {
        self.fill(n, relaxed, e0);
        let info = self.cached_mut(n, relaxed).expect("filled above").solve();
        report.qp_solves += 1;
        report.iterations += info.iterations;
        report.solver_time += info.solver_time;
        info.status
    }

    /// True when the plan of horizon `n`'s relaxed problem ends in `Ω`: its `y_e(N)` from the
    /// prediction of the last [`Controller::build`].
    fn relaxed_plan_ends_in_terminal_set(&self, n: usize) -> bool {
        let w = self.cached(n, true).map(|s| s.solution()).unwrap_or(&[]);
        if w.len() < 2 * n {
            return false;
        }
        let m = self.prediction.m(n);
        let free = self.prediction.free(n);
        let last = 3 * (n - 1);
        let mut e = Vector3::zeros();
        for r in 0..3 {
            e[r] = free[last + r] - self.y_ref[last + r];
            for (c, wc) in w.iter().enumerate().take(2 * n) {
                e[r] += m[(last + r, c)] * wc;
            }
        }
        let t = &self.config.terminal;
        terminal_norm2(&e, &t.weight) <= t.radius * t.radius
    }

    /// Builds and solves the problem at horizon `n`; on success replaces the plan and updates
    /// the schedule (eqs. 37–39).
    fn solve(
        &mut self,
        k: usize,
        x: &State,
        reference: &[ReferencePoint],
        n: usize,
        d_hat: Option<&Vector3<f64>>,
        report: &mut StepReport,
    ) -> SolveStatus {
        // a stale plan is a poor nominal: targets first, then along the first solution
        let fresh = self.plan_is_fresh(k);
        let passes = if self.config.relinearize && !fresh {
            2
        } else {
            1
        };
        let mut e0 = Vector3::zeros();
        let mut relaxed = false;
        let mut status = SolveStatus::NotRun;
        for pass in 0..passes {
            e0 = match self.build(k, x, reference, n, d_hat, pass > 0) {
                Ok(e0) => e0,
                Err(status) => return status,
            };
            // terminal screening: the relaxation first, kept when its plan ends in Ω
            let mut screened = None;
            if self.screens_terminal() && !self.terminal_binding {
                let s = self.fill_and_solve(n, true, &e0, report);
                if s.is_usable() && self.relaxed_plan_ends_in_terminal_set(n) {
                    screened = Some(s);
                }
            }
            relaxed = screened.is_some();
            status = screened.unwrap_or_else(|| self.fill_and_solve(n, false, &e0, report));
            if !status.is_usable() {
                return status;
            }
            if pass + 1 < passes {
                // the next pass linearizes along this solution
                let solver = if relaxed {
                    &self.relaxed[n]
                } else {
                    &self.solvers[n]
                };
                let sol = solver.as_ref().expect("solved above").solution();
                for (i, w) in self.nominal[..n].iter_mut().enumerate() {
                    *w = Vector2::new(sol[2 * i], sol[2 * i + 1]);
                }
            }
        }
        let solver = if relaxed {
            self.relaxed[n].as_ref()
        } else {
            self.solvers[n].as_ref()
        }
        .expect("solved above");
        let cfg = &self.config;
        let sol = solver.solution();
        // the plan: inputs, predicted outputs Y* = F z₀ + o + M W*, stage costs G_i
        let m = self.prediction.m(n);
        let free = self.prediction.free(n);
        self.plan.y[0] = *x;
        let wt = &cfg.weights;
        let mut cost = 0.0;
        for i in 0..n {
            self.plan.w[i] = Vector2::new(sol[2 * i], sol[2 * i + 1]);
        }
        for i in 0..n {
            let mut y = Vector3::new(free[3 * i], free[3 * i + 1], free[3 * i + 2]);
            for c in 0..2 * (i + 1) {
                let wc = sol[c];
                for r in 0..3 {
                    y[r] += m[(3 * i + r, c)] * wc;
                }
            }
            self.plan.y[i + 1] = y;
            let e = y - Vector3::new(
                self.y_ref[3 * i],
                self.y_ref[3 * i + 1],
                self.y_ref[3 * i + 2],
            );
            self.errors[i] = e;
        }
        // stage costs G_i of eq. 32: tracking, and the input terms exactly (robot units)
        let mut prev_delta = self.last_delta;
        for i in 0..n {
            self.plan.u[i] = match wt.input_space {
                InputSpace::Robot => {
                    let u = self
                        .set
                        .to_physical(&self.plan.w[i], prev_delta, cfg.speed_epsilon);
                    prev_delta = u[1];
                    u
                }
                InputSpace::Model => self.plan.w[i],
            };
        }
        stage_input_costs(
            &self.plan.u[..n],
            &self.u_ref[..n],
            &wt.input,
            &wt.input_rate,
            self.last_u.as_ref(),
            &mut self.stage_costs[..n],
        );
        for i in 0..n {
            let e = if i == 0 { e0 } else { self.errors[i - 1] };
            let g = (0..3).map(|r| wt.tracking[r] * e[r] * e[r]).sum::<f64>() + self.stage_costs[i];
            self.stage_costs[i] = g;
            cost += g;
        }
        let e_n = self.errors[n - 1];
        cost += terminal_norm2(&e_n, &wt.terminal);
        // binding: on the boundary of Ω (within 0.1 % of Γ²) or outside it (soft slack)
        let t = &cfg.terminal;
        self.terminal_binding = !relaxed
            && t.mode != TerminalMode::Off
            && terminal_norm2(&e_n, &t.weight) >= (1.0 - 1e-3) * t.radius * t.radius;
        report.cost = Some(cost);
        if cfg.terminal.mode == TerminalMode::Soft {
            report.terminal_slack = Some(if relaxed { 0.0 } else { sol[2 * n] });
        }
        // the schedule (eqs. 37–39)
        let (interval, next_n) = match cfg.schedule {
            Schedule::Periodic => (1, cfg.horizon),
            Schedule::SelfTriggered => {
                let t = &cfg.trigger;
                let raw = self_trigger_interval(&self.stage_costs[..n], t.epsilon, t.g_ref);
                let interval = clamp_interval(raw, t.min_interval, t.max_interval, n);
                let n_hat = first_entry_into_terminal_set(
                    &self.errors[..n],
                    &cfg.terminal.weight,
                    cfg.terminal.radius,
                );
                let h = &cfg.adaptive_horizon;
                (
                    interval,
                    next_horizon(n, interval, n_hat, h.rule, h.min, cfg.horizon),
                )
            }
        };
        self.plan.valid = true;
        self.plan.start = k;
        self.plan.n = n;
        self.plan.interval = interval;
        // feedback gains along the new plan, when it runs for more than one step
        self.feedback.clear();
        if cfg.feedback.mode == FeedbackMode::Lqr && interval > 1 {
            for i in 0..n {
                self.stage_maps[i] = match wt.input_space {
                    InputSpace::Robot => {
                        StageMap::linearize(&self.model.input_map, &self.plan.w[i])
                    }
                    InputSpace::Model => StageMap::identity(),
                };
            }
            self.feedback.compute(
                &self.model,
                &mut self.ws,
                &self.plan.y,
                &self.plan.w,
                &self.stage_maps,
                wt,
                cfg.feedback.tracking_scale,
                n,
            );
        }
        self.next_trigger = k.saturating_add(interval);
        self.horizon = next_n;
        status
    }
}
