//! Models for the controller's tests and benchmarks: the analytic bilinear model of the nominal
//! robot (now in [`koopman::analytic`], re-exported here) and random models.
pub use koopman::analytic::kinematic_bilinear;
#[cfg(test)]
use koopman::{Feature, InputMap, KoopmanModel, ModelKind, Observables, Provenance};
#[cfg(test)]
use nalgebra::DMatrix;

/// Deterministic pseudo-random numbers for tests (SplitMix64).
#[cfg(test)]
pub(crate) struct TestRng(u64);

#[cfg(test)]
impl TestRng {
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed.wrapping_add(0x9E37_79B9_7F4A_7C15))
    }

    /// Uniform in `[−1, 1)`.
    pub(crate) fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// A random model of lifted dimension `l ≥ 3` (identity and heading harmonics as the lift,
/// `A` near the identity), bilinear or linear, for property-style tests.
#[cfg(test)]
pub(crate) fn random_model(l: usize, bilinear: bool, seed: u64) -> KoopmanModel {
    let mut rng = TestRng::new(seed);
    let mut features: Vec<Feature> = (0..3).map(|index| Feature::State { index }).collect();
    for i in 3..l {
        let harmonic = ((i - 3) / 2 + 1) as u32;
        features.push(if i % 2 == 1 {
            Feature::CosHeading { harmonic }
        } else {
            Feature::SinHeading { harmonic }
        });
    }
    let a = DMatrix::from_fn(l, l, |i, j| {
        (if i == j { 0.98 } else { 0.0 }) + 0.05 * rng.next()
    });
    let b = DMatrix::from_fn(l, 2, |_, _| 0.1 * rng.next());
    let n = if bilinear {
        (0..2)
            .map(|_| DMatrix::from_fn(l, l, |_, _| 0.02 * rng.next()))
            .collect()
    } else {
        Vec::new()
    };
    let c = DMatrix::from_fn(3, l, |i, j| {
        (if i == j { 1.0 } else { 0.0 }) + if j >= 3 { 0.1 * rng.next() } else { 0.0 }
    });
    KoopmanModel {
        kind: ModelKind::Edmd,
        input_map: InputMap::Identity,
        observables: Observables::Dictionary(features),
        a,
        b,
        n,
        c,
        decoder: None,
        dt: 0.05,
        provenance: Provenance::new(),
    }
}
