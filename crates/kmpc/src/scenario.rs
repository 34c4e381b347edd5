//! The pieces that `kmpc run`, `kmpc experiment` and `kmpc bench` share: the controller
//! presets ([`ControllerKind`], [`NmpcParams`]), the model lookup ([`resolve_model`]), the
//! scenario runners ([`simulate`], [`simulate_nmpc`]) and the one-line descriptions of a
//! configuration.
use anyhow::{Context, Result, bail};
use apst_mpc::closed_loop::horizon_extended_reference;
use apst_mpc::nmpc::{Nmpc, NmpcConfig};
use apst_mpc::{
    ClosedLoopRun, Controller, ControllerConfig, ObserverMode, RunConfig, Schedule,
    TrackingController, run_closed_loop,
};
use clap::ValueEnum;
use koopman::{InputMap, KoopmanModel};
use serde::Serialize;
use sim::{
    BicycleParams, DisturbanceConfig, Plant, PlantConfig, ReferenceConfig, ReferenceTrajectory,
};
use std::fmt::Write as _;
use std::path::Path;

/// The controller presets: ours, the paper's baselines, and the physics NMPC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Periodic MPC: a solve every step at N = 25, with the offset-free observer (ours).
    Mpc,
    /// APST-MPC: self-triggered (eq. 37), adaptive horizon (eqs. 38–39), with the offset-free
    /// observer and feedback between triggers (ours; the default).
    Apst,
    /// ESO-APST-MPC in the paper's form: APST-MPC with the observer's input compensation
    /// (eq. 41).
    EsoApst,
    /// Periodic MPC without the observer: the paper's baseline "MPC".
    MpcNoObserver,
    /// APST-MPC without the observer.
    ApstNoObserver,
    /// The physics NMPC baseline (`apst_mpc::nmpc`): SQP on the kinematic bicycle itself, no
    /// learned model; the nominal bicycle unless `--nmpc-params plant`.
    Nmpc,
}

impl ControllerKind {
    /// The learned-model controller's preset, with `epsilon` for the self-triggered ones
    /// (default 0.6); `None` for [`ControllerKind::Nmpc`] (its configuration is
    /// [`NmpcConfig`]: [`NmpcParams::config`]).
    pub fn preset(self, epsilon: Option<f64>) -> Option<ControllerConfig> {
        let eps = epsilon.unwrap_or(0.6);
        match self {
            ControllerKind::Mpc => Some(ControllerConfig::mpc()),
            ControllerKind::Apst => Some(ControllerConfig::apst(eps)),
            ControllerKind::EsoApst => Some(ControllerConfig::eso_apst(eps)),
            ControllerKind::MpcNoObserver => Some(ControllerConfig::mpc_without_observer()),
            ControllerKind::ApstNoObserver => Some(ControllerConfig::apst_without_observer(eps)),
            ControllerKind::Nmpc => None,
        }
    }

    /// Name as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Mpc => "mpc",
            ControllerKind::Apst => "apst",
            ControllerKind::EsoApst => "eso-apst",
            ControllerKind::MpcNoObserver => "mpc-no-observer",
            ControllerKind::ApstNoObserver => "apst-no-observer",
            ControllerKind::Nmpc => "nmpc",
        }
    }
}

/// Which bicycle the physics NMPC believes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum NmpcParams {
    /// `BicycleParams::nominal()` (ℓ = 0.50 m, ℓr = 0.25 m, K = 0): what the learned controller's
    /// references assume.
    Nominal,
    /// `BicycleParams::plant()`, the simulated robot's true parameters (ℓ = 0.55 m, ℓr = 0.30 m,
    /// K = 0.05): an oracle that only a simulation has.
    Plant,
}

impl NmpcParams {
    /// The parameters.
    pub fn params(self) -> BicycleParams {
        match self {
            NmpcParams::Nominal => BicycleParams::nominal(),
            NmpcParams::Plant => BicycleParams::plant(),
        }
    }

    /// The default [`NmpcConfig`] on these parameters.
    pub fn config(self) -> NmpcConfig {
        NmpcConfig::with_params(self.params())
    }

    /// Name as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            NmpcParams::Nominal => "nominal",
            NmpcParams::Plant => "plant",
        }
    }
}

/// A model and a short description of it.
#[derive(Debug, Clone)]
pub struct NamedModel {
    /// What was asked for (`default`, a path, …).
    pub name: String,
    /// Where it came from.
    pub source: String,
    /// The model.
    pub model: KoopmanModel,
}

impl NamedModel {
    /// One line: kind, structure, lifted dimension, input map.
    pub fn describe(&self) -> String {
        let m = &self.model;
        let map = match m.input_map {
            InputMap::Identity => "u = [v, δ]".to_string(),
            InputMap::SpeedYawRate { wheelbase } => format!("w = [v, v tan δ / {wheelbase}]"),
            InputMap::RearSpeedYawRate {
                wheelbase,
                rear_axle_distance,
            } => format!(
                "w = [v cos β, v cos β tan δ / {wheelbase}], tan β = {rear_axle_distance} tan δ / {wheelbase}"
            ),
        };
        format!(
            "{} ({} {:?}, L = {}, {map}, dt = {} s)",
            self.name,
            m.kind.name(),
            m.structure(),
            m.lifted_dim(),
            m.dt
        )
    }
}

/// Resolves `--model`: a built-in model (`koopman::BuiltinModel`: `default`, also when absent,
/// `paper-linear`, `deep-koopman`, `analytic`) or a model file
/// ([`crate::model_file::load_named`], which warns about an unstable prediction).
pub fn resolve_model(arg: Option<&str>, ts: f64) -> Result<NamedModel> {
    let name = arg.unwrap_or("default");
    let (model, source) =
        crate::model_file::load_named(Path::new(name), ts, crate::model_file::DEFAULT_HORIZON)?;
    Ok(NamedModel {
        name: name.into(),
        source,
        model,
    })
}

/// One closed-loop scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scenario {
    /// The reference path.
    pub reference: ReferenceConfig,
    /// The disturbance.
    pub disturbance: DisturbanceConfig,
    /// Initial state.
    pub start: [f64; 3],
    /// Duration (s).
    pub duration: f64,
    /// Start of the "settled" metrics (s).
    pub settle_time: f64,
}

/// The actuation model of the simulated robot `plant` (its delay, lags and rate limits), none
/// when its commands act at once and in full.
pub fn robot_actuation(plant: &PlantConfig) -> Option<apst_mpc::ActuationConfig> {
    Some(apst_mpc::ActuationConfig::from_robot(&plant.robot_parts())).filter(|a| !a.is_ideal())
}

/// The simulated robot's pose noise `[σ_p, σ_θ]` (`[0, 0]` for an exact pose), for the
/// observer's `measurement_noise`.
pub fn robot_measurement_noise(plant: &PlantConfig) -> [f64; 2] {
    let m = plant.robot_parts().measurement;
    [m.position_std, m.heading_std]
}

/// Runs `scenario` with `config` and `model` on the plant with its true parameters.
pub fn simulate(
    scenario: &Scenario,
    config: &ControllerConfig,
    model: &KoopmanModel,
) -> Result<(ReferenceTrajectory, ClosedLoopRun)> {
    simulate_on(&PlantConfig::default(), scenario, config, model)
}

/// [`simulate`] on the robot of `plant` (its parameters and imperfections: delay, actuators,
/// measurement; `[plant]` of `kmpc run --config`).
pub fn simulate_on(
    plant: &PlantConfig,
    scenario: &Scenario,
    config: &ControllerConfig,
    model: &KoopmanModel,
) -> Result<(ReferenceTrajectory, ClosedLoopRun)> {
    check_duration(scenario)?;
    let trajectory = horizon_extended_reference(&scenario.reference, config, scenario.duration)?;
    let mut controller =
        Controller::new(config.clone(), model.clone()).context("building the controller")?;
    let run = run_scenario(plant, scenario, &trajectory, &mut controller)?;
    Ok((trajectory, run))
}

/// `--duration` in `(0, 1e5]` s.
fn check_duration(scenario: &Scenario) -> Result<()> {
    if !(scenario.duration.is_finite() && scenario.duration > 0.0 && scenario.duration <= 1e5) {
        bail!(
            "--duration must be in (0, 1e5] s (got {})",
            scenario.duration
        );
    }
    Ok(())
}

/// The closed loop of `scenario` with `controller` following `trajectory`, on the robot of
/// `plant` and the scenario's disturbance.
fn run_scenario<C: TrackingController>(
    plant: &PlantConfig,
    scenario: &Scenario,
    trajectory: &ReferenceTrajectory,
    controller: &mut C,
) -> Result<ClosedLoopRun> {
    let ts = controller.ts();
    let plant = Plant::new(*plant, ts)
        .context("invalid `plant`")?
        .with_disturbance(scenario.disturbance.build()?);
    let run_config = RunConfig {
        steps: (scenario.duration / ts).round() as usize,
        initial_state: scenario.start,
        settle_time: scenario.settle_time,
    };
    Ok(run_closed_loop(
        &plant,
        trajectory,
        controller,
        &run_config,
    )?)
}

/// The reference at the NMPC's `Ts`, sampled for the bicycle it believes (`config.params`:
/// feed-forward and heading, docs/design.md#references with the understeer) and its box, a horizon
/// past the run's end.
pub fn nmpc_reference_trajectory(
    reference: &ReferenceConfig,
    config: &NmpcConfig,
    duration: f64,
) -> Result<ReferenceTrajectory> {
    let delay = config.actuation.map_or(0, |a| a.delay_steps);
    let extra = (config.horizon + 1 + delay) as f64 * config.ts;
    Ok(reference
        .build()?
        .sample(config.ts, duration + extra, &config.params, &config.limits)?)
}

/// Runs `scenario` with the physics NMPC of `config` on the plant with its true parameters.
pub fn simulate_nmpc(
    scenario: &Scenario,
    config: &NmpcConfig,
) -> Result<(ReferenceTrajectory, ClosedLoopRun)> {
    simulate_nmpc_on(&PlantConfig::default(), scenario, config)
}

/// [`simulate_nmpc`] on the robot of `plant`.
pub fn simulate_nmpc_on(
    plant: &PlantConfig,
    scenario: &Scenario,
    config: &NmpcConfig,
) -> Result<(ReferenceTrajectory, ClosedLoopRun)> {
    check_duration(scenario)?;
    let trajectory = nmpc_reference_trajectory(&scenario.reference, config, scenario.duration)?;
    let mut controller = Nmpc::new(*config).context("building the NMPC")?;
    let run = run_scenario(plant, scenario, &trajectory, &mut controller)?;
    Ok((trajectory, run))
}

/// A short description of a physics NMPC configuration.
pub fn describe_nmpc(kind: &str, c: &NmpcConfig) -> String {
    let p = &c.params;
    format!(
        "{kind} (N = {}, SQP ≤ {} QPs per step, bicycle ℓ = {} m, ℓr = {} m, K = {}, RK4 × {}{})",
        c.horizon,
        c.iterations,
        p.wheelbase,
        p.rear_axle_distance,
        p.understeer_gain,
        c.substeps,
        match c.actuation.filter(|a| !a.is_ideal()) {
            Some(a) => format!(
                ", actuation model d = {}, τ = {:?} s, rate {:?}",
                a.delay_steps, a.tau, a.rate
            ),
            None => String::new(),
        }
    )
    .trim()
    .to_string()
}

/// A short description of a controller configuration.
pub fn describe_controller(kind: &str, c: &ControllerConfig) -> String {
    let mut s = String::from(kind);
    if c.schedule == Schedule::SelfTriggered {
        let _ = write!(
            s,
            " (ε = {}, G_ref = {:.3e}, interval {}–{}, tube {} m, N {}–{}, {:?} horizon",
            c.trigger.epsilon,
            c.trigger.g_ref,
            c.trigger.min_interval,
            c.trigger.max_interval,
            c.trigger.tube,
            c.adaptive_horizon.min,
            c.horizon,
            c.adaptive_horizon.rule
        );
    } else {
        let _ = write!(s, " (N = {}", c.horizon);
    }
    match c.observer.mode {
        ObserverMode::Off => {}
        ObserverMode::Compensation => s.push_str(", ESO with input compensation"),
        ObserverMode::OffsetFree => s.push_str(", ESO offset-free"),
    }
    if let Some(a) = c.actuation.filter(|a| !a.is_ideal()) {
        let _ = write!(
            s,
            ", actuation model d = {}, τ = {:?} s, rate {:?}",
            a.delay_steps, a.tau, a.rate
        );
    }
    let _ = write!(
        s,
        ", terminal {:?} Γ = {})",
        c.terminal.mode, c.terminal.radius
    );
    s
}
