//! `kmpc dataset`: the paper's data set (§5.1) as `.npz` files.
use crate::dataset_files::{FAR_TEST_FILE, split_path, write_dataset};
use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use sim::{Dataset, DatasetConfig, FarTestConfig, Split, Splits, dataset};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of `kmpc dataset`.
#[derive(Debug, Args)]
#[command(
    about = "Generate the paper's data set: train/val/test .npz files (80/10/10 by seed) and a \
             far-from-origin test set",
    after_long_help = "Generate the paper's data set (§5.1): N trajectories of S steps at DT seconds \
                  from the zero state, driven by smooth random inputs (clipped Ornstein-Uhlenbeck \
                  processes, mostly forward speed) through the simulated robot, split 80/10/10 by \
                  seed into DIR/train.npz, DIR/val.npz and DIR/test.npz, plus DIR/far_test.npz \
                  whose trajectories start at random poses far from the origin.\n\n\
                  Each file holds arrays x (N, S+1, 3) = [X, Y, θ], u (N, S, 2) = [v, δ], the \
                  scalar dt and the plant's parameters; numpy.load reads it without this project. \
                  DIR/dataset.toml records the full configuration.\n\n\
                  With --robot realistic (or [plant] robot = \"realistic\" in --config) the \
                  files hold what a real robot's log holds: the measured poses (noisy, the \
                  heading made continuous along each trajectory) and the commands sent, which \
                  reach the wheels a step late through lagging, rate-limited actuators \
                  (docs/design.md, \"A realistic robot\")."
)]
pub struct DatasetArgs {
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of trajectories N (paper: 20000).
    #[arg(long, allow_hyphen_values = true)]
    pub trajectories: Option<i64>,
    /// Steps per trajectory S (paper: 200, i.e. 201 states).
    #[arg(long, allow_hyphen_values = true)]
    pub steps: Option<i64>,
    /// Sample time in seconds (paper: 0.02; the controller runs at 0.05).
    #[arg(long, allow_hyphen_values = true)]
    pub dt: Option<f64>,
    /// Seed of the inputs and of the split.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Trajectories in the far-from-origin test set (0 = none; default N/10).
    #[arg(long, allow_hyphen_values = true)]
    pub far_trajectories: Option<i64>,
    /// The simulated robot: ideal (default) or realistic (docs/design.md).
    #[arg(long, value_enum)]
    pub robot: Option<crate::scenario_args::RobotArg>,
    /// A TOML file with a full [`DatasetConfig`] (command-line options override it).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

fn positive(name: &str, v: i64) -> Result<usize> {
    if v < 1 {
        bail!("--{name} must be at least 1 (got {v})");
    }
    Ok(v as usize)
}

/// Runs `kmpc dataset`.
pub fn run(args: &DatasetArgs) -> Result<()> {
    let config = dataset_config(args)?;
    let (far_n, far) = far_test_config(args, &config)?;
    writable_dir(&args.out)?;
    let started = Instant::now();
    let total = config.trajectories + far_n;
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} trajectories ({eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_message("simulating");
    let data = dataset::generate(&config, &|done| bar.set_position(done as u64))?;
    let far_data = if far_n > 0 {
        let offset = config.trajectories as u64;
        Some(dataset::generate_far_test(&config, &far, &|done| {
            bar.set_position(offset + done as u64)
        })?)
    } else {
        None
    };
    bar.set_message("writing");
    let splits = dataset::split(&data, &config);
    write_splits(
        &args.out,
        &config,
        &splits,
        far_data.as_ref().map(|f| (f, far.seed)),
    )?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    report(args, &config, &splits, far_data.as_ref(), seconds);
    Ok(())
}

/// The data set's configuration: the `--config` file (or the defaults) with the flags applied.
fn dataset_config(args: &DatasetArgs) -> Result<DatasetConfig> {
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read `{}`", path.display()))?;
            toml::from_str::<DatasetConfig>(&text)
                .with_context(|| format!("`{}`", path.display()))?
        }
        None => DatasetConfig::default(),
    };
    if let Some(n) = args.trajectories {
        config.trajectories = positive("trajectories", n)?;
    }
    if let Some(s) = args.steps {
        config.steps = positive("steps", s)?;
    }
    if let Some(dt) = args.dt {
        if !(dt.is_finite() && dt > 0.0) {
            bail!("--dt must be a positive number of seconds (got {dt})");
        }
        config.dt = dt;
    }
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    config.plant = crate::scenario_args::robot_plant(config.plant, args.robot, None)?;
    config.validate()?;
    Ok(config)
}

/// The far-from-training test set: `--far-trajectories` (default a tenth of the training set).
fn far_test_config(args: &DatasetArgs, config: &DatasetConfig) -> Result<(usize, FarTestConfig)> {
    let far_n = match args.far_trajectories {
        Some(v) if v < 0 => bail!("--far-trajectories must be 0 or more (got {v})"),
        Some(v) => v as usize,
        None => (config.trajectories / 10).max(1),
    };
    let far = FarTestConfig {
        trajectories: far_n.max(1),
        seed: config.seed.wrapping_add(1_000_003),
        ..FarTestConfig::default()
    };

    Ok((far_n, far))
}

/// Creates `dir` and checks that it can be written before any simulation starts.
fn writable_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create output directory `{}`", dir.display()))?;
    let probe = dir.join(".kmpc-write-test");
    std::fs::write(&probe, b"")
        .with_context(|| format!("output directory `{}` is not writable", dir.display()))?;
    let _ = std::fs::remove_file(&probe);

    Ok(())
}

/// Writes the splits, the far-test set and the configuration that made them.
fn write_splits(
    out: &Path,
    config: &DatasetConfig,
    splits: &Splits,
    far: Option<(&Dataset, u64)>,
) -> Result<()> {
    for split in Split::ALL {
        write_dataset(&split_path(out, split), splits.get(split), config.seed)?;
    }
    if let Some((f, seed)) = far {
        write_dataset(&out.join(FAR_TEST_FILE), f, seed)?;
    }
    let toml_text = toml::to_string_pretty(config).context("cannot serialize the configuration")?;
    crate::atomic_file::write_atomic(&out.join("dataset.toml"), toml_text.as_bytes())
}

/// Prints what was written, as text or `--json`.
fn report(
    args: &DatasetArgs,
    config: &DatasetConfig,
    splits: &Splits,
    far_data: Option<&Dataset>,
    seconds: f64,
) {
    if args.json {
        let summary = serde_json::json!({
            "out": args.out,
            "train": splits.train.n,
            "val": splits.val.n,
            "test": splits.test.n,
            "far_test": far_data.map(|f| f.n).unwrap_or(0),
            "steps": config.steps,
            "dt": config.dt,
            "seed": config.seed,
            "seconds": seconds,
        });
        println!("{summary}");
    } else {
        println!(
            "wrote {} train / {} val / {} test{} trajectories of {} steps at dt = {} s (seed {}) to {} in {:.2} s",
            splits.train.n,
            splits.val.n,
            splits.test.n,
            far_data
                .map(|f| format!(" / {} far-test", f.n))
                .unwrap_or_default(),
            config.steps,
            config.dt,
            config.seed,
            args.out.display(),
            seconds
        );
    }
}
