//! Records as messages: what each [`LogRecord`] and [`PlanRecord`] becomes on which channel,
//! encoded (JSON for our types, the SDK's protobuf for Foxglove's, CDR for the ROS 2 channels
//! of an encoder made [`Encoder::with_ros2`]). The log writer and the live view both go
//! through it, so that the live view publishes what the log holds.
use super::record::{
    LogRecord, PlanRecord, command_json, estimate_json, incident_json, reference_json, state_json,
    step_json,
};
use super::ros2::{self, Ros2Log};
use super::schemas;
use super::viz;
use anyhow::Result;
use serde_json::Value;

/// One encoded message: topic, log time (wall clock, ns), publish time (plant clock, ns),
/// the bytes.
pub type Emit<'a> = dyn FnMut(&'static str, u64, u64, &[u8]) -> Result<()> + 'a;

/// Turns records into encoded messages, in a buffer reused from one to the next.
#[derive(Debug, Default)]
pub struct Encoder {
    buf: Vec<u8>,
    /// The ROS 2 channels' settings, when they are written.
    ros2: Option<Ros2Log>,
}

impl Encoder {
    /// An encoder with a buffer for the usual message.
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(4096),
            ros2: None,
        }
    }

    /// An encoder that also writes the ROS 2 channels ([`super::ros2`]) when `ros2` is set.
    pub fn with_ros2(ros2: Option<Ros2Log>) -> Self {
        Self {
            ros2,
            ..Self::new()
        }
    }

    /// A JSON message.
    pub fn json(
        &mut self,
        topic: &'static str,
        log_ns: u64,
        publish_ns: u64,
        value: &Value,
        emit: &mut Emit,
    ) -> Result<()> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, value)?;
        emit(topic, log_ns, publish_ns, &self.buf)
    }

    fn pose(
        &mut self,
        topic: &'static str,
        log_ns: u64,
        stamp_ns: u64,
        [x, y, theta]: [f64; 3],
        emit: &mut Emit,
    ) -> Result<()> {
        viz::encode(&viz::pose_in_frame(stamp_ns, x, y, theta), &mut self.buf)?;
        emit(topic, log_ns, stamp_ns, &self.buf)
    }

    /// The messages of one record: a state (and the robot's pose when accepted and finite),
    /// a command, a step (its report, the reference point and pose, the ESO estimate), a
    /// fault or an event.
    pub fn record(&mut self, r: &LogRecord, emit: &mut Emit) -> Result<()> {
        match r {
            LogRecord::State {
                log_ns,
                msg,
                accepted,
            } => {
                let v = state_json(msg, *accepted);
                self.json(schemas::STATE, *log_ns, msg.stamp_ns, &v, emit)?;
                let pose = [msg.x, msg.y, msg.theta];
                if *accepted && pose.iter().all(|v| v.is_finite()) {
                    self.pose(schemas::POSE, *log_ns, msg.stamp_ns, pose, emit)?;
                    if let Some(r) = &self.ros2 {
                        r.odometry(msg, &mut self.buf);
                        emit(ros2::ODOM, *log_ns, msg.stamp_ns, &self.buf)?;
                    }
                }
            }
            LogRecord::Command { log_ns, msg } => {
                self.json(
                    schemas::COMMAND,
                    *log_ns,
                    msg.stamp_ns,
                    &command_json(msg),
                    emit,
                )?;
                if let Some(r) = &self.ros2 {
                    r.twist(msg, &mut self.buf);
                    emit(ros2::CMD_VEL, *log_ns, msg.stamp_ns, &self.buf)?;
                }
            }
            LogRecord::Step {
                log_ns,
                sequence,
                state_sequence,
                stamp_ns,
                report,
                reference,
            } => {
                let v = step_json(*stamp_ns, *sequence, *state_sequence, report);
                self.json(schemas::STEP, *log_ns, *stamp_ns, &v, emit)?;
                let v = reference_json(reference);
                self.json(schemas::REFERENCE, *log_ns, *stamp_ns, &v, emit)?;
                let pose = [reference.x, reference.y, reference.theta];
                self.pose(schemas::REFERENCE_POSE, *log_ns, *stamp_ns, pose, emit)?;
                if let Some(d) = &report.disturbance {
                    let v = estimate_json(*stamp_ns, *state_sequence, d);
                    self.json(schemas::ESTIMATE, *log_ns, *stamp_ns, &v, emit)?;
                }
            }
            LogRecord::Incident { log_ns, incident } => {
                let topic = if incident.kind.is_fault() {
                    schemas::FAULTS
                } else {
                    schemas::EVENTS
                };
                let v = incident_json(incident);
                self.json(topic, *log_ns, incident.stamp_ns, &v, emit)?;
            }
        }
        Ok(())
    }

    /// The plan of a solve, as the line of the entity `plan`.
    pub fn plan(&mut self, p: &PlanRecord, emit: &mut Emit) -> Result<()> {
        let scene = viz::line_scene(p.stamp_ns, viz::PLAN_ENTITY, &p.points, viz::PLAN_COLOR);
        viz::encode(&scene, &mut self.buf)?;
        emit(schemas::PLAN, p.log_ns, p.stamp_ns, &self.buf)?;
        if let Some(r) = &self.ros2 {
            r.path(p, &mut self.buf);
            emit(ros2::PREDICTED_PATH, p.log_ns, p.stamp_ns, &self.buf)?;
        }
        Ok(())
    }

    /// The reference path, as the line of the entity `reference`.
    pub fn reference_path(
        &mut self,
        log_ns: u64,
        points: &[[f64; 2]],
        emit: &mut Emit,
    ) -> Result<()> {
        let scene = viz::line_scene(0, viz::REFERENCE_ENTITY, points, viz::REFERENCE_COLOR);
        viz::encode(&scene, &mut self.buf)?;
        emit(schemas::REFERENCE_PATH, log_ns, 0, &self.buf)
    }
}
