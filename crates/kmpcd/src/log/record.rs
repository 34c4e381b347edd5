//! What the control loop hands to the log writer, and the JSON of each channel (both ways).
use crate::incident::Incident;
use anyhow::{Context, Result, anyhow};
use apst_mpc::StepReport;
use kmpc_bus::messages::{Command, ReferencePoint, RobotState};
use serde::Deserialize;
use serde::de::DeserializeOwned;
use serde_json::{Value, json};

/// One record for the log; plain data, so that queueing it never allocates.
#[derive(Debug, Clone, Copy)]
pub enum LogRecord {
    /// A state as received.
    State {
        /// Wall clock when it was received (ns since the UNIX epoch): the MCAP log time.
        log_ns: u64,
        /// The message.
        msg: RobotState,
        /// False when rejected.
        accepted: bool,
    },
    /// A published command.
    Command {
        /// Wall clock (ns).
        log_ns: u64,
        /// The message.
        msg: Command,
    },
    /// A control step.
    Step {
        /// Wall clock (ns).
        log_ns: u64,
        /// Step counter since the controller's (re)start.
        sequence: u64,
        /// The state of this step.
        state_sequence: u64,
        /// Plant clock (ns).
        stamp_ns: u64,
        /// The controller's report.
        report: StepReport,
        /// The reference point of the step.
        reference: ReferencePoint,
    },
    /// A fault or event.
    Incident {
        /// Wall clock (ns).
        log_ns: u64,
        /// What happened.
        incident: Incident,
    },
}

/// A plan: the predicted outputs `[X, Y, θ]` of one solve, `y*(k_j + i | k_j)` for
/// `i = 0 … N`. Not plain data (its points are on the heap): it travels in buffers allocated
/// at setup ([`super::plan`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlanRecord {
    /// Wall clock (ns).
    pub log_ns: u64,
    /// Plant clock of the step that solved (ns).
    pub stamp_ns: u64,
    /// The step `k_j` it was solved at.
    pub k: u64,
    /// The predicted outputs `[X, Y, θ]`.
    pub points: Vec<[f64; 3]>,
}

impl LogRecord {
    /// The record of a daemon output, logged at `log_ns`; `None` for a plan and a reference
    /// update, which are not plain data ([`PlanRecord`], [`ReferenceUpdateRecord`]).
    pub fn from_output(o: &crate::core::Output, log_ns: u64) -> Option<Self> {
        use crate::core::Output;
        Some(match *o {
            Output::State { msg, accepted } => LogRecord::State {
                log_ns,
                msg: *msg,
                accepted,
            },
            Output::Command(msg) => LogRecord::Command { log_ns, msg },
            Output::Step {
                report,
                reference,
                status,
            } => LogRecord::Step {
                log_ns,
                sequence: status.sequence,
                state_sequence: status.state_sequence,
                stamp_ns: status.stamp_ns,
                report: *report,
                reference,
            },
            Output::Incident(incident) => LogRecord::Incident { log_ns, incident },
            Output::Plan { .. } | Output::ReferenceUpdate { .. } => return None,
        })
    }

    /// The MCAP log time.
    pub fn log_ns(&self) -> u64 {
        match self {
            LogRecord::State { log_ns, .. }
            | LogRecord::Command { log_ns, .. }
            | LogRecord::Step { log_ns, .. }
            | LogRecord::Incident { log_ns, .. } => *log_ns,
        }
    }
}

/// A reference path that arrived at run time and the daemon's verdict: not plain data (its
/// points are on the heap), so it travels beside the record queue ([`super::LogWriter`]),
/// and a replay places it by `commands`, not by its position in the file.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReferenceUpdateRecord {
    /// The path's sequence number.
    pub sequence: u64,
    /// The sender's stamp (ns).
    pub stamp_ns: u64,
    /// Commands the daemon had published when it arrived.
    pub commands: u64,
    /// The points `[t, X, Y]`.
    #[serde(deserialize_with = "points_with_nan")]
    pub points: Vec<[f64; 3]>,
    /// Why it was refused (`None`: taken).
    pub refused: Option<String>,
}

/// Points whose non-finite values were written as `null`.
fn points_with_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<[f64; 3]>, D::Error> {
    let raw = Vec::<[Option<f64>; 3]>::deserialize(d)?;
    Ok(raw
        .into_iter()
        .map(|p| p.map(|v| v.unwrap_or(f64::NAN)))
        .collect())
}

impl ReferenceUpdateRecord {
    /// The record of a [`crate::core::Output::ReferenceUpdate`]'s fields.
    pub fn new(
        sequence: u64,
        stamp_ns: u64,
        commands: u64,
        points: &[[f64; 3]],
        refused: Option<&str>,
    ) -> Self {
        Self {
            sequence,
            stamp_ns,
            commands,
            points: points.to_vec(),
            refused: refused.map(str::to_string),
        }
    }

    /// Its JSON (non-finite numbers as `null`).
    pub fn json(&self) -> Value {
        json!(self)
    }

    /// Parses one.
    pub fn parse(v: &Value) -> Result<Self> {
        Ok(Self::deserialize(v)?)
    }
}

/// A logged state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoggedState {
    /// The message.
    pub msg: RobotState,
    /// Whether the daemon accepted it.
    pub accepted: bool,
}

/// A logged control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoggedStep {
    /// Plant clock (ns).
    pub stamp_ns: u64,
    /// Step counter.
    pub sequence: u64,
    /// The state of this step.
    pub state_sequence: u64,
    /// The report.
    pub report: StepReport,
}

fn u(v: &Value, key: &str) -> Result<u64> {
    v.get(key)
        .and_then(Value::as_u64)
        .ok_or_else(|| anyhow!("`{key}` is missing or not an unsigned integer"))
}

/// Parses a message from its serde JSON (the bus payloads and [`Incident`]: one key per field;
/// `null` reads as NaN in an `f64` field, see [`kmpc_bus::messages::null_as_nan`]).
fn parse_message<T: DeserializeOwned>(v: &Value) -> Result<T> {
    Ok(T::deserialize(v)?)
}

/// JSON of a state: the message's fields and `accepted`.
pub fn state_json(msg: &RobotState, accepted: bool) -> Value {
    let mut v = json!(msg);
    v["accepted"] = json!(accepted);
    v
}

/// Parses a state.
pub fn parse_state(v: &Value) -> Result<LoggedState> {
    Ok(LoggedState {
        msg: parse_message(v)?,
        accepted: v
            .get("accepted")
            .and_then(Value::as_bool)
            .context("`accepted` is missing")?,
    })
}

/// JSON of a command.
pub fn command_json(c: &Command) -> Value {
    json!(c)
}

/// Parses a command.
pub fn parse_command(v: &Value) -> Result<Command> {
    parse_message(v)
}

/// JSON of a reference point.
pub fn reference_json(r: &ReferencePoint) -> Value {
    json!(r)
}

/// Parses a reference point.
pub fn parse_reference(v: &Value) -> Result<ReferencePoint> {
    parse_message(v)
}

/// JSON of a control step.
pub fn step_json(stamp_ns: u64, sequence: u64, state_sequence: u64, report: &StepReport) -> Value {
    json!({
        "stamp_ns": stamp_ns, "sequence": sequence, "state_sequence": state_sequence,
        "report": report,
    })
}

/// Parses a control step.
pub fn parse_step(v: &Value) -> Result<LoggedStep> {
    let report: StepReport =
        serde_json::from_value(v.get("report").cloned().context("`report` is missing")?)
            .context("`report`")?;
    Ok(LoggedStep {
        stamp_ns: u(v, "stamp_ns")?,
        sequence: u(v, "sequence")?,
        state_sequence: u(v, "state_sequence")?,
        report,
    })
}

/// JSON of an ESO estimate.
pub fn estimate_json(stamp_ns: u64, state_sequence: u64, d: &[f64; 3]) -> Value {
    json!({"stamp_ns": stamp_ns, "state_sequence": state_sequence, "x": d[0], "y": d[1], "theta": d[2]})
}

/// JSON of an incident.
pub fn incident_json(i: &Incident) -> Value {
    json!(i)
}

/// Parses an incident.
pub fn parse_incident(v: &Value) -> Result<Incident> {
    parse_message(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::incident::IncidentKind;
    use crate::log::schemas::{check::validate, schema};

    fn report() -> StepReport {
        StepReport {
            u: [0.5, -0.1],
            w: [0.5, -0.2],
            solved: true,
            solver_status: apst_mpc::SolveStatus::Solved,
            iterations: 9,
            solve_time: 0.001,
            feedback_gain_time: 0.0001,
            solver_time: 0.0008,
            cost: Some(1.5),
            terminal_slack: Some(0.0),
            disturbance: Some([0.01, 0.0, -0.02]),
            ..StepReport::new(3, apst_mpc::TriggerReason::Periodic, 25, 1)
        }
    }

    fn assert_valid(schema_name: &str, value: &Value) {
        let mut errors = Vec::new();
        validate(&schema(schema_name), value, "$", &mut errors);
        assert!(errors.is_empty(), "{schema_name}: {errors:?} in {value}");
    }

    #[test]
    fn every_channel_round_trips_and_matches_its_schema() {
        let s = RobotState {
            stamp_ns: 5,
            sequence: 1,
            time: 0.05,
            x: 1.0,
            y: -2.0,
            theta: 3.5,
            v: 0.2,
            delta: 0.1,
            flags: 1,
        };
        let j = state_json(&s, true);
        assert_valid("kmpc.RobotState", &j);
        assert_eq!(
            parse_state(&j).unwrap(),
            LoggedState {
                msg: s,
                accepted: true
            }
        );

        let c = Command {
            stamp_ns: 5,
            sequence: 2,
            state_sequence: 1,
            v: 0.1 + 0.2,
            delta: -1e-300,
            mode: 1,
            flags: 3,
            session: 9,
        };
        let j = command_json(&c);
        assert_valid("kmpc.Command", &j);
        let back = parse_command(&serde_json::from_str(&j.to_string()).unwrap()).unwrap();
        assert_eq!(back.v.to_bits(), c.v.to_bits(), "bit-exact through text");
        assert_eq!(back, c);

        let r = ReferencePoint {
            stamp_ns: 1,
            sequence: 2,
            time: 0.1,
            x: 1.0,
            y: 2.0,
            theta: 0.3,
            v: 0.4,
            delta: 0.05,
            curvature: 0.5,
        };
        let j = reference_json(&r);
        assert_valid("kmpc.ReferencePoint", &j);
        assert_eq!(parse_reference(&j).unwrap(), r);

        let j = step_json(5, 7, 1, &report());
        assert_valid("kmpc.ControllerStep", &j);
        let back = parse_step(&serde_json::from_str(&j.to_string()).unwrap()).unwrap();
        assert_eq!(back.report, report());
        // a step written before the feedback gains were timed apart: 0, the rest the same
        let mut old = j.clone();
        old["report"]
            .as_object_mut()
            .unwrap()
            .remove("feedback_gain_time");
        assert_valid("kmpc.ControllerStep", &old);
        let back = parse_step(&old).unwrap();
        assert_eq!(
            back.report,
            StepReport {
                feedback_gain_time: 0.0,
                ..report()
            }
        );

        assert_valid(
            "kmpc.DisturbanceEstimate",
            &estimate_json(1, 2, &[0.1, 0.2, 0.3]),
        );

        let i = Incident {
            kind: IncidentKind::PlantDied,
            stamp_ns: 9,
            state_sequence: 3,
            value: 0.12,
        };
        let j = incident_json(&i);
        assert_valid("kmpc.Incident", &j);
        assert_eq!(parse_incident(&j).unwrap(), i);

        assert_valid("kmpc.LogStats", &json!({"records": 3, "dropped": 0}));
    }

    #[test]
    fn non_finite_values_are_null_and_read_back_as_nan() {
        let s = RobotState {
            x: f64::NAN,
            ..RobotState::default()
        };
        let j = state_json(&s, false);
        assert!(j["x"].is_null());
        assert_valid("kmpc.RobotState", &j);
        assert!(parse_state(&j).unwrap().msg.x.is_nan());

        let c = Command {
            v: f64::INFINITY,
            ..Command::default()
        };
        let j = command_json(&c);
        assert!(j["v"].is_null());
        assert_valid("kmpc.Command", &j);
        assert!(parse_command(&j).unwrap().v.is_nan());

        let r = ReferencePoint {
            curvature: f64::NEG_INFINITY,
            ..ReferencePoint::default()
        };
        let j = reference_json(&r);
        assert!(j["curvature"].is_null());
        assert!(parse_reference(&j).unwrap().curvature.is_nan());

        let i = Incident {
            kind: IncidentKind::NonFiniteState,
            stamp_ns: 1,
            state_sequence: 2,
            value: f64::NAN,
        };
        let j = incident_json(&i);
        assert!(j["value"].is_null());
        assert_valid("kmpc.Incident", &j);
        assert!(parse_incident(&j).unwrap().value.is_nan());
    }

    #[test]
    fn a_missing_or_mistyped_field_is_an_error() {
        let mut j = command_json(&Command::default());
        j.as_object_mut().unwrap().remove("delta");
        let e = parse_command(&j).unwrap_err().to_string();
        assert!(e.contains("delta"), "{e}");
        let mut j = reference_json(&ReferencePoint::default());
        j["sequence"] = json!(-1);
        assert!(parse_reference(&j).is_err());
        let mut j = state_json(&RobotState::default(), true);
        j["x"] = json!("1.0");
        assert!(parse_state(&j).is_err());
        j["x"] = json!(1.0);
        j.as_object_mut().unwrap().remove("accepted");
        assert!(parse_state(&j).is_err());
    }

    #[test]
    fn the_schema_checker_catches_mistakes() {
        let mut errors = Vec::new();
        let mut j = command_json(&Command::default());
        j["mode"] = json!("stop");
        j["extra"] = json!(1);
        j.as_object_mut().unwrap().remove("v");
        validate(&schema("kmpc.Command"), &j, "$", &mut errors);
        assert_eq!(errors.len(), 3, "{errors:?}");
    }
}
