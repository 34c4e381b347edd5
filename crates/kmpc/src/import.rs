//! `kmpc import`: logs of a real robot (CSV of states and inputs) as a data set.
use crate::dataset_files::{split_path, write_dataset_with};
use crate::rosbag::{BagOptions, BagSummary, CommandKind, StampSource};
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use sim::reference::csv::{CsvError, CsvTable};
use sim::{Dataset, DatasetConfig, PlantConfig, Split, Splits, dataset};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Options of `kmpc import`.
#[derive(Debug, Args)]
#[command(
    about = "Turn logs of your own robot (CSV of states and inputs, or rosbag2 recordings) into a data set like `kmpc dataset`'s",
    after_long_help = "Turn logs of your own robot into a data set that `kmpc model fit` and the Python \
                  trainer read. Each CSV has a header with the columns t,X,Y,theta,v,delta (any \
                  order; θ and δ are accepted too) and optionally `trajectory` (an id: rows with \
                  the same id form one run, in time order). The input on row k is the one applied \
                  from t_k to t_k+1. Samples must be evenly spaced (within 1 %). Every run is cut \
                  into windows of --steps steps (the rest is dropped), and the windows are split \
                  80/10/10 by --seed into DIR/train.npz, val.npz and test.npz.\n\n\
                  A rosbag2 recording in MCAP storage (`ros2 bag record -s mcap`, the default \
                  since Iron; --rosbag takes the .mcap file or the bag's directory) is read from \
                  its odometry (--odom, nav_msgs/msg/Odometry: X, Y, the yaw of the quaternion, \
                  timed by header.stamp) and its commands: --cmd (geometry_msgs/msg/Twist or \
                  TwistStamped: v = linear.x, δ = atan(angular.z · ℓ / v) with ℓ = --wheelbase; \
                  below |v| = 0.001 m/s δ is held from the previous command, and turns in place \
                  are counted) or --ackermann (ackermann_msgs/msg/AckermannDriveStamped: speed, \
                  steering_angle). It is resampled every --ts seconds: the pose interpolated, \
                  the command in effect at mid-step held. A pause longer than --max-gap in the \
                  odometry or the commands ends a run. CSV logs and bags may be imported \
                  together when their sample times agree.\n\n\
                  A heading reported in (−π, π] (a yaw from a quaternion) is made continuous \
                  along each run. When v, delta are the commands sent to a robot whose actuators \
                  lag (a real robot's log), --actuation realistic (or --command-delay, \
                  --actuator-lag, --actuator-rate) replays each whole run's commands through \
                  that actuation model, from a standstill at the run's start, and writes the \
                  actuators' values that acted over each step as the inputs, before the runs are \
                  cut into windows (docs/tutorial.md)."
)]
pub struct ImportArgs {
    /// CSV log files.
    #[arg(required_unless_present = "rosbags")]
    pub logs: Vec<PathBuf>,
    /// A rosbag2 recording in MCAP storage: a .mcap file or the bag's directory (repeat for
    /// several; each is its own run).
    #[arg(long = "rosbag", value_name = "BAG")]
    pub rosbags: Vec<PathBuf>,
    /// The bag's odometry topic (nav_msgs/msg/Odometry).
    #[arg(long, default_value = "/odom")]
    pub odom: String,
    /// The bag's command topic, geometry_msgs/msg/Twist or TwistStamped (needs --wheelbase).
    #[arg(long, conflicts_with = "ackermann")]
    pub cmd: Option<String>,
    /// The bag's command topic, ackermann_msgs/msg/AckermannDriveStamped.
    #[arg(long)]
    pub ackermann: Option<String>,
    /// The wheelbase ℓ (m) that turns a Twist's yaw rate into a steering angle.
    #[arg(long)]
    pub wheelbase: Option<f64>,
    /// The data set's sample time (s) that a bag is resampled to.
    #[arg(long)]
    pub ts: Option<f64>,
    /// The longest pause (s) in a bag's odometry or commands inside one run.
    #[arg(long, default_value_t = 0.5)]
    pub max_gap: f64,
    /// How a bag's messages are timed: `header` (header.stamp; a Twist has none: the bag's
    /// publish time, when it was sent or, before Jazzy, recorded) or `log` (when the recorder
    /// received each message).
    #[arg(long, value_enum, default_value = "header")]
    pub stamps: StampSource,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Steps per window (each window has steps + 1 states).
    #[arg(long, default_value_t = 200, allow_hyphen_values = true)]
    pub steps: i64,
    /// Seed of the split.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The robot's actuation to reconstruct from the commands sent.
    #[command(flatten)]
    pub actuation: crate::robot_log_args::ActuationArgs,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// One run of a robot's log: times, states and inputs.
#[derive(Debug, Default)]
pub struct Run {
    /// Times (s).
    pub t: Vec<f64>,
    /// States `[X, Y, θ]`.
    pub x: Vec<[f64; 3]>,
    /// Inputs `[v, δ]`.
    pub u: Vec<[f64; 2]>,
}

/// Reads one CSV log into `runs` (keyed by file and `trajectory` id), by the table rules of
/// `sim::reference::csv` (the same as a `csv:PATH` reference's): columns by header name, an
/// error naming the file and its line.
fn read_runs(path: &Path, runs: &mut BTreeMap<String, Run>) -> Result<()> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read `{file}`"))?;
    parse_runs(&text, &file, runs)
}

/// [`read_runs`] on the text of the file `file`.
pub fn parse_runs(text: &str, file: &str, runs: &mut BTreeMap<String, Run>) -> Result<()> {
    let at = |e: CsvError| anyhow!("`{file}` {e}");
    let table = CsvTable::parse(text).map_err(|e| match e.line {
        0 => anyhow!("`{file}` is empty"),
        _ => at(e),
    })?;
    let ct = table.column(&["t"]).map_err(at)?;
    let cx = table.column(&["X", "x"]).map_err(at)?;
    let cy = table.column(&["Y", "y"]).map_err(at)?;
    let ch = table.column(&["theta", "θ"]).map_err(at)?;
    let cv = table.column(&["v"]).map_err(at)?;
    let cd = table.column(&["delta", "δ"]).map_err(at)?;
    let cid = table.header.iter().position(|h| *h == "trajectory");
    for (line, fields) in &table.rows {
        let num = |c: usize| table.number(*line, fields, c).map_err(at);
        let id = match cid {
            Some(c) => format!("{file}#{}", fields[c]),
            None => file.to_string(),
        };
        let run = runs.entry(id).or_default();
        let t = num(ct)?;
        if let Some(&last) = run.t.last()
            && t <= last
        {
            bail!("`{file}` line {line}: time {t} does not increase (previous {last})");
        }
        run.t.push(t);
        run.x.push([num(cx)?, num(cy)?, num(ch)?]);
        run.u.push([num(cv)?, num(cd)?]);
    }
    Ok(())
}

/// The bag reader's options from the command line; an error names the flag.
fn bag_options(args: &ImportArgs) -> Result<BagOptions> {
    let ts = args
        .ts
        .ok_or_else(|| anyhow!("--rosbag needs --ts: the data set's sample time (s)"))?;
    if !(ts.is_finite() && (1e-4..=10.0).contains(&ts)) {
        bail!("invalid --ts {ts}: allowed 0.0001 ..= 10 s");
    }
    if !(args.max_gap.is_finite() && args.max_gap >= ts && args.max_gap <= 3600.0) {
        bail!(
            "invalid --max-gap {}: allowed --ts ({ts} s) ..= 3600 s",
            args.max_gap
        );
    }
    let (cmd, kind) = match (&args.cmd, &args.ackermann) {
        (Some(topic), None) => {
            let wheelbase = args.wheelbase.ok_or_else(|| {
                anyhow!(
                    "--cmd (a Twist) needs --wheelbase: the ℓ (m) of δ = atan(angular.z · ℓ / v)"
                )
            })?;
            if !(wheelbase.is_finite() && wheelbase > 0.0 && wheelbase <= 100.0) {
                bail!("invalid --wheelbase {wheelbase}: allowed > 0 ..= 100 m");
            }
            (topic.clone(), CommandKind::Twist { wheelbase })
        }
        (None, Some(topic)) => (topic.clone(), CommandKind::Ackermann),
        _ => bail!(
            "--rosbag needs one command topic: --cmd TOPIC (geometry_msgs/msg/Twist or \
             TwistStamped) or --ackermann TOPIC (ackermann_msgs/msg/AckermannDriveStamped)"
        ),
    };
    if cmd == args.odom {
        bail!("the command topic and --odom are both `{cmd}`");
    }
    Ok(BagOptions {
        odom: args.odom.clone(),
        cmd,
        kind,
        ts_ns: (ts * 1e9).round() as i64,
        max_gap_ns: (args.max_gap * 1e9).round() as i64,
        stamps: args.stamps,
    })
}

/// Reads every `--rosbag` into `runs` (keyed by the bag's path, `#i` for its i-th run when
/// the recording pauses).
fn read_bags(args: &ImportArgs, runs: &mut BTreeMap<String, Run>) -> Result<Vec<BagSummary>> {
    if args.rosbags.is_empty() {
        return Ok(Vec::new());
    }
    let options = bag_options(args)?;
    let mut bags = Vec::new();
    for path in &args.rosbags {
        let (segments, summary) = crate::rosbag::read_bag(path, &options)?;
        let many = segments.len() > 1;
        for (i, s) in segments.into_iter().enumerate() {
            let id = match many {
                true => format!("{}#{i}", path.display()),
                false => path.display().to_string(),
            };
            runs.insert(
                id,
                Run {
                    t: s.t,
                    x: s.x,
                    u: s.u,
                },
            );
        }
        bags.push(summary);
    }
    Ok(bags)
}

/// Runs `kmpc import`.
pub fn run(args: &ImportArgs) -> Result<()> {
    if args.steps < 1 {
        bail!("--steps must be at least 1 (got {})", args.steps);
    }
    let steps = args.steps as usize;
    let mut runs = BTreeMap::new();
    for path in &args.logs {
        read_runs(path, &mut runs)?;
    }
    let bags = read_bags(args, &mut runs)?;
    prepare_runs(&mut runs, &args.actuation)?;
    let data = windows_of(&runs, steps)?;
    data.validate()?;
    let config = DatasetConfig {
        trajectories: data.n,
        steps,
        dt: data.dt,
        seed: args.seed,
        ..DatasetConfig::default()
    };
    let splits = dataset::split(&data, &config);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create output directory `{}`", args.out.display()))?;
    for split in Split::ALL {
        write_dataset_with(
            &split_path(&args.out, split),
            splits.get(split),
            args.seed,
            false,
        )?;
    }
    report(args, &runs, &bags, &data, &splits)
}

/// Each run's heading made continuous and, with an actuation model, its commands replaced by
/// the actuators' values that acted over each step (the whole run replayed from a standstill,
/// so that a window's inputs do not restart from zero).
fn prepare_runs(
    runs: &mut BTreeMap<String, Run>,
    actuation: &crate::robot_log_args::ActuationArgs,
) -> Result<()> {
    let model = actuation.model()?;
    for (id, run) in runs.iter_mut() {
        let mut heading = sim::ContinuousHeading::new();
        for x in &mut run.x {
            x[2] = heading.next(x[2]);
        }
        if model.is_identity() || run.t.len() < 2 {
            continue;
        }
        let steps = run.t.len() - 1;
        let one = Dataset {
            n: 1,
            steps,
            dt: (run.t[steps] - run.t[0]) / steps as f64,
            plant: PlantConfig::default(),
            x: run.x.iter().flatten().copied().collect(),
            u: run.u[..steps].iter().flatten().copied().collect(),
        };
        let rebuilt = koopman::robot_logs::reconstruct_actuators(&model, &one)
            .with_context(|| format!("`{id}`: reconstructing the actuators' values"))?;
        for (k, u) in run.u[..steps].iter_mut().enumerate() {
            *u = [rebuilt.u[2 * k], rebuilt.u[2 * k + 1]];
        }
    }
    Ok(())
}

/// The runs cut into windows of `steps` steps (the rest of each run left out), as one data set;
/// every run must be evenly sampled, all at the same sample time.
fn windows_of(runs: &BTreeMap<String, Run>, steps: usize) -> Result<Dataset> {
    let mut dt: Option<f64> = None;
    let (mut x, mut u) = (Vec::new(), Vec::new());
    let mut windows = 0;
    for (id, run) in runs {
        if run.t.len() < 2 {
            continue;
        }
        let run_dt = (run.t[run.t.len() - 1] - run.t[0]) / (run.t.len() - 1) as f64;
        for w in run.t.windows(2) {
            if ((w[1] - w[0]) - run_dt).abs() > 0.01 * run_dt {
                bail!(
                    "`{id}`: samples are not evenly spaced (step {} at t = {}, mean {run_dt})",
                    w[1] - w[0],
                    w[0]
                );
            }
        }
        match dt {
            None => dt = Some(run_dt),
            Some(d) if (d - run_dt).abs() > 0.01 * d => {
                bail!("`{id}`: sample time {run_dt} s differs from the other logs' {d} s")
            }
            _ => {}
        }
        let mut start = 0;
        while start + steps < run.t.len() {
            for k in start..=start + steps {
                x.extend_from_slice(&run.x[k]);
            }
            for k in start..start + steps {
                u.extend_from_slice(&run.u[k]);
            }
            windows += 1;
            start += steps;
        }
    }
    if windows == 0 {
        bail!("no run is longer than --steps {steps} samples: nothing to import");
    }
    let dt = dt.expect("a window implies a sample time");
    Ok(Dataset {
        n: windows,
        steps,
        dt,
        plant: PlantConfig::default(),
        x,
        u,
    })
}

/// Prints what was imported, as text or `--json`.
fn report(
    args: &ImportArgs,
    runs: &BTreeMap<String, Run>,
    bags: &[BagSummary],
    data: &Dataset,
    splits: &Splits,
) -> Result<()> {
    let (windows, steps, dt) = (data.n, data.steps, data.dt);
    if args.json {
        let mut summary = serde_json::json!({"out": args.out, "runs": runs.len(), "windows": windows, "steps": steps, "dt": dt,
                "train": splits.train.n, "val": splits.val.n, "test": splits.test.n});
        if !bags.is_empty() {
            summary["rosbags"] = serde_json::to_value(bags)?;
        }
        println!("{summary}");
    } else {
        for b in bags {
            println!(
                "rosbag {}: {} odometry and {} command messages ({}), {} runs of {} samples in all ({} grid points left out by gaps), {} turns in place",
                b.path.display(),
                b.odometry,
                b.commands,
                b.command_type,
                b.runs,
                b.samples,
                b.dropped,
                b.turn_in_place
            );
        }
        println!(
            "imported {} runs as {windows} windows of {steps} steps at dt = {dt:.4} s: {} train / {} val / {} test in {}",
            runs.len(),
            splits.train.n,
            splits.val.n,
            splits.test.n,
            args.out.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset_files::read_split;
    use std::fmt::Write as _;

    /// The options of a CSV-only import (the fields a test does not set).
    fn no_bags() -> ImportArgs {
        ImportArgs {
            logs: Vec::new(),
            rosbags: Vec::new(),
            odom: "/odom".into(),
            cmd: None,
            ackermann: None,
            wheelbase: None,
            ts: None,
            max_gap: 0.5,
            stamps: StampSource::Header,
            out: PathBuf::new(),
            steps: 200,
            seed: 0,
            actuation: Default::default(),
            json: false,
        }
    }

    #[test]
    fn imports_runs_and_rejects_bad_logs() {
        let dir = tempfile::tempdir().unwrap();
        let mut csv = String::from("trajectory,t,X,Y,theta,v,delta\n");
        for run in 0..3 {
            for k in 0..25 {
                let t = k as f64 * 0.05;
                let _ = writeln!(csv, "{run},{t},{},{},0.1,1.0,0.05", t * 1.0, run as f64);
            }
        }
        let log = dir.path().join("log.csv");
        std::fs::write(&log, &csv).unwrap();
        let out = dir.path().join("ds");
        run(&ImportArgs {
            logs: vec![log.clone()],
            out: out.clone(),
            steps: 10,
            seed: 1,
            json: false,
            ..no_bags()
        })
        .unwrap();
        let parts: Vec<Dataset> = Split::ALL
            .iter()
            .map(|s| read_split(&out, *s).unwrap())
            .collect();
        // 3 runs of 25 samples: two windows of 10 steps each
        assert_eq!(parts.iter().map(|d| d.n).sum::<usize>(), 6);
        assert!((parts[0].dt - 0.05).abs() < 1e-12);
        assert_eq!(parts[0].steps, 10);

        std::fs::write(&log, "t,X,Y,theta,v\n0,0,0,0,1\n").unwrap();
        let e = format!(
            "{:#}",
            run(&ImportArgs {
                logs: vec![log.clone()],
                out: out.clone(),
                steps: 10,
                seed: 1,
                json: false,
                ..no_bags()
            })
            .unwrap_err()
        );
        assert!(e.contains("delta"), "{e}");
        std::fs::write(&log, "t,X,Y,theta,v,delta\n0,0,0,0,1,0\n0.05,0,0,nan,1,0\n").unwrap();
        let e = format!(
            "{:#}",
            run(&ImportArgs {
                logs: vec![log.clone()],
                out: out.clone(),
                steps: 1,
                seed: 1,
                json: false,
                ..no_bags()
            })
            .unwrap_err()
        );
        assert!(e.contains("line 3") && e.contains("non-finite"), "{e}");
        std::fs::write(
            &log,
            "t,X,Y,theta,v,delta\n0,0,0,0,1,0\n0.05,0,0,0,1,0\n0.2,0,0,0,1,0\n",
        )
        .unwrap();
        let e = format!(
            "{:#}",
            run(&ImportArgs {
                logs: vec![log],
                out,
                steps: 1,
                seed: 1,
                json: false,
                ..no_bags()
            })
            .unwrap_err()
        );
        assert!(e.contains("evenly spaced"), "{e}");
    }

    #[test]
    fn a_robots_log_gets_a_continuous_heading_and_the_actuators_of_the_whole_run() {
        let dir = tempfile::tempdir().unwrap();
        // one run of 31 samples whose heading turns through π, reported wrapped
        let mut csv = String::from("t,X,Y,theta,v,delta\n");
        for k in 0..31 {
            let theta = sim::wrap_angle(3.0 + 0.02 * k as f64);
            let _ = writeln!(
                csv,
                "{},{},0,{theta},1.0,0.2",
                k as f64 * 0.05,
                0.05 * k as f64
            );
        }
        let log = dir.path().join("robot.csv");
        std::fs::write(&log, &csv).unwrap();
        let out = dir.path().join("ds");
        let actuation = crate::robot_log_args::ActuationArgs {
            actuation: Some(crate::robot_log_args::ActuationArg::Realistic),
            ..Default::default()
        };
        run(&ImportArgs {
            logs: vec![log],
            out: out.clone(),
            steps: 10,
            actuation,
            ..no_bags()
        })
        .unwrap();
        let (mut windows, mut from_rest) = (0, 0);
        for split in Split::ALL {
            let d = read_split(&out, split).unwrap();
            for i in 0..d.n {
                windows += 1;
                // the commands in flight start at zero once per run, not once per window
                if d.input(i, 0)[0] == 0.0 {
                    from_rest += 1;
                }
                for k in 0..d.steps {
                    let step = d.state(i, k + 1)[2] - d.state(i, k)[2];
                    assert!((step - 0.02).abs() < 1e-9, "heading step {step}");
                    assert!(d.input(i, k)[0] < 1.0, "a lagging speed");
                }
            }
        }
        assert_eq!((windows, from_rest), (3, 1));
    }
}
