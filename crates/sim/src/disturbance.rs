//! Seeded additive disturbances on the state derivatives `[Ẋ, Ẏ, θ̇]` and on the inputs.
//!
//! A [`Disturbance`] is piecewise constant in time. The paper's scenario (§5.2) draws a random
//! constant at t = 0 and a new one at t = 9 s ("simulated attack"): [`DisturbanceScenario::Paper`].
use crate::error::{check_positive, check_range};
use crate::{Input, SimError, State};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Which disturbance acts on the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DisturbanceScenario {
    /// No disturbance.
    #[default]
    None,
    /// The paper's: a random constant from t = 0 that jumps to another at `jump_time`.
    Paper,
    /// A constant value, `state_amplitude` and `input_amplitude` themselves, from t = 0.
    Constant,
}

/// Configuration of the disturbance (one TOML table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DisturbanceConfig {
    /// Scenario.
    pub scenario: DisturbanceScenario,
    /// Bound of each component on `[Ẋ, Ẏ, θ̇]` (m/s, m/s, rad/s); random values are uniform in
    /// `±amplitude`.
    pub state_amplitude: [f64; 3],
    /// Bound of each component on the inputs `[v, δ]` (m/s, rad).
    pub input_amplitude: [f64; 2],
    /// Time of the jump of the paper's scenario (s).
    pub jump_time: f64,
    /// Seed of the random values.
    pub seed: u64,
}

impl Default for DisturbanceConfig {
    fn default() -> Self {
        Self {
            scenario: DisturbanceScenario::None,
            state_amplitude: [0.1, 0.1, 0.1],
            input_amplitude: [0.0, 0.0],
            jump_time: 9.0,
            seed: 7,
        }
    }
}

impl DisturbanceConfig {
    /// The paper's scenario with the default amplitudes and the given seed.
    pub fn paper(seed: u64) -> Self {
        Self {
            scenario: DisturbanceScenario::Paper,
            seed,
            ..Self::default()
        }
    }

    /// Checks amplitudes in `[0, 10]` and `jump_time ∈ (0, 1e6]`.
    pub fn validate(&self) -> Result<(), SimError> {
        for (i, a) in self.state_amplitude.iter().enumerate() {
            check_range(
                &format!("disturbance.state_amplitude[{i}]"),
                *a,
                -10.0,
                10.0,
            )?;
        }
        for (i, a) in self.input_amplitude.iter().enumerate() {
            check_range(
                &format!("disturbance.input_amplitude[{i}]"),
                *a,
                -10.0,
                10.0,
            )?;
        }
        check_positive("disturbance.jump_time", self.jump_time, 1e6)
    }

    /// Builds the disturbance this configuration describes.
    pub fn build(&self) -> Result<Disturbance, SimError> {
        self.validate()?;
        let sa = State::from(self.state_amplitude);
        let ia = Input::from(self.input_amplitude);
        Ok(match self.scenario {
            DisturbanceScenario::None => Disturbance::none(),
            DisturbanceScenario::Constant => Disturbance::constant(sa, ia),
            DisturbanceScenario::Paper => {
                let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
                let draw_state = |rng: &mut ChaCha8Rng| {
                    State::from_fn(|i, _| sa[i] * rng.random_range(-1.0..=1.0))
                };
                let s0 = draw_state(&mut rng);
                let s1 = draw_state(&mut rng);
                let draw_input = |rng: &mut ChaCha8Rng| {
                    Input::from_fn(|i, _| ia[i] * rng.random_range(-1.0..=1.0))
                };
                let i0 = draw_input(&mut rng);
                let i1 = draw_input(&mut rng);
                Disturbance {
                    segments: vec![
                        Segment {
                            start: f64::NEG_INFINITY,
                            state: s0,
                            input: i0,
                        },
                        Segment {
                            start: self.jump_time,
                            state: s1,
                            input: i1,
                        },
                    ],
                }
            }
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    start: f64,
    state: State,
    input: Input,
}

/// A piecewise-constant disturbance `d(t)` on the state derivatives and on the inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Disturbance {
    /// Segments sorted by start time; the first starts at −∞.
    segments: Vec<Segment>,
}

impl Disturbance {
    /// No disturbance.
    pub fn none() -> Self {
        Self::constant(State::zeros(), Input::zeros())
    }

    /// A constant disturbance.
    pub fn constant(state: State, input: Input) -> Self {
        Self {
            segments: vec![Segment {
                start: f64::NEG_INFINITY,
                state,
                input,
            }],
        }
    }

    /// Adds a jump at `start` (s) to new constant values; jumps must be added in time order.
    pub fn with_jump(mut self, start: f64, state: State, input: Input) -> Self {
        self.segments.push(Segment {
            start,
            state,
            input,
        });
        self
    }

    fn segment(&self, t: f64) -> &Segment {
        // few segments: a linear scan from the end is fastest
        self.segments
            .iter()
            .rev()
            .find(|s| t >= s.start)
            .unwrap_or(&self.segments[0])
    }

    /// Disturbance on `[Ẋ, Ẏ, θ̇]` at time `t`.
    pub fn state_at(&self, t: f64) -> State {
        self.segment(t).state
    }

    /// Disturbance on `[v, δ]` at time `t`.
    pub fn input_at(&self, t: f64) -> Input {
        self.segment(t).input
    }

    /// True when the disturbance is zero at all times.
    pub fn is_zero(&self) -> bool {
        self.segments
            .iter()
            .all(|s| s.state == State::zeros() && s.input == Input::zeros())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_scenario_jumps_at_nine_seconds_and_is_reproducible() {
        let d = DisturbanceConfig::paper(3).build().unwrap();
        let again = DisturbanceConfig::paper(3).build().unwrap();
        let other = DisturbanceConfig::paper(4).build().unwrap();
        assert_eq!(d, again);
        assert_ne!(d, other);
        assert_eq!(d.state_at(0.0), d.state_at(8.999));
        assert_ne!(d.state_at(8.999), d.state_at(9.0));
        assert_eq!(d.state_at(9.0), d.state_at(100.0));
        for t in [0.0, 10.0] {
            assert!(d.state_at(t).iter().all(|v| v.abs() <= 0.1));
        }
        assert!(!d.is_zero());
        assert!(Disturbance::none().is_zero());
    }

    #[test]
    fn bad_amplitude_is_named() {
        let mut c = DisturbanceConfig::paper(1);
        c.state_amplitude[2] = f64::NAN;
        let e = c.build().unwrap_err().to_string();
        assert!(e.contains("disturbance.state_amplitude[2]"), "{e}");
    }
}
