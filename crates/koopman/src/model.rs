//! The shared prediction interface of every model kind.
use crate::observables::LiftWorkspace;
use crate::{KoopmanError, Mlp, Observables};
use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
use serde::{Deserialize, Serialize};
use sim::{Input, State};
use std::collections::BTreeMap;

/// How a model was made (Table 3's rows).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// Local linearization of the nominal bicycle.
    Linearized,
    /// EDMD with an explicit dictionary (eqs. 5–8).
    Edmd,
    /// Deep EDMD: a learned encoder/decoder (§2.2).
    DeepKoopman,
}

impl ModelKind {
    /// Name as stored in model files.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Linearized => "linearized",
            ModelKind::Edmd => "edmd",
            ModelKind::DeepKoopman => "deep-koopman",
        }
    }
}

/// Whether the lifted dynamics are linear or bilinear in the input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Structure {
    /// `z⁺ = A z + B w` (the paper's).
    Linear,
    /// `z⁺ = A z + B w + Σᵢ wᵢ Nᵢ z` (docs/design.md#bilinear, ours).
    Bilinear,
}

impl Structure {
    /// Every structure, in the order the tools list them.
    pub const ALL: [Structure; 2] = [Structure::Linear, Structure::Bilinear];

    /// The one spelling of the structure: in model files (`__metadata__.structure`), in serde
    /// (the same kebab-case names), on the command line and in Python (`"linear"`, `"bilinear"`).
    pub fn name(self) -> &'static str {
        match self {
            Structure::Linear => "linear",
            Structure::Bilinear => "bilinear",
        }
    }

    /// The accepted names in words, for error messages: `linear or bilinear`.
    pub fn expected() -> String {
        Self::ALL.map(Self::name).join(" or ")
    }
}

impl std::fmt::Display for Structure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Structure {
    type Err = KoopmanError;

    /// The inverse of [`Structure::name`]; anything else is an [`KoopmanError::InvalidConfig`]
    /// of the field `structure`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|st| st.name() == s)
            .ok_or_else(|| KoopmanError::InvalidConfig {
                field: "structure".into(),
                value: format!("`{s}`"),
                allowed: Self::expected(),
            })
    }
}

/// The model's input `w` as a function of the physical input `u = [v, δ]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum InputMap {
    /// `w = u`.
    Identity,
    /// `w = [v, v tan δ / ℓ]`: speed and nominal yaw rate (docs/design.md#input-map).
    SpeedYawRate {
        /// The nominal wheelbase `ℓ` (m).
        wheelbase: f64,
    },
    /// `w = [v cos β, v cos β tan δ / ℓ]` with the slip `β = atan(ℓr tan δ / ℓ)`: the speed of
    /// the rear axle and the yaw rate of the nominal kinematic bicycle (docs/design.md#input-map).
    /// With it the bicycle (docs/design.md#plant) is exactly bilinear in `[cos θ, sin θ] × w`:
    /// `Ẋ = w₁ cos θ − ℓr w₂ sin θ`, `Ẏ = w₁ sin θ + ℓr w₂ cos θ`, `θ̇ = w₂`, where the map
    /// `SpeedYawRate` leaves the factor `cos β` of every term out.
    RearSpeedYawRate {
        /// The nominal wheelbase `ℓ` (m).
        wheelbase: f64,
        /// The nominal distance `ℓr` (m) from the rear axle to the point whose speed is `v`.
        rear_axle_distance: f64,
    },
}

impl InputMap {
    /// `SpeedYawRate` with the nominal bicycle's wheelbase.
    pub fn speed_yaw_rate(params: &sim::BicycleParams) -> Self {
        InputMap::SpeedYawRate {
            wheelbase: params.wheelbase,
        }
    }

    /// `RearSpeedYawRate` with the nominal bicycle's wheelbase and rear axle distance.
    pub fn rear_speed_yaw_rate(params: &sim::BicycleParams) -> Self {
        InputMap::RearSpeedYawRate {
            wheelbase: params.wheelbase,
            rear_axle_distance: params.rear_axle_distance,
        }
    }

    /// The wheelbase `ℓ` of a map that has one.
    pub fn wheelbase(&self) -> Option<f64> {
        match *self {
            InputMap::Identity => None,
            InputMap::SpeedYawRate { wheelbase } | InputMap::RearSpeedYawRate { wheelbase, .. } => {
                Some(wheelbase)
            }
        }
    }

    /// Checks the map's parameters: `ℓ > 0` and `0 ≤ ℓr ≤ ℓ`, naming the bad field.
    pub fn validate(&self) -> Result<(), KoopmanError> {
        let bad = |field: &str, value: f64, allowed: &str| KoopmanError::InvalidConfig {
            field: format!("input_map.{field}"),
            value: value.to_string(),
            allowed: allowed.into(),
        };
        if let Some(wheelbase) = self.wheelbase()
            && !(wheelbase.is_finite() && wheelbase > 0.0)
        {
            return Err(bad("wheelbase", wheelbase, "> 0"));
        }
        if let InputMap::RearSpeedYawRate {
            wheelbase,
            rear_axle_distance,
        } = *self
            && !(rear_axle_distance.is_finite() && (0.0..=wheelbase).contains(&rear_axle_distance))
        {
            return Err(bad(
                "rear_axle_distance",
                rear_axle_distance,
                "[0, wheelbase]",
            ));
        }
        Ok(())
    }

    /// `w = g(u)`.
    pub fn to_model(&self, u: &Input) -> Vector2<f64> {
        match *self {
            InputMap::Identity => *u,
            InputMap::SpeedYawRate { wheelbase } => {
                Vector2::new(u[0], u[0] * u[1].tan() / wheelbase)
            }
            InputMap::RearSpeedYawRate {
                wheelbase,
                rear_axle_distance,
            } => {
                let tan_delta = u[1].tan();
                // cos β = 1 / √(1 + tan² β), tan β = ℓr tan δ / ℓ
                let rear_speed = u[0] / (rear_axle_distance * tan_delta / wheelbase).hypot(1.0);
                Vector2::new(rear_speed, rear_speed * tan_delta / wheelbase)
            }
        }
    }

    /// `u = g⁻¹(w)`: `δ = atan(ℓ w₂ / w₁)` (both maps), and `v = w₁` or, for
    /// `RearSpeedYawRate`, `v = w₁ / cos β = sign(w₁) √(w₁² + ℓr² w₂²)`; when
    /// `|w₁| < speed_epsilon` the steering is held at `previous_delta` (it is not observable
    /// from `w` at a standstill).
    pub fn to_physical(&self, w: &Vector2<f64>, previous_delta: f64, speed_epsilon: f64) -> Input {
        match *self {
            InputMap::Identity => *w,
            InputMap::SpeedYawRate { wheelbase } => {
                if w[0].abs() < speed_epsilon {
                    Input::new(w[0], previous_delta)
                } else {
                    Input::new(w[0], (wheelbase * w[1] / w[0]).atan())
                }
            }
            InputMap::RearSpeedYawRate {
                wheelbase,
                rear_axle_distance,
            } => {
                if w[0].abs() < speed_epsilon {
                    let tan_beta = rear_axle_distance * previous_delta.tan() / wheelbase;
                    Input::new(w[0] * tan_beta.hypot(1.0), previous_delta)
                } else {
                    let speed = w[0].signum() * w[0].hypot(rear_axle_distance * w[1]);
                    Input::new(speed, (wheelbase * w[1] / w[0]).atan())
                }
            }
        }
    }

    /// `∂u/∂w` of [`InputMap::to_physical`] at `w` (`w₁ ≠ 0`; the identity without a map).
    pub fn inverse_jacobian(&self, w: &Vector2<f64>) -> Matrix2<f64> {
        match *self {
            InputMap::Identity => Matrix2::identity(),
            InputMap::SpeedYawRate { wheelbase } => inverse_input_map_jacobian(wheelbase, w),
            InputMap::RearSpeedYawRate {
                wheelbase,
                rear_axle_distance,
            } => {
                let mut j = inverse_input_map_jacobian(wheelbase, w);
                let lr_w2 = rear_axle_distance * w[1];
                let speed = w[0].hypot(lr_w2);
                let sign = w[0].signum();
                j[(0, 0)] = sign * w[0] / speed;
                j[(0, 1)] = sign * rear_axle_distance * lr_w2 / speed;
                j
            }
        }
    }
}

/// Free-form record of how a model was made (method, data, options, tool version).
pub type Provenance = BTreeMap<String, String>;

/// A lifted prediction model: lift, step, output, decode (see the crate docs).
#[derive(Debug, Clone, PartialEq)]
pub struct KoopmanModel {
    /// Model kind.
    pub kind: ModelKind,
    /// Input map `w = g(u)`.
    pub input_map: InputMap,
    /// The lift `φ`.
    pub observables: Observables,
    /// `A` (`L × L`).
    pub a: DMatrix<f64>,
    /// `B` (`L × m`).
    pub b: DMatrix<f64>,
    /// Bilinear terms `Nᵢ` (`L × L` each, one per input); empty for a linear model.
    pub n: Vec<DMatrix<f64>>,
    /// `C` (`3 × L`).
    pub c: DMatrix<f64>,
    /// Decoder network (deep Koopman); `None` decodes with `C`.
    pub decoder: Option<Mlp>,
    /// Sample time the model steps over (s).
    pub dt: f64,
    /// How the model was made.
    pub provenance: Provenance,
}

/// Scratch memory for allocation-free use of a model in a control loop.
#[derive(Debug, Clone)]
pub struct ModelWorkspace {
    lift: LiftWorkspace,
    decoder: Vec<DVector<f64>>,
}

impl KoopmanModel {
    /// Checks that every dimension agrees and every value is finite.
    pub fn validate(&self) -> Result<(), KoopmanError> {
        self.observables.validate()?;
        let l = self.observables.dim();
        let shape = |m: &DMatrix<f64>| format!("{}×{}", m.nrows(), m.ncols());
        if self.a.shape() != (l, l) {
            return Err(KoopmanError::dimension(
                "A",
                format!("{l}×{l}"),
                shape(&self.a),
            ));
        }
        if self.b.nrows() != l || self.b.ncols() == 0 {
            return Err(KoopmanError::dimension(
                "B",
                format!("{l}×m"),
                shape(&self.b),
            ));
        }
        if self.c.shape() != (3, l) {
            return Err(KoopmanError::dimension(
                "C",
                format!("3×{l}"),
                shape(&self.c),
            ));
        }
        if !self.n.is_empty() && self.n.len() != self.b.ncols() {
            return Err(KoopmanError::dimension(
                "N",
                format!("{} matrices (one per input) or none", self.b.ncols()),
                self.n.len(),
            ));
        }
        for (i, ni) in self.n.iter().enumerate() {
            if ni.shape() != (l, l) {
                return Err(KoopmanError::dimension(
                    format!("N{i}"),
                    format!("{l}×{l}"),
                    shape(ni),
                ));
            }
        }
        if self.b.ncols() != 2 {
            return Err(KoopmanError::dimension(
                "B columns (inputs)",
                2,
                self.b.ncols(),
            ));
        }
        if let Some(d) = &self.decoder {
            if d.input_dim() != l || d.output_dim() != 3 {
                return Err(KoopmanError::dimension(
                    "decoder",
                    format!("{l} → 3"),
                    format!("{} → {}", d.input_dim(), d.output_dim()),
                ));
            }
            d.check_finite("decoder")?;
        }
        let named = [("A", &self.a), ("B", &self.b), ("C", &self.c)];
        for (name, m) in named {
            if m.iter().any(|v| !v.is_finite()) {
                return Err(KoopmanError::NonFinite { what: name.into() });
            }
        }
        for (i, ni) in self.n.iter().enumerate() {
            if ni.iter().any(|v| !v.is_finite()) {
                return Err(KoopmanError::NonFinite {
                    what: format!("N{i}"),
                });
            }
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(KoopmanError::InvalidConfig {
                field: "dt".into(),
                value: self.dt.to_string(),
                allowed: "> 0".into(),
            });
        }
        self.input_map.validate()
    }

    /// Linear or bilinear.
    pub fn structure(&self) -> Structure {
        if self.n.is_empty() {
            Structure::Linear
        } else {
            Structure::Bilinear
        }
    }

    /// Lifted dimension `L`.
    pub fn lifted_dim(&self) -> usize {
        self.a.nrows()
    }

    /// Number of model inputs `m`.
    pub fn input_dim(&self) -> usize {
        self.b.ncols()
    }

    /// Scratch memory for the `*_into` methods.
    pub fn workspace(&self) -> ModelWorkspace {
        ModelWorkspace {
            lift: self.observables.workspace(),
            decoder: self
                .decoder
                .as_ref()
                .map(|d| d.scratch())
                .unwrap_or_default(),
        }
    }

    /// `z = φ(x)` into `out` without allocating.
    pub fn lift_into(&self, x: &State, ws: &mut ModelWorkspace, out: &mut DVector<f64>) {
        self.observables
            .lift_into(x, &mut ws.lift, out.as_mut_slice());
    }

    /// `z = φ(x)`.
    pub fn lift(&self, x: &State) -> DVector<f64> {
        let mut ws = self.workspace();
        let mut z = DVector::zeros(self.lifted_dim());
        self.lift_into(x, &mut ws, &mut z);
        z
    }

    /// The model input `w = g(u)`.
    pub fn model_input(&self, u: &Input) -> Vector2<f64> {
        self.input_map.to_model(u)
    }

    /// The input matrix at `z`: `B(z) = B + [N₁ z, …, N_m z]`, so that the bilinear step is
    /// `z⁺ = A z + B(z) w`; `B` itself for a linear model. Writes into `out` (`L × m`).
    pub fn input_matrix_at(&self, z: &DVector<f64>, out: &mut DMatrix<f64>) {
        out.copy_from(&self.b);
        for (i, ni) in self.n.iter().enumerate() {
            let mut col = out.column_mut(i);
            col.gemv(1.0, ni, z, 1.0);
        }
    }

    /// `z⁺ = A z + B w + Σᵢ wᵢ Nᵢ z` into `out` without allocating.
    pub fn step_into(&self, z: &DVector<f64>, w: &Vector2<f64>, out: &mut DVector<f64>) {
        out.gemv(1.0, &self.a, z, 0.0);
        out.gemv(1.0, &self.b, w, 1.0);
        for (i, ni) in self.n.iter().enumerate() {
            out.gemv(w[i], ni, z, 1.0);
        }
    }

    /// `z⁺` for the model input `w`.
    pub fn step(&self, z: &DVector<f64>, w: &Vector2<f64>) -> DVector<f64> {
        let mut out = DVector::zeros(self.lifted_dim());
        self.step_into(z, w, &mut out);
        out
    }

    /// `y = C z`.
    pub fn output(&self, z: &DVector<f64>) -> State {
        let y = &self.c * z;
        State::new(y[0], y[1], y[2])
    }

    /// `x̂ = decoder(z)`, or `C z` when the model has no decoder.
    pub fn decode_with(&self, z: &DVector<f64>, ws: &mut ModelWorkspace) -> State {
        match &self.decoder {
            Some(d) => {
                let mut out = [0.0; 3];
                d.forward_into(z.as_slice(), &mut ws.decoder, &mut out);
                State::from(out)
            }
            None => self.output(z),
        }
    }

    /// `x̂ = decoder(z)`, or `C z`.
    pub fn decode(&self, z: &DVector<f64>) -> State {
        let mut ws = self.workspace();
        self.decode_with(z, &mut ws)
    }

    /// Open-loop multi-step prediction from `x0` under the physical inputs `inputs`: the lifted
    /// state is propagated (eq. 12) and decoded at every step. Returns `inputs.len() + 1` states,
    /// the first `decode(lift(x0))`.
    pub fn rollout(&self, x0: &State, inputs: &[Input]) -> Vec<State> {
        let mut ws = self.workspace();
        let mut z = DVector::zeros(self.lifted_dim());
        self.lift_into(x0, &mut ws, &mut z);
        let mut next = DVector::zeros(self.lifted_dim());
        let mut out = Vec::with_capacity(inputs.len() + 1);
        out.push(self.decode_with(&z, &mut ws));
        for u in inputs {
            self.step_into(&z, &self.model_input(u), &mut next);
            std::mem::swap(&mut z, &mut next);
            out.push(self.decode_with(&z, &mut ws));
        }
        out
    }

    /// `C A` (`3 × L`), for the ESO.
    pub fn ca(&self) -> DMatrix<f64> {
        &self.c * &self.a
    }

    /// `C B` (`3 × m`), for the ESO; with a bilinear model, see [`KoopmanModel::input_matrix_at`].
    pub fn cb(&self) -> DMatrix<f64> {
        &self.c * &self.b
    }

    /// Spectral radius of `A` (largest eigenvalue magnitude).
    pub fn spectral_radius(&self) -> f64 {
        self.a
            .complex_eigenvalues()
            .iter()
            .map(|e| e.norm())
            .fold(0.0, f64::max)
    }

    /// A warning when the free prediction `z(k + i) = A^i z(k)` grows by more than
    /// [`MAX_HORIZON_GROWTH`] over `horizon` steps (`ρ(A)^N`, `ρ` the spectral radius of `A`):
    /// its plans then diverge within one horizon, and a controller on it falls back on most
    /// steps.
    pub fn unstable_prediction_warning(&self, horizon: usize) -> Option<String> {
        let rho = self.spectral_radius();
        let growth = rho.powi(horizon.min(i32::MAX as usize) as i32);
        (growth.is_nan() || growth > MAX_HORIZON_GROWTH).then(|| {
            format!(
                "its prediction is unstable over the horizon: ρ(A) = {rho:.6}, ρ(A)^{horizon} = {growth:.3e} > {MAX_HORIZON_GROWTH} (expect failed solves and fallbacks; refit or check the file)"
            )
        })
    }
}

/// The largest growth `ρ(A)^N` of a free prediction over the horizon that passes without
/// [`KoopmanModel::unstable_prediction_warning`].
pub const MAX_HORIZON_GROWTH: f64 = 10.0;

/// `∂u/∂w` of `u = g⁻¹(w) = [w₁, atan(ℓ w₂ / w₁)]` at `w`.
pub fn inverse_input_map_jacobian(wheelbase: f64, w: &Vector2<f64>) -> Matrix2<f64> {
    let q = wheelbase * w[1] / w[0];
    let d = 1.0 / (1.0 + q * q);
    Matrix2::new(1.0, 0.0, -q / w[0] * d, wheelbase / w[0] * d)
}

#[cfg(test)]
mod input_map_tests {
    use super::*;
    use sim::BicycleParams;

    fn rear_map() -> InputMap {
        InputMap::rear_speed_yaw_rate(&BicycleParams::nominal())
    }

    #[test]
    fn rear_speed_map_makes_the_nominal_bicycle_bilinear() {
        // Ẋ = w₁ cos θ − ℓr w₂ sin θ, Ẏ = w₁ sin θ + ℓr w₂ cos θ, θ̇ = w₂ (K = 0)
        let p = BicycleParams::nominal();
        let map = rear_map();
        for (v, delta, theta) in [(1.2, 0.5, 0.3), (0.4, -0.6, 2.9), (-0.7, 0.2, -1.1)] {
            let x = State::new(0.3, -2.0, theta);
            let u = Input::new(v, delta);
            let f = crate::linearize::dynamics(&p, &x, &u);
            let w = map.to_model(&u);
            let (s, c) = theta.sin_cos();
            let lr = p.rear_axle_distance;
            let bilinear = State::new(w[0] * c - lr * w[1] * s, w[0] * s + lr * w[1] * c, w[1]);
            assert!((f - bilinear).norm() < 1e-12, "{f:?} against {bilinear:?}");
        }
    }

    #[test]
    fn rear_speed_map_inverts_and_its_jacobian_is_the_derivative() {
        let map = rear_map();
        for u in [
            Input::new(1.2, 0.5),
            Input::new(0.3, -0.6),
            Input::new(-0.8, 0.1),
        ] {
            let w = map.to_model(&u);
            assert!((map.to_physical(&w, 0.0, 1e-6) - u).norm() < 1e-12);
            let j = map.inverse_jacobian(&w);
            let h = 1e-6;
            for col in 0..2 {
                let mut dw = Vector2::zeros();
                dw[col] = h;
                let fd = (map.to_physical(&(w + dw), 0.0, 1e-9)
                    - map.to_physical(&(w - dw), 0.0, 1e-9))
                    / (2.0 * h);
                assert!((j.column(col) - fd).norm() < 1e-7, "{u:?} column {col}");
            }
        }
        // at a standstill the steering is held and the speed follows w₁ / cos β
        let u = map.to_physical(&Vector2::new(1e-5, 0.0), 0.4, 1e-3);
        assert_eq!(u[1], 0.4);
        assert!((map.to_model(&u)[0] - 1e-5).abs() < 1e-15);
    }

    #[test]
    fn input_map_validation_names_the_field() {
        let bad = InputMap::RearSpeedYawRate {
            wheelbase: 0.5,
            rear_axle_distance: 0.6,
        };
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("input_map.rear_axle_distance"), "{e}");
        let e = InputMap::SpeedYawRate { wheelbase: -1.0 }
            .validate()
            .unwrap_err()
            .to_string();
        assert!(e.contains("input_map.wheelbase"), "{e}");
        assert!(rear_map().validate().is_ok());
    }
}
