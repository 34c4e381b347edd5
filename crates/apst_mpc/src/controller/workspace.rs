//! The controller's scratch: every buffer a step writes and reads again, allocated once at
//! construction for the largest horizon `N0` and borrowed by the step's stages (nothing in
//! the control loop allocates). None of it carries information from one step to the next.
use crate::input_cost::{InputCost, StageMap};
use crate::targets::StepTarget;
use koopman::KoopmanModel;
use koopman::model::ModelWorkspace;
use nalgebra::{DMatrix, DVector, Vector2, Vector3};

/// The buffers of one step (module docs).
pub(super) struct Workspace {
    /// The lift's own buffers.
    pub(super) lift: ModelWorkspace,
    /// `z₀ = φ(x)` of the state the step's problem starts from (the measured one, or with an
    /// actuation model the one the commands in flight lead to).
    pub(super) z0: DVector<f64>,
    /// With an actuation model, `φ` of the measured state (the observer's).
    pub(super) z_measured: DVector<f64>,
    /// The lifted buffers of the offset-free prediction: `φ(x_i + d̂_i)`, `φ(x_i)`, and
    /// `Δz_i = φ(x_i + d̂_i) − φ(x_i)` (one for the world frame, one per stage).
    pub(super) z_shift: DVector<f64>,
    pub(super) z_base: DVector<f64>,
    pub(super) dz: DVector<f64>,
    pub(super) dz_stage: Vec<DVector<f64>>,
    /// The observer's one-step prediction: `z⁺` and `y_n = C z⁺`.
    pub(super) z_next: DVector<f64>,
    pub(super) y_next: Vector3<f64>,
    /// The input compensation's `B(z₀)`, `C B(z₀)` and `(C B)† d̂`.
    pub(super) b_at: DMatrix<f64>,
    pub(super) cb: DMatrix<f64>,
    pub(super) u_d: DVector<f64>,
    /// The reference window of the horizon.
    pub(super) window: Window,
    /// The nominal inputs `w̄_i` the prediction is expanded along.
    pub(super) nominal: Vec<Vector2<f64>>,
    /// The inverse input map's expansion per stage, and the input terms of the cost.
    pub(super) stage_maps: Vec<StageMap>,
    pub(super) input_cost: InputCost,
    /// The plan's stage costs `G_i` (eq. 32) and predicted errors `y_e*(k_j + i + 1 | k_j)`.
    pub(super) stage_costs: Vec<f64>,
    pub(super) errors: Vec<Vector3<f64>>,
}

/// The reference of one solve's horizon, as the problem uses it.
pub(super) struct Window {
    /// The stacked output references `y_r(k + 1 … k + n)`, the heading next to the robot's.
    pub(super) y_ref: Vec<f64>,
    /// The stacked model-input references `w_r(k … k + n − 1)`.
    pub(super) w_ref: Vec<f64>,
    /// The robot's reference inputs of the stages (or `w_ref` with the cost in model units).
    pub(super) u_ref: Vec<Vector2<f64>>,
    /// The reference heading at the window's points `0 … n` (the model's, or the nominal).
    pub(super) heading: Vec<f64>,
    /// The model's targets per stage, when the feed-forward comes from the model.
    pub(super) targets: Vec<Option<StepTarget>>,
}

impl Workspace {
    /// Buffers for horizons up to `n0` of `model`.
    pub(super) fn new(model: &KoopmanModel, n0: usize) -> Self {
        let l = model.lifted_dim();
        Self {
            lift: model.workspace(),
            z0: DVector::zeros(l),
            z_measured: DVector::zeros(l),
            z_shift: DVector::zeros(l),
            z_base: DVector::zeros(l),
            dz: DVector::zeros(l),
            dz_stage: vec![DVector::zeros(l); n0],
            z_next: DVector::zeros(l),
            y_next: Vector3::zeros(),
            b_at: DMatrix::zeros(l, 2),
            cb: DMatrix::zeros(3, 2),
            u_d: DVector::zeros(2),
            window: Window {
                y_ref: vec![0.0; 3 * n0],
                w_ref: vec![0.0; 2 * n0],
                u_ref: vec![Vector2::zeros(); n0],
                heading: vec![0.0; n0 + 1],
                targets: vec![None; n0],
            },
            nominal: vec![Vector2::zeros(); n0],
            stage_maps: vec![StageMap::identity(); n0],
            input_cost: InputCost::new(n0),
            stage_costs: vec![0.0; n0],
            errors: vec![Vector3::zeros(); n0],
        }
    }
}

impl Window {
    /// `y_r(k + i + 1)`, the output reference of stage `i`.
    pub(super) fn output(&self, i: usize) -> Vector3<f64> {
        Vector3::new(
            self.y_ref[3 * i],
            self.y_ref[3 * i + 1],
            self.y_ref[3 * i + 2],
        )
    }
}
