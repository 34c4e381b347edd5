//! The Clarabel solvers of every horizon, each horizon with two problems: the configured one
//! and, for terminal screening, the one without the terminal constraint.
use crate::InputSet;
use crate::config::{ControllerConfig, TerminalMode};
use crate::qp::{HorizonSolver, QpData, QpShape, SolveInfo, solver_settings};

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
}
