//! The shared prediction interface of every model kind.
use crate::observables::LiftWorkspace;
use crate::{KoopmanError, Mlp, Observables};
use nalgebra::{DMatrix, DVector, Vector2};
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
}

impl InputMap {
    /// `w = g(u)`.
    pub fn to_model(&self, u: &Input) -> Vector2<f64> {
        match *self {
            InputMap::Identity => *u,
            InputMap::SpeedYawRate { wheelbase } => {
                Vector2::new(u[0], u[0] * u[1].tan() / wheelbase)
            }
        }
    }

    /// `u = g⁻¹(w)`: `δ = atan(ℓ w₂ / w₁)`; when `|w₁| < speed_epsilon` the steering is held at
    /// `previous_delta` (it is not observable from `w` at a standstill).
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
        if let InputMap::SpeedYawRate { wheelbase } = self.input_map
            && !(wheelbase.is_finite() && wheelbase > 0.0)
        {
            return Err(KoopmanError::InvalidConfig {
                field: "input_map.wheelbase".into(),
                value: wheelbase.to_string(),
                allowed: "> 0".into(),
            });
        }
        Ok(())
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
}
