//! The first stages of a solve: the problem of one horizon relinearized along its nominal
//! inputs (the reference window, the prediction `Y = free + M W`, the input terms of the
//! cost), the terminal screening, and the Clarabel solve of either problem.
use super::solvers::Problem;
use super::{Controller, Sample};
use crate::config::{BilinearPrediction, InputSpace, ObserverMode, TerminalMode};
use crate::input_cost::StageMap;
use crate::qp::SolveStatus;
use crate::relifted::OutputDisturbance;
use crate::report::StepReport;
use crate::trigger::terminal_norm2;
use eso::DisturbanceFrame;
use nalgebra::{Vector2, Vector3};
use sim::angle::heading_shift;
use sim::{ReferencePoint, State};

impl Controller {
    /// Relinearizes horizon `n`'s problem at the sample `s`: the reference window, the
    /// nominal inputs (kept from the last pass with `keep_nominal`), the prediction along
    /// them, the input terms of the cost. Returns the current error `e0`;
    /// [`Controller::solve_problem`] then fills a problem with them.
    pub(super) fn relinearize(
        &mut self,
        s: &Sample<'_>,
        n: usize,
        keep_nominal: bool,
    ) -> Result<Vector3<f64>, SolveStatus> {
        let d_hat = s.d_hat.as_ref();
        let e0 = self.reference_window(s.x, s.reference, n, d_hat)?;
        if !keep_nominal {
            self.nominal_inputs(s.k, n);
        }
        self.expand(s.x, n, d_hat);
        self.input_terms(n);
        Ok(e0)
    }

    /// The reference window of horizon `n`: the model's targets per step (feed-forward and
    /// heading), else the reference's own; offset-free, the targets of the model with the
    /// disturbance in each step's frame. The heading is shifted by whole turns next to the
    /// robot's. Returns the current error `e0`; non-finite references are refused.
    fn reference_window(
        &mut self,
        x: &State,
        reference: &[ReferencePoint],
        n: usize,
        d_hat: Option<&Vector3<f64>>,
    ) -> Result<Vector3<f64>, SolveStatus> {
        let at = |i: usize| sim::window_point(reference, i);
        // the world part turned into the step's frame; the body part, which turns with the
        // robot, is the same in every step's frame
        let OutputDisturbance {
            world: dw,
            body: db,
        } = self.estimation.disturbance;
        let d_frame = |heading: f64| -> Vector3<f64> {
            match (self.config.observer.mode, d_hat) {
                (ObserverMode::OffsetFree, Some(_)) => {
                    let (s, c) = heading.sin_cos();
                    Vector3::new(
                        c * dw[0] + s * dw[1] + db[0],
                        -s * dw[0] + c * dw[1] + db[1],
                        dw[2],
                    )
                }
                _ => Vector3::zeros(),
            }
        };
        let win = &mut self.ws.window;
        for j in 0..n {
            let (a, b) = (at(j), at(j + 1));
            let d = d_frame(a.state[2]);
            win.targets[j] = self
                .targets
                .as_mut()
                .and_then(|t| t.step(&self.model, &a, &b, &d));
        }
        for p in 0..=n {
            win.heading[p] = match (win.targets.get(p).copied().flatten(), p) {
                (Some(t), _) if p < n => t.heading,
                (_, p) if p > 0 => match win.targets[p - 1] {
                    Some(t) => t.heading + t.heading_change,
                    None => at(p).state[2],
                },
                _ => at(p).state[2],
            };
        }
        let r0 = at(0);
        let shift = heading_shift(x[2], win.heading[0]);
        let e0 = x - Vector3::new(r0.state[0], r0.state[1], win.heading[0] + shift);
        for i in 0..n {
            let r = at(i + 1);
            win.y_ref[3 * i] = r.state[0];
            win.y_ref[3 * i + 1] = r.state[1];
            win.y_ref[3 * i + 2] = win.heading[i + 1] + shift;
            let ri = at(i);
            let (wr, ur) = match win.targets[i] {
                Some(t) => {
                    let w = self.set.clamp(&t.w);
                    let u = self
                        .set
                        .to_physical(&w, ri.input[1], self.config.speed_epsilon);
                    (w, u)
                }
                None => (self.set.to_model(&ri.input), ri.input),
            };
            win.w_ref[2 * i] = wr[0];
            win.w_ref[2 * i + 1] = wr[1];
            win.u_ref[i] = match self.config.weights.input_space {
                InputSpace::Robot => ur,
                InputSpace::Model => wr,
            };
        }
        if win.y_ref[..3 * n]
            .iter()
            .chain(&win.w_ref[..2 * n])
            .any(|v| !v.is_finite())
        {
            return Err(SolveStatus::NonFiniteData);
        }
        Ok(e0)
    }

    /// The nominal inputs of the time-varying model at step `k`: the rest of a fresh
    /// previous plan (of any plan without relinearization), then the targets `w_r`.
    fn nominal_inputs(&mut self, k: usize, n: usize) {
        let fresh = self.plan.is_fresh(k);
        let use_plan = !self.config.relinearize || fresh;
        let win = &self.ws.window;
        for i in 0..n {
            let from_plan = if self.plan.valid && use_plan {
                k.checked_sub(self.plan.start)
                    .map(|s| s + i)
                    .filter(|j| *j < self.plan.n)
            } else {
                None
            };
            self.ws.nominal[i] = match from_plan {
                Some(j) => self.plan.w[j],
                None => Vector2::new(win.w_ref[2 * i], win.w_ref[2 * i + 1]),
            };
        }
    }

    /// The prediction of horizon `n` along the nominal inputs from the measured `x`, the
    /// observer's disturbance added in the offset-free mode.
    fn expand(&mut self, x: &State, n: usize, d_hat: Option<&Vector3<f64>>) {
        let offset_free = self.config.observer.mode == ObserverMode::OffsetFree;
        match (self.config.prediction, d_hat.filter(|_| offset_free)) {
            (BilinearPrediction::Relifted, d) => {
                let d: Option<OutputDisturbance> = d.map(|_| self.estimation.disturbance);
                self.prediction.update_relifted(
                    &self.model,
                    x,
                    n,
                    &self.ws.nominal[..n],
                    d.as_ref(),
                );
            }
            (mode, d) => {
                if let Some(d) = d {
                    self.offset_steps(x, d, n);
                }
                let ws = &self.ws;
                self.prediction.update(
                    &self.model,
                    &ws.z0,
                    n,
                    &ws.nominal[..n],
                    mode,
                    d.map(|_| &ws.dz_stage[..n]),
                );
            }
        }
    }

    /// `Δz_i = φ(x_i + d̂_i) − φ(x_i)` of the offset-free prediction (docs/design.md#prediction,
    /// beyond the paper): in the world frame `x_i = x`, `d̂_i = d̂`; in the body frame (and the
    /// body part of both frames) the position part of `d̂` and the heading of `x_i` turn with
    /// the reference heading along the horizon.
    fn offset_steps(&mut self, x: &State, d: &Vector3<f64>, n: usize) {
        debug_assert!(d.iter().all(|v| v.is_finite()));
        let ws = &mut self.ws;
        match self.config.observer.eso.frame {
            DisturbanceFrame::World => {
                self.model
                    .lift_into(&(x + d), &mut ws.lift, &mut ws.z_shift);
                ws.dz.copy_from(&ws.z_shift);
                ws.dz -= &ws.z0;
                for dz in &mut ws.dz_stage[..n] {
                    dz.copy_from(&ws.dz);
                }
            }
            DisturbanceFrame::Body | DisturbanceFrame::Both => {
                let OutputDisturbance { world: w, body: b } = self.estimation.disturbance;
                for i in 0..n {
                    let turn = ws.window.heading[i] - ws.window.heading[0];
                    let (s, c) = (x[2] + turn).sin_cos();
                    let base = State::new(x[0], x[1], x[2] + turn);
                    let di =
                        Vector3::new(w[0] + c * b[0] - s * b[1], w[1] + s * b[0] + c * b[1], w[2]);
                    self.model.lift_into(&base, &mut ws.lift, &mut ws.z_base);
                    self.model
                        .lift_into(&(base + di), &mut ws.lift, &mut ws.z_shift);
                    ws.dz_stage[i].copy_from(&ws.z_shift);
                    ws.dz_stage[i] -= &ws.z_base;
                }
            }
        }
    }

    /// The input terms of the cost, expanded at the nominal inputs (robot units).
    fn input_terms(&mut self, n: usize) {
        let wt = &self.config.weights;
        let ws = &mut self.ws;
        for i in 0..n {
            ws.stage_maps[i] = match wt.input_space {
                InputSpace::Robot => StageMap::linearize(&self.model.input_map, &ws.nominal[i]),
                InputSpace::Model => StageMap::identity(),
            };
        }
        ws.input_cost.build(
            n,
            &ws.stage_maps[..n],
            &ws.window.u_ref[..n],
            &wt.input,
            &wt.input_rate,
            self.last.u.as_ref(),
        );
    }

    /// Fills horizon `n`'s `problem` from the last [`Controller::relinearize`] with the
    /// current error `e0`, creating its solver on first use.
    pub(super) fn fill(&mut self, n: usize, problem: Problem, e0: &Vector3<f64>) {
        let cfg = &self.config;
        let solver = self.solvers.get_or_create(n, problem, cfg, &self.set);
        solver.data.fill(
            &self.prediction,
            &self.ws.window.y_ref,
            &self.ws.input_cost,
            e0,
            self.last.w.as_ref(),
            &cfg.weights,
            &cfg.terminal.weight,
        );
    }

    /// Fills and solves horizon `n`'s `problem`, adding to the report's solve count,
    /// iterations and solver time.
    pub(super) fn solve_problem(
        &mut self,
        n: usize,
        problem: Problem,
        e0: &Vector3<f64>,
        report: &mut StepReport,
    ) -> SolveStatus {
        self.fill(n, problem, e0);
        let info = self.solvers.solve(n, problem);
        report.qp_solves += 1;
        report.iterations += info.iterations;
        report.solver_time += info.solver_time;
        info.status
    }

    /// Terminal screening (module docs of [`crate::config::TerminalConfig::screening`]): when
    /// the terminal constraint is screened and was not binding at the last solve, the relaxed
    /// problem first; its status when its plan ends in `Ω` (the full problem is then not
    /// solved), else `None`.
    pub(super) fn screen(
        &mut self,
        n: usize,
        e0: &Vector3<f64>,
        report: &mut StepReport,
    ) -> Option<SolveStatus> {
        if !self.screens_terminal() || self.next.terminal_binding {
            return None;
        }
        let status = self.solve_problem(n, Problem::Relaxed, e0, report);
        (status.is_usable() && self.relaxed_plan_ends_in_terminal_set(n)).then_some(status)
    }

    /// True when the terminal constraint is screened.
    pub(super) fn screens_terminal(&self) -> bool {
        self.config.terminal.screening && self.config.terminal.mode != TerminalMode::Off
    }

    /// True when the plan of horizon `n`'s relaxed problem ends in `Ω`: its `y_e(N)` from the
    /// prediction of the last [`Controller::relinearize`].
    fn relaxed_plan_ends_in_terminal_set(&self, n: usize) -> bool {
        let w = self.solvers.solution(n, Problem::Relaxed);
        if w.len() < 2 * n {
            return false;
        }
        let e = self.prediction.output(n, n - 1, w) - self.ws.window.output(n - 1);
        let t = &self.config.terminal;
        terminal_norm2(&e, &t.weight) <= t.radius * t.radius
    }
}
