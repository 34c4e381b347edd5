//! `kmpc replay LOG.mcap`: what a daemon run did, from its log; CSV export, a plot, and
//! `--verify` ([`super::verify`]), which re-runs the daemon's core on the logged states.
use anyhow::{Context, Result, bail};
use apst_mpc::closed_loop::{Metrics, StepRecord, metrics};
use clap::Args;
use kmpc_bus::messages::CommandMode;
use kmpcd::log::reader::LogContents;
use serde::Serialize;
use sim::State;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

pub use super::verify::{Provenance, Verification, provenance, verify};

/// Options of `kmpc replay`.
#[derive(Debug, Args)]
#[command(
    about = "Summarize a kmpcd log (MCAP); export CSV, plot, or re-run the controller to verify it",
    after_long_help = "Reads an MCAP log written by kmpcd — also one cut short by a crash, up to its \
                  last complete chunk (with a warning) — and prints the robot-time and wall-clock durations, the messages \
                  per channel, the tracking error (world frame, like `kmpc run`), the solves \
                  and their solve-time percentiles, and the faults. --verify rebuilds the \
                  daemon's core (controller and safety rules) from the configuration and model \
                  attached to the log, feeds it the logged states and the instants of the \
                  logged stale, plant and shutdown events, and checks that every command, \
                  state verdict, controller step and incident it emits is the log's, bit for \
                  bit (idle times and estimated stamps within 1 ms); it first \
                  compares the log's kmpcd version and controller fingerprint with this \
                  program's, since a log written by another controller cannot reproduce bit \
                  for bit. Damaged bytes (a chunk whose CRC does not check) are skipped to \
                  the next chunk that reads, and each gap is reported with the messages and \
                  the robot time it lost; --verify re-runs up to the first gap and fails \
                  unless --allow-gaps is given. A log split into parts (`[logging] \
                  split_after`, `split_size`) is read from its first part across all its \
                  parts (`<stem>.part-<n>.<ext>` beside it), as one log; a missing part is a \
                  gap. A later part given alone is summarized alone, and --verify of it \
                  fails: verify needs the log from its first part.\n\nExit status: 0 (also for a log cut short), \
                  1 on an error, a failed --verify, or a --verify of a log with gaps without \
                  --allow-gaps, 2 for a file that is not an MCAP log."
)]
pub struct ReplayArgs {
    /// The log file; the first part of a split log (`[logging] split_after`) reads all its
    /// parts, found beside it.
    pub log: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write states.csv, commands.csv, steps.csv and incidents.csv into this directory.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Plot the track, the position error (linear and log scale), the commands v and δ, the
    /// solves at their horizon and the solve times to this PNG file.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Re-run the controller on the logged states; fail unless every command is reproduced.
    /// A log with gaps (damaged chunks skipped) is re-run up to its first gap, and fails
    /// unless --allow-gaps is given.
    #[arg(long)]
    pub verify: bool,
    /// With --verify: accept a log with gaps when what is before the first gap verifies.
    #[arg(long, requires = "verify")]
    pub allow_gaps: bool,
    /// Metrics marked "settled" ignore t < this (s), like `kmpc run`.
    #[arg(long, default_value_t = 5.0)]
    pub settle_time: f64,
    /// Play the log into Foxglove instead: serve its channels over WebSocket at this address
    /// (`127.0.0.1:8765`), from the first subscription on, at its own pace times --speed.
    #[arg(long, value_name = "ADDR")]
    pub serve: Option<String>,
    /// Playback speed of --serve (1 is real time).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
}

/// The summary of a log.
#[derive(Debug, Clone, Serialize)]
pub struct ReplaySummary {
    /// The file.
    pub log: PathBuf,
    /// The files of a split log read, in order, from the first part (empty: not split).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub parts: Vec<PathBuf>,
    /// Wall-clock time from the first to the last message (s; the daemon's clock, which a
    /// lock-step run outpaces): `None` without a message.
    pub wall_clock_duration_s: Option<f64>,
    /// Robot time from the first to the last logged state (s; the plant's `time` field, what
    /// the robot lived through): `None` without a state.
    pub robot_time_duration_s: Option<f64>,
    /// Messages per channel.
    pub messages: BTreeMap<String, u64>,
    /// Set when the log was cut short.
    pub truncated: Option<String>,
    /// The damaged stretches skipped, with what each lost.
    pub gaps: Vec<kmpcd::log::LogGap>,
    /// Records the writer dropped (from the final metadata, else its last counter).
    pub dropped: Option<u64>,
    /// Tracking and solver metrics over the controlled states (as `kmpc run` computes them).
    pub metrics: Metrics,
    /// Commands by mode.
    pub commands: BTreeMap<String, usize>,
    /// Faults by kind.
    pub faults: BTreeMap<String, usize>,
    /// Events by kind.
    pub events: BTreeMap<String, usize>,
    /// `--verify`'s result.
    pub verification: Option<Verification>,
}

/// Pairs each logged step with its state and reference: the records `kmpc run` would make.
pub fn step_records(log: &LogContents) -> Vec<StepRecord> {
    let mut records = Vec::with_capacity(log.steps.len());
    let mut states = log.states.iter().filter(|(_, s)| s.accepted).peekable();
    for ((stamp, step), (_, r)) in log.steps.iter().zip(&log.references) {
        // the state of a step is the last accepted state with its sequence written before it
        let mut state = None;
        while let Some((s_stamp, s)) = states.peek() {
            if s_stamp.seq > stamp.seq {
                break;
            }
            if s.msg.sequence == step.state_sequence {
                state = Some(s.msg);
            }
            states.next();
        }
        let Some(s) = state else { continue };
        records.push(StepRecord::new(
            s.time,
            [s.x, s.y, s.theta],
            [r.x, r.y, r.theta],
            [0.0; 3],
            step.report,
        ));
    }
    records
}

/// Robot time covered by the logged states: the last state's `time` minus the first's.
fn robot_time_duration(log: &LogContents) -> Option<f64> {
    let first = log.states.first()?.1.msg.time;
    let last = log.states.last()?.1.msg.time;
    Some(last - first)
}

/// Summarizes a log.
pub fn summarize(path: &Path, log: &LogContents, settle_time: f64) -> ReplaySummary {
    let mut commands = BTreeMap::new();
    for (_, c) in &log.commands {
        let mode = match CommandMode::from_u64(c.mode) {
            CommandMode::Control => "control",
            CommandMode::Hold => "hold",
            CommandMode::Stop => "stop",
        };
        *commands.entry(mode.to_string()).or_insert(0) += 1;
    }
    let (mut faults, mut events) = (BTreeMap::new(), BTreeMap::new());
    for (_, i) in &log.incidents {
        let map = if i.kind.is_fault() {
            &mut faults
        } else {
            &mut events
        };
        *map.entry(i.kind.name().to_string()).or_insert(0) += 1;
    }
    let dropped = log
        .metadata
        .get("kmpc.log_stats")
        .and_then(|m| m.get("dropped"))
        .and_then(|d| d.parse().ok())
        .or(log.last_stats.map(|(_, d)| d));
    ReplaySummary {
        log: path.to_path_buf(),
        parts: Vec::new(),
        wall_clock_duration_s: log.log_time_range.map(|_| log.duration()),
        robot_time_duration_s: robot_time_duration(log),
        messages: log.messages.clone(),
        truncated: log.truncated.clone(),
        gaps: log.gaps.clone(),
        dropped,
        metrics: metrics(&step_records(log), settle_time),
        commands,
        faults,
        events,
        verification: None,
    }
}

fn write_csv(dir: &Path, log: &LogContents) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create `{}`", dir.display()))?;
    let mut s = String::from("log_ns,stamp_ns,sequence,time,x,y,theta,v,delta,flags,accepted\n");
    for (t, st) in &log.states {
        let m = &st.msg;
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{}",
            t.log_ns,
            m.stamp_ns,
            m.sequence,
            m.time,
            m.x,
            m.y,
            m.theta,
            m.v,
            m.delta,
            m.flags,
            st.accepted
        );
    }
    crate::atomic_file::write_atomic(&dir.join("states.csv"), s.as_bytes())?;
    let mut s = String::from("log_ns,stamp_ns,sequence,state_sequence,v,delta,mode,flags\n");
    for (t, c) in &log.commands {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{}",
            t.log_ns, c.stamp_ns, c.sequence, c.state_sequence, c.v, c.delta, c.mode, c.flags
        );
    }
    crate::atomic_file::write_atomic(&dir.join("commands.csv"), s.as_bytes())?;
    let mut s = String::from(
        "log_ns,stamp_ns,state_sequence,k,solved,trigger,horizon,interval,solver_status,iterations,solve_time,feedback_gain_time,cost,fallback,x_ref,y_ref,theta_ref,d_x,d_y,d_theta\n",
    );
    for ((t, st), (_, r)) in log.steps.iter().zip(&log.references) {
        let p = &st.report;
        let d = p.disturbance.unwrap_or([f64::NAN; 3]);
        let name = |v: serde_json::Value| v.as_str().map(str::to_string).unwrap_or_default();
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            t.log_ns,
            st.stamp_ns,
            st.state_sequence,
            p.k,
            p.solved,
            name(serde_json::to_value(p.trigger)?),
            p.horizon,
            p.interval,
            name(serde_json::to_value(p.solver_status)?),
            p.iterations,
            p.solve_time,
            p.feedback_gain_time,
            p.cost.unwrap_or(f64::NAN),
            p.fallback.is_some(),
            r.x,
            r.y,
            r.theta,
            d[0],
            d[1],
            d[2]
        );
    }
    crate::atomic_file::write_atomic(&dir.join("steps.csv"), s.as_bytes())?;
    let mut s = String::from("log_ns,kind,fault,stamp_ns,state_sequence,value\n");
    for (t, i) in &log.incidents {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{}",
            t.log_ns,
            i.kind.name(),
            i.kind.is_fault(),
            i.stamp_ns,
            i.state_sequence,
            i.value
        );
    }
    crate::atomic_file::write_atomic(&dir.join("incidents.csv"), s.as_bytes())?;
    Ok(())
}

/// The figure of one run ([`crate::panels::save_run_figure`]), from the log: the reference
/// is the logged one.
fn plot(png: &Path, path: &Path, log: &LogContents, summary: &ReplaySummary) -> Result<()> {
    let records = step_records(log);
    let final_state = records.last().map(|r| r.state).unwrap_or([0.0; 3]);
    let run = apst_mpc::ClosedLoopRun {
        records,
        final_state,
        metrics: summary.metrics,
    };
    let reference = sim::ReferenceTrajectory {
        dt: 0.0,
        points: log
            .references
            .iter()
            .map(|(_, r)| sim::ReferencePoint {
                t: r.time,
                state: State::new(r.x, r.y, r.theta),
                input: sim::Input::new(r.v, r.delta),
                curvature: r.curvature,
            })
            .collect(),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let steps = reference.points.len();
    crate::panels::save_run_figure(
        png,
        &format!("kmpc replay: {name}"),
        &reference,
        steps,
        "kmpcd",
        &run,
    )
}

fn print_summary(s: &ReplaySummary) {
    let m = &s.metrics;
    println!("log        {}", s.log.display());
    if !s.parts.is_empty() {
        let names: Vec<String> = s.parts.iter().map(|p| p.display().to_string()).collect();
        println!("parts      {}: {}", s.parts.len(), names.join(", "));
    }
    let f = apst_mpc::closed_loop::format_metric;
    println!(
        "duration   {} of robot time, {} of wall-clock time",
        f(s.robot_time_duration_s, 1.0, 3, "s"),
        f(s.wall_clock_duration_s, 1.0, 3, "s")
    );
    println!(
        "messages   {}",
        s.messages
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "commands   {}",
        s.commands
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "tracking   {} steps: max |x_e| {}, max |y_e| {}, RMSE {} (settled after {} s: {} / {} / {})",
        m.steps,
        f(m.max_abs_xe, 1.0, 4, "m"),
        f(m.max_abs_ye, 1.0, 4, "m"),
        f(m.rmse_position, 1.0, 4, "m"),
        m.settle_time,
        f(m.max_abs_xe_settled, 1.0, 4, "m"),
        f(m.max_abs_ye_settled, 1.0, 4, "m"),
        f(m.rmse_position_settled, 1.0, 4, "m")
    );
    println!(
        "solves     {} ({} attempts, {} fallbacks), total {:.1} ms (feedback gains {:.1} ms), p50 {}, p99 {}, mean horizon {}",
        m.solves,
        m.solve_attempts,
        m.fallbacks,
        m.total_solve_time * 1e3,
        m.total_feedback_gain_time * 1e3,
        f(m.p50_solve_time, 1e3, 3, "ms"),
        f(m.p99_solve_time, 1e3, 3, "ms"),
        f(m.mean_horizon, 1.0, 1, "")
    );
    let faults = if s.faults.is_empty() {
        "none".to_string()
    } else {
        s.faults
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!("faults     {faults}");
    println!(
        "events     {}",
        s.events
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    match s.dropped {
        Some(d) => println!("log drops  {d}"),
        None => println!("log drops  unknown"),
    }
    if let Some(v) = &s.verification {
        println!("provenance {}", v.provenance.notice);
        println!(
            "verify     {}: {} commands and {} steps re-run ({} resets{}), {} mismatches",
            if v.passed { "PASSED" } else { "FAILED" },
            v.commands_checked,
            v.steps_checked,
            v.resets,
            match v.reference_switches {
                0 => String::new(),
                n => format!(", {n} reference switches"),
            },
            v.mismatches
        );
        for m in &v.first_mismatches {
            println!("           {m}");
        }
        if let Some(e) = &v.explanation {
            println!("           {e}");
        }
        if let Some(u) = &v.unverified {
            println!("           {u}");
        }
    }
}

/// The warnings about a log read: its notes, another writer, a cut, gaps, unreadable
/// messages.
fn warn_about(path: &Path, session: &kmpcd::log::SessionLog) {
    for n in &session.notes {
        eprintln!("note: {n}");
    }
    let log = &session.contents;
    if let Some(lib) = &log.library
        && !lib.starts_with("kmpcd")
    {
        eprintln!(
            "warning: {}: an MCAP file written by `{lib}`, not by kmpcd",
            path.display()
        );
    }
    if let Some(t) = &log.truncated {
        eprintln!(
            "warning: {}: the log is truncated ({t}); read up to its last complete chunk",
            path.display()
        );
    }
    for g in &log.gaps {
        // a gap between the parts of a split log has no bytes of its own
        let what = if g.bytes == (0, 0) && g.location.is_some() {
            "messages missing"
        } else {
            "damaged bytes skipped"
        };
        eprintln!("warning: {}: {what}: {}", path.display(), g.describe());
    }
    for e in &log.parse_errors {
        eprintln!("warning: {}: unreadable message: {e}", path.display());
    }
}

/// `--serve`: plays the log into a Foxglove WebSocket server at `addr`.
#[cfg(feature = "live")]
fn serve(log: &Path, addr: std::net::SocketAddr, speed: f64) -> Result<()> {
    let p = kmpcd::live::playback::play(log, addr, speed, |a| {
        eprintln!(
            "kmpc replay: serving {} on ws://{a}; playing from the first subscription",
            log.display()
        )
    })?;
    eprintln!(
        "kmpc replay: played {} messages ({:.1} s of log) in {:.1} s",
        p.messages, p.duration, p.wall
    );
    Ok(())
}

/// `--serve` in a kmpc built without the live view: says so.
#[cfg(not(feature = "live"))]
fn serve(_log: &Path, _addr: std::net::SocketAddr, _speed: f64) -> Result<()> {
    bail!(
        "--serve: this kmpc was built without the live view (cargo feature `live`, on by \
         default; `scripts/run-all.sh` builds without it): build it with \
         `cargo build --release -p kmpc`"
    )
}

/// Runs `kmpc replay`.
pub fn run(args: &ReplayArgs) -> Result<()> {
    if let Some(addr) = &args.serve {
        let addr: std::net::SocketAddr = addr
            .parse()
            .with_context(|| format!("invalid --serve {addr:?}: allowed IP:PORT"))?;
        return serve(&args.log, addr, args.speed);
    }
    let session = kmpcd::log::read_session(&args.log)?;
    warn_about(&args.log, &session);
    let later = session.later_part().cloned();
    let log = session.contents;
    let mut summary = summarize(&args.log, &log, args.settle_time);
    if session.files.len() > 1 {
        summary.parts = session.files;
    }
    for w in summary.metrics.warnings() {
        eprintln!("warning: {}: {w}", args.log.display());
    }
    if args.verify && later.is_none() {
        summary.verification = Some(verify(&log)?);
    }
    if let Some(dir) = &args.csv {
        write_csv(dir, &log)?;
    }
    if let Some(png) = &args.plot {
        plot(png, &args.log, &log, &summary)?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_summary(&summary);
    }
    if args.verify
        && let Some(p) = &later
    {
        bail!(
            "cannot verify {} alone: it is part {} of a split log, and the controller's state \
             at its start is in the parts before it; verify needs the log from its first part \
             `{}`, which reads all its parts",
            args.log.display(),
            p.part,
            p.first
        );
    }
    if let Some(v) = &summary.verification
        && !v.passed
    {
        bail!(
            "verification failed: {} mismatches in {} commands ({}); {}",
            v.mismatches,
            v.commands_checked,
            v.provenance.notice,
            v.explanation
                .as_deref()
                .unwrap_or("no control command was logged")
        );
    }
    if let Some(v) = &summary.verification
        && !v.gaps.is_empty()
        && !args.allow_gaps
    {
        bail!(
            "verification incomplete: the log has {} gaps that lost messages (first: {}); {}; \
             pass --allow-gaps to accept it",
            v.gaps.len(),
            v.gaps[0],
            v.unverified.as_deref().unwrap_or("")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use kmpc_bus::ReferencePath;
    use kmpc_bus::messages::{RobotState, STATE_FLAG_LAST};
    use kmpcd::config::DaemonConfig;
    use kmpcd::core::Core;
    use kmpcd::incident::IncidentKind;
    use kmpcd::log::record::ReferenceUpdateRecord;
    use kmpcd::log::{BUILD_METADATA, BuildIdentity, LogHeader, LogRecord, LogWriter};
    use kmpcd::log::{CONFIG_ATTACHMENT, MODEL_ATTACHMENT};
    use kmpcd::tracker::build_tracker;
    use kmpcd::tracker::load_model;

    /// `kmpc replay --verify LOG` with every other option at its default (settle time 0.5 s).
    fn verify_args(log: &Path) -> ReplayArgs {
        ReplayArgs {
            log: log.to_path_buf(),
            json: false,
            csv: None,
            plot: None,
            verify: true,
            allow_gaps: false,
            settle_time: 0.5,
            serve: None,
            speed: 1.0,
        }
    }

    /// A daemon run without the bus: the core on the simulated plant, logged like kmpcd logs.
    fn logged_run(path: &Path, steps: usize) -> DaemonConfig {
        logged_run_with(path, steps, "", "", vec![])
    }

    /// [`logged_run`] with more configuration (`extra`, TOML, also attached), controller
    /// options the log does not show (`hidden`, TOML keys of `[controller]`: another
    /// controller's behaviour), and header metadata.
    fn logged_run_with(
        path: &Path,
        steps: usize,
        extra: &str,
        hidden: &str,
        metadata: Vec<(String, BTreeMap<String, String>)>,
    ) -> DaemonConfig {
        logged_run_with_paths(path, steps, extra, hidden, metadata, &[])
    }

    /// [`logged_run_with`] with reference paths sent at run time: `(k, path)` arrives
    /// before the state `k`.
    fn logged_run_with_paths(
        path: &Path,
        steps: usize,
        extra: &str,
        hidden: &str,
        metadata: Vec<(String, BTreeMap<String, String>)>,
        paths: &[(usize, kmpc_bus::ReferencePath)],
    ) -> DaemonConfig {
        let head = "[model]\nbuiltin = \"analytic\"\n[controller]\nschedule = \"self-triggered\"\n";
        let text = format!("{head}{extra}");
        let text = text.as_str();
        let config = DaemonConfig::from_toml(text, Path::new("/")).unwrap();
        let running =
            DaemonConfig::from_toml(&format!("{head}{hidden}{extra}"), Path::new("/")).unwrap();
        let (model, bytes) = load_model(&config).unwrap();
        let mut core = Core::new(build_tracker(&running, model).unwrap(), config.safety);
        let header = LogHeader {
            attachments: vec![
                (
                    CONFIG_ATTACHMENT.into(),
                    "application/toml".into(),
                    text.as_bytes().to_vec(),
                ),
                (
                    MODEL_ATTACHMENT.into(),
                    "application/octet-stream".into(),
                    bytes,
                ),
            ],
            metadata,
            reference_path: core.tracker().reference_path(),
            plan_points: config.controller.horizon + 1,
            ros2: None,
        };
        let log = LogWriter::start(path, &config.logging, header).unwrap();
        let plant = sim::Plant::new(config.plant.sim, config.controller.ts).unwrap();
        let mut x = State::zeros();
        let mut last_u = sim::Input::zeros();
        for k in 0..steps {
            let s = RobotState {
                stamp_ns: k as u64 * 50_000_000,
                sequence: k as u64,
                time: k as f64 * 0.05,
                x: x[0],
                y: x[1],
                theta: x[2],
                flags: if k + 1 == steps { STATE_FLAG_LAST } else { 0 },
                ..RobotState::default()
            };
            let mut sink = |o: kmpcd::core::Output| {
                if let kmpcd::core::Output::Command(c) = o {
                    last_u = sim::Input::new(c.v, c.delta);
                }
                match (LogRecord::from_output(&o, k as u64), o) {
                    (Some(r), _) => log.log(r),
                    (None, kmpcd::core::Output::Plan { stamp_ns, plan }) => log.log_plan(
                        k as u64,
                        stamp_ns,
                        plan.start as u64,
                        kmpcd::run::plan_points(&plan),
                    ),
                    (
                        None,
                        kmpcd::core::Output::ReferenceUpdate {
                            sequence,
                            stamp_ns,
                            commands,
                            points,
                            refused,
                        },
                    ) => log.log_reference_update(
                        k as u64,
                        ReferenceUpdateRecord::new(sequence, stamp_ns, commands, points, refused),
                    ),
                    (None, _) => {}
                }
            };
            for (_, p) in paths.iter().filter(|(at, _)| *at == k) {
                core.on_reference(p, &mut sink);
            }
            core.on_state(k as f64 * 0.05, &s, &mut sink);
            if k == 10 {
                core.on_tick(k as f64 * 0.05 + 0.2, &mut sink); // a stale episode: hold, reset
            }
            x = plant.step(&x, &last_u, k as f64 * 0.05);
        }
        log.finish().unwrap();
        config
    }

    #[test]
    fn verify_reproduces_a_run_and_catches_a_changed_command() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        logged_run(&path, 40);
        let log = kmpcd::log::read(&path).unwrap();
        let v = verify(&log).unwrap();
        assert!(v.passed, "{v:?}");
        // every command is checked: the 40 control commands and the stale episode's hold
        assert_eq!((v.commands_checked, v.steps_checked, v.resets), (41, 40, 1));

        let summary = summarize(&path, &log, 0.5);
        assert_eq!(summary.metrics.steps, 40);
        assert_eq!(summary.faults["stale-hold"], 1);
        assert!(
            summary.metrics.solves > 0 && summary.metrics.solves < 40,
            "self-triggered"
        );

        let mut tampered = log.clone();
        let i = tampered
            .commands
            .iter()
            .position(|(_, c)| c.state_sequence == 20)
            .unwrap();
        tampered.commands[i].1.v = f64::from_bits(tampered.commands[i].1.v.to_bits() ^ 1);
        let v = verify(&tampered).unwrap();
        assert!(!v.passed);
        assert_eq!(v.mismatches, 1, "{v:?}");
        assert!(v.first_mismatches[0].contains("state 20"), "{v:?}");

        // the daemon's own safety logic is what is checked: a changed hold is caught too, and
        // so is a state whose verdict was changed
        let mut hold_changed = log.clone();
        let i = hold_changed
            .commands
            .iter()
            .position(|(_, c)| CommandMode::from_u64(c.mode) == CommandMode::Hold)
            .unwrap();
        hold_changed.commands[i].1.delta += 1e-3;
        let v = verify(&hold_changed).unwrap();
        assert_eq!(v.mismatches, 1, "{v:?}");
        let mut verdict_changed = log.clone();
        verdict_changed.states[5].1.accepted = false;
        assert!(!verify(&verdict_changed).unwrap().passed);

        let mut no_reset = log.clone();
        no_reset
            .incidents
            .retain(|(_, i)| i.kind != IncidentKind::ControllerReset);
        assert!(!verify(&no_reset).unwrap().passed, "the reset matters");
    }

    #[test]
    fn verify_reproduces_a_switch_to_a_path_sent_at_run_time_and_a_refusal() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let taken = [[0.0, 0.0, 0.0], [3.0, 0.6, 0.3], [6.0, 1.2, 0.6]];
        let too_fast = [[0.0, 0.0, 0.0], [1.0, 40.0, 0.0]];
        let paths = [
            (20, ReferencePath::from_points(1, 0, &taken).unwrap()),
            (30, ReferencePath::from_points(2, 1, &too_fast).unwrap()),
        ];
        logged_run_with_paths(&path, 50, "", "", vec![], &paths);
        let log = kmpcd::log::read(&path).unwrap();
        assert_eq!(log.reference_updates.len(), 2);
        let (_, first) = &log.reference_updates[0];
        assert_eq!(
            (first.sequence, first.commands),
            (0, 21),
            "after the hold at 10"
        );
        assert_eq!(first.points, taken);
        assert_eq!(first.refused, None);
        let refused = log.reference_updates[1].1.refused.as_deref().unwrap();
        assert!(refused.contains("input box cannot follow"), "{refused}");
        let switch = log
            .incidents
            .iter()
            .find(|(_, i)| i.kind == IncidentKind::ReferenceSwitched)
            .unwrap()
            .1;
        assert_eq!(switch.state_sequence, 20);
        let (_, r20) = log
            .references
            .iter()
            .find(|(_, r)| r.sequence == 20)
            .unwrap();
        assert_eq!(
            [r20.x, r20.y],
            [0.0, 0.0],
            "the path's first point at the switch"
        );

        let v = verify(&log).unwrap();
        assert!(v.passed, "{v:#?}");
        assert_eq!(v.reference_switches, 1);
        assert_eq!(summarize(&path, &log, 0.5).faults["reference-refused"], 1);

        // without the path the re-run keeps the circle: its reference points and commands
        // differ from the log's from the switch on
        let mut lost = log.clone();
        lost.reference_updates.remove(0);
        let v = verify(&lost).unwrap();
        assert!(!v.passed);
        assert!(
            v.first_mismatches.iter().any(|m| m.contains("state 20")),
            "{v:#?}"
        );
        // a path fed one command later switches one state later: caught
        let mut late = log.clone();
        late.reference_updates[0].1.commands += 1;
        assert!(!verify(&late).unwrap().passed);
    }

    #[test]
    fn csv_and_plot_are_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        logged_run(&path, 30);
        let args = ReplayArgs {
            json: true,
            csv: Some(dir.path().join("csv")),
            plot: Some(dir.path().join("run.png")),
            ..verify_args(&path)
        };
        run(&args).unwrap();
        let states = std::fs::read_to_string(dir.path().join("csv/states.csv")).unwrap();
        assert_eq!(states.lines().count(), 31);
        let steps = std::fs::read_to_string(dir.path().join("csv/steps.csv")).unwrap();
        assert_eq!(steps.lines().count(), 31);
        assert!(steps.lines().next().unwrap().contains("solve_time"));
        let png = std::fs::read(dir.path().join("run.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        // the Foxglove channels are there, protobuf, and not read as JSON
        let log = kmpcd::log::read(&path).unwrap();
        assert!(log.parse_errors.is_empty(), "{:?}", log.parse_errors);
        let solves = log.steps.iter().filter(|(_, s)| s.report.solved).count() as u64;
        assert_eq!(log.messages["/plan"], solves, "a plan per solve");
        assert_eq!(log.messages["/reference/path"], 1);
        assert_eq!(log.schemas["/plan"], "foxglove.SceneUpdate");
    }

    /// The log's `kmpc.build` record replaced: a log written by another kmpcd.
    fn written_by(log: &LogContents, version: &str, controller: &str) -> LogContents {
        let mut old = log.clone();
        let build = old.metadata.get_mut(BUILD_METADATA).unwrap();
        build.insert("version".into(), version.into());
        build.insert("controller".into(), controller.into());
        build.insert("controller_behaviour".into(), "0000000000000000".into());
        old
    }

    fn tamper(log: &mut LogContents, state_sequence: u64) {
        let i = log
            .commands
            .iter()
            .position(|(_, c)| c.state_sequence == state_sequence)
            .unwrap();
        log.commands[i].1.v = f64::from_bits(log.commands[i].1.v.to_bits() ^ 1);
    }

    #[test]
    fn verify_names_the_logs_version_and_controller_against_this_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        logged_run(&path, 20);
        let log = kmpcd::log::read(&path).unwrap();
        let here = BuildIdentity::current();
        assert!(!here.controller_behaviour.starts_with("error"), "{here:?}");
        assert_eq!(log.metadata[BUILD_METADATA], here.to_metadata());
        assert_eq!(
            log.library.as_deref(),
            Some(concat!("kmpcd ", env!("CARGO_PKG_VERSION")))
        );

        // this controller: reproduced; a mismatch is said not to come from a controller change
        let v = verify(&log).unwrap();
        assert!(v.passed, "{v:?}");
        let p = &v.provenance;
        assert_eq!(
            (p.same_version, p.same_controller),
            (Some(true), Some(true))
        );
        assert!(p.notice.contains("the same controller"), "{}", p.notice);
        assert!(v.explanation.is_none());
        let mut changed = log.clone();
        tamper(&mut changed, 7);
        let v = verify(&changed).unwrap();
        assert!(!v.passed);
        let e = v.explanation.unwrap();
        assert!(e.contains("not explained by a controller change"), "{e}");

        // an older kmpcd: its version and controller are named, then the mismatches
        let mut old = written_by(&log, "0.0.9", "00000000deadbeef");
        tamper(&mut old, 7);
        let v = verify(&old).unwrap();
        assert!(!v.passed);
        let p = &v.provenance;
        assert_eq!(p.log_version.as_deref(), Some("0.0.9"));
        assert_eq!(
            (p.same_version, p.same_controller),
            (Some(false), Some(false))
        );
        assert!(p.notice.contains("kmpcd 0.0.9"), "{}", p.notice);
        assert!(
            p.notice.contains(&format!("kmpc {}", here.version)),
            "{}",
            p.notice
        );
        assert!(p.notice.contains("another controller"), "{}", p.notice);
        assert!(p.notice.contains("computes differently"), "{}", p.notice);
        assert!(
            p.notice.contains("not expected to reproduce"),
            "{}",
            p.notice
        );
        assert!(v.explanation.unwrap().contains("expected"));

        // the same version, another controller (a development build): said so too
        let p = provenance(&written_by(&log, &here.version, "00000000deadbeef"));
        assert_eq!(
            (p.same_version, p.same_controller),
            (Some(true), Some(false))
        );
        assert!(p.notice.contains("at the same version"), "{}", p.notice);

        // a log from before the fingerprint: only the daemon's metadata has the version
        let mut before = log.clone();
        before.metadata.remove(BUILD_METADATA);
        before.metadata.insert(
            "kmpcd".into(),
            BTreeMap::from([("version".to_string(), here.version.clone())]),
        );
        tamper(&mut before, 7);
        let v = verify(&before).unwrap();
        let p = &v.provenance;
        assert_eq!((p.same_version, p.same_controller), (Some(true), None));
        assert!(
            p.notice.contains("no controller fingerprint"),
            "{}",
            p.notice
        );
        let e = v.explanation.unwrap();
        assert!(e.contains("the versions are equal"), "{e}");
        // and without even that, the MCAP header's library still names the version
        before.metadata.clear();
        let p = provenance(&before);
        assert_eq!(p.log_version.as_deref(), Some(env!("CARGO_PKG_VERSION")));
    }

    /// The record an older writer would have left (a header record of the same name is written
    /// after the writer's own, so it is the one read back).
    fn old_build_record(version: &str) -> Vec<(String, BTreeMap<String, String>)> {
        let mut build = BuildIdentity::current().to_metadata();
        build.insert("version".into(), version.into());
        build.insert("controller".into(), "0123456789abcdef".into());
        vec![(BUILD_METADATA.into(), build)]
    }

    #[test]
    fn replay_verify_of_a_log_written_by_an_older_controller_fails_naming_it() {
        // an older controller: without the relinearization its commands differ
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.mcap");
        logged_run_with(
            &path,
            20,
            "",
            "relinearize = false\n",
            old_build_record("0.0.1"),
        );
        let log = kmpcd::log::read(&path).unwrap();
        let v = verify(&log).unwrap();
        assert!(!v.passed && v.mismatches > 0, "{v:?}");
        assert_eq!(v.provenance.log_version.as_deref(), Some("0.0.1"));
        assert_eq!(v.provenance.same_controller, Some(false));
        let args = verify_args(&path);
        let e = format!("{:#}", run(&args).unwrap_err());
        assert!(e.contains("verification failed"), "{e}");
        assert!(e.contains("kmpcd 0.0.1"), "{e}");
        assert!(e.contains("another controller"), "{e}");
        assert!(!kmpcd::log::is_not_an_mcap_log(&run(&args).unwrap_err()));

        // only the record is old, the commands are this controller's: reproduced, and said
        let path = dir.path().join("relabelled.mcap");
        logged_run_with(&path, 20, "", "", old_build_record("0.0.1"));
        let v = verify(&kmpcd::log::read(&path).unwrap()).unwrap();
        assert!(v.passed, "{v:?}");
        assert!(v.provenance.notice.contains("kmpcd 0.0.1"));
    }

    #[test]
    fn a_split_log_verifies_from_its_first_part_as_the_unsplit_one() {
        let dir = tempfile::tempdir().unwrap();
        let (whole, path) = (dir.path().join("whole.mcap"), dir.path().join("run.mcap"));
        logged_run(&whole, 200);
        // 10 s of robot time in parts of at most 2 s (the wall clock may end one earlier)
        logged_run_with(&path, 200, "[logging]\nsplit_after = 2.0\n", "", vec![]);
        let unsplit = verify(&kmpcd::log::read(&whole).unwrap()).unwrap();
        let session = kmpcd::log::read_session(&path).unwrap();
        let parts = session.files.len();
        assert!(parts >= 5, "{parts} parts");
        assert_eq!(session.files[1], dir.path().join("run.part-2.mcap"));
        let split = verify(&session.contents).unwrap();
        assert!(split.passed && unsplit.passed, "{split:?}");
        assert_eq!(
            (split.steps_checked, split.commands_checked),
            (unsplit.steps_checked, unsplit.commands_checked)
        );
        assert!(split.steps_checked > 0);
        run(&verify_args(&path)).unwrap();
        // a later part alone: summarized, but not verified
        let later = dir.path().join("run.part-3.mcap");
        let e = format!("{:#}", run(&verify_args(&later)).unwrap_err());
        assert!(
            e.contains("it is part 3 of a split log")
                && e.contains("verify needs the log from its first part `run.mcap`"),
            "{e}"
        );
        run(&ReplayArgs {
            verify: false,
            ..verify_args(&later)
        })
        .unwrap();
        // a middle part gone: a gap, verified up to it only with --allow-gaps
        std::fs::remove_file(&later).unwrap();
        let log = kmpcd::log::read_session(&path).unwrap().contents;
        assert_eq!(log.gaps.len(), 1, "{:?}", log.gaps);
        assert!(log.gaps[0].lost_messages());
        let e = format!("{:#}", run(&verify_args(&path)).unwrap_err());
        assert!(
            e.starts_with("verification incomplete: the log has 1 gaps that lost messages (first: between `run.part-2.mcap` and `run.part-4.mcap`: part 3 (`run.part-3.mcap`) is missing;"),
            "{e}"
        );
        let mut args = verify_args(&path);
        args.allow_gaps = true;
        run(&args).unwrap();
    }

    #[test]
    fn verify_of_a_log_with_a_gap_says_so_and_fails_unless_gaps_are_allowed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        logged_run_with(&path, 40, "[logging]\nchunk_size = 4096\n", "", vec![]);
        let mut bytes = std::fs::read(&path).unwrap();
        let whole = kmpcd::log::read(&path).unwrap();
        // damage the middle of a chunk in the second half of the log
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let c = &summary.chunk_indexes[summary.chunk_indexes.len() * 2 / 3];
        let mid = (c.chunk_start_offset + c.chunk_length / 2) as usize;
        for b in &mut bytes[mid..mid + 16] {
            *b ^= 0x5a;
        }
        let damaged = dir.path().join("damaged.mcap");
        std::fs::write(&damaged, &bytes).unwrap();
        let log = kmpcd::log::read(&damaged).unwrap();
        assert_eq!(log.truncated, None);
        assert_eq!(log.gaps.len(), 1, "{:?}", log.gaps);
        assert!(log.gaps[0].lost_messages());
        assert!(log.states.len() < whole.states.len() && log.states.len() > 20);
        let v = verify(&log).unwrap();
        assert!(v.passed, "what is before the gap verifies: {v:?}");
        assert_eq!(v.gaps.len(), 1);
        assert!(
            v.unverified.as_deref().unwrap().contains("not verified"),
            "{v:?}"
        );
        let summary = summarize(&damaged, &log, 0.5);
        assert_eq!(summary.gaps, log.gaps);
        let mut args = verify_args(&damaged);
        let e = format!("{:#}", run(&args).unwrap_err());
        assert!(
            e.starts_with("verification incomplete: the log has 1 gaps that lost messages"),
            "{e}"
        );
        assert!(e.contains("pass --allow-gaps"), "{e}");
        args.allow_gaps = true;
        run(&args).unwrap();
        // without --verify the gap is a warning, not a failure
        args.verify = false;
        args.allow_gaps = false;
        run(&args).unwrap();
    }

    #[test]
    fn a_file_that_is_not_a_log_is_refused_and_a_cut_log_verifies_what_is_there() {
        let dir = tempfile::tempdir().unwrap();
        let model = dir.path().join("model.mcap");
        std::fs::write(
            &model,
            koopman::format::to_bytes(&apst_mpc::analytic::kinematic_bilinear(
                2,
                0.05,
                &sim::BicycleParams::nominal(),
            )),
        )
        .unwrap();
        for verify in [false, true] {
            let args = ReplayArgs {
                csv: Some(dir.path().join("csv")),
                verify,
                ..verify_args(&model)
            };
            let e = run(&args).unwrap_err();
            assert!(kmpcd::log::is_not_an_mcap_log(&e), "{e:#}");
            assert!(format!("{e:#}").contains("not an MCAP log"), "{e:#}");
        }
        assert!(
            !dir.path().join("csv").exists(),
            "nothing written for a bad file"
        );

        // a log in chunks of 4 KiB, cut: each prefix verifies what it holds
        let path = dir.path().join("run.mcap");
        logged_run_with(&path, 30, "[logging]\nchunk_size = 4096\n", "", vec![]);
        let bytes = std::fs::read(&path).unwrap();
        let mut seen = std::collections::BTreeSet::new();
        for cut in (0..bytes.len()).step_by(61) {
            let Ok(part) = kmpcd::log::reader::read_bytes(&bytes[..cut]) else {
                assert!(cut < 8);
                continue;
            };
            if part.commands.is_empty() || !seen.insert(part.commands.len()) {
                continue;
            }
            assert!(part.truncated.is_some());
            let v = verify(&part).unwrap();
            assert!(v.passed, "cut at {cut}: {v:?}");
            assert_eq!(v.commands_checked, part.commands.len());
        }
        assert!(seen.len() >= 3, "{seen:?}");
    }
}
