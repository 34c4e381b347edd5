//! The Foxglove messages of the log and the live view, built with the Foxglove SDK's own
//! types (`foxglove::messages`) and encoded as it encodes them (protobuf): the robot's and the
//! reference's pose (`foxglove.PoseInFrame`), the plan and the reference path as lines
//! (`foxglove.SceneUpdate` with one `LinePrimitive` each). Everything is in the frame `world`.
use foxglove::Encode;
use foxglove::messages::{
    Color, LinePrimitive, Point3, Pose, PoseInFrame, Quaternion, SceneEntity, SceneUpdate,
    Timestamp, Vector3, line_primitive,
};

/// The frame of every message.
pub const FRAME: &str = "world";
/// The entity id of the plan in `/plan`.
pub const PLAN_ENTITY: &str = "plan";
/// The entity id of the reference path in `/reference/path`.
pub const REFERENCE_ENTITY: &str = "reference";

/// The SDK's schema data (a protobuf `FileDescriptorSet`) of a well-known schema name; empty
/// for another name.
pub fn schema_data(name: &str) -> Vec<u8> {
    let schema = match name {
        "foxglove.PoseInFrame" => PoseInFrame::get_schema(),
        "foxglove.SceneUpdate" => SceneUpdate::get_schema(),
        _ => None,
    };
    schema.map(|s| s.data.into_owned()).unwrap_or_default()
}

/// A plant clock (ns) as a Foxglove timestamp (saturating past year 2106).
pub fn timestamp(stamp_ns: u64) -> Timestamp {
    match u32::try_from(stamp_ns / 1_000_000_000) {
        Ok(sec) => Timestamp::new(sec, (stamp_ns % 1_000_000_000) as u32),
        Err(_) => Timestamp::MAX,
    }
}

/// The planar pose `(x, y, θ)` at `stamp_ns` (the heading as a rotation about `z`).
pub fn pose_in_frame(stamp_ns: u64, x: f64, y: f64, theta: f64) -> PoseInFrame {
    let (s, c) = (0.5 * theta).sin_cos();
    PoseInFrame {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: FRAME.into(),
        pose: Some(Pose {
            position: Some(Vector3 { x, y, z: 0.0 }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: s,
                w: c,
            }),
        }),
    }
}

/// A scene with one line strip through `points` (their `[x, y, …]`, at `z = 0`) as the entity
/// `id`; it replaces the entity of the same id.
pub fn line_scene<const N: usize>(
    stamp_ns: u64,
    id: &str,
    points: &[[f64; N]],
    color: [f64; 4],
) -> SceneUpdate {
    let [r, g, b, a] = color;
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(stamp_ns)),
            frame_id: FRAME.into(),
            id: id.into(),
            lines: vec![LinePrimitive {
                r#type: line_primitive::Type::LineStrip as i32,
                pose: Some(Pose {
                    position: Some(Vector3::default()),
                    orientation: Some(Quaternion {
                        x: 0.0,
                        y: 0.0,
                        z: 0.0,
                        w: 1.0,
                    }),
                }),
                thickness: 0.03,
                scale_invariant: false,
                points: points
                    .iter()
                    .map(|p| Point3 {
                        x: p[0],
                        y: p[1],
                        z: 0.0,
                    })
                    .collect(),
                color: Some(Color { r, g, b, a }),
                colors: Vec::new(),
                indices: Vec::new(),
            }],
            ..SceneEntity::default()
        }],
    }
}

/// The plan's colour (orange).
pub const PLAN_COLOR: [f64; 4] = [1.0, 0.5, 0.0, 1.0];
/// The reference path's colour (grey).
pub const REFERENCE_COLOR: [f64; 4] = [0.6, 0.6, 0.6, 1.0];

/// Encodes `msg` into `buf` (cleared first) as the SDK encodes it.
pub fn encode<T: Encode>(msg: &T, buf: &mut Vec<u8>) -> Result<(), T::Error> {
    buf.clear();
    msg.encode(buf)
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::messages::Timestamp;

    #[test]
    fn the_pose_encodes_the_heading_and_round_trips_through_protobuf() {
        use foxglove::Decode;
        let p = pose_in_frame(1_500_000_000, 1.0, -2.0, std::f64::consts::FRAC_PI_2);
        let mut buf = Vec::new();
        encode(&p, &mut buf).unwrap();
        let back = PoseInFrame::decode(buf.as_slice()).unwrap();
        assert_eq!(back, p);
        let q = back.pose.unwrap().orientation.unwrap();
        assert!((2.0 * q.z.atan2(q.w) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(back.timestamp, Some(Timestamp::new(1, 500_000_000)));
        assert_eq!(timestamp(u64::MAX), Timestamp::MAX);
    }

    #[test]
    fn the_schemas_are_the_sdks_and_unknown_names_have_none() {
        for name in ["foxglove.PoseInFrame", "foxglove.SceneUpdate"] {
            let data = schema_data(name);
            assert!(data.len() > 100, "{name}");
            let text = String::from_utf8_lossy(&data);
            assert!(
                text.contains(name.trim_start_matches("foxglove.")),
                "{name}"
            );
        }
        assert!(schema_data("kmpc.Command").is_empty());
    }

    #[test]
    fn a_line_scene_holds_every_point() {
        let pts = [[0.0, 0.0], [1.0, 0.5], [2.0, 1.5]];
        let s = line_scene(7, PLAN_ENTITY, &pts, PLAN_COLOR);
        let line = &s.entities[0].lines[0];
        assert_eq!(s.entities[0].id, "plan");
        assert_eq!(line.points.len(), 3);
        assert_eq!((line.points[2].x, line.points[2].y), (2.0, 1.5));
        assert_eq!(line.r#type, line_primitive::Type::LineStrip as i32);
    }
}
