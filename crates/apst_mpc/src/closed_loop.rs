//! A closed-loop run in one process: the simulated plant of crates/sim, a reference, the
//! controller and a disturbance, giving per-step records and the metrics of the paper's
//! Tables 4 and 5. Pure: no files, no wall time except the measured solve times.
//!
//! Tracking errors are in the **world frame**, as the paper's `x_e`, `y_e` (Figs. 18–20: errors
//! "in the X-axis and Y-axis directions"): `x_e = X − X_r`, `y_e = Y − Y_r`; the heading error
//! is wrapped to `(−π, π]`. The cross-track error (in the reference's frame) is recorded too.
//!
//! The plant is a [`sim::Robot`]: every error and metric is of the **true** pose, while the
//! controller sees the **measured** one (noisy, its heading possibly wrapped, per the plant's
//! configuration), made continuous at its input ([`sim::ContinuousHeading`]).
use crate::{Controller, ControllerConfig, MpcError, StepReport};
use serde::{Deserialize, Serialize};
use sim::{
    BicycleParams, ContinuousHeading, InputLimits, Plant, ReferenceConfig, ReferencePoint,
    ReferenceTrajectory, Robot, State, wrap_angle,
};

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
    /// The true state at `t`.
    pub state: [f64; 3],
    /// The pose the robot reported at `t` (its heading as reported: continuous or wrapped);
    /// the true state for an ideal robot.
    pub measured: [f64; 3],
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

impl StepRecord {
    /// The record of the step at `t`: the state `x` (measured = true), the reference state `r` of the
    /// same sample, the plant's true disturbance (zero where it is not known: a log) and the
    /// report. The tracking error is `x − r` in the world frame with the heading wrapped; the
    /// cross-track error is its component along the reference's left normal
    /// `(−sin θ_r, cos θ_r)`. `kmpc run`, `kmpc replay` and the Python package all build
    /// their records here.
    pub fn new(
        t: f64,
        x: [f64; 3],
        r: [f64; 3],
        true_disturbance: [f64; 3],
        report: StepReport,
    ) -> Self {
        let (dx, dy) = (x[0] - r[0], x[1] - r[1]);
        let (s, c) = r[2].sin_cos();
        Self {
            t,
            state: x,
            measured: x,
            reference: r,
            error: [dx, dy, wrap_angle(x[2] - r[2])],
            cross_track: -s * dx + c * dy,
            true_disturbance,
            report,
        }
    }
}

impl StepRecord {
    /// The same record with the pose the robot reported, `y`.
    pub fn with_measured(self, y: [f64; 3]) -> Self {
        Self {
            measured: y,
            ..self
        }
    }
}

/// The reference window that the controller reads at step `k`: `(x_r, u_r)(k + i)` for
/// `i = 0 … len − 1`, refilled in place (no allocation once `window` has `len` of capacity).
/// Past the reference's end the last point is held with zero input, moving on in time
/// ([`ReferenceTrajectory::at`]). The closed loop, the daemon's tracker and `kmpc replay
/// --verify` (through the tracker) read their windows here.
pub fn fill_window(
    window: &mut Vec<ReferencePoint>,
    reference: &ReferenceTrajectory,
    k: usize,
    len: usize,
) {
    window.clear();
    // a step index near `usize::MAX` (a plant's sequence of any value) holds the last point
    window.extend((0..len).map(|i| reference.at(k.saturating_add(i))));
}

/// The reference that the controller of `config` tracks in a run of `duration` s:
/// `(x_r, u_r)(k Ts)` for the nominal bicycle and the default input box (docs/design.md,
/// "References"), sampled `N + 1 + d` steps past the run's end so that every window of the run
/// ([`fill_window`]) lies on the reference itself. `kmpc run`, `kmpc experiment` and the daemon
/// (`[reference]` of kmpcd.toml) all sample it here, so that they track the same points.
pub fn horizon_extended_reference(
    reference: &ReferenceConfig,
    config: &ControllerConfig,
    duration: f64,
) -> Result<ReferenceTrajectory, MpcError> {
    let delay = config.actuation.map_or(0, |a| a.delay_steps);
    let extra = (config.horizon + 1 + delay) as f64 * config.ts;
    Ok(reference.build()?.sample(
        config.ts,
        duration + extra,
        &BicycleParams::nominal(),
        &InputLimits::default(),
    )?)
}

/// Summary metrics of a run. A metric with nothing to measure is `None` (`null` in JSON, `n/a`
/// in text), never a made-up 0: the tracking errors of a run with no step, the settled ones of
/// a run that ends before `settle_time`, the solve-time quantiles without a solve attempt, the
/// mean horizon without a solve. [`Metrics::warnings`] says which and why.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Control steps.
    pub steps: usize,
    /// Steps at `t ≥ settle_time`: those the settled metrics measure.
    pub settled_steps: usize,
    /// The time of the last step (s); `None` without a step.
    pub last_time: Option<f64>,
    /// `max |x_e|` over the whole run (m).
    pub max_abs_xe: Option<f64>,
    /// `max |y_e|` over the whole run (m).
    pub max_abs_ye: Option<f64>,
    /// `max |x_e|` for `t ≥ settle_time` (m).
    pub max_abs_xe_settled: Option<f64>,
    /// `max |y_e|` for `t ≥ settle_time` (m).
    pub max_abs_ye_settled: Option<f64>,
    /// Position RMSE `sqrt(mean(x_e² + y_e²))` over the whole run (m).
    pub rmse_position: Option<f64>,
    /// Position RMSE for `t ≥ settle_time` (m).
    pub rmse_position_settled: Option<f64>,
    /// Largest position error `sqrt(x_e² + y_e²)` for `t ≥ settle_time` (m).
    pub max_position_error_settled: Option<f64>,
    /// Solves whose plans were used.
    pub solves: usize,
    /// Solve attempts (including failed ones).
    pub solve_attempts: usize,
    /// Steps whose input came from a fallback.
    pub fallbacks: usize,
    /// Total solve time (s): the optimization and the feedback gains; 0 when nothing was
    /// solved (a sum of nothing).
    pub total_solve_time: f64,
    /// Total optimization time (s): [`Self::total_solve_time`] without the feedback gains
    /// ([`crate::StepReport::optimization_time`]), the time the paper's Table 4 compares.
    #[serde(default)]
    pub total_optimization_time: f64,
    /// Total time of the feedback gains along the plans (s).
    #[serde(default)]
    pub total_feedback_gain_time: f64,
    /// Median solve time per solve attempt (s).
    pub p50_solve_time: Option<f64>,
    /// 99th percentile solve time per solve attempt (s).
    pub p99_solve_time: Option<f64>,
    /// Largest solve time (s).
    pub max_solve_time: Option<f64>,
    /// Mean horizon over the solves.
    pub mean_horizon: Option<f64>,
    /// The settle time used (s).
    pub settle_time: f64,
}

impl Metrics {
    /// Why some metrics are `None`, one sentence each: no step at all, no step at or after the
    /// settle time. Empty when every tracking metric was measured.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        match self.last_time {
            None => w.push(
                "no control step was recorded: every tracking and solver metric is n/a".to_string(),
            ),
            Some(last) if self.settled_steps == 0 => w.push(format!(
                "the settle time {} s is at or past the last step (t = {} s): the settled \
                 metrics are n/a (use a shorter settle time or a longer run)",
                self.settle_time,
                (last * 1e9).round() / 1e9
            )),
            Some(_) => {}
        }
        w
    }
}

/// A metric in text: `value × scale` with `decimals` decimals and the `unit` after a space, or
/// `n/a` when it has nothing to measure. Every summary that prints [`Metrics`] formats them
/// here.
pub fn format_metric(value: Option<f64>, scale: f64, decimals: usize, unit: &str) -> String {
    match (value, unit) {
        (Some(v), "") => format!("{:.*}", decimals, v * scale),
        (Some(v), unit) => format!("{:.*} {unit}", decimals, v * scale),
        (None, _) => "n/a".to_string(),
    }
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

    /// The robot's reported actuators `a_k = [v, δ]` at this step, told before
    /// [`TrackingController::step`] ([`Controller::observe_actuators`]); the default ignores
    /// them.
    fn observe_actuators(&mut self, _a: &sim::Input) {}
}

impl TrackingController for Controller {
    fn ts(&self) -> f64 {
        self.config().ts
    }

    /// `N0 + 1 + d`: the reference shifted by the actuation model's delay `d`.
    fn window_len(&self) -> usize {
        self.config().horizon + 1 + self.delay_steps()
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

    fn observe_actuators(&mut self, a: &sim::Input) {
        Controller::observe_actuators(self, a)
    }
}

/// Runs `config.steps` steps of `controller` on `plant` following `reference` (sampled at the
/// controller's `Ts`, like the plant), after [`TrackingController::prepare`] at the initial
/// state. The plant is the [`Robot`] of its configuration (delay, actuators, measurement;
/// the ideal plant without them): the controller sees the measured pose, with its heading
/// made continuous, and the actuators' reported `v, δ`; the records hold both poses.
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
    let mut robot = Robot::new(plant.clone(), State::from(config.initial_state));
    let mut heading = ContinuousHeading::new();
    let seen =
        |y: State, heading: &mut ContinuousHeading| State::new(y[0], y[1], heading.next(y[2]));
    // every horizon's solver is set up before the loop (not timed)
    fill_window(&mut window, reference, 0, window_len);
    controller.prepare(&seen(robot.measured(), &mut heading.clone()), &window)?;
    for k in 0..config.steps {
        let t = k as f64 * ts;
        fill_window(&mut window, reference, k, window_len);
        controller.observe_true_disturbance(&plant.disturbance().state_at(t));
        let (x, y) = (robot.state(), robot.measured());
        controller.observe_actuators(&robot.actuators());
        let report = controller.step(k, &seen(y, &mut heading), &window)?;
        let r = window[0].state;
        let d = plant.disturbance().state_at(t);
        records.push(
            StepRecord::new(
                t,
                [x[0], x[1], x[2]],
                [r[0], r[1], r[2]],
                [d[0], d[1], d[2]],
                report,
            )
            .with_measured([y[0], y[1], y[2]]),
        );
        robot.step(&report.input(), t);
    }
    let x = robot.state();
    let metrics = metrics(&records, config.settle_time);
    Ok(ClosedLoopRun {
        records,
        final_state: [x[0], x[1], x[2]],
        metrics,
    })
}

/// `q`-quantile (nearest rank) of sorted values; `None` for none.
fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

/// Largest absolute error and sum of squared position errors over `records`: `None` for none.
fn error_extrema<'a>(
    records: impl Iterator<Item = &'a StepRecord>,
) -> Option<(f64, f64, f64, f64, usize)> {
    let mut out: Option<(f64, f64, f64, f64, usize)> = None;
    for r in records {
        let (ex, ey) = (r.error[0], r.error[1]);
        let sq = ex * ex + ey * ey;
        let (mx, my, mp, s, n) = out.get_or_insert((0.0, 0.0, 0.0, 0.0, 0));
        *mx = mx.max(ex.abs());
        *my = my.max(ey.abs());
        *mp = mp.max(sq.sqrt());
        *s += sq;
        *n += 1;
    }
    out
}

/// The metrics of a list of records (see [`Metrics`]); the settled ones over `t ≥ settle_time`.
pub fn metrics(records: &[StepRecord], settle_time: f64) -> Metrics {
    let settled = |r: &&StepRecord| r.t >= settle_time - 1e-9;
    let all = error_extrema(records.iter());
    let after = error_extrema(records.iter().filter(settled));
    let rmse = |(_, _, _, s, n): (f64, f64, f64, f64, usize)| (s / n as f64).sqrt();
    let mut m = Metrics {
        steps: records.len(),
        settled_steps: records.iter().filter(settled).count(),
        last_time: records.last().map(|r| r.t),
        max_abs_xe: all.map(|a| a.0),
        max_abs_ye: all.map(|a| a.1),
        max_abs_xe_settled: after.map(|a| a.0),
        max_abs_ye_settled: after.map(|a| a.1),
        rmse_position: all.map(rmse),
        rmse_position_settled: after.map(rmse),
        max_position_error_settled: after.map(|a| a.2),
        solves: 0,
        solve_attempts: 0,
        fallbacks: 0,
        total_solve_time: 0.0,
        total_optimization_time: 0.0,
        total_feedback_gain_time: 0.0,
        p50_solve_time: None,
        p99_solve_time: None,
        max_solve_time: None,
        mean_horizon: None,
        settle_time,
    };
    let mut times = Vec::new();
    let mut horizon_sum = 0usize;
    for r in records {
        let rep = &r.report;
        if rep.trigger != crate::TriggerReason::None {
            m.solve_attempts += 1;
            m.total_solve_time += rep.solve_time;
            m.total_optimization_time += rep.optimization_time();
            m.total_feedback_gain_time += rep.feedback_gain_time;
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
    times.sort_by(f64::total_cmp);
    m.p50_solve_time = quantile(&times, 0.5);
    m.p99_solve_time = quantile(&times, 0.99);
    m.max_solve_time = times.last().copied();
    if m.solves > 0 {
        m.mean_horizon = Some(horizon_sum as f64 / m.solves as f64);
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim::{BicycleParams, InputLimits, ReferenceConfig};

    #[test]
    fn a_record_measures_the_error_in_the_world_frame_and_across_the_reference() {
        let report = StepReport {
            u: [1.0, 0.1],
            w: [1.0, 0.2],
            solved: true,
            solver_status: crate::SolveStatus::Solved,
            qp_solves: 1,
            iterations: 8,
            ..StepReport::new(10, crate::TriggerReason::None, 25, 1)
        };
        // the reference heads north (θ_r = π/2); the robot is 1 m east of it, turned by 2π − 0.1
        let r = StepRecord::new(
            0.5,
            [
                1.0,
                2.0,
                std::f64::consts::FRAC_PI_2 - 0.1 + std::f64::consts::TAU,
            ],
            [0.0, 2.0, std::f64::consts::FRAC_PI_2],
            [0.1, 0.0, 0.0],
            report,
        );
        assert_eq!(r.error[0], 1.0);
        assert_eq!(r.error[1], 0.0);
        assert!((r.error[2] + 0.1).abs() < 1e-12, "wrapped: {}", r.error[2]);
        // east of a northbound path is its right: negative cross-track
        assert!((r.cross_track + 1.0).abs() < 1e-12);
        assert_eq!(r.true_disturbance, [0.1, 0.0, 0.0]);
    }

    /// The ideal plant reporting its heading wrapped to (−π, π]: every controller (APST-MPC,
    /// periodic MPC, the NMPC) gives the commands of the continuous heading, on a circle that
    /// crosses ±π.
    #[test]
    fn a_wrapped_heading_gives_the_commands_of_the_continuous_one() {
        use crate::nmpc::{Nmpc, NmpcConfig};
        use sim::{HeadingReport, MeasurementConfig, PlantConfig};
        let wrapped = PlantConfig {
            measurement: Some(MeasurementConfig {
                heading: HeadingReport::Wrapped,
                ..MeasurementConfig::default()
            }),
            ..PlantConfig::default()
        };
        let run_config = RunConfig::default();
        let duration = run_config.steps as f64 * 0.05;
        let circle = ReferenceConfig::by_name("circle").unwrap();
        let model = crate::analytic::kinematic_bilinear(2, 0.05, &BicycleParams::nominal());
        let compare = |a: &ClosedLoopRun, b: &ClosedLoopRun, name: &str| {
            assert!(
                a.records
                    .iter()
                    .any(|r| r.state[2] > std::f64::consts::PI + 0.5),
                "{name}: the run crosses ±π"
            );
            assert!(
                b.records
                    .iter()
                    .all(|r| r.measured[2].abs() <= std::f64::consts::PI)
            );
            for (ra, rb) in a.records.iter().zip(&b.records) {
                for i in 0..2 {
                    assert!(
                        (ra.report.u[i] - rb.report.u[i]).abs() < 1e-9,
                        "{name}, t = {}: {:?} vs {:?}",
                        ra.t,
                        ra.report.u,
                        rb.report.u
                    );
                }
            }
        };
        for config in [ControllerConfig::apst(0.6), ControllerConfig::mpc()] {
            let reference = horizon_extended_reference(&circle, &config, duration).unwrap();
            let run = |plant: PlantConfig| {
                let plant = Plant::new(plant, 0.05).unwrap();
                let mut c = Controller::new(config.clone(), model.clone()).unwrap();
                run_closed_loop(&plant, &reference, &mut c, &run_config).unwrap()
            };
            let name = format!("{:?}", config.schedule);
            compare(&run(PlantConfig::default()), &run(wrapped), &name);
        }
        let config = NmpcConfig::default();
        let reference = circle
            .build()
            .unwrap()
            .sample(0.05, duration + 2.0, &config.params, &config.limits)
            .unwrap();
        let run = |plant: PlantConfig| {
            let plant = Plant::new(plant, 0.05).unwrap();
            let mut c = Nmpc::new(config).unwrap();
            run_closed_loop(&plant, &reference, &mut c, &run_config).unwrap()
        };
        // the NMPC: the same commands bit for bit until the heading first crosses ±π (the
        // unwrapped heading then differs from the continuous one in its last bit), and the
        // same tracking after it: its SQP's termination on `step_tolerance` turns a last-bit
        // difference into a different iterate now and then, not into another behaviour
        let (a, b) = (run(PlantConfig::default()), run(wrapped));
        let crossing = a
            .records
            .iter()
            .position(|r| r.state[2] > std::f64::consts::PI)
            .expect("the NMPC's run crosses ±π");
        for (ra, rb) in a.records.iter().zip(&b.records).take(crossing) {
            assert_eq!(ra.report.u, rb.report.u, "nmpc, t = {}", ra.t);
        }
        let (ea, eb) = (
            a.metrics.rmse_position_settled.unwrap(),
            b.metrics.rmse_position_settled.unwrap(),
        );
        assert!((ea - eb).abs() < 1e-3 * ea.max(1e-4), "nmpc: {ea} vs {eb}");
    }

    #[test]
    fn the_window_is_refilled_in_place_and_holds_the_end() {
        let reference = ReferenceConfig::by_name("circle")
            .unwrap()
            .build()
            .unwrap()
            .sample(
                0.05,
                1.0,
                &BicycleParams::nominal(),
                &InputLimits::default(),
            )
            .unwrap();
        let n = reference.len();
        let mut window = Vec::with_capacity(26);
        fill_window(&mut window, &reference, 3, 26);
        assert_eq!(window.len(), 26);
        assert_eq!(window[0], reference.at(3));
        let capacity = window.capacity();
        fill_window(&mut window, &reference, n - 2, 26);
        assert_eq!(window.capacity(), capacity, "no reallocation");
        assert_eq!(window[1], reference.at(n - 1));
        // past the end: the last state, zero input, time moving on
        assert_eq!(window[5].state, reference.at(n - 1).state);
        assert_eq!(window[5].input, sim::Input::zeros());
        assert!(window[5].t > window[4].t);
    }

    /// Five steps of the periodic MPC on the circle from the origin (a real run: its reports
    /// are the controller's).
    fn short_run() -> Vec<StepRecord> {
        let model = koopman::analytic::kinematic_bilinear(2, 0.05, &BicycleParams::nominal());
        let mut c = Controller::new(ControllerConfig::mpc(), model).unwrap();
        let plant = Plant::new(
            sim::PlantConfig {
                params: BicycleParams::nominal(),
                ..sim::PlantConfig::default()
            },
            0.05,
        )
        .unwrap();
        let reference = ReferenceConfig::nominal_trajectory("circle", 0.05, 3.0).unwrap();
        let config = RunConfig {
            steps: 5,
            ..RunConfig::default()
        };
        run_closed_loop(&plant, &reference, &mut c, &config)
            .unwrap()
            .records
    }

    #[test]
    fn metrics_with_nothing_to_measure_are_none_and_say_why() {
        let records = short_run();
        // the last step is at t = 0.2 s: nothing at or after the 5-s settle time
        let m = metrics(&records, 5.0);
        assert_eq!((m.steps, m.settled_steps), (5, 0));
        assert!(m.rmse_position.unwrap() > 0.0 && m.max_abs_xe.is_some());
        assert_eq!(m.rmse_position_settled, None);
        assert_eq!(m.max_abs_xe_settled, None);
        assert_eq!(m.max_abs_ye_settled, None);
        assert_eq!(m.max_position_error_settled, None);
        assert_eq!(
            m.warnings(),
            vec![
                "the settle time 5 s is at or past the last step (t = 0.2 s): the settled \
                 metrics are n/a (use a shorter settle time or a longer run)"
                    .to_string()
            ]
        );
        let json = serde_json::to_value(m).unwrap();
        assert!(json["rmse_position_settled"].is_null(), "{json}");
        assert!(json["rmse_position"].is_f64(), "{json}");

        // a settle time at the last step measures that step
        let m = metrics(&records, 0.2);
        assert_eq!(m.settled_steps, 1);
        let e = records[4].error;
        assert_eq!(m.max_abs_xe_settled, Some(e[0].abs()));
        assert_eq!(
            m.rmse_position_settled,
            Some((e[0] * e[0] + e[1] * e[1]).sqrt())
        );
        assert!(m.warnings().is_empty());

        // no step at all
        let m = metrics(&[], 5.0);
        assert_eq!((m.steps, m.last_time, m.rmse_position), (0, None, None));
        assert_eq!(
            (m.p50_solve_time, m.max_solve_time, m.mean_horizon),
            (None, None, None)
        );
        assert_eq!(m.total_solve_time, 0.0);
        assert_eq!(m.total_optimization_time + m.total_feedback_gain_time, 0.0);
        assert_eq!(
            m.warnings(),
            vec!["no control step was recorded: every tracking and solver metric is n/a"]
        );
        assert_eq!(format_metric(m.rmse_position, 1.0, 4, "m"), "n/a");
        assert_eq!(format_metric(Some(0.00123), 1e3, 2, "mm"), "1.23 mm");
        assert_eq!(format_metric(Some(24.5), 1.0, 1, ""), "24.5");
    }
}
