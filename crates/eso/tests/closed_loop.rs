//! Closed loop on the simulated plant (sim crate) under the paper's disturbance: a kinematic
//! Kanayama tracking law on the circle, with and without the ESO's input compensation
//! `u = u_n − (CB)† d̂` (eq. 41). The observer's nominal prediction is an Euler step of the
//! nominal bicycle, `y_n = y + dt f(y, u)` (the controller's belief; the plant's parameters and
//! the disturbance differ), and `CB = dt ∂f/∂u` at the current state.
use eso::{Compensator, Eso, EsoConfig};
use nalgebra::{DMatrix, Vector3};
use sim::{
    BicycleParams, DisturbanceConfig, Input, InputLimits, Plant, PlantConfig, ReferenceConfig,
    State, wrap_angle,
};

const DT: f64 = 0.02;
const DURATION: f64 = 20.0;

fn nominal_derivative(x: &State, u: &Input) -> State {
    sim::plant::derivative(&BicycleParams::nominal(), x, u, &State::zeros())
}

fn nominal_cb(x: &State, u: &Input) -> DMatrix<f64> {
    let h = 1e-6;
    let mut cb = DMatrix::zeros(3, 2);
    for j in 0..2 {
        let (mut up, mut down) = (*u, *u);
        up[j] += h;
        down[j] -= h;
        let col = (nominal_derivative(x, &up) - nominal_derivative(x, &down)) * (DT / (2.0 * h));
        cb.set_column(j, &col);
    }
    cb
}

/// Kanayama's law for the robot as a unicycle, the yaw rate mapped to steering with the nominal
/// bicycle (`κ = ω/v`, `β = asin(ℓr κ)`, `δ = atan(ℓ κ / cos β)`).
fn kanayama(x: &State, xr: &State, ur: &Input, curvature: f64) -> Input {
    let (kx, ky, kt) = (1.0, 1.0, 1.0);
    let p = BicycleParams::nominal();
    let (s, c) = x[2].sin_cos();
    let (dx, dy) = (xr[0] - x[0], xr[1] - x[1]);
    let ex = c * dx + s * dy;
    let ey = -s * dx + c * dy;
    let et = wrap_angle(xr[2] - x[2]);
    let vr = ur[0];
    let v = vr * et.cos() + kx * ex;
    let omega = vr * curvature + vr * (ky * ey + kt * et.sin());
    let kappa = if v.abs() > 1e-3 { omega / v } else { 0.0 };
    let beta = (p.rear_axle_distance * kappa).clamp(-1.0, 1.0).asin();
    Input::new(v, (p.wheelbase * kappa / beta.cos()).atan())
}

struct Outcome {
    /// Position error RMSE (m).
    rmse: f64,
    /// RMSE of its component along the reference heading (m).
    along: f64,
    /// RMSE of its component across the reference heading (m).
    cross: f64,
}

fn closed_loop(compensate: bool, seed: u64) -> Outcome {
    let limits = InputLimits::default();
    let plant = Plant::new(PlantConfig::default(), DT)
        .unwrap()
        .with_disturbance(DisturbanceConfig::paper(seed).build().unwrap());
    let reference = ReferenceConfig::by_name("circle")
        .unwrap()
        .build()
        .unwrap()
        .sample(DT, DURATION, &BicycleParams::nominal(), &limits)
        .unwrap();
    let mut eso = Eso::new(&EsoConfig::bandwidth(0.8)).unwrap();
    let mut x = State::zeros();
    eso.reset(&x);
    let mut comp = Compensator::new(&nominal_cb(&x, &Input::new(1.0, 0.0)), 1e-6).unwrap();
    let (mut along2, mut cross2, mut n) = (0.0, 0.0, 0usize);
    for k in 0..reference.len() - 1 {
        let t = k as f64 * DT;
        let r = reference.at(k);
        let u_n = kanayama(&x, &r.state, &r.input, r.curvature);
        let u = if compensate {
            comp.update(&nominal_cb(&x, &u_n)).unwrap();
            let u_d = comp.compensation(eso.disturbance());
            Input::new(u_n[0] - u_d[0], u_n[1] - u_d[1])
        } else {
            u_n
        };
        let applied = limits.clamp(&u);
        let y_nominal: Vector3<f64> = x + nominal_derivative(&x, &applied) * DT;
        assert!(eso.update(&x, &y_nominal).is_accepted());
        x = plant.step(&x, &u, t);
        if t >= 3.0 {
            // after the start-up transient (the reference starts 1 m away)
            let rk = reference.at(k + 1);
            let (s, c) = rk.state[2].sin_cos();
            let (dx, dy) = (x[0] - rk.state[0], x[1] - rk.state[1]);
            along2 += (c * dx + s * dy).powi(2);
            cross2 += (-s * dx + c * dy).powi(2);
            n += 1;
        }
    }
    let n = n as f64;
    Outcome {
        rmse: ((along2 + cross2) / n).sqrt(),
        along: (along2 / n).sqrt(),
        cross: (cross2 / n).sqrt(),
    }
}

/// `range(CB)` holds the speed direction (along the heading) and the yaw rate, so the compensation
/// removes much of the along-track error; the sideways part of the disturbance is (nearly)
/// orthogonal to `range(CB)` and is left to the feedback (or to the MPC's offset-free prediction).
///
/// With this soft law (gains 1, 1, 1) the compensation lowers the error in every seed by 19–50 %.
/// With a stiff law (e.g. 3, 20, 8) the along-track error still falls by about half, but the total
/// gain shrinks to −10…+35 % and the cross-track error grows in some seeds (measured while
/// writing this test): a sideways disturbance is rejected only by a heading offset, which a
/// proportional law holds with a steady error whatever `d̂` compensates.
#[test]
fn compensation_lowers_the_tracking_error_under_the_papers_disturbance() {
    for seed in 1..=10 {
        let plain = closed_loop(false, seed);
        let comp = closed_loop(true, seed);
        eprintln!(
            "seed {seed}: position RMSE {:.4} → {:.4} m (along {:.4} → {:.4}, across {:.4} → {:.4})",
            plain.rmse, comp.rmse, plain.along, comp.along, plain.cross, comp.cross
        );
        assert!(
            plain.rmse.is_finite() && plain.rmse < 0.5,
            "the feedback law must track"
        );
        assert!(
            comp.rmse < 0.85 * plain.rmse,
            "seed {seed}: {:.4} vs {:.4}",
            comp.rmse,
            plain.rmse
        );
        assert!(
            comp.along < 0.75 * plain.along,
            "seed {seed}: along {:.4} vs {:.4}",
            comp.along,
            plain.along
        );
    }
}
