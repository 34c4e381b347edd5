//! The `ros2msg` schemas of the messages written by [`crate::write`], as rosbag2 stores them
//! in MCAP (schema encoding `ros2msg`, message encoding `cdr`, schema name `pkg/msg/Type`):
//! the type's own definition, then each type it uses, depth first in the order of first use,
//! after a line of 80 `=` and `MSG: pkg/Type`. Field types are written in full
//! (`geometry_msgs/Pose pose`), without comments or constants: the text the Python `rosbags`
//! package's rosbag2 writer generates, which Foxglove's and `ros2 bag`'s parsers read.

/// The schema (and message type) name of an odometry channel.
pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
/// The schema name of a Twist channel.
pub const TWIST: &str = "geometry_msgs/msg/Twist";
/// The schema name of a TwistStamped channel.
pub const TWIST_STAMPED: &str = "geometry_msgs/msg/TwistStamped";
/// The schema name of an AckermannDriveStamped channel.
pub const ACKERMANN: &str = "ackermann_msgs/msg/AckermannDriveStamped";
/// The schema name of a Path channel.
pub const PATH: &str = "nav_msgs/msg/Path";
/// The MCAP schema encoding of these schemas.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// The MCAP message encoding of their messages.
pub const MESSAGE_ENCODING: &str = "cdr";

/// One used type: the separator line, `MSG: pkg/Type` and the definition.
macro_rules! msg {
    ($name:literal, $def:expr) => {
        concat!(
            "================================================================================\n",
            "MSG: ",
            $name,
            "\n",
            $def
        )
    };
}

macro_rules! header {
    () => {
        concat!(
            msg!(
                "std_msgs/Header",
                "builtin_interfaces/Time stamp\nstring frame_id\n"
            ),
            msg!("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
        )
    };
}

macro_rules! vector3 {
    () => {
        msg!("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n")
    };
}

macro_rules! pose {
    () => {
        concat!(
            msg!(
                "geometry_msgs/Pose",
                "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
            ),
            msg!("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
            msg!(
                "geometry_msgs/Quaternion",
                "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
            ),
        )
    };
}

/// `nav_msgs/msg/Odometry`.
pub const ODOMETRY_SCHEMA: &str = concat!(
    "std_msgs/Header header\nstring child_frame_id\n",
    "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
    header!(),
    msg!(
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose pose\nfloat64[36] covariance\n"
    ),
    pose!(),
    msg!(
        "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/Twist twist\nfloat64[36] covariance\n"
    ),
    msg!(
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"
    ),
    vector3!(),
);

/// `geometry_msgs/msg/Twist`.
pub const TWIST_SCHEMA: &str = concat!(
    "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    vector3!(),
);

/// `nav_msgs/msg/Path`.
pub const PATH_SCHEMA: &str = concat!(
    "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
    header!(),
    msg!(
        "geometry_msgs/PoseStamped",
        "std_msgs/Header header\ngeometry_msgs/Pose pose\n"
    ),
    pose!(),
);

/// The schema text of a type written by [`crate::write`] (`None` for another name).
pub fn schema_text(name: &str) -> Option<&'static str> {
    match name {
        ODOMETRY => Some(ODOMETRY_SCHEMA),
        TWIST => Some(TWIST_SCHEMA),
        PATH => Some(PATH_SCHEMA),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definitions of a schema: (type name, its field lines).
    fn definitions(text: &str) -> Vec<(String, Vec<String>)> {
        let sep = format!("{}\n", "=".repeat(80));
        text.split(&sep)
            .enumerate()
            .map(|(i, part)| {
                let mut lines = part.lines().map(str::to_string);
                let name = if i == 0 {
                    "(main)".to_string()
                } else {
                    lines
                        .next()
                        .unwrap()
                        .strip_prefix("MSG: ")
                        .unwrap()
                        .to_string()
                };
                (name, lines.collect())
            })
            .collect()
    }

    #[test]
    fn every_used_type_is_defined_once_after_its_first_use() {
        for name in [ODOMETRY, TWIST, PATH] {
            let text = schema_text(name).unwrap();
            assert!(text.ends_with('\n') && !text.contains("\n\n"), "{name}");
            let defs = definitions(text);
            let defined: Vec<&str> = defs.iter().map(|(n, _)| n.as_str()).collect();
            let mut seen = vec!["(main)"];
            for (_, fields) in &defs {
                for f in fields {
                    let ty = f.split(' ').next().unwrap().trim_end_matches("[36]");
                    let ty = ty.trim_end_matches("[]");
                    if ty.contains('/') {
                        assert!(defined.contains(&ty), "{name}: {ty} is not defined");
                        if !seen.contains(&ty) {
                            seen.push(ty);
                        }
                    }
                }
            }
            assert_eq!(seen.len(), defined.len(), "{name}: {defined:?}");
            let mut unique = defined.clone();
            unique.sort();
            unique.dedup();
            assert_eq!(unique.len(), defined.len(), "{name}: defined twice");
        }
        assert_eq!(schema_text("std_msgs/msg/String"), None);
    }

    #[test]
    fn the_twist_schema_by_hand() {
        assert_eq!(
            TWIST_SCHEMA,
            "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n\
             ================================================================================\n\
             MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
        );
    }
}
