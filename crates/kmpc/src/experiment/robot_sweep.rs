//! The realistic robot's sweeps of `kmpc experiment paper`: the settled error on the circle
//! against the command delay and against the pose noise, and the references under the
//! paper's disturbance (Table 5 on the realistic robot), each over several noise seeds, for
//! the product default and the physics NMPCs. Pure data: which runs ([`RobotSweepPlan`]),
//! each run's case ([`RobotCase`]) and its metrics ([`RobotRun`]); `robot_report.rs` and
//! `figures.rs` show them.
use super::{
    Ctrl, NamedModel, PaperArgs, Track, learned_config, nmpc_config_on, parallel, realistic_robot,
    scenario,
};
use crate::scenario::{simulate_nmpc_on, simulate_on};
use anyhow::{Context, Result};
use apst_mpc::Metrics;
use indicatif::ProgressBar;
use serde::Serialize;
use sim::{MeasurementConfig, PlantConfig, RobotPreset};

/// The controllers of the sweeps: the product default (our model) and the two NMPCs.
pub(super) const CTRLS: [Ctrl; 3] = [Ctrl::Apst06, Ctrl::NmpcNominal, Ctrl::NmpcPlant];

/// One robot of a sweep: the realistic preset with its command delay and its pose noise
/// replaced. The heading's noise scales with the position's, in the preset's proportion
/// (`σ_θ = σ_p · 0.01 rad / 0.01 m`); the lags, rate limits and the wrapped heading stay.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(super) struct RobotPoint {
    /// Command delay `d` (steps).
    pub delay: usize,
    /// Position noise `σ_p` (m).
    pub position_std: f64,
}

impl RobotPoint {
    /// The preset itself: one step of delay, σ_p = 1 cm.
    pub fn preset() -> Self {
        let parts = RobotPreset::Realistic.parts();
        Self {
            delay: parts.delay,
            position_std: parts.measurement.position_std,
        }
    }

    /// `σ_θ` (rad): the preset's, scaled by `σ_p / σ_p(preset)`.
    pub fn heading_std(self) -> f64 {
        let m = RobotPreset::Realistic.parts().measurement;
        m.heading_std * self.position_std / m.position_std
    }

    /// The robot: the realistic preset with this delay and noise, noise seed `seed`.
    pub fn plant(self, seed: u64) -> PlantConfig {
        let preset = RobotPreset::Realistic.parts().measurement;
        PlantConfig {
            delay: Some(self.delay),
            measurement: Some(MeasurementConfig {
                position_std: self.position_std,
                heading_std: self.heading_std(),
                ..preset
            }),
            ..realistic_robot(seed)
        }
    }
}

/// One case of the sweeps: `track` from the origin on the robot `point`, with the paper's
/// disturbance when `disturbed`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(super) struct RobotCase {
    pub track: Track,
    pub disturbed: bool,
    pub point: RobotPoint,
}

/// Which runs the sweeps make: every case of [`RobotSweepPlan::cases`] × each noise seed ×
/// [`CTRLS`].
#[derive(Debug, Clone)]
pub(super) struct RobotSweepPlan {
    /// The command delays of the delay sweep (steps; σ_p the preset's).
    pub delays: Vec<usize>,
    /// The position noises of the noise sweep (m; the delay the preset's).
    pub position_stds: Vec<f64>,
    /// The references run under the paper's disturbance on the preset (Table 5).
    pub disturbed: Vec<Track>,
    /// Noise seeds per case: `--seed`, `--seed + 1`, …
    pub seeds: usize,
}

impl RobotSweepPlan {
    /// Delay 0–3 steps, σ_p 0–2 cm by 0.5 cm, every reference under the disturbance, over
    /// `seeds` noise seeds.
    pub fn full(seeds: usize) -> Self {
        Self {
            delays: vec![0, 1, 2, 3],
            position_stds: vec![0.0, 0.005, 0.01, 0.015, 0.02],
            disturbed: Track::ALL.to_vec(),
            seeds,
        }
    }

    /// Fewer points (delay 0, 1, 3; σ_p 0, 1, 2 cm) on one seed.
    pub fn quick() -> Self {
        Self {
            delays: vec![0, 1, 3],
            position_stds: vec![0.0, 0.01, 0.02],
            disturbed: Track::ALL.to_vec(),
            seeds: 1,
        }
    }

    /// The delay sweep's robots, in order.
    pub fn delay_points(&self) -> Vec<RobotPoint> {
        let p = RobotPoint::preset();
        self.delays
            .iter()
            .map(|&delay| RobotPoint { delay, ..p })
            .collect()
    }

    /// The noise sweep's robots, in order.
    pub fn noise_points(&self) -> Vec<RobotPoint> {
        let p = RobotPoint::preset();
        self.position_stds
            .iter()
            .map(|&position_std| RobotPoint { position_std, ..p })
            .collect()
    }

    /// Every case, each once: the circle on each robot of the delay sweep, then on those of
    /// the noise sweep that the delay sweep did not run, then each disturbed reference.
    pub fn cases(&self) -> Vec<RobotCase> {
        let mut cases: Vec<RobotCase> = Vec::new();
        for point in self.delay_points().into_iter().chain(self.noise_points()) {
            let case = RobotCase {
                track: Track::Circle,
                disturbed: false,
                point,
            };
            if !cases.contains(&case) {
                cases.push(case);
            }
        }
        cases.extend(self.disturbed.iter().map(|&track| RobotCase {
            track,
            disturbed: true,
            point: RobotPoint::preset(),
        }));
        cases
    }

    /// How many runs it makes.
    pub fn runs(&self) -> usize {
        self.cases().len() * self.seeds * CTRLS.len()
    }
}

/// One finished run of the sweeps.
#[derive(Debug, Clone, Serialize)]
pub(super) struct RobotRun {
    pub case: RobotCase,
    pub controller: Ctrl,
    /// The noise seed.
    pub seed: u64,
    pub metrics: Metrics,
}

/// Every run of `plan`: each case × seed × [`CTRLS`] (APST-MPC with `model`), in that order,
/// on `workers` threads.
pub(super) fn robot_runs(
    args: &PaperArgs,
    plan: &RobotSweepPlan,
    model: &NamedModel,
    bar: &ProgressBar,
    workers: usize,
) -> Result<Vec<RobotRun>> {
    let scenarios = plan
        .cases()
        .into_iter()
        .map(|case| {
            let reference = case.track.reference()?;
            Ok((case, scenario(args, reference, case.disturbed, [0.0; 3])))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut jobs = Vec::new();
    for (case, scenario) in &scenarios {
        for seed in (0..plan.seeds as u64).map(|i| args.seed + i) {
            for controller in CTRLS {
                jobs.push((*case, scenario, seed, controller));
            }
        }
    }
    parallel::run_in_order(&jobs, workers, |&(case, scenario, seed, controller)| {
        let plant = case.point.plant(seed);
        let what = format!(
            "{} d = {} σ_p = {} m seed {seed} {}",
            case.track.name(),
            case.point.delay,
            case.point.position_std,
            controller.id()
        );
        bar.set_message(what.clone());
        let run = if controller.is_nmpc() {
            let config = nmpc_config_on(controller, &plant);
            simulate_nmpc_on(&plant, scenario, &config)
        } else {
            let config = learned_config(controller, args.eso_epsilon, &plant);
            simulate_on(&plant, scenario, &config, &model.model)
        }
        .with_context(|| what.clone())?
        .1;
        bar.inc(1);
        Ok(RobotRun {
            case,
            controller,
            seed,
            metrics: run.metrics,
        })
    })
}

/// The mean, least and largest of `f` over the seeds of `controller` on `case`; `None`
/// without a run or where a run has no value.
pub(super) fn over_seeds(
    runs: &[RobotRun],
    case: &RobotCase,
    controller: Ctrl,
    f: impl Fn(&Metrics) -> Option<f64>,
) -> Option<SeedStats> {
    let values: Option<Vec<f64>> = runs
        .iter()
        .filter(|r| r.case == *case && r.controller == controller)
        .map(|r| f(&r.metrics))
        .collect();
    let values = values.filter(|v| !v.is_empty())?;
    Some(SeedStats {
        mean: values.iter().sum::<f64>() / values.len() as f64,
        min: values.iter().copied().fold(f64::INFINITY, f64::min),
        max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        seeds: values.len(),
        values,
    })
}

/// A metric over the noise seeds.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct SeedStats {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    pub seeds: usize,
    /// Each seed's value, in the seeds' order.
    pub values: Vec<f64>,
}
