//! The MCAP log of a daemon run: our own types as JSON messages with JSON Schemas, Foxglove's
//! well-known types (the poses, the plan, the reference path) as the Foxglove SDK's protobuf
//! messages ([`viz`]); optionally the odometry, commands and plans once more as ROS 2
//! messages ([`ros2`]); the configuration and the model as attachments; written on its own
//! thread ([`writer`], fed through the queues of [`queue`]) into a file opened by [`file`]
//! at a path checked and rotated by [`rotate`], with who wrote it ([`identity`]), in parts
//! on a long run ([`split`]); read back, also after a crash or damage on disk ([`reader`],
//! walking the framing with [`scan`]), across its parts ([`session`]).
pub mod encode;
pub mod file;
pub mod identity;
pub mod plan;
pub mod queue;
pub mod reader;
pub mod record;
pub mod ros2;
pub mod rotate;
pub mod scan;
pub mod schemas;
pub mod session;
pub mod split;
pub mod viz;
pub mod writer;

pub use file::LogHeader;
pub use identity::{BUILD_METADATA, BuildIdentity};
pub use reader::{LogContents, LogGap, NotAnMcapLog, is_not_an_mcap_log, read};
pub use record::{LogRecord, PlanRecord};
pub use session::{SessionLog, read_session};
pub use writer::{LogStats, LogWriter};

/// Attachment name of the configuration file.
pub const CONFIG_ATTACHMENT: &str = "kmpcd.toml";
/// Attachment name of the model file.
pub const MODEL_ATTACHMENT: &str = "model.safetensors";
