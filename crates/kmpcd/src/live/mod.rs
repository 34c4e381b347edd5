//! Watching a run live in Foxglove: a Foxglove WebSocket server (protocol
//! `foxglove.websocket.v1`, the Foxglove SDK's) that publishes the channels of the log.
//!
//! * [`server`]: the server, read-only, on a runtime of its own under `SCHED_IDLE`;
//! * [`view`]: the daemon's live view (`[live]` in kmpcd.toml), fed by the control loop
//!   through bounded queues that drop and count, never wait;
//! * [`playback`]: `kmpc replay --serve`, a log played into the server at its own pace.
pub mod playback;
pub mod server;
pub mod view;
