//! The controller's configuration: one TOML table per concern, each with a default and a
//! `validate` that names the bad field and the allowed range.
//!
//! The same [`ControllerConfig`] describes the periodic MPC baseline (a solve every step at a
//! fixed horizon), APST-MPC (self-triggered, adaptive horizon, paper §4.2) and either with the
//! ESO (paper §3, docs/design.md#observer). Presets: [`ControllerConfig::mpc`],
//! [`ControllerConfig::apst`], [`ControllerConfig::eso_apst`] and [`ControllerConfig::paper`].
use crate::MpcError;
pub use crate::actuation::ActuationConfig;
use crate::error::{check_positive, check_range};
use serde::{Deserialize, Serialize};
use sim::InputLimits;

/// Where the input weights `τ2` apply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InputSpace {
    /// The robot's input `u = [v, δ]`, whatever the model's input map (eq. 32 as written;
    /// default): [`crate::input_cost`].
    Robot,
    /// The model's input `w` (`[v, v tan δ / ℓ]` with the input map): the first build's
    /// reading, which weighs the yaw rate and so the steering about 6× more at 1.2 m/s.
    Model,
}

/// Weights of the cost, eq. 32 (diagonals).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Weights {
    /// `τ1` on the tracking error `[x_e, y_e, θ_e]` of stages `0 … N−1`.
    pub tracking: [f64; 3],
    /// `τ2` on the input error `u − u_r` (robot units `[v, δ]`; with `input_space = "model"`
    /// on `w − w_r`).
    pub input: [f64; 2],
    /// `τ3` on the terminal error `y_e(N)`.
    pub terminal: [f64; 3],
    /// Beyond the paper: `τ2'` on the input's rate `u_i − u_{i−1}` (`u_{−1}` the input applied
    /// last), in the same units as `τ2`; `[0, 0]` is the paper's cost.
    pub input_rate: [f64; 2],
    /// Robot or model units for `τ2` and `τ2'`.
    pub input_space: InputSpace,
}

impl Weights {
    /// The paper's §5.2: `τ1 = diag(0.6, 0.6, 1)`, `τ2 = diag(0.5, 0.5)` on `u − u_r`,
    /// `τ3 = 0.6 I`, no rate term.
    pub fn paper() -> Self {
        Self {
            tracking: [0.6, 0.6, 1.0],
            input: [0.5, 0.5],
            terminal: [0.6, 0.6, 0.6],
            input_rate: [0.0, 0.0],
            input_space: InputSpace::Robot,
        }
    }

    /// Ours (the default): position weights of 10 (with a prediction that holds over the
    /// horizon the heavier weight lowers every settled error, the input no less smooth, and the
    /// physics NMPC at the same weights falls behind on every reference; docs/results.md,
    /// "Tracking"),
    /// a heading weight of 0.1 (the steady heading is the model's, and a
    /// sideways disturbance is rejected by a heading offset), a small level weight and a rate
    /// weight on the robot's input (docs/results.md, "Tracking").
    pub fn tracking() -> Self {
        Self {
            tracking: [10.0, 10.0, 0.1],
            input: [0.05, 0.01],
            terminal: [10.0, 10.0, 0.1],
            input_rate: [0.5, 0.5],
            input_space: InputSpace::Robot,
        }
    }
}

impl Weights {
    /// Checks every weight, naming the bad one (`weights.…`) and its range.
    pub fn validate(&self) -> Result<(), MpcError> {
        for (i, w) in self.tracking.iter().enumerate() {
            check_range(&format!("weights.tracking[{i}]"), *w, 0.0, 1e6)?;
        }
        for (i, w) in self.input.iter().enumerate() {
            // strictly positive: keeps the QP's Hessian positive definite
            check_positive(&format!("weights.input[{i}]"), *w, 1e6)?;
        }
        for (i, w) in self.terminal.iter().enumerate() {
            check_range(&format!("weights.terminal[{i}]"), *w, 0.0, 1e6)?;
        }
        for (i, w) in self.input_rate.iter().enumerate() {
            check_range(&format!("weights.input_rate[{i}]"), *w, 0.0, 1e6)?;
        }
        Ok(())
    }
}

/// Checks the input box; an error names the field once (`limits.v_max`).
pub(crate) fn validate_limits(limits: &InputLimits) -> Result<(), MpcError> {
    limits.validate().map_err(|e| match e {
        sim::SimError::InvalidConfig {
            field,
            value,
            allowed,
        } => MpcError::InvalidConfig {
            field,
            value,
            allowed,
        },
        other => MpcError::invalid("limits", other, "v_max ∈ (0, 10], delta_max ∈ (0, 1.5]"),
    })
}

impl Default for Weights {
    /// [`Weights::tracking`].
    fn default() -> Self {
        Self::tracking()
    }
}

/// Where the reference's feed-forward and steady heading come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Feedforward {
    /// The reference's own `u_r` and `θ_r`, from the nominal bicycle (docs/design.md#references;
    /// the paper's).
    Nominal,
    /// From the prediction model: per step, the input that moves the model along the
    /// reference's chord with its heading change, and the heading that this motion implies
    /// (the model's crab angle): [`crate::targets`] (default).
    Model,
}

/// How the plan is applied between triggers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FeedbackMode {
    /// The plan's inputs open loop (the paper's).
    Off,
    /// `w = w*(k|k_j) − K_k (y(k) − y*(k|k_j))` with time-varying LQR gains from a Riccati
    /// recursion along the plan: [`crate::feedback`].
    Lqr,
}

/// Feedback between triggers (beyond the paper, which applies the plan open loop).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Feedback {
    /// Off or LQR.
    pub mode: FeedbackMode,
    /// The LQR's weights on the deviation from the plan are the cost's `τ1`, `τ3` times this
    /// factor (its input weights are `τ2 + τ2'`): a deviation from the optimal plan is corrected
    /// harder than a tracking error is planned away (docs/results.md, "Feedback between
    /// triggers").
    pub tracking_scale: f64,
}

impl Default for Feedback {
    fn default() -> Self {
        Self {
            mode: FeedbackMode::Lqr,
            // 300 before the bilinear model's expansion along the plan was exact to first
            // order; 1000 now lowers the error on every reference at the same solve count
            // (docs/results.md, "Tracking")
            tracking_scale: 1000.0,
        }
    }
}

impl Feedback {
    /// Open loop between triggers (the paper's).
    pub fn off() -> Self {
        Self {
            mode: FeedbackMode::Off,
            ..Self::default()
        }
    }
}

/// How the terminal set `Ω = {‖P^{1/2} y_e(N)‖ ≤ Γ}` (eq. 40) enters the problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TerminalMode {
    /// `‖P^{1/2} y_e(N)‖ ≤ Γ + s`, `s ≥ 0`, with `slack_penalty · s` in the cost: always
    /// feasible (default).
    Soft,
    /// `‖P^{1/2} y_e(N)‖ ≤ Γ`: the paper's; infeasible when `Ω` is out of reach.
    Hard,
    /// No terminal constraint (`Ω` still decides `N̂` of eq. 39).
    Off,
}

/// The terminal set `Ω` and its constraint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerminalConfig {
    /// Soft, hard or off.
    pub mode: TerminalMode,
    /// Radius `Γ` (in the `P`-norm: m for positions, rad for the heading).
    pub radius: f64,
    /// Diagonal of `P`.
    pub weight: [f64; 3],
    /// Linear cost per unit of slack `s` (soft mode).
    pub slack_penalty: f64,
    /// Screening of the terminal constraint (soft or hard mode): solve first without it and
    /// keep that plan when it already ends in `Ω` — the optimum of a relaxation that is
    /// feasible for the constrained problem is its optimum (with `s = 0` in the soft mode).
    /// Otherwise, and while the constraint was binding at the last solve, the full problem is
    /// solved. The same plans up to the solver's tolerance, in fewer interior-point
    /// iterations while the robot tracks (docs/benchmarks.md).
    pub screening: bool,
}

impl Default for TerminalConfig {
    fn default() -> Self {
        Self {
            mode: TerminalMode::Soft,
            radius: 0.1,
            // the heading as in τ1: a terminal heading that the model's crab angle cannot reach
            // at a curvature jump (the square's corners) otherwise asks for a sprint
            weight: [1.0, 1.0, 0.1],
            slack_penalty: 10.0,
            screening: true,
        }
    }
}

/// How the lifted model becomes the linear prediction of eq. 31.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BilinearPrediction {
    /// In the lifted space (eq. 31): a bilinear model `z⁺ = A z + B w + Σᵢ wᵢ Nᵢ z` expanded
    /// along the nominal trajectory `z̄` of the previous plan, `Ā_i = A + Σ w̄ N`,
    /// `B_i = B + [N₁ z̄_i, N₂ z̄_i]` (docs/design.md#bilinear); a linear model's `A`, `B`.
    AlongPlan,
    /// In the lifted space with `B(z₀)` at the measured state for every stage (a bilinear
    /// model; a linear model as [`BilinearPrediction::AlongPlan`]).
    Frozen,
    /// The one-step map lifted again at every stage, `ȳ_{i+1} = C(A φ(ȳ_i) + B(φ(ȳ_i)) w̄_i)`,
    /// expanded along the plan in the robot's coordinates ([`crate::relifted`]): the model as
    /// it was fitted, for every structure (ours; the default).
    Relifted,
}

/// When problems are solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Schedule {
    /// A solve every step at the fixed horizon `N0`: the baseline "MPC".
    Periodic,
    /// The self-trigger of eq. 37 with the adaptive horizon of eqs. 38–39: APST-MPC.
    SelfTriggered,
}

/// The self-trigger (eq. 37) and its safeguards (docs/design.md#trigger).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TriggerConfig {
    /// `ε = 1 − 1/η`, the tolerated performance loss, in `[0, 1)`; 0 solves every step.
    pub epsilon: f64,
    /// Normalization `G_ref` of the stage cost: the next interval is the largest `I` with
    /// `I ≤ ε Σ_{i<I} G_i / G_ref`. The rule compares a count with a cost, so it is scale
    /// dependent; `G_ref = 1` is the paper's raw rule.
    pub g_ref: f64,
    /// Smallest interval (steps).
    pub min_interval: usize,
    /// Largest interval (steps); the horizon bounds it too.
    pub max_interval: usize,
    /// Early trigger when the measured position leaves the plan's prediction by more than
    /// this (m); 0 disables it.
    pub tube: f64,
}

/// The stage-cost scale of a 2 cm position error under `τ1 = 0.6`: `0.6 · (0.02 m)²` (the
/// first build's `G_ref`, with a centimetre-level steady offset).
pub const STAGE_COST_2CM: f64 = 0.6 * 0.02 * 0.02;

/// The stage-cost scale of a 0.1 mm position error under `τ1 = 0.6`: `0.6 · (0.1 mm)²` (one of
/// the report's sweep). The rule of eq. 37 shortens the interval as the predicted
/// cost falls: at `0.6 · (0.5 mm)²` the circle, tracked to 0.3 mm, was solved at 164 of 400
/// steps, and at this one, tracked to 0.17 mm, at 74 (docs/results.md, "Tracking").
pub const STAGE_COST_TENTH_MM: f64 = 0.6 * 0.1e-3 * 0.1e-3;

/// The stage-cost scale of a 20 µm position error under `τ1 = 0.6`: `0.6 · (0.02 mm)²`, the
/// default `G_ref` since the relifted prediction ([`BilinearPrediction::Relifted`]).
pub const STAGE_COST_20_MICRONS: f64 = 0.6 * 0.02e-3 * 0.02e-3;

/// The stage-cost scale of a 0.5 mm position error, `0.6 · (0.5 mm)²` (one of the report's
/// sweep).
pub const STAGE_COST_HALF_MM: f64 = 0.6 * 0.5e-3 * 0.5e-3;

impl Default for TriggerConfig {
    fn default() -> Self {
        Self {
            epsilon: 0.6,
            g_ref: STAGE_COST_20_MICRONS,
            min_interval: 1,
            max_interval: 10,
            tube: 0.01,
        }
    }
}

/// Which horizon update follows a trigger.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HorizonRule {
    /// Eqs. 38–39, and back to `N0` when the plan does not reach `Ω` (default).
    Regrow,
    /// Eqs. 38–39 only: the horizon never grows (the paper's).
    Monotone,
}

/// The adaptive horizon (eqs. 38–39).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HorizonConfig {
    /// Regrowth or the paper's monotone rule.
    pub rule: HorizonRule,
    /// Smallest horizon `N_min`.
    pub min: usize,
}

impl Default for HorizonConfig {
    fn default() -> Self {
        Self {
            rule: HorizonRule::Regrow,
            // a plan of at least twice the longest interval: shorter ones track worse between
            // triggers, and at the square's corners 20 stages against 25 cost 15 % of the
            // settled error (docs/results.md, "Tracking")
            min: 24,
        }
    }
}

/// How the ESO's estimate `d̂` is used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObserverMode {
    /// No observer.
    Off,
    /// `u = u_n − (C B_k)† d̂` (eqs. 29, 41), in model-input space.
    Compensation,
    /// `d̂` enters the prediction: every predicted step gets the disturbance (ours).
    OffsetFree,
}

/// The extended state observer: how its estimate is used, and the observer itself (the eso
/// crate's configuration: form, gains, feedback, pseudo-inverse tolerance).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverConfig {
    /// Off, input compensation or offset-free prediction.
    pub mode: ObserverMode,
    /// The observer (docs/design.md#observer).
    pub eso: eso::EsoConfig,
    /// The pose filter in front of the controller (docs/design.md, "The pose filter"): on
    /// the channels whose `eso.measurement_noise` is non-zero the controller plans, checks
    /// its tube and runs the observer from the filtered pose.
    pub filter: eso::PoseFilterConfig,
}

impl Default for ObserverConfig {
    /// Offset-free prediction with the position disturbance in both frames (ours): a push
    /// fixed in the world and a mismatch that turns with the robot, split by the two-frame
    /// filter (`eso::two_frame`). On a turn it leaves below 1 mm of steady error despite model
    /// mismatch and under 2 mm under a constant push, where the robot's frame alone leaves
    /// 5–7 mm and the world frame 3 mm of a large mismatch
    /// (docs/design.md, "Frame and use").
    fn default() -> Self {
        Self {
            mode: ObserverMode::OffsetFree,
            eso: eso::EsoConfig {
                frame: eso::DisturbanceFrame::Both,
                ..eso::EsoConfig::default()
            },
            filter: eso::PoseFilterConfig::default(),
        }
    }
}

impl ObserverConfig {
    /// No observer.
    pub fn off() -> Self {
        Self {
            mode: ObserverMode::Off,
            eso: eso::EsoConfig::default(),
            filter: eso::PoseFilterConfig::default(),
        }
    }
}

/// Clarabel's limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverConfig {
    /// Iteration cap.
    pub max_iter: u32,
    /// Time limit per solve (s).
    pub time_limit: f64,
    /// Absolute and relative duality-gap and feasibility tolerance (Clarabel's default 1e-8).
    pub tolerance: f64,
    /// Clarabel's Ruiz equilibration of the problem data (Clarabel's default: on). The scaling
    /// is computed once, from the first instance of each horizon, and kept by the in-place
    /// updates, so it fits later instances only roughly; and it makes the run depend (in the
    /// last bits) on the state at which the solvers were set up ([`crate::Controller::prepare`],
    /// a reset keeps them). Off, a run does not depend on it.
    pub equilibrate: bool,
    /// Iterative refinement of the KKT solves (Clarabel's default: on).
    pub iterative_refinement: bool,
    /// Before Clarabel, try the QP's unconstrained minimizer `w = −P⁻¹ q` (one Cholesky
    /// factorization of the dense `2N × 2N` Hessian): where it satisfies every constraint
    /// (`b − A w` in the cones) it is the exact solution of the convex problem, and Clarabel
    /// is not run ([`crate::qp::HorizonSolver::solve`]). Where it violates a row, the cone, or
    /// both, an active-set method on the same factor holds the binding input and rate rows as
    /// equalities and takes the cone's exact step on what they leave free (a scalar multiplier
    /// found by bisection over a 3 × 3 eigendecomposition). Its result is taken only where it
    /// satisfies every constraint and every multiplier is nonnegative: the exact optimum;
    /// otherwise Clarabel solves.
    pub unconstrained_first: bool,
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            max_iter: 100,
            time_limit: 0.05,
            // measured (docs/benchmarks.md, "apst_mpc"): against Clarabel's defaults (1e-8,
            // equilibration and refinement on), 7.5 → 5.4 interior-point iterations per N = 25
            // solve; the 108 closed loops of `kmpc experiment paper` keep their solve counts,
            // no fallbacks, position RMSE within 0.5 mm on the default model (5 mm on the
            // paper's input-linear one). The plan is clamped to 𝕌 after the solve, so a
            // feasibility error of this size never reaches the robot.
            tolerance: 1e-4,
            equilibrate: false,
            iterative_refinement: false,
            unconstrained_first: true,
        }
    }
}

impl SolverConfig {
    /// Checks the limits, naming the bad field (`solver.…`) and its range.
    pub fn validate(&self) -> Result<(), MpcError> {
        if !(1..=100_000).contains(&self.max_iter) {
            return Err(MpcError::invalid(
                "solver.max_iter",
                self.max_iter,
                "1 ..= 100000",
            ));
        }
        check_positive("solver.time_limit", self.time_limit, 3600.0)?;
        check_range("solver.tolerance", self.tolerance, 1e-14, 1e-2)
    }
}

/// The whole controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Sample time `Ts` (s); the model's `dt` must equal it.
    pub ts: f64,
    /// Initial (and, periodic, fixed) horizon `N0`.
    pub horizon: usize,
    /// Cost weights (eq. 32).
    pub weights: Weights,
    /// Physical input box `|v| ≤ v_max`, `|δ| ≤ δmax`. With the input map the speed must be
    /// forward (`0 ≤ v`) and the steering limit becomes `|ω| ≤ v tan δmax / ℓ`.
    pub limits: InputLimits,
    /// Optional rate limits `|w(k+1) − w(k)| ≤ rate_limit` per step, model-input units.
    pub rate_limit: Option<[f64; 2]>,
    /// Terminal set and constraint.
    pub terminal: TerminalConfig,
    /// Linearization of a bilinear model.
    pub prediction: BilinearPrediction,
    /// Periodic or self-triggered.
    pub schedule: Schedule,
    /// Self-trigger parameters (self-triggered schedule only).
    pub trigger: TriggerConfig,
    /// Adaptive horizon (self-triggered schedule only).
    pub adaptive_horizon: HorizonConfig,
    /// Disturbance observer.
    pub observer: ObserverConfig,
    /// Solver limits.
    pub solver: SolverConfig,
    /// Below this speed (m/s) the steering is not observable from the input map's
    /// `w = [v, ω]`: the previous steering is held.
    pub speed_epsilon: f64,
    /// Where the feed-forward and the steady heading come from.
    pub feedforward: Feedforward,
    /// Feedback between triggers.
    pub feedback: Feedback,
    /// A second linearization pass when the previous plan is older than one step (or there
    /// is none): the time-varying model of a bilinear model is built along the targets, the
    /// problem solved, then built again along that solution and solved again (one step of
    /// sequential quadratic programming). A plan that ran open loop for ten steps is a poor
    /// nominal (docs/results.md, "Tracking").
    pub relinearize: bool,
    /// The robot's command delay, actuator lag and rate limits, when the controller models
    /// them (`[controller.actuation]`, docs/design.md#actuation): the problem is then solved
    /// from the state the commands in flight lead to, its inputs are the actuators' values
    /// (rate-limited), and the command sent is the inverse filter of the first. None (the
    /// default): commands act at once and in full.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actuation: Option<ActuationConfig>,
}

impl Default for ControllerConfig {
    /// Ours: the periodic MPC at the paper's `Ts = 0.05 s`, `N0 = 25`, with the cost in the robot's
    /// units and a rate term, the model's targets, the offset-free observer in both frames
    /// and feedback between triggers (docs/design.md).
    fn default() -> Self {
        Self {
            ts: 0.05,
            horizon: 25,
            weights: Weights::default(),
            limits: InputLimits::default(),
            rate_limit: None,
            terminal: TerminalConfig::default(),
            prediction: BilinearPrediction::Relifted,
            schedule: Schedule::Periodic,
            trigger: TriggerConfig::default(),
            adaptive_horizon: HorizonConfig::default(),
            observer: ObserverConfig::default(),
            solver: SolverConfig::default(),
            speed_epsilon: 1e-3,
            feedforward: Feedforward::Model,
            feedback: Feedback::default(),
            relinearize: true,
            actuation: None,
        }
    }
}

impl ControllerConfig {
    /// Periodic MPC (ours): a solve every step at `N0 = 25` ([`ControllerConfig::default`]).
    pub fn mpc() -> Self {
        Self::default()
    }

    /// APST-MPC at the given `ε`, with our safeguards (docs/design.md#trigger).
    pub fn apst(epsilon: f64) -> Self {
        Self {
            schedule: Schedule::SelfTriggered,
            trigger: TriggerConfig {
                epsilon,
                ..TriggerConfig::default()
            },
            ..Self::default()
        }
    }

    /// The periodic MPC without the observer: the paper's baseline "MPC" of its −46 % claim.
    pub fn mpc_without_observer() -> Self {
        Self {
            observer: ObserverConfig::off(),
            ..Self::default()
        }
    }

    /// APST-MPC without the observer.
    pub fn apst_without_observer(epsilon: f64) -> Self {
        Self {
            observer: ObserverConfig::off(),
            ..Self::apst(epsilon)
        }
    }

    /// ESO-APST-MPC at the given `ε` in the paper's form: the observer with input compensation
    /// (eq. 41, in the world frame) and a maximum interval of 5. Our default APST-MPC carries
    /// the observer already, with offset-free prediction instead ([`ControllerConfig::apst`]).
    pub fn eso_apst(epsilon: f64) -> Self {
        let mut c = Self::apst(epsilon);
        c.observer = ObserverConfig {
            mode: ObserverMode::Compensation,
            eso: eso::EsoConfig::default(),
            filter: eso::PoseFilterConfig::default(),
        };
        c.trigger.max_interval = 5;
        c
    }

    /// The paper's reading of APST-MPC: the raw rule (`G_ref = 1`), intervals up to the
    /// horizon, no tube, the monotone horizon down to 1, a hard terminal set and the paper's
    /// observer form (when an observer is switched on). From the paper's start (1 m off the
    /// reference) the hard set with `Γ = 0.1` is out of reach and every solve is infeasible (the
    /// controller then stays in its safe stop): combine it with `terminal.mode = Soft` to run
    /// the paper's rules (docs/results.md, "Closed loop").
    pub fn paper(epsilon: f64) -> Self {
        let mut c = Self::apst(epsilon);
        c.trigger.g_ref = 1.0;
        c.trigger.max_interval = c.horizon;
        c.trigger.tube = 0.0;
        c.adaptive_horizon = HorizonConfig {
            rule: HorizonRule::Monotone,
            min: 1,
        };
        c.terminal.mode = TerminalMode::Hard;
        c.terminal.weight = [1.0; 3];
        c.observer = ObserverConfig::off();
        c.observer.eso = eso::EsoConfig::paper();
        c.weights = Weights::paper();
        c.feedforward = Feedforward::Nominal;
        c.feedback = Feedback::off();
        c.relinearize = false;
        c.prediction = BilinearPrediction::AlongPlan;
        c
    }

    /// Checks every field, naming the first bad one and its allowed range.
    pub fn validate(&self) -> Result<(), MpcError> {
        check_positive("ts", self.ts, 10.0)?;
        if !(1..=500).contains(&self.horizon) {
            return Err(MpcError::invalid("horizon", self.horizon, "1 ..= 500"));
        }
        self.weights.validate()?;
        validate_limits(&self.limits)?;
        if let Some(r) = self.rate_limit {
            for (i, v) in r.iter().enumerate() {
                check_positive(&format!("rate_limit[{i}]"), *v, 1e3)?;
            }
        }
        if let Some(a) = &self.actuation {
            a.validate()?;
        }
        check_positive("terminal.radius", self.terminal.radius, 1e3)?;
        for (i, w) in self.terminal.weight.iter().enumerate() {
            check_positive(&format!("terminal.weight[{i}]"), *w, 1e6)?;
        }
        check_positive("terminal.slack_penalty", self.terminal.slack_penalty, 1e9)?;
        let t = &self.trigger;
        if !(t.epsilon.is_finite() && (0.0..1.0).contains(&t.epsilon)) {
            return Err(MpcError::invalid("trigger.epsilon", t.epsilon, "[0, 1)"));
        }
        check_positive("trigger.g_ref", t.g_ref, 1e9)?;
        if t.min_interval < 1 || t.min_interval > self.horizon {
            return Err(MpcError::invalid(
                "trigger.min_interval",
                t.min_interval,
                format!("1 ..= horizon ({})", self.horizon),
            ));
        }
        if t.max_interval < t.min_interval || t.max_interval > 10_000 {
            return Err(MpcError::invalid(
                "trigger.max_interval",
                t.max_interval,
                format!("trigger.min_interval ({}) ..= 10000", t.min_interval),
            ));
        }
        check_range("trigger.tube", t.tube, 0.0, 1e3)?;
        let h = &self.adaptive_horizon;
        if h.min < 1 || h.min > self.horizon {
            return Err(MpcError::invalid(
                "adaptive_horizon.min",
                h.min,
                format!("1 ..= horizon ({})", self.horizon),
            ));
        }
        self.observer
            .eso
            .validate()
            .map_err(|e| MpcError::from(e).in_table("observer.eso"))?;
        self.observer
            .filter
            .validate()
            .map_err(|e| MpcError::from(e).in_table("observer"))?;
        self.solver.validate()?;
        check_positive("speed_epsilon", self.speed_epsilon, 1.0)?;
        check_positive("feedback.tracking_scale", self.feedback.tracking_scale, 1e6)?;
        Ok(())
    }

    /// True for the self-triggered schedule.
    pub fn is_self_triggered(&self) -> bool {
        self.schedule == Schedule::SelfTriggered
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_presets_are_valid() {
        for c in [
            ControllerConfig::default(),
            ControllerConfig::mpc(),
            ControllerConfig::apst(0.3),
            ControllerConfig::eso_apst(0.9),
            ControllerConfig::paper(0.6),
        ] {
            c.validate().unwrap();
        }
    }

    #[test]
    fn bad_values_name_the_field() {
        type Edit = Box<dyn Fn(&mut ControllerConfig)>;
        let cases: Vec<(Edit, &str)> = vec![
            (Box::new(|c| c.ts = 0.0), "`ts`"),
            (Box::new(|c| c.horizon = 0), "`horizon`"),
            (Box::new(|c| c.weights.input[1] = 0.0), "weights.input[1]"),
            (
                Box::new(|c| c.weights.tracking[2] = f64::NAN),
                "weights.tracking[2]",
            ),
            (Box::new(|c| c.trigger.epsilon = 1.0), "trigger.epsilon"),
            (
                Box::new(|c| c.trigger.max_interval = 0),
                "trigger.min_interval",
            ),
            (
                Box::new(|c| c.adaptive_horizon.min = 26),
                "adaptive_horizon.min",
            ),
            (
                Box::new(|c| c.observer.eso = eso::EsoConfig::bandwidth(1.0)),
                "observer.eso",
            ),
            (
                Box::new(|c| c.rate_limit = Some([0.1, -1.0])),
                "rate_limit[1]",
            ),
            (
                Box::new(|c| {
                    c.actuation = Some(ActuationConfig {
                        tau: [0.2, 11.0],
                        ..ActuationConfig::default()
                    })
                }),
                "actuation.tau[1]",
            ),
            (Box::new(|c| c.terminal.radius = -1.0), "terminal.radius"),
            (Box::new(|c| c.solver.time_limit = 0.0), "solver.time_limit"),
        ];
        for (edit, field) in cases {
            let mut c = ControllerConfig::default();
            edit(&mut c);
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(field), "{e} should name {field}");
        }
    }

    #[test]
    fn a_nested_field_is_named_once_with_its_full_path() {
        let mut c = ControllerConfig::default();
        c.limits.v_max = -1.0;
        let e = c.validate().unwrap_err();
        assert_eq!(
            e.to_string(),
            "invalid `limits.v_max` = -1: allowed (0, 10]"
        );
        assert_eq!(
            e.in_table("controller").to_string(),
            "invalid `controller.limits.v_max` = -1: allowed (0, 10]"
        );
        let mut c = ControllerConfig::default();
        c.observer.eso.gains = eso::GainDesign::Bandwidth {
            omega: [0.5, 1.5, 0.5],
        };
        let e = c.validate().unwrap_err().in_table("controller").to_string();
        assert_eq!(
            e,
            "invalid `controller.observer.eso.gains.omega[1]` = 1.5: allowed (0, 1) (pole radius per sample)"
        );
    }

    #[test]
    fn toml_round_trip_and_unknown_fields() {
        let c = ControllerConfig::eso_apst(0.3);
        let text = toml::to_string(&c).unwrap();
        let back: ControllerConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, c);
        let partial: ControllerConfig =
            toml::from_str("schedule = \"self-triggered\"\n[trigger]\nepsilon = 0.9\n").unwrap();
        assert_eq!(partial.trigger.epsilon, 0.9);
        assert_eq!(partial.horizon, 25);
        assert!(toml::from_str::<ControllerConfig>("[trigger]\nepsilonn = 0.9\n").is_err());
    }

    #[test]
    fn the_actuation_table() {
        assert_eq!(ControllerConfig::default().actuation, None);
        let c: ControllerConfig =
            toml::from_str("[actuation]\ndelay_steps = 1\ntau = [0.2, 0.1]\nrate = [2.0, 2.0]\n")
                .unwrap();
        let a = c.actuation.unwrap();
        assert_eq!(
            (a.delay_steps, a.tau, a.rate),
            (1, [0.2, 0.1], Some([2.0, 2.0]))
        );
        let back: ControllerConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        // the missing fields take the ideal actuators' values; an unknown one is refused
        let c: ControllerConfig = toml::from_str("[actuation]\ndelay_steps = 2\n").unwrap();
        assert_eq!(c.actuation.unwrap().tau, [0.0; 2]);
        assert!(toml::from_str::<ControllerConfig>("[actuation]\ndelay = 1\n").is_err());
        let c = ControllerConfig {
            actuation: Some(ActuationConfig {
                delay_steps: 9,
                ..ActuationConfig::default()
            }),
            ..ControllerConfig::default()
        };
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("actuation.delay_steps") && e.contains("0 ..= 5"),
            "{e}"
        );
    }
}
