use super::*;
use nalgebra::{DVector, Vector2};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::{Input, State};

/// States and inputs drawn at random (not a trajectory of anything): for moment checks.
pub(crate) fn random_dataset(n: usize, steps: usize, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = (0..n * (steps + 1) * 3)
        .map(|_| rng.random_range(-2.0..2.0))
        .collect();
    let u = (0..n * steps * 2)
        .map(|_| rng.random_range(0.1..1.0))
        .collect();
    Dataset {
        n,
        steps,
        dt: 0.02,
        plant: sim::PlantConfig::default(),
        x,
        u,
    }
}

/// Trajectories of `x⁺ = f(x, u)` from random starts under random inputs.
fn simulate(n: usize, steps: usize, seed: u64, f: impl Fn(&State, &Input) -> State) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut x = Vec::new();
    let mut u = Vec::new();
    for _ in 0..n {
        let mut s = State::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-3.0..3.0),
        );
        x.extend(s.iter());
        for _ in 0..steps {
            let a = Input::new(rng.random_range(-1.0..1.0), rng.random_range(-0.5..0.5));
            u.extend(a.iter());
            s = f(&s, &a);
            x.extend(s.iter());
        }
    }
    Dataset {
        n,
        steps,
        dt: 0.05,
        plant: sim::PlantConfig::default(),
        x,
        u,
    }
}

fn identity_only() -> DictionaryConfig {
    DictionaryConfig {
        harmonics: 0,
        ..Default::default()
    }
}

fn stable_matrix(rng: &mut ChaCha8Rng, r: usize, c: usize, scale: f64) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| rng.random_range(-scale..scale))
}

#[test]
fn recovers_an_exactly_linear_system() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let a = DMatrix::<f64>::identity(3, 3) * 0.9 + stable_matrix(&mut rng, 3, 3, 0.05);
    let b = stable_matrix(&mut rng, 3, 2, 1.0);
    let (a3, b3) = (
        nalgebra::Matrix3::from_iterator(a.iter().copied()),
        nalgebra::Matrix3x2::from_iterator(b.iter().copied()),
    );
    // 30 short trajectories: a pair across two trajectories would not fit the system exactly
    let data = simulate(30, 20, 2, |x, u| a3 * x + b3 * u);
    let cfg = EdmdConfig {
        dictionary: identity_only(),
        regressors: Regressors::All,
        ..Default::default()
    };
    let model = fit(&cfg, &data).unwrap();
    assert!((&model.a - &a).abs().max() < 1e-9, "A = {}", model.a);
    assert!((&model.b - &b).abs().max() < 1e-9, "B = {}", model.b);
    assert_eq!(model.c, DMatrix::<f64>::identity(3, 3));
    // with eq. 8 instead of the selection, C comes out as the selection too
    let ls = fit(
        &EdmdConfig {
            output: OutputMap::LeastSquares,
            ..cfg
        },
        &data,
    )
    .unwrap();
    assert!((&ls.c - DMatrix::<f64>::identity(3, 3)).abs().max() < 1e-9);
}

/// `X⁺ = 0.9 X`, `Y⁺ = 0.8 Y + 0.3 X² + u₁`, `θ⁺ = 0.7 θ + 0.5 u₂`: the span of
/// `{X, Y, θ, X²}` is invariant (`(X²)⁺ = 0.81 X²`), so EDMD with that dictionary is exact.
#[test]
fn a_koopman_invariant_dictionary_predicts_exactly() {
    let f = |x: &State, u: &Input| {
        State::new(
            0.9 * x[0],
            0.8 * x[1] + 0.3 * x[0] * x[0] + u[0],
            0.7 * x[2] + 0.5 * u[1],
        )
    };
    let data = simulate(20, 30, 3, f);
    let features = vec![
        Feature::State { index: 0 },
        Feature::State { index: 1 },
        Feature::State { index: 2 },
        Feature::Monomial {
            exponents: [2, 0, 0],
        },
    ];
    let cfg = EdmdConfig {
        regressors: Regressors::All,
        ..Default::default()
    };
    let model = fit_observables(&cfg, Observables::Dictionary(features), &data).unwrap();
    // a new start and new inputs, 60 steps
    let mut x = State::new(1.7, -0.4, 2.0);
    let inputs: Vec<Input> = (0..60)
        .map(|k| Input::new((k as f64 * 0.3).sin(), (k as f64 * 0.1).cos() * 0.4))
        .collect();
    let pred = model.rollout(&x, &inputs);
    for (k, u) in inputs.iter().enumerate() {
        x = f(&x, u);
        assert!(
            (pred[k + 1] - x).norm() < 1e-9 * (1.0 + x.norm()),
            "step {k}: {} vs {x}",
            pred[k + 1]
        );
    }
    // without X² the same data cannot be fitted exactly
    let poor = fit(
        &EdmdConfig {
            dictionary: identity_only(),
            ..cfg
        },
        &data,
    )
    .unwrap();
    let p = poor.rollout(&State::new(1.7, -0.4, 2.0), &inputs);
    assert!((p[60] - x).norm() > 1e-3);
}

#[test]
fn bilinear_edmd_recovers_a_bilinear_system() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let a = DMatrix::<f64>::identity(3, 3) * 0.95 + stable_matrix(&mut rng, 3, 3, 0.03);
    let b = stable_matrix(&mut rng, 3, 2, 0.5);
    let n = [
        stable_matrix(&mut rng, 3, 3, 0.05),
        stable_matrix(&mut rng, 3, 3, 0.05),
    ];
    let truth = KoopmanModel {
        kind: ModelKind::Edmd,
        input_map: InputMap::Identity,
        observables: Observables::identity(),
        a: a.clone(),
        b: b.clone(),
        n: n.to_vec(),
        c: DMatrix::identity(3, 3),
        decoder: None,
        dt: 0.05,
        provenance: Provenance::new(),
    };
    let f = |x: &State, u: &Input| {
        let z = truth.step(
            &DVector::from_column_slice(x.as_slice()),
            &Vector2::new(u[0], u[1]),
        );
        State::new(z[0], z[1], z[2])
    };
    let data = simulate(25, 20, 5, f);
    let cfg = EdmdConfig {
        dictionary: identity_only(),
        structure: Structure::Bilinear,
        regressors: Regressors::All,
        ..Default::default()
    };
    let model = fit(&cfg, &data).unwrap();
    assert!((&model.a - &a).abs().max() < 1e-9);
    assert!((&model.b - &b).abs().max() < 1e-9);
    for (i, ni) in n.iter().enumerate() {
        assert!((&model.n[i] - ni).abs().max() < 1e-9, "N{i}");
    }
    // the linear structure cannot represent it
    let lin = fit(
        &EdmdConfig {
            structure: Structure::Linear,
            ..cfg
        },
        &data,
    )
    .unwrap();
    assert!((&lin.a - &a).abs().max() > 1e-4);
}

/// A robot whose heading is fixed, with the input map: `X⁺ = X + dt (w₁ cos θ − c w₂ sin θ)` and
/// likewise for `Y`. With `[X, Y, θ, sin θ, cos θ]` and the `features` regressors the bilinear
/// fit is exact, positions never act as regressors, and the identity block is exact.
#[test]
fn feature_regressors_keep_positions_out_and_fit_the_symmetric_system() {
    let map = InputMap::SpeedYawRate { wheelbase: 0.5 };
    let (dt, c) = (0.05, 0.25);
    let f = |x: &State, u: &Input| {
        let w = map.to_model(u);
        let (s, co) = x[2].sin_cos();
        State::new(
            x[0] + dt * (w[0] * co - c * w[1] * s),
            x[1] + dt * (w[0] * s + c * w[1] * co),
            x[2],
        )
    };
    let data = simulate(20, 25, 6, f);
    let cfg = EdmdConfig {
        dictionary: DictionaryConfig {
            harmonics: 1,
            ..Default::default()
        },
        structure: Structure::Bilinear,
        input_map: map,
        ..Default::default()
    };
    let model = fit(&cfg, &data).unwrap();
    for j in 0..3 {
        for i in 0..5 {
            let expect = if i == j { 1.0 } else { 0.0 };
            assert_eq!(model.a[(i, j)], expect, "A[{i},{j}]");
            assert_eq!(model.n[0][(i, j)], 0.0);
            assert_eq!(model.n[1][(i, j)], 0.0);
        }
    }
    assert!((model.n[0][(0, 4)] - dt).abs() < 1e-9 && (model.n[1][(0, 3)] + c * dt).abs() < 1e-9);
    // exact far from the data, where a position regressor would have extrapolated
    let mut x = State::new(40.0, -35.0, 2.5);
    let inputs: Vec<Input> = (0..100)
        .map(|k| Input::new(0.5 + 0.3 * (k as f64 * 0.2).sin(), 0.2))
        .collect();
    let pred = model.rollout(&x, &inputs);
    for (k, u) in inputs.iter().enumerate() {
        x = f(&x, u);
        assert!((pred[k + 1] - x).norm() < 1e-9 * x.norm(), "step {k}");
    }
}

#[test]
fn model_bits_do_not_depend_on_the_thread_count() {
    let data = random_dataset(33, 17, 7);
    let cfg = EdmdConfig {
        structure: Structure::Bilinear,
        threads: 1,
        ..Default::default()
    };
    let one = fit(&cfg, &data).unwrap();
    let two = fit(&EdmdConfig { threads: 2, ..cfg }, &data).unwrap();
    assert_eq!(crate::format::to_bytes(&one), crate::format::to_bytes(&two));
}

#[test]
fn bad_data_and_options_are_refused_with_the_field() {
    let mut data = random_dataset(3, 4, 8);
    data.x.pop();
    let e = fit(&EdmdConfig::default(), &data).unwrap_err();
    assert!(
        matches!(&e, KoopmanError::InvalidConfig { field, .. } if field == "data.x"),
        "{e}"
    );
    let mut data = random_dataset(3, 4, 8);
    data.u[5] = f64::NAN;
    let e = fit(&EdmdConfig::default(), &data).unwrap_err();
    assert!(
        matches!(&e, KoopmanError::InvalidConfig { field, .. } if field == "data.u"),
        "{e}"
    );
    let data = random_dataset(3, 4, 8);
    let e = fit(
        &EdmdConfig {
            ridge: -1.0,
            ..Default::default()
        },
        &data,
    )
    .unwrap_err();
    assert!(
        matches!(&e, KoopmanError::InvalidConfig { field, .. } if field == "ridge"),
        "{e}"
    );
    let obs = Observables::Dictionary(vec![
        Feature::SinHeading { harmonic: 1 },
        Feature::State { index: 0 },
    ]);
    let e = fit_observables(&EdmdConfig::default(), obs.clone(), &data).unwrap_err();
    assert!(
        matches!(&e, KoopmanError::InvalidConfig { field, .. } if field == "regressors"),
        "{e}"
    );
    let e = fit_observables(
        &EdmdConfig {
            regressors: Regressors::All,
            output: OutputMap::Selection,
            ..Default::default()
        },
        obs,
        &data,
    )
    .unwrap_err();
    assert!(
        matches!(&e, KoopmanError::InvalidConfig { field, .. } if field == "output"),
        "{e}"
    );
}

#[test]
fn instrumental_variables_are_exact_on_clean_data_and_unbiased_on_noisy_poses() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let a = DMatrix::<f64>::from_diagonal(&DVector::from_vec(vec![0.9, 0.8, 0.7]))
        + stable_matrix(&mut rng, 3, 3, 0.05);
    let b = stable_matrix(&mut rng, 3, 2, 1.0);
    let (a3, b3) = (
        nalgebra::Matrix3::from_iterator(a.iter().copied()),
        nalgebra::Matrix3x2::from_iterator(b.iter().copied()),
    );
    let clean = simulate(400, 50, 12, |x, u| a3 * x + b3 * u);
    let ls_cfg = EdmdConfig {
        dictionary: identity_only(),
        regressors: Regressors::All,
        ..Default::default()
    };
    let iv_cfg = EdmdConfig {
        estimator: Estimator::InstrumentalVariables,
        ..ls_cfg.clone()
    };
    let exact = fit(&iv_cfg, &clean).unwrap();
    assert!((&exact.a - &a).abs().max() < 1e-9, "A = {}", exact.a);
    assert!((&exact.b - &b).abs().max() < 1e-9, "B = {}", exact.b);
    assert_eq!(exact.provenance["estimator"], "instrumental-variables");
    // white measurement noise σ = 0.2 on every state: least squares shrinks A towards zero
    // (errors in variables), the instruments x_{k−1} do not
    let mut noisy = clean.clone();
    let mut noise = ChaCha8Rng::seed_from_u64(13);
    for v in &mut noisy.x {
        let (u1, u2): (f64, f64) = (noise.random_range(1e-12..1.0), noise.random_range(0.0..1.0));
        *v += 0.2 * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
    }
    let ls = fit(&ls_cfg, &noisy).unwrap();
    let iv = fit(&iv_cfg, &noisy).unwrap();
    let (e_ls, e_iv) = ((&ls.a - &a).abs().max(), (&iv.a - &a).abs().max());
    assert!(e_ls > 0.01, "least squares' bias {e_ls}");
    assert!(e_iv < e_ls / 3.0, "IV {e_iv} vs least squares {e_ls}");
    // one step is too short for an instrument
    let mut short = clean.clone();
    short.steps = 1;
    short.x.truncate(2 * 3);
    short.u.truncate(2);
    short.n = 1;
    let e = fit(&iv_cfg, &short).unwrap_err().to_string();
    assert!(
        e.contains("estimator") && e.contains("at least 2 steps"),
        "{e}"
    );
}
