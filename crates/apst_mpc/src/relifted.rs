//! The relifted prediction (beyond the paper): the lifted model's one-step map, lifted again
//! at every stage, expanded along the plan in the robot's own three coordinates.
//!
//! A lifted model is fitted (EDMD, bilinear EDMD) as a one-step map from the lift of a measured
//! state: `y⁺ = C (A φ(y) + B(φ(y)) w)`. The observer corrects that one step and the targets
//! solve it. Run forward in the lifted space instead (`z_{i+1} = A z_i + …`, eq. 31), the
//! features that are not exactly invariant drift from the lift of the state they should
//! describe: with the built-in model a straight of 25 steps at 1.2 m/s ends 6 mm short of the
//! same model's one-step map applied 25 times (the cos θ feature's eigenvalue is 0.99981, not
//! 1). The observer cannot see the drift (it corrects one step), so the plan carries it as a
//! steady along-track lag. Lifting again at every stage uses the model exactly as it was fitted:
//!
//! ```text
//! ȳ_{i+1} = f(ȳ_i, w̄_i) + d̂_i,   f(y, w) = C A φ(y) + Σ_m w_m C N_m φ(y) + C B w,
//! d̂_i = d̂_world + R(ȳ_i,θ) d̂_body   (the observer's two parts, eso::Eso::disturbance_at)
//! ```
//!
//! and to first order around the nominal inputs `w̄` (the previous plan's, else the targets')
//!
//! ```text
//! δy_{i+1} = A_i δy_i + B_i δw_i,
//! A_i = (C A + Σ_m w̄_{i,m} C N_m) ∂φ/∂y(ȳ_i) + ∂d̂_i/∂y,   B_i = C B + [C N₁ φ(ȳ_i), C N₂ φ(ȳ_i)]
//! ```
//!
//! so `M_{ij} = A_i … A_{j+1} B_j` (3 × 3 products instead of `L × L`) and
//! `free = Ȳ − M W̄`. `∂φ/∂y` is a dictionary's closed form
//! ([`koopman::observables::Observables::jacobian_into`]), or central differences of the lift
//! (step [`LIFT_STEP`]) for a neural encoder.
use koopman::KoopmanModel;
use koopman::model::ModelWorkspace;
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x2, Vector2, Vector3};
use sim::State;

/// Step of the central differences of the lift (rad or m): their error, `O(h²)` against
/// rounding `O(ε/h)`, is below 1e-9 of the sensitivities at the poses of a robot.
const LIFT_STEP: f64 = 1e-5;

/// The one-step map `f(y, w) = C A φ(y) + Σ_m w_m C N_m φ(y) + C B w` at one point and its
/// Jacobians `A = ∂f/∂y`, `B = ∂f/∂w` (module docs, without the disturbance): the stage
/// linearization of the relifted prediction, and of the feedback between triggers
/// ([`crate::feedback`]).
#[derive(Debug, Clone)]
pub struct StageLinearization {
    ca: DMatrix<f64>,
    cn: Vec<DMatrix<f64>>,
    cb: Matrix3x2<f64>,
    /// `C A + Σ_m w_m C N_m` of the point being expanded.
    g: DMatrix<f64>,
    ws: ModelWorkspace,
    /// `φ(y)` of the point being expanded, and the lift of a probe point near it.
    z: DVector<f64>,
    z_probe: DVector<f64>,
    /// `∂φ/∂y` (`L × 3`) of a dictionary lift.
    jac: DMatrix<f64>,
}

/// One point's [`StageLinearization::at`]: `f(y, w)`, `A` and `B`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stage {
    /// `f(y, w)`.
    pub next: Vector3<f64>,
    /// `∂f/∂y = (C A + Σ_m w_m C N_m) ∂φ/∂y(y)`.
    pub a: Matrix3<f64>,
    /// `∂f/∂w = C B + [C N₁ φ(y), C N₂ φ(y)]`.
    pub b: Matrix3x2<f64>,
}

impl StageLinearization {
    /// The output maps of `model` and buffers for its lift.
    pub fn new(model: &KoopmanModel) -> Self {
        let l = model.lifted_dim();
        let cb = &model.c * &model.b;
        Self {
            ca: &model.c * &model.a,
            cn: model.n.iter().map(|n_m| &model.c * n_m).collect(),
            cb: Matrix3x2::from_fn(|r, c| cb[(r, c)]),
            g: DMatrix::zeros(3, l),
            ws: model.workspace(),
            z: DVector::zeros(l),
            z_probe: DVector::zeros(l),
            jac: DMatrix::zeros(l, 3),
        }
    }

    /// `G φ(y)` for the point's `G` (3 × L by the lift of `y`, kept in `z`, or in `z_probe`
    /// for a probe point of the central differences).
    fn g_lift(&mut self, model: &KoopmanModel, y: &State, probe: bool) -> Vector3<f64> {
        let z = if probe {
            &mut self.z_probe
        } else {
            &mut self.z
        };
        model.lift_into(y, &mut self.ws, z);
        Vector3::from_fn(|r, _| row_dot(&self.g, r, z))
    }

    /// `f(y, w)` and its Jacobians at `(y, w)`: `∂φ/∂y` in closed form for a dictionary
    /// ([`koopman::observables::Observables::jacobian_into`]), by central differences of the
    /// lift (step [`LIFT_STEP`]) for a neural encoder.
    pub fn at(&mut self, model: &KoopmanModel, y: &State, w: &Vector2<f64>) -> Stage {
        self.g.copy_from(&self.ca);
        for (m_idx, cn_m) in self.cn.iter().enumerate() {
            self.g.zip_apply(cn_m, |g, c| *g += w[m_idx] * c);
        }
        let gy = self.g_lift(model, y, false);
        // B = C B + [C N₁ φ(y), C N₂ φ(y)]
        let mut b = self.cb;
        for (m_idx, cn_m) in self.cn.iter().enumerate() {
            for r in 0..3 {
                b[(r, m_idx)] += row_dot(cn_m, r, &self.z);
            }
        }
        let a = if model.observables.jacobian_into(y, &mut self.jac) {
            let l = self.jac.nrows();
            Matrix3::from_fn(|r, c| (0..l).map(|k| self.g[(r, k)] * self.jac[(k, c)]).sum())
        } else {
            let h = LIFT_STEP;
            let mut a = Matrix3::zeros();
            for c in 0..3 {
                let (mut plus, mut minus) = (*y, *y);
                plus[c] += h;
                minus[c] -= h;
                let col = (self.g_lift(model, &plus, true) - self.g_lift(model, &minus, true))
                    / (2.0 * h);
                a.set_column(c, &col);
            }
            a
        };
        Stage {
            next: gy + self.cb * w,
            a,
            b,
        }
    }
}

/// The stage matrices and the nominal outputs of the relifted prediction along a plan.
#[derive(Debug, Clone)]
pub struct ReliftedExpansion {
    stage: StageLinearization,
    /// `A_i` and `B_i`, `i = 0 … N_max − 1`.
    a_stage: Vec<Matrix3<f64>>,
    b_stage: Vec<Matrix3x2<f64>>,
    /// Nominal outputs `ȳ_0 … ȳ_{N_max}`.
    ybar: Vec<Vector3<f64>>,
}

/// The observer's estimate in the relifted prediction: its world-frame part and its
/// body-frame position part (zero when the observer has none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutputDisturbance {
    /// World frame `[X, Y, θ]` per step.
    pub world: Vector3<f64>,
    /// Body frame `[forward, left]` per step, turned with the predicted heading.
    pub body: Vector2<f64>,
}

impl OutputDisturbance {
    /// `d̂` at heading `theta` and its derivative with respect to the heading.
    fn at(&self, theta: f64) -> (Vector3<f64>, Vector3<f64>) {
        let (s, c) = theta.sin_cos();
        let b = &self.body;
        (
            self.world + Vector3::new(c * b[0] - s * b[1], s * b[0] + c * b[1], 0.0),
            Vector3::new(-s * b[0] - c * b[1], c * b[0] - s * b[1], 0.0),
        )
    }
}

impl ReliftedExpansion {
    /// Buffers for horizons up to `n_max` of `model`.
    pub fn new(model: &KoopmanModel, n_max: usize) -> Self {
        Self {
            stage: StageLinearization::new(model),
            a_stage: vec![Matrix3::zeros(); n_max],
            b_stage: vec![Matrix3x2::zeros(); n_max],
            ybar: vec![Vector3::zeros(); n_max + 1],
        }
    }

    /// Expands the model along `nominal` (length ≥ `n`) from the measured `x0`: the nominal
    /// outputs and the stage matrices `A_i`, `B_i` ([`ReliftedExpansion::condense`] then
    /// writes `M` and `free`).
    pub fn update(
        &mut self,
        model: &KoopmanModel,
        x0: &State,
        n: usize,
        nominal: &[Vector2<f64>],
        disturbance: Option<&OutputDisturbance>,
    ) {
        assert!(
            n <= self.a_stage.len() && nominal.len() >= n,
            "horizon {n} or nominal inputs outside the buffers"
        );
        self.ybar[0] = *x0;
        for i in 0..n {
            let w = nominal[i];
            let y = self.ybar[i];
            let Stage { next, mut a, b } = self.stage.at(model, &y, &w);
            let (d, dd_dtheta) =
                disturbance.map_or((Vector3::zeros(), Vector3::zeros()), |d| d.at(y[2]));
            // the body part of d̂ turns with the predicted heading
            for r in 0..3 {
                a[(r, 2)] += dd_dtheta[r];
            }
            self.a_stage[i] = a;
            self.b_stage[i] = b;
            self.ybar[i + 1] = next + d;
        }
    }

    /// `M` (its leading `3n × 2n` block, lower block triangle) and `free = Ȳ − M W̄` (its
    /// leading `3n` rows) of the last [`ReliftedExpansion::update`] along `nominal`.
    pub fn condense(
        &self,
        n: usize,
        nominal: &[Vector2<f64>],
        m: &mut DMatrix<f64>,
        free: &mut DVector<f64>,
    ) {
        assert!(n <= self.a_stage.len() && nominal.len() >= n);
        // block column j: M_{jj} = B_j, M_{i+1,j} = A_{i+1} M_{ij}
        for j in 0..n {
            let mut s = self.b_stage[j];
            for i in j..n {
                if i > j {
                    s = self.a_stage[i] * s;
                }
                m.view_mut((3 * i, 2 * j), (3, 2)).copy_from(&s);
            }
        }
        // free = Ȳ − M W̄ (lower block triangular)
        for i in 0..n {
            let mut y = self.ybar[i + 1];
            for (j, w) in nominal.iter().enumerate().take(i + 1) {
                y -= m.fixed_view::<3, 2>(3 * i, 2 * j) * w;
            }
            free.rows_mut(3 * i, 3).copy_from(&y);
        }
    }
}

/// Row `r` of `a` times `v`, without a temporary.
fn row_dot(a: &DMatrix<f64>, r: usize, v: &DVector<f64>) -> f64 {
    (0..a.ncols()).map(|k| a[(r, k)] * v[k]).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analytic::{TestRng, random_model};
    use koopman::observables::EncoderInput;
    use koopman::{Activation, Mlp, Observables};

    /// `random_model` with a small tanh encoder of the heading in the place of its harmonics.
    fn encoder_model(seed: u64) -> KoopmanModel {
        let mut model = random_model(6, true, seed);
        let mut rng = TestRng::new(seed + 100);
        let net = Mlp::new(
            vec![
                DMatrix::from_fn(4, 2, |_, _| rng.next()),
                DMatrix::from_fn(3, 4, |_, _| rng.next()),
            ],
            vec![
                DVector::from_fn(4, |_, _| 0.3 * rng.next()),
                DVector::from_fn(3, |_, _| 0.3 * rng.next()),
            ],
            Activation::Tanh,
            "encoder",
        )
        .unwrap();
        model.observables = Observables::Encoder {
            net,
            input: EncoderInput::Heading,
            input_mean: DVector::zeros(2),
            input_std: DVector::from_element(2, 1.0),
        };
        model.validate().unwrap();
        model
    }

    /// The relifted rollout itself: `y_{i+1} = C (A φ(y_i) + B(φ(y_i)) w_i) + d̂(y_i)`.
    fn rollout(
        model: &KoopmanModel,
        x0: &State,
        w: &[Vector2<f64>],
        d: Option<&OutputDisturbance>,
    ) -> DVector<f64> {
        let mut y = *x0;
        let mut out = DVector::zeros(3 * w.len());
        for (i, wi) in w.iter().enumerate() {
            let z = model.step(&model.lift(&y), wi);
            y = model.output(&z) + d.map_or(Vector3::zeros(), |d| d.at(y[2]).0);
            out.rows_mut(3 * i, 3).copy_from(&y);
        }
        out
    }

    fn expand(
        model: &KoopmanModel,
        x0: &State,
        nominal: &[Vector2<f64>],
        d: Option<&OutputDisturbance>,
    ) -> (DMatrix<f64>, DVector<f64>) {
        let n = nominal.len();
        let mut e = ReliftedExpansion::new(model, n + 2);
        // NaN where nothing is written: an entry of the lower block triangle left out shows
        let mut m = DMatrix::from_element(3 * (n + 2), 2 * (n + 2), f64::NAN);
        let mut free = DVector::from_element(3 * (n + 2), f64::NAN);
        e.update(model, x0, n, nominal, d);
        e.condense(n, nominal, &mut m, &mut free);
        let mut m = m.view((0, 0), (3 * n, 2 * n)).into_owned();
        // the upper block triangle is neither written nor read (M is lower block triangular)
        for i in 0..n {
            for j in i + 1..n {
                m.view_mut((3 * i, 2 * j), (3, 2)).fill(0.0);
            }
        }
        (m, free.rows(0, 3 * n).into_owned())
    }

    #[test]
    fn m_is_the_derivative_of_the_relifted_rollout_for_dictionaries_and_encoders() {
        let n = 10;
        let x0 = State::new(0.4, -0.3, 2.2);
        let nominal: Vec<_> = (0..n)
            .map(|i| Vector2::new(0.8 + 0.05 * i as f64, 0.6 * (0.4 * i as f64).sin()))
            .collect();
        let d = OutputDisturbance {
            world: Vector3::new(1e-3, -2e-3, 5e-4),
            body: Vector2::new(3e-3, 1e-3),
        };
        for model in [
            random_model(7, true, 5),
            random_model(5, false, 6),
            encoder_model(7),
        ] {
            for dist in [None, Some(&d)] {
                let (m, free) = expand(&model, &x0, &nominal, dist);
                let h = 1e-6;
                for col in 0..2 * n {
                    let (mut plus, mut minus) = (nominal.clone(), nominal.clone());
                    plus[col / 2][col % 2] += h;
                    minus[col / 2][col % 2] -= h;
                    let fd = (rollout(&model, &x0, &plus, dist)
                        - rollout(&model, &x0, &minus, dist))
                        / (2.0 * h);
                    let err = (m.column(col) - fd).amax();
                    assert!(err < 1e-6, "column {col}: {err}");
                }
                // along the nominal inputs the prediction is the rollout
                let wv = DVector::from_iterator(2 * n, nominal.iter().flat_map(|v| [v[0], v[1]]));
                let exact = rollout(&model, &x0, &nominal, dist);
                assert!((&free + &m * wv - exact).amax() < 1e-12);
            }
        }
    }

    #[test]
    fn a_stage_is_the_one_step_map_and_its_derivatives() {
        let y = State::new(0.4, -0.3, 2.2);
        let w = Vector2::new(0.9, -0.4);
        let f = |model: &KoopmanModel, y: &State, w: &Vector2<f64>| {
            model.output(&model.step(&model.lift(y), w))
        };
        for model in [
            random_model(7, true, 5),
            random_model(5, false, 6),
            encoder_model(7),
        ] {
            let mut lin = StageLinearization::new(&model);
            let stage = lin.at(&model, &y, &w);
            assert!((stage.next - f(&model, &y, &w)).amax() < 1e-12);
            let h = 1e-6;
            for c in 0..3 {
                let (mut plus, mut minus) = (y, y);
                plus[c] += h;
                minus[c] -= h;
                let fd = (f(&model, &plus, &w) - f(&model, &minus, &w)) / (2.0 * h);
                assert!((stage.a.column(c) - fd).amax() < 1e-6, "∂f/∂y column {c}");
            }
            for c in 0..2 {
                let (mut plus, mut minus) = (w, w);
                plus[c] += h;
                minus[c] -= h;
                let fd = (f(&model, &y, &plus) - f(&model, &y, &minus)) / (2.0 * h);
                assert!((stage.b.column(c) - fd).amax() < 1e-6, "∂f/∂w column {c}");
            }
        }
    }

    #[test]
    fn on_a_straight_the_relifted_model_repeats_its_one_step_map() {
        // the lifted rollout of a fitted model drifts from its own one-step map (module docs);
        // the relifted one is that map, step after step
        let model = koopman::BuiltinModel::Default.load(0.05, 5).unwrap();
        let n = 25;
        let x0 = State::new(20.0, 1.0, 0.0);
        let w = vec![Vector2::new(1.2, 0.0); n];
        let (m, free) = expand(&model, &x0, &w, None);
        let wv = DVector::from_iterator(2 * n, w.iter().flat_map(|v| [v[0], v[1]]));
        let y = free + m * wv;
        let mut x = x0;
        for wi in &w {
            x = model.output(&model.step(&model.lift(&x), wi));
        }
        assert!((y[3 * (n - 1)] - x[0]).abs() < 1e-12);
        let mut z = model.lift(&x0);
        for wi in &w {
            z = model.step(&z, wi);
        }
        // the lifted rollout falls more than 5 mm behind
        assert!(y[3 * (n - 1)] - model.output(&z)[0] > 5e-3);
    }
}
