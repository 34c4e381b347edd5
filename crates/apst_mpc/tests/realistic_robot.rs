//! The controller on the realistic robot (SPEC §4b, `robot = "realistic"`): one step of command
//! delay, lagging and rate-limited actuators, a noisy pose with a wrapped heading. With the
//! actuation model (`[controller.actuation]` of the preset) the default APST-MPC tracks the
//! circle; without it the delay and lag make it oscillate. The prediction model is the built-in
//! `default` model (bilinear EDMD with the input map), the one `kmpc run` uses.
use apst_mpc::{
    ActuationConfig, ClosedLoopRun, Controller, ControllerConfig, RunConfig,
    closed_loop::horizon_extended_reference, run_closed_loop,
};
use sim::{Plant, PlantConfig, ReferenceConfig, RobotPreset};

const TS: f64 = 0.05;

fn run(plant: PlantConfig, actuation: Option<ActuationConfig>) -> ClosedLoopRun {
    run_with(plant, actuation, |_| {})
}

/// [`run`] with the controller's configuration edited by `edit`.
fn run_with(
    plant: PlantConfig,
    actuation: Option<ActuationConfig>,
    edit: impl FnOnce(&mut ControllerConfig),
) -> ClosedLoopRun {
    run_disturbed(plant, actuation, None, edit)
}

/// [`run_with`] with the plant's disturbance, if any.
fn run_disturbed(
    plant: PlantConfig,
    actuation: Option<ActuationConfig>,
    disturbance: Option<sim::DisturbanceConfig>,
    edit: impl FnOnce(&mut ControllerConfig),
) -> ClosedLoopRun {
    let model = koopman::BuiltinModel::Default.load(TS, 13).unwrap();
    let mut config = ControllerConfig {
        actuation,
        ..ControllerConfig::apst(0.6)
    };
    edit(&mut config);
    // no solve may stop at the wall-clock limit on a loaded machine: the runs are then
    // reproducible bit for bit
    config.solver.time_limit = 60.0;
    let run_config = RunConfig::default();
    let duration = run_config.steps as f64 * TS;
    let circle = ReferenceConfig::by_name("circle").unwrap();
    let reference = horizon_extended_reference(&circle, &config, duration).unwrap();
    let mut c = Controller::new(config, model).unwrap();
    let mut plant = Plant::new(plant, TS).unwrap();
    if let Some(d) = disturbance {
        plant = plant.with_disturbance(d.build().unwrap());
    }
    run_closed_loop(&plant, &reference, &mut c, &run_config).unwrap()
}

fn realistic(seed: u64) -> PlantConfig {
    PlantConfig {
        robot: Some(RobotPreset::Realistic),
        seed,
        ..PlantConfig::default()
    }
}

/// The preset robot (noise `seed`) with what `kmpc run --robot realistic` tells the
/// controller about it: its actuation model and its pose noise (σ_p, σ_θ).
fn realistic_as_kmpc_run_models_it(seed: u64) -> (PlantConfig, Option<ActuationConfig>, [f64; 2]) {
    let plant = realistic(seed);
    let parts = plant.robot_parts();
    let noise = [
        parts.measurement.position_std,
        parts.measurement.heading_std,
    ];
    (plant, Some(ActuationConfig::from_robot(&parts)), noise)
}

fn settled_mm(run: &ClosedLoopRun) -> f64 {
    run.metrics.rmse_position_settled.unwrap() * 1e3
}

#[test]
fn the_delay_compensation_makes_the_realistic_robot_track_the_circle() {
    let plant = realistic(0);
    let model = ActuationConfig::from_robot(&plant.robot_parts());
    let with = run(plant, Some(model));
    let without = run(plant, None);
    let (e_with, e_without) = (settled_mm(&with), settled_mm(&without));
    eprintln!(
        "circle, realistic robot: {e_with:.2} mm with the actuation model ({} solves), \
         {e_without:.2} mm without ({} solves)",
        with.metrics.solves, without.metrics.solves
    );
    // the noise through the observer limits it (docs/results.md, "On a realistic robot")
    assert!(e_with < 50.0, "with the actuation model: {e_with} mm");
    assert!(
        e_without > 2.5 * e_with,
        "without: {e_without} mm vs {e_with} mm"
    );
}

/// The delay and the lag alone (exact pose): with the actuation model the circle is tracked
/// as on the ideal plant; without it the loop oscillates.
#[test]
fn with_the_delay_and_lag_alone_the_circle_is_tracked_as_on_the_ideal_plant() {
    let parts = realistic(0).robot_parts();
    let plant = PlantConfig {
        delay: Some(parts.delay),
        actuators: Some(parts.actuators),
        ..PlantConfig::default()
    };
    let with = run(plant, Some(ActuationConfig::from_robot(&parts)));
    let without = run(plant, None);
    let (e_with, e_without) = (settled_mm(&with), settled_mm(&without));
    eprintln!("circle, delay and lag: {e_with:.3} mm with the model, {e_without:.1} mm without");
    assert!(e_with < 2.0, "with the actuation model: {e_with} mm");
    assert!(e_without > 50.0, "without: {e_without} mm");
    // the self-trigger still spaces its solves
    assert!(with.metrics.solves < 100, "{} solves", with.metrics.solves);
}

/// An ideal actuation model is no model: the same run bit for bit as without one.
#[test]
fn an_ideal_actuation_model_changes_nothing() {
    let plant = realistic(2);
    let a = run(plant, None);
    let b = run(plant, Some(ActuationConfig::default()));
    for (ra, rb) in a.records.iter().zip(&b.records) {
        assert_eq!(
            (ra.state, ra.report.u),
            (rb.state, rb.report.u),
            "t = {}",
            ra.t
        );
    }
    assert_eq!(a.records.len(), b.records.len());
}

/// The physics NMPC (the yardstick) with the same actuation model: on the true bicycle with
/// the delay and lag alone it tracks the circle; without the model it does much worse.
#[test]
fn the_nmpc_models_the_same_delay_and_lag() {
    use apst_mpc::nmpc::{Nmpc, NmpcConfig};
    let parts = realistic(0).robot_parts();
    let plant = Plant::new(
        PlantConfig {
            delay: Some(parts.delay),
            actuators: Some(parts.actuators),
            ..PlantConfig::default()
        },
        TS,
    )
    .unwrap();
    let run = |actuation: Option<ActuationConfig>| {
        let mut config = NmpcConfig::with_params(sim::BicycleParams::plant());
        config.actuation = actuation;
        config.solver.time_limit = 60.0;
        let run_config = RunConfig::default();
        let duration = run_config.steps as f64 * TS;
        let reference = ReferenceConfig::by_name("circle")
            .unwrap()
            .build()
            .unwrap()
            .sample(TS, duration + 2.0, &config.params, &config.limits)
            .unwrap();
        let mut c = Nmpc::new(config).unwrap();
        settled_mm(&run_closed_loop(&plant, &reference, &mut c, &run_config).unwrap())
    };
    let (with, without) = (run(Some(ActuationConfig::from_robot(&parts))), run(None));
    eprintln!("nmpc, circle, delay and lag: {with:.3} mm with the model, {without:.2} mm without");
    assert!(with < 1.0, "with the actuation model: {with} mm");
    assert!(without > 3.0 * with, "without: {without} mm");
}

/// The pose filter under the preset (the observer told the noise level, as `kmpc run --robot
/// realistic` does): the plan starts from the filtered pose and the tube is checked on it, so
/// that the circle is tracked closer with a fraction of the solves; with the filter switched
/// off the noise reaches the plan and fires the tube almost every step.
#[test]
fn the_pose_filter_keeps_the_noise_out_of_the_plan_and_the_trigger() {
    let (plant, actuation, noise) = realistic_as_kmpc_run_models_it(0);
    let with = run_with(plant, actuation, |c| {
        c.observer.eso.measurement_noise = noise
    });
    let without = run_with(plant, actuation, |c| {
        c.observer.eso.measurement_noise = noise;
        c.observer.filter.enabled = false;
    });
    let (e_with, e_without) = (settled_mm(&with), settled_mm(&without));
    let (n_with, n_without) = (with.metrics.solves, without.metrics.solves);
    eprintln!(
        "circle, realistic robot: {e_with:.2} mm, {n_with} solves with the pose filter; \
         {e_without:.2} mm, {n_without} solves without"
    );
    assert!(e_with < 6.0, "with the filter: {e_with} mm");
    assert!(e_with < 0.8 * e_without, "{e_with} mm vs {e_without} mm");
    assert!(
        n_with < 100 && n_without > 250,
        "{n_with} vs {n_without} solves"
    );
}

/// The paper's disturbance (a random push on `[Ẋ, Ẏ, θ̇]` that jumps at t = 9 s, seed 7, as
/// `kmpc run --disturbance paper`) under the preset, the observer told the noise level: with
/// the pose and the disturbance estimated together (`[observer.filter] joint`, the default)
/// the circle is tracked close to the ideal noise level; the cascade of the pose filter and the
/// observer (`joint = false`) follows the push and its jump too slowly.
#[test]
fn the_joint_filter_follows_the_papers_push_under_noise() {
    let (plant, actuation, noise) = realistic_as_kmpc_run_models_it(0);
    let push = Some(sim::DisturbanceConfig::paper(7));
    let joint = run_disturbed(plant, actuation, push, |c| {
        c.observer.eso.measurement_noise = noise
    });
    let cascade = run_disturbed(plant, actuation, push, |c| {
        c.observer.eso.measurement_noise = noise;
        c.observer.filter.joint = false;
    });
    let (e_joint, e_cascade) = (settled_mm(&joint), settled_mm(&cascade));
    eprintln!(
        "circle, realistic robot, the paper's push: {e_joint:.2} mm with the joint filter, \
         {e_cascade:.2} mm with the cascade"
    );
    assert!(e_joint < 10.0, "joint: {e_joint} mm");
    assert!(e_cascade > 10.0, "cascade: {e_cascade} mm");
}
