//! The `kmpc` binary on the inputs a newcomer tried: each case's exact message and exit code
//! (a metric with nothing to measure, path files, built-in model names, an unstable model,
//! nested config errors, a plant with no daemon, replay's durations).
use std::path::{Path, PathBuf};
use std::process::Command;

/// Runs `kmpc ARGS` in `dir`: exit code, stdout, stderr.
fn kmpc(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_kmpc"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run kmpc");
    (
        out.status.code().expect("exit code"),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

const SETTLE_WARNING: &str = "the settle time 5 s is at or past the last step (t = 4.95 s): the \
                              settled metrics are n/a (use a shorter settle time or a longer run)";

#[test]
fn a_run_that_ends_before_the_settle_time_shows_no_settled_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let (code, out, err) = kmpc(
        dir.path(),
        &["run", "--reference", "circle", "--duration", "5"],
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains(&format!("kmpc run: warning: {SETTLE_WARNING}")),
        "{err}"
    );
    assert!(
        out.contains("after t = 5 s:          max |x_e| n/a, max |y_e| n/a, position RMSE n/a\n"),
        "{out}"
    );
    assert!(!out.contains("0.0000 m"), "{out}");
    let (code, out, _) = kmpc(
        dir.path(),
        &["run", "--reference", "circle", "--duration", "5", "--json"],
    );
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let m = &v["metrics"];
    for k in [
        "max_abs_xe_settled",
        "max_abs_ye_settled",
        "rmse_position_settled",
        "max_position_error_settled",
    ] {
        assert!(m[k].is_null(), "{k}: {m}");
    }
    assert_eq!(m["settled_steps"], 0);
    assert!(m["rmse_position"].as_f64().unwrap() > 0.1, "{m}");
}

#[test]
fn replay_of_a_short_session_labels_its_durations_and_shows_no_settled_numbers() {
    let log = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/json-pose-log.mcap");
    let dir = tempfile::tempdir().unwrap();
    let (code, out, err) = kmpc(dir.path(), &["replay", log.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    // 40 states of a lock-step run: 1.95 s of robot time, in less wall-clock time
    let duration = out.lines().find(|l| l.starts_with("duration")).unwrap();
    assert!(
        duration.starts_with("duration   1.950 s of robot time, ")
            && duration.ends_with(" s of wall-clock time"),
        "{duration}"
    );
    assert!(
        err.contains(
            "the settle time 5 s is at or past the last step (t = 1.95 s): the settled metrics \
             are n/a (use a shorter settle time or a longer run)"
        ),
        "{err}"
    );
    assert!(
        out.contains("(settled after 5 s: n/a / n/a / n/a)"),
        "{out}"
    );
    let (code, out, _) = kmpc(dir.path(), &["replay", log.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!((v["robot_time_duration_s"].as_f64().unwrap() - 1.95).abs() < 1e-9);
    assert!(v["wall_clock_duration_s"].as_f64().unwrap() > 0.0);
    assert!(v["metrics"]["rmse_position_settled"].is_null(), "{v}");
    assert!(v.get("duration").is_none(), "no unlabelled duration: {v}");
}

#[test]
fn a_path_csv_is_read_by_its_header_names() {
    let dir = tempfile::tempdir().unwrap();
    // X, Y and t in another order than t,X,Y: a straight line along X at 0.5 m/s
    write(dir.path(), "xyt.csv", "X,Y,t\n0,1,0\n1,1,2\n2,1,4\n");
    let (code, _, err) = kmpc(
        dir.path(),
        &[
            "simulate",
            "--reference",
            "csv:xyt.csv",
            "--duration",
            "4",
            "--out",
            "sim.csv",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let sim = std::fs::read_to_string(dir.path().join("sim.csv")).unwrap();
    let header: Vec<&str> = sim.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let last: Vec<f64> = sim
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|f| f.parse().unwrap())
        .collect();
    assert!((last[col("X_r")] - 2.0).abs() < 1e-9, "{sim}");
    assert!((last[col("Y_r")] - 1.0).abs() < 1e-9, "{sim}");
}

#[test]
fn a_bad_row_of_a_path_csv_is_reported_on_its_line() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "bad.csv", "t,X,Y\n0,0,0\n1,1,0\n1,2,0\n");
    let (code, _, err) = kmpc(
        dir.path(),
        &["run", "--reference", "csv:bad.csv", "--duration", "2"],
    );
    assert_eq!(code, 1);
    assert_eq!(
        err,
        "error: reference CSV `bad.csv`: reference points, line 4: time 1 does not increase (previous 1)\n"
    );
}

#[test]
fn the_help_states_the_interpolation_of_a_path_csv() {
    let dir = tempfile::tempdir().unwrap();
    for cmd in ["run", "simulate"] {
        let (code, out, _) = kmpc(dir.path(), &[cmd, "--help"]);
        assert_eq!(code, 0);
        let flat = out.split_whitespace().collect::<Vec<_>>().join(" ");
        assert!(
            flat.contains("header names the columns t, X, Y (any order")
                && flat.contains("centripetal Catmull–Rom curve timed by a monotone cubic"),
            "{cmd}: {out}"
        );
    }
}

#[test]
fn a_reference_faster_than_the_input_box_is_warned_about_before_the_run() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "fast.csv", "t,X,Y\n0,0,0\n1,100,0\n");
    let (code, _, err) = kmpc(
        dir.path(),
        &[
            "run",
            "--reference",
            "csv:fast.csv",
            "--duration",
            "3",
            "--settle-time",
            "1",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        err.lines().next().unwrap(),
        "kmpc run: warning: the reference asks for more speed than v_max = 1.5 m/s from t = \
         0.00 s, up to 100.000 m/s at t = 0.00 s: the speed is clamped and the robot falls behind"
    );
}

#[test]
fn every_command_that_reads_a_model_takes_the_built_in_names() {
    let dir = tempfile::tempdir().unwrap();
    let (code, out, err) = kmpc(dir.path(), &["model", "show", "default"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.starts_with("model            default\nkind             edmd\n"),
        "{out}"
    );
    let (code, out, err) = kmpc(
        dir.path(),
        &[
            "eso",
            "certify",
            "--model",
            "paper-linear",
            "--omega",
            "0.5",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("paper-linear"), "{out}");
    // eval reads the model, then the data set that is not there
    let (code, _, err) = kmpc(
        dir.path(),
        &["model", "eval", "--model", "default", "--data", "nodata"],
    );
    assert_eq!(code, 1);
    assert!(!err.contains("model file"), "{err}");
    assert!(err.contains("nodata"), "{err}");
    let (code, _, err) = kmpc(dir.path(), &["model", "show", "nonesuch"]);
    assert_eq!(code, 1);
    assert_eq!(
        err,
        "error: `nonesuch` is neither a built-in model (default, paper-linear, deep-koopman, \
         analytic, realistic) nor a model file\n"
    );
}

#[test]
fn a_model_with_an_unstable_prediction_is_warned_about_at_load() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = koopman::analytic::kinematic_bilinear(2, 0.05, &sim::BicycleParams::nominal());
    m.a[(0, 0)] = 1e6;
    let path = dir.path().join("unstable.safetensors");
    std::fs::write(&path, koopman::format::to_bytes(&m)).unwrap();
    let warning = "warning: model `unstable.safetensors`: its prediction is unstable over the \
                   horizon: ρ(A) = 1000000.000000, ρ(A)^25 = 1.000e150 > 10 (expect failed \
                   solves and fallbacks; refit or check the file)\n";
    let (code, _, err) = kmpc(dir.path(), &["model", "show", "unstable.safetensors"]);
    assert_eq!((code, err.as_str()), (0, warning));
    let (code, _, err) = kmpc(
        dir.path(),
        &[
            "run",
            "--reference",
            "circle",
            "--duration",
            "1",
            "--settle-time",
            "0",
            "--model",
            "unstable.safetensors",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(err.starts_with(warning), "{err}");
}

#[test]
fn a_nested_config_error_names_the_field_once() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "kmpcd.toml",
        "[controller.limits]\nv_max = -1\n",
    );
    // kmpc plant reads kmpcd.toml as kmpcd does
    let (code, _, err) = kmpc(dir.path(), &["plant", "--config", "kmpcd.toml"]);
    assert_eq!(code, 1);
    assert_eq!(
        err,
        "error: invalid configuration `kmpcd.toml`: invalid `controller.limits.v_max` = -1: \
         allowed (0, 10]\n"
    );
    write(dir.path(), "overlay.toml", "[limits]\nv_max = -1\n");
    let (code, _, err) = kmpc(
        dir.path(),
        &["run", "--reference", "circle", "--config", "overlay.toml"],
    );
    assert_eq!(code, 1);
    assert_eq!(
        err.lines().last().unwrap(),
        "error: controller configuration `overlay.toml`: invalid `limits.v_max` = -1: allowed (0, 10]"
    );
}

#[test]
fn a_plant_without_a_daemon_says_what_it_waits_for() {
    let dir = tempfile::tempdir().unwrap();
    let prefix = format!("kcli{}_", std::process::id());
    let root = dir.path().join("iceoryx2");
    write(
        dir.path(),
        "kmpcd.toml",
        &format!(
            "[bus]\nrobot = \"lonely\"\niceoryx_prefix = \"{prefix}\"\nroot_path = \"{}\"\n\
             [plant]\nwait_for_daemon = 0.2\ncommand_timeout = 0.2\n",
            root.display()
        ),
    );
    let (code, _, err) = kmpc(dir.path(), &["plant", "--config", "kmpcd.toml"]);
    // the shared memory of this test's own prefix
    for e in std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
    {
        if e.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_file(e.path());
        }
    }
    assert_eq!(code, 1);
    assert_eq!(
        err,
        "kmpc plant: waiting for kmpcd on kmpc/lonely/state (its commands come on \
         kmpc/lonely/command; up to 0.2 s, plant.wait_for_daemon) …\n\
         kmpc plant: no kmpcd after 0.2 s; starting anyway\n\
         error: no command answered state 0 within 0.2 s (is kmpcd running on the same bus?)\n"
    );
}

/// `kmpc run --plot` draws the same figure as `replay --plot`: the track, the error (linear
/// and log), the commands v and δ, and the solves: four rows, 1240 px wide, taller than the
/// 2×2 grid of 880 px it replaced.
#[test]
fn a_run_plot_has_the_command_panels_of_the_replay_figure() {
    let dir = tempfile::tempdir().unwrap();
    let (code, _, err) = kmpc(
        dir.path(),
        &[
            "run",
            "--reference",
            "circle",
            "--duration",
            "2",
            "--plot",
            "run.png",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let png = std::fs::read(dir.path().join("run.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let width = u32::from_be_bytes(png[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(png[20..24].try_into().unwrap());
    assert_eq!(width, 1240);
    assert!(height > 1300, "height {height}: not the four-row figure");
}

/// `kmpc bench --export-qps`: every solve of periodic MPC on the 20-s circle as a plain QP
/// (`min ½wᵀPw + qᵀw s.t. Aw ≤ b`), with Clarabel's solution, which satisfies it, and the
/// controller's own solve beside it (the unconstrained minimizer where it is feasible).
#[test]
fn bench_exports_the_controllers_qps_for_another_solver() {
    let dir = tempfile::tempdir().unwrap();
    let (code, _, err) = kmpc(
        dir.path(),
        &["bench", "--export-qps", "qps.json", "--repeats", "1"],
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("kmpc bench: 400 QPs written to qps.json"),
        "{err}"
    );
    let text = std::fs::read_to_string(dir.path().join("qps.json")).unwrap();
    let export: serde_json::Value = serde_json::from_str(&text).unwrap();
    let qps = export["qps"].as_array().unwrap();
    assert_eq!(qps.len(), 400);
    let mut unconstrained = 0;
    for qp in qps {
        let vec = |key: &str| -> Vec<f64> {
            qp[key]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        };
        let (w, b) = (vec("solution"), vec("b"));
        assert_eq!(w.len(), 50);
        let a = qp["a"].as_array().unwrap();
        assert_eq!((a.len(), b.len()), (100, 100));
        for (row, bound) in a.iter().zip(&b) {
            let aw: f64 = row
                .as_array()
                .unwrap()
                .iter()
                .zip(&w)
                .map(|(x, y)| x.as_f64().unwrap() * y)
                .sum();
            assert!(aw <= bound + 1e-6, "k = {}: {aw} > {bound}", qp["k"]);
        }
        assert_eq!(qp["status"], "solved");
        unconstrained += usize::from(qp["unconstrained"].as_bool().unwrap());
        // the controller's solution is feasible and no worse than Clarabel's, which is
        // only as close to the optimum as its tolerance (1e-4 on the gaps)
        let (ours, clarabel) = (
            qp["ours_objective"].as_f64().unwrap(),
            qp["objective"].as_f64().unwrap(),
        );
        let tolerance = export["clarabel_tolerance"].as_f64().unwrap();
        assert!(
            ours <= clarabel + tolerance * (1.0 + clarabel.abs()),
            "k = {}: ours {ours} > Clarabel's {clarabel}",
            qp["k"]
        );
        assert!(
            qp["ours_max_violation"].as_f64().unwrap() <= 1e-9,
            "k = {}",
            qp["k"]
        );
    }
    assert!(unconstrained > 300, "{unconstrained} of 400 unconstrained");
}

/// `kmpc bench --json`: the solve with and without the unconstrained minimizer first, and the
/// steps between triggers, each with its count (wall-clock figures: their values are not
/// asserted).
#[test]
fn bench_reports_the_solve_both_ways_and_the_steps_between_triggers() {
    let dir = tempfile::tempdir().unwrap();
    let (code, out, err) = kmpc(dir.path(), &["bench", "--json", "--repeats", "1"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["solve_n25_l13"]["solves"], 400);
    assert_eq!(v["solve_n25_l13_clarabel_only"]["solves"], 400);
    // Clarabel iterates at every solve; the default skips it where nothing binds
    let iterations = |key: &str| v[key]["mean_iterations"].as_f64().unwrap();
    assert!(iterations("solve_n25_l13_clarabel_only") > 3.0);
    assert!(iterations("solve_n25_l13") < iterations("solve_n25_l13_clarabel_only"));
    let between = &v["step_between_triggers"];
    assert!(between["steps"].as_u64().unwrap() > 300, "{between}");
    assert!(between["median_s"].as_f64().unwrap() > 0.0);
}
