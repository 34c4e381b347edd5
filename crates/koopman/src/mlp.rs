//! Fully connected networks for the deep Koopman encoder and decoder (paper eq. 10):
//! `y⁽ˡ⁾ = σ⁽ˡ⁾(W⁽ˡ⁾ y⁽ˡ⁻¹⁾ + b⁽ˡ⁾)`, with the activation on every layer but the last.
use crate::KoopmanError;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Activation of the hidden layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `max(0, x)`.
    Relu,
    /// `tanh(x)`.
    Tanh,
    /// `x / (1 + e⁻ˣ)` (SiLU).
    Silu,
    /// `ln(1 + eˣ)`.
    Softplus,
}

impl Activation {
    /// Applies the activation to one value.
    pub fn apply(self, x: f64) -> f64 {
        match self {
            Activation::Relu => x.max(0.0),
            Activation::Tanh => x.tanh(),
            Activation::Silu => x / (1.0 + (-x).exp()),
            Activation::Softplus => {
                if x > 30.0 {
                    x
                } else {
                    x.exp().ln_1p()
                }
            }
        }
    }

    /// Name as stored in model files.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Relu => "relu",
            Activation::Tanh => "tanh",
            Activation::Silu => "silu",
            Activation::Softplus => "softplus",
        }
    }
}

/// A multilayer perceptron with scratch buffers for allocation-free evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    /// Weights `W⁽ˡ⁾` (`n_l × n_{l−1}`).
    pub weights: Vec<DMatrix<f64>>,
    /// Biases `b⁽ˡ⁾`.
    pub biases: Vec<DVector<f64>>,
    /// Activation of the hidden layers (the output layer is linear).
    pub activation: Activation,
}

impl Mlp {
    /// Checks that the layers chain (`W⁽ˡ⁾` has as many columns as `W⁽ˡ⁻¹⁾` rows), that each
    /// bias matches its layer, and that every value is finite. `name` prefixes the errors.
    pub fn new(
        weights: Vec<DMatrix<f64>>,
        biases: Vec<DVector<f64>>,
        activation: Activation,
        name: &str,
    ) -> Result<Self, KoopmanError> {
        if weights.is_empty() || weights.len() != biases.len() {
            return Err(KoopmanError::dimension(
                format!("{name} layers"),
                format!(
                    "as many biases as weights, at least one ({} weights)",
                    weights.len()
                ),
                format!("{} biases", biases.len()),
            ));
        }
        for (l, (w, b)) in weights.iter().zip(&biases).enumerate() {
            if b.len() != w.nrows() {
                return Err(KoopmanError::dimension(
                    format!("{name}.{l}.bias"),
                    w.nrows(),
                    b.len(),
                ));
            }
            if l > 0 && w.ncols() != weights[l - 1].nrows() {
                return Err(KoopmanError::dimension(
                    format!("{name}.{l}.weight columns"),
                    weights[l - 1].nrows(),
                    w.ncols(),
                ));
            }
            if w.iter().chain(b.iter()).any(|v| !v.is_finite()) {
                return Err(KoopmanError::NonFinite {
                    what: format!("{name}.{l}"),
                });
            }
        }
        Ok(Self {
            weights,
            biases,
            activation,
        })
    }

    /// Checks that every weight and bias is finite (`name` prefixes the error: `name.l`).
    pub fn check_finite(&self, name: &str) -> Result<(), KoopmanError> {
        for (l, (w, b)) in self.weights.iter().zip(&self.biases).enumerate() {
            if w.iter().chain(b.iter()).any(|v| !v.is_finite()) {
                return Err(KoopmanError::NonFinite {
                    what: format!("{name}.{l}"),
                });
            }
        }
        Ok(())
    }

    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.weights[0].ncols()
    }

    /// Output width.
    pub fn output_dim(&self) -> usize {
        self.weights[self.weights.len() - 1].nrows()
    }

    /// Layer widths, input first: e.g. `[3, 64, 128, 64, 10]`.
    pub fn widths(&self) -> Vec<usize> {
        std::iter::once(self.input_dim())
            .chain(self.weights.iter().map(|w| w.nrows()))
            .collect()
    }

    /// Scratch buffers for [`Mlp::forward_into`], one per layer.
    pub fn scratch(&self) -> Vec<DVector<f64>> {
        self.weights
            .iter()
            .map(|w| DVector::zeros(w.nrows()))
            .collect()
    }

    /// Evaluates the network on `input`, writing the output to `out`, using `scratch` from
    /// [`Mlp::scratch`]; allocates nothing.
    pub fn forward_into(&self, input: &[f64], scratch: &mut [DVector<f64>], out: &mut [f64]) {
        let last = self.weights.len() - 1;
        for l in 0..=last {
            let (done, rest) = scratch.split_at_mut(l);
            let y = &mut rest[0];
            y.copy_from(&self.biases[l]);
            if l == 0 {
                let x = nalgebra::DVectorView::from_slice(input, input.len());
                y.gemv(1.0, &self.weights[0], &x, 1.0);
            } else {
                y.gemv(1.0, &self.weights[l], &done[l - 1], 1.0);
            }
            if l < last {
                let act = self.activation;
                y.apply(|v| *v = act.apply(*v));
            }
        }
        out.copy_from_slice(scratch[last].as_slice());
    }

    /// Evaluates the network (allocating; for tests and tools).
    pub fn forward(&self, input: &[f64]) -> DVector<f64> {
        let mut scratch = self.scratch();
        let mut out = DVector::zeros(self.output_dim());
        self.forward_into(input, &mut scratch, out.as_mut_slice());
        out
    }
}
