//! Reading: the few ROS 2 messages a robot log needs, from their CDR bytes:
//! `nav_msgs/msg/Odometry`, `geometry_msgs/msg/Twist` and `TwistStamped`,
//! `ackermann_msgs/msg/AckermannDriveStamped`. Only the fields used are decoded, the rest
//! skipped by their known sizes; a message too short for a field is an error naming the field.
//! Either byte order is read (a DDS peer may write big-endian CDR).

use crate::{HEADER, quaternion_yaw};
use std::fmt;

/// A message that cannot be read: which field, where, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CdrError {
    /// The field being read (`pose.pose.orientation.w`, …).
    pub field: &'static str,
    /// Byte offset in the message (header included).
    pub offset: usize,
    /// What is wrong.
    pub reason: String,
}

impl fmt::Display for CdrError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "field `{}` at byte {}: {}",
            self.field, self.offset, self.reason
        )
    }
}

impl std::error::Error for CdrError {}

/// Reads the fields of one CDR message in order.
pub struct CdrReader<'a> {
    data: &'a [u8],
    /// Offset of the next byte, in `data` (header included).
    pos: usize,
    little_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// A reader after the encapsulation header of `data` (plain CDR, either byte order).
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        let err = |reason: String| CdrError {
            field: "encapsulation header",
            offset: 0,
            reason,
        };
        if data.len() < HEADER {
            return Err(err(format!(
                "the message has {} bytes, fewer than the 4 of the header",
                data.len()
            )));
        }
        let little_endian = match [data[0], data[1]] {
            [0x00, 0x01] => true,
            [0x00, 0x00] => false,
            id => {
                return Err(err(format!(
                    "representation {:02x} {:02x} is not plain CDR (00 00 or 00 01)",
                    id[0], id[1]
                )));
            }
        };
        Ok(Self {
            data,
            pos: HEADER,
            little_endian,
        })
    }

    /// The next `N` bytes of `field`, after aligning to `N` (1, 2, 4 or 8).
    fn take<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], CdrError> {
        let body = self.pos - HEADER;
        let start = self.pos + (N - body % N) % N;
        let bytes = self
            .data
            .get(start..start + N)
            .ok_or_else(|| self.short(field, start, N))?;
        self.pos = start + N;
        Ok(bytes.try_into().expect("N bytes"))
    }

    fn short(&self, field: &'static str, offset: usize, need: usize) -> CdrError {
        CdrError {
            field,
            offset,
            reason: format!(
                "needs {need} bytes, the message ends after {} (truncated, or not this type)",
                self.data.len()
            ),
        }
    }

    /// A `float64`.
    pub fn f64(&mut self, field: &'static str) -> Result<f64, CdrError> {
        let b = self.take::<8>(field)?;
        Ok(if self.little_endian {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    /// A `float32`, widened.
    pub fn f32(&mut self, field: &'static str) -> Result<f64, CdrError> {
        let b = self.take::<4>(field)?;
        Ok(f64::from(if self.little_endian {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        }))
    }

    /// A `uint32`.
    pub fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        let b = self.take::<4>(field)?;
        Ok(if self.little_endian {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    /// An `int32`.
    pub fn i32(&mut self, field: &'static str) -> Result<i32, CdrError> {
        Ok(self.u32(field)? as i32)
    }

    /// A `string`: skipped (its length checked).
    pub fn skip_string(&mut self, field: &'static str) -> Result<(), CdrError> {
        let len = self.u32(field)? as usize;
        if self.data.len() - self.pos < len {
            return Err(self.short(field, self.pos, len));
        }
        self.pos += len;
        Ok(())
    }

    /// `n` `float64`s (a fixed array): skipped.
    pub fn skip_f64s(&mut self, field: &'static str, n: usize) -> Result<(), CdrError> {
        if n > 0 {
            self.f64(field)?;
            let rest = 8 * (n - 1);
            if self.data.len() - self.pos < rest {
                return Err(self.short(field, self.pos, rest));
            }
            self.pos += rest;
        }
        Ok(())
    }

    /// `builtin_interfaces/Time` (`int32 sec, uint32 nanosec`) in nanoseconds.
    pub fn time_ns(&mut self, field: &'static str) -> Result<i64, CdrError> {
        let sec = self.i32(field)?;
        let nanosec = self.u32(field)?;
        Ok(i64::from(sec) * 1_000_000_000 + i64::from(nanosec))
    }

    /// `std_msgs/Header` (`stamp`, `frame_id`): the stamp in nanoseconds.
    pub fn header(&mut self) -> Result<i64, CdrError> {
        let stamp = self.time_ns("header.stamp")?;
        self.skip_string("header.frame_id")?;
        Ok(stamp)
    }
}

/// What a robot log needs of `nav_msgs/msg/Odometry`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry {
    /// `header.stamp` (ns).
    pub stamp_ns: i64,
    /// `pose.pose.position.x` (m).
    pub x: f64,
    /// `pose.pose.position.y` (m).
    pub y: f64,
    /// The yaw of `pose.pose.orientation` (rad, in (−π, π]).
    pub yaw: f64,
    /// `twist.twist.linear.x` (m/s, in `child_frame_id`: the forward speed).
    pub v: f64,
}

impl Odometry {
    /// Decodes the CDR bytes of an Odometry message.
    pub fn from_cdr(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        let stamp_ns = r.header()?;
        r.skip_string("child_frame_id")?;
        let x = r.f64("pose.pose.position.x")?;
        let y = r.f64("pose.pose.position.y")?;
        r.f64("pose.pose.position.z")?;
        let qx = r.f64("pose.pose.orientation.x")?;
        let qy = r.f64("pose.pose.orientation.y")?;
        let qz = r.f64("pose.pose.orientation.z")?;
        let qw = r.f64("pose.pose.orientation.w")?;
        r.skip_f64s("pose.covariance", 36)?;
        let v = r.f64("twist.twist.linear.x")?;
        r.f64("twist.twist.linear.y")?;
        r.f64("twist.twist.linear.z")?;
        r.f64("twist.twist.angular.x")?;
        r.f64("twist.twist.angular.y")?;
        r.f64("twist.twist.angular.z")?;
        r.skip_f64s("twist.covariance", 36)?;
        Ok(Self {
            stamp_ns,
            x,
            y,
            yaw: quaternion_yaw(qx, qy, qz, qw),
            v,
        })
    }
}

/// `geometry_msgs/msg/Twist`'s forward speed and yaw rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Twist {
    /// `linear.x` (m/s).
    pub v: f64,
    /// `angular.z` (rad/s).
    pub omega: f64,
}

impl Twist {
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let v = r.f64("twist.linear.x")?;
        r.f64("twist.linear.y")?;
        r.f64("twist.linear.z")?;
        r.f64("twist.angular.x")?;
        r.f64("twist.angular.y")?;
        let omega = r.f64("twist.angular.z")?;
        Ok(Self { v, omega })
    }

    /// Decodes the CDR bytes of a Twist message.
    pub fn from_cdr(data: &[u8]) -> Result<Self, CdrError> {
        Self::read(&mut CdrReader::new(data)?)
    }

    /// Decodes a TwistStamped message: its `header.stamp` (ns) and twist.
    pub fn stamped_from_cdr(data: &[u8]) -> Result<(i64, Self), CdrError> {
        let mut r = CdrReader::new(data)?;
        let stamp = r.header()?;
        Ok((stamp, Self::read(&mut r)?))
    }
}

/// `ackermann_msgs/msg/AckermannDriveStamped`'s stamp, speed and steering angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AckermannDrive {
    /// `header.stamp` (ns).
    pub stamp_ns: i64,
    /// `drive.speed` (m/s).
    pub speed: f64,
    /// `drive.steering_angle` (rad).
    pub steering_angle: f64,
}

impl AckermannDrive {
    /// Decodes the CDR bytes of an AckermannDriveStamped message.
    pub fn from_cdr(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        let stamp_ns = r.header()?;
        let steering_angle = r.f32("drive.steering_angle")?;
        r.f32("drive.steering_angle_velocity")?;
        let speed = r.f32("drive.speed")?;
        r.f32("drive.acceleration")?;
        r.f32("drive.jerk")?;
        Ok(Self {
            stamp_ns,
            speed,
            steering_angle,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Builds CDR bytes by hand: little- or big-endian, each value aligned to its size.
    struct Cdr {
        bytes: Vec<u8>,
        little: bool,
    }

    impl Cdr {
        fn new(little: bool) -> Self {
            let bytes = if little {
                vec![0, 1, 0, 0]
            } else {
                vec![0, 0, 0, 0]
            };
            Self { bytes, little }
        }
        fn align(&mut self, n: usize) {
            while !(self.bytes.len() - 4).is_multiple_of(n) {
                self.bytes.push(0);
            }
        }
        fn u32(&mut self, v: u32) -> &mut Self {
            self.align(4);
            let b = if self.little {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            };
            self.bytes.extend_from_slice(&b);
            self
        }
        fn f32(&mut self, v: f32) -> &mut Self {
            self.u32(v.to_bits())
        }
        fn f64(&mut self, v: f64) -> &mut Self {
            self.align(8);
            let b = if self.little {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            };
            self.bytes.extend_from_slice(&b);
            self
        }
        fn string(&mut self, s: &str) -> &mut Self {
            self.u32(s.len() as u32 + 1);
            self.bytes.extend_from_slice(s.as_bytes());
            self.bytes.push(0);
            self
        }
        fn header(&mut self, sec: i32, nanosec: u32, frame: &str) -> &mut Self {
            self.u32(sec as u32).u32(nanosec).string(frame)
        }
    }

    fn odometry(little: bool, frame: &str, yaw: f64) -> Vec<u8> {
        let mut c = Cdr::new(little);
        c.header(12, 500_000_000, frame).string("base_link");
        c.f64(1.5).f64(-2.25).f64(0.0);
        c.f64(0.0)
            .f64(0.0)
            .f64((yaw / 2.0).sin())
            .f64((yaw / 2.0).cos());
        for i in 0..36 {
            c.f64(i as f64);
        }
        c.f64(0.75).f64(0.0).f64(0.0).f64(0.0).f64(0.0).f64(0.3);
        for _ in 0..36 {
            c.f64(0.0);
        }
        c.bytes
    }

    #[test]
    fn odometry_in_either_byte_order_and_any_frame_name_length() {
        // frame names of 1..=8 characters move every later field across alignment boundaries
        for little in [true, false] {
            for frame in ["o", "od", "odo", "odom", "odom1", "map_odom", "a/b/c/de"] {
                let m = Odometry::from_cdr(&odometry(little, frame, 2.5)).unwrap();
                assert_eq!(m.stamp_ns, 12_500_000_000);
                assert_eq!((m.x, m.y, m.v), (1.5, -2.25, 0.75));
                assert!((m.yaw - 2.5).abs() < 1e-15, "{}", m.yaw);
            }
        }
    }

    #[test]
    fn a_truncated_message_names_the_field() {
        let bytes = odometry(true, "odom", 0.1);
        let e = Odometry::from_cdr(&bytes[..bytes.len() - 100]).unwrap_err();
        assert_eq!(e.field, "twist.covariance");
        let e = Odometry::from_cdr(&bytes[..56]).unwrap_err();
        assert_eq!(e.field, "pose.pose.position.y", "{e}");
        assert!(e.to_string().contains("truncated"), "{e}");
        let e = Odometry::from_cdr(&[0, 1]).unwrap_err();
        assert_eq!(e.field, "encapsulation header");
        // a parameter-list encapsulation (00 03) is not plain CDR
        let e = Odometry::from_cdr(&[0, 3, 0, 0, 1, 2, 3, 4]).unwrap_err();
        assert!(e.reason.contains("00 03"), "{e}");
        // a string length past the end
        let mut c = Cdr::new(true);
        c.u32(1).u32(0).u32(1000);
        let e = Odometry::from_cdr(&c.bytes).unwrap_err();
        assert_eq!(e.field, "header.frame_id");
    }

    #[test]
    fn twist_twist_stamped_and_ackermann() {
        let mut c = Cdr::new(true);
        c.f64(0.8).f64(9.0).f64(9.0).f64(9.0).f64(9.0).f64(-0.4);
        assert_eq!(
            Twist::from_cdr(&c.bytes).unwrap(),
            Twist {
                v: 0.8,
                omega: -0.4
            }
        );
        let mut c = Cdr::new(false);
        c.header(-1, 999_999_999, "base_link");
        c.f64(0.8).f64(0.0).f64(0.0).f64(0.0).f64(0.0).f64(0.25);
        let (stamp, t) = Twist::stamped_from_cdr(&c.bytes).unwrap();
        assert_eq!(stamp, -1);
        assert_eq!(
            t,
            Twist {
                v: 0.8,
                omega: 0.25
            }
        );
        let mut c = Cdr::new(true);
        c.header(3, 7, "")
            .f32(0.125)
            .f32(9.0)
            .f32(1.5)
            .f32(9.0)
            .f32(9.0);
        assert_eq!(
            AckermannDrive::from_cdr(&c.bytes).unwrap(),
            AckermannDrive {
                stamp_ns: 3_000_000_007,
                speed: 1.5,
                steering_angle: 0.125
            }
        );
        let e = AckermannDrive::from_cdr(&c.bytes[..c.bytes.len() - 4]).unwrap_err();
        assert_eq!(e.field, "drive.jerk");
    }

    #[test]
    fn yaw_of_quaternions() {
        for yaw in [-3.0, -1.0, 0.0, 0.5, 3.1] {
            let q = quaternion_yaw(0.0, 0.0, (yaw / 2.0_f64).sin(), (yaw / 2.0_f64).cos());
            assert!((q - yaw).abs() < 1e-15);
        }
        // the same rotation with q and -q
        assert!((quaternion_yaw(0.0, 0.0, -(0.5f64).sin(), -(0.5f64).cos()) - 1.0).abs() < 1e-15);
        // yaw 0.7 after a roll of 0.2 (z-y-x Euler angles): the yaw is unchanged
        let (r, p, y) = (0.2f64, 0.0f64, 0.7f64);
        let (cr, sr, cp, sp, cy, sy) = (
            (r / 2.0).cos(),
            (r / 2.0).sin(),
            (p / 2.0).cos(),
            (p / 2.0).sin(),
            (y / 2.0).cos(),
            (y / 2.0).sin(),
        );
        let (w, x, qy, z) = (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        );
        assert!((quaternion_yaw(x, qy, z, w) - 0.7).abs() < 1e-15);
    }
}
