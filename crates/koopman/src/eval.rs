//! Open-loop multi-step accuracy (Table 3, eq. 49).
//!
//! From each trajectory's first state `x₀`, the model is lifted once and rolled out under the
//! recorded inputs (eq. 12), decoding every step. The RMSE of each state component is taken over
//! every trajectory and every step `k = 1..=H`, and separately over `k = 1..=H_s` (the MPC's
//! horizon). The heading error is not wrapped: the data's heading is continuous, and wrapping would
//! hide a model that has turned a full circle too far.
use crate::{KoopmanError, KoopmanModel};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use sim::Dataset;

/// Parts the trajectories are cut into, so sums do not depend on the thread count.
const PARTS: usize = 16;

/// RMSE of the open-loop prediction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RolloutMetrics {
    /// Trajectories evaluated.
    pub trajectories: usize,
    /// Steps predicted per trajectory `H`.
    pub horizon: usize,
    /// The shorter horizon `H_s`.
    pub short_horizon: usize,
    /// RMSE of `[X, Y, θ]` over steps `1..=H` (m, m, rad); `θ` is Table 3's metric.
    pub rmse: [f64; 3],
    /// RMSE of `[X, Y, θ]` over steps `1..=H_s`.
    pub rmse_short: [f64; 3],
}

/// Sums of squared errors over `k ≤ H` and `k ≤ H_s`, for trajectories `a..b`.
fn part(
    model: &KoopmanModel,
    data: &Dataset,
    h: usize,
    hs: usize,
    a: usize,
    b: usize,
) -> [[f64; 3]; 2] {
    let mut ws = model.workspace();
    let l = model.lifted_dim();
    let (mut z, mut next) = (DVector::zeros(l), DVector::zeros(l));
    let mut sums = [[0.0; 3]; 2];
    for i in a..b {
        model.lift_into(&data.state(i, 0), &mut ws, &mut z);
        for k in 0..h {
            model.step_into(&z, &model.model_input(&data.input(i, k)), &mut next);
            std::mem::swap(&mut z, &mut next);
            let e = model.decode_with(&z, &mut ws) - data.state(i, k + 1);
            for c in 0..3 {
                let e2 = e[c] * e[c];
                sums[0][c] += e2;
                if k < hs {
                    sums[1][c] += e2;
                }
            }
        }
    }
    sums
}

/// Evaluates `model` on `data` over `horizon` steps (and `short_horizon`, clipped to it).
pub fn evaluate(
    model: &KoopmanModel,
    data: &Dataset,
    horizon: usize,
    short_horizon: usize,
    threads: usize,
) -> Result<RolloutMetrics, KoopmanError> {
    model.validate()?;
    data.validate().map_err(|e| KoopmanError::InvalidConfig {
        field: "data".into(),
        value: e.to_string(),
        allowed: "a valid data set".into(),
    })?;
    if (model.dt - data.dt).abs() > 1e-9 * model.dt.max(data.dt) {
        return Err(KoopmanError::InvalidConfig {
            field: "dt".into(),
            value: format!("model {} s, data {} s", model.dt, data.dt),
            allowed: "the model's sample time must equal the data's".into(),
        });
    }
    if horizon == 0 || horizon > data.steps || data.n == 0 {
        return Err(KoopmanError::InvalidConfig {
            field: "horizon".into(),
            value: format!(
                "{horizon} (data: {} trajectories of {} steps)",
                data.n, data.steps
            ),
            allowed: format!("1..={} with at least one trajectory", data.steps),
        });
    }
    let hs = short_horizon.clamp(1, horizon);
    let parts = PARTS.min(data.n);
    let per = data.n.div_ceil(parts);
    let mut results = vec![[[0.0; 3]; 2]; parts];
    let threads = threads.clamp(1, parts);
    std::thread::scope(|scope| {
        let mut first = 0;
        for chunk in results.chunks_mut(parts.div_ceil(threads)) {
            let start = first;
            first += chunk.len();
            scope.spawn(move || {
                for (j, out) in chunk.iter_mut().enumerate() {
                    let p = start + j;
                    *out = part(
                        model,
                        data,
                        horizon,
                        hs,
                        p * per,
                        ((p + 1) * per).min(data.n),
                    );
                }
            });
        }
    });
    let mut total = [[0.0; 3]; 2];
    for r in &results {
        for w in 0..2 {
            for c in 0..3 {
                total[w][c] += r[w][c];
            }
        }
    }
    let rmse = |s: [f64; 3], steps: usize| s.map(|v| (v / (data.n * steps) as f64).sqrt());
    Ok(RolloutMetrics {
        trajectories: data.n,
        horizon,
        short_horizon: hs,
        rmse: rmse(total[0], horizon),
        rmse_short: rmse(total[1], hs),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{InputMap, ModelKind, Observables, Provenance};
    use nalgebra::DMatrix;
    use sim::{Input, State};

    /// A model that adds `B u` each step (`B = [[dt, 0], [0, 0], [0, dt]]`) and data whose
    /// heading grows twice as fast: the errors are known in closed form.
    #[test]
    fn rmse_matches_the_closed_form() {
        let dt = 0.1;
        let mut b = DMatrix::zeros(3, 2);
        b[(0, 0)] = dt;
        b[(2, 1)] = dt;
        let model = KoopmanModel {
            kind: ModelKind::Edmd,
            input_map: InputMap::Identity,
            observables: Observables::identity(),
            a: DMatrix::identity(3, 3),
            b,
            n: Vec::new(),
            c: DMatrix::identity(3, 3),
            decoder: None,
            dt,
            provenance: Provenance::new(),
        };
        let (n, steps) = (3, 10);
        let mut x = Vec::new();
        let mut u = Vec::new();
        for _ in 0..n {
            for k in 0..=steps {
                let t = k as f64 * dt;
                x.extend(State::new(t, 0.0, 2.0 * t).iter());
            }
            for _ in 0..steps {
                u.extend(Input::new(1.0, 1.0).iter());
            }
        }
        let data = Dataset {
            n,
            steps,
            dt,
            plant: sim::PlantConfig::default(),
            x,
            u,
        };
        let m = evaluate(&model, &data, 10, 4, 2).unwrap();
        // θ error at step k is k dt: RMSE = dt √(Σ k² / H)
        let want = |h: usize| dt * ((1..=h).map(|k| (k * k) as f64).sum::<f64>() / h as f64).sqrt();
        assert!(m.rmse[0] < 1e-12 && m.rmse[1] == 0.0);
        assert!((m.rmse[2] - want(10)).abs() < 1e-12);
        assert!((m.rmse_short[2] - want(4)).abs() < 1e-12);
        assert_eq!((m.trajectories, m.horizon, m.short_horizon), (3, 10, 4));
        // thread count does not change the bits
        assert_eq!(evaluate(&model, &data, 10, 4, 1).unwrap(), m);
        // dt mismatch and a bad horizon are refused
        let mut other = model.clone();
        other.dt = 0.05;
        assert!(
            matches!(evaluate(&other, &data, 10, 4, 1), Err(KoopmanError::InvalidConfig { field, .. }) if field == "dt")
        );
        assert!(
            matches!(evaluate(&model, &data, 11, 4, 1), Err(KoopmanError::InvalidConfig { field, .. }) if field == "horizon")
        );
    }
}
