//! A closed-loop run in one process: the simulated plant of crates/sim, a reference, the
//! controller and a disturbance, giving per-step records and the metrics of the paper's
//! Tables 4 and 5. Pure: no files, no wall time except the measured solve times.
//!
//! Tracking errors are in the **world frame**, as the paper's `x_e`, `y_e` (Figs. 18–20: errors
//! "in the X-axis and Y-axis directions"): `x_e = X − X_r`, `y_e = Y − Y_r`; the heading error
//! is wrapped to `(−π, π]`. The cross-track error (in the reference's frame) is recorded too.
use crate::{Controller, MpcError, StepReport};
use serde::{Deserialize, Serialize};
use sim::{Plant, ReferencePoint, ReferenceTrajectory, State, wrap_angle};

/// What to run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Number of control steps.
    pub steps: usize,
    /// The robot's initial state (the paper starts at the origin, away from the reference).
    pub initial_state: [f64; 3],
    /// Metrics marked "settled" ignore `t < settle_time` (s): the initial transient.
    pub settle_time: f64,
}

impl Default for RunConfig {
    /// 20 s at 0.05 s from the origin, settled after 5 s.
    fn default() -> Self {
        Self {
            steps: 400,
            initial_state: [0.0; 3],
            settle_time: 5.0,
        }
    }
}

/// One step of a closed-loop run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Time `t = k Ts` (s).
    pub t: f64,
    /// The measured state at `t`.
    pub state: [f64; 3],
    /// The reference state at `t`.
    pub reference: [f64; 3],
    /// `[x_e, y_e, θ_e]`, world frame, heading wrapped.
    pub error: [f64; 3],
    /// Cross-track error (left of the reference positive, m).
    pub cross_track: f64,
    /// The plant's true state disturbance on `[Ẋ, Ẏ, θ̇]` at `t` (per second).
    pub true_disturbance: [f64; 3],
    /// What the controller did.
    pub report: StepReport,
}

/// Summary metrics of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Control steps.
    pub steps: usize,
    /// `max |x_e|` over the whole run (m).
    pub max_abs_xe: f64,
    /// `max |y_e|` over the whole run (m).
    pub max_abs_ye: f64,
    /// `max |x_e|` for `t ≥ settle_time` (m).
    pub max_abs_xe_settled: f64,
    /// `max |y_e|` for `t ≥ settle_time` (m).
    pub max_abs_ye_settled: f64,
    /// Position RMSE `sqrt(mean(x_e² + y_e²))` over the whole run (m).
    pub rmse_position: f64,
    /// Position RMSE for `t ≥ settle_time` (m).
    pub rmse_position_settled: f64,
    /// Largest position error `sqrt(x_e² + y_e²)` for `t ≥ settle_time` (m).
    pub max_position_error_settled: f64,
    /// Solves whose plans were used.
    pub solves: usize,
    /// Solve attempts (including failed ones).
    pub solve_attempts: usize,
    /// Steps whose input came from a fallback.
    pub fallbacks: usize,
    /// Total optimization time (s).
    pub total_solve_time: f64,
    /// Median optimization time per solve (s).
    pub p50_solve_time: f64,
    /// 99th percentile optimization time per solve (s).
    pub p99_solve_time: f64,
    /// Largest optimization time (s).
    pub max_solve_time: f64,
    /// Mean horizon over the solves.
    pub mean_horizon: f64,
    /// The settle time used (s).
    pub settle_time: f64,
}

/// A run's records and metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClosedLoopRun {
    /// One record per step.
    pub records: Vec<StepRecord>,
    /// The state after the last step.
    pub final_state: [f64; 3],
    /// Summary.
    pub metrics: Metrics,
}

/// What a closed loop needs of a controller: the learned-model [`Controller`] and the physics
/// baseline [`crate::nmpc::Nmpc`].
pub trait TrackingController {
    /// Sample time `Ts` (s).
    fn ts(&self) -> f64;
    /// Points of the reference window each step reads: `reference[i] = (x_r, u_r)(k + i)`,
    /// `i = 0 … N0`.
    fn window_len(&self) -> usize;
    /// Sets up before the loop (not timed); see [`Controller::prepare`].
    fn prepare(&mut self, x: &State, reference: &[ReferencePoint]) -> Result<usize, MpcError>;
    /// One control step; see [`Controller::step`].
    fn step(
        &mut self,
        k: usize,
        x: &State,
        reference: &[ReferencePoint],
    ) -> Result<StepReport, MpcError>;

    /// Simulation only: the plant's true disturbance on `[Ẋ, Ẏ, θ̇]` at this step, told before
    /// [`TrackingController::step`]. Only an oracle baseline uses it
    /// ([`crate::nmpc::NmpcConfig::oracle_disturbance`]); the default ignores it.
    fn observe_true_disturbance(&mut self, _d: &State) {}
}

impl TrackingController for Controller {
    fn ts(&self) -> f64 {
        self.config().ts
    }

    fn window_len(&self) -> usize {
        self.config().horizon + 1
    }

    fn prepare(&mut self, x: &State, reference: &[ReferencePoint]) -> Result<usize, MpcError> {
        Controller::prepare(self, x, reference)
    }

    fn step(
        &mut self,
        k: usize,
        x: &State,
        reference: &[ReferencePoint],
    ) -> Result<StepReport, MpcError> {
        Controller::step(self, k, x, reference)
    }
}

/// Runs `config.steps` steps of `controller` on `plant` following `reference` (sampled at the
/// controller's `Ts`, like the plant), after [`TrackingController::prepare`] at the initial
/// state.
pub fn run_closed_loop<C: TrackingController + ?Sized>(
    plant: &Plant,
    reference: &ReferenceTrajectory,
    controller: &mut C,
    config: &RunConfig,
) -> Result<ClosedLoopRun, MpcError> {
    let ts = controller.ts();
    let same = |a: f64| (a - ts).abs() <= 1e-9 * ts;
    if !same(plant.dt()) {
        return Err(MpcError::invalid(
            "plant dt",
            plant.dt(),
            format!("the controller's Ts = {ts} s"),
        ));
    }
    if !same(reference.dt) {
        return Err(MpcError::invalid(
            "reference dt",
            reference.dt,
            format!("the controller's Ts = {ts} s"),
        ));
    }
    if reference.is_empty() {
        return Err(MpcError::EmptyReference);
    }
    if config.initial_state.iter().any(|v| !v.is_finite()) {
        return Err(MpcError::invalid(
            "initial_state",
            format!("{:?}", config.initial_state),
            "finite",
        ));
    }
    let window_len = controller.window_len();
    let mut window: Vec<ReferencePoint> = Vec::with_capacity(window_len);
    let mut records = Vec::with_capacity(config.steps);
    let mut x = State::from(config.initial_state);
    // every horizon's solver is set up before the loop (not timed)
    window.extend((0..window_len).map(|i| reference.at(i)));
    controller.prepare(&x, &window)?;
    for k in 0..config.steps {
        let t = k as f64 * ts;
        window.clear();
        window.extend((0..window_len).map(|i| reference.at(k + i)));
        controller.observe_true_disturbance(&plant.disturbance().state_at(t));
        let report = controller.step(k, &x, &window)?;
        let r = window[0].state;
        let (dx, dy) = (x[0] - r[0], x[1] - r[1]);
        let (s, c) = r[2].sin_cos();
        let d = plant.disturbance().state_at(t);
        records.push(StepRecord {
            t,
            state: [x[0], x[1], x[2]],
            reference: [r[0], r[1], r[2]],
            error: [dx, dy, wrap_angle(x[2] - r[2])],
            cross_track: -s * dx + c * dy,
            true_disturbance: [d[0], d[1], d[2]],
            report,
        });
        x = plant.step(&x, &report.input(), t);
    }
    let metrics = metrics(&records, config.settle_time);
    Ok(ClosedLoopRun {
        records,
        final_state: [x[0], x[1], x[2]],
        metrics,
    })
}

/// `q`-quantile (nearest rank) of sorted values; 0 for none.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// The metrics of a list of records (see [`Metrics`]).
pub fn metrics(records: &[StepRecord], settle_time: f64) -> Metrics {
    let mut m = Metrics {
        steps: records.len(),
        max_abs_xe: 0.0,
        max_abs_ye: 0.0,
        max_abs_xe_settled: 0.0,
        max_abs_ye_settled: 0.0,
        rmse_position: 0.0,
        rmse_position_settled: 0.0,
        max_position_error_settled: 0.0,
        solves: 0,
        solve_attempts: 0,
        fallbacks: 0,
        total_solve_time: 0.0,
        p50_solve_time: 0.0,
        p99_solve_time: 0.0,
        max_solve_time: 0.0,
        mean_horizon: 0.0,
        settle_time,
    };
    let (mut sq, mut sq_settled, mut n_settled) = (0.0, 0.0, 0usize);
    let mut times = Vec::new();
    let mut horizon_sum = 0usize;
    for r in records {
        let (ex, ey) = (r.error[0], r.error[1]);
        m.max_abs_xe = m.max_abs_xe.max(ex.abs());
        m.max_abs_ye = m.max_abs_ye.max(ey.abs());
        sq += ex * ex + ey * ey;
        if r.t >= settle_time - 1e-9 {
            m.max_abs_xe_settled = m.max_abs_xe_settled.max(ex.abs());
            m.max_abs_ye_settled = m.max_abs_ye_settled.max(ey.abs());
            m.max_position_error_settled =
                m.max_position_error_settled.max((ex * ex + ey * ey).sqrt());
            sq_settled += ex * ex + ey * ey;
            n_settled += 1;
        }
        let rep = &r.report;
        if rep.trigger != crate::TriggerReason::None {
            m.solve_attempts += 1;
            m.total_solve_time += rep.solve_time;
            times.push(rep.solve_time);
        }
        if rep.solved {
            m.solves += 1;
            horizon_sum += rep.horizon;
        }
        if rep.fallback.is_some() {
            m.fallbacks += 1;
        }
    }
    if !records.is_empty() {
        m.rmse_position = (sq / records.len() as f64).sqrt();
    }
    if n_settled > 0 {
        m.rmse_position_settled = (sq_settled / n_settled as f64).sqrt();
    }
    times.sort_by(f64::total_cmp);
    m.p50_solve_time = quantile(&times, 0.5);
    m.p99_solve_time = quantile(&times, 0.99);
    m.max_solve_time = times.last().copied().unwrap_or(0.0);
    if m.solves > 0 {
        m.mean_horizon = horizon_sum as f64 / m.solves as f64;
    }
    m
}
