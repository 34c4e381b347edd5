//! Speed of the observer and compensator at the paper's dimensions (3 outputs, 2 inputs).
//!
//! `cargo bench -p eso --bench update`
use criterion::{Criterion, criterion_group, criterion_main};
use eso::{Compensator, Eso, EsoConfig, Feedback};
use nalgebra::{DMatrix, DVector, Vector3};
use std::hint::black_box;

fn observer(c: &mut Criterion) {
    let mut eso = Eso::new(&EsoConfig::bandwidth(0.8)).unwrap();
    eso.reset(&Vector3::new(1.0, 2.0, 0.3));
    let mut k = 0.0f64;
    c.bench_function("eso_update_linear", |b| {
        b.iter(|| {
            k += 1e-3;
            let y = Vector3::new(1.0 + k.sin(), 2.0, 0.3 + 0.1 * k.cos());
            let yn = y + Vector3::new(0.02, 0.0, 0.001);
            black_box(eso.update(black_box(&y), black_box(&yn)))
        })
    });
    let config = EsoConfig {
        feedback: Feedback::Fal {
            alpha: 0.5,
            delta: 0.01,
        },
        ..EsoConfig::bandwidth(0.8)
    };
    let mut fal = Eso::new(&config).unwrap();
    fal.reset(&Vector3::new(1.0, 2.0, 0.3));
    c.bench_function("eso_update_fal", |b| {
        b.iter(|| {
            k += 1e-3;
            let y = Vector3::new(1.0 + k.sin(), 2.0, 0.3 + 0.1 * k.cos());
            let yn = y + Vector3::new(0.02, 0.0, 0.001);
            black_box(fal.update(black_box(&y), black_box(&yn)))
        })
    });
}

fn compensator(c: &mut Criterion) {
    let cb = DMatrix::from_row_slice(3, 2, &[0.0195, 0.0, 0.0044, 0.0, 0.0, 0.041]);
    let mut comp = Compensator::new(&cb, 1e-6).unwrap();
    let mut theta = 0.0f64;
    let mut cb_k = cb.clone();
    c.bench_function("compensator_update_3x2", |b| {
        b.iter(|| {
            theta += 1e-3;
            cb_k[(0, 0)] = 0.02 * theta.cos();
            cb_k[(1, 0)] = 0.02 * theta.sin();
            comp.update(black_box(&cb_k)).unwrap();
        })
    });
    let mut out = DVector::zeros(2);
    let d = Vector3::new(1e-3, -2e-3, 5e-4);
    c.bench_function("compensation_into_3x2", |b| {
        b.iter(|| comp.compensation_into(black_box(&d), &mut out).unwrap())
    });
    let eso = Eso::new(&EsoConfig::bandwidth(0.8)).unwrap();
    c.bench_function("certificate_6x6", |b| {
        b.iter(|| black_box(eso.certificate(1e-3).unwrap()))
    });
}

criterion_group!(benches, observer, compensator);
criterion_main!(benches);
