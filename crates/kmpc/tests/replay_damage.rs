//! `kmpc replay` of a damaged log, through the binary: a cut log and one with a damaged chunk
//! are read with a warning (exit 0); `--verify` of the damaged one says so and exits 1 unless
//! `--allow-gaps` is given. The log is the fault fixture (tests/fixtures), damaged in a copy.
use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture() -> Vec<u8> {
    std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/faults-2026-12-25.mcap"),
    )
    .unwrap()
}

fn replay(args: &[&str], log: &Path) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_kmpc"))
        .arg("replay")
        .arg(log)
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The fixture with the middle of its chunk `n` of `of` changed, and where that chunk is.
fn damaged(dir: &Path) -> (PathBuf, u64) {
    let mut bytes = fixture();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let chunks = &summary.chunk_indexes;
    assert!(chunks.len() >= 3, "{} chunks", chunks.len());
    let c = &chunks[chunks.len() / 2];
    let mid = (c.chunk_start_offset + c.chunk_length / 2) as usize;
    for b in &mut bytes[mid..mid + 10] {
        *b ^= 0xff;
    }
    let path = dir.join("damaged.mcap");
    std::fs::write(&path, bytes).unwrap();
    (path, c.chunk_start_offset)
}

#[test]
fn a_damaged_chunk_is_a_gap_and_verify_fails_on_it_unless_gaps_are_allowed() {
    let dir = tempfile::tempdir().unwrap();
    let (path, at) = damaged(dir.path());
    let (code, stdout, stderr) = replay(&[], &path);
    assert_eq!(code, Some(0), "{stderr}");
    let warning = format!(
        "warning: {}: damaged bytes skipped: bytes {at} to ",
        path.display()
    );
    assert!(stderr.contains(&warning), "{stderr}");
    assert!(
        stderr.contains(&format!("a damaged chunk at byte {at} (its ")),
        "{stderr}"
    );
    assert!(
        stderr.contains("messages lost between robot times"),
        "{stderr}"
    );
    assert!(stdout.contains("commands"), "{stdout}");

    let (code, stdout, stderr) = replay(&["--verify"], &path);
    assert_eq!(code, Some(1), "{stdout}\n{stderr}");
    assert!(stdout.contains("verify     PASSED"), "{stdout}");
    assert!(
        stderr.contains("error: verification incomplete: the log has 1 gaps that lost messages"),
        "{stderr}"
    );
    assert!(
        stderr.contains("pass --allow-gaps to accept it"),
        "{stderr}"
    );

    let (code, stdout, stderr) = replay(&["--verify", "--allow-gaps"], &path);
    assert_eq!(code, Some(0), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("the rest of the log is not verified"),
        "{stdout}"
    );

    let (code, _, stderr) = replay(&["--allow-gaps"], &path);
    assert_eq!(code, Some(2), "--allow-gaps needs --verify: {stderr}");
}

#[test]
fn a_cut_log_reads_with_a_warning_and_verifies_what_is_there() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = fixture();
    let path = dir.path().join("cut.mcap");
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let (code, stdout, stderr) = replay(&["--verify"], &path);
    assert_eq!(code, Some(0), "{stdout}\n{stderr}");
    assert!(
        stderr.contains(&format!(
            "warning: {}: the log is truncated (the file ends inside the record at byte",
            path.display()
        )),
        "{stderr}"
    );
    assert!(stdout.contains("verify     PASSED"), "{stdout}");
}
