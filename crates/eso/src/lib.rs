//! # eso — extended state observer (paper §3, docs/design.md#observer)
//!
//! The robot's model predicts the next output `y_n(k) = C(A φ(y(k)) + B(z) w(k))`; whatever it
//! misses — parameter error, friction, external pushes — is the *total disturbance*
//! `d(k) = y(k+1) − y_n(k)` in output space (X, Y, θ). The [`Eso`] estimates `d̂` every sample
//! from the measurement and the caller's nominal prediction ([`observer`] derives its error
//! system, eq. 24), with gains from pole placement or given directly ([`config`]), and certifies
//! input-to-state stability with the Lyapunov function of Theorem 1 ([`certificate`], eqs.
//! 25–28, solving eq. 27 with [`solve_discrete_lyapunov`]).
//!
//! Two ways to use `d̂` ([`Eso::disturbance`]):
//!
//! * **input compensation** (the paper, eqs. 20, 29, 41): `u = u_n − (CB)† d̂` with
//!   [`Compensator`]. `CB` is `3 × 2`, so only the part of `d̂` in `range(CB)` is cancelled; with
//!   the bilinear model use the current `C B_k` ([`Compensator::update`]).
//! * **offset-free prediction** (beyond the paper, done in the MPC crate): `d̂` is added to the
//!   MPC's output predictions, so every direction of the disturbance is accounted for, including
//!   the one `CB` cannot reach.
//!
//! ```
//! use eso::{Eso, EsoConfig};
//! use nalgebra::Vector3;
//! let mut eso = Eso::new(&EsoConfig::bandwidth(0.8)).unwrap();
//! eso.reset(&Vector3::zeros());
//! let d = Vector3::new(0.01, -0.02, 0.005); // the plant adds d to the model's prediction
//! let mut y = Vector3::zeros();
//! for _ in 0..200 {
//!     let y_nominal = y; // a model predicting "stay put"
//!     let y_next = y_nominal + d;
//!     eso.update(&y, &y_nominal);
//!     y = y_next;
//! }
//! assert!((eso.disturbance() - d).norm() < 1e-12);
//! let cert = eso.certificate(1e-3).unwrap();
//! assert!(cert.spectral_radius < 1.0 && cert.lambda_min_s > 0.0);
//! ```
#![warn(missing_docs)]

pub mod certificate;
pub mod compensator;
pub mod config;
mod error;
pub mod joint;
pub mod lyapunov;
pub mod observer;
pub mod pose_filter;
pub mod two_frame;

pub use certificate::{Certificate, CertificateRegion, DisturbanceInput};
pub use compensator::Compensator;
pub use config::{DisturbanceFrame, EsoConfig, EsoForm, Feedback, GainDesign, Gains};
pub use error::EsoError;
pub use joint::JointFilter;
pub use lyapunov::{solve_discrete_lyapunov, spectral_radius};
pub use observer::{Eso, EsoStatus, RejectReason};
pub use pose_filter::{PoseFilter, PoseFilterConfig};
pub use two_frame::TwoFrameFilter;
