//! Bad input: non-finite samples are rejected without touching the state; shapes that do not fit
//! are errors, never panics.
use eso::{
    Compensator, Eso, EsoConfig, EsoError, EsoStatus, RejectReason, solve_discrete_lyapunov,
};
use nalgebra::{DMatrix, DVector, Vector3};

fn feed(eso: &mut Eso, k: usize) -> EsoStatus {
    let t = k as f64 * 0.02;
    let y = Vector3::new(t.cos(), t.sin(), 0.1 * t);
    let y_nominal = y + Vector3::new(0.02 * t.cos(), 0.01, 0.003);
    eso.update(&y, &y_nominal)
}

#[test]
fn non_finite_samples_are_rejected_and_leave_the_state_as_it_was() {
    let mut eso = Eso::new(&EsoConfig::bandwidth(0.8)).unwrap();
    eso.reset(&Vector3::new(1.0, 0.0, 0.0));
    let mut twin = eso.clone();
    for k in 0..50 {
        assert_eq!(feed(&mut eso, k), EsoStatus::Accepted);
        feed(&mut twin, k);
    }
    let (y_hat, d_hat) = (*eso.estimate(), *eso.disturbance());
    let good = Vector3::new(1.0, 2.0, 0.3);
    let bad = [
        (
            Vector3::new(f64::NAN, 2.0, 0.3),
            good,
            RejectReason::NonFiniteMeasurement,
        ),
        (
            Vector3::new(1.0, f64::INFINITY, 0.3),
            good,
            RejectReason::NonFiniteMeasurement,
        ),
        (
            good,
            Vector3::new(1.0, 2.0, f64::NEG_INFINITY),
            RejectReason::NonFiniteNominal,
        ),
        (
            good,
            Vector3::new(f64::NAN, 2.0, 0.3),
            RejectReason::NonFiniteNominal,
        ),
        // finite inputs whose update overflows
        (
            Vector3::new(1.7e308, 0.0, 0.0),
            Vector3::new(-1.7e308, 0.0, 0.0),
            RejectReason::NonFiniteEstimate,
        ),
    ];
    for (n, (y, yn, reason)) in bad.iter().enumerate() {
        assert_eq!(eso.update(y, yn), EsoStatus::Rejected { reason: *reason });
        assert_eq!(*eso.estimate(), y_hat, "sample {n} changed ŷ");
        assert_eq!(*eso.disturbance(), d_hat, "sample {n} changed d̂");
        assert_eq!(eso.rejected_count(), n as u64 + 1);
    }
    // the observer carries on exactly as one that never saw the bad samples
    for k in 50..120 {
        assert!(feed(&mut eso, k).is_accepted());
        feed(&mut twin, k);
        assert_eq!(eso.estimate(), twin.estimate());
        assert_eq!(eso.disturbance(), twin.disturbance());
    }
    assert_eq!(twin.rejected_count(), 0);
    assert!(!RejectReason::NonFiniteMeasurement.to_string().is_empty());
}

#[test]
fn an_uninitialized_observer_starts_from_the_first_good_measurement() {
    let mut eso = Eso::new(&EsoConfig::default()).unwrap();
    assert!(!eso.is_initialized());
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    eso.reset(&nan);
    assert!(!eso.is_initialized());
    assert!(!eso.update(&nan, &Vector3::zeros()).is_accepted());
    let y = Vector3::new(5.0, -3.0, 1.0);
    let mut reset = eso.clone();
    reset.reset(&y);
    assert!(eso.update(&y, &(y * 1.01)).is_accepted());
    assert!(reset.update(&y, &(y * 1.01)).is_accepted());
    // same state as an explicit reset (only the rejection counter differs)
    assert_eq!(reset.estimate(), eso.estimate());
    assert_eq!(reset.disturbance(), eso.disturbance());
    assert_eq!(eso.rejected_count(), 1);
    assert!(eso.is_initialized());
}

#[test]
fn mismatched_dimensions_are_errors() {
    // CB must be 3 × m
    for (r, c) in [(2, 2), (4, 2), (3, 0)] {
        assert!(matches!(
            Compensator::new(&DMatrix::zeros(r, c), 1e-6),
            Err(EsoError::Dimension { .. })
        ));
    }
    let mut comp = Compensator::new(&DMatrix::identity(3, 2), 1e-6).unwrap();
    assert!(matches!(
        comp.update(&DMatrix::identity(3, 3)),
        Err(EsoError::Dimension { .. })
    ));
    assert!(matches!(
        comp.update(&DMatrix::identity(2, 2)),
        Err(EsoError::Dimension { .. })
    ));
    let mut out = DVector::zeros(3);
    assert!(matches!(
        comp.compensation_into(&Vector3::zeros(), &mut out),
        Err(EsoError::Dimension { .. })
    ));
    // Lyapunov: square Φ, D of the same size
    assert!(matches!(
        solve_discrete_lyapunov(&DMatrix::zeros(3, 2), &DMatrix::identity(3, 3)),
        Err(EsoError::Dimension { .. })
    ));
    assert!(matches!(
        solve_discrete_lyapunov(&DMatrix::zeros(3, 3), &DMatrix::identity(2, 2)),
        Err(EsoError::Dimension { .. })
    ));
    assert!(matches!(
        solve_discrete_lyapunov(&DMatrix::zeros(0, 0), &DMatrix::zeros(0, 0)),
        Err(EsoError::Dimension { .. })
    ));
    // certificate: D must be 6 × 6 for the three-channel observer
    let eso = Eso::new(&EsoConfig::default()).unwrap();
    assert!(matches!(
        eso.certificate_with(1e-3, &DMatrix::identity(5, 5)),
        Err(EsoError::Dimension { .. })
    ));
    let err = eso
        .certificate_with(1e-3, &DMatrix::identity(4, 4))
        .unwrap_err();
    assert!(err.to_string().contains("6×6"), "{err}");
}
