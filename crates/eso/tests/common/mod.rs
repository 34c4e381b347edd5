//! Shared helpers: a synthetic plant whose output is the model's prediction plus a known
//! disturbance, so that the observer's error system is exactly eq. 24.
#![allow(dead_code)]
use eso::Eso;
use nalgebra::Vector3;
use sim::{BicycleParams, Input, State};

/// Sample time of the paper's data (s).
pub const DT: f64 = 0.02;

/// The model's one-step prediction: an Euler step of the nominal bicycle.
pub fn nominal_step(y: &State, u: &Input) -> State {
    y + sim::plant::derivative(&BicycleParams::nominal(), y, u, &State::zeros()) * DT
}

/// A time-varying input that keeps the robot moving.
pub fn input_at(k: usize) -> Input {
    let t = k as f64 * DT;
    Input::new(1.0 + 0.3 * (0.5 * t).sin(), 0.3 * (0.2 * t).cos())
}

/// Errors `[e1; e2] = [ŷ − y; d̂ − d]` of the run, one per sample (before each update).
pub struct Run {
    pub e1: Vec<Vector3<f64>>,
    pub e2: Vec<Vector3<f64>>,
}

impl Run {
    pub fn error_norm(&self, k: usize) -> f64 {
        (self.e1[k].norm_squared() + self.e2[k].norm_squared()).sqrt()
    }
}

/// Runs the synthetic plant `y(k+1) = F(y(k), u(k)) + d(k)` for `steps` samples with the observer
/// reset at `y(0)`, recording the errors at every `k` (`e1(k) = ŷ(k) − y(k)`,
/// `e2(k) = d̂(k) − d(k)`).
pub fn run(eso: &mut Eso, steps: usize, d: impl Fn(usize) -> Vector3<f64>) -> Run {
    let mut y = State::new(0.5, -1.0, 0.2);
    eso.reset(&y);
    let mut e1 = Vec::with_capacity(steps + 1);
    let mut e2 = Vec::with_capacity(steps + 1);
    for k in 0..=steps {
        e1.push(eso.estimate() - y);
        e2.push(eso.disturbance() - d(k));
        if k == steps {
            break;
        }
        let u = input_at(k);
        let y_nominal = nominal_step(&y, &u);
        let y_next = y_nominal + d(k);
        assert!(eso.update(&y, &y_nominal).is_accepted());
        y = y_next;
    }
    Run { e1, e2 }
}
