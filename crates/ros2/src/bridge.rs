//! The bridge's loop: one thread, one `mio` poll over the DDS readers and the bus's listener
//! file descriptors (iceoryx2 event listeners are sockets), so a command goes out as soon as
//! the daemon publishes it.
use crate::convert::{Timeline, path_points, quaternion_of, twist_of, yaw_of};
use crate::diagnostics::{STATUS_STALE_AFTER, controller_status, stale_status};
use crate::gate::{CommandGate, Verdict};
use crate::msgs::{self, types};
use anyhow::{Context as _, Result, anyhow};
use iceoryx2::prelude::FileDescriptorBased;
use kmpc_bus::{
    Bus, BusConfig, Command, CommandMode, ControllerStatus, Plan, Receiver, RobotState, Sender,
};
use kmpcd::config::{CommandKind, Ros2Config};
use mio::unix::SourceFd;
use mio::{Events, Interest, Poll, Token};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Subscription,
    qos::{Durability, History, WhenFull},
};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const ODOM: Token = Token(0);
const PATH: Token = Token(1);
const COMMANDS: Token = Token(2);
const STATUS: Token = Token(3);
const PLANS: Token = Token(4);

/// What the bridge did, for `--json` and the exit line.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Summary {
    /// Odometry messages received.
    pub odometry: u64,
    /// Odometry messages rejected (stamps backwards, non-finite values, undecodable).
    pub odometry_rejected: u64,
    /// States published on the bus.
    pub states: u64,
    /// Commands published on ROS 2 (the stops for no command included).
    pub commands: u64,
    /// Commands refused for an older daemon session.
    pub stale_session: u64,
    /// Stops for no command.
    pub command_timeouts: u64,
    /// Paths received / refused.
    pub paths: u64,
    /// See `paths`.
    pub paths_refused: u64,
    /// Diagnostics published.
    pub diagnostics: u64,
    /// The daemon's plans published as `nav_msgs/Path`.
    pub predicted_paths: u64,
    /// From receiving an odometry message to publishing the command that answers it (µs):
    /// p50, p99, max, count.
    pub latency_us: Option<[f64; 4]>,
}

/// The command publisher of the configured kind.
enum CommandOut {
    Twist(Publisher<msgs::Twist>),
    TwistStamped(Publisher<msgs::TwistStamped>),
    Ackermann(Publisher<msgs::AckermannDriveStamped>),
}

/// Set by SIGINT/SIGTERM.
static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic (async-signal-safe).
    #[allow(unsafe_code)]
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

fn topic_name(topic: &str) -> Result<Name> {
    Name::parse(topic).map_err(|e| anyhow!("invalid ROS 2 topic name {topic:?}: {e:?}"))
}

fn reliable() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// The sensor-data QoS of ROS 2 (`rclcpp::SensorDataQoS`): best effort, keep last 5.
fn sensor_data() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 5 })
}

/// The ROS 2 side: node, readers and writers.
struct Ros {
    node: Node,
    odom: Subscription<msgs::Odometry>,
    path: Subscription<msgs::Path>,
    command: CommandOut,
    diagnostics: Publisher<msgs::DiagnosticArray>,
    predicted_path: Publisher<msgs::Path>,
}

impl Ros {
    fn new(config: &Ros2Config) -> Result<Self> {
        let context = Context::with_options(ContextOptions::new().domain_id(config.domain_id))
            .map_err(|e| anyhow!("cannot start DDS on domain {}: {e:?}", config.domain_id))?;
        let mut node = context
            .new_node(
                NodeName::new("/", &config.node_name)
                    .map_err(|e| anyhow!("invalid `ros2.node_name`: {e:?}"))?,
                NodeOptions::new().enable_rosout(false),
            )
            .map_err(|e| anyhow!("cannot create the ROS 2 node: {e:?}"))?;
        let topic = |node: &Node, name: &str, t: (&str, &str), qos: &QosProfile| {
            node.create_topic(&topic_name(name)?, MessageTypeName::new(t.0, t.1), qos)
                .map_err(|e| anyhow!("cannot create topic {name}: {e:?}"))
        };
        let odom_topic = topic(&node, &config.odom_topic, types::ODOMETRY, &sensor_data())?;
        let odom = node
            .create_subscription(&odom_topic, None)
            .map_err(|e| anyhow!("cannot subscribe {}: {e:?}", config.odom_topic))?;
        let path_topic = topic(&node, &config.path_topic, types::PATH, &reliable())?;
        let path = node
            .create_subscription(&path_topic, None)
            .map_err(|e| anyhow!("cannot subscribe {}: {e:?}", config.path_topic))?;
        let kind = match config.command {
            CommandKind::Twist => types::TWIST,
            CommandKind::TwistStamped => types::TWIST_STAMPED,
            CommandKind::Ackermann => types::ACKERMANN,
        };
        let command_topic = topic(&node, &config.command_topic, kind, &reliable())?;
        let err = |e| anyhow!("cannot publish {}: {e:?}", config.command_topic);
        let command = match config.command {
            CommandKind::Twist => {
                CommandOut::Twist(node.create_publisher(&command_topic, None).map_err(err)?)
            }
            CommandKind::TwistStamped => {
                CommandOut::TwistStamped(node.create_publisher(&command_topic, None).map_err(err)?)
            }
            CommandKind::Ackermann => {
                CommandOut::Ackermann(node.create_publisher(&command_topic, None).map_err(err)?)
            }
        };
        let diag_topic = topic(
            &node,
            &config.diagnostics_topic,
            types::DIAGNOSTICS,
            &reliable(),
        )?;
        let diagnostics = node
            .create_publisher(&diag_topic, None)
            .map_err(|e| anyhow!("cannot publish {}: {e:?}", config.diagnostics_topic))?;
        let plan_topic = topic(
            &node,
            &config.predicted_path_topic,
            types::PATH,
            &reliable(),
        )?;
        let predicted_path = node
            .create_publisher(&plan_topic, None)
            .map_err(|e| anyhow!("cannot publish {}: {e:?}", config.predicted_path_topic))?;
        Ok(Self {
            node,
            odom,
            path,
            command,
            diagnostics,
            predicted_path,
        })
    }
}

/// The bus side: the plant's node (the daemon takes states from it only).
struct BusSide {
    _bus: Bus,
    states: Sender<RobotState>,
    commands: Receiver<Command>,
    status: Receiver<ControllerStatus>,
    plans: Receiver<Plan>,
}

/// Says something on stderr at most `limit` times per kind (then once that it stops saying).
struct Say {
    counts: std::collections::HashMap<&'static str, u64>,
}

impl Say {
    fn say(&mut self, kind: &'static str, text: impl FnOnce() -> String) {
        let n = self.counts.entry(kind).or_default();
        *n += 1;
        if *n <= 5 {
            eprintln!("kmpc-ros2: {}", text());
        } else if *n == 6 {
            eprintln!("kmpc-ros2: (more `{kind}` messages are counted, not printed)");
        }
    }
}

/// The bridge's state between events.
struct Bridge {
    config: Ros2Config,
    ts: f64,
    robot: String,
    ros: Ros,
    bus: BusSide,
    timeline: Timeline,
    gate: CommandGate,
    started: Instant,
    /// Recent states: (sequence, odometry stamp ns, received at).
    recent: VecDeque<(u64, i64, Instant)>,
    last_delta: f64,
    next_state: u64,
    last_diagnostics: Option<(Instant, (u8, u8))>,
    /// The daemon's newest status, as a diagnostic, and when it came.
    last_status: Option<(Instant, msgs::DiagnosticStatus)>,
    latencies: Vec<f64>,
    summary: Summary,
    say: Say,
    /// The daemon's reference-path slot (`kmpc_bus::PathSender`, node kind `kmpc-ros2`), or
    /// why the bridge could not take it.
    paths: std::result::Result<kmpc_bus::PathSender, String>,
}

impl Bridge {
    fn now(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    fn on_odometry(&mut self) {
        loop {
            let m = match self.ros.odom.take() {
                Ok(Some((m, _))) => m,
                Ok(None) => break,
                Err(e) => {
                    self.summary.odometry_rejected += 1;
                    self.say.say("odometry", || {
                        format!("an odometry message cannot be read ({e:?}): skipped")
                    });
                    continue;
                }
            };
            self.summary.odometry += 1;
            let received = Instant::now();
            let p = m.pose.pose.position;
            let yaw = yaw_of(&m.pose.pose.orientation);
            let v = m.twist.twist.linear.x;
            if ![p.x, p.y, yaw, v].iter().all(|x| x.is_finite()) {
                self.summary.odometry_rejected += 1;
                self.say.say("odometry", || {
                    format!(
                        "odometry rejected: {} ({}, {}, yaw {yaw}, v {v})",
                        crate::convert::OdometryReject::NonFinite,
                        p.x,
                        p.y
                    )
                });
                continue;
            }
            let stamp = m.header.stamp.ns();
            let k = match self.timeline.on_stamp(stamp) {
                Ok(Some(k)) => k,
                Ok(None) => continue,
                Err(e) => {
                    self.summary.odometry_rejected += 1;
                    self.say
                        .say("odometry", || format!("odometry rejected: {e}"));
                    continue;
                }
            };
            self.next_state = k + 1;
            let state = RobotState {
                stamp_ns: u64::try_from(stamp).unwrap_or(0),
                sequence: k,
                time: k as f64 * self.ts,
                x: p.x,
                y: p.y,
                theta: yaw,
                v,
                delta: self.last_delta,
                flags: 0,
            };
            if let Err(e) = self.bus.states.send(state) {
                self.say
                    .say("bus", || format!("cannot publish the state: {e}"));
                continue;
            }
            self.summary.states += 1;
            if self.recent.len() == 64 {
                self.recent.pop_front();
            }
            self.recent.push_back((k, stamp, received));
            if self.gate.stopped() {
                // a stopped robot keeps getting stops, for drivers with their own timeout
                self.publish(0.0, self.last_delta, stamp);
            }
        }
    }

    fn publish(&mut self, v: f64, delta: f64, stamp_ns: i64) {
        let header = msgs::Header {
            stamp: msgs::Time::from_ns(stamp_ns),
            frame_id: self.config.base_frame.clone(),
        };
        let (lin, omega) = twist_of(v, delta, self.config.wheelbase);
        let twist = msgs::Twist {
            linear: msgs::Vector3 {
                x: lin,
                y: 0.0,
                z: 0.0,
            },
            angular: msgs::Vector3 {
                x: 0.0,
                y: 0.0,
                z: omega,
            },
        };
        let sent = match &self.ros.command {
            CommandOut::Twist(p) => p.publish(twist).map_err(|e| format!("{e:?}")),
            CommandOut::TwistStamped(p) => p
                .publish(msgs::TwistStamped { header, twist })
                .map_err(|e| format!("{e:?}")),
            CommandOut::Ackermann(p) => p
                .publish(msgs::AckermannDriveStamped {
                    header,
                    drive: msgs::AckermannDrive {
                        steering_angle: delta as f32,
                        speed: v as f32,
                        ..msgs::AckermannDrive::default()
                    },
                })
                .map_err(|e| format!("{e:?}")),
        };
        match sent {
            Ok(()) => self.summary.commands += 1,
            Err(e) => self
                .say
                .say("publish", || format!("cannot publish the command: {e}")),
        }
    }

    fn on_commands(&mut self) {
        self.bus.commands.drain_notifications();
        loop {
            let c = match self.bus.commands.receive() {
                Ok(Some(c)) => c,
                Ok(None) => break,
                Err(e) => {
                    self.say
                        .say("bus", || format!("cannot receive a command: {e}"));
                    break;
                }
            };
            let now = self.now();
            match self.gate.on_command(now, &c) {
                Verdict::StaleSession => {
                    self.summary.stale_session += 1;
                    self.say.say("session", || {
                        format!(
                            "refused command {} of an older daemon session {}",
                            c.sequence, c.session
                        )
                    });
                    continue;
                }
                Verdict::BeforeStop => continue,
                Verdict::Resume => eprintln!(
                    "kmpc-ros2: commands again (daemon session {}, answering state {}): resuming",
                    c.session, c.state_sequence
                ),
                Verdict::Apply => {}
            }
            let (v, delta) = match CommandMode::from_u64(c.mode) {
                CommandMode::Stop => (0.0, c.delta),
                _ => (c.v, c.delta),
            };
            if !(v.is_finite() && delta.is_finite()) {
                self.say.say("command", || {
                    format!("non-finite command {} ({v}, {delta}): not sent", c.sequence)
                });
                continue;
            }
            let answered = self
                .recent
                .iter()
                .find(|r| r.0 == c.state_sequence)
                .copied();
            let stamp = answered
                .map(|r| r.1)
                .or_else(|| self.recent.back().map(|r| r.1))
                .unwrap_or(0);
            self.last_delta = delta;
            self.publish(v, delta, stamp);
            if let Some((_, _, at)) = answered
                && c.mode == CommandMode::Control as u64
                && self.latencies.len() < 1 << 22
            {
                self.latencies.push(at.elapsed().as_secs_f64() * 1e6);
            }
        }
    }

    fn on_tick(&mut self) {
        let now = self.now();
        if let Some(silence) = self.gate.on_tick(now, self.next_state) {
            eprintln!(
                "kmpc-ros2: no command for {silence:.3} s: stopping the robot (v = 0, δ held at {:.4} rad) until a controller answers again",
                self.last_delta
            );
            let stamp = self.recent.back().map_or(0, |r| r.1);
            self.publish(0.0, self.last_delta, stamp);
        }
        self.publish_diagnostics();
    }

    fn on_status(&mut self) {
        self.bus.status.drain_notifications();
        let mut newest = None;
        while let Ok(Some(s)) = self.bus.status.receive() {
            newest = Some(s);
        }
        let Some(s) = newest else { return };
        self.last_status = Some((Instant::now(), controller_status(&s, &self.robot)));
        self.publish_diagnostics();
    }

    /// The diagnostics, at 1 Hz and at once when a level changes: the daemon's newest status
    /// (STALE once none came for [`STATUS_STALE_AFTER`] s, as when kmpcd is gone) and the
    /// bridge's own. Called on each status and on each tick, so that a silent daemon shows.
    fn publish_diagnostics(&mut self) {
        // the levels first, without building the messages: this runs on every tick
        let age = self
            .last_status
            .as_ref()
            .map(|(at, _)| at.elapsed().as_secs_f64());
        let fresh = age.is_some_and(|age| age < STATUS_STALE_AFTER);
        let controller_level = match &self.last_status {
            Some((_, s)) if fresh => s.level,
            _ => crate::diagnostics::STALE,
        };
        let levels = (controller_level, self.bridge_level());
        let due = self
            .last_diagnostics
            .is_none_or(|(at, last)| at.elapsed() >= Duration::from_secs(1) || last != levels);
        if !due {
            return;
        }
        self.last_diagnostics = Some((Instant::now(), levels));
        let status = match &self.last_status {
            Some((_, s)) if fresh => s.clone(),
            last => stale_status(last.as_ref().map(|(_, s)| s), age, &self.robot),
        };
        let bridge = self.bridge_status();
        let msg = msgs::DiagnosticArray {
            header: msgs::Header {
                stamp: msgs::Time::from_ns(self.recent.back().map_or(0, |r| r.1)),
                frame_id: String::new(),
            },
            status: vec![status, bridge],
        };
        match self.ros.diagnostics.publish(msg) {
            Ok(()) => self.summary.diagnostics += 1,
            Err(e) => self
                .say
                .say("publish", || format!("cannot publish diagnostics: {e:?}")),
        }
    }

    /// The daemon's newest plan as a `nav_msgs/Path` in the odometry frame: pose `i` is the
    /// prediction `i` periods after the odometry message it was solved at (its stamp).
    fn on_plans(&mut self) {
        self.bus.plans.drain_notifications();
        loop {
            let plan = match self.bus.plans.receive() {
                Ok(Some(p)) => p,
                Ok(None) => break,
                Err(e) => {
                    self.say
                        .say("bus", || format!("cannot receive a plan: {e}"));
                    break;
                }
            };
            let msg = predicted_path(&plan, self.ts, &self.config.odom_frame);
            match self.ros.predicted_path.publish(msg) {
                Ok(()) => self.summary.predicted_paths += 1,
                Err(e) => self.say.say("publish", || {
                    format!("cannot publish the predicted path: {e:?}")
                }),
            }
        }
    }

    /// `kmpc: ros2 bridge`'s level: ERROR while stopped for no command, OK otherwise.
    fn bridge_level(&self) -> u8 {
        if self.gate.stopped() {
            crate::diagnostics::ERROR
        } else {
            crate::diagnostics::OK
        }
    }

    fn bridge_status(&self) -> msgs::DiagnosticStatus {
        let kv = |key: &str, value: u64| msgs::KeyValue {
            key: key.into(),
            value: value.to_string(),
        };
        let s = &self.summary;
        let level = self.bridge_level();
        let message = if level == crate::diagnostics::ERROR {
            "stopped: no command from kmpcd"
        } else {
            "bridging"
        }
        .to_string();
        msgs::DiagnosticStatus {
            level,
            name: "kmpc: ros2 bridge".into(),
            message,
            hardware_id: self.robot.clone(),
            values: vec![
                kv("odometry", s.odometry),
                kv("odometry rejected", s.odometry_rejected),
                kv("states", s.states),
                kv("commands", s.commands),
                kv("stale session", s.stale_session),
                kv("stops for no command", self.gate.timeouts),
                kv("paths", s.paths),
                kv("paths refused", s.paths_refused),
            ],
        }
    }

    fn on_path(&mut self) {
        loop {
            let m = match self.ros.path.take() {
                Ok(Some((m, _))) => m,
                Ok(None) => break,
                Err(e) => {
                    self.summary.paths_refused += 1;
                    self.say
                        .say("path", || format!("a Path cannot be read ({e:?}): skipped"));
                    continue;
                }
            };
            self.summary.paths += 1;
            let poses: Vec<(i64, f64, f64)> = m
                .poses
                .iter()
                .map(|p| (p.header.stamp.ns(), p.pose.position.x, p.pose.position.y))
                .collect();
            match path_points(&poses, self.config.path_speed) {
                Ok(points) => {
                    let stamp = u64::try_from(m.header.stamp.ns()).unwrap_or(0);
                    let sent = match &mut self.paths {
                        Ok(sender) => sender.send(stamp, &points).map_err(|e| e.to_string()),
                        Err(why) => Err(why.clone()),
                    };
                    let (n, span) = (points.len(), points[points.len() - 1][0]);
                    let topic = &self.config.path_topic;
                    match sent {
                        Ok(sequence) => eprintln!(
                            "kmpc-ros2: a Path of {n} reference points ({span:.2} s) on {topic} sent to kmpcd as reference path {sequence} (it switches at its next step, or refuses it with a reason on its stderr)"
                        ),
                        Err(why) => {
                            self.summary.paths_refused += 1;
                            self.say.say("path", || {
                                format!(
                                    "a Path of {n} reference points ({span:.2} s) on {topic} could not be handed to kmpcd ({why}); the reference stays"
                                )
                            });
                        }
                    }
                }
                Err(e) => {
                    self.summary.paths_refused += 1;
                    self.say.say("path", || {
                        format!("Path refused ({e}); the reference stays")
                    });
                }
            }
        }
    }
}

/// A plan as a `nav_msgs/Path` in `frame`: the poses `ts` apart from the plan's stamp.
fn predicted_path(plan: &Plan, ts: f64, frame: &str) -> msgs::Path {
    let stamp = i64::try_from(plan.stamp_ns).unwrap_or(0);
    let period = (ts * 1e9).round() as i64;
    let header = |ns: i64| msgs::Header {
        stamp: msgs::Time::from_ns(ns),
        frame_id: frame.to_string(),
    };
    msgs::Path {
        header: header(stamp),
        poses: plan
            .used()
            .iter()
            .enumerate()
            .map(|(i, p)| msgs::PoseStamped {
                header: header(stamp + i as i64 * period),
                pose: msgs::Pose {
                    position: msgs::Point {
                        x: p.x,
                        y: p.y,
                        z: 0.0,
                    },
                    orientation: quaternion_of(p.theta),
                },
            })
            .collect(),
    }
}

/// Registers an iceoryx2 listener's socket with the poll.
fn register_listener<T>(poll: &Poll, rx: &Receiver<T>, token: Token) -> Result<()>
where
    T: iceoryx2::prelude::ZeroCopySend + std::fmt::Debug + Copy + 'static,
{
    // SAFETY: the descriptor is only registered with the poll, which never closes it; the
    // listener (and so the descriptor) outlives the poll's use of it in `run`.
    #[allow(unsafe_code)]
    let fd = unsafe { rx.listener().file_descriptor().native_handle() };
    poll.registry()
        .register(&mut SourceFd(&fd), token, Interest::READABLE)
        .context("cannot poll the bus listener")
}

/// Runs the bridge until SIGINT/SIGTERM.
pub fn run(bus: &BusConfig, ts: f64, command_timeout: f64, config: Ros2Config) -> Result<Summary> {
    let b = Bus::new(bus, &bus.plant_node_name()).context("cannot join the bus")?;
    let bus_side = BusSide {
        states: b.state_sender()?,
        commands: b.command_receiver()?,
        status: b.status_receiver()?,
        plans: b.plan_receiver()?,
        _bus: b,
    };
    let mut ros = Ros::new(&config)?;
    install_signal_handlers();
    let mut poll = Poll::new().context("cannot create a poll")?;
    poll.registry()
        .register(&mut ros.odom, ODOM, Interest::READABLE)
        .context("cannot poll the odometry")?;
    poll.registry()
        .register(&mut ros.path, PATH, Interest::READABLE)
        .context("cannot poll the path")?;
    register_listener(&poll, &bus_side.commands, COMMANDS)?;
    register_listener(&poll, &bus_side.status, STATUS)?;
    register_listener(&poll, &bus_side.plans, PLANS)?;
    let mut bridge = Bridge {
        robot: bus.robot.clone(),
        ts,
        timeline: Timeline::new(ts),
        gate: CommandGate::new(command_timeout),
        started: Instant::now(),
        recent: VecDeque::with_capacity(64),
        last_delta: 0.0,
        next_state: 0,
        last_diagnostics: None,
        last_status: None,
        latencies: Vec::with_capacity(1 << 16),
        summary: Summary::default(),
        say: Say {
            counts: Default::default(),
        },
        ros,
        bus: bus_side,
        config,
        paths: kmpc_bus::PathSender::new(bus, "kmpc-ros2").map_err(|e| e.to_string()),
    };
    if let Err(why) = &bridge.paths {
        eprintln!("kmpc-ros2: Paths on the path topic will not reach kmpcd: {why}");
    }
    eprintln!(
        "kmpc-ros2: ready: {} (best effort) -> bus {} ; bus {} -> {} ({:?}, reliable), domain {}, node {}",
        bridge.config.odom_topic,
        bus.service_name("state"),
        bus.service_name("command"),
        bridge.config.command_topic,
        bridge.config.command,
        bridge.config.domain_id,
        bridge.ros.node.fully_qualified_name()
    );
    let mut events = Events::with_capacity(16);
    let tick = Duration::from_secs_f64(ts / 2.0);
    while !STOP.load(Ordering::SeqCst) {
        match poll.poll(&mut events, Some(tick)) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e).context("poll failed"),
        }
        // odometry first: a command answers a state
        bridge.on_odometry();
        bridge.on_commands();
        for event in events.iter() {
            match event.token() {
                STATUS => bridge.on_status(),
                PLANS => bridge.on_plans(),
                PATH => bridge.on_path(),
                _ => {}
            }
        }
        bridge.on_tick();
    }
    bridge.summary.stale_session = bridge.gate.stale_sessions;
    bridge.summary.command_timeouts = bridge.gate.timeouts;
    bridge.summary.latency_us = percentiles(&mut bridge.latencies);
    Ok(bridge.summary)
}

/// p50, p99, max and count of `v` (µs).
fn percentiles(v: &mut [f64]) -> Option<[f64; 4]> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    Some([at(0.5), at(0.99), v[v.len() - 1], v.len() as f64])
}

#[cfg(test)]
mod tests {
    use super::*;
    use ros2_client::dds::rustdds::cdr_encoding;

    fn odometry(stamp_ns: i64, x: f64, y: f64, yaw: f64, v: f64) -> msgs::Odometry {
        msgs::Odometry {
            header: msgs::Header {
                stamp: msgs::Time::from_ns(stamp_ns),
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            pose: msgs::PoseWithCovariance {
                pose: msgs::Pose {
                    position: msgs::Point { x, y, z: 0.0 },
                    orientation: quaternion_of(yaw),
                },
                ..Default::default()
            },
            twist: msgs::TwistWithCovariance {
                twist: msgs::Twist {
                    linear: msgs::Vector3 {
                        x: v,
                        y: 0.0,
                        z: 0.0,
                    },
                    ..Default::default()
                },
                ..Default::default()
            },
        }
    }

    #[test]
    fn odometry_has_the_cdr_layout_of_nav_msgs() {
        // header (8 + 4 + "odom\0" = 17, padded to 20), child_frame_id (4 + 10 = 34, padded
        // to 40), pose 7 doubles + 36, twist 6 + 36: 40 + 8 * 85 = 720 bytes
        let m = odometry(1_500_000_000, 1.0, 2.0, 0.5, 0.25);
        let bytes = cdr_encoding::to_vec::<_, byteorder::LittleEndian>(&m).unwrap();
        assert_eq!(bytes.len(), 720);
        let f = |at: usize| f64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
        assert_eq!((f(40), f(48)), (1.0, 2.0));
        assert_eq!(
            f(40 + 8 * 43),
            0.25,
            "twist.linear.x after the pose covariance"
        );
        let back: msgs::Odometry = cdr_encoding::from_bytes::<_, byteorder::LittleEndian>(&bytes)
            .unwrap()
            .0;
        assert_eq!(back, m);
        assert!((yaw_of(&back.pose.pose.orientation) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn a_plan_becomes_a_path_of_poses_one_period_apart() {
        let mut plan = Plan {
            stamp_ns: 1_700_000_000_250_000_000,
            len: 3,
            ..Plan::default()
        };
        for (i, p) in plan.points.iter_mut().enumerate().take(4) {
            *p = kmpc_bus::PlanPoint {
                x: i as f64,
                y: -(i as f64),
                theta: 0.1 * i as f64,
            };
        }
        let path = predicted_path(&plan, 0.05, "odom");
        assert_eq!(path.header.stamp.ns(), 1_700_000_000_250_000_000);
        assert_eq!(path.header.frame_id, "odom");
        assert_eq!(path.poses.len(), 3, "the used points only");
        for (i, p) in path.poses.iter().enumerate() {
            assert_eq!(
                p.header.stamp.ns(),
                1_700_000_000_250_000_000 + i as i64 * 50_000_000
            );
            assert_eq!(
                (p.pose.position.x, p.pose.position.y),
                (i as f64, -(i as f64))
            );
            assert!((yaw_of(&p.pose.orientation) - 0.1 * i as f64).abs() < 1e-15);
        }
    }

    #[test]
    fn the_log_s_ros2_messages_are_the_bytes_ros2_client_writes() {
        // the daemon's log encodes with ros2_cdr; the bridge publishes with cdr-encoding: the
        // same messages must be the same bytes (after ros2_cdr's encapsulation header)
        let pose = ros2_cdr::write::Pose2 {
            x: 1.0,
            y: 2.0,
            yaw: 0.5,
        };
        let mut buf = Vec::new();
        let mut m = odometry(1_500_000_000, 1.0, 2.0, 0.5, 0.25);
        m.twist.twist.angular.z = -0.75;
        ros2_cdr::write::encode_odometry(
            &mut buf,
            1_500_000_000,
            "odom",
            "base_link",
            pose,
            0.25,
            -0.75,
        );
        assert_eq!(&buf[..4], &[0, 1, 0, 0]);
        assert_eq!(&buf[4..], le(&m));
        let t = msgs::Twist {
            linear: msgs::Vector3 {
                x: 0.8,
                ..Default::default()
            },
            angular: msgs::Vector3 {
                z: 0.3,
                ..Default::default()
            },
        };
        ros2_cdr::write::encode_twist(&mut buf, 0.8, 0.3);
        assert_eq!(&buf[4..], le(&t));
        let mut plan = Plan {
            stamp_ns: 1_700_000_000_250_000_000,
            len: 4,
            ..Plan::default()
        };
        for (i, p) in plan.points.iter_mut().enumerate().take(4) {
            *p = kmpc_bus::PlanPoint {
                x: i as f64,
                y: 0.5 * i as f64,
                theta: 0.1 * i as f64,
            };
        }
        let path = predicted_path(&plan, 0.05, "map_frame");
        let poses = plan.used().iter().enumerate().map(|(i, p)| {
            let stamp = 1_700_000_000_250_000_000 + i as i64 * 50_000_000;
            let pose = ros2_cdr::write::Pose2 {
                x: p.x,
                y: p.y,
                yaw: p.theta,
            };
            (stamp, pose)
        });
        ros2_cdr::write::encode_path(&mut buf, 1_700_000_000_250_000_000, "map_frame", poses);
        assert_eq!(&buf[4..], le(&path));
    }

    /// cdr-encoding's little-endian bytes of a message (no encapsulation header).
    fn le<T: serde::Serialize>(m: &T) -> Vec<u8> {
        cdr_encoding::to_vec::<_, byteorder::LittleEndian>(m).unwrap()
    }

    #[test]
    fn percentiles_of_latencies() {
        assert_eq!(percentiles(&mut []), None);
        let mut v: Vec<f64> = (1..=100).rev().map(f64::from).collect();
        assert_eq!(percentiles(&mut v), Some([51.0, 99.0, 100.0, 100.0]));
    }
}
