//! The imperfections of a robot as configuration: the named presets and the resolved parts
//! (measurement, command delay, actuators) that [`crate::PlantConfig`] holds and
//! [`crate::Robot`] simulates (docs/design.md#a-realistic-robot).
use crate::SimError;
use crate::actuators::ActuatorConfig;
use crate::delay::check_delay;
use crate::measurement::{HeadingReport, MeasurementConfig};
use serde::{Deserialize, Serialize};

/// Named sets of imperfections.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RobotPreset {
    /// None: the exact pose, a continuous heading, commands acting at once and in full.
    Ideal,
    /// The realistic robot of docs/design.md: σ_p = 0.01 m, σ_θ = 0.01 rad, the heading
    /// wrapped, one step of command delay, lags τ = (0.2, 0.1) s and rate limits
    /// (2 m/s², 2 rad/s).
    Realistic,
}

impl RobotPreset {
    /// Every preset.
    pub const ALL: [RobotPreset; 2] = [RobotPreset::Ideal, RobotPreset::Realistic];

    /// Its name in a configuration and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            RobotPreset::Ideal => "ideal",
            RobotPreset::Realistic => "realistic",
        }
    }

    /// The preset called `name`.
    pub fn from_name(name: &str) -> Result<Self, SimError> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| {
                SimError::invalid("plant.robot", format!("`{name}`"), "ideal, realistic")
            })
    }

    /// The imperfections of the preset.
    pub fn parts(self) -> RobotParts {
        match self {
            RobotPreset::Ideal => RobotParts::default(),
            RobotPreset::Realistic => RobotParts {
                measurement: MeasurementConfig {
                    position_std: 0.01,
                    heading_std: 0.01,
                    heading: HeadingReport::Wrapped,
                    ..MeasurementConfig::default()
                },
                delay: 1,
                actuators: ActuatorConfig {
                    time_constant: [0.2, 0.1],
                    rate_limit: Some([2.0, 2.0]),
                },
            },
        }
    }
}

/// The imperfections of a robot, resolved ([`crate::PlantConfig::robot_parts`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RobotParts {
    /// What the robot reports of its pose.
    pub measurement: MeasurementConfig,
    /// Command delay `d` (steps).
    pub delay: usize,
    /// Lag and rate limit of the actuators.
    pub actuators: ActuatorConfig,
}

impl RobotParts {
    /// True when every part is off (today's plant).
    pub fn is_ideal(&self) -> bool {
        *self == Self::default()
    }

    /// Checks every part, naming the field (`plant.measurement.position_std`, …).
    pub fn validate(&self) -> Result<(), SimError> {
        self.measurement.validate("plant.measurement")?;
        check_delay("plant.delay", self.delay)?;
        self.actuators.validate("plant.actuators")
    }
}
