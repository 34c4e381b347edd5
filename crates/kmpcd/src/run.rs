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
#[cfg(feature = "live")]
use crate::live::view::LiveView;
use crate::log::record::ReferenceUpdateRecord;
use crate::log::writer::wall_ns;
use crate::log::{CONFIG_ATTACHMENT, LogHeader, LogRecord, LogStats, LogWriter, MODEL_ATTACHMENT};
use anyhow::{Result, anyhow, bail};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use kmpc_bus::messages::{ControllerStatus, log_state};
use kmpc_bus::{
    Bus, Command, Plan, PlanPoint, Receiver, ReferencePath, ReferencePoint, RobotState, Sender,
};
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

/// The predicted outputs `[X, Y, θ]` of a plan.
pub fn plan_points<'a>(plan: &'a apst_mpc::PlanView<'_>) -> impl Iterator<Item = [f64; 3]> + 'a {
    plan.y.iter().map(|s| [s[0], s[1], s[2]])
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

/// The log's header: the configuration and the model file as attachments, the run's identity
/// (version, robot, services, `Ts`, session, model) as metadata, the reference path.
fn log_header(
    config: &DaemonConfig,
    config_text: &str,
    model_bytes: Vec<u8>,
    session: u64,
    reference_path: Vec<[f64; 2]>,
) -> LogHeader {
    let model = config
        .model
        .path
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|| format!("builtin:{}", config.model.builtin));
    let bus = &config.bus;
    let identity = [
        ("version", env!("CARGO_PKG_VERSION").to_string()),
        ("robot", bus.robot.clone()),
        ("services", bus.service_name("*")),
        ("iceoryx_prefix", bus.iceoryx_prefix.clone()),
        ("ts", config.controller.ts.to_string()),
        ("session", session.to_string()),
        ("model", model),
    ];
    LogHeader {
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
            identity
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect::<BTreeMap<_, _>>(),
        )],
        reference_path,
        plan_points: config.controller.horizon + 1,
        ros2: ros2_log(config),
    }
}

/// The settings of the log's ROS 2 channels, with `[logging] ros2_schemas` (the frames were
/// checked with the configuration).
fn ros2_log(config: &DaemonConfig) -> Option<crate::log::ros2::Ros2Log> {
    let frames = config.ros2_log_frames()?;
    Some(crate::log::ros2::Ros2Log {
        frames,
        ts: config.controller.ts,
    })
}

/// Starts the log writer when `[logging] path` is set.
fn open_log(config: &DaemonConfig, header: LogHeader) -> Result<Option<LogWriter>> {
    let Some(path) = &config.logging.path else {
        return Ok(None);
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
    Ok(Some(writer))
}

/// Starts the live view when `[live]` is set.
#[cfg(feature = "live")]
fn open_live(config: &DaemonConfig, reference_path: Vec<[f64; 2]>) -> Result<Option<LiveView>> {
    let Some(live) = &config.live else {
        return Ok(None);
    };
    let view = LiveView::start(live, reference_path, config.controller.horizon + 1)?;
    eprintln!("kmpcd: live view on ws://{}", view.addr());
    Ok(Some(view))
}

/// Where the core's outputs go: the bus (commands to the plant, references, status and plans
/// to viewers and bridges), the log and the live view. [`Outputs::emit`] sends each output
/// once to each.
struct Outputs {
    commands: Sender<Command>,
    references: Sender<ReferencePoint>,
    statuses: Sender<ControllerStatus>,
    plans: Sender<Plan>,
    /// The plan message, filled in place (allocated at setup).
    plan: Box<Plan>,
    log: Option<LogWriter>,
    #[cfg(feature = "live")]
    live: Option<LiveView>,
    /// States received.
    states: u64,
    /// Bus sends that failed.
    send_errors: u64,
}

impl Outputs {
    /// The daemon's senders on `bus`, without a log or a live view yet. Each is refused,
    /// naming the holder, when another process publishes there.
    fn open(bus: &Bus) -> Result<Self> {
        Ok(Self {
            commands: bus.command_sender()?,
            references: bus.reference_sender()?,
            statuses: bus.status_sender()?,
            plans: bus.plan_sender()?,
            plan: Box::default(),
            log: None,
            #[cfg(feature = "live")]
            live: None,
            states: 0,
            send_errors: 0,
        })
    }

    /// One output of the core: published first (the command is what the plant waits for),
    /// then queued for the log and the live view.
    fn emit(&mut self, o: Output) {
        let sent = self.publish(&o);
        self.record(o);
        if let Err(e) = sent {
            self.send_errors += 1;
            if self.send_errors <= 3 {
                eprintln!("kmpcd: {e:#}");
            }
        }
    }

    /// The bus's part of an output: the command, or a step's reference and status (with the
    /// log's state); a fault is said on stderr.
    fn publish(&mut self, o: &Output) -> kmpc_bus::error::Result<()> {
        match *o {
            Output::Command(c) => self.commands.send(c),
            Output::State { .. } => {
                self.states += 1;
                Ok(())
            }
            Output::Step {
                reference, status, ..
            } => {
                let (log_state, log_dropped) = match &self.log {
                    None => (log_state::OFF, 0),
                    Some(l) if l.failure().is_some() => (log_state::FAILED, l.dropped()),
                    Some(l) => (log_state::WRITING, l.dropped()),
                };
                self.references.send(reference).and_then(|_| {
                    self.statuses.send(ControllerStatus {
                        log: log_state,
                        log_dropped,
                        ..status
                    })
                })
            }
            Output::Plan { stamp_ns, ref plan } => self.publish_plan(stamp_ns, plan),
            Output::ReferenceUpdate {
                sequence,
                points,
                refused,
                ..
            } => {
                match refused {
                    Some(why) => eprintln!(
                        "kmpcd: reference path {sequence} refused ({} points): {why}; the \
                         reference stays",
                        points.len()
                    ),
                    None => eprintln!(
                        "kmpcd: reference path {sequence} taken ({} points): switching at the \
                         next state",
                        points.len()
                    ),
                }
                Ok(())
            }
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
        }
    }

    /// A solve's plan on the bus, while somebody subscribes (nothing is copied otherwise).
    fn publish_plan(
        &mut self,
        stamp_ns: u64,
        plan: &apst_mpc::PlanView<'_>,
    ) -> kmpc_bus::error::Result<()> {
        if self.plans.subscribers() == 0 {
            return Ok(());
        }
        let m = &mut *self.plan;
        let n = plan.y.len().min(kmpc_bus::messages::PLAN_POINTS);
        for (slot, y) in m.points.iter_mut().zip(&plan.y[..n]) {
            *slot = PlanPoint {
                x: y[0],
                y: y[1],
                theta: y[2],
            };
        }
        m.stamp_ns = stamp_ns;
        m.start = plan.start as u64;
        m.interval = plan.interval as u64;
        m.len = n as u64;
        let sent = self.plans.send(*m);
        m.sequence += 1;
        sent
    }

    /// The output's record, to the log and the live view.
    fn record(&self, o: Output) {
        let log_ns = wall_ns();
        match (LogRecord::from_output(&o, log_ns), o) {
            (Some(r), _) => {
                if let Some(l) = &self.log {
                    l.log(r);
                }
                #[cfg(feature = "live")]
                if let Some(v) = &self.live {
                    v.publish(r);
                }
            }
            (None, Output::Plan { stamp_ns, plan }) => {
                let k = plan.start as u64;
                if let Some(l) = &self.log {
                    l.log_plan(log_ns, stamp_ns, k, plan_points(&plan));
                }
                #[cfg(feature = "live")]
                if let Some(v) = &self.live {
                    v.publish_plan(log_ns, stamp_ns, k, plan_points(&plan));
                }
            }
            (
                None,
                Output::ReferenceUpdate {
                    sequence,
                    stamp_ns,
                    commands,
                    points,
                    refused,
                },
            ) => {
                if let Some(l) = &self.log {
                    let u =
                        ReferenceUpdateRecord::new(sequence, stamp_ns, commands, points, refused);
                    l.log_reference_update(log_ns, u);
                }
            }
            (None, _) => {}
        }
    }

    /// Finishes the live view and the log; their counts into `summary`.
    fn finish(self, summary: &mut RunSummary) -> Result<()> {
        summary.states = self.states;
        summary.send_errors = self.send_errors;
        #[cfg(feature = "live")]
        if let Some(v) = self.live {
            let stats = v.finish()?;
            summary.live_dropped = stats.dropped;
            summary.live_plans_dropped = stats.plans_dropped;
            eprintln!(
                "kmpcd: live view: {} records published, {} dropped, {} plans dropped",
                stats.records, stats.dropped, stats.plans_dropped
            );
        }
        if let Some(l) = self.log {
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
        Ok(())
    }
}

/// The event loop's state between wake-ups of the WaitSet.
struct Daemon<'a> {
    config: &'a DaemonConfig,
    core: Core,
    states: &'a Receiver<RobotState>,
    paths: &'a Receiver<ReferencePath>,
    sources: StateSources,
    watch: BusWatch,
    outputs: Outputs,
    start: Instant,
    log_fault_reported: bool,
    /// A failure of the state receiver, which ends the loop.
    failure: Option<anyhow::Error>,
}

impl Daemon<'_> {
    /// Seconds since the loop started.
    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// One wake-up: on a state notification (`state_event`), the states; on the check
    /// interval (`tick`) or the state deadline, the states too (a slow step must not look like
    /// a silent plant), the clock's tick, a failed log, foreign nodes and the plant's death.
    fn on_wake(&mut self, state_event: bool, path_event: bool, tick: bool) -> CallbackProgression {
        if path_event {
            self.paths.drain_notifications();
            if let Err(e) = self.receive_paths() {
                self.failure = Some(e);
                return CallbackProgression::Stop;
            }
            return CallbackProgression::Continue;
        }
        if state_event {
            self.states.drain_notifications();
        }
        if let Err(e) = self.receive_states() {
            self.failure = Some(e);
            return CallbackProgression::Stop;
        }
        if state_event {
            return CallbackProgression::Continue;
        }
        let out = &mut self.outputs;
        self.core
            .on_tick(self.start.elapsed().as_secs_f64(), &mut |o| out.emit(o));
        self.check_log();
        if tick {
            self.check_bus();
        }
        CallbackProgression::Continue
    }

    /// Every state waiting, to the core (the plant's) or refused (anyone else's).
    fn receive_states(&mut self) -> Result<()> {
        while let Some((s, publisher)) = self.states.receive_from()? {
            let states = self.states;
            let now = self.now();
            let out = &mut self.outputs;
            match self.sources.classify(publisher, |id| states.owner_of(id)) {
                Origin::Plant => {
                    self.core.on_state(now, &s, &mut |o| out.emit(o));
                    if let Some(e) = self.core.take_error() {
                        eprintln!("kmpcd: controller error: {e}");
                    }
                }
                origin => {
                    if let Origin::Foreign { owner, first: true } = &origin {
                        report_foreign_publisher(owner.as_ref(), &self.config.bus);
                    }
                    self.core
                        .on_foreign_state(&s, StateSources::pid(&origin), &mut |o| out.emit(o))
                }
            }
        }
        Ok(())
    }

    /// Every reference path waiting: to the core from a node of an allowed kind
    /// (`[bus] reference_senders`), else a `foreign-reference` fault.
    fn receive_paths(&mut self) -> Result<()> {
        while let Some((path, publisher)) = self.paths.receive_from()? {
            let owner = self.paths.owner_of(publisher);
            let now = self.now();
            let out = &mut self.outputs;
            match owner {
                Some(o) if self.config.bus.allows_reference_node(&o.name) => {
                    self.core.on_reference(&path, &mut |o| out.emit(o))
                }
                owner => {
                    let pid = owner.as_ref().map_or(0, |o| o.pid);
                    eprintln!(
                        "kmpcd: fault foreign-reference: a reference path from {} is not taken \
                         (`bus.reference_senders` allows {:?})",
                        owner.map_or("a publisher that is gone".into(), |o| o.to_string()),
                        self.config.bus.reference_senders
                    );
                    self.core.report_fault(
                        IncidentKind::ForeignReference,
                        now,
                        f64::from(pid),
                        &mut |o| out.emit(o),
                    );
                }
            }
        }
        Ok(())
    }

    /// A failed log: a fault, once; the control goes on without it.
    fn check_log(&mut self) {
        if self.log_fault_reported {
            return;
        }
        let Some(why) = self.outputs.log.as_ref().and_then(|l| l.failure()) else {
            return;
        };
        self.log_fault_reported = true;
        eprintln!("kmpcd: {why}; the log ends at its last complete chunk, the control goes on");
        let dropped = self.outputs.log.as_ref().map_or(0, |l| l.dropped()) as f64;
        let now = self.now();
        let out = &mut self.outputs;
        self.core
            .report_fault(IncidentKind::LogFailed, now, dropped, &mut |o| out.emit(o));
    }

    /// What the watch thread found: foreign nodes on the services, the plant's death.
    fn check_bus(&mut self) {
        while let Some(owner) = self.watch.take_foreign() {
            let bus = &self.config.bus;
            eprintln!(
                "kmpcd: fault foreign-node: {owner} holds {:?} or {:?} without a port \
                 (its publisher was refused: the slot is taken)",
                bus.service_name(kmpc_bus::services::STATE),
                bus.service_name(kmpc_bus::services::COMMAND),
            );
            let now = self.now();
            let out = &mut self.outputs;
            self.core
                .on_foreign_node(now, owner.pid, &mut |o| out.emit(o));
        }
        if self.watch.take_dead() > 0 {
            let now = self.now();
            let out = &mut self.outputs;
            self.core.on_plant_dead(now, &mut |o| out.emit(o));
            // samples the dead plant left behind are not used
            let _ = self.states.discard_all();
        }
    }
}

/// The receiver of reference paths; a node that holds their one publisher slot but may not
/// send paths is warned about (it blocks those that may).
fn path_receiver(bus: &Bus, settings: &kmpc_bus::BusConfig) -> Result<Receiver<ReferencePath>> {
    let paths = bus.reference_path_receiver()?;
    for o in paths.publishers() {
        if !settings.allows_reference_node(&o.name) {
            eprintln!(
                "kmpcd: warning: {o} holds the publisher slot of {:?} but may not send \
                 reference paths (`bus.reference_senders` = {:?}): its paths are refused, and \
                 an allowed sender cannot publish until it is gone",
                settings.service_name(kmpc_bus::services::REFERENCE_PATH),
                settings.reference_senders
            );
        }
    }
    Ok(paths)
}

/// Says on stderr that the loop runs, and where.
fn say_ready(config: &DaemonConfig, log: Option<&LogWriter>) {
    let bus = &config.bus;
    eprintln!(
        "kmpcd: ready: states on {:?}, commands on {:?}, reference paths on {:?}{}",
        bus.service_name(kmpc_bus::services::STATE),
        bus.service_name(kmpc_bus::services::COMMAND),
        bus.service_name(kmpc_bus::services::REFERENCE_PATH),
        log.map(|l| format!(", log {}", l.path().display()))
            .unwrap_or_default()
    );
}

/// Runs the daemon until SIGINT or SIGTERM. `config_text` is logged as an attachment.
pub fn run(config: &DaemonConfig, config_text: &str) -> Result<RunSummary> {
    let (model, model_bytes) = load_model(config)?;
    if let Some(w) = super::tracker::model_warning(config, &model) {
        eprintln!("{w}");
    }
    let tracker = build_tracker(config, model)?;
    let mut core = Core::new(tracker, config.safety);
    let session = session_id();
    core.set_session(session);
    let ts = config.controller.ts;

    let bus = Bus::new(&config.bus, &config.bus.daemon_node_name())?;
    let states = bus.state_receiver()?;
    let paths = path_receiver(&bus, &config.bus)?;
    let plant_name = config.bus.plant_node_name();
    refuse_foreign_state_publishers(&states.publishers(), &plant_name, &config.bus)?;
    let mut outputs = Outputs::open(&bus)?;
    let header = log_header(
        config,
        config_text,
        model_bytes,
        session,
        core.tracker().reference_path(),
    );
    outputs.log = open_log(config, header)?;
    #[cfg(feature = "live")]
    {
        outputs.live = open_live(config, core.tracker().reference_path())?;
    }

    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("cannot create a WaitSet: {e:?}"))?;
    let deadline = Duration::from_secs_f64(config.safety.hold_after(ts));
    let state_guard = waitset
        .attach_deadline(states.listener(), deadline)
        .map_err(|e| anyhow!("cannot attach the state listener: {e:?}"))?;
    let path_guard = waitset
        .attach_notification(paths.listener())
        .map_err(|e| anyhow!("cannot attach the reference path listener: {e:?}"))?;
    let tick_guard = waitset
        .attach_interval(Duration::from_secs_f64(config.safety.check_period))
        .map_err(|e| anyhow!("cannot attach the check interval: {e:?}"))?;
    let watch = BusWatch::start(
        &config.bus,
        config.safety.detect_plant_death,
        Duration::from_secs_f64(config.safety.check_period),
    )?;
    // the loop's thread only: the helper threads are started (they keep the normal policy)
    super::sched::apply_realtime(&config.realtime)?;
    say_ready(config, outputs.log.as_ref());
    let mut daemon = Daemon {
        config,
        core,
        states: &states,
        paths: &paths,
        sources: StateSources::new(plant_name),
        watch,
        outputs,
        start: Instant::now(),
        log_fault_reported: false,
        failure: None,
    };
    loop {
        let result = waitset.wait_and_process_once(|id| {
            daemon.on_wake(
                id.has_event_from(&state_guard),
                id.has_event_from(&path_guard),
                id.has_event_from(&tick_guard),
            )
        });
        if let Some(e) = daemon.failure.take() {
            return Err(e);
        }
        match result {
            Ok(WaitSetRunResult::TerminationRequest) | Ok(WaitSetRunResult::Interrupt) => break,
            Ok(_) => {}
            Err(e) => bail!("the WaitSet failed: {e:?}"),
        }
    }
    let now = daemon.now();
    let out = &mut daemon.outputs;
    daemon.core.on_shutdown(now, &mut |o| out.emit(o));
    let mut summary = RunSummary {
        commands: daemon.core.commands(),
        faults: daemon.core.faults(),
        session,
        ..RunSummary::default()
    };
    daemon.outputs.finish(&mut summary)?;
    Ok(summary)
}
