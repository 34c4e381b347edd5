//! Faults that lose nothing, with kmpcd and kmpc plant as real processes on a bus of their own
//! (issue 14): the log's file system refuses writes mid-run, and the daemon is killed and
//! restarted while the plant runs.
//!
//! Writes are made to fail with `RLIMIT_FSIZE`, lowered on the running daemon with
//! `prlimit(2)` to the log's current size: the next write that extends the file fails with
//! `EFBIG` (kmpcd ignores `SIGXFSZ`), the same error path as a full disk (`ENOSPC`) or an
//! I/O error. It needs no privilege (a process may lower the limits of its own user's
//! processes), no mount and no FUSE, so it runs on any Linux CI machine; a small tmpfs would
//! need `CAP_SYS_ADMIN`, which containers and unprivileged runners do not have.
use e2e::{Sandbox, replay_json, shm_files};
use kmpc_bus::messages::{CommandMode, ControllerStatus, log_state};
use kmpc_bus::{Bus, Command, Receiver};
use std::path::Path;
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(60);

/// The next received command that `want` accepts, within `timeout`.
fn next_command(
    rx: &Receiver<Command>,
    timeout: Duration,
    want: impl Fn(&Command) -> bool,
) -> Option<Command> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        while let Some(c) = rx.receive().expect("receive a command") {
            if want(&c) {
                return Some(c);
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    None
}

/// `n` control commands, the last one returned.
fn control_commands(rx: &Receiver<Command>, n: usize, want: impl Fn(&Command) -> bool) -> Command {
    let mut last = None;
    for i in 0..n {
        last = next_command(rx, WAIT, |c| {
            c.mode == CommandMode::Control as u64 && want(c)
        });
        assert!(last.is_some(), "control command {i} of {n} did not come");
    }
    last.unwrap()
}

/// Lowers the soft `RLIMIT_FSIZE` of process `pid` to `bytes` (the hard limit is kept).
fn limit_file_size(pid: u32, bytes: u64) {
    let pid = pid as libc::pid_t;
    let mut old = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: a null new limit only reads the old one into `old`.
    let r = unsafe { libc::prlimit(pid, libc::RLIMIT_FSIZE, std::ptr::null(), &mut old) };
    assert_eq!(r, 0, "prlimit read: {}", std::io::Error::last_os_error());
    let new = libc::rlimit {
        rlim_cur: bytes.min(old.rlim_max),
        rlim_max: old.rlim_max,
    };
    // SAFETY: `new` is a valid rlimit; the old value is not asked for.
    let r = unsafe { libc::prlimit(pid, libc::RLIMIT_FSIZE, &new, std::ptr::null_mut()) };
    assert_eq!(r, 0, "prlimit set: {}", std::io::Error::last_os_error());
}

/// Rows of `kmpc plant --trace`: (k, session, mode; `None` before any command).
fn trace(path: &Path) -> Vec<(u64, u64, Option<u64>)> {
    let text = std::fs::read_to_string(path).expect("read the plant's trace");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("k,session,sequence,state_sequence,mode,v,delta")
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 7, "{l}");
            (
                f[0].parse().unwrap(),
                f[1].parse().unwrap(),
                f[4].parse().ok(),
            )
        })
        .collect()
}

#[test]
fn a_log_whose_writes_fail_mid_run_ends_at_its_last_chunk_and_the_control_goes_on() {
    let mut sb = Sandbox::new("logfail");
    let log = sb.path("run.mcap");
    let config = sb.write_config(
        "kmpcd.toml",
        &format!(
            "[logging]\npath = \"{}\"\nchunk_period = 0.1\n\
             [plant]\nmode = \"real-time\"\nduration = 12.0\n",
            log.display()
        ),
    );
    let mut daemon = sb.start_daemon(&config);
    let observer = Bus::new(&sb.bus_config(), "e2e-observer").unwrap();
    let commands = observer.command_receiver().unwrap();
    let statuses: Receiver<ControllerStatus> = observer.status_receiver().unwrap();
    let plant = sb.start_plant(&config, &[]);
    control_commands(&commands, 30, |_| true);

    // from now on a write that extends the file fails with EFBIG
    let size = std::fs::metadata(&log).unwrap().len();
    assert!(size > 0);
    limit_file_size(daemon.pid, size);
    daemon.wait_for_line("writing the log", WAIT);
    daemon.wait_for_line("fault log-failed", WAIT);

    // the loop goes on controlling, and its status says that the log failed
    while commands.receive().unwrap().is_some() {}
    while statuses.receive().unwrap().is_some() {}
    let after = control_commands(&commands, 20, |_| true);
    let deadline = Instant::now() + WAIT;
    let mut last = None;
    while last.is_none() && Instant::now() < deadline {
        while let Some(s) = statuses.receive().unwrap() {
            last = Some(s);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let last = last.expect("statuses after the failure");
    assert_eq!(last.log, log_state::FAILED, "{last:?}");
    assert!(last.faults >= 1, "{last:?}");
    assert!(last.log_dropped >= 1, "{last:?}");

    assert_eq!(sb.wait(&plant, WAIT), Some(0), "kmpc plant failed");
    sb.signal(&daemon, "INT");
    daemon.wait_for_line("kmpcd: stopped", WAIT);
    assert_eq!(
        sb.wait(&daemon, WAIT),
        Some(0),
        "kmpcd exits cleanly after a log fault"
    );

    // the file was not touched after the failure: it is the limit's size at most, and it
    // reads up to its last complete chunk
    assert!(std::fs::metadata(&log).unwrap().len() <= size);
    let contents = kmpcd::log::read(&log).expect("the log reads");
    assert!(contents.truncated.is_some(), "no footer after the failure");
    assert!(
        contents.states.len() >= 10,
        "{} states",
        contents.states.len()
    );
    let last = contents.states.last().unwrap().1.msg.sequence;
    assert!(
        last < after.state_sequence,
        "states after the failure ({last}) are not in the log"
    );
    let (summary, code, err) = replay_json(&log, &[]);
    assert_eq!(code, 0, "kmpc replay of the cut log: {err}");
    assert!(summary["truncated"].is_string(), "{summary}");
    assert!(err.contains("truncated"), "{err}");

    drop((commands, statuses, observer));
    let prefix = sb.prefix.clone();
    drop(sb);
    assert_eq!(shm_files(&prefix), 0, "nothing left in /dev/shm");
}

#[test]
fn a_daemon_killed_and_restarted_is_followed_and_none_of_its_old_commands_is_applied() {
    let mut sb = Sandbox::new("restart");
    let log = sb.path("run.mcap");
    let config = sb.write_config(
        "kmpcd.toml",
        &format!(
            "[logging]\npath = \"{}\"\n[plant]\nmode = \"real-time\"\nduration = 15.0\n",
            log.display()
        ),
    );
    let trace_path = sb.path("plant-trace.csv");
    let first = sb.start_daemon(&config);
    let observer = Bus::new(&sb.bus_config(), "e2e-observer").unwrap();
    let commands = observer.command_receiver().unwrap();
    let mut plant = sb.start_plant(&config, &["--trace", trace_path.to_str().unwrap()]);
    let old = control_commands(&commands, 30, |_| true);
    let old_session = old.session;
    assert_ne!(old_session, 0, "commands carry the daemon's session");

    sb.kill(&first);
    let _ = sb.wait(&first, WAIT);
    // the plant holds meanwhile (its trace shows the last command applied on)
    std::thread::sleep(Duration::from_millis(500));
    let second = sb.start_daemon(&config);
    assert!(
        sb.path("run.1.mcap").is_file(),
        "the dead daemon's log is kept"
    );
    let new = control_commands(&commands, 20, |c| c.session != old_session);
    assert!(
        new.session > old_session,
        "a restarted daemon has a greater session"
    );
    plant.wait_for_line("new daemon session", WAIT);

    // commands of the dead daemon's session, answering the states the plant publishes now
    // (a stale sample, a frozen daemon): either the bus refuses a second publisher on the
    // command service, or the plant refuses the commands
    let ghost = Bus::new(&sb.bus_config(), "e2e-ghost").unwrap();
    let injected = match ghost.command_sender() {
        Ok(sender) => {
            for i in 0..10u64 {
                sender
                    .send(Command {
                        sequence: 1_000_000 + i,
                        state_sequence: new.state_sequence + 1 + i,
                        v: 1.0,
                        delta: 0.5,
                        mode: CommandMode::Control as u64,
                        session: old_session,
                        ..Command::default()
                    })
                    .unwrap();
                std::thread::sleep(Duration::from_millis(50));
            }
            plant.wait_for_line("refused command", WAIT);
            true
        }
        Err(e) => {
            eprintln!("the command service refused a second publisher: {e:#}");
            false
        }
    };
    drop(ghost);

    assert_eq!(sb.wait(&plant, WAIT), Some(0), "kmpc plant failed");
    sb.signal(&second, "INT");
    assert_eq!(sb.wait(&second, WAIT), Some(0));

    // the plant's applied commands: the old session, then (after a hold) the new one only
    let rows = trace(&trace_path);
    assert_eq!(rows.len(), 299, "15 s at 20 Hz: a command per tick");
    let switch = rows
        .iter()
        .position(|r| r.1 == new.session)
        .expect("the new session's commands were applied");
    assert!(
        rows[switch..].iter().all(|r| r.1 == new.session),
        "a command of another session was applied after the new one took over (injected: {injected})"
    );
    assert!(
        rows[..switch]
            .iter()
            .all(|r| r.1 == old_session || r.1 == 0)
    );
    assert!(rows[..switch].iter().any(|r| r.1 == old_session));
    let resumed = rows[switch..]
        .iter()
        .filter(|r| r.2 == Some(CommandMode::Control as u64))
        .count();
    assert!(
        resumed >= 20,
        "{resumed} control commands after the restart"
    );

    // both sessions are logged: the dead daemon's log was kept, cut, and reads
    let kept = sb.path("run.1.mcap");
    let before = kmpcd::log::read(&kept).expect("the dead daemon's log reads");
    assert!(before.truncated.is_some());
    assert!(
        before
            .commands
            .iter()
            .all(|(_, c)| c.session == old_session)
    );
    assert!(!before.commands.is_empty());
    let after = kmpcd::log::read(&log).expect("the new daemon's log reads");
    assert!(after.truncated.is_none(), "{:?}", after.truncated);
    assert_eq!(
        after.metadata["kmpcd"]["session"],
        new.session.to_string(),
        "the session is in the log's metadata"
    );
    assert!(!after.commands.is_empty());
    assert!(after.commands.iter().all(|(_, c)| c.session == new.session));
    assert!(
        after
            .incidents
            .iter()
            .any(|(_, i)| i.kind.name() == "session-start"),
        "the new session is logged"
    );
    let (_, code, err) = replay_json(&kept, &[]);
    assert_eq!(code, 0, "{err}");

    drop((commands, observer));
    let prefix = sb.prefix.clone();
    drop(sb);
    assert_eq!(shm_files(&prefix), 0, "nothing left in /dev/shm");
}
