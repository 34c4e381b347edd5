//! `kmpcd`: the controller as a daemon on the iceoryx2 bus (docs/bus.md).
//!
//! * [`config`]: `kmpcd.toml`, one file for the whole run;
//! * [`core`]: validation, the control step, the watchdog and plant loss, without the bus;
//! * [`tracker`]: the controller with its reference (also used by `kmpc replay --verify`);
//! * [`run`]: the event loop on the bus, with the MCAP log;
//! * [`sources`]: states are taken from the plant's publisher only;
//! * [`watch`]: the plant's liveness and foreign nodes on the bus, checked off the loop's
//!   thread;
//! * [`sched`]: helper threads under `SCHED_IDLE`, out of the loop's way.
pub mod config;
pub mod core;
pub mod incident;
pub mod run;
pub mod sched;
pub mod sources;
pub mod tracker;
pub mod watch;

pub use config::DaemonConfig;
pub use run::{RunSummary, run};
