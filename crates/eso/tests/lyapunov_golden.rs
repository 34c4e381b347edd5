//! `solve_discrete_lyapunov` against scipy's (golden values from
//! `tests/golden/make_lyapunov_golden.py`).
use eso::solve_discrete_lyapunov;
use nalgebra::DMatrix;
use serde::Deserialize;

#[derive(Deserialize)]
struct Golden {
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    name: String,
    phi: Vec<Vec<f64>>,
    d: Vec<Vec<f64>>,
    s: Vec<Vec<f64>>,
}

fn matrix(rows: &[Vec<f64>]) -> DMatrix<f64> {
    let n = rows.len();
    let m = rows[0].len();
    DMatrix::from_fn(n, m, |i, j| rows[i][j])
}

#[test]
fn smith_doubling_matches_scipy_to_1e_9() {
    let text = include_str!("golden/lyapunov_golden.json");
    let golden: Golden = serde_json::from_str(text).unwrap();
    assert!(golden.cases.len() >= 6);
    for case in &golden.cases {
        let phi = matrix(&case.phi);
        let d = matrix(&case.d);
        let expected = matrix(&case.s);
        let s = solve_discrete_lyapunov(&phi, &d).unwrap();
        let scale = expected.amax().max(1.0);
        let diff = (&s - &expected).amax();
        assert!(
            diff <= 1e-9 * scale,
            "{}: max |S − S_scipy| = {diff:e} (scale {scale})",
            case.name
        );
    }
}
