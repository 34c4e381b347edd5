//! References consistent with the prediction model: the feed-forward input and the steady
//! heading (the crab angle) that the model itself needs to follow the reference.
//!
//! The reference's own `u_r` and `θ_r` come from the nominal bicycle (docs/design.md#references). A
//! learned model of a robot whose wheelbase, slip and understeer differ needs another input for the
//! same turn, and drives it at another angle to the path; a controller that tracks the nominal
//! `θ_r` and is pulled towards the nominal `u_r` then trades centimetres of position error for
//! them (docs/design.md, "Targets").
//!
//! One step of the model from the reference point `x_a`, in the frame of its heading:
//!
//! ```text
//! R(θ_a)ᵀ (C (A z_a + B(z_a) w) − x_a) = α + G w,   z_a = φ(x_a)
//! ```
//!
//! (affine in `w` for the linear and the bilinear structure). For the reference's step from
//! point `a` to point `b` — chord `p_b − p_a` of length `ℓ_c` and direction `ψ`, heading
//! change `Δθ = θ_r(b) − θ_r(a)` — the target input `w_a` solves
//!
//! ```text
//! α_θ + g_θᵀ w = Δθ,    ‖α_xy + G_xy w‖ = ℓ_c
//! ```
//!
//! (two equations, Newton from `w = [ℓ_c / Ts, Δθ / Ts]`), and the model's chord then points at
//! `φ_b = atan2(y₁)` in its own frame, so the target heading at `a` is `ψ − φ_b`.
//!
//! With the observer's estimate in the prediction (offset-free tracking), `α` includes `d̂`
//! (turned into the frame of the step): the targets are the steady state of the model with the
//! disturbance — the steady-state target calculation that makes the tracking offset-free.
//!
//! `α`, `G` are evaluated at each step's own reference heading, so a model that is not quite
//! invariant to the heading (a fit) still gets its own targets.
use koopman::KoopmanModel;
use koopman::model::ModelWorkspace;
use nalgebra::{DMatrix, DVector, Matrix2, Matrix3x2, Vector2, Vector3};
use sim::{ReferencePoint, State, wrap_angle};

/// A chord shorter than this (m) is a standstill: no target.
const STANDSTILL_CHORD: f64 = 1e-9;

/// The target of one reference step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepTarget {
    /// The model input that moves the model along the step.
    pub w: Vector2<f64>,
    /// The model's heading at the step's first point (unwrapped next to the reference's).
    pub heading: f64,
    /// The heading change over the step.
    pub heading_change: f64,
}

/// The one-step response `y₁ − y₀ = α + G w` of a model, and its workspace.
#[derive(Debug, Clone)]
pub struct ModelTargets {
    alpha: Vector3<f64>,
    g: Matrix3x2<f64>,
    ws: ModelWorkspace,
    z: DVector<f64>,
    az: DVector<f64>,
    b: DMatrix<f64>,
    /// `(x_a, α, G)` of recent reference points: the window moves by one point per step, so
    /// all but one of a step's linearizations were made at the step before.
    cache: Vec<(State, Vector3<f64>, Matrix3x2<f64>)>,
    cache_next: usize,
}

/// Entries of the linearization cache: two windows of the largest horizon the controllers use.
const CACHE_ENTRIES: usize = 64;

impl ModelTargets {
    /// Workspace for `model`'s targets.
    pub fn new(model: &KoopmanModel) -> Self {
        let l = model.lifted_dim();
        Self {
            alpha: Vector3::zeros(),
            g: Matrix3x2::zeros(),
            ws: model.workspace(),
            z: DVector::zeros(l),
            az: DVector::zeros(l),
            b: DMatrix::zeros(l, 2),
            cache: Vec::with_capacity(CACHE_ENTRIES),
            cache_next: 0,
        }
    }

    /// `α`, `G` at `x`, from the cache when `x` was seen recently (bit for bit the same
    /// numbers either way).
    fn linearize_cached(&mut self, model: &KoopmanModel, x: &State) {
        if let Some((_, alpha, g)) = self.cache.iter().find(|(p, _, _)| p == x) {
            self.alpha = *alpha;
            self.g = *g;
            return;
        }
        self.linearize_at(model, x);
        let entry = (*x, self.alpha, self.g);
        if self.cache.len() < CACHE_ENTRIES {
            self.cache.push(entry);
        } else {
            self.cache[self.cache_next] = entry;
        }
        self.cache_next = (self.cache_next + 1) % CACHE_ENTRIES;
    }

    /// `α`, `G` of one step from `x`, rotated into the frame of `x`'s heading.
    fn linearize_at(&mut self, model: &KoopmanModel, x: &State) {
        model.lift_into(x, &mut self.ws, &mut self.z);
        model.input_matrix_at(&self.z, &mut self.b);
        self.az.gemv(1.0, &model.a, &self.z, 0.0);
        let (s, c) = x[2].sin_cos();
        // world displacement → the frame of the heading
        let rot = |dx: f64, dy: f64| (c * dx + s * dy, -s * dx + c * dy);
        let cm = &model.c;
        let l = cm.ncols();
        let y0 = Vector3::from_fn(|r, _| (0..l).map(|j| cm[(r, j)] * self.az[j]).sum::<f64>());
        let (ax, ay) = rot(y0[0] - x[0], y0[1] - x[1]);
        self.alpha = Vector3::new(ax, ay, y0[2] - x[2]);
        for col in 0..2 {
            let g =
                Vector3::from_fn(|r, _| (0..l).map(|j| cm[(r, j)] * self.b[(j, col)]).sum::<f64>());
            let (gx, gy) = rot(g[0], g[1]);
            self.g[(0, col)] = gx;
            self.g[(1, col)] = gy;
            self.g[(2, col)] = g[2];
        }
    }

    /// The model's one-step change (in the frame of the heading it was linearized at) under
    /// `w`.
    pub fn response(&self, w: &Vector2<f64>) -> Vector3<f64> {
        self.alpha + self.g * w
    }

    /// The target of the step from `a` to `b` under `model`, linearized at `a` with the
    /// reference's heading; `disturbance` is the observer's one-step `d̂` in the frame of that
    /// heading (offset-free tracking: the target is then the steady state of the model *with*
    /// the disturbance), or zero. `None` at a standstill or when the two equations have no
    /// regular solution.
    pub fn step(
        &mut self,
        model: &KoopmanModel,
        a: &ReferencePoint,
        b: &ReferencePoint,
        disturbance: &Vector3<f64>,
    ) -> Option<StepTarget> {
        let chord = Vector2::new(b.state[0] - a.state[0], b.state[1] - a.state[1]);
        let length = chord.norm();
        let dtheta = b.state[2] - a.state[2];
        if !(length > STANDSTILL_CHORD && length.is_finite() && dtheta.is_finite()) {
            return None;
        }
        self.linearize_cached(model, &a.state);
        self.alpha += disturbance;
        // initial guess from the diagonal of G: speed and yaw rate
        let (gx, gth) = (self.g[(0, 0)], self.g[(2, 1)]);
        if gx.abs() < 1e-12 || gth.abs() < 1e-12 {
            return None;
        }
        let mut w = Vector2::new(length / gx, dtheta / gth);
        for _ in 0..20 {
            let y = self.response(&w);
            let q = Vector2::new(y[0], y[1]);
            let qn = q.norm();
            if qn < 1e-15 {
                return None;
            }
            let f = Vector2::new(y[2] - dtheta, qn - length);
            let gq = Vector2::new(self.g[(0, 0)], self.g[(0, 1)]) * (q[0] / qn)
                + Vector2::new(self.g[(1, 0)], self.g[(1, 1)]) * (q[1] / qn);
            let jac = Matrix2::new(self.g[(2, 0)], self.g[(2, 1)], gq[0], gq[1]);
            let step = jac.try_inverse()? * f;
            w -= step;
            if step.norm() <= 1e-13 * (1.0 + w.norm()) {
                break;
            }
        }
        let y = self.response(&w);
        if (y[2] - dtheta).abs() > 1e-9 || (Vector2::new(y[0], y[1]).norm() - length).abs() > 1e-9 {
            return None;
        }
        // the model's chord points at φ in the frame of θ_r(a); the path's at ψ in the world
        let psi = chord[1].atan2(chord[0]);
        let phi = y[1].atan2(y[0]);
        let heading = a.state[2] + wrap_angle(psi - phi - a.state[2]);
        Some(StepTarget {
            w,
            heading,
            heading_change: dtheta,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analytic::kinematic_bilinear;
    use sim::{BicycleParams, ReferenceConfig};

    #[test]
    fn targets_reproduce_the_reference_step_under_the_model() {
        let model = kinematic_bilinear(5, 0.05, &BicycleParams::nominal());
        let mut targets = ModelTargets::new(&model);
        let reference = ReferenceConfig::nominal_trajectory("figure-eight", 0.05, 10.0).unwrap();
        for k in (0..190).step_by(7) {
            let (a, b) = (reference.points[k], reference.points[k + 1]);
            let t = targets
                .step(&model, &a, &b, &Vector3::zeros())
                .expect("a moving reference has a target");
            // one model step from the target state at a under the target input lands on b's
            // position with a's heading plus the heading change
            let z = model.lift(&State::new(a.state[0], a.state[1], t.heading));
            let y = model.output(&model.step(&z, &t.w));
            assert!(
                (y[0] - b.state[0]).abs() < 1e-6,
                "k = {k}: X {}",
                y[0] - b.state[0]
            );
            assert!(
                (y[1] - b.state[1]).abs() < 1e-6,
                "k = {k}: Y {}",
                y[1] - b.state[1]
            );
            assert!((y[2] - t.heading - t.heading_change).abs() < 1e-6);
        }
    }

    #[test]
    fn a_standstill_has_no_target() {
        let model = kinematic_bilinear(3, 0.05, &BicycleParams::nominal());
        let mut targets = ModelTargets::new(&model);
        let p = ReferencePoint {
            t: 0.0,
            state: State::new(1.0, 2.0, 0.3),
            input: sim::Input::zeros(),
            curvature: 0.0,
        };
        assert!(targets.step(&model, &p, &p, &Vector3::zeros()).is_none());
    }
}
