//! The payloads on the bus (docs/bus.md has the byte layouts for C, C++ and Python).
//!
//! Every payload is `#[repr(C)]`, plain data, and made only of 8-byte fields (`u64`, `f64`):
//! iceoryx2 compares only a payload's type name, size and alignment when a port connects, never
//! its fields, so a layout without padding is the one that a `ctypes.Structure` or a C struct
//! reproduces without surprises. Each type carries an explicit `#[type_name]`; a program in
//! another language must use the same string.
//!
//! Times: `stamp_ns` is the plant's clock (nanoseconds since the plant started, `k · Ts` in
//! lock-step mode); `time` is the same instant in seconds, exactly as the plant computed it, so
//! that the controller sees the bits the closed-loop runner sees.
//!
//! The MCAP log stores a message as its serde JSON: one key per field, named as the field, with
//! a non-finite `f64` written as `null` and read back as NaN ([`null_as_nan`]).
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Deserializer, Serialize};

/// Reads an `f64` field of a message's JSON (the MCAP log): JSON has no NaN or infinity, so
/// serde_json writes a non-finite number as `null`, and `null` reads back as NaN. A missing
/// field is still an error.
pub fn null_as_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Bit of [`RobotState::flags`]: the plant's last sample of a run (it exits after the answer).
pub const STATE_FLAG_LAST: u64 = 1;

/// A measured robot state `x = [X, Y, θ]`, published by the plant on `<prefix>/<robot>/state`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[repr(C)]
#[type_name("kmpc::RobotState")]
pub struct RobotState {
    /// Plant clock (ns).
    pub stamp_ns: u64,
    /// Sample counter of the plant, from 0, increasing by one per sample.
    pub sequence: u64,
    /// The same instant in seconds (`k · Ts` in lock-step mode).
    #[serde(deserialize_with = "null_as_nan")]
    pub time: f64,
    /// Position `X` (m).
    #[serde(deserialize_with = "null_as_nan")]
    pub x: f64,
    /// Position `Y` (m).
    #[serde(deserialize_with = "null_as_nan")]
    pub y: f64,
    /// Heading `θ` (rad): continuous, or wrapped to (−π, π] (the daemon makes it continuous).
    #[serde(deserialize_with = "null_as_nan")]
    pub theta: f64,
    /// Speed applied during the previous sample (m/s), the wheels' `v`.
    #[serde(deserialize_with = "null_as_nan")]
    pub v: f64,
    /// Steering applied during the previous sample (rad), the wheels' `δ`.
    #[serde(deserialize_with = "null_as_nan")]
    pub delta: f64,
    /// [`STATE_FLAG_LAST`] or 0.
    pub flags: u64,
}

/// What a [`Command`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[repr(u64)]
pub enum CommandMode {
    /// The controller's answer to the state `state_sequence`.
    Control = 0,
    /// No fresh state for a few periods: the last safe command, held.
    Hold = 1,
    /// Standstill: `v = 0`, the steering `δ` held where it was (stale state for too long,
    /// plant lost, shutdown).
    Stop = 2,
}

impl CommandMode {
    /// The mode for a wire value (unknown values read as `Stop`).
    pub fn from_u64(v: u64) -> Self {
        match v {
            0 => CommandMode::Control,
            1 => CommandMode::Hold,
            _ => CommandMode::Stop,
        }
    }
}

/// Bit of [`Command::flags`]: the controller solved an optimization problem for this command.
pub const COMMAND_FLAG_SOLVED: u64 = 1;
/// Bit of [`Command::flags`]: the controller's input was outside the limits and was clamped.
pub const COMMAND_FLAG_CLAMPED: u64 = 2;

/// An input command `u = [v, δ]`, published by the daemon on `<prefix>/<robot>/command`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[repr(C)]
#[type_name("kmpc::Command")]
pub struct Command {
    /// Plant clock of the state it answers (ns); for hold and stop commands the last state's
    /// stamp plus the time elapsed since it.
    pub stamp_ns: u64,
    /// Command counter of the daemon, from 0.
    pub sequence: u64,
    /// Sequence of the state this command answers (the last accepted one for hold/stop).
    pub state_sequence: u64,
    /// Speed `v` (m/s).
    #[serde(deserialize_with = "null_as_nan")]
    pub v: f64,
    /// Steering `δ` (rad).
    #[serde(deserialize_with = "null_as_nan")]
    pub delta: f64,
    /// [`CommandMode`] as `u64`: 0 control, 1 hold, 2 stop.
    pub mode: u64,
    /// [`COMMAND_FLAG_SOLVED`] | [`COMMAND_FLAG_CLAMPED`].
    pub flags: u64,
    /// The daemon instance that sent it: the daemon's start time on `CLOCK_BOOTTIME` (ns), so
    /// that a restarted daemon's session is greater than the one before it (0: unknown, a log
    /// written before the field existed). A plant applies no command of an older session once
    /// it has received one of a newer session.
    #[serde(default)]
    pub session: u64,
}

/// One point of the reference the daemon tracks, published on `<prefix>/<robot>/reference`
/// with every control step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[repr(C)]
#[type_name("kmpc::ReferencePoint")]
pub struct ReferencePoint {
    /// Plant clock of the step (ns).
    pub stamp_ns: u64,
    /// Reference index `k` (`t = k · Ts`).
    pub sequence: u64,
    /// Reference time (s).
    #[serde(deserialize_with = "null_as_nan")]
    pub time: f64,
    /// `X_r` (m).
    #[serde(deserialize_with = "null_as_nan")]
    pub x: f64,
    /// `Y_r` (m).
    #[serde(deserialize_with = "null_as_nan")]
    pub y: f64,
    /// `θ_r` (rad, unwrapped).
    #[serde(deserialize_with = "null_as_nan")]
    pub theta: f64,
    /// Feed-forward speed `v_r` (m/s).
    #[serde(deserialize_with = "null_as_nan")]
    pub v: f64,
    /// Feed-forward steering `δ_r` (rad).
    #[serde(deserialize_with = "null_as_nan")]
    pub delta: f64,
    /// Path curvature `κ` (1/m).
    #[serde(deserialize_with = "null_as_nan")]
    pub curvature: f64,
}

/// The most points a [`ReferencePath`] carries: 1024 (24 KiB of points, a 51 s path at one
/// point per 0.05 s step, or any longer one at sparser points: the daemon interpolates between
/// them). A longer path must be thinned or cut by its sender.
pub const REFERENCE_PATH_POINTS: usize = 1024;

/// One point of a [`ReferencePath`]: where the reference is at time `t`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("kmpc::PathPoint")]
pub struct PathPoint {
    /// Time (s) since the step at which the daemon switches to the path.
    pub t: f64,
    /// `X` (m).
    pub x: f64,
    /// `Y` (m).
    pub y: f64,
}

/// A new reference path for the daemon, published on `<prefix>/<robot>/reference_path`:
/// timed `(t, X, Y)` points, as the rows of a CSV reference (`kind = "csv"`). The daemon
/// interpolates them as it does that file's points (`sim::reference::PointsPath`), so the
/// heading `θ_r`, the feed-forward `v_r, δ_r` and the curvature follow from the curve; and it
/// switches to the path at the next control step, whose reference index becomes the path's
/// `t = 0` (docs/bus.md, "A new reference").
///
/// Fixed size, as every payload: `len` of the [`REFERENCE_PATH_POINTS`] points are used, the
/// rest are ignored.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("kmpc::ReferencePath")]
pub struct ReferencePath {
    /// The sender's clock when it sent the path (ns); informative.
    pub stamp_ns: u64,
    /// The sender's path counter, from 0: the daemon's log and messages name a path by it.
    pub sequence: u64,
    /// Points used, `2 ..= REFERENCE_PATH_POINTS` (any other value is refused).
    pub len: u64,
    /// The points, `len` of them, times strictly increasing.
    pub points: [PathPoint; REFERENCE_PATH_POINTS],
}

impl ReferencePath {
    /// The message of `points` (`[t, X, Y]` each); `None` when there are more than
    /// [`REFERENCE_PATH_POINTS`]. The points are not checked here (the daemon checks them).
    pub fn from_points(stamp_ns: u64, sequence: u64, points: &[[f64; 3]]) -> Option<Self> {
        if points.len() > REFERENCE_PATH_POINTS {
            return None;
        }
        let mut msg = Self {
            stamp_ns,
            sequence,
            len: points.len() as u64,
            points: [PathPoint::default(); REFERENCE_PATH_POINTS],
        };
        for (slot, [t, x, y]) in msg.points.iter_mut().zip(points) {
            *slot = PathPoint {
                t: *t,
                x: *x,
                y: *y,
            };
        }
        Some(msg)
    }

    /// The used points as `[t, X, Y]`; `None` when `len` is out of range.
    pub fn to_points(&self) -> Option<Vec<[f64; 3]>> {
        let n = usize::try_from(self.len).ok()?;
        (n <= REFERENCE_PATH_POINTS)
            .then(|| self.points[..n].iter().map(|p| [p.t, p.x, p.y]).collect())
    }
}

/// The most points a [`Plan`] carries: the measured state and a horizon of up to 511 steps
/// (the controller's horizon is at most 500).
pub const PLAN_POINTS: usize = 512;

/// One predicted output of a [`Plan`]: the pose `y*(k_j + i | k_j)`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("kmpc::PlanPoint")]
pub struct PlanPoint {
    /// `X` (m).
    pub x: f64,
    /// `Y` (m).
    pub y: f64,
    /// `θ` (rad, continuous).
    pub theta: f64,
}

/// The plan of a solve, published by the daemon on `<prefix>/<robot>/plan` after the step's
/// command (only while somebody subscribes): the predicted outputs `y*(k_j + i | k_j)`,
/// `i = 0 ..= N`, one control period `Ts` apart, `y*(k_j | k_j)` the measured state.
///
/// Fixed size, as every payload: `len` of the [`PLAN_POINTS`] points are used.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("kmpc::Plan")]
pub struct Plan {
    /// Plant clock of the state it was solved at (ns).
    pub stamp_ns: u64,
    /// The daemon's plan counter, from 0.
    pub sequence: u64,
    /// The step `k_j` it was solved at (the state's sequence, the reference index).
    pub start: u64,
    /// Steps to the next solve it scheduled (eq. 37's interval).
    pub interval: u64,
    /// Points used, `1 ..= PLAN_POINTS`.
    pub len: u64,
    /// The points, `len` of them.
    pub points: [PlanPoint; PLAN_POINTS],
}

impl Default for Plan {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            sequence: 0,
            start: 0,
            interval: 0,
            len: 0,
            points: [PlanPoint::default(); PLAN_POINTS],
        }
    }
}

impl Plan {
    /// The used points; empty when `len` is out of range.
    pub fn used(&self) -> &[PlanPoint] {
        usize::try_from(self.len)
            .ok()
            .and_then(|n| self.points.get(..n))
            .unwrap_or(&[])
    }
}

/// Solver outcome codes of [`ControllerStatus::solver_status`].
pub mod solver_status {
    /// No problem was solved on this step (the plan was applied open loop).
    pub const NOT_SOLVED: u64 = 0;
    /// Solved.
    pub const SOLVED: u64 = 1;
    /// Solved to reduced accuracy.
    pub const ALMOST_SOLVED: u64 = 2;
    /// Iteration cap reached.
    pub const MAX_ITERATIONS: u64 = 3;
    /// Time limit reached.
    pub const MAX_TIME: u64 = 4;
    /// Primal or dual infeasible.
    pub const INFEASIBLE: u64 = 5;
    /// A numerical error or another solver failure.
    pub const NUMERICAL_ERROR: u64 = 6;
    /// The problem data were not finite; no solve was attempted.
    pub const NON_FINITE_INPUT: u64 = 7;
    /// Anything else.
    pub const OTHER: u64 = 255;

    /// A readable name for a code.
    pub fn name(code: u64) -> &'static str {
        match code {
            NOT_SOLVED => "not-solved",
            SOLVED => "solved",
            ALMOST_SOLVED => "almost-solved",
            MAX_ITERATIONS => "max-iterations",
            MAX_TIME => "max-time",
            INFEASIBLE => "infeasible",
            NUMERICAL_ERROR => "numerical-error",
            NON_FINITE_INPUT => "non-finite-input",
            _ => "other",
        }
    }
}

/// What the controller did on one step, published on `<prefix>/<robot>/status`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[repr(C)]
#[type_name("kmpc::ControllerStatus")]
pub struct ControllerStatus {
    /// Plant clock of the state (ns).
    pub stamp_ns: u64,
    /// Step counter of the controller since its (re)start.
    pub sequence: u64,
    /// Sequence of the state of this step.
    pub state_sequence: u64,
    /// 1 when a problem was solved (a trigger), else 0.
    pub solved: u64,
    /// Prediction horizon `N` in use (steps).
    pub horizon: u64,
    /// Interval to the next trigger (steps).
    pub interval: u64,
    /// Solver outcome, a [`solver_status`] code.
    pub solver_status: u64,
    /// Solver iterations (0 without a solve).
    pub iterations: u64,
    /// Solve time (ns; 0 without a solve): the optimization and the feedback gains.
    pub solve_time_ns: u64,
    /// Optimal cost (NaN without a solve).
    pub cost: f64,
    /// 0: the solution or plan was used; 1: the rest of the previous plan; 2: a safe stop.
    pub fallback: u64,
    /// ESO estimate `d̂` of the total disturbance, `X` component (0 without an observer).
    pub estimate_x: f64,
    /// `d̂`, `Y` component.
    pub estimate_y: f64,
    /// `d̂`, `θ` component.
    pub estimate_theta: f64,
    /// Faults counted by the daemon since it started.
    pub faults: u64,
    /// The MCAP log: a [`log_state`] code (0 off, 1 writing, 2 failed: writing stopped).
    #[serde(default)]
    pub log: u64,
    /// Log records dropped so far (a full queue, or everything after a failure).
    #[serde(default)]
    pub log_dropped: u64,
}

/// Codes of [`ControllerStatus::log`].
pub mod log_state {
    /// No log configured.
    pub const OFF: u64 = 0;
    /// The log is being written.
    pub const WRITING: u64 = 1;
    /// Writing failed (disk full, file too large, I/O error): the log ends at its last
    /// complete chunk; the control goes on.
    pub const FAILED: u64 = 2;
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::ZeroCopySend;

    /// Size equals 8 bytes times the number of fields, i.e. no padding anywhere.
    #[test]
    fn layouts_have_no_padding_and_the_documented_sizes() {
        assert_eq!(std::mem::size_of::<RobotState>(), 9 * 8);
        assert_eq!(std::mem::size_of::<Command>(), 8 * 8);
        assert_eq!(std::mem::size_of::<ReferencePoint>(), 9 * 8);
        assert_eq!(std::mem::size_of::<ControllerStatus>(), 17 * 8);
        assert_eq!(std::mem::size_of::<PathPoint>(), 3 * 8);
        assert_eq!(std::mem::size_of::<PlanPoint>(), 3 * 8);
        assert_eq!(std::mem::size_of::<Plan>(), 5 * 8 + PLAN_POINTS * 3 * 8);
        assert_eq!(
            std::mem::size_of::<ReferencePath>(),
            3 * 8 + REFERENCE_PATH_POINTS * 3 * 8
        );
        for align in [
            std::mem::align_of::<PathPoint>(),
            std::mem::align_of::<PlanPoint>(),
            std::mem::align_of::<Plan>(),
            std::mem::align_of::<ReferencePath>(),
            std::mem::align_of::<RobotState>(),
            std::mem::align_of::<Command>(),
            std::mem::align_of::<ReferencePoint>(),
            std::mem::align_of::<ControllerStatus>(),
        ] {
            assert_eq!(align, 8);
        }
        // the JSON of a message has one key per field: the count above is the field count
        for (json, n) in [
            (serde_json::to_value(RobotState::default()).unwrap(), 9),
            (serde_json::to_value(Command::default()).unwrap(), 8),
            (serde_json::to_value(ReferencePoint::default()).unwrap(), 9),
            (
                serde_json::to_value(ControllerStatus::default()).unwrap(),
                17,
            ),
        ] {
            assert_eq!(json.as_object().unwrap().len(), n, "{json}");
        }
    }

    #[test]
    fn type_names_are_explicit() {
        unsafe {
            assert_eq!(RobotState::type_name(), "kmpc::RobotState");
            assert_eq!(Command::type_name(), "kmpc::Command");
            assert_eq!(ReferencePoint::type_name(), "kmpc::ReferencePoint");
            assert_eq!(ControllerStatus::type_name(), "kmpc::ControllerStatus");
            assert_eq!(ReferencePath::type_name(), "kmpc::ReferencePath");
            assert_eq!(Plan::type_name(), "kmpc::Plan");
            assert_eq!(PlanPoint::type_name(), "kmpc::PlanPoint");
        }
    }

    #[test]
    fn a_reference_path_round_trips_its_points_and_refuses_too_many() {
        let points = [[0.0, 1.0, 2.0], [1.5, 3.0, -4.0]];
        let msg = ReferencePath::from_points(7, 3, &points).unwrap();
        assert_eq!((msg.stamp_ns, msg.sequence, msg.len), (7, 3, 2));
        assert_eq!(msg.to_points().unwrap(), points);
        let full = vec![[0.0; 3]; REFERENCE_PATH_POINTS];
        assert!(ReferencePath::from_points(0, 0, &full).is_some());
        let over = vec![[0.0; 3]; REFERENCE_PATH_POINTS + 1];
        assert!(ReferencePath::from_points(0, 0, &over).is_none());
        let bad = ReferencePath {
            len: REFERENCE_PATH_POINTS as u64 + 1,
            ..msg
        };
        assert_eq!(bad.to_points(), None);
    }

    #[test]
    fn a_plan_uses_its_first_len_points() {
        let mut plan = Plan {
            len: 2,
            ..Plan::default()
        };
        plan.points[1].x = 3.0;
        assert_eq!(plan.used().len(), 2);
        assert_eq!(plan.used()[1].x, 3.0);
        plan.len = PLAN_POINTS as u64 + 1;
        assert!(plan.used().is_empty());
    }

    #[test]
    fn command_modes_round_trip() {
        for m in [CommandMode::Control, CommandMode::Hold, CommandMode::Stop] {
            assert_eq!(CommandMode::from_u64(m as u64), m);
        }
        assert_eq!(CommandMode::from_u64(99), CommandMode::Stop);
    }
}
