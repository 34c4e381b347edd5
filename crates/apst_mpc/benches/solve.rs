//! `cargo bench -p apst_mpc`, on a model of the paper's dimensions (L = 13, m = 2):
//!
//! * `mpc_step_n25_l13`: one periodic-MPC step (build the condensed problem and solve it with
//!   Clarabel) at N = 25 (50 decision variables). The steps replay the states of a closed-loop
//!   run of the 20 s circle (true plant, from the origin), so the instances are the ones the
//!   controller meets.
//! * `prediction_along_plan_n25_l13`: the condensed prediction alone (the bilinear model's
//!   expansion along a plan: `Ā_i`, `B_i`, `M`, the free response) at N = 25.
//! * `prediction_relifted_n25_l13`: the same with the relifted prediction (the default: the
//!   lift and its Jacobian at every stage, 3 × 3 products).
//! * `apst_step_without_solve_l13`: one APST-MPC step between triggers (the plan's input, the
//!   feedback law, the observer's update), timed alone while the controller runs the closed
//!   loop of the 20 s circle on the true plant (the steps that solve run but are not timed).
use apst_mpc::analytic::kinematic_bilinear;
use apst_mpc::prediction::Prediction;
use apst_mpc::{
    BilinearPrediction, Controller, ControllerConfig, RunConfig, TriggerReason, run_closed_loop,
};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector2;
use sim::{BicycleParams, Plant, PlantConfig, ReferenceConfig, State};
use std::hint::black_box;

fn bench_solve(c: &mut Criterion) {
    let config = ControllerConfig::mpc();
    let model = kinematic_bilinear(5, config.ts, &BicycleParams::nominal());
    let reference = ReferenceConfig::nominal_trajectory("circle", config.ts, 30.0).unwrap();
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

fn bench_prediction(c: &mut Criterion) {
    let model = kinematic_bilinear(5, 0.05, &BicycleParams::nominal());
    let n = 25;
    let mut prediction = Prediction::new(&model, n);
    let z0 = model.lift(&State::new(0.3, -0.2, 2.5));
    let nominal: Vec<_> = (0..n)
        .map(|i| Vector2::new(1.0, 0.8 * (0.3 * i as f64).sin()))
        .collect();
    c.bench_function("prediction_along_plan_n25_l13", |b| {
        b.iter(|| {
            prediction.update(
                &model,
                black_box(&z0),
                n,
                &nominal,
                BilinearPrediction::AlongPlan,
                None,
            );
            black_box(prediction.free(n)[0])
        })
    });
    let x0 = State::new(0.3, -0.2, 2.5);
    c.bench_function("prediction_relifted_n25_l13", |b| {
        b.iter(|| {
            prediction.update_relifted(&model, black_box(&x0), n, &nominal, None);
            black_box(prediction.free(n)[0])
        })
    });
}

fn bench_step_without_solve(c: &mut Criterion) {
    let config = ControllerConfig::apst(0.6);
    let model = kinematic_bilinear(5, config.ts, &BicycleParams::nominal());
    let reference = ReferenceConfig::nominal_trajectory("circle", config.ts, 30.0).unwrap();
    let plant = Plant::new(PlantConfig::default(), config.ts).unwrap();
    let windows: Vec<Vec<_>> = (0..400)
        .map(|k| (0..=config.horizon).map(|i| reference.at(k + i)).collect())
        .collect();
    let mut controller = Controller::new(config, model).unwrap();
    controller.prepare(&State::zeros(), &windows[0]).unwrap();
    let mut k = 0;
    let mut x = State::zeros();
    c.bench_function("apst_step_without_solve_l13", |b| {
        b.iter_custom(|iters| {
            let mut timed = std::time::Duration::ZERO;
            let mut done = 0;
            while done < iters {
                if k == windows.len() {
                    k = 0;
                    x = State::zeros();
                    controller.reset();
                }
                let started = std::time::Instant::now();
                let r = controller.step(k, black_box(&x), &windows[k]).unwrap();
                let spent = started.elapsed();
                if r.trigger == TriggerReason::None {
                    timed += spent;
                    done += 1;
                }
                x = plant.step(&x, &r.input(), k as f64 * 0.05);
                k += 1;
            }
            timed
        })
    });
}

criterion_group!(
    benches,
    bench_solve,
    bench_prediction,
    bench_step_without_solve
);
criterion_main!(benches);
