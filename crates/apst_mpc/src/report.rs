//! What one control step did ([`StepReport`]), with why it solved ([`TriggerReason`]) and
//! what produced its input when the solve failed ([`Fallback`]): the shared output of every
//! [`crate::TrackingController`], for logs and metrics.
use crate::qp::SolveStatus;
use serde::{Deserialize, Serialize};
use sim::Input;

/// Why a step solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TriggerReason {
    /// No solve: the plan is applied open loop.
    None,
    /// No plan yet.
    Initial,
    /// Periodic MPC: every step.
    Periodic,
    /// The self-triggered time `k_{j+1} = k_j + I` (eq. 34).
    Scheduled,
    /// The measured position left the tube around the plan.
    Tube,
    /// The previous solve failed.
    Retry,
    /// The plan has no inputs left.
    PlanExhausted,
    /// The measured state is not finite: the attempt reports it and falls back.
    InvalidState,
}

/// What the applied input came from when the step's solve failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FallbackKind {
    /// The rest of the previous plan.
    PreviousPlan,
    /// No plan left: `v = 0`, the steering held.
    SafeStop,
}

/// A fallback and its cause.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fallback {
    /// Previous plan or safe stop.
    pub kind: FallbackKind,
    /// The status of the failed solve.
    pub cause: SolveStatus,
}

/// Everything one step did, for logs and metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// Step index `k`.
    pub k: usize,
    /// The physical command `u = [v, δ]`: finite and within the limits.
    pub u: [f64; 2],
    /// The model input `w = g(u)` of the command.
    pub w: [f64; 2],
    /// True when this step solved and its plan is used.
    pub solved: bool,
    /// Why this step solved (or `None`).
    pub trigger: TriggerReason,
    /// Horizon of the plan in use (of this step's solve when it solved).
    pub horizon: usize,
    /// Interval `I` of the plan in use (1 for periodic MPC).
    pub interval: usize,
    /// Solver status (`NotRun` without a solve).
    pub solver_status: SolveStatus,
    /// Clarabel solves this step: 0 without a solve, 1, or 2 when terminal screening solved
    /// the relaxation and then the full problem.
    #[serde(default)]
    pub qp_solves: u32,
    /// Interior-point iterations (of all the step's solves).
    pub iterations: u32,
    /// The solve's time (s), 0 without a solve: the optimization ([`Self::optimization_time`]:
    /// building the condensed problem(s), solving them, evaluating the plan) and the feedback
    /// gains along the plan ([`Self::feedback_gain_time`]).
    pub solve_time: f64,
    /// The part of `solve_time` that computed the feedback gains along the plan (s): the
    /// feedback law's, not the optimization's; 0 without gains (periodic MPC, a plan of one
    /// step, feedback off). Left out of the text form when 0; a log written before it was
    /// recorded reads as 0, its `solve_time` including the gains.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub feedback_gain_time: f64,
    /// Clarabel's own solve time (s).
    pub solver_time: f64,
    /// The optimal cost `J*` of eq. 32 (without the slack penalty), when this step solved.
    pub cost: Option<f64>,
    /// The terminal slack of a soft terminal set, when this step solved.
    pub terminal_slack: Option<f64>,
    /// Set when the solve failed and a fallback produced the input.
    pub fallback: Option<Fallback>,
    /// The observer's `d̂(k)` used this step (output space, per step).
    pub disturbance: Option<[f64; 3]>,
    /// The input compensation `(C B_k)† d̂` subtracted (model-input space).
    pub compensation: [f64; 2],
}

impl StepReport {
    /// The report of step `k` before it computes anything: triggered by `trigger`, with the
    /// plan of `horizon` stages and interval `interval` in use; no command yet (zeros), no
    /// solve (`NotRun`, no counts, times, cost or slack), no fallback, no disturbance and no
    /// compensation. The step then fills in what it does.
    pub fn new(k: usize, trigger: TriggerReason, horizon: usize, interval: usize) -> Self {
        Self {
            k,
            u: [0.0; 2],
            w: [0.0; 2],
            solved: false,
            trigger,
            horizon,
            interval,
            solver_status: SolveStatus::NotRun,
            qp_solves: 0,
            iterations: 0,
            solve_time: 0.0,
            feedback_gain_time: 0.0,
            solver_time: 0.0,
            cost: None,
            terminal_slack: None,
            fallback: None,
            disturbance: None,
            compensation: [0.0; 2],
        }
    }

    /// The optimization's time (s): [`Self::solve_time`] without the feedback gains, the time
    /// that the paper's Table 4 compares.
    pub fn optimization_time(&self) -> f64 {
        self.solve_time - self.feedback_gain_time
    }

    /// The report without its wall-clock timings (`solve_time`, `feedback_gain_time`,
    /// `solver_time` zeroed): what a deterministic run reproduces bit for bit.
    pub fn without_timing(mut self) -> Self {
        self.solve_time = 0.0;
        self.feedback_gain_time = 0.0;
        self.solver_time = 0.0;
        self
    }

    /// The command as a [`sim::Input`].
    pub fn input(&self) -> Input {
        Input::new(self.u[0], self.u[1])
    }
}

/// Serde's test for an absent time.
fn is_zero(t: &f64) -> bool {
    *t == 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_report_has_done_nothing_and_its_json_round_trips() {
        let r = StepReport::new(4, TriggerReason::Scheduled, 25, 3);
        assert_eq!(
            (r.k, r.trigger, r.horizon, r.interval),
            (4, TriggerReason::Scheduled, 25, 3)
        );
        assert!(!r.solved && r.fallback.is_none() && r.cost.is_none());
        assert_eq!(r.solver_status, SolveStatus::NotRun);
        assert_eq!((r.qp_solves, r.iterations), (0, 0));
        assert_eq!(r.input(), Input::zeros());
        let text = serde_json::to_string(&r).unwrap();
        assert!(text.contains("\"trigger\":\"scheduled\""), "{text}");
        assert_eq!(serde_json::from_str::<StepReport>(&text).unwrap(), r);
    }

    #[test]
    fn the_feedback_gain_time_is_apart_from_the_optimization_and_optional_in_the_text() {
        let mut r = StepReport::new(4, TriggerReason::Scheduled, 25, 3);
        r.solve_time = 50e-6;
        r.solver_time = 10e-6;
        let old = serde_json::to_string(&r).unwrap();
        assert!(!old.contains("feedback_gain_time"), "{old}");
        assert_eq!(serde_json::from_str::<StepReport>(&old).unwrap(), r);
        r.feedback_gain_time = 8e-6;
        assert!((r.optimization_time() - 42e-6).abs() < 1e-18);
        let text = serde_json::to_string(&r).unwrap();
        assert!(text.contains("\"feedback_gain_time\":8e-6"), "{text}");
        assert_eq!(serde_json::from_str::<StepReport>(&text).unwrap(), r);
        let zeroed = StepReport {
            solve_time: 0.0,
            feedback_gain_time: 0.0,
            solver_time: 0.0,
            ..r
        };
        assert_eq!(r.without_timing(), zeroed);
    }
}
