//! The daemon's status (`kmpc::ControllerStatus` on the bus) as a ROS 2
//! `diagnostic_msgs/DiagnosticStatus`.
use crate::msgs::{DiagnosticStatus, KeyValue};
use kmpc_bus::ControllerStatus;

/// `DiagnosticStatus.level`: OK.
pub const OK: u8 = 0;
/// `DiagnosticStatus.level`: WARN.
pub const WARN: u8 = 1;
/// `DiagnosticStatus.level`: ERROR.
pub const ERROR: u8 = 2;
/// `DiagnosticStatus.level`: STALE (no fresh information).
pub const STALE: u8 = 3;

/// A daemon status older than this is reported STALE.
pub const STATUS_STALE_AFTER: f64 = 2.0;

/// `kmpc: controller` when no status from the daemon is fresh: STALE, saying for how long
/// (`age` s since the last one, or `None` when none came yet), with the last one's values.
pub fn stale_status(
    last: Option<&DiagnosticStatus>,
    age: Option<f64>,
    hardware_id: &str,
) -> DiagnosticStatus {
    let message = match age {
        Some(age) => format!("no status from kmpcd for {age:.1} s"),
        None => "no status from kmpcd yet".to_string(),
    };
    DiagnosticStatus {
        level: STALE,
        name: "kmpc: controller".into(),
        message,
        hardware_id: hardware_id.into(),
        values: last.map(|s| s.values.clone()).unwrap_or_default(),
    }
}

/// The name of a `solver_status` code (docs/bus.md).
pub fn solver_status_name(code: u64) -> &'static str {
    match code {
        0 => "not solved",
        1 => "solved",
        2 => "almost solved",
        3 => "max iterations",
        4 => "max time",
        5 => "infeasible",
        6 => "numerical error",
        7 => "non-finite input",
        _ => "other",
    }
}

/// The level and summary of a status: ERROR on a safe stop or a failed solve (infeasible,
/// numerical error, non-finite input), WARN on the rest of the previous plan, an inexact solve
/// or a failed log, OK otherwise.
pub fn level_of(s: &ControllerStatus) -> (u8, String) {
    let solver = solver_status_name(s.solver_status);
    match (s.fallback, s.solver_status) {
        (2, _) => (ERROR, "safe stop (fallback)".into()),
        (_, 5..=7) => (ERROR, format!("solver: {solver}")),
        (1, _) => (WARN, "following the rest of the previous plan".into()),
        (_, 2..=4) => (WARN, format!("solver: {solver}")),
        _ if s.log == kmpc_bus::messages::log_state::FAILED => {
            (WARN, "the log failed (control goes on)".into())
        }
        _ => (OK, if s.solved == 1 { "solved" } else { "tracking" }.into()),
    }
}

/// The status as a DiagnosticStatus named `kmpc: controller` of `hardware_id`.
pub fn controller_status(s: &ControllerStatus, hardware_id: &str) -> DiagnosticStatus {
    let (level, message) = level_of(s);
    let kv = |key: &str, value: String| KeyValue {
        key: key.into(),
        value,
    };
    DiagnosticStatus {
        level,
        name: "kmpc: controller".into(),
        message,
        hardware_id: hardware_id.into(),
        values: vec![
            kv("step", s.sequence.to_string()),
            kv("state_sequence", s.state_sequence.to_string()),
            kv("solved", (s.solved == 1).to_string()),
            kv("trigger interval", s.interval.to_string()),
            kv("horizon", s.horizon.to_string()),
            kv("solver status", solver_status_name(s.solver_status).into()),
            kv("iterations", s.iterations.to_string()),
            kv(
                "solve time (ms)",
                format!("{:.3}", s.solve_time_ns as f64 * 1e-6),
            ),
            kv("cost", s.cost.to_string()),
            kv("fallback", s.fallback.to_string()),
            kv("faults", s.faults.to_string()),
            kv("log", s.log.to_string()),
            kv("log dropped", s.log_dropped.to_string()),
            kv("disturbance estimate x", s.estimate_x.to_string()),
            kv("disturbance estimate y", s.estimate_y.to_string()),
            kv("disturbance estimate theta", s.estimate_theta.to_string()),
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_follow_the_fallback_and_the_solver() {
        let ok = ControllerStatus {
            solved: 1,
            solver_status: 1,
            horizon: 25,
            ..ControllerStatus::default()
        };
        assert_eq!(level_of(&ok), (OK, "solved".into()));
        let d = controller_status(&ok, "robot");
        assert_eq!(d.name, "kmpc: controller");
        assert!(
            d.values
                .iter()
                .any(|v| v.key == "horizon" && v.value == "25")
        );
        let stop = ControllerStatus { fallback: 2, ..ok };
        let fresh = controller_status(&ok, "r");
        let stale = stale_status(Some(&fresh), Some(2.5), "r");
        assert_eq!(
            (stale.level, stale.message.as_str()),
            (STALE, "no status from kmpcd for 2.5 s")
        );
        assert_eq!(
            (stale.name, stale.values),
            (fresh.name.clone(), fresh.values.clone())
        );
        let never = stale_status(None, None, "r");
        assert_eq!(
            (never.level, never.message.as_str(), never.values.len()),
            (STALE, "no status from kmpcd yet", 0)
        );
        assert_eq!(level_of(&stop).0, ERROR);
        let infeasible = ControllerStatus {
            solver_status: 5,
            ..ok
        };
        assert_eq!(level_of(&infeasible), (ERROR, "solver: infeasible".into()));
        let rest = ControllerStatus {
            fallback: 1,
            solved: 0,
            ..ok
        };
        assert_eq!(level_of(&rest).0, WARN);
        let log = ControllerStatus {
            log: kmpc_bus::messages::log_state::FAILED,
            ..ok
        };
        assert_eq!(level_of(&log).0, WARN);
    }
}
