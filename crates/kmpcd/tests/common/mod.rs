//! What the `kmpcd --check` tests share.
use std::path::Path;
use std::process::Command;

/// `kmpcd --check --config CONFIG`: the exit status and stderr.
pub fn check_config(config: &Path) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_kmpcd"))
        .args(["--check", "--config"])
        .arg(config)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Writes `text` as `dir/kmpcd.toml` and runs [`check_config`] on it.
pub fn check_text(dir: &Path, text: &str) -> (Option<i32>, String) {
    let config = dir.join("kmpcd.toml");
    std::fs::write(&config, text).unwrap();
    check_config(&config)
}
