//! `kmpc replay --verify`: the logged inputs of a daemon run fed through the daemon's own
//! [`Core`], and what it emits compared with what the log holds.
//!
//! The core's inputs are read back from the log: every state as received (accepted or not),
//! and the clock ticks, the plant's death, foreign nodes and the shutdown at the instants their
//! incidents were logged. A tick leaves a record only when it does something, so replaying the
//! ticks of the logged stale faults is replaying every tick that mattered. The instant of an
//! input is rebuilt from the value its incident logged (the seconds since the last state) on the
//! replay's own clock, whose states are at their log times. A state whose logged record is
//! followed by a `foreign-publisher` fault went to [`Core::on_foreign_state`], as in the loop.
//!
//! Then every command, state verdict, controller step (its report without the timings),
//! reference point and incident the core emits is compared, in order, with the log's:
//! bit for bit, except for what depends on the wall clock (an incident's idle time and the
//! stamp of a command that answers no state, within 1 ms). A log cut short is compared up to
//! where it ends, and a log with gaps up to its first.
//!
//! Before the mismatches it says who wrote the log against who re-runs it ([`provenance`]):
//! only the controller that wrote a log can reproduce its commands bit for bit.
use anyhow::{Context, Result};
use kmpc_bus::messages::{Command, REFERENCE_PATH_POINTS, ReferencePath, ReferencePoint};
use kmpcd::config::DaemonConfig;
use kmpcd::core::{Core, Output};
use kmpcd::incident::{Incident, IncidentKind};
use kmpcd::log::reader::{LogContents, LogGap, Stamp};
use kmpcd::log::record::{LoggedState, ReferenceUpdateRecord};
use kmpcd::log::{BUILD_METADATA, BuildIdentity, CONFIG_ATTACHMENT, MODEL_ATTACHMENT};
use kmpcd::tracker::build_tracker;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;

/// Tolerance on what the wall clock sets: idle times (s) and estimated stamps (ns).
const IDLE_TOLERANCE: f64 = 1e-3;
const STAMP_TOLERANCE_NS: u64 = 1_000_000;

/// Who wrote the log against who re-runs it: the first thing `--verify` says, since only the
/// controller that wrote a log can reproduce its commands bit for bit.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Provenance {
    /// The log's kmpcd version: from its `kmpc.build` record, else its `kmpcd` metadata, else
    /// its MCAP header's `library`; `None` when it records none.
    pub log_version: Option<String>,
    /// The log's build identity (logs before the `kmpc.build` record have none).
    pub log_build: Option<String>,
    /// The log's controller fingerprint (logs before the `kmpc.build` record have none).
    pub log_controller: Option<String>,
    /// This program's version.
    pub version: String,
    /// This program's build identity.
    pub build: String,
    /// This program's controller fingerprint.
    pub controller: String,
    /// Whether the versions are equal (`None`: the log records no version).
    pub same_version: Option<bool>,
    /// Whether the controllers are the same (`None`: the log records no fingerprint).
    pub same_controller: Option<bool>,
    /// All of it in a sentence.
    pub notice: String,
}

/// Compares the log's writer with this program ([`Provenance`]).
pub fn provenance(log: &LogContents) -> Provenance {
    let here = BuildIdentity::current();
    let recorded = log
        .metadata
        .get(BUILD_METADATA)
        .and_then(BuildIdentity::from_metadata);
    let log_version = recorded
        .as_ref()
        .map(|b| b.version.clone())
        .or_else(|| {
            log.metadata
                .get("kmpcd")
                .and_then(|m| m.get("version"))
                .cloned()
        })
        .or_else(|| {
            log.library
                .as_deref()
                .and_then(|l| l.strip_prefix("kmpcd "))
                .map(str::to_string)
        });
    let same_version = log_version.as_ref().map(|v| *v == here.version);
    let same_controller = recorded.as_ref().map(|b| b.controller == here.controller);
    let writer = match (&log_version, &recorded) {
        (Some(v), Some(b)) => format!(
            "the log was written by kmpcd {v} (controller {})",
            b.controller
        ),
        (Some(v), None) => {
            format!("the log was written by kmpcd {v} (no controller fingerprint recorded)")
        }
        (None, _) => "the log records no kmpcd version".to_string(),
    };
    let this = format!(
        "this is kmpc {} (controller {})",
        here.version, here.controller
    );
    let verdict = match (&recorded, same_controller) {
        (Some(_), Some(true)) => format!(
            "the same controller{}: its commands should reproduce bit for bit",
            if same_version == Some(false) {
                ", another version"
            } else {
                ""
            }
        ),
        (Some(b), _) => {
            let mut why = Vec::new();
            if b.controller_defaults != here.controller_defaults {
                why.push("its defaults differ");
            }
            if b.controller_behaviour != here.controller_behaviour {
                why.push("it computes differently");
            }
            format!(
                "another controller{}{}: its commands are not expected to reproduce bit for bit",
                if same_version == Some(true) {
                    " at the same version"
                } else {
                    ""
                },
                if why.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", why.join("; "))
                }
            )
        }
        (None, _) => format!(
            "probably an older controller{}: its commands are not expected to reproduce bit for \
             bit",
            if same_version == Some(true) {
                " (the same version number, but before fingerprints were recorded the \
                 controller changed within a version)"
            } else {
                ""
            }
        ),
    };
    let notice = format!("{writer}; {this}: {verdict}");
    Provenance {
        log_build: recorded.as_ref().map(|b| b.build.clone()),
        log_controller: recorded.as_ref().map(|b| b.controller.clone()),
        log_version,
        version: here.version.clone(),
        build: here.build.clone(),
        controller: here.controller.clone(),
        same_version,
        same_controller,
        notice,
    }
}

/// What mismatches mean, given who wrote the log.
pub fn explain_mismatches(p: &Provenance) -> String {
    match (p.same_controller, p.same_version) {
        (Some(true), _) => format!(
            "the log was written by the same controller (kmpcd {}, controller {}): the \
             mismatches are not explained by a controller change; the controller is not \
             deterministic here, or the machine rounds differently",
            p.log_version.as_deref().unwrap_or("?"),
            p.controller
        ),
        (Some(false), _) => "the log was written by another controller: the mismatches are \
                             expected; re-record the run with this kmpcd to verify it"
            .to_string(),
        (None, Some(true)) => format!(
            "the versions are equal ({}), but the log records no controller fingerprint: the \
             mismatches are likely a controller change within that version; re-record the run \
             with this kmpcd to verify it",
            p.version
        ),
        (None, _) => "the log was written by an older kmpcd (no controller fingerprint): the \
                      mismatches are likely its older controller; re-record the run with this \
                      kmpcd to verify it"
            .to_string(),
    }
}

/// The result of `--verify`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Verification {
    /// Who wrote the log against this program; said before the mismatches.
    pub provenance: Provenance,
    /// Control commands compared.
    pub commands_checked: usize,
    /// Controller steps whose report was compared (timing fields excluded).
    pub steps_checked: usize,
    /// Differences found (the first few are listed).
    pub mismatches: usize,
    /// The first differences.
    pub first_mismatches: Vec<String>,
    /// Controller resets replayed.
    pub resets: usize,
    /// Switches to a reference path sent at run time, replayed.
    pub reference_switches: usize,
    /// True when every control command and step report was reproduced.
    pub passed: bool,
    /// With mismatches: what they mean given [`Verification::provenance`].
    pub explanation: Option<String>,
    /// The log's gaps that lost messages ([`kmpcd::log::LogGap::describe`]): the re-run
    /// stops at the first, since the core cannot be fed the states it lost.
    pub gaps: Vec<String>,
    /// With gaps: what was not re-run.
    pub unverified: Option<String>,
}

/// One input of the core, read back from the log.
#[derive(Debug, Clone, Copy)]
enum Input<'a> {
    /// A state at its log time.
    State(&'a LoggedState, u64),
    /// A state of a foreign publisher (pid).
    Foreign(&'a LoggedState, i32),
    /// A clock tick `idle` s after the last state (a stale hold or stop).
    Tick(f64),
    /// The plant's node was found dead `idle` s after the last state.
    PlantDead(f64),
    /// A foreign node (pid) at a log time.
    ForeignNode(i32, u64),
    /// A fault reported from outside the step (the log failed) at a log time.
    Reported(IncidentKind, f64, u64),
    /// The shutdown at a log time.
    Shutdown(u64),
}

/// What the core emitted, owned.
#[derive(Debug, Clone)]
enum Emitted {
    State(u64, bool),
    Command(Command),
    Step(Value, ReferencePoint),
    Incident(Incident),
}

/// The log's records in the order they were written.
enum Record<'a> {
    State(&'a LoggedState),
    Incident(&'a Incident),
}

/// The inputs of the core, in order, from the log's states and incidents.
fn inputs(log: &LogContents) -> Vec<Input<'_>> {
    let mut records: Vec<(Stamp, Record)> = Vec::new();
    records.extend(log.states.iter().map(|(t, s)| (*t, Record::State(s))));
    records.extend(log.incidents.iter().map(|(t, i)| (*t, Record::Incident(i))));
    records.sort_by_key(|(t, _)| t.seq);
    let mut out = Vec::with_capacity(log.states.len());
    for (n, (t, r)) in records.iter().enumerate() {
        match r {
            Record::State(s) => match records.get(n + 1) {
                Some((_, Record::Incident(i)))
                    if i.kind == IncidentKind::ForeignPublisher
                        && i.state_sequence == s.msg.sequence
                        && !s.accepted =>
                {
                    out.push(Input::Foreign(s, i.value as i32))
                }
                _ => out.push(Input::State(s, t.log_ns)),
            },
            Record::Incident(i) => match i.kind {
                IncidentKind::StaleHold | IncidentKind::StaleStop => out.push(Input::Tick(i.value)),
                IncidentKind::PlantDied => out.push(Input::PlantDead(i.value)),
                IncidentKind::ForeignNode => out.push(Input::ForeignNode(i.value as i32, t.log_ns)),
                IncidentKind::Shutdown => out.push(Input::Shutdown(t.log_ns)),
                // the rest are what the core says about a state (or a foreign state's fault,
                // which came with its state): outputs, not inputs
                IncidentKind::NonFiniteState
                | IncidentKind::OutOfOrderState
                | IncidentKind::ImplausibleJump
                | IncidentKind::ForeignPublisher
                | IncidentKind::NonFiniteCommand
                | IncidentKind::CommandClamped
                | IncidentKind::ControllerError
                | IncidentKind::SessionStart
                | IncidentKind::PlantFinished
                | IncidentKind::ControllerReset
                | IncidentKind::ReferenceRefused
                | IncidentKind::ReferenceSwitched
                | IncidentKind::StateResumed => {}
                kind => out.push(Input::Reported(kind, i.value, t.log_ns)),
            },
        }
    }
    out
}

/// A step report as compared: through the log's text form, without the timings.
fn step_value(report: &apst_mpc::StepReport) -> Result<Value> {
    Ok(serde_json::to_value(report.without_timing())?)
}

/// Feeds the reference paths that arrived after the commands the core has published so far
/// (module docs).
fn feed_paths<'a>(
    core: &mut Core,
    paths: &mut std::iter::Peekable<impl Iterator<Item = &'a (Stamp, ReferenceUpdateRecord)>>,
    sink: &mut impl FnMut(Output),
) {
    while let Some((_, u)) = paths.next_if(|(_, u)| u.commands <= core.commands()) {
        // a path came in one message; a log that claims more points gets the message's
        // worth with its own length, which the core refuses as the daemon would have
        let n = u.points.len().min(REFERENCE_PATH_POINTS);
        let Some(mut msg) = ReferencePath::from_points(u.stamp_ns, u.sequence, &u.points[..n])
        else {
            continue;
        };
        msg.len = u.points.len() as u64;
        core.on_reference(&msg, sink);
    }
}

/// Feeds the inputs, and the reference paths among them, through `core`; returns what it
/// emitted.
fn rerun(
    core: &mut Core,
    inputs: &[Input],
    resumed: &[f64],
    paths: &[(Stamp, ReferenceUpdateRecord)],
) -> Result<Vec<Emitted>> {
    let mut emitted = Vec::new();
    let mut failure = None;
    let mut sink = |o: Output| match o {
        Output::State { msg, accepted } => emitted.push(Emitted::State(msg.sequence, accepted)),
        Output::Command(c) => emitted.push(Emitted::Command(c)),
        Output::Step {
            report, reference, ..
        } => match step_value(report) {
            Ok(v) => emitted.push(Emitted::Step(v, reference)),
            Err(e) => failure = Some(e),
        },
        Output::Incident(i) => emitted.push(Emitted::Incident(i)),
        // the plan follows from the step, whose report is compared; a path's verdict, from
        // its incident and the steps' reference points
        Output::Plan { .. } | Output::ReferenceUpdate { .. } => {}
    };
    // the replay's clock: states at their log times (s since the first), the rest after the
    // last state by the idle time their incident logged
    let first_ns = inputs
        .iter()
        .find_map(|i| match i {
            Input::State(_, ns) => Some(*ns),
            _ => None,
        })
        .unwrap_or(0);
    let at = |ns: u64| ns.saturating_sub(first_ns) as f64 * 1e-9;
    let (mut last_state_at, mut last_state_ns) = (0.0, first_ns);
    let mut resumed = resumed.iter();
    let mut stale = false;
    let mut paths = paths.iter().peekable();
    for input in inputs {
        feed_paths(core, &mut paths, &mut sink);
        match *input {
            Input::State(s, ns) => {
                // a state after a stale episode resumes it: its instant is the one whose idle
                // time the log recorded (`state-resumed`), so that the value is reproduced
                let now = match (stale, s.accepted) {
                    (true, true) => match resumed.next() {
                        Some(idle) => last_state_at + idle,
                        None => at(ns),
                    },
                    _ => at(ns),
                }
                .max(last_state_at);
                core.on_state(now, &s.msg, &mut sink);
                if s.accepted {
                    stale = false;
                    last_state_at = now;
                    last_state_ns = ns;
                }
            }
            Input::Foreign(s, pid) => core.on_foreign_state(&s.msg, pid, &mut sink),
            Input::Tick(idle) => {
                stale = true;
                core.on_tick(last_state_at + idle, &mut sink);
            }
            Input::PlantDead(idle) => {
                stale = false;
                core.on_plant_dead(last_state_at + idle, &mut sink);
            }
            Input::ForeignNode(pid, ns) => {
                let now = last_state_at + at(ns.max(last_state_ns)) - at(last_state_ns);
                core.on_foreign_node(now, pid, &mut sink);
            }
            Input::Reported(kind, value, ns) => {
                let now = last_state_at + at(ns.max(last_state_ns)) - at(last_state_ns);
                core.report_fault(kind, now, value, &mut sink);
            }
            Input::Shutdown(ns) => {
                let now = last_state_at + at(ns.max(last_state_ns)) - at(last_state_ns);
                core.on_shutdown(now, &mut sink);
            }
        }
    }
    feed_paths(core, &mut paths, &mut sink);
    if let Some(e) = failure {
        return Err(e);
    }
    Ok(emitted)
}

/// Whether an incident's value depends on the wall clock (an idle time).
fn timed(kind: IncidentKind) -> bool {
    matches!(
        kind,
        IncidentKind::StaleHold
            | IncidentKind::StaleStop
            | IncidentKind::PlantDied
            | IncidentKind::StateResumed
    )
}

fn same_bits(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits()
}

/// Compares one command; `None` when equal.
fn command_difference(logged: &Command, rerun: &Command) -> Option<String> {
    let answers_a_state = logged.stamp_ns == rerun.stamp_ns;
    let stamp_ok =
        answers_a_state || logged.stamp_ns.abs_diff(rerun.stamp_ns) <= STAMP_TOLERANCE_NS;
    let equal = stamp_ok
        && logged.sequence == rerun.sequence
        && logged.state_sequence == rerun.state_sequence
        && logged.mode == rerun.mode
        && logged.flags == rerun.flags
        && logged.session == rerun.session
        && same_bits(logged.v, rerun.v)
        && same_bits(logged.delta, rerun.delta);
    (!equal).then(|| {
        format!(
            "state {}: logged command {} ({:e}, {:e}, mode {}, flags {}), re-run gives {} ({:e}, \
             {:e}, mode {}, flags {})",
            logged.state_sequence,
            logged.sequence,
            logged.v,
            logged.delta,
            logged.mode,
            logged.flags,
            rerun.sequence,
            rerun.v,
            rerun.delta,
            rerun.mode,
            rerun.flags
        )
    })
}

fn incident_difference(logged: &Incident, rerun: &Incident) -> Option<String> {
    let value_ok = if timed(logged.kind) {
        (logged.value - rerun.value).abs() <= IDLE_TOLERANCE
    } else {
        same_bits(logged.value, rerun.value) || (logged.value.is_nan() && rerun.value.is_nan())
    };
    let stamp_ok = logged.stamp_ns.abs_diff(rerun.stamp_ns) <= STAMP_TOLERANCE_NS;
    let equal = logged.kind == rerun.kind
        && logged.state_sequence == rerun.state_sequence
        && value_ok
        && stamp_ok;
    (!equal).then(|| {
        format!(
            "state {}: logged {} (value {}), re-run gives {} at state {} (value {})",
            logged.state_sequence,
            logged.kind.name(),
            logged.value,
            rerun.kind.name(),
            rerun.state_sequence,
            rerun.value
        )
    })
}

/// Re-runs the daemon's core on the log (module docs). A log with gaps that lost messages
/// ([`LogContents::gaps`]) is re-run up to its first: after it the core would be fed a run
/// with states missing, which the daemon never saw; the gaps and what was not re-run are in
/// the result.
pub fn verify(log: &LogContents) -> Result<Verification> {
    let lossy: Vec<&LogGap> = log.gaps.iter().filter(|g| g.lost_messages()).collect();
    let Some(first) = lossy.first() else {
        return verify_contents(log);
    };
    let mut v = verify_contents(&before_gap(log, first))?;
    v.gaps = lossy.iter().map(|g| g.describe()).collect();
    v.unverified = Some(format!(
        "re-run up to the first of {} gaps ({}){}; the rest of the log is not verified",
        lossy.len(),
        first.place(),
        first
            .robot_time
            .0
            .map_or(String::new(), |t| format!(", robot time {t:.3} s"))
    ));
    Ok(v)
}

/// What the log holds before `gap`: the messages written before it, as a log cut there.
fn before_gap(log: &LogContents, gap: &LogGap) -> LogContents {
    let keep = |s: &Stamp| gap.last_before.is_some_and(|b| s.seq <= b.seq);
    let mut part = log.clone();
    part.states.retain(|(s, _)| keep(s));
    part.commands.retain(|(s, _)| keep(s));
    part.references.retain(|(s, _)| keep(s));
    part.steps.retain(|(s, _)| keep(s));
    part.incidents.retain(|(s, _)| keep(s));
    part.reference_updates.retain(|(s, _)| keep(s));
    part.gaps.clear();
    part.truncated = Some(format!("cut at the gap at {}", gap.place()));
    part
}

/// The daemon's core built from the configuration and model attached to the log, fed the
/// log's inputs: what it emits.
fn rerun_log(log: &LogContents) -> Result<Vec<Emitted>> {
    let text = log
        .attachment_text(CONFIG_ATTACHMENT)
        .context("the log has no configuration attachment")?;
    let config =
        DaemonConfig::from_toml(&text, Path::new("/")).context("the attached configuration")?;
    let model_bytes = log
        .attachments
        .get(MODEL_ATTACHMENT)
        .context("the log has no model attachment")?;
    let model = koopman::format::from_bytes(model_bytes).context("the attached model")?;
    let mut core = Core::new(build_tracker(&config, model)?, config.safety);
    if let Some(session) = log
        .metadata
        .get("kmpcd")
        .and_then(|m| m.get("session"))
        .and_then(|s| s.parse::<u64>().ok())
    {
        core.set_session(session);
    }
    let resumed: Vec<f64> = log
        .incidents
        .iter()
        .filter(|(_, i)| i.kind == IncidentKind::StateResumed)
        .map(|(_, i)| i.value)
        .collect();
    rerun(&mut core, &inputs(log), &resumed, &log.reference_updates)
}

/// [`verify`] on a log without gaps (or one cut at its first).
fn verify_contents(log: &LogContents) -> Result<Verification> {
    let rerun = Rerun::of(rerun_log(log)?);
    let mut v = Verification {
        provenance: provenance(log),
        ..Verification::default()
    };
    let cut = log.truncated.is_some();
    // counts: a log cut short may end before the last outputs of its last input
    let counts = |v: &mut Verification, what: &str, logged: usize, rerun: usize| {
        if logged != rerun && !(cut && logged < rerun) {
            note(
                v,
                format!("the log has {logged} {what}, the re-run gives {rerun}"),
            );
        }
    };
    counts(&mut v, "states", log.states.len(), rerun.states.len());
    counts(&mut v, "commands", log.commands.len(), rerun.commands.len());
    counts(
        &mut v,
        "controller steps",
        log.steps.len(),
        rerun.steps.len(),
    );
    counts(
        &mut v,
        "incidents",
        log.incidents.len(),
        rerun.incidents.len(),
    );
    compare_states(&mut v, log, &rerun.states);
    for ((_, logged), rerun) in log.commands.iter().zip(&rerun.commands) {
        v.commands_checked += 1;
        if let Some(d) = command_difference(logged, rerun) {
            note(&mut v, d);
        }
    }
    compare_steps(&mut v, log, &rerun.steps)?;
    for ((_, logged), rerun) in log.incidents.iter().zip(&rerun.incidents) {
        if let Some(d) = incident_difference(logged, rerun) {
            note(&mut v, d);
        }
    }
    let count = |kind: IncidentKind| rerun.incidents.iter().filter(|i| i.kind == kind).count();
    v.resets = count(IncidentKind::ControllerReset);
    v.reference_switches = count(IncidentKind::ReferenceSwitched);
    v.passed = v.mismatches == 0 && v.commands_checked > 0;
    if v.mismatches > 0 {
        v.explanation = Some(explain_mismatches(&v.provenance));
    }
    Ok(v)
}

/// One mismatch more; the first five are kept in words.
fn note(v: &mut Verification, what: String) {
    v.mismatches += 1;
    if v.first_mismatches.len() < 5 {
        v.first_mismatches.push(what);
    }
}

/// What the re-run emitted, by kind.
struct Rerun {
    states: Vec<(u64, bool)>,
    commands: Vec<Command>,
    steps: Vec<(Value, ReferencePoint)>,
    incidents: Vec<Incident>,
}

impl Rerun {
    fn of(emitted: Vec<Emitted>) -> Self {
        let mut r = Rerun {
            states: vec![],
            commands: vec![],
            steps: vec![],
            incidents: vec![],
        };
        for e in emitted {
            match e {
                Emitted::State(seq, accepted) => r.states.push((seq, accepted)),
                Emitted::Command(c) => r.commands.push(c),
                Emitted::Step(s, p) => r.steps.push((s, p)),
                Emitted::Incident(i) => r.incidents.push(i),
            }
        }
        r
    }
}

/// Each logged state against the re-run's: the same sequence, accepted or rejected alike.
fn compare_states(v: &mut Verification, log: &LogContents, states: &[(u64, bool)]) {
    for ((_, logged), (seq, accepted)) in log.states.iter().zip(states) {
        if logged.msg.sequence != *seq || logged.accepted != *accepted {
            note(
                v,
                format!(
                    "state {}: logged {}, re-run {} state {seq}",
                    logged.msg.sequence,
                    if logged.accepted {
                        "accepted"
                    } else {
                        "rejected"
                    },
                    if *accepted { "accepts" } else { "rejects" },
                ),
            );
        }
    }
}

/// Each logged controller step and reference point against the re-run's.
fn compare_steps(
    v: &mut Verification,
    log: &LogContents,
    steps: &[(Value, ReferencePoint)],
) -> Result<()> {
    for (((_, logged), (_, reference)), (rerun, rerun_reference)) in
        log.steps.iter().zip(&log.references).zip(steps)
    {
        v.steps_checked += 1;
        let logged_value = step_value(&logged.report)?;
        if &logged_value != rerun {
            note(
                v,
                format!(
                    "state {}: logged step {logged_value} differs from the re-run {rerun}",
                    logged.state_sequence
                ),
            );
        }
        if reference != rerun_reference {
            note(
                v,
                format!(
                    "state {}: logged reference point {} differs from the re-run's {}",
                    logged.state_sequence, reference.sequence, rerun_reference.sequence
                ),
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_fixture(name: &str) -> LogContents {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/fixtures")
            .join(name);
        kmpcd::log::read(&path).unwrap()
    }

    fn fixture() -> LogContents {
        read_fixture("faults-2026-12-25.mcap")
    }

    /// The log that kmpcd of 2026-12-25 wrote (tests/fixtures/make_fault_log.py): every
    /// rule of the core once (a non-finite and an out-of-order state, two stale episodes with
    /// a hold, a stop and resets, the plant's last state, the shutdown), re-run through
    /// today's core: the same commands, verdicts, steps and incidents.
    #[test]
    fn the_log_of_an_earlier_daemon_verifies_through_the_core() {
        let log = fixture();
        let v = verify(&log).unwrap();
        assert!(v.passed, "{v:#?}");
        assert_eq!(v.commands_checked, log.commands.len());
        assert_eq!(v.commands_checked, 54);
        assert_eq!(v.steps_checked, 48);
        assert_eq!(v.resets, 2);
    }

    /// The same run written by kmpcd of commit 1b07cd5, whose controller has since changed
    /// (the bilinear model's expansion along the plan): its control commands no longer
    /// reproduce (the first mismatches are control commands, not the core's holds or stops).
    #[test]
    fn a_log_of_an_older_controller_fails_at_its_control_commands() {
        let log = read_fixture("main-1b07cd5-faults.mcap");
        let v = verify(&log).unwrap();
        assert!(!v.passed);
        assert_eq!(v.commands_checked, 54);
        assert!(
            v.first_mismatches.iter().all(|m| m.contains("mode 0")),
            "{v:#?}"
        );
    }

    #[test]
    fn a_changed_verdict_hold_or_missing_incident_in_the_fixture_is_caught() {
        let log = fixture();
        let mut held = log.clone();
        let i = held
            .commands
            .iter()
            .position(|(_, c)| c.mode == kmpc_bus::messages::CommandMode::Stop as u64)
            .unwrap();
        held.commands[i].1.v = 0.1;
        let v = verify(&held).unwrap();
        assert!(!v.passed);
        assert!(v.first_mismatches[0].contains("mode 2"), "{v:?}");

        let mut no_fault = log.clone();
        let i = no_fault
            .incidents
            .iter()
            .position(|(_, i)| i.kind == IncidentKind::NonFiniteState)
            .unwrap();
        no_fault.incidents.remove(i);
        assert!(!verify(&no_fault).unwrap().passed);
    }

    #[test]
    fn a_foreign_state_is_replayed_as_the_loop_handles_it() {
        let mut log = fixture();
        // an intruder's state and its fault, between two of the plant's states, as the
        // daemon's loop logs them
        let (t, _) = log.states[3];
        let foreign = LoggedState {
            msg: kmpc_bus::messages::RobotState {
                sequence: 1_000_000_000,
                x: 5.0,
                y: -5.0,
                ..Default::default()
            },
            accepted: false,
        };
        let renumber = |log: &mut LogContents, from: u32, by: u32| {
            for s in log.states.iter_mut().map(|(t, _)| t) {
                if s.seq >= from {
                    s.seq += by;
                }
            }
            for s in log.commands.iter_mut().map(|(t, _)| t) {
                if s.seq >= from {
                    s.seq += by;
                }
            }
            for s in log.incidents.iter_mut().map(|(t, _)| t) {
                if s.seq >= from {
                    s.seq += by;
                }
            }
            for s in log.steps.iter_mut().map(|(t, _)| t) {
                if s.seq >= from {
                    s.seq += by;
                }
            }
            for s in log.references.iter_mut().map(|(t, _)| t) {
                if s.seq >= from {
                    s.seq += by;
                }
            }
        };
        // room for two records just before the plant's fourth state
        renumber(&mut log, t.seq, 2);
        log.states.insert(
            3,
            (
                Stamp {
                    seq: t.seq,
                    log_ns: t.log_ns,
                },
                foreign,
            ),
        );
        let fault = Incident {
            kind: IncidentKind::ForeignPublisher,
            stamp_ns: 0,
            state_sequence: 1_000_000_000,
            value: 4242.0,
        };
        let at = log
            .incidents
            .iter()
            .position(|(s, _)| s.seq > t.seq)
            .unwrap();
        log.incidents.insert(
            at,
            (
                Stamp {
                    seq: t.seq + 1,
                    log_ns: t.log_ns,
                },
                fault,
            ),
        );
        let v = verify(&log).unwrap();
        // the fault count in the later steps' status is not logged, so the steps still match
        assert!(v.passed, "{v:#?}");
        // without its fault record, the same state is one the core itself would take
        let mut unexplained = log.clone();
        unexplained.incidents.remove(at);
        assert!(!verify(&unexplained).unwrap().passed);
    }
}
