//! The channels of a kmpcd log and their schemas. Our own types are JSON (`jsonschema`
//! schemas, `json` messages; non-finite numbers are written as `null`); Foxglove's well-known
//! types (`foxglove.PoseInFrame`, `foxglove.SceneUpdate`) are the Foxglove SDK's own protobuf
//! schemas and messages ([`super::viz`]), as the SDK writes them; with `[logging]
//! ros2_schemas`, three more channels are ROS 2 messages ([`super::ros2`]): CDR with the
//! `ros2msg` schemas rosbag2 writes ([`ros2_cdr::schema`]).
use serde_json::{Value, json};

/// How a channel's messages are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// `json` messages with a `jsonschema` schema of ours ([`schema`]).
    Json,
    /// `protobuf` messages with the Foxglove SDK's schema of that name ([`super::viz`]).
    Protobuf,
    /// `cdr` messages with the `ros2msg` schema of that ROS 2 type ([`ros2_cdr::schema`]).
    Cdr,
}

/// A channel of the log: topic, schema name and encoding.
pub struct ChannelSpec {
    /// MCAP topic.
    pub topic: &'static str,
    /// Schema name (`foxglove.*` are Foxglove's well-known names).
    pub schema_name: &'static str,
    /// What the channel holds.
    pub description: &'static str,
    /// The message encoding.
    pub encoding: Encoding,
}

impl ChannelSpec {
    /// The MCAP message encoding (`json`, `protobuf` or `cdr`).
    pub fn message_encoding(&self) -> &'static str {
        match self.encoding {
            Encoding::Json => "json",
            Encoding::Protobuf => "protobuf",
            Encoding::Cdr => ros2_cdr::schema::MESSAGE_ENCODING,
        }
    }

    /// The schema: its encoding (`jsonschema`, `protobuf` or `ros2msg`) and data.
    pub fn schema(&self) -> (&'static str, Vec<u8>) {
        match self.encoding {
            Encoding::Json => (
                "jsonschema",
                serde_json::to_vec(&schema(self.schema_name)).unwrap_or_default(),
            ),
            Encoding::Protobuf => ("protobuf", super::viz::schema_data(self.schema_name)),
            Encoding::Cdr => (
                ros2_cdr::schema::SCHEMA_ENCODING,
                ros2_cdr::schema::schema_text(self.schema_name)
                    .unwrap_or_default()
                    .as_bytes()
                    .to_vec(),
            ),
        }
    }
}

/// Topic of received states.
pub const STATE: &str = "/state";
/// Topic of published commands.
pub const COMMAND: &str = "/command";
/// Topic of reference points.
pub const REFERENCE: &str = "/reference";
/// Topic of controller steps.
pub const STEP: &str = "/controller/step";
/// Topic of the ESO estimate.
pub const ESTIMATE: &str = "/eso/estimate";
/// Topic of faults.
pub const FAULTS: &str = "/faults";
/// Topic of lifecycle events.
pub const EVENTS: &str = "/events";
/// Topic of the robot pose (Foxglove).
pub const POSE: &str = "/pose";
/// Topic of the reference pose (Foxglove).
pub const REFERENCE_POSE: &str = "/reference/pose";
/// Topic of the writer's own counters.
pub const LOG_STATS: &str = "/log/stats";
/// Topic of the plan: the predicted path of each solve (Foxglove).
pub const PLAN: &str = "/plan";
/// Topic of the reference path (Foxglove).
pub const REFERENCE_PATH: &str = "/reference/path";

/// Topic of the reference paths sent at run time, with the verdict.
pub const REFERENCE_UPDATE: &str = "/reference/update";

/// Every channel, in the order they are registered.
pub const CHANNELS: [ChannelSpec; 13] = [
    ChannelSpec {
        topic: STATE,
        schema_name: "kmpc.RobotState",
        description: "every state received; accepted=false when rejected",
        encoding: Encoding::Json,
    },
    ChannelSpec {
        topic: COMMAND,
        schema_name: "kmpc.Command",
        description: "every command published",
        encoding: Encoding::Json,
    },
    ChannelSpec {
        topic: REFERENCE,
        schema_name: "kmpc.ReferencePoint",
        description: "the reference point of each control step",
        encoding: Encoding::Json,
    },
    ChannelSpec {
        topic: STEP,
        schema_name: "kmpc.ControllerStep",
        description: "the controller's report of each step (trigger, horizon, interval, solver status, iterations, solve time, cost)",
        encoding: Encoding::Json,
    },
    ChannelSpec {
        topic: ESTIMATE,
        schema_name: "kmpc.DisturbanceEstimate",
        description: "the ESO's estimate of the total disturbance",
        encoding: Encoding::Json,
    },
    ChannelSpec {
        topic: FAULTS,
        schema_name: "kmpc.Incident",
        description: "faults (rejected states, stale states, plant loss, clamped commands)",
        encoding: Encoding::Json,
    },
    ChannelSpec {
        topic: EVENTS,
        schema_name: "kmpc.Incident",
        description: "lifecycle events (session start, plant finished, controller reset, shutdown)",
        encoding: Encoding::Json,
    },
    ChannelSpec {
        topic: POSE,
        schema_name: "foxglove.PoseInFrame",
        description: "the robot's pose for Foxglove's 3D panel",
        encoding: Encoding::Protobuf,
    },
    ChannelSpec {
        topic: REFERENCE_POSE,
        schema_name: "foxglove.PoseInFrame",
        description: "the reference pose for Foxglove's 3D panel",
        encoding: Encoding::Protobuf,
    },
    ChannelSpec {
        topic: PLAN,
        schema_name: "foxglove.SceneUpdate",
        description: "the plan of each solve: the predicted path over the horizon, as a line (entity `plan`)",
        encoding: Encoding::Protobuf,
    },
    ChannelSpec {
        topic: REFERENCE_PATH,
        schema_name: "foxglove.SceneUpdate",
        description: "the whole reference path, as a line (entity `reference`), at the start",
        encoding: Encoding::Protobuf,
    },
    ChannelSpec {
        topic: REFERENCE_UPDATE,
        schema_name: "kmpc.ReferenceUpdate",
        description: "each reference path sent at run time: its points, taken or refused (with the reason); a taken one is switched to at the next step (`reference-switched` on /events)",
        encoding: Encoding::Json,
    },
    ChannelSpec {
        topic: LOG_STATS,
        schema_name: "kmpc.LogStats",
        description: "the writer's counters, at every chunk",
        encoding: Encoding::Json,
    },
];

/// The ROS 2 channels ([`super::ros2`]), registered after [`CHANNELS`] with `[logging]
/// ros2_schemas`.
pub const ROS2_CHANNELS: [ChannelSpec; 3] = [
    ChannelSpec {
        topic: super::ros2::ODOM,
        schema_name: ros2_cdr::schema::ODOMETRY,
        description: "every accepted state as ROS 2 odometry (the pose of base_frame in odom_frame; twist v, v tan δ / ℓ)",
        encoding: Encoding::Cdr,
    },
    ChannelSpec {
        topic: super::ros2::CMD_VEL,
        schema_name: ros2_cdr::schema::TWIST,
        description: "every command as a ROS 2 Twist (linear.x = v, angular.z = v tan δ / ℓ); publish time: the stamp of the state it answers",
        encoding: Encoding::Cdr,
    },
    ChannelSpec {
        topic: super::ros2::PREDICTED_PATH,
        schema_name: ros2_cdr::schema::PATH,
        description: "the plan of each solve as a ROS 2 Path in odom_frame: N + 1 poses Ts apart from the state it was solved at",
        encoding: Encoding::Cdr,
    },
];

fn num(description: &str) -> Value {
    json!({"type": ["number", "null"], "description": description})
}

fn int(description: &str) -> Value {
    json!({"type": "integer", "minimum": 0, "description": description})
}

fn object(title: &str, properties: Value) -> Value {
    let required: Vec<String> = properties.as_object().unwrap().keys().cloned().collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": properties,
        "required": required,
        "additionalProperties": false,
    })
}

fn vector(n: usize, description: &str) -> Value {
    json!({"type": "array", "items": {"type": ["number", "null"]}, "minItems": n, "maxItems": n, "description": description})
}

/// The schema of `apst_mpc::StepReport`, the controller step's `report`.
fn step_report_schema() -> Value {
    json!({
        "type": "object",
        "description": "apst_mpc::StepReport",
        "properties": {
            "k": int("step index k"),
            "u": vector(2, "command [v, δ]"),
            "w": vector(2, "model input"),
            "solved": {"type": "boolean"},
            "trigger": {"type": "string", "description": "why it solved (none, initial, periodic, scheduled, tube, retry, plan-exhausted)"},
            "horizon": int("horizon N"),
            "interval": int("interval I"),
            "solver_status": {"type": "string"},
            "qp_solves": int("Clarabel solves (2: terminal screening solved the relaxation, then the full problem)"),
            "iterations": int("interior-point iterations"),
            "solve_time": num("the solve's time (s): the optimization and the feedback gains"),
            "feedback_gain_time": num("the part of solve_time that computed the feedback gains (s); absent: 0"),
            "solver_time": num("Clarabel's solve time (s)"),
            "cost": num("optimal cost J*"),
            "terminal_slack": num("terminal slack"),
            "fallback": {"type": ["object", "null"]},
            "disturbance": {"type": ["array", "null"], "items": {"type": ["number", "null"]}},
            "compensation": vector(2, "(C B)† d̂"),
        },
        "required": ["k", "u", "solved", "horizon", "interval", "solver_status", "iterations", "solve_time"],
    })
}

/// The JSON Schema of one of our schema names (`null` for another name).
pub fn schema(name: &str) -> Value {
    match name {
        "kmpc.RobotState" => object(
            name,
            json!({
                "stamp_ns": int("plant clock (ns)"),
                "sequence": int("plant sample counter"),
                "time": num("plant time (s)"),
                "x": num("X (m)"), "y": num("Y (m)"), "theta": num("heading (rad, unwrapped)"),
                "v": num("speed applied in the previous sample (m/s)"),
                "delta": num("steering applied in the previous sample (rad)"),
                "flags": int("1: the plant's last sample"),
                "accepted": {"type": "boolean", "description": "false when the daemon rejected it"},
            }),
        ),
        "kmpc.Command" => object(
            name,
            json!({
                "stamp_ns": int("plant clock of the answered state (ns)"),
                "sequence": int("command counter"),
                "state_sequence": int("the state it answers"),
                "v": num("speed (m/s)"), "delta": num("steering (rad)"),
                "mode": int("0 control, 1 hold, 2 stop"),
                "flags": int("1 solved, 2 clamped"),
                "session": int("the daemon instance (its start on CLOCK_BOOTTIME, ns; 0 unknown)"),
            }),
        ),
        "kmpc.ReferencePoint" => object(
            name,
            json!({
                "stamp_ns": int("plant clock of the step (ns)"),
                "sequence": int("reference index k"),
                "time": num("reference time (s)"),
                "x": num("X_r (m)"), "y": num("Y_r (m)"), "theta": num("θ_r (rad)"),
                "v": num("v_r (m/s)"), "delta": num("δ_r (rad)"), "curvature": num("κ (1/m)"),
            }),
        ),
        "kmpc.ControllerStep" => object(
            name,
            json!({
                "stamp_ns": int("plant clock (ns)"),
                "sequence": int("step counter since the controller's (re)start"),
                "state_sequence": int("the state of this step"),
                "report": step_report_schema(),
            }),
        ),
        "kmpc.DisturbanceEstimate" => object(
            name,
            json!({
                "stamp_ns": int("plant clock (ns)"),
                "state_sequence": int("the state of this step"),
                "x": num("d̂ X (m per step)"), "y": num("d̂ Y (m per step)"), "theta": num("d̂ θ (rad per step)"),
            }),
        ),
        "kmpc.Incident" => object(
            name,
            json!({
                "kind": {"type": "string", "description": "e.g. non-finite-state, out-of-order-state, implausible-jump, stale-hold, stale-stop, plant-died, command-clamped, session-start, plant-finished, controller-reset, shutdown"},
                "stamp_ns": int("plant clock (ns)"),
                "state_sequence": int("the state concerned"),
                "value": num("seconds without a state, or the offending value"),
            }),
        ),
        "kmpc.ReferenceUpdate" => object(
            name,
            json!({
                "sequence": int("the path's sequence number (its sender's)"),
                "stamp_ns": int("the sender's stamp (ns)"),
                "commands": int("commands the daemon had published when it arrived"),
                "points": {"type": "array", "items": vector(3, "[t (s), X (m), Y (m)]"), "description": "the path's points"},
                "refused": {"type": ["string", "null"], "description": "why it was refused; null when it was taken"},
            }),
        ),
        "kmpc.LogStats" => object(
            name,
            json!({
                "records": int("records written"),
                "dropped": int("records dropped because the queue was full"),
            }),
        ),
        // every name in CHANNELS is matched above; another has no schema of ours
        _ => Value::Null,
    }
}

#[cfg(test)]
pub(crate) mod check {
    //! A small JSON Schema checker (type, properties, required, additionalProperties, items,
    //! array bounds, integer minimum) for the tests.
    use serde_json::Value;

    fn type_ok(t: &str, v: &Value) -> bool {
        match t {
            "object" => v.is_object(),
            "array" => v.is_array(),
            "string" => v.is_string(),
            "boolean" => v.is_boolean(),
            "null" => v.is_null(),
            "number" => v.is_number(),
            "integer" => v.is_u64() || v.is_i64(),
            _ => false,
        }
    }

    /// Errors of `value` against `schema`, with JSON paths.
    pub fn validate(schema: &Value, value: &Value, path: &str, errors: &mut Vec<String>) {
        if let Some(t) = schema.get("type") {
            let ok = match t {
                Value::String(s) => type_ok(s, value),
                Value::Array(ts) => ts.iter().any(|t| type_ok(t.as_str().unwrap(), value)),
                _ => false,
            };
            if !ok {
                errors.push(format!("{path}: {value} is not {t}"));
                return;
            }
        }
        if let (Some(min), Some(v)) = (
            schema.get("minimum").and_then(Value::as_f64),
            value.as_f64(),
        ) && v < min
        {
            errors.push(format!("{path}: {v} < {min}"));
        }
        if let Value::Object(map) = value {
            let props = schema.get("properties").and_then(Value::as_object);
            if let Some(req) = schema.get("required").and_then(Value::as_array) {
                for r in req {
                    if !map.contains_key(r.as_str().unwrap()) {
                        errors.push(format!("{path}: missing {r}"));
                    }
                }
            }
            for (k, v) in map {
                match props.and_then(|p| p.get(k)) {
                    Some(s) => validate(s, v, &format!("{path}.{k}"), errors),
                    None if schema.get("additionalProperties") == Some(&Value::Bool(false)) => {
                        errors.push(format!("{path}: unexpected {k}"))
                    }
                    None => {}
                }
            }
        }
        if let Value::Array(items) = value {
            if let Some(n) = schema.get("minItems").and_then(Value::as_u64)
                && (items.len() as u64) < n
            {
                errors.push(format!("{path}: fewer than {n} items"));
            }
            if let Some(n) = schema.get("maxItems").and_then(Value::as_u64)
                && (items.len() as u64) > n
            {
                errors.push(format!("{path}: more than {n} items"));
            }
            if let Some(s) = schema.get("items") {
                for (i, v) in items.iter().enumerate() {
                    validate(s, v, &format!("{path}[{i}]"), errors);
                }
            }
        }
    }
}
