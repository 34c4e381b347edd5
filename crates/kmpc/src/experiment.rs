//! `kmpc experiment paper`: every closed-loop run of the paper's §5.2 on our plant, with the
//! paper's input-linear model and with ours, and a Markdown report that opens with every
//! controller on every reference (our model; the product default first), then our Tables 4 and
//! 5 beside the paper's, plus figures like Figs. 7, 11, 13, 14 and 16. Beside the learned-model
//! controllers, every case also runs the physics NMPC baseline (`apst_mpc::nmpc`) on the
//! nominal bicycle and on the robot's true parameters (docs/design.md#yardsticks).
//!
//! Two steps: `run_study` runs every case and keeps the data (`Study`: the runs in a fixed
//! order, no formatting), and `report::write_report` (`experiment/report.rs`) turns it into
//! report.md, results.json and the figures. Controllers (`Ctrl`), references (`Track`) and cases
//! (`CaseId`) are enums; their string ids exist only in the report and the JSON.
mod figures;
mod parallel;
mod report;
mod robot_report;
mod robot_sweep;
#[cfg(test)]
mod tests;

use crate::scenario::{
    NamedModel, NmpcParams, Scenario, resolve_model, robot_actuation, robot_measurement_noise,
    simulate_nmpc_on, simulate_on,
};
use anyhow::{Context, Result, bail};
use apst_mpc::closed_loop::horizon_extended_reference;
use apst_mpc::config::{
    STAGE_COST_2CM, STAGE_COST_20_MICRONS, STAGE_COST_HALF_MM, STAGE_COST_TENTH_MM,
};
use apst_mpc::{ClosedLoopRun, ControllerConfig, Metrics, TriggerReason};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use robot_sweep::{RobotRun, RobotSweepPlan};
use serde::{Serialize, Serializer};
use sim::reference::Circle;
use sim::{DisturbanceConfig, PlantConfig, ReferenceConfig, RobotPreset};
use std::path::PathBuf;

/// `kmpc experiment …`.
#[derive(Debug, Subcommand)]
pub enum ExperimentArgs {
    /// Every run of the paper's §5.2 (Tables 4 and 5, Figs. 7, 11, 13, 14, 16) with both models.
    Paper(PaperArgs),
}

/// Options of `kmpc experiment paper`.
#[derive(Debug, Args)]
#[command(
    after_long_help = "Runs the paper's §5.2 on the simulated robot: circle, double lane change, \
                        square and figure eight, each from the origin without and with the \
                        paper's disturbance (seed --seed), with periodic MPC without an observer \
                        (the paper's baseline), MPC with our offset-free observer, APST-MPC at \
                        ε = 0.3, 0.6 (the product default), 0.9, APST-MPC with the paper's raw \
                        rule, ESO-APST-MPC in the paper's input-compensation form (ε = \
                        --eso-epsilon), and the physics NMPC (`kmpc run --controller nmpc`) on \
                        the nominal bicycle and on the robot's true parameters (model `physics` \
                        in the tables); plus a start on the reference, a 0.3 m start offset and a \
                        slow 0.4 m/s circle, which separate the models. The learned controllers \
                        run with our model (--model) and with the paper's input-linear model \
                        (--paper-model). On the realistic robot it also sweeps the command \
                        delay and the pose noise on the circle, and repeats the disturbed \
                        references over noise seeds (--noise-seeds; --quick: one seed and \
                        fewer points). Writes DIR/report.md (opening with every controller on \
                        every reference, our model), DIR/results.json and DIR/*.png. Models \
                        resolve as in `kmpc run --help`."
)]
pub struct PaperArgs {
    /// Our model: default, paper-linear, analytic or a file.
    #[arg(long, default_value = "default")]
    pub model: String,
    /// The paper's input-linear model.
    #[arg(long, default_value = "paper-linear")]
    pub paper_model: String,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the disturbance.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Duration of each run (s).
    #[arg(long, default_value_t = 20.0)]
    pub duration: f64,
    /// Start of the "settled" metrics (s).
    #[arg(long, default_value_t = 5.0)]
    pub settle_time: f64,
    /// ε of the ESO-APST-MPC runs (the paper's compensation form).
    #[arg(long, default_value_t = 0.6)]
    pub eso_epsilon: f64,
    /// Noise seeds of the realistic robot's sweeps (--seed, --seed + 1, …), each point the
    /// mean over them.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub noise_seeds: u64,
    /// The realistic robot's sweeps on fewer points (delay 0, 1, 3 steps; σ_p 0, 1, 2 cm)
    /// and one noise seed (`scripts/run-all.sh --quick`).
    #[arg(long)]
    pub quick: bool,
    /// Runs side by side: each run is independent, so the results are the same bits on any
    /// number (only the wall-clock times differ); 0: one per core.
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
}

impl PaperArgs {
    /// The command line that runs this study again: every option, spelled out (a value that
    /// the shell would split or expand is single-quoted).
    pub fn to_command_line(&self) -> String {
        let out = self.out.display().to_string();
        // --jobs is left out: it does not change the results
        let options: [(&str, String); 8] = [
            ("--model", self.model.clone()),
            ("--paper-model", self.paper_model.clone()),
            ("--out", out),
            ("--seed", self.seed.to_string()),
            ("--duration", self.duration.to_string()),
            ("--settle-time", self.settle_time.to_string()),
            ("--eso-epsilon", self.eso_epsilon.to_string()),
            ("--noise-seeds", self.noise_seeds.to_string()),
        ];
        let mut line = String::from("kmpc experiment paper");
        for (name, value) in options {
            line.push(' ');
            line.push_str(name);
            line.push(' ');
            line.push_str(&shell_word(&value));
        }
        if self.quick {
            line.push_str(" --quick");
        }
        line
    }
}

/// `word` as one shell word: itself when it has only characters the shell leaves alone,
/// else single-quoted.
fn shell_word(word: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "-_./:=+,@%".contains(c);
    if !word.is_empty() && word.chars().all(plain) {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

/// One controller of the study: the learned-model presets and the two physics NMPCs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ctrl {
    /// `ControllerConfig::apst(0.6)`: the product's default controller.
    Apst06,
    /// `ControllerConfig::mpc()`: periodic, with the offset-free observer.
    Mpc,
    /// `ControllerConfig::apst(0.3)`.
    Apst03,
    /// `ControllerConfig::apst(0.9)`.
    Apst09,
    /// `ControllerConfig::eso_apst(--eso-epsilon)`: the paper's input compensation (eq. 41).
    EsoApst,
    /// [`raw_rule`]`(0.6)`: the paper's reading of eqs. 37–39 with the soft terminal set.
    ApstRaw,
    /// `ControllerConfig::mpc_without_observer()`: the paper's baseline "MPC".
    MpcNoObserver,
    /// The physics NMPC on the nominal bicycle.
    NmpcNominal,
    /// The physics NMPC on the robot's true parameters (an oracle).
    NmpcPlant,
    /// The same, also told the plant's true disturbance at each step (held over the horizon):
    /// the yardstick of disturbance rejection (the same as [`Ctrl::NmpcPlant`] without one).
    NmpcOracle,
}

impl Ctrl {
    /// Every controller, in the order of the report's first table (the product default first).
    const ALL: [Ctrl; 10] = [
        Ctrl::Apst06,
        Ctrl::Mpc,
        Ctrl::Apst03,
        Ctrl::Apst09,
        Ctrl::EsoApst,
        Ctrl::ApstRaw,
        Ctrl::MpcNoObserver,
        Ctrl::NmpcNominal,
        Ctrl::NmpcPlant,
        Ctrl::NmpcOracle,
    ];
    /// The learned-model controllers (run with each model).
    const LEARNED: [Ctrl; 7] = [
        Ctrl::Apst06,
        Ctrl::Mpc,
        Ctrl::Apst03,
        Ctrl::Apst09,
        Ctrl::EsoApst,
        Ctrl::ApstRaw,
        Ctrl::MpcNoObserver,
    ];
    /// The physics baselines (model-free: run once per case).
    const NMPC: [Ctrl; 3] = [Ctrl::NmpcNominal, Ctrl::NmpcPlant, Ctrl::NmpcOracle];
    /// The controllers of the cases that separate the models.
    const SEPARATING: [Ctrl; 4] = [Ctrl::MpcNoObserver, Ctrl::Mpc, Ctrl::Apst06, Ctrl::EsoApst];
    /// The self-triggered APST-MPC variants (compared with [`Ctrl::Mpc`]).
    const APST: [Ctrl; 4] = [Ctrl::Apst03, Ctrl::Apst06, Ctrl::Apst09, Ctrl::ApstRaw];

    /// The id in the tables and in results.json.
    fn id(self) -> &'static str {
        match self {
            Ctrl::Apst06 => "apst-0.6",
            Ctrl::Mpc => "mpc",
            Ctrl::Apst03 => "apst-0.3",
            Ctrl::Apst09 => "apst-0.9",
            Ctrl::EsoApst => "eso-apst",
            Ctrl::ApstRaw => "apst-raw-0.6",
            Ctrl::MpcNoObserver => "mpc-no-observer",
            Ctrl::NmpcNominal => "nmpc-nominal",
            Ctrl::NmpcPlant => "nmpc-plant",
            Ctrl::NmpcOracle => "nmpc-oracle",
        }
    }

    /// What it is, in words.
    fn label(self) -> &'static str {
        match self {
            Ctrl::Apst06 => "APST-MPC ε = 0.6 (ours, the product default)",
            Ctrl::Mpc => "MPC (ours: offset-free observer)",
            Ctrl::Apst03 => "APST-MPC ε = 0.3 (ours)",
            Ctrl::Apst09 => "APST-MPC ε = 0.9 (ours)",
            Ctrl::EsoApst => "ESO-APST-MPC, the paper's input compensation (eq. 41)",
            Ctrl::ApstRaw => "APST-MPC, the paper's raw rule (soft Ω), ε = 0.6",
            Ctrl::MpcNoObserver => "MPC without observer (the paper's baseline)",
            Ctrl::NmpcNominal => "physics NMPC, nominal bicycle",
            Ctrl::NmpcPlant => "physics NMPC, the robot's true parameters (oracle)",
            Ctrl::NmpcOracle => {
                "physics NMPC, true parameters and told the true disturbance (oracle)"
            }
        }
    }

    /// A figure legend's entry.
    fn legend(self) -> &'static str {
        match self {
            Ctrl::Apst06 => "APST-MPC ε = 0.6 (ours)",
            Ctrl::Mpc => "MPC (ours)",
            Ctrl::Apst03 => "APST-MPC ε = 0.3",
            Ctrl::Apst09 => "APST-MPC ε = 0.9",
            Ctrl::EsoApst => "ESO-APST-MPC (paper's form)",
            Ctrl::ApstRaw => "APST-MPC raw rule",
            Ctrl::MpcNoObserver => "MPC, no observer",
            Ctrl::NmpcNominal => "NMPC nominal",
            Ctrl::NmpcPlant => "NMPC true parameters",
            Ctrl::NmpcOracle => "NMPC told the disturbance",
        }
    }

    /// The learned-model controller's configuration; `None` for the NMPCs.
    fn config(self, eso_epsilon: f64) -> Option<ControllerConfig> {
        Some(match self {
            Ctrl::Apst06 => ControllerConfig::apst(0.6),
            Ctrl::Mpc => ControllerConfig::mpc(),
            Ctrl::Apst03 => ControllerConfig::apst(0.3),
            Ctrl::Apst09 => ControllerConfig::apst(0.9),
            Ctrl::EsoApst => ControllerConfig::eso_apst(eso_epsilon),
            Ctrl::ApstRaw => raw_rule(0.6),
            Ctrl::MpcNoObserver => ControllerConfig::mpc_without_observer(),
            Ctrl::NmpcNominal | Ctrl::NmpcPlant | Ctrl::NmpcOracle => return None,
        })
    }

    /// The NMPC's parameters; `None` for the learned-model controllers.
    fn nmpc_params(self) -> Option<NmpcParams> {
        match self {
            Ctrl::NmpcNominal => Some(NmpcParams::Nominal),
            Ctrl::NmpcPlant | Ctrl::NmpcOracle => Some(NmpcParams::Plant),
            _ => None,
        }
    }

    /// The NMPC's configuration; `None` for the learned-model controllers.
    fn nmpc_config(self) -> Option<apst_mpc::nmpc::NmpcConfig> {
        let mut config = self.nmpc_params()?.config();
        config.oracle_disturbance = self == Ctrl::NmpcOracle;
        Some(config)
    }

    /// True for the self-triggered learned-model controllers.
    fn is_self_triggered(self) -> bool {
        self.config(0.6).is_some_and(|c| c.is_self_triggered())
    }

    fn is_nmpc(self) -> bool {
        self.nmpc_params().is_some()
    }
}

impl Serialize for Ctrl {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.id())
    }
}

/// The model name of the physics NMPC runs in the tables.
const PHYSICS: &str = "physics";

/// The paper's reading of eqs. 37–39 (`ControllerConfig::paper`: `G_ref = 1`, intervals up to
/// the horizon, no tube, monotone horizon down to 1, the paper's weights and nominal
/// feed-forward, no feedback) with our soft terminal set: with the hard one, Ω (Γ = 0.1) is
/// out of reach from the paper's start and no problem is ever feasible.
fn raw_rule(epsilon: f64) -> ControllerConfig {
    let mut c = ControllerConfig::paper(epsilon);
    c.terminal.mode = apst_mpc::TerminalMode::Soft;
    c
}

/// The four references of the study, each run from the origin without and with the disturbance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Track {
    Circle,
    DoubleLaneChange,
    Square,
    FigureEight,
}

impl Track {
    const ALL: [Track; 4] = [
        Track::Circle,
        Track::DoubleLaneChange,
        Track::Square,
        Track::FigureEight,
    ];
    /// The paper's three (Tables 4–5 and its claims).
    const PAPER: [Track; 3] = [Track::Circle, Track::DoubleLaneChange, Track::Square];

    /// The reference's name on the command line.
    fn name(self) -> &'static str {
        match self {
            Track::Circle => "circle",
            Track::DoubleLaneChange => "double-lane-change",
            Track::Square => "square",
            Track::FigureEight => "figure-eight",
        }
    }

    fn label(self) -> &'static str {
        match self {
            Track::Circle => "circle",
            Track::DoubleLaneChange => "double lane change",
            Track::Square => "square",
            Track::FigureEight => "figure eight",
        }
    }

    /// The case of this reference from the origin, without or with the disturbance.
    fn case(self, disturbed: bool) -> CaseId {
        CaseId::FromOrigin {
            track: self,
            disturbed,
        }
    }

    fn reference(self) -> Result<ReferenceConfig> {
        Ok(ReferenceConfig::by_name(self.name())?)
    }
}

impl Serialize for Track {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

/// One case of the study: a reference from the origin (without or with the paper's
/// disturbance), or one of the cases that separate the models (docs/design.md#bilinear).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CaseId {
    /// `track` from the origin; with the paper's disturbance when `disturbed`.
    FromOrigin {
        /// The reference.
        track: Track,
        /// With the paper's disturbance (seed `--seed`).
        disturbed: bool,
    },
    /// The circle, started on the reference.
    OnReference,
    /// The circle, started 0.3 m outwards.
    Offset,
    /// The circle at 0.4 m/s, started on the reference.
    Slow,
    /// `track` from the origin on the realistic robot (`--robot realistic`: noisy pose,
    /// wrapped heading, a step of delay, lagging rate-limited actuators; noise seed `--seed`);
    /// with the paper's disturbance when `disturbed`.
    Realistic {
        /// The reference.
        track: Track,
        /// With the paper's disturbance (seed `--seed`).
        disturbed: bool,
    },
}

impl CaseId {
    /// The cases that separate the models, after the [`CaseId::FromOrigin`] ones.
    const SEPARATING: [CaseId; 3] = [CaseId::OnReference, CaseId::Offset, CaseId::Slow];

    /// The id in the tables and in results.json: the reference's name, `-disturbed` with the
    /// disturbance, or `circle-on-reference`, `circle-offset-0.3`, `circle-slow-0.4`.
    fn id(self) -> String {
        match self {
            CaseId::FromOrigin { track, disturbed } => format!(
                "{}{}",
                track.name(),
                if disturbed { "-disturbed" } else { "" }
            ),
            CaseId::OnReference => "circle-on-reference".into(),
            CaseId::Offset => "circle-offset-0.3".into(),
            CaseId::Slow => "circle-slow-0.4".into(),
            CaseId::Realistic { track, disturbed } => format!(
                "realistic-{}{}",
                track.name(),
                if disturbed { "-disturbed" } else { "" }
            ),
        }
    }

    /// What it is, in words.
    fn label(self) -> String {
        match self {
            CaseId::FromOrigin { track, disturbed } => format!(
                "{}{}",
                track.label(),
                if disturbed { ", disturbance" } else { "" }
            ),
            CaseId::OnReference => "circle, started on the reference".into(),
            CaseId::Offset => "circle, started 0.3 m off the reference".into(),
            CaseId::Slow => "circle at 0.4 m/s, started on the reference".into(),
            CaseId::Realistic { track, disturbed } => format!(
                "{}, realistic robot{}",
                track.label(),
                if disturbed { ", disturbance" } else { "" }
            ),
        }
    }

    /// The learned-model controllers it runs (every case runs the NMPCs).
    fn controllers(self) -> &'static [Ctrl] {
        match self {
            CaseId::FromOrigin { .. } | CaseId::Realistic { .. } => &Ctrl::LEARNED,
            CaseId::OnReference | CaseId::Offset | CaseId::Slow => &Ctrl::SEPARATING,
        }
    }
}

impl std::fmt::Display for CaseId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.id())
    }
}

impl Serialize for CaseId {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(&self.id())
    }
}

/// The normalizations `G_ref` of the self-trigger swept in the report: the default
/// `0.6 · (20 µm)²`, the stage costs of a 0.1 mm, a 0.5 mm and a 2 cm error under the paper's
/// `τ1 = 0.6`, three larger ones, and the paper's raw rule, 1.
const SWEEP_G_REF: [f64; 7] = [
    STAGE_COST_20_MICRONS,
    STAGE_COST_TENTH_MM,
    STAGE_COST_HALF_MM,
    STAGE_COST_2CM,
    2.4e-3,
    1e-2,
    1.0,
];
const SWEEP_EPSILON: [f64; 3] = [0.3, 0.6, 0.9];
const SWEEP_PATHS: [Track; 2] = [Track::Circle, Track::DoubleLaneChange];

/// Which runs a study makes: `kmpc experiment paper` runs [`Plan::full`]; the tests run a
/// smaller one. The report shows what the plan holds.
#[derive(Debug, Clone)]
struct Plan {
    /// The references run from the origin, each without and with the disturbance.
    tracks: Vec<Track>,
    /// Whether the cases that separate the models ([`CaseId::SEPARATING`]) run.
    separating: bool,
    /// The references of the normalization sweep (without the disturbance).
    sweep_paths: Vec<Track>,
    /// The sweep's `G_ref`.
    sweep_g_ref: Vec<f64>,
    /// The sweep's ε.
    sweep_epsilon: Vec<f64>,
    /// The references run from the origin on the realistic robot, each without and with the
    /// disturbance ([`CaseId::Realistic`]).
    realistic: Vec<Track>,
    /// The realistic robot's sweeps (delay, pose noise) and seeds.
    robot: RobotSweepPlan,
}

impl Plan {
    /// Every case and the whole sweep.
    fn full() -> Self {
        Self {
            tracks: Track::ALL.to_vec(),
            separating: true,
            sweep_paths: SWEEP_PATHS.to_vec(),
            sweep_g_ref: SWEEP_G_REF.to_vec(),
            sweep_epsilon: SWEEP_EPSILON.to_vec(),
            realistic: Track::ALL.to_vec(),
            robot: RobotSweepPlan::full(5),
        }
    }

    /// Every case, in the study's order: each reference without and with the disturbance,
    /// then the separating cases, then each realistic-robot reference without and with it.
    fn cases(&self) -> Vec<CaseId> {
        let separating: &[CaseId] = if self.separating {
            &CaseId::SEPARATING
        } else {
            &[]
        };
        let realistic = self.realistic.iter().flat_map(|&track| {
            [false, true].map(|disturbed| CaseId::Realistic { track, disturbed })
        });
        self.tracks
            .iter()
            .flat_map(|t| [t.case(false), t.case(true)])
            .chain(separating.iter().copied())
            .chain(realistic)
            .collect()
    }

    /// How many runs it makes with `models` learned models.
    fn runs(&self, models: usize) -> usize {
        let cases = self.cases();
        let learned: usize = cases.iter().map(|c| c.controllers().len()).sum();
        let sweep = self.sweep_paths.len() * self.sweep_g_ref.len() * self.sweep_epsilon.len();
        (learned + sweep) * models + cases.len() * Ctrl::NMPC.len() + self.robot.runs()
    }
}

/// One run of the normalization sweep.
#[derive(Debug, Clone, Serialize)]
struct SweepOutcome {
    model: String,
    case: CaseId,
    g_ref: f64,
    epsilon: f64,
    metrics: Metrics,
}

/// One scenario of the study, and the robot it runs on.
#[derive(Debug, Clone)]
struct Case {
    id: CaseId,
    scenario: Scenario,
    plant: PlantConfig,
}

/// Every case of `plan`, in [`Plan::cases`]' order, with its scenario.
fn cases(args: &PaperArgs, plan: &Plan) -> Result<Vec<Case>> {
    let base = |reference, disturbed, start| scenario(args, reference, disturbed, start);
    let circle = Track::Circle.reference()?;
    // the circle's and the slow circle's first reference states
    let r0 = horizon_extended_reference(&circle, &ControllerConfig::mpc(), 1.0)?.points[0].state;
    let slow = slow_circle();
    let s0 = horizon_extended_reference(&slow, &ControllerConfig::mpc(), 1.0)?.points[0].state;
    plan.cases()
        .into_iter()
        .map(|id| {
            let scenario = match id {
                CaseId::FromOrigin { track, disturbed } => {
                    base(track.reference()?, disturbed, [0.0; 3])
                }
                // the cases that separate the models: started on the reference, then 0.3 m
                // outwards (the circle starts at its lowest point), and a slow circle
                CaseId::OnReference => base(circle.clone(), false, [r0[0], r0[1], r0[2]]),
                CaseId::Offset => base(circle.clone(), false, [r0[0], r0[1] - 0.3, r0[2]]),
                CaseId::Slow => base(slow.clone(), false, [s0[0], s0[1], s0[2]]),
                CaseId::Realistic { track, disturbed } => {
                    base(track.reference()?, disturbed, [0.0; 3])
                }
            };
            let plant = match id {
                CaseId::Realistic { .. } => realistic_robot(args.seed),
                _ => PlantConfig::default(),
            };
            Ok(Case {
                id,
                scenario,
                plant,
            })
        })
        .collect()
}

/// `reference` from `start`, with the paper's disturbance (seed `--seed`) when `disturbed`,
/// for `--duration`, settled from `--settle-time`.
fn scenario(
    args: &PaperArgs,
    reference: ReferenceConfig,
    disturbed: bool,
    start: [f64; 3],
) -> Scenario {
    Scenario {
        reference,
        disturbance: if disturbed {
            DisturbanceConfig::paper(args.seed)
        } else {
            DisturbanceConfig::default()
        },
        start,
        duration: args.duration,
        settle_time: args.settle_time,
    }
}

/// The realistic robot's preset (`kmpc run --robot realistic`) with noise seed `seed`.
fn realistic_robot(seed: u64) -> PlantConfig {
    PlantConfig {
        robot: Some(RobotPreset::Realistic),
        seed,
        ..PlantConfig::default()
    }
}

fn slow_circle() -> ReferenceConfig {
    ReferenceConfig::Circle(Circle {
        speed: 0.4,
        ..Circle::default()
    })
}

/// One finished run.
#[derive(Debug, Clone, Serialize)]
struct Outcome {
    model: String,
    case: CaseId,
    case_label: String,
    controller: Ctrl,
    metrics: Metrics,
    /// Steps whose solve the tube (the early trigger) called.
    tube_triggers: usize,
    #[serde(skip)]
    run: ClosedLoopRun,
}

impl Outcome {
    /// The outcome of `run`: `controller` with `model` on `case`.
    fn new(model: String, case: CaseId, controller: Ctrl, run: ClosedLoopRun) -> Self {
        Self {
            model,
            case,
            case_label: case.label(),
            controller,
            metrics: run.metrics,
            tube_triggers: tube_triggers(&run),
            run,
        }
    }
}

fn tube_triggers(run: &ClosedLoopRun) -> usize {
    run.records
        .iter()
        .filter(|r| r.report.trigger == TriggerReason::Tube)
        .count()
}

/// What [`run_study`] found: the data of the report, nothing formatted.
struct Study {
    /// What ran.
    plan: Plan,
    /// The learned models, ours first.
    models: Vec<NamedModel>,
    /// Every case, in the order of the runs.
    cases: Vec<Case>,
    /// Every run: each model × case × learned controller, then the NMPCs on each case.
    outcomes: Vec<Outcome>,
    /// The normalization sweep: each model × the plan's sweep paths × `G_ref` × ε.
    sweep: Vec<SweepOutcome>,
    /// The realistic robot's sweeps and seeds (our model and the NMPCs).
    robot: Vec<RobotRun>,
}

impl Study {
    /// The names of the learned models, ours first.
    fn model_names(&self) -> Vec<String> {
        self.models.iter().map(|m| m.name.clone()).collect()
    }

    /// The run of `controller` on `case` with `model` (the NMPCs' model is [`PHYSICS`],
    /// whatever `model` says).
    fn get(&self, model: &str, case: CaseId, controller: Ctrl) -> Option<&Outcome> {
        let model = if controller.is_nmpc() { PHYSICS } else { model };
        self.outcomes
            .iter()
            .find(|o| o.model == model && o.case == case && o.controller == controller)
    }

    /// Whether `case` ran.
    fn has_case(&self, case: CaseId) -> bool {
        self.cases.iter().any(|c| c.id == case)
    }

    /// The lowest settled position RMSE of the physics NMPCs on `case` (with a disturbance, the
    /// one told it).
    fn best_nmpc(&self, case: CaseId) -> Option<f64> {
        Ctrl::NMPC
            .iter()
            .filter_map(|c| self.get(PHYSICS, case, *c))
            .filter_map(|o| o.metrics.rmse_position_settled)
            .min_by(f64::total_cmp)
    }
}

/// Runs `kmpc experiment`: the study, then its report.
pub fn run(args: &ExperimentArgs) -> Result<()> {
    match args {
        ExperimentArgs::Paper(a) => {
            std::fs::create_dir_all(&a.out)
                .with_context(|| format!("cannot create `{}`", a.out.display()))?;
            let mut plan = Plan::full();
            plan.robot = if a.quick {
                RobotSweepPlan::quick()
            } else {
                RobotSweepPlan::full(a.noise_seeds as usize)
            };
            let study = run_study(a, plan)?;
            report::write_report(&study, a)
        }
    }
}

/// Runs every case of `plan` (deterministic: the same `args` give the same runs, bit for
/// bit, apart from the wall-clock times) and returns the data, in the order the report and
/// results.json list it.
fn run_study(args: &PaperArgs, plan: Plan) -> Result<Study> {
    // the study's tables compare settled errors: a run with nothing settled has none to compare
    if !(args.settle_time >= 0.0 && args.settle_time < args.duration) {
        bail!(
            "--settle-time {} s must be in [0, --duration {} s): \
             the study's tables compare the settled errors",
            args.settle_time,
            args.duration
        );
    }
    let ts = ControllerConfig::mpc().ts;
    // ours first: the report leads with it
    let models: Vec<NamedModel> = vec![
        resolve_model(Some(&args.model), ts).context("our model (--model)")?,
        resolve_model(Some(&args.paper_model), ts).context("the paper's model (--paper-model)")?,
    ];
    let cases = cases(args, &plan)?;
    let bar = ProgressBar::new(plan.runs(models.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:>40} [{bar:30}] {pos}/{len} runs ({eta})")
            .expect("valid template"),
    );
    let workers = match args.jobs {
        0 => parallel::default_workers(),
        n => n,
    };
    let mut outcomes = learned_runs(args, &models, &cases, &bar, workers)?;
    outcomes.extend(nmpc_runs(&cases, &bar, workers)?);
    let sweep = sweep_runs(&plan, &models, &cases, &bar, workers)?;
    let robot = robot_sweep::robot_runs(args, &plan.robot, &models[0], &bar, workers)?;
    bar.finish_and_clear();
    Ok(Study {
        plan,
        models,
        cases,
        outcomes,
        sweep,
        robot,
    })
}

/// Each model × case × the case's learned-model controllers, on `workers` threads.
fn learned_runs(
    args: &PaperArgs,
    models: &[NamedModel],
    cases: &[Case],
    bar: &ProgressBar,
    workers: usize,
) -> Result<Vec<Outcome>> {
    let jobs: Vec<(&NamedModel, &Case, Ctrl)> = models
        .iter()
        .flat_map(|model| {
            cases.iter().flat_map(move |case| {
                case.id
                    .controllers()
                    .iter()
                    .map(move |&ctrl| (model, case, ctrl))
            })
        })
        .collect();
    parallel::run_in_order(&jobs, workers, |&(model, case, ctrl)| {
        let config = learned_config(ctrl, args.eso_epsilon, &case.plant);
        bar.set_message(format!("{} {} {}", model.name, case.id, ctrl.id()));
        let (_, run) = simulate_on(&case.plant, &case.scenario, &config, &model.model)
            .with_context(|| format!("{} / {} / {}", model.name, case.id, ctrl.id()))?;
        bar.inc(1);
        Ok(Outcome::new(model.name.clone(), case.id, ctrl, run))
    })
}

/// The configuration of the learned-model controller `ctrl` on the robot of `plant`: on a
/// realistic robot it is told its actuation and noise, as `kmpc run --robot realistic` tells it.
fn learned_config(ctrl: Ctrl, eso_epsilon: f64, plant: &PlantConfig) -> ControllerConfig {
    let mut config = ctrl
        .config(eso_epsilon)
        .expect("a learned-model controller");
    config.actuation = robot_actuation(plant);
    if config.observer.mode != apst_mpc::ObserverMode::Off {
        config.observer.eso.measurement_noise = robot_measurement_noise(plant);
    }
    config
}

/// The configuration of the NMPC `ctrl` on the robot of `plant`: told its actuation, as
/// `kmpc run --controller nmpc --robot realistic` tells it.
fn nmpc_config_on(ctrl: Ctrl, plant: &PlantConfig) -> apst_mpc::nmpc::NmpcConfig {
    let mut config = ctrl.nmpc_config().expect("an NMPC");
    config.actuation = robot_actuation(plant);
    config
}

/// The physics baselines: no learned model, so once per case; on `workers` threads.
fn nmpc_runs(cases: &[Case], bar: &ProgressBar, workers: usize) -> Result<Vec<Outcome>> {
    let jobs: Vec<(&Case, Ctrl)> = cases
        .iter()
        .flat_map(|case| Ctrl::NMPC.into_iter().map(move |n| (case, n)))
        .collect();
    parallel::run_in_order(&jobs, workers, |&(case, n)| {
        bar.set_message(format!("{PHYSICS} {} {}", case.id, n.id()));
        let config = nmpc_config_on(n, &case.plant);
        let (_, run) = simulate_nmpc_on(&case.plant, &case.scenario, &config)
            .with_context(|| format!("{PHYSICS} / {} / {}", case.id, n.id()))?;
        bar.inc(1);
        Ok(Outcome::new(PHYSICS.into(), case.id, n, run))
    })
}

/// APST-MPC at each of the plan's `G_ref` and ε, with each model, on its sweep paths; on
/// `workers` threads.
fn sweep_runs(
    plan: &Plan,
    models: &[NamedModel],
    cases: &[Case],
    bar: &ProgressBar,
    workers: usize,
) -> Result<Vec<SweepOutcome>> {
    let mut jobs: Vec<(&NamedModel, &Case, f64, f64)> = Vec::new();
    for model in models {
        for path in &plan.sweep_paths {
            let case = cases
                .iter()
                .find(|c| c.id == path.case(false))
                .context("a sweep path that the plan does not run")?;
            for &g_ref in &plan.sweep_g_ref {
                for &epsilon in &plan.sweep_epsilon {
                    jobs.push((model, case, g_ref, epsilon));
                }
            }
        }
    }
    parallel::run_in_order(&jobs, workers, |&(model, case, g_ref, epsilon)| {
        let mut config = ControllerConfig::apst(epsilon);
        config.trigger.g_ref = g_ref;
        bar.set_message(format!("{} {} sweep", model.name, case.id));
        let (_, run) = simulate_on(&case.plant, &case.scenario, &config, &model.model)?;
        bar.inc(1);
        Ok(SweepOutcome {
            model: model.name.clone(),
            case: case.id,
            g_ref,
            epsilon,
            metrics: run.metrics,
        })
    })
}
