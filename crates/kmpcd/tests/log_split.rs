//! The real daemon in a lock-step run over the bus (its own iceoryx2 prefix, cleaned from
//! /dev/shm), with `[logging] split_after` and without: the split run writes its log in parts,
//! each a complete MCAP that says which part of which session it is, and read from its first
//! part the parts are the unsplit run's log (the same states, commands and steps, bit for
//! bit); a middle part removed is a gap that lost its messages.
use kmpc_bus::services::remove_shared_memory;
use kmpc_bus::{Bus, RobotState};
use kmpcd::config::DaemonConfig;
use kmpcd::log::split::{LogPart, part_path};
use kmpcd::log::{LogContents, read, read_session};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const STEPS: u64 = 400;

/// kmpcd on a configuration with `logging` (TOML keys of `[logging]` besides the path),
/// driven for [`STEPS`] states in lock step (each state sent once the command answering the
/// previous one has come), then stopped with SIGINT; the log's first part.
fn lock_step_run(dir: &Path, name: &str, logging: &str) -> PathBuf {
    let prefix = format!("ksplit{}{name}_", std::process::id());
    let log = dir.join(format!("{name}.mcap"));
    let config_path = dir.join(format!("{name}.toml"));
    let text = format!(
        "[bus]\nrobot = \"split\"\niceoryx_prefix = \"{prefix}\"\nroot_path = \"{}\"\n\
         [controller.solver]\ntime_limit = 10.0\n\
         [logging]\npath = \"{}\"\n{logging}",
        dir.join(format!("iceoryx2-{name}")).display(),
        log.display()
    );
    std::fs::write(&config_path, &text).unwrap();
    let (config, _) = DaemonConfig::load(&config_path).unwrap();
    let mut daemon = Command::new(env!("CARGO_BIN_EXE_kmpcd"))
        .arg("--config")
        .arg(&config_path)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(daemon.stderr.take().unwrap()).lines();
    let ready = lines
        .by_ref()
        .map_while(Result::ok)
        .any(|l| l.starts_with("kmpcd: ready"));
    // the rest of its stderr, read so that the daemon never blocks on it
    let drain = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>());
    let driven = ready.then(|| drive(&config));
    unsafe { libc::kill(daemon.id() as i32, libc::SIGINT) };
    let status = daemon.wait().unwrap();
    let stderr = drain.join().unwrap().join("\n");
    remove_shared_memory(&prefix);
    assert!(ready, "kmpcd did not start: {stderr}");
    driven.unwrap().unwrap();
    assert!(status.success(), "kmpcd: {status}: {stderr}");
    log
}

/// The simulated plant in lock step with the daemon.
fn drive(config: &DaemonConfig) -> Result<(), String> {
    let bus = Bus::new(&config.bus, &config.bus.plant_node_name()).map_err(|e| e.to_string())?;
    let states = bus.state_sender().map_err(|e| e.to_string())?;
    let commands = bus.command_receiver().map_err(|e| e.to_string())?;
    let ts = config.controller.ts;
    let plant = sim::Plant::new(config.plant.sim, ts).map_err(|e| e.to_string())?;
    let mut x = sim::State::zeros();
    for k in 0..STEPS {
        let t = k as f64 * ts;
        let state = RobotState {
            stamp_ns: (t * 1e9).round() as u64,
            sequence: k,
            time: t,
            x: x[0],
            y: x[1],
            theta: x[2],
            ..RobotState::default()
        };
        states.send(state).map_err(|e| e.to_string())?;
        let until = Instant::now() + Duration::from_secs(60);
        let answer = loop {
            match commands.receive().map_err(|e| e.to_string())? {
                Some(c) if c.state_sequence == k => break c,
                Some(_) => {}
                None if Instant::now() > until => return Err(format!("no answer to state {k}")),
                None => std::thread::sleep(Duration::from_micros(100)),
            }
        };
        x = plant.step(&x, &sim::Input::new(answer.v, answer.delta), t);
    }
    Ok(())
}

/// What a log holds that two runs of the same lock-step session share: the states, and the
/// commands and steps but for their stamps, the session id and the solve times (as `Debug`
/// text, in which a NaN equals itself).
fn what_was_logged(c: &LogContents) -> (Vec<String>, Vec<String>, Vec<String>) {
    (
        c.states
            .iter()
            .map(|(_, s)| format!("{:?}", s.msg))
            .collect(),
        c.commands
            .iter()
            .map(|(_, m)| {
                let bits = (m.v.to_bits(), m.delta.to_bits());
                format!(
                    "{} {} {bits:?} {} {}",
                    m.sequence, m.state_sequence, m.mode, m.flags
                )
            })
            .collect(),
        c.steps
            .iter()
            .map(|(_, s)| {
                let mut r = s.report;
                (r.solve_time, r.solver_time) = (0.0, 0.0);
                format!("{} {} {r:?}", s.sequence, s.state_sequence)
            })
            .collect(),
    )
}

#[test]
fn a_split_run_is_parts_that_read_back_as_the_unsplit_run() {
    let dir = tempfile::tempdir().unwrap();
    let whole = read(&lock_step_run(dir.path(), "whole", "")).unwrap();
    let first = lock_step_run(dir.path(), "run", "split_after = 4.0\n");
    assert_eq!(whole.states.len() as u64, STEPS);
    // 20 s of robot time in parts of at most 4 s (the wall clock can only end one earlier)
    let session = read_session(&first).unwrap();
    let parts = session.files.len() as u32;
    assert!(parts >= 5, "{parts} parts");
    let part1 = read(&first).unwrap();
    for n in 1..=parts {
        let file = part_path(&first, n);
        assert_eq!(session.files[n as usize - 1], file);
        let bytes = std::fs::read(&file).unwrap();
        assert!(mcap::Summary::read(&bytes).unwrap().is_some(), "part {n}");
        let c = read(&file).unwrap();
        assert!(c.truncated.is_none() && c.gaps.is_empty(), "part {n}");
        let p = LogPart::of(&c.metadata).unwrap();
        assert_eq!(
            (p.part, p.session.as_str()),
            (n, session.part.as_ref().unwrap().session.as_str())
        );
        for name in ["kmpcd", "kmpc.build"] {
            assert_eq!(c.metadata[name], part1.metadata[name], "part {n}: {name}");
        }
        assert_eq!(c.attachments, part1.attachments, "part {n}");
        assert_eq!(c.schemas, whole.schemas, "part {n}");
    }
    assert!(
        session.contents.gaps.is_empty(),
        "{:?}",
        session.contents.gaps
    );
    assert_eq!(what_was_logged(&session.contents), what_was_logged(&whole));
    // a middle part removed: a gap that lost its messages, between the parts around it
    let second = read(&part_path(&first, 2)).unwrap();
    std::fs::remove_file(part_path(&first, 2)).unwrap();
    let gapped = read_session(&first).unwrap().contents;
    assert_eq!(gapped.gaps.len(), 1, "{:?}", gapped.gaps);
    assert_eq!(
        gapped.gaps[0].place(),
        "between `run.mcap` and `run.part-3.mcap`"
    );
    assert_eq!(
        gapped.gaps[0].messages_lost,
        Some(second.messages.values().sum())
    );
    assert_eq!(gapped.states.len() + second.states.len(), STEPS as usize);
}
