//! The daemon's logic without the bus: validation of each state, the control step, the
//! watchdog, plant loss, and what to publish and log. The loop in [`super::run`] feeds it
//! states and clock ticks and forwards its [`Output`]s; tests drive it directly with an
//! injected clock.
//!
//! Rules (each fault is reported as an [`Incident`]):
//! * a state with a non-finite `X, Y, θ` or time, or whose sequence or time does not increase,
//!   is rejected and answered with the last safe command (mode `Hold`);
//! * no accepted state for `hold_after_periods · Ts`: the last safe command is held; for
//!   `stop_after`: a stop (`v = 0`, steering held);
//! * the plant died: a stop; the next state starts a new session (controller reset);
//! * every published command is finite and inside the input box (clamped otherwise);
//! * a heading may come continuous or wrapped to (−π, π]: it is made continuous before the
//!   controller sees it ([`sim::ContinuousHeading`], restarted with each session);
//! * a reference path sent at run time is checked when it arrives ([`reference`]): refused
//!   with a reason (the old reference stays), or switched to at the next accepted state.
use super::config::SafetyConfig;
use super::incident::{Incident, IncidentKind};
use super::tracker::{Tracker, reference_message, status_message};
use apst_mpc::{PlanView, StepReport};
use kmpc_bus::messages::{
    COMMAND_FLAG_CLAMPED, COMMAND_FLAG_SOLVED, Command, CommandMode, ControllerStatus,
    REFERENCE_PATH_POINTS, ReferencePath, ReferencePoint, RobotState, STATE_FLAG_LAST,
};
use sim::{ContinuousHeading, InputLimits, ReferenceTrajectory, State};

pub mod reference;

/// Something to publish and/or log.
#[derive(Debug, Clone, Copy)]
pub enum Output<'a> {
    /// A state as received; `accepted` false when it was rejected.
    State {
        /// The message.
        msg: &'a RobotState,
        /// Whether it reached the controller.
        accepted: bool,
    },
    /// A control step: the report, the reference point of the step and the bus status.
    Step {
        /// The controller's report.
        report: &'a StepReport,
        /// Reference point `k`.
        reference: ReferencePoint,
        /// The status message.
        status: ControllerStatus,
    },
    /// A command to publish.
    Command(Command),
    /// A fault or an event.
    Incident(Incident),
    /// A reference path that arrived, with the verdict (before its incident, and before the
    /// switch, which comes at the next accepted state).
    ReferenceUpdate {
        /// The path's sequence number (its sender's).
        sequence: u64,
        /// The sender's stamp (ns).
        stamp_ns: u64,
        /// Commands published before it arrived: where a replay feeds it back.
        commands: u64,
        /// Its points `[t, X, Y]` (empty when its length was out of range).
        points: &'a [[f64; 3]],
        /// Why it was refused; `None` when it was taken.
        refused: Option<&'a str>,
    },
    /// The plan of this step's solve (after its [`Output::Step`]).
    Plan {
        /// Plant clock of the step (ns).
        stamp_ns: u64,
        /// The plan.
        plan: PlanView<'a>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Staleness {
    Fresh,
    Held,
    Stopped,
}

/// The daemon's state machine (module docs).
pub struct Core {
    tracker: Tracker,
    safety: SafetyConfig,
    hold_after: f64,
    ts: f64,
    limits: InputLimits,
    running: bool,
    last_sequence: Option<u64>,
    last_time: f64,
    last_state_at: f64,
    last_stamp_ns: u64,
    last_safe: [f64; 2],
    stale: Staleness,
    command_sequence: u64,
    step_sequence: u64,
    faults: u64,
    session: u64,
    last_error: Option<String>,
    heading: ContinuousHeading,
    /// A reference path taken, waiting for the next step, and its sequence number.
    pending_reference: Option<(ReferenceTrajectory, u64)>,
}

impl Core {
    /// A core around `tracker` with the safety rules of `safety`.
    pub fn new(tracker: Tracker, safety: SafetyConfig) -> Self {
        let ts = tracker.controller().config().ts;
        let limits = tracker.controller().config().limits;
        Self {
            tracker,
            hold_after: safety.hold_after(ts),
            ts,
            safety,
            limits,
            running: false,
            last_sequence: None,
            last_time: f64::NEG_INFINITY,
            last_state_at: 0.0,
            last_stamp_ns: 0,
            last_safe: [0.0; 2],
            stale: Staleness::Fresh,
            command_sequence: 0,
            step_sequence: 0,
            faults: 0,
            session: 0,
            last_error: None,
            heading: ContinuousHeading::new(),
            pending_reference: None,
        }
    }

    /// Sets the daemon instance written into every command ([`Command::session`]).
    pub fn set_session(&mut self, session: u64) {
        self.session = session;
    }

    /// A fault found outside the control step (the log failed): counted and reported at the
    /// last state's stamp, without a command.
    pub fn report_fault(
        &mut self,
        kind: IncidentKind,
        now: f64,
        value: f64,
        out: &mut impl FnMut(Output),
    ) {
        let stamp = self.estimated_stamp(now);
        let seq = self.last_sequence.unwrap_or(0);
        self.incident(kind, stamp, seq, value, out);
    }

    /// The message of the last `controller-error` fault, once (for the loop to print: the
    /// core does no I/O).
    pub fn take_error(&mut self) -> Option<String> {
        self.last_error.take()
    }

    /// Faults so far.
    pub fn faults(&self) -> u64 {
        self.faults
    }

    /// Commands published so far.
    pub fn commands(&self) -> u64 {
        self.command_sequence
    }

    /// True while a session of states is running (not finished, not lost).
    pub fn is_running(&self) -> bool {
        self.running
    }

    /// The tracker.
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    fn incident(
        &mut self,
        kind: IncidentKind,
        stamp_ns: u64,
        state_sequence: u64,
        value: f64,
        out: &mut impl FnMut(Output),
    ) {
        if kind.is_fault() {
            self.faults += 1;
        }
        out(Output::Incident(Incident {
            kind,
            stamp_ns,
            state_sequence,
            value,
        }));
    }

    fn command(
        &mut self,
        mode: CommandMode,
        u: [f64; 2],
        stamp_ns: u64,
        state_sequence: u64,
        flags: u64,
        out: &mut impl FnMut(Output),
    ) {
        debug_assert!(self.limits.contains(&sim::Input::new(u[0], u[1]), 1e-12));
        out(Output::Command(Command {
            stamp_ns,
            sequence: self.command_sequence,
            state_sequence,
            v: u[0],
            delta: u[1],
            mode: mode as u64,
            flags,
            session: self.session,
        }));
        self.command_sequence += 1;
    }

    fn stop_input(&self) -> [f64; 2] {
        [0.0, self.last_safe[1]]
    }

    /// The last state's stamp plus the time since it (just the stamp outside a session, so
    /// that a finished run's last records do not depend on the wall clock).
    fn estimated_stamp(&self, now: f64) -> u64 {
        if !self.running {
            return self.last_stamp_ns;
        }
        let idle = (now - self.last_state_at).max(0.0);
        self.last_stamp_ns.saturating_add((idle * 1e9) as u64)
    }

    fn reset_tracker(&mut self, stamp_ns: u64, sequence: u64, out: &mut impl FnMut(Output)) {
        if self.tracker.has_stepped() {
            self.tracker.reset();
            self.incident(IncidentKind::ControllerReset, stamp_ns, sequence, 0.0, out);
        }
    }

    /// How far (s) the state's time, or its sequence times `Ts`, runs ahead of the last
    /// accepted state's beyond the daemon's own clock, when that is more than
    /// `safety.max_jump`.
    fn jump_ahead(&self, now: f64, s: &RobotState) -> Option<f64> {
        let last = self.last_sequence?;
        let elapsed = (now - self.last_state_at).max(0.0);
        let by_time = s.time - self.last_time - elapsed;
        let by_sequence = s.sequence.saturating_sub(last) as f64 * self.ts - elapsed;
        let ahead = by_time.max(by_sequence);
        (ahead > self.safety.max_jump).then_some(ahead)
    }

    /// A state sample arrived at `now` (s, monotonic).
    pub fn on_state(&mut self, now: f64, s: &RobotState, out: &mut impl FnMut(Output)) {
        if !self.running {
            self.start_session(now, s, out);
        }
        if let Some((kind, value)) = self.rejection(now, s) {
            out(Output::State {
                msg: s,
                accepted: false,
            });
            self.incident(kind, s.stamp_ns, s.sequence, value, out);
            let u = self.last_safe;
            self.command(CommandMode::Hold, u, s.stamp_ns, s.sequence, 0, out);
            return;
        }
        self.accept(now, s, out);
        self.switch_to_pending_reference(s, out);
        let k = s.sequence as usize;
        let x = State::new(s.x, s.y, self.heading.next(s.theta));
        self.tracker.observe_actuators(s.v, s.delta);
        match self.tracker.step(k, &x) {
            Ok(report) => {
                // the command first: it is what the plant waits for
                self.command_of_step(&report, s, out);
                self.publish_step(&report, k, s, out);
            }
            Err(e) => self.controller_failed(e, s, out),
        }
        if s.flags & STATE_FLAG_LAST != 0 {
            self.incident(
                IncidentKind::PlantFinished,
                s.stamp_ns,
                s.sequence,
                0.0,
                out,
            );
            self.running = false;
        }
    }

    /// The first state of a session: the checks and the heading start again, the controller
    /// is reset when it had stepped.
    fn start_session(&mut self, now: f64, s: &RobotState, out: &mut impl FnMut(Output)) {
        self.running = true;
        self.last_sequence = None;
        self.last_time = f64::NEG_INFINITY;
        self.last_state_at = now;
        self.stale = Staleness::Fresh;
        self.heading.reset();
        self.incident(IncidentKind::SessionStart, s.stamp_ns, s.sequence, 0.0, out);
        self.reset_tracker(s.stamp_ns, s.sequence, out);
    }

    /// Why the state is rejected, with the fault's value: a non-finite value, a sequence or
    /// time that does not increase, or an implausible jump ahead (each as configured).
    fn rejection(&self, now: f64, s: &RobotState) -> Option<(IncidentKind, f64)> {
        let values = [s.time, s.x, s.y, s.theta];
        if self.safety.reject_non_finite && values.iter().any(|v| !v.is_finite()) {
            let bad = values
                .iter()
                .copied()
                .find(|v| !v.is_finite())
                .unwrap_or(f64::NAN);
            Some((IncidentKind::NonFiniteState, bad))
        } else if self.safety.reject_out_of_order
            && self.last_sequence.is_some_and(|last| {
                s.sequence <= last
                    || s.time.partial_cmp(&self.last_time) != Some(std::cmp::Ordering::Greater)
            })
        {
            Some((IncidentKind::OutOfOrderState, s.sequence as f64))
        } else {
            self.jump_ahead(now, s)
                .map(|ahead| (IncidentKind::ImplausibleJump, ahead))
        }
    }

    /// An accepted state: a resumed one resets the controller (logged before the state, so
    /// that a replay resets before stepping it), then the state is output and remembered.
    fn accept(&mut self, now: f64, s: &RobotState, out: &mut impl FnMut(Output)) {
        if self.stale != Staleness::Fresh {
            let idle = now - self.last_state_at;
            self.incident(
                IncidentKind::StateResumed,
                s.stamp_ns,
                s.sequence,
                idle,
                out,
            );
            self.reset_tracker(s.stamp_ns, s.sequence, out);
            self.stale = Staleness::Fresh;
        }
        out(Output::State {
            msg: s,
            accepted: true,
        });
        self.last_sequence = Some(s.sequence);
        self.last_time = s.time;
        self.last_state_at = now;
        self.last_stamp_ns = s.stamp_ns;
    }

    /// The command of a step's input: held when it is not finite, clamped into the input box
    /// (a fault) when it is outside.
    fn command_of_step(
        &mut self,
        report: &StepReport,
        s: &RobotState,
        out: &mut impl FnMut(Output),
    ) {
        let mut flags = if report.solved {
            COMMAND_FLAG_SOLVED
        } else {
            0
        };
        let u = report.u;
        if u.iter().any(|v| !v.is_finite()) {
            self.incident(
                IncidentKind::NonFiniteCommand,
                s.stamp_ns,
                s.sequence,
                f64::NAN,
                out,
            );
            let held = self.last_safe;
            self.command(CommandMode::Hold, held, s.stamp_ns, s.sequence, flags, out);
            return;
        }
        let clamped = self.limits.clamp(&sim::Input::new(u[0], u[1]));
        let c = [clamped[0], clamped[1]];
        if c != u {
            flags |= COMMAND_FLAG_CLAMPED;
            let excess = (u[0] - c[0]).abs().max((u[1] - c[1]).abs());
            self.incident(
                IncidentKind::CommandClamped,
                s.stamp_ns,
                s.sequence,
                excess,
                out,
            );
        }
        self.last_safe = c;
        self.command(CommandMode::Control, c, s.stamp_ns, s.sequence, flags, out);
    }

    /// The step's report with its reference point and status, then the plan of a solve.
    fn publish_step(
        &mut self,
        report: &StepReport,
        k: usize,
        s: &RobotState,
        out: &mut impl FnMut(Output),
    ) {
        let reference = reference_message(&self.tracker.reference_at(k), k, s.stamp_ns);
        let status = status_message(
            report,
            s.stamp_ns,
            self.step_sequence,
            s.sequence,
            self.faults,
        );
        self.step_sequence += 1;
        out(Output::Step {
            report,
            reference,
            status,
        });
        if report.solved
            && let Some(plan) = self.tracker.controller().plan()
        {
            out(Output::Plan {
                stamp_ns: s.stamp_ns,
                plan,
            });
        }
    }

    /// The controller failed on the state: a fault and a stop.
    fn controller_failed(
        &mut self,
        e: anyhow::Error,
        s: &RobotState,
        out: &mut impl FnMut(Output),
    ) {
        // the message is for the loop's stderr (Core::take_error); the fault is logged
        self.last_error = Some(format!("{e:#}"));
        self.incident(
            IncidentKind::ControllerError,
            s.stamp_ns,
            s.sequence,
            0.0,
            out,
        );
        let u = self.stop_input();
        self.command(CommandMode::Stop, u, s.stamp_ns, s.sequence, 0, out);
    }

    /// A reference path arrived (from a node allowed to send one): checked now
    /// ([`reference::check_path`]); a refused path is a `reference-refused` fault and the
    /// reference in use stays, a taken one waits for the next accepted state, whose step
    /// becomes its first point's ([`Core::on_state`]). A path that comes while another waits
    /// replaces it. Either way the path, the verdict and the commands published so far (the
    /// replay feeds the path back after as many commands) are output first
    /// ([`Output::ReferenceUpdate`]). The fault is reported at the last accepted state.
    pub fn on_reference(&mut self, path: &ReferencePath, out: &mut impl FnMut(Output)) {
        let points = path.to_points();
        let verdict = match &points {
            None => Err(format!(
                "`len` = {} is not 2 ..= {REFERENCE_PATH_POINTS}",
                path.len
            )),
            Some(points) => reference::check_path(points, self.tracker.controller().config()),
        };
        out(Output::ReferenceUpdate {
            sequence: path.sequence,
            stamp_ns: path.stamp_ns,
            commands: self.command_sequence,
            points: points.as_deref().unwrap_or(&[]),
            refused: verdict.as_ref().err().map(String::as_str),
        });
        match verdict {
            Ok(trajectory) => self.pending_reference = Some((trajectory, path.sequence)),
            // the reason is in the update output (for the loop's stderr and the log)
            // at the last state's stamp, not the clock's: the verdict does not depend on when
            Err(_) => {
                let stamp = self.last_stamp_ns;
                let seq = self.last_sequence.unwrap_or(0);
                let value = path.sequence as f64;
                self.incident(IncidentKind::ReferenceRefused, stamp, seq, value, out);
            }
        }
    }

    /// Switches to the path that waits, if one does, at the step of the accepted state `s`:
    /// its first point is this step's; the controller is reset (its plan was made for the
    /// old reference), so that this step solves for the new one.
    fn switch_to_pending_reference(&mut self, s: &RobotState, out: &mut impl FnMut(Output)) {
        let Some((trajectory, sequence)) = self.pending_reference.take() else {
            return;
        };
        self.incident(
            IncidentKind::ReferenceSwitched,
            s.stamp_ns,
            s.sequence,
            sequence as f64,
            out,
        );
        self.tracker
            .switch_reference(trajectory, s.sequence as usize);
        self.reset_tracker(s.stamp_ns, s.sequence, out);
    }

    /// The clock ticked (a missed state deadline or the periodic check) at `now`.
    pub fn on_tick(&mut self, now: f64, out: &mut impl FnMut(Output)) {
        if !self.running {
            return;
        }
        let idle = now - self.last_state_at;
        let stamp = self.estimated_stamp(now);
        let seq = self.last_sequence.unwrap_or(0);
        if idle >= self.safety.stop_after && self.stale != Staleness::Stopped {
            self.stale = Staleness::Stopped;
            self.incident(IncidentKind::StaleStop, stamp, seq, idle, out);
            let u = self.stop_input();
            self.command(CommandMode::Stop, u, stamp, seq, 0, out);
        } else if idle >= self.hold_after && self.stale == Staleness::Fresh {
            self.stale = Staleness::Held;
            self.incident(IncidentKind::StaleHold, stamp, seq, idle, out);
            let u = self.last_safe;
            self.command(CommandMode::Hold, u, stamp, seq, 0, out);
        }
    }

    /// The plant's node was found dead at `now`: command a stop and wait for a new session.
    pub fn on_plant_dead(&mut self, now: f64, out: &mut impl FnMut(Output)) {
        let idle = if self.running {
            now - self.last_state_at
        } else {
            0.0
        };
        let stamp = self.estimated_stamp(now);
        let seq = self.last_sequence.unwrap_or(0);
        self.running = false;
        self.incident(IncidentKind::PlantDied, stamp, seq, idle, out);
        let u = self.stop_input();
        self.command(CommandMode::Stop, u, stamp, seq, 0, out);
    }

    /// A state from a publisher whose node is not the plant's (a foreign process on the state
    /// service, docs/bus.md "Trust model"), whose process id is `pid`: it is logged as
    /// rejected with a `foreign-publisher` fault and answered with nothing (a hold would reach
    /// the real plant). The session, the sequence check and the watchdog never see it.
    pub fn on_foreign_state(&mut self, s: &RobotState, pid: i32, out: &mut impl FnMut(Output)) {
        out(Output::State {
            msg: s,
            accepted: false,
        });
        self.incident(
            IncidentKind::ForeignPublisher,
            s.stamp_ns,
            s.sequence,
            f64::from(pid),
            out,
        );
    }

    /// The bus watch found a node at `now` that is neither the plant nor the daemon holding a
    /// service of the robot without a port on it (a publisher that iceoryx2 refused, since the
    /// single slot is taken); `pid` is its process: a `foreign-node` fault, nothing else.
    pub fn on_foreign_node(&mut self, now: f64, pid: i32, out: &mut impl FnMut(Output)) {
        let stamp = self.estimated_stamp(now);
        let seq = self.last_sequence.unwrap_or(0);
        self.incident(IncidentKind::ForeignNode, stamp, seq, f64::from(pid), out);
    }

    /// The daemon is shutting down: a last stop.
    pub fn on_shutdown(&mut self, now: f64, out: &mut impl FnMut(Output)) {
        let stamp = self.estimated_stamp(now);
        let seq = self.last_sequence.unwrap_or(0);
        self.running = false;
        self.incident(IncidentKind::Shutdown, stamp, seq, 0.0, out);
        let u = self.stop_input();
        self.command(CommandMode::Stop, u, stamp, seq, 0, out);
    }
}

#[cfg(test)]
mod tests;
