//! The kinematic bicycle of docs/design.md#plant and its RK4 integration.
//!
//! Continuous dynamics, with slip `β = atan(ℓr tan δ / ℓ)`:
//!
//! ```text
//! Ẋ = v cos(θ + β),   Ẏ = v sin(θ + β),   θ̇ = v cos β tan δ / (ℓ (1 + K v²))
//! ```
//!
//! The paper's discrete model `x(k+1) = f(x(k), u(k))` (eq. 1) is one zero-order-hold step of
//! these equations over `dt`, integrated with classic RK4 on `substeps` equal sub-steps.
use crate::actuators::ActuatorConfig;
use crate::error::{check_positive, check_range};
use crate::measurement::MeasurementConfig;
use crate::robot_parts::{RobotParts, RobotPreset};
use crate::{BicycleParams, Disturbance, Input, InputLimits, SimError, State};
use serde::{Deserialize, Serialize};

/// Time derivative `ẋ = f_c(x, u) + d_x` of the bicycle, with an additive disturbance
/// `d_x` on `[Ẋ, Ẏ, θ̇]`.
pub fn derivative(params: &BicycleParams, x: &State, u: &Input, d_x: &State) -> State {
    let (v, delta) = (u[0], u[1]);
    let beta = params.slip_angle(delta);
    let psi = x[2] + beta;
    State::new(
        v * psi.cos() + d_x[0],
        v * psi.sin() + d_x[1],
        params.yaw_rate(v, delta) + d_x[2],
    )
}

/// One RK4 step of length `h` with the input and disturbance held constant.
pub fn rk4_step(params: &BicycleParams, x: &State, u: &Input, d_x: &State, h: f64) -> State {
    let k1 = derivative(params, x, u, d_x);
    let k2 = derivative(params, &(x + k1 * (0.5 * h)), u, d_x);
    let k3 = derivative(params, &(x + k2 * (0.5 * h)), u, d_x);
    let k4 = derivative(params, &(x + k3 * h), u, d_x);
    x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
}

/// Integrates over `dt` with `substeps` RK4 steps (zero-order hold on `u` and `d_x`).
pub fn integrate(
    params: &BicycleParams,
    x: &State,
    u: &Input,
    d_x: &State,
    dt: f64,
    substeps: usize,
) -> State {
    let h = dt / substeps as f64;
    let mut state = *x;
    for _ in 0..substeps {
        state = rk4_step(params, &state, u, d_x, h);
    }
    state
}

/// Configuration of the simulated robot: its dynamics and, all off by default, the
/// imperfections of a real one ([`crate::robot`]): a preset `robot`, whose parts the tables
/// `measurement`, `delay` and `actuators` replace one by one where given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// The robot's true parameters (hidden from the controller).
    pub params: BicycleParams,
    /// Actuator limits; inputs outside them saturate.
    pub limits: InputLimits,
    /// RK4 sub-steps per sample.
    pub substeps: usize,
    /// A preset of imperfections (`"ideal"`, `"realistic"`); none: ideal.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robot: Option<RobotPreset>,
    /// The pose measurement, replacing the preset's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub measurement: Option<MeasurementConfig>,
    /// The command delay (steps, 0 ..= 5), replacing the preset's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delay: Option<usize>,
    /// The actuators' lag and rate limit, replacing the preset's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actuators: Option<ActuatorConfig>,
    /// Seed of the measurement's noise and outliers.
    pub seed: u64,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            params: BicycleParams::plant(),
            limits: InputLimits::default(),
            substeps: 4,
            robot: None,
            measurement: None,
            delay: None,
            actuators: None,
            seed: 0,
        }
    }
}

impl PlantConfig {
    /// Checks the parameters, the limits, `substeps ∈ [1, 1000]` and the imperfections.
    pub fn validate(&self) -> Result<(), SimError> {
        self.params.validate("plant.params")?;
        self.limits.validate()?;
        check_range("plant.substeps", self.substeps as f64, 1.0, 1000.0)?;
        self.robot_parts().validate()
    }

    /// The imperfections: the preset's parts (none without a preset), each replaced by its
    /// table where one is given.
    pub fn robot_parts(&self) -> RobotParts {
        let preset = self.robot.unwrap_or(RobotPreset::Ideal).parts();
        RobotParts {
            measurement: self.measurement.unwrap_or(preset.measurement),
            delay: self.delay.unwrap_or(preset.delay),
            actuators: self.actuators.unwrap_or(preset.actuators),
        }
    }

    /// True when the robot has no imperfection (today's plant).
    pub fn is_ideal(&self) -> bool {
        self.robot_parts().is_ideal()
    }
}

/// The simulated robot: true parameters, saturation and an optional disturbance.
#[derive(Debug, Clone)]
pub struct Plant {
    config: PlantConfig,
    dt: f64,
    disturbance: Disturbance,
}

impl Plant {
    /// A plant sampled at `dt` seconds without disturbance.
    pub fn new(config: PlantConfig, dt: f64) -> Result<Self, SimError> {
        config.validate()?;
        check_positive("dt", dt, 10.0)?;
        Ok(Self {
            config,
            dt,
            disturbance: Disturbance::none(),
        })
    }

    /// Replaces the disturbance.
    pub fn with_disturbance(mut self, disturbance: Disturbance) -> Self {
        self.disturbance = disturbance;
        self
    }

    /// The configuration.
    pub fn config(&self) -> &PlantConfig {
        &self.config
    }

    /// The sample time (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The disturbance acting on the plant.
    pub fn disturbance(&self) -> &Disturbance {
        &self.disturbance
    }

    /// Advances from `x` at time `t` under the commanded input `u` for one sample `dt`.
    ///
    /// The command is first disturbed (input disturbance), then saturated to the limits; the
    /// state disturbance at `t` is held over the sample.
    ///
    /// These are the ideal dynamics: the imperfections of the configuration (delay, lag,
    /// measurement) are [`crate::Robot`]'s.
    pub fn step(&self, x: &State, u: &Input, t: f64) -> State {
        self.step_applied(x, &self.applied_input(u, t), t)
    }

    /// Advances from `x` at time `t` for one sample under the input `applied` that the wheels
    /// see (already disturbed and saturated), with the state disturbance at `t` held.
    pub fn step_applied(&self, x: &State, applied: &Input, t: f64) -> State {
        let d_x = self.disturbance.state_at(t);
        integrate(
            &self.config.params,
            x,
            applied,
            &d_x,
            self.dt,
            self.config.substeps,
        )
    }

    /// The input the wheels actually see for the command `u` at time `t`.
    pub fn applied_input(&self, u: &Input, t: f64) -> Input {
        self.config
            .limits
            .clamp(&(u + self.disturbance.input_at(t)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ideal() -> BicycleParams {
        BicycleParams {
            wheelbase: 0.5,
            rear_axle_distance: 0.0,
            understeer_gain: 0.0,
        }
    }

    #[test]
    fn straight_line_is_exact() {
        let p = BicycleParams::plant();
        let x0 = State::new(1.0, -2.0, 0.7);
        let u = Input::new(1.2, 0.0);
        let x = integrate(&p, &x0, &u, &State::zeros(), 2.0, 3);
        assert!((x[0] - (1.0 + 2.4 * 0.7f64.cos())).abs() < 1e-12);
        assert!((x[1] - (-2.0 + 2.4 * 0.7f64.sin())).abs() < 1e-12);
        assert!((x[2] - 0.7).abs() < 1e-15);
    }

    #[test]
    fn constant_steering_follows_circle_of_radius_l_over_tan_delta() {
        let p = ideal();
        let delta: f64 = 0.3;
        let radius = p.wheelbase / delta.tan();
        let u = Input::new(1.0, delta);
        let mut x = State::zeros();
        // the centre is to the left of the start, at (0, R)
        let mut max_dev: f64 = 0.0;
        for _ in 0..2000 {
            x = integrate(&p, &x, &u, &State::zeros(), 0.01, 2);
            let r = (x[0].powi(2) + (x[1] - radius).powi(2)).sqrt();
            max_dev = max_dev.max((r - radius).abs());
        }
        assert!(max_dev < 1e-9, "deviation from the circle {max_dev}");
        // yaw rate v/R: after 20 s the heading is 20/R
        assert!((x[2] - 20.0 / radius).abs() < 1e-9);
    }

    #[test]
    fn rk4_converges_with_fourth_order() {
        let p = BicycleParams::plant();
        let x0 = State::new(0.0, 0.0, 0.3);
        let u = Input::new(1.5, 0.5);
        let dx = State::new(0.05, -0.02, 0.01);
        let reference = integrate(&p, &x0, &u, &dx, 2.0, 4096);
        let err = |n| (integrate(&p, &x0, &u, &dx, 2.0, n) - reference).norm();
        let (e1, e2, e3) = (err(4), err(8), err(16));
        let order1 = (e1 / e2).log2();
        let order2 = (e2 / e3).log2();
        assert!(order1 > 3.7 && order1 < 4.3, "order {order1}");
        assert!(order2 > 3.7 && order2 < 4.3, "order {order2}");
    }

    #[test]
    fn plant_saturates_inputs() {
        let plant = Plant::new(PlantConfig::default(), 0.05).unwrap();
        let a = plant.step(&State::zeros(), &Input::new(5.0, 2.0), 0.0);
        let b = plant.step(&State::zeros(), &Input::new(1.5, 0.6), 0.0);
        assert_eq!(a, b);
    }

    #[test]
    fn bad_config_names_the_field() {
        let c = PlantConfig {
            substeps: 0,
            ..PlantConfig::default()
        };
        let e = Plant::new(c, 0.05).unwrap_err().to_string();
        assert!(e.contains("plant.substeps"), "{e}");
        let e = Plant::new(PlantConfig::default(), 0.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`dt`"), "{e}");
    }
}
