//! Reading a log split into parts ([`super::split`]) as one: [`read_session`] given the first
//! part finds the later ones beside it (`<stem>.part-<n>.<ext>` with the same session in
//! their [`LogPart`] record), reads each ([`super::reader::read`]) and joins them in order.
//! The writer numbers its messages on from part to part, so the joined log is the log an
//! unsplit run writes, but for the messages each part repeats at its start (the reference
//! path, counted on its channel). What is missing is a [`LogGap`] between the parts around
//! it, with the messages it lost: a part not found, a part cut short, and a last part that
//! names a next one that is not there. Given a later part, it reads that part alone and says
//! so ([`SessionLog::later_part`]).
use super::reader::{LogContents, LogGap, read, settle_gaps};
use super::split::{LogPart, NEXT_METADATA, PART_METADATA, file_name, part_number, part_path};
use anyhow::Result;
use std::path::{Path, PathBuf};

/// A log read whole, across its parts.
#[derive(Debug, Clone, Default)]
pub struct SessionLog {
    /// The parts joined (the file alone when it was not split).
    pub contents: LogContents,
    /// The files read, in order.
    pub files: Vec<PathBuf>,
    /// The file's own part record (`None`: not split).
    pub part: Option<LogPart>,
    /// What to tell the reader: a later part read alone, files beside it left out.
    pub notes: Vec<String>,
}

impl SessionLog {
    /// The part's record when the file read is a later part of a split session (read alone:
    /// what the session did before it is not there, so it cannot be verified).
    pub fn later_part(&self) -> Option<&LogPart> {
        self.part.as_ref().filter(|p| p.part > 1)
    }
}

/// Reads the log at `path` and, when it is the first part of a split session, its later
/// parts (module docs).
pub fn read_session(path: &Path) -> Result<SessionLog> {
    let contents = read(path)?;
    let part = LogPart::of(&contents.metadata);
    let mut session = SessionLog {
        contents,
        files: vec![path.to_path_buf()],
        part: part.clone(),
        notes: Vec::new(),
    };
    let Some(part) = part else {
        return Ok(session);
    };
    if part.part > 1 {
        session.notes.push(format!(
            "`{}` is part {} of a split log whose first part is `{}`: read alone, without \
             what came before it",
            file_name(path),
            part.part,
            part.first
        ));
        return Ok(session);
    }
    let mut parts = Vec::new();
    for (n, file) in later_parts(path) {
        match read(&file) {
            Ok(c)
                if LogPart::of(&c.metadata)
                    .is_some_and(|p| p.session == part.session && p.part == n) =>
            {
                parts.push((n, file, c))
            }
            Ok(_) => session.notes.push(format!(
                "`{}` is not a part of this session's log: left out",
                file.display()
            )),
            Err(e) => session
                .notes
                .push(format!("`{}` left out: {e:#}", file.display())),
        }
    }
    let mut expected = 2;
    for (n, file, c) in parts {
        let missing: Vec<String> = (expected..n)
            .map(|k| format!("part {k} (`{}`) is missing", file_name(&part_path(path, k))))
            .collect();
        append(&mut session, c, &file, missing);
        expected = n + 1;
    }
    if let Some(next) = LogPart::next_of(&session.contents.metadata) {
        let last = session
            .files
            .last()
            .map(|f| file_name(f))
            .unwrap_or_default();
        session.contents.gaps.push(LogGap {
            bytes: (0, 0),
            reason: format!("the log goes on in `{next}`, which is missing"),
            last_before: session.contents.message_range.map(|r| r.1),
            first_after: None,
            messages_lost: None,
            robot_time: (None, None),
            location: Some(format!("after `{last}`")),
        });
    }
    settle_gaps(&mut session.contents);
    Ok(session)
}

/// The later parts' files beside the first part `first`, by number.
fn later_parts(first: &Path) -> Vec<(u32, PathBuf)> {
    let dir = match first.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = file_name(first);
    let mut parts: Vec<(u32, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let n = part_number(&name, &e.file_name().to_string_lossy())?;
            Some((n, part_path(first, n)))
        })
        .collect();
    parts.sort();
    parts
}

/// Joins the next part `c` (read from `file`) to the session: its messages after the
/// others; a gap where messages are missing between the two (`missing`: the parts not
/// found between them), and its own gaps, named by its file.
fn append(session: &mut SessionLog, mut c: LogContents, file: &Path, missing: Vec<String>) {
    let out = &mut session.contents;
    let (before, after) = (out.message_range.map(|r| r.1), c.message_range.map(|r| r.0));
    let previous = session
        .files
        .last()
        .map(|f| file_name(f))
        .unwrap_or_default();
    let name = file_name(file);
    // the previous part's gaps that no message followed are followed by this part's first
    for gap in out.gaps.iter_mut().filter(|g| g.first_after.is_none()) {
        gap.first_after = after;
    }
    let mut reasons = missing;
    if let Some(t) = out.truncated.take() {
        reasons.push(format!("`{previous}` ends early ({t})"));
    }
    let skipped = match (before, after) {
        (Some(b), Some(a)) => a.seq.wrapping_sub(b.seq) != 1,
        _ => false,
    };
    if !reasons.is_empty() || skipped {
        if reasons.is_empty() {
            reasons.push("messages are missing between the parts".into());
        }
        out.gaps.push(LogGap {
            bytes: (0, 0),
            reason: reasons.join("; "),
            last_before: before,
            first_after: after,
            messages_lost: None,
            robot_time: (None, None),
            location: Some(format!("between `{previous}` and `{name}`")),
        });
    }
    for mut gap in c.gaps.drain(..) {
        gap.location = Some(format!("`{name}` {}", gap.place()));
        out.gaps.push(gap);
    }
    join(out, c, &name);
    session.files.push(file.to_path_buf());
}

/// Puts the messages of a later part `c` (the file `name`) after those of `out`; its
/// counters and metadata replace the earlier ones' (but the first part's part record, and
/// the next part named, which is only the last part's).
fn join(out: &mut LogContents, c: LogContents, name: &str) {
    out.states.extend(c.states);
    out.commands.extend(c.commands);
    out.references.extend(c.references);
    out.steps.extend(c.steps);
    out.incidents.extend(c.incidents);
    out.reference_updates.extend(c.reference_updates);
    for (topic, n) in c.messages {
        *out.messages.entry(topic).or_default() += n;
    }
    for (topic, schema) in c.schemas {
        out.schemas.entry(topic).or_insert(schema);
    }
    for (k, v) in c.attachments {
        out.attachments.entry(k).or_insert(v);
    }
    // the next part named is the last part's (none: the log ends there)
    out.metadata.remove(NEXT_METADATA);
    for (k, v) in c.metadata {
        if k != PART_METADATA {
            out.metadata.insert(k, v);
        }
    }
    out.log_time_range = match (out.log_time_range, c.log_time_range) {
        (Some((a, b)), Some((c, d))) => Some((a.min(c), b.max(d))),
        (a, b) => a.or(b),
    };
    out.truncated = c.truncated;
    out.parse_errors
        .extend(c.parse_errors.into_iter().map(|e| format!("`{name}`: {e}")));
    out.last_stats = c.last_stats.or(out.last_stats);
    out.message_range = match (out.message_range, c.message_range) {
        (Some((a, _)), Some((_, d))) => Some((a, d)),
        (a, b) => a.or(b),
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::LoggingConfig;
    use crate::log::{LogHeader, LogRecord, LogWriter};
    use kmpc_bus::messages::RobotState;
    use std::collections::BTreeMap;

    /// A log of 50 states 0.1 s of robot time apart, split every second: the number of
    /// parts.
    fn split_log(path: &Path) -> u32 {
        let config = LoggingConfig {
            split_after: Some(1.0),
            background: false,
            ..LoggingConfig::default()
        };
        let header = LogHeader {
            attachments: vec![("kmpcd.toml".into(), "application/toml".into(), b"x".into())],
            metadata: vec![(
                "kmpcd".into(),
                BTreeMap::from([("robot".to_string(), "r".to_string())]),
            )],
            reference_path: vec![[0.0, 0.0], [1.0, 0.0]],
            ..LogHeader::default()
        };
        let w = LogWriter::start(path, &config, header).unwrap();
        for k in 0..50u64 {
            w.log(LogRecord::State {
                log_ns: 1000 + k,
                msg: RobotState {
                    sequence: k,
                    time: k as f64 * 0.1,
                    ..RobotState::default()
                },
                accepted: true,
            });
        }
        w.finish().unwrap().parts
    }

    fn sequences(c: &LogContents) -> Vec<u64> {
        c.states.iter().map(|(_, s)| s.msg.sequence).collect()
    }

    #[test]
    fn a_split_log_reads_back_whole_from_its_first_part() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let parts = split_log(&path);
        // 1 s of robot time each; the wall clock (1 s too) can only end a part earlier
        assert!(parts >= 5, "{parts} parts");
        for n in 1..=parts {
            let file = part_path(&path, n);
            let bytes = std::fs::read(&file).unwrap();
            assert!(mcap::Summary::read(&bytes).unwrap().is_some(), "part {n}");
            let c = read(&file).unwrap();
            assert!(c.truncated.is_none() && c.gaps.is_empty(), "part {n}");
            assert!(c.states.len() <= 10, "part {n}: {}", c.states.len());
            let p = LogPart::of(&c.metadata).unwrap();
            assert_eq!((p.part, p.first.as_str()), (n, "run.mcap"));
            assert_eq!(c.attachment_text("kmpcd.toml").as_deref(), Some("x"));
            assert_eq!(c.metadata["kmpcd"]["robot"], "r");
            assert_eq!(c.messages["/reference/path"], 1);
            let next = LogPart::next_of(&c.metadata);
            assert_eq!(next.is_some(), n < parts, "part {n}");
        }
        assert!(!part_path(&path, parts + 1).exists());
        let s = read_session(&path).unwrap();
        assert_eq!(s.files.len() as u32, parts);
        assert!(s.notes.is_empty(), "{:?}", s.notes);
        assert!(s.contents.gaps.is_empty(), "{:?}", s.contents.gaps);
        assert_eq!(sequences(&s.contents), (0..50).collect::<Vec<_>>());
        assert!(
            s.contents
                .states
                .windows(2)
                .all(|w| w[0].0.seq < w[1].0.seq)
        );
        assert_eq!(s.contents.metadata["kmpc.log_stats"]["records"], "50");
        assert_eq!(s.later_part(), None);
        // a later part alone is read alone, and says so
        let later = read_session(&part_path(&path, 2)).unwrap();
        assert_eq!(later.later_part().map(|p| p.part), Some(2));
        assert!(later.notes[0].contains("part 2 of a split log whose first part is `run.mcap`"));
        assert_eq!(later.files.len(), 1);
    }

    #[test]
    fn a_missing_part_is_a_gap_that_lost_its_messages() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let parts = split_log(&path);
        let whole = read_session(&path).unwrap().contents;
        let second = read(&part_path(&path, 2)).unwrap();
        std::fs::remove_file(part_path(&path, 2)).unwrap();
        let s = read_session(&path).unwrap();
        assert_eq!(s.files.len() as u32, parts - 1);
        assert_eq!(s.contents.gaps.len(), 1, "{:?}", s.contents.gaps);
        let gap = &s.contents.gaps[0];
        assert!(gap.lost_messages());
        assert_eq!(
            gap.place(),
            "between `run.mcap` and `run.part-3.mcap`",
            "{gap:?}"
        );
        assert!(gap.reason.contains("part 2 (`run.part-2.mcap`) is missing"));
        let lost = whole.message_range.unwrap().1.seq - s.contents.message_range.unwrap().1.seq;
        assert_eq!(lost, 0, "the last message is there");
        let second_messages: u64 = second.messages.values().sum();
        assert_eq!(gap.messages_lost, Some(second_messages));
        assert_eq!(
            s.contents.states.len() + second.states.len(),
            whole.states.len()
        );
        // the last part gone: the log ends in a gap that lost what came after it
        std::fs::remove_file(part_path(&path, parts)).unwrap();
        let s = read_session(&path).unwrap();
        let last = s.contents.gaps.last().unwrap();
        assert_eq!(last.messages_lost, None);
        assert!(
            last.reason.contains(&format!(
                "goes on in `run.part-{parts}.mcap`, which is missing"
            )),
            "{last:?}"
        );
        // a file of another session beside it is left out
        std::fs::copy(part_path(&path, 3), dir.path().join("other.mcap")).unwrap();
        std::fs::rename(dir.path().join("other.mcap"), part_path(&path, 2)).unwrap();
        split_log(&dir.path().join("b.mcap"));
        std::fs::copy(
            part_path(&dir.path().join("b.mcap"), 2),
            part_path(&path, parts),
        )
        .unwrap();
        let s = read_session(&path).unwrap();
        assert!(
            s.notes
                .iter()
                .any(|n| n.contains("is not a part of this session's log")),
            "{:?}",
            s.notes
        );
    }
}
