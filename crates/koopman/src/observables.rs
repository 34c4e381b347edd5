//! Observables `φ(x)`: an explicit dictionary (EDMD, linearization) or a neural encoder (deep
//! Koopman, paper eq. 11: `z = [x; enc(x)]`).
use crate::{KoopmanError, Mlp};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use sim::State;

/// One dictionary function of the physical state `x = [X, Y, θ]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Feature {
    /// The state component `x[index]`.
    State {
        /// 0 = X, 1 = Y, 2 = θ.
        index: usize,
    },
    /// The constant 1 (an affine term).
    Constant,
    /// `sin(k θ)`.
    SinHeading {
        /// Harmonic `k ≥ 1`.
        harmonic: u32,
    },
    /// `cos(k θ)`.
    CosHeading {
        /// Harmonic `k ≥ 1`.
        harmonic: u32,
    },
    /// `Xᵃ Yᵇ θᶜ`.
    Monomial {
        /// Exponents `[a, b, c]`.
        exponents: [u32; 3],
    },
    /// Gaussian RBF `exp(−‖x − c‖² / (2 σ²))`.
    Rbf {
        /// Centre `c`.
        center: [f64; 3],
        /// Width `σ > 0`.
        width: f64,
    },
}

impl Feature {
    /// Evaluates the feature at `x`.
    pub fn eval(&self, x: &State) -> f64 {
        match *self {
            Feature::State { index } => x[index],
            Feature::Constant => 1.0,
            Feature::SinHeading { harmonic } => (harmonic as f64 * x[2]).sin(),
            Feature::CosHeading { harmonic } => (harmonic as f64 * x[2]).cos(),
            Feature::Monomial { exponents } => {
                x[0].powi(exponents[0] as i32)
                    * x[1].powi(exponents[1] as i32)
                    * x[2].powi(exponents[2] as i32)
            }
            Feature::Rbf { center, width } => {
                let d2 = (x[0] - center[0]).powi(2)
                    + (x[1] - center[1]).powi(2)
                    + (x[2] - center[2]).powi(2);
                (-d2 / (2.0 * width * width)).exp()
            }
        }
    }

    /// The gradient `∂f/∂x` of the feature at `x`.
    pub fn gradient(&self, x: &State) -> [f64; 3] {
        match *self {
            Feature::State { index } => {
                let mut g = [0.0; 3];
                g[index] = 1.0;
                g
            }
            Feature::Constant => [0.0; 3],
            Feature::SinHeading { harmonic } => {
                let k = harmonic as f64;
                [0.0, 0.0, k * (k * x[2]).cos()]
            }
            Feature::CosHeading { harmonic } => {
                let k = harmonic as f64;
                [0.0, 0.0, -k * (k * x[2]).sin()]
            }
            Feature::Monomial { exponents } => {
                let slope = |v: f64, e: u32| {
                    if e == 0 {
                        0.0
                    } else {
                        e as f64 * v.powi(e as i32 - 1)
                    }
                };
                let p = [0, 1, 2].map(|i| x[i].powi(exponents[i] as i32));
                let d = [0, 1, 2].map(|i| slope(x[i], exponents[i]));
                [d[0] * p[1] * p[2], p[0] * d[1] * p[2], p[0] * p[1] * d[2]]
            }
            Feature::Rbf { center, width } => {
                let v = self.eval(x);
                let s2 = width * width;
                [0, 1, 2].map(|i| -v * (x[i] - center[i]) / s2)
            }
        }
    }

    fn validate(&self, i: usize) -> Result<(), KoopmanError> {
        let bad = |value: String, allowed: &str| KoopmanError::InvalidConfig {
            field: format!("observables.features[{i}]"),
            value,
            allowed: allowed.into(),
        };
        match *self {
            Feature::State { index } if index > 2 => {
                Err(bad(format!("state index {index}"), "0, 1 or 2"))
            }
            Feature::SinHeading { harmonic } | Feature::CosHeading { harmonic }
                if harmonic == 0 =>
            {
                Err(bad("harmonic 0".into(), "harmonic ≥ 1"))
            }
            Feature::Rbf { center, width }
                if !(width.is_finite() && width > 0.0) || center.iter().any(|c| !c.is_finite()) =>
            {
                Err(bad(
                    format!("rbf width {width}"),
                    "finite centre, width > 0",
                ))
            }
            _ => Ok(()),
        }
    }
}

/// What the encoder reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EncoderInput {
    /// The full state `[X, Y, θ]` (the paper's encoder).
    FullState,
    /// `[sin θ, cos θ]` only (docs/design.md#symmetry: our default).
    Heading,
}

impl EncoderInput {
    /// Width of the encoder's input.
    pub fn width(self) -> usize {
        match self {
            EncoderInput::FullState => 3,
            EncoderInput::Heading => 2,
        }
    }

    /// Writes the encoder's raw input for `x` to `out`.
    pub fn write(self, x: &State, out: &mut [f64]) {
        match self {
            EncoderInput::FullState => out.copy_from_slice(x.as_slice()),
            EncoderInput::Heading => {
                out[0] = x[2].sin();
                out[1] = x[2].cos();
            }
        }
    }
}

/// The lift `φ`.
#[derive(Debug, Clone, PartialEq)]
pub enum Observables {
    /// `z = [f₁(x), …, f_L(x)]`.
    Dictionary(Vec<Feature>),
    /// `z = [x; enc((g(x) − mean) / std)]` with `g` the encoder input.
    Encoder {
        /// The encoder network.
        net: Mlp,
        /// What it reads.
        input: EncoderInput,
        /// Normalization mean of the encoder's input.
        input_mean: DVector<f64>,
        /// Normalization standard deviation of the encoder's input.
        input_std: DVector<f64>,
    },
}

/// Scratch memory for an allocation-free lift.
#[derive(Debug, Clone)]
pub struct LiftWorkspace {
    input: Vec<f64>,
    layers: Vec<DVector<f64>>,
}

impl Observables {
    /// The identity dictionary `z = x`.
    pub fn identity() -> Self {
        Observables::Dictionary((0..3).map(|index| Feature::State { index }).collect())
    }

    /// Lifted dimension `L`.
    pub fn dim(&self) -> usize {
        match self {
            Observables::Dictionary(f) => f.len(),
            Observables::Encoder { net, .. } => 3 + net.output_dim(),
        }
    }

    /// Checks the features or the encoder's widths and normalization.
    pub fn validate(&self) -> Result<(), KoopmanError> {
        match self {
            Observables::Dictionary(features) => {
                if features.is_empty() {
                    return Err(KoopmanError::InvalidConfig {
                        field: "observables.features".into(),
                        value: "empty".into(),
                        allowed: "at least one feature".into(),
                    });
                }
                features
                    .iter()
                    .enumerate()
                    .try_for_each(|(i, f)| f.validate(i))
            }
            Observables::Encoder {
                net,
                input,
                input_mean,
                input_std,
            } => {
                let w = input.width();
                net.check_finite("encoder")?;
                if net.input_dim() != w {
                    return Err(KoopmanError::dimension("encoder input", w, net.input_dim()));
                }
                if input_mean.len() != w || input_std.len() != w {
                    return Err(KoopmanError::dimension(
                        "encoder normalization",
                        w,
                        format!("mean {}, std {}", input_mean.len(), input_std.len()),
                    ));
                }
                if input_mean.iter().any(|v| !v.is_finite())
                    || input_std.iter().any(|v| !(v.is_finite() && *v > 0.0))
                {
                    return Err(KoopmanError::NonFinite {
                        what: "encoder normalization (std must be > 0)".into(),
                    });
                }
                Ok(())
            }
        }
    }

    /// Scratch memory for [`Observables::lift_into`].
    pub fn workspace(&self) -> LiftWorkspace {
        match self {
            Observables::Dictionary(_) => LiftWorkspace {
                input: Vec::new(),
                layers: Vec::new(),
            },
            Observables::Encoder { net, input, .. } => LiftWorkspace {
                input: vec![0.0; input.width()],
                layers: net.scratch(),
            },
        }
    }

    /// Writes the Jacobian `∂φ/∂x` at `x` (row `i` the gradient of feature `i`, `L × 3`) to
    /// `out` for a dictionary and returns true; an encoder has no closed form here: false,
    /// `out` untouched (differentiate [`Observables::lift_into`] instead).
    pub fn jacobian_into(&self, x: &State, out: &mut nalgebra::DMatrix<f64>) -> bool {
        match self {
            Observables::Dictionary(features) => {
                for (i, f) in features.iter().enumerate() {
                    let g = f.gradient(x);
                    for (c, v) in g.iter().enumerate() {
                        out[(i, c)] = *v;
                    }
                }
                true
            }
            Observables::Encoder { .. } => false,
        }
    }

    /// Writes `φ(x)` to `out` (length `L`) without allocating.
    pub fn lift_into(&self, x: &State, ws: &mut LiftWorkspace, out: &mut [f64]) {
        match self {
            Observables::Dictionary(features) => {
                for (o, f) in out.iter_mut().zip(features) {
                    *o = f.eval(x);
                }
            }
            Observables::Encoder {
                net,
                input,
                input_mean,
                input_std,
            } => {
                input.write(x, &mut ws.input);
                for (i, v) in ws.input.iter_mut().enumerate() {
                    *v = (*v - input_mean[i]) / input_std[i];
                }
                out[..3].copy_from_slice(x.as_slice());
                net.forward_into(&ws.input, &mut ws.layers, &mut out[3..]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feature_gradients_match_central_differences() {
        let features = [
            Feature::State { index: 0 },
            Feature::State { index: 2 },
            Feature::Constant,
            Feature::SinHeading { harmonic: 3 },
            Feature::CosHeading { harmonic: 2 },
            Feature::Monomial {
                exponents: [2, 0, 1],
            },
            Feature::Monomial {
                exponents: [0, 3, 0],
            },
            Feature::Rbf {
                center: [0.5, -1.0, 0.2],
                width: 0.7,
            },
        ];
        let obs = Observables::Dictionary(features.to_vec());
        let x = State::new(0.8, -0.6, 1.1);
        let mut jac = nalgebra::DMatrix::zeros(features.len(), 3);
        assert!(obs.jacobian_into(&x, &mut jac));
        let h = 1e-6;
        for (i, f) in features.iter().enumerate() {
            for c in 0..3 {
                let (mut p, mut m) = (x, x);
                p[c] += h;
                m[c] -= h;
                let fd = (f.eval(&p) - f.eval(&m)) / (2.0 * h);
                assert!(
                    (jac[(i, c)] - fd).abs() < 1e-8,
                    "{f:?} column {c}: {} vs {fd}",
                    jac[(i, c)]
                );
            }
        }
    }
}
