//! # kmpc_bus — the shared-memory bus of koopman-mpc (iceoryx2)
//!
//! The message types, service names and QoS, and sender/receiver pairs: all that a program on
//! the robot's side (a plant, a logger, a viewer) needs to talk to `kmpcd`. It depends on
//! iceoryx2 and serde only (and `thiserror` for [`BusError`]), never on the controller, the
//! log or the command line. See docs/bus.md for the wire layouts and how to talk to the daemon
//! from C, C++ or Python.
#![warn(missing_docs)]
pub mod config;
pub mod error;
pub mod messages;
pub mod reference;
pub mod services;

pub use config::BusConfig;
pub use error::BusError;
pub use messages::{
    Command, CommandMode, ControllerStatus, PathPoint, Plan, PlanPoint, ReferencePath,
    ReferencePoint, RobotState,
};
pub use reference::PathSender;
pub use services::{Bus, Receiver, Sender};
