//! Tests of the controller's schedule and fallbacks on the analytic model.
use crate::analytic::kinematic_bilinear;
use crate::{
    Controller, ControllerConfig, FallbackKind, MpcError, ObserverMode, RunConfig, SolveStatus,
    TerminalMode, TriggerReason, run_closed_loop,
};
use sim::{
    BicycleParams, DisturbanceConfig, InputLimits, Plant, PlantConfig, ReferenceConfig,
    ReferencePoint, ReferenceTrajectory, State,
};

fn model() -> koopman::KoopmanModel {
    kinematic_bilinear(2, 0.05, &BicycleParams::nominal())
}

fn circle(duration: f64) -> ReferenceTrajectory {
    ReferenceConfig::nominal_trajectory("circle", 0.05, duration).unwrap()
}

fn window(r: &ReferenceTrajectory, k: usize, len: usize) -> Vec<ReferencePoint> {
    (0..len).map(|i| r.at(k + i)).collect()
}

fn nominal_plant() -> Plant {
    let config = PlantConfig {
        params: BicycleParams::nominal(),
        ..PlantConfig::default()
    };
    Plant::new(config, 0.05).unwrap()
}

/// `config` on the nominal plant along the circle of `duration` seconds, the default run.
fn nominal_circle(config: &ControllerConfig, duration: f64) -> crate::ClosedLoopRun {
    let mut c = Controller::new(config.clone(), model()).unwrap();
    run_closed_loop(
        &nominal_plant(),
        &circle(duration),
        &mut c,
        &RunConfig::default(),
    )
    .unwrap()
}

/// A run's records with the (wall-clock) timing fields zeroed: what must be reproducible.
fn without_timing(run: &crate::ClosedLoopRun) -> Vec<crate::StepRecord> {
    run.records
        .iter()
        .map(|s| {
            let mut s = *s;
            s.report = s.report.without_timing();
            s
        })
        .collect()
}

fn assert_admissible(u: [f64; 2]) {
    let l = InputLimits::default();
    assert!(l.contains(&sim::Input::new(u[0], u[1]), 1e-12), "{u:?}");
}

#[test]
fn a_model_at_another_sample_time_is_refused() {
    let mut m = model();
    m.dt = 0.02;
    match Controller::new(ControllerConfig::mpc(), m) {
        Err(MpcError::SampleTimeMismatch { model_dt, ts }) => {
            assert_eq!((model_dt, ts), (0.02, 0.05));
        }
        other => panic!("expected a sample-time error, got {other:?}"),
    }
}

#[test]
fn an_empty_reference_is_an_error_not_a_panic() {
    let mut c = Controller::new(ControllerConfig::mpc(), model()).unwrap();
    assert_eq!(
        c.step(0, &State::zeros(), &[]).unwrap_err(),
        MpcError::EmptyReference
    );
}

#[test]
fn epsilon_zero_solves_every_step() {
    let mut config = ControllerConfig::apst(0.0);
    config.trigger.tube = 0.0;
    let mut c = Controller::new(config, model()).unwrap();
    let run = run_closed_loop(
        &nominal_plant(),
        &circle(10.0),
        &mut c,
        &RunConfig {
            steps: 120,
            ..RunConfig::default()
        },
    )
    .unwrap();
    assert!(
        run.records
            .iter()
            .all(|r| r.report.solved && r.report.interval == 1)
    );
    assert_eq!(run.metrics.solves, 120);
}

#[test]
fn self_triggered_gaps_follow_the_reported_intervals() {
    let mut config = ControllerConfig::apst(0.6);
    config.trigger.tube = 0.0; // no early triggers: the gaps are exactly eq. 37's intervals
    let run = nominal_circle(&config, 20.0);
    let solves: Vec<_> = run
        .records
        .iter()
        .filter(|r| r.report.solved)
        .map(|r| r.report)
        .collect();
    assert!(
        solves.len() < 200,
        "the trigger saved nothing: {} solves",
        solves.len()
    );
    for pair in solves.windows(2) {
        assert_eq!(
            pair[1].k - pair[0].k,
            pair[0].interval,
            "at k = {}",
            pair[0].k
        );
        assert!(pair[0].interval <= config.trigger.max_interval);
        assert!(
            pair[0].horizon >= config.adaptive_horizon.min && pair[0].horizon <= config.horizon
        );
        assert_eq!(pair[1].trigger, TriggerReason::Scheduled);
    }
    // the horizon adapts: it shrinks somewhere and (regrowth) is back at N0 at the start
    assert_eq!(solves[0].horizon, 25);
    assert!(solves.iter().any(|s| s.horizon < 25));
}

#[test]
fn the_feedback_gains_are_timed_apart_from_the_optimization() {
    let run = nominal_circle(&ControllerConfig::apst(0.6), 10.0);
    let mut with_gains = 0;
    for r in run.records.iter().map(|r| &r.report) {
        assert!(
            r.feedback_gain_time >= 0.0 && r.optimization_time() >= 0.0,
            "{r:?}"
        );
        if !r.solved || r.interval <= 1 {
            // no gains along a plan of one step, none without a solve
            assert_eq!(r.feedback_gain_time, 0.0, "{r:?}");
        } else {
            assert!(r.feedback_gain_time > 0.0, "{r:?}");
            with_gains += 1;
        }
    }
    assert!(with_gains > 10, "{with_gains}");
    let m = &run.metrics;
    let parts = m.total_optimization_time + m.total_feedback_gain_time;
    assert!((parts - m.total_solve_time).abs() <= 1e-12, "{m:?}");
}

#[test]
fn periodic_mpc_tracks_the_circle_with_a_near_exact_model() {
    let mut c = Controller::new(ControllerConfig::mpc(), model()).unwrap();
    let run = run_closed_loop(
        &nominal_plant(),
        &circle(20.0),
        &mut c,
        &RunConfig {
            settle_time: 12.0,
            ..RunConfig::default()
        },
    )
    .unwrap();
    let m = run.metrics;
    assert_eq!(m.solves, 400);
    assert_eq!(m.fallbacks, 0);
    assert!(
        m.rmse_position_settled.unwrap() < 0.02,
        "settled RMSE {:?}",
        m.rmse_position_settled
    );
    for r in &run.records {
        assert_admissible(r.report.u);
    }
}

#[test]
fn an_unreachable_hard_terminal_set_falls_back_to_a_safe_stop() {
    let mut config = ControllerConfig::mpc();
    config.horizon = 3;
    config.adaptive_horizon.min = 3;
    config.terminal.mode = TerminalMode::Hard;
    config.terminal.radius = 0.01;
    let r = circle(5.0);
    let mut c = Controller::new(config, model()).unwrap();
    // 1 m from the reference: Ω is out of reach in 3 steps
    let rep = c.step(0, &State::zeros(), &window(&r, 0, 4)).unwrap();
    assert_eq!(rep.solver_status, SolveStatus::Infeasible);
    assert!(!rep.solved);
    let fb = rep.fallback.unwrap();
    assert_eq!(
        (fb.kind, fb.cause),
        (FallbackKind::SafeStop, SolveStatus::Infeasible)
    );
    assert_eq!(rep.u, [0.0, 0.0]);
}

/// Two APST controllers: the first sees the robot where its plan predicts, the second the
/// robot thrown off at `k = 1` with `x1`; the second's solve fails (infeasible or non-finite
/// data) and it falls back to the previous plan, i.e. to what the first applies open loop.
fn previous_plan_fallback(x1: State, expected: SolveStatus) {
    let mut config = ControllerConfig::apst(0.6);
    config.terminal.mode = TerminalMode::Hard;
    config.terminal.radius = 0.1;
    config.trigger.min_interval = 3; // k = 1 is not a trigger time for the first controller
    // the plan's inputs as they are (the feedback between triggers has its own tests)
    config.feedback = crate::Feedback::off();
    let r = circle(5.0);
    let x0 = r.at(0).state;
    let mut a = Controller::new(config.clone(), model()).unwrap();
    let mut b = Controller::new(config, model()).unwrap();
    let ra = a.step(0, &x0, &window(&r, 0, 26)).unwrap();
    let rb = b.step(0, &x0, &window(&r, 0, 26)).unwrap();
    assert!(ra.solved && rb.solved);
    assert_eq!(ra.u, rb.u);
    let x_plan = nominal_plant().step(&x0, &ra.input(), 0.0);
    let ra1 = a.step(1, &x_plan, &window(&r, 1, 26)).unwrap();
    assert_eq!(ra1.trigger, TriggerReason::None);
    let rb1 = b.step(1, &x1, &window(&r, 1, 26)).unwrap();
    assert_eq!(rb1.solver_status, expected);
    let fb = rb1.fallback.unwrap();
    assert_eq!(fb.kind, FallbackKind::PreviousPlan);
    assert_eq!(rb1.u, ra1.u, "the rest of the previous plan");
    assert_admissible(rb1.u);
    // and it tries again at the next step
    let rb2 = b.step(2, &x_plan, &window(&r, 2, 26)).unwrap();
    assert_eq!(rb2.trigger, TriggerReason::Retry);
}

#[test]
fn an_infeasible_solve_falls_back_to_the_previous_plan() {
    // thrown 3 m sideways: Ω is out of reach within the horizon
    previous_plan_fallback(State::new(3.0, -3.0, 0.0), SolveStatus::Infeasible);
}

#[test]
fn a_nan_state_falls_back_and_never_reaches_the_solver() {
    previous_plan_fallback(State::new(f64::NAN, 1.0, 0.0), SolveStatus::NonFiniteData);
    let mut c = Controller::new(ControllerConfig::eso_apst(0.6), model()).unwrap();
    let rep = c
        .step(
            0,
            &State::new(0.0, f64::INFINITY, 0.0),
            &window(&circle(2.0), 0, 26),
        )
        .unwrap();
    assert_eq!(rep.solver_status, SolveStatus::NonFiniteData);
    assert_eq!(rep.fallback.unwrap().kind, FallbackKind::SafeStop);
    assert_admissible(rep.u);
}

#[test]
fn solver_limits_are_statuses_with_a_fallback() {
    let r = circle(2.0);
    let mut config = ControllerConfig::mpc();
    config.solver.time_limit = 1e-9;
    let mut c = Controller::new(config, model()).unwrap();
    let rep = c.step(0, &State::zeros(), &window(&r, 0, 26)).unwrap();
    assert_eq!(rep.solver_status, SolveStatus::MaxTime);
    assert_eq!(rep.fallback.unwrap().kind, FallbackKind::SafeStop);
    let mut config = ControllerConfig::mpc();
    config.solver.max_iter = 1;
    let mut c = Controller::new(config, model()).unwrap();
    let rep = c.step(0, &State::zeros(), &window(&r, 0, 26)).unwrap();
    assert_eq!(rep.solver_status, SolveStatus::MaxIterations);
    assert!(rep.fallback.is_some());
    assert_admissible(rep.u);
}

#[test]
fn whole_turns_of_heading_do_not_change_the_input() {
    let r = circle(5.0);
    let x = State::new(0.1, 0.8, 0.2);
    let turned = State::new(0.1, 0.8, 0.2 + 2.0 * std::f64::consts::TAU);
    let mut a = Controller::new(ControllerConfig::mpc(), model()).unwrap();
    let mut b = Controller::new(ControllerConfig::mpc(), model()).unwrap();
    let ua = a.step(0, &x, &window(&r, 0, 26)).unwrap().u;
    let ub = b.step(0, &turned, &window(&r, 0, 26)).unwrap().u;
    assert!(
        (ua[0] - ub[0]).abs() < 1e-9 && (ua[1] - ub[1]).abs() < 1e-9,
        "{ua:?} vs {ub:?}"
    );
}

#[test]
fn runs_are_bit_reproducible_apart_from_timing() {
    let disturbed = || {
        Plant::new(PlantConfig::default(), 0.05)
            .unwrap()
            .with_disturbance(DisturbanceConfig::paper(3).build().unwrap())
    };
    let run = |mode| {
        let mut config = ControllerConfig::eso_apst(0.3);
        config.observer.mode = mode;
        let mut c = Controller::new(config, model()).unwrap();
        run_closed_loop(
            &disturbed(),
            &circle(10.0),
            &mut c,
            &RunConfig {
                steps: 150,
                ..RunConfig::default()
            },
        )
        .unwrap()
    };
    for mode in [ObserverMode::Compensation, ObserverMode::OffsetFree] {
        let (a, b) = (run(mode), run(mode));
        assert_eq!(without_timing(&a), without_timing(&b));
        assert_eq!(a.final_state, b.final_state);
        // the observer is in the loop
        assert!(
            a.records
                .iter()
                .any(|s| s.report.disturbance.unwrap().iter().any(|d| d.abs() > 1e-3))
        );
        if mode == ObserverMode::Compensation {
            assert!(
                a.records
                    .iter()
                    .any(|s| s.report.compensation != [0.0, 0.0])
            );
        } else {
            assert!(
                a.records
                    .iter()
                    .all(|s| s.report.compensation == [0.0, 0.0])
            );
        }
    }
}

/// Terminal screening solves the same problem: with and without it the closed loop applies the
/// same inputs (to 5e-5: the direct solve meets active bounds exactly, the interior-point
/// solution stays up to 1.4e-5 inside them at tolerance 1e-9), soft and hard, with the direct
/// solve and with Clarabel alone; and both of its branches are taken (soft, from the origin,
/// Clarabel alone, where the full problem's slack is positive): the relaxation (slack exactly
/// 0) while the robot tracks, the full problem in the transient.
#[test]
fn terminal_screening_gives_the_plans_of_the_full_problem() {
    let cases = [TerminalMode::Soft, TerminalMode::Hard].map(|m| [(m, false), (m, true)]);
    for (mode, direct) in cases.into_iter().flatten() {
        let mut config = ControllerConfig::mpc();
        config.terminal.mode = mode;
        config.solver.unconstrained_first = direct;
        config.solver.tolerance = 1e-9;
        // a smaller Ω than the default's, so that the default weights' plans from the origin
        // end outside it for a while and the full problem is solved too
        config.terminal.radius = 0.03;
        let run = |screening: bool| {
            let mut config = config.clone();
            config.terminal.screening = screening;
            let mut c = Controller::new(config, model()).unwrap();
            let reference = circle(12.0);
            // a hard Ω is out of reach from the origin: start next to the reference
            let start = match mode {
                TerminalMode::Hard => reference.at(0).state + State::new(0.0, 0.15, 0.1),
                _ => State::zeros(),
            };
            run_closed_loop(
                &nominal_plant(),
                &reference,
                &mut c,
                &RunConfig {
                    steps: 200,
                    initial_state: [start[0], start[1], start[2]],
                    ..RunConfig::default()
                },
            )
            .unwrap()
        };
        let (screened, full) = (run(true), run(false));
        let mut relaxed_steps = 0;
        let mut full_steps = 0;
        for (a, b) in screened.records.iter().zip(&full.records) {
            assert!(
                a.report.solved && b.report.solved,
                "{mode:?} {direct} k {}",
                a.report.k
            );
            for j in 0..2 {
                assert!(
                    (a.report.u[j] - b.report.u[j]).abs() < 5e-5,
                    "{mode:?} k {}: {:?} vs {:?}",
                    a.report.k,
                    a.report.u,
                    b.report.u
                );
            }
            // soft: a plan of the relaxation reports the slack as exactly 0, the interior-point
            // solution of the full problem a positive one
            if a.report.terminal_slack == Some(0.0) {
                relaxed_steps += 1;
            } else {
                full_steps += 1;
            }
        }
        if mode == TerminalMode::Soft && !direct {
            assert!(relaxed_steps > 100, "{relaxed_steps} relaxed solves");
            assert!(full_steps > 0, "the full problem was never solved");
        }
    }
}

/// Without equilibration (the default) a solver's setup does not depend on the instance it is
/// set up from, so neither where `prepare` ran nor a reset (which keeps the solvers) changes a
/// single bit of the run.
#[test]
fn the_setup_point_and_a_reset_do_not_change_the_run() {
    let config = ControllerConfig::eso_apst(0.3);
    let reference = circle(10.0);
    let run = |c: &mut Controller| {
        run_closed_loop(
            &nominal_plant(),
            &reference,
            c,
            &RunConfig {
                steps: 150,
                ..RunConfig::default()
            },
        )
        .unwrap()
    };
    let mut fresh = Controller::new(config.clone(), model()).unwrap();
    let expected = without_timing(&run(&mut fresh));
    // prepared elsewhere (the runner's own prepare then finds every solver set up)
    let mut elsewhere = Controller::new(config.clone(), model()).unwrap();
    let window = window(&reference, 57, 26);
    assert!(
        elsewhere
            .prepare(&State::new(1.5, 2.0, 0.7), &window)
            .unwrap()
            > 0
    );
    assert_eq!(without_timing(&run(&mut elsewhere)), expected);
    // and again after a reset
    elsewhere.reset();
    assert_eq!(without_timing(&run(&mut elsewhere)), expected);
}
