//! The shared-memory bus (iceoryx2): message types, service names and QoS, sender/receiver
//! pairs. See docs/bus.md for the wire layouts and how to talk to the daemon from C, C++ or
//! Python.
pub mod config;
pub mod messages;
pub mod services;

pub use config::BusConfig;
pub use messages::{Command, CommandMode, ControllerStatus, ReferencePoint, RobotState};
pub use services::{Bus, Receiver, Sender};
