//! Latency percentiles of a bus round trip, shared by `bench-bus`, `plant` and `soak`.
use serde::Serialize;

/// Latency percentiles (µs).
#[derive(Debug, Clone, Copy, Default, Serialize, serde::Deserialize)]
pub struct Latency {
    /// Samples.
    pub n: usize,
    /// Median (µs).
    pub p50_us: f64,
    /// 99th percentile (µs).
    pub p99_us: f64,
    /// Largest (µs).
    pub max_us: f64,
}

/// Percentiles of `v` (µs); all zero when it is empty.
pub fn latency(mut v: Vec<f64>) -> Latency {
    if v.is_empty() {
        return Latency::default();
    }
    v.sort_by(f64::total_cmp);
    let q = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    Latency {
        n: v.len(),
        p50_us: q(0.5),
        p99_us: q(0.99),
        max_us: *v.last().unwrap(),
    }
}
