//! The MCAP writer thread. The control loop calls [`LogWriter::log`], which only puts a
//! plain-data record on a bounded queue and counts a drop when the queue is full: the loop
//! never waits on the disk, and it makes no system call either. The thread does not block on
//! the queue (a blocked receiver would be woken, a futex call and a context switch, for every
//! record, several per control step); it sleeps `drain_period`, then drains what was queued,
//! turns the records into JSON messages, and finishes the file (summary, indexes, the drop
//! count as metadata) on [`LogWriter::finish`]. With `background` set it runs under
//! `SCHED_IDLE` ([`crate::sched`]), so that its bursts of work never hold a core the control
//! loop or the plant is woken for.
//!
//! A chunk is closed (and the file flushed) at least every `chunk_period` of wall-clock time
//! and every `chunk_period` of robot time (the states' `time`), and when it reaches
//! `chunk_size` bytes: a run cut anywhere loses the chunk being written, at most
//! `chunk_period` of robot time and what was still queued, also a lock-step run that goes
//! many times faster than real time.
//!
//! With `split_after` or `split_size` set, the thread also finishes the file at a chunk's
//! close (or before a state that would take the part past `split_after` of robot time) and
//! goes on in the next part ([`super::split`]): opening a file is the writer's work, never
//! the loop's, whose records wait in the queue meanwhile.
//!
//! A write that fails (a full disk, `EFBIG` past a file-size limit, an I/O error) ends the
//! writing, not the daemon: the writer stops at once, without touching the file again (what
//! is buffered is discarded), so the file ends after its last complete chunk, which
//! [`crate::log::reader`] and `kmpc replay` read as a cut log. The failure is published
//! through [`LogWriter::failure`] (read without a lock); every record queued after it counts
//! as dropped. Where the file goes, and what happens to one already there:
//! [`super::rotate`]; what it holds from the start: [`super::file`]; who wrote it:
//! [`super::identity`].
use super::file::{Channels, LogFile, LogHeader, abandon, open};
use super::plan::PlanReceiver;
use super::queue::{DrainThread, Inbox, Queues};
use super::record::{LogRecord, ReferenceUpdateRecord};
use super::schemas;
use super::split::{
    LogPart, NEXT_METADATA, PART_METADATA, PartClock, SplitRule, file_name, part_path,
};
use crate::config::LoggingConfig;
use anyhow::{Context, Result};
use mcap::records::Metadata;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

pub use super::file::wall_ns;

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
    /// Chunks closed by the period (of wall-clock or of robot time).
    pub flushes: u64,
    /// True when writing failed (the file ends at its last complete chunk).
    pub failed: bool,
    /// The parts of a split log written (the last one's number); 1 for a log not split.
    pub parts: u32,
}

/// Handle of the writer thread.
pub struct LogWriter {
    drain: DrainThread<LogRecord, LogStats>,
    /// Reference paths that arrived (rare, not plain data: beside the record queue).
    updates: std::sync::mpsc::Sender<(u64, ReferenceUpdateRecord)>,
    path: PathBuf,
    failure: Arc<OnceLock<String>>,
    kept: Option<PathBuf>,
}

/// The writer thread's state: the open file and what the chunk being written holds.
struct Thread {
    w: LogFile,
    channels: Channels,
    updates: Receiver<(u64, ReferenceUpdateRecord)>,
    stats: LogStats,
    /// Whether messages were written since the last close.
    dirty: bool,
    /// Robot time of the first state in the open chunk.
    chunk_robot_start: Option<f64>,
    /// The most robot time (s) in a chunk; also the wall-clock period.
    period: f64,
    drain_period: Duration,
    /// The parts of a split log ([`super::split`]).
    parts: Parts,
}

/// What the writer needs to begin the next part of a split log.
struct Parts {
    rule: SplitRule,
    config: LoggingConfig,
    /// What each part begins with (without the part's own record).
    header: LogHeader,
    /// The first part's path.
    first: PathBuf,
    session: String,
    /// The open part's number, from 1.
    part: u32,
    /// The robot time in the open part.
    clock: PartClock,
    /// When the open part began.
    started: Instant,
    /// Records written in the open part.
    records: u64,
    /// The open part's file (for its length).
    file: File,
}

impl Parts {
    /// The header of part `n` ([`part_header`]).
    fn header(&self, n: u32) -> LogHeader {
        part_header(&self.header, self.rule, &self.session, &self.first, n)
    }
}

/// The header of part `n` of the log at `first`: `base`, and the part's record when the
/// log splits.
fn part_header(
    base: &LogHeader,
    rule: SplitRule,
    session: &str,
    first: &Path,
    n: u32,
) -> LogHeader {
    let mut header = base.clone();
    if rule.active() {
        let part = LogPart::new(session, first, n);
        header
            .metadata
            .push((PART_METADATA.to_string(), part.to_metadata()));
    }
    header
}

impl Thread {
    /// Writes the queue and the plans until the queue is closed and empty, then finishes the
    /// file; the first failed write is the error.
    fn run(&mut self, inbox: &Inbox<LogRecord>) -> Result<()> {
        let period = Duration::from_secs_f64(self.period);
        let mut next_flush = Instant::now() + period;
        loop {
            let open = self.drain(&inbox.records, next_flush, &inbox.dropped)?;
            self.drain_plans(&inbox.plans)?;
            self.drain_updates()?;
            if Instant::now() >= next_flush {
                self.close_chunk(&inbox.dropped)?;
                next_flush = Instant::now() + period;
            }
            if !open {
                break;
            }
            // woken early by `finish`
            let wake = (Instant::now() + self.drain_period).min(next_flush);
            std::thread::park_timeout(wake.saturating_duration_since(Instant::now()));
        }
        // the sender went with the record queue's: what is left is in the queue
        self.drain_plans(&inbox.plans)?;
        self.drain_updates()?;
        self.end_part(&inbox.dropped)?;
        self.w.finish()?;
        Ok(())
    }

    /// Writes what ends a part: the counters, as a message and as metadata.
    fn end_part(&mut self, dropped: &AtomicU64) -> Result<()> {
        self.stats.dropped = dropped.load(Ordering::Relaxed);
        self.stats_message(dropped)?;
        self.w.write_metadata(&Metadata {
            name: "kmpc.log_stats".into(),
            metadata: BTreeMap::from([
                ("records".to_string(), self.stats.records.to_string()),
                ("dropped".to_string(), self.stats.dropped.to_string()),
            ]),
        })?;
        Ok(())
    }

    /// Finishes the open part (its chunk closed, the next part named, the counters, the
    /// summary) and goes on in the next, which begins as the first did and numbers its
    /// messages on from this one's.
    fn next_part(&mut self, dropped: &AtomicU64) -> Result<()> {
        self.flush_chunk(dropped)?;
        let n = self.parts.part + 1;
        let path = part_path(&self.parts.first, n);
        let name = file_name(&path);
        self.w.write_metadata(&Metadata {
            name: NEXT_METADATA.into(),
            metadata: BTreeMap::from([
                ("next".to_string(), name),
                ("part".to_string(), n.to_string()),
            ]),
        })?;
        self.end_part(dropped)?;
        let header = self.parts.header(n);
        let opened = open(&path, &self.parts.config, &header, self.channels.sequence())?;
        let mut done = std::mem::replace(&mut self.w, opened.w);
        self.channels = opened.channels;
        done.finish()?;
        done.into_inner()
            .flush()
            .context("writing the end of a log part")?;
        release_freed_memory();
        let parts = &mut self.parts;
        (parts.part, parts.file, parts.records) = (n, opened.file, 0);
        parts.clock.restart();
        parts.started = Instant::now();
        self.stats.parts = n;
        Ok(())
    }

    /// Writes every queued record, without blocking; returns false once the queue is empty
    /// and the sending side is gone. Records that keep arriving do not hold off the chunk
    /// close: it returns when `flush_at` has passed (checked every 64 records).
    fn drain(
        &mut self,
        rx: &Receiver<LogRecord>,
        flush_at: Instant,
        dropped: &AtomicU64,
    ) -> Result<bool> {
        let mut n = 0u32;
        loop {
            match rx.try_recv() {
                Ok(r) => self.write(&r, dropped)?,
                Err(TryRecvError::Empty) => return Ok(true),
                Err(TryRecvError::Disconnected) => return Ok(false),
            }
            n += 1;
            if n.is_multiple_of(64) && Instant::now() >= flush_at {
                return Ok(true);
            }
        }
    }

    /// Writes a record; a state `period` of robot time after the open chunk's first starts
    /// a new chunk (so does one earlier than it: a new session's clock).
    fn write(&mut self, r: &LogRecord, dropped: &AtomicU64) -> Result<()> {
        if let LogRecord::State { msg, .. } = r {
            // a split log goes on in its next part before a state past `split_after`
            let parts = &self.parts;
            if parts.records > 0 && parts.rule.due_at_state(&parts.clock, msg.time) {
                self.next_part(dropped)?;
            }
            if msg.time.is_finite() {
                match self.chunk_robot_start {
                    // (less a rounding error: states every period / n close every n states)
                    Some(start)
                        if msg.time - start >= self.period * (1.0 - 1e-9) || msg.time < start =>
                    {
                        // (which may end the part by its size or wall-clock time)
                        self.close_chunk(dropped)?;
                        self.chunk_robot_start = Some(msg.time);
                    }
                    Some(_) => {}
                    None => self.chunk_robot_start = Some(msg.time),
                }
            }
            // in the part it is written to
            self.parts.clock.add(msg.time);
        }
        self.channels.record(&mut self.w, r)?;
        self.stats.records += 1;
        self.parts.records += 1;
        self.dirty = true;
        Ok(())
    }

    fn drain_plans(&mut self, plans: &PlanReceiver) -> Result<()> {
        let (w, channels) = (&mut self.w, &mut self.channels);
        plans.drain(|p| channels.write(w, |e, emit| e.plan(p, emit)))?;
        Ok(())
    }

    /// Writes the reference paths that arrived, on `/reference/update`.
    fn drain_updates(&mut self) -> Result<()> {
        while let Ok((log_ns, u)) = self.updates.try_recv() {
            let v = u.json();
            self.channels
                .json(&mut self.w, schemas::REFERENCE_UPDATE, log_ns, &v)?;
            self.stats.records += 1;
            self.parts.records += 1;
            self.dirty = true;
        }
        Ok(())
    }

    /// Closes the open chunk ([`Thread::flush_chunk`]); then a split log goes on in its next
    /// part when the open one has held `split_after` of wall-clock time or reached
    /// `split_size` bytes.
    fn close_chunk(&mut self, dropped: &AtomicU64) -> Result<()> {
        let was_dirty = self.dirty;
        self.flush_chunk(dropped)?;
        let parts = &self.parts;
        if !(was_dirty && parts.rule.active() && parts.records > 0) {
            return Ok(());
        }
        let bytes = parts
            .file
            .metadata()
            .context("the length of the log part")?
            .len();
        if parts
            .rule
            .due_at_chunk(parts.started.elapsed().as_secs_f64(), bytes)
            .is_some()
        {
            self.next_part(dropped)?;
        }
        Ok(())
    }

    /// Closes the open chunk, with the counters as its last message, and flushes the file.
    fn flush_chunk(&mut self, dropped: &AtomicU64) -> Result<()> {
        self.chunk_robot_start = None;
        if !self.dirty {
            return Ok(());
        }
        self.stats_message(dropped)?;
        self.w.flush()?;
        self.stats.flushes += 1;
        self.dirty = false;
        Ok(())
    }

    fn stats_message(&mut self, dropped: &AtomicU64) -> Result<()> {
        let v = serde_json::json!({
            "records": self.stats.records,
            "dropped": dropped.load(Ordering::Relaxed),
        });
        self.channels
            .json(&mut self.w, schemas::LOG_STATS, wall_ns(), &v)
    }
}

/// Gives the allocator's free memory back to the system, after a part is finished: for a
/// moment the finished part's writer (its index of every chunk, its summary and their copy)
/// and the new part's are both held, and glibc keeps such a peak as resident memory
/// otherwise, a step in the daemon's RSS at each of the first splits (docs/benchmarks.md,
/// "Soak"). On the writer's thread, once an hour by default; the control loop allocates
/// nothing, so it takes no lock that the loop waits on.
fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim takes no pointer; it only returns free pages of the heap.
    unsafe {
        libc::malloc_trim(0);
    }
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

/// The writer thread's work: [`Thread::run`], and after a failed write the failure
/// published, the file abandoned and the rest of the queue counted as dropped (module docs).
fn serve(
    mut thread: Thread,
    inbox: &Inbox<LogRecord>,
    path: &Path,
    failure: &OnceLock<String>,
) -> LogStats {
    match thread.run(inbox) {
        Ok(()) => thread.stats,
        Err(e) => {
            let _ = failure.set(format!(
                "writing the log `{}` failed: {e:#}",
                path.display()
            ));
            let mut stats = thread.stats;
            abandon(thread.w);
            discard(&inbox.records, &inbox.dropped, thread.drain_period);
            stats.failed = true;
            stats.dropped = inbox.dropped.load(Ordering::Relaxed);
            stats
        }
    }
}

impl LogWriter {
    /// Creates the log file and starts the writer thread; errors opening the file are returned
    /// here.
    pub fn start(path: &Path, config: &LoggingConfig, header: LogHeader) -> Result<Self> {
        config.validate()?;
        let queues = Queues {
            records: config.queue,
            plans: PLAN_BUFFERS,
            plan_points: match header.plan_points {
                0 => 501,
                n => n,
            },
        };
        let failure = Arc::new(OnceLock::new());
        let thread_failure = failure.clone();
        let (path_buf, config) = (path.to_path_buf(), config.clone());
        let (updates, updates_rx) = std::sync::mpsc::channel();
        let setup = move || -> Result<(Option<PathBuf>, Thread)> {
            let rule = SplitRule {
                after: config.split_after,
                size: config.split_size,
            };
            let session = LogPart::new_session();
            let first_header = part_header(&header, rule, &session, &path_buf, 1);
            let opened = open(&path_buf, &config, &first_header, 0)?;
            let (w, channels, kept) = (opened.w, opened.channels, opened.kept);
            let parts = Parts {
                rule,
                config: config.clone(),
                header,
                first: path_buf.clone(),
                session,
                part: 1,
                clock: PartClock::default(),
                started: Instant::now(),
                records: 0,
                file: opened.file,
            };
            if config.background
                && let Err(e) = crate::sched::idle_priority()
            {
                eprintln!("kmpc-log: cannot lower the writer's priority: {e}");
            }
            let thread = Thread {
                w,
                channels,
                updates: updates_rx,
                stats: LogStats {
                    parts: 1,
                    ..LogStats::default()
                },
                dirty: false,
                chunk_robot_start: None,
                period: config.chunk_period,
                drain_period: Duration::from_secs_f64(config.drain_period),
                parts,
            };
            Ok((kept, thread))
        };
        let thread_path = path.to_path_buf();
        let (drain, kept) = DrainThread::start(
            "kmpc-log",
            "the log thread",
            queues,
            setup,
            move |thread, inbox| Ok(serve(thread, inbox, &thread_path, &thread_failure)),
        )?;
        Ok(Self {
            drain,
            updates,
            path: path.to_path_buf(),
            failure,
            kept,
        })
    }

    /// Why writing failed, once it has (read without a lock: the control loop may poll it).
    pub fn failure(&self) -> Option<&str> {
        self.failure.get().map(String::as_str)
    }

    /// Where a file that was already at the path was kept ([`super::rotate::kept_path`]).
    pub fn kept(&self) -> Option<&Path> {
        self.kept.as_deref()
    }

    /// Queues a record without waiting; a full queue, or a writer that failed, counts a drop.
    pub fn log(&self, record: LogRecord) {
        if self.failure.get().is_some() {
            self.drain.count_drop();
            return;
        }
        self.drain.send(record);
    }

    /// Queues a reference path that arrived, logged at `log_ns` (it allocates: a path is
    /// rare); after a failure it counts as dropped.
    pub fn log_reference_update(&self, log_ns: u64, update: ReferenceUpdateRecord) {
        if self.failure.get().is_some() || self.updates.send((log_ns, update)).is_err() {
            self.drain.count_drop();
        }
    }

    /// Queues the plan of the solve at step `k` (its predicted positions) without waiting;
    /// without a free buffer it is dropped and counted ([`LogWriter::plans_dropped`]).
    pub fn log_plan(
        &self,
        log_ns: u64,
        stamp_ns: u64,
        k: u64,
        points: impl IntoIterator<Item = [f64; 3]>,
    ) {
        self.drain.send_plan(log_ns, stamp_ns, k, points);
    }

    /// Plans dropped so far.
    pub fn plans_dropped(&self) -> u64 {
        self.drain.plans_dropped()
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.drain.dropped()
    }

    /// The log file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Drains the queue, finishes the file and returns the counters.
    pub fn finish(self) -> Result<LogStats> {
        let path = self.path;
        self.drain
            .finish()
            .with_context(|| format!("writing the log `{}`", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::reader::{read, read_bytes};
    use crate::log::rotate::kept_path;
    use kmpc_bus::messages::{Command, RobotState};

    fn state(k: u64) -> LogRecord {
        LogRecord::State {
            log_ns: k,
            msg: RobotState {
                stamp_ns: k,
                sequence: k,
                time: k as f64 * 1e-3,
                ..RobotState::default()
            },
            accepted: true,
        }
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
    fn a_directory_at_the_path_is_refused_not_moved_aside() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().join("d");
        std::fs::create_dir(&d).unwrap();
        let e = LogWriter::start(&d, &LoggingConfig::default(), LogHeader::default())
            .err()
            .unwrap();
        assert!(
            format!("{e:#}").starts_with(&format!("invalid `logging.path` = `{}`", d.display())),
            "{e:#}"
        );
        assert!(d.is_dir() && !dir.path().join("d.1").exists());
        let under = dir.path().join("afile");
        std::fs::write(&under, b"x").unwrap();
        let e = LogWriter::start(
            &under.join("run.mcap"),
            &LoggingConfig::default(),
            LogHeader::default(),
        )
        .err()
        .unwrap();
        assert!(
            format!("{e:#}").ends_with("is a file, not a directory"),
            "{e:#}"
        );
    }

    #[test]
    fn a_chunk_closes_every_period_of_robot_time_however_fast_it_comes() {
        // 20 s of robot time at 20 Hz, queued at once: far faster than the wall-clock period
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fast.mcap");
        let config = LoggingConfig {
            chunk_period: 0.5,
            background: false,
            ..LoggingConfig::default()
        };
        let w = LogWriter::start(&path, &config, LogHeader::default()).unwrap();
        for k in 0..400u64 {
            w.log(LogRecord::State {
                log_ns: k,
                msg: RobotState {
                    sequence: k,
                    time: k as f64 * 0.05,
                    ..RobotState::default()
                },
                accepted: true,
            });
        }
        let stats = w.finish().unwrap();
        assert!(stats.flushes >= 39, "{stats:?}");
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        // each chunk holds at most 0.5 s of robot time: 10 states
        let mut before = 0;
        for c in &summary.chunk_indexes {
            let end = (c.chunk_start_offset + c.chunk_length) as usize;
            let states = read_bytes(&bytes[..end]).unwrap().states.len();
            assert!(
                states - before <= 10,
                "{} states in a chunk",
                states - before
            );
            before = states;
        }
        assert_eq!(before, 400);
    }

    /// A log of two states, a command and a plan, with the ROS 2 channels or without.
    fn ros2_log(path: &Path, ros2: bool) -> Vec<u8> {
        let header = LogHeader {
            plan_points: 3,
            ros2: ros2.then(|| crate::log::ros2::Ros2Log {
                frames: crate::config::Ros2LogFrames::default(),
                ts: 0.05,
            }),
            ..LogHeader::default()
        };
        let w = LogWriter::start(path, &LoggingConfig::default(), header).unwrap();
        w.log(state(1));
        if let LogRecord::State { log_ns, msg, .. } = state(2) {
            w.log(LogRecord::State {
                log_ns,
                msg,
                accepted: false,
            });
        }
        w.log(LogRecord::Command {
            log_ns: 3,
            msg: Command {
                stamp_ns: 1,
                v: 0.5,
                delta: 0.1,
                ..Command::default()
            },
        });
        w.log_plan(4, 1, 1, [[0.0, 0.0, 0.0], [0.1, 0.0, 0.05]]);
        w.finish().unwrap();
        std::fs::read(path).unwrap()
    }

    #[test]
    fn the_ros2_channels_are_added_only_when_asked() {
        let dir = tempfile::tempdir().unwrap();
        let (off, on) = (dir.path().join("off.mcap"), dir.path().join("on.mcap"));
        let (off_bytes, on_bytes) = (ros2_log(&off, false), ros2_log(&on, true));
        let channels = |bytes: &[u8]| {
            let summary = mcap::Summary::read(bytes).unwrap().unwrap();
            let mut c: Vec<(String, String, String, String)> = summary
                .channels
                .values()
                .map(|c| {
                    let s = c.schema.as_ref().unwrap();
                    (
                        c.topic.clone(),
                        c.message_encoding.clone(),
                        s.name.clone(),
                        s.encoding.clone(),
                    )
                })
                .collect();
            c.sort();
            c
        };
        let off_channels = channels(&off_bytes);
        assert_eq!(off_channels.len(), schemas::CHANNELS.len());
        assert!(off_channels.iter().all(|c| c.1 != "cdr"));
        let on_channels = channels(&on_bytes);
        let ros2: Vec<_> = on_channels.iter().filter(|c| c.1 == "cdr").collect();
        let want = [
            ("/cmd_vel", "geometry_msgs/msg/Twist"),
            ("/kmpc/predicted_path", "nav_msgs/msg/Path"),
            ("/odom", "nav_msgs/msg/Odometry"),
        ];
        assert_eq!(ros2.len(), 3);
        for (c, (topic, schema)) in ros2.iter().zip(want) {
            assert_eq!(
                (c.0.as_str(), c.2.as_str(), c.3.as_str()),
                (topic, schema, "ros2msg")
            );
        }
        // the other channels and their messages are the same; the accepted state alone is on
        // /odom
        let (a, b) = (read(&off).unwrap(), read(&on).unwrap());
        let states = |c: &crate::log::LogContents| c.states.iter().map(|s| s.1).collect::<Vec<_>>();
        let commands =
            |c: &crate::log::LogContents| c.commands.iter().map(|s| s.1).collect::<Vec<_>>();
        assert_eq!(states(&a), states(&b));
        assert_eq!(commands(&a), commands(&b));
        assert_eq!(b.messages.get("/odom"), Some(&1));
        assert_eq!(b.messages.get("/cmd_vel"), Some(&1));
        assert_eq!(b.messages.get("/kmpc/predicted_path"), Some(&1));
        assert_eq!(a.messages.get("/odom"), None);
        for m in mcap::MessageStream::new(&on_bytes).unwrap() {
            let m = m.unwrap();
            if m.channel.topic == "/cmd_vel" {
                let t = ros2_cdr::Twist::from_cdr(&m.data).unwrap();
                assert_eq!(t.v, 0.5);
                assert!((t.omega - 0.5 * 0.1f64.tan() / 0.5).abs() < 1e-15);
                assert_eq!((m.log_time, m.publish_time), (3, 1));
            }
        }
    }

    #[test]
    fn a_part_ends_once_its_file_reaches_split_size() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("size.mcap");
        let config = LoggingConfig {
            split_size: Some(1 << 16),
            background: false,
            ..LoggingConfig::default()
        };
        let w = LogWriter::start(&path, &config, LogHeader::default()).unwrap();
        // 20 s of robot time: a chunk every 0.5 s of it, the size checked at each
        for k in 0..20_000 {
            w.log(state(k));
        }
        let stats = w.finish().unwrap();
        assert!(stats.parts >= 2, "{stats:?}");
        let mut states = 0;
        for n in 1..=stats.parts {
            let file = crate::log::split::part_path(&path, n);
            let len = std::fs::metadata(&file).unwrap().len();
            if n < stats.parts {
                assert!(len >= 1 << 16, "part {n}: {len} bytes");
            }
            let c = read(&file).unwrap();
            assert!(c.truncated.is_none(), "part {n}");
            states += c.states.len();
        }
        assert_eq!(states, 20_000);
        let session = crate::log::read_session(&path).unwrap();
        assert_eq!(session.files.len() as u32, stats.parts);
        assert_eq!(session.contents.states.len(), 20_000);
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
