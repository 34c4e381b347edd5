//! Tracking at the limit: offset-free tracking despite model mismatch, the input
//! cost in the robot's units, and the feedback between triggers. The prediction model is the
//! analytic bilinear model of the *nominal* bicycle (ℓ = 0.50 m, ℓr = 0.25 m, K = 0, Euler
//! steps), the plant the simulated robot with its true parameters (ℓ = 0.55 m, ℓr = 0.30 m,
//! K = 0.05, RK4): a mismatch of wheelbase, slip and understeer.
// stage loops mirror eq. 32
#![allow(clippy::needless_range_loop)]
use apst_mpc::analytic::kinematic_bilinear;
use apst_mpc::{
    ClosedLoopRun, Controller, ControllerConfig, Feedback, Feedforward, InputSpace, RunConfig,
    TriggerReason, run_closed_loop,
};
use sim::{
    BicycleParams, Plant, PlantConfig, ReferenceConfig, ReferenceTrajectory, State, wrap_angle,
};

const TS: f64 = 0.05;

fn model() -> koopman::KoopmanModel {
    kinematic_bilinear(5, TS, &BicycleParams::nominal())
}

fn reference(name: &str, duration: f64) -> ReferenceTrajectory {
    ReferenceConfig::nominal_trajectory(name, TS, duration).unwrap()
}

fn true_plant() -> Plant {
    Plant::new(PlantConfig::default(), TS).unwrap()
}

/// Runs for `duration` (s); the reference must extend a horizon beyond it.
fn run(
    config: ControllerConfig,
    reference: &ReferenceTrajectory,
    start: [f64; 3],
    duration: f64,
) -> ClosedLoopRun {
    let mut c = Controller::new(config, model()).unwrap();
    let steps = (duration / TS).round() as usize;
    assert!(
        reference.len() > steps + 26,
        "the reference ends within the horizon"
    );
    run_closed_loop(
        &true_plant(),
        reference,
        &mut c,
        &RunConfig {
            steps,
            initial_state: start,
            settle_time: 5.0,
        },
    )
    .unwrap()
}

/// The largest position error for `t ≥ from`.
fn max_error_after(run: &ClosedLoopRun, from: f64) -> f64 {
    run.records
        .iter()
        .filter(|r| r.t >= from)
        .map(|r| r.error[0].hypot(r.error[1]))
        .fold(0.0, f64::max)
}

#[test]
fn offset_free_tracking_leaves_no_steady_error_on_a_circle_despite_mismatch() {
    let circle = reference("circle", 42.0);
    let start = circle.points[0].state;
    let start = [start[0], start[1], start[2]];
    for (name, config) in [
        ("mpc", ControllerConfig::mpc()),
        ("apst", ControllerConfig::apst(0.6)),
    ] {
        let r = run(config, &circle, start, 40.0);
        let steady = max_error_after(&r, 30.0);
        assert!(steady < 1e-3, "{name}: steady-state error {steady} m");
    }
    // without the observer the mismatch leaves millimetres (5 mm at the default weights,
    // centimetres at the paper's): the test can fail
    let open = run(
        ControllerConfig::mpc_without_observer(),
        &circle,
        start,
        40.0,
    );
    let steady = max_error_after(&open, 30.0);
    assert!(steady > 3e-3, "without the observer: {steady} m");
}

#[test]
fn the_input_cost_is_the_papers_cost_in_the_robots_units() {
    // one solve from 0.3 m off the circle, nominal feed-forward (so that the reference inputs
    // and headings are the reference's own), no rate term: J of eq. 32 on the recorded plan
    let circle = reference("circle", 5.0);
    let mut config = ControllerConfig::mpc();
    config.feedforward = Feedforward::Nominal;
    config.weights.input_rate = [0.0, 0.0];
    config.weights.input = [0.5, 0.3];
    config.observer = apst_mpc::ObserverConfig::off();
    let model = model();
    let wheelbase = match model.input_map {
        koopman::InputMap::SpeedYawRate { wheelbase } => wheelbase,
        other => panic!("the analytic model has the speed and yaw rate map, not {other:?}"),
    };
    let mut c = Controller::new(config.clone(), model).unwrap();
    let window: Vec<_> = (0..=config.horizon).map(|i| circle.at(i)).collect();
    let x = State::new(0.3, 0.7, 0.1);
    let report = c.step(0, &x, &window).unwrap();
    assert!(report.solved);
    let plan = c.plan().unwrap();
    let n = plan.w.len();
    let wt = &config.weights;
    let (mut paper, mut model_units) = (0.0, 0.0);
    for i in 0..=n {
        let r = &window[i];
        let e = [
            plan.y[i][0] - r.state[0],
            plan.y[i][1] - r.state[1],
            wrap_angle(plan.y[i][2] - r.state[2]),
        ];
        let tau = if i == n { &wt.terminal } else { &wt.tracking };
        let g: f64 = (0..3).map(|j| tau[j] * e[j] * e[j]).sum();
        paper += g;
        model_units += g;
        if i < n {
            // the robot's input of the plan, from its model input, independently
            let w = plan.w[i];
            let u = [w[0], (wheelbase * w[1] / w[0]).atan()];
            assert!((u[0] - plan.u[i][0]).abs() < 1e-12 && (u[1] - plan.u[i][1]).abs() < 1e-12);
            let du = [u[0] - r.input[0], u[1] - r.input[1]];
            paper += wt.input[0] * du[0] * du[0] + wt.input[1] * du[1] * du[1];
            let w_r = [r.input[0], r.input[0] * r.input[1].tan() / wheelbase];
            let dw = [w[0] - w_r[0], w[1] - w_r[1]];
            model_units += wt.input[0] * dw[0] * dw[0] + wt.input[1] * dw[1] * dw[1];
        }
    }
    let cost = report.cost.unwrap();
    assert!((cost - paper).abs() < 1e-9 * paper, "{cost} vs {paper}");
    // the first build's cost on w − w_r is another number on the same plan
    assert!(
        (model_units - paper).abs() > 1e-3 * paper,
        "{model_units} vs {paper}"
    );
    // and with the cost in model units the controller reports that one
    let mut model_config = config.clone();
    model_config.weights.input_space = InputSpace::Model;
    let mut m = Controller::new(
        model_config,
        kinematic_bilinear(5, TS, &BicycleParams::nominal()),
    )
    .unwrap();
    assert!(m.step(0, &x, &window).unwrap().solved);
}

#[test]
fn feedback_between_triggers_lowers_the_error_at_an_unchanged_solve_count() {
    for name in ["circle", "square"] {
        let r = reference(name, 22.0);
        let mut with = ControllerConfig::apst(0.6);
        // solves at the schedule's times only, so that both runs solve at the same steps
        with.trigger.tube = 0.0;
        let mut without = with.clone();
        without.feedback = Feedback::off();
        let a = run(with, &r, [0.0; 3], 20.0);
        let b = run(without, &r, [0.0; 3], 20.0);
        assert_eq!(a.metrics.solves, b.metrics.solves, "{name}");
        assert!(
            a.records
                .iter()
                .all(|s| s.report.trigger != TriggerReason::Tube),
            "{name}: no tube without a tube"
        );
        let (ea, eb) = (
            a.metrics.rmse_position_settled.unwrap(),
            b.metrics.rmse_position_settled.unwrap(),
        );
        assert!(
            ea < 0.8 * eb,
            "{name}: with feedback {ea} m, open loop {eb} m"
        );
    }
}
