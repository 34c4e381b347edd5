//! The robot stops when its controller is gone (docs/bus.md, "When the controller is gone"):
//! kmpcd SIGKILLed mid-run and never restarted, and both robot-side programs of the project —
//! `kmpc plant` and `crates/bus/examples/robot.rs` — stop (`v = 0`, the steering held) after
//! `safety.command_timeout` and say so.
use e2e::{Sandbox, bin_dir};
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

const REAL_TIME: &str = "[reference.path]\nkind = \"circle\"\n[plant]\nmode = \"real-time\"\n";

#[test]
fn the_plant_stops_after_the_command_timeout_when_kmpcd_is_killed() {
    let mut sb = Sandbox::new("gone");
    let config = sb.write_config("kmpcd.toml", &format!("{REAL_TIME}duration = 8\n"));
    let trace = sb.path("trace.csv");
    let daemon = sb.start_daemon(&config);
    let mut plant = sb.start_plant(&config, &["--trace", trace.to_str().unwrap()]);
    // the robot drives under the daemon's commands for a while
    std::thread::sleep(Duration::from_secs(2));
    sb.kill(&daemon);
    let killed = Instant::now();
    let line = plant.wait_for_line("stopping (v = 0", Duration::from_secs(10));
    // the measurement of docs/benchmarks.md (a figure, not an assertion: wall-clock time)
    eprintln!(
        "measured: the plant stopped {:.3} s after SIGKILL (command_timeout 0.65 s + one period 0.05 s = 0.70 s): {line}",
        killed.elapsed().as_secs_f64()
    );
    assert!(
        line.starts_with("kmpc plant: no command for ")
            && line.contains(" s (safety.command_timeout = 0.65 s): stopping (v = 0, δ held at ")
            && line.ends_with(" rad) until a controller answers again"),
        "{line}"
    );
    assert_eq!(sb.wait(&plant, Duration::from_secs(30)), Some(0));
    // every command applied after the stop is the stop: v = 0, the steering of the last command
    let text = std::fs::read_to_string(&trace).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let first_stop = rows
        .iter()
        .position(|r| r[4] == "2")
        .expect("a stop in the trace");
    let before = &rows[first_stop - 1];
    assert_eq!(before[4], "0", "the daemon's last command: {before:?}");
    for r in &rows[first_stop..] {
        assert_eq!((r[4], r[5]), ("2", "0e0"), "{r:?}");
        assert_eq!(r[6], before[6], "δ held: {r:?}");
    }
    assert!(
        rows.len() - first_stop > 20,
        "stopped for the rest of the run"
    );
}

/// `crates/bus/examples/robot.rs`, built once (`cargo build --profile test --example robot`).
fn robot_example() -> PathBuf {
    let dir = bin_dir();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .args([
            "build",
            "--profile",
            "test",
            "-p",
            "kmpc_bus",
            "--example",
            "robot",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .expect("cargo build --example robot");
    assert!(status.success());
    dir.join("examples/robot")
}

#[test]
fn the_example_robot_follows_kmpcd_and_stops_when_it_is_killed() {
    let robot = robot_example();
    let mut sb = Sandbox::new("robotex");
    let config = sb.write_config("kmpcd.toml", REAL_TIME);
    let daemon = sb.start_daemon(&config);
    let root = sb.path("iceoryx2");
    let child = Command::new(&robot)
        .args(["e2e", "5", &sb.prefix, root.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("start the example robot");
    std::thread::sleep(Duration::from_secs(2));
    sb.kill(&daemon);
    let out = child.wait_with_output().expect("the example robot");
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}");
    assert!(out.status.success(), "{stdout}");
    let stop = stdout
        .lines()
        .find(|l| l.starts_with("no command for "))
        .unwrap_or_else(|| panic!("no stop: {stdout}"));
    assert!(
        stop.contains(" s (command timeout 0.65 s): stopping (v = 0, δ held at "),
        "{stop}"
    );
    let summary = stdout.lines().last().unwrap();
    assert!(
        summary.starts_with("101 states sent, ")
            && summary.contains(", 1 stops for no command; final pose ")
            && summary.ends_with(", v = 0 m/s"),
        "{summary}"
    );
    // it drove under the daemon's commands before
    let answered: u64 = summary
        .split(", ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert!(answered > 5, "{summary}");
}
