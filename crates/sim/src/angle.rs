//! Heading helpers: wrapping errors to (−π, π], unwrapping headings along a path, and the
//! whole turns between a robot's heading and a reference's.
use std::f64::consts::{PI, TAU};

/// Wraps an angle to the half-open interval (−π, π].
///
/// Used for every heading error `θ − θ_r`, since the reference heading is unwrapped
/// (continuous) and the robot's may differ from it by whole turns.
pub fn wrap_angle(angle: f64) -> f64 {
    if !angle.is_finite() {
        return angle;
    }
    let mut a = angle.rem_euclid(TAU); // [0, 2π)
    if a > PI {
        a -= TAU;
    }
    // rem_euclid maps −π to π already; a is now in (−π, π].
    a
}

/// Returns the angle equal to `angle` modulo 2π that is closest to `previous`.
///
/// Applied sample by sample this makes a heading sequence continuous.
pub fn unwrap_angle(previous: f64, angle: f64) -> f64 {
    previous + wrap_angle(angle - previous)
}

/// `2π · round((θ − θ_r) / 2π)`: the whole turns that bring the reference heading next to the
/// robot's, so that the heading error `θ − (θ_r + shift)` is wrapped to `(−π, π]` (up to the
/// rounding of ties at ±π; docs/design.md#references).
pub fn heading_shift(theta: f64, theta_ref: f64) -> f64 {
    TAU * ((theta - theta_ref) / TAU).round()
}

/// Makes a heading continuous at the input of a controller: a heading reported wrapped to
/// (−π, π] (or offset by any whole turns) comes out as the angle equal to it modulo 2π that is
/// closest to the previous one. A heading that is already continuous (a step below π) comes
/// out unchanged, bit for bit.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ContinuousHeading {
    last: Option<f64>,
}

impl ContinuousHeading {
    /// No heading seen yet: the first one passes as it is.
    pub fn new() -> Self {
        Self::default()
    }

    /// The continuous heading for the reported `theta`. A non-finite `theta` passes unchanged
    /// and is not remembered.
    pub fn next(&mut self, theta: f64) -> f64 {
        if !theta.is_finite() {
            return theta;
        }
        let out = match self.last {
            Some(last) => {
                let turns = ((last - theta) / TAU).round();
                if turns == 0.0 {
                    theta
                } else {
                    theta + turns * TAU
                }
            }
            None => theta,
        };
        self.last = Some(out);
        out
    }

    /// Forgets the last heading (a new session).
    pub fn reset(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_wrapped_heading_is_unwrapped_across_plus_minus_pi() {
        let mut h = ContinuousHeading::new();
        // turning left through +π: 3.1, then −3.1 (= 2π − 3.1 = 3.183…), then −2.9
        assert_eq!(h.next(3.1), 3.1);
        assert!((h.next(-3.1) - (TAU - 3.1)).abs() < 1e-15);
        assert!((h.next(-2.9) - (TAU - 2.9)).abs() < 1e-15);
        // and back to the right through +π again
        assert!((h.next(3.0) - 3.0).abs() < 1e-15);
        // turning right through −π
        let mut h = ContinuousHeading::new();
        assert_eq!(h.next(-3.1), -3.1);
        assert!((h.next(3.1) - (3.1 - TAU)).abs() < 1e-15);
        // a whole circle and more, wrapped sample by sample, comes back continuous
        let mut h = ContinuousHeading::new();
        for k in 0..400 {
            let theta = 0.05 * k as f64 - 1.0;
            assert!((h.next(wrap_angle(theta)) - theta).abs() < 1e-12, "{k}");
        }
        // a continuous heading passes bit for bit, and NaN passes without being remembered
        let mut h = ContinuousHeading::new();
        for theta in [7.0, 7.3, 7.1, 9.0] {
            assert_eq!(h.next(theta), theta);
        }
        assert!(h.next(f64::NAN).is_nan());
        assert_eq!(h.next(9.1), 9.1);
        h.reset();
        assert_eq!(h.next(-2.0), -2.0);
    }

    #[test]
    fn wrap_edges() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_angle(TAU + 0.25) - 0.25).abs() < 1e-12);
        assert!(wrap_angle(f64::NAN).is_nan());
    }

    #[test]
    fn heading_shift_counts_whole_turns() {
        assert_eq!(heading_shift(0.1, 0.0), 0.0);
        assert_eq!(heading_shift(TAU + 0.1, 0.0), TAU);
        assert_eq!(heading_shift(-2.0 * TAU, 0.2), -2.0 * TAU);
        assert_eq!(heading_shift(0.0, 3.0 * PI + 0.5), -2.0 * TAU);
    }

    proptest! {
        #[test]
        fn shifted_heading_error_is_within_half_a_turn(t in -100.0f64..100.0, r in -100.0f64..100.0) {
            let e = t - (r + heading_shift(t, r));
            prop_assert!(e.abs() <= PI + 1e-9);
        }

        #[test]
        fn wrap_is_in_range_and_equivalent(a in -1.0e4f64..1.0e4) {
            let w = wrap_angle(a);
            prop_assert!(w > -PI && w <= PI);
            let turns = (a - w) / TAU;
            prop_assert!((turns - turns.round()).abs() < 1e-9);
        }

        #[test]
        fn unwrap_stays_close(prev in -100.0f64..100.0, a in -100.0f64..100.0) {
            let u = unwrap_angle(prev, a);
            prop_assert!((u - prev).abs() <= PI + 1e-9);
            prop_assert!(wrap_angle(u - a).abs() < 1e-9);
        }
    }
}
