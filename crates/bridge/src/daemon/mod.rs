//! `kmpcd`: the controller as a daemon on the iceoryx2 bus (docs/bus.md).
//!
//! * [`config`]: `kmpcd.toml`, one file for the whole run;
//! * [`core`]: validation, the control step, the watchdog and plant loss, without the bus;
//! * [`tracker`]: the controller with its reference (also used by `kmpc replay --verify`);
//! * [`run`]: the event loop on the bus, with the MCAP log.
pub mod config;
pub mod core;
pub mod incident;
pub mod run;
pub mod tracker;

pub use config::DaemonConfig;
pub use run::{RunSummary, run};
