//! One periodic-MPC step (build the condensed problem and solve it with Clarabel) at N = 25 on
//! a model of the paper's dimensions (L = 13, m = 2): `cargo bench -p apst_mpc`.
use apst_mpc::analytic::kinematic_bilinear;
use apst_mpc::{Controller, ControllerConfig};
use criterion::{Criterion, criterion_group, criterion_main};
use sim::{BicycleParams, InputLimits, ReferenceConfig, State};
use std::hint::black_box;

fn bench_solve(c: &mut Criterion) {
    let config = ControllerConfig::mpc();
    let model = kinematic_bilinear(5, config.ts, &BicycleParams::nominal());
    let reference = ReferenceConfig::by_name("circle")
        .unwrap()
        .build()
        .unwrap()
        .sample(
            config.ts,
            30.0,
            &BicycleParams::nominal(),
            &InputLimits::default(),
        )
        .unwrap();
    let mut controller = Controller::new(config, model).unwrap();
    let window: Vec<_> = (0..26).map(|i| reference.at(100 + i)).collect();
    let x = reference.at(100).state + State::new(0.05, -0.08, 0.1);
    let mut k = 0;
    c.bench_function("mpc_step_n25_l13", |b| {
        b.iter(|| {
            k += 1;
            black_box(controller.step(k, black_box(&x), &window).unwrap())
        })
    });
}

criterion_group!(benches, bench_solve);
criterion_main!(benches);
