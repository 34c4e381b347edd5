//! The controller's model of the actuation (docs/design.md#actuation): the commands in flight
//! of a delay of `d` steps, the actuators' first-order lag and rate limit, and the two things a
//! controller does with them. Pure: no I/O, nothing allocated.
//!
//! The robot it models (SPEC §4b, [`sim::Robot`]), per step k, with `α = 1 − exp(−Ts/τ)` per
//! input (v, δ):
//!
//! ```text
//! target_k = sat(u_{k−d})                                  the command sent d steps ago
//! a_{k+1}  = a_k + clip(α ⊙ (target_k − a_k), ± rate · Ts)
//! x_{k+1}  = F(x_k, a_{k+1})
//! ```
//!
//! * [`Actuation::predict`]: from the measured `x_k` and the actuators' `a_k`, the `d`
//!   commands in flight `u_{k−d} … u_{k−1}` through the filter and the prediction model give
//!   `x_{k+d}` and `a_{k+d}`: the state and actuators a command sent now starts from.
//! * [`Actuation::command`]: the inverse filter. The command `u_k` becomes the target at
//!   `k + d` and moves the actuators to `a_{k+d+1}`; to make them reach a planned `w`,
//!   `u = a + (w − a)/α` with `w − a` first clipped to `± rate · Ts` (beyond it the rate clip
//!   would cut the step anyway), then clipped to the input box.
//!
//! The estimate `a_k` comes from the module's own filter of the commands sent
//! ([`Actuation::sent`]), replaced by the robot's reported `v, δ` when the caller has them
//! ([`Actuation::measure`]). With `d = 0`, `τ = 0` and no rate limit every map is the identity
//! bit for bit: [`Actuation::predict`] returns `x_k`, [`Actuation::command`] returns `w`.
use crate::MpcError;
use crate::error::{check_positive, check_range};
use serde::{Deserialize, Serialize};
use sim::actuators::lag_gain;
use sim::delay::{CommandDelay, MAX_DELAY};
use sim::{Input, InputLimits, State};

/// `[controller.actuation]`: what the controller knows of the robot's actuation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuationConfig {
    /// Command delay `d` (steps, `0 ..= 5`): the command sent at step k is the actuators'
    /// target at step k + d.
    pub delay_steps: usize,
    /// Time constants `τ = [τ_v, τ_δ]` (s) of the actuators' first-order lags; 0 acts at once.
    pub tau: [f64; 2],
    /// Rate limits `[dv/dt, dδ/dt]` (m/s², rad/s) of the actuators; none when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate: Option<[f64; 2]>,
}

impl Default for ActuationConfig {
    /// No delay, no lag, no rate limit: the actuators of the ideal plant.
    fn default() -> Self {
        Self {
            delay_steps: 0,
            tau: [0.0; 2],
            rate: None,
        }
    }
}

impl ActuationConfig {
    /// The actuation of the simulated robot's parts (`sim::RobotParts`): its delay, lags and
    /// rate limits.
    pub fn from_robot(parts: &sim::RobotParts) -> Self {
        Self {
            delay_steps: parts.delay,
            tau: parts.actuators.time_constant,
            rate: parts.actuators.rate_limit,
        }
    }

    /// True when it models nothing (no delay, no lag, no rate limit).
    pub fn is_ideal(&self) -> bool {
        *self == Self::default()
    }

    /// Checks `delay_steps ∈ 0 ..= 5`, `tau ∈ [0, 10]` s, `rate ∈ (0, 1000]`, naming the
    /// field (`actuation.tau[1] (delta)`).
    pub fn validate(&self) -> Result<(), MpcError> {
        if self.delay_steps > MAX_DELAY {
            return Err(MpcError::invalid(
                "actuation.delay_steps",
                self.delay_steps,
                format!("0 ..= {MAX_DELAY}"),
            ));
        }
        for (i, name) in ["v", "delta"].iter().enumerate() {
            check_range(
                &format!("actuation.tau[{i}] ({name})"),
                self.tau[i],
                0.0,
                10.0,
            )?;
            if let Some(r) = self.rate {
                check_positive(&format!("actuation.rate[{i}] ({name})"), r[i], 1000.0)?;
            }
        }
        Ok(())
    }
}

/// The actuation model's state: the commands in flight and the actuators' estimate `a_k`
/// (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    alpha: [f64; 2],
    max_step: [f64; 2],
    limits: InputLimits,
    in_flight: CommandDelay,
    value: Input,
}

impl Actuation {
    /// The model of `config` sampled at `ts`, with the input box `limits`; the robot standing
    /// still (actuators and commands in flight at zero).
    pub fn new(config: &ActuationConfig, ts: f64, limits: InputLimits) -> Self {
        Self {
            alpha: config.tau.map(|tau| lag_gain(ts, tau)),
            max_step: match config.rate {
                Some(r) => [r[0] * ts, r[1] * ts],
                None => [f64::INFINITY; 2],
            },
            limits,
            in_flight: CommandDelay::new(config.delay_steps, Input::zeros()),
            value: Input::zeros(),
        }
    }

    /// Forgets the commands in flight and the estimate: the robot standing still.
    pub fn reset(&mut self) {
        self.in_flight = CommandDelay::new(self.in_flight.steps(), Input::zeros());
        self.value = Input::zeros();
    }

    /// The delay `d` (steps).
    pub fn delay_steps(&self) -> usize {
        self.in_flight.steps()
    }

    /// `α` per input.
    pub fn alpha(&self) -> [f64; 2] {
        self.alpha
    }

    /// The largest actuator step `rate · Ts` per input (infinite without a rate limit).
    pub fn max_step(&self) -> [f64; 2] {
        self.max_step
    }

    /// The actuators' estimate `a_k`.
    pub fn value(&self) -> Input {
        self.value
    }

    /// The commands in flight `u_{k−d} … u_{k−1}`, oldest (the next target) first.
    pub fn in_flight(&self) -> impl Iterator<Item = Input> + '_ {
        self.in_flight.in_flight()
    }

    /// The robot reported its actuators `a_k` (wheel and steering encoders): they replace the
    /// estimate. Non-finite values are ignored.
    pub fn measure(&mut self, a: &Input) {
        if a.iter().all(|v| v.is_finite()) {
            self.value = *a;
        }
    }

    /// One step of the actuators from `a` towards `target` (saturated to the box):
    /// `a + clip(α ⊙ (sat(target) − a), ± rate · Ts)`; a step neither lagged nor clipped lands
    /// on the target exactly (as the plant's).
    pub fn filter(&self, a: &Input, target: &Input) -> Input {
        let target = self.limits.clamp(target);
        let mut next = *a;
        for i in 0..2 {
            let full = target[i] - a[i];
            let step = (self.alpha[i] * full).clamp(-self.max_step[i], self.max_step[i]);
            next[i] = if self.alpha[i] == 1.0 && step == full {
                target[i]
            } else {
                a[i] + step
            };
        }
        next
    }

    /// The actuators' value `a_{k+1}` that drives the plant over the present step when the
    /// command `u` is sent now: the oldest command in flight reaches the actuators (`u` itself
    /// without a delay).
    pub fn acting(&self, u: &Input) -> Input {
        let target = self.in_flight.in_flight().next().unwrap_or(*u);
        self.filter(&self.value, &target)
    }

    /// `x_{k+d}` and `a_{k+d}` from the measured `x_k`: the commands in flight through the
    /// filter, each new actuator value held over one step of the prediction model `step(x, a)`
    /// (robot units). Without a delay, `(x, a_k)` unchanged.
    pub fn predict<F>(&self, x: &State, mut step: F) -> (State, Input)
    where
        F: FnMut(&State, &Input) -> State,
    {
        let (mut x, mut a) = (*x, self.value);
        for u in self.in_flight.in_flight() {
            a = self.filter(&a, &u);
            x = step(&x, &a);
        }
        (x, a)
    }

    /// The reachable next value: `a + clip(w − a, ± rate · Ts)` per input, and in the box.
    pub fn reachable(&self, a: &Input, w: &Input) -> Input {
        let mut r = *w;
        for i in 0..2 {
            if (w[i] - a[i]).abs() > self.max_step[i] {
                r[i] = a[i] + (w[i] - a[i]).clamp(-self.max_step[i], self.max_step[i]);
            }
        }
        self.limits.clamp(&r)
    }

    /// The inverse filter: the command that moves the actuators from `a` (their value when
    /// it arrives, `a_{k+d}`) to the planned `w` at the next step,
    /// `u = a + (w' − a)/α`, `w'` the reachable part of `w` ([`Actuation::reachable`]),
    /// clipped to the input box. Exactly `w'` where `α = 1`.
    pub fn command(&self, a: &Input, w: &Input) -> Input {
        let w = self.reachable(a, w);
        let mut u = w;
        for i in 0..2 {
            if self.alpha[i] != 1.0 {
                u[i] = a[i] + (w[i] - a[i]) / self.alpha[i];
            }
        }
        self.limits.clamp(&u)
    }

    /// The command `u` was sent: it joins the commands in flight, and the estimate steps to
    /// `a_{k+1}` ([`Actuation::acting`]).
    pub fn sent(&mut self, u: &Input) {
        self.value = self.acting(u);
        self.in_flight.push(*u);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim::actuators::{ActuatorConfig, Actuators};

    const TS: f64 = 0.05;
    /// 1 − e^(−0.25), 1 − e^(−0.5)
    const A_V: f64 = 0.221_199_216_928_595;
    const A_D: f64 = 0.393_469_340_287_367;

    fn realistic() -> ActuationConfig {
        ActuationConfig {
            delay_steps: 1,
            tau: [0.2, 0.1],
            rate: Some([2.0, 2.0]),
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-14
    }

    #[test]
    fn the_filter_is_the_plants_by_hand() {
        let m = Actuation::new(&realistic(), TS, InputLimits::default());
        assert!(close(m.alpha()[0], A_V) && close(m.alpha()[1], A_D));
        // v: α · 1 = 0.221 > 0.1: clipped; δ: α · 0.2 = 0.0787 < 0.1: the lag alone
        let a = m.filter(&Input::zeros(), &Input::new(1.0, 0.2));
        assert_eq!(a[0], 0.1);
        assert!(close(a[1], 0.2 * A_D));
        // the same as the simulated robot's actuators, step after step
        let plant = ActuatorConfig {
            time_constant: [0.2, 0.1],
            rate_limit: Some([2.0, 2.0]),
        };
        let mut sim = Actuators::new(&plant, TS, Input::zeros());
        let mut ours = Input::zeros();
        for k in 0..40 {
            let target = Input::new((0.3 * k as f64).sin(), 0.4 * (0.2 * k as f64).cos());
            ours = m.filter(&ours, &target);
            assert_eq!(ours, sim.step(&target), "step {k}");
        }
    }

    #[test]
    fn the_queue_holds_the_last_d_commands_and_the_estimate_follows_them() {
        let config = ActuationConfig {
            delay_steps: 2,
            tau: [0.2, 0.1],
            rate: None,
        };
        let mut m = Actuation::new(&config, TS, InputLimits::default());
        let (u1, u2, u3) = (
            Input::new(1.0, 0.1),
            Input::new(0.5, -0.2),
            Input::new(0.8, 0.0),
        );
        m.sent(&u1);
        // u1 is in flight: the actuators saw the zero command
        assert_eq!(m.value(), Input::zeros());
        m.sent(&u2);
        assert_eq!(m.in_flight().collect::<Vec<_>>(), vec![u1, u2]);
        assert_eq!(m.value(), Input::zeros());
        // u1 arrives while u3 is sent: a = α ⊙ u1
        assert!(close(m.acting(&u3)[0], A_V) && close(m.acting(&u3)[1], 0.1 * A_D));
        m.sent(&u3);
        assert!(close(m.value()[0], A_V) && close(m.value()[1], 0.1 * A_D));
        assert_eq!(m.in_flight().collect::<Vec<_>>(), vec![u2, u3]);
        // a reported value replaces the estimate
        m.measure(&Input::new(0.3, 0.05));
        assert_eq!(m.value(), Input::new(0.3, 0.05));
        m.measure(&Input::new(f64::NAN, 0.0));
        assert_eq!(m.value(), Input::new(0.3, 0.05));
        m.reset();
        assert_eq!(m.value(), Input::zeros());
        assert!(m.in_flight().all(|u| u == Input::zeros()));
    }

    #[test]
    fn predict_runs_the_commands_in_flight_through_the_filter_and_the_model() {
        let config = ActuationConfig {
            delay_steps: 2,
            tau: [0.2, 0.0],
            rate: None,
        };
        let mut m = Actuation::new(&config, TS, InputLimits::default());
        m.measure(&Input::new(1.0, 0.1));
        m.sent(&Input::new(1.2, 0.3));
        // the estimate moved towards the zero command that was in flight
        let a1 = Input::new(1.0 - A_V, 0.0);
        assert!(close(m.value()[0], a1[0]) && m.value()[1] == 0.0);
        m.sent(&Input::new(1.4, -0.2));
        let a2 = Input::new(a1[0] + A_V * (0.0 - a1[0]), 0.0);
        assert!(close(m.value()[0], a2[0]));
        // a model that moves X by v Ts and Y by δ
        let step = |x: &State, a: &Input| State::new(x[0] + a[0] * TS, x[1] + a[1], x[2]);
        let (x, a) = m.predict(&State::new(1.0, 2.0, 3.0), step);
        // in flight: (1.2, 0.3), then (1.4, −0.2)
        let b1 = a2[0] + A_V * (1.2 - a2[0]);
        let b2 = b1 + A_V * (1.4 - b1);
        assert!(close(a[0], b2) && a[1] == -0.2);
        assert!(close(x[0], 1.0 + (b1 + b2) * TS));
        assert!(close(x[1], 2.0 + 0.3 - 0.2));
        assert_eq!(x[2], 3.0);
    }

    #[test]
    fn the_inverse_filter_reaches_the_planned_value() {
        let m = Actuation::new(&realistic(), TS, InputLimits::default());
        let a = Input::new(0.9, 0.1);
        // reachable within the rate: u = a + (w − a)/α, and the filter lands on w
        let w = Input::new(0.95, 0.13);
        let u = m.command(&a, &w);
        assert!(close(u[0], 0.9 + 0.05 / A_V) && close(u[1], 0.1 + 0.03 / A_D));
        let next = m.filter(&a, &u);
        assert!(close(next[0], w[0]) && close(next[1], w[1]));
        // beyond the rate: w − a clipped to ± 0.1 first
        let u = m.command(&a, &Input::new(1.5, -0.3));
        assert!(close(u[0], 0.9 + 0.1 / A_V) && close(u[1], 0.1 - 0.1 / A_D));
        let next = m.filter(&a, &u);
        assert!(close(next[0], 1.0) && close(next[1], 0.0));
        // a target outside the box saturates (v_max = 1.5) before the lag
        let next = m.filter(&Input::new(1.45, 0.0), &Input::new(2.0, 0.0));
        assert!(close(next[0], 1.45 + A_V * 0.05));
        // and into the box: v_max, δ_max
        let limits = InputLimits::default();
        let u = m.command(&Input::new(limits.v_max, 0.0), &Input::new(10.0, 0.0));
        assert_eq!(u[0], limits.v_max);
    }

    #[test]
    fn no_delay_and_no_lag_is_the_identity_bit_for_bit() {
        let mut m = Actuation::new(&ActuationConfig::default(), TS, InputLimits::default());
        let x = State::new(0.1, 0.2, 0.3);
        let w = Input::new(1.0 / 3.0, -0.123_456_789);
        let (xp, _) = m.predict(&x, |_, _| panic!("no command in flight"));
        assert_eq!(xp, x);
        assert_eq!(m.command(&Input::new(0.7, 0.2), &w), w);
        assert_eq!(m.acting(&w), w);
        m.sent(&w);
        assert_eq!(m.value(), w);
        assert!(ActuationConfig::default().is_ideal());
    }

    #[test]
    fn bad_values_name_the_field() {
        let mut c = realistic();
        c.delay_steps = 6;
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("actuation.delay_steps") && e.contains("0 ..= 5"),
            "{e}"
        );
        let mut c = realistic();
        c.tau[1] = -0.1;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("actuation.tau[1]"), "{e}");
        let mut c = realistic();
        c.rate = Some([0.0, 1.0]);
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("actuation.rate[0]"), "{e}");
        assert!(realistic().validate().is_ok());
        let parts = sim::RobotPreset::Realistic.parts();
        assert_eq!(ActuationConfig::from_robot(&parts), realistic());
    }
}
