//! `kmpc model fit | eval | show`: make, measure and inspect lifted (Koopman) models.
use crate::dataset_files::{FAR_TEST_FILE, read_far_test, read_split};
use crate::model_file;
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use koopman::edmd::{self, DictionaryConfig, EdmdConfig, Estimator, OutputMap, Regressors};
use koopman::eval::{RolloutMetrics, evaluate};
use koopman::linearize::{LinearizationConfig, linearize};
use koopman::{InputMap, KoopmanModel, Structure};
use sim::{BicycleParams, Dataset, Input, Split, State};

/// The sample time of the analytic built-in model when a command reads it by name.
const DEFAULT_TS: f64 = 0.05;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::robot_log_args::{ActuationArgs, SmoothArgs};

/// The `kmpc model` subcommands.
#[derive(Debug, Subcommand)]
pub enum ModelArgs {
    /// Fit a model (local linearization, EDMD or bilinear EDMD) and write a model file.
    Fit(FitArgs),
    /// Open-loop multi-step accuracy on the test split (Table 3), one row per model.
    Eval(EvalArgs),
    /// Print a model's (built-in or file) kind, dimensions, structure, input map, spectral radius and origin.
    Show(ShowArgs),
}

/// How to make the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// Jacobians of the nominal bicycle at (x0, u0), exact zero-order hold; z = [X, Y, θ, 1].
    Linearized,
    /// EDMD, z⁺ = A z + B w (paper eqs. 5–8).
    Edmd,
    /// Bilinear EDMD, z⁺ = A z + B w + Σ wᵢ Nᵢ z (docs/design.md#bilinear).
    BilinearEdmd,
}

/// Parts of the EDMD dictionary after X, Y, θ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DictionaryPart {
    /// sin kθ, cos kθ for k = 1..=--harmonics (the default: heading only, docs/design.md#symmetry).
    Heading,
    /// The constant 1.
    Constant,
    /// All monomials Xᵃ Yᵇ θᶜ of total degree 2..=--degree.
    Monomials,
    /// --rbf-count Gaussian RBFs with centres drawn (--seed) in the training data's bounding box.
    Rbf,
}

/// Regressor choice (see `koopman::edmd`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RegressorsArg {
    /// X, Y, θ only as the identity part of z; their rows fitted as increments.
    Features,
    /// Every row regressed on all of z (eq. 7 as written).
    All,
}

/// `--estimator` of `kmpc model fit`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EstimatorArg {
    /// Least squares (eq. 7).
    LeastSquares,
    /// Instrumental variables: the regressors built from the pose of the step before as
    /// instruments (consistent under white pose noise, where least squares is biased).
    InstrumentalVariables,
}

/// How C is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OutputArg {
    /// Exact selection of X, Y, θ (they are features).
    Selection,
    /// C = X H† (eq. 8).
    LeastSquares,
}

/// `--input-map` of `kmpc model fit`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum InputMapArg {
    /// w = [v, v tan δ / ℓ].
    SpeedYawRate,
    /// w = [v cos β, v cos β tan δ / ℓ], β = atan(ℓr tan δ / ℓ).
    RearSpeedYawRate,
}

/// Options of `kmpc model fit`.
#[derive(Debug, Args)]
#[command(
    after_long_help = "Fit a lifted model on DIR/train.npz and write it as a model file \
    (docs/model-format.md).\n\n\
    linearized: Jacobians of the nominal bicycle at --x0/--u0 (u0 defaults to the mean training \
    input), discretized exactly at the data's dt. edmd / bilinear-edmd: [A B (N)] = V Gᵀ (G Gᵀ)† \
    over every consecutive pair within a trajectory, with an SVD pseudo-inverse and an optional \
    ridge. --input-map makes the model's input w = [v, v tan δ / ℓ] (ℓ nominal) instead of \
    u = [v, δ]; --input-map rear-speed-yaw-rate makes it w = [v cos β, v cos β tan δ / ℓ] \
    (β = atan(ℓr tan δ / ℓ), ℓ and ℓr nominal: the rear axle's speed and the yaw rate), with \
    which the kinematic bicycle is exactly bilinear in [cos θ, sin θ] × w (EDMD methods only).\n\n\
    A robot's own log (kmpc dataset --robot realistic, an imported CSV) holds the measured, noisy \
    poses and the commands sent. --actuation realistic (or --command-delay, --actuator-lag, \
    --actuator-rate) replays the commands through the robot's delay, lag and rate limit and fits \
    on the actuators' values that acted, which is the model the controller's actuation model \
    wants (docs/design.md#actuation); the log must start at a standstill. --smooth W smooths \
    each trajectory's poses with a Savitzky-Golay filter (window W, degree --smooth-order) \
    before the fit: least squares on noisy poses is biased (errors in variables), and the \
    offline fit may look ahead; --estimator instrumental-variables instead uses the regressors \
    of the step before as instruments. Give `kmpc model eval` the same --actuation."
)]
pub struct FitArgs {
    /// Method.
    #[arg(long, value_enum)]
    pub method: Method,
    /// Data set directory (reads DIR/train.npz; for `linearized` only dt and the mean input).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Output model file (e.g. models/edmd.safetensors).
    #[arg(long)]
    pub out: PathBuf,
    /// The model's input map: speed-yaw-rate (w = [v, v tan δ / ℓ], the default of a bare
    /// --input-map) or rear-speed-yaw-rate (w = [v cos β, v cos β tan δ / ℓ]), with the
    /// nominal bicycle's ℓ, ℓr. Without the flag, w = u = [v, δ].
    #[arg(long, value_enum, num_args = 0..=1, default_missing_value = "speed-yaw-rate")]
    pub input_map: Option<InputMapArg>,
    /// Dictionary parts after X, Y, θ (comma separated).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "heading")]
    pub dictionary: Vec<DictionaryPart>,
    /// Heading harmonics K of the `heading` part.
    #[arg(long, default_value_t = 2)]
    pub harmonics: u32,
    /// Highest total degree of the `monomials` part.
    #[arg(long, default_value_t = 2)]
    pub degree: u32,
    /// Number of RBFs of the `rbf` part.
    #[arg(long, default_value_t = 50)]
    pub rbf_count: usize,
    /// RBF width σ.
    #[arg(long, default_value_t = 2.0)]
    pub rbf_width: f64,
    /// Seed of the RBF centres.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Regressors.
    #[arg(long, value_enum, default_value = "features")]
    pub regressors: RegressorsArg,
    /// How C is found (default: selection when X, Y, θ are features).
    #[arg(long, value_enum)]
    pub output: Option<OutputArg>,
    /// How the regression is solved (EDMD methods; instrumental-variables for noisy poses).
    #[arg(long, value_enum, default_value = "least-squares")]
    pub estimator: EstimatorArg,
    /// Ridge λ ≥ 0 on the unit-scaled Gram matrix.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub ridge: f64,
    /// Relative singular-value cut-off of the pseudo-inverse.
    #[arg(long, default_value_t = 1e-12, allow_hyphen_values = true)]
    pub rcond: f64,
    /// Threads for the moments (the result does not depend on it).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Operating state X,Y,θ of the linearization.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub x0: Option<Vec<f64>>,
    /// Operating input v,δ of the linearization (default: the mean training input).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub u0: Option<Vec<f64>>,
    /// Sample time (s) of a linearization made without --data.
    #[arg(long)]
    pub dt: Option<f64>,
    /// The robot's actuation to reconstruct from the commands.
    #[command(flatten)]
    pub actuation: ActuationArgs,
    /// Smoothing of the measured poses.
    #[command(flatten)]
    pub smooth: SmoothArgs,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Options of `kmpc model eval`.
#[derive(Debug, Args)]
#[command(
    after_long_help = "Open-loop multi-step prediction on DIR/test.npz (and DIR/far_test.npz \
    when present): from each trajectory's first state the model is lifted once and rolled out \
    under the recorded inputs. Reports the RMSE of the heading (Table 3's metric, eq. 49) and of \
    X and Y over steps 1..=H and over the first --short-horizon steps, one row per model and set. \
    With --actuation (as given to `kmpc model fit`) the recorded commands are replayed through \
    the robot's actuation model first and the models are driven by the actuators' values; to \
    measure against the true poses of a noisy robot, evaluate on a data set of the same robot \
    with its measurement noise off (docs/results.md, Table 3)."
)]
pub struct EvalArgs {
    /// Model: a built-in name (default, paper-linear, deep-koopman, analytic, realistic) or a file
    /// (repeat for several).
    #[arg(long, required = true)]
    pub model: Vec<PathBuf>,
    /// Data set directory.
    #[arg(long)]
    pub data: PathBuf,
    /// Steps predicted (default: the whole trajectory).
    #[arg(long)]
    pub horizon: Option<usize>,
    /// The shorter horizon (the MPC's).
    #[arg(long, default_value_t = 25)]
    pub short_horizon: usize,
    /// Skip the far-from-origin test set.
    #[arg(long)]
    pub no_far: bool,
    /// Threads (the result does not depend on it).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// The robot's actuation to reconstruct from the commands.
    #[command(flatten)]
    pub actuation: ActuationArgs,
    /// Print the rows as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Options of `kmpc model show`.
#[derive(Debug, Args)]
pub struct ShowArgs {
    /// Model: a built-in name (default, paper-linear, deep-koopman, analytic, realistic) or a file.
    pub model: PathBuf,
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `kmpc model …`.
pub fn run(args: &ModelArgs) -> Result<()> {
    match args {
        ModelArgs::Fit(a) => fit(a),
        ModelArgs::Eval(a) => eval(a),
        ModelArgs::Show(a) => show(a),
    }
}

fn spinner(msg: String) -> ProgressBar {
    let bar = ProgressBar::new_spinner();
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg} ({elapsed})").expect("valid template"),
    );
    bar.set_message(msg);
    bar.enable_steady_tick(Duration::from_millis(120));
    bar
}

fn read_train(dir: &Path) -> Result<Dataset> {
    read_split(dir, Split::Train)
        .with_context(|| format!("reading the training split of `{}`", dir.display()))
}

/// The training split as the fit sees it: the actuators' values reconstructed and the poses
/// smoothed where the options say so.
fn prepared_train(args: &FitArgs, dir: &Path) -> Result<Dataset> {
    let data = args.actuation.apply(read_train(dir)?)?;
    args.smooth.apply(data)
}

fn vector<const N: usize>(name: &str, v: &Option<Vec<f64>>) -> Result<Option<[f64; N]>> {
    match v {
        None => Ok(None),
        Some(v) => match <[f64; N]>::try_from(v.as_slice()) {
            Ok(a) => Ok(Some(a)),
            Err(_) => bail!(
                "--{name} needs {N} comma-separated numbers, got {}",
                v.len()
            ),
        },
    }
}

fn mean_input(d: &Dataset) -> Input {
    let mut s = Input::zeros();
    for c in d.u.chunks_exact(2) {
        s += Input::new(c[0], c[1]);
    }
    s / (d.u.len() / 2).max(1) as f64
}

fn bounding_box(d: &Dataset) -> [[f64; 2]; 3] {
    let mut b = [[f64::INFINITY, f64::NEG_INFINITY]; 3];
    for c in d.x.chunks_exact(3) {
        for i in 0..3 {
            b[i][0] = b[i][0].min(c[i]);
            b[i][1] = b[i][1].max(c[i]);
        }
    }
    b
}

fn fit(args: &FitArgs) -> Result<()> {
    let started = Instant::now();
    let actuation = args.actuation.describe()?;
    let smoother = args.smooth.smoother()?;
    let data = args
        .data
        .as_deref()
        .map(|d| prepared_train(args, d))
        .transpose()?;
    let mut model = match args.method {
        Method::Linearized => fit_linearized(args, data.as_ref())?,
        Method::Edmd | Method::BilinearEdmd => fit_edmd(args, data.as_ref())?,
    };
    let method = match args.method {
        Method::Linearized => "linearized",
        Method::Edmd => "edmd",
        Method::BilinearEdmd => "bilinear-edmd",
    };
    let p = &mut model.provenance;
    p.insert("method".into(), method.into());
    p.insert("tool".into(), format!("kmpc {}", env!("CARGO_PKG_VERSION")));
    p.insert(
        "input_map".into(),
        input_map_arg_name(args.input_map).into(),
    );
    if let Some(d) = &args.data {
        p.insert("data".into(), d.display().to_string());
    }
    p.insert("actuation".into(), actuation);
    if let Some(s) = smoother {
        p.insert(
            "smoothing".into(),
            format!("Savitzky-Golay, window {}, degree {}", s.window(), s.order),
        );
    }
    let seconds = started.elapsed().as_secs_f64();
    model_file::save(&args.out, &model)?;
    report_fit(args, &model, method, seconds);
    Ok(())
}

/// The local linearization (SPEC §2) at `--x0`/`--u0`, or at the data's mean input.
fn fit_linearized(args: &FitArgs, data: Option<&Dataset>) -> Result<KoopmanModel> {
    let dt = match (&data, args.dt) {
        (_, Some(dt)) => dt,
        (Some(d), None) => d.dt,
        (None, None) => bail!("linearized: give --data DIR (for dt and u0) or --dt"),
    };
    let x0 = vector::<3>("x0", &args.x0)?
        .map(State::from)
        .unwrap_or_else(State::zeros);
    let u0 = match (vector::<2>("u0", &args.u0)?, &data) {
        (Some(u), _) => Input::from(u),
        (None, Some(d)) => mean_input(d),
        (None, None) => bail!("linearized without --data needs --u0 v,δ"),
    };
    let cfg = LinearizationConfig {
        x0,
        u0,
        dt,
        params: BicycleParams::nominal(),
        input_map: match args.input_map {
            None => false,
            Some(InputMapArg::SpeedYawRate) => true,
            Some(InputMapArg::RearSpeedYawRate) => bail!(
                "--method linearized takes --input-map speed-yaw-rate only \
                 (rear-speed-yaw-rate is for the EDMD methods)"
            ),
        },
    };
    linearize(&cfg).context("linearization")
}

/// EDMD (linear or bilinear) on the dictionary that `--dictionary` names.
fn fit_edmd(args: &FitArgs, data: Option<&Dataset>) -> Result<KoopmanModel> {
    let Some(data) = data else {
        bail!("{:?} needs --data DIR", args.method);
    };
    let mut dictionary = DictionaryConfig {
        harmonics: 0,
        ..Default::default()
    };
    for part in &args.dictionary {
        match part {
            DictionaryPart::Heading => dictionary.harmonics = args.harmonics,
            DictionaryPart::Constant => dictionary.constant = true,
            DictionaryPart::Monomials => dictionary.monomial_degree = args.degree,
            DictionaryPart::Rbf => {
                dictionary.rbf_count = args.rbf_count;
                dictionary.rbf_width = args.rbf_width;
                dictionary.rbf_seed = args.seed;
                dictionary.rbf_bounds = bounding_box(data);
            }
        }
    }
    let cfg = EdmdConfig {
        dictionary,
        structure: if args.method == Method::BilinearEdmd {
            Structure::Bilinear
        } else {
            Structure::Linear
        },
        input_map: input_map_of(args.input_map),
        regressors: match args.regressors {
            RegressorsArg::Features => Regressors::Features,
            RegressorsArg::All => Regressors::All,
        },
        output: match args.output {
            None => OutputMap::Auto,
            Some(OutputArg::Selection) => OutputMap::Selection,
            Some(OutputArg::LeastSquares) => OutputMap::LeastSquares,
        },
        estimator: match args.estimator {
            EstimatorArg::LeastSquares => Estimator::LeastSquares,
            EstimatorArg::InstrumentalVariables => Estimator::InstrumentalVariables,
        },
        ridge: args.ridge,
        rcond: args.rcond,
        threads: args.threads,
    };
    let bar = spinner(format!(
        "fitting on {} trajectories × {} steps",
        data.n, data.steps
    ));
    let model = edmd::fit(&cfg, data).context("EDMD fit")?;
    bar.finish_and_clear();
    Ok(model)
}

/// Prints what `kmpc model fit` wrote, as text or `--json`.
fn report_fit(args: &FitArgs, model: &KoopmanModel, method: &str, seconds: f64) {
    let rho = model.spectral_radius();
    if args.json {
        let s = serde_json::json!({
            "out": args.out,
            "method": method,
            "lifted_dim": model.lifted_dim(),
            "structure": model.structure().name(),
            "input_map": input_map_arg_name(args.input_map),
            "dt": model.dt,
            "spectral_radius": rho,
            "samples": model.provenance.get("samples").and_then(|s| s.parse::<u64>().ok()),
            "seconds": seconds,
        });
        println!("{s}");
    } else {
        println!(
            "wrote {} ({method}, L = {}, {}, input map {}, dt = {} s, ρ(A) = {:.6}) in {:.2} s",
            args.out.display(),
            model.lifted_dim(),
            model.structure().name(),
            input_map_name(model),
            model.dt,
            rho,
            seconds
        );
    }
}

fn input_map_name(m: &KoopmanModel) -> String {
    match m.input_map {
        InputMap::Identity => "none (w = [v, δ])".into(),
        InputMap::SpeedYawRate { wheelbase } => format!("w = [v, v tan δ / ℓ], ℓ = {wheelbase} m"),
        InputMap::RearSpeedYawRate {
            wheelbase,
            rear_axle_distance,
        } => format!(
            "w = [v cos β, v cos β tan δ / ℓ], β = atan(ℓr tan δ / ℓ), ℓ = {wheelbase} m, \
             ℓr = {rear_axle_distance} m"
        ),
    }
}

/// The map of `--input-map`, with the nominal bicycle's parameters.
fn input_map_of(arg: Option<InputMapArg>) -> InputMap {
    let nominal = BicycleParams::nominal();
    match arg {
        None => InputMap::Identity,
        Some(InputMapArg::SpeedYawRate) => InputMap::speed_yaw_rate(&nominal),
        Some(InputMapArg::RearSpeedYawRate) => InputMap::rear_speed_yaw_rate(&nominal),
    }
}

/// `--input-map`'s value as written (`none` without the flag), for the provenance and JSON.
fn input_map_arg_name(arg: Option<InputMapArg>) -> &'static str {
    match arg {
        None => "none",
        Some(InputMapArg::SpeedYawRate) => "speed-yaw-rate",
        Some(InputMapArg::RearSpeedYawRate) => "rear-speed-yaw-rate",
    }
}

#[derive(serde::Serialize)]
struct Row {
    model: String,
    set: &'static str,
    #[serde(flatten)]
    metrics: RolloutMetrics,
    heading_rmse: f64,
    x_rmse: f64,
    y_rmse: f64,
    heading_rmse_short: f64,
    x_rmse_short: f64,
    y_rmse_short: f64,
}

fn eval(args: &EvalArgs) -> Result<()> {
    let models = args
        .model
        .iter()
        .map(|p| {
            model_file::load_named(p, DEFAULT_TS, model_file::DEFAULT_HORIZON).map(|(m, _)| (p, m))
        })
        .collect::<Result<Vec<_>>>()?;
    args.actuation.model()?;
    let test = args.actuation.apply(read_split(&args.data, Split::Test)?)?;
    let mut sets = vec![("test", test)];
    let far_path = args.data.join(FAR_TEST_FILE);
    if !args.no_far && far_path.exists() {
        sets.push((
            "far-test",
            args.actuation.apply(read_far_test(&args.data)?)?,
        ));
    }
    let mut rows = Vec::new();
    for (path, model) in &models {
        for (set, data) in &sets {
            let horizon = args.horizon.unwrap_or(data.steps);
            let bar = spinner(format!("{} on {set}", path.display()));
            let m = evaluate(model, data, horizon, args.short_horizon, args.threads).with_context(
                || {
                    format!(
                        "evaluating `{}` on the {set} set of `{}`",
                        path.display(),
                        args.data.display()
                    )
                },
            )?;
            bar.finish_and_clear();
            rows.push(Row {
                model: path.display().to_string(),
                set,
                metrics: m,
                heading_rmse: m.rmse[2],
                x_rmse: m.rmse[0],
                y_rmse: m.rmse[1],
                heading_rmse_short: m.rmse_short[2],
                x_rmse_short: m.rmse_short[0],
                y_rmse_short: m.rmse_short[1],
            });
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    let width = rows.iter().map(|r| r.model.len()).max().unwrap_or(5).max(5);
    let (h, hs) = rows
        .first()
        .map(|r| (r.metrics.horizon, r.metrics.short_horizon))
        .unwrap_or((0, 0));
    println!(
        "{:width$}  {:8}  {:>10} {:>9} {:>9}  {:>10} {:>9} {:>9}",
        "model",
        "set",
        format!("θ@{h} rad"),
        format!("X@{h} m"),
        format!("Y@{h} m"),
        format!("θ@{hs} rad"),
        format!("X@{hs} m"),
        format!("Y@{hs} m"),
    );
    for r in &rows {
        println!(
            "{:width$}  {:8}  {:>10.4} {:>9.4} {:>9.4}  {:>10.4} {:>9.4} {:>9.4}",
            r.model,
            r.set,
            r.heading_rmse,
            r.x_rmse,
            r.y_rmse,
            r.heading_rmse_short,
            r.x_rmse_short,
            r.y_rmse_short
        );
    }
    println!(
        "RMSE over all steps 1..=H of every trajectory, open loop from its first state (θ: Table 3, eq. 49)"
    );
    Ok(())
}

fn show(args: &ShowArgs) -> Result<()> {
    let (m, _) = model_file::load_named(&args.model, DEFAULT_TS, model_file::DEFAULT_HORIZON)?;
    let rho = m.spectral_radius();
    let (obs, layers) = match &m.observables {
        koopman::Observables::Dictionary(f) => {
            (format!("dictionary of {} features", f.len()), None)
        }
        koopman::Observables::Encoder { net, input, .. } => (
            format!("encoder reading {input:?}, {:?}", net.activation),
            Some(net.widths()),
        ),
    };
    let decoder = m.decoder.as_ref().map(|d| d.widths());
    if args.json {
        let observables = match &m.observables {
            koopman::Observables::Dictionary(f) => {
                serde_json::json!({"type": "dictionary", "features": f})
            }
            koopman::Observables::Encoder { input, net, .. } => serde_json::json!({
                "type": "encoder", "input": input, "activation": net.activation, "layers": layers,
            }),
        };
        let s = serde_json::json!({
            "model": args.model,
            "kind": m.kind.name(),
            "structure": m.structure().name(),
            "lifted_dim": m.lifted_dim(),
            "state_dim": 3,
            "input_dim": m.input_dim(),
            "input_map": m.input_map,
            "observables": observables,
            "decoder_layers": decoder,
            "spectral_radius": rho,
            "dt": m.dt,
            "provenance": m.provenance,
        });
        println!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(());
    }
    println!("model            {}", args.model.display());
    println!("kind             {}", m.kind.name());
    println!("structure        {}", m.structure().name());
    println!(
        "dimensions       n = 3, m = {}, L = {}",
        m.input_dim(),
        m.lifted_dim()
    );
    println!("observables      {obs}");
    if let Some(l) = layers {
        println!("encoder layers   {l:?}");
    }
    if let Some(d) = decoder {
        println!("decoder layers   {d:?}");
    }
    println!("input map        {}", input_map_name(&m));
    println!("spectral radius  ρ(A) = {rho:.6}");
    println!("dt               {} s", m.dt);
    for (k, v) in &m.provenance {
        println!("provenance       {k} = {v}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::dataset_files::{split_path, write_dataset};
    use crate::{Cli, run};
    use clap::Parser;
    use sim::{DatasetConfig, Split, dataset};
    use std::path::Path;

    fn kmpc(args: &[&str]) -> anyhow::Result<()> {
        let mut all = vec!["kmpc", "model"];
        all.extend_from_slice(args);
        run(Cli::try_parse_from(all)?)
    }

    fn small_data(dir: &Path, dt: f64) {
        let cfg = DatasetConfig {
            trajectories: 60,
            steps: 30,
            dt,
            ..DatasetConfig::default()
        };
        let data = dataset::generate(&cfg, &|_| {}).unwrap();
        let splits = dataset::split(&data, &cfg);
        for s in Split::ALL {
            write_dataset(&split_path(dir, s), splits.get(s), 0).unwrap();
        }
    }

    fn err(args: &[&str]) -> String {
        format!("{:#}", kmpc(args).unwrap_err())
    }

    #[test]
    fn fit_eval_show_every_method() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().to_str().unwrap();
        small_data(dir.path(), 0.05);
        let mut models = Vec::new();
        for (name, extra) in [
            ("lin", vec!["--method", "linearized"]),
            (
                "lin-map",
                vec!["--method", "linearized", "--input-map", "--x0", "1,-2,0.5"],
            ),
            (
                "edmd",
                vec!["--method", "edmd", "--harmonics", "3", "--ridge", "1e-9"],
            ),
            ("bil", vec!["--method", "bilinear-edmd", "--input-map"]),
            (
                "rbf",
                vec![
                    "--method",
                    "edmd",
                    "--dictionary",
                    "heading,rbf,constant",
                    "--rbf-count",
                    "5",
                    "--regressors",
                    "all",
                ],
            ),
            (
                "mono",
                vec![
                    "--method",
                    "edmd",
                    "--dictionary",
                    "monomials",
                    "--regressors",
                    "all",
                    "--output",
                    "least-squares",
                ],
            ),
        ] {
            let out = dir.path().join(format!("{name}.safetensors"));
            let out = out.to_str().unwrap().to_string();
            let mut args = vec!["fit", "--data", d, "--out", &out, "--json"];
            args.extend(extra);
            kmpc(&args).unwrap();
            let m = crate::model_file::load(Path::new(&out)).unwrap();
            assert_eq!(m.dt, 0.05);
            kmpc(&["show", &out]).unwrap();
            kmpc(&["show", &out, "--json"]).unwrap();
            models.push(out);
        }
        let mut args = vec!["eval", "--data", d, "--horizon", "20"];
        for m in &models {
            args.extend(["--model", m.as_str()]);
        }
        kmpc(&args).unwrap();
        args.push("--json");
        kmpc(&args).unwrap();
    }

    #[test]
    fn bad_input_gives_errors_naming_the_file_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().to_str().unwrap();
        small_data(dir.path(), 0.05);
        let out = dir.path().join("m.safetensors");
        let m = out.to_str().unwrap();
        // missing data set
        let e = err(&[
            "fit",
            "--method",
            "edmd",
            "--data",
            "/nonexistent/dir",
            "--out",
            m,
        ]);
        assert!(e.contains("/nonexistent/dir"), "{e}");
        // linearized without data or dt
        let e = err(&["fit", "--method", "linearized", "--out", m]);
        assert!(e.contains("--dt"), "{e}");
        // a bad --x0
        let e = err(&[
            "fit",
            "--method",
            "linearized",
            "--data",
            d,
            "--x0",
            "1,2",
            "--out",
            m,
        ]);
        assert!(e.contains("--x0"), "{e}");
        // a negative ridge
        let e = err(&[
            "fit", "--method", "edmd", "--data", d, "--ridge", "-1", "--out", m,
        ]);
        assert!(e.contains("ridge"), "{e}");
        // missing and corrupted model files
        let e = err(&["eval", "--data", d, "--model", "/nonexistent/m.safetensors"]);
        assert!(e.contains("/nonexistent/m.safetensors"), "{e}");
        kmpc(&["fit", "--method", "edmd", "--data", d, "--out", m]).unwrap();
        let mut bytes = std::fs::read(&out).unwrap();
        bytes.truncate(bytes.len() - 8);
        std::fs::write(&out, &bytes).unwrap();
        let e = err(&["show", m]);
        assert!(e.contains("m.safetensors") && e.contains("data"), "{e}");
        // a model of another dt
        let dir2 = tempfile::tempdir().unwrap();
        small_data(dir2.path(), 0.02);
        let d2 = dir2.path().to_str().unwrap();
        kmpc(&["fit", "--method", "edmd", "--data", d, "--out", m]).unwrap();
        let e = err(&["eval", "--data", d2, "--model", m]);
        assert!(e.contains("m.safetensors") && e.contains("dt"), "{e}");
        // a data set whose shapes do not match
        let train = split_path(dir2.path(), Split::Train);
        crate::npz::write_npz(
            &train,
            &[
                ("x", &[2, 4, 3], &[0.0; 24]),
                ("u", &[2, 2, 2], &[0.0; 8]),
                ("dt", &[], &[0.02]),
            ],
        )
        .unwrap();
        let e = err(&["fit", "--method", "edmd", "--data", d2, "--out", m]);
        assert!(e.contains("train.npz") && e.contains("`u`"), "{e}");
    }

    fn realistic_data(dir: &Path) {
        let cfg = DatasetConfig {
            trajectories: 40,
            steps: 30,
            dt: 0.05,
            plant: sim::PlantConfig {
                robot: Some(sim::RobotPreset::Realistic),
                ..sim::PlantConfig::default()
            },
            ..DatasetConfig::default()
        };
        let data = dataset::generate(&cfg, &|_| {}).unwrap();
        let splits = dataset::split(&data, &cfg);
        for s in Split::ALL {
            write_dataset(&split_path(dir, s), splits.get(s), 0).unwrap();
        }
    }

    #[test]
    fn fits_from_a_noisy_log_with_the_actuators_reconstructed() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().to_str().unwrap();
        realistic_data(dir.path());
        let out = dir.path().join("r.safetensors");
        let m = out.to_str().unwrap();
        let fit = [
            "fit",
            "--method",
            "bilinear-edmd",
            "--input-map",
            "rear-speed-yaw-rate",
        ];
        for extra in [
            vec![
                "--actuation",
                "realistic",
                "--smooth",
                "7",
                "--smooth-order",
                "2",
            ],
            vec![
                "--actuation",
                "realistic",
                "--estimator",
                "instrumental-variables",
            ],
            vec![
                "--command-delay",
                "2",
                "--actuator-lag",
                "0.3,0.1",
                "--actuator-rate",
                "1,3",
            ],
        ] {
            let mut args = fit.to_vec();
            args.extend(["--data", d, "--out", m, "--json"]);
            args.extend(extra);
            kmpc(&args).unwrap();
        }
        let model = crate::model_file::load(&out).unwrap();
        assert_eq!(
            model.provenance["actuation"],
            "delay 2 steps, lag [0.3, 0.1] s, rate Some([1.0, 3.0])"
        );
        let mut args = fit.to_vec();
        args.extend([
            "--data",
            d,
            "--out",
            m,
            "--actuation",
            "realistic",
            "--smooth",
            "5",
        ]);
        kmpc(&args).unwrap();
        let model = crate::model_file::load(&out).unwrap();
        assert!(model.provenance["smoothing"].contains("window 5, degree 3"));
        assert!(model.provenance["actuation"].starts_with("delay 1 steps"));
        kmpc(&[
            "eval",
            "--data",
            d,
            "--model",
            m,
            "--actuation",
            "realistic",
        ])
        .unwrap();
        kmpc(&[
            "eval",
            "--data",
            d,
            "--model",
            m,
            "--actuation",
            "none",
            "--json",
        ])
        .unwrap();
    }

    #[test]
    fn bad_log_options_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().to_str().unwrap();
        realistic_data(dir.path());
        let m = dir.path().join("m.safetensors");
        let m = m.to_str().unwrap();
        let base = ["fit", "--method", "edmd", "--data", d, "--out", m];
        let bad = |extra: &[&str]| {
            let mut args = base.to_vec();
            args.extend_from_slice(extra);
            err(&args)
        };
        for (extra, want) in [
            (vec!["--smooth", "4"], "--smooth must be an odd window"),
            (vec!["--smooth", "1"], "--smooth must be an odd window"),
            (vec!["--smooth", "-3"], "--smooth must be an odd window"),
            (vec!["--smooth", "7", "--smooth-order", "6"], "smooth.order"),
            (vec!["--smooth-order", "2"], "--smooth"),
            (
                vec!["--command-delay", "9"],
                "--command-delay must be in 0..=5",
            ),
            (vec!["--actuator-lag", "0.1"], "--actuator-lag needs 2"),
            (vec!["--actuator-lag", "-1,0"], "time_constant"),
            (vec!["--actuator-rate", "0,1"], "rate_limit"),
            (vec!["--actuation", "fast"], "realistic"),
            (vec!["--estimator", "magic"], "instrumental-variables"),
        ] {
            let e = bad(&extra);
            assert!(e.contains(want), "{extra:?}: {e}");
        }
        // a window longer than the trajectories (31 states)
        let e = bad(&["--smooth", "33"]);
        assert!(e.contains("at most the 31 states"), "{e}");
        let e = err(&[
            "eval",
            "--data",
            d,
            "--model",
            "default",
            "--command-delay",
            "7",
        ]);
        assert!(e.contains("--command-delay"), "{e}");
    }
}
