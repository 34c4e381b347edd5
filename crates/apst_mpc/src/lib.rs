//! # apst_mpc — APST-MPC (paper §4, docs/design.md#mpc)
//!
//! A condensed tracking MPC on a lifted (Koopman) model, solved with Clarabel, with the
//! self-triggered schedule and adaptive horizon of the paper's APST-MPC and an optional
//! extended state observer:
//!
//! * [`prediction`]: `Y = F z₀ + M W (+ o)` (eq. 31) on the time-varying linear model a
//!   bilinear model gives along the previous plan (docs/design.md#bilinear), or the paper's
//!   input-linear one.
//! * [`relifted`]: the default prediction, the model's one-step map lifted again at every
//!   stage, and its stage linearization (which the feedback uses too).
//! * [`qp`]: the cost of eq. 32 and the constraints of eq. 40 (input set, optional rate
//!   limits, the terminal set `Ω` as a second-order cone, soft or hard) as Clarabel data with
//!   fixed sparsity patterns, one solver per horizon length updated in place.
//! * [`trigger`]: the self-trigger of eq. 37 and the horizon update of eqs. 38–39.
//! * [`controller`]: the [`Controller`] (periodic MPC, APST-MPC, either with the ESO), one
//!   [`Controller::step`] per sample.
//! * [`report`]: what a step did, the [`StepReport`] of every controller, and why it solved
//!   ([`TriggerReason`]).
//! * [`input_cost`]: the input terms of eq. 32 in the robot's units (`u − u_r` and its rate),
//!   expanded through the inverse input map.
//! * [`targets`]: the feed-forward and the steady heading from the model itself, with the
//!   observer's disturbance (the steady-state target of offset-free tracking).
//! * [`feedback`]: time-varying LQR gains along the plan, applied between triggers.
//! * [`closed_loop`]: a run on the simulated plant with the metrics of Tables 4 and 5, for any
//!   [`TrackingController`].
//! * [`nmpc`]: the physics baseline, a nonlinear MPC on the kinematic bicycle (SQP over the same
//!   condensed QP).
//! * [`actuation`]: the controller's model of the robot's command delay, actuator lag and
//!   rate limits: the prediction over the commands in flight and the inverse filter.
//! * [`analytic`]: an analytic bilinear lifted model for tests and benchmarks.
//!
//! docs/design.md states the formulation, docs/results.md what it measures.
//!
//! The configuration is [`ControllerConfig`] (TOML).
#![warn(missing_docs)]
// index loops over stages and components mirror the equations (block rows 3i + r, columns 2j + m)
#![allow(clippy::needless_range_loop)]

pub mod actuation;
pub mod analytic;
pub mod closed_loop;
pub mod config;
pub mod controller;
#[cfg(test)]
mod controller_tests;
mod error;
pub mod feedback;
pub mod input_cost;
mod input_set;
pub mod nmpc;
pub mod prediction;
pub mod qp;
#[cfg(test)]
mod qp_tests;
pub mod relifted;
pub mod report;
pub mod targets;
pub mod trigger;

pub use closed_loop::{
    ClosedLoopRun, Metrics, RunConfig, StepRecord, TrackingController, run_closed_loop,
};
pub use config::{
    ActuationConfig, BilinearPrediction, ControllerConfig, Feedback, FeedbackMode, Feedforward,
    HorizonConfig, HorizonRule, InputSpace, ObserverConfig, ObserverMode, Schedule, SolverConfig,
    TerminalConfig, TerminalMode, TriggerConfig, Weights,
};
pub use controller::{Controller, PlanView};
pub use error::MpcError;
pub use input_set::InputSet;
pub use qp::SolveStatus;
pub use report::{Fallback, FallbackKind, StepReport, TriggerReason};
