//! The control loop allocates nothing of its own after `prepare`, for the learned-model
//! controller and the physics NMPC: a counting global allocator around 30 s of ESO-APST-MPC
//! from the origin (the transient, solves at every
//! horizon from 25 down to `N_min`, the observer and the compensation every step). Clarabel 0.11's `solve` itself
//! makes a small allocation per call; it is measured on a bare solver here and subtracted.
#![allow(clippy::needless_range_loop)]
use apst_mpc::analytic::kinematic_bilinear;
use apst_mpc::{Controller, ControllerConfig, ObserverMode};
use sim::{BicycleParams, InputLimits, Plant, PlantConfig, ReferenceConfig};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations of one `DefaultSolver::solve` after the first (Clarabel's own).
fn clarabel_allocations_per_solve() -> usize {
    use apst_mpc::input_cost::InputCost;
    use apst_mpc::prediction::Prediction;
    use apst_mpc::qp::{HorizonSolver, QpData, QpShape, solver_settings};
    use apst_mpc::{BilinearPrediction, InputSet, SolverConfig, TerminalMode, Weights};
    use clarabel::solver::{DefaultSolver, IPSolver};
    use nalgebra::{Vector2, Vector3};
    let model = kinematic_bilinear(2, 0.05, &BicycleParams::nominal());
    let mut pred = Prediction::new(&model, 10);
    let z0 = model.lift(&sim::State::new(0.0, 0.5, 0.1));
    pred.update(
        &model,
        &z0,
        10,
        &[Vector2::new(1.0, 0.2); 10],
        BilinearPrediction::AlongPlan,
        None,
    );
    let set = InputSet::new(&InputLimits::default(), model.input_map);
    let shape = QpShape {
        n: 10,
        rate_limit: None,
        terminal: TerminalMode::Soft,
    };
    let mut data = QpData::new(shape, &set, 0.1, 10.0);
    data.fill(
        &pred,
        &[0.3; 30],
        &InputCost::model_space(10, &[0.5; 20], &Weights::default().input),
        &Vector3::zeros(),
        None,
        &Weights::default(),
        &[1.0; 3],
    );
    let settings = solver_settings(&SolverConfig::default());
    let mut bare = DefaultSolver::new(
        &data.p_csc(),
        data.q(),
        &data.a_csc(),
        data.b(),
        data.cones(),
        settings.clone(),
    )
    .unwrap();
    bare.solve();
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    bare.solve();
    let per_solve = ALLOCATIONS.load(Ordering::Relaxed) - before;
    // and through our wrapper with in-place updates: the same count
    let mut ours = HorizonSolver::new(data, settings);
    ours.solve();
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    ours.solve();
    assert_eq!(
        ALLOCATIONS.load(Ordering::Relaxed) - before,
        per_solve,
        "the in-place update allocates"
    );
    per_solve
}

#[test]
fn steady_state_steps_do_not_allocate() {
    let per_solve = clarabel_allocations_per_solve();
    assert!(
        per_solve <= 2,
        "Clarabel allocates {per_solve} times per solve"
    );
    // Clarabel at every QP (exactly its allocation per solve), then the default: the
    // unconstrained minimizer first, which allocates nothing
    let cases = [
        (ObserverMode::Compensation, false),
        (ObserverMode::OffsetFree, false),
        (ObserverMode::Compensation, true),
    ];
    for (mode, unconstrained_first) in cases {
        let mut config = ControllerConfig::eso_apst(0.6);
        config.observer.mode = mode;
        config.solver.unconstrained_first = unconstrained_first;
        let model = kinematic_bilinear(2, config.ts, &BicycleParams::nominal());
        let reference = ReferenceConfig::nominal_trajectory("circle", config.ts, 40.0).unwrap();
        let plant = Plant::new(PlantConfig::default(), config.ts).unwrap();
        let horizons = config.horizon - config.adaptive_horizon.min + 1;
        let mut c = Controller::new(config, model).unwrap();
        let window: Vec<_> = (0..600)
            .map(|k| (0..26).map(|i| reference.at(k + i)).collect::<Vec<_>>())
            .collect();
        let mut x = sim::State::zeros();
        // every horizon's solver is set up here, before the loop
        let created = c.prepare(&x, &window[0]).unwrap();
        assert_eq!(
            created,
            2 * horizons,
            "N = N_min … 25, with and without the terminal cone"
        );
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let mut solves = 0;
        let mut attempts = 0;
        let mut qp_solves = 0;
        for k in 0..600 {
            let r = c.step(k, &x, &window[k]).unwrap();
            solves += usize::from(r.solved);
            attempts += usize::from(r.trigger != apst_mpc::TriggerReason::None);
            qp_solves += r.qp_solves as usize;
            x = plant.step(&x, &r.input(), k as f64 * 0.05);
        }
        let count = ALLOCATIONS.load(Ordering::Relaxed) - before;
        assert!(solves > 20, "{mode:?}: only {solves} solves");
        assert!(
            qp_solves >= attempts,
            "{mode:?}: {qp_solves} QP solves, {attempts} attempts"
        );
        let message = format!(
            "{mode:?}, unconstrained first {unconstrained_first}: {count} allocations in 600 \
             steps with {qp_solves} QP solves ({per_solve} each in Clarabel)"
        );
        if unconstrained_first {
            assert!(count < qp_solves * per_solve, "{message}");
        } else {
            assert_eq!(count, qp_solves * per_solve, "{message}");
        }
    }
    // the physics NMPC too (in the same test: the counter is global), on the figure eight,
    // with its QPs solved directly where they can be and by Clarabel only
    for unconstrained_first in [true, false] {
        let mut config = apst_mpc::nmpc::NmpcConfig::default();
        config.solver.unconstrained_first = unconstrained_first;
        let reference =
            ReferenceConfig::nominal_trajectory("figure-eight", config.ts, 40.0).unwrap();
        let plant = Plant::new(PlantConfig::default(), config.ts).unwrap();
        let window: Vec<_> = (0..600)
            .map(|k| (0..26).map(|i| reference.at(k + i)).collect::<Vec<_>>())
            .collect();
        let mut nmpc = apst_mpc::nmpc::Nmpc::new(config).unwrap();
        let mut x = sim::State::zeros();
        nmpc.prepare(&x, &window[0]).unwrap();
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let mut qp_solves = 0;
        for k in 0..600 {
            let r = nmpc.step(k, &x, &window[k]).unwrap();
            assert!(r.solved, "step {k}: {:?}", r.solver_status);
            qp_solves += r.qp_solves as usize;
            x = plant.step(&x, &r.input(), k as f64 * 0.05);
        }
        let count = ALLOCATIONS.load(Ordering::Relaxed) - before;
        let message = format!(
            "NMPC, unconstrained first {unconstrained_first}: {count} allocations in 600 steps \
             with {qp_solves} QP solves ({per_solve} each in Clarabel)"
        );
        if unconstrained_first {
            assert!(count < qp_solves * per_solve, "{message}");
        } else {
            assert_eq!(count, qp_solves * per_solve, "{message}");
        }
    }
}
