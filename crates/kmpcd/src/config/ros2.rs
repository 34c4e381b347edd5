//! `[ros2]`: the ROS 2 bridge's table of the run's file (`kmpc-ros2`, crates/ros2). Plain
//! serde, no ROS 2 crate: the daemon reads it too, for the frames and ℓ of its log's ROS 2
//! channels (`[logging] ros2_schemas`), so both check it with the one [`Ros2Config::validate`].
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

/// How commands go out to the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CommandKind {
    /// `geometry_msgs/msg/Twist`: `linear.x = v`, `angular.z = v tan δ / ℓ`.
    Twist,
    /// `geometry_msgs/msg/TwistStamped`: the same, `header.stamp` = the stamp of the odometry
    /// it answers, `header.frame_id` = `base_frame`.
    TwistStamped,
    /// `ackermann_msgs/msg/AckermannDriveStamped`: `drive.speed = v`,
    /// `drive.steering_angle = δ`.
    Ackermann,
}

/// `[ros2]`: the bridge's DDS domain, topics, command kind, frames and ℓ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Config {
    /// The DDS domain (`ROS_DOMAIN_ID`), 0 ..= 232.
    pub domain_id: u16,
    /// The bridge's ROS 2 node name.
    pub node_name: String,
    /// Odometry in (`nav_msgs/msg/Odometry`, best effort, keep last 5).
    pub odom_topic: String,
    /// Commands out (reliable, keep last 10).
    pub command_topic: String,
    /// The commands' message type.
    pub command: CommandKind,
    /// A reference path in (`nav_msgs/msg/Path`).
    pub path_topic: String,
    /// The daemon's plan out (`nav_msgs/msg/Path`).
    pub predicted_path_topic: String,
    /// The controller's status out (`diagnostic_msgs/msg/DiagnosticArray`).
    pub diagnostics_topic: String,
    /// The fixed frame of the odometry and the paths (REP 105).
    pub odom_frame: String,
    /// The robot's body frame (REP 105).
    pub base_frame: String,
    /// The wheelbase ℓ (m) of `angular.z = v tan δ / ℓ`.
    pub wheelbase: f64,
    /// The speed (m/s) at which a Path whose poses carry no stamps is timed.
    pub path_speed: f64,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Self {
            domain_id: 0,
            node_name: "kmpc_bridge".into(),
            odom_topic: "/odom".into(),
            command_topic: "/cmd_vel".into(),
            command: CommandKind::Twist,
            path_topic: "/plan".into(),
            predicted_path_topic: "/kmpc/predicted_path".into(),
            diagnostics_topic: "/diagnostics".into(),
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            wheelbase: 0.5,
            path_speed: 0.5,
        }
    }
}

/// Checks a ROS 2 topic name: absolute, segments of letters, digits and `_` that do not start
/// with a digit, no empty segment.
fn check_topic(field: &str, name: &str) -> Result<()> {
    let ok = name.len() > 1
        && name.starts_with('/')
        && name[1..].split('/').all(|s| {
            !s.is_empty()
                && !s.starts_with(|c: char| c.is_ascii_digit())
                && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        });
    if !ok {
        bail!(
            "invalid `ros2.{field}` = {name:?}: allowed an absolute ROS 2 name such as \"/odom\" \
             (segments of letters, digits and _, not starting with a digit)"
        );
    }
    Ok(())
}

fn check_identifier(field: &str, name: &str) -> Result<()> {
    if name.is_empty()
        || name.starts_with(|c: char| c.is_ascii_digit())
        || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
    {
        bail!(
            "invalid `ros2.{field}` = {name:?}: allowed letters, digits and _, not starting with \
             a digit"
        );
    }
    Ok(())
}

impl Ros2Config {
    /// Checks every field, naming the first bad one and its allowed range.
    pub fn validate(&self) -> Result<()> {
        if self.domain_id > 232 {
            bail!(
                "invalid `ros2.domain_id` = {}: allowed 0 ..= 232",
                self.domain_id
            );
        }
        check_identifier("node_name", &self.node_name)?;
        for (field, name) in [
            ("odom_topic", &self.odom_topic),
            ("command_topic", &self.command_topic),
            ("path_topic", &self.path_topic),
            ("predicted_path_topic", &self.predicted_path_topic),
            ("diagnostics_topic", &self.diagnostics_topic),
        ] {
            check_topic(field, name)?;
        }
        for (field, name) in [
            ("odom_frame", &self.odom_frame),
            ("base_frame", &self.base_frame),
        ] {
            if name.is_empty() || name.chars().any(|c| c.is_whitespace()) {
                bail!(
                    "invalid `ros2.{field}` = {name:?}: allowed a non-empty frame id without spaces"
                );
            }
        }
        if !(self.wheelbase.is_finite() && self.wheelbase > 0.0 && self.wheelbase <= 100.0) {
            bail!(
                "invalid `ros2.wheelbase` = {}: allowed > 0 ..= 100 m",
                self.wheelbase
            );
        }
        if !(self.path_speed.is_finite() && self.path_speed > 0.0 && self.path_speed <= 100.0) {
            bail!(
                "invalid `ros2.path_speed` = {}: allowed > 0 ..= 100 m/s",
                self.path_speed
            );
        }
        Ok(())
    }

    /// What the log's ROS 2 channels take from the table.
    pub fn log_frames(&self) -> Ros2LogFrames {
        Ros2LogFrames {
            odom_frame: self.odom_frame.clone(),
            base_frame: self.base_frame.clone(),
            wheelbase: self.wheelbase,
        }
    }
}

/// The frames and the wheelbase of the log's ROS 2 channels (REP 105 frames, as the bridge's
/// `[ros2]` table names them): the odometry is the pose of `base_frame` in `odom_frame`, and
/// a command `(v, δ)` is the Twist `linear.x = v`, `angular.z = v tan δ / ℓ`.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2LogFrames {
    /// The fixed frame of the odometry and the plans (`odom`).
    pub odom_frame: String,
    /// The robot's body frame (`base_link`).
    pub base_frame: String,
    /// ℓ (m) of the Twist.
    pub wheelbase: f64,
}

impl Default for Ros2LogFrames {
    /// The frames of the default `[ros2]` table.
    fn default() -> Self {
        Ros2Config::default().log_frames()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `[ros2]` table of a run's file `text` (the default without one), read and checked
    /// with the rest of the file.
    fn table(text: &str) -> Result<Ros2Config> {
        let c = super::super::DaemonConfig::from_toml(text, std::path::Path::new("/"))?;
        Ok(c.ros2.unwrap_or_default())
    }

    #[test]
    fn defaults_validate_and_tables_parse() {
        Ros2Config::default().validate().unwrap();
        let c = table(
            "[bus]\nrobot = \"r\"\n[ros2]\ndomain_id = 7\ncommand = \"twist-stamped\"\nodom_topic = \"/robot1/odom\"\n",
        )
        .unwrap();
        assert_eq!(c.domain_id, 7);
        assert_eq!(c.command, CommandKind::TwistStamped);
        assert_eq!(c.odom_topic, "/robot1/odom");
        assert_eq!(c.command_topic, "/cmd_vel");
        assert_eq!(table("").unwrap(), Ros2Config::default());
    }

    #[test]
    fn bad_fields_are_named() {
        let e = |text: &str| format!("{:#}", table(text).unwrap_err());
        assert!(e("[ros2]\ndomian_id = 1\n").contains("domian_id"));
        assert!(e("[ros2]\ndomain_id = 300\n").contains("ros2.domain_id"));
        assert!(e("[ros2]\ncommand = \"tank\"\n").contains("tank"));
        assert!(e("[ros2]\nodom_topic = \"odom\"\n").contains("ros2.odom_topic"));
        assert!(e("[ros2]\ncommand_topic = \"/a//b\"\n").contains("ros2.command_topic"));
        assert!(e("[ros2]\npath_topic = \"/1plan\"\n").contains("ros2.path_topic"));
        assert!(e("[ros2]\nwheelbase = 0.0\n").contains("ros2.wheelbase"));
        assert!(e("[ros2]\npath_speed = -1.0\n").contains("ros2.path_speed"));
        assert!(e("[ros2]\nbase_frame = \"\"\n").contains("ros2.base_frame"));
        assert!(e("[ros2]\nnode_name = \"a-b\"\n").contains("ros2.node_name"));
    }
}
