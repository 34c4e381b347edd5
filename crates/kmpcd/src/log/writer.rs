//! The MCAP writer thread. The control loop calls [`LogWriter::log`], which only puts a
//! plain-data record on a bounded queue and counts a drop when the queue is full: the loop
//! never waits on the disk, and it makes no system call either. The thread does not block on
//! the queue (a blocked receiver would be woken, a futex call and a context switch, for every
//! record, several per control step); it sleeps `drain_period`, then drains what was queued,
//! turns the records into JSON messages, closes a chunk (and flushes the file) at least every
//! `chunk_period`, and finishes the file (summary, indexes, the drop count as metadata) on
//! [`LogWriter::finish`]. With `background` set it runs under `SCHED_IDLE`
//! ([`crate::sched`]), so that its bursts of work never hold a core the control loop
//! or the plant is woken for.
//!
//! A write that fails (a full disk, `EFBIG` past a file-size limit, an I/O error) ends the
//! writing, not the daemon: the writer stops at once, without touching the file again (what
//! is buffered is discarded), so the file ends after its last complete chunk, which
//! [`crate::log::reader`] and `kmpc replay` read as a cut log. The failure is published
//! through [`LogWriter::failure`] (read without a lock); every record queued after it counts
//! as dropped. A file already at the path (the log of a daemon that crashed and was
//! restarted with the same configuration) is kept: it is renamed to `<stem>.<n>.<ext>`, the
//! first free `n` from 1, before the new log is created.
//!
//! Every log also records who wrote it ([`BuildIdentity`], the metadata record
//! [`BUILD_METADATA`]): the package version, a git-free build identity and a fingerprint of
//! the controller, so that `kmpc replay --verify` can tell a log written by another controller
//! (which cannot reproduce bit for bit) from a real mismatch.
use super::encode::Encoder;
use super::plan::{PlanReceiver, PlanSender, plan_queue};
use super::queue::send_or_count;
use super::record::LogRecord;
use super::schemas::{self, CHANNELS};
use crate::config::{LogCompression, LoggingConfig};
use anyhow::{Context, Result, anyhow};
use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Compression, WriteOptions, Writer};
use serde_json::Value;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Wall clock in ns since the UNIX epoch.
pub fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Name of the metadata record in which the writer records its [`BuildIdentity`].
pub const BUILD_METADATA: &str = "kmpc.build";

/// Who wrote a log, and who reads it: the same program computes the same commands from the
/// same log only when its controller is the same, which a version number alone cannot tell
/// (a development build keeps its version across controller changes). So besides the version
/// the writer records a fingerprint of the controller:
///
/// * `controller_defaults`: a hash of the serialized default [`apst_mpc::ControllerConfig`]
///   (a new option or a changed default changes it);
/// * `controller_behaviour`: a hash of what the controller computes on a fixed probe: the
///   daemon's default configuration, periodic and self-triggered, with the built-in default
///   model, fed 12 fixed states each; every report but its timings (the fields `--verify`
///   compares) goes into the hash, so a change in the code that changes any command changes
///   it, also without a new default, and so does a build or a machine that rounds
///   differently;
/// * `controller`: the fingerprint, a hash of the two.
///
/// Hashes are FNV-1a, 64 bits, in hex; nothing here comes from git.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct BuildIdentity {
    /// The package version (`CARGO_PKG_VERSION`).
    pub version: String,
    /// The build: version, profile (`release` or `debug`), architecture and OS.
    pub build: String,
    /// Hash of the serialized default controller configuration.
    pub controller_defaults: String,
    /// Hash of the controller's reports on the probe (or `error: …` if it failed).
    pub controller_behaviour: String,
    /// The controller fingerprint: hash of the defaults and the behaviour.
    pub controller: String,
}

/// FNV-1a, 64 bits.
fn fnv1a(bytes: &[u8], mut h: u64) -> u64 {
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// The probe of [`BuildIdentity::controller_behaviour`]: the reports' hash.
fn controller_probe() -> Result<u64> {
    use crate::config::DaemonConfig;
    use crate::tracker::{build_tracker, load_model};
    let mut h = FNV_OFFSET;
    for text in ["", "[controller]\nschedule = \"self-triggered\"\n"] {
        let config = DaemonConfig::from_toml(text, Path::new("/"))?;
        let (model, _) = load_model(&config)?;
        let mut tracker = build_tracker(&config, model)?;
        let ts = config.controller.ts;
        // off the reference, then moved by the commands (unicycle with a 0.3 m wheelbase):
        // states the controller has to work on, independent of the simulator's code
        let (mut x, mut y, mut theta) = (-0.2, 0.3, 0.1);
        for k in 0..12 {
            let mut report = tracker.step(k, &sim::State::new(x, y, theta))?;
            report.solve_time = 0.0;
            report.solver_time = 0.0;
            h = fnv1a(&serde_json::to_vec(&report)?, h);
            let [v, delta] = report.u;
            x += v * theta.cos() * ts;
            y += v * theta.sin() * ts;
            theta += v * delta.tan() / 0.3 * ts;
        }
    }
    Ok(h)
}

impl BuildIdentity {
    /// The identity of this program (computed once: the probe takes a few milliseconds).
    pub fn current() -> &'static BuildIdentity {
        static CURRENT: std::sync::OnceLock<BuildIdentity> = std::sync::OnceLock::new();
        CURRENT.get_or_init(|| {
            let version = env!("CARGO_PKG_VERSION").to_string();
            let profile = if cfg!(debug_assertions) {
                "debug"
            } else {
                "release"
            };
            let build = format!(
                "kmpc {version} {profile} {}-{}",
                std::env::consts::ARCH,
                std::env::consts::OS
            );
            let defaults = serde_json::to_vec(&apst_mpc::ControllerConfig::default())
                .map(|b| fnv1a(&b, FNV_OFFSET))
                .unwrap_or(0);
            let (behaviour, behaviour_hash) = match controller_probe() {
                Ok(h) => (format!("{h:016x}"), h),
                Err(e) => (format!("error: {e:#}"), 0),
            };
            let controller = fnv1a(
                &behaviour_hash.to_le_bytes(),
                fnv1a(&defaults.to_le_bytes(), FNV_OFFSET),
            );
            BuildIdentity {
                version,
                build,
                controller_defaults: format!("{defaults:016x}"),
                controller_behaviour: behaviour,
                controller: format!("{controller:016x}"),
            }
        })
    }

    /// As the key-value pairs of the [`BUILD_METADATA`] record.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("version".to_string(), self.version.clone()),
            ("build".to_string(), self.build.clone()),
            (
                "controller_defaults".to_string(),
                self.controller_defaults.clone(),
            ),
            (
                "controller_behaviour".to_string(),
                self.controller_behaviour.clone(),
            ),
            ("controller".to_string(), self.controller.clone()),
        ])
    }

    /// From a [`BUILD_METADATA`] record; `None` without a version or a fingerprint (missing
    /// other fields read as empty).
    pub fn from_metadata(m: &BTreeMap<String, String>) -> Option<Self> {
        let get = |k: &str| m.get(k).cloned().unwrap_or_default();
        (m.contains_key("version") && m.contains_key("controller")).then(|| Self {
            version: get("version"),
            build: get("build"),
            controller_defaults: get("controller_defaults"),
            controller_behaviour: get("controller_behaviour"),
            controller: get("controller"),
        })
    }
}

/// What goes into the log besides the messages.
#[derive(Debug, Clone, Default)]
pub struct LogHeader {
    /// Attachments: name, media type, bytes (the configuration, the model file).
    pub attachments: Vec<(String, String, Vec<u8>)>,
    /// Metadata records: name and key-value pairs.
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// The reference path `[X, Y]`, written once at the start (`/reference/path`); none when
    /// empty.
    pub reference_path: Vec<[f64; 2]>,
    /// The most points of a plan (the largest horizon + 1); 0 takes the largest allowed.
    pub plan_points: usize,
}

/// Plan buffers between the loop and the writer: a solve is at most every step, the writer
/// drains every `drain_period`.
const PLAN_BUFFERS: usize = 64;

/// Counters of a finished log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LogStats {
    /// Records written.
    pub records: u64,
    /// Records dropped because the queue was full.
    pub dropped: u64,
    /// Chunks closed by the period.
    pub flushes: u64,
    /// True when writing failed (the file ends at its last complete chunk).
    pub failed: bool,
}

/// Handle of the writer thread.
pub struct LogWriter {
    tx: Option<SyncSender<LogRecord>>,
    plans: Option<PlanSender>,
    dropped: Arc<AtomicU64>,
    thread: Option<JoinHandle<Result<LogStats>>>,
    path: PathBuf,
    failure: Arc<OnceLock<String>>,
    kept: Option<PathBuf>,
}

/// Where the file already at `path` is kept: `<stem>.<n>.<ext>` (`<name>.<n>` without an
/// extension), the first free `n` from 1.
pub fn kept_path(path: &Path) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let mut n = 1u64;
    loop {
        let candidate = path.with_file_name(format!("{stem}.{n}{ext}"));
        if std::fs::symlink_metadata(&candidate).is_err() {
            return candidate;
        }
        n += 1;
    }
}

struct Channels {
    ids: BTreeMap<&'static str, u16>,
    sequence: u32,
    encoder: Encoder,
}

impl Channels {
    /// Writes what `encode` emits.
    fn write(
        &mut self,
        w: &mut Writer<BufWriter<File>>,
        encode: impl FnOnce(&mut Encoder, &mut super::encode::Emit) -> Result<()>,
    ) -> Result<()> {
        let (ids, sequence) = (&self.ids, &mut self.sequence);
        let mut emit = |topic: &'static str, log_time: u64, publish_time: u64, data: &[u8]| {
            *sequence = sequence.wrapping_add(1);
            w.write_to_known_channel(
                &MessageHeader {
                    channel_id: ids[topic],
                    sequence: *sequence,
                    log_time,
                    publish_time,
                },
                data,
            )?;
            Ok(())
        };
        encode(&mut self.encoder, &mut emit)
    }

    fn record(&mut self, w: &mut Writer<BufWriter<File>>, r: &LogRecord) -> Result<()> {
        self.write(w, |e, emit| e.record(r, emit))
    }

    fn json(
        &mut self,
        w: &mut Writer<BufWriter<File>>,
        topic: &'static str,
        log_time: u64,
        v: &Value,
    ) -> Result<()> {
        self.write(w, |e, emit| e.json(topic, log_time, log_time, v, emit))
    }
}

/// Renames a file already at `path` to [`kept_path`]; returns where it went.
fn keep_previous(path: &Path) -> Result<Option<PathBuf>> {
    if std::fs::symlink_metadata(path).is_err() {
        return Ok(None);
    }
    let kept = kept_path(path);
    std::fs::rename(path, &kept).with_context(|| {
        format!(
            "cannot keep the previous log `{}` as `{}`",
            path.display(),
            kept.display()
        )
    })?;
    Ok(Some(kept))
}

fn open(
    path: &Path,
    config: &LoggingConfig,
    header: &LogHeader,
) -> Result<(Writer<BufWriter<File>>, Channels, Option<PathBuf>)> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create `{}`", dir.display()))?;
    }
    let kept = keep_previous(path)?;
    let file = File::create(path)
        .with_context(|| format!("cannot create the log `{}`", path.display()))?;
    let compression = match config.compression {
        LogCompression::Lz4 => Some(Compression::Lz4),
        LogCompression::None => None,
    };
    let mut w = WriteOptions::new()
        .compression(compression)
        .chunk_size(Some(config.chunk_size))
        .profile("")
        .library(concat!("kmpcd ", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))?;
    let now = wall_ns();
    for (name, media_type, data) in &header.attachments {
        w.attach(&Attachment {
            log_time: now,
            create_time: now,
            name: name.clone(),
            media_type: media_type.clone(),
            data: Cow::Borrowed(data),
        })?;
    }
    w.write_metadata(&Metadata {
        name: BUILD_METADATA.into(),
        metadata: BuildIdentity::current().to_metadata(),
    })?;
    for (name, metadata) in &header.metadata {
        w.write_metadata(&Metadata {
            name: name.clone(),
            metadata: metadata.clone(),
        })?;
    }
    let mut ids = BTreeMap::new();
    let mut schema_ids: BTreeMap<&str, u16> = BTreeMap::new();
    for spec in &CHANNELS {
        let schema_id = match schema_ids.get(spec.schema_name) {
            Some(id) => *id,
            None => {
                let (encoding, data) = spec.schema();
                let id = w.add_schema(spec.schema_name, encoding, &data)?;
                schema_ids.insert(spec.schema_name, id);
                id
            }
        };
        let meta = BTreeMap::from([("description".to_string(), spec.description.to_string())]);
        ids.insert(
            spec.topic,
            w.add_channel(schema_id, spec.topic, spec.message_encoding(), &meta)?,
        );
    }
    let mut channels = Channels {
        ids,
        sequence: 0,
        encoder: Encoder::new(),
    };
    if !header.reference_path.is_empty() {
        channels.write(&mut w, |e, emit| {
            e.reference_path(now, &header.reference_path, emit)
        })?;
    }
    // the file is readable (header, attachments, metadata, schemas) from the start
    w.flush()?;
    Ok((w, channels, kept))
}

/// After a failure: every record queued from now on is counted as dropped, until the sending
/// side is gone (the queue stays open so that none is lost uncounted).
fn discard(rx: &Receiver<LogRecord>, dropped: &AtomicU64, period: Duration) {
    loop {
        loop {
            match rx.try_recv() {
                Ok(_) => {
                    dropped.fetch_add(1, Ordering::Relaxed);
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => return,
            }
        }
        std::thread::park_timeout(period);
    }
}

/// Ends a writer after a failed write without writing anything more: the mcap writer is in
/// its failed state (its `finish` on drop writes nothing) and the file buffer is discarded,
/// not flushed, so the file keeps what was written up to the failure.
fn abandon(w: Writer<BufWriter<File>>) {
    let (_file, _unwritten) = w.into_inner().into_parts();
}

/// Writes every queued record with `write`, without blocking; returns false once the queue is
/// empty and the sending side is gone. Records that keep arriving do not hold off the chunk
/// close: it returns when `flush_at` has passed (checked every 64 records).
fn drain(
    rx: &Receiver<LogRecord>,
    flush_at: Instant,
    mut write: impl FnMut(&LogRecord) -> Result<()>,
) -> Result<bool> {
    let mut n = 0u32;
    loop {
        match rx.try_recv() {
            Ok(r) => write(&r)?,
            Err(TryRecvError::Empty) => return Ok(true),
            Err(TryRecvError::Disconnected) => return Ok(false),
        }
        n += 1;
        if n.is_multiple_of(64) && Instant::now() >= flush_at {
            return Ok(true);
        }
    }
}

impl LogWriter {
    /// Creates the log file and starts the writer thread; errors opening the file are returned
    /// here.
    pub fn start(path: &Path, config: &LoggingConfig, header: LogHeader) -> Result<Self> {
        config.validate()?;
        let (tx, rx) = sync_channel::<LogRecord>(config.queue);
        let plan_points = match header.plan_points {
            0 => 501,
            n => n,
        };
        let (plans, plan_rx) = plan_queue(PLAN_BUFFERS, plan_points);
        let (ready_tx, ready_rx) = sync_channel::<Result<Option<PathBuf>>>(1);
        let dropped = Arc::new(AtomicU64::new(0));
        let thread_dropped = dropped.clone();
        let failure = Arc::new(OnceLock::new());
        let thread_failure = failure.clone();
        let period = Duration::from_secs_f64(config.chunk_period);
        let drain_period = Duration::from_secs_f64(config.drain_period);
        let (path_buf, config) = (path.to_path_buf(), config.clone());
        let thread = std::thread::Builder::new()
            .name("kmpc-log".into())
            .spawn(move || -> Result<LogStats> {
                let (mut w, mut channels) = match open(&path_buf, &config, &header) {
                    Ok((w, channels, kept)) => {
                        let _ = ready_tx.send(Ok(kept));
                        (w, channels)
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(anyhow!("{e:#}")));
                        return Err(e);
                    }
                };
                if config.background
                    && let Err(e) = crate::sched::idle_priority()
                {
                    eprintln!("kmpc-log: cannot lower the writer's priority: {e}");
                }
                let mut stats = LogStats::default();
                let mut dirty = false;
                // a write that fails ends the writing, not the daemon (module docs)
                macro_rules! attempt {
                    ($e:expr) => {
                        if let Err(e) = $e {
                            let message = format!(
                                "writing the log `{}` failed: {e:#}",
                                path_buf.display()
                            );
                            let _ = thread_failure.set(message);
                            abandon(w);
                            discard(&rx, &thread_dropped, drain_period);
                            stats.failed = true;
                            stats.dropped = thread_dropped.load(Ordering::Relaxed);
                            return Ok(stats);
                        }
                    };
                }
                let mut next_flush = Instant::now() + period;
                let stats_message = |w: &mut Writer<BufWriter<File>>, channels: &mut Channels, stats: &LogStats| {
                    let v = serde_json::json!({"records": stats.records, "dropped": thread_dropped.load(Ordering::Relaxed)});
                    channels.json(w, schemas::LOG_STATS, wall_ns(), &v)
                };
                let drain_plans = |w: &mut Writer<BufWriter<File>>, channels: &mut Channels, plan_rx: &PlanReceiver| {
                    plan_rx.drain(|p| channels.write(w, |e, emit| e.plan(p, emit)))
                };
                loop {
                    let drained = drain(&rx, next_flush, |r| {
                        channels.record(&mut w, r)?;
                        stats.records += 1;
                        dirty = true;
                        Ok(())
                    });
                    attempt!(&drained);
                    attempt!(drain_plans(&mut w, &mut channels, &plan_rx));
                    let open = drained.unwrap_or(false);
                    if Instant::now() >= next_flush {
                        if dirty {
                            attempt!(stats_message(&mut w, &mut channels, &stats));
                            attempt!(w.flush());
                            stats.flushes += 1;
                            dirty = false;
                        }
                        next_flush = Instant::now() + period;
                    }
                    if !open {
                        break;
                    }
                    // woken early by `finish`
                    let wake = (Instant::now() + drain_period).min(next_flush);
                    std::thread::park_timeout(wake.saturating_duration_since(Instant::now()));
                }
                // the sender went with the record queue's: what is left is in the queue
                attempt!(drain_plans(&mut w, &mut channels, &plan_rx));
                stats.dropped = thread_dropped.load(Ordering::Relaxed);
                attempt!(stats_message(&mut w, &mut channels, &stats));
                attempt!(w.write_metadata(&Metadata {
                    name: "kmpc.log_stats".into(),
                    metadata: BTreeMap::from([
                        ("records".to_string(), stats.records.to_string()),
                        ("dropped".to_string(), stats.dropped.to_string()),
                    ]),
                }));
                attempt!(w.finish());
                Ok(stats)
            })
            .context("cannot start the log thread")?;
        let kept = match ready_rx.recv() {
            Ok(Ok(kept)) => kept,
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => {
                let r = thread.join();
                return Err(anyhow!("the log thread ended early: {r:?}"));
            }
        };
        Ok(Self {
            tx: Some(tx),
            plans: Some(plans),
            dropped,
            thread: Some(thread),
            path: path.to_path_buf(),
            failure,
            kept,
        })
    }

    /// Why writing failed, once it has (read without a lock: the control loop may poll it).
    pub fn failure(&self) -> Option<&str> {
        self.failure.get().map(String::as_str)
    }

    /// Where a file that was already at the path was kept ([`kept_path`]).
    pub fn kept(&self) -> Option<&Path> {
        self.kept.as_deref()
    }

    /// Queues a record without waiting; a full queue, or a writer that failed, counts a drop.
    pub fn log(&self, record: LogRecord) {
        if self.failure.get().is_some() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        send_or_count(self.tx.as_ref(), record, &self.dropped);
    }

    /// Queues the plan of the solve at step `k` (its predicted positions) without waiting;
    /// without a free buffer it is dropped and counted ([`LogWriter::plans_dropped`]).
    pub fn log_plan(
        &self,
        log_ns: u64,
        stamp_ns: u64,
        k: u64,
        points: impl IntoIterator<Item = [f64; 2]>,
    ) {
        if let Some(p) = &self.plans {
            p.send(log_ns, stamp_ns, k, points);
        }
    }

    /// Plans dropped so far.
    pub fn plans_dropped(&self) -> u64 {
        self.plans.as_ref().map_or(0, PlanSender::dropped)
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// The log file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Drains the queue, finishes the file and returns the counters.
    pub fn finish(mut self) -> Result<LogStats> {
        self.tx.take();
        self.plans.take();
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| anyhow!("the log thread panicked"))?
                .with_context(|| format!("writing the log `{}`", self.path.display())),
            None => Ok(LogStats::default()),
        }
    }
}

impl Drop for LogWriter {
    fn drop(&mut self) {
        self.tx.take();
        self.plans.take();
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::reader::{read, read_bytes};
    use kmpc_bus::messages::{Command, RobotState};

    fn state(k: u64) -> LogRecord {
        LogRecord::State {
            log_ns: k,
            msg: RobotState {
                stamp_ns: k,
                sequence: k,
                time: k as f64,
                ..RobotState::default()
            },
            accepted: true,
        }
    }

    #[test]
    fn the_build_identity_is_recorded_and_its_probe_is_deterministic() {
        let t = Instant::now();
        let id = BuildIdentity::current();
        eprintln!("{id:?} in {:?}", t.elapsed());
        assert!(!id.controller_behaviour.starts_with("error"), "{id:?}");
        assert_eq!(
            format!("{:016x}", controller_probe().unwrap()),
            id.controller_behaviour
        );
        assert_eq!(
            BuildIdentity::from_metadata(&id.to_metadata()).as_ref(),
            Some(id)
        );
        assert_eq!(BuildIdentity::from_metadata(&BTreeMap::new()), None);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("id.mcap");
        let w = LogWriter::start(&path, &LoggingConfig::default(), LogHeader::default()).unwrap();
        w.finish().unwrap();
        assert_eq!(
            read(&path).unwrap().metadata[BUILD_METADATA],
            id.to_metadata()
        );
    }

    #[test]
    fn records_at_a_high_rate_for_a_while_are_all_written() {
        // 20 records every 0.5 ms for 0.4 s (40 kHz, 13× the 1 kHz loop's 3 records per
        // step): the writer, asleep between drains, keeps up with the default queue
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rate.mcap");
        let w = LogWriter::start(&path, &LoggingConfig::default(), LogHeader::default()).unwrap();
        let start = Instant::now();
        let mut k = 0u64;
        for tick in 0..800u32 {
            if let Some(d) =
                (start + Duration::from_micros(500) * tick).checked_duration_since(Instant::now())
            {
                std::thread::sleep(d);
            }
            for _ in 0..10 {
                w.log(state(k));
                w.log(LogRecord::Command {
                    log_ns: k,
                    msg: Command {
                        sequence: k,
                        state_sequence: k,
                        ..Command::default()
                    },
                });
                k += 1;
            }
        }
        let stats = w.finish().unwrap();
        assert_eq!((stats.records, stats.dropped), (2 * k, 0));
        let c = read(&path).unwrap();
        assert_eq!(c.states.len() as u64, k);
        assert_eq!(c.commands.len() as u64, k);
        assert!(
            c.states
                .iter()
                .enumerate()
                .all(|(i, (_, s))| s.msg.sequence == i as u64)
        );
    }

    #[test]
    fn a_chunk_is_closed_by_the_period_while_the_writer_runs() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("period.mcap");
        let config = LoggingConfig {
            chunk_period: 0.05,
            ..LoggingConfig::default()
        };
        let w = LogWriter::start(&path, &config, LogHeader::default()).unwrap();
        for k in 0..25 {
            w.log(state(k));
        }
        // no more records and no finish: only the period closes the chunk (a generous bound,
        // not a timing check: the file is read until the records are in it)
        let until = Instant::now() + Duration::from_secs(10);
        let mut seen = 0;
        while Instant::now() < until {
            seen = read_bytes(&std::fs::read(&path).unwrap())
                .unwrap()
                .states
                .len();
            if seen == 25 {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        assert_eq!(
            seen, 25,
            "the records are durable before the log is finished"
        );
        let stats = w.finish().unwrap();
        assert!(stats.flushes >= 1);
        assert_eq!(stats.records, 25);
    }

    #[test]
    fn a_log_already_at_the_path_is_kept_not_overwritten() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        for n in 0..3u64 {
            let w =
                LogWriter::start(&path, &LoggingConfig::default(), LogHeader::default()).unwrap();
            for k in 0..=n {
                w.log(state(k));
            }
            let kept = w.kept().map(Path::to_path_buf);
            w.finish().unwrap();
            let want = (n > 0).then(|| dir.path().join(format!("run.{n}.mcap")));
            assert_eq!(kept, want);
        }
        // the newest at the path, the older ones numbered in order
        assert_eq!(read(&path).unwrap().states.len(), 3);
        for n in 1..3 {
            let kept = dir.path().join(format!("run.{n}.mcap"));
            assert_eq!(read(&kept).unwrap().states.len(), n);
        }
        assert_eq!(kept_path(&dir.path().join("log")), dir.path().join("log.1"));
    }

    #[test]
    fn finish_writes_what_is_still_queued() {
        // a drain period far longer than the test: finish wakes the writer and it drains all
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("finish.mcap");
        let config = LoggingConfig {
            drain_period: 0.1,
            chunk_period: 1.0,
            background: false,
            ..LoggingConfig::default()
        };
        let w = LogWriter::start(&path, &config, LogHeader::default()).unwrap();
        for k in 0..1000 {
            w.log(state(k));
        }
        let stats = w.finish().unwrap();
        assert_eq!((stats.records, stats.dropped), (1000, 0));
        assert_eq!(read(&path).unwrap().states.len(), 1000);
    }
}
