//! One pass over the data accumulating the second moments EDMD needs (eq. 7's `G Gᵀ` and
//! `V Gᵀ`, eq. 8's `X Hᵀ` and `H Hᵀ`), as one Gram matrix of the stacked sample
//!
//! ```text
//! s = [ z ; w ; (w₁ z ; w₂ z) ; z⁺ ; x ]      z = φ(x_k), z⁺ = φ(x_{k+1}), w = g(u_k)
//! ```
//!
//! over every consecutive pair `(k, k+1)` *within* a trajectory (never across two). For the
//! instrumental-variable estimator the sample also carries the instruments
//! `ζ = [z₋ ; w ; (w₁ z₋ ; w₂ z₋)]`, `z₋ = φ(x_{k−1})`: the regressors with the pose of the step
//! before, whose measurement noise is independent of the noise in `x_k` and `x_{k+1}` (then the
//! first pair of each trajectory, which has no step before, is left out). Samples are
//! packed as columns of a block and added with one matrix product per block. The trajectories are
//! cut into a fixed number of contiguous parts whose sums are added in order, so the result has
//! the same bits for any number of threads.
use crate::{InputMap, Observables};
use nalgebra::{DMatrix, DMatrixView};
use sim::Dataset;

/// Number of parts the trajectories are cut into (independent of the thread count).
const PARTS: usize = 16;
/// Samples per block (columns of one matrix product).
const BLOCK: usize = 2048;

/// Where each piece of the stacked sample `s` lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Lifted dimension `L`.
    pub l: usize,
    /// Whether the `w ⊗ z` block is present.
    pub bilinear: bool,
    /// Whether the instruments `ζ` follow `x` (instrumental variables).
    pub instrument: bool,
}

impl Layout {
    /// Offset of `w` (2 entries).
    pub fn w(&self) -> usize {
        self.l
    }
    /// Offset of `wᵢ z` (`L` entries), bilinear only.
    pub fn wz(&self, i: usize) -> usize {
        self.l + 2 + i * self.l
    }
    /// Offset of `z⁺`.
    pub fn next(&self) -> usize {
        self.l + 2 + if self.bilinear { 2 * self.l } else { 0 }
    }
    /// Offset of the physical state `x`.
    pub fn x(&self) -> usize {
        self.next() + self.l
    }
    /// Offset of the instruments `ζ` (laid out as `[z; w; w ⊗ z]`, so the instrument of the
    /// regressor at `r < next()` is at `instrument() + r`).
    pub fn instrument(&self) -> usize {
        self.x() + 3
    }
    /// Length of `s`.
    #[allow(clippy::len_without_is_empty)] // never empty: it always holds w and x
    pub fn len(&self) -> usize {
        self.instrument() + if self.instrument { self.next() } else { 0 }
    }
}

/// `(1/M) Σ s sᵀ` and the sample count `M`.
#[derive(Debug, Clone)]
pub struct Moments {
    /// The layout of `s`.
    pub layout: Layout,
    /// The mean outer product (`len × len`).
    pub gram: DMatrix<f64>,
    /// Number of pairs `M`.
    pub samples: usize,
}

/// Accumulates the moments of `data` lifted by `observables` (model input `input_map`), with
/// the instruments when `instrument`.
pub fn accumulate(
    data: &Dataset,
    observables: &Observables,
    input_map: &InputMap,
    bilinear: bool,
    instrument: bool,
    threads: usize,
) -> Moments {
    let layout = Layout {
        l: observables.dim(),
        bilinear,
        instrument,
    };
    let q = layout.len();
    let parts = PARTS.min(data.n.max(1));
    let per = data.n.div_ceil(parts).max(1);
    let ranges: Vec<(usize, usize)> = (0..parts)
        .map(|p| (p * per, ((p + 1) * per).min(data.n)))
        .collect();
    let mut sums: Vec<DMatrix<f64>> = vec![DMatrix::zeros(0, 0); parts];
    let threads = threads.clamp(1, parts);
    std::thread::scope(|scope| {
        let chunks = sums.chunks_mut(parts.div_ceil(threads));
        let mut first = 0;
        for chunk in chunks {
            let start = first;
            first += chunk.len();
            let ranges = &ranges;
            scope.spawn(move || {
                for (j, out) in chunk.iter_mut().enumerate() {
                    let (a, b) = ranges[start + j];
                    *out = part_gram(data, observables, input_map, layout, a, b);
                }
            });
        }
    });
    let mut gram = DMatrix::zeros(q, q);
    for s in &sums {
        gram += s;
    }
    let samples = data.n * (data.steps - usize::from(instrument).min(data.steps));
    if samples > 0 {
        gram /= samples as f64;
    }
    Moments {
        layout,
        gram,
        samples,
    }
}

/// `Σ s sᵀ` over the trajectories `a..b`.
fn part_gram(
    data: &Dataset,
    observables: &Observables,
    input_map: &InputMap,
    layout: Layout,
    a: usize,
    b: usize,
) -> DMatrix<f64> {
    let (l, q, steps) = (layout.l, layout.len(), data.steps);
    let mut gram = DMatrix::zeros(q, q);
    let mut block = vec![0.0; q * BLOCK];
    let mut used = 0;
    let mut ws = observables.workspace();
    let mut lifted = vec![0.0; l * (steps + 1)];
    let flush = |gram: &mut DMatrix<f64>, block: &[f64], used: usize| {
        if used == 0 {
            return;
        }
        let s = DMatrixView::from_slice(&block[..q * used], q, used);
        // the transpose as a strided view of the same memory: no copy
        let st = DMatrixView::from_slice_with_strides(&block[..q * used], used, q, q, 1);
        gram.gemm(1.0, &s, &st, 1.0);
    };
    for i in a..b {
        for k in 0..=steps {
            let x = data.state(i, k);
            observables.lift_into(&x, &mut ws, &mut lifted[k * l..(k + 1) * l]);
        }
        for k in usize::from(layout.instrument)..steps {
            let col = &mut block[used * q..(used + 1) * q];
            let w = input_map.to_model(&data.input(i, k));
            fill_regressors(layout, &lifted[k * l..(k + 1) * l], &w, col);
            if layout.instrument {
                let o = layout.instrument();
                let z_before = &lifted[(k - 1) * l..k * l];
                fill_regressors(layout, z_before, &w, &mut col[o..o + layout.next()]);
            }
            let o = layout.next();
            col[o..o + l].copy_from_slice(&lifted[(k + 1) * l..(k + 2) * l]);
            let o = layout.x();
            col[o..o + 3].copy_from_slice(data.state(i, k).as_slice());
            used += 1;
            if used == BLOCK {
                flush(&mut gram, &block, used);
                used = 0;
            }
        }
    }
    flush(&mut gram, &block, used);
    gram
}

/// `[z; w; (w₁ z; w₂ z)]` into the first `layout.next()` entries of `col`.
fn fill_regressors(layout: Layout, z: &[f64], w: &nalgebra::Vector2<f64>, col: &mut [f64]) {
    let l = layout.l;
    col[..l].copy_from_slice(z);
    col[layout.w()] = w[0];
    col[layout.w() + 1] = w[1];
    if layout.bilinear {
        for j in 0..2 {
            let o = layout.wz(j);
            for (c, zv) in col[o..o + l].iter_mut().zip(z) {
                *c = w[j] * zv;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edmd::tests::random_dataset;

    #[test]
    fn matches_a_direct_sum_and_ignores_pairs_across_trajectories() {
        let data = random_dataset(5, 7, 3);
        let obs =
            Observables::Dictionary(crate::edmd::DictionaryConfig::default().features().unwrap());
        let map = InputMap::SpeedYawRate { wheelbase: 0.5 };
        let m = accumulate(&data, &obs, &map, true, false, 2);
        let q = m.layout.len();
        let mut direct = DMatrix::zeros(q, q);
        for i in 0..data.n {
            for k in 0..data.steps {
                let z = obs_lift(&obs, &data.state(i, k));
                let zn = obs_lift(&obs, &data.state(i, k + 1));
                let w = map.to_model(&data.input(i, k));
                let mut s = z.clone();
                s.extend([w[0], w[1]]);
                s.extend(z.iter().map(|v| v * w[0]));
                s.extend(z.iter().map(|v| v * w[1]));
                s.extend(zn);
                s.extend(data.state(i, k).iter());
                let s = nalgebra::DVector::from_vec(s);
                direct += &s * s.transpose();
            }
        }
        direct /= (data.n * data.steps) as f64;
        assert_eq!(m.samples, 35);
        assert!((m.gram - direct).abs().max() < 1e-12);
    }

    #[test]
    fn the_instruments_are_the_regressors_of_the_step_before() {
        let data = random_dataset(4, 6, 5);
        let obs =
            Observables::Dictionary(crate::edmd::DictionaryConfig::default().features().unwrap());
        let map = InputMap::SpeedYawRate { wheelbase: 0.5 };
        let m = accumulate(&data, &obs, &map, true, true, 2);
        let lay = m.layout;
        assert_eq!(m.samples, 4 * 5);
        let regressors = |z: &[f64], w: &nalgebra::Vector2<f64>| {
            let mut s = z.to_vec();
            s.extend([w[0], w[1]]);
            s.extend(z.iter().map(|v| v * w[0]));
            s.extend(z.iter().map(|v| v * w[1]));
            s
        };
        let p = lay.next();
        let (mut cross, mut ss) = (DMatrix::zeros(p, p), DMatrix::zeros(p, p));
        for i in 0..data.n {
            for k in 1..data.steps {
                let w = map.to_model(&data.input(i, k));
                let s =
                    nalgebra::DVector::from_vec(regressors(&obs_lift(&obs, &data.state(i, k)), &w));
                let zeta = nalgebra::DVector::from_vec(regressors(
                    &obs_lift(&obs, &data.state(i, k - 1)),
                    &w,
                ));
                cross += &s * zeta.transpose();
                ss += &s * s.transpose();
            }
        }
        cross /= m.samples as f64;
        ss /= m.samples as f64;
        let got = m.gram.view((0, lay.instrument()), (p, p));
        assert!((got - &cross).abs().max() < 1e-12);
        assert!((m.gram.view((0, 0), (p, p)) - &ss).abs().max() < 1e-12);
        assert_eq!(lay.len(), lay.instrument() + p);
    }

    fn obs_lift(obs: &Observables, x: &sim::State) -> Vec<f64> {
        let mut ws = obs.workspace();
        let mut out = vec![0.0; obs.dim()];
        obs.lift_into(x, &mut ws, &mut out);
        out
    }

    #[test]
    fn same_bits_for_any_thread_count() {
        let data = random_dataset(40, 60, 9);
        let obs =
            Observables::Dictionary(crate::edmd::DictionaryConfig::default().features().unwrap());
        let g1 = accumulate(&data, &obs, &InputMap::Identity, true, true, 1).gram;
        for t in [2, 3, 7, 64] {
            let g = accumulate(&data, &obs, &InputMap::Identity, true, true, t).gram;
            assert!(
                g.iter()
                    .zip(g1.iter())
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "threads {t}"
            );
        }
    }
}
