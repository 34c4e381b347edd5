//! The `[bus]` table: where the services live and how big their buffers are.
use crate::error::{BusError, Result};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Publishers (and notifiers) per service: one, so that the single writer of each topic (the
/// plant for the state, the daemon for everything else) holds the only slot and nobody else
/// can publish beside it (docs/bus.md, "Trust model").
pub const PUBLISHERS_PER_SERVICE: usize = 1;

/// Nodes per service: the publisher's, the subscribers' and the daemon's bus watch.
pub fn max_nodes(max_subscribers: usize) -> usize {
    PUBLISHERS_PER_SERVICE + max_subscribers + 1
}

/// The node kind of `kmpc reference send`.
pub const REFERENCE_CLI_KIND: &str = "kmpc-reference";

/// Bus settings shared by the daemon, the plant and any test program.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BusConfig {
    /// Robot name: services are `<prefix>/<robot>/state`, …
    pub robot: String,
    /// First part of every service name.
    pub prefix: String,
    /// iceoryx2's `global.prefix`: shared memory is `/dev/shm/<iceoryx_prefix>*`. Programs with
    /// different prefixes never see each other (tests use one each).
    pub iceoryx_prefix: String,
    /// iceoryx2's root directory for node and service files (its default `/tmp/iceoryx2/`
    /// when absent).
    pub root_path: Option<PathBuf>,
    /// Samples each subscriber can queue (set by whoever creates a service; an opener asking
    /// for more is refused).
    pub subscriber_buffer: usize,
    /// Subscribers (and listeners) per service: the daemon or plant, loggers, viewers, tests.
    /// (Publishers are not configurable: one per service, [`PUBLISHERS_PER_SERVICE`].)
    pub max_subscribers: usize,
    /// The node kinds whose reference paths the daemon takes: a path from the node
    /// `<kind>/<robot>` ([`BusConfig::reference_node_name`]) of a kind listed here is checked
    /// and may be switched to; one from any other node is refused. Empty: no path is taken at
    /// run time. Default `["kmpc-reference", "kmpc-ros2"]` (`kmpc reference send`, the ROS 2
    /// bridge).
    pub reference_senders: Vec<String>,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            robot: "robot".into(),
            prefix: "kmpc".into(),
            iceoryx_prefix: "iox2_".into(),
            root_path: None,
            subscriber_buffer: 16,
            max_subscribers: 8,
            reference_senders: vec![REFERENCE_CLI_KIND.into(), "kmpc-ros2".into()],
        }
    }
}

fn check_name(field: &str, value: &str, max: usize) -> Result<()> {
    let ok = !value.is_empty()
        && value.len() <= max
        && value
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if !ok {
        return Err(BusError::invalid(
            field,
            format!("{value:?}"),
            format!("1 to {max} characters from A-Z a-z 0-9 _ -"),
        ));
    }
    Ok(())
}

/// `1 ..= max`, in `sim::invalid::check_count`'s words (the bus depends on iceoryx2 and serde
/// only; a test holds the two wordings together).
fn check_count(field: &str, value: usize, max: usize) -> Result<()> {
    if (1..=max).contains(&value) {
        Ok(())
    } else {
        Err(BusError::invalid(field, value, format!("1 ..= {max}")))
    }
}

impl BusConfig {
    /// Checks every field, naming the bad one and the allowed range.
    pub fn validate(&self) -> Result<()> {
        check_name("bus.robot", &self.robot, 64)?;
        check_name("bus.prefix", &self.prefix, 64)?;
        check_name("bus.iceoryx_prefix", &self.iceoryx_prefix, 32)?;
        if let Some(p) = &self.root_path
            && (!p.is_absolute() || p.to_str().is_none())
        {
            return Err(BusError::invalid(
                "bus.root_path",
                p.display(),
                "an absolute UTF-8 path",
            ));
        }
        check_count("bus.subscriber_buffer", self.subscriber_buffer, 4096)?;
        check_count("bus.max_subscribers", self.max_subscribers, 64)?;
        if self.reference_senders.len() > 16 {
            return Err(BusError::invalid(
                "bus.reference_senders",
                format!("{} kinds", self.reference_senders.len()),
                "at most 16 kinds",
            ));
        }
        for kind in &self.reference_senders {
            check_name("bus.reference_senders", kind, 64)?;
        }
        Ok(())
    }

    /// The service name of a topic, `<prefix>/<robot>/<topic>`.
    pub fn service_name(&self, topic: &str) -> String {
        format!("{}/{}/{}", self.prefix, self.robot, topic)
    }

    /// Node name of the plant process (the daemon watches it for dead-node detection).
    pub fn plant_node_name(&self) -> String {
        format!("kmpc-plant/{}", self.robot)
    }

    /// Node name of the daemon.
    pub fn daemon_node_name(&self) -> String {
        format!("kmpcd/{}", self.robot)
    }

    /// Node name of a sender of reference paths of `kind` (e.g. `kmpc-reference/<robot>`).
    pub fn reference_node_name(&self, kind: &str) -> String {
        format!("{kind}/{}", self.robot)
    }

    /// True when the node `node_name` may send reference paths: it is `<kind>/<robot>` for a
    /// kind of [`BusConfig::reference_senders`].
    pub fn allows_reference_node(&self, node_name: &str) -> bool {
        self.reference_senders
            .iter()
            .any(|kind| self.reference_node_name(kind) == node_name)
    }

    /// Node name of the daemon's bus watch (a thread of the daemon that looks for dead and
    /// foreign nodes on the services).
    pub fn watch_node_name(&self) -> String {
        format!("kmpcd-watch/{}", self.robot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_names_follow_the_prefix() {
        let c = BusConfig::default();
        c.validate().unwrap();
        assert_eq!(c.service_name("state"), "kmpc/robot/state");
        assert!(c.allows_reference_node("kmpc-reference/robot"));
        assert!(c.allows_reference_node("kmpc-ros2/robot"));
        // another robot's sender, the plant, a name that only starts like an allowed one
        assert!(!c.allows_reference_node("kmpc-reference/robot2"));
        assert!(!c.allows_reference_node("kmpc-plant/robot"));
        assert!(!c.allows_reference_node("kmpc-reference"));
        let none = BusConfig {
            reference_senders: vec![],
            ..c
        };
        assert!(!none.allows_reference_node("kmpc-reference/robot"));
    }

    #[test]
    fn bad_values_name_the_field() {
        let mut c = BusConfig {
            robot: "a/b".into(),
            ..BusConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().contains("bus.robot"));
        c.robot = "r".into();
        c.subscriber_buffer = 0;
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("bus.subscriber_buffer")
        );
        c.subscriber_buffer = 4;
        c.root_path = Some("relative".into());
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("bus.root_path")
        );
        assert!(toml::from_str::<BusConfig>("robbot = \"x\"").is_err());
        // the wording of every other configuration check of the workspace
        c.root_path = None;
        c.max_subscribers = 65;
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            sim::invalid::check_count("bus.max_subscribers", 65, 1, 64)
                .unwrap_err()
                .to_string()
        );
        // reference senders: names of the service's alphabet, a few of them
        c.max_subscribers = 8;
        c.reference_senders = vec!["a/b".into()];
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("bus.reference_senders")
        );
        c.reference_senders = vec!["ok".into(); 17];
        assert!(c.validate().is_err());
        // publishers per service are fixed at one: the old key is refused, not ignored
        assert!(toml::from_str::<BusConfig>("max_publishers = 2").is_err());
    }
}
