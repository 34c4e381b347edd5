//! The log's ROS 2 channels (`[logging] ros2_schemas`): the states, commands and plans once
//! more, as the ROS 2 messages a robot's own recording has (CDR, `ros2msg` schemas,
//! [`ros2_cdr`]), so that `ros2 bag play` and Foxglove's ROS 2 panels read the log:
//!
//! - `/odom`, `nav_msgs/msg/Odometry`, each accepted state: the pose of `base_frame` in
//!   `odom_frame` at the state's stamp, `twist.linear.x = v` and `twist.angular.z =
//!   v tan δ / ℓ` (the state's speed and steering of the sample before it);
//! - `/cmd_vel`, `geometry_msgs/msg/Twist`, each command: `linear.x = v`,
//!   `angular.z = v tan δ / ℓ`, as the bridge sends it;
//! - `/kmpc/predicted_path`, `nav_msgs/msg/Path`, each plan: pose `i` is the prediction
//!   `i · Ts` after the state it was solved at, stamped with that state's stamp plus
//!   `i · Ts`, its orientation the predicted heading, in `odom_frame` (as the bridge publishes
//!   it).
//!
//! Each message's MCAP log time is the wall clock, as for every other channel; its publish
//! time is the plant clock (the state's stamp; for a command, the stamp of the state it
//! answers), which `kmpc import --rosbag` times a Twist by.
use super::record::PlanRecord;
use crate::config::Ros2LogFrames;
use kmpc_bus::messages::{Command, RobotState};
use ros2_cdr::write::{Pose2, encode_odometry, encode_path, encode_twist};

/// Topic of the odometry.
pub const ODOM: &str = "/odom";
/// Topic of the commands.
pub const CMD_VEL: &str = "/cmd_vel";
/// Topic of the plans.
pub const PREDICTED_PATH: &str = "/kmpc/predicted_path";

/// What the ROS 2 messages need besides the records: the frames, ℓ and the period.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Log {
    /// The frames and ℓ.
    pub frames: Ros2LogFrames,
    /// The controller period Ts (s): the poses of a plan are Ts apart.
    pub ts: f64,
}

/// A plant clock (ns) as a ROS 2 stamp's nanoseconds.
fn stamp(ns: u64) -> i64 {
    i64::try_from(ns).unwrap_or(i64::MAX)
}

impl Ros2Log {
    /// The kinematic yaw rate `ω = v tan δ / ℓ` of `(v, δ)`.
    fn yaw_rate(&self, v: f64, delta: f64) -> f64 {
        v * delta.tan() / self.frames.wheelbase
    }

    /// The odometry of a state, into `buf`.
    pub fn odometry(&self, msg: &RobotState, buf: &mut Vec<u8>) {
        let pose = Pose2 {
            x: msg.x,
            y: msg.y,
            yaw: msg.theta,
        };
        let omega = self.yaw_rate(msg.v, msg.delta);
        let f = &self.frames;
        encode_odometry(
            buf,
            stamp(msg.stamp_ns),
            &f.odom_frame,
            &f.base_frame,
            pose,
            msg.v,
            omega,
        );
    }

    /// The Twist of a command, into `buf`.
    pub fn twist(&self, c: &Command, buf: &mut Vec<u8>) {
        encode_twist(buf, c.v, self.yaw_rate(c.v, c.delta));
    }

    /// The Path of a plan, into `buf`.
    pub fn path(&self, p: &PlanRecord, buf: &mut Vec<u8>) {
        let t0 = stamp(p.stamp_ns);
        let period = (self.ts * 1e9).round() as i64;
        let poses = p.points.iter().enumerate().map(|(i, y)| {
            let pose = Pose2 {
                x: y[0],
                y: y[1],
                yaw: y[2],
            };
            (t0.saturating_add(i as i64 * period), pose)
        });
        encode_path(buf, t0, &self.frames.odom_frame, poses);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ros2_cdr::{CdrReader, Odometry, Twist};

    fn log() -> Ros2Log {
        Ros2Log {
            frames: Ros2LogFrames {
                wheelbase: 0.25,
                ..Ros2LogFrames::default()
            },
            ts: 0.05,
        }
    }

    #[test]
    fn a_state_and_a_command_as_odometry_and_twist() {
        let mut buf = Vec::new();
        let s = RobotState {
            stamp_ns: 3_050_000_000,
            x: 1.0,
            y: 2.0,
            theta: 7.0,
            v: 0.5,
            delta: 0.1,
            ..RobotState::default()
        };
        log().odometry(&s, &mut buf);
        let m = Odometry::from_cdr(&buf).unwrap();
        assert_eq!((m.stamp_ns, m.x, m.y, m.v), (3_050_000_000, 1.0, 2.0, 0.5));
        // the unwrapped heading, wrapped by the quaternion
        assert!((m.yaw - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
        assert_eq!(&buf[16..21], b"odom\0");
        assert_eq!(&buf[28..38], b"base_link\0");
        let c = Command {
            v: 0.5,
            delta: 0.1,
            ..Command::default()
        };
        log().twist(&c, &mut buf);
        let t = Twist::from_cdr(&buf).unwrap();
        assert_eq!(t.v, 0.5);
        assert!((t.omega - 0.5 * 0.1f64.tan() / 0.25).abs() < 1e-15);
    }

    #[test]
    fn a_plan_is_a_path_of_poses_ts_apart() {
        let p = PlanRecord {
            log_ns: 9,
            stamp_ns: 1_000_000_000,
            k: 20,
            points: vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.1], [0.2, 0.01, 0.2]],
        };
        let mut buf = Vec::new();
        log().path(&p, &mut buf);
        let mut r = CdrReader::new(&buf).unwrap();
        assert_eq!(r.header().unwrap(), 1_000_000_000);
        assert_eq!(r.u32("poses").unwrap(), 3);
        for (i, y) in p.points.iter().enumerate() {
            assert_eq!(r.header().unwrap(), 1_000_000_000 + i as i64 * 50_000_000);
            assert_eq!((r.f64("x").unwrap(), r.f64("y").unwrap()), (y[0], y[1]));
            r.f64("z").unwrap();
            let q: Vec<f64> = (0..4).map(|_| r.f64("q").unwrap()).collect();
            let yaw = ros2_cdr::quaternion_yaw(q[0], q[1], q[2], q[3]);
            assert!((yaw - y[2]).abs() < 1e-15);
        }
    }
}
