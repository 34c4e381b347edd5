//! An analytic lifted model of the nominal kinematic robot: the built-in `analytic` model
//! ([`crate::builtin`]), and the model of tests and benchmarks that must not depend on a fitted
//! model file.
//!
//! With the input map `w = [v, ω]` (speed and nominal yaw rate `ω = v tan δ / ℓ`,
//! docs/design.md#input-map) and the lift `z = [X, Y, θ, cos θ, sin θ, …, cos Kθ, sin Kθ]`, one
//! explicit Euler step of the bicycle of docs/design.md#plant with slip
//! `β = atan(ℓr tan δ / ℓ) ≈ ℓr ω / v` (so `v β ≈ ℓr ω`, and `cos(θ + β) ≈ cos θ − β sin θ`) and
//! yaw rate `≈ ω` is bilinear in `(z, w)`:
//!
//! ```text
//! X⁺ = X + Ts (v cos θ − ℓr ω sin θ),   Y⁺ = Y + Ts (v sin θ + ℓr ω cos θ),   θ⁺ = θ + Ts ω
//! cos kθ⁺ ≈ cos kθ − k Ts ω sin kθ,     sin kθ⁺ ≈ sin kθ + k Ts ω cos kθ
//! ```
//!
//! so `A = I`, `B = Ts e₃ e₂ᵀ` and the `Nᵢ` hold the products. `K = 5` gives the paper's
//! lifted dimension `L = 13`.
use crate::{Feature, InputMap, KoopmanModel, ModelKind, Observables, Provenance};
use nalgebra::DMatrix;
use sim::BicycleParams;

/// The Euler-step bilinear model above with `harmonics = K ≥ 1` heading harmonics, sample time
/// `ts`, and the wheelbase `ℓ` (for the input map) and rear-axle distance `ℓr` of `params`.
pub fn kinematic_bilinear(harmonics: u32, ts: f64, params: &BicycleParams) -> KoopmanModel {
    let wheelbase = params.wheelbase;
    let lr = params.rear_axle_distance;
    let k_max = harmonics.max(1) as usize;
    let l = 3 + 2 * k_max;
    let mut features: Vec<Feature> = (0..3).map(|index| Feature::State { index }).collect();
    for k in 1..=k_max as u32 {
        features.push(Feature::CosHeading { harmonic: k });
        features.push(Feature::SinHeading { harmonic: k });
    }
    let cos = |k: usize| 3 + 2 * (k - 1);
    let sin = |k: usize| 4 + 2 * (k - 1);
    let mut b = DMatrix::zeros(l, 2);
    b[(2, 1)] = ts;
    let mut n_v = DMatrix::zeros(l, l);
    n_v[(0, cos(1))] = ts;
    n_v[(1, sin(1))] = ts;
    let mut n_w = DMatrix::zeros(l, l);
    n_w[(0, sin(1))] = -lr * ts;
    n_w[(1, cos(1))] = lr * ts;
    for k in 1..=k_max {
        n_w[(cos(k), sin(k))] = -(k as f64) * ts;
        n_w[(sin(k), cos(k))] = k as f64 * ts;
    }
    let mut c = DMatrix::zeros(3, l);
    for i in 0..3 {
        c[(i, i)] = 1.0;
    }
    let mut provenance = Provenance::new();
    provenance.insert(
        "method".into(),
        "analytic Euler step of the nominal kinematics".into(),
    );
    KoopmanModel {
        kind: ModelKind::Edmd,
        input_map: InputMap::SpeedYawRate { wheelbase },
        observables: Observables::Dictionary(features),
        a: DMatrix::identity(l, l),
        b,
        n: vec![n_v, n_w],
        c,
        decoder: None,
        dt: ts,
        provenance,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;
    use sim::State;

    #[test]
    fn the_paper_dimension_and_a_valid_model() {
        let m = kinematic_bilinear(5, 0.05, &BicycleParams::nominal());
        m.validate().unwrap();
        assert_eq!(m.lifted_dim(), 13);
    }

    #[test]
    fn one_step_matches_the_euler_kinematics() {
        let p = BicycleParams {
            wheelbase: 0.5,
            rear_axle_distance: 0.2,
            understeer_gain: 0.0,
        };
        let m = kinematic_bilinear(3, 0.05, &p);
        let x = State::new(1.0, -2.0, 2.2);
        let w = Vector2::new(1.2, -0.7);
        let y = m.output(&m.step(&m.lift(&x), &w));
        let (s, c) = 2.2f64.sin_cos();
        let expect = State::new(
            1.0 + 0.05 * (1.2 * c + 0.2 * 0.7 * s),
            -2.0 + 0.05 * (1.2 * s - 0.2 * 0.7 * c),
            2.2 - 0.05 * 0.7,
        );
        assert!((y - expect).norm() < 1e-14);
    }

    #[test]
    fn close_to_the_nominal_bicycle_over_a_short_horizon() {
        let p = BicycleParams::nominal();
        let m = kinematic_bilinear(2, 0.05, &p);
        let u = sim::Input::new(1.0, 0.25);
        let mut x = State::new(0.0, 0.0, 0.4);
        let mut z = m.lift(&x);
        let w = m.model_input(&u);
        for _ in 0..25 {
            x = sim::plant::integrate(&p, &x, &u, &State::zeros(), 0.05, 4);
            z = m.step(&z, &w);
        }
        // first-order slip and Euler steps: within a couple of centimetres over 1.25 s
        assert!(
            (m.output(&z) - x).norm() < 0.03,
            "{}",
            (m.output(&z) - x).norm()
        );
    }
}
