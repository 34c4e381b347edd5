//! `kmpc run`: one closed loop in one process — the simulated plant (true parameters), a
//! reference, the controller (periodic MPC, APST-MPC, ESO-APST-MPC, or the physics NMPC
//! baseline) and a disturbance. Its presets and runners are in [`crate::scenario`], the
//! `--config` overlay in [`crate::overlay`], the figure's panels in [`crate::panels`].
use crate::overlay::{overlay_config_str, overlay_nmpc_config_str};
use crate::scenario::{
    ControllerKind, NmpcParams, Scenario, describe_controller, describe_nmpc, resolve_model,
    robot_actuation, robot_measurement_noise, simulate_nmpc_on, simulate_on,
};
use crate::scenario_args::ScenarioArgs;
use anyhow::{Context, Result, bail};
use apst_mpc::ClosedLoopRun;
use clap::Args;
use sim::{PlantConfig, ReferenceTrajectory};
use std::fmt::Write as _;
use std::path::PathBuf;

/// Options of `kmpc run`.
#[derive(Debug, Args)]
#[command(
    about = "Closed-loop tracking on the simulated robot: MPC, APST-MPC, ESO-APST-MPC or the \
             physics NMPC",
    after_long_help = "Closed-loop tracking in one process: the simulated robot (true parameters, hidden \
                  from the controller) starts at --start (default the origin, away from the \
                  reference, as in the paper's §5.2) and follows the reference with the chosen \
                  controller and lifted model; prints the tracking errors (world frame, the \
                  paper's x_e = X − X_r, y_e = Y − Y_r), the solves and the optimization times.\n\n\
                  The learned-model controllers (mpc, apst) weigh the robot's input [v, δ] and its \
                  rate, take their feed-forward and steady heading from the model, estimate the \
                  model's mismatch and the disturbance with the observer (offset-free prediction, \
                  the position part in the world and the robot's frame at once) and, between triggers, follow the plan with LQR feedback \
                  (docs/results.md, \"Tracking\").\n\n\
                  Models: --model default | paper-linear | deep-koopman | analytic | PATH. The \
                  built-in names are the files of the repository's models/ directory, built into \
                  the binary (kmpcd has the same ones: koopman::BuiltinModel); `analytic` is the \
                  Euler-step bilinear model of the nominal robot (L = 13). The model's dt must \
                  equal the controller's Ts (0.05 s).\n\n\
                  --config FILE.toml overlays keys of apst_mpc::ControllerConfig on the preset \
                  (a table `[trigger]` with `max_interval = 8`, say); --epsilon is applied last. \
                  Its table `[plant]` (sim::PlantConfig, as `[plant.sim]` of kmpcd.toml) sets \
                  the simulated robot: `robot = \"realistic\"`, or the parts one by one \
                  (`delay = 1`, `[plant.measurement]` with `position_std`, `heading_std`, \
                  `heading = \"wrapped\"`, `[plant.measurement.outliers]`, `[plant.actuators]` \
                  with `time_constant`, `rate_limit`), `seed`; --robot and --robot-seed \
                  override it. Every error and metric is of the robot's true pose; the \
                  controller sees the measured one (its heading made continuous at the \
                  input); the CSV holds both (X, Y, θ true; X_m, Y_m, θ_m measured).\n\n\
                  On a robot whose commands are delayed or whose actuators lag (--robot \
                  realistic, or `delay`, `[plant.actuators]`), the learned-model controllers \
                  (and the NMPC) model that actuation unless --config sets `[actuation]` itself \
                  (apst_mpc::ActuationConfig: `delay_steps`, `tau`, `rate`; \
                  docs/design.md#actuation): they plan from the state the commands in flight \
                  lead to and send the command that makes the lagging actuators reach the plan. \
                  --no-actuation-model turns that off, for the comparison.\n\n\
                  --controller nmpc is the physics baseline the learned controllers are compared \
                  with: a nonlinear MPC (SQP, single shooting, exact RK4 sensitivities, up to 3 \
                  QPs per step on Clarabel) on the kinematic bicycle itself, with the same Ts, \
                  horizon N = 25, input box and cost weights as the learned controllers; no \
                  --model. --nmpc-params nominal (default) gives it the nominal bicycle (ℓ = 0.50, \
                  ℓr = 0.25, K = 0), what the learned controllers' references assume; \
                  --nmpc-params plant gives it the simulated robot's true parameters (ℓ = 0.55, \
                  ℓr = 0.30, K = 0.05), an oracle only a simulation has, and its reference \
                  (feed-forward and heading) is then sampled for those parameters too. For nmpc \
                  --config overlays keys of apst_mpc::nmpc::NmpcConfig (ts, horizon, iterations, \
                  step_tolerance, substeps, [weights], [limits], [params], [solver]) on that \
                  default; e.g. the paper's weights: `[weights]` with `tracking = [0.6, 0.6, 1.0]`, \
                  `input = [0.5, 0.5]`, `terminal = [0.6, 0.6, 0.6]`, `input_rate = [0.0, 0.0]` \
                  (with a heading weight of 0.1 instead of 1.0 it lands on the external \
                  IPOPT NMPC of docs/design.md#yardsticks)."
)]
pub struct RunArgs {
    /// The reference, the duration, the disturbance and the simulated robot; `--config`'s
    /// `[plant]` robot is replaced by `--robot`.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// apst (self-triggered, the default), mpc (periodic), both with the offset-free observer;
    /// eso-apst (the paper's input compensation, eq. 41); mpc-no-observer and
    /// apst-no-observer (without the observer: the paper's baselines); or nmpc (the physics
    /// NMPC baseline, no learned model).
    #[arg(long, value_enum, default_value = "apst")]
    pub controller: ControllerKind,
    /// With --controller nmpc: the bicycle it believes, nominal or plant (the simulated robot's
    /// true parameters, an oracle; the reference is then sampled for them too). Default nominal.
    #[arg(long, value_enum)]
    pub nmpc_params: Option<NmpcParams>,
    /// With --controller nmpc, in simulation only: tell the NMPC the plant's true disturbance at
    /// each step (held over its horizon; the jump at 9 s is not known in advance): the
    /// yardstick of disturbance rejection.
    #[arg(long)]
    pub nmpc_oracle_disturbance: bool,
    /// ε of the self-trigger (eq. 37), in [0, 1); default 0.6.
    #[arg(long, allow_hyphen_values = true)]
    pub epsilon: Option<f64>,
    /// Do not give the learned-model controller the simulated robot's delay, lag and rate
    /// limits (by default it models them when --config sets no `[actuation]`).
    #[arg(long)]
    pub no_actuation_model: bool,
    /// Do not tell the observer the simulated robot's pose noise (by default a noisy robot's
    /// σ_p, σ_θ go to `[observer.eso] measurement_noise` when --config leaves it at zero,
    /// which also sets the gains of the pose filter in front of the controller,
    /// docs/design.md "The pose filter"); without it the measured pose is used as it is.
    #[arg(long)]
    pub no_noise_model: bool,
    /// default, paper-linear, deep-koopman, analytic, or a model file.
    #[arg(long)]
    pub model: Option<String>,
    /// Initial state "X,Y,θ".
    #[arg(long, default_value = "0,0,0", allow_hyphen_values = true)]
    pub start: String,
    /// Metrics marked "settled" ignore t < this (s).
    #[arg(long, default_value_t = 5.0, allow_hyphen_values = true)]
    pub settle_time: f64,
    /// TOML overlay on the preset's controller configuration.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write a figure: track, errors, triggers and horizon, solve times.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Write the per-step records as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

/// Parses "X,Y,θ".
pub fn parse_state(s: &str) -> Result<[f64; 3]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--start `{s}`: expected three numbers X,Y,θ"))?;
    match v.as_slice() {
        [x, y, t] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *t]),
        _ => bail!("--start `{s}`: expected three finite numbers X,Y,θ"),
    }
}

/// The `--config` file split into its `[plant]` table (the simulated robot) and the rest
/// (the controller's overlay, as TOML text); no file: the default plant and no overlay.
fn split_config(path: Option<&std::path::Path>) -> Result<(PlantConfig, Option<String>)> {
    let Some(path) = path else {
        return Ok((PlantConfig::default(), None));
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read controller configuration `{}`", path.display()))?;
    let mut table: toml::Table =
        toml::from_str(&text).with_context(|| format!("`{}` is not valid TOML", path.display()))?;
    let plant = match table.remove("plant") {
        Some(p) => p
            .try_into::<PlantConfig>()
            .with_context(|| format!("`[plant]` of `{}`", path.display()))?,
        None => PlantConfig::default(),
    };
    Ok((plant, Some(toml::to_string(&table)?)))
}

fn records_csv(run: &ClosedLoopRun) -> String {
    let mut s = String::from(
        "t,X,Y,θ,X_r,Y_r,θ_r,x_e,y_e,θ_e,cross_track,v,δ,solved,trigger,horizon,interval,status,\
         iterations,solve_time_s,feedback_gain_time_s,cost,d_hat_X,d_hat_Y,d_hat_θ,d_true_X,d_true_Y,d_true_θ,\
         X_m,Y_m,θ_m\n",
    );
    for r in &run.records {
        let p = &r.report;
        let d = p.disturbance.unwrap_or([f64::NAN; 3]);
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:?},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.t,
            r.state[0],
            r.state[1],
            r.state[2],
            r.reference[0],
            r.reference[1],
            r.reference[2],
            r.error[0],
            r.error[1],
            r.error[2],
            r.cross_track,
            p.u[0],
            p.u[1],
            u8::from(p.solved),
            p.trigger,
            p.horizon,
            p.interval,
            p.solver_status.name(),
            p.iterations,
            p.solve_time,
            p.feedback_gain_time,
            p.cost.unwrap_or(f64::NAN),
            d[0],
            d[1],
            d[2],
            r.true_disturbance[0],
            r.true_disturbance[1],
            r.true_disturbance[2],
            r.measured[0],
            r.measured[1],
            r.measured[2],
        );
    }
    s
}

/// What `kmpc run` prints about the controller and its model.
struct RunDescription {
    /// One line: the controller and its configuration.
    controller: String,
    /// The model's name (`default`, …, or `physics-nominal` / `physics-plant`).
    model: String,
    /// Where it came from.
    model_source: String,
    /// One line about the model.
    model_line: String,
    /// The configuration, as JSON.
    config: serde_json::Value,
    /// `--nmpc-params`, for nmpc.
    nmpc_params: Option<NmpcParams>,
    /// The simulated robot.
    plant: PlantConfig,
}

/// Runs `kmpc run`.
pub fn run(args: &RunArgs) -> Result<()> {
    let scenario = Scenario {
        reference: args.scenario.reference_config()?,
        disturbance: args.scenario.disturbance_config()?,
        start: parse_state(&args.start)?,
        duration: args.scenario.duration,
        settle_time: args.settle_time,
    };
    for w in crate::scenario_args::input_box_warnings(&scenario.reference, args.scenario.duration)?
    {
        eprintln!("kmpc run: warning: {w}");
    }
    let (plant, overlay) = split_config(args.config.as_deref())?;
    let plant = args.scenario.plant(plant)?;
    let name = args
        .config
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    let Some(mut config) = args.controller.preset(args.epsilon) else {
        return run_nmpc(args, &scenario, &plant, overlay.as_deref());
    };
    if args.nmpc_params.is_some() || args.nmpc_oracle_disturbance {
        bail!("--nmpc-params and --nmpc-oracle-disturbance apply to --controller nmpc only");
    }
    if let Some(text) = &overlay {
        config = overlay_config_str(&config, text, &name)?;
    }
    if let Some(e) = args.epsilon {
        config.trigger.epsilon = e;
    }
    if config.actuation.is_none() && !args.no_actuation_model {
        config.actuation = robot_actuation(&plant);
    }
    if config.observer.eso.measurement_noise == [0.0, 0.0] && !args.no_noise_model {
        config.observer.eso.measurement_noise = robot_measurement_noise(&plant);
    }
    config.validate().context("controller configuration")?;
    let model = resolve_model(args.model.as_deref(), config.ts)?;
    let (trajectory, result) = simulate_on(&plant, &scenario, &config, &model.model)?;
    let description = RunDescription {
        controller: describe_controller(args.controller.name(), &config),
        model: model.name.clone(),
        model_source: model.source.clone(),
        model_line: model.describe(),
        config: serde_json::to_value(&config)?,
        nmpc_params: None,
        plant,
    };
    print_run(args, &scenario, &trajectory, &result, &description)
}

/// `kmpc run --controller nmpc` on the robot of `plant`, with the overlay `overlay` (the
/// `--config` file without its `[plant]`).
fn run_nmpc(
    args: &RunArgs,
    scenario: &Scenario,
    plant: &PlantConfig,
    overlay: Option<&str>,
) -> Result<()> {
    if args.model.is_some() {
        bail!("--model does not apply to --controller nmpc (it predicts with the bicycle itself)");
    }
    if args.epsilon.is_some() {
        bail!("--epsilon does not apply to --controller nmpc (it solves every step)");
    }
    let which = args.nmpc_params.unwrap_or(NmpcParams::Nominal);
    let mut config = which.config();
    if let (Some(text), Some(path)) = (overlay, &args.config) {
        config = overlay_nmpc_config_str(&config, text, &path.display().to_string())?;
    }
    config.oracle_disturbance |= args.nmpc_oracle_disturbance;
    if config.actuation.is_none() && !args.no_actuation_model {
        config.actuation = robot_actuation(plant);
    }
    config.validate().context("NMPC configuration")?;
    let (trajectory, result) = simulate_nmpc_on(plant, scenario, &config)?;
    let p = &config.params;
    let description = RunDescription {
        controller: describe_nmpc(args.controller.name(), &config),
        model: format!("physics-{}", which.name()),
        model_source: format!("apst_mpc::nmpc on BicycleParams::{}()", which.name()),
        model_line: format!(
            "physics-{} (kinematic bicycle ℓ = {} m, ℓr = {} m, K = {}, RK4 × {}, dt = {} s; \
             reference sampled for it)",
            which.name(),
            p.wheelbase,
            p.rear_axle_distance,
            p.understeer_gain,
            config.substeps,
            config.ts
        ),
        config: serde_json::to_value(config)?,
        nmpc_params: Some(which),
        plant: *plant,
    };
    print_run(args, scenario, &trajectory, &result, &description)
}

/// The outputs of `kmpc run`: figure, CSV, and the summary as text or JSON.
fn print_run(
    args: &RunArgs,
    scenario: &Scenario,
    trajectory: &ReferenceTrajectory,
    result: &ClosedLoopRun,
    description: &RunDescription,
) -> Result<()> {
    let m = &result.metrics;
    if let Some(path) = &args.plot {
        let name = args.controller.name();
        let title = format!(
            "kmpc run: {}, {name}, model {}",
            args.scenario.reference, description.model
        );
        crate::panels::save_run_figure(path, &title, trajectory, m.steps, name, result)?;
    }
    if let Some(path) = &args.csv {
        crate::atomic_file::write_atomic(path, records_csv(result).as_bytes())?;
    }
    for w in m.warnings() {
        eprintln!("kmpc run: warning: {w}");
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "reference": args.scenario.reference,
                "controller": args.controller,
                "nmpc_params": description.nmpc_params,
                "model": description.model,
                "model_source": description.model_source,
                "disturbance": args.scenario.disturbance,
                "seed": args.scenario.seed,
                "duration_s": args.scenario.duration,
                "start": scenario.start,
                "robot": description.plant.robot_parts(),
                "plant": description.plant,
                "metrics": m,
                "final_state": result.final_state,
                "config": description.config,
            }))?
        );
    } else {
        println!(
            "{} for {} s on `{}`, disturbance {}, start {:?}",
            description.controller,
            args.scenario.duration,
            args.scenario.reference,
            args.scenario.disturbance,
            scenario.start
        );
        println!("model {}", description.model_line);
        let f = apst_mpc::closed_loop::format_metric;
        println!("robot {}", describe_robot(&description.plant));
        println!(
            "tracking (world frame):  max |x_e| {}, max |y_e| {}, position RMSE {}",
            f(m.max_abs_xe, 1.0, 4, "m"),
            f(m.max_abs_ye, 1.0, 4, "m"),
            f(m.rmse_position, 1.0, 4, "m")
        );
        println!(
            "after t = {} s:          max |x_e| {}, max |y_e| {}, position RMSE {}",
            m.settle_time,
            f(m.max_abs_xe_settled, 1.0, 4, "m"),
            f(m.max_abs_ye_settled, 1.0, 4, "m"),
            f(m.rmse_position_settled, 1.0, 4, "m")
        );
        println!(
            "solves {} of {} steps ({} attempts, {} fallbacks), mean horizon {}",
            m.solves,
            m.steps,
            m.solve_attempts,
            m.fallbacks,
            f(m.mean_horizon, 1.0, 1, "")
        );
        println!(
            "solve time: total {:.1} ms (optimization {:.1} ms, feedback gains {:.1} ms), p50 {}, p99 {}, max {}",
            m.total_solve_time * 1e3,
            m.total_optimization_time * 1e3,
            m.total_feedback_gain_time * 1e3,
            f(m.p50_solve_time, 1e3, 3, "ms"),
            f(m.p99_solve_time, 1e3, 3, "ms"),
            f(m.max_solve_time, 1e3, 3, "ms")
        );
        if let Some(p) = &args.plot {
            println!("figure: {}", p.display());
        }
    }
    Ok(())
}

/// One line about the simulated robot's imperfections.
fn describe_robot(plant: &PlantConfig) -> String {
    let p = plant.robot_parts();
    if p.is_ideal() {
        return "ideal (exact pose, continuous heading, commands acting at once)".into();
    }
    let m = &p.measurement;
    let a = &p.actuators;
    format!(
        "{}: pose noise σ_p = {} m, σ_θ = {} rad, heading {:?}, outliers p = {}; delay {} steps; \
         lag τ = {:?} s, rate limit {:?}; seed {}",
        plant.robot.map(|r| r.name()).unwrap_or("custom"),
        m.position_std,
        m.heading_std,
        m.heading,
        m.outliers.probability,
        p.delay,
        a.time_constant,
        a.rate_limit,
        plant.seed
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::overlay::{overlay_config, overlay_nmpc_config};
    use crate::scenario::*;
    use crate::scenario_args::{RobotArg, robot_plant};
    use apst_mpc::nmpc::NmpcConfig;
    use apst_mpc::{ControllerConfig, ObserverMode, Schedule};
    use sim::{BicycleParams, DisturbanceConfig, ReferenceConfig};

    /// One registry: `kmpc run --model NAME` and kmpcd's `[model] builtin = NAME` load the same
    /// bits (the first build's two registries could disagree after a model was regenerated).
    #[test]
    fn kmpc_and_kmpcd_resolve_the_same_builtin_models() {
        for builtin in koopman::BuiltinModel::ALL {
            let name = builtin.name();
            let cli = resolve_model(Some(name), 0.05).unwrap().model;
            let mut daemon_config = kmpcd::config::DaemonConfig::default();
            daemon_config.model.builtin = name.into();
            daemon_config.validate().unwrap();
            let (daemon, bytes) = kmpcd::tracker::load_model(&daemon_config).unwrap();
            assert_eq!(
                koopman::format::to_bytes(&cli),
                koopman::format::to_bytes(&daemon),
                "{name}"
            );
            assert_eq!(
                koopman::format::from_bytes(&bytes).unwrap(),
                daemon,
                "{name}"
            );
        }
        assert!(resolve_model(None, 0.05).unwrap().name == "default");
        let mut bad = kmpcd::config::DaemonConfig::default();
        bad.model.builtin = "magic".into();
        let e = bad.validate().unwrap_err().to_string();
        assert!(
            e.contains("model.builtin") && e.contains("deep-koopman"),
            "{e}"
        );
    }

    #[test]
    fn overlay_merges_tables_key_by_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        std::fs::write(
            &path,
            "[trigger]\nmax_interval = 8\n[observer]\nmode = \"offset-free\"\n",
        )
        .unwrap();
        let base = ControllerConfig::eso_apst(0.3);
        let c = overlay_config(&base, &path).unwrap();
        assert_eq!(c.trigger.max_interval, 8);
        assert_eq!(c.trigger.epsilon, 0.3, "kept from the preset");
        assert_eq!(c.observer.mode, ObserverMode::OffsetFree);
        assert_eq!(c.schedule, Schedule::SelfTriggered);
        std::fs::write(&path, "[trigger]\nmax_intervall = 8\n").unwrap();
        let e = format!("{:#}", overlay_config(&base, &path).unwrap_err());
        assert!(e.contains("max_intervall"), "{e}");
        std::fs::write(&path, "horizon = 0\n").unwrap();
        let e = format!("{:#}", overlay_config(&base, &path).unwrap_err());
        assert!(e.contains("horizon"), "{e}");
    }

    #[test]
    fn the_plant_table_and_the_robot_flag_configure_the_robot() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        std::fs::write(
            &path,
            "[plant]\nrobot = \"realistic\"\nseed = 3\n[plant.measurement]\nposition_std = 0.02\n\
             [trigger]\nmax_interval = 8\n",
        )
        .unwrap();
        let (plant, rest) = split_config(Some(&path)).unwrap();
        assert_eq!(plant.robot, Some(sim::RobotPreset::Realistic));
        assert_eq!(plant.seed, 3);
        let parts = plant.robot_parts();
        assert_eq!((parts.delay, parts.measurement.position_std), (1, 0.02));
        let c = overlay_config_str(&ControllerConfig::apst(0.6), &rest.unwrap(), "c").unwrap();
        assert_eq!(c.trigger.max_interval, 8);
        std::fs::write(&path, "[plant]\nrobott = \"realistic\"\n").unwrap();
        let e = format!("{:#}", split_config(Some(&path)).unwrap_err());
        assert!(e.contains("robott") && e.contains("[plant]"), "{e}");
        std::fs::write(&path, "[plant]\ndelay = 9\n").unwrap();
        let (plant, _) = split_config(Some(&path)).unwrap();
        let e = format!("{:#}", robot_plant(plant, None, None).unwrap_err());
        assert!(e.contains("plant.delay") && e.contains("0 ..= 5"), "{e}");
        // the flag names the whole robot; the seed flag sets the noise seed
        let p = robot_plant(plant, Some(RobotArg::Realistic), Some(5)).unwrap();
        assert_eq!(p.robot_parts(), sim::RobotPreset::Realistic.parts());
        assert_eq!(p.seed, 5);
        assert!(
            robot_plant(p, Some(RobotArg::Ideal), None)
                .unwrap()
                .is_ideal()
        );
        assert_eq!(split_config(None).unwrap(), (PlantConfig::default(), None));
    }

    #[test]
    fn the_realistic_robot_gives_the_controller_its_actuation() {
        let realistic = robot_plant(PlantConfig::default(), Some(RobotArg::Realistic), None);
        let a = robot_actuation(&realistic.unwrap()).unwrap();
        assert_eq!(
            (a.delay_steps, a.tau, a.rate),
            (1, [0.2, 0.1], Some([2.0, 2.0]))
        );
        assert_eq!(robot_actuation(&PlantConfig::default()), None);
        // noise alone is no actuation to model
        let noisy = PlantConfig {
            measurement: Some(sim::RobotPreset::Realistic.parts().measurement),
            ..PlantConfig::default()
        };
        assert_eq!(robot_actuation(&noisy), None);
        let text = describe_controller(
            "apst",
            &ControllerConfig {
                actuation: Some(a),
                ..ControllerConfig::apst(0.6)
            },
        );
        assert!(text.contains("actuation model d = 1"), "{text}");
    }

    /// The circle from the origin for 2 s, settled from 1 s, without a disturbance.
    fn two_second_circle() -> Scenario {
        Scenario {
            reference: ReferenceConfig::by_name("circle").unwrap(),
            disturbance: DisturbanceConfig::default(),
            start: [0.0; 3],
            duration: 2.0,
            settle_time: 1.0,
        }
    }

    #[test]
    fn under_the_preset_the_errors_are_of_the_true_pose_and_the_csv_has_both() {
        let config = ControllerKind::Apst.preset(None).unwrap();
        let model = resolve_model(Some("analytic"), config.ts).unwrap();
        let scenario = two_second_circle();
        let plant = robot_plant(PlantConfig::default(), Some(RobotArg::Realistic), None).unwrap();
        let (_, run) = simulate_on(&plant, &scenario, &config, &model.model).unwrap();
        for r in &run.records {
            assert_eq!(r.error[0], r.state[0] - r.reference[0]);
            assert!(r.measured[2] > -std::f64::consts::PI && r.measured[2] <= std::f64::consts::PI);
        }
        assert!(run.records.iter().all(|r| r.measured != r.state));
        let csv = records_csv(&run);
        assert!(csv.lines().next().unwrap().ends_with(",X_m,Y_m,θ_m"));
        let header = csv.lines().next().unwrap().split(',').count();
        assert_eq!(header, 31);
        assert_eq!(csv.lines().nth(1).unwrap().split(',').count(), header);
        let (_, ideal) = simulate(&scenario, &config, &model.model).unwrap();
        assert!(ideal.records.iter().all(|r| r.measured == r.state));
    }

    #[test]
    fn start_state_parsing() {
        assert_eq!(parse_state("0, -0.3,1.5").unwrap(), [0.0, -0.3, 1.5]);
        assert!(parse_state("1,2").is_err());
        assert!(parse_state("1,nan,2").is_err());
    }

    #[test]
    fn the_analytic_model_runs_a_short_loop() {
        let config = ControllerKind::Apst.preset(Some(0.3)).unwrap();
        let model = resolve_model(Some("analytic"), config.ts).unwrap();
        let scenario = two_second_circle();
        let (_, run) = simulate(&scenario, &config, &model.model).unwrap();
        assert_eq!(run.metrics.steps, 40);
        assert!(run.metrics.solves >= 1 && run.metrics.solves < 40);
        let csv = records_csv(&run);
        assert_eq!(csv.lines().count(), 41);
    }

    #[test]
    fn nmpc_runs_a_short_loop_and_its_overlay_is_checked() {
        assert!(ControllerKind::Nmpc.preset(None).is_none());
        let scenario = two_second_circle();
        for which in [NmpcParams::Nominal, NmpcParams::Plant] {
            let config = which.config();
            assert_eq!(config.params, which.params());
            let (trajectory, run) = simulate_nmpc(&scenario, &config).unwrap();
            assert_eq!(run.metrics.steps, 40);
            assert_eq!(run.metrics.solves, 40);
            assert_eq!(run.metrics.fallbacks, 0);
            assert_eq!(records_csv(&run).lines().count(), 41);
            // the reference is sampled for the NMPC's bicycle
            let expected = nmpc_reference_trajectory(&scenario.reference, &config, 2.0).unwrap();
            assert_eq!(trajectory, expected);
        }
        let (plant_ref, _) = simulate_nmpc(&scenario, &NmpcParams::Plant.config()).unwrap();
        let (nominal_ref, _) = simulate_nmpc(&scenario, &NmpcParams::Nominal.config()).unwrap();
        assert_ne!(plant_ref.points[0].input[1], nominal_ref.points[0].input[1]);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("n.toml");
        std::fs::write(
            &path,
            "iterations = 1\n[weights]\ntracking = [0.6, 0.6, 1.0]\n",
        )
        .unwrap();
        let c = overlay_nmpc_config(&NmpcParams::Plant.config(), &path).unwrap();
        assert_eq!(c.iterations, 1);
        assert_eq!(c.weights.tracking, [0.6, 0.6, 1.0]);
        assert_eq!(c.params, BicycleParams::plant(), "kept from the base");
        std::fs::write(&path, "substeps = 0\n").unwrap();
        let e = format!(
            "{:#}",
            overlay_nmpc_config(&NmpcConfig::default(), &path).unwrap_err()
        );
        assert!(e.contains("substeps"), "{e}");
        std::fs::write(&path, "[trigger]\nepsilon = 0.3\n").unwrap();
        let e = format!(
            "{:#}",
            overlay_nmpc_config(&NmpcConfig::default(), &path).unwrap_err()
        );
        assert!(e.contains("trigger"), "{e}");
    }
}
