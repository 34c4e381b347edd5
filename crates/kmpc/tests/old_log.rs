//! A log written before the switch to the Foxglove SDK's schemas (tests/fixtures: every
//! channel JSON, the poses as hand-written `foxglove.PoseInFrame` JSON Schema) still reads,
//! summarizes, exports, plots and verifies.
use kmpc::replay::{ReplayArgs, run, summarize, verify};
use std::path::{Path, PathBuf};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/json-pose-log.mcap")
}

#[test]
fn the_old_log_reads_completely() {
    let log = kmpcd::log::read(&fixture()).unwrap();
    assert!(log.truncated.is_none(), "{:?}", log.truncated);
    assert!(log.parse_errors.is_empty(), "{:?}", log.parse_errors);
    assert_eq!(log.schemas["/pose"], "foxglove.PoseInFrame");
    assert_eq!(log.messages["/pose"], 40);
    assert_eq!(log.messages.get("/plan"), None, "old logs have no plan");
    assert_eq!(log.states.len(), 40);
    assert_eq!(log.steps.len(), 40);
    assert_eq!(
        log.commands.len(),
        41,
        "40 answers and the stop at shutdown"
    );
    let s = summarize(&fixture(), &log, 5.0);
    assert_eq!(s.metrics.steps, 40);
}

#[test]
fn the_old_log_replays_bit_for_bit_when_the_controller_is_the_same() {
    let log = kmpcd::log::read(&fixture()).unwrap();
    let v = verify(&log).unwrap();
    // every command goes through the daemon's core: the 40 answers and the stop at shutdown
    assert_eq!(v.commands_checked, 41);
    match v.provenance.same_controller {
        // the controller that wrote it: every command reproduces bit for bit
        Some(true) => assert!(v.passed && v.mismatches == 0, "{v:?}"),
        // a later controller change: --verify says why instead
        _ => assert!(!v.passed && v.explanation.is_some(), "{v:?}"),
    }
}

#[test]
fn replay_exports_csv_and_plots_the_old_log() {
    let dir = tempfile::tempdir().unwrap();
    let args = ReplayArgs {
        log: fixture(),
        json: true,
        csv: Some(dir.path().join("csv")),
        plot: Some(dir.path().join("run.png")),
        verify: false,
        allow_gaps: false,
        settle_time: 5.0,
        serve: None,
        speed: 1.0,
    };
    run(&args).unwrap();
    let states = std::fs::read_to_string(dir.path().join("csv/states.csv")).unwrap();
    assert_eq!(states.lines().count(), 41);
    let png = std::fs::read(dir.path().join("run.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}
