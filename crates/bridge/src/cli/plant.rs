//! `kmpc plant`: the simulated robot (crates/sim) as a process on the bus, beside `kmpcd`.
use crate::bus::messages::{RobotState, STATE_FLAG_LAST};
use crate::bus::{Bus, Command, Receiver, Sender};
use crate::daemon::config::{DaemonConfig, PlantMode};
use anyhow::{Context, Result, anyhow, bail};
use clap::{Args, ValueEnum};
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetGuard, WaitSetRunResult};
use sim::{Input, Plant, State};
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
                  flagged; the plant exits after its answer. Reads the same file as kmpcd."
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
}

/// What a plant run did.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct PlantSummary {
    /// States published.
    pub states: u64,
    /// Commands applied.
    pub commands: u64,
    /// Real-time ticks whose command did not answer the previous state.
    pub late: u64,
    /// The final state.
    pub final_state: [f64; 3],
    /// True when a signal ended the run early.
    pub interrupted: bool,
}

struct Robot {
    plant: Plant,
    ts: f64,
    x: State,
    applied: Input,
    sender: Sender<RobotState>,
}

impl Robot {
    fn publish(&self, k: usize, last: bool) -> Result<()> {
        self.sender.send(RobotState {
            stamp_ns: (k as f64 * self.ts * 1e9).round() as u64,
            sequence: k as u64,
            time: k as f64 * self.ts,
            x: self.x[0],
            y: self.x[1],
            theta: self.x[2],
            v: self.applied[0],
            delta: self.applied[1],
            flags: if last { STATE_FLAG_LAST } else { 0 },
        })
    }

    fn advance(&mut self, k: usize, c: &Command) {
        let t = k as f64 * self.ts;
        let u = Input::new(c.v, c.delta);
        self.applied = self.plant.applied_input(&u, t);
        self.x = self.plant.step(&self.x, &u, t);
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
                                let taken = take_commands(commands, |c| {
                                    if c.state_sequence == k as u64 {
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
            robot.advance(k, &c);
            summary.commands += 1;
        }
        Ok(summary)
    })
}

/// Real time: every Ts apply the latest command and publish the next state.
fn real_time(
    robot: &mut Robot,
    commands: &Receiver<Command>,
    steps: usize,
) -> Result<PlantSummary> {
    with_command_waitset(commands, |waitset, guard| {
        let tick = waitset
            .attach_interval(Duration::from_secs_f64(robot.ts))
            .map_err(|e| anyhow!("cannot attach the tick: {e:?}"))?;
        let mut summary = PlantSummary::default();
        // the last command received (arrival order: a restarted daemon counts from 0 again);
        // none yet: stand still
        let mut latest: Option<Command> = None;
        let mut k = 0usize;
        robot.publish(0, steps == 1)?;
        summary.states += 1;
        let mut failure = None;
        while k + 1 < steps {
            let r = waitset
                .wait_and_process_once(|id| {
                    if id.has_event_from(guard) {
                        if let Err(e) = take_commands(commands, |c| latest = Some(c)) {
                            failure = Some(e);
                        }
                    } else if id.has_event_from(&tick) {
                        if latest.is_none_or(|c| c.state_sequence != k as u64) {
                            summary.late += 1;
                        }
                        let c = latest.unwrap_or_default();
                        robot.advance(k, &c);
                        summary.commands += 1;
                        k += 1;
                        if let Err(e) = robot.publish(k, k + 1 == steps) {
                            failure = Some(e);
                        }
                        summary.states += 1;
                        if k + 1 >= steps {
                            return CallbackProgression::Stop;
                        }
                    }
                    CallbackProgression::Continue
                })
                .map_err(|e| anyhow!("the WaitSet failed: {e:?}"))?;
            if let Some(e) = failure.take() {
                return Err(e);
            }
            if is_signal(&r) {
                summary.interrupted = true;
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
        Ok(summary)
    })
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
    let wait_until = Instant::now() + Duration::from_secs_f64(config.plant.wait_for_daemon);
    while bus.state_subscriber_count()? == 0 && Instant::now() < wait_until {
        if bus.node.wait(Duration::from_millis(10)).is_err() {
            return Ok(());
        }
    }
    let steps = config.plant_steps();
    let mut robot = Robot {
        plant,
        ts,
        x: State::from(config.plant.initial_state),
        applied: Input::zeros(),
        sender,
    };
    let summary = match config.plant.mode {
        PlantMode::LockStep => {
            lock_step(&mut robot, &commands, steps, config.plant.command_timeout)?
        }
        PlantMode::RealTime => real_time(&mut robot, &commands, steps)?,
    };
    let summary = PlantSummary {
        final_state: [robot.x[0], robot.x[1], robot.x[2]],
        ..summary
    };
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
