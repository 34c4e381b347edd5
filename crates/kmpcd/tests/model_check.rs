//! `kmpcd` warns at start when its model's free prediction is unstable over the horizon
//! (`ρ(A)^N` beyond the bound), in the words `kmpc` uses for the same model.
mod common;

use std::path::Path;

/// `kmpcd --check` on a configuration with `[model] path = model`: exit status and stderr.
fn check(dir: &Path, model: &Path) -> (Option<i32>, String) {
    common::check_text(dir, &format!("[model]\npath = \"{}\"\n", model.display()))
}

#[test]
fn an_unstable_model_is_warned_about_and_a_stable_one_is_not() {
    let dir = tempfile::tempdir().unwrap();
    let builtin = koopman::BuiltinModel::from_name("default").unwrap();
    let stable = builtin
        .load(0.05, koopman::builtin::DEFAULT_HARMONICS)
        .unwrap();
    let stable_path = dir.path().join("stable.kmpc");
    std::fs::write(&stable_path, koopman::format::to_bytes(&stable)).unwrap();
    let (code, stderr) = check(dir.path(), &stable_path);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(!stderr.contains("unstable"), "{stderr}");

    let mut unstable = stable.clone();
    unstable.a *= 2.0;
    let rho = unstable.spectral_radius();
    assert!(rho.powi(25) > koopman::model::MAX_HORIZON_GROWTH);
    let unstable_path = dir.path().join("unstable.kmpc");
    std::fs::write(&unstable_path, koopman::format::to_bytes(&unstable)).unwrap();
    let (code, stderr) = check(dir.path(), &unstable_path);
    assert_eq!(code, Some(0), "a warning, not an error: {stderr}");
    let expected = format!(
        "kmpcd: warning: model `{}`: {}\n",
        unstable_path.display(),
        unstable.unstable_prediction_warning(25).unwrap()
    );
    assert!(stderr.contains(&expected), "{stderr}\nexpected: {expected}");
}

/// `configs/kmpcd-realistic-robot.toml`, the documented configuration for a robot like the
/// realistic preset, is valid and tells the controller exactly the preset's actuation and noise,
/// with the product's self-triggered schedule.
#[test]
fn the_realistic_robot_configuration_matches_the_preset() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/kmpcd-realistic-robot.toml");
    let (code, stderr) = common::check_config(&path);
    assert_eq!(code, Some(0), "{stderr}");
    let (config, _) = kmpcd::DaemonConfig::load(&path).unwrap();
    let preset = sim::RobotPreset::Realistic.parts();
    let c = &config.controller;
    assert!(c.is_self_triggered());
    assert_eq!(
        c.actuation,
        Some(apst_mpc::ActuationConfig::from_robot(&preset))
    );
    assert_eq!(c.observer.eso.frame, eso::DisturbanceFrame::Both);
    assert_eq!(
        c.observer.eso.measurement_noise,
        [
            preset.measurement.position_std,
            preset.measurement.heading_std
        ]
    );
    assert_eq!(config.plant.sim.robot, Some(sim::RobotPreset::Realistic));
}
