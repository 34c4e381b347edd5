//! # kmpcd — the controller as a daemon on the iceoryx2 bus (docs/bus.md)
//!
//! The layer between the pure stages (`sim`, `koopman`, `eso`, `apst_mpc`) and the bus
//! ([`kmpc_bus`]): it knows the bus and files, never the command line. Its modules, in the
//! order of their dependencies (each uses only modules listed before it; nothing uses `run`):
//!
//! * [`config`]: `kmpcd.toml`, one file for the whole run;
//! * [`incident`]: the faults and events the daemon reports;
//! * [`sched`]: scheduling of the loop (`[realtime]`) and of the helper threads (`SCHED_IDLE`);
//! * [`core`]: validation, the control step, the watchdog and plant loss, without the bus;
//! * [`tracker`]: the controller with its reference (also used by `kmpc replay --verify`);
//! * [`log`]: the MCAP log, written on its own thread and read back (`kmpc replay`);
//! * `live`: the Foxglove WebSocket view of a run (`[live]`) and of a log (`kmpc replay
//!   --serve`), with the cargo feature `live` (on by default);
//! * [`sources`]: states are taken from the plant's publisher only;
//! * [`watch`]: the plant's liveness and foreign nodes on the bus, checked off the loop's
//!   thread;
//! * [`run`]: the event loop on the bus, with the MCAP log and the live view.
#![warn(missing_docs)]

pub mod config;
pub mod core;
pub mod incident;
#[cfg(feature = "live")]
pub mod live;
pub mod log;
pub mod run;
pub mod sched;
pub mod sources;
pub mod tracker;
pub mod watch;

pub use config::DaemonConfig;
pub use run::{RunSummary, run};
