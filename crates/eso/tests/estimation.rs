//! The observer on a synthetic plant `y(k+1) = y_n(k) + d(k)` (tests/common): constant, step
//! (the paper's t = 9 s jump) and ramp disturbances against the designed error dynamics and the
//! certified ISS bound.
mod common;

use common::{DT, run};
use eso::{DisturbanceInput, Eso, EsoConfig, EsoForm, Feedback, GainDesign};
use nalgebra::Vector3;
use proptest::prelude::*;
use sim::DisturbanceConfig;

/// `|e2(k)|` of one channel for an error starting at `[0, −Δ]` with a double pole at `ω`
/// (`Φᵏ = ωᵏ⁻¹ (k Φ − (k − 1) ω I)` by Cayley–Hamilton): `|Δ| ωᵏ⁻¹ (k (1 − ω) + ω)`.
fn e2_closed_form(delta: f64, omega: f64, k: usize) -> f64 {
    if k == 0 {
        return -delta;
    }
    -delta * omega.powi(k as i32 - 1) * (k as f64 * (1.0 - omega) + omega)
}

/// `e1(k) = −Δ k ωᵏ⁻¹` for the same start.
fn e1_closed_form(delta: f64, omega: f64, k: usize) -> f64 {
    if k == 0 {
        return 0.0;
    }
    -delta * k as f64 * omega.powi(k as i32 - 1)
}

#[test]
fn constant_disturbance_is_estimated_to_1e_6_in_the_time_the_poles_predict() {
    let omega = 0.8;
    let d = Vector3::new(0.07, -0.09, 0.05) * DT; // a state-derivative disturbance held over dt
    let mut eso = Eso::new(&EsoConfig::bandwidth(omega)).unwrap();
    let steps = 400;
    let r = run(&mut eso, steps, |_| d);
    // the predicted settling step: after it every channel's |e2| stays ≤ 1e-6
    let tol = 1e-6;
    let predicted = (0..=steps)
        .rev()
        .find(|&k| (0..3).any(|i| e2_closed_form(d[i], omega, k).abs() > tol))
        .unwrap()
        + 1;
    let settle_time = predicted as f64 * DT;
    eprintln!("ω = {omega}: |d̂ − d| ≤ 1e-6 from k = {predicted} ({settle_time:.2} s)");
    assert!(predicted > 20 && predicted < steps - 50, "{predicted}");
    for k in 0..=steps {
        for i in 0..3 {
            assert!(
                (r.e2[k][i] - e2_closed_form(d[i], omega, k)).abs() < 1e-13,
                "k {k} ch {i}"
            );
            assert!(
                (r.e1[k][i] - e1_closed_form(d[i], omega, k)).abs() < 1e-13,
                "k {k} ch {i}"
            );
        }
        let worst = r.e2[k].amax();
        if k >= predicted {
            assert!(worst <= tol, "k = {k}: |d̂ − d| = {worst:e}");
        }
    }
    assert!(
        r.e2[predicted - 2].amax() > tol,
        "settled earlier than the poles allow"
    );
    assert!(r.e2[steps].amax() < 1e-15);
}

#[test]
fn the_papers_jump_at_9_s_is_tracked_at_the_designed_rate_per_channel() {
    let omega = [0.7, 0.8, 0.9];
    let config = EsoConfig {
        gains: GainDesign::Bandwidth { omega },
        ..EsoConfig::default()
    };
    let disturbance = DisturbanceConfig::paper(11).build().unwrap();
    let d = |k: usize| disturbance.state_at(k as f64 * DT) * DT;
    let k0 = (9.0 / DT).round() as usize;
    let jump = d(k0) - d(k0 - 1);
    assert!(jump.amax() > 1e-4, "the scenario must jump: {jump}");
    let mut eso = Eso::new(&config).unwrap();
    let r = run(&mut eso, k0 + 250, d);
    // before the jump: converged; after it the error is Φʲ [0; −Δ] exactly
    assert!(r.e2[k0 - 1].amax() < 1e-12 && r.e1[k0 - 1].amax() < 1e-12);
    for j in 0..=250 {
        for i in 0..3 {
            let e2 = e2_closed_form(jump[i], omega[i], j);
            let e1 = e1_closed_form(jump[i], omega[i], j);
            assert!(
                (r.e2[k0 + j][i] - e2).abs() < 1e-12,
                "j {j} ch {i}: {} vs {e2}",
                r.e2[k0 + j][i]
            );
            assert!((r.e1[k0 + j][i] - e1).abs() < 1e-12, "j {j} ch {i}");
        }
    }
    // measured decay rate over 30 samples, polynomial factor divided out: the pole radius
    for (i, w) in omega.iter().enumerate() {
        let (a, b) = (10, 40); // errors still far above rounding
        let ratio = r.e2[k0 + b][i] / r.e2[k0 + a][i];
        let poly = |j: usize| j as f64 * (1.0 - w) + w;
        let rate = (ratio * poly(a) / poly(b)).powf(1.0 / (b - a) as f64);
        assert!(
            (rate - w).abs() < 1e-6 * w,
            "channel {i}: rate {rate} vs ω {w}"
        );
    }
}

#[test]
fn a_ramp_stays_within_the_certified_ultimate_bound() {
    let omega = [0.8, 0.6, 0.9];
    let config = EsoConfig {
        gains: GainDesign::Bandwidth { omega },
        ..EsoConfig::default()
    };
    let mut eso = Eso::new(&config).unwrap();
    let delta = 1e-4;
    let rate = Vector3::new(1.0, -2.0, 0.5).normalize() * delta; // ‖Δd‖ = δ every step
    let cert = eso.certificate(delta).unwrap();
    assert_eq!(cert.input, DisturbanceInput::Increment);
    assert!(cert.ultimate_bound.is_finite() && cert.ultimate_bound > 0.0);
    let steps = 3000;
    let r = run(&mut eso, steps, |k| rate * k as f64);
    let mut worst: f64 = 0.0;
    for k in 0..=steps {
        worst = worst.max(r.error_norm(k));
        assert!(
            r.error_norm(k) <= cert.peak_bound,
            "k {k}: {} > {}",
            r.error_norm(k),
            cert.peak_bound
        );
    }
    assert!(cert.peak_bound <= cert.ultimate_bound);
    // the ramp's steady state, from e = Φ e + [0; −r]: e1 = −r/E2, e2 = −(1 + E1) r/E2
    let g = eso.gains();
    for i in 0..3 {
        let e1 = -rate[i] / g.e2[i];
        let e2 = -(1.0 + g.e1[i]) * rate[i] / g.e2[i];
        assert!(
            (r.e1[steps][i] - e1).abs() < 1e-9 * e1.abs().max(1e-12),
            "ch {i}"
        );
        assert!(
            (r.e2[steps][i] - e2).abs() < 1e-9 * e2.abs().max(1e-12),
            "ch {i}"
        );
    }
    eprintln!(
        "ramp ‖Δd‖ = {delta:e}: worst ‖e‖ = {worst:.3e}; Lyapunov bound {:.3e} (×{:.1}), peak bound {:.3e} (×{:.2})",
        cert.ultimate_bound,
        cert.ultimate_bound / worst,
        cert.peak_bound,
        cert.peak_bound / worst
    );
    // the peak bound is nearly attained by a ramp in a worst direction: it is not vacuous
    assert!(cert.peak_bound / worst < 5.0);
}

#[test]
fn the_paper_form_is_biased_by_omega_squared_over_one_minus_omega_squared() {
    let d = Vector3::new(0.002, -0.001, 0.0015);
    for omega in [0.3, 0.5, 0.6] {
        let config = EsoConfig {
            form: EsoForm::Paper,
            gains: GainDesign::Bandwidth { omega: [omega; 3] },
            ..EsoConfig::default()
        };
        let mut eso = Eso::new(&config).unwrap();
        let r = run(&mut eso, 300, |_| d);
        let gain = omega * omega / ((1.0 - omega) * (1.0 - omega));
        let d_hat = r.e2[300] + d;
        assert!(
            (d_hat - d * gain).amax() < 1e-14,
            "ω {omega}: d̂ {d_hat} vs {}",
            d * gain
        );
        // ŷ carries the offset −d / (1 − ω)²
        assert!((r.e1[300] + d / ((1.0 - omega) * (1.0 - omega))).amax() < 1e-14);
        // the certificate's input is the level ‖d‖, and its bound holds the fixed point
        let cert = eso.certificate(d.norm()).unwrap();
        assert_eq!(cert.input, DisturbanceInput::Level);
        assert!(r.error_norm(300) <= cert.ultimate_bound);
    }
    assert_eq!(EsoConfig::paper().gains(), {
        let mut c = EsoConfig::bandwidth(0.5);
        c.form = EsoForm::Paper;
        c.gains()
    });
}

#[test]
fn fal_feedback_is_the_linear_observer_inside_its_zone_and_still_converges_outside() {
    let d = Vector3::new(0.07, -0.09, 0.05) * DT;
    let linear = run(
        &mut Eso::new(&EsoConfig::bandwidth(0.8)).unwrap(),
        300,
        |_| d,
    );
    let wide = EsoConfig {
        feedback: Feedback::Fal {
            alpha: 0.5,
            delta: 1.0,
        },
        ..EsoConfig::bandwidth(0.8)
    };
    let same = run(&mut Eso::new(&wide).unwrap(), 300, |_| d);
    assert_eq!(linear.e1, same.e1);
    assert_eq!(linear.e2, same.e2);
    let narrow = EsoConfig {
        feedback: Feedback::Fal {
            alpha: 0.5,
            delta: 1e-4,
        },
        ..EsoConfig::bandwidth(0.8)
    };
    let mut eso = Eso::new(&narrow).unwrap();
    let fal = run(&mut eso, 1500, |_| d);
    assert_ne!(fal.e2[20], linear.e2[20]);
    assert!(fal.e2[1500].amax() < 1e-9, "{}", fal.e2[1500]);
    let cert = eso.certificate(0.0).unwrap();
    assert_eq!(
        cert.region,
        eso::CertificateRegion::LinearZone { delta: 1e-4 }
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Any disturbance whose increments stay in the ball `‖Δd‖ ≤ δ` keeps `‖e‖` within the
    /// certificate's peak bound from `e(0) = 0`, which is below the Lyapunov ultimate bound.
    #[test]
    fn bounded_increments_stay_within_the_bound(
        omega in prop::array::uniform3(0.05f64..0.97),
        directions in prop::collection::vec(prop::array::uniform3(-1.0f64..1.0), 300),
        switch in 1usize..40,
    ) {
        let config = EsoConfig { gains: GainDesign::Bandwidth { omega }, ..EsoConfig::default() };
        let mut eso = Eso::new(&config).unwrap();
        let delta = 1e-3;
        let cert = eso.certificate(delta).unwrap();
        // increments of norm δ, sign flipping every `switch` samples (a resonance-seeking input)
        let mut d = vec![Vector3::zeros()];
        for (k, dir) in directions.iter().enumerate() {
            let v = Vector3::from(*dir);
            let v = if v.norm() > 1e-9 { v.normalize() } else { Vector3::x() };
            let sign = if (k / switch) % 2 == 0 { 1.0 } else { -1.0 };
            let next = d[k] + v * (delta * sign);
            d.push(next);
        }
        prop_assert!(cert.peak_bound <= cert.ultimate_bound);
        let r = run(&mut eso, directions.len(), |k| d[k]);
        for k in 0..=directions.len() {
            prop_assert!(r.error_norm(k) <= cert.peak_bound, "k {}: {} > {}", k, r.error_norm(k), cert.peak_bound);
        }
    }
}
