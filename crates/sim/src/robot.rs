//! The simulated robot as a real one is (docs/design.md#a-realistic-robot): the plant of
//! [`crate::plant`] behind a command delay ([`crate::delay`]), lagging and rate-limited
//! actuators ([`crate::actuators`]) and a noisy pose measurement ([`crate::measurement`]).
//! Per control step k:
//!
//! ```text
//! target_k = sat(u_{k−d} + d_u(t_k))                 the command sent d steps ago, saturated
//! a_{k+1}  = a_k + clip(α ⊙ (target_k − a_k), ± rate · Ts)
//! x_{k+1}  = F(x_k, a_{k+1})                          a_{k+1} held over the step
//! y_{k+1}  = x_{k+1} + noise (heading wrapped or not), reported with v, δ = a_{k+1}
//! ```
//!
//! Every part is off by default, and then [`Robot::step`] is [`Plant::step`] bit for bit.
use crate::actuators::Actuators;
use crate::delay::CommandDelay;
use crate::measurement::Measurement;
use crate::robot_parts::RobotParts;
use crate::{Input, Plant, State};

/// The simulated robot: the true state, its actuators, the commands in flight and the last
/// measurement.
#[derive(Debug, Clone)]
pub struct Robot {
    plant: Plant,
    parts: RobotParts,
    x: State,
    measured: State,
    measurement: Measurement,
    delay: CommandDelay,
    actuators: Actuators,
}

impl Robot {
    /// The robot of `plant`'s configuration (its imperfections and `seed`) at `x0`, standing
    /// still (actuators and commands in flight at zero); the first measurement is taken.
    pub fn new(plant: Plant, x0: State) -> Self {
        let config = plant.config();
        let parts = config.robot_parts();
        let mut measurement = Measurement::new(parts.measurement, config.seed);
        let measured = measurement.measure(&x0);
        Self {
            delay: CommandDelay::new(parts.delay, Input::zeros()),
            actuators: Actuators::new(&parts.actuators, plant.dt(), Input::zeros()),
            plant,
            parts,
            x: x0,
            measured,
            measurement,
        }
    }

    /// The plant (true parameters, limits, disturbance).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The imperfections.
    pub fn parts(&self) -> &RobotParts {
        &self.parts
    }

    /// The true state `x_k`.
    pub fn state(&self) -> State {
        self.x
    }

    /// The reported pose `y_k`.
    pub fn measured(&self) -> State {
        self.measured
    }

    /// The actuators' value `a_k` (the reported `v, δ`: what drove the last step).
    pub fn actuators(&self) -> Input {
        self.actuators.value()
    }

    /// The commands sent but not yet arrived, oldest first (`d` of them).
    pub fn in_flight(&self) -> impl Iterator<Item = Input> + '_ {
        self.delay.in_flight()
    }

    /// Sends the command `u` at step k (time `t`) and advances to k + 1; returns the true
    /// state `x_{k+1}` (the measurement of it is [`Robot::measured`]).
    pub fn step(&mut self, u: &Input, t: f64) -> State {
        let arrived = self.delay.push(*u);
        let target = self.plant.applied_input(&arrived, t);
        let a = self.actuators.step(&target);
        self.x = self.plant.step_applied(&self.x, &a, t);
        self.measured = self.measurement.measure(&self.x);
        self.x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot_parts::RobotPreset;
    use crate::{DisturbanceConfig, PlantConfig};

    fn plant(config: PlantConfig) -> Plant {
        Plant::new(config, 0.05)
            .unwrap()
            .with_disturbance(DisturbanceConfig::paper(3).build().unwrap())
    }

    #[test]
    fn the_default_robot_is_todays_plant_bit_for_bit() {
        let p = plant(PlantConfig::default());
        let mut robot = Robot::new(p.clone(), State::new(0.1, -0.2, 3.0));
        let mut x = robot.state();
        for k in 0..300 {
            let t = k as f64 * 0.05;
            // commands inside and outside the box
            let u = Input::new(2.0 * (0.1 * k as f64).sin(), 0.9 * (0.07 * k as f64).cos());
            assert_eq!(robot.measured(), x);
            let next = robot.step(&u, t);
            let expected = p.step(&x, &u, t);
            assert_eq!(next, expected, "step {k}");
            assert_eq!(robot.actuators(), p.applied_input(&u, t));
            x = expected;
        }
    }

    #[test]
    fn the_realistic_robot_delays_lags_and_measures() {
        let config = PlantConfig {
            robot: Some(RobotPreset::Realistic),
            seed: 4,
            ..PlantConfig::default()
        };
        let p = Plant::new(config, 0.05).unwrap();
        let mut robot = Robot::new(p.clone(), State::zeros());
        assert_eq!(robot.parts().delay, 1);
        // step 0: the command of step 0 is in flight, the actuators stay at rest
        let u = Input::new(1.0, 0.2);
        let x1 = robot.step(&u, 0.0);
        assert_eq!(x1, State::zeros());
        assert_eq!(robot.actuators(), Input::zeros());
        assert_eq!(robot.in_flight().collect::<Vec<_>>(), vec![u]);
        // step 1: it arrives; v is rate limited to 2 · 0.05, δ lags with α = 1 − e^(−0.5)
        let x2 = robot.step(&u, 0.05);
        let a = robot.actuators();
        assert_eq!(a[0], 0.1);
        assert!((a[1] - 0.2 * (1.0 - (-0.5f64).exp())).abs() < 1e-15);
        assert_eq!(x2, p.step_applied(&x1, &a, 0.05));
        // the measurement: noisy and wrapped, seeded
        let y = robot.measured();
        assert!(y != x2 && (y - x2).norm() < 0.1);
        let mut again = Robot::new(p, State::zeros());
        again.step(&u, 0.0);
        again.step(&u, 0.05);
        assert_eq!(again.measured(), y);
    }

    #[test]
    fn a_table_replaces_the_presets_part() {
        let config = PlantConfig {
            robot: Some(RobotPreset::Realistic),
            delay: Some(3),
            ..PlantConfig::default()
        };
        let parts = config.robot_parts();
        assert_eq!(parts.delay, 3);
        assert_eq!(
            parts.measurement,
            RobotPreset::Realistic.parts().measurement
        );
        assert!(PlantConfig::default().robot_parts().is_ideal());
        assert!(RobotPreset::Ideal.parts().is_ideal());
        assert_eq!(
            RobotPreset::from_name("realistic").unwrap(),
            RobotPreset::Realistic
        );
        let e = RobotPreset::from_name("real").unwrap_err().to_string();
        assert!(e.contains("plant.robot") && e.contains("realistic"), "{e}");
    }
}
