//! # koopman — lifted prediction models of the robot (paper §2, docs/design.md#models)
//!
//! Every model kind of the paper's Table 3 shares one prediction interface, [`KoopmanModel`]:
//!
//! ```text
//! z = φ(x)                                  lift (eq. 4, 11)
//! z⁺ = A z + B w (+ Σᵢ wᵢ Nᵢ z)             step, linear (eq. 4, 19) or bilinear (ours)
//! y = C z                                   output (eq. 6, 8)
//! x̂ = decoder(z)                            decode (eq. 13), C z when there is no decoder
//! ```
//!
//! where `w = g(u)` is the model input: `u = [v, δ]` itself, or the input map
//! `w = [v, v tan δ / ℓ]` of docs/design.md#input-map.
#![warn(missing_docs)]

pub mod analytic;
pub mod builtin;
pub mod edmd;
mod error;
pub mod eval;
pub mod format;
pub mod linearize;
pub mod mlp;
pub mod model;
pub mod observables;
pub mod robot_logs;

pub use builtin::BuiltinModel;
pub use error::KoopmanError;
pub use mlp::{Activation, Mlp};
pub use model::{InputMap, KoopmanModel, ModelKind, Provenance, Structure};
pub use observables::{Feature, Observables};
