//! `kmpc simulate`: the robot driven open loop by a reference's feed-forward input.
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use sim::{
    BicycleParams, DisturbanceConfig, DisturbanceScenario, InputLimits, Plant, PlantConfig,
    ReferenceConfig, Robot, RobotPreset, reference::parse_points_csv, wrap_angle,
};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Options of `kmpc simulate`.
#[derive(Debug, Args)]
#[command(
    about = "Drive the simulated robot open loop with a reference's feed-forward input; write a CSV",
    after_long_help = "Drive the simulated robot (true parameters, hidden from the controller) with the \
                  feed-forward input u_r(t) of a reference, computed from the nominal model, \
                  starting on the reference. The gap between the columns X,Y,θ and X_r,Y_r,θ_r \
                  shows the model mismatch (and the disturbance, if any) that feedback must \
                  remove. Columns: t,X,Y,θ,v,δ,X_r,Y_r,θ_r,X_m,Y_m,θ_m (X, Y, θ: the true \
                  pose; v, δ: the actuators' values, the input the wheels see; X_m, Y_m, θ_m: \
                  the pose the robot reports). With --robot realistic the commands arrive a \
                  step late through lagging actuators and the reported pose is noisy, its \
                  heading wrapped."
)]
pub struct SimulateArgs {
    /// circle, double-lane-change, square, figure-eight, or csv:PATH: a CSV of points whose
    /// header names the columns t, X, Y (any order; a file without a header is read as t,X,Y),
    /// passed through at their times by a centripetal Catmull–Rom curve timed by a monotone
    /// cubic (no overshoot at sparse corners; docs/design.md, "References").
    #[arg(long)]
    pub reference: String,
    /// Duration in seconds.
    #[arg(long, default_value_t = 20.0, allow_hyphen_values = true)]
    pub duration: f64,
    /// Sample time in seconds.
    #[arg(long, default_value_t = 0.05, allow_hyphen_values = true)]
    pub dt: f64,
    /// Disturbance: none, or paper (a random constant from t = 0 that jumps at t = 9 s).
    #[arg(long, default_value = "none")]
    pub disturbance: String,
    /// Seed of the disturbance.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// The simulated robot: ideal (default) or realistic (docs/design.md).
    #[arg(long, value_enum)]
    pub robot: Option<RobotArg>,
    /// Seed of the robot's measurement noise.
    #[arg(long)]
    pub robot_seed: Option<u64>,
    /// Output CSV file.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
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

/// Runs `kmpc simulate`.
pub fn run(args: &SimulateArgs) -> Result<()> {
    if !(args.dt.is_finite() && args.dt > 0.0) {
        bail!(
            "--dt must be a positive number of seconds (got {})",
            args.dt
        );
    }
    if !(args.duration.is_finite() && args.duration > 0.0) {
        bail!(
            "--duration must be a positive number of seconds (got {})",
            args.duration
        );
    }
    let reference = reference_from_arg(&args.reference)?;
    let disturbance = disturbance_from_arg(&args.disturbance, args.seed)?.build()?;
    let nominal = BicycleParams::nominal();
    let limits = InputLimits::default();
    let trajectory = reference
        .build()?
        .sample(args.dt, args.duration, &nominal, &limits)?;
    let plant_config = robot_plant(PlantConfig::default(), args.robot, args.robot_seed)?;
    let plant = Plant::new(plant_config, args.dt)?.with_disturbance(disturbance);
    let mut robot = Robot::new(plant, trajectory.points[0].state);

    let mut csv = String::with_capacity(trajectory.len() * 128);
    csv.push_str("t,X,Y,θ,v,δ,X_r,Y_r,θ_r,X_m,Y_m,θ_m\n");
    let (mut max_pos, mut max_head) = (0.0f64, 0.0f64);
    for r in &trajectory.points {
        let (x, y) = (robot.state(), robot.measured());
        // the step from k (past the last row too, for its input): the actuators' new value is
        // the input the wheels see over it
        robot.step(&r.input, r.t);
        let applied = robot.actuators();
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            r.t,
            x[0],
            x[1],
            x[2],
            applied[0],
            applied[1],
            r.state[0],
            r.state[1],
            r.state[2],
            y[0],
            y[1],
            y[2]
        );
        max_pos = max_pos.max(((x[0] - r.state[0]).powi(2) + (x[1] - r.state[1]).powi(2)).sqrt());
        max_head = max_head.max(wrap_angle(x[2] - r.state[2]).abs());
    }
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty())
        && !parent.is_dir()
    {
        bail!(
            "cannot write `{}`: directory `{}` does not exist",
            args.out.display(),
            parent.display()
        );
    }
    crate::atomic_file::write_atomic(&args.out, csv.as_bytes())?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "out": args.out,
                "samples": trajectory.len(),
                "max_position_error_m": max_pos,
                "max_heading_error_rad": max_head,
            })
        );
    } else {
        println!(
            "wrote {} samples to {}; open-loop drift from the reference: max {:.3} m, {:.3} rad",
            trajectory.len(),
            args.out.display(),
            max_pos,
            max_head
        );
    }
    Ok(())
}
