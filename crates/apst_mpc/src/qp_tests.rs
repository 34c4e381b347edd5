//! Tests of the Clarabel data against a dense reference formulation built independently here
//! (stage-by-stage rollout, explicit constraint rows), on random instances.
use crate::InputSet;
use crate::analytic::{TestRng, random_model};
use crate::config::{BilinearPrediction, SolverConfig, TerminalMode, Weights};
use crate::input_cost::InputCost;
use crate::prediction::Prediction;
use crate::qp::{HorizonSolver, QpData, QpShape, SolveStatus, solver_settings};
use koopman::{InputMap, KoopmanModel};
use nalgebra::{DMatrix, DVector, Vector2, Vector3};
use sim::InputLimits;

struct Instance {
    model: KoopmanModel,
    n: usize,
    z0: DVector<f64>,
    nominal: Vec<Vector2<f64>>,
    y_ref: Vec<f64>,
    w_ref: Vec<f64>,
    e0: Vector3<f64>,
    w_prev: Vector2<f64>,
    weights: Weights,
    p_weight: [f64; 3],
}

fn instance(seed: u64, n: usize, bilinear: bool) -> Instance {
    let mut rng = TestRng::new(seed);
    let model = random_model(6, bilinear, seed);
    Instance {
        n,
        z0: DVector::from_fn(6, |_, _| rng.next()),
        nominal: (0..n)
            .map(|_| Vector2::new(0.5 * rng.next(), 0.5 * rng.next()))
            .collect(),
        y_ref: (0..3 * n).map(|_| rng.next()).collect(),
        w_ref: (0..2 * n).map(|_| 0.3 * rng.next()).collect(),
        e0: Vector3::new(rng.next(), rng.next(), rng.next()) * 0.2,
        w_prev: Vector2::new(0.2 * rng.next(), 0.2 * rng.next()),
        weights: Weights {
            tracking: [0.6 + 0.3 * rng.next(), 0.6, 1.0 + 0.5 * rng.next()],
            input: [0.5, 0.5 + 0.2 * rng.next()],
            terminal: [0.6, 0.6 + 0.3 * rng.next(), 0.6],
            ..Weights::paper()
        },
        p_weight: [1.0, 2.0 + rng.next(), 0.5],
        model,
    }
}

/// `G` with `Y = y_free + G W`, from rollouts of unit inputs along the independently computed
/// stage matrices `B_j = B + [N₁ z̄_j, N₂ z̄_j]`.
fn dense_prediction(inst: &Instance) -> (DVector<f64>, DMatrix<f64>) {
    // the first-order expansion of the bilinear model at the nominal inputs, simulated stage by
    // stage (not condensed): z_{j+1} = Ā_j z_j + B_j w_j − Σ_m w̄_{j,m} N_m z̄_j, with
    // Ā_j = A + Σ_m w̄_{j,m} N_m and B_j = B + [N₁ z̄_j, N₂ z̄_j] (the linear model: Ā_j = A)
    let m = &inst.model;
    let n = inst.n;
    let mut zbar = inst.z0.clone();
    let mut stages = Vec::new();
    for j in 0..n {
        let mut bj = m.b.clone();
        let mut aj = m.a.clone();
        let mut cj = DVector::zeros(m.a.nrows());
        for (i, ni) in m.n.iter().enumerate() {
            let col = ni * &zbar;
            for r in 0..bj.nrows() {
                bj[(r, i)] += col[r];
            }
            aj += ni * inst.nominal[j][i];
            cj -= &col * inst.nominal[j][i];
        }
        let next = &m.a * &zbar + &bj * inst.nominal[j];
        stages.push((aj, bj, cj));
        zbar = next;
    }
    let simulate = |w: &DVector<f64>| {
        let mut z = inst.z0.clone();
        let mut y = DVector::zeros(3 * n);
        for (j, (aj, bj, cj)) in stages.iter().enumerate() {
            z = aj * &z + bj * Vector2::new(w[2 * j], w[2 * j + 1]) + cj;
            y.rows_mut(3 * j, 3).copy_from(&(&m.c * &z));
        }
        y
    };
    let free = simulate(&DVector::zeros(2 * n));
    let mut g = DMatrix::zeros(3 * n, 2 * n);
    for c in 0..2 * n {
        let mut e = DVector::zeros(2 * n);
        e[c] = 1.0;
        g.set_column(c, &(simulate(&e) - &free));
    }
    (free, g)
}

/// The cost of eq. 32 for inputs `w`, evaluated directly.
fn direct_cost(inst: &Instance, free: &DVector<f64>, g: &DMatrix<f64>, w: &DVector<f64>) -> f64 {
    let y = free + g * w;
    let wt = &inst.weights;
    let mut j: f64 = (0..3).map(|r| wt.tracking[r] * inst.e0[r].powi(2)).sum();
    for i in 0..inst.n {
        let tau = if i + 1 == inst.n {
            &wt.terminal
        } else {
            &wt.tracking
        };
        for r in 0..3 {
            j += tau[r] * (y[3 * i + r] - inst.y_ref[3 * i + r]).powi(2);
        }
        for r in 0..2 {
            j += wt.input[r] * (w[2 * i + r] - inst.w_ref[2 * i + r]).powi(2);
        }
    }
    j
}

fn build(inst: &Instance, shape: QpShape, set: &InputSet) -> QpData {
    build_with(inst, shape, set, 0.2, 7.0)
}

/// [`build`] with the terminal radius `Γ` and the slack penalty `ρ`.
fn build_with(
    inst: &Instance,
    shape: QpShape,
    set: &InputSet,
    radius: f64,
    penalty: f64,
) -> QpData {
    let mut pred = Prediction::new(&inst.model, inst.n + 3);
    pred.update(
        &inst.model,
        &inst.z0,
        inst.n,
        &inst.nominal,
        BilinearPrediction::AlongPlan,
        None,
    );
    let mut data = QpData::new(shape, set, radius, penalty);
    data.fill(
        &pred,
        &inst.y_ref,
        &InputCost::model_space(inst.n, &inst.w_ref, &inst.weights.input),
        &inst.e0,
        Some(&inst.w_prev),
        &inst.weights,
        &inst.p_weight,
    );
    data
}

#[test]
fn qp_data_matches_a_dense_reference_formulation() {
    let limits = InputLimits {
        v_max: 1.2,
        delta_max: 0.5,
    };
    for seed in 0..12u64 {
        let n = 3 + (seed as usize % 5);
        let inst = instance(seed, n, seed % 3 != 0);
        let map = if seed % 2 == 0 {
            InputMap::Identity
        } else {
            InputMap::SpeedYawRate { wheelbase: 0.5 }
        };
        let set = InputSet::new(&limits, map);
        let terminal =
            [TerminalMode::Soft, TerminalMode::Hard, TerminalMode::Off][seed as usize % 3];
        let rate = [0.1, 0.3];
        let shape = QpShape {
            n,
            rate_limit: (seed % 4 != 1).then_some(rate),
            terminal,
        };
        let data = build(&inst, shape, &set);
        let (free, g) = dense_prediction(&inst);
        let nw = 2 * n;
        // cost: for random W, ½ WᵀPW + qᵀW + const equals eq. 32 evaluated directly
        let mut rng = TestRng::new(100 + seed);
        let p = data.p_dense();
        let q = DVector::from_column_slice(data.q());
        for _ in 0..5 {
            let mut x = DVector::from_fn(shape.variables(), |_, _| rng.next());
            if terminal == TerminalMode::Soft {
                x[nw] = 0.0;
            }
            let qp = 0.5 * x.dot(&(&p * &x)) + q.dot(&x) + data.constant;
            let w = x.rows(0, nw).into_owned();
            let direct = direct_cost(&inst, &free, &g, &w);
            assert!(
                (qp - direct).abs() < 1e-10 * direct.max(1.0),
                "seed {seed}: {qp} vs {direct}"
            );
        }
        if terminal == TerminalMode::Soft {
            assert_eq!(q[nw], 7.0);
            assert!(p.column(nw).iter().all(|v| *v == 0.0));
        }
        // constraints, row by row
        let a = data.a_dense();
        let b = data.b();
        let mut a_ref = DMatrix::zeros(shape.rows(), shape.variables());
        let mut b_ref = vec![0.0; shape.rows()];
        let mut row = 0;
        for i in 0..n {
            for (r, gr) in set.g().iter().enumerate() {
                a_ref[(row, 2 * i)] = gr[0];
                a_ref[(row, 2 * i + 1)] = gr[1];
                b_ref[row] = set.h()[r];
                row += 1;
            }
        }
        if shape.rate_limit.is_some() {
            for i in 0..n {
                for j in 0..2 {
                    for sign in [1.0, -1.0] {
                        a_ref[(row, 2 * i + j)] = sign;
                        if i > 0 {
                            a_ref[(row, 2 * (i - 1) + j)] = -sign;
                            b_ref[row] = rate[j];
                        } else {
                            b_ref[row] = rate[j] + sign * inst.w_prev[j];
                        }
                        row += 1;
                    }
                }
            }
        }
        if terminal == TerminalMode::Soft {
            a_ref[(row, nw)] = -1.0;
            row += 1;
        }
        if terminal != TerminalMode::Off {
            b_ref[row] = 0.2;
            if terminal == TerminalMode::Soft {
                a_ref[(row, nw)] = -1.0;
            }
            row += 1;
            for r in 0..3 {
                let sp = inst.p_weight[r].sqrt();
                let gi = 3 * (n - 1) + r;
                for c in 0..nw {
                    a_ref[(row, c)] = -sp * g[(gi, c)];
                }
                b_ref[row] = sp * (free[gi] - inst.y_ref[gi]);
                row += 1;
            }
        }
        assert_eq!(row, shape.rows());
        assert!(
            (&a - &a_ref).amax() < 1e-12,
            "seed {seed}: A differs by {}",
            (&a - &a_ref).amax()
        );
        let db = b
            .iter()
            .zip(&b_ref)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(db < 1e-12, "seed {seed}: b differs by {db}");
    }
}

#[test]
fn unconstrained_solution_equals_the_least_squares_optimum() {
    let wide = InputLimits {
        v_max: 1e4,
        delta_max: 1e4,
    };
    for seed in 0..8u64 {
        let n = 4 + seed as usize;
        let inst = instance(1000 + seed, n, seed % 2 == 0);
        let set = InputSet::new(&wide, InputMap::Identity);
        let shape = QpShape {
            n,
            rate_limit: None,
            terminal: TerminalMode::Off,
        };
        let data = build(&inst, shape, &set);
        let mut solver = HorizonSolver::new(data, solver_settings(&SolverConfig::default()));
        let info = solver.solve();
        assert!(info.status.is_usable());
        // independent: stacked least squares [√Q̄ G; √R̄] W ≈ [−√Q̄ c; √R̄ W_r] by SVD
        let (free, g) = dense_prediction(&inst);
        let nw = 2 * n;
        let mut stacked = DMatrix::zeros(3 * n + nw, nw);
        let mut rhs = DVector::zeros(3 * n + nw);
        for i in 0..n {
            let tau = if i + 1 == n {
                inst.weights.terminal
            } else {
                inst.weights.tracking
            };
            for r in 0..3 {
                let row = 3 * i + r;
                let s = tau[r].sqrt();
                stacked.row_mut(row).copy_from(&(g.row(row) * s));
                rhs[row] = -s * (free[row] - inst.y_ref[row]);
            }
        }
        for k in 0..nw {
            let s = inst.weights.input[k % 2].sqrt();
            stacked[(3 * n + k, k)] = s;
            rhs[3 * n + k] = s * inst.w_ref[k];
        }
        let w_ls = stacked.svd(true, true).solve(&rhs, 1e-14).unwrap();
        let w = DVector::from_column_slice(&solver.solution()[..nw]);
        let diff = (&w - &w_ls).amax();
        assert!(diff < 1e-6, "seed {seed}: {diff}");
    }
}

#[test]
fn box_rate_and_terminal_cone_hold_at_the_solution() {
    let limits = InputLimits {
        v_max: 0.4,
        delta_max: 0.2,
    };
    let mut active_box = 0;
    let mut active_cone = 0;
    for seed in 0..10u64 {
        let n = 6 + seed as usize % 4;
        let mut inst = instance(2000 + seed, n, true);
        let map = if seed % 2 == 0 {
            InputMap::Identity
        } else {
            InputMap::SpeedYawRate { wheelbase: 0.5 }
        };
        let set = InputSet::new(&limits, map);
        // the last applied input lies in 𝕌 (the controller applies only such inputs)
        inst.w_prev = set.clamp(&inst.w_prev);
        let rate = [0.15, 0.1];
        for (terminal, tight) in [
            (TerminalMode::Soft, true),
            (TerminalMode::Hard, true),
            (TerminalMode::Soft, false),
            (TerminalMode::Hard, false),
        ] {
            let shape = QpShape {
                n,
                rate_limit: Some(rate),
                terminal,
            };
            let data = build(&inst, shape, &set);
            // the formulation at a tight tolerance; at the controller's default (1e-4) the
            // interior-point solution may leave the constraints by a few 1e-5 (the controller
            // clamps what it applies), checked with the looser bound
            let (config, tol) = if tight {
                (
                    SolverConfig {
                        tolerance: 1e-9,
                        ..SolverConfig::default()
                    },
                    1e-7,
                )
            } else {
                (SolverConfig::default(), 1e-3)
            };
            let mut solver = HorizonSolver::new(data, solver_settings(&config));
            let info = solver.solve();
            if terminal == TerminalMode::Hard && !info.status.is_usable() {
                continue; // out of reach: the fallback tests cover this
            }
            assert!(
                info.status.is_usable(),
                "seed {seed} {terminal:?}: {:?}",
                info.status
            );
            let x = solver.solution();
            let mut prev = inst.w_prev;
            for i in 0..n {
                let w = Vector2::new(x[2 * i], x[2 * i + 1]);
                assert!(
                    set.violation(&w) < tol,
                    "seed {seed}: stage {i} violates 𝕌 by {}",
                    set.violation(&w)
                );
                if set.violation(&(w * 1.0001)) > 0.0 || set.violation(&(w * 0.9999)) > 0.0 {
                    active_box += 1;
                }
                for j in 0..2 {
                    assert!(
                        (w[j] - prev[j]).abs() <= rate[j] + tol,
                        "seed {seed}: rate at stage {i}: {}",
                        (w[j] - prev[j]).abs() - rate[j]
                    );
                }
                prev = w;
            }
            let (free, g) = dense_prediction(&inst);
            let w = DVector::from_column_slice(&x[..2 * n]);
            let y = &free + &g * &w;
            let en: f64 = (0..3)
                .map(|r| {
                    inst.p_weight[r] * (y[3 * (n - 1) + r] - inst.y_ref[3 * (n - 1) + r]).powi(2)
                })
                .sum::<f64>()
                .sqrt();
            let slack = if terminal == TerminalMode::Soft {
                x[2 * n]
            } else {
                0.0
            };
            assert!(slack >= -tol);
            assert!(
                en <= 0.2 + slack + tol.max(1e-6),
                "seed {seed}: ‖P^½ y_e(N)‖ = {en} > Γ + s = {}",
                0.2 + slack
            );
            if terminal == TerminalMode::Hard && en > 0.2 - 1e-4 {
                active_cone += 1;
            }
        }
    }
    // the test must exercise the constraints, not just pass
    assert!(active_box > 10, "only {active_box} active bounds");
    assert!(active_cone > 0, "no binding terminal cone");
}

/// `unconstrained_first`: where no constraint binds, the second solve (Clarabel set up by the
/// first) is the unconstrained minimizer itself: no interior-point iteration, and the
/// least-squares optimum to 1e-9 (Clarabel's own solution is within its tolerance only).
#[test]
fn the_unconstrained_minimizer_is_taken_where_it_is_feasible() {
    let wide = InputLimits {
        v_max: 1e4,
        delta_max: 1e4,
    };
    for seed in 0..4u64 {
        let n = 5 + seed as usize;
        let inst = instance(2000 + seed, n, seed % 2 == 0);
        let set = InputSet::new(&wide, InputMap::Identity);
        let shape = QpShape {
            n,
            rate_limit: None,
            terminal: TerminalMode::Off,
        };
        let data = build(&inst, shape, &set);
        let h = data.hessian.clone();
        let g = data.gradient.clone();
        let mut solver = HorizonSolver::new(data, solver_settings(&SolverConfig::default()))
            .with_unconstrained_first(true);
        assert!(
            solver.solve().iterations > 0,
            "the first solve sets Clarabel up"
        );
        let info = solver.solve();
        assert_eq!((info.status, info.iterations), (SolveStatus::Solved, 0));
        let w = DVector::from_column_slice(solver.solution());
        // independent: the stationarity condition P w + q = 0, by LU
        let w_ref = h.lu().solve(&(-g)).unwrap();
        let diff = (&w - &w_ref).amax();
        assert!(diff < 1e-9 * w_ref.amax().max(1.0), "seed {seed}: {diff}");
    }
}

/// Where a constraint binds, the unconstrained minimizer is infeasible and Clarabel solves:
/// the same iterations and the same bits as without `unconstrained_first`.
#[test]
fn a_binding_constraint_falls_back_to_clarabel_bit_for_bit() {
    let tight = InputLimits {
        v_max: 0.05,
        delta_max: 0.05,
    };
    for seed in 0..4u64 {
        let n = 5 + seed as usize;
        let inst = instance(3000 + seed, n, true);
        let set = InputSet::new(&tight, InputMap::Identity);
        let shape = QpShape {
            n,
            rate_limit: Some([0.01, 0.01]),
            terminal: TerminalMode::Hard,
        };
        let solve_twice = |first: bool| {
            let data = build(&inst, shape, &set);
            let mut solver = HorizonSolver::new(data, solver_settings(&SolverConfig::default()))
                .with_unconstrained_first(first);
            solver.solve();
            let info = solver.solve();
            (info.status, info.iterations, solver.solution().to_vec())
        };
        let (with, without) = (solve_twice(true), solve_twice(false));
        assert!(
            with.1 > 0,
            "seed {seed}: a binding constraint, Clarabel must run"
        );
        assert_eq!(with, without, "seed {seed}");
    }
}

/// Where only the terminal cone binds (inputs unbounded, no rate limit), the direct solution
/// is the terminal step: no interior-point iteration, and the solution of Clarabel at a tight
/// tolerance (1e-10, Clarabel at every solve) to 1e-5, with a cost no higher. Hard, soft with
/// the slack at zero (a large penalty) and soft with a positive slack (a small one).
#[test]
fn the_terminal_step_solves_a_binding_cone_as_clarabel_does() {
    let wide = InputLimits {
        v_max: 1e4,
        delta_max: 1e4,
    };
    let set = InputSet::new(&wide, InputMap::Identity);
    let tight = SolverConfig {
        tolerance: 1e-10,
        ..SolverConfig::default()
    };
    let mut cases = [0usize; 3];
    for seed in 0..18u64 {
        let n = 4 + seed as usize % 5;
        let inst = instance(5000 + seed, n, seed % 2 == 0);
        let (terminal, penalty) = match seed % 3 {
            0 => (TerminalMode::Hard, 1.0),
            1 => (TerminalMode::Soft, 1e3),
            _ => (TerminalMode::Soft, 0.02),
        };
        let shape = QpShape {
            n,
            rate_limit: None,
            terminal,
        };
        let data = || build_with(&inst, shape, &set, 0.01, penalty);
        let mut reference = HorizonSolver::new(data(), solver_settings(&tight));
        let info = reference.solve();
        assert_eq!(info.status, SolveStatus::Solved, "seed {seed}");
        let x_ref = reference.solution().to_vec();
        let mut direct = HorizonSolver::new(data(), solver_settings(&SolverConfig::default()))
            .with_unconstrained_first(true);
        direct.solve();
        let info = direct.solve();
        assert_eq!(
            (info.status, info.iterations),
            (SolveStatus::Solved, 0),
            "seed {seed}"
        );
        let x = direct.solution().to_vec();
        assert_eq!(x.len(), x_ref.len());
        let scale = x_ref.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        let diff = x
            .iter()
            .zip(&x_ref)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(diff < 1e-5 * scale, "seed {seed} {terminal:?}: {diff}");
        let d = direct.data.clone();
        let cost = |x: &[f64]| {
            let w = DVector::from_column_slice(&x[..2 * n]);
            let slack = if terminal == TerminalMode::Soft {
                penalty * x[2 * n]
            } else {
                0.0
            };
            0.5 * w.dot(&(&d.hessian * &w)) + d.gradient.dot(&w) + slack
        };
        assert!(cost(&x) <= cost(&x_ref) + 1e-9 * cost(&x_ref).abs().max(1.0));
        let case = match terminal {
            TerminalMode::Hard => 0,
            _ if x[2 * n] > 1e-9 => 2,
            _ => 1,
        };
        cases[case] += 1;
    }
    assert!(cases.iter().all(|&c| c > 0), "cases {cases:?}");
}

/// Where the terminal cone and input (and rate) bounds bind together, the direct solution is
/// the active-set solve with the cone's step: no interior-point iteration, and the solution of
/// Clarabel at a tight tolerance (1e-10) to 1e-5, with a cost no higher, every row and the cone
/// satisfied. Hard, soft with the slack at zero and soft with a positive slack.
#[test]
fn the_cone_and_binding_bounds_together_are_solved_as_clarabel_does() {
    let limits = InputLimits {
        v_max: 0.6,
        delta_max: 0.5,
    };
    let tight = SolverConfig {
        tolerance: 1e-10,
        ..SolverConfig::default()
    };
    let mut taken = [0usize; 3];
    let mut clarabel = 0;
    for seed in 0..90u64 {
        let n = 4 + seed as usize % 6;
        let inst = instance(7000 + seed, n, seed % 2 == 0);
        let (terminal, penalty) = match seed % 3 {
            0 => (TerminalMode::Hard, 1.0),
            1 => (TerminalMode::Soft, 1e3),
            _ => (TerminalMode::Soft, 0.05),
        };
        let set = InputSet::new(&limits, InputMap::Identity);
        let shape = QpShape {
            n,
            rate_limit: (seed % 4 >= 2).then_some([0.15, 0.2]),
            terminal,
        };
        // Γ inside the terminal error of the optimum with the bounds alone, so that the cone
        // binds
        let relaxed = QpShape {
            terminal: TerminalMode::Off,
            ..shape
        };
        let mut bounds_only =
            HorizonSolver::new(build(&inst, relaxed, &set), solver_settings(&tight));
        if bounds_only.solve().status != SolveStatus::Solved {
            continue; // out of reach of 𝕌 and the rate limit
        }
        let probe = build_with(&inst, shape, &set, 1.0, penalty);
        let mut x_bounds = DVector::zeros(shape.variables());
        x_bounds
            .rows_mut(0, 2 * n)
            .copy_from_slice(bounds_only.solution());
        let tail = DVector::from_column_slice(probe.b()) - probe.a_dense() * &x_bounds;
        let radius = 0.9 * tail.rows(shape.nonneg_rows() + 1, 3).norm();
        let data = || build_with(&inst, shape, &set, radius, penalty);
        let mut reference = HorizonSolver::new(data(), solver_settings(&tight));
        if reference.solve().status != SolveStatus::Solved {
            continue; // the cone out of reach of the bounds
        }
        let x_ref = reference.solution().to_vec();
        let mut direct = HorizonSolver::new(data(), solver_settings(&SolverConfig::default()))
            .with_unconstrained_first(true);
        direct.solve();
        let info = direct.solve();
        if info.iterations > 0 {
            clarabel += 1;
            continue;
        }
        assert_eq!(info.status, SolveStatus::Solved, "seed {seed}");
        let x = DVector::from_column_slice(direct.solution());
        let d = direct.data.clone();
        let nw = 2 * n;
        let w = x.rows(0, nw).into_owned();
        // independent: the constraints and the cone from the dense A and b
        let slack = DVector::from_column_slice(d.b()) - d.a_dense() * &x;
        let nonneg = shape.nonneg_rows();
        let rows = slack.rows(0, nonneg);
        assert!(rows.min() >= -1e-8, "seed {seed}: row {}", rows.min());
        let tail = slack.rows(nonneg + 1, 3).norm();
        assert!(slack[nonneg] >= tail - 1e-8, "seed {seed}: cone");
        let x_ref = DVector::from_column_slice(&x_ref);
        let cost = |x: &DVector<f64>| {
            let w = x.rows(0, nw);
            let slack = if terminal == TerminalMode::Soft {
                penalty * x[nw]
            } else {
                0.0
            };
            0.5 * w.dot(&(&d.hessian * w)) + d.gradient.dot(&w) + slack
        };
        assert!(cost(&x) <= cost(&x_ref) + 1e-9 * cost(&x_ref).abs().max(1.0));
        let diff = (&x - &x_ref).amax();
        assert!(diff < 1e-5 * x_ref.amax().max(1.0), "seed {seed}: {diff}");
        // count the instances where both bind: a bound at zero slack and the cone on its
        // boundary (its free minimizer outside)
        let free_min = d.hessian.clone().lu().solve(&(-&d.gradient)).unwrap();
        let bound_binds = rows.iter().any(|&s| s.abs() < 1e-7);
        let cone_binds = (slack[nonneg] - tail).abs() < 1e-7 && (&free_min - &w).amax() > 1e-6;
        if bound_binds && cone_binds {
            let case = match terminal {
                TerminalMode::Hard => 0,
                _ if x[nw] > 1e-9 => 2,
                _ => 1,
            };
            taken[case] += 1;
        }
    }
    assert!(
        taken.iter().all(|&c| c >= 2),
        "instances with both binding, solved directly (hard, soft at 0, soft > 0): {taken:?}; \
         {clarabel} by Clarabel"
    );
}

/// Where no active set is found (an empty feasible set: a cone out of reach of tight bounds),
/// Clarabel solves: the same status, iterations and bits as without the direct solution.
#[test]
fn an_unsolved_direct_attempt_falls_back_to_clarabel_bit_for_bit() {
    let inst = instance(4000, 6, false);
    let tight = InputLimits {
        v_max: 0.01,
        delta_max: 0.01,
    };
    let set = InputSet::new(&tight, InputMap::Identity);
    let shape = QpShape {
        n: 6,
        rate_limit: None,
        terminal: TerminalMode::Hard,
    };
    let solve_twice = |first: bool| {
        let mut solver = HorizonSolver::new(
            build_with(&inst, shape, &set, 1e-6, 1.0),
            solver_settings(&SolverConfig::default()),
        )
        .with_unconstrained_first(first);
        solver.solve();
        let info = solver.solve();
        (info.status, info.iterations, solver.solution().to_vec())
    };
    let (with, without) = (solve_twice(true), solve_twice(false));
    assert!(with.1 > 0, "no direct solution: Clarabel must run");
    assert_ne!(with.0, SolveStatus::Solved);
    assert_eq!(with, without);
}

/// Without the cone, where input and rate bounds bind, the direct solution is the
/// active-set solve: no interior-point iteration, and the solution of Clarabel at a tight
/// tolerance (1e-10) to 1e-5, with a cost no higher and every row satisfied.
#[test]
fn the_active_set_solves_binding_bounds_as_clarabel_does() {
    let limits = InputLimits {
        v_max: 0.5,
        delta_max: 0.4,
    };
    let tight = SolverConfig {
        tolerance: 1e-10,
        ..SolverConfig::default()
    };
    let mut binding = 0;
    for seed in 0..12u64 {
        let n = 4 + seed as usize % 6;
        let inst = instance(6000 + seed, n, seed % 2 == 0);
        let map = if seed % 3 == 0 {
            InputMap::SpeedYawRate { wheelbase: 0.5 }
        } else {
            InputMap::Identity
        };
        let set = InputSet::new(&limits, map);
        let shape = QpShape {
            n,
            rate_limit: (seed % 2 == 1).then_some([0.05, 0.08]),
            terminal: TerminalMode::Off,
        };
        let mut reference = HorizonSolver::new(build(&inst, shape, &set), solver_settings(&tight));
        if reference.solve().status != SolveStatus::Solved {
            continue; // the rate limit from the random last input out of reach of 𝕌
        }
        let x_ref = reference.solution().to_vec();
        let mut direct = HorizonSolver::new(
            build(&inst, shape, &set),
            solver_settings(&SolverConfig::default()),
        )
        .with_unconstrained_first(true);
        direct.solve();
        let info = direct.solve();
        if info.iterations > 0 {
            continue; // dependent active rows or too many changes: Clarabel, as before
        }
        assert_eq!(info.status, SolveStatus::Solved, "seed {seed}");
        let x = direct.solution().to_vec();
        let d = direct.data.clone();
        let w = DVector::from_column_slice(&x);
        let w_ref = DVector::from_column_slice(&x_ref);
        let free_min = d.hessian.clone().lu().solve(&(-&d.gradient)).unwrap();
        if (&free_min - &w).amax() > 1e-6 {
            binding += 1;
        }
        let diff = (&w - &w_ref).amax();
        assert!(diff < 1e-5 * w_ref.amax().max(1.0), "seed {seed}: {diff}");
        let cost = |w: &DVector<f64>| 0.5 * w.dot(&(&d.hessian * w)) + d.gradient.dot(w);
        assert!(cost(&w) <= cost(&w_ref) + 1e-9 * cost(&w_ref).abs().max(1.0));
        let slack = DVector::from_column_slice(d.b()) - d.a_dense() * &w;
        assert!(
            slack.iter().all(|&s| s >= -1e-8),
            "seed {seed}: {}",
            slack.min()
        );
    }
    assert!(binding >= 4, "only {binding} instances with binding bounds");
}
