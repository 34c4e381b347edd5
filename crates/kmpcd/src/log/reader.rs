//! Reading a kmpcd log back, including one cut short by a crash: records are read in file
//! order up to the first one that is incomplete or damaged (a chunk being written when the
//! process died), and the reader says so in [`LogContents::truncated`]. A file that does not
//! begin with MCAP's magic bytes is not a log at all: [`read`] refuses it with a
//! [`NotAnMcapLog`] error (the command line exits with status 2 for it).
use super::record::{
    LoggedState, LoggedStep, parse_command, parse_incident, parse_reference, parse_state,
    parse_step,
};
use super::schemas;
use crate::incident::Incident;
use anyhow::{Context, Result};
use kmpc_bus::messages::{Command, ReferencePoint};
use mcap::MAGIC;
use mcap::read::parse_record;
use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::collections::BTreeMap;
use std::path::Path;

/// Where a message sits in the log: the writer's message counter (the order of writing) and
/// the log time (wall clock, ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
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
    /// Set when the file ended early or a record could not be read: what happened.
    pub truncated: Option<String>,
    /// Messages that could not be parsed (topic: error), at most a few.
    pub parse_errors: Vec<String>,
    /// The last `/log/stats` message: `(records, dropped)`.
    pub last_stats: Option<(u64, u64)>,
    /// The MCAP header's `library` (kmpcd writes `kmpcd <version>`); `None` when the file is
    /// cut before its header record.
    pub library: Option<String>,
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
/// error, a log cut anywhere after it reads up to its last complete chunk.
///
/// Chunks are taken whole: their CRC is checked before any of their records is read, so a
/// chunk that the cut (or damage) is in contributes nothing (the MCAP crate's flattening
/// reader would hand out its first records before the check).
pub fn read_bytes(bytes: &[u8]) -> Result<LogContents> {
    if !bytes.starts_with(MAGIC) {
        return Err(NotAnMcapLog::of(bytes).into());
    }
    let mut acc = Accumulator::default();
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(record_length_limit(bytes.len())),
    );
    // an uncompressed chunk whose records overrun it makes the MCAP crate's reader underflow
    // (a panic with overflow checks, garbage without): read up to that chunk only
    let damaged = damaged_chunk(bytes);
    let mut rest = &bytes[..damaged.unwrap_or(bytes.len())];
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            Ok(LinearReadEvent::Record { data, opcode }) if !record_fits(opcode, data) => {
                acc.out.truncated = Some(format!(
                    "stopped at a damaged record (opcode {opcode:#04x}: its fields run past its end)"
                ));
                break;
            }
            Ok(LinearReadEvent::Record { data, opcode }) => match parse_record(opcode, data) {
                Ok(record) => acc.record(record),
                Err(e) => {
                    acc.out.truncated = Some(format!("stopped at a damaged record ({e})"));
                    break;
                }
            },
            Err(e) => {
                acc.out.truncated =
                    Some(format!("stopped at a damaged or incomplete record ({e})"));
                break;
            }
        }
    }
    let mut out = acc.out;
    if let Some(at) = damaged
        && out.truncated.is_none()
    {
        out.truncated = Some(format!(
            "stopped at a damaged chunk at byte {at} (a record in it runs past its end)"
        ));
    }
    if out.truncated.is_none() && !acc.saw_end {
        out.truncated = Some("the file ends without its data-end record".into());
    }
    Ok(out)
}

/// The offset of the first chunk whose fields, or (uncompressed) records, run past its
/// declared length, walking the file's top-level records after the magic. A file cut inside
/// a chunk is checked as far as it goes (the MCAP crate reads an uncompressed chunk's records
/// before the chunk is complete); the walk ends at the end of the bytes or at a record longer
/// than the address space (which the reader refuses itself).
fn damaged_chunk(bytes: &[u8]) -> Option<usize> {
    const CHUNK: u8 = 0x06;
    let mut at = MAGIC.len();
    loop {
        let opcode = *bytes.get(at)?;
        let len = usize::try_from(le_u64(bytes, at + 1)?).ok()?;
        let start = at + 9;
        let end = start.checked_add(len)?;
        if opcode == CHUNK && !chunk_fits(&bytes[start.min(bytes.len())..end.min(bytes.len())], len)
        {
            return Some(at);
        }
        if end >= bytes.len() {
            return None;
        }
        at = end;
    }
}

/// The little-endian integer of `N` bytes at `at`, when they are there.
fn le_uint<const N: usize>(b: &[u8], at: usize) -> Option<u64> {
    let bytes: [u8; N] = b.get(at..at.checked_add(N)?)?.try_into().ok()?;
    let mut wide = [0u8; 8];
    wide[..N].copy_from_slice(&bytes);
    Some(u64::from_le_bytes(wide))
}

/// Whether a record's length fields fit in its body where the MCAP crate slices without a
/// check: an attachment's header and data-length fields must leave room for its CRC
/// (`parse_record` panics on `body[header_len..body.len() - 4]` otherwise; found by the
/// `log_replay` fuzz target).
fn record_fits(opcode: u8, body: &[u8]) -> bool {
    const ATTACHMENT: u8 = 0x09;
    if opcode != ATTACHMENT {
        return true;
    }
    // log_time, create_time, name (u32 length + bytes), media_type (u32 length + bytes),
    // data length (u64), then the data and a u32 CRC
    let string_end = |at: usize| -> Option<usize> {
        let len = u32::from_le_bytes(body.get(at..at.checked_add(4)?)?.try_into().ok()?);
        at.checked_add(4)?.checked_add(len as usize)
    };
    let header_len = string_end(16)
        .and_then(string_end)
        .and_then(|at| at.checked_add(8));
    header_len.is_some_and(|h| h.checked_add(4).is_some_and(|end| end <= body.len()))
}

fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    le_uint::<8>(b, at)
}

/// Whether a chunk record of declared length `len` (of which `body` is what the file holds)
/// keeps its fields and its uncompressed records inside `len`; bytes missing at the end of a
/// cut file are not damage.
fn chunk_fits(body: &[u8], len: usize) -> bool {
    // start and end time, uncompressed size and CRC: 28 bytes, then the compression's name
    let Some(name_len) = le_uint::<4>(body, 28) else {
        return true;
    };
    let Some(name_end) = usize::try_from(name_len)
        .ok()
        .and_then(|n| n.checked_add(32))
    else {
        return false;
    };
    if name_end.saturating_add(8) > len {
        return false;
    }
    let (Some(compression), Some(records_len)) = (body.get(32..name_end), le_u64(body, name_end))
    else {
        return true;
    };
    let records_start = name_end + 8;
    let Some(records_len) = usize::try_from(records_len)
        .ok()
        .filter(|r| r.checked_add(records_start).is_some_and(|e| e <= len))
    else {
        return false;
    };
    if !compression.is_empty() {
        return true;
    }
    let mut r = 0usize;
    while r < records_len {
        if r + 9 > records_len {
            return false;
        }
        let Some(inner) = le_u64(body, records_start + r + 1) else {
            return true;
        };
        match usize::try_from(inner)
            .ok()
            .and_then(|i| (r + 9).checked_add(i))
        {
            Some(next) if next <= records_len => r = next,
            _ => return false,
        }
    }
    true
}

/// The records read so far.
#[derive(Default)]
struct Accumulator {
    out: LogContents,
    topics: BTreeMap<u16, String>,
    schema_names: BTreeMap<u16, String>,
    saw_end: bool,
}

impl Accumulator {
    fn record(&mut self, record: Record) {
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
                self.topics.insert(c.id, c.topic);
            }
            Record::Attachment { header, data, .. } => {
                out.attachments.insert(header.name, data.into_owned());
            }
            Record::Metadata(m) => {
                out.metadata.insert(m.name, m.metadata);
            }
            Record::Message { header, data } => {
                let Some(topic) = self.topics.get(&header.channel_id) else {
                    return;
                };
                *out.messages.entry(topic.clone()).or_default() += 1;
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
                    // the Foxglove channels (protobuf in new logs, JSON in old ones) are
                    // counted, not read
                    let ours = [
                        schemas::STATE,
                        schemas::COMMAND,
                        schemas::REFERENCE,
                        schemas::STEP,
                        schemas::FAULTS,
                        schemas::EVENTS,
                        schemas::LOG_STATS,
                    ];
                    if !ours.contains(&topic.as_str()) {
                        return Ok(());
                    }
                    let v: serde_json::Value = serde_json::from_slice(&data)?;
                    match topic.as_str() {
                        schemas::STATE => out.states.push((stamp, parse_state(&v)?)),
                        schemas::COMMAND => out.commands.push((stamp, parse_command(&v)?)),
                        schemas::REFERENCE => out.references.push((stamp, parse_reference(&v)?)),
                        schemas::STEP => out.steps.push((stamp, parse_step(&v)?)),
                        schemas::FAULTS | schemas::EVENTS => {
                            out.incidents.push((stamp, parse_incident(&v)?))
                        }
                        schemas::LOG_STATS => {
                            let n =
                                |k: &str| v.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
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
            Record::DataEnd(_) => self.saw_end = true,
            _ => {}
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
