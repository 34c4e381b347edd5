//! kmpcd and kmpc plant as real processes on an iceoryx2 bus of their own.
use e2e::{Proc, Sandbox, kmpc, replay_json, shm_files};
use kmpc_bus::messages::{CommandMode, RobotState};
use kmpc_bus::{Bus, Command, Receiver};
use serde_json::Value;
use std::time::{Duration, Instant};

/// Lock-step runs must not see watchdog faults because a shared CI machine stalls a step: the
/// timeouts here are generous (the safety rules have their own tests below). The solver's
/// time limit is lifted for the same reason: a solve cut short by the wall clock (`max-time`)
/// is the one outcome that a re-run cannot reproduce.
const CIRCLE: &str = "\
[controller.solver]
time_limit = 60.0
[safety]
hold_after_periods = 200.0
stop_after = 20.0
[plant]
mode = \"lock-step\"
duration = 20.0
";

/// The same controller for `kmpc run` (an overlay on its `mpc` preset).
const RUN_OVERLAY: &str = "[solver]\ntime_limit = 60.0\n";

fn run_config_time_limit(out: &str) -> f64 {
    let v: Value = serde_json::from_str(out).unwrap();
    v["config"]["solver"]["time_limit"].as_f64().unwrap()
}

fn next_command(
    rx: &Receiver<Command>,
    timeout: Duration,
    want: impl Fn(&Command) -> bool,
) -> Option<(Command, Instant)> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        while let Some(c) = rx.receive().expect("receive") {
            if want(&c) {
                return Some((c, Instant::now()));
            }
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    None
}

fn lock_step_run(
    sb: &mut Sandbox,
    config: &std::path::Path,
    log: &str,
    signal: &str,
) -> std::path::PathBuf {
    let log_path = sb.path(log);
    let text = std::fs::read_to_string(config).unwrap();
    let with_log = sb.write_config(
        &format!("{log}.toml"),
        &format!(
            "{}[logging]\npath = \"{}\"\n",
            &text[sb.bus_toml().len()..],
            log_path.display()
        ),
    );
    let daemon = sb.start_daemon(&with_log);
    let plant = sb.start_plant(&with_log, &["--json"]);
    assert_eq!(
        sb.wait(&plant, Duration::from_secs(300)),
        Some(0),
        "kmpc plant failed"
    );
    sb.signal(&daemon, signal);
    assert_eq!(
        sb.wait(&daemon, Duration::from_secs(30)),
        Some(0),
        "kmpcd did not exit cleanly on SIG{signal}"
    );
    log_path
}

/// The fields of the metrics that do not depend on timing.
fn tracking(metrics: &Value) -> Vec<(String, Value)> {
    [
        "steps",
        "max_abs_xe",
        "max_abs_ye",
        "max_abs_xe_settled",
        "max_abs_ye_settled",
        "rmse_position",
        "rmse_position_settled",
        "max_position_error_settled",
        "solves",
        "solve_attempts",
        "fallbacks",
        "mean_horizon",
    ]
    .iter()
    .map(|k| (k.to_string(), metrics[k].clone()))
    .collect()
}

/// Everything a run logged that does not depend on the wall clock: states, commands,
/// reference points, controller steps (solve times zeroed) and incidents.
fn contents(log: &std::path::Path) -> Value {
    let c = kmpcd::log::read(log).expect("read log");
    assert!(c.truncated.is_none(), "{:?}", c.truncated);
    let steps: Vec<Value> = c
        .steps
        .iter()
        .map(|(_, s)| {
            let r = s.report.without_timing();
            serde_json::json!([s.stamp_ns, s.sequence, s.state_sequence, r])
        })
        .collect();
    serde_json::json!({
        "states": c.states.iter().map(|(_, s)| kmpcd::log::record::state_json(&s.msg, s.accepted)).collect::<Vec<_>>(),
        // the session is the daemon instance's id: another run, another session
        "commands": c.commands.iter().map(|(_, m)| kmpcd::log::record::command_json(&kmpc_bus::Command { session: 0, ..*m })).collect::<Vec<_>>(),
        "references": c.references.iter().map(|(_, r)| kmpcd::log::record::reference_json(r)).collect::<Vec<_>>(),
        "steps": steps,
        "incidents": c.incidents.iter().map(|(_, i)| kmpcd::log::record::incident_json(i)).collect::<Vec<_>>(),
    })
}

#[test]
fn lock_step_circle_reproduces_kmpc_run_verifies_and_repeats() {
    let mut sb = Sandbox::new("circle");
    let config = sb.write_config("kmpcd.toml", CIRCLE);
    let first = lock_step_run(&mut sb, &config, "first.mcap", "TERM");

    // the same closed loop in one process
    let overlay = sb.path("run-overlay.toml");
    std::fs::write(&overlay, RUN_OVERLAY).unwrap();
    let (code, out, err) = kmpc(&[
        "run",
        "--reference",
        "circle",
        "--controller",
        "mpc",
        "--model",
        "default",
        "--duration",
        "20",
        "--config",
        overlay.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "kmpc run: {err}");
    assert_eq!(run_config_time_limit(&out), 60.0, "the overlay applied");
    let run: Value = serde_json::from_str(&out).unwrap();
    let (summary, code, err) = replay_json(&first, &["--verify"]);
    assert_eq!(code, 0, "replay --verify failed: {err}\n{summary}");
    assert_eq!(
        tracking(&summary["metrics"]),
        tracking(&run["metrics"]),
        "bus run vs kmpc run"
    );
    assert_eq!(summary["metrics"]["steps"], 400);
    let v = &summary["verification"];
    assert_eq!(v["passed"], true, "{v}");
    // every command is checked through the daemon's core: 400 control commands and the stop
    // at the shutdown
    assert_eq!(v["commands_checked"], 401);
    assert_eq!(v["steps_checked"], 400);
    assert_eq!(v["mismatches"], 0);
    assert!(
        summary["faults"].as_object().unwrap().is_empty(),
        "{summary}"
    );
    assert_eq!(summary["truncated"], Value::Null);
    assert_eq!(summary["dropped"], 0);
    for topic in [
        "/state",
        "/command",
        "/reference",
        "/controller/step",
        "/pose",
        "/reference/pose",
    ] {
        assert!(
            summary["messages"][topic].as_u64().unwrap() >= 400,
            "{topic}: {summary}"
        );
    }
    // a plan per solve, the reference path once
    let solves = summary["metrics"]["solves"].as_u64();
    assert!(
        summary["messages"]["/plan"].as_u64() >= Some(1),
        "{summary}"
    );
    assert!(summary["messages"]["/plan"].as_u64() <= solves.or(Some(400)));
    assert_eq!(summary["messages"]["/reference/path"], 1);

    // a second run logs the same contents
    let second = lock_step_run(&mut sb, &config, "second.mcap", "INT");
    assert_eq!(contents(&first), contents(&second));
}

#[test]
fn non_finite_out_of_order_and_stale_states_are_rejected() {
    let mut sb = Sandbox::new("faults");
    let log = sb.path("faults.mcap");
    let config = sb.write_config(
        "kmpcd.toml",
        &format!("[logging]\npath = \"{}\"\n", log.display()),
    );
    let daemon = sb.start_daemon(&config);
    // this test is the plant
    let bus = Bus::new(&sb.bus_config(), &sb.bus_config().plant_node_name()).unwrap();
    let states = bus.state_sender().unwrap();
    let commands = bus.command_receiver().unwrap();
    let state = |k: u64| RobotState {
        stamp_ns: k * 50_000_000,
        sequence: k,
        time: k as f64 * 0.05,
        ..RobotState::default()
    };
    let wait = Duration::from_secs(30);

    states.send(state(0)).unwrap();
    let (c0, _) =
        next_command(&commands, wait, |c| c.state_sequence == 0).expect("answer to state 0");
    assert_eq!(CommandMode::from_u64(c0.mode), CommandMode::Control);

    states
        .send(RobotState {
            x: f64::NAN,
            ..state(1)
        })
        .unwrap();
    let (c, _) =
        next_command(&commands, wait, |c| c.state_sequence == 1).expect("answer to the NaN state");
    assert_eq!(CommandMode::from_u64(c.mode), CommandMode::Hold);
    assert_eq!((c.v, c.delta), (c0.v, c0.delta), "the last safe command");

    states.send(state(2)).unwrap();
    let (c2, _) =
        next_command(&commands, wait, |c| c.state_sequence == 2).expect("answer to state 2");
    assert_eq!(CommandMode::from_u64(c2.mode), CommandMode::Control);
    states.send(state(1)).unwrap(); // older than 2
    let (c, _) =
        next_command(&commands, wait, |c| c.state_sequence == 1).expect("answer to the old state");
    assert_eq!(CommandMode::from_u64(c.mode), CommandMode::Hold);

    // silence: a hold after 3 periods, a stop after 0.5 s
    let silent = Instant::now();
    let (hold, t_hold) =
        next_command(&commands, wait, |c| c.mode == CommandMode::Hold as u64).expect("stale hold");
    assert_eq!((hold.v, hold.delta), (c2.v, c2.delta));
    let (stop, t_stop) =
        next_command(&commands, wait, |c| c.mode == CommandMode::Stop as u64).expect("stale stop");
    assert_eq!(stop.v, 0.0);
    assert!(
        t_hold - silent >= Duration::from_millis(140),
        "hold after {:?}",
        t_hold - silent
    );
    assert!(
        t_stop - silent >= Duration::from_millis(480),
        "stop after {:?}",
        t_stop - silent
    );
    assert!(stop.v.is_finite() && stop.delta.abs() <= 0.6);

    drop((states, commands, bus));
    sb.signal(&daemon, "INT");
    assert_eq!(sb.wait(&daemon, wait), Some(0));
    let (summary, code, err) = replay_json(&log, &[]);
    assert_eq!(code, 0, "{err}");
    let faults = &summary["faults"];
    for kind in [
        "non-finite-state",
        "out-of-order-state",
        "stale-hold",
        "stale-stop",
    ] {
        assert_eq!(faults[kind], 1, "{kind}: {summary}");
    }
    let log = kmpcd::log::read(&log).unwrap();
    let rejected: Vec<u64> = log
        .states
        .iter()
        .filter(|(_, s)| !s.accepted)
        .map(|(_, s)| s.msg.sequence)
        .collect();
    assert_eq!(rejected, vec![1, 1]);
}

/// A real-time run of 120 s for the kill tests: kmpcd logging to `log`, a node observing its
/// commands, and the plant.
struct RealTimeRun {
    log: std::path::PathBuf,
    config: std::path::PathBuf,
    daemon: Proc,
    plant: Proc,
    _observer: Bus,
    commands: Receiver<Command>,
}

fn start_real_time(sb: &mut Sandbox, log: &str) -> RealTimeRun {
    let log = sb.path(log);
    let config = sb.write_config(
        "kmpcd.toml",
        &format!(
            "[logging]\npath = \"{}\"\n[plant]\nmode = \"real-time\"\nduration = 120.0\n",
            log.display()
        ),
    );
    let daemon = sb.start_daemon(&config);
    let observer = Bus::new(&sb.bus_config(), "e2e-observer").unwrap();
    let commands = observer.command_receiver().unwrap();
    let plant = sb.start_plant(&config, &[]);
    RealTimeRun {
        log,
        config,
        daemon,
        plant,
        _observer: observer,
        commands,
    }
}

#[test]
fn a_killed_plant_gets_a_stop_within_150_ms_and_may_come_back() {
    let mut sb = Sandbox::new("plantkill");
    let RealTimeRun {
        log,
        config,
        daemon,
        plant,
        _observer,
        commands,
    } = start_real_time(&mut sb, "plant-kill.mcap");
    let wait = Duration::from_secs(60);
    for _ in 0..20 {
        next_command(&commands, wait, |c| c.mode == CommandMode::Control as u64)
            .expect("control commands");
    }
    sb.kill(&plant);
    let killed = Instant::now();
    let (stop, seen) = next_command(&commands, Duration::from_secs(5), |c| {
        c.mode == CommandMode::Stop as u64
    })
    .expect("a stop after the plant died");
    let latency = seen - killed;
    eprintln!("stop seen {latency:?} after SIGKILL of the plant");
    assert!(
        latency < Duration::from_millis(150),
        "stop after {latency:?}"
    );
    assert_eq!(stop.v, 0.0);
    let _ = sb.wait(&plant, Duration::from_secs(5));

    // the daemon keeps running: a new plant is served
    let again = sb.start_plant(&config, &["--mode", "lock-step", "--duration", "1.0"]);
    assert_eq!(
        sb.wait(&again, wait),
        Some(0),
        "the second plant was not served"
    );
    sb.signal(&daemon, "INT");
    assert_eq!(sb.wait(&daemon, wait), Some(0));

    let (summary, code, err) = replay_json(&log, &[]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(summary["faults"]["plant-died"], 1, "{summary}");
    assert_eq!(summary["events"]["session-start"], 2, "{summary}");
    let log = kmpcd::log::read(&log).unwrap();
    let died = log
        .incidents
        .iter()
        .find(|(_, i)| i.kind.name() == "plant-died")
        .unwrap()
        .0;
    let stop = log
        .commands
        .iter()
        .find(|(t, c)| t.seq > died.seq && c.mode == CommandMode::Stop as u64);
    assert!(stop.is_some(), "the stop is in the log after the fault");
    assert!((stop.unwrap().0.log_ns - died.log_ns) < 150_000_000);
}

#[test]
fn a_killed_daemon_leaves_a_log_readable_to_its_last_second() {
    let mut sb = Sandbox::new("daemonkill");
    let RealTimeRun {
        log,
        daemon,
        plant,
        _observer,
        commands,
        ..
    } = start_real_time(&mut sb, "daemon-kill.mcap");
    let mut last = Command::default();
    for _ in 0..50 {
        last = next_command(&commands, Duration::from_secs(60), |c| {
            c.mode == CommandMode::Control as u64
        })
        .expect("control commands")
        .0;
    }
    sb.kill(&daemon);
    let _ = sb.wait(&daemon, Duration::from_secs(5));
    sb.kill(&plant);
    let _ = sb.wait(&plant, Duration::from_secs(5));

    let (summary, code, err) = replay_json(&log, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(summary["truncated"].is_string(), "{summary}");
    assert!(err.contains("truncated"), "a warning: {err}");
    let contents = kmpcd::log::read(&log).unwrap();
    let last_logged = contents
        .states
        .last()
        .map(|(_, s)| s.msg.stamp_ns)
        .unwrap_or(0);
    // at most the last second (the chunk period is 0.5 s) is lost
    assert!(
        last_logged + 1_000_000_000 >= last.stamp_ns,
        "last logged state at {last_logged} ns, last command seen for {} ns",
        last.stamp_ns
    );
    assert!(
        contents
            .attachments
            .contains_key(kmpcd::log::CONFIG_ATTACHMENT)
    );
}

#[test]
fn a_bad_configuration_is_refused_naming_the_field() {
    let sb = Sandbox::new("badcfg");
    let config = sb.write_config("kmpcd.toml", "[safety]\nstop_after = 0.01\n");
    let out = std::process::Command::new(e2e::bin("kmpcd"))
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("safety.stop_after"), "{err}");
    assert_eq!(shm_files(&sb.prefix), 0, "nothing left in /dev/shm");
}
