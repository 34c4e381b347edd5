//! `kmpc-ros2`'s command line without a DDS peer: help, `--check` of good and bad
//! configurations, and bad arguments. Each bad input gets an error that names what is wrong,
//! and a non-zero exit, never a panic.
use std::path::PathBuf;
use std::process::{Command, Output};

fn bridge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kmpc-ros2"))
        .args(args)
        .output()
        .expect("kmpc-ros2 runs")
}

/// A configuration file with `text`, in this test target's scratch directory.
fn config(name: &str, text: &str) -> PathBuf {
    let path =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("kmpc-ros2-cli-{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

const BUS: &str = "[bus]\nrobot = \"cli\"\niceoryx_prefix = \"kmpcros2cli_\"\n";

#[test]
fn help_names_the_topics_and_the_command_kinds() {
    let out = bridge(&["--help"]);
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    for word in [
        "odom_topic",
        "ackermann",
        "twist-stamped",
        "--check",
        "nav_msgs/msg/Path",
    ] {
        assert!(help.contains(word), "{word} missing from --help:\n{help}");
    }
}

#[test]
fn a_good_configuration_checks_valid() {
    let path = config(
        "good",
        &format!(
            "{BUS}[ros2]\ndomain_id = 3\ncommand = \"ackermann\"\ncommand_topic = \"/drive\"\n"
        ),
    );
    let out = bridge(&["--config", path.to_str().unwrap(), "--check"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(String::from_utf8_lossy(&out.stdout).contains("is valid"));
}

#[test]
fn bad_configurations_name_the_field() {
    for (name, table, field) in [
        (
            "unknown",
            "[ros2]\nodom_topics = \"/odom\"\n",
            "odom_topics",
        ),
        (
            "topic",
            "[ros2]\nodom_topic = \"odom\"\n",
            "ros2.odom_topic",
        ),
        ("kind", "[ros2]\ncommand = \"joystick\"\n", "joystick"),
        ("wheelbase", "[ros2]\nwheelbase = -1.0\n", "ros2.wheelbase"),
    ] {
        let path = config(name, &format!("{BUS}{table}"));
        let out = bridge(&["--config", path.to_str().unwrap(), "--check"]);
        let err = stderr(&out);
        assert!(!out.status.success(), "{name}: accepted");
        assert!(err.contains(field), "{name}: {field} not named in {err}");
        assert!(!err.contains("panicked"), "{name}: {err}");
    }
}

#[test]
fn bad_arguments_are_errors_that_say_so() {
    let out = bridge(&[]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("--config FILE is required"),
        "{}",
        stderr(&out)
    );
    let out = bridge(&["--frobnicate"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("--frobnicate"), "{}", stderr(&out));
    let out = bridge(&["--config", "/nonexistent/kmpcd.toml", "--check"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("/nonexistent/kmpcd.toml"),
        "{}",
        stderr(&out)
    );
}
