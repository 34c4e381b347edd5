//! Only the plant steers: a foreign process (tests/e2e/intruder.py, a Python program with the
//! `iceoryx2` package, as in issue 14's attack) on the state service is refused before the
//! daemon starts, between the daemon and the plant, and while the plant runs; the intrusion is
//! logged; the plant's run is unaffected.
use e2e::{Sandbox, kmpc, replay_json, repo_root, shm_files};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

/// The intruder process and its JSON lines.
struct Intruder {
    child: Child,
    lines: Receiver<Value>,
}

impl Intruder {
    fn start(sb: &Sandbox, extra: &[&str]) -> Self {
        let script = repo_root().join("tests/e2e/intruder.py");
        let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
        let mut child = Command::new(python)
            .arg(script)
            .args(["--prefix", &sb.prefix, "--root"])
            .arg(sb.path("iceoryx2"))
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start python3 tests/e2e/intruder.py");
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                eprintln!("[intruder] {line}");
                if let Ok(v) = serde_json::from_str::<Value>(&line) {
                    let _ = tx.send(v);
                }
            }
        });
        Self { child, lines: rx }
    }

    /// The next JSON line (panics after a minute, or when the intruder could not run: the
    /// `iceoryx2` Python package is missing, `pip install iceoryx2==0.10.0`).
    fn next(&mut self) -> Value {
        match self.lines.recv_timeout(Duration::from_secs(60)) {
            Ok(v) => v,
            Err(_) => panic!(
                "the intruder printed nothing (exit {:?}); is the Python package iceoryx2 \
                 installed? (pip install iceoryx2==0.10.0, scripts/test-all.sh does)",
                self.child.try_wait()
            ),
        }
    }

    fn finish(mut self) -> Value {
        let mut last = self.next();
        while last.get("attempts").is_none() {
            last = self.next();
        }
        let status = self.child.wait().unwrap();
        assert!(status.success(), "intruder exit {status:?}");
        last
    }
}

impl Drop for Intruder {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A real-time run of 4 s with a log; the intruder, when given, starts as soon as the plant
/// publishes and tries for 2 s (40 attempts, every 50 ms). Returns the replay summary, the
/// log's contents and the intruder's report.
fn real_time_run(name: &str, intruder: bool) -> (Value, kmpcd::log::LogContents, Option<Value>) {
    let mut sb = Sandbox::new(name);
    let log = sb.path("run.mcap");
    let config = sb.write_config(
        "kmpcd.toml",
        &format!(
            "[logging]\npath = \"{}\"\n[plant]\nmode = \"real-time\"\nduration = 4.0\n",
            log.display()
        ),
    );
    let daemon = sb.start_daemon(&config);
    let intruder = intruder.then(|| Intruder::start(&sb, &["--wait-for-publisher"]));
    let plant = sb.start_plant(&config, &[]);
    let report = intruder.map(|i| i.finish());
    assert_eq!(
        sb.wait(&plant, Duration::from_secs(120)),
        Some(0),
        "the plant failed"
    );
    sb.signal(&daemon, "INT");
    assert_eq!(sb.wait(&daemon, Duration::from_secs(30)), Some(0));
    let (summary, code, err) = replay_json(&log, &[]);
    assert_eq!(code, 0, "{err}");
    let contents = kmpcd::log::read(&log).unwrap();
    let prefix = sb.prefix.clone();
    drop(sb);
    assert_eq!(shm_files(&prefix), 0, "shared memory left behind");
    (summary, contents, report)
}

#[test]
fn an_intruder_beside_a_running_plant_is_refused_and_logged_and_the_run_is_unaffected() {
    let (clean, _, _) = real_time_run("intrclean", false);
    let (summary, log, report) = real_time_run("intrrun", true);
    let report = report.unwrap();
    eprintln!("intruder: {report}\nwith: {summary}\nwithout: {clean}");

    // iceoryx2 refused every attempt: the plant holds the one slot
    assert_eq!(report["refused"], 40, "{report}");
    assert_eq!(report["published"], 0, "{report}");
    // the daemon saw it and logged it, once, with its pid
    assert_eq!(summary["faults"]["foreign-node"], 1, "{summary}");
    let fault = log
        .incidents
        .iter()
        .find(|(_, i)| i.kind.name() == "foreign-node")
        .unwrap()
        .1;
    assert_eq!(fault.value, report["pid"].as_f64().unwrap());
    // and nothing else went wrong: no other fault, every state accepted, no hold or stop
    // before the plant finished
    let faults: usize = summary["faults"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap() as usize)
        .sum();
    assert_eq!(faults, 1, "only the intrusion: {summary}");
    assert!(log.states.iter().all(|(_, s)| s.accepted));
    let finished = log
        .incidents
        .iter()
        .find(|(_, i)| i.kind.name() == "plant-finished")
        .map(|(t, _)| t.seq)
        .expect("the plant finished");
    assert!(
        log.commands
            .iter()
            .filter(|(t, _)| t.seq < finished)
            .all(|(_, c)| c.mode == kmpc_bus::messages::CommandMode::Control as u64),
        "a hold or stop while the plant ran"
    );
    assert_eq!(summary["events"]["session-start"], 1, "{summary}");
    // tracking within 5 % of the run without the intruder
    let rmse = |s: &Value| s["metrics"]["rmse_position"].as_f64().unwrap();
    let ratio = rmse(&summary) / rmse(&clean);
    eprintln!("rmse with / without the intruder: {ratio:.4}");
    assert!((0.95..=1.05).contains(&ratio), "ratio {ratio}");
}

#[test]
fn a_daemon_refuses_to_start_beside_a_foreign_state_publisher() {
    let sb = Sandbox::new("intrfirst");
    let config = sb.write_config("kmpcd.toml", "");
    let mut intruder = Intruder::start(&sb, &["--count", "200"]);
    let started = intruder.next();
    assert_eq!(started["publisher"], true, "{started}");
    let out = Command::new(e2e::bin("kmpcd"))
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("refusing to start")
            && err.contains("\"intruder\"")
            && err.contains(&format!("pid {}", started["pid"])),
        "{err}"
    );
    drop(intruder);
}

#[test]
fn an_intruder_that_takes_the_slot_first_is_rejected_logged_and_the_plant_told_who() {
    let mut sb = Sandbox::new("intrslot");
    let log = sb.path("run.mcap");
    let config = sb.write_config(
        "kmpcd.toml",
        &format!(
            "[logging]\npath = \"{}\"\n[plant]\nmode = \"lock-step\"\nduration = 1.0\n\
             [safety]\nhold_after_periods = 200.0\nstop_after = 20.0\n",
            log.display()
        ),
    );
    let daemon = sb.start_daemon(&config);
    let mut intruder = Intruder::start(&sb, &["--linger", "1.0"]);
    let started = intruder.next();
    assert_eq!(started["publisher"], true, "{started}");
    // while it holds the slot, the plant cannot publish, and says who holds it
    let (code, _, err) = kmpc(&["plant", "--config", config.to_str().unwrap()]);
    assert_ne!(code, 0, "{err}");
    assert!(
        err.contains("already has a publisher") && err.contains("\"intruder\""),
        "{err}"
    );
    let report = intruder.finish();
    assert_eq!(report["published"], 40, "{report}");
    // once it is gone the plant runs
    let (code, _, err) = kmpc(&["plant", "--config", config.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    sb.signal(&daemon, "INT");
    assert_eq!(sb.wait(&daemon, Duration::from_secs(30)), Some(0));

    let (summary, code, err) = replay_json(&log, &[]);
    assert_eq!(code, 0, "{err}");
    eprintln!("{summary}");
    let contents = kmpcd::log::read(&log).unwrap();
    // every intruding state is in the log, rejected, each with a fault naming its pid; none
    // started a session or was answered
    let foreign: Vec<_> = contents
        .states
        .iter()
        .filter(|(_, s)| s.msg.sequence >= 1_000_000_000)
        .collect();
    assert_eq!(foreign.len(), 40);
    assert!(foreign.iter().all(|(_, s)| !s.accepted && s.msg.x == 5.0));
    assert_eq!(summary["faults"]["foreign-publisher"], 40, "{summary}");
    assert!(
        contents
            .incidents
            .iter()
            .filter(|(_, i)| i.kind.name() == "foreign-publisher")
            .all(|(_, i)| i.value == report["pid"].as_f64().unwrap())
    );
    assert!(
        contents
            .commands
            .iter()
            .all(|(_, c)| c.state_sequence < 1_000_000_000)
    );
    // the plant's run: one session, every state accepted, no other fault
    assert_eq!(summary["events"]["session-start"], 1, "{summary}");
    assert!(
        contents
            .states
            .iter()
            .filter(|(_, s)| s.msg.sequence < 1_000_000_000)
            .all(|(_, s)| s.accepted)
    );
    assert_eq!(summary["faults"].as_object().unwrap().len(), 1, "{summary}");
}
