//! A physics NMPC baseline: the same cost, horizon, sample time and input box as the
//! learned-model [`crate::Controller`], on the kinematic bicycle itself (docs/design.md#plant,
//! docs/design.md#yardsticks), solved by sequential quadratic programming (SQP) with single
//! shooting over the condensed QP of [`crate::qp`].
//!
//! # Model
//!
//! The prediction model is the plant's own discretization: `x_{i+1} = Φ(x_i, u_i)`, one
//! zero-order-hold sample `Ts` of the bicycle `ẋ = f(x, u)` integrated with classic RK4 on
//! `substeps` equal sub-steps, with the parameters `ℓ, ℓr, K` of [`NmpcConfig::params`] (the
//! nominal bicycle by default; the simulated robot's true parameters as an oracle). With the
//! same parameters and sub-steps it is bit for bit [`sim::plant::integrate`].
//!
//! # Sensitivities
//!
//! `A_i = ∂x_{i+1}/∂x_i` and `B_i = ∂x_{i+1}/∂u_i` are exact derivatives of the RK4 map (no
//! finite differences): with the continuous Jacobians `F = ∂f/∂x`, `G = ∂f/∂u`
//! ([`koopman::linearize::jacobians`], understeer included) at each stage point of a sub-step
//! `x⁺ = x + h/6 (k₁ + 2k₂ + 2k₃ + k₄)`,
//!
//! ```text
//! k₁ = f(x),            ∂k₁/∂x = F₁,                    ∂k₁/∂u = G₁
//! k₂ = f(x + h/2 k₁),   ∂k₂/∂x = F₂ (I + h/2 ∂k₁/∂x),   ∂k₂/∂u = F₂ h/2 ∂k₁/∂u + G₂
//! k₃ = f(x + h/2 k₂),   ∂k₃/∂x = F₃ (I + h/2 ∂k₂/∂x),   ∂k₃/∂u = F₃ h/2 ∂k₂/∂u + G₃
//! k₄ = f(x + h k₃),     ∂k₄/∂x = F₄ (I + h ∂k₃/∂x),     ∂k₄/∂u = F₄ h ∂k₃/∂u + G₄
//! ∂x⁺/∂x = I + h/6 Σ c_j ∂k_j/∂x,   ∂x⁺/∂u = h/6 Σ c_j ∂k_j/∂u,   c = (1, 2, 2, 1)
//! ```
//!
//! and over the sub-steps (the input held) `A ← A_s A`, `B ← A_s B + B_s`.
//!
//! # One SQP iteration (Gauss–Newton)
//!
//! From the measured state `x₀` the nominal inputs `ū` (warm start: the previous plan shifted
//! by one step with its last input repeated; at the first step, or when no plan is left, the
//! reference's inputs) are rolled out to `x̄_1 … x̄_N` with their sensitivities. To first
//! order `x_{i+1} ≈ x̄_{i+1} + Σ_{j≤i} M_{ij} (u_j − ū_j)` with the condensed blocks
//!
//! ```text
//! M_{ij} = A_i A_{i−1} … A_{j+1} B_j   (j ≤ i),   M_{ij} = 0   (j > i),
//! ```
//!
//! so the stacked outputs are `Y ≈ free + M U` with `free = X̄ − M Ū` and `U` the absolute
//! inputs: exactly the form [`QpData::fill_condensed`] takes, with identity input maps
//! ([`StageMap::identity`]) since the QP's variables are the robot's inputs `u = [v, δ]`.
//! The cost is eq. 32 in the robot's units (tracking `τ1`, terminal `τ3`, level `τ2` on
//! `u − u_r`, rate `τ2'`), the constraints the input box; no terminal constraint. As the
//! controller's, the QP is solved directly where it can be
//! ([`SolverConfig::unconstrained_first`], on by default: the unconstrained minimizer, else the
//! active-set method for the binding box rows, each taken only at the exact optimum) and by
//! Clarabel otherwise. The QP's solution (clamped to the box) is the next `ū`; the iteration
//! stops after [`NmpcConfig::iterations`] QPs or once the largest input change is below
//! [`NmpcConfig::step_tolerance`]. One iteration is the real-time iteration.
//!
//! The reference is read as by the [`crate::Controller`]: `reference[i]` is the point `k + i`,
//! stage `i`'s output reference is point `i + 1` and its input reference point `i`; points
//! past the window hold the last one with zero input; the reference heading is shifted by
//! whole turns next to the robot's ([`heading_shift`]).
//!
//! A failed QP (any status but solved or almost solved, non-finite data) ends the iteration:
//! when an earlier iteration of the step solved, its plan is used; otherwise the step falls
//! back to the previous plan shifted by one step, then, with no plan left, to a stop (`v = 0`,
//! the steering held), reported in the [`StepReport`] as the controller does. Nothing is
//! allocated per step (all buffers are made by [`Nmpc::new`], the solver by
//! [`Nmpc::prepare`] or at the first step), and a run is deterministic apart from the timing
//! fields.
use crate::actuation::{Actuation, ActuationConfig};
use crate::closed_loop::TrackingController;
use crate::config::{SolverConfig, TerminalMode, Weights};
use crate::error::{check_positive, check_range};
use crate::input_cost::{InputCost, StageMap, stage_input_costs};
use crate::qp::{HorizonSolver, QpData, QpShape, SolveStatus, solver_settings};
use crate::report::{Fallback, FallbackKind, StepReport, TriggerReason};
use crate::{InputSet, MpcError};
use koopman::InputMap;
use koopman::linearize::jacobians;
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x2, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use sim::angle::heading_shift;
use sim::{BicycleParams, Input, InputLimits, ReferencePoint, State};
use std::time::Instant;

/// The configuration of the physics NMPC (TOML; unknown keys are errors).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NmpcConfig {
    /// Sample time `Ts` (s).
    pub ts: f64,
    /// Horizon `N` (fixed; a solve every step).
    pub horizon: usize,
    /// Cost weights of eq. 32, in the robot's units (the learned controller's by default).
    pub weights: Weights,
    /// Input box `|v| ≤ v_max`, `|δ| ≤ δmax`.
    pub limits: InputLimits,
    /// The bicycle the NMPC believes: [`BicycleParams::nominal`] by default.
    pub params: BicycleParams,
    /// RK4 sub-steps per sample of the prediction model (the plant's 4 by default).
    pub substeps: usize,
    /// Most SQP iterations (QPs) per step; 1 is the real-time iteration.
    pub iterations: usize,
    /// The SQP iteration stops once no input of the plan changed by more than this (m/s, rad).
    pub step_tolerance: f64,
    /// Clarabel's limits.
    pub solver: SolverConfig,
    /// Simulation only: the prediction adds the plant's true disturbance on `[Ẋ, Ẏ, θ̇]` at
    /// the current step, held over the horizon (its jumps are not known in advance), as the
    /// closed-loop runner reports it ([`TrackingController::observe_true_disturbance`]): the
    /// yardstick of disturbance rejection.
    pub oracle_disturbance: bool,
    /// The robot's command delay, actuator lags and rate limits, when the NMPC models them
    /// (the same [`crate::actuation`] model as the learned controller's): it solves from the
    /// state the commands in flight lead to, against the reference shifted by the delay, and
    /// sends the inverse filter of its first input. None by default.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actuation: Option<ActuationConfig>,
}

impl Default for NmpcConfig {
    /// `Ts = 0.05 s`, `N = 25`, the learned controller's weights ([`Weights::default`]), the
    /// default box, the nominal bicycle with 4 RK4 sub-steps, up to 3 SQP iterations stopping
    /// below a 1e-3 input change.
    fn default() -> Self {
        Self {
            ts: 0.05,
            horizon: 25,
            weights: Weights::default(),
            limits: InputLimits::default(),
            params: BicycleParams::nominal(),
            substeps: 4,
            iterations: 3,
            step_tolerance: 1e-3,
            solver: SolverConfig::default(),
            oracle_disturbance: false,
            actuation: None,
        }
    }
}

impl NmpcConfig {
    /// The default with the bicycle `params` (e.g. [`BicycleParams::plant`], an oracle that only
    /// a simulation has).
    pub fn with_params(params: BicycleParams) -> Self {
        Self {
            params,
            ..Self::default()
        }
    }

    /// Checks every field, naming the first bad one and its allowed range.
    pub fn validate(&self) -> Result<(), MpcError> {
        check_positive("ts", self.ts, 10.0)?;
        if !(1..=500).contains(&self.horizon) {
            return Err(MpcError::invalid("horizon", self.horizon, "1 ..= 500"));
        }
        self.weights.validate()?;
        crate::config::validate_limits(&self.limits)?;
        self.params.validate("params").map_err(|e| {
            MpcError::invalid(
                "params",
                e,
                "wheelbase ∈ (0, 10], rear_axle_distance ∈ [0, wheelbase], \
                 understeer_gain ∈ [0, 10]",
            )
        })?;
        if !(1..=1000).contains(&self.substeps) {
            return Err(MpcError::invalid("substeps", self.substeps, "1 ..= 1000"));
        }
        if !(1..=100).contains(&self.iterations) {
            return Err(MpcError::invalid(
                "iterations",
                self.iterations,
                "1 ..= 100",
            ));
        }
        check_range("step_tolerance", self.step_tolerance, 0.0, 10.0)?;
        if let Some(a) = &self.actuation {
            a.validate()?;
        }
        self.solver.validate()
    }
}

/// One sample `Φ(x, u)` of the prediction model: `substeps` RK4 steps of the bicycle over
/// `dt`, the input and the additive disturbance `d` on `[Ẋ, Ẏ, θ̇]` held (bit for bit
/// [`sim::plant::integrate`]).
pub fn model_step(
    params: &BicycleParams,
    x: &State,
    u: &Input,
    d: &State,
    dt: f64,
    substeps: usize,
) -> State {
    sim::plant::integrate(params, x, u, d, dt, substeps)
}

/// [`model_step`] with its exact sensitivities `(Φ(x, u), ∂Φ/∂x, ∂Φ/∂u)`: the chain rule
/// through every RK4 stage and sub-step (module docs).
pub fn model_step_with_sensitivities(
    params: &BicycleParams,
    x: &State,
    u: &Input,
    d: &State,
    dt: f64,
    substeps: usize,
) -> (State, Matrix3<f64>, Matrix3x2<f64>) {
    let h = dt / substeps as f64;
    let eye = Matrix3::identity();
    let mut state = *x;
    let mut a = eye;
    let mut b = Matrix3x2::zeros();
    for _ in 0..substeps {
        let x0 = state;
        let j1 = jacobians(params, &x0, u);
        let k1 = j1.f0 + d;
        let (k1x, k1u) = (j1.fx, j1.fu);
        let j2 = jacobians(params, &(x0 + k1 * (0.5 * h)), u);
        let k2 = j2.f0 + d;
        let k2x = j2.fx * (eye + k1x * (0.5 * h));
        let k2u = j2.fx * k1u * (0.5 * h) + j2.fu;
        let j3 = jacobians(params, &(x0 + k2 * (0.5 * h)), u);
        let k3 = j3.f0 + d;
        let k3x = j3.fx * (eye + k2x * (0.5 * h));
        let k3u = j3.fx * k2u * (0.5 * h) + j3.fu;
        let j4 = jacobians(params, &(x0 + k3 * h), u);
        let k4 = j4.f0 + d;
        let k4x = j4.fx * (eye + k3x * h);
        let k4u = j4.fx * k3u * h + j4.fu;
        // the same expression as sim::plant::rk4_step
        state = x0 + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        let sa = eye + (k1x + k2x * 2.0 + k3x * 2.0 + k4x) * (h / 6.0);
        let sb = (k1u + k2u * 2.0 + k3u * 2.0 + k4u) * (h / 6.0);
        a = sa * a;
        b = sa * b + sb;
    }
    (state, a, b)
}

/// The physics NMPC (module docs).
pub struct Nmpc {
    config: NmpcConfig,
    set: InputSet,
    solver: HorizonSolver,
    input_cost: InputCost,
    maps: Vec<StageMap>,
    /// Nominal trajectory `x̄_0 … x̄_N` (`x̄_0` measured).
    x_bar: Vec<State>,
    /// `A_i`, `B_i` of the rollout.
    a: Vec<Matrix3<f64>>,
    b: Vec<Matrix3x2<f64>>,
    /// Condensed `M` (`3N × 2N`) and `free = X̄ − M Ū` (`3N`).
    m: DMatrix<f64>,
    free: DVector<f64>,
    /// `[y_r(1); …; y_r(N)]`, heading shifted.
    y_ref: Vec<f64>,
    /// `u_r(k + i)`, `i < N`.
    u_ref: Vec<Vector2<f64>>,
    /// The SQP iterate `ū`.
    u_bar: Vec<Vector2<f64>>,
    stage_costs: Vec<f64>,
    /// The plan of the last successful step, from step `plan_start`.
    plan: Vec<Vector2<f64>>,
    plan_states: Vec<State>,
    plan_valid: bool,
    plan_start: usize,
    last_u: Option<Vector2<f64>>,
    last_delta: f64,
    /// The plant's disturbance told by the runner (oracle mode), else zero.
    known_disturbance: State,
    /// The actuation model, when configured and not ideal.
    actuation: Option<Actuation>,
}

impl std::fmt::Debug for Nmpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Nmpc")
            .field("horizon", &self.config.horizon)
            .field("iterations", &self.config.iterations)
            .field("params", &self.config.params)
            .field("plan_valid", &self.plan_valid)
            .finish()
    }
}

impl Nmpc {
    /// Builds the controller and all its buffers; refuses an invalid configuration.
    pub fn new(config: NmpcConfig) -> Result<Self, MpcError> {
        config.validate()?;
        let n = config.horizon;
        let set = InputSet::new(&config.limits, InputMap::Identity);
        let shape = QpShape {
            n,
            rate_limit: None,
            terminal: TerminalMode::Off,
        };
        let solver = HorizonSolver::new(
            QpData::new(shape, &set, 1.0, 1.0),
            solver_settings(&config.solver),
        )
        .with_unconstrained_first(config.solver.unconstrained_first);
        Ok(Self {
            set,
            solver,
            input_cost: InputCost::new(n),
            maps: vec![StageMap::identity(); n],
            x_bar: vec![State::zeros(); n + 1],
            a: vec![Matrix3::zeros(); n],
            b: vec![Matrix3x2::zeros(); n],
            m: DMatrix::zeros(3 * n, 2 * n),
            free: DVector::zeros(3 * n),
            y_ref: vec![0.0; 3 * n],
            u_ref: vec![Vector2::zeros(); n],
            u_bar: vec![Vector2::zeros(); n],
            stage_costs: vec![0.0; n],
            plan: vec![Vector2::zeros(); n],
            plan_states: vec![State::zeros(); n + 1],
            plan_valid: false,
            plan_start: 0,
            last_u: None,
            last_delta: 0.0,
            known_disturbance: State::zeros(),
            actuation: config
                .actuation
                .filter(|a| !a.is_ideal())
                .map(|a| Actuation::new(&a, config.ts, config.limits)),
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &NmpcConfig {
        &self.config
    }

    /// The plan of the last successful step `u*(k_j + i | k_j)`, `i < N` (empty before one).
    pub fn plan(&self) -> &[Vector2<f64>] {
        if self.plan_valid { &self.plan } else { &[] }
    }

    /// The model's states along that plan, `x*(k_j + i | k_j)`, `i ≤ N` (`[0]` measured).
    pub fn plan_states(&self) -> &[State] {
        if self.plan_valid {
            &self.plan_states
        } else {
            &[]
        }
    }

    /// Forgets the plan and the last input (the solver stays set up).
    pub fn reset(&mut self) {
        self.plan_valid = false;
        self.plan_start = 0;
        self.last_u = None;
        self.last_delta = 0.0;
        if let Some(a) = &mut self.actuation {
            a.reset();
        }
    }

    /// The delay `d` (steps) of the actuation model; 0 without one.
    pub fn delay_steps(&self) -> usize {
        self.actuation.as_ref().map_or(0, |a| a.delay_steps())
    }

    /// With an actuation model: the state `x_{k+d}` the commands in flight lead to from `x`
    /// (the bicycle's own steps), the last input set to the actuators' `a_{k+d}`, and that
    /// value. Without one, `x`.
    fn predict_actuation(&mut self, x: &State) -> (State, Option<Input>) {
        let Some(act) = self
            .actuation
            .as_ref()
            .filter(|_| x.iter().all(|v| v.is_finite()))
        else {
            return (*x, None);
        };
        let c = &self.config;
        let d = self.known_disturbance;
        let (xd, a) = act.predict(x, |x, a| model_step(&c.params, x, a, &d, c.ts, c.substeps));
        self.last_u = Some(a);
        self.last_delta = a[1];
        (xd, Some(a))
    }

    /// Sets up Clarabel's solver from the problem at `x` and the reference window and solves it
    /// once (not timed), so that nothing is set up or allocated inside the loop; the plan is not
    /// touched. Optional (else the first step does it). Returns how many solvers were created
    /// (0 or 1).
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
        if self.solver.is_created() {
            return Ok(0);
        }
        let Ok(e0) = self.references(x, reference) else {
            return Ok(0);
        };
        for i in 0..self.config.horizon {
            self.u_bar[i] = self.set.clamp(&self.u_ref[i]);
        }
        if !self.linearize(x) {
            return Ok(0);
        }
        self.fill(&e0);
        if self.solver.setup().is_err() {
            return Ok(0);
        }
        // Clarabel allocates its timers at a solver's first solve
        let _ = self.solver.solve();
        Ok(1)
    }

    /// One control step at sample `k` from the measured state `x` and the reference window
    /// `reference[i] = (x_r, u_r)(k + i)`, `i = 0 … N` (module docs). A failed solve is
    /// reported in the [`StepReport`], not as an error.
    pub fn step(
        &mut self,
        k: usize,
        x: &State,
        reference: &[ReferencePoint],
    ) -> Result<StepReport, MpcError> {
        if reference.is_empty() {
            return Err(MpcError::EmptyReference);
        }
        let n = self.config.horizon;
        let finite = x.iter().all(|v| v.is_finite());
        let (predicted, start_actuators) = self.predict_actuation(x);
        let x = &predicted;
        let reference = &reference[self.delay_steps().min(reference.len() - 1)..];
        let plan_index = if self.plan_valid {
            k.checked_sub(self.plan_start).filter(|i| *i < n)
        } else {
            None
        };
        let trigger = if self.plan_valid {
            TriggerReason::Periodic
        } else {
            TriggerReason::Initial
        };
        let horizon = if self.plan_valid { n } else { 0 };
        let mut report = StepReport::new(k, trigger, horizon, 1);
        let started = Instant::now();
        let status = if finite {
            self.solve(x, reference, plan_index, &mut report)
        } else {
            SolveStatus::NonFiniteData
        };
        report.solve_time = started.elapsed().as_secs_f64();
        report.solver_status = status;
        let chosen = if status.is_usable() {
            report.solved = true;
            report.horizon = n;
            self.plan_valid = true;
            self.plan_start = k;
            Some(self.plan[0])
        } else {
            match plan_index {
                Some(i) => {
                    report.fallback = Some(Fallback {
                        kind: FallbackKind::PreviousPlan,
                        cause: status,
                    });
                    Some(self.plan[i])
                }
                None => {
                    report.fallback = Some(Fallback {
                        kind: FallbackKind::SafeStop,
                        cause: status,
                    });
                    None
                }
            }
        };
        let u = match chosen {
            Some(u) => self.set.clamp(&u),
            None => self.set.clamp(&Vector2::new(0.0, self.last_delta)),
        };
        let command = match (&mut self.actuation, start_actuators, chosen) {
            (Some(act), Some(a), Some(_)) => act.command(&a, &u),
            _ => u,
        };
        if let Some(act) = &mut self.actuation {
            act.sent(&command);
        }
        report.u = [command[0], command[1]];
        report.w = report.u;
        self.last_u = Some(u);
        self.last_delta = u[1];
        Ok(report)
    }

    /// Reads the reference window into `y_ref` (heading shifted next to `x`'s) and `u_ref`;
    /// returns the current error `e0 = x − x_r(k)`.
    fn references(
        &mut self,
        x: &State,
        reference: &[ReferencePoint],
    ) -> Result<Vector3<f64>, SolveStatus> {
        let n = self.config.horizon;
        let at = |i: usize| sim::window_point(reference, i);
        let r0 = at(0);
        let shift = heading_shift(x[2], r0.state[2]);
        let e0 = x - Vector3::new(r0.state[0], r0.state[1], r0.state[2] + shift);
        for i in 0..n {
            let r = at(i + 1);
            self.y_ref[3 * i] = r.state[0];
            self.y_ref[3 * i + 1] = r.state[1];
            self.y_ref[3 * i + 2] = r.state[2] + shift;
            self.u_ref[i] = at(i).input;
        }
        let finite = self.y_ref.iter().all(|v| v.is_finite())
            && self.u_ref.iter().all(|u| u.iter().all(|v| v.is_finite()))
            && e0.iter().all(|v| v.is_finite());
        if finite {
            Ok(e0)
        } else {
            Err(SolveStatus::NonFiniteData)
        }
    }

    /// Rolls `ū` out from `x` into `x̄` (with `A_i`, `B_i` when `sensitivities`); false when
    /// the trajectory is not finite.
    fn rollout(&mut self, x: &State, sensitivities: bool) -> bool {
        let c = &self.config;
        self.x_bar[0] = *x;
        for i in 0..c.horizon {
            if sensitivities {
                let (next, a, b) = model_step_with_sensitivities(
                    &c.params,
                    &self.x_bar[i],
                    &self.u_bar[i],
                    &self.known_disturbance,
                    c.ts,
                    c.substeps,
                );
                self.x_bar[i + 1] = next;
                self.a[i] = a;
                self.b[i] = b;
            } else {
                self.x_bar[i + 1] = model_step(
                    &c.params,
                    &self.x_bar[i],
                    &self.u_bar[i],
                    &self.known_disturbance,
                    c.ts,
                    c.substeps,
                );
            }
        }
        self.x_bar.iter().all(|s| s.iter().all(|v| v.is_finite()))
    }

    /// Rollout with sensitivities, then `M` (`M_ij = A_i … A_{j+1} B_j`) and
    /// `free = X̄ − M Ū`; false when not finite.
    fn linearize(&mut self, x: &State) -> bool {
        if !self.rollout(x, true) {
            return false;
        }
        let n = self.config.horizon;
        // column block j: B_j on the diagonal, then A_i times the block above
        for j in 0..n {
            for i in 0..j {
                for r in 0..3 {
                    for c in 0..2 {
                        self.m[(3 * i + r, 2 * j + c)] = 0.0;
                    }
                }
            }
            let mut blk = self.b[j];
            for i in j..n {
                if i > j {
                    blk = self.a[i] * blk;
                }
                for r in 0..3 {
                    for c in 0..2 {
                        self.m[(3 * i + r, 2 * j + c)] = blk[(r, c)];
                    }
                }
            }
        }
        for i in 0..n {
            for r in 0..3 {
                let mut v = self.x_bar[i + 1][r];
                for j in 0..=i {
                    for c in 0..2 {
                        v -= self.m[(3 * i + r, 2 * j + c)] * self.u_bar[j][c];
                    }
                }
                self.free[3 * i + r] = v;
            }
        }
        self.free.iter().all(|v| v.is_finite()) && self.m.iter().all(|v| v.is_finite())
    }

    /// Fills the QP from the last [`Nmpc::linearize`] and [`Nmpc::references`].
    fn fill(&mut self, e0: &Vector3<f64>) {
        let c = &self.config;
        let n = c.horizon;
        self.input_cost.build(
            n,
            &self.maps,
            &self.u_ref,
            &c.weights.input,
            &c.weights.input_rate,
            self.last_u.as_ref(),
        );
        self.solver.data.fill_condensed(
            self.m.as_view(),
            self.free.as_view(),
            &self.y_ref,
            &self.input_cost,
            e0,
            self.last_u.as_ref(),
            &c.weights,
            &[1.0; 3],
        );
    }

    /// The SQP iterations of one step; on success the plan, its states and the cost.
    fn solve(
        &mut self,
        x: &State,
        reference: &[ReferencePoint],
        plan_index: Option<usize>,
        report: &mut StepReport,
    ) -> SolveStatus {
        let n = self.config.horizon;
        let e0 = match self.references(x, reference) {
            Ok(e0) => e0,
            Err(s) => return s,
        };
        // warm start: the previous plan shifted (its last input repeated), else u_r
        for i in 0..n {
            self.u_bar[i] = match plan_index {
                Some(s) => self.plan[(s + i).min(n - 1)],
                None => self.set.clamp(&self.u_ref[i]),
            };
        }
        let mut solved = None;
        let mut failure = SolveStatus::NonFiniteData;
        for _ in 0..self.config.iterations {
            if !self.linearize(x) {
                failure = SolveStatus::NonFiniteData;
                break;
            }
            self.fill(&e0);
            let info = self.solver.solve();
            report.qp_solves += 1;
            report.iterations += info.iterations;
            report.solver_time += info.solver_time;
            if !info.status.is_usable() {
                failure = info.status;
                break;
            }
            let sol = self.solver.solution();
            let mut change: f64 = 0.0;
            for i in 0..n {
                let u = self.set.clamp(&Vector2::new(sol[2 * i], sol[2 * i + 1]));
                change = change.max((u - self.u_bar[i]).amax());
                self.u_bar[i] = u;
            }
            solved = Some(info.status);
            if change <= self.config.step_tolerance {
                break;
            }
        }
        let Some(status) = solved else {
            return failure;
        };
        // the plan, its states through the model, and its cost (eq. 32, exactly)
        if !self.rollout(x, false) {
            return SolveStatus::NonFiniteSolution;
        }
        self.plan.copy_from_slice(&self.u_bar);
        self.plan_states.copy_from_slice(&self.x_bar);
        let w = &self.config.weights;
        stage_input_costs(
            &self.plan,
            &self.u_ref,
            &w.input,
            &w.input_rate,
            self.last_u.as_ref(),
            &mut self.stage_costs,
        );
        let mut cost = 0.0;
        for i in 0..=n {
            let e = if i == 0 {
                e0
            } else {
                let j = 3 * (i - 1);
                self.x_bar[i] - Vector3::new(self.y_ref[j], self.y_ref[j + 1], self.y_ref[j + 2])
            };
            let tau = if i == n { &w.terminal } else { &w.tracking };
            cost += (0..3).map(|r| tau[r] * e[r] * e[r]).sum::<f64>();
            if i < n {
                cost += self.stage_costs[i];
            }
        }
        report.cost = Some(cost);
        status
    }
}

impl TrackingController for Nmpc {
    fn ts(&self) -> f64 {
        self.config.ts
    }

    fn window_len(&self) -> usize {
        self.config.horizon + 1 + self.delay_steps()
    }

    fn prepare(&mut self, x: &State, reference: &[ReferencePoint]) -> Result<usize, MpcError> {
        Nmpc::prepare(self, x, reference)
    }

    fn step(
        &mut self,
        k: usize,
        x: &State,
        reference: &[ReferencePoint],
    ) -> Result<StepReport, MpcError> {
        Nmpc::step(self, k, x, reference)
    }

    fn observe_true_disturbance(&mut self, d: &State) {
        if self.config.oracle_disturbance && d.iter().all(|v| v.is_finite()) {
            self.known_disturbance = *d;
        }
    }

    fn observe_actuators(&mut self, a: &Input) {
        if let Some(act) = &mut self.actuation {
            act.measure(a);
        }
    }
}

#[cfg(test)]
#[path = "nmpc_tests.rs"]
mod tests;
