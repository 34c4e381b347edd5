//! The last two stages of a solve: the plan evaluated from the solution (its inputs, predicted
//! outputs and stage costs `G_i`), then the schedule (eqs. 37–39) and the feedback gains
//! along it.
use super::Controller;
use super::solvers::Problem;
use crate::config::{FeedbackMode, InputSpace, Schedule, TerminalMode};
use crate::input_cost::{StageMap, stage_input_costs};
use crate::report::StepReport;
use crate::trigger::{
    clamp_interval, first_entry_into_terminal_set, next_horizon, self_trigger_interval,
    terminal_norm2,
};
use nalgebra::{Vector2, Vector3};
use sim::State;
use std::time::Instant;

/// The optimal plan of the last successful solve.
#[derive(Debug, Clone)]
pub(super) struct Plan {
    pub(super) valid: bool,
    pub(super) start: usize,
    pub(super) n: usize,
    pub(super) interval: usize,
    /// `w*(k_j + i | k_j)`, `i < n`.
    pub(super) w: Vec<Vector2<f64>>,
    /// Predicted positions and heading `y*(k_j + i | k_j)`, `i ≤ n` (`y[0]` measured).
    pub(super) y: Vec<State>,
    /// The robot's inputs `u*(k_j + i | k_j)` of `w`.
    pub(super) u: Vec<Vector2<f64>>,
}

impl Plan {
    /// No plan, with room for `n0` stages.
    pub(super) fn empty(n0: usize) -> Self {
        Self {
            valid: false,
            start: 0,
            n: 0,
            interval: 1,
            w: vec![Vector2::zeros(); n0],
            y: vec![State::zeros(); n0 + 1],
            u: vec![Vector2::zeros(); n0],
        }
    }

    /// The plan's index of step `k`, if it has an input for it.
    pub(super) fn index(&self, k: usize) -> Option<usize> {
        if self.valid {
            k.checked_sub(self.start).filter(|i| *i < self.n)
        } else {
            None
        }
    }

    /// True when the plan is a fresh nominal for a solve at `k`: valid and at most one step
    /// old.
    pub(super) fn is_fresh(&self, k: usize) -> bool {
        self.valid && k.checked_sub(self.start).is_some_and(|age| age <= 1)
    }
}

/// The last plan, borrowed from the controller ([`Controller::plan`]).
#[derive(Debug, Clone, Copy)]
pub struct PlanView<'a> {
    /// The step `k_j` it was solved at.
    pub start: usize,
    /// Its interval `I` (eq. 37).
    pub interval: usize,
    /// The model inputs `w*(k_j + i | k_j)`, `i < N`.
    pub w: &'a [Vector2<f64>],
    /// The robot's inputs `u* = g⁻¹(w*)` (model units with the cost in model units).
    pub u: &'a [Vector2<f64>],
    /// The predicted outputs `y*(k_j + i | k_j)`, `i ≤ N` (`y[0]` the measured state).
    pub y: &'a [State],
}

impl Controller {
    /// Evaluates the plan of horizon `n`'s solved `problem` at the measured `x` with the
    /// current error `e0`: the inputs `W*`, the predicted outputs `Y* = free + M W*` and
    /// their errors, the robot's inputs, the stage costs `G_i` of eq. 32 (tracking, and the
    /// input terms exactly, in robot units) and the cost `J*`; whether the terminal constraint
    /// was binding. The schedule is not touched ([`Controller::schedule`]).
    pub(super) fn evaluate_plan(
        &mut self,
        x: &State,
        n: usize,
        e0: &Vector3<f64>,
        problem: Problem,
        report: &mut StepReport,
    ) {
        let cfg = &self.config;
        let wt = &cfg.weights;
        let sol = self.solvers.solution(n, problem);
        let ws = &mut self.ws;
        self.plan.y[0] = *x;
        for i in 0..n {
            self.plan.w[i] = Vector2::new(sol[2 * i], sol[2 * i + 1]);
        }
        for i in 0..n {
            let y = self.prediction.output(n, i, sol);
            self.plan.y[i + 1] = y;
            ws.errors[i] = y - ws.window.output(i);
        }
        let mut prev_delta = self.last.delta;
        for i in 0..n {
            self.plan.u[i] = match wt.input_space {
                InputSpace::Robot => {
                    let u = self
                        .set
                        .to_physical(&self.plan.w[i], prev_delta, cfg.speed_epsilon);
                    prev_delta = u[1];
                    u
                }
                InputSpace::Model => self.plan.w[i],
            };
        }
        stage_input_costs(
            &self.plan.u[..n],
            &ws.window.u_ref[..n],
            &wt.input,
            &wt.input_rate,
            self.last.u.as_ref(),
            &mut ws.stage_costs[..n],
        );
        let mut cost = 0.0;
        for i in 0..n {
            let e = if i == 0 { *e0 } else { ws.errors[i - 1] };
            let g = (0..3).map(|r| wt.tracking[r] * e[r] * e[r]).sum::<f64>() + ws.stage_costs[i];
            ws.stage_costs[i] = g;
            cost += g;
        }
        let e_n = ws.errors[n - 1];
        cost += terminal_norm2(&e_n, &wt.terminal);
        // binding: on the boundary of Ω (within 0.1 % of Γ²) or outside it (soft slack)
        let t = &cfg.terminal;
        self.next.terminal_binding = problem == Problem::Full
            && t.mode != TerminalMode::Off
            && terminal_norm2(&e_n, &t.weight) >= (1.0 - 1e-3) * t.radius * t.radius;
        report.cost = Some(cost);
        if t.mode == TerminalMode::Soft {
            report.terminal_slack = Some(match problem {
                Problem::Full => sol[2 * n],
                Problem::Relaxed => 0.0,
            });
        }
    }

    /// Makes the evaluated plan of horizon `n` solved at `k` the one in use, and schedules the
    /// next solve: the interval `I` of eq. 37 and the horizon of eqs. 38–39 (periodic MPC: 1
    /// and `N0`); then the feedback gains along the plan, their time in `report`.
    pub(super) fn schedule(&mut self, k: usize, n: usize, report: &mut StepReport) {
        let cfg = &self.config;
        let (interval, next_n) = match cfg.schedule {
            Schedule::Periodic => (1, cfg.horizon),
            Schedule::SelfTriggered => {
                let t = &cfg.trigger;
                let raw = self_trigger_interval(&self.ws.stage_costs[..n], t.epsilon, t.g_ref);
                let interval = clamp_interval(raw, t.min_interval, t.max_interval, n);
                let n_hat = first_entry_into_terminal_set(
                    &self.ws.errors[..n],
                    &cfg.terminal.weight,
                    cfg.terminal.radius,
                );
                let h = &cfg.adaptive_horizon;
                (
                    interval,
                    next_horizon(n, interval, n_hat, h.rule, h.min, cfg.horizon),
                )
            }
        };
        self.plan.valid = true;
        self.plan.start = k;
        self.plan.n = n;
        self.plan.interval = interval;
        self.feedback_gains(n, interval, report);
        self.next.at = k.saturating_add(interval);
        self.next.horizon = next_n;
    }

    /// The feedback gains along the plan of horizon `n` ([`crate::feedback`]), when it runs
    /// for more than one step, timed into `report.feedback_gain_time`; none otherwise.
    fn feedback_gains(&mut self, n: usize, interval: usize, report: &mut StepReport) {
        self.feedback.clear();
        let cfg = &self.config;
        if cfg.feedback.mode != FeedbackMode::Lqr || interval <= 1 {
            return;
        }
        let started = Instant::now();
        let maps = &mut self.ws.stage_maps;
        for i in 0..n {
            maps[i] = match cfg.weights.input_space {
                InputSpace::Robot => StageMap::linearize(&self.model.input_map, &self.plan.w[i]),
                InputSpace::Model => StageMap::identity(),
            };
        }
        self.feedback.compute(
            &self.model,
            &self.plan.y[..=n],
            &self.plan.w[..n],
            &maps[..n],
            &cfg.weights,
            cfg.feedback.tracking_scale,
        );
        report.feedback_gain_time = started.elapsed().as_secs_f64();
    }
}
