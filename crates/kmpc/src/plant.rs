//! `kmpc plant`: the simulated robot (crates/sim) as a process on the bus, beside `kmpcd`.
use crate::plant_summary::PlantSummary;
use anyhow::{Context, Result, anyhow, bail};
use clap::{Args, ValueEnum};
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetGuard, WaitSetRunResult};
use kmpc_bus::messages::{RobotState, STATE_FLAG_LAST};
use kmpc_bus::{Bus, Command, Receiver, Sender};
use kmpcd::config::{DaemonConfig, PlantMode};
use sim::{Input, Plant, Robot as SimRobot, State};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Mode on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    /// Paced at Ts by the wall clock; the latest command is applied at each tick.
    RealTime,
    /// Advances when the command answering the current state arrives (deterministic).
    LockStep,
}

/// Options of `kmpc plant`.
#[derive(Debug, Args)]
#[command(
    about = "Run the simulated robot on the bus, beside kmpcd (real-time or lock-step)",
    after_long_help = "Runs the simulated robot of crates/sim (true parameters, saturation, the \
                  disturbance of [plant.disturbance]) as its own process on the iceoryx2 bus \
                  of [bus]. It publishes its state on <prefix>/<robot>/state and applies the \
                  commands of <prefix>/<robot>/command. In lock-step mode it advances only \
                  when the command answering the current state arrives, so a run is \
                  deterministic and reproduces `kmpc run`; in real-time mode it ticks every Ts \
                  and applies the latest command. The last of round(duration / Ts) states is \
                  flagged; the plant exits after its answer. Reads the same file as kmpcd.\n\n\
                  [plant.sim] may make it a realistic robot (sim::PlantConfig: robot = \
                  \"realistic\", or delay, [plant.sim.measurement], [plant.sim.actuators], \
                  seed): it then publishes the measured pose (noisy, the heading wrapped) and \
                  the actuators' v, δ, and applies each command a step late through lagging \
                  actuators; --truth writes the true pose beside the published one."
)]
pub struct PlantArgs {
    /// The configuration (kmpcd.toml; its [plant], [bus] and controller.ts are used).
    #[arg(long)]
    pub config: PathBuf,
    /// Override plant.mode.
    #[arg(long, value_enum)]
    pub mode: Option<ModeArg>,
    /// Override plant.duration (s).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write every applied command to this CSV at the end of the run (`k,session,sequence,
    /// state_sequence,mode,v,delta`: the command applied from state k to k + 1; a session of 0
    /// and an empty sequence: none received yet, standing still).
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Write the true and the published pose of every state to this CSV at the end of the run
    /// (`k,X,Y,theta,X_m,Y_m,theta_m,v,delta`: the true pose, the published one and the
    /// actuators' v, δ).
    #[arg(long)]
    pub truth: Option<PathBuf>,
}

/// Commands of one daemon instance at a time ([`Command::session`]): once a command of a
/// newer session (a restarted daemon) has arrived, commands of older sessions (a dead
/// daemon's samples still queued, a daemon that was frozen) are refused, never applied.
#[derive(Debug, Clone, Copy, Default)]
struct SessionGate {
    current: u64,
    sessions: u64,
    refused: u64,
}

impl SessionGate {
    /// True when `c` may be applied; switches to a newer session.
    fn admit(&mut self, c: &Command) -> bool {
        if c.session < self.current {
            self.refused += 1;
            if self.refused <= 3 {
                eprintln!(
                    "kmpc plant: refused command {} of daemon session {} (the current one is {})",
                    c.sequence, c.session, self.current
                );
            }
            return false;
        }
        if c.session > self.current || self.sessions == 0 {
            if self.sessions > 0 {
                eprintln!(
                    "kmpc plant: commands from a new daemon session {} (was {})",
                    c.session, self.current
                );
            }
            self.current = c.session;
            self.sessions += 1;
        }
        true
    }
}

/// The robot side's rule when the controller is gone (docs/bus.md, "When the controller is
/// gone"): after `timeout` s without a command the robot stops (`v = 0`, `δ` held) and stays
/// stopped until a command answers a state published after the stop (a restarted daemon, or
/// one that came back and has seen the robot standing). Times are seconds on any monotonic
/// clock. Before the first command nothing is timed: the robot stands still anyway.
#[derive(Debug, Clone, Copy)]
struct CommandWatchdog {
    timeout: f64,
    /// When the last command came.
    last: Option<f64>,
    /// While stopped: the first state sequence published after the stop.
    stopped_from: Option<u64>,
}

impl CommandWatchdog {
    fn new(timeout: f64) -> Self {
        Self {
            timeout,
            last: None,
            stopped_from: None,
        }
    }

    /// A command `c` came at `now`; true when it ends a stop.
    fn on_command(&mut self, now: f64, c: &Command) -> bool {
        self.last = Some(now);
        match self.stopped_from {
            Some(from) if c.state_sequence >= from => {
                self.stopped_from = None;
                true
            }
            _ => false,
        }
    }

    /// The tick at `now`, before the state `next_state` goes out: `Some(silence)` when the
    /// robot stops now, `silence` s after the last command.
    fn on_tick(&mut self, now: f64, next_state: u64) -> Option<f64> {
        let last = self.last?;
        if self.stopped_from.is_none() && now - last > self.timeout {
            self.stopped_from = Some(next_state);
            Some(now - last)
        } else {
            None
        }
    }

    fn stopped(&self) -> bool {
        self.stopped_from.is_some()
    }
}

/// The command a stopped robot applies: `v = 0`, the steering of `last` held.
fn stop_command(last: &Command) -> Command {
    Command {
        v: 0.0,
        mode: kmpc_bus::CommandMode::Stop as u64,
        ..*last
    }
}

struct Robot {
    robot: SimRobot,
    ts: f64,
    /// The true and the published pose of every state and the actuators, with `--truth`.
    truth: Option<Vec<[f64; 9]>>,
    sender: Sender<RobotState>,
    gate: SessionGate,
    /// The applied commands, with `--trace`.
    trace: Option<Vec<(usize, Option<Command>)>>,
}

impl Robot {
    fn publish(&mut self, k: usize, last: bool) -> Result<()> {
        let (x, y, a) = (
            self.robot.state(),
            self.robot.measured(),
            self.robot.actuators(),
        );
        if let Some(truth) = &mut self.truth {
            truth.push([k as f64, x[0], x[1], x[2], y[0], y[1], y[2], a[0], a[1]]);
        }
        Ok(self.sender.send(RobotState {
            stamp_ns: (k as f64 * self.ts * 1e9).round() as u64,
            sequence: k as u64,
            time: k as f64 * self.ts,
            x: y[0],
            y: y[1],
            theta: y[2],
            v: a[0],
            delta: a[1],
            flags: if last { STATE_FLAG_LAST } else { 0 },
        })?)
    }

    fn advance(&mut self, k: usize, c: Option<&Command>) {
        if let Some(trace) = &mut self.trace {
            trace.push((k, c.copied()));
        }
        let c = c.copied().unwrap_or_default();
        let t = k as f64 * self.ts;
        self.robot.step(&Input::new(c.v, c.delta), t);
    }
}

fn is_signal(r: &WaitSetRunResult) -> bool {
    matches!(
        r,
        WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
    )
}

/// A WaitSet that wakes on the command listener, handed with its guard to `body` (the guard
/// borrows the WaitSet, so both live in this frame).
fn with_command_waitset<R>(
    commands: &Receiver<Command>,
    body: impl FnOnce(&WaitSet<ipc::Service>, &WaitSetGuard<'_, '_, ipc::Service>) -> Result<R>,
) -> Result<R> {
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("cannot create a WaitSet: {e:?}"))?;
    let guard = waitset
        .attach_notification(commands.listener())
        .map_err(|e| anyhow!("cannot attach the command listener: {e:?}"))?;
    body(&waitset, &guard)
}

/// Clears the listener's notifications and hands every queued command to `take`, oldest first.
fn take_commands(commands: &Receiver<Command>, mut take: impl FnMut(Command)) -> Result<()> {
    commands.drain_notifications();
    while let Some(c) = commands.receive()? {
        take(c);
    }
    Ok(())
}

/// Lock-step: state k out, wait for the command answering k, step.
fn lock_step(
    robot: &mut Robot,
    commands: &Receiver<Command>,
    steps: usize,
    timeout: f64,
) -> Result<PlantSummary> {
    with_command_waitset(commands, |waitset, guard| {
        let mut summary = PlantSummary::default();
        for k in 0..steps {
            robot.publish(k, k + 1 == steps)?;
            summary.states += 1;
            let deadline = Instant::now() + Duration::from_secs_f64(timeout);
            let mut answer: Option<Command> = None;
            while answer.is_none() {
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    bail!(
                        "no command answered state {k} within {timeout} s (is kmpcd running on the same bus?)"
                    );
                }
                let mut failure = None;
                let r = waitset
                    .wait_and_process_once_with_timeout(
                        |id| {
                            if id.has_event_from(guard) {
                                // older answers, holds or stops of the watchdog are skipped
                                let gate = &mut robot.gate;
                                let taken = take_commands(commands, |c| {
                                    if gate.admit(&c) && c.state_sequence == k as u64 {
                                        answer = Some(c);
                                    }
                                });
                                if let Err(e) = taken {
                                    failure = Some(e);
                                }
                            }
                            CallbackProgression::Continue
                        },
                        left,
                    )
                    .map_err(|e| anyhow!("the WaitSet failed: {e:?}"))?;
                if let Some(e) = failure {
                    return Err(e);
                }
                if is_signal(&r) {
                    summary.interrupted = true;
                    return Ok(summary);
                }
            }
            let c = answer.expect("loop ends with an answer");
            robot.advance(k, Some(&c));
            summary.commands += 1;
        }
        Ok(summary)
    })
}

/// Real time: every Ts apply the latest command and publish the next state; stop when the
/// commands stop for `timeout` s ([`CommandWatchdog`]).
fn real_time(
    robot: &mut Robot,
    commands: &Receiver<Command>,
    steps: usize,
    timeout: f64,
) -> Result<PlantSummary> {
    with_command_waitset(commands, |waitset, guard| {
        let tick = waitset
            .attach_interval(Duration::from_secs_f64(robot.ts))
            .map_err(|e| anyhow!("cannot attach the tick: {e:?}"))?;
        robot.publish(0, steps == 1)?;
        let mut run = RealTimeLoop::new(steps, timeout, robot.ts);
        while run.k + 1 < steps {
            let r = waitset
                .wait_and_process_once(|id| {
                    if id.has_event_from(guard) {
                        run.on_commands(robot, commands);
                    } else if id.has_event_from(&tick) && run.on_tick(robot) {
                        return CallbackProgression::Stop;
                    }
                    CallbackProgression::Continue
                })
                .map_err(|e| anyhow!("the WaitSet failed: {e:?}"))?;
            if let Some(e) = run.failure.take() {
                return Err(e);
            }
            if is_signal(&r) {
                run.summary.interrupted = true;
                break;
            }
        }
        // give the daemon one period to take the last state before its sample goes away with
        // this process
        let _ = waitset.wait_and_process_once_with_timeout(
            |_| {
                commands.drain_notifications();
                let _ = commands.discard_all();
                CallbackProgression::Continue
            },
            Duration::from_secs_f64(robot.ts),
        );
        run.summary.latency = crate::latency::latency(run.latencies);
        Ok(run.summary)
    })
}

/// The state of [`real_time`]'s loop between WaitSet events.
struct RealTimeLoop {
    steps: usize,
    timeout: f64,
    summary: PlantSummary,
    /// The last command received (arrival order: a restarted daemon counts from 0 again); none
    /// yet: stand still.
    latest: Option<Command>,
    /// The state published last.
    k: usize,
    /// The current state and the previous one: (sequence, published at, answered).
    pending: [(u64, Instant, bool); 2],
    /// State → command latencies (µs).
    latencies: Vec<f64>,
    last_tick: Instant,
    started: Instant,
    watchdog: CommandWatchdog,
    progress: Progress,
    /// An error inside the WaitSet callback, returned after it.
    failure: Option<anyhow::Error>,
}

impl RealTimeLoop {
    fn new(steps: usize, timeout: f64, ts: f64) -> Self {
        let now = Instant::now();
        Self {
            steps,
            timeout,
            summary: PlantSummary {
                states: 1,
                ..PlantSummary::default()
            },
            latest: None,
            k: 0,
            pending: [(0u64, now, false), (u64::MAX, now, true)],
            latencies: Vec::with_capacity(steps.min(1 << 20)),
            last_tick: now,
            started: now,
            watchdog: CommandWatchdog::new(timeout),
            progress: Progress::new(steps, ts),
            failure: None,
        }
    }

    /// Takes the commands that arrived: the gate admits them, the latency of the first answer
    /// to each pending state is recorded, and the watchdog hears of them.
    fn on_commands(&mut self, robot: &mut Robot, commands: &Receiver<Command>) {
        let gate = &mut robot.gate;
        let taken = take_commands(commands, |c| {
            if !gate.admit(&c) {
                return;
            }
            if let Some(p) = self
                .pending
                .iter_mut()
                .find(|p| p.0 == c.state_sequence && !p.2)
            {
                self.latencies.push(p.1.elapsed().as_secs_f64() * 1e6);
                p.2 = true;
            }
            if self
                .watchdog
                .on_command(self.started.elapsed().as_secs_f64(), &c)
            {
                eprintln!(
                    "kmpc plant: commands again (daemon session {}, answering state {}): resuming",
                    c.session, c.state_sequence
                );
            }
            self.latest = Some(c);
        });
        if let Err(e) = taken {
            self.failure = Some(e);
        }
    }

    /// One period: apply the latest command (a stop when the watchdog says so), step the robot
    /// and publish its next state. True when the run is over.
    fn on_tick(&mut self, robot: &mut Robot) -> bool {
        let gap = self.last_tick.elapsed().as_secs_f64();
        self.last_tick = Instant::now();
        let summary = &mut self.summary;
        summary.max_tick_gap_us = summary.max_tick_gap_us.max(gap * 1e6);
        if gap > 1.5 * robot.ts {
            summary.late_ticks += 1;
        }
        if self
            .latest
            .is_none_or(|c| c.state_sequence != self.k as u64)
        {
            summary.late += 1;
        }
        let now = self.started.elapsed().as_secs_f64();
        if let Some(silence) = self.watchdog.on_tick(now, self.k as u64 + 1) {
            summary.command_timeouts += 1;
            summary.max_silence_at_stop_s =
                Some(summary.max_silence_at_stop_s.unwrap_or(0.0).max(silence));
            eprintln!(
                "kmpc plant: no command for {silence:.3} s (safety.command_timeout = {} s): stopping (v = 0, δ held at {:.4} rad) until a controller answers again",
                self.timeout,
                self.latest.map_or(0.0, |c| c.delta)
            );
        }
        let stop = self
            .latest
            .filter(|_| self.watchdog.stopped())
            .map(|c| stop_command(&c));
        robot.advance(self.k, stop.as_ref().or(self.latest.as_ref()));
        self.progress.tick(self.k + 1, &self.summary);
        self.summary.commands += 1;
        self.k += 1;
        if let Err(e) = robot.publish(self.k, self.k + 1 == self.steps) {
            self.failure = Some(e);
        }
        self.pending = [(self.k as u64, Instant::now(), false), self.pending[0]];
        self.summary.states += 1;
        self.k + 1 >= self.steps
    }
}

/// Progress of a long real-time run on stderr: a line every 10 s of robot time when the run
/// is longer than 30 s.
struct Progress {
    every: usize,
    steps: usize,
    ts: f64,
}

impl Progress {
    fn new(steps: usize, ts: f64) -> Self {
        let every = if steps as f64 * ts > 30.0 {
            (10.0 / ts).round().max(1.0) as usize
        } else {
            usize::MAX
        };
        Self { every, steps, ts }
    }

    fn tick(&self, k: usize, summary: &PlantSummary) {
        if k.is_multiple_of(self.every) {
            eprintln!(
                "kmpc plant: t = {:.0} s of {:.0} s: {} states, {} commands ({} late), {} stops for no command",
                k as f64 * self.ts,
                self.steps as f64 * self.ts,
                summary.states,
                summary.commands,
                summary.late,
                summary.command_timeouts
            );
        }
    }
}

/// The `--trace` CSV of the applied commands.
fn write_trace(path: &std::path::Path, trace: &[(usize, Option<Command>)]) -> Result<()> {
    let mut text = String::from("k,session,sequence,state_sequence,mode,v,delta\n");
    for (k, c) in trace {
        match c {
            Some(c) => text.push_str(&format!(
                "{k},{},{},{},{},{:e},{:e}\n",
                c.session, c.sequence, c.state_sequence, c.mode, c.v, c.delta
            )),
            None => text.push_str(&format!("{k},0,,,,0,0\n")),
        }
    }
    crate::atomic_file::write_atomic(path, text.as_bytes())
        .with_context(|| format!("cannot write the trace `{}`", path.display()))
}

/// The `--truth` CSV: the true and the published pose of every state.
fn write_truth(path: &std::path::Path, rows: &[[f64; 9]]) -> Result<()> {
    let mut text = String::from("k,X,Y,theta,X_m,Y_m,theta_m,v,delta\n");
    for r in rows {
        text.push_str(&format!(
            "{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}\n",
            r[0] as u64, r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]
        ));
    }
    crate::atomic_file::write_atomic(path, text.as_bytes())
        .with_context(|| format!("cannot write the truth `{}`", path.display()))
}

/// Runs `kmpc plant`.
pub fn run(args: &PlantArgs) -> Result<()> {
    let (mut config, _) = DaemonConfig::load(&args.config)?;
    if let Some(m) = args.mode {
        config.plant.mode = match m {
            ModeArg::RealTime => PlantMode::RealTime,
            ModeArg::LockStep => PlantMode::LockStep,
        };
    }
    if let Some(d) = args.duration {
        config.plant.duration = d;
        config.plant.validate()?;
    }
    let ts = config.controller.ts;
    let plant = Plant::new(config.plant.sim, ts)?.with_disturbance(
        config
            .plant
            .disturbance
            .build()
            .context("invalid `plant.disturbance`")?,
    );
    let bus = Bus::new(&config.bus, &config.bus.plant_node_name())?;
    let sender = bus.state_sender()?;
    let commands = bus.command_receiver()?;
    // wait (sleeping, signals honoured) for the daemon's subscriber: states sent before it
    // connects are lost (history 0)
    if bus.state_subscriber_count()? == 0 && config.plant.wait_for_daemon > 0.0 {
        eprintln!(
            "kmpc plant: waiting for kmpcd on {} (its commands come on {}; up to {} s, plant.wait_for_daemon) …",
            config.bus.service_name("state"),
            config.bus.service_name("command"),
            config.plant.wait_for_daemon
        );
    }
    let wait_until = Instant::now() + Duration::from_secs_f64(config.plant.wait_for_daemon);
    while bus.state_subscriber_count()? == 0 && Instant::now() < wait_until {
        if bus.node.wait(Duration::from_millis(10)).is_err() {
            return Ok(());
        }
    }
    if bus.state_subscriber_count()? == 0 && config.plant.wait_for_daemon > 0.0 {
        eprintln!(
            "kmpc plant: no kmpcd after {} s; starting anyway",
            config.plant.wait_for_daemon
        );
    }
    let steps = config.plant_steps();
    let mut robot = Robot {
        ts,
        robot: SimRobot::new(plant, State::from(config.plant.initial_state)),
        truth: args.truth.as_ref().map(|_| Vec::new()),
        sender,
        gate: SessionGate::default(),
        trace: args.trace.as_ref().map(|_| Vec::new()),
    };
    let summary = match config.plant.mode {
        PlantMode::LockStep => {
            lock_step(&mut robot, &commands, steps, config.plant.command_timeout)?
        }
        PlantMode::RealTime => real_time(
            &mut robot,
            &commands,
            steps,
            config.safety.command_timeout(ts),
        )?,
    };
    let summary = PlantSummary {
        final_state: robot.robot.state().into(),
        sessions: robot.gate.sessions,
        stale_session: robot.gate.refused,
        ..summary
    };
    if let (Some(path), Some(trace)) = (&args.trace, &robot.trace) {
        write_trace(path, trace)?;
    }
    if let (Some(path), Some(truth)) = (&args.truth, &robot.truth) {
        write_truth(path, truth)?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        eprintln!(
            "kmpc plant: {} states, {} commands ({} late), final state ({:.3}, {:.3}, {:.3}){}",
            summary.states,
            summary.commands,
            summary.late,
            summary.final_state[0],
            summary.final_state[1],
            summary.final_state[2],
            if summary.interrupted {
                ", interrupted"
            } else {
                ""
            }
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(session: u64, sequence: u64) -> Command {
        Command {
            session,
            sequence,
            ..Command::default()
        }
    }

    #[test]
    fn the_gate_follows_a_newer_session_and_never_goes_back() {
        let mut gate = SessionGate::default();
        assert!(gate.admit(&command(5, 0)));
        assert!(gate.admit(&command(5, 1)));
        // a restarted daemon counts from 0 again, with a greater session
        assert!(gate.admit(&command(9, 0)));
        // the old daemon's commands (a stale sample, a frozen process) and unknown ones
        assert!(!gate.admit(&command(5, 2)));
        assert!(!gate.admit(&command(0, 3)));
        assert!(gate.admit(&command(9, 1)));
        assert_eq!((gate.sessions, gate.refused, gate.current), (2, 2, 9));
    }

    fn answering(session: u64, state_sequence: u64) -> Command {
        Command {
            session,
            state_sequence,
            delta: 0.2,
            v: 1.0,
            ..Command::default()
        }
    }

    #[test]
    fn the_robot_stops_when_the_commands_stop_and_resumes_on_a_fresh_answer() {
        let mut w = CommandWatchdog::new(0.625);
        // before the first command nothing is timed
        assert_eq!(w.on_tick(100.0, 1), None);
        assert!(!w.on_command(0.0, &answering(7, 0)));
        assert_eq!(w.on_tick(0.625, 14), None, "at the timeout, not past it");
        assert!(!w.stopped());
        // the daemon is gone: the tick past the timeout stops the robot
        assert_eq!(w.on_tick(0.75, 15), Some(0.75));
        assert!(w.stopped());
        assert_eq!(w.on_tick(1.0, 20), None, "one stop per silence");
        // a queued answer to a state from before the stop does not resume it
        assert!(!w.on_command(1.125, &answering(7, 14)));
        assert!(w.stopped());
        // an answer to a state sent after the stop (here a restarted daemon's) does
        assert!(w.on_command(1.25, &answering(9, 15)));
        assert!(!w.stopped());
        let stop = stop_command(&answering(9, 15));
        assert_eq!((stop.v, stop.delta, stop.mode), (0.0, 0.2, 2));
    }

    #[test]
    fn a_daemon_without_sessions_is_followed() {
        let mut gate = SessionGate::default();
        assert!(gate.admit(&command(0, 0)));
        assert!(gate.admit(&command(0, 1)));
        assert_eq!((gate.sessions, gate.refused), (1, 0));
    }
}
