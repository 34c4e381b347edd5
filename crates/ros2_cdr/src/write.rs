//! Writing: little-endian CDR (encapsulation `00 01 00 00`, as ROS 2 writes it) of the
//! messages of a planar robot: `nav_msgs/msg/Odometry`, `geometry_msgs/msg/Twist` and
//! `nav_msgs/msg/Path`. A pose is planar ([`Pose2`]): the position at `z = 0` and the heading
//! as the rotation about z, `q = (0, 0, sin(θ/2), cos(θ/2))`. Each function clears the
//! buffer it is given and writes one whole message into it, so a buffer kept from one message
//! to the next allocates only while it grows.
use crate::{HEADER, yaw_quaternion};

/// A planar pose: the position `(x, y)` (m) at `z = 0`, the heading `yaw` (rad) about z.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// The heading (rad).
    pub yaw: f64,
}

/// Writes the fields of one little-endian CDR message in order, each aligned to its size
/// from the end of the encapsulation header.
pub struct CdrWriter<'a> {
    buf: &'a mut Vec<u8>,
}

impl<'a> CdrWriter<'a> {
    /// A message in `buf` (cleared), after its encapsulation header.
    pub fn new(buf: &'a mut Vec<u8>) -> Self {
        buf.clear();
        buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Self { buf }
    }

    /// Pads with zeros to a multiple of `n` bytes after the header.
    fn align(&mut self, n: usize) {
        let pad = (n - (self.buf.len() - HEADER) % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `string`: its length counting the terminating NUL, the bytes, the NUL.
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// `builtin_interfaces/Time` of `ns` nanoseconds: `sec = ⌊ns / 10⁹⌋` (saturated to
    /// `int32`), `nanosec = ns mod 10⁹` (in 0 ..= 999,999,999, also before 1970).
    pub fn time_ns(&mut self, ns: i64) {
        let sec = ns.div_euclid(1_000_000_000);
        let sec = sec.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32;
        self.i32(sec);
        self.u32(ns.rem_euclid(1_000_000_000) as u32);
    }

    /// `std_msgs/Header`: the stamp (ns) and the frame.
    pub fn header(&mut self, stamp_ns: i64, frame_id: &str) {
        self.time_ns(stamp_ns);
        self.string(frame_id);
    }

    /// `geometry_msgs/Pose` of a planar pose.
    pub fn pose(&mut self, p: Pose2) {
        for v in [p.x, p.y, 0.0] {
            self.f64(v);
        }
        for v in yaw_quaternion(p.yaw) {
            self.f64(v);
        }
    }

    /// `geometry_msgs/Twist` of a planar motion: `linear = (v, 0, 0)`, `angular = (0, 0, ω)`.
    pub fn twist(&mut self, v: f64, omega: f64) {
        for x in [v, 0.0, 0.0, 0.0, 0.0, omega] {
            self.f64(x);
        }
    }

    /// `n` zero `float64`s (a fixed array: no count).
    pub fn zeros(&mut self, n: usize) {
        self.align(8);
        self.buf.resize(self.buf.len() + 8 * n, 0);
    }

    /// Starts a sequence: a `uint32` count of 0, to be set by [`CdrWriter::set_count`] once
    /// the elements are written; returns where the count is.
    pub fn begin_sequence(&mut self) -> usize {
        self.u32(0);
        self.buf.len() - 4
    }

    /// Sets the count at `at` (from [`CdrWriter::begin_sequence`]).
    pub fn set_count(&mut self, at: usize, count: u32) {
        self.buf[at..at + 4].copy_from_slice(&count.to_le_bytes());
    }
}

/// `nav_msgs/msg/Odometry` of a planar robot: the pose of `child_frame_id` in `frame_id` at
/// `stamp_ns`, its forward speed `v` and yaw rate `omega` (in `child_frame_id`); the
/// covariances are zero (not estimated).
pub fn encode_odometry(
    buf: &mut Vec<u8>,
    stamp_ns: i64,
    frame_id: &str,
    child_frame_id: &str,
    pose: Pose2,
    v: f64,
    omega: f64,
) {
    let mut w = CdrWriter::new(buf);
    w.header(stamp_ns, frame_id);
    w.string(child_frame_id);
    w.pose(pose);
    w.zeros(36);
    w.twist(v, omega);
    w.zeros(36);
}

/// `geometry_msgs/msg/Twist` of a planar motion: `linear.x = v`, `angular.z = omega`.
pub fn encode_twist(buf: &mut Vec<u8>, v: f64, omega: f64) {
    CdrWriter::new(buf).twist(v, omega);
}

/// `nav_msgs/msg/Path` in `frame_id` stamped `stamp_ns`: one `geometry_msgs/PoseStamped` per
/// `(stamp_ns, pose)`, each in `frame_id`.
pub fn encode_path(
    buf: &mut Vec<u8>,
    stamp_ns: i64,
    frame_id: &str,
    poses: impl IntoIterator<Item = (i64, Pose2)>,
) {
    let mut w = CdrWriter::new(buf);
    w.header(stamp_ns, frame_id);
    let at = w.begin_sequence();
    let mut n = 0u32;
    for (stamp, pose) in poses {
        w.header(stamp, frame_id);
        w.pose(pose);
        n += 1;
    }
    w.set_count(at, n);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CdrReader, Odometry, Twist};

    fn le_f64s(out: &mut Vec<u8>, vs: &[f64]) {
        for v in vs {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }

    #[test]
    fn a_twist_is_the_header_and_six_doubles() {
        let mut buf = Vec::new();
        encode_twist(&mut buf, 0.8, -0.25);
        let mut want = vec![0x00, 0x01, 0x00, 0x00];
        le_f64s(&mut want, &[0.8, 0.0, 0.0, 0.0, 0.0, -0.25]);
        assert_eq!(buf, want);
        assert_eq!(
            Twist::from_cdr(&buf).unwrap(),
            Twist {
                v: 0.8,
                omega: -0.25
            }
        );
    }

    #[test]
    fn a_path_of_one_pose_by_hand() {
        let mut buf = vec![9; 300];
        let pose = Pose2 {
            x: 1.0,
            y: -2.0,
            yaw: std::f64::consts::FRAC_PI_2,
        };
        encode_path(&mut buf, 1_500_000_000, "odom", [(1_600_000_000, pose)]);
        let mut want = vec![0x00, 0x01, 0x00, 0x00];
        // header: sec 1, nanosec 5e8, frame "odom" (length 5 with the NUL)
        want.extend_from_slice(&[1, 0, 0, 0, 0x00, 0x65, 0xcd, 0x1d, 5, 0, 0, 0]);
        want.extend_from_slice(b"odom\0");
        // body offset 17: the count aligned to 20
        want.extend_from_slice(&[0, 0, 0, 1, 0, 0, 0]);
        // the pose's header at 24: sec 1, nanosec 6e8, "odom"
        want.extend_from_slice(&[1, 0, 0, 0, 0x00, 0x46, 0xc3, 0x23, 5, 0, 0, 0]);
        want.extend_from_slice(b"odom\0");
        // body offset 41: the position aligned to 48
        want.extend_from_slice(&[0; 7]);
        let h = std::f64::consts::FRAC_PI_4;
        le_f64s(&mut want, &[1.0, -2.0, 0.0, 0.0, 0.0, h.sin(), h.cos()]);
        assert_eq!(buf, want);
        assert_eq!(buf.len(), 4 + 48 + 56);
    }

    #[test]
    fn an_odometry_has_the_layout_ros2_writes_and_reads_back() {
        let mut buf = Vec::new();
        let pose = Pose2 {
            x: 1.5,
            y: -2.25,
            yaw: 2.5,
        };
        encode_odometry(
            &mut buf,
            12_500_000_000,
            "odom",
            "base_link",
            pose,
            0.75,
            0.3,
        );
        // header 4; stamp 8, "odom" 4 + 5 (to 17), pad 3, "base_link" 4 + 10 (to 34), pad to
        // 40; then 7 + 36 + 6 + 36 doubles: 4 + 40 + 8 · 85 = 724 bytes (720 after the header)
        assert_eq!(buf.len(), 724);
        assert_eq!(&buf[..4], &[0, 1, 0, 0]);
        assert_eq!(&buf[4..12], &[12, 0, 0, 0, 0x00, 0x65, 0xcd, 0x1d]);
        assert_eq!(&buf[12..16], &[5, 0, 0, 0]);
        assert_eq!(&buf[21..24], &[0, 0, 0], "padding before child_frame_id");
        assert_eq!(&buf[24..28], &[10, 0, 0, 0]);
        assert_eq!(&buf[28..38], b"base_link\0");
        assert_eq!(
            &buf[44..52],
            &1.5f64.to_le_bytes(),
            "position.x at body offset 40"
        );
        // twist.linear.x after the pose (7) and its covariance (36)
        let at = 44 + 8 * 43;
        assert_eq!(&buf[at..at + 8], &0.75f64.to_le_bytes());
        assert_eq!(&buf[at + 40..at + 48], &0.3f64.to_le_bytes(), "angular.z");
        let m = Odometry::from_cdr(&buf).unwrap();
        assert_eq!(
            (m.stamp_ns, m.x, m.y, m.v),
            (12_500_000_000, 1.5, -2.25, 0.75)
        );
        assert!((m.yaw - 2.5).abs() < 1e-15);
        // frame names of every length move the later fields across alignment boundaries
        for frame in ["", "o", "od", "odo", "odom1", "map_odom"] {
            encode_odometry(&mut buf, -1, frame, "b", pose, 0.5, 0.0);
            let m = Odometry::from_cdr(&buf).unwrap();
            assert_eq!((m.stamp_ns, m.x, m.v), (-1, 1.5, 0.5), "{frame:?}");
        }
    }

    #[test]
    fn stamps_before_1970_and_past_2038() {
        let mut buf = Vec::new();
        let mut w = CdrWriter::new(&mut buf);
        w.time_ns(-1);
        w.time_ns(i64::MAX);
        let mut r = CdrReader::new(&buf).unwrap();
        assert_eq!(r.i32("sec").unwrap(), -1);
        assert_eq!(r.u32("nanosec").unwrap(), 999_999_999);
        assert_eq!(r.i32("sec").unwrap(), i32::MAX, "saturated");
    }

    #[test]
    fn a_sequence_count_is_set_after_its_elements() {
        let mut buf = Vec::new();
        encode_path(&mut buf, 0, "", (0..3).map(|i| (i, Pose2::default())));
        let mut r = CdrReader::new(&buf).unwrap();
        r.header().unwrap();
        assert_eq!(r.u32("poses").unwrap(), 3);
        encode_path(&mut buf, 0, "", []);
        assert_eq!(
            buf.len(),
            4 + 8 + 4 + 1 + 3 + 4,
            "an empty path: the count 0"
        );
    }
}
