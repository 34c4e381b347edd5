//! `u_d = (CB)† d̂` cancels the part of the disturbance in `range(CB)` exactly and leaves the
//! orthogonal part (eqs. 29, 41).
use eso::Compensator;
use nalgebra::{DMatrix, DVector, Vector2, Vector3};
use proptest::prelude::*;
use sim::{BicycleParams, Input, State};

const DT: f64 = 0.02;

/// `C B` of the Euler step of the nominal bicycle at `(x, u)`: `dt ∂f/∂u` by central differences.
fn bicycle_cb(x: &State, u: &Input) -> DMatrix<f64> {
    let p = BicycleParams::nominal();
    let f = |u: &Input| sim::plant::derivative(&p, x, u, &State::zeros());
    let h = 1e-6;
    let mut cb = DMatrix::zeros(3, 2);
    for j in 0..2 {
        let mut up = *u;
        let mut down = *u;
        up[j] += h;
        down[j] -= h;
        let col = (f(&up) - f(&down)) * (DT / (2.0 * h));
        cb.set_column(j, &col);
    }
    cb
}

#[test]
fn range_part_is_cancelled_exactly_and_the_orthogonal_part_is_left() {
    let x = State::new(1.0, 2.0, 0.7);
    let u = Input::new(1.0, 0.25);
    let cb = bicycle_cb(&x, &u);
    let comp = Compensator::new(&cb, 1e-6).unwrap();
    assert_eq!(comp.rank(), 2);
    // the direction CB cannot reach: the normal of its two columns (sideways for the bicycle)
    let c0 = Vector3::new(cb[(0, 0)], cb[(1, 0)], cb[(2, 0)]);
    let c1 = Vector3::new(cb[(0, 1)], cb[(1, 1)], cb[(2, 1)]);
    let normal = c0.cross(&c1).normalize();
    let a = Vector2::new(0.03, -0.2);
    let in_range = Vector3::from_column_slice((&cb * a).as_slice());
    let orthogonal = normal * 2e-3;
    let d = in_range + orthogonal;
    let u_d = comp.compensation(&d);
    assert!(
        (&u_d - DVector::from_column_slice(a.as_slice())).amax() < 1e-12,
        "{u_d}"
    );
    let tol = 1e-15 * d.norm().max(1.0);
    assert!((comp.cancelled(&d) - in_range).amax() < tol);
    assert!((comp.residual(&d) - orthogonal).amax() < tol);
    // the linear model y⁺ = y + CB u + d under u = u_n − u_d is left with the orthogonal part only
    let u_n = DVector::from_column_slice(&[0.9, 0.1]);
    let y = DVector::from_column_slice(x.as_slice());
    let d_dyn = DVector::from_column_slice(d.as_slice());
    let nominal = &y + &cb * &u_n;
    let compensated = &y + &cb * (&u_n - &u_d) + &d_dyn;
    let left = Vector3::from_column_slice((compensated - nominal).as_slice());
    assert!((left - orthogonal).amax() < 1e-15);
    // a purely orthogonal disturbance gets no compensation at all
    assert!(comp.compensation(&orthogonal).amax() < 1e-12);
}

#[test]
fn update_tracks_a_time_varying_cb_in_place() {
    let u = Input::new(1.2, -0.2);
    let mut comp = Compensator::new(&bicycle_cb(&State::zeros(), &u), 1e-6).unwrap();
    for k in 0..64 {
        let x = State::new(0.0, 0.0, k as f64 * 0.1);
        let cb = bicycle_cb(&x, &u);
        comp.update(&cb).unwrap();
        let reference = cb.clone().pseudo_inverse(1e-12).unwrap();
        assert!((comp.pseudo_inverse() - &reference).amax() < 1e-9 * reference.amax());
    }
    // at a standstill the steering column vanishes: rank 1, only the speed direction is cancelled
    let standstill = bicycle_cb(&State::new(0.0, 0.0, 0.3), &Input::new(0.0, 0.2));
    comp.update(&standstill).unwrap();
    assert_eq!(comp.rank(), 1);
}

/// A full-rank `CB` whose last two columns, once orthogonal to rounding, show `|γ| ≈ 1.05 ε √(αβ)`:
/// with a bound of `ε` the sweeps rotated that pair back and forth until they ran out.
#[test]
fn jacobi_sweeps_end_when_rounding_keeps_a_pair_just_above_epsilon() {
    let a = DMatrix::from_row_slice(
        3,
        3,
        &[
            -0.7857468784711649,
            -0.39846181683827414,
            -0.46751212283004223,
            -0.14313894901468988,
            -1.5855469110575415,
            1.9334361828112916,
            1.8963672508869203,
            1.5550781259169797,
            -0.7373210755398678,
        ],
    );
    let c = Compensator::new(&a, 1e-10).unwrap();
    assert_eq!(c.rank(), 3);
    let reference = a.clone().pseudo_inverse(1e-12).unwrap();
    assert!((c.pseudo_inverse() - &reference).amax() < 1e-12 * reference.amax().max(1.0));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// The four Penrose conditions, and the projector property of `CB (CB)†`.
    #[test]
    fn penrose_conditions_hold(entries in prop::collection::vec(-2.0f64..2.0, 6), m in 1usize..=4,
                               extra in prop::collection::vec(-2.0f64..2.0, 6)) {
        let mut all = entries.clone();
        all.extend(extra);
        let a = DMatrix::from_fn(3, m, |i, j| all[i * 4 + j]);
        let c = Compensator::new(&a, 1e-10).unwrap();
        let p = c.pseudo_inverse();
        let scale = a.amax().max(1.0) * p.amax().max(1.0);
        prop_assert!((&a * p * &a - &a).amax() < 1e-10 * scale);
        prop_assert!((p * &a * p - p).amax() < 1e-10 * scale * p.amax().max(1.0));
        let ap = &a * p;
        let pa = p * &a;
        prop_assert!((&ap - ap.transpose()).amax() < 1e-10 * scale);
        prop_assert!((&pa - pa.transpose()).amax() < 1e-10 * scale);
        let d = Vector3::new(all[0], all[5], all[10]);
        let cancelled = c.cancelled(&d);
        prop_assert!((c.cancelled(&cancelled) - cancelled).amax() < 1e-9 * d.norm().max(1.0));
        prop_assert!(c.residual(&d).dot(&cancelled).abs() < 1e-9 * d.norm_squared().max(1.0));
    }
}
