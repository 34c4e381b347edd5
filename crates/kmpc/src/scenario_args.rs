//! The scenario arguments that `kmpc run`, `simulate` and `dataset` share: the flags of the
//! simulated run ([`ScenarioArgs`], flattened into `run` and `simulate`), the robot preset, the
//! reference and the disturbance by name, and the reference's input-box check.
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use sim::{
    BicycleParams, DisturbanceConfig, DisturbanceScenario, InputLimits, PlantConfig,
    ReferenceConfig, RobotPreset, reference::parse_points_csv,
};
use std::path::Path;

/// The flags of `kmpc run` and `kmpc simulate` that set the simulated run: the reference, its
/// duration, the disturbance and the robot.
#[derive(Debug, Args)]
pub struct ScenarioArgs {
    /// circle, double-lane-change, square, figure-eight, or csv:PATH: a CSV of points whose
    /// header names the columns t, X, Y (any order; a file without a header is read as t,X,Y),
    /// passed through at their times by a centripetal Catmull–Rom curve timed by a monotone
    /// cubic (no overshoot at sparse corners; docs/design.md, "References").
    #[arg(long)]
    pub reference: String,
    /// Duration (s).
    #[arg(long, default_value_t = 20.0, allow_hyphen_values = true)]
    pub duration: f64,
    /// none, or paper (a random constant on [Ẋ, Ẏ, θ̇] from t = 0 that jumps at t = 9 s).
    #[arg(long, default_value = "none")]
    pub disturbance: String,
    /// Seed of the disturbance.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// The simulated robot: ideal (the default: exact pose, continuous heading, commands
    /// acting at once) or realistic (docs/design.md: pose noise σ = 1 cm and 0.01 rad, the
    /// heading wrapped, one step of command delay, lagging rate-limited actuators).
    #[arg(long, value_enum)]
    pub robot: Option<RobotArg>,
    /// Seed of the robot's measurement noise (`plant.seed`, default 0).
    #[arg(long)]
    pub robot_seed: Option<u64>,
}

impl ScenarioArgs {
    /// `--reference` resolved ([`reference_from_arg`]).
    pub fn reference_config(&self) -> Result<ReferenceConfig> {
        reference_from_arg(&self.reference)
    }

    /// `--disturbance` with `--seed` ([`disturbance_from_arg`]).
    pub fn disturbance_config(&self) -> Result<DisturbanceConfig> {
        disturbance_from_arg(&self.disturbance, self.seed)
    }

    /// `plant` with `--robot` and `--robot-seed` applied ([`robot_plant`]).
    pub fn plant(&self, plant: PlantConfig) -> Result<PlantConfig> {
        robot_plant(plant, self.robot, self.robot_seed)
    }
}

/// `--robot` of `kmpc run`, `simulate` and `dataset`: a preset of the robot's imperfections
/// (sim::RobotPreset).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RobotArg {
    /// Exact pose, continuous heading, commands acting at once and in full.
    Ideal,
    /// docs/design.md "A realistic robot": pose noise σ = 1 cm and 0.01 rad, the heading
    /// wrapped to (−π, π], one step of command delay, actuators lagging with τ = (0.2, 0.1) s
    /// and rate-limited to (2 m/s², 2 rad/s).
    Realistic,
}

impl RobotArg {
    /// The preset.
    pub fn preset(self) -> RobotPreset {
        match self {
            RobotArg::Ideal => RobotPreset::Ideal,
            RobotArg::Realistic => RobotPreset::Realistic,
        }
    }
}

/// `plant` with `--robot` (replacing the preset and every part a table set: the flag names
/// the whole robot) and `--robot-seed` applied, validated.
pub fn robot_plant(
    mut plant: PlantConfig,
    robot: Option<RobotArg>,
    seed: Option<u64>,
) -> Result<PlantConfig> {
    if let Some(r) = robot {
        plant = PlantConfig {
            robot: Some(r.preset()),
            measurement: None,
            delay: None,
            actuators: None,
            ..plant
        };
    }
    if let Some(s) = seed {
        plant.seed = s;
    }
    plant.validate().context("invalid `plant`")?;
    Ok(plant)
}

/// Resolves `circle`, … or `csv:PATH` to a reference configuration.
pub fn reference_from_arg(arg: &str) -> Result<ReferenceConfig> {
    if let Some(path) = arg.strip_prefix("csv:") {
        let text = std::fs::read_to_string(Path::new(path))
            .with_context(|| format!("cannot read reference CSV `{path}`"))?;
        let points = parse_points_csv(&text).with_context(|| format!("reference CSV `{path}`"))?;
        let cfg = ReferenceConfig::Points { points };
        cfg.validate()
            .with_context(|| format!("reference CSV `{path}`"))?;
        Ok(cfg)
    } else {
        Ok(ReferenceConfig::by_name(arg)?)
    }
}

/// Where `reference`, sampled as the controllers sample it (`Ts = 0.05 s`, the nominal
/// parameters, the default input box), asks for more speed or steering than the box gives over
/// `duration` s: one sentence each, with the time and the value.
pub fn input_box_warnings(reference: &ReferenceConfig, duration: f64) -> Result<Vec<String>> {
    if !(duration.is_finite() && (0.0..=1e5).contains(&duration)) {
        return Ok(Vec::new()); // the run's own check names --duration
    }
    Ok(reference.build()?.input_box_warnings(
        0.05,
        duration,
        &BicycleParams::nominal(),
        &InputLimits::default(),
    )?)
}

/// Resolves `none` / `paper` to a disturbance configuration.
pub fn disturbance_from_arg(arg: &str, seed: u64) -> Result<DisturbanceConfig> {
    Ok(match arg {
        "none" => DisturbanceConfig {
            scenario: DisturbanceScenario::None,
            seed,
            ..DisturbanceConfig::default()
        },
        "paper" => DisturbanceConfig::paper(seed),
        other => bail!("unknown disturbance `{other}` (allowed: none, paper)"),
    })
}
