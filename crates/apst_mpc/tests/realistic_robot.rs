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

fn run_with(
    plant: PlantConfig,
    actuation: Option<ActuationConfig>,
    edit: impl Fn(&mut ControllerConfig),
) -> ClosedLoopRun {
    let model = koopman::BuiltinModel::Default.load(TS, 13).unwrap();
    let mut config = ControllerConfig {
        actuation,
        ..ControllerConfig::apst(0.6)
    };
    edit(&mut config);
    let run_config = RunConfig::default();
    let duration = run_config.steps as f64 * TS;
    let circle = ReferenceConfig::by_name("circle").unwrap();
    let reference = horizon_extended_reference(&circle, &config, duration).unwrap();
    let mut c = Controller::new(config, model).unwrap();
    let plant = Plant::new(plant, TS).unwrap();
    run_closed_loop(&plant, &reference, &mut c, &run_config).unwrap()
}

fn realistic(seed: u64) -> PlantConfig {
    PlantConfig {
        robot: Some(RobotPreset::Realistic),
        seed,
        ..PlantConfig::default()
    }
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
    assert!(e_with < 20.0, "with the actuation model: {e_with} mm");
    assert!(e_without > 3.0 * e_with, "without: {e_without} mm vs {e_with} mm");
}

#[test]
#[ignore]
fn explore() {
    let preset = realistic(0);
    let parts = preset.robot_parts();
    let model = ActuationConfig::from_robot(&parts);
    let lag_only = PlantConfig {
        delay: Some(parts.delay),
        actuators: Some(parts.actuators),
        ..PlantConfig::default()
    };
    let noise_only = PlantConfig {
        measurement: Some(parts.measurement),
        ..PlantConfig::default()
    };
    for (name, plant, act) in [
        ("ideal", PlantConfig::default(), None),
        ("lag+delay, model", lag_only, Some(model)),
        ("lag+delay, none", lag_only, None),
        ("noise", noise_only, None),
        ("preset, model", preset, Some(model)),
    ] {
        let r = run(plant, act);
        eprintln!(
            "{name}: {:.2} mm, {} solves, max {:.1} mm",
            settled_mm(&r),
            r.metrics.solves,
            r.metrics.max_position_error_settled.unwrap() * 1e3
        );
    }
    type Edit = Box<dyn Fn(&mut ControllerConfig)>;
    let edits: Vec<(&str, Edit)> = vec![
        ("noise, no tube", Box::new(|c| c.trigger.tube = 0.0)),
        ("noise, feedback off", Box::new(|c| c.feedback = apst_mpc::Feedback::off())),
        ("noise, observer off", Box::new(|c| c.observer = apst_mpc::ObserverConfig::off())),
        ("noise, periodic", Box::new(|c| c.schedule = apst_mpc::Schedule::Periodic)),
        ("noise, fb scale 10", Box::new(|c| c.feedback.tracking_scale = 10.0)),
    ];
    for (name, edit) in edits {
        let r = run_with(noise_only, None, edit);
        eprintln!(
            "{name}: {:.2} mm, {} solves, max {:.1} mm",
            settled_mm(&r),
            r.metrics.solves,
            r.metrics.max_position_error_settled.unwrap() * 1e3
        );
    }
}
