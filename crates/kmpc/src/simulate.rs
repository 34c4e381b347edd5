//! `kmpc simulate`: the robot driven open loop by a reference's feed-forward input.
use crate::scenario_args::ScenarioArgs;
use anyhow::{Result, bail};
use clap::Args;
use sim::{BicycleParams, InputLimits, Plant, PlantConfig, Robot, wrap_angle};
use std::fmt::Write as _;
use std::path::PathBuf;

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
    /// The reference, the duration, the disturbance and the simulated robot.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Sample time in seconds.
    #[arg(long, default_value_t = 0.05, allow_hyphen_values = true)]
    pub dt: f64,
    /// Output CSV file.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `kmpc simulate`.
pub fn run(args: &SimulateArgs) -> Result<()> {
    if !(args.dt.is_finite() && args.dt > 0.0) {
        bail!(
            "--dt must be a positive number of seconds (got {})",
            args.dt
        );
    }
    if !(args.scenario.duration.is_finite() && args.scenario.duration > 0.0) {
        bail!(
            "--duration must be a positive number of seconds (got {})",
            args.scenario.duration
        );
    }
    let reference = args.scenario.reference_config()?;
    let disturbance = args.scenario.disturbance_config()?.build()?;
    let nominal = BicycleParams::nominal();
    let limits = InputLimits::default();
    let trajectory =
        reference
            .build()?
            .sample(args.dt, args.scenario.duration, &nominal, &limits)?;
    let plant_config = args.scenario.plant(PlantConfig::default())?;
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
