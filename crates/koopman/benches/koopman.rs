//! Benchmarks: one lift + one step of the paper's deep model (L = 13, encoder [3 64 128 64 10]),
//! the same for the bilinear EDMD model, and an EDMD fit.
//!
//! `cargo bench -p koopman --bench koopman`
use criterion::{Criterion, criterion_group, criterion_main};
use koopman::edmd::{self, EdmdConfig};
use koopman::observables::EncoderInput;
use koopman::{
    Activation, InputMap, KoopmanModel, Mlp, ModelKind, Observables, Provenance, Structure,
};
use nalgebra::{DMatrix, DVector, Vector2};
use sim::State;
use std::hint::black_box;

fn mlp(widths: &[usize], seed: u64) -> Mlp {
    let mut s = seed;
    let mut next = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.4
    };
    let weights = widths
        .windows(2)
        .map(|w| DMatrix::from_fn(w[1], w[0], |_, _| next()))
        .collect();
    let biases = widths[1..]
        .iter()
        .map(|&w| DVector::from_fn(w, |_, _| next()))
        .collect();
    Mlp::new(weights, biases, Activation::Relu, "net").unwrap()
}

fn deep_model() -> KoopmanModel {
    KoopmanModel {
        kind: ModelKind::DeepKoopman,
        input_map: InputMap::Identity,
        observables: Observables::Encoder {
            net: mlp(&[3, 64, 128, 64, 10], 1),
            input: EncoderInput::FullState,
            input_mean: DVector::zeros(3),
            input_std: DVector::from_element(3, 2.0),
        },
        a: DMatrix::identity(13, 13) * 0.99,
        b: DMatrix::from_element(13, 2, 0.01),
        n: Vec::new(),
        c: DMatrix::identity(3, 13),
        decoder: Some(mlp(&[13, 128, 64, 64, 3], 2)),
        dt: 0.02,
        provenance: Provenance::new(),
    }
}

fn small_dataset(trajectories: usize) -> sim::Dataset {
    let cfg = sim::DatasetConfig {
        trajectories,
        ..Default::default()
    };
    sim::dataset::generate(&cfg, &|_| {}).unwrap()
}

fn lift_and_step(c: &mut Criterion) {
    let m = deep_model();
    let mut ws = m.workspace();
    let (mut z, mut zn) = (DVector::zeros(13), DVector::zeros(13));
    let x = State::new(1.0, -0.5, 0.3);
    let w = Vector2::new(0.8, 0.1);
    c.bench_function("deep L=13: lift + step", |b| {
        b.iter(|| {
            m.lift_into(black_box(&x), &mut ws, &mut z);
            m.step_into(&z, black_box(&w), &mut zn);
            black_box(&zn);
        })
    });
    c.bench_function("deep L=13: lift + step + decode", |b| {
        b.iter(|| {
            m.lift_into(black_box(&x), &mut ws, &mut z);
            m.step_into(&z, black_box(&w), &mut zn);
            black_box(m.decode_with(&zn, &mut ws));
        })
    });

    let data = small_dataset(200);
    let cfg = EdmdConfig {
        structure: Structure::Bilinear,
        input_map: InputMap::SpeedYawRate { wheelbase: 0.5 },
        ..Default::default()
    };
    let e = edmd::fit(&cfg, &data).unwrap();
    let mut ws = e.workspace();
    let (mut z, mut zn) = (
        DVector::zeros(e.lifted_dim()),
        DVector::zeros(e.lifted_dim()),
    );
    c.bench_function("bilinear EDMD L=7: lift + step", |b| {
        b.iter(|| {
            e.lift_into(black_box(&x), &mut ws, &mut z);
            e.step_into(&z, black_box(&w), &mut zn);
            black_box(&zn);
        })
    });
}

fn fit(c: &mut Criterion) {
    // 1,600 trajectories × 200 steps = 320,000 pairs (a tenth of the paper's training split)
    let data = small_dataset(1600);
    let mut g = c.benchmark_group("EDMD fit, 320k pairs");
    g.sample_size(10);
    for structure in Structure::ALL {
        let cfg = EdmdConfig {
            structure,
            ..Default::default()
        };
        g.bench_function(structure.name(), |b| {
            b.iter(|| edmd::fit(black_box(&cfg), &data).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, lift_and_step, fit);
criterion_main!(benches);
