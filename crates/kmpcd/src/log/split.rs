//! A long log split into parts (`[logging] split_after`, `split_size`): when the open part
//! has held `split_after` seconds (of robot time, the states' `time`, or of wall-clock time,
//! whichever comes first) or its file has reached `split_size` bytes, the writer thread
//! finishes it (summary and all: a complete MCAP) and goes on in the next. The MCAP writer
//! keeps an index entry for every chunk until its file is finished, so a file that is never
//! finished grows in memory without bound; a part bounds that to one part's chunks.
//!
//! Part 1 is the configured path; part `n` ≥ 2 is `<stem>.part-<n>.<ext>` beside it
//! ([`part_path`]; a file kept by [`super::rotate`] is `<stem>.<n>.<ext>`, without `part-`).
//! Every part is a log of its own, with the header, attachments, metadata, schemas and
//! channels of the first, and the metadata record [`PART_METADATA`] ([`LogPart`]): the
//! session, the part's number, the first part's and the previous part's file names. A part
//! finished for a split also records the next part's name ([`NEXT_METADATA`]). The writer's
//! message counter goes on from part to part, so a missing part is a run of missing message
//! numbers, as a damaged chunk is.
use super::rotate::stem_and_extension;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Name of the metadata record that says which part of which session a log is.
pub const PART_METADATA: &str = "kmpc.log_part";
/// Name of the metadata record, in a part finished for a split, that names the next part.
pub const NEXT_METADATA: &str = "kmpc.log_next";

/// When a part ends (`[logging] split_after`, `split_size`); neither set: never.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SplitRule {
    /// Seconds of robot time or of wall-clock time in a part.
    pub after: Option<f64>,
    /// Bytes of a part's file.
    pub size: Option<u64>,
}

/// Why a part ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SplitReason {
    /// `split_after` seconds of robot time.
    RobotTime,
    /// `split_after` seconds of wall-clock time.
    WallTime,
    /// `split_size` bytes.
    Size,
}

impl SplitRule {
    /// Whether it ever splits.
    pub fn active(&self) -> bool {
        self.after.is_some() || self.size.is_some()
    }

    /// Whether a state at robot time `t` (s) starts a new part: the part already holds
    /// `split_after` seconds of robot time by [`PartClock::span_with`] (less a rounding
    /// error, as for chunks: states every `split_after / n` split every `n` states).
    pub fn due_at_state(&self, clock: &PartClock, t: f64) -> bool {
        self.after
            .is_some_and(|after| clock.span_with(t) >= after * (1.0 - 1e-9))
    }

    /// Whether the part ends after a chunk closed, `wall` seconds after the part began and
    /// with its file `bytes` long.
    pub fn due_at_chunk(&self, wall: f64, bytes: u64) -> Option<SplitReason> {
        if self.size.is_some_and(|size| bytes >= size) {
            Some(SplitReason::Size)
        } else if self.after.is_some_and(|after| wall >= after) {
            Some(SplitReason::WallTime)
        } else {
            None
        }
    }
}

/// The robot time a part spans: the sum of the forward steps between its states' times,
/// from its first state. A step back (a new plant session's clock starting again) or a time
/// that is not finite adds nothing, so a restarted clock neither ends a part early nor keeps
/// it open.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PartClock {
    span: f64,
    last: Option<f64>,
}

impl PartClock {
    /// The span once a state at `t` is in the part.
    pub fn span_with(&self, t: f64) -> f64 {
        match self.last {
            Some(last) if t.is_finite() && t > last => self.span + (t - last),
            _ => self.span,
        }
    }

    /// Adds a state at `t`.
    pub fn add(&mut self, t: f64) {
        if !t.is_finite() {
            return;
        }
        self.span = self.span_with(t);
        self.last = Some(t);
    }

    /// A new part: nothing in it yet.
    pub fn restart(&mut self) {
        *self = Self::default();
    }
}

/// The file of part `n` (from 1) of the log configured at `first`: `first` itself for part
/// 1, `<stem>.part-<n>.<ext>` (`<name>.part-<n>` without an extension) after it.
pub fn part_path(first: &Path, n: u32) -> PathBuf {
    if n <= 1 {
        return first.to_path_buf();
    }
    let (stem, ext) = stem_and_extension(first);
    first.with_file_name(format!("{stem}.part-{n}{ext}"))
}

/// The part number `n` ≥ 2 when `name` is the file name of part `n` of the log whose
/// first part is named `first` ([`part_path`]).
pub fn part_number(first: &str, name: &str) -> Option<u32> {
    let (stem, ext) = stem_and_extension(Path::new(first));
    if stem.is_empty() {
        return None;
    }
    let n = name
        .strip_prefix(&format!("{stem}.part-"))?
        .strip_suffix(ext.as_str())?;
    if n.starts_with('0') || !n.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    n.parse().ok().filter(|&n| n >= 2)
}

/// Which part of which session a log is ([`PART_METADATA`]).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct LogPart {
    /// The session: the same in all of its parts, different from any other session's.
    pub session: String,
    /// The part's number, from 1.
    pub part: u32,
    /// The first part's file name.
    pub first: String,
    /// The previous part's file name (none in part 1).
    pub previous: Option<String>,
}

/// A file name as text (empty for a path without one).
pub fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

impl LogPart {
    /// Part `part` of `session`, whose first part is at `first`.
    pub fn new(session: &str, first: &Path, part: u32) -> Self {
        Self {
            session: session.to_string(),
            part,
            first: file_name(first),
            previous: (part > 1).then(|| file_name(&part_path(first, part - 1))),
        }
    }

    /// A session id of this process now: the wall clock (ns) and the process id.
    pub fn new_session() -> String {
        format!("{:x}-{:x}", super::file::wall_ns(), std::process::id())
    }

    /// As the key-value pairs of the [`PART_METADATA`] record.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::from([
            ("session".to_string(), self.session.clone()),
            ("part".to_string(), self.part.to_string()),
            ("first".to_string(), self.first.clone()),
        ]);
        if let Some(p) = &self.previous {
            m.insert("previous".to_string(), p.clone());
        }
        m
    }

    /// From a log's metadata; `None` for a log that was not split (no [`PART_METADATA`]
    /// record, or one without a session or a number).
    pub fn of(metadata: &BTreeMap<String, BTreeMap<String, String>>) -> Option<Self> {
        let m = metadata.get(PART_METADATA)?;
        Some(Self {
            session: m.get("session")?.clone(),
            part: m.get("part")?.parse().ok()?,
            first: m.get("first").cloned().unwrap_or_default(),
            previous: m.get("previous").cloned(),
        })
    }

    /// The next part's file name, when this part was finished for a split
    /// ([`NEXT_METADATA`]).
    pub fn next_of(metadata: &BTreeMap<String, BTreeMap<String, String>>) -> Option<String> {
        metadata.get(NEXT_METADATA)?.get("next").cloned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_part_ends_at_split_after_of_robot_time_counting_only_forward_steps() {
        let rule = SplitRule {
            after: Some(1.0),
            size: None,
        };
        let mut clock = PartClock::default();
        // states every 0.1 s: the 11th (t = 1.0) starts the next part
        let mut due = None;
        for k in 0..20 {
            let t = k as f64 * 0.1;
            if rule.due_at_state(&clock, t) {
                due = Some(k);
                break;
            }
            clock.add(t);
        }
        assert_eq!(due, Some(10));
        // a clock that starts again, or a NaN, adds nothing
        let mut clock = PartClock::default();
        for t in [5.0, 5.5, 0.0, f64::NAN, 0.4] {
            clock.add(t);
        }
        assert!((clock.span_with(0.4) - 0.9).abs() < 1e-12);
        assert!(!rule.due_at_state(&clock, 0.45));
        assert!(rule.due_at_state(&clock, 0.5));
        clock.restart();
        assert_eq!(clock.span_with(100.0), 0.0, "a new part's first state");
        assert!(!SplitRule::default().due_at_state(&clock, 1e9));
        assert!(!SplitRule::default().active());
    }

    #[test]
    fn a_part_ends_after_a_chunk_by_size_or_wall_time() {
        let rule = SplitRule {
            after: Some(60.0),
            size: Some(1000),
        };
        assert!(rule.active());
        assert_eq!(rule.due_at_chunk(1.0, 999), None);
        assert_eq!(rule.due_at_chunk(1.0, 1000), Some(SplitReason::Size));
        assert_eq!(rule.due_at_chunk(60.0, 10), Some(SplitReason::WallTime));
        let size_only = SplitRule {
            after: None,
            size: Some(1000),
        };
        assert_eq!(size_only.due_at_chunk(1e9, 10), None);
    }

    #[test]
    fn part_names_do_not_collide_with_kept_logs_and_read_back() {
        let first = Path::new("/logs/run.mcap");
        assert_eq!(part_path(first, 1), first);
        assert_eq!(part_path(first, 2), Path::new("/logs/run.part-2.mcap"));
        assert_eq!(part_path(Path::new("log"), 12), Path::new("log.part-12"));
        assert_eq!(part_number("run.mcap", "run.part-2.mcap"), Some(2));
        assert_eq!(part_number("run.mcap", "run.part-31.mcap"), Some(31));
        for other in [
            "run.1.mcap",
            "run.part-1.mcap",
            "run.part-02.mcap",
            "run.part-2.1.mcap",
            "run.part-x.mcap",
            "run.part-2.bag",
            "other.part-2.mcap",
        ] {
            assert_eq!(part_number("run.mcap", other), None, "{other}");
        }
        assert_eq!(part_number("log", "log.part-3"), Some(3));
    }

    #[test]
    fn the_part_record_round_trips() {
        let p = LogPart::new("s1", Path::new("/l/run.mcap"), 3);
        assert_eq!(p.previous.as_deref(), Some("run.part-2.mcap"));
        assert_eq!(p.first, "run.mcap");
        let metadata = BTreeMap::from([(PART_METADATA.to_string(), p.to_metadata())]);
        assert_eq!(LogPart::of(&metadata), Some(p));
        let first = LogPart::new("s1", Path::new("/l/run.mcap"), 1);
        assert_eq!(first.previous, None);
        assert_eq!(LogPart::of(&BTreeMap::new()), None);
        assert_ne!(LogPart::new_session(), "");
    }
}
