//! The daemon's resident memory along a soak: the samples, their least-squares slope, and the
//! same samples cut at the log's splits, where the log writer's memory starts over.
use serde::Serialize;

/// The daemon's resident memory at one time of the soak.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RssSample {
    /// Seconds since the plant started.
    pub t_s: f64,
    /// `VmRSS` (kB).
    pub kb: u64,
}

/// The least-squares slope of `samples` at or after `from_s` (kB/hour); `None` with fewer
/// than two of them or all at one time.
pub fn rss_slope(samples: &[RssSample], from_s: f64) -> Option<f64> {
    let used: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.t_s >= from_s)
        .map(|s| (s.t_s, s.kb as f64))
        .collect();
    if used.len() < 2 {
        return None;
    }
    let n = used.len() as f64;
    let (mt, mk) = used
        .iter()
        .fold((0.0, 0.0), |(a, b), (t, k)| (a + t / n, b + k / n));
    let (stk, stt) = used.iter().fold((0.0, 0.0), |(a, b), (t, k)| {
        (a + (t - mt) * (k - mk), b + (t - mt) * (t - mt))
    });
    (stt > 0.0).then(|| 3600.0 * stk / stt)
}

/// The daemon's memory over one part of a split log: the samples in `[start_s, end_s)`.
///
/// Within a part the log writer holds the part's chunk index (mcap's, about 0.2 kB a chunk),
/// which it frees when the part is finished; so the RSS of a healthy daemon is a sawtooth with
/// a period of `split_after`, and a leak shows as peaks that keep rising from part to part,
/// which a slope fitted across the teeth can hide or invent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RssPart {
    /// The part's first second (since the plant started).
    pub start_s: f64,
    /// Its end: the next split, or the end of the run.
    pub end_s: f64,
    /// The samples in it.
    pub samples: usize,
    /// Its first sample (kB).
    pub first_kb: u64,
    /// Its smallest sample (kB).
    pub min_kb: u64,
    /// Its largest sample (kB).
    pub max_kb: u64,
    /// Its last sample (kB).
    pub last_kb: u64,
    /// True when the run lasted the whole part (the last one is usually cut short).
    pub complete: bool,
}

/// `samples` cut into windows of `split_after` seconds from the plant's start (the daemon
/// splits its log on robot time, which starts with the plant), up to `duration`; a sample at
/// or after `duration` (the reading when the plant has finished) belongs to the last window.
/// Windows without a sample are left out; nothing without a positive `split_after`.
pub fn rss_parts(samples: &[RssSample], split_after: f64, duration: f64) -> Vec<RssPart> {
    if !(split_after.is_finite() && split_after > 0.0 && duration > 0.0) {
        return Vec::new();
    }
    let last = ((duration / split_after).ceil() as usize).max(1) - 1;
    let mut parts: Vec<RssPart> = Vec::new();
    for s in samples {
        let k = ((s.t_s / split_after).floor().max(0.0) as usize).min(last);
        let start_s = k as f64 * split_after;
        match parts.last_mut().filter(|p| p.start_s == start_s) {
            Some(p) => {
                p.samples += 1;
                p.min_kb = p.min_kb.min(s.kb);
                p.max_kb = p.max_kb.max(s.kb);
                p.last_kb = s.kb;
            }
            None => parts.push(RssPart {
                start_s,
                end_s: ((k + 1) as f64 * split_after).min(duration),
                samples: 1,
                first_kb: s.kb,
                min_kb: s.kb,
                max_kb: s.kb,
                last_kb: s.kb,
                complete: (k + 1) as f64 * split_after <= duration,
            }),
        }
    }
    parts
}

#[cfg(test)]
pub(super) fn samples(points: &[(f64, u64)]) -> Vec<RssSample> {
    points
        .iter()
        .map(|&(t_s, kb)| RssSample { t_s, kb })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rss_slope_is_the_least_squares_line_after_the_warm_up() {
        // 1 kB every 10 s after t = 10 s = 360 kB/hour; the jump before the warm-up is ignored
        let s = samples(&[(0.0, 9000), (10.0, 10_000), (20.0, 10_001), (30.0, 10_002)]);
        let slope = rss_slope(&s, 10.0).unwrap();
        assert!((slope - 360.0).abs() < 1e-9, "{slope}");
        // noise around a flat line: the fit, not the end points
        let s = samples(&[(10.0, 100), (20.0, 104), (30.0, 96), (40.0, 100)]);
        let slope = rss_slope(&s, 0.0).unwrap();
        assert!((slope - 3600.0 * -0.08).abs() < 1e-9, "{slope}");
    }

    #[test]
    fn no_rss_slope_without_two_samples_after_the_warm_up() {
        assert_eq!(rss_slope(&[], 0.0), None);
        assert_eq!(rss_slope(&samples(&[(0.0, 1), (5.0, 2)]), 5.0), None);
        assert_eq!(rss_slope(&samples(&[(5.0, 1), (5.0, 2)]), 0.0), None);
    }

    #[test]
    fn the_parts_cut_the_samples_at_each_split_and_keep_the_final_reading_in_the_last() {
        // a sawtooth of 100 s teeth over a 250-s run, and the reading after the plant finished
        let s = samples(&[
            (0.0, 50),
            (50.0, 60),
            (99.9, 70),
            (100.0, 52),
            (150.0, 61),
            (200.0, 53),
            (240.0, 58),
            (251.0, 57),
        ]);
        let parts = rss_parts(&s, 100.0, 250.0);
        let brief: Vec<_> = parts
            .iter()
            .map(|p| {
                (
                    p.start_s, p.end_s, p.samples, p.first_kb, p.min_kb, p.max_kb, p.last_kb,
                    p.complete,
                )
            })
            .collect();
        assert_eq!(
            brief,
            [
                (0.0, 100.0, 3, 50, 50, 70, 70, true),
                (100.0, 200.0, 2, 52, 52, 61, 61, true),
                (200.0, 250.0, 3, 53, 53, 58, 57, false),
            ]
        );
    }

    #[test]
    fn no_parts_without_a_split_or_samples() {
        let s = samples(&[(0.0, 1), (10.0, 2)]);
        assert!(rss_parts(&s, 0.0, 20.0).is_empty());
        assert!(rss_parts(&s, f64::NAN, 20.0).is_empty());
        assert!(rss_parts(&[], 10.0, 20.0).is_empty());
        // a run shorter than one part: one incomplete part
        let parts = rss_parts(&s, 100.0, 20.0);
        assert_eq!(parts.len(), 1);
        assert!(!parts[0].complete);
        assert_eq!((parts[0].end_s, parts[0].max_kb), (20.0, 2));
    }
}
