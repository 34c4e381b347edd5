//! `kmpc import`: logs of a real robot (CSV of states and inputs) as a data set.
use crate::dataset_files::{split_path, write_dataset_with};
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use sim::reference::csv::{CsvError, CsvTable};
use sim::{Dataset, DatasetConfig, PlantConfig, Split, dataset};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Options of `kmpc import`.
#[derive(Debug, Args)]
#[command(
    about = "Turn logs of your own robot (CSV of states and inputs) into a data set like `kmpc dataset`'s",
    after_long_help = "Turn logs of your own robot into a data set that `kmpc model fit` and the Python \
                  trainer read. Each CSV has a header with the columns t,X,Y,theta,v,delta (any \
                  order; θ and δ are accepted too) and optionally `trajectory` (an id: rows with \
                  the same id form one run, in time order). The input on row k is the one applied \
                  from t_k to t_k+1. Samples must be evenly spaced (within 1 %). Every run is cut \
                  into windows of --steps steps (the rest is dropped), and the windows are split \
                  80/10/10 by --seed into DIR/train.npz, val.npz and test.npz."
)]
pub struct ImportArgs {
    /// CSV log files.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Steps per window (each window has steps + 1 states).
    #[arg(long, default_value_t = 200, allow_hyphen_values = true)]
    pub steps: i64,
    /// Seed of the split.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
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
    let mut dt: Option<f64> = None;
    let (mut x, mut u) = (Vec::new(), Vec::new());
    let mut windows = 0;
    for (id, run) in &runs {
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
    let data = Dataset {
        n: windows,
        steps,
        dt,
        plant: PlantConfig::default(),
        x,
        u,
    };
    data.validate()?;
    let config = DatasetConfig {
        trajectories: windows,
        steps,
        dt,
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
    if args.json {
        println!(
            "{}",
            serde_json::json!({"out": args.out, "runs": runs.len(), "windows": windows, "steps": steps, "dt": dt,
                "train": splits.train.n, "val": splits.val.n, "test": splits.test.n})
        );
    } else {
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
                json: false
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
                json: false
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
                json: false
            })
            .unwrap_err()
        );
        assert!(e.contains("evenly spaced"), "{e}");
    }
}
