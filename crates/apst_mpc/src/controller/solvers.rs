//! The Clarabel solvers of every horizon, each horizon with two problems: the configured one
//! and, for terminal screening, the one without the terminal constraint.
use crate::InputSet;
use crate::config::{ControllerConfig, TerminalMode};
use crate::qp::{HorizonSolver, QpData, QpShape, SolveInfo, solver_settings};
use nalgebra::Vector2;

/// The largest `|w*_i − w̄_i|` (model units: m/s, rad/s) at which the first pass's solution
/// counts as its own nominal: the second linearization pass (`relinearize`) would expand the
/// model along nearly the same inputs, so it is not run. Its change to the plan is second order
/// in this distance: at most 5.1·10⁻⁴ where the distance was under this bound (111 of 331
/// triggered solves of the four references, with and without the paper's disturbance), and
/// the tracking, solve counts and statuses of those eight runs unchanged
/// (docs/benchmarks.md, "The self-triggered solve, the solver and the build").
pub(super) const SAME_NOMINAL: f64 = 3e-2;

/// One of a horizon's two problems.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Problem {
    /// With the configured terminal constraint.
    Full = 0,
    /// Without it (terminal screening).
    Relaxed = 1,
}

impl Problem {
    /// Both problems, the full one first.
    pub(super) const BOTH: [Problem; 2] = [Problem::Full, Problem::Relaxed];

    /// The terminal constraint of this problem when `configured` is the controller's.
    fn terminal(self, configured: TerminalMode) -> TerminalMode {
        match self {
            Problem::Full => configured,
            Problem::Relaxed => TerminalMode::Off,
        }
    }
}

/// Per horizon `0 … N0`: the solver of each [`Problem`], created on first use.
pub(super) struct HorizonSolvers {
    slots: Vec<[Option<HorizonSolver>; 2]>,
}

impl HorizonSolvers {
    /// No solver yet for horizons up to `n0`.
    pub(super) fn new(n0: usize) -> Self {
        Self {
            slots: (0..=n0).map(|_| [None, None]).collect(),
        }
    }

    /// The solver of horizon `n`'s `problem`, if created.
    pub(super) fn get(&self, n: usize, problem: Problem) -> Option<&HorizonSolver> {
        self.slots[n][problem as usize].as_ref()
    }

    /// The solver of horizon `n`'s `problem`, created (its data sized, Clarabel not yet set
    /// up) on first use.
    pub(super) fn get_or_create(
        &mut self,
        n: usize,
        problem: Problem,
        config: &ControllerConfig,
        set: &InputSet,
    ) -> &mut HorizonSolver {
        self.slots[n][problem as usize].get_or_insert_with(|| {
            let shape = QpShape {
                n,
                rate_limit: config.rate_limit,
                terminal: problem.terminal(config.terminal.mode),
            };
            HorizonSolver::new(
                QpData::new(
                    shape,
                    set,
                    config.terminal.radius,
                    config.terminal.slack_penalty,
                ),
                solver_settings(&config.solver),
            )
            .with_unconstrained_first(config.solver.unconstrained_first)
        })
    }

    /// Solves horizon `n`'s `problem` as last filled.
    pub(super) fn solve(&mut self, n: usize, problem: Problem) -> SolveInfo {
        self.slots[n][problem as usize]
            .as_mut()
            .expect("a problem is filled before it is solved")
            .solve()
    }

    /// The last solution `[W; s]` of horizon `n`'s `problem` (empty before its first solve).
    pub(super) fn solution(&self, n: usize, problem: Problem) -> &[f64] {
        self.get(n, problem).map(|s| s.solution()).unwrap_or(&[])
    }

    /// The largest `|w*_i − w̄_i|` (model units, over the stages and both inputs) between the
    /// last solution of horizon `n`'s `problem` and the nominal inputs `nominal` its model was
    /// linearized along; infinite before its first solve.
    pub(super) fn distance_to_nominal(
        &self,
        n: usize,
        problem: Problem,
        nominal: &[Vector2<f64>],
    ) -> f64 {
        let sol = self.solution(n, problem);
        if sol.len() < 2 * n || nominal.len() < n {
            return f64::INFINITY;
        }
        nominal[..n]
            .iter()
            .enumerate()
            .flat_map(|(i, w)| [(sol[2 * i] - w[0]).abs(), (sol[2 * i + 1] - w[1]).abs()])
            .fold(0.0, f64::max)
    }
}

impl crate::Controller {
    /// Horizon `n`'s QP (eq. 32) as last filled: with the configured terminal constraint, or,
    /// when `relaxed`, without it (terminal screening's problem: a plain QP, input and rate
    /// rows only). `None` before that problem's solver exists or past `N0`. For benchmarks that
    /// hand the same QP to another solver (`kmpc bench --export-qps`).
    pub fn qp_data(&self, n: usize, relaxed: bool) -> Option<&QpData> {
        let problem = if relaxed {
            Problem::Relaxed
        } else {
            Problem::Full
        };
        self.solvers
            .slots
            .get(n)
            .and_then(|slot| slot[problem as usize].as_ref())
            .map(|s| &s.data)
    }
}

#[cfg(test)]
mod tests {
    use crate::analytic::kinematic_bilinear;
    use crate::report::TriggerReason;
    use crate::{Controller, ControllerConfig, RunConfig, run_closed_loop};
    use sim::{BicycleParams, Plant, PlantConfig, ReferenceConfig};

    /// The second linearization pass runs where the first solution is far from the targets
    /// (the first solve, from the origin off the circle) and not once the robot tracks.
    #[test]
    fn second_pass_only_away_from_the_nominal() {
        let config = ControllerConfig::apst(0.6);
        assert!(config.relinearize);
        let model = kinematic_bilinear(5, config.ts, &BicycleParams::nominal());
        let reference = ReferenceConfig::nominal_trajectory("circle", config.ts, 20.0).unwrap();
        let plant = Plant::new(PlantConfig::default(), config.ts).unwrap();
        let mut controller = Controller::new(config, model).unwrap();
        let run =
            run_closed_loop(&plant, &reference, &mut controller, &RunConfig::default()).unwrap();
        let solves: Vec<_> = run
            .records
            .iter()
            .map(|r| r.report)
            .filter(|r| r.trigger != TriggerReason::None)
            .collect();
        assert!(solves.iter().all(|r| r.solved));
        // two passes, each with the relaxed problem and possibly the full one
        assert!(solves[0].qp_solves >= 2, "the first solve relinearizes");
        let settled = solves.iter().filter(|r| r.k >= 200);
        let (one, all) = settled.fold((0, 0), |(o, a), r| {
            (o + usize::from(r.qp_solves == 1), a + 1)
        });
        assert!(
            all > 0 && 2 * one > all,
            "{one} of {all} settled solves in one pass"
        );
    }
}
