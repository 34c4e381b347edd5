//! Opening a log: the MCAP file created at its path with what is known at the start
//! ([`open`]), the channels its messages go to ([`Channels`]), and a file given up after a
//! failed write ([`abandon`]).
use super::encode::Encoder;
use super::identity::{BUILD_METADATA, BuildIdentity};
use super::record::LogRecord;
use super::ros2::Ros2Log;
use super::rotate::keep_previous;
use super::schemas::{CHANNELS, ROS2_CHANNELS};
use crate::config::{LogCompression, LoggingConfig};
use anyhow::{Context, Result};
use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Compression, WriteOptions, Writer};
use serde_json::Value;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Wall clock in ns since the UNIX epoch.
pub fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// The open log file.
pub type LogFile = Writer<BufWriter<File>>;

/// What goes into the log besides the messages.
#[derive(Debug, Clone, Default)]
pub struct LogHeader {
    /// Attachments: name, media type, bytes (the configuration, the model file).
    pub attachments: Vec<(String, String, Vec<u8>)>,
    /// Metadata records: name and key-value pairs.
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// The reference path `[X, Y]`, written once at the start (`/reference/path`); none when
    /// empty.
    pub reference_path: Vec<[f64; 2]>,
    /// The most points of a plan (the largest horizon + 1); 0 takes the largest allowed.
    pub plan_points: usize,
    /// The ROS 2 channels' settings (`[logging] ros2_schemas`); none: no ROS 2 channels.
    pub ros2: Option<Ros2Log>,
}

/// The channel ids of an open log, the writer's message counter and the encoder.
pub struct Channels {
    ids: BTreeMap<&'static str, u16>,
    sequence: u32,
    encoder: Encoder,
}

impl Channels {
    /// Writes what `encode` emits.
    pub fn write(
        &mut self,
        w: &mut LogFile,
        encode: impl FnOnce(&mut Encoder, &mut super::encode::Emit) -> Result<()>,
    ) -> Result<()> {
        let (ids, sequence) = (&self.ids, &mut self.sequence);
        let mut emit = |topic: &'static str, log_time: u64, publish_time: u64, data: &[u8]| {
            *sequence = sequence.wrapping_add(1);
            w.write_to_known_channel(
                &MessageHeader {
                    channel_id: ids[topic],
                    sequence: *sequence,
                    log_time,
                    publish_time,
                },
                data,
            )?;
            Ok(())
        };
        encode(&mut self.encoder, &mut emit)
    }

    /// Writes a record's messages.
    pub fn record(&mut self, w: &mut LogFile, r: &LogRecord) -> Result<()> {
        self.write(w, |e, emit| e.record(r, emit))
    }

    /// Writes a JSON message on `topic`.
    pub fn json(
        &mut self,
        w: &mut LogFile,
        topic: &'static str,
        log_time: u64,
        v: &Value,
    ) -> Result<()> {
        self.write(w, |e, emit| e.json(topic, log_time, log_time, v, emit))
    }
}

/// An opened log ([`open`]).
pub struct Opened {
    /// The MCAP writer.
    pub w: LogFile,
    /// Its channels.
    pub channels: Channels,
    /// Where a file that was at the path was kept.
    pub kept: Option<PathBuf>,
    /// The file once more, for its length (the writer owns the other handle).
    pub file: File,
}

impl Channels {
    /// The writer's message counter: the number of the last message written.
    pub fn sequence(&self) -> u32 {
        self.sequence
    }
}

/// Creates the log at `path` (a file there is kept, [`keep_previous`]) and writes what is
/// known at the start: the header, the attachments, the build identity and the header's
/// metadata, the schemas and channels (the ROS 2 ones after the others, when the header
/// has their settings), the reference path; flushed, so that the file is
/// readable from the start. Messages are numbered from `sequence + 1` (a later part of a
/// split log goes on from the previous part's counter).
pub fn open(
    path: &Path,
    config: &LoggingConfig,
    header: &LogHeader,
    sequence: u32,
) -> Result<Opened> {
    let kept = keep_previous(path)?;
    let file = File::create(path)
        .with_context(|| format!("cannot create the log `{}`", path.display()))?;
    let probe = file
        .try_clone()
        .with_context(|| format!("cannot open the log `{}` twice", path.display()))?;
    let compression = match config.compression {
        LogCompression::Lz4 => Some(Compression::Lz4),
        LogCompression::None => None,
    };
    let mut w = WriteOptions::new()
        .compression(compression)
        .chunk_size(Some(config.chunk_size))
        .profile("")
        .library(concat!("kmpcd ", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))?;
    let now = wall_ns();
    for (name, media_type, data) in &header.attachments {
        w.attach(&Attachment {
            log_time: now,
            create_time: now,
            name: name.clone(),
            media_type: media_type.clone(),
            data: Cow::Borrowed(data),
        })?;
    }
    w.write_metadata(&Metadata {
        name: BUILD_METADATA.into(),
        metadata: BuildIdentity::current().to_metadata(),
    })?;
    for (name, metadata) in &header.metadata {
        w.write_metadata(&Metadata {
            name: name.clone(),
            metadata: metadata.clone(),
        })?;
    }
    let mut ids = BTreeMap::new();
    let mut schema_ids: BTreeMap<&str, u16> = BTreeMap::new();
    let ros2 = if header.ros2.is_some() {
        &ROS2_CHANNELS[..]
    } else {
        &[]
    };
    for spec in CHANNELS.iter().chain(ros2) {
        let schema_id = match schema_ids.get(spec.schema_name) {
            Some(id) => *id,
            None => {
                let (encoding, data) = spec.schema();
                let id = w.add_schema(spec.schema_name, encoding, &data)?;
                schema_ids.insert(spec.schema_name, id);
                id
            }
        };
        let meta = BTreeMap::from([("description".to_string(), spec.description.to_string())]);
        ids.insert(
            spec.topic,
            w.add_channel(schema_id, spec.topic, spec.message_encoding(), &meta)?,
        );
    }
    let mut channels = Channels {
        ids,
        sequence,
        encoder: Encoder::with_ros2(header.ros2.clone()),
    };
    if !header.reference_path.is_empty() {
        channels.write(&mut w, |e, emit| {
            e.reference_path(now, &header.reference_path, emit)
        })?;
    }
    // the file is readable (header, attachments, metadata, schemas) from the start
    w.flush()?;
    Ok(Opened {
        w,
        channels,
        kept,
        file: probe,
    })
}

/// Ends a writer after a failed write without writing anything more: the mcap writer is in
/// its failed state (its `finish` on drop writes nothing) and the file buffer is discarded,
/// not flushed, so the file keeps what was written up to the failure.
pub fn abandon(w: LogFile) {
    let (_file, _unwritten) = w.into_inner().into_parts();
}
