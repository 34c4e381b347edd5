use super::*;
use crate::closed_loop::{ClosedLoopRun, RunConfig, run_closed_loop};
use sim::{Plant, PlantConfig, ReferenceConfig, ReferenceTrajectory};

fn reference_for(name: &str, config: &NmpcConfig, duration: f64) -> ReferenceTrajectory {
    let extra = (config.horizon + 1) as f64 * config.ts;
    ReferenceConfig::by_name(name)
        .unwrap()
        .build()
        .unwrap()
        .sample(config.ts, duration + extra, &config.params, &config.limits)
        .unwrap()
}

/// A closed loop on a plant with the NMPC's own parameters (no model mismatch).
fn matched_run(name: &str, config: NmpcConfig, start: Option<[f64; 3]>) -> ClosedLoopRun {
    let duration = 20.0;
    let reference = reference_for(name, &config, duration);
    let plant = Plant::new(
        PlantConfig {
            params: config.params,
            limits: config.limits,
            substeps: config.substeps,
            ..PlantConfig::default()
        },
        config.ts,
    )
    .unwrap();
    let r0 = reference.points[0].state;
    let run_config = RunConfig {
        steps: (duration / config.ts).round() as usize,
        initial_state: start.unwrap_or([r0[0], r0[1], r0[2]]),
        settle_time: 5.0,
    };
    let mut nmpc = Nmpc::new(config).unwrap();
    run_closed_loop(&plant, &reference, &mut nmpc, &run_config).unwrap()
}

#[test]
fn analytic_sensitivities_equal_central_differences() {
    let eps = 1e-6;
    // with an additive disturbance on [Ẋ, Ẏ, θ̇] (the oracle NMPC's), which the plant adds too
    for dist in [State::zeros(), State::new(0.07, -0.05, 0.04)] {
        for params in [BicycleParams::nominal(), BicycleParams::plant()] {
            for (x, u) in [
                (State::new(0.3, -0.2, 0.4), Input::new(1.2, 0.3)),
                (State::new(-1.0, 2.0, -2.5), Input::new(0.4, -0.55)),
                (State::new(0.0, 0.0, 0.0), Input::new(1.5, 0.0)),
                (State::new(5.0, 1.0, 7.0), Input::new(-0.8, 0.2)),
            ] {
                for substeps in [1, 4] {
                    let (next, a, b) =
                        model_step_with_sensitivities(&params, &x, &u, &dist, 0.05, substeps);
                    // the value is the plant's integration, bit for bit
                    let plain = sim::plant::integrate(&params, &x, &u, &dist, 0.05, substeps);
                    assert_eq!(next, plain);
                    for c in 0..3 {
                        let mut d = State::zeros();
                        d[c] = eps;
                        let fd = (model_step(&params, &(x + d), &u, &dist, 0.05, substeps)
                            - model_step(&params, &(x - d), &u, &dist, 0.05, substeps))
                            / (2.0 * eps);
                        for r in 0..3 {
                            assert!(
                                (a[(r, c)] - fd[r]).abs() < 1e-6,
                                "A[{r},{c}] = {} vs {} at {x:?}, {u:?}",
                                a[(r, c)],
                                fd[r]
                            );
                        }
                    }
                    for c in 0..2 {
                        let mut d = Input::zeros();
                        d[c] = eps;
                        let fd = (model_step(&params, &x, &(u + d), &dist, 0.05, substeps)
                            - model_step(&params, &x, &(u - d), &dist, 0.05, substeps))
                            / (2.0 * eps);
                        for r in 0..3 {
                            assert!(
                                (b[(r, c)] - fd[r]).abs() < 1e-6,
                                "B[{r},{c}] = {} vs {} at {x:?}, {u:?}",
                                b[(r, c)],
                                fd[r]
                            );
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn condensed_prediction_is_the_first_order_expansion_of_the_rollout() {
    let config = NmpcConfig::with_params(BicycleParams::plant());
    let reference = reference_for("figure-eight", &config, 5.0);
    let mut nmpc = Nmpc::new(config).unwrap();
    let n = config.horizon;
    let window: Vec<_> = (0..=n).map(|i| reference.at(i)).collect();
    let x = State::new(0.1, -0.1, 0.2);
    nmpc.references(&x, &window).unwrap();
    for i in 0..n {
        nmpc.u_bar[i] = nmpc.set.clamp(&nmpc.u_ref[i]);
    }
    assert!(nmpc.linearize(&x));
    let u0: Vec<Vector2<f64>> = nmpc.u_bar.clone();
    let m = nmpc.m.clone();
    let free = nmpc.free.clone();
    // perturb the inputs by h: the rollout and free + M U agree to O(h²)
    for h in [1e-2, 1e-3] {
        for i in 0..n {
            nmpc.u_bar[i] = u0[i] + Vector2::new(h * (i as f64).sin(), -h * (i as f64).cos());
        }
        let u: DVector<f64> = DVector::from_fn(2 * n, |a, _| nmpc.u_bar[a / 2][a % 2]);
        let y = &free + &m * u;
        assert!(nmpc.rollout(&x, false));
        let err = (0..n)
            .flat_map(|i| (0..3).map(move |r| (i, r)))
            .map(|(i, r)| (y[3 * i + r] - nmpc.x_bar[i + 1][r]).abs())
            .fold(0.0, f64::max);
        assert!(err < 20.0 * h * h, "h = {h}: {err}");
    }
}

#[test]
fn circle_started_on_the_reference_settles_below_a_millimetre_without_mismatch() {
    for params in [BicycleParams::nominal(), BicycleParams::plant()] {
        let run = matched_run("circle", NmpcConfig::with_params(params), None);
        let m = &run.metrics;
        assert_eq!(m.fallbacks, 0);
        assert_eq!(m.solves, m.steps);
        assert!(
            m.max_position_error_settled.unwrap() < 1e-3,
            "{params:?}: settled max error {:?}",
            m.max_position_error_settled
        );
        assert!(
            m.max_abs_xe.unwrap() < 1e-3 && m.max_abs_ye.unwrap() < 1e-3,
            "{m:?}"
        );
        for r in &run.records {
            let p = &r.report;
            assert!(p.qp_solves >= 1 && p.qp_solves as usize <= 3);
            assert!(p.cost.is_some_and(|c| c.is_finite()));
            assert_eq!((p.horizon, p.interval), (25, 1));
            assert!(InputLimits::default().contains(&p.input(), 1e-12));
        }
    }
}

#[test]
fn from_the_origin_the_matched_circle_converges() {
    let run = matched_run(
        "circle",
        NmpcConfig::with_params(BicycleParams::plant()),
        Some([0.0; 3]),
    );
    let m = &run.metrics;
    assert_eq!(m.fallbacks, 0);
    assert!(
        m.rmse_position.unwrap() > 0.1,
        "the transient: {:?}",
        m.rmse_position
    );
    assert!(
        m.rmse_position_settled.unwrap() < 2e-3,
        "{:?}",
        m.rmse_position_settled
    );
    assert_eq!(run.records[0].report.trigger, TriggerReason::Initial);
    assert_eq!(run.records[1].report.trigger, TriggerReason::Periodic);
}

#[test]
fn one_iteration_is_the_real_time_iteration_and_runs_are_deterministic() {
    let config = NmpcConfig {
        iterations: 1,
        ..NmpcConfig::default()
    };
    let a = matched_run("square", config, Some([0.0; 3]));
    let b = matched_run("square", config, Some([0.0; 3]));
    assert!(a.records.iter().all(|r| r.report.qp_solves == 1));
    assert_eq!(a.final_state, b.final_state);
    for (ra, rb) in a.records.iter().zip(&b.records) {
        assert_eq!(ra.state, rb.state);
        assert_eq!(ra.report.u, rb.report.u);
        assert_eq!(ra.report.cost, rb.report.cost);
        assert_eq!(ra.report.iterations, rb.report.iterations);
    }
}

#[test]
fn a_failed_step_falls_back_to_the_shifted_plan_then_to_a_stop() {
    let config = NmpcConfig::default();
    let reference = reference_for("circle", &config, 5.0);
    let window =
        |k: usize| -> Vec<_> { (0..=config.horizon).map(|i| reference.at(k + i)).collect() };
    let mut nmpc = Nmpc::new(config).unwrap();
    let bad = State::new(f64::NAN, 0.0, 0.0);
    // no plan yet: a stop, the steering held (zero)
    let r = nmpc.step(0, &bad, &window(0)).unwrap();
    assert!(!r.solved);
    assert_eq!(r.solver_status, SolveStatus::NonFiniteData);
    assert_eq!(r.fallback.map(|f| f.kind), Some(FallbackKind::SafeStop));
    assert_eq!(r.u, [0.0, 0.0]);
    // a plan, then a bad state: the plan's next input
    let x = reference.points[0].state;
    let r = nmpc.step(1, &x, &window(1)).unwrap();
    assert!(r.solved && r.fallback.is_none());
    let plan: Vec<_> = nmpc.plan().to_vec();
    assert_eq!(plan.len(), config.horizon);
    assert_eq!(r.u, [plan[0][0], plan[0][1]]);
    for k in 2..=config.horizon {
        let r = nmpc.step(k, &bad, &window(k)).unwrap();
        assert_eq!(
            r.fallback.map(|f| (f.kind, f.cause)),
            Some((FallbackKind::PreviousPlan, SolveStatus::NonFiniteData))
        );
        assert_eq!(r.u, [plan[k - 1][0], plan[k - 1][1]]);
    }
    // the plan used up: a stop with the last steering held
    let r = nmpc
        .step(config.horizon + 1, &bad, &window(config.horizon + 1))
        .unwrap();
    assert_eq!(r.fallback.map(|f| f.kind), Some(FallbackKind::SafeStop));
    assert_eq!(r.u, [0.0, plan[config.horizon - 1][1]]);
    // and a good state solves again
    let r = nmpc.step(config.horizon + 2, &x, &window(0)).unwrap();
    assert!(r.solved);
    assert!(nmpc.step(0, &x, &[]).is_err());
}

#[test]
fn prepare_sets_up_the_solver_once_without_touching_the_plan() {
    let config = NmpcConfig::default();
    let reference = reference_for("circle", &config, 2.0);
    let window: Vec<_> = (0..=config.horizon).map(|i| reference.at(i)).collect();
    let mut nmpc = Nmpc::new(config).unwrap();
    assert_eq!(nmpc.prepare(&State::zeros(), &window).unwrap(), 1);
    assert_eq!(nmpc.prepare(&State::zeros(), &window).unwrap(), 0);
    assert!(nmpc.plan().is_empty());
    assert!(nmpc.prepare(&State::zeros(), &[]).is_err());
    assert!(
        nmpc.prepare(&State::new(0.0, f64::INFINITY, 0.0), &window)
            .is_err()
    );
}

#[test]
fn bad_fields_are_named() {
    type Edit = Box<dyn Fn(&mut NmpcConfig)>;
    let cases: Vec<(Edit, &str)> = vec![
        (Box::new(|c| c.ts = 0.0), "`ts`"),
        (Box::new(|c| c.horizon = 0), "`horizon`"),
        (Box::new(|c| c.weights.input[0] = 0.0), "weights.input[0]"),
        (
            Box::new(|c| c.weights.tracking[1] = f64::NAN),
            "weights.tracking[1]",
        ),
        (
            Box::new(|c| c.weights.terminal[2] = -1.0),
            "weights.terminal[2]",
        ),
        (
            Box::new(|c| c.weights.input_rate[1] = -1.0),
            "weights.input_rate[1]",
        ),
        (Box::new(|c| c.limits.v_max = 0.0), "limits"),
        (Box::new(|c| c.params.wheelbase = -0.5), "params.wheelbase"),
        (
            Box::new(|c| c.params.understeer_gain = 11.0),
            "params.understeer_gain",
        ),
        (Box::new(|c| c.substeps = 0), "`substeps`"),
        (Box::new(|c| c.iterations = 0), "`iterations`"),
        (Box::new(|c| c.step_tolerance = -1.0), "`step_tolerance`"),
        (Box::new(|c| c.solver.max_iter = 0), "solver.max_iter"),
        (Box::new(|c| c.solver.time_limit = 0.0), "solver.time_limit"),
        (Box::new(|c| c.solver.tolerance = 1.0), "solver.tolerance"),
    ];
    NmpcConfig::default().validate().unwrap();
    for (edit, field) in cases {
        let mut c = NmpcConfig::default();
        edit(&mut c);
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains(field), "{e} should name {field}");
        assert!(Nmpc::new(c).is_err());
    }
}

#[test]
fn toml_round_trip_and_unknown_fields() {
    let c = NmpcConfig {
        iterations: 1,
        ..NmpcConfig::with_params(BicycleParams::plant())
    };
    let text = toml::to_string(&c).unwrap();
    let back: NmpcConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, c);
    let partial: NmpcConfig =
        toml::from_str("iterations = 2\n[weights]\ntracking = [0.6, 0.6, 1.0]\n").unwrap();
    assert_eq!(partial.iterations, 2);
    assert_eq!(partial.weights.tracking, [0.6, 0.6, 1.0]);
    assert_eq!(partial.weights.input, Weights::default().input);
    assert_eq!(partial.params, BicycleParams::nominal());
    assert!(toml::from_str::<NmpcConfig>("iteration = 2\n").is_err());
}
