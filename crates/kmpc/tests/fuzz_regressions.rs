//! Inputs that the cargo-fuzz targets (fuzz/, docs/benchmarks.md "Fuzzing") found crashing a
//! reader, each now a clear error (or handled) instead of a panic. Run on stable with the rest
//! of the tests.
use kmpc::npz::{read_npy, read_npz_from};
use kmpc_bus::{CommandMode, RobotState};
use kmpcd::config::DaemonConfig;
use kmpcd::core::{Core, Output};
use kmpcd::log::reader::read_bytes;
use kmpcd::tracker::{build_tracker, load_model};
use std::path::Path;

/// A `.npy` file (format 1.0) with the given header dict and body.
fn npy(header: &str, body: &[u8]) -> Vec<u8> {
    let mut h = header.to_string();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out.extend_from_slice(body);
    out
}

#[test]
fn an_npy_shape_whose_element_count_overflows_is_an_error() {
    for shape in [
        "(4294967296, 4294967296)",
        "(18446744073709551615, 2)",
        "(2305843009213693952,)",
    ] {
        let bytes = npy(
            &format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}"),
            &[0; 16],
        );
        let e = format!("{:#}", read_npy(&bytes).unwrap_err());
        assert!(e.contains("overflows") || e.contains("truncated"), "{e}");
    }
}

#[test]
fn an_npy_with_a_zero_dimension_and_a_huge_one_is_empty() {
    let bytes = npy(
        "{'descr': '<f8', 'fortran_order': False, 'shape': (0, 18446744073709551615), }",
        &[],
    );
    let a = read_npy(&bytes).unwrap();
    assert!(a.data.is_empty());
}

#[test]
fn garbage_is_not_an_npz() {
    assert!(read_npz_from(std::io::Cursor::new(b"PK\x03\x04 not really".to_vec())).is_err());
}

/// The daemon's core on the analytic model, with the safety rules of kmpcd.toml's text.
fn core(safety: &str) -> (Core, sim::InputLimits) {
    let text = format!("[model]\nbuiltin = \"analytic\"\n[safety]\n{safety}");
    let config = DaemonConfig::from_toml(&text, Path::new("/")).unwrap();
    let (model, _) = load_model(&config).unwrap();
    let core = Core::new(build_tracker(&config, model).unwrap(), config.safety);
    (core, config.controller.limits)
}

/// fuzz target daemon_state: the first state of a session with a sequence near `u64::MAX`
/// overflowed the reference window's index `k + i` (apst_mpc::closed_loop::fill_window, then
/// the trigger's `k + interval`): a panic in a build with overflow checks, a reference from
/// the wrong end of the path without. Now the reference's last point is held.
#[test]
fn a_state_with_a_sequence_near_u64_max_is_answered_not_a_panic() {
    // the crashing input's rules: reject_out_of_order only (reject_non_finite = false)
    for rules in ["reject_non_finite = false\n", ""] {
        for sequence in [u64::MAX, u64::MAX - 3, u64::MAX / 2] {
            let (mut core, limits) = core(rules);
            let mut commands = Vec::new();
            for (k, seq) in [sequence, sequence.saturating_add(1)]
                .into_iter()
                .enumerate()
            {
                let s = RobotState {
                    stamp_ns: u64::MAX,
                    sequence: seq,
                    time: 1.0 + k as f64 * 0.05,
                    x: 0.1,
                    y: -0.2,
                    theta: 0.3,
                    ..RobotState::default()
                };
                core.on_state(1.0 + k as f64 * 0.05, &s, &mut |o: Output| {
                    if let Output::Command(c) = o {
                        commands.push(c);
                    }
                });
            }
            assert!(!commands.is_empty());
            for c in &commands {
                assert!(
                    limits.contains(&sim::Input::new(c.v, c.delta), 1e-9),
                    "{c:?}"
                );
            }
            assert_eq!(
                CommandMode::from_u64(commands[0].mode),
                CommandMode::Control,
                "the session's first state is controlled"
            );
        }
    }
}

/// An MCAP record: opcode, little-endian length, body.
fn record(opcode: u8, body: &[u8]) -> Vec<u8> {
    let mut out = vec![opcode];
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
    out
}

/// An uncompressed chunk record around `records` (times, sizes and CRC 0: unchecked).
fn chunk(records: &[u8]) -> Vec<u8> {
    let mut body = Vec::new();
    body.extend_from_slice(&[0; 8 + 8]); // message start and end time
    body.extend_from_slice(&(records.len() as u64).to_le_bytes()); // uncompressed size
    body.extend_from_slice(&0u32.to_le_bytes()); // uncompressed CRC (0: none)
    body.extend_from_slice(&0u32.to_le_bytes()); // compression "" (none)
    body.extend_from_slice(&(records.len() as u64).to_le_bytes());
    body.extend_from_slice(records);
    record(0x06, &body)
}

/// fuzz target log_replay (fuzz_inputs/log_replay-chunk-overrun.mcap): an uncompressed chunk
/// holding a record longer than the chunk underflowed the MCAP crate's count of the chunk's
/// remaining bytes (`mcap` 0.26, sans_io/linear_reader.rs:745): a panic with overflow checks,
/// records read from beyond the chunk without. Now the reader decodes chunks itself, with
/// checked lengths: such a chunk is damaged, skipped as a gap when a record that reads
/// follows it, the end of what is read otherwise.
#[test]
fn a_chunk_whose_record_runs_past_its_end_is_skipped() {
    let found = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fuzz_inputs/log_replay-chunk-overrun.mcap"),
    )
    .unwrap();
    // the found file ends inside the chunk whose record overruns: read as cut there
    let log = read_bytes(&found).unwrap();
    assert_eq!(
        log.truncated.as_deref(),
        Some("the file ends inside the record at byte 427 (cut short)")
    );
    assert!(
        log.attachments.contains_key("kmpcd.toml"),
        "what comes before is read"
    );

    let header = record(0x01, &[0; 8]); // profile "" and library ""
    let inner = record(0x80, &[0; 4]); // a private record (skipped), 13 bytes
    let mut overrun = inner.clone();
    overrun[1..9].copy_from_slice(&100u64.to_le_bytes()); // claims 100 bytes in a 13-byte chunk
    for (records, damaged) in [
        (inner.clone(), false),
        (overrun, true),
        (inner[..5].to_vec(), true),
    ] {
        let mut file = mcap::MAGIC.to_vec();
        file.extend_from_slice(&header);
        let at = file.len();
        file.extend_from_slice(&chunk(&records));
        file.extend_from_slice(&record(0x0F, &[0; 4])); // data end
        file.extend_from_slice(mcap::MAGIC);
        let log = read_bytes(&file).unwrap();
        assert_eq!(log.truncated, None, "the data end is read");
        if damaged {
            assert_eq!(log.gaps.len(), 1, "{:?}", log.gaps);
            let reason = &log.gaps[0].reason;
            assert!(
                reason.contains(&format!("damaged chunk at byte {at}")),
                "{reason}"
            );
            assert_eq!(log.gaps[0].bytes, (at as u64, (file.len() - 8 - 13) as u64));
        } else {
            assert!(log.gaps.is_empty(), "{:?}", log.gaps);
        }
    }
}

/// Found by the `log_replay` smoke run in CI: an attachment record whose name and media-type
/// lengths leave no room for its CRC made the `mcap` crate slice `body[header_len..len − 4]`
/// backwards (`mcap` 0.26, read.rs:176). Now the log reads up to that record.
#[test]
fn an_attachment_whose_fields_run_past_its_end_ends_the_log_there() {
    let found = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fuzz_inputs/log_replay-attachment-overrun.mcap"),
    )
    .unwrap();
    let log = read_bytes(&found).unwrap();
    assert!(log.truncated.is_some(), "{:?}", log.truncated);

    let header = record(0x01, &[0; 8]);
    // log and create time, an empty name, a media type of length 9 of which 1 byte is there
    let mut short = vec![0u8; 16];
    short.extend_from_slice(&0u32.to_le_bytes());
    short.extend_from_slice(&9u32.to_le_bytes());
    short.push(b'x');
    let mut bytes = mcap::MAGIC.to_vec();
    bytes.extend(header);
    bytes.extend(record(0x09, &short));
    let log = read_bytes(&bytes).unwrap();
    assert!(
        log.truncated
            .as_deref()
            .unwrap()
            .contains("opcode 0x09: its fields run past its end"),
        "{:?}",
        log.truncated
    );
    // a well-formed attachment still reads
    let mut good = vec![0u8; 16];
    for s in ["a.txt", "text/plain"] {
        good.extend_from_slice(&(s.len() as u32).to_le_bytes());
        good.extend_from_slice(s.as_bytes());
    }
    good.extend_from_slice(&2u64.to_le_bytes());
    good.extend_from_slice(b"hi");
    good.extend_from_slice(&0u32.to_le_bytes()); // CRC 0: not checked
    let mut bytes = mcap::MAGIC.to_vec();
    bytes.extend(record(0x01, &[0; 8]));
    bytes.extend(record(0x09, &good));
    let log = read_bytes(&bytes).unwrap();
    assert_eq!(
        log.attachments.get("a.txt").map(Vec::as_slice),
        Some(&b"hi"[..])
    );
}
