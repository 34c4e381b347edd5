//! A kmpcd log cut at every byte offset (a daemon killed at any moment) reads up to its last
//! complete chunk, and what it returns is a prefix of the whole log; a cut inside the MCAP
//! magic is refused as not an MCAP log; nothing panics, also on damaged bytes.
use kmpc_bus::messages::STATE_FLAG_LAST;
use kmpc_bus::{CommandMode, RobotState};
use kmpcd::config::{DaemonConfig, LogCompression};
use kmpcd::core::{Core, Output};
use kmpcd::log::reader::read_bytes;
use kmpcd::log::{
    BUILD_METADATA, CONFIG_ATTACHMENT, LogContents, LogHeader, LogRecord, LogWriter,
    is_not_an_mcap_log,
};
use kmpcd::tracker::{build_tracker, load_model};
use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

const MAGIC_LEN: usize = 8;

/// A small real log: the daemon's core on the analytic model and the simulated plant, `steps`
/// steps with a rejected state (a fault) and a stale episode (a hold, a reset), in chunks of
/// 4 KiB (the smallest allowed), so that a few chunks close by size, independent of timing.
fn small_log(path: &Path, compression: LogCompression, steps: u64) -> Vec<u8> {
    let text = "[model]\nbuiltin = \"analytic\"\n[controller]\nschedule = \"self-triggered\"\n";
    let mut config = DaemonConfig::from_toml(text, Path::new("/")).unwrap();
    config.logging.chunk_size = 4096;
    config.logging.chunk_period = 1.0;
    config.logging.drain_period = 0.1;
    config.logging.background = false;
    config.logging.compression = compression;
    let (model, _) = load_model(&config).unwrap();
    let mut core = Core::new(build_tracker(&config, model).unwrap(), config.safety);
    let header = LogHeader {
        attachments: vec![(
            CONFIG_ATTACHMENT.into(),
            "application/toml".into(),
            text.as_bytes().to_vec(),
        )],
        metadata: vec![(
            "kmpcd".into(),
            BTreeMap::from([("robot".to_string(), "cut".to_string())]),
        )],
        ..LogHeader::default()
    };
    let log = LogWriter::start(path, &config.logging, header).unwrap();
    let plant = sim::Plant::new(config.plant.sim, config.controller.ts).unwrap();
    let mut x = sim::State::zeros();
    let mut u = sim::Input::zeros();
    for k in 0..steps {
        let t = k as f64 * 0.05;
        let s = RobotState {
            stamp_ns: k * 50_000_000,
            sequence: k,
            time: t,
            x: x[0],
            y: x[1],
            theta: if k == 5 { f64::NAN } else { x[2] }, // rejected: a fault
            flags: if k + 1 == steps { STATE_FLAG_LAST } else { 0 },
            ..RobotState::default()
        };
        let mut sink = |o: Output| {
            if let Output::Command(c) = o
                && c.mode == CommandMode::Control as u64
            {
                u = sim::Input::new(c.v, c.delta);
            }
            if let Some(r) = LogRecord::from_output(&o, 1_000 + k) {
                log.log(r);
            }
        };
        core.on_state(t, &s, &mut sink);
        if k == 8 {
            core.on_tick(t + 0.2, &mut sink); // stale: a hold, then a reset on the next state
        }
        x = plant.step(&x, &u, t);
    }
    log.finish().unwrap();
    std::fs::read(path).unwrap()
}

fn total(c: &LogContents) -> u64 {
    c.messages.values().sum()
}

/// Compared by value, or by their `Debug` text where that differs (a rejected state's NaN is
/// not equal to itself).
fn assert_prefix<T: PartialEq + std::fmt::Debug>(what: &str, cut: usize, part: &[T], full: &[T]) {
    assert!(
        part.len() <= full.len()
            && part
                .iter()
                .zip(full)
                .all(|(a, b)| a == b || format!("{a:?}") == format!("{b:?}")),
        "cut at {cut}: the {what} are not a prefix of the whole log's"
    );
}

/// Every property of a cut at `cut` against the whole log.
fn check_cut(cut: usize, part: &LogContents, full: &LogContents) {
    assert_prefix("states", cut, &part.states, &full.states);
    assert_prefix("commands", cut, &part.commands, &full.commands);
    assert_prefix("references", cut, &part.references, &full.references);
    assert_prefix("steps", cut, &part.steps, &full.steps);
    assert_prefix("incidents", cut, &part.incidents, &full.incidents);
    assert!(
        part.parse_errors.is_empty(),
        "cut at {cut}: {:?}",
        part.parse_errors
    );
    for (topic, n) in &part.messages {
        assert!(*n <= full.messages[topic], "cut at {cut}: {topic}");
    }
    for (name, data) in &part.attachments {
        assert_eq!(
            Some(data),
            full.attachments.get(name),
            "cut at {cut}: {name}"
        );
    }
    for (name, m) in &part.metadata {
        assert_eq!(Some(m), full.metadata.get(name), "cut at {cut}: {name}");
    }
    for (topic, schema) in &part.schemas {
        assert_eq!(
            Some(schema),
            full.schemas.get(topic),
            "cut at {cut}: {topic}"
        );
    }
    if part.truncated.is_none() {
        // only a cut after the data-end record, in the summary or the closing magic
        assert_eq!(
            total(part),
            total(full),
            "cut at {cut}: complete without all messages"
        );
    }
}

fn every_cut(compression: LogCompression, steps: u64) {
    let dir = tempfile::tempdir().unwrap();
    let bytes = small_log(&dir.path().join("cut.mcap"), compression, steps);
    let full = read_bytes(&bytes).unwrap();
    assert!(full.truncated.is_none(), "{:?}", full.truncated);
    assert!(full.parse_errors.is_empty(), "{:?}", full.parse_errors);
    assert_eq!(full.states.len() as u64, steps);
    assert!(full.steps.len() as u64 >= steps - 2 && !full.incidents.is_empty());
    assert!(full.metadata.contains_key(BUILD_METADATA));
    // where each chunk ends, from the summary's chunk index
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let ends: Vec<usize> = summary
        .chunk_indexes
        .iter()
        .map(|c| (c.chunk_start_offset + c.chunk_length) as usize)
        .collect();
    assert!(
        ends.len() >= 3,
        "{} chunks in {} bytes: make the log longer",
        ends.len(),
        bytes.len()
    );

    let mut counts = Vec::with_capacity(bytes.len() + 1);
    for cut in 0..=bytes.len() {
        let r = catch_unwind(AssertUnwindSafe(|| read_bytes(&bytes[..cut])))
            .unwrap_or_else(|_| panic!("reading the log cut at {cut} panicked"));
        if cut < MAGIC_LEN {
            let e = r.expect_err("a cut inside the magic is not an MCAP log");
            assert!(is_not_an_mcap_log(&e), "cut at {cut}: {e:#}");
            counts.push(0);
            continue;
        }
        let part = r.unwrap_or_else(|e| panic!("cut at {cut}: {e:#}"));
        check_cut(cut, &part, &full);
        if cut < bytes.len() && ends.last().is_some_and(|e| cut < *e) {
            assert!(
                part.truncated.is_some(),
                "cut at {cut}: not said to be truncated"
            );
        }
        counts.push(total(&part));
    }
    // up to the last complete chunk: the messages read change only where a chunk ends (an LZ4
    // chunk's records are all there, their CRC checked, before the frame's 4-byte end mark and
    // optional 4-byte checksum), and the last chunk's end has them all
    let slack = if compression == LogCompression::Lz4 {
        8
    } else {
        0
    };
    let mut previous = 0;
    for &end in &ends {
        let (before, after) = (counts[previous.max(MAGIC_LEN)], counts[end]);
        for (cut, &n) in counts
            .iter()
            .enumerate()
            .take(end)
            .skip(previous.max(MAGIC_LEN))
        {
            let early = n == after && cut + slack >= end;
            assert!(
                n == before || early,
                "cut at {cut}: {n} messages, not those of a chunk's end ({before} before, {after} at {end}; chunk ends {ends:?})"
            );
        }
        previous = end;
    }
    assert_eq!(counts[*ends.last().unwrap()], total(&full));
    assert!(
        ends.windows(2)
            .filter(|w| counts[w[1]] > counts[w[0]])
            .count()
            >= 2,
        "the chunks after the first carry messages: {ends:?}"
    );
    assert_eq!(counts[bytes.len()], total(&full));

    // damaged instead of cut: a byte flipped anywhere never panics
    let mut damaged = bytes.clone();
    for i in 0..bytes.len() {
        damaged[i] ^= 0x5a;
        let r = catch_unwind(AssertUnwindSafe(|| read_bytes(&damaged)))
            .unwrap_or_else(|_| panic!("reading the log with byte {i} flipped panicked"));
        if i < MAGIC_LEN {
            assert!(is_not_an_mcap_log(&r.unwrap_err()));
        }
        damaged[i] = bytes[i];
    }
}

#[test]
fn an_lz4_log_cut_at_every_byte_offset_reads_up_to_its_last_complete_chunk() {
    every_cut(LogCompression::Lz4, 8);
}

#[test]
fn an_uncompressed_log_cut_at_every_byte_offset_reads_up_to_its_last_complete_chunk() {
    every_cut(LogCompression::None, 6);
}

#[test]
fn files_that_are_not_mcap_logs_are_refused() {
    let model = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../models/default.safetensors"
    ))
    .unwrap();
    let mut noise = vec![0u8; 4096];
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    for b in &mut noise {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        *b = s as u8;
    }
    for (what, bytes) in [
        ("empty", &[][..]),
        ("3 bytes of the magic", &b"\x89MC"[..]),
        ("random bytes", &noise[..]),
        ("a model file", &model[..]),
        ("text", &b"[bus]\nrobot = \"r\"\n"[..]),
    ] {
        let e = read_bytes(bytes).expect_err(what);
        assert!(is_not_an_mcap_log(&e), "{what}: {e:#}");
        assert!(format!("{e}").contains("not an MCAP log"), "{what}: {e}");
    }
    // the magic and then noise: an MCAP file damaged from the start, read as empty and said to
    // be truncated, without a panic
    let mut fake = b"\x89MCAP0\r\n".to_vec();
    fake.extend_from_slice(&noise);
    let c = read_bytes(&fake).unwrap();
    assert!(c.truncated.is_some() && c.messages.is_empty());
}

/// How a run goes: as fast as the core steps (lock-step: 20 s of robot time in well under a
/// second), or paced at the robot's period (real time).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Pace {
    LockStep,
    RealTime,
}

/// A daemon run logged as kmpcd logs it, with the default chunk size (1 MiB: the chunks
/// close by the period alone, of wall-clock or of robot time), `chunk_period` = 0.2 s.
fn paced_log(path: &Path, pace: Pace, steps: u64) -> Vec<u8> {
    let text = "[model]\nbuiltin = \"analytic\"\n[controller]\nschedule = \"self-triggered\"\n";
    let mut config = DaemonConfig::from_toml(text, Path::new("/")).unwrap();
    config.logging.chunk_period = 0.2;
    config.logging.drain_period = 0.005;
    config.logging.background = false;
    let (model, bytes) = load_model(&config).unwrap();
    let mut core = Core::new(build_tracker(&config, model).unwrap(), config.safety);
    let header = LogHeader {
        attachments: vec![
            (
                CONFIG_ATTACHMENT.into(),
                "application/toml".into(),
                text.as_bytes().to_vec(),
            ),
            (
                "model.safetensors".into(),
                "application/octet-stream".into(),
                bytes,
            ),
        ],
        reference_path: core.tracker().reference_path(),
        plan_points: config.controller.horizon + 1,
        ..LogHeader::default()
    };
    let log = LogWriter::start(path, &config.logging, header).unwrap();
    let ts = config.controller.ts;
    let plant = sim::Plant::new(config.plant.sim, ts).unwrap();
    let (mut x, mut u) = (sim::State::zeros(), sim::Input::zeros());
    let start = std::time::Instant::now();
    for k in 0..steps {
        if pace == Pace::RealTime
            && let Some(d) = (start + std::time::Duration::from_secs_f64(k as f64 * ts))
                .checked_duration_since(std::time::Instant::now())
        {
            std::thread::sleep(d);
        }
        let t = k as f64 * ts;
        let s = RobotState {
            stamp_ns: k * 50_000_000,
            sequence: k,
            time: t,
            x: x[0],
            y: x[1],
            theta: x[2],
            flags: if k + 1 == steps { STATE_FLAG_LAST } else { 0 },
            ..RobotState::default()
        };
        let mut sink = |o: Output| {
            if let Output::Command(c) = o
                && c.mode == CommandMode::Control as u64
            {
                u = sim::Input::new(c.v, c.delta);
            }
            match (LogRecord::from_output(&o, s.stamp_ns), o) {
                (Some(r), _) => log.log(r),
                (None, Output::Plan { stamp_ns, plan }) => log.log_plan(
                    s.stamp_ns,
                    stamp_ns,
                    plan.start as u64,
                    kmpcd::run::plan_points(&plan),
                ),
                (None, _) => {}
            }
        };
        core.on_state(t, &s, &mut sink);
        x = plant.step(&x, &u, t);
    }
    let stats = log.finish().unwrap();
    assert_eq!(stats.dropped, 0);
    std::fs::read(path).unwrap()
}

/// Each chunk of a whole log, by mcap's own reader: its byte range, and the sequence numbers
/// of its `/state` messages with their robot times.
struct ChunkTruth {
    range: std::ops::Range<usize>,
    states: Vec<(u32, f64)>,
    messages: usize,
}

fn chunk_truth(bytes: &[u8], full: &LogContents) -> Vec<ChunkTruth> {
    let summary = mcap::Summary::read(bytes).unwrap().expect("a summary");
    let state_channel = summary
        .channels
        .values()
        .find(|c| c.topic == "/state")
        .unwrap()
        .id;
    let time: BTreeMap<u32, f64> = full
        .states
        .iter()
        .map(|(s, st)| (s.seq, st.msg.time))
        .collect();
    summary
        .chunk_indexes
        .iter()
        .map(|c| {
            let (start, end) = (
                c.chunk_start_offset as usize,
                (c.chunk_start_offset + c.chunk_length) as usize,
            );
            let mcap::records::Record::Chunk { header, data } =
                mcap::parse_record(bytes[start], &bytes[start + 9..end]).unwrap()
            else {
                panic!("not a chunk at {start}")
            };
            let mut states = Vec::new();
            let mut messages = 0;
            for r in mcap::read::ChunkReader::new(header, &data).unwrap() {
                if let mcap::records::Record::Message { header, .. } = r.unwrap() {
                    messages += 1;
                    if header.channel_id == state_channel {
                        states.push((header.sequence, time[&header.sequence]));
                    }
                }
            }
            ChunkTruth {
                range: start..end,
                states,
                messages,
            }
        })
        .collect()
}

fn state_seqs(c: &LogContents) -> Vec<u32> {
    c.states.iter().map(|(s, _)| s.seq).collect()
}

fn read_without_panic(bytes: &[u8], what: &str) -> anyhow::Result<LogContents> {
    catch_unwind(AssertUnwindSafe(|| read_bytes(bytes)))
        .unwrap_or_else(|_| panic!("reading the log {what} panicked"))
}

/// Cut at every 1 % of its length: the states of every whole chunk, nothing of the chunk cut,
/// the cut said; in lock-step the states kept reach to within a second of robot time of the
/// last one written before the cut.
fn cut_at_every_percent(pace: Pace, steps: u64) {
    let dir = tempfile::tempdir().unwrap();
    let bytes = paced_log(&dir.path().join("run.mcap"), pace, steps);
    let full = read_bytes(&bytes).unwrap();
    assert!(full.truncated.is_none() && full.gaps.is_empty());
    assert_eq!(full.states.len() as u64, steps);
    let chunks = chunk_truth(&bytes, &full);
    let with_states = chunks.iter().filter(|c| !c.states.is_empty()).count();
    eprintln!(
        "{pace:?}: {} bytes, {} chunks, {with_states} with states",
        bytes.len(),
        chunks.len()
    );
    if pace == Pace::LockStep {
        // 20 s of robot time in 0.2-s chunks, however fast the run went
        assert!(with_states >= 90, "{with_states} chunks with states");
    }
    let data_end = chunks.last().unwrap().range.end;
    for percent in 1..100 {
        let cut = bytes.len() * percent / 100;
        let part = read_without_panic(&bytes[..cut], &format!("cut at {percent} %")).unwrap();
        let whole: Vec<u32> = chunks
            .iter()
            .filter(|c| c.range.end <= cut)
            .flat_map(|c| c.states.iter().map(|s| s.0))
            .collect();
        assert_eq!(state_seqs(&part), whole, "cut at {percent} % ({cut})");
        check_cut(cut, &part, &full);
        assert!(part.gaps.is_empty(), "cut at {cut}: {:?}", part.gaps);
        if cut < data_end {
            let t = part.truncated.as_deref().expect("the cut is said");
            assert!(t.contains("cut short") || t.contains("ends without"), "{t}");
        }
        let written = chunks
            .iter()
            .filter(|c| c.range.start < cut)
            .flat_map(|c| c.states.iter().map(|s| s.1))
            .fold(0.0, f64::max);
        let kept = part.states.last().map_or(0.0, |(_, s)| s.msg.time);
        assert!(
            written - kept <= 1.0,
            "cut at {percent} %: robot time {kept} s kept of {written} s written"
        );
    }
}

#[test]
fn a_lock_step_log_cut_at_every_percent_keeps_all_but_its_last_chunk() {
    cut_at_every_percent(Pace::LockStep, 400);
}

#[test]
fn a_real_time_log_cut_at_every_percent_keeps_all_but_its_last_chunk() {
    cut_at_every_percent(Pace::RealTime, 50);
}

/// A 4 KiB block of noise at every 5 % of the log: every chunk it does not touch is read,
/// none it touches, and each gap says what it lost (the messages, the robot time around it).
fn flip_a_block_at_every_5_percent(pace: Pace, steps: u64) {
    let dir = tempfile::tempdir().unwrap();
    let bytes = paced_log(&dir.path().join("run.mcap"), pace, steps);
    let full = read_bytes(&bytes).unwrap();
    let chunks = chunk_truth(&bytes, &full);
    let mut noise = 0x2545_f491_4f6c_dd1du64;
    for step in 0..20 {
        let at = bytes.len() * step / 20;
        let block = at..(at + 4096).min(bytes.len());
        let mut damaged = bytes.clone();
        for b in &mut damaged[block.clone()] {
            noise ^= noise << 13;
            noise ^= noise >> 7;
            noise ^= noise << 17;
            *b ^= (noise as u8) | 1;
        }
        let what = format!("with bytes {block:?} damaged");
        let r = read_without_panic(&damaged, &what);
        if at < MAGIC_LEN {
            assert!(is_not_an_mcap_log(&r.unwrap_err()), "{what}");
            continue;
        }
        let part = r.unwrap_or_else(|e| panic!("{what}: {e:#}"));
        let intact = |c: &&ChunkTruth| c.range.end <= block.start || c.range.start >= block.end;
        let whole: Vec<u32> = chunks
            .iter()
            .filter(intact)
            .flat_map(|c| c.states.iter().map(|s| s.0))
            .collect();
        assert_eq!(state_seqs(&part), whole, "{what}: {:#?}", part.gaps);
        let hit = chunks.iter().filter(|c| !intact(c)).count();
        eprintln!(
            "{pace:?} {what}: {hit} chunks hit, {} of {} states kept, gaps: {:?}",
            part.states.len(),
            full.states.len(),
            part.gaps.iter().map(|g| g.describe()).collect::<Vec<_>>()
        );
        // every state lost lies in a gap that says it lost messages, within its robot time
        let lost: Vec<&(u32, f64)> = chunks
            .iter()
            .filter(|c| !intact(c))
            .flat_map(|c| c.states.iter())
            .collect();
        for (seq, time) in lost {
            let gap = part.gaps.iter().find(|g| {
                g.last_before.is_none_or(|b| b.seq < *seq)
                    && g.first_after.is_none_or(|a| a.seq > *seq)
            });
            let Some(gap) = gap else {
                // damage up to the end of the file: the log is said to end there, either
                // after a record that does not read or inside one whose length the damage
                // made run past the end (where the block lands depends on the chunk layout,
                // which a real-time log's wall clock decides)
                let t = part.truncated.as_deref();
                assert!(
                    t.is_some_and(
                        |t| t.contains("nothing readable after it") || t.contains("(cut short)")
                    ),
                    "{what}: state {seq} lost, in no gap: {t:?}"
                );
                assert!(
                    part.states.last().is_none_or(|(s, _)| s.seq < *seq),
                    "{what}"
                );
                continue;
            };
            assert!(gap.lost_messages(), "{what}: {gap:?}");
            let (from, to) = gap.robot_time;
            assert!(
                from.is_none_or(|f| f < *time) && to.is_none_or(|t| t > *time),
                "{what}: state at {time} s outside its gap's {from:?} .. {to:?}"
            );
        }
        // the messages lost are those of the chunks hit
        let lost_messages: usize = chunks
            .iter()
            .filter(|c| !intact(c))
            .map(|c| c.messages)
            .sum();
        let counted: u64 = part.gaps.iter().filter_map(|g| g.messages_lost).sum();
        let open = part.truncated.is_some() || part.gaps.iter().any(|g| g.messages_lost.is_none());
        assert!(
            counted as usize == lost_messages || (open && (counted as usize) < lost_messages),
            "{what}: {counted} messages said lost, {lost_messages} in the chunks hit"
        );
        assert_eq!(
            total(&part) as usize + lost_messages,
            total(&full) as usize,
            "{what}"
        );
    }
}

#[test]
fn a_lock_step_log_with_a_damaged_block_at_every_5_percent_loses_only_the_chunks_hit() {
    flip_a_block_at_every_5_percent(Pace::LockStep, 400);
}

#[test]
fn a_real_time_log_with_a_damaged_block_at_every_5_percent_loses_only_the_chunks_hit() {
    flip_a_block_at_every_5_percent(Pace::RealTime, 50);
}
