//! # sim — the plant, its references and the paper's dataset
//!
//! * [`plant`]: the kinematic bicycle of docs/design.md#plant with slip angle
//!   `β = atan(ℓr tan δ / ℓ)` and an understeer gain `K`, integrated with RK4 and sub-steps.
//!   The parameters of the simulated robot ([`BicycleParams::plant`]) differ from those the
//!   controller believes ([`BicycleParams::nominal`]).
//! * [`disturbance`]: seeded additive disturbances on the state derivatives and on the inputs,
//!   among them the paper's scenario (§5.2): a random constant from t = 0 that jumps at t = 9 s.
//! * [`reference`]: circle, double lane change, square, figure eight and a path through points
//!   (a CSV of `t,X,Y`), each giving `x_r(t)` with a continuous heading and the feed-forward
//!   input `u_r(t)` of the nominal model.
//! * [`robot`]: the plant as a real robot is — [`measurement`] (noisy pose, wrapped heading,
//!   outliers), [`delay`] (commands in flight) and [`actuators`] (lag and rate limit); a
//!   preset `realistic`, everything off by default.
//! * [`dataset`]: the data set of the paper's §5.1 (20,000 trajectories of 200 steps at 0.02 s from
//!   the zero state) and a far-from-origin test set.
//!
//! Nothing here knows of files: callers pass text or numbers in and get numbers out.
#![warn(missing_docs)]

pub mod actuators;
pub mod angle;
pub mod dataset;
pub mod delay;
pub mod disturbance;
mod error;
pub mod invalid;
pub mod limits;
pub mod measurement;
pub mod ou;
pub mod params;
pub mod plant;
pub mod reference;
pub mod robot;
pub mod robot_parts;

pub use actuators::ActuatorConfig;
pub use angle::{ContinuousHeading, unwrap_angle, wrap_angle};
pub use dataset::{Dataset, DatasetConfig, FarTestConfig, Split, Splits};
pub use disturbance::{Disturbance, DisturbanceConfig, DisturbanceScenario};
pub use error::SimError;
pub use invalid::InvalidValue;
pub use limits::InputLimits;
pub use measurement::{HeadingReport, MeasurementConfig, OutlierConfig};
pub use params::BicycleParams;
pub use plant::{Plant, PlantConfig};
pub use reference::{
    Reference, ReferenceConfig, ReferencePoint, ReferenceTrajectory, window_point,
};
pub use robot::Robot;
pub use robot_parts::{RobotParts, RobotPreset};

/// Physical state `x = [X, Y, θ]` (m, m, rad).
pub type State = nalgebra::Vector3<f64>;
/// Physical input `u = [v, δ]` (m/s, rad).
pub type Input = nalgebra::Vector2<f64>;
