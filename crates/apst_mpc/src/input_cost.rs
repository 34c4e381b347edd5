//! The input terms of the cost of eq. 32 in the robot's units.
//!
//! The paper's `τ2` weighs `u − u_r = [v − v_r, δ − δ_r]`, the robot's input. The QP's
//! variables are the model inputs `w` (with the input map `w = [v, v tan δ / ℓ]` of
//! docs/design.md#input-map), so each stage uses the first-order expansion of the inverse map at
//! the stage's nominal input `w̄_i` (the previous plan, else the reference):
//!
//! ```text
//! u_i ≈ J_i w_i + c_i,   J_i = ∂g⁻¹/∂w (w̄_i),   c_i = g⁻¹(w̄_i) − J_i w̄_i
//! ```
//!
//! Two terms, both quadratic in `W`:
//!
//! * the level `Σ_i (u_i − u_r,i)ᵀ τ2 (u_i − u_r,i)` (eq. 32);
//! * beyond the paper, the rate `Σ_i (u_i − u_{i−1})ᵀ τ2' (u_i − u_{i−1})` with `u_{−1}` the
//!   input applied last: a cost on the change of the input instead of its level does not pull
//!   the plan towards a feed-forward that the robot does not need (a steady turn of a robot
//!   whose wheelbase differs from the model's), so the tracking error carries no offset for it.
//!
//! Together they are `Wᵀ H W + 2 gᵀ W + const` with `H` block tridiagonal (2 × 2 blocks);
//! [`crate::qp::QpData::fill`] adds `2H` to the Hessian and `2g` to the gradient.
use koopman::InputMap;
use nalgebra::{Matrix2, Vector2};

/// Below this nominal speed (m/s) the inverse map is linearized at this speed: `∂δ/∂ω` grows
/// as `ℓ / v`, and the steering is not observable from `w` at a standstill.
pub const LINEARIZATION_SPEED_FLOOR: f64 = 0.1;

/// `u ≈ J w + c` at one stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageMap {
    /// `J = ∂u/∂w`.
    pub j: Matrix2<f64>,
    /// `c = g⁻¹(w̄) − J w̄`.
    pub c: Vector2<f64>,
}

impl StageMap {
    /// `u = w` (no input map, or the cost in model units).
    pub fn identity() -> Self {
        Self {
            j: Matrix2::identity(),
            c: Vector2::zeros(),
        }
    }

    /// The expansion of `u = g⁻¹(w)` at `w_bar` (speed floored at
    /// [`LINEARIZATION_SPEED_FLOOR`]).
    pub fn linearize(map: &InputMap, w_bar: &Vector2<f64>) -> Self {
        match *map {
            InputMap::Identity => Self::identity(),
            InputMap::SpeedYawRate { .. } | InputMap::RearSpeedYawRate { .. } => {
                let w = Vector2::new(w_bar[0].max(LINEARIZATION_SPEED_FLOOR), w_bar[1]);
                let j = map.inverse_jacobian(&w);
                let u = map.to_physical(&w, 0.0, 0.0);
                Self { j, c: u - j * w }
            }
        }
    }

    /// `J w + c`.
    pub fn apply(&self, w: &Vector2<f64>) -> Vector2<f64> {
        self.j * w + self.c
    }
}

/// The input terms of one instance: `H` (block tridiagonal), `g` and the constant.
#[derive(Debug, Clone)]
pub struct InputCost {
    n: usize,
    /// `H_{ii}`.
    diag: Vec<Matrix2<f64>>,
    /// `H_{i−1,i}` at index `i` (index 0 unused).
    upper: Vec<Matrix2<f64>>,
    gradient: Vec<f64>,
    constant: f64,
}

impl InputCost {
    /// Buffers for horizons up to `n_max`.
    pub fn new(n_max: usize) -> Self {
        Self {
            n: 0,
            diag: vec![Matrix2::zeros(); n_max],
            upper: vec![Matrix2::zeros(); n_max],
            gradient: vec![0.0; 2 * n_max],
            constant: 0.0,
        }
    }

    /// The largest horizon.
    pub fn n_max(&self) -> usize {
        self.diag.len()
    }

    /// The horizon of the last [`InputCost::build`].
    pub fn n(&self) -> usize {
        self.n
    }

    /// Builds the terms for horizon `n` from the stage maps, the robot's reference inputs
    /// `u_ref[i] = u_r(k + i)`, the level weight `τ2`, the rate weight `τ2'` and the input
    /// applied last (`None`: no rate term at the first stage).
    pub fn build(
        &mut self,
        n: usize,
        maps: &[StageMap],
        u_ref: &[Vector2<f64>],
        level: &[f64; 2],
        rate: &[f64; 2],
        u_prev: Option<&Vector2<f64>>,
    ) {
        assert!(n <= self.n_max() && maps.len() >= n && u_ref.len() >= n);
        self.n = n;
        let tl = Matrix2::new(level[0], 0.0, 0.0, level[1]);
        let tr = Matrix2::new(rate[0], 0.0, 0.0, rate[1]);
        let with_rate = rate.iter().any(|r| *r != 0.0);
        self.constant = 0.0;
        for i in 0..n {
            let m = &maps[i];
            let jt = m.j.transpose();
            // level: (J w + c − u_r)ᵀ τ2 (J w + c − u_r)
            let off = m.c - u_ref[i];
            self.diag[i] = jt * tl * m.j;
            let g = jt * tl * off;
            self.gradient[2 * i] = g[0];
            self.gradient[2 * i + 1] = g[1];
            self.constant += off.dot(&(tl * off));
            self.upper[i] = Matrix2::zeros();
        }
        if with_rate {
            for i in 0..n {
                let m = &maps[i];
                let jt = m.j.transpose();
                // d_i = J_i w_i − J_{i−1} w_{i−1} + (c_i − c_{i−1}), or J_0 w_0 + c_0 − u_prev
                let off = if i == 0 {
                    match u_prev {
                        Some(u) => m.c - u,
                        None => continue,
                    }
                } else {
                    m.c - maps[i - 1].c
                };
                self.diag[i] += jt * tr * m.j;
                let g = jt * tr * off;
                self.gradient[2 * i] += g[0];
                self.gradient[2 * i + 1] += g[1];
                self.constant += off.dot(&(tr * off));
                if i > 0 {
                    let p = &maps[i - 1];
                    let pt = p.j.transpose();
                    self.diag[i - 1] += pt * tr * p.j;
                    self.upper[i] = -(pt * tr * m.j);
                    let gp = pt * tr * off;
                    self.gradient[2 * (i - 1)] -= gp[0];
                    self.gradient[2 * (i - 1) + 1] -= gp[1];
                }
            }
        }
    }

    /// The first build's cost in model units, `Σ (w_i − w_r,i)ᵀ τ2 (w_i − w_r,i)`, for horizon
    /// `n` from the stacked `w_ref` (at least `2n`).
    pub fn model_space(n: usize, w_ref: &[f64], level: &[f64; 2]) -> Self {
        let maps = vec![StageMap::identity(); n];
        let u_ref: Vec<_> = (0..n)
            .map(|i| Vector2::new(w_ref[2 * i], w_ref[2 * i + 1]))
            .collect();
        let mut cost = Self::new(n);
        cost.build(n, &maps, &u_ref, level, &[0.0; 2], None);
        cost
    }

    /// `H_{ab}` for variables `a ≤ b` (0 outside the band).
    pub fn hessian_entry(&self, a: usize, b: usize) -> f64 {
        let (sa, sb) = (a / 2, b / 2);
        if sa == sb {
            self.diag[sa][(a % 2, b % 2)]
        } else if sb == sa + 1 {
            self.upper[sb][(a % 2, b % 2)]
        } else {
            0.0
        }
    }

    /// `g` (`2n`).
    pub fn gradient(&self) -> &[f64] {
        &self.gradient[..2 * self.n]
    }

    /// The constant.
    pub fn constant(&self) -> f64 {
        self.constant
    }

    /// `Wᵀ H W + 2 gᵀ W + const` (tests).
    pub fn value(&self, w: &[f64]) -> f64 {
        let nw = 2 * self.n;
        let mut v = self.constant;
        for b in 0..nw {
            v += 2.0 * self.gradient[b] * w[b];
            for a in 0..nw {
                let h = if a <= b {
                    self.hessian_entry(a, b)
                } else {
                    self.hessian_entry(b, a)
                };
                v += w[a] * h * w[b];
            }
        }
        v
    }
}

/// The input cost of a plan in the robot's units, exactly (no expansion): level and rate,
/// per stage, into `out[i]`. `u[i]` are the plan's robot inputs, `u_prev` the input applied
/// last.
pub fn stage_input_costs(
    u: &[Vector2<f64>],
    u_ref: &[Vector2<f64>],
    level: &[f64; 2],
    rate: &[f64; 2],
    u_prev: Option<&Vector2<f64>>,
    out: &mut [f64],
) {
    for i in 0..u.len() {
        let d = u[i] - u_ref[i];
        let mut g = level[0] * d[0] * d[0] + level[1] * d[1] * d[1];
        let prev = if i == 0 { u_prev } else { Some(&u[i - 1]) };
        if let Some(p) = prev {
            let r = u[i] - p;
            g += rate[0] * r[0] * r[0] + rate[1] * r[1] * r[1];
        }
        out[i] = g;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn physical(map: &InputMap, w: &Vector2<f64>) -> Vector2<f64> {
        map.to_physical(w, 0.0, 1e-9)
    }

    #[test]
    fn expansion_is_exact_at_the_nominal_and_first_order_near_it() {
        let map = InputMap::SpeedYawRate { wheelbase: 0.5 };
        let w_bar = Vector2::new(1.2, 0.7);
        let s = StageMap::linearize(&map, &w_bar);
        assert!((s.apply(&w_bar) - physical(&map, &w_bar)).norm() < 1e-14);
        for h in [1e-2, 1e-3] {
            let w = w_bar + Vector2::new(h, -h);
            let err = (s.apply(&w) - physical(&map, &w)).norm();
            assert!(err < 5.0 * h * h, "h = {h}: {err}");
        }
    }

    #[test]
    fn rear_speed_expansion_is_first_order_too() {
        let map = InputMap::RearSpeedYawRate {
            wheelbase: 0.5,
            rear_axle_distance: 0.25,
        };
        let w_bar = map.to_model(&Vector2::new(1.1, 0.45));
        let s = StageMap::linearize(&map, &w_bar);
        assert!((s.apply(&w_bar) - Vector2::new(1.1, 0.45)).norm() < 1e-14);
        for h in [1e-2, 1e-3] {
            for dw in [Vector2::new(h, -h), Vector2::new(-h, 2.0 * h)] {
                let w = w_bar + dw;
                let err = (s.apply(&w) - physical(&map, &w)).norm();
                assert!(err < 5.0 * h * h, "h = {h}: {err}");
            }
        }
    }

    #[test]
    fn quadratic_form_equals_the_cost_of_the_expanded_inputs() {
        let map = InputMap::SpeedYawRate { wheelbase: 0.5 };
        let n = 5;
        let nominal: Vec<_> = (0..n)
            .map(|i| Vector2::new(0.8 + 0.1 * i as f64, 0.3 - 0.2 * i as f64))
            .collect();
        let maps: Vec<_> = nominal
            .iter()
            .map(|w| StageMap::linearize(&map, w))
            .collect();
        let u_ref: Vec<_> = (0..n).map(|i| Vector2::new(1.0, 0.05 * i as f64)).collect();
        let (level, rate) = ([0.5, 0.7], [0.2, 3.0]);
        let u_prev = Vector2::new(0.9, 0.1);
        let mut cost = InputCost::new(8);
        cost.build(n, &maps, &u_ref, &level, &rate, Some(&u_prev));
        let w: Vec<f64> = (0..2 * n).map(|k| 0.5 + 0.3 * (k as f64).sin()).collect();
        let u: Vec<_> = (0..n)
            .map(|i| maps[i].apply(&Vector2::new(w[2 * i], w[2 * i + 1])))
            .collect();
        let mut stage = vec![0.0; n];
        stage_input_costs(&u, &u_ref, &level, &rate, Some(&u_prev), &mut stage);
        let direct: f64 = stage.iter().sum();
        assert!((cost.value(&w) - direct).abs() < 1e-12 * direct.max(1.0));
    }

    #[test]
    fn identity_maps_give_the_diagonal_cost_of_the_first_build() {
        let n = 3;
        let maps = vec![StageMap::identity(); n];
        let u_ref = vec![Vector2::new(1.0, 0.2); n];
        let mut cost = InputCost::new(n);
        cost.build(n, &maps, &u_ref, &[0.5, 0.25], &[0.0, 0.0], None);
        for a in 0..2 * n {
            for b in a..2 * n {
                let expect = if a == b { [0.5, 0.25][a % 2] } else { 0.0 };
                assert_eq!(cost.hessian_entry(a, b), expect);
            }
            assert_eq!(cost.gradient()[a], -[0.5, 0.25][a % 2] * [1.0, 0.2][a % 2]);
        }
    }
}
