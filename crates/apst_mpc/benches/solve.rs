//! One periodic-MPC step (build the condensed problem and solve it with Clarabel) at N = 25 on
//! a model of the paper's dimensions (L = 13, m = 2: 50 decision variables):
//! `cargo bench -p apst_mpc`. The steps replay the states of a closed-loop run of the 20 s
//! circle (true plant, from the origin), so the instances are the ones the controller meets.
use apst_mpc::analytic::kinematic_bilinear;
use apst_mpc::{Controller, ControllerConfig, RunConfig, run_closed_loop};
use criterion::{Criterion, criterion_group, criterion_main};
use sim::{BicycleParams, InputLimits, Plant, PlantConfig, ReferenceConfig, State};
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
    let plant = Plant::new(PlantConfig::default(), config.ts).unwrap();
    let mut controller = Controller::new(config.clone(), model).unwrap();
    let run = run_closed_loop(&plant, &reference, &mut controller, &RunConfig::default()).unwrap();
    let states: Vec<State> = run.records.iter().map(|r| State::from(r.state)).collect();
    let windows: Vec<Vec<_>> = (0..states.len())
        .map(|k| (0..=config.horizon).map(|i| reference.at(k + i)).collect())
        .collect();
    let mut k = 0;
    controller.reset();
    c.bench_function("mpc_step_n25_l13", |b| {
        b.iter(|| {
            if k == states.len() {
                k = 0;
                controller.reset();
            }
            let r = controller
                .step(k, black_box(&states[k]), &windows[k])
                .unwrap();
            k += 1;
            black_box(r)
        })
    });
}

criterion_group!(benches, bench_solve);
criterion_main!(benches);
