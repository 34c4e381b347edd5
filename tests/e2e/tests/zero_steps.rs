//! A log with no control step: kmpcd started, no robot ever published a state, SIGINT. The
//! replay shows every tracking and solver metric as not measured (null / n/a) with a warning,
//! never a made-up 0, and `--verify` reproduces what the daemon did (its stop on shutdown).
use e2e::{Sandbox, bin};
use std::process::Command;
use std::time::Duration;

#[test]
fn a_log_without_a_step_replays_with_no_number_it_did_not_measure() {
    let mut sb = Sandbox::new("zerostep");
    let log = sb.path("run.mcap");
    let config = sb.write_config(
        "kmpcd.toml",
        &format!("[logging]\npath = \"{}\"\n", log.display()),
    );
    let daemon = sb.start_daemon(&config);
    std::thread::sleep(Duration::from_millis(500));
    sb.signal(&daemon, "INT");
    assert_eq!(sb.wait(&daemon, Duration::from_secs(30)), Some(0));

    let out = Command::new(bin("kmpc"))
        .arg("replay")
        .arg(&log)
        .arg("--json")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(
        stderr.contains("no control step was recorded: every tracking and solver metric is n/a"),
        "{stderr}"
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let m = &summary["metrics"];
    assert_eq!(m["steps"], 0);
    assert_eq!(m["solves"], 0);
    for key in [
        "last_time",
        "max_abs_xe",
        "max_abs_ye",
        "rmse_position",
        "rmse_position_settled",
        "p50_solve_time",
        "p99_solve_time",
        "max_solve_time",
        "mean_horizon",
    ] {
        assert!(m[key].is_null(), "{key} = {}", m[key]);
    }
    assert!(summary["robot_time_duration_s"].is_null(), "{summary}");
    assert_eq!(
        summary["commands"]["stop"], 1,
        "the stop on shutdown: {summary}"
    );

    let out = Command::new(bin("kmpc"))
        .arg("replay")
        .arg(&log)
        .arg("--verify")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.contains("tracking   0 steps: max |x_e| n/a, max |y_e| n/a, RMSE n/a"),
        "{stdout}"
    );
    assert!(
        stdout
            .contains("verify     PASSED: 1 commands and 0 steps re-run (0 resets), 0 mismatches"),
        "{stdout}"
    );
}
