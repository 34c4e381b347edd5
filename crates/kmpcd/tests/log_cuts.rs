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
