//! Fitting from a real robot's log: the measured (noisy) poses and the commands sent.
//!
//! Such a log differs from the ideal data set in two ways (docs/design.md#a-realistic-robot):
//!
//! * **The commands are not the inputs that moved the robot.** The robot's actuators take
//!   the command sent `d` steps earlier through a first-order lag and a rate limit,
//!   `a_{k+1} = a_k + clip(α ⊙ (u_{k−d} − a_k), ± rate · Ts)`, `α = 1 − exp(−Ts/τ)`, and the
//!   pose moves as `x_{k+1} = F(x_k, a_{k+1})`. The controller models that actuation itself
//!   (`apst_mpc::actuation`) and wants a model from the **actuators' values** to the pose, so
//!   [`reconstruct_actuators`] replays the commands through the same actuation model (the `d`
//!   commands in flight are its delay embedding) and replaces each step's input by the
//!   actuators' value `a_{k+1}` that acted over it. The log must start at a standstill (the
//!   commands in flight and the actuators at zero, as [`sim::Robot`] starts).
//! * **The poses are noisy**, so least squares on them is biased (errors in variables: the
//!   regressors `sin θ_k, cos θ_k, …` carry the noise of `θ_k`, which is also in the target
//!   `θ_{k+1} − θ_k`). The fit is offline, so [`smooth_poses`] may smooth each trajectory
//!   non-causally first: a Savitzky–Golay filter ([`savitzky_golay`]) fits a polynomial of
//!   degree `p` to each window of `2m + 1` samples by least squares and takes its value at the
//!   centre (at the ends, the first and last window's polynomial at the end samples). A
//!   polynomial of degree ≤ `p` passes unchanged; white noise of variance `σ²` leaves the
//!   centre with `σ² Σⱼ cⱼ²` (window 11, degree 3: 0.207 σ²).
use crate::KoopmanError;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use sim::actuators::{ActuatorConfig, Actuators};
use sim::delay::{CommandDelay, MAX_DELAY};
use sim::{Dataset, Input};

/// What the robot does to a command before it moves the pose: the same model as the
/// simulated robot's (`sim::delay`, `sim::actuators`) and the controller's.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuationModel {
    /// Command delay `d` (steps, `0..=5`).
    pub delay: usize,
    /// The actuators' lags and rate limits.
    pub actuators: ActuatorConfig,
}

impl ActuationModel {
    /// The actuation of the simulated robot's preset `realistic`: `d = 1`,
    /// `τ = (0.2, 0.1)` s, rates `(2 m/s², 2 rad/s)`.
    pub fn realistic() -> Self {
        let parts = sim::RobotPreset::Realistic.parts();
        Self {
            delay: parts.delay,
            actuators: parts.actuators,
        }
    }

    /// True when a command acts at once and in full (nothing to reconstruct).
    pub fn is_identity(&self) -> bool {
        self.delay == 0 && self.actuators.is_instant()
    }

    /// Checks `delay ≤ 5`, `time_constant ∈ [0, 10]` s, `rate_limit ∈ (0, 1000]`.
    pub fn validate(&self) -> Result<(), KoopmanError> {
        if self.delay > MAX_DELAY {
            return Err(KoopmanError::InvalidConfig {
                field: "actuation.delay".into(),
                value: self.delay.to_string(),
                allowed: format!("0..={MAX_DELAY} steps"),
            });
        }
        self.actuators
            .validate("actuation")
            .map_err(|e| KoopmanError::InvalidConfig {
                field: "actuation".into(),
                value: e.to_string(),
                allowed: "time_constant in [0, 10] s, rate_limit in (0, 1000]".into(),
            })
    }
}

/// The data set with each command `u_k` replaced by the actuators' value `a_{k+1}` that
/// acted over step `k` (see the module docs); the poses are untouched. With the identity
/// model the data come back bit for bit.
pub fn reconstruct_actuators(
    model: &ActuationModel,
    data: &Dataset,
) -> Result<Dataset, KoopmanError> {
    model.validate()?;
    let mut out = data.clone();
    if model.is_identity() {
        return Ok(out);
    }
    for i in 0..data.n {
        let mut delay = CommandDelay::new(model.delay, Input::zeros());
        let mut actuators = Actuators::new(&model.actuators, data.dt, Input::zeros());
        for k in 0..data.steps {
            let arrived = delay.push(data.input(i, k));
            let a = actuators.step(&arrived);
            let at = 2 * (i * data.steps + k);
            out.u[at] = a[0];
            out.u[at + 1] = a[1];
        }
    }
    Ok(out)
}

/// A Savitzky–Golay smoother: a window of `2 half_width + 1` samples, polynomials of
/// degree `order`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Smoother {
    /// `m`: the window is `2m + 1` samples.
    pub half_width: usize,
    /// Degree `p` of the local polynomial (`p < 2m + 1`).
    pub order: usize,
}

impl Smoother {
    /// Checks `1 ≤ m ≤ 50` and `p ≤ 2m` (`p < 2m` for a window that smooths at all).
    pub fn validate(&self) -> Result<(), KoopmanError> {
        let window = 2 * self.half_width + 1;
        if !(1..=50).contains(&self.half_width) {
            return Err(KoopmanError::InvalidConfig {
                field: "smooth.window".into(),
                value: window.to_string(),
                allowed: "an odd number of samples in 3..=101".into(),
            });
        }
        if self.order >= window - 1 {
            return Err(KoopmanError::InvalidConfig {
                field: "smooth.order".into(),
                value: self.order.to_string(),
                allowed: format!("0..={} (below the window of {window} minus 1)", window - 2),
            });
        }
        Ok(())
    }

    /// The window length `2m + 1`.
    pub fn window(&self) -> usize {
        2 * self.half_width + 1
    }
}

/// The weights `c_j`, `j = 0..2m`, that give the value at sample `at` (`0..=2m`, the centre
/// is `m`) of the degree-`order` least-squares polynomial through a window of `2m + 1`
/// samples: `c = e(at)ᵀ (Vᵀ V)⁻¹ Vᵀ`, `V_{j,q} = (j − m)^q`.
pub fn savitzky_golay(smoother: &Smoother, at: usize) -> Result<Vec<f64>, KoopmanError> {
    smoother.validate()?;
    let (m, w, p) = (smoother.half_width, smoother.window(), smoother.order + 1);
    if at >= w {
        return Err(KoopmanError::dimension("savitzky_golay.at", w - 1, at));
    }
    // scaled abscissae keep V well conditioned for wide windows
    let s = |j: usize| (j as f64 - m as f64) / m as f64;
    let v = DMatrix::from_fn(w, p, |j, q| s(j).powi(q as i32));
    let e = DVector::from_fn(p, |q, _| s(at).powi(q as i32));
    let gram = (v.transpose() * &v)
        .cholesky()
        .ok_or_else(|| KoopmanError::dimension("savitzky_golay", "full rank", "singular"))?;
    let c = &v * gram.solve(&e);
    Ok(c.iter().copied().collect())
}

/// Each trajectory's poses smoothed per component by [`Smoother`] (non-causal: for an
/// offline fit); the inputs are untouched. Every trajectory needs at least a window of
/// states.
pub fn smooth_poses(smoother: &Smoother, data: &Dataset) -> Result<Dataset, KoopmanError> {
    smoother.validate()?;
    let (m, w, len) = (smoother.half_width, smoother.window(), data.steps + 1);
    if len < w {
        return Err(KoopmanError::InvalidConfig {
            field: "smooth.window".into(),
            value: w.to_string(),
            allowed: format!("at most the {len} states of a trajectory"),
        });
    }
    let weights = (0..w)
        .map(|at| savitzky_golay(smoother, at))
        .collect::<Result<Vec<_>, _>>()?;
    let mut out = data.clone();
    for i in 0..data.n {
        let x = &data.x[3 * i * len..3 * (i + 1) * len];
        let y = &mut out.x[3 * i * len..3 * (i + 1) * len];
        for k in 0..len {
            // the window used for sample k and k's place in it
            let start = k.saturating_sub(m).min(len - w);
            let c = &weights[k - start];
            for comp in 0..3 {
                y[3 * k + comp] = (0..w).map(|j| c[j] * x[3 * (start + j) + comp]).sum();
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim::{DatasetConfig, PlantConfig, RobotPreset, dataset};

    fn sg(m: usize, p: usize) -> Smoother {
        Smoother {
            half_width: m,
            order: p,
        }
    }

    #[test]
    fn savitzky_golay_weights_by_hand() {
        // window 5, degree 2: the classic (−3, 12, 17, 12, −3) / 35
        let c = savitzky_golay(&sg(2, 2), 2).unwrap();
        for (c, h) in c.iter().zip([-3.0, 12.0, 17.0, 12.0, -3.0]) {
            assert!((c - h / 35.0).abs() < 1e-14, "{c} vs {h}/35");
        }
        // degree 0 and 1 are the moving average
        for p in [0, 1] {
            for c in savitzky_golay(&sg(3, p), 3).unwrap() {
                assert!((c - 1.0 / 7.0).abs() < 1e-14);
            }
        }
        // window 5, degree 2, value at the first sample: (31, 9, −3, −5, 3) / 35
        let c = savitzky_golay(&sg(2, 2), 0).unwrap();
        for (c, h) in c.iter().zip([31.0, 9.0, -3.0, -5.0, 3.0]) {
            assert!((c - h / 35.0).abs() < 1e-13, "{c} vs {h}/35");
        }
        // window 11, degree 3: the noise gain Σ c² at the centre is 0.207
        let g: f64 = savitzky_golay(&sg(5, 3), 5)
            .unwrap()
            .iter()
            .map(|c| c * c)
            .sum();
        assert!((g - 0.2074).abs() < 1e-3, "{g}");
    }

    fn one_trajectory(x: Vec<f64>) -> Dataset {
        let steps = x.len() / 3 - 1;
        Dataset {
            n: 1,
            steps,
            dt: 0.05,
            plant: PlantConfig::default(),
            x,
            u: vec![0.0; 2 * steps],
        }
    }

    #[test]
    fn a_cubic_passes_the_smoother_unchanged_edges_included() {
        let f = |t: f64| [1.0 + t - 0.3 * t * t, 0.2 * t * t * t, -2.0 * t];
        let x: Vec<f64> = (0..30).flat_map(|k| f(0.1 * k as f64)).collect();
        let y = smooth_poses(&sg(5, 3), &one_trajectory(x.clone())).unwrap();
        for (a, b) in x.iter().zip(&y.x) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }

    #[test]
    fn bad_smoothers_and_short_trajectories_are_named() {
        let e = sg(0, 0).validate().unwrap_err().to_string();
        assert!(e.contains("smooth.window"), "{e}");
        let e = sg(2, 4).validate().unwrap_err().to_string();
        assert!(e.contains("smooth.order") && e.contains("0..=3"), "{e}");
        let d = one_trajectory(vec![0.0; 3 * 6]);
        let e = smooth_poses(&sg(5, 3), &d).unwrap_err().to_string();
        assert!(e.contains("at most the 6 states"), "{e}");
        let bad = ActuationModel {
            delay: 6,
            ..ActuationModel::default()
        };
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("actuation.delay"), "{e}");
    }

    #[test]
    fn reconstruction_by_hand_and_identity_bit_for_bit() {
        // d = 1, τ_v: α = 0.5 exactly when τ = Ts / ln 2; no lag on δ; rate 2 m/s² on v
        let ts = 0.05;
        let model = ActuationModel {
            delay: 1,
            actuators: ActuatorConfig {
                time_constant: [ts / std::f64::consts::LN_2, 0.0],
                rate_limit: Some([2.0, 1000.0]),
            },
        };
        let mut d = one_trajectory(vec![0.0; 3 * 5]);
        d.u = vec![1.0, 0.3, 0.1, -0.2, 0.1, 0.0, 0.1, 0.0];
        let r = reconstruct_actuators(&model, &d).unwrap();
        // a_1 = 0 (the zero command in flight); a_2 = 0 + clip(0.5 (1 − 0), 0.1) = 0.1,
        // δ = 0.3; a_3 = 0.1 + clip(0.5 (0.1 − 0.1)) = 0.1, δ = −0.2; a_4 = 0.1, δ = 0
        let want = [0.0, 0.0, 0.1, 0.3, 0.1, -0.2, 0.1, 0.0];
        for (a, b) in r.u.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{:?}", r.u);
        }
        assert_eq!(r.x, d.x);
        let same = reconstruct_actuators(&ActuationModel::default(), &d).unwrap();
        assert_eq!(same, d);
    }

    #[test]
    fn the_reconstructed_actuators_drive_the_true_poses() {
        // noise off, the preset's actuation: stepping the plant with the reconstruction
        // gives back the logged (true) poses
        let mut plant = RobotPreset::Realistic.parts();
        plant.measurement = Default::default();
        let cfg = DatasetConfig {
            trajectories: 3,
            steps: 40,
            dt: 0.05,
            plant: PlantConfig {
                delay: Some(plant.delay),
                actuators: Some(plant.actuators),
                ..PlantConfig::default()
            },
            ..DatasetConfig::default()
        };
        let data = dataset::generate(&cfg, &|_| {}).unwrap();
        let r = reconstruct_actuators(&ActuationModel::realistic(), &data).unwrap();
        let p = sim::Plant::new(PlantConfig::default(), cfg.dt).unwrap();
        for i in 0..r.n {
            let mut x = r.state(i, 0);
            for k in 0..r.steps {
                x = p.step_applied(&x, &r.input(i, k), k as f64 * cfg.dt);
                assert!((x - data.state(i, k + 1)).norm() < 1e-12, "{i} {k}");
            }
        }
    }
}
