//! The daemon's event loop: a WaitSet with the state listener (with a deadline of
//! `hold_after_periods · Ts`) and an interval of `safety.check_period` for the watchdog and the
//! plant's liveness (found by the [`super::watch`] thread); no busy waiting. SIGINT and SIGTERM
//! end the loop (iceoryx2's WaitSet reports them); the daemon then commands a stop and
//! finishes the log. Per state the loop makes only the bus's system calls (the wait, draining
//! the notification, notifying the command's listener): queueing log records makes none, and
//! neither do the reference and status notifications while nobody listens to them.
use super::config::{DaemonConfig, LoggingConfig};
use super::core::{Core, Output};
use super::incident::IncidentKind;
use super::sources::{Origin, StateSources};
use super::tracker::{build_tracker, load_model};
use super::watch::BusWatch;
use crate::live::view::LiveView;
use crate::log::writer::wall_ns;
use crate::log::{CONFIG_ATTACHMENT, LogHeader, LogRecord, LogStats, LogWriter, MODEL_ATTACHMENT};
use anyhow::{Result, anyhow, bail};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use kmpc_bus::Bus;
use kmpc_bus::messages::{ControllerStatus, log_state};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Refuses to start beside a foreign publisher of states: one whose node is not the plant's
/// (docs/bus.md, "Trust model").
fn refuse_foreign_state_publishers(
    publishers: &[kmpc_bus::services::PortOwner],
    plant: &str,
    bus: &kmpc_bus::BusConfig,
) -> Result<()> {
    let foreign: Vec<String> = publishers
        .iter()
        .filter(|o| o.name != plant)
        .map(|o| o.to_string())
        .collect();
    if !foreign.is_empty() {
        bail!(
            "refusing to start: {:?} has a publisher that is not the plant {plant:?}: {}",
            bus.service_name(kmpc_bus::services::STATE),
            foreign.join(", ")
        );
    }
    Ok(())
}

/// Says on stderr who published a rejected state (once per publisher).
fn report_foreign_publisher(
    owner: Option<&kmpc_bus::services::PortOwner>,
    bus: &kmpc_bus::BusConfig,
) {
    match owner {
        Some(o) => eprintln!(
            "kmpcd: fault foreign-publisher: states from {o} on {:?} are rejected (the plant \
             is {:?})",
            bus.service_name(kmpc_bus::services::STATE),
            bus.plant_node_name()
        ),
        None => eprintln!(
            "kmpcd: fault foreign-publisher: a state from a publisher that is gone was rejected"
        ),
    }
}

/// The predicted positions `[X, Y]` of a plan.
pub fn plan_points<'a>(plan: &'a apst_mpc::PlanView<'_>) -> impl Iterator<Item = [f64; 2]> + 'a {
    plan.y.iter().map(|s| [s[0], s[1]])
}

/// What a daemon run did.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct RunSummary {
    /// States received.
    pub states: u64,
    /// Commands published.
    pub commands: u64,
    /// Faults.
    pub faults: u64,
    /// Log records written (0 without a log).
    pub log_records: u64,
    /// Log records dropped.
    pub log_dropped: u64,
    /// Bus sends that failed.
    pub send_errors: u64,
    /// Live view records dropped (its queue full; 0 without a live view).
    pub live_dropped: u64,
    /// Live view plans dropped (no free buffer).
    pub live_plans_dropped: u64,
    /// True when writing the log failed during the run (it ends at its last complete chunk).
    pub log_failed: bool,
    /// The daemon instance in every command ([`session_id`]).
    pub session: u64,
}

/// An id of this daemon instance for [`kmpc_bus::Command::session`]: now on
/// `CLOCK_BOOTTIME` (ns since boot, suspend included, never set back), so that a daemon
/// restarted on the same machine, where the bus is, has a greater id than the one before.
pub fn session_id() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec to write to.
    if unsafe { libc::clock_gettime(libc::CLOCK_BOOTTIME, &mut ts) } != 0 {
        // not on this kernel: the wall clock still orders restarts in practice
        return wall_ns().max(1);
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
        .max(1)
}

/// Runs the daemon until SIGINT or SIGTERM. `config_text` is logged as an attachment.
pub fn run(config: &DaemonConfig, config_text: &str) -> Result<RunSummary> {
    let (model, model_bytes) = load_model(config)?;
    let tracker = build_tracker(config, model)?;
    let mut core = Core::new(tracker, config.safety);
    let session = session_id();
    core.set_session(session);
    let ts = config.controller.ts;

    let bus = Bus::new(&config.bus, &config.bus.daemon_node_name())?;
    let states = bus.state_receiver()?;
    let plant_name = config.bus.plant_node_name();
    refuse_foreign_state_publishers(&states.publishers(), &plant_name, &config.bus)?;
    // each of these is refused, naming the holder, when another process publishes there
    let commands = bus.command_sender()?;
    let references = bus.reference_sender()?;
    let statuses = bus.status_sender()?;

    let log = match &config.logging.path {
        Some(path) => {
            let header = LogHeader {
                attachments: vec![
                    (
                        CONFIG_ATTACHMENT.into(),
                        "application/toml".into(),
                        config_text.as_bytes().to_vec(),
                    ),
                    (
                        MODEL_ATTACHMENT.into(),
                        "application/octet-stream".into(),
                        model_bytes,
                    ),
                ],
                metadata: vec![(
                    "kmpcd".into(),
                    BTreeMap::from([
                        ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
                        ("robot".to_string(), config.bus.robot.clone()),
                        ("services".to_string(), config.bus.service_name("*")),
                        (
                            "iceoryx_prefix".to_string(),
                            config.bus.iceoryx_prefix.clone(),
                        ),
                        ("ts".to_string(), ts.to_string()),
                        ("session".to_string(), session.to_string()),
                        (
                            "model".to_string(),
                            config
                                .model
                                .path
                                .as_ref()
                                .map(|p| p.display().to_string())
                                .unwrap_or_else(|| format!("builtin:{}", config.model.builtin)),
                        ),
                    ]),
                )],
                reference_path: core.tracker().reference_path(),
                plan_points: config.controller.horizon + 1,
            };
            // past a file-size limit (RLIMIT_FSIZE) a write must fail with EFBIG, a log fault,
            // instead of SIGXFSZ ending the daemon (its default action)
            // SAFETY: setting a signal's disposition to SIG_IGN installs no handler.
            unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) };
            // under a real-time loop the writer keeps the normal policy (the loop preempts it
            // at once anyway): under SCHED_IDLE it would starve on a machine whose cores are
            // busy with normal work
            let logging = LoggingConfig {
                background: config.logging.background && !config.realtime.is_realtime(),
                ..config.logging.clone()
            };
            let writer = LogWriter::start(path, &logging, header)?;
            if let Some(kept) = writer.kept() {
                eprintln!(
                    "kmpcd: the previous log at {} is kept as {}",
                    path.display(),
                    kept.display()
                );
            }
            Some(writer)
        }
        None => None,
    };
    let mut log_fault_reported = false;

    let live = match &config.live {
        Some(live) => {
            let view = LiveView::start(
                live,
                core.tracker().reference_path(),
                config.controller.horizon + 1,
            )?;
            eprintln!("kmpcd: live view on ws://{}", view.addr());
            Some(view)
        }
        None => None,
    };

    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("cannot create a WaitSet: {e:?}"))?;
    let deadline = Duration::from_secs_f64(config.safety.hold_after(ts));
    let state_guard = waitset
        .attach_deadline(states.listener(), deadline)
        .map_err(|e| anyhow!("cannot attach the state listener: {e:?}"))?;
    let tick_guard = waitset
        .attach_interval(Duration::from_secs_f64(config.safety.check_period))
        .map_err(|e| anyhow!("cannot attach the check interval: {e:?}"))?;
    let watch = BusWatch::start(
        &config.bus,
        config.safety.detect_plant_death,
        Duration::from_secs_f64(config.safety.check_period),
    )?;
    let mut sources = StateSources::new(plant_name);
    // the loop's thread only: the helper threads are started (they keep the normal policy)
    super::sched::apply_realtime(&config.realtime)?;
    let start = Instant::now();
    let mut summary = RunSummary::default();
    eprintln!(
        "kmpcd: ready: states on {:?}, commands on {:?}{}",
        config.bus.service_name(kmpc_bus::services::STATE),
        config.bus.service_name(kmpc_bus::services::COMMAND),
        log.as_ref()
            .map(|l| format!(", log {}", l.path().display()))
            .unwrap_or_default()
    );

    let mut sink = |o: Output| {
        // publish first (the command is what the plant waits for), then queue for the log
        let sent = match o {
            Output::Command(c) => commands.send(c),
            Output::State { .. } => {
                summary.states += 1;
                Ok(())
            }
            Output::Step {
                reference, status, ..
            } => {
                let (log_state, log_dropped) = match &log {
                    None => (log_state::OFF, 0),
                    Some(l) if l.failure().is_some() => (log_state::FAILED, l.dropped()),
                    Some(l) => (log_state::WRITING, l.dropped()),
                };
                references.send(reference).and_then(|_| {
                    statuses.send(ControllerStatus {
                        log: log_state,
                        log_dropped,
                        ..status
                    })
                })
            }
            Output::Plan { .. } => Ok(()),
            Output::Incident(i) => {
                if i.kind.is_fault() {
                    eprintln!(
                        "kmpcd: fault {} (state {}, value {})",
                        i.kind.name(),
                        i.state_sequence,
                        i.value
                    );
                }
                Ok(())
            }
        };
        let log_ns = wall_ns();
        match (LogRecord::from_output(&o, log_ns), o) {
            (Some(r), _) => {
                if let Some(l) = &log {
                    l.log(r);
                }
                if let Some(v) = &live {
                    v.publish(r);
                }
            }
            (None, Output::Plan { stamp_ns, plan }) => {
                let k = plan.start as u64;
                if let Some(l) = &log {
                    l.log_plan(log_ns, stamp_ns, k, plan_points(&plan));
                }
                if let Some(v) = &live {
                    v.publish_plan(log_ns, stamp_ns, k, plan_points(&plan));
                }
            }
            (None, _) => {}
        }
        if let Err(e) = sent {
            summary.send_errors += 1;
            if summary.send_errors <= 3 {
                eprintln!("kmpcd: {e:#}");
            }
        }
    };

    let mut failure: Option<anyhow::Error> = None;
    loop {
        let result = waitset.wait_and_process_once(|id| {
            let state_event = id.has_event_from(&state_guard);
            if state_event {
                states.drain_notifications();
            }
            // states first, also on a tick: a slow step must not look like a silent plant
            loop {
                match states.receive_from() {
                    Ok(Some((s, publisher))) => {
                        match sources.classify(publisher, |id| states.owner_of(id)) {
                            Origin::Plant => {
                                core.on_state(start.elapsed().as_secs_f64(), &s, &mut sink);
                                if let Some(e) = core.take_error() {
                                    eprintln!("kmpcd: controller error: {e}");
                                }
                            }
                            origin => {
                                if let Origin::Foreign { owner, first: true } = &origin {
                                    report_foreign_publisher(owner.as_ref(), &config.bus);
                                }
                                core.on_foreign_state(&s, StateSources::pid(&origin), &mut sink)
                            }
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        failure = Some(e.into());
                        return CallbackProgression::Stop;
                    }
                }
            }
            if state_event {
                return CallbackProgression::Continue;
            }
            core.on_tick(start.elapsed().as_secs_f64(), &mut sink);
            // a failed log: a fault, once; the control goes on without it
            if !log_fault_reported
                && let Some(l) = &log
                && let Some(why) = l.failure()
            {
                log_fault_reported = true;
                eprintln!(
                    "kmpcd: {why}; the log ends at its last complete chunk, the control goes on"
                );
                let dropped = l.dropped() as f64;
                core.report_fault(
                    IncidentKind::LogFailed,
                    start.elapsed().as_secs_f64(),
                    dropped,
                    &mut sink,
                );
            }
            if !id.has_event_from(&tick_guard) {
                return CallbackProgression::Continue;
            }
            while let Some(owner) = watch.take_foreign() {
                eprintln!(
                    "kmpcd: fault foreign-node: {owner} holds {:?} or {:?} without a port \
                     (its publisher was refused: the slot is taken)",
                    config.bus.service_name(kmpc_bus::services::STATE),
                    config.bus.service_name(kmpc_bus::services::COMMAND),
                );
                core.on_foreign_node(start.elapsed().as_secs_f64(), owner.pid, &mut sink);
            }
            if watch.take_dead() > 0 {
                core.on_plant_dead(start.elapsed().as_secs_f64(), &mut sink);
                // samples the dead plant left behind are not used
                let _ = states.discard_all();
            }
            CallbackProgression::Continue
        });
        if let Some(e) = failure.take() {
            return Err(e);
        }
        match result {
            Ok(WaitSetRunResult::TerminationRequest) | Ok(WaitSetRunResult::Interrupt) => break,
            Ok(_) => {}
            Err(e) => bail!("the WaitSet failed: {e:?}"),
        }
    }
    let now = start.elapsed().as_secs_f64();
    core.on_shutdown(now, &mut sink);
    summary.commands = core.commands();
    summary.faults = core.faults();
    summary.session = session;
    if let Some(v) = live {
        let stats = v.finish()?;
        summary.live_dropped = stats.dropped;
        summary.live_plans_dropped = stats.plans_dropped;
        eprintln!(
            "kmpcd: live view: {} records published, {} dropped, {} plans dropped",
            stats.records, stats.dropped, stats.plans_dropped
        );
    }
    if let Some(l) = log {
        let LogStats {
            records,
            dropped,
            failed,
            ..
        } = l.finish()?;
        summary.log_records = records;
        summary.log_dropped = dropped;
        summary.log_failed = failed;
    }
    Ok(summary)
}
