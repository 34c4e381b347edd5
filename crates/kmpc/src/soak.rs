//! `kmpc soak`: the real-time plant and kmpcd at 20 Hz with MCAP logging, for a long run on
//! a machine kept busy by CPU hogs; missed deadlines, latency, the daemon's memory, log drops.
use crate::daemon::Daemon;
use crate::latency::Latency;
use crate::plant_summary::PlantSummary;
use anyhow::{Context, Result, anyhow, bail};
use clap::{Args, ValueEnum};
use kmpc_bus::services::remove_shared_memory;
use kmpcd::RunSummary;
use serde::Serialize;
use std::io::Read;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

mod rss;
pub use rss::{RssPart, RssSample, rss_parts, rss_slope};

/// Scheduling policy on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PolicyArg {
    /// The normal scheduler.
    Other,
    /// `SCHED_FIFO` (root or `CAP_SYS_NICE`).
    Fifo,
    /// `SCHED_RR` (root or `CAP_SYS_NICE`).
    Rr,
}

/// Options of `kmpc soak`.
#[derive(Debug, Args)]
#[command(
    about = "Soak test: the real-time plant and kmpcd at 20 Hz with logging, under CPU hogs",
    after_long_help = "Starts kmpcd (from the directory of this executable; APST-MPC on the \
                  built-in default model, the circle for the whole run, MCAP logging) and \
                  `kmpc plant` in real-time mode at Ts = 50 ms on a bus of their own, with \
                  --hogs busy-loop threads at nice 0 in this process. The daemon's control \
                  loop (its [realtime] table) and the plant run under --policy at --priority. \
                  Reports missed deadlines (ticks of the plant at which the command answering \
                  the previous state had not arrived), the state → command latency seen by the \
                  plant, the daemon's resident memory (from /proc) after --warmup, at the end \
                  and every --rss-every seconds, with the least-squares slope of those samples \
                  after the warm-up (kB/hour), the same samples per log part (first, last, \
                  min, max: the writer's memory is a sawtooth that starts over at each split, \
                  so a leak is peaks that rise from part to part), and the log's dropped \
                  records. --split-after splits the log into parts (the MCAP writer keeps an \
                  index entry per chunk until its file is finished); --no-log runs without a \
                  log, to tell the \
                  log's memory from the loop's. Exits with 1 \
                  when a deadline was missed, unless --allow-misses."
)]
pub struct SoakArgs {
    /// Length of the run (s).
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Busy-loop threads at nice 0 (default: one per core).
    #[arg(long)]
    pub hogs: Option<usize>,
    /// Scheduling policy of the daemon's control loop and of the plant.
    #[arg(long, value_enum, default_value_t = PolicyArg::Fifo)]
    pub policy: PolicyArg,
    /// Priority under fifo or rr (1–99).
    #[arg(long, default_value_t = 50)]
    pub priority: u32,
    /// Pin the daemon's control loop to this CPU.
    #[arg(long)]
    pub daemon_cpu: Option<usize>,
    /// Pin the plant to this CPU.
    #[arg(long)]
    pub plant_cpu: Option<usize>,
    /// The daemon's memory is first read this long (s) after the plant starts; the RSS slope
    /// is fitted to the samples from then on.
    #[arg(long, default_value_t = 10.0)]
    pub warmup: f64,
    /// Sample the daemon's resident memory this often (s) for the RSS slope.
    #[arg(long, default_value_t = 10.0)]
    pub rss_every: f64,
    /// Keep the run's files (configuration, log, the daemon's stderr, the plant's trace of
    /// applied commands) in this directory.
    #[arg(long)]
    pub keep: Option<PathBuf>,
    /// Split the daemon's log into parts of this many seconds (`[logging] split_after`),
    /// which bounds the log writer's memory; the daemon's default (an hour) without it.
    #[arg(long, value_name = "SECONDS", conflicts_with = "no_log")]
    pub split_after: Option<f64>,
    /// Run the daemon without a log: a control run that tells the log writer's memory from
    /// the control loop's.
    #[arg(long)]
    pub no_log: bool,
    /// Exit with 0 also when deadlines were missed.
    #[arg(long)]
    pub allow_misses: bool,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// The soak's result.
#[derive(Debug, Clone, Serialize)]
pub struct Soak {
    /// Length of the run (s).
    pub duration_s: f64,
    /// Busy-loop threads.
    pub hogs: usize,
    /// Scheduling policy of the loop and the plant.
    pub policy: String,
    /// Their priority (0 under `other`).
    pub priority: u32,
    /// States the plant published.
    pub states: u64,
    /// Commands the daemon published.
    pub commands: u64,
    /// Plant ticks at which the command answering the previous state had not arrived.
    pub missed_deadlines: u64,
    /// State → command, as the plant saw it.
    pub latency: Latency,
    /// Plant ticks more than `Ts / 2` late (the plant held up, not the daemon: its state, and
    /// so the deadline, moved with it).
    pub late_ticks: u64,
    /// The longest time between two plant ticks (µs).
    pub max_tick_gap_us: f64,
    /// The daemon's resident memory after the warm-up (kB).
    pub rss_start_kb: u64,
    /// The daemon's resident memory when the plant had finished (kB).
    pub rss_end_kb: u64,
    /// `rss_end_kb − rss_start_kb` (kB).
    pub rss_growth_kb: i64,
    /// The largest resident memory seen (kB, sampled every second).
    pub rss_max_kb: u64,
    /// The daemon's resident memory every `--rss-every` seconds from the plant's start, and
    /// when the plant had finished.
    pub rss_samples: Vec<RssSample>,
    /// The least-squares slope of the samples at or after the warm-up (kB/hour); `null` with
    /// fewer than two of them.
    pub rss_slope_kb_per_hour: Option<f64>,
    /// The samples cut at the log's splits (every `split_after` seconds; empty without a
    /// log): the peak of each part tells a sawtooth that levels off from a leak.
    pub rss_parts: Vec<RssPart>,
    /// The daemon's faults (stale holds, clamped commands, …).
    pub daemon_faults: u64,
    /// Log records written.
    pub log_records: u64,
    /// Log records dropped.
    pub log_dropped: u64,
    /// True when writing the log failed.
    pub log_failed: bool,
    /// The log's size (bytes, all its parts).
    pub log_bytes: u64,
    /// The log's files (its parts when split; 0 with `--no-log`).
    pub log_files: usize,
    /// The 1-minute load average at the end.
    pub load_average: f64,
}

/// The `VmRSS` of process `pid` (kB).
fn rss_kb(pid: i32) -> Result<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))
        .with_context(|| format!("cannot read /proc/{pid}/status"))?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .ok_or_else(|| anyhow!("no VmRSS in /proc/{pid}/status"))
}

fn load_average() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(f64::NAN)
}

/// Busy loops at the normal priority until `stop`.
fn start_hogs(n: usize, stop: &Arc<AtomicBool>) -> Result<Vec<std::thread::JoinHandle<()>>> {
    (0..n)
        .map(|i| {
            let stop = stop.clone();
            std::thread::Builder::new()
                .name(format!("kmpc-hog-{i}"))
                .spawn(move || {
                    let mut x = 0x9e37_79b9_7f4a_7c15u64;
                    while !stop.load(Ordering::Relaxed) {
                        for _ in 0..10_000 {
                            x = std::hint::black_box(x.rotate_left(5) ^ 0x2545_f491_4f6c_dd1d);
                        }
                    }
                })
                .context("cannot start a hog thread")
        })
        .collect()
}

/// The `[realtime]` table and `[bus]` etc. of the soak's kmpcd.toml.
fn config_text(args: &SoakArgs, dir: &Path, prefix: &str) -> String {
    let policy = policy_name(args.policy);
    let cpu = args
        .daemon_cpu
        .map(|c| format!("cpu = {c}\n"))
        .unwrap_or_default();
    let logging = match (args.no_log, args.split_after) {
        (true, _) => String::new(),
        (false, split) => format!(
            "[logging]\npath = \"{}\"\n{}",
            dir.join("soak.mcap").display(),
            split
                .map(|s| format!("split_after = {s:?}\n"))
                .unwrap_or_default()
        ),
    };
    format!(
        "[bus]\nrobot = \"soak\"\niceoryx_prefix = \"{prefix}\"\nroot_path = \"{root}\"\n\
         [reference]\nduration = {duration}\n\
         {logging}\
         [realtime]\npolicy = \"{policy}\"\npriority = {priority}\n{cpu}\
         [plant]\nmode = \"real-time\"\nduration = {duration}\nwait_for_daemon = 120.0\n",
        root = dir.join("iceoryx2").display(),
        duration = args.duration,
        priority = args.priority,
    )
}

/// Sets the policy and CPU of the process about to `exec` (in the child, after `fork`).
fn plant_scheduling(
    cmd: &mut std::process::Command,
    policy: i32,
    priority: i32,
    cpu: Option<usize>,
) {
    // SAFETY: the closure runs between fork and exec and makes only the two system calls
    // (async-signal-safe); the cpu set lives on its stack.
    unsafe {
        cmd.pre_exec(move || {
            if let Some(cpu) = cpu {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            if policy != libc::SCHED_OTHER {
                let param = libc::sched_param {
                    sched_priority: priority,
                };
                if libc::sched_setscheduler(0, policy, &param) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        });
    }
}

/// The daemon's memory along the run, read once a second.
#[derive(Debug, Default)]
struct RssTrace {
    /// The first reading at or after the warm-up.
    start: Option<u64>,
    /// The last reading.
    end: u64,
    /// The largest reading.
    max: u64,
    /// A reading every `--rss-every` seconds, and the last one.
    samples: Vec<RssSample>,
}

impl RssTrace {
    /// Records the reading `kb` at `t` seconds into the run.
    fn record(&mut self, t: f64, kb: u64, args: &SoakArgs) {
        self.end = kb;
        self.max = self.max.max(kb);
        if self.start.is_none() && t >= args.warmup {
            self.start = Some(kb);
        }
        let due = self.samples.len() as f64 * args.rss_every;
        if t >= due {
            self.samples.push(RssSample { t_s: t, kb });
        }
    }

    /// Records the last reading, `kb` at `t`, which is always a sample.
    fn finish(&mut self, t: f64, kb: u64, args: &SoakArgs) {
        let before = self.samples.len();
        self.record(t, kb, args);
        if self.samples.len() == before {
            self.samples.push(RssSample { t_s: t, kb });
        }
    }
}

/// A child process that is killed (SIGKILL) if the soak ends early.
struct Guard(Option<Child>);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// What the soak's two processes reported, and the daemon's memory.
struct Observed {
    plant: PlantSummary,
    daemon: RunSummary,
    rss: RssTrace,
}

fn soak(args: &SoakArgs, dir: &Path) -> Result<Soak> {
    let prefix = format!("kmpcsoak{}_", std::process::id());
    let config = dir.join("kmpcd.toml");
    std::fs::write(&config, config_text(args, dir, &prefix))?;
    // the same checks as kmpcd's, before anything starts
    let logging = kmpcd::DaemonConfig::load(&config)?.0.logging;
    crate::daemon::kmpcd_path()?;
    let hogs = args
        .hogs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let stop = Arc::new(AtomicBool::new(false));
    let hog_threads = start_hogs(hogs, &stop)?;
    let observed = run_under_load(args, dir, &config);
    stop.store(true, Ordering::Relaxed);
    for h in hog_threads {
        let _ = h.join();
    }
    remove_shared_memory(&prefix);
    let Observed { plant, daemon, rss } = observed?;
    let log_files = log_files(dir);
    let rss_start = rss.start.unwrap_or(rss.end);
    Ok(Soak {
        duration_s: args.duration,
        hogs,
        policy: policy_name(args.policy).into(),
        priority: if args.policy == PolicyArg::Other {
            0
        } else {
            args.priority
        },
        states: plant.states,
        commands: daemon.commands,
        missed_deadlines: plant.late,
        latency: plant.latency,
        late_ticks: plant.late_ticks,
        max_tick_gap_us: plant.max_tick_gap_us,
        rss_start_kb: rss_start,
        rss_end_kb: rss.end,
        rss_growth_kb: rss.end as i64 - rss_start as i64,
        rss_max_kb: rss.max,
        rss_slope_kb_per_hour: rss_slope(&rss.samples, args.warmup),
        // the parts of the log the daemon writes: none without one, one without splits
        rss_parts: match logging.path {
            None => Vec::new(),
            Some(_) => rss_parts(
                &rss.samples,
                logging.split_after.unwrap_or(args.duration),
                args.duration,
            ),
        },
        rss_samples: rss.samples,
        daemon_faults: daemon.faults,
        log_records: daemon.log_records,
        log_dropped: daemon.log_dropped,
        log_failed: daemon.log_failed,
        log_bytes: log_files.iter().map(|(_, b)| b).sum(),
        log_files: log_files.len(),
        load_average: load_average(),
    })
}

/// The soak log's files in `dir` (`soak.mcap` and its parts) and their sizes (bytes).
fn log_files(dir: &Path) -> Vec<(PathBuf, u64)> {
    let first = dir.join("soak.mcap");
    (1..)
        .map(|n| kmpcd::log::split::part_path(&first, n))
        .map_while(|p| std::fs::metadata(&p).ok().map(|m| (p, m.len())))
        .collect()
}

/// The RSS of each log part in words, one line: "0–3600 s 53228 → 54596 kB (min 53228, max
/// 54600); …".
fn parts_text(parts: &[RssPart]) -> String {
    parts
        .iter()
        .map(|p| {
            format!(
                "{:.0}–{:.0} s{} {} → {} kB (min {}, max {})",
                p.start_s,
                p.end_s,
                if p.complete { "" } else { " (cut short)" },
                p.first_kb,
                p.last_kb,
                p.min_kb,
                p.max_kb
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// The name of `policy` in kmpcd.toml and the report.
fn policy_name(policy: PolicyArg) -> &'static str {
    match policy {
        PolicyArg::Other => "other",
        PolicyArg::Fifo => "fifo",
        PolicyArg::Rr => "rr",
    }
}

/// Starts kmpcd, then (once its loop runs: states sent earlier would be answered late, all
/// at once) the real-time plant; reads the daemon's memory until the plant has finished,
/// then stops the daemon. Both summaries and the memory trace.
fn run_under_load(args: &SoakArgs, dir: &Path, config: &Path) -> Result<Observed> {
    let stderr = dir.join("kmpcd.stderr");
    let mut daemon = Daemon::start(config, &stderr, true)?;
    daemon.wait_ready(Duration::from_secs(120))?;
    let mut plant = Guard(Some(start_plant(args, dir, config)?));
    let started = Instant::now();
    let mut rss = RssTrace::default();
    let bar = indicatif::ProgressBar::new(args.duration.ceil() as u64);
    let plant_status = loop {
        if let Some(status) = plant.0.as_mut().expect("the plant").try_wait()? {
            break status;
        }
        if let Some(status) = daemon.exited()? {
            bail!("kmpcd exited early ({status}); see {}", stderr.display());
        }
        if let Ok(kb) = rss_kb(daemon.pid()) {
            rss.record(started.elapsed().as_secs_f64(), kb, args);
        }
        bar.set_position(started.elapsed().as_secs());
        std::thread::sleep(Duration::from_secs(1));
    };
    bar.finish_and_clear();
    if let Ok(kb) = rss_kb(daemon.pid()) {
        rss.finish(started.elapsed().as_secs_f64(), kb, args);
    }
    let mut out = String::new();
    // the plant has exited (its status is in): its stdout is complete
    plant
        .0
        .as_mut()
        .and_then(|c| c.stdout.take())
        .context("the plant's stdout")?
        .read_to_string(&mut out)?;
    if !plant_status.success() {
        bail!("kmpc plant failed ({plant_status})");
    }
    let plant: PlantSummary =
        serde_json::from_str(out.trim()).with_context(|| format!("the plant's summary {out:?}"))?;
    let (status, out) = daemon.stop()?;
    if !status.success() {
        bail!("kmpcd failed ({status}); see {}", stderr.display());
    }
    let daemon: RunSummary = serde_json::from_str(out.trim())
        .with_context(|| format!("the daemon's summary {out:?}"))?;
    Ok(Observed { plant, daemon, rss })
}

/// `kmpc plant` in real time on `config`, under `--policy` at `--priority` (and on
/// `--plant-cpu`), its JSON summary on its stdout.
fn start_plant(args: &SoakArgs, dir: &Path, config: &Path) -> Result<Child> {
    let mut cmd = std::process::Command::new(std::env::current_exe()?);
    cmd.arg("plant")
        .arg("--config")
        .arg(config)
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    if args.keep.is_some() {
        cmd.arg("--trace").arg(dir.join("plant-trace.csv"));
    }
    let policy = match args.policy {
        PolicyArg::Other => libc::SCHED_OTHER,
        PolicyArg::Fifo => libc::SCHED_FIFO,
        PolicyArg::Rr => libc::SCHED_RR,
    };
    plant_scheduling(&mut cmd, policy, args.priority as i32, args.plant_cpu);
    cmd.spawn()
        .context("cannot start kmpc plant under the requested policy")
}

/// Refuses options out of range, naming the option and its range.
fn check_args(args: &SoakArgs) -> Result<()> {
    if !(args.duration.is_finite() && (1.0..=86_400.0).contains(&args.duration)) {
        bail!("--duration must be in [1, 86400] s");
    }
    if !(args.warmup.is_finite() && args.warmup >= 0.0 && args.warmup < args.duration) {
        bail!("--warmup must be in [0, --duration) s");
    }
    if !(args.rss_every.is_finite() && (1.0..=3600.0).contains(&args.rss_every)) {
        bail!("--rss-every must be in [1, 3600] s");
    }
    if args.policy != PolicyArg::Other && !(1..=99).contains(&args.priority) {
        bail!("--priority must be in 1..=99 under fifo or rr");
    }
    if args
        .split_after
        .is_some_and(|s| !(s.is_finite() && (1.0..=1e7).contains(&s)))
    {
        bail!("--split-after must be in [1, 10000000] s");
    }
    if args.hogs.is_some_and(|n| n > 1024) {
        bail!("--hogs must be at most 1024");
    }
    Ok(())
}

/// Runs `kmpc soak`.
pub fn run(args: &SoakArgs) -> Result<()> {
    check_args(args)?;
    let (dir, temporary) = match &args.keep {
        Some(d) => (d.clone(), false),
        None => (
            std::env::temp_dir().join(format!("kmpc-soak-{}", std::process::id())),
            true,
        ),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let result = soak(args, &dir);
    if temporary {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let r = result?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print_text(&r, args);
    }
    if r.missed_deadlines > 0 && !args.allow_misses {
        bail!("{} missed deadlines", r.missed_deadlines);
    }
    Ok(())
}

/// The RSS slope in words: "+12.3 kB/hour over 58 samples after the warm-up", or why not.
fn slope_text(r: &Soak, args: &SoakArgs) -> String {
    let used = r
        .rss_samples
        .iter()
        .filter(|s| s.t_s >= args.warmup)
        .count();
    match r.rss_slope_kb_per_hour {
        Some(s) => format!("{s:+.1} kB/hour over {used} samples after the warm-up"),
        None => format!(
            "n/a ({used} samples after the warm-up, every {} s)",
            args.rss_every
        ),
    }
}

fn print_text(r: &Soak, args: &SoakArgs) {
    println!(
        "soak {} s, {} hogs, {} {}: {} states, {} missed deadlines; \
         state → command p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs ({} answers); \
         {} late plant ticks (longest gap {:.1} ms)",
        r.duration_s,
        r.hogs,
        r.policy,
        r.priority,
        r.states,
        r.missed_deadlines,
        r.latency.p50_us,
        r.latency.p99_us,
        r.latency.max_us,
        r.latency.n,
        r.late_ticks,
        r.max_tick_gap_us / 1e3
    );
    println!(
        "kmpcd RSS {} kB after the warm-up, {} kB at the end ({:+} kB, max {} kB); \
         RSS slope {}",
        r.rss_start_kb,
        r.rss_end_kb,
        r.rss_growth_kb,
        r.rss_max_kb,
        slope_text(r, args),
    );
    if !r.rss_parts.is_empty() {
        println!("kmpcd RSS per log part: {}", parts_text(&r.rss_parts));
    }
    let log = if r.log_files == 0 {
        "no log".to_string()
    } else {
        format!(
            "log {} records, {} dropped{}, {:.1} MB in {} files",
            r.log_records,
            r.log_dropped,
            if r.log_failed { ", FAILED" } else { "" },
            r.log_bytes as f64 / 1e6,
            r.log_files
        )
    };
    println!(
        "{log}; {} daemon faults; load {:.2}",
        r.daemon_faults, r.load_average
    );
}

#[cfg(test)]
mod tests {
    use super::rss::samples;
    use super::*;

    /// `kmpc soak`'s defaults, under `other`.
    fn default_args() -> SoakArgs {
        SoakArgs {
            duration: 60.0,
            hogs: None,
            policy: PolicyArg::Other,
            priority: 50,
            daemon_cpu: None,
            plant_cpu: None,
            warmup: 10.0,
            rss_every: 10.0,
            keep: None,
            split_after: None,
            no_log: false,
            allow_misses: false,
            json: false,
        }
    }

    #[test]
    fn the_trace_samples_every_interval_and_keeps_the_warm_up_reading() {
        let args = default_args();
        let mut trace = RssTrace::default();
        for (t, kb) in [
            (0.0, 5),
            (1.0, 6),
            (9.9, 7),
            (10.1, 8),
            (15.0, 20),
            (20.5, 9),
        ] {
            trace.record(t, kb, &args);
        }
        assert_eq!(trace.start, Some(8));
        assert_eq!((trace.end, trace.max), (9, 20));
        assert_eq!(trace.samples, samples(&[(0.0, 5), (10.1, 8), (20.5, 9)]));
        // the last reading is a sample even before the next is due
        trace.finish(22.0, 10, &args);
        assert_eq!(trace.samples.last(), Some(&RssSample { t_s: 22.0, kb: 10 }));
        assert_eq!(trace.end, 10);
    }

    #[test]
    fn the_soak_logs_in_parts_with_split_after_and_not_at_all_with_no_log() {
        let mut args = SoakArgs {
            split_after: Some(30.0),
            ..default_args()
        };
        let dir = Path::new("/tmp/soak");
        let config = |args: &SoakArgs| {
            kmpcd::DaemonConfig::from_toml(&config_text(args, dir, "p_"), dir).unwrap()
        };
        let c = config(&args);
        assert_eq!(c.logging.split_after, Some(30.0));
        assert_eq!(c.logging.path, Some(dir.join("soak.mcap")));
        args.split_after = None;
        assert_eq!(
            config(&args).logging.split_after,
            kmpcd::config::LoggingConfig::default().split_after,
            "the daemon's default"
        );
        args.no_log = true;
        assert_eq!(config(&args).logging.path, None);
        args.split_after = Some(0.1);
        let e = check_args(&args).unwrap_err().to_string();
        assert_eq!(e, "--split-after must be in [1, 10000000] s");
    }
}
