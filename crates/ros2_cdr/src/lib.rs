//! The few ROS 2 messages koopman-mpc reads and writes, as CDR bytes, and their schemas.
//!
//! A ROS 2 message on the wire, and in a rosbag2 recording, is OMG CDR as ROS 2's DDS layers
//! write it: a 4-byte encapsulation header (`00 01`: little-endian CDR, `00 00`: big-endian;
//! two option bytes, `00 00`) and then the fields in declaration order, nested messages
//! inline, each primitive aligned to its own size counted from the end of the header (a
//! `float64` starts at a multiple of 8 bytes into the body); a `string` is a `uint32` length
//! that counts its terminating NUL, then the bytes and the NUL; a sequence (`T[]`) is a
//! `uint32` count, then the elements; a fixed array (`float64[36]`) is its elements alone.
//!
//! - [`read`]: decoding (either byte order) of `nav_msgs/msg/Odometry`,
//!   `geometry_msgs/msg/Twist` and `TwistStamped`, `ackermann_msgs/msg/AckermannDriveStamped`,
//!   the fields a robot log needs (`kmpc import --rosbag`);
//! - [`write`]: encoding (little-endian, as ROS 2 writes it) of `nav_msgs/msg/Odometry`,
//!   `geometry_msgs/msg/Twist` and `nav_msgs/msg/Path` for a planar robot (the daemon's log
//!   with `[logging] ros2_schemas`);
//! - [`schema`]: the `ros2msg` schemas of those types as rosbag2 stores them in MCAP (schema
//!   encoding `ros2msg`, message encoding `cdr`, schema name `pkg/msg/Type`).
//!
//! Pure: no I/O and no dependencies.
#![warn(missing_docs)]

pub mod read;
pub mod schema;
pub mod write;

pub use read::{AckermannDrive, CdrError, CdrReader, Odometry, Twist};
pub use write::CdrWriter;

/// Size of the encapsulation header.
pub const HEADER: usize = 4;

/// The yaw (rotation about z) of the unit quaternion `(x, y, z, w)`, in (−π, π]: the
/// heading of REP 103 (x forward, z up), also for a quaternion with roll or pitch:
/// `atan2(2(wz + xy), 1 − 2(y² + z²))`.
pub fn quaternion_yaw(x: f64, y: f64, z: f64, w: f64) -> f64 {
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// The unit quaternion `(x, y, z, w)` of a rotation by `yaw` about z:
/// `(0, 0, sin(yaw/2), cos(yaw/2))`.
pub fn yaw_quaternion(yaw: f64) -> [f64; 4] {
    let (s, c) = (0.5 * yaw).sin_cos();
    [0.0, 0.0, s, c]
}
