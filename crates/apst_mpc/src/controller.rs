//! The controller: periodic MPC or APST-MPC (paper §4, Algorithm 2), either with the ESO.
//!
//! One [`Controller::step`] per sample `k`:
//!
//! 0. With a configured pose noise, the pose filter's estimate ([`eso::pose_filter`]) takes
//!    the measured state's place in every step below (docs/design.md, "The pose filter").
//! 1. `d̂(k)` from the observer (if any).
//! 2. Solve when due: always for the periodic schedule; for the self-triggered one at the
//!    trigger time `k_{j+1} = k_j + I` (eq. 34), when the plan is used up, after a failed
//!    solve, or early when the measured position leaves the tube around the plan.
//!    After a solve at `k_j`, eq. 37 gives the interval `I` and eqs. 38–39 the next horizon.
//! 3. The input: the plan's `w*(k|k_j)` (open loop between triggers); with input compensation
//!    `w = w_n − (C B_k)† d̂` (eq. 41) every step; clamped to `𝕌`, mapped to `u = [v, δ]`.
//! 4. The observer update with `y_n(k) = C(A φ(y(k)) + B(z_k) w(k))` for the applied `w(k)`.
//!
//! With an actuation model (`[controller.actuation]`, [`crate::actuation`]) the step first
//! predicts the state `x_{k+d}` and the actuators `a_{k+d}` over the commands in flight; the
//! problem is solved from there against the reference shifted by `d`, its inputs are the
//! actuators' values `a_{k+d+1} …` (rate-limited from `a_{k+d}`), the plan is indexed and the
//! tube checked at `k + d`, and the command sent is the inverse filter of the plan's first
//! input. The observer is fed the actuators' value that drives the plant over step `k`
//! (`a_{k+1}`, from the oldest command in flight), not the command just sent.
//!
//! A failed solve (any status but `Solved`/`AlmostSolved`, non-finite data or solution) falls
//! back to the rest of the previous plan, then to a safe stop (`v = 0`, steering held), and is
//! reported; the next step solves again. Time enters only as the step index `k` (and the
//! measured solve time, which nothing else depends on), so runs are reproducible bit for bit
//! apart from the timing fields.
//!
//! [`Controller::solve`] runs in stages, each in its own module: relinearize the problem along
//! its nominal inputs and screen the terminal constraint ([`problem`]), solve it, evaluate the
//! plan and schedule the next solve ([`plan`]). The stages borrow the step's buffers from one
//! [`workspace::Workspace`] allocated at construction.
mod estimation;
mod plan;
mod problem;
mod solvers;
mod workspace;

pub use plan::PlanView;

use crate::actuation::Actuation;
use crate::config::{ControllerConfig, FeedbackMode, Feedforward, InputSpace, Schedule};
use crate::feedback::PlanFeedback;
use crate::prediction::Prediction;
use crate::qp::SolveStatus;
use crate::report::{Fallback, FallbackKind, StepReport, TriggerReason};
use crate::targets::ModelTargets;
use crate::trigger::{TriggerState, decide_trigger};
use crate::{InputSet, MpcError};
use estimation::Estimation;
use koopman::KoopmanModel;
use nalgebra::{Vector2, Vector3};
use plan::Plan;
use sim::{Input, ReferencePoint, State};
use solvers::{HorizonSolvers, Problem, SAME_NOMINAL};
use std::time::Instant;
use workspace::Workspace;

/// The input applied last, which the next step's cost, rate limit and input map start from.
#[derive(Debug, Clone, Copy)]
struct LastInput {
    /// The robot input (model units with the cost in model units).
    u: Option<Vector2<f64>>,
    /// The model input.
    w: Option<Vector2<f64>>,
    /// The steering angle.
    delta: f64,
}

/// The QP's rate limit `|w_i − w_{i−1}| ≤ Δ` (model units) from the actuators' rate limits
/// `rate · Ts`: the speed's as it is; a yaw rate `ω = v tan δ / ℓ` changes by at most
/// `(tan δmax Δv + v_max Δδ / cos² δmax) / ℓ` per step. None without rate limits.
pub fn actuator_rate_limit(
    act: &Actuation,
    limits: &sim::InputLimits,
    map: koopman::InputMap,
) -> Option<[f64; 2]> {
    let [dv, dd] = act.max_step();
    if !(dv.is_finite() && dd.is_finite()) {
        return None;
    }
    Some(match map.wheelbase() {
        None => [dv, dd],
        Some(l) => {
            let (t, c) = (limits.delta_max.tan(), limits.delta_max.cos());
            [dv, (t * dv + limits.v_max * dd / (c * c)) / l]
        }
    })
}

/// When and how the next solve runs.
#[derive(Debug, Clone, Copy)]
struct NextSolve {
    /// The trigger time `k_{j+1}` (eq. 34).
    at: usize,
    /// Its horizon (eqs. 38–39).
    horizon: usize,
    /// The last solve failed: solve again.
    retry: bool,
    /// The terminal constraint was binding at the last solve: solve the full problem first.
    terminal_binding: bool,
}

impl NextSolve {
    fn initial(horizon: usize) -> Self {
        Self {
            at: 0,
            horizon,
            retry: false,
            terminal_binding: false,
        }
    }
}

/// What one step measured, handed to its stages.
#[derive(Debug, Clone, Copy)]
struct Sample<'a> {
    /// The step index.
    k: usize,
    /// The measured state.
    x: &'a State,
    /// The reference window from `k`.
    reference: &'a [ReferencePoint],
    /// The measured state is finite.
    finite: bool,
    /// The observer's `d̂(k)`, if any.
    d_hat: Option<Vector3<f64>>,
    /// The plan's index of step `k`, if the plan has an input for it.
    plan_index: Option<usize>,
}

/// Periodic MPC or APST-MPC on a lifted model, with an optional ESO (module docs).
pub struct Controller {
    config: ControllerConfig,
    model: KoopmanModel,
    set: InputSet,
    prediction: Prediction,
    solvers: HorizonSolvers,
    targets: Option<ModelTargets>,
    feedback: PlanFeedback,
    /// The pose filter, the observer and its compensator.
    estimation: Estimation,
    plan: Plan,
    last: LastInput,
    next: NextSolve,
    ws: Workspace,
    /// The actuation model, when configured and not ideal.
    actuation: Option<Actuation>,
    /// With it, the actuators' `a_{k+d}` that this step's problem starts from.
    start_actuators: Input,
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("schedule", &self.config.schedule)
            .field("horizon", &self.next.horizon)
            .field("next_trigger", &self.next.at)
            .finish()
    }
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
        let mut config = config;
        let actuation = config
            .actuation
            .filter(|a| !a.is_ideal())
            .map(|a| Actuation::new(&a, config.ts, config.limits));
        if let (Some(act), None) = (&actuation, config.rate_limit) {
            config.rate_limit = actuator_rate_limit(act, &config.limits, model.input_map);
        }
        let estimation = Estimation::new(&config, &model)?;
        Ok(Self {
            set: InputSet::new(&config.limits, model.input_map),
            prediction: Prediction::new(&model, n0),
            solvers: HorizonSolvers::new(n0),
            targets: (config.feedforward == Feedforward::Model).then(|| ModelTargets::new(&model)),
            feedback: PlanFeedback::new(&model, n0),
            estimation,
            plan: Plan::empty(n0),
            last: LastInput {
                u: None,
                w: None,
                delta: 0.0,
            },
            next: NextSolve::initial(n0),
            ws: Workspace::new(&model, n0),
            actuation,
            start_actuators: Input::zeros(),
            config,
            model,
        })
    }

    /// The configuration (with an actuation model that has rate limits and no `rate_limit`
    /// of its own, the QP's rate limit from the actuators' rates: [`actuator_rate_limit`]).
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
        self.next.horizon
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
        self.last = LastInput {
            u: None,
            w: None,
            delta: 0.0,
        };
        self.next = NextSolve::initial(self.config.horizon);
        self.estimation.reset();
        if let Some(a) = &mut self.actuation {
            a.reset();
        }
    }

    /// The delay `d` (steps) of the actuation model; 0 without one.
    pub fn delay_steps(&self) -> usize {
        self.actuation.as_ref().map_or(0, |a| a.delay_steps())
    }

    /// The robot reported its actuators `a_k = [v, δ]` (wheel and steering encoders) at this
    /// step, before [`Controller::step`]: with an actuation model they replace its estimate;
    /// without one they are not needed.
    pub fn observe_actuators(&mut self, a: &Input) {
        if let Some(act) = &mut self.actuation {
            act.measure(a);
        }
    }

    /// One control step at sample `k` from the measured state `x` and the reference window
    /// `reference[i] = (x_r, u_r)(k + i)`, `i = 0 … N0 + d` (`TrackingController::window_len`;
    /// shorter windows hold the last point, with zero input). See the module docs.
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
        // the pose filter's estimate (the measured pose itself when it is off)
        let filtered = self.estimation.correct(x);
        let measured = &filtered;
        let predicted = self.predict_actuation(measured, finite);
        let x = &predicted;
        let reference = &reference[self.delay_steps().min(reference.len() - 1)..];
        let s = Sample {
            k,
            x,
            reference,
            finite,
            d_hat: self.observe(measured, x, finite),
            plan_index: self.plan.index(k),
        };
        let trigger = decide_trigger(&TriggerState {
            has_plan: self.plan.valid,
            schedule: self.config.schedule,
            retry: self.next.retry,
            due: k >= self.next.at,
            finite,
            plan_left: s.plan_index.is_some(),
            leaves_tube: self.leaves_tube(x, s.plan_index),
        });
        let mut report = StepReport::new(k, trigger, self.plan.n, self.plan.interval);
        report.disturbance = s.d_hat.map(|d| [d[0], d[1], d[2]]);
        let w_nominal = if trigger == TriggerReason::None {
            s.plan_index.map(|i| self.plan_input(i, x, finite))
        } else {
            self.solve_or_fall_back(&s, &mut report)
        };
        let w_applied = self.apply_input(w_nominal, s.d_hat, finite, &mut report);
        let w_acting = self.send(w_applied, &mut report);
        self.update_observer(measured, finite, &w_acting);
        Ok(report)
    }

    /// With an actuation model: the state `x_{k+d}` that the commands in flight lead to from
    /// the measured `x` (the model's one-step map, relifted each step), and the inputs the
    /// problem starts from set to the actuators' `a_{k+d}`. Without one (or a non-finite `x`),
    /// `x` itself.
    fn predict_actuation(&mut self, x: &State, finite: bool) -> State {
        let Some(act) = self.actuation.as_ref().filter(|_| finite) else {
            return *x;
        };
        let (model, set, ws) = (&self.model, &self.set, &mut self.ws);
        let (xd, a) = act.predict(x, |x, a| {
            model.lift_into(x, &mut ws.lift, &mut ws.z_base);
            model.step_into(&ws.z_base, &set.to_model(a), &mut ws.z_next);
            ws.y_next.gemv(1.0, &model.c, &ws.z_next, 0.0);
            ws.y_next
        });
        let w = set.to_model(&a);
        self.start_actuators = a;
        self.last = LastInput {
            u: Some(match self.config.weights.input_space {
                InputSpace::Robot => a,
                InputSpace::Model => w,
            }),
            w: Some(w),
            delta: a[1],
        };
        xd
    }

    /// Algorithm 2's first step: `d̂(k)` in the world frame (a body-frame estimate turned to
    /// the heading of `x`, the state the problem starts from; its parts kept for the
    /// prediction and the targets) and the lifted state `z₀ = φ(x)`; with an actuation model
    /// also `φ(measured)` for the observer. The observer starts at the first finite
    /// measured state.
    fn observe(&mut self, measured: &State, x: &State, finite: bool) -> Option<Vector3<f64>> {
        let d_hat = self.estimation.observe(measured, x[2], finite);
        if finite {
            self.model.lift_into(x, &mut self.ws.lift, &mut self.ws.z0);
            if self.actuation.is_some() {
                let ws = &mut self.ws;
                self.model
                    .lift_into(measured, &mut ws.lift, &mut ws.z_measured);
            }
        }
        d_hat
    }

    /// A triggered step: solve at the scheduled horizon (eqs. 37–39 update the schedule), or,
    /// when the solve fails, fall back to the rest of the previous plan, then to a safe stop
    /// (`None`). Returns the model input of the plan in use.
    fn solve_or_fall_back(
        &mut self,
        s: &Sample<'_>,
        report: &mut StepReport,
    ) -> Option<Vector2<f64>> {
        let n = match self.config.schedule {
            Schedule::Periodic => self.config.horizon,
            Schedule::SelfTriggered => self.next.horizon,
        };
        let started = Instant::now();
        let status = if s.finite && s.d_hat.is_none_or(|d| d.iter().all(|v| v.is_finite())) {
            self.solve(s, n, report)
        } else {
            SolveStatus::NonFiniteData
        };
        report.solve_time = started.elapsed().as_secs_f64();
        report.solver_status = status;
        if status.is_usable() {
            report.solved = true;
            report.horizon = self.plan.n;
            report.interval = self.plan.interval;
            self.next.retry = false;
            return Some(self.plan.w[0]);
        }
        self.next.retry = true;
        let (kind, w) = match s.plan_index {
            Some(i) => (
                FallbackKind::PreviousPlan,
                Some(self.plan_input(i, s.x, s.finite)),
            ),
            None => (FallbackKind::SafeStop, None),
        };
        report.fallback = Some(Fallback {
            kind,
            cause: status,
        });
        w
    }

    /// Solves at horizon `n`, in stages: relinearize the problem along its nominal inputs
    /// (twice when the previous plan is stale and `relinearize` is on: along the targets,
    /// then along the first solution unless it is within [`SAME_NOMINAL`] of them), screen
    /// the terminal constraint, else solve the full
    /// problem; on success evaluate the plan, replace the one in use and schedule the next
    /// solve (eqs. 37–39).
    fn solve(&mut self, s: &Sample<'_>, n: usize, report: &mut StepReport) -> SolveStatus {
        let passes = if self.config.relinearize && !self.plan.is_fresh(s.k) {
            2
        } else {
            1
        };
        let mut solved = None;
        for pass in 0..passes {
            let e0 = match self.relinearize(s, n, pass > 0) {
                Ok(e0) => e0,
                Err(status) => return status,
            };
            let (problem, status) = match self.screen(n, &e0, report) {
                Some(status) => (Problem::Relaxed, status),
                None => (
                    Problem::Full,
                    self.solve_problem(n, Problem::Full, &e0, report),
                ),
            };
            if !status.is_usable() {
                return status;
            }
            solved = Some((e0, problem, status));
            if pass + 1 < passes {
                if self
                    .solvers
                    .distance_to_nominal(n, problem, &self.ws.nominal)
                    <= SAME_NOMINAL
                {
                    break;
                }
                self.follow_solution(n, problem);
            }
        }
        let (e0, problem, status) = solved.expect("at least one pass");
        self.evaluate_plan(s.x, n, &e0, problem, report);
        self.schedule(s.k, n, report);
        status
    }

    /// The next pass linearizes along the solution of horizon `n`'s `problem`.
    fn follow_solution(&mut self, n: usize, problem: Problem) {
        let sol = self.solvers.solution(n, problem);
        for (i, w) in self.ws.nominal[..n].iter_mut().enumerate() {
            *w = Vector2::new(sol[2 * i], sol[2 * i + 1]);
        }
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
        let last = self.last;
        let w = match w_nominal {
            Some(mut w) => {
                if let (Some(comp), Some(d), true) =
                    (&mut self.estimation.compensator, d_hat, finite)
                {
                    let ws = &mut self.ws;
                    self.model.input_matrix_at(&ws.z0, &mut ws.b_at);
                    ws.cb.gemm(1.0, &self.model.c, &ws.b_at, 0.0);
                    // on a degenerate C B_k the previous pseudo-inverse is kept
                    let _ = comp.update(&ws.cb);
                    if comp.compensation_into(&d, &mut ws.u_d).is_ok()
                        && ws.u_d.iter().all(|v| v.is_finite())
                    {
                        report.compensation = [ws.u_d[0], ws.u_d[1]];
                        w -= Vector2::new(ws.u_d[0], ws.u_d[1]);
                    }
                }
                if let (Some(rate), Some(prev)) = (self.config.rate_limit, last.w) {
                    for j in 0..2 {
                        w[j] = w[j].clamp(prev[j] - rate[j], prev[j] + rate[j]);
                    }
                }
                self.set.clamp(&w)
            }
            None => self.set.to_model(&Input::new(0.0, last.delta)),
        };
        let u = self
            .set
            .to_physical(&w, last.delta, self.config.speed_epsilon);
        let w_applied = self.set.to_model(&u);
        report.u = [u[0], u[1]];
        report.w = [w_applied[0], w_applied[1]];
        self.last = LastInput {
            u: Some(match self.config.weights.input_space {
                InputSpace::Robot => u,
                InputSpace::Model => w_applied,
            }),
            w: Some(w_applied),
            delta: u[1],
        };
        w_applied
    }

    /// With an actuation model, the command sent: the inverse filter of the planned actuator
    /// value `w` (model units; a safe stop is sent as it is), joining the commands in flight;
    /// the report's `u` is the command, its `w` the planned actuators' model input. Returns
    /// the model input of the actuators that drive the plant over this step. Without one, `w`.
    fn send(&mut self, w: Vector2<f64>, report: &mut StepReport) -> Vector2<f64> {
        let Some(act) = &mut self.actuation else {
            return w;
        };
        let planned = Input::new(report.u[0], report.u[1]);
        let stop = report
            .fallback
            .is_some_and(|f| f.kind == FallbackKind::SafeStop);
        let u = if stop {
            planned
        } else {
            act.command(&self.start_actuators, &planned)
        };
        let acting = act.acting(&u);
        act.sent(&u);
        report.u = [u[0], u[1]];
        self.set.to_model(&acting)
    }

    /// The observer's update (eqs. 21–23) with `y_n(k) = C(A φ(y(k)) + B(z_k) w(k))` for the
    /// input that drives the plant over the step (with an actuation model, the actuators'
    /// `a_{k+1}`, and `z_k = φ` of the measured state; with the pose filter, `y(k)` is its
    /// estimate), then the pose filter's prediction for the next sample.
    fn update_observer(&mut self, x: &State, finite: bool, w_applied: &Vector2<f64>) {
        if !(finite && self.estimation.needs_prediction()) {
            return;
        }
        let ws = &mut self.ws;
        let z = if self.actuation.is_some() {
            &ws.z_measured
        } else {
            &ws.z0
        };
        self.model.step_into(z, w_applied, &mut ws.z_next);
        ws.y_next.gemv(1.0, &self.model.c, &ws.z_next, 0.0);
        self.estimation.update(x, &ws.y_next);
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
        self.model.lift_into(x, &mut self.ws.lift, &mut self.ws.z0);
        let reference = &reference[self.delay_steps().min(reference.len() - 1)..];
        let s = Sample {
            k: self.plan.start,
            x,
            reference,
            finite: true,
            d_hat: None,
            plan_index: None,
        };
        let n0 = self.config.horizon;
        let lo = match self.config.schedule {
            Schedule::Periodic => n0,
            Schedule::SelfTriggered => self.config.adaptive_horizon.min,
        };
        let mut created = 0;
        for n in lo..=n0 {
            for problem in Problem::BOTH {
                if problem == Problem::Relaxed && !self.screens_terminal() {
                    continue;
                }
                if self.solvers.get(n, problem).is_some_and(|s| s.is_created()) {
                    continue;
                }
                if let Ok(e0) = self.relinearize(&s, n, false) {
                    self.fill(n, problem, &e0);
                    let solver = self
                        .solvers
                        .get_or_create(n, problem, &self.config, &self.set);
                    if solver.setup().is_ok() {
                        // one throw-away solve: Clarabel allocates its timers at a solver's
                        // first solve
                        let _ = solver.solve();
                        created += 1;
                    }
                }
            }
        }
        Ok(created)
    }
}
