//! `kmpc soak`: the real-time plant and kmpcd at 20 Hz with MCAP logging, for a long run on
//! a machine kept busy by CPU hogs; missed deadlines, latency, the daemon's memory, log drops.
use crate::bench_bus::Latency;
use crate::plant::PlantSummary;
use anyhow::{Context, Result, anyhow, bail};
use clap::{Args, ValueEnum};
use kmpc_bus::services::remove_shared_memory;
use kmpcd::RunSummary;
use kmpcd::config::SchedPolicy;
use serde::Serialize;
use std::io::Read;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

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
                  plant, the daemon's resident memory after --warmup and at the end (from \
                  /proc), and the log's dropped records. Exits with 1 when a deadline was \
                  missed, unless --allow-misses."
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
    /// The daemon's memory is first read this long (s) after the plant starts.
    #[arg(long, default_value_t = 10.0)]
    pub warmup: f64,
    /// Keep the run's files (configuration, log, the daemon's stderr, the plant's trace of
    /// applied commands) in this directory.
    #[arg(long)]
    pub keep: Option<PathBuf>,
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
    /// The daemon's faults (stale holds, clamped commands, …).
    pub daemon_faults: u64,
    /// Log records written.
    pub log_records: u64,
    /// Log records dropped.
    pub log_dropped: u64,
    /// True when writing the log failed.
    pub log_failed: bool,
    /// The log's size (bytes).
    pub log_bytes: u64,
    /// The 1-minute load average at the end.
    pub load_average: f64,
}

/// A child process that is killed (SIGKILL) if the soak ends early.
struct Guard(Option<Child>);

impl Guard {
    fn pid(&self) -> i32 {
        self.0.as_ref().map(|c| c.id() as i32).unwrap_or(0)
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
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
    let policy = match args.policy {
        PolicyArg::Other => "other",
        PolicyArg::Fifo => "fifo",
        PolicyArg::Rr => "rr",
    };
    let cpu = args
        .daemon_cpu
        .map(|c| format!("cpu = {c}\n"))
        .unwrap_or_default();
    format!(
        "[bus]\nrobot = \"soak\"\niceoryx_prefix = \"{prefix}\"\nroot_path = \"{root}\"\n\
         [reference]\nduration = {duration}\n\
         [logging]\npath = \"{log}\"\n\
         [realtime]\npolicy = \"{policy}\"\npriority = {priority}\n{cpu}\
         [plant]\nmode = \"real-time\"\nduration = {duration}\nwait_for_daemon = 120.0\n",
        root = dir.join("iceoryx2").display(),
        duration = args.duration,
        log = dir.join("soak.mcap").display(),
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

fn soak(args: &SoakArgs, dir: &Path) -> Result<Soak> {
    let exe = std::env::current_exe()?;
    let kmpcd = exe.with_file_name("kmpcd");
    if !kmpcd.is_file() {
        bail!(
            "kmpcd is not built next to {} (cargo build -p kmpc -p kmpcd)",
            exe.display()
        );
    }
    let prefix = format!("kmpcsoak{}_", std::process::id());
    let config = dir.join("kmpcd.toml");
    std::fs::write(&config, config_text(args, dir, &prefix))?;
    let (policy_name, policy) = match args.policy {
        PolicyArg::Other => ("other", SchedPolicy::Other),
        PolicyArg::Fifo => ("fifo", SchedPolicy::Fifo),
        PolicyArg::Rr => ("rr", SchedPolicy::Rr),
    };
    // the same checks as kmpcd's, before anything starts
    kmpcd::DaemonConfig::load(&config)?;
    let hogs = args
        .hogs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));

    let stop = Arc::new(AtomicBool::new(false));
    let hog_threads = start_hogs(hogs, &stop)?;
    let result = (|| -> Result<Soak> {
        let stderr = std::fs::File::create(dir.join("kmpcd.stderr"))?;
        let mut daemon = Guard(Some(
            std::process::Command::new(&kmpcd)
                .arg("--config")
                .arg(&config)
                .arg("--json")
                .stdout(Stdio::piped())
                .stderr(stderr)
                .spawn()
                .with_context(|| format!("cannot start {}", kmpcd.display()))?,
        ));
        // the plant starts once the daemon's loop runs: its subscriber exists earlier (before
        // the log is opened), and states sent meanwhile would be answered late, all at once
        let ready_by = Instant::now() + Duration::from_secs(120);
        loop {
            let text = std::fs::read_to_string(dir.join("kmpcd.stderr")).unwrap_or_default();
            if text.contains("kmpcd: ready") {
                break;
            }
            if let Some(status) = daemon.0.as_mut().unwrap().try_wait()? {
                bail!("kmpcd exited at start ({status}): {text}");
            }
            if Instant::now() > ready_by {
                bail!("kmpcd did not get ready within 120 s: {text}");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let mut plant_cmd = std::process::Command::new(&exe);
        plant_cmd
            .arg("plant")
            .arg("--config")
            .arg(&config)
            .arg("--json")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        if args.keep.is_some() {
            plant_cmd.arg("--trace").arg(dir.join("plant-trace.csv"));
        }
        let sched = match policy {
            SchedPolicy::Other => libc::SCHED_OTHER,
            SchedPolicy::Fifo => libc::SCHED_FIFO,
            SchedPolicy::Rr => libc::SCHED_RR,
        };
        plant_scheduling(&mut plant_cmd, sched, args.priority as i32, args.plant_cpu);
        let mut plant =
            Guard(Some(plant_cmd.spawn().context(
                "cannot start kmpc plant under the requested policy",
            )?));
        let started = Instant::now();
        let (mut rss_start, mut rss_end, mut rss_max) = (None, 0u64, 0u64);
        let bar = indicatif::ProgressBar::new(args.duration.ceil() as u64);
        let plant_status = loop {
            if let Some(status) = plant.0.as_mut().unwrap().try_wait()? {
                break status;
            }
            if let Some(status) = daemon.0.as_mut().unwrap().try_wait()? {
                bail!(
                    "kmpcd exited early ({status}); see {}",
                    dir.join("kmpcd.stderr").display()
                );
            }
            if let Ok(kb) = rss_kb(daemon.pid()) {
                rss_end = kb;
                rss_max = rss_max.max(kb);
                if rss_start.is_none() && started.elapsed().as_secs_f64() >= args.warmup {
                    rss_start = Some(kb);
                }
            }
            bar.set_position(started.elapsed().as_secs());
            std::thread::sleep(Duration::from_secs(1));
        };
        bar.finish_and_clear();
        if let Ok(kb) = rss_kb(daemon.pid()) {
            rss_end = kb;
            rss_max = rss_max.max(kb);
        }
        let mut out = String::new();
        plant
            .0
            .take()
            .unwrap()
            .stdout
            .take()
            .context("the plant's stdout")?
            .read_to_string(&mut out)?;
        if !plant_status.success() {
            bail!("kmpc plant failed ({plant_status})");
        }
        let plant_summary: PlantSummary = serde_json::from_str(out.trim())
            .with_context(|| format!("the plant's summary {out:?}"))?;
        // SAFETY: signalling our own child, still running (not yet waited for).
        unsafe { libc::kill(daemon.pid(), libc::SIGINT) };
        let mut out = String::new();
        daemon
            .0
            .as_mut()
            .and_then(|c| c.stdout.take())
            .context("the daemon's stdout")?
            .read_to_string(&mut out)?;
        let status = daemon.0.take().unwrap().wait()?;
        if !status.success() {
            bail!(
                "kmpcd failed ({status}); see {}",
                dir.join("kmpcd.stderr").display()
            );
        }
        let run: RunSummary = serde_json::from_str(out.trim())
            .with_context(|| format!("the daemon's summary {out:?}"))?;
        let rss_start = rss_start.unwrap_or(rss_end);
        Ok(Soak {
            duration_s: args.duration,
            hogs,
            policy: policy_name.into(),
            priority: if policy == SchedPolicy::Other {
                0
            } else {
                args.priority
            },
            states: plant_summary.states,
            commands: run.commands,
            missed_deadlines: plant_summary.late,
            latency: plant_summary.latency,
            late_ticks: plant_summary.late_ticks,
            max_tick_gap_us: plant_summary.max_tick_gap_us,
            rss_start_kb: rss_start,
            rss_end_kb: rss_end,
            rss_growth_kb: rss_end as i64 - rss_start as i64,
            rss_max_kb: rss_max,
            daemon_faults: run.faults,
            log_records: run.log_records,
            log_dropped: run.log_dropped,
            log_failed: run.log_failed,
            log_bytes: std::fs::metadata(dir.join("soak.mcap"))
                .map(|m| m.len())
                .unwrap_or(0),
            load_average: load_average(),
        })
    })();
    stop.store(true, Ordering::Relaxed);
    for h in hog_threads {
        let _ = h.join();
    }
    remove_shared_memory(&prefix);
    result
}

/// Runs `kmpc soak`.
pub fn run(args: &SoakArgs) -> Result<()> {
    if !(args.duration.is_finite() && (1.0..=86_400.0).contains(&args.duration)) {
        bail!("--duration must be in [1, 86400] s");
    }
    if !(args.warmup.is_finite() && args.warmup >= 0.0 && args.warmup < args.duration) {
        bail!("--warmup must be in [0, --duration) s");
    }
    if args.policy != PolicyArg::Other && !(1..=99).contains(&args.priority) {
        bail!("--priority must be in 1..=99 under fifo or rr");
    }
    if args.hogs.is_some_and(|n| n > 1024) {
        bail!("--hogs must be at most 1024");
    }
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
        println!(
            "soak {} s, {} hogs, {} {}: {} states, {} missed deadlines; state → command p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs ({} answers); {} late plant ticks (longest gap {:.1} ms)",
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
            "kmpcd RSS {} kB after the warm-up, {} kB at the end ({:+} kB, max {} kB); log {} records, {} dropped{}, {:.1} MB; {} daemon faults; load {:.2}",
            r.rss_start_kb,
            r.rss_end_kb,
            r.rss_growth_kb,
            r.rss_max_kb,
            r.log_records,
            r.log_dropped,
            if r.log_failed { ", FAILED" } else { "" },
            r.log_bytes as f64 / 1e6,
            r.daemon_faults,
            r.load_average
        );
    }
    if r.missed_deadlines > 0 && !args.allow_misses {
        bail!("{} missed deadlines", r.missed_deadlines);
    }
    Ok(())
}
