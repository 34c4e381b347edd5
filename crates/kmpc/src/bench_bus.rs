//! `kmpc bench-bus`: the daemon's state-to-command latency over the bus, and the MCAP writer
//! at 1 kHz.
use crate::daemon::Daemon;
use crate::latency::{Latency, latency};
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use kmpc_bus::Bus;
use kmpc_bus::messages::{COMMAND_FLAG_SOLVED, Command, RobotState, STATE_FLAG_LAST};
use kmpcd::config::LoggingConfig;
use kmpcd::log::writer::wall_ns;
use kmpcd::log::{LogHeader, LogRecord, LogWriter};
use serde::Serialize;
use sim::{Input, Plant, PlantConfig, State};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Options of `kmpc bench-bus`.
#[derive(Debug, Args)]
#[command(
    about = "Benchmark the bus: state-to-command latency of kmpcd, and MCAP logging at 1 kHz",
    after_long_help = "Starts kmpcd (from the directory of this executable) on a bus of its own \
                  with APST-MPC on the built-in default model and the circle, and acts as the \
                  plant in lock-step: each state is published and the time until the command \
                  answering it arrives (woken by the command's event, no polling) is measured, \
                  split into steps without a solve and steps with one. Then the MCAP writer is \
                  fed a state, a command and a controller step every millisecond and its drops \
                  are counted."
)]
pub struct BenchBusArgs {
    /// Lock-step runs of the 20-s circle (400 steps each).
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Seconds of logging at --log-rate (0 skips it).
    #[arg(long, default_value_t = 60.0)]
    pub log_seconds: f64,
    /// Control rate of the logging benchmark (Hz).
    #[arg(long, default_value_t = 1000.0)]
    pub log_rate: f64,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
    /// Turn on kmpcd's live view and attach a viewer that subscribes to every channel.
    #[arg(long)]
    pub viewer: bool,
    /// With --viewer: the viewer pauses this long (µs) after each message, a slow viewer.
    #[arg(long, default_value_t = 0.0)]
    pub viewer_pause_us: f64,
}

/// What the live view and its viewer did (`--viewer`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct ViewerBench {
    /// The viewer's pause after each message (µs).
    pub pause_us: f64,
    /// Poses in the daemon's log.
    pub poses_logged: u64,
    /// Poses the viewer received.
    pub poses_received: u64,
    /// Messages the viewer received per topic.
    pub received: BTreeMap<String, u64>,
    /// Records the live view handed to its server (kmpcd's count).
    pub live_records: u64,
    /// Records its queue dropped (kmpcd's count).
    pub live_dropped: u64,
    /// Plans it dropped (kmpcd's count).
    pub live_plans_dropped: u64,
}

/// The logging benchmark's result.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct LoggingBench {
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// Duration (s).
    pub seconds: f64,
    /// Records queued (3 per control step).
    pub records: u64,
    /// Records dropped.
    pub dropped: u64,
    /// Log size (bytes).
    pub bytes: u64,
    /// Longest time one `log` call took (µs): the loop never waits on the disk.
    pub max_log_call_us: f64,
}

/// The benchmark's result.
#[derive(Debug, Clone, Default, Serialize)]
pub struct BenchBus {
    /// Steps without a solve.
    pub no_solve: Latency,
    /// Steps with a solve.
    pub solve: Latency,
    /// The logging benchmark.
    pub logging: LoggingBench,
    /// The live view and its viewer (`--viewer`).
    pub viewer: Option<ViewerBench>,
}

/// The address the live view of kmpcd (its stderr in `err`) listens on, once it says.
fn live_address(err: &Path) -> Result<std::net::SocketAddr> {
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let text = std::fs::read_to_string(err).unwrap_or_default();
        if let Some(a) = text
            .lines()
            .find_map(|l| l.split("live view on ws://").nth(1))
        {
            return a.trim().parse().context("kmpcd's live view address");
        }
        if Instant::now() > until {
            bail!("kmpcd's live view did not start: {text}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// kmpcd's final live view counters from its stderr: records, dropped, plans dropped.
fn live_counts(err: &Path) -> Option<(u64, u64, u64)> {
    let text = std::fs::read_to_string(err).ok()?;
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("kmpcd: live view: "))?;
    let n: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|w| w.parse().ok())
        .collect();
    (n.len() == 3).then(|| (n[0], n[1], n[2]))
}

/// kmpcd's configuration for the lock-step runs: its own bus (`prefix`, under `dir`),
/// APST-MPC on the default model and the circle, a log, and the live view with `--viewer`.
fn daemon_config(args: &BenchBusArgs, dir: &Path, prefix: &str) -> String {
    format!(
        "[bus]\nrobot = \"bench\"\niceoryx_prefix = \"{prefix}\"\nroot_path = \"{}\"\n\
         [controller]\nschedule = \"self-triggered\"\n\
         [safety]\nhold_after_periods = 200.0\nstop_after = 20.0\n\
         [logging]\npath = \"{}\"\n{}",
        dir.join("iceoryx2").display(),
        dir.join("bench.mcap").display(),
        if args.viewer {
            "[live]\nlisten = \"127.0.0.1:0\"\n"
        } else {
            ""
        }
    )
}

/// The state → command latencies of `--runs` lock-step runs against a kmpcd of its own:
/// without a solve, with one, and what the viewer saw (`--viewer`).
fn bus_latency(args: &BenchBusArgs, dir: &Path) -> Result<(Latency, Latency, Option<ViewerBench>)> {
    let prefix = format!("kmpcbench{}_", std::process::id());
    let config_path = dir.join("kmpcd.toml");
    std::fs::write(&config_path, daemon_config(args, dir, &prefix))?;
    let err = dir.join("kmpcd.err");
    let runs = (|| {
        let mut daemon = Daemon::start(&config_path, &err, false)?;
        daemon.wait_ready(Duration::from_secs(30))?;
        let viewer = if args.viewer {
            let addr = live_address(&err)?;
            let pause = Duration::from_secs_f64(args.viewer_pause_us.max(0.0) * 1e-6);
            let v = super::bench_viewer::attach(addr, pause)?;
            // its subscriptions are in before the first state
            v.wait_for_first(Duration::from_secs(30))?;
            Some(v)
        } else {
            None
        };
        let bus = kmpc_bus::BusConfig {
            robot: "bench".into(),
            iceoryx_prefix: prefix.clone(),
            root_path: Some(dir.join("iceoryx2")),
            ..kmpc_bus::BusConfig::default()
        };
        let latencies = lock_step_runs(args.runs, &bus)?;
        // the daemon exits (and prints its live view's counts) before the viewer is read
        daemon.stop()?;
        Ok::<_, anyhow::Error>((latencies, viewer))
    })();
    kmpc_bus::services::remove_shared_memory(&prefix);
    let ((quiet, solving), viewer) = runs?;
    let viewer = match viewer {
        Some(v) => Some(viewer_bench(args, dir, v.finish()?.messages)?),
        None => None,
    };
    Ok((latency(quiet), latency(solving), viewer))
}

/// What the viewer received beside what kmpcd logged and its live view counted.
fn viewer_bench(
    args: &BenchBusArgs,
    dir: &Path,
    received: BTreeMap<String, u64>,
) -> Result<ViewerBench> {
    let (live_records, live_dropped, live_plans_dropped) =
        live_counts(&dir.join("kmpcd.err")).unwrap_or_default();
    let log = kmpcd::log::read(&dir.join("bench.mcap"))?;
    Ok(ViewerBench {
        pause_us: args.viewer_pause_us,
        poses_logged: log.messages.get("/pose").copied().unwrap_or(0),
        poses_received: received.get("/pose").copied().unwrap_or(0),
        received,
        live_records,
        live_dropped,
        live_plans_dropped,
    })
}

/// Steps of one lock-step run: the 20-s circle at Ts = 0.05 s.
const RUN_STEPS: u64 = 400;

/// `runs` lock-step runs as the plant on `bus`: each state is published and the time until
/// the command answering it arrives is measured. The latencies (µs) of the steps without a
/// solve and of those with one.
fn lock_step_runs(runs: usize, bus: &kmpc_bus::BusConfig) -> Result<(Vec<f64>, Vec<f64>)> {
    let node = Bus::new(bus, &bus.plant_node_name())?;
    let states = node.state_sender()?;
    let commands = node.command_receiver()?;
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("{e:?}"))?;
    let guard = waitset
        .attach_notification(commands.listener())
        .map_err(|e| anyhow!("{e:?}"))?;
    let plant = Plant::new(PlantConfig::default(), 0.05)?;
    let (mut quiet, mut solving) = (Vec::new(), Vec::new());
    let bar = indicatif::ProgressBar::new(runs as u64 * RUN_STEPS);
    for _ in 0..runs {
        let mut x = State::zeros();
        for k in 0..RUN_STEPS {
            let msg = RobotState {
                stamp_ns: k * 50_000_000,
                sequence: k,
                time: k as f64 * 0.05,
                x: x[0],
                y: x[1],
                theta: x[2],
                flags: if k == RUN_STEPS - 1 {
                    STATE_FLAG_LAST
                } else {
                    0
                },
                ..RobotState::default()
            };
            let sent = Instant::now();
            states.send(msg)?;
            let (c, at) = answer(&waitset, &guard, &commands, k, sent)?;
            let us = (at - sent).as_secs_f64() * 1e6;
            if c.flags & COMMAND_FLAG_SOLVED != 0 {
                solving.push(us)
            } else {
                quiet.push(us)
            }
            x = plant.step(&x, &Input::new(c.v, c.delta), k as f64 * 0.05);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    Ok((quiet, solving))
}

/// The command answering state `k` (sent at `sent`) and when it arrived, woken by the
/// command's event (no polling); an error after 10 s.
fn answer(
    waitset: &WaitSet<ipc::Service>,
    guard: &WaitSetGuard<'_, '_, ipc::Service>,
    commands: &kmpc_bus::services::Receiver<Command>,
    k: u64,
    sent: Instant,
) -> Result<(Command, Instant)> {
    let mut answer: Option<(Command, Instant)> = None;
    while answer.is_none() {
        let r = waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(guard) {
                        commands.drain_notifications();
                        while let Ok(Some(c)) = commands.receive() {
                            if c.state_sequence == k {
                                answer = Some((c, Instant::now()));
                            }
                        }
                    }
                    CallbackProgression::Continue
                },
                Duration::from_secs(10),
            )
            .map_err(|e| anyhow!("{e:?}"))?;
        if matches!(
            r,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ) {
            bail!("interrupted");
        }
        if answer.is_none() && sent.elapsed() > Duration::from_secs(10) {
            bail!("no answer to state {k}");
        }
    }
    Ok(answer.expect("the loop ends with an answer"))
}

fn logging(args: &BenchBusArgs, dir: &Path) -> Result<LoggingBench> {
    let path = dir.join("log-bench.mcap");
    let w = LogWriter::start(&path, &LoggingConfig::default(), LogHeader::default())?;
    let period = Duration::from_secs_f64(1.0 / args.log_rate);
    let steps = (args.log_seconds * args.log_rate).round() as u64;
    let report = apst_mpc::StepReport {
        u: [0.5, 0.1],
        w: [0.5, 0.2],
        solved: true,
        solver_status: apst_mpc::SolveStatus::Solved,
        iterations: 9,
        solve_time: 0.0008,
        solver_time: 0.0006,
        cost: Some(1.25),
        terminal_slack: Some(0.0),
        disturbance: Some([0.01, -0.02, 0.003]),
        ..apst_mpc::StepReport::new(0, apst_mpc::TriggerReason::Scheduled, 25, 3)
    };
    let start = Instant::now();
    let mut max_call = 0.0f64;
    let bar = indicatif::ProgressBar::new(steps);
    for k in 0..steps {
        let due = start + period * k as u32;
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let t = k as f64 / args.log_rate;
        let state = RobotState {
            stamp_ns: (t * 1e9) as u64,
            sequence: k,
            time: t,
            x: t.cos(),
            y: t.sin(),
            theta: t,
            ..RobotState::default()
        };
        let command = Command {
            stamp_ns: state.stamp_ns,
            sequence: k,
            state_sequence: k,
            v: 0.5,
            delta: 0.1,
            ..Command::default()
        };
        let reference = kmpc_bus::ReferencePoint {
            stamp_ns: state.stamp_ns,
            sequence: k,
            time: t,
            x: t.cos(),
            y: t.sin(),
            theta: t,
            ..Default::default()
        };
        let now = wall_ns();
        let call = Instant::now();
        w.log(LogRecord::State {
            log_ns: now,
            msg: state,
            accepted: true,
        });
        w.log(LogRecord::Command {
            log_ns: now,
            msg: command,
        });
        w.log(LogRecord::Step {
            log_ns: now,
            sequence: k,
            state_sequence: k,
            stamp_ns: state.stamp_ns,
            report: apst_mpc::StepReport {
                k: k as usize,
                ..report
            },
            reference,
        });
        max_call = max_call.max(call.elapsed().as_secs_f64() * 1e6);
        if k % 1000 == 0 {
            bar.set_position(k);
        }
    }
    bar.finish_and_clear();
    let stats = w.finish()?;
    Ok(LoggingBench {
        rate_hz: args.log_rate,
        seconds: args.log_seconds,
        records: stats.records + stats.dropped,
        dropped: stats.dropped,
        bytes: std::fs::metadata(&path)?.len(),
        max_log_call_us: max_call,
    })
}

/// Runs `kmpc bench-bus`.
pub fn run(args: &BenchBusArgs) -> Result<()> {
    if args.runs == 0
        || !(args.log_rate > 0.0 && args.log_rate <= 100_000.0)
        || !(0.0..=3600.0).contains(&args.log_seconds)
    {
        bail!("--runs must be ≥ 1, --log-rate in (0, 1e5] Hz, --log-seconds in [0, 3600]");
    }
    let dir = tempfile_dir()?;
    let (no_solve, solve, viewer) = bus_latency(args, &dir)?;
    let logging = if args.log_seconds > 0.0 {
        logging(args, &dir)?
    } else {
        LoggingBench::default()
    };
    let _ = std::fs::remove_dir_all(&dir);
    let r = BenchBus {
        no_solve,
        solve,
        logging,
        viewer,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        for (name, l) in [("without a solve", &r.no_solve), ("with a solve", &r.solve)] {
            println!(
                "state → command {name}: {} steps, p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
                l.n, l.p50_us, l.p99_us, l.max_us
            );
        }
        if let Some(v) = &r.viewer {
            println!(
                "live view with a viewer (pause {} µs per message): {} of {} poses received; \
                 kmpcd published {} records, dropped {} records and {} plans",
                v.pause_us,
                v.poses_received,
                v.poses_logged,
                v.live_records,
                v.live_dropped,
                v.live_plans_dropped
            );
        }
        let g = &r.logging;
        if g.seconds == 0.0 {
            return Ok(());
        }
        println!(
            "logging at {} Hz for {} s: {} records, {} dropped, {:.1} MB, \
             longest log call {:.1} µs",
            g.rate_hz,
            g.seconds,
            g.records,
            g.dropped,
            g.bytes as f64 / 1e6,
            g.max_log_call_us
        );
    }
    Ok(())
}

fn tempfile_dir() -> Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("kmpc-bench-bus-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
