//! The condensed problem solved by Clarabel against numpy/scipy optima (golden values from
//! `tests/golden/make_qp_golden.py`, which rolls the model out stage by stage and solves with
//! `lstsq`, `lsq_linear` and SLSQP): no constraints, the input box, and box plus hard terminal
//! ball; with the prediction in the lifted space (eq. 31) and relifted at every stage
//! (`BilinearPrediction::Relifted`).
use apst_mpc::input_cost::InputCost;
use apst_mpc::prediction::Prediction;
use apst_mpc::qp::{HorizonSolver, QpData, QpShape, solver_settings};
use apst_mpc::{BilinearPrediction, InputSet, SolverConfig, TerminalMode, Weights};
use koopman::{Feature, InputMap, KoopmanModel, ModelKind, Observables, Provenance};
use nalgebra::{DMatrix, DVector, Vector2, Vector3};
use serde::Deserialize;
use sim::InputLimits;

#[derive(Deserialize)]
struct Golden {
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Optimum {
    w: Vec<f64>,
    cost: f64,
}

#[derive(Deserialize)]
struct Case {
    name: String,
    n: usize,
    a: Vec<Vec<f64>>,
    b: Vec<Vec<f64>>,
    n_mats: Vec<Vec<Vec<f64>>>,
    c: Vec<Vec<f64>>,
    /// `lifted` (from `z0`) or `relifted` (from `x0`, lifted again at every stage).
    prediction: String,
    x0: Option<[f64; 3]>,
    z0: Vec<f64>,
    nominal: Vec<[f64; 2]>,
    y_ref: Vec<f64>,
    w_ref: Vec<f64>,
    e0: [f64; 3],
    v_max: f64,
    delta_max: f64,
    terminal_radius: f64,
    unconstrained: Optimum,
    #[serde(rename = "box")]
    boxed: Optimum,
    terminal: Optimum,
}

fn matrix(rows: &[Vec<f64>]) -> DMatrix<f64> {
    DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn model(case: &Case) -> KoopmanModel {
    let a = matrix(&case.a);
    let l = a.nrows();
    let mut features: Vec<Feature> = (0..3).map(|index| Feature::State { index }).collect();
    features.extend((3..l).map(|k| Feature::CosHeading { harmonic: k as u32 }));
    KoopmanModel {
        kind: ModelKind::Edmd,
        input_map: InputMap::Identity,
        observables: Observables::Dictionary(features),
        a,
        b: matrix(&case.b),
        n: case.n_mats.iter().map(|m| matrix(m)).collect(),
        c: matrix(&case.c),
        decoder: None,
        dt: 0.05,
        provenance: Provenance::new(),
    }
}

/// Solves the case with the given box and terminal mode; returns (W, J).
fn solve(case: &Case, limits: InputLimits, terminal: TerminalMode) -> (Vec<f64>, f64) {
    let model = model(case);
    let n = case.n;
    let mut pred = Prediction::new(&model, n);
    let nominal: Vec<_> = case
        .nominal
        .iter()
        .map(|w| Vector2::new(w[0], w[1]))
        .collect();
    match (case.prediction.as_str(), case.x0) {
        ("lifted", None) => {
            let z0 = DVector::from_vec(case.z0.clone());
            pred.update(
                &model,
                &z0,
                n,
                &nominal,
                BilinearPrediction::AlongPlan,
                None,
            );
        }
        ("relifted", Some(x0)) => {
            // the golden z0 is numpy's lift of x0: the same dictionary
            let z0 = model.lift(&sim::State::from(x0));
            assert_close(&case.name, "lift", z0.as_slice(), &case.z0, 1e-15);
            pred.update_relifted(&model, &sim::State::from(x0), n, &nominal, None);
        }
        (other, x0) => panic!("{}: prediction {other} with x0 {x0:?}", case.name),
    }
    let set = InputSet::new(&limits, InputMap::Identity);
    let shape = QpShape {
        n,
        rate_limit: None,
        terminal,
    };
    let mut data = QpData::new(shape, &set, case.terminal_radius, 10.0);
    data.fill(
        &pred,
        &case.y_ref,
        &InputCost::model_space(n, &case.w_ref, &Weights::paper().input),
        &Vector3::from(case.e0),
        None,
        // the weights the golden values were exported with: the paper's
        &Weights::paper(),
        &[1.0; 3],
    );
    // a formulation check: solve tighter than the controller's default (1e-4, neither
    // equilibration nor refinement)
    let tight = SolverConfig {
        tolerance: 1e-9,
        equilibrate: true,
        iterative_refinement: true,
        ..SolverConfig::default()
    };
    let mut solver = HorizonSolver::new(data, solver_settings(&tight));
    let info = solver.solve();
    assert!(info.status.is_usable(), "{}: {:?}", case.name, info.status);
    let w = solver.solution()[..2 * n].to_vec();
    let wv = DVector::from_vec(w.clone());
    let d = &solver.data;
    let j = 0.5 * wv.dot(&(&d.hessian * &wv)) + d.gradient.dot(&wv) + d.constant;
    (w, j)
}

fn assert_close(name: &str, what: &str, got: &[f64], expected: &[f64], tol: f64) {
    let diff = got
        .iter()
        .zip(expected)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(diff < tol, "{name} {what}: max |W − W_scipy| = {diff:e}");
}

#[test]
fn clarabel_matches_numpy_and_scipy_optima() {
    let golden: Golden = serde_json::from_str(include_str!("golden/qp_golden.json")).unwrap();
    assert_eq!(golden.cases.len(), 5);
    assert_eq!(
        golden
            .cases
            .iter()
            .filter(|c| c.prediction == "relifted")
            .count(),
        2
    );
    let wide = InputLimits {
        v_max: 1e3,
        delta_max: 1e3,
    };
    for case in &golden.cases {
        let limits = InputLimits {
            v_max: case.v_max,
            delta_max: case.delta_max,
        };
        // no constraint active: the least-squares optimum
        let (w, j) = solve(case, wide, TerminalMode::Off);
        assert_close(&case.name, "unconstrained", &w, &case.unconstrained.w, 1e-6);
        assert!((j - case.unconstrained.cost).abs() < 1e-7 * case.unconstrained.cost.max(1.0));
        // input box (bounded-variable least squares)
        let (w, j) = solve(case, limits, TerminalMode::Off);
        // an interior-point solution at gap tolerance 1e-8 has W to about 1e-6 where bounds are
        // active; the cost is the sharper check
        assert_close(&case.name, "box", &w, &case.boxed.w, 5e-6);
        assert!(
            (j - case.boxed.cost).abs() < 1e-7 * case.boxed.cost.max(1.0),
            "{j} vs {}",
            case.boxed.cost
        );
        // box and a binding hard terminal ball (SLSQP is accurate to about 1e-7 here)
        let (w, j) = solve(case, limits, TerminalMode::Hard);
        assert_close(&case.name, "terminal", &w, &case.terminal.w, 2e-5);
        assert!(
            (j - case.terminal.cost).abs() < 1e-6 * case.terminal.cost.max(1.0),
            "{j} vs {}",
            case.terminal.cost
        );
        assert!(
            case.terminal.cost > case.boxed.cost,
            "the terminal set must bind"
        );
    }
}
