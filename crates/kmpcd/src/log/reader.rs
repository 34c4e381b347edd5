//! Reading a kmpcd log back, including one cut short by a crash or damaged on disk. Records
//! are read in file order, each chunk whole or not at all ([`read_bytes`]):
//!
//! * a file cut short reads up to its last complete chunk (the one being written when the
//!   process died is lost), and [`LogContents::truncated`] says so;
//! * damaged bytes (a chunk whose CRC or compression does not check, a damaged length) are
//!   skipped to the next record that reads back: each skipped stretch is a [`LogGap`] in
//!   [`LogContents::gaps`], with the messages and the robot and log time it lost.
//!
//! A file that does not begin with MCAP's magic bytes is not a log at all: [`read`] refuses
//! it with a [`NotAnMcapLog`] error (the command line exits with status 2 for it).
use super::record::{
    LoggedState, LoggedStep, ReferenceUpdateRecord, parse_command, parse_incident, parse_reference,
    parse_state, parse_step,
};
use super::scan::{Frame, chunk_data, exact_length, frame, inner_records, le_u32, op, resync};
use super::schemas;
use crate::incident::Incident;
use anyhow::{Context, Result};
use kmpc_bus::messages::{Command, ReferencePoint};
use mcap::MAGIC;
use mcap::read::parse_record;
use mcap::records::{MessageHeader, Record};
use std::collections::BTreeMap;
use std::path::Path;

/// Where a message sits in the log: the writer's message counter (the order of writing) and
/// the log time (wall clock, ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
pub struct Stamp {
    /// MCAP message sequence: the writer numbers every message it writes.
    pub seq: u32,
    /// MCAP log time (ns since the UNIX epoch).
    pub log_ns: u64,
}

/// Everything in a log, by channel.
#[derive(Debug, Default, Clone)]
pub struct LogContents {
    /// States with their log times.
    pub states: Vec<(Stamp, LoggedState)>,
    /// Commands.
    pub commands: Vec<(Stamp, Command)>,
    /// Reference points.
    pub references: Vec<(Stamp, ReferencePoint)>,
    /// Controller steps.
    pub steps: Vec<(Stamp, LoggedStep)>,
    /// Faults and events, in order.
    pub incidents: Vec<(Stamp, Incident)>,
    /// Reference paths sent at run time and the verdicts (`/reference/update`).
    pub reference_updates: Vec<(Stamp, ReferenceUpdateRecord)>,
    /// Messages per topic (every channel, including the derived ones).
    pub messages: BTreeMap<String, u64>,
    /// Schema name of each topic.
    pub schemas: BTreeMap<String, String>,
    /// Attachments by name.
    pub attachments: BTreeMap<String, Vec<u8>>,
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// First and last message log times (ns).
    pub log_time_range: Option<(u64, u64)>,
    /// Set when the file ends early (cut short, or damaged up to its end): what happened.
    pub truncated: Option<String>,
    /// The damaged stretches skipped, in file order (reading went on after each).
    pub gaps: Vec<LogGap>,
    /// Messages that could not be parsed (topic: error), at most a few.
    pub parse_errors: Vec<String>,
    /// The last `/log/stats` message: `(records, dropped)`.
    pub last_stats: Option<(u64, u64)>,
    /// The MCAP header's `library` (kmpcd writes `kmpcd <version>`); `None` when the file is
    /// cut before its header record.
    pub library: Option<String>,
    /// The first and the last message read, in file order (on any channel).
    pub message_range: Option<(Stamp, Stamp)>,
}

/// A damaged stretch of a log, skipped: reading went on at the next record that reads back.
/// What it lost is bounded by the messages read on either side of it: the writer numbers
/// every message it writes (MCAP's `sequence`), so the numbers missing between them are the
/// messages lost.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LogGap {
    /// Byte offsets: where the damage was found, and where reading resumed.
    pub bytes: (u64, u64),
    /// What was wrong.
    pub reason: String,
    /// The last message read before it (`None`: none was).
    pub last_before: Option<Stamp>,
    /// The first message met after it (`None`: none was).
    pub first_after: Option<Stamp>,
    /// Messages lost (`None` when no message follows it).
    pub messages_lost: Option<u64>,
    /// Robot time (s, `RobotState::time`) of the last state before it and of the first
    /// state after it.
    pub robot_time: (Option<f64>, Option<f64>),
    /// In a log split into parts ([`super::session`]): where it is, in words (the part's
    /// file and the bytes, or the parts it lies between); `None`: [`LogGap::bytes`] of the
    /// file read.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub location: Option<String>,
}

impl LogGap {
    /// Whether it lost messages (or may have: none follows it).
    pub fn lost_messages(&self) -> bool {
        self.messages_lost != Some(0)
    }

    /// Where it is, in words: `bytes A to B` of the file, or [`LogGap::location`].
    pub fn place(&self) -> String {
        self.location
            .clone()
            .unwrap_or_else(|| format!("bytes {} to {}", self.bytes.0, self.bytes.1))
    }

    /// In words: where, why, and what was lost.
    pub fn describe(&self) -> String {
        let time = |t: Option<f64>| t.map_or("?".to_string(), |t| format!("{t:.3} s"));
        let lost = match self.messages_lost {
            Some(0) => "no message lost".to_string(),
            Some(n) => format!("{n} messages lost"),
            None => "the messages after it lost".to_string(),
        };
        let span = match self.robot_time {
            (None, None) => String::new(),
            (from, to) => format!(" between robot times {} and {}", time(from), time(to)),
        };
        let log_ns = match (self.last_before, self.first_after) {
            (Some(a), Some(b)) => format!(
                " over {:.3} s of log time",
                b.log_ns.saturating_sub(a.log_ns) as f64 * 1e-9
            ),
            _ => String::new(),
        };
        format!("{}: {}; {lost}{span}{log_ns}", self.place(), self.reason)
    }
}

/// The error of a file that is not an MCAP log (no MCAP magic at its start: random bytes, a
/// model file, an empty file). A real log cut short is not this error: it reads up to its last
/// complete chunk. Find it in an error's chain to tell bad input from other failures.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NotAnMcapLog {
    /// The file's length in bytes.
    pub len: usize,
    /// Its first bytes (at most 8).
    pub head: Vec<u8>,
}

impl NotAnMcapLog {
    fn of(bytes: &[u8]) -> Self {
        Self {
            len: bytes.len(),
            head: bytes[..bytes.len().min(MAGIC.len())].to_vec(),
        }
    }
}

impl std::fmt::Display for NotAnMcapLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.len == 0 {
            write!(f, "not an MCAP log: the file is empty")
        } else if self.len < MAGIC.len() && MAGIC.starts_with(&self.head) {
            write!(
                f,
                "not an MCAP log: the file is {} bytes, shorter than MCAP's {}-byte magic",
                self.len,
                MAGIC.len()
            )
        } else {
            let hex: Vec<String> = self.head.iter().map(|b| format!("{b:02x}")).collect();
            write!(
                f,
                "not an MCAP log: the file ({} bytes) begins with {} instead of MCAP's magic 89 4d 43 41 50 30 0d 0a",
                self.len,
                hex.join(" ")
            )
        }
    }
}

impl std::error::Error for NotAnMcapLog {}

/// True when `e`, or an error in its chain, is a [`NotAnMcapLog`].
pub fn is_not_an_mcap_log(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.is::<NotAnMcapLog>())
}

impl LogContents {
    /// The attachment `name` as text.
    pub fn attachment_text(&self, name: &str) -> Option<String> {
        self.attachments
            .get(name)
            .map(|b| String::from_utf8_lossy(b).into_owned())
    }

    /// Duration between the first and the last message (s).
    pub fn duration(&self) -> f64 {
        self.log_time_range
            .map(|(a, b)| (b - a) as f64 * 1e-9)
            .unwrap_or(0.0)
    }
}

/// Reads a log file.
pub fn read(path: &Path) -> Result<LogContents> {
    let bytes =
        std::fs::read(path).with_context(|| format!("cannot read the log `{}`", path.display()))?;
    read_bytes(&bytes).with_context(|| format!("cannot read the log `{}`", path.display()))
}

/// The largest record or decompressed chunk [`read_bytes`] accepts: LZ4 packs at most 255
/// bytes into one, and kmpcd's chunks are at most `logging.chunk_size` (1 GiB) and a message;
/// a damaged length field beyond it is an error, not an allocation that aborts.
fn record_length_limit(file_len: usize) -> usize {
    file_len
        .saturating_mul(256)
        .clamp(1 << 20, (1 << 30) + (64 << 20))
}

/// Reads a log from memory; bytes without MCAP's magic at the start are a [`NotAnMcapLog`]
/// error; a log cut anywhere after it reads up to its last complete chunk, and damaged bytes
/// anywhere are skipped to the next record that reads back ([`LogContents::gaps`]).
///
/// The records are walked by their framing ([`super::scan`]). A chunk is taken whole: it is
/// decompressed and its CRC checked, and every record in it parsed, before any is used, so a
/// chunk that the cut or the damage is in contributes nothing. After damage (a chunk that
/// does not read back, a record whose length runs past the end, an opcode kmpcd never
/// writes) the reader goes on at the record the damaged one's length points to when that
/// reads back, and otherwise at the next offset where one does. Channels whose definitions
/// were in a damaged chunk are taken from the summary section, when the file has one.
pub fn read_bytes(bytes: &[u8]) -> Result<LogContents> {
    Ok(walk(bytes, Accumulator::default())?.finish())
}

/// The schemas, channels and messages of a log as they are, past damage as [`read_bytes`]
/// reads it, for playing the log back (`kmpc replay --serve`).
#[derive(Debug, Clone, Default)]
pub struct RawRecords {
    /// Schemas by id: name, encoding, data.
    pub schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
    /// Channels by id.
    pub channels: BTreeMap<u16, mcap::records::Channel>,
    /// Messages in file order: channel id, log time (ns), data.
    pub messages: Vec<(u16, u64, Vec<u8>)>,
}

/// [`read_bytes`] and the log's records as they are ([`RawRecords`]).
pub fn read_bytes_with_records(bytes: &[u8]) -> Result<(LogContents, RawRecords)> {
    let acc = Accumulator {
        raw: Some(RawRecords::default()),
        ..Accumulator::default()
    };
    let mut acc = walk(bytes, acc)?;
    let raw = acc.raw.take().unwrap_or_default();
    Ok((acc.finish(), raw))
}

/// Walks the records of `bytes` into `acc` (see [`read_bytes`]).
fn walk(bytes: &[u8], mut acc: Accumulator) -> Result<Accumulator> {
    if !bytes.starts_with(MAGIC) {
        return Err(NotAnMcapLog::of(bytes).into());
    }
    let limit = record_length_limit(bytes.len());
    let mut at = MAGIC.len();
    loop {
        let (reason, declared_next) = match frame(bytes, at) {
            Frame::End => {
                acc.out.truncated = Some("the file ends without its data-end record".into());
                break;
            }
            Frame::Short => (
                format!("a record at byte {at} whose length runs past the end of the file"),
                None,
            ),
            Frame::Record { opcode, body, next } => match acc.read(opcode, body, limit) {
                Ok(true) => {
                    at = next;
                    continue;
                }
                Ok(false) => {
                    acc.summary(bytes, next, limit);
                    break;
                }
                Err(why) => (damage(at, opcode, &why), Some(next)),
            },
        };
        let reads = |opcode: u8, body: &[u8]| check(opcode, body, limit).is_ok();
        let resumed = declared_next
            .filter(|&next| match frame(bytes, next) {
                Frame::Record { opcode, body, .. } => reads(opcode, body),
                _ => false,
            })
            .or_else(|| resync(bytes, at + 1, reads));
        match resumed {
            Some(next) => {
                acc.gap(at, next, reason);
                at = next;
            }
            None if declared_next.is_none() => {
                acc.out.truncated = Some(format!(
                    "the file ends inside the record at byte {at} (cut short)"
                ));
                break;
            }
            None => {
                acc.out.truncated = Some(format!("stopped at {reason}; nothing readable after it"));
                break;
            }
        }
    }
    Ok(acc)
}

/// What is wrong with the record at `at`, in words.
fn damage(at: usize, opcode: u8, why: &str) -> String {
    match opcode {
        op::CHUNK => format!("a damaged chunk at byte {at} ({why})"),
        _ => format!("a damaged record at byte {at} (opcode {opcode:#04x}: {why})"),
    }
}

/// Whether a record reads back: its fields fit (where the MCAP crate slices without a check)
/// and it parses; a chunk decompresses to its size and CRC, and every record in it parses.
/// kmpcd writes none of the reserved opcodes (0x00, 0x10 ..= 0x7f): one is damage.
fn check(opcode: u8, body: &[u8], limit: usize) -> Result<(), String> {
    if opcode == 0 || (0x10..0x80).contains(&opcode) {
        return Err("a reserved opcode".into());
    }
    if opcode == op::CHUNK {
        let data = chunk_data(body, limit)?;
        return parse_chunk(&data).map(drop);
    }
    if !exact_length(opcode, body) {
        return Err("its length is not what its fields add up to".into());
    }
    parse(opcode, body).map(drop)
}

/// A top-level or chunk record parsed, when its fields fit.
fn parse(opcode: u8, body: &[u8]) -> Result<Record<'_>, String> {
    if !record_fits(opcode, body) {
        return Err("its fields run past its end".into());
    }
    parse_record(opcode, body).map_err(|e| e.to_string())
}

/// The records of a chunk's data, every one parsed (or the first error).
fn parse_chunk(data: &[u8]) -> Result<Vec<Record<'_>>, String> {
    inner_records(data)?
        .into_iter()
        .map(|(opcode, body)| parse(opcode, body))
        .collect()
}

/// Whether a record's length fields fit in its body where the MCAP crate slices without a
/// check: an attachment's header and data-length fields must leave room for its CRC
/// (`parse_record` panics on `body[header_len..body.len() - 4]` otherwise; found by the
/// `log_replay` fuzz target).
fn record_fits(opcode: u8, body: &[u8]) -> bool {
    if opcode != op::ATTACHMENT {
        return true;
    }
    // log_time, create_time, name (u32 length + bytes), media_type (u32 length + bytes),
    // data length (u64), then the data and a u32 CRC
    let string_end = |at: usize| -> Option<usize> {
        let len = le_u32(body, at)?;
        at.checked_add(4)?.checked_add(usize::try_from(len).ok()?)
    };
    let header_len = string_end(16)
        .and_then(string_end)
        .and_then(|at| at.checked_add(8));
    header_len.is_some_and(|h| h.checked_add(4).is_some_and(|end| end <= body.len()))
}

/// Each gap's losses, from the messages on either side of it: the message numbers missing
/// between them, and the robot times of the states next to it (`out.states` in message
/// order).
pub fn settle_gaps(out: &mut LogContents) {
    let states = &out.states;
    for gap in &mut out.gaps {
        gap.messages_lost = match (gap.last_before, gap.first_after) {
            (Some(b), Some(a)) => Some(u64::from(a.seq.wrapping_sub(b.seq).wrapping_sub(1))),
            (None, Some(a)) => Some(u64::from(a.seq.saturating_sub(1))),
            (_, None) => None,
        };
        let before = gap.last_before.and_then(|b| {
            let n = states.partition_point(|(s, _)| s.seq <= b.seq);
            n.checked_sub(1).map(|i| states[i].1.msg.time)
        });
        let after = gap.first_after.and_then(|a| {
            let n = states.partition_point(|(s, _)| s.seq < a.seq);
            states.get(n).map(|(_, s)| s.msg.time)
        });
        gap.robot_time = (before, after);
    }
}

/// The records read so far.
#[derive(Default)]
struct Accumulator {
    out: LogContents,
    topics: BTreeMap<u16, String>,
    schema_names: BTreeMap<u16, String>,
    /// Messages on channels not defined (yet): their definitions were in a damaged chunk; read
    /// once the summary's are known.
    undefined: Vec<(MessageHeader, Vec<u8>)>,
    /// The stamp of the last message met in the file (read or not).
    last: Option<Stamp>,
    /// How many of the last gaps no message has followed yet.
    open_gaps: usize,
    /// The records as they are, when asked for ([`read_bytes_with_records`]).
    raw: Option<RawRecords>,
}

impl Accumulator {
    /// Reads a top-level record; false at the data end. The message indexes between chunks
    /// are parsed (a damaged one is a gap that lost nothing) and left.
    fn read(&mut self, opcode: u8, body: &[u8], limit: usize) -> Result<bool, String> {
        match opcode {
            op::DATA_END if exact_length(opcode, body) => return Ok(false),
            op::CHUNK => {
                let data = chunk_data(body, limit)?;
                for record in parse_chunk(&data)? {
                    self.record(record);
                }
            }
            _ => {
                check(opcode, body, limit)?;
                self.record(parse(opcode, body)?);
            }
        }
        Ok(true)
    }

    /// Damage found at `at`, reading resumed at `next`.
    fn gap(&mut self, at: usize, next: usize, reason: String) {
        self.out.gaps.push(LogGap {
            bytes: (at as u64, next as u64),
            reason,
            last_before: self.last,
            first_after: None,
            messages_lost: None,
            robot_time: (None, None),
            location: None,
        });
        self.open_gaps += 1;
    }

    /// After the data end: the summary's schemas and channels, when messages on channels
    /// that the data section no longer defines are waiting for them.
    fn summary(&mut self, bytes: &[u8], mut at: usize, limit: usize) {
        if self.undefined.is_empty() {
            return;
        }
        while let Frame::Record { opcode, body, next } = frame(bytes, at) {
            if opcode == op::FOOTER || check(opcode, body, limit).is_err() {
                break;
            }
            if let (op::SCHEMA | op::CHANNEL, Ok(record)) = (opcode, parse(opcode, body)) {
                self.record(record);
            }
            at = next;
        }
    }

    /// The contents, with the messages left waiting read or counted, and each gap's losses.
    fn finish(mut self) -> LogContents {
        let mut unreadable = 0u64;
        for (header, data) in std::mem::take(&mut self.undefined) {
            match self.topics.get(&header.channel_id).cloned() {
                Some(topic) => self.message(&topic, &header, &data),
                None => unreadable += 1,
            }
        }
        let mut out = self.out;
        if unreadable > 0 {
            out.parse_errors.push(format!(
                "{unreadable} messages on channels whose definitions were lost with damaged bytes"
            ));
        }
        settle_gaps(&mut out);
        out
    }

    fn record(&mut self, record: Record) {
        if let Some(raw) = &mut self.raw {
            match &record {
                Record::Schema { header, data } => {
                    let schema = (header.name.clone(), header.encoding.clone(), data.to_vec());
                    raw.schemas.entry(header.id).or_insert(schema);
                }
                Record::Channel(c) => {
                    raw.channels.entry(c.id).or_insert_with(|| c.clone());
                }
                Record::Message { header, data } => {
                    raw.messages
                        .push((header.channel_id, header.log_time, data.to_vec()));
                }
                _ => {}
            }
        }
        let out = &mut self.out;
        match record {
            Record::Header(h) => out.library = Some(h.library),
            Record::Schema { header, .. } => {
                self.schema_names.insert(header.id, header.name.clone());
            }
            Record::Channel(c) => {
                out.schemas.insert(
                    c.topic.clone(),
                    self.schema_names
                        .get(&c.schema_id)
                        .cloned()
                        .unwrap_or_default(),
                );
                self.topics.entry(c.id).or_insert(c.topic);
            }
            Record::Attachment { header, data, .. } => {
                out.attachments.insert(header.name, data.into_owned());
            }
            Record::Metadata(m) => {
                out.metadata.insert(m.name, m.metadata);
            }
            Record::Message { header, data } => {
                let stamp = Stamp {
                    seq: header.sequence,
                    log_ns: header.log_time,
                };
                self.last = Some(stamp);
                out.message_range = Some(match out.message_range {
                    None => (stamp, stamp),
                    Some((first, _)) => (first, stamp),
                });
                let open = self.open_gaps;
                let gaps = out.gaps.len();
                for gap in &mut out.gaps[gaps - open..] {
                    gap.first_after = Some(stamp);
                }
                self.open_gaps = 0;
                match self.topics.get(&header.channel_id).cloned() {
                    Some(topic) => self.message(&topic, &header, &data),
                    None => self.undefined.push((header, data.into_owned())),
                }
            }
            _ => {}
        }
    }

    fn message(&mut self, topic: &str, header: &MessageHeader, data: &[u8]) {
        let out = &mut self.out;
        *out.messages.entry(topic.to_string()).or_default() += 1;
        let t = header.log_time;
        let stamp = Stamp {
            seq: header.sequence,
            log_ns: t,
        };
        out.log_time_range = Some(match out.log_time_range {
            None => (t, t),
            Some((a, b)) => (a.min(t), b.max(t)),
        });
        let parsed: Result<()> = (|| {
            // the Foxglove channels (protobuf in new logs, JSON in old ones) are counted, not
            // read
            let ours = [
                schemas::STATE,
                schemas::COMMAND,
                schemas::REFERENCE,
                schemas::STEP,
                schemas::FAULTS,
                schemas::EVENTS,
                schemas::LOG_STATS,
                schemas::REFERENCE_UPDATE,
            ];
            if !ours.contains(&topic) {
                return Ok(());
            }
            let v: serde_json::Value = serde_json::from_slice(data)?;
            match topic {
                schemas::STATE => out.states.push((stamp, parse_state(&v)?)),
                schemas::COMMAND => out.commands.push((stamp, parse_command(&v)?)),
                schemas::REFERENCE => out.references.push((stamp, parse_reference(&v)?)),
                schemas::STEP => out.steps.push((stamp, parse_step(&v)?)),
                schemas::FAULTS | schemas::EVENTS => {
                    out.incidents.push((stamp, parse_incident(&v)?))
                }
                schemas::REFERENCE_UPDATE => out
                    .reference_updates
                    .push((stamp, ReferenceUpdateRecord::parse(&v)?)),
                schemas::LOG_STATS => {
                    let n = |k: &str| v.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
                    out.last_stats = Some((n("records"), n("dropped")));
                }
                _ => {}
            }
            Ok(())
        })();
        if let Err(e) = parsed
            && out.parse_errors.len() < 10
        {
            out.parse_errors.push(format!("{topic}: {e:#}"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::LoggingConfig;
    use crate::incident::{Incident, IncidentKind};
    use crate::log::{LogHeader, LogRecord, LogWriter};
    use kmpc_bus::messages::{Command, RobotState};

    fn write_log(path: &Path, n: u64, period: f64) -> LogWriter {
        let config = LoggingConfig {
            chunk_period: period,
            ..LoggingConfig::default()
        };
        let header = LogHeader {
            attachments: vec![(
                "kmpcd.toml".into(),
                "application/toml".into(),
                b"[bus]\n".to_vec(),
            )],
            metadata: vec![(
                "kmpcd".into(),
                BTreeMap::from([("robot".to_string(), "r".to_string())]),
            )],
            ..LogHeader::default()
        };
        let w = LogWriter::start(path, &config, header).unwrap();
        for k in 0..n {
            let msg = RobotState {
                stamp_ns: k,
                sequence: k,
                time: k as f64,
                x: k as f64,
                ..RobotState::default()
            };
            w.log(LogRecord::State {
                log_ns: 1000 + k,
                msg,
                accepted: k % 2 == 0,
            });
            w.log(LogRecord::Command {
                log_ns: 1000 + k,
                msg: Command {
                    sequence: k,
                    state_sequence: k,
                    v: 0.1 * k as f64,
                    ..Command::default()
                },
            });
        }
        w.log(LogRecord::Incident {
            log_ns: 5000,
            incident: Incident {
                kind: IncidentKind::StaleHold,
                stamp_ns: 1,
                state_sequence: 2,
                value: 0.2,
            },
        });
        w
    }

    #[test]
    fn a_finished_log_reads_back_completely() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.mcap");
        let stats = write_log(&path, 100, 0.5).finish().unwrap();
        assert_eq!((stats.records, stats.dropped), (201, 0));
        let c = read(&path).unwrap();
        assert!(c.truncated.is_none(), "{:?}", c.truncated);
        assert_eq!(c.states.len(), 100);
        assert_eq!(c.states.iter().filter(|(_, s)| s.accepted).count(), 50);
        assert_eq!(c.commands[7].1.v, 0.1 * 7.0);
        assert_eq!(c.incidents[0].1.kind, IncidentKind::StaleHold);
        assert_eq!(c.messages["/pose"], 50, "a pose per accepted state");
        assert_eq!(c.schemas["/pose"], "foxglove.PoseInFrame");
        assert_eq!(c.messages.get("/plan"), None, "no plan was logged");
        assert_eq!(c.attachment_text("kmpcd.toml").unwrap(), "[bus]\n");
        assert_eq!(c.metadata["kmpc.log_stats"]["dropped"], "0");
        assert!(c.parse_errors.is_empty());
        // writer order is the message sequence
        assert!(c.states.windows(2).all(|w| w[0].0.seq < w[1].0.seq));
    }

    /// The states readable from the log file as it is now (while it is being written).
    fn read_states_on_disk(path: &std::path::Path) -> usize {
        std::fs::read(path)
            .ok()
            .and_then(|b| read_bytes(&b).ok())
            .map_or(0, |c| c.states.len())
    }

    #[test]
    fn the_periodic_chunk_close_makes_the_first_records_durable() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b.mcap");
        let w = write_log(&path, 50, 0.02);
        // wait until the writer (a background thread at idle priority) has closed a chunk by
        // its period and the first 50 states are on disk, then log more records: on a loaded
        // machine that can take a while, so poll instead of sleeping a fixed time
        let started = std::time::Instant::now();
        while read_states_on_disk(&path) < 50 {
            assert!(
                started.elapsed() < std::time::Duration::from_secs(30),
                "the writer closed no chunk within 30 s"
            );
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        for k in 50..60 {
            w.log(LogRecord::State {
                log_ns: 2000 + k,
                msg: RobotState {
                    sequence: k,
                    ..RobotState::default()
                },
                accepted: true,
            });
        }
        w.finish().unwrap();
        // every byte offset of a log: tests/log_cuts.rs
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(read_bytes(&bytes).unwrap().states.len(), 60);
        // the first 50 states were flushed in a chunk before the later ones
        let flushed =
            (8..bytes.len()).find(|&c| read_bytes(&bytes[..c]).unwrap().states.len() == 50);
        assert!(
            flushed.is_some(),
            "the periodic chunk close makes the first records durable"
        );
    }

    #[test]
    fn a_full_queue_drops_and_counts() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.mcap");
        let config = LoggingConfig {
            queue: 16,
            ..LoggingConfig::default()
        };
        let w = LogWriter::start(&path, &config, LogHeader::default()).unwrap();
        for k in 0..20_000 {
            w.log(LogRecord::Command {
                log_ns: k,
                msg: Command::default(),
            });
        }
        let dropped = w.dropped();
        let stats = w.finish().unwrap();
        assert_eq!(stats.records + stats.dropped, 20_000);
        assert_eq!(stats.dropped, dropped);
        let c = read(&path).unwrap();
        assert_eq!(c.commands.len() as u64, stats.records);
        assert_eq!(c.metadata["kmpc.log_stats"]["dropped"], dropped.to_string());
    }

    #[test]
    fn an_unwritable_log_is_an_error_at_start() {
        let e = LogWriter::start(
            Path::new("/proc/no/such/dir/x.mcap"),
            &LoggingConfig::default(),
            LogHeader::default(),
        );
        assert!(format!("{:#}", e.err().unwrap()).contains("/proc/no/such"));
    }
}
