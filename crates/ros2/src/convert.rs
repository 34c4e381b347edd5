//! The pure conversions between ROS 2's messages and the bus's: the heading of a quaternion,
//! a command as a Twist (and back), odometry stamps as the bus's sample counter, a Path as
//! reference points.
use crate::msgs::Quaternion;

/// The yaw (rotation about z) of a unit quaternion, in (−π, π]: the heading of REP 103
/// (x forward, z up), also for a quaternion with roll or pitch.
pub fn yaw_of(q: &Quaternion) -> f64 {
    (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z))
}

/// The quaternion of a rotation by `yaw` about z.
pub fn quaternion_of(yaw: f64) -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: (yaw / 2.0).sin(),
        w: (yaw / 2.0).cos(),
    }
}

/// A bicycle's command `(v, δ)` as a Twist's `(linear.x, angular.z)`: the kinematic yaw rate
/// `ω = v tan δ / ℓ`.
pub fn twist_of(v: f64, delta: f64, wheelbase: f64) -> (f64, f64) {
    (v, v * delta.tan() / wheelbase)
}

/// Below this speed (m/s) a Twist's steering angle is not recovered from its yaw rate.
#[cfg(test)]
pub const V_MIN: f64 = 1e-3;

/// The steering angle of a Twist `(v, ω)`: `δ = atan(ω ℓ / v)`, the inverse of [`twist_of`]
/// (also reversing); below [`V_MIN`] the steering does not move a bicycle and `hold` is
/// returned. (The robot's side of the conversion: the tests' peer does the same.)
#[cfg(test)]
pub fn steering_of(v: f64, omega: f64, wheelbase: f64, hold: f64) -> f64 {
    if v.abs() < V_MIN {
        hold
    } else {
        (omega * wheelbase / v).atan()
    }
}

/// Why an odometry message gives no state.
#[derive(Debug, Clone, PartialEq)]
pub enum OdometryReject {
    /// Its stamp is not after the last one's (ns).
    Backwards {
        /// This message's stamp.
        stamp_ns: i64,
        /// The last accepted one.
        last_ns: i64,
    },
    /// A non-finite position, heading or speed.
    NonFinite,
}

impl std::fmt::Display for OdometryReject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Backwards { stamp_ns, last_ns } => write!(
                f,
                "stamp {:.9} s is not after the last one, {:.9} s",
                *stamp_ns as f64 * 1e-9,
                *last_ns as f64 * 1e-9
            ),
            Self::NonFinite => write!(f, "a non-finite pose or speed"),
        }
    }
}

/// Odometry stamps as the bus's sample counter: state `k` is the first message whose stamp
/// rounds to `k · Ts` after the first message's (odometry faster than `1/Ts` is thinned; a
/// message in the same tick as the last state is skipped). Stamps that go backwards are
/// rejected; after [`Timeline::RESTART_AFTER`] of them in a row (a robot or a simulation
/// restarted its clock) the timeline restarts at the next tick, so the sequence keeps
/// increasing.
#[derive(Debug, Clone)]
pub struct Timeline {
    ts_ns: i64,
    /// The stamp and the sequence of the timeline's origin.
    origin: Option<(i64, u64)>,
    last_stamp: i64,
    last_k: u64,
    backwards: u32,
}

impl Timeline {
    /// Rejections in a row after which the timeline restarts.
    pub const RESTART_AFTER: u32 = 10;

    /// A timeline of period `ts` (s).
    pub fn new(ts: f64) -> Self {
        Self {
            ts_ns: (ts * 1e9).round() as i64,
            origin: None,
            last_stamp: i64::MIN,
            last_k: 0,
            backwards: 0,
        }
    }

    /// The sequence of a message stamped `stamp_ns`: `Ok(Some(k))` a new state, `Ok(None)`
    /// the same tick as the last state.
    pub fn on_stamp(&mut self, stamp_ns: i64) -> Result<Option<u64>, OdometryReject> {
        let Some((t0, k0)) = self.origin else {
            self.origin = Some((stamp_ns, 0));
            self.last_stamp = stamp_ns;
            return Ok(Some(0));
        };
        if stamp_ns <= self.last_stamp {
            self.backwards += 1;
            if self.backwards >= Self::RESTART_AFTER {
                self.origin = Some((stamp_ns, self.last_k + 1));
                self.last_stamp = stamp_ns;
                self.last_k += 1;
                self.backwards = 0;
                return Ok(Some(self.last_k));
            }
            return Err(OdometryReject::Backwards {
                stamp_ns,
                last_ns: self.last_stamp,
            });
        }
        self.backwards = 0;
        self.last_stamp = stamp_ns;
        let ticks = (stamp_ns - t0 + self.ts_ns / 2).div_euclid(self.ts_ns) as u64;
        let k = k0 + ticks;
        if k <= self.last_k {
            return Ok(None);
        }
        self.last_k = k;
        Ok(Some(k))
    }
}

/// Why a Path is not a reference.
#[derive(Debug, Clone, PartialEq)]
pub enum PathReject {
    /// Fewer than two poses.
    TooShort(usize),
    /// A non-finite coordinate at this pose.
    NonFinite(usize),
    /// Stamps that do not increase at this pose (some stamped, some not, or going back).
    Stamps(usize),
    /// Unstamped poses that do not move: nothing to time by speed.
    NoLength,
}

impl std::fmt::Display for PathReject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TooShort(n) => write!(f, "{n} poses: a reference needs at least 2"),
            Self::NonFinite(i) => write!(f, "pose {i} has a non-finite coordinate"),
            Self::Stamps(i) => write!(
                f,
                "pose {i}: the stamps must all be zero (timed at ros2.path_speed) or increase"
            ),
            Self::NoLength => write!(f, "the unstamped poses do not move (zero length)"),
        }
    }
}

/// A Path's poses `(stamp ns, x, y)` as reference points `[t, X, Y]` (t from 0): timed by
/// their stamps when they are stamped, or, when every stamp is zero (as planners publish
/// them), at `speed` m/s along the polyline. Repeated unstamped points are dropped.
pub fn path_points(poses: &[(i64, f64, f64)], speed: f64) -> Result<Vec<[f64; 3]>, PathReject> {
    if poses.len() < 2 {
        return Err(PathReject::TooShort(poses.len()));
    }
    if let Some(i) = poses
        .iter()
        .position(|p| !(p.1.is_finite() && p.2.is_finite()))
    {
        return Err(PathReject::NonFinite(i));
    }
    if poses.iter().all(|p| p.0 == 0) {
        let mut out = vec![[0.0, poses[0].1, poses[0].2]];
        for p in &poses[1..] {
            let last = out[out.len() - 1];
            let d = (p.1 - last[1]).hypot(p.2 - last[2]);
            if d > 0.0 {
                out.push([last[0] + d / speed, p.1, p.2]);
            }
        }
        return if out.len() < 2 {
            Err(PathReject::NoLength)
        } else {
            Ok(out)
        };
    }
    let t0 = poses[0].0;
    let mut out = Vec::with_capacity(poses.len());
    for (i, p) in poses.iter().enumerate() {
        if i > 0 && p.0 <= poses[i - 1].0 {
            return Err(PathReject::Stamps(i));
        }
        out.push([(p.0 - t0) as f64 * 1e-9, p.1, p.2]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_and_quaternion_round_trip() {
        for yaw in [-3.1, -1.0, 0.0, 0.4, 3.1] {
            assert!((yaw_of(&quaternion_of(yaw)) - yaw).abs() < 1e-15);
        }
        // q and -q are the same rotation
        let q = quaternion_of(1.0);
        let minus = Quaternion {
            x: -q.x,
            y: -q.y,
            z: -q.z,
            w: -q.w,
        };
        assert!((yaw_of(&minus) - 1.0).abs() < 1e-15);
        // past ±π the yaw wraps
        assert!((yaw_of(&quaternion_of(3.5)) - (3.5 - std::f64::consts::TAU)).abs() < 1e-12);
    }

    #[test]
    fn twist_and_back() {
        let l = 0.5;
        for (v, d) in [(1.0, 0.3), (-0.5, 0.2), (2.0, -0.45), (0.7, 0.0)] {
            let (lin, omega) = twist_of(v, d, l);
            assert_eq!(lin, v);
            assert!((omega - v * f64::tan(d) / l).abs() < 1e-15);
            assert!((steering_of(lin, omega, l, 9.0) - d).abs() < 1e-15);
        }
        // standing: the steering is held
        assert_eq!(steering_of(0.0, 0.4, l, 0.25), 0.25);
        assert_eq!(steering_of(5e-4, 0.4, l, -0.1), -0.1);
    }

    #[test]
    fn the_timeline_counts_ticks_thins_and_rejects_backwards_stamps() {
        let ms = 1_000_000i64;
        let mut t = Timeline::new(0.05);
        let base = 1_700_000_000_000_000_000i64;
        assert_eq!(t.on_stamp(base), Ok(Some(0)));
        // odometry at 100 Hz: every fifth message is a new tick (rounded to the nearest)
        let got: Vec<Option<u64>> = (1..=10)
            .map(|i| t.on_stamp(base + i * 10 * ms).unwrap())
            .collect();
        assert_eq!(
            got,
            vec![
                None,
                None,
                Some(1),
                None,
                None,
                None,
                None,
                Some(2),
                None,
                None
            ]
        );
        // a lost message: the sequence skips
        assert_eq!(t.on_stamp(base + 200 * ms), Ok(Some(4)));
        assert_eq!(
            t.on_stamp(base + 150 * ms),
            Err(OdometryReject::Backwards {
                stamp_ns: base + 150 * ms,
                last_ns: base + 200 * ms
            })
        );
        assert!(matches!(
            t.on_stamp(base + 200 * ms),
            Err(OdometryReject::Backwards { .. })
        ));
        // a restarted clock: after RESTART_AFTER rejections the timeline starts again, the
        // sequence still increasing
        for i in 3..Timeline::RESTART_AFTER {
            assert!(t.on_stamp(i as i64 * ms).is_err(), "{i}");
        }
        assert_eq!(t.on_stamp(20 * ms), Ok(Some(5)));
        assert_eq!(t.on_stamp(70 * ms), Ok(Some(6)));
    }

    #[test]
    fn paths_become_reference_points() {
        // unstamped (a planner's path): timed at the speed along the polyline, repeats dropped
        let p = path_points(
            &[(0, 0.0, 0.0), (0, 3.0, 4.0), (0, 3.0, 4.0), (0, 3.0, 5.0)],
            0.5,
        )
        .unwrap();
        assert_eq!(p, vec![[0.0, 0.0, 0.0], [10.0, 3.0, 4.0], [12.0, 3.0, 5.0]]);
        // stamped: by the stamps, from the first
        let s = 1_000_000_000i64;
        let p = path_points(
            &[(5 * s, 1.0, 1.0), (6 * s, 2.0, 1.0), (8 * s, 2.0, 3.0)],
            0.5,
        )
        .unwrap();
        assert_eq!(p, vec![[0.0, 1.0, 1.0], [1.0, 2.0, 1.0], [3.0, 2.0, 3.0]]);
        assert_eq!(
            path_points(&[(0, 1.0, 1.0)], 0.5),
            Err(PathReject::TooShort(1))
        );
        assert_eq!(
            path_points(&[(0, 1.0, 1.0), (0, f64::NAN, 1.0)], 0.5),
            Err(PathReject::NonFinite(1))
        );
        assert_eq!(
            path_points(&[(s, 1.0, 1.0), (s, 2.0, 1.0)], 0.5),
            Err(PathReject::Stamps(1))
        );
        assert_eq!(
            path_points(&[(s, 1.0, 1.0), (0, 2.0, 1.0)], 0.5),
            Err(PathReject::Stamps(1))
        );
        assert_eq!(
            path_points(&[(0, 1.0, 1.0), (0, 1.0, 1.0)], 0.5),
            Err(PathReject::NoLength)
        );
        assert!(PathReject::Stamps(3).to_string().contains("pose 3"));
    }
}
