//! `[logging] path` naming a directory, or a path under a file, is refused by `kmpcd --check`
//! (and by the daemon, `LogWriter::start`): exit status 1, the field named, nothing moved.
mod common;

use std::path::Path;

/// `kmpcd --check` on a configuration whose `[logging] path` is `log` (relative to `dir`):
/// the exit status and stderr.
fn check(dir: &Path, log: &str) -> (Option<i32>, String) {
    common::check_text(dir, &format!("[logging]\npath = \"{log}\"\n"))
}

#[test]
fn a_directory_as_the_log_path_is_refused_by_check() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("d")).unwrap();
    let (code, stderr) = check(dir.path(), "d");
    let d = dir.path().join("d");
    assert_eq!(code, Some(1), "{stderr}");
    assert_eq!(
        stderr,
        format!(
            "kmpcd: error: invalid `logging.path` = `{}`: a directory; allowed a file's name, \
             such as `{}`\n",
            d.display(),
            d.join("run.mcap").display()
        )
    );
    assert!(
        d.is_dir() && !dir.path().join("d.1").exists(),
        "nothing moved"
    );
}

#[test]
fn a_log_path_under_a_file_is_refused_by_check() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("afile"), b"x").unwrap();
    let (code, stderr) = check(dir.path(), "afile/run.mcap");
    assert_eq!(code, Some(1), "{stderr}");
    assert_eq!(
        stderr,
        format!(
            "kmpcd: error: invalid `logging.path` = `{}`: its parent `{}` is a file, not a \
             directory\n",
            dir.path().join("afile/run.mcap").display(),
            dir.path().join("afile").display()
        )
    );
}

#[test]
fn a_file_name_in_a_directory_still_to_be_made_is_valid() {
    let dir = tempfile::tempdir().unwrap();
    let (code, stderr) = check(dir.path(), "logs/run.mcap");
    assert_eq!(code, Some(0), "{stderr}");
    assert!(!dir.path().join("logs").exists(), "--check creates nothing");
}
