//! Extended dynamic mode decomposition (paper §2.1, eqs. 5–8) and its bilinear variant.
//!
//! Given pairs `(x_k, u_k, x_{k+1})` within trajectories, lift `z = φ(x)`, `w = g(u)` and solve
//! eq. 5 in the least-squares sense, `[A B] = V Gᵀ (G Gᵀ)†` (eq. 7), from moments accumulated in
//! one pass ([`gram`]) by an SVD pseudo-inverse with an optional ridge ([`solve`]).
//!
//! * Structure: linear, regressors `[z; w]` (the paper's), or bilinear, regressors
//!   `[z; w; w₁ z; w₂ z]` giving `z⁺ = A z + B w + Σᵢ wᵢ Nᵢ z` (docs/design.md#bilinear).
//! * Regressors ([`Regressors`]): [`Regressors::All`] regresses every row on all of `z` (eq. 7 as
//!   written). [`Regressors::Features`] (default) uses the symmetry of docs/design.md#symmetry:
//!   `X, Y, θ` enter only as the identity part of `z`. Their rows are fitted as increments
//!   `x_{k+1} − x_k` (so `A` has an identity block there) and no row uses `X, Y, θ` as a
//!   regressor: the remaining regressors are `[h; w; w ⊗ h]` with `h = z₃..` the other features.
//!   This is eq. 7 with `G` restricted to those rows and `V` shifted by the identity part.
//! * Estimator ([`Estimator`]): least squares (eq. 7), or instrumental variables for noisy
//!   poses. With measurement noise `e_k` in `x_k`, the regressors `s_k` (built from `x_k`) and
//!   the target `z_{k+1}` (or the increment `x_{k+1} − x_k`, which holds `−e_k`) share noise, so
//!   least squares is biased (errors in variables). The instruments `ζ_k` are the same
//!   regressors built from the pose of the step before, `x_{k−1}`, whose noise is independent
//!   of both; `E[(t − Θ s) ζᵀ] = 0` gives `Θ = Q_ζ R_ζ⁻¹` with `R_ζ = S Zᵀ`, `Q_ζ = T Zᵀ`
//!   (consistent when the noise is white from sample to sample).
//! * Output ([`OutputMap`]): `C = X H†` (eq. 8, `H = [φ(x₁) … φ(x_M)]`), or, when `X, Y, θ` are
//!   features, the exact selection `C = [I 0]` (default: then `C φ(x) = x` exactly).
mod dictionary;
pub mod gram;
pub mod solve;

pub use dictionary::DictionaryConfig;

use crate::{
    Feature, InputMap, KoopmanError, KoopmanModel, ModelKind, Observables, Provenance, Structure,
};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use sim::Dataset;

/// Which lifted coordinates are regressors (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Regressors {
    /// `X, Y, θ` only as the identity part; their rows fitted as increments
    /// (docs/design.md#symmetry).
    Features,
    /// All of `z` (eq. 7 as written).
    All,
}

/// How the regression `z⁺ ≈ Θ s` is solved (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Estimator {
    /// Least squares, `Θ = V Gᵀ (G Gᵀ)†` (eq. 7).
    #[default]
    LeastSquares,
    /// Instrumental variables: the regressors of the step before as instruments.
    InstrumentalVariables,
}

impl Estimator {
    /// The name in configurations and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Estimator::LeastSquares => "least-squares",
            Estimator::InstrumentalVariables => "instrumental-variables",
        }
    }
}

/// How `C` is obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OutputMap {
    /// Selection when `X, Y, θ` are features, else least squares.
    Auto,
    /// `C` picks `X, Y, θ` out of `z` (an error if they are not features).
    Selection,
    /// `C = X H†` (eq. 8).
    LeastSquares,
}

/// EDMD options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EdmdConfig {
    /// The dictionary.
    pub dictionary: DictionaryConfig,
    /// Linear (the paper's) or bilinear.
    pub structure: Structure,
    /// Model input `w = g(u)`.
    pub input_map: InputMap,
    /// Regressors.
    pub regressors: Regressors,
    /// How `C` is obtained.
    pub output: OutputMap,
    /// Least squares or instrumental variables.
    pub estimator: Estimator,
    /// Ridge `λ ≥ 0`, added to the unit-scaled Gram matrix (so it is relative).
    pub ridge: f64,
    /// Relative cut-off of the pseudo-inverse's singular values.
    pub rcond: f64,
    /// Worker threads for the moments (the result does not depend on it).
    pub threads: usize,
}

impl Default for EdmdConfig {
    fn default() -> Self {
        Self {
            dictionary: DictionaryConfig::default(),
            structure: Structure::Linear,
            input_map: InputMap::Identity,
            regressors: Regressors::Features,
            output: OutputMap::Auto,
            estimator: Estimator::LeastSquares,
            ridge: 0.0,
            rcond: 1e-12,
            threads: 2,
        }
    }
}

impl EdmdConfig {
    /// Checks the ranges and names the first bad field.
    pub fn validate(&self) -> Result<(), KoopmanError> {
        let bad = |field: &str, value: String, allowed: &str| KoopmanError::InvalidConfig {
            field: field.into(),
            value,
            allowed: allowed.into(),
        };
        self.dictionary.validate()?;
        if !(self.ridge.is_finite() && self.ridge >= 0.0) {
            return Err(bad("ridge", self.ridge.to_string(), "≥ 0"));
        }
        if !(self.rcond.is_finite() && self.rcond >= 0.0 && self.rcond < 1.0) {
            return Err(bad("rcond", self.rcond.to_string(), "[0, 1)"));
        }
        if !(1..=256).contains(&self.threads) {
            return Err(bad("threads", self.threads.to_string(), "1..=256"));
        }
        self.input_map.validate()
    }
}

/// Fits an EDMD model with the dictionary of `config`.
pub fn fit(config: &EdmdConfig, data: &Dataset) -> Result<KoopmanModel, KoopmanError> {
    let features = config.dictionary.features()?;
    fit_observables(config, Observables::Dictionary(features), data)
}

/// Positions of `X, Y, θ` in `z`, if they are all features.
fn identity_positions(obs: &Observables) -> Option<[usize; 3]> {
    match obs {
        Observables::Encoder { .. } => Some([0, 1, 2]),
        Observables::Dictionary(f) => {
            let find = |i| f.iter().position(|g| *g == Feature::State { index: i });
            Some([find(0)?, find(1)?, find(2)?])
        }
    }
}

fn check_data(data: &Dataset, estimator: Estimator) -> Result<(), KoopmanError> {
    data.validate().map_err(|e| match e {
        sim::SimError::InvalidConfig {
            field,
            value,
            allowed,
        } => KoopmanError::InvalidConfig {
            field: format!("data.{field}"),
            value,
            allowed,
        },
        other => KoopmanError::InvalidConfig {
            field: "data".into(),
            value: other.to_string(),
            allowed: "a valid data set".into(),
        },
    })?;
    if data.n == 0 || data.steps == 0 {
        return Err(KoopmanError::InvalidConfig {
            field: "data".into(),
            value: format!("{} trajectories of {} steps", data.n, data.steps),
            allowed: "at least one pair of consecutive states".into(),
        });
    }
    if estimator == Estimator::InstrumentalVariables && data.steps < 2 {
        return Err(KoopmanError::InvalidConfig {
            field: "estimator".into(),
            value: format!(
                "instrumental-variables on trajectories of {} step",
                data.steps
            ),
            allowed: "trajectories of at least 2 steps (the instrument is the step before)".into(),
        });
    }
    Ok(())
}

/// Fits the lifted matrices for given observables (a dictionary or a fixed encoder).
pub fn fit_observables(
    config: &EdmdConfig,
    observables: Observables,
    data: &Dataset,
) -> Result<KoopmanModel, KoopmanError> {
    config.validate()?;
    observables.validate()?;
    check_data(data, config.estimator)?;
    let l = observables.dim();
    let bilinear = config.structure == Structure::Bilinear;
    let identity = identity_positions(&observables);
    let targets = regression_targets(config.regressors, identity, l)?;
    let m = gram::accumulate(
        data,
        &observables,
        &config.input_map,
        bilinear,
        config.estimator == Estimator::InstrumentalVariables,
        config.threads,
    );
    let (theta, fit) = solve_regression(config, &m, &targets, bilinear);
    let (a, b, n) = unpack_matrices(&theta, &targets, l, bilinear);
    let selection = output_selection(config.output, identity)?;
    let c = match selection {
        Some(pos) => selection_matrix(pos, l),
        None => {
            // eq. 8: C = X Hᵀ (H Hᵀ)†
            let lay = m.layout;
            let hh = m.gram.view((0, 0), (l, l)).into_owned();
            let xh = m.gram.view((lay.x(), 0), (3, l)).into_owned();
            solve::least_squares(&hh, &xh, 0.0, config.rcond).0
        }
    };
    let provenance = fit_provenance(config, &fit, m.samples, data.n, selection.is_some());
    let model = KoopmanModel {
        kind: ModelKind::Edmd,
        input_map: config.input_map,
        observables,
        a,
        b,
        n,
        c,
        decoder: None,
        dt: data.dt,
        provenance,
    };
    model.validate()?;
    Ok(model)
}

/// Which lifted coordinates the regression explains, and how.
struct RegressionTargets {
    /// Coordinates `z_j` that appear as regressors (and whose columns of `A`, `N_i` are fitted).
    regressors: Vec<usize>,
    /// Coordinates fitted as increments `z_j⁺ − z_j` (X, Y, θ under `regressors = "features"`).
    increments: Vec<usize>,
}

/// The regressor and increment coordinates for `regressors` (all features, or the features
/// beyond X, Y, θ with those three fitted as increments).
fn regression_targets(
    regressors: Regressors,
    identity: Option<[usize; 3]>,
    l: usize,
) -> Result<RegressionTargets, KoopmanError> {
    match regressors {
        Regressors::All => Ok(RegressionTargets {
            regressors: (0..l).collect(),
            increments: Vec::new(),
        }),
        Regressors::Features if identity == Some([0, 1, 2]) => Ok(RegressionTargets {
            regressors: (3..l).collect(),
            increments: vec![0, 1, 2],
        }),
        Regressors::Features => Err(KoopmanError::InvalidConfig {
            field: "regressors".into(),
            value: "features".into(),
            allowed: "`all` unless X, Y, θ are the first three features".into(),
        }),
    }
}

/// The size and rank of the regression, for the provenance.
struct RegressionFit {
    regressor_count: usize,
    rank: usize,
}

/// Solves the normal equations `Θ R = Q` of the regression `z⁺ ≈ Θ s` (regressors `s`: the chosen
/// features, the inputs and, bilinear, the products `w_i z_j`) from the accumulated Gram matrix;
/// with instruments `ζ`, `R = E[s ζᵀ]` and `Q = E[t ζᵀ]` (the module docs).
fn solve_regression(
    config: &EdmdConfig,
    m: &gram::Moments,
    targets: &RegressionTargets,
    bilinear: bool,
) -> (DMatrix<f64>, RegressionFit) {
    let (lay, g) = (m.layout, &m.gram);
    let rz = &targets.regressors;
    let mut reg: Vec<usize> = rz.clone();
    reg.extend([lay.w(), lay.w() + 1]);
    if bilinear {
        for i in 0..2 {
            reg.extend(rz.iter().map(|j| lay.wz(i) + j));
        }
    }
    let p = reg.len();
    let l = lay.l;
    // the instrument of each regressor (the regressor itself for least squares)
    let inst: Vec<usize> = if lay.instrument {
        reg.iter().map(|r| lay.instrument() + r).collect()
    } else {
        reg.clone()
    };
    let r = DMatrix::from_fn(p, p, |a, b| g[(reg[a], inst[b])]);
    let q = DMatrix::from_fn(l, p, |j, b| {
        let v = g[(lay.next() + j, inst[b])];
        if targets.increments.contains(&j) {
            v - g[(j, inst[b])]
        } else {
            v
        }
    });
    let (theta, rank) = solve::least_squares(&r, &q, config.ridge, config.rcond);
    let fit = RegressionFit {
        regressor_count: p,
        rank,
    };
    (theta, fit)
}

/// `A`, `B` and (bilinear) `N_i` from the regression's coefficients `Θ = [A_rz | B | N_0,rz | N_1,rz]`;
/// increments add the identity to `A`.
fn unpack_matrices(
    theta: &DMatrix<f64>,
    targets: &RegressionTargets,
    l: usize,
    bilinear: bool,
) -> (DMatrix<f64>, DMatrix<f64>, Vec<DMatrix<f64>>) {
    let rz = &targets.regressors;
    let nz = rz.len();
    let mut a = DMatrix::zeros(l, l);
    for (c, &j) in rz.iter().enumerate() {
        a.set_column(j, &theta.column(c));
    }
    for &j in &targets.increments {
        a[(j, j)] += 1.0;
    }
    let b = theta.columns(nz, 2).into_owned();
    let n = if bilinear {
        (0..2)
            .map(|i| {
                let mut ni = DMatrix::zeros(l, l);
                for (c, &j) in rz.iter().enumerate() {
                    ni.set_column(j, &theta.column(nz + 2 + i * nz + c));
                }
                ni
            })
            .collect()
    } else {
        Vec::new()
    };
    (a, b, n)
}

/// Where X, Y, θ sit among the features when `C` selects them, or `None` for eq. 8's
/// least-squares output map.
fn output_selection(
    output: OutputMap,
    identity: Option<[usize; 3]>,
) -> Result<Option<[usize; 3]>, KoopmanError> {
    match (output, identity) {
        (OutputMap::LeastSquares, _) | (OutputMap::Auto, None) => Ok(None),
        (_, Some(pos)) => Ok(Some(pos)),
        (OutputMap::Selection, None) => Err(KoopmanError::InvalidConfig {
            field: "output".into(),
            value: "selection".into(),
            allowed: "least-squares unless X, Y, θ are features".into(),
        }),
    }
}

/// The `3 × l` output map that picks the features at `pos`.
fn selection_matrix(pos: [usize; 3], l: usize) -> DMatrix<f64> {
    let mut c = DMatrix::zeros(3, l);
    for (i, &j) in pos.iter().enumerate() {
        c[(i, j)] = 1.0;
    }
    c
}

/// What the fit records about itself in the model file.
fn fit_provenance(
    config: &EdmdConfig,
    fit: &RegressionFit,
    samples: usize,
    trajectories: usize,
    selection: bool,
) -> Provenance {
    let method = if config.structure == Structure::Bilinear {
        "bilinear-edmd"
    } else {
        "edmd"
    };
    let output = if selection {
        "selection"
    } else {
        "least-squares (eq. 8)"
    };
    Provenance::from([
        ("method".to_string(), method.to_string()),
        ("samples".to_string(), samples.to_string()),
        ("trajectories".to_string(), trajectories.to_string()),
        (
            "regressors".to_string(),
            format!("{:?}", config.regressors).to_lowercase(),
        ),
        (
            "regressor_count".to_string(),
            fit.regressor_count.to_string(),
        ),
        ("regressor_rank".to_string(), fit.rank.to_string()),
        ("ridge".to_string(), config.ridge.to_string()),
        ("estimator".to_string(), config.estimator.name().to_string()),
        ("output".to_string(), output.to_string()),
    ])
}

#[cfg(test)]
pub(crate) mod tests;
