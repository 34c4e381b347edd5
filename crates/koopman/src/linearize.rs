//! Local linearization of the nominal bicycle (Table 3's first row).
//!
//! Continuous dynamics (docs/design.md#plant) `ẋ = f(x, u)`, `β = atan(ℓr tan δ / ℓ)`:
//! `Ẋ = v cos(θ+β)`, `Ẏ = v sin(θ+β)`, `θ̇ = v cos β tan δ / (ℓ (1 + K v²))`.
//! At an operating point `(x₀, u₀)`: `ẋ ≈ f₀ + F (x − x₀) + G (u − u₀)` with the analytic
//! Jacobians `F = ∂f/∂x`, `G = ∂f/∂u`. With the lift `z = [X, Y, θ, 1]` the affine term becomes
//! a column of the lifted `A`: `ż = [[F, f₀ − F x₀ − G u₀], [0, 0]] z + [[G], [0]] u`, which is
//! discretized exactly under a zero-order hold over `dt` by the matrix exponential of the
//! augmented matrix `exp([[A_c, B_c], [0, 0]] dt) = [[A, B], [0, I]]`.
//!
//! With the input map `w = [v, v tan δ / ℓ]` the Jacobian in `w` is `G ∂u/∂w` (chain rule through
//! `δ = atan(ℓ w₂ / w₁)`), which needs `v₀ ≠ 0`.
use crate::model::inverse_input_map_jacobian;
use crate::{Feature, InputMap, KoopmanError, KoopmanModel, ModelKind, Observables, Provenance};
use nalgebra::{DMatrix, Matrix3, Matrix3x2};
use sim::{BicycleParams, Input, State};

/// `f(x, u)`, `∂f/∂x` and `∂f/∂u` at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jacobians {
    /// `f(x₀, u₀)`.
    pub f0: State,
    /// `∂f/∂x` (3 × 3).
    pub fx: Matrix3<f64>,
    /// `∂f/∂u` (3 × 2), or `∂f/∂w` with the input map.
    pub fu: Matrix3x2<f64>,
}

/// The nominal continuous dynamics `f(x, u)` (no disturbance).
pub fn dynamics(p: &BicycleParams, x: &State, u: &Input) -> State {
    sim::plant::derivative(p, x, u, &State::zeros())
}

/// Analytic Jacobians of the bicycle at `(x, u)`.
pub fn jacobians(p: &BicycleParams, x: &State, u: &Input) -> Jacobians {
    let (v, delta) = (u[0], u[1]);
    let (l, r, k) = (p.wheelbase, p.rear_axle_distance, p.understeer_gain);
    let t = delta.tan();
    let sec2 = 1.0 + t * t;
    let beta = p.slip_angle(delta);
    // β' = (r sec²δ / ℓ) / (1 + (r tan δ / ℓ)²)
    let dbeta = (r * sec2 / l) / (1.0 + (r * t / l).powi(2));
    let (s, c) = (x[2] + beta).sin_cos();
    // yaw rate = v h(δ) / (ℓ (1 + K v²)), h = cos β tan δ
    let h = beta.cos() * t;
    let dh = -beta.sin() * dbeta * t + beta.cos() * sec2;
    let den = l * (1.0 + k * v * v);
    let fx = Matrix3::new(0.0, 0.0, -v * s, 0.0, 0.0, v * c, 0.0, 0.0, 0.0);
    let fu = Matrix3x2::new(
        c,
        -v * s * dbeta,
        s,
        v * c * dbeta,
        h * (1.0 - k * v * v) / (l * (1.0 + k * v * v).powi(2)),
        v * dh / den,
    );
    Jacobians {
        f0: dynamics(p, x, u),
        fx,
        fu,
    }
}

/// Where and how to linearize.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearizationConfig {
    /// Operating state `x₀` (the paper linearizes at its start, the origin).
    pub x0: State,
    /// Operating input `u₀ = [v₀, δ₀]` (physical, also with the input map).
    pub u0: Input,
    /// Sample time (s).
    pub dt: f64,
    /// The model the controller believes ([`BicycleParams::nominal`]).
    pub params: BicycleParams,
    /// Use the input map `w = [v, v tan δ / ℓ]` (with the nominal wheelbase).
    pub input_map: bool,
}

impl Default for LinearizationConfig {
    fn default() -> Self {
        Self {
            x0: State::zeros(),
            u0: Input::new(0.7, 0.0),
            dt: 0.02,
            params: BicycleParams::nominal(),
            input_map: false,
        }
    }
}

impl LinearizationConfig {
    /// Checks finiteness, `dt > 0` and, with the input map, `|v₀| > 1e-6`.
    pub fn validate(&self) -> Result<(), KoopmanError> {
        let bad = |field: &str, value: String, allowed: &str| KoopmanError::InvalidConfig {
            field: field.into(),
            value,
            allowed: allowed.into(),
        };
        if self.x0.iter().any(|v| !v.is_finite()) {
            return Err(bad("x0", format!("{:?}", self.x0.as_slice()), "finite"));
        }
        if self.u0.iter().any(|v| !v.is_finite()) || self.u0[1].abs() >= std::f64::consts::FRAC_PI_2
        {
            return Err(bad(
                "u0",
                format!("{:?}", self.u0.as_slice()),
                "finite, |δ₀| < π/2",
            ));
        }
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 10.0) {
            return Err(bad("dt", self.dt.to_string(), "(0, 10] s"));
        }
        if self.input_map && self.u0[0].abs() < 1e-6 {
            return Err(bad(
                "u0",
                format!("v₀ = {}", self.u0[0]),
                "|v₀| > 1e-6 with the input map",
            ));
        }
        self.params
            .validate("params")
            .map_err(|e| bad("params", e.to_string(), "valid bicycle parameters"))
    }
}

/// The locally linearized model with `z = [X, Y, θ, 1]`, `C = [I 0]`.
pub fn linearize(config: &LinearizationConfig) -> Result<KoopmanModel, KoopmanError> {
    config.validate()?;
    let p = &config.params;
    let jac = jacobians(p, &config.x0, &config.u0);
    let (input_map, w0, g) = if config.input_map {
        let map = InputMap::speed_yaw_rate(p);
        let w0 = map.to_model(&config.u0);
        (
            map,
            w0,
            jac.fu * inverse_input_map_jacobian(p.wheelbase, &w0),
        )
    } else {
        (InputMap::Identity, config.u0, jac.fu)
    };
    let affine = jac.f0 - jac.fx * config.x0 - g * w0;
    // augmented continuous matrix [[A_c, B_c], [0, 0]] over (z, w): 6 × 6
    let mut m = DMatrix::zeros(6, 6);
    m.view_mut((0, 0), (3, 3)).copy_from(&jac.fx);
    m.view_mut((0, 3), (3, 1)).copy_from(&affine);
    m.view_mut((0, 4), (3, 2)).copy_from(&g);
    let e = (m * config.dt).exp();
    let mut a = e.view((0, 0), (4, 4)).into_owned();
    let mut b = e.view((0, 4), (4, 2)).into_owned();
    // the constant stays 1 exactly
    a.row_mut(3).fill(0.0);
    a[(3, 3)] = 1.0;
    b.row_mut(3).fill(0.0);
    let mut c = DMatrix::zeros(3, 4);
    c.view_mut((0, 0), (3, 3)).fill_with_identity();
    let provenance = Provenance::from([
        ("method".to_string(), "linearized".to_string()),
        ("x0".to_string(), format!("{:?}", config.x0.as_slice())),
        ("u0".to_string(), format!("{:?}", config.u0.as_slice())),
        ("params".to_string(), format!("{:?}", config.params)),
        (
            "discretization".to_string(),
            "exact zero-order hold (matrix exponential)".to_string(),
        ),
    ]);
    let model = KoopmanModel {
        kind: ModelKind::Linearized,
        input_map,
        observables: Observables::Dictionary(vec![
            Feature::State { index: 0 },
            Feature::State { index: 1 },
            Feature::State { index: 2 },
            Feature::Constant,
        ]),
        a,
        b,
        n: Vec::new(),
        c,
        decoder: None,
        dt: config.dt,
        provenance,
    };
    model.validate()?;
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    fn points() -> Vec<(State, Input)> {
        vec![
            (State::new(0.0, 0.0, 0.0), Input::new(0.7, 0.0)),
            (State::new(1.0, -2.0, 0.9), Input::new(1.1, 0.3)),
            (State::new(-3.0, 4.0, -2.5), Input::new(-0.4, -0.45)),
            (State::new(0.5, 0.5, 3.0), Input::new(0.2, 0.1)),
        ]
    }

    fn params() -> Vec<BicycleParams> {
        vec![BicycleParams::nominal(), BicycleParams::plant()]
    }

    #[test]
    fn jacobians_match_central_differences() {
        let h = 1e-6;
        for p in params() {
            for (x, u) in points() {
                let j = jacobians(&p, &x, &u);
                assert!((j.f0 - dynamics(&p, &x, &u)).norm() < 1e-15);
                for i in 0..3 {
                    let mut e = State::zeros();
                    e[i] = h;
                    let fd = (dynamics(&p, &(x + e), &u) - dynamics(&p, &(x - e), &u)) / (2.0 * h);
                    assert!(
                        (fd - j.fx.column(i)).norm() < 1e-8,
                        "fx col {i}: {fd} vs {}",
                        j.fx.column(i)
                    );
                }
                for i in 0..2 {
                    let mut e = Input::zeros();
                    e[i] = h;
                    let fd = (dynamics(&p, &x, &(u + e)) - dynamics(&p, &x, &(u - e))) / (2.0 * h);
                    assert!(
                        (fd - j.fu.column(i)).norm() < 1e-8,
                        "fu col {i}: {fd} vs {}",
                        j.fu.column(i)
                    );
                }
            }
        }
    }

    #[test]
    fn input_map_jacobian_matches_central_differences() {
        let p = BicycleParams::nominal();
        let map = InputMap::speed_yaw_rate(&p);
        let h = 1e-6;
        for (x, u) in points() {
            let w = map.to_model(&u);
            let f = |w: &Vector2<f64>| dynamics(&p, &x, &map.to_physical(w, 0.0, 1e-9));
            let g = jacobians(&p, &x, &u).fu * inverse_input_map_jacobian(p.wheelbase, &w);
            for i in 0..2 {
                let mut e = Vector2::zeros();
                e[i] = h;
                let fd = (f(&(w + e)) - f(&(w - e))) / (2.0 * h);
                assert!(
                    (fd - g.column(i)).norm() < 1e-7,
                    "col {i}: {fd} vs {}",
                    g.column(i)
                );
            }
        }
    }

    /// The discrete model is the exact ZOH solution of the affine ODE: compare with a fine RK4
    /// integration of `ẋ = f₀ + F (x − x₀) + G (u − u₀)`.
    #[test]
    fn discretization_is_the_zero_order_hold_of_the_affine_model() {
        let p = BicycleParams::nominal();
        for input_map in [false, true] {
            for (x0, u0) in points() {
                let cfg = LinearizationConfig {
                    x0,
                    u0,
                    dt: 0.1,
                    params: p,
                    input_map,
                };
                let model = linearize(&cfg).unwrap();
                let j = jacobians(&p, &x0, &u0);
                let x = State::new(x0[0] + 0.3, x0[1] - 0.2, x0[2] + 0.25);
                let u = Input::new(u0[0] + 0.2, u0[1] - 0.05);
                let w = model.model_input(&u);
                let (g, w0) = if input_map {
                    let w0 = model.model_input(&u0);
                    (j.fu * inverse_input_map_jacobian(p.wheelbase, &w0), w0)
                } else {
                    (j.fu, u0)
                };
                let f = |x: &State| j.f0 + j.fx * (x - x0) + g * (w - w0);
                let n = 1000;
                let h = cfg.dt / n as f64;
                let mut y = x;
                for _ in 0..n {
                    let k1 = f(&y);
                    let k2 = f(&(y + k1 * (h / 2.0)));
                    let k3 = f(&(y + k2 * (h / 2.0)));
                    let k4 = f(&(y + k3 * h));
                    y += (k1 + 2.0 * k2 + 2.0 * k3 + k4) * (h / 6.0);
                }
                let pred = model.output(&model.step(&model.lift(&x), &w));
                assert!((pred - y).norm() < 1e-12, "{pred} vs {y}");
            }
        }
    }

    #[test]
    fn one_step_at_the_operating_point_matches_the_nonlinear_model() {
        let p = BicycleParams::nominal();
        let (x0, u0) = (State::new(1.0, 2.0, 0.4), Input::new(0.8, 0.2));
        let dt = 0.02;
        let model = linearize(&LinearizationConfig {
            x0,
            u0,
            dt,
            params: p,
            input_map: false,
        })
        .unwrap();
        let truth = sim::plant::integrate(&p, &x0, &u0, &State::zeros(), dt, 50);
        let pred = model.output(&model.step(&model.lift(&x0), &u0));
        // second-order error in dt from the heading's rotation over the step
        assert!((pred - truth).norm() < 0.5 * dt * dt, "{pred} vs {truth}");
        assert_eq!(
            model.a.row(3).iter().copied().collect::<Vec<_>>(),
            vec![0.0, 0.0, 0.0, 1.0]
        );
    }

    #[test]
    fn bad_operating_points_are_refused() {
        let mut c = LinearizationConfig::default();
        c.u0[0] = 0.0;
        c.input_map = true;
        assert!(
            matches!(linearize(&c), Err(KoopmanError::InvalidConfig { field, .. }) if field == "u0")
        );
        let c = LinearizationConfig {
            dt: -1.0,
            ..Default::default()
        };
        assert!(
            matches!(linearize(&c), Err(KoopmanError::InvalidConfig { field, .. }) if field == "dt")
        );
        let c = LinearizationConfig {
            x0: State::new(f64::NAN, 0.0, 0.0),
            ..Default::default()
        };
        assert!(linearize(&c).is_err());
    }
}
