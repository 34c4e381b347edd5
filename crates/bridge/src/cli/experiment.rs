//! `kmpc experiment paper`: every closed-loop run of the paper's §5.2 on our plant, with the
//! paper's input-linear model and with ours, and a Markdown report with our Tables 4 and 5
//! beside the paper's, plus figures like Figs. 7, 11, 13, 14 and 16. Beside the learned-model
//! controllers, every case also runs the physics NMPC baseline (`apst_mpc::nmpc`) on the
//! nominal bicycle and on the robot's true parameters (SPEC §4a's yardstick).
use crate::cli::run::{
    NamedModel, NmpcParams, Scenario, describe_controller, describe_nmpc, error_panel,
    reference_trajectory, resolve_model, simulate, simulate_nmpc, solve_time_panel, track_panel,
    trigger_panel,
};
use crate::plot::{self, Panel, Series, Style};
use anyhow::{Context, Result};
use apst_mpc::nmpc::NmpcConfig;
use apst_mpc::{ClosedLoopRun, ControllerConfig, Metrics, ObserverMode};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use sim::reference::Circle;
use sim::{DisturbanceConfig, ReferenceConfig};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// `kmpc experiment …`.
#[derive(Debug, Subcommand)]
pub enum ExperimentArgs {
    /// Every run of the paper's §5.2 (Tables 4 and 5, Figs. 7, 11, 13, 14, 16) with both models.
    Paper(PaperArgs),
}

/// Options of `kmpc experiment paper`.
#[derive(Debug, Args)]
#[command(
    after_long_help = "Runs the paper's §5.2 on the simulated robot: circle, double lane change \
                        and square, each without and with the paper's disturbance (seed --seed), \
                        with periodic MPC, APST-MPC at ε = 0.3, 0.6, 0.9 and ESO-APST-MPC (input \
                        compensation, and our offset-free variant); plus a 0.3 m start offset \
                        and a slow 0.4 m/s circle, which separate the models. Everything runs \
                        with the paper's input-linear model (--paper-model) and with ours \
                        (--model); every case also runs the physics NMPC baseline (`kmpc run \
                        --controller nmpc`) on the nominal bicycle and on the robot's true \
                        parameters (model `physics` in the tables). Writes DIR/report.md, \
                        DIR/results.json and DIR/*.png. Models resolve as in `kmpc run --help`."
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
    /// ε of the ESO-APST-MPC runs.
    #[arg(long, default_value_t = 0.6)]
    pub eso_epsilon: f64,
}

/// One controller of the study.
#[derive(Debug, Clone)]
struct Ctrl {
    id: &'static str,
    label: &'static str,
    config: ControllerConfig,
}

fn controllers(eso_epsilon: f64) -> Vec<Ctrl> {
    let mut offset_free = ControllerConfig::eso_apst(eso_epsilon);
    offset_free.observer.mode = ObserverMode::OffsetFree;
    vec![
        Ctrl {
            id: "mpc",
            label: "MPC",
            config: ControllerConfig::mpc(),
        },
        Ctrl {
            id: "apst-0.3",
            label: "APST-MPC ε = 0.3",
            config: ControllerConfig::apst(0.3),
        },
        Ctrl {
            id: "apst-0.6",
            label: "APST-MPC ε = 0.6",
            config: ControllerConfig::apst(0.6),
        },
        Ctrl {
            id: "apst-0.9",
            label: "APST-MPC ε = 0.9",
            config: ControllerConfig::apst(0.9),
        },
        Ctrl {
            id: "apst-raw-0.6",
            label: "APST-MPC, the paper's raw rule (soft Ω), ε = 0.6",
            config: raw_rule(0.6),
        },
        Ctrl {
            id: "eso-apst",
            label: "ESO-APST-MPC",
            config: ControllerConfig::eso_apst(eso_epsilon),
        },
        Ctrl {
            id: "eso-apst-of",
            label: "ESO-APST-MPC, offset-free (ours)",
            config: offset_free,
        },
    ]
}

/// A physics NMPC baseline of the study (model-free: run once per case).
#[derive(Debug, Clone)]
struct NmpcCtrl {
    id: &'static str,
    label: &'static str,
    params: NmpcParams,
    config: NmpcConfig,
}

/// The model name of the physics NMPC runs in the tables.
const PHYSICS: &str = "physics";

fn nmpc_controllers() -> Vec<NmpcCtrl> {
    [
        (
            "nmpc-nominal",
            "physics NMPC, nominal bicycle",
            NmpcParams::Nominal,
        ),
        (
            "nmpc-plant",
            "physics NMPC, the robot's true parameters (oracle)",
            NmpcParams::Plant,
        ),
    ]
    .into_iter()
    .map(|(id, label, params)| NmpcCtrl {
        id,
        label,
        params,
        config: params.config(),
    })
    .collect()
}

/// The paper's reading of eqs. 37–39 (`ControllerConfig::paper`: `G_ref = 1`, intervals up to
/// the horizon, no tube, monotone horizon down to 1) with our soft terminal set: with the hard
/// one, Ω (Γ = 0.1) is out of reach from the paper's start and no problem is ever feasible.
fn raw_rule(epsilon: f64) -> ControllerConfig {
    let mut c = ControllerConfig::paper(epsilon);
    c.terminal.mode = apst_mpc::TerminalMode::Soft;
    c
}

/// The normalizations `G_ref` of the self-trigger swept in the report.
const SWEEP_G_REF: [f64; 4] = [2.4e-4, 2.4e-3, 1e-2, 1.0];
const SWEEP_EPSILON: [f64; 3] = [0.3, 0.6, 0.9];

/// One run of the normalization sweep.
#[derive(Debug, Clone, Serialize)]
struct SweepOutcome {
    model: String,
    case: String,
    g_ref: f64,
    epsilon: f64,
    metrics: Metrics,
}

fn sweep_table(sweep: &[SweepOutcome], model: &str, out: &mut String) {
    let _ = writeln!(
        out,
        "| case | G_ref | {} |",
        SWEEP_EPSILON
            .map(|e| format!("ε = {e}: solves / settled RMSE (m)"))
            .join(" | ")
    );
    let _ = writeln!(out, "|---|---:|{}", "---:|".repeat(SWEEP_EPSILON.len()));
    for case in ["circle", "double-lane-change"] {
        for g in SWEEP_G_REF {
            let cells: Vec<String> = SWEEP_EPSILON
                .iter()
                .map(|e| {
                    sweep
                        .iter()
                        .find(|o| {
                            o.model == model && o.case == case && o.g_ref == g && o.epsilon == *e
                        })
                        .map(|o| {
                            format!(
                                "{} / {:.4}",
                                o.metrics.solves, o.metrics.rmse_position_settled
                            )
                        })
                        .unwrap_or_else(|| "–".into())
                })
                .collect();
            let _ = writeln!(out, "| {case} | {g:.1e} | {} |", cells.join(" | "));
        }
    }
}

/// One scenario of the study.
#[derive(Debug, Clone)]
struct Case {
    id: String,
    /// Human-readable name.
    label: String,
    scenario: Scenario,
    controllers: Vec<&'static str>,
}

fn cases(args: &PaperArgs, all: &[&'static str]) -> Result<Vec<Case>> {
    let mut out = Vec::new();
    let base = |reference: ReferenceConfig, disturbed: bool, start: [f64; 3]| Scenario {
        reference,
        disturbance: if disturbed {
            DisturbanceConfig::paper(args.seed)
        } else {
            DisturbanceConfig::default()
        },
        start,
        duration: args.duration,
        settle_time: args.settle_time,
    };
    for (name, label) in [
        ("circle", "circle"),
        ("double-lane-change", "double lane change"),
        ("square", "square"),
    ] {
        for disturbed in [false, true] {
            out.push(Case {
                id: format!("{name}{}", if disturbed { "-disturbed" } else { "" }),
                label: format!("{label}{}", if disturbed { ", disturbance" } else { "" }),
                scenario: base(ReferenceConfig::by_name(name)?, disturbed, [0.0; 3]),
                controllers: all.to_vec(),
            });
        }
    }
    // the cases that separate the models (SPEC §2): started on the reference, then a 0.3 m
    // offset, and a slow circle
    let separating = vec!["mpc", "apst-0.6", "eso-apst", "eso-apst-of"];
    let circle = ReferenceConfig::by_name("circle")?;
    let r0 = reference_trajectory(&circle, &ControllerConfig::mpc(), 1.0)?.points[0].state;
    out.push(Case {
        id: "circle-on-reference".into(),
        label: "circle, started on the reference".into(),
        scenario: base(circle.clone(), false, [r0[0], r0[1], r0[2]]),
        controllers: separating.clone(),
    });
    // 0.3 m outwards (the circle starts at its lowest point)
    out.push(Case {
        id: "circle-offset-0.3".into(),
        label: "circle, started 0.3 m off the reference".into(),
        scenario: base(circle, false, [r0[0], r0[1] - 0.3, r0[2]]),
        controllers: separating.clone(),
    });
    let slow = ReferenceConfig::Circle(Circle {
        speed: 0.4,
        ..Circle::default()
    });
    let s0 = reference_trajectory(&slow, &ControllerConfig::mpc(), 1.0)?.points[0].state;
    out.push(Case {
        id: "circle-slow-0.4".into(),
        label: "circle at 0.4 m/s, started on the reference".into(),
        scenario: base(slow, false, [s0[0], s0[1], s0[2]]),
        controllers: separating,
    });
    Ok(out)
}

/// One finished run.
#[derive(Debug, Clone, Serialize)]
struct Outcome {
    model: String,
    case: String,
    case_label: String,
    controller: String,
    metrics: Metrics,
    #[serde(skip)]
    run: ClosedLoopRun,
}

struct Study {
    outcomes: Vec<Outcome>,
}

impl Study {
    fn get(&self, model: &str, case: &str, controller: &str) -> Option<&Outcome> {
        self.outcomes
            .iter()
            .find(|o| o.model == model && o.case == case && o.controller == controller)
    }
}

/// The paper's Table 4 (ms) and Table 5 (max |x_e|, |y_e|, m).
const PAPER_TABLE4: [(&str, f64); 4] = [
    ("mpc", 31986.0),
    ("apst-0.3", 2885.0),
    ("apst-0.6", 1808.0),
    ("apst-0.9", 1580.0),
];
const PAPER_TABLE5: [(&str, [f64; 4]); 3] = [
    ("circle", [0.1354, 0.1991, 0.0333, 0.0724]),
    ("double-lane-change", [0.1339, 0.1775, 0.0251, 0.0958]),
    ("square", [0.1349, 0.1508, 0.0602, 0.0914]),
];

fn pct(a: f64, b: f64) -> String {
    if b == 0.0 {
        "–".into()
    } else {
        format!("{:+.1} %", 100.0 * (a - b) / b)
    }
}

fn table4(study: &Study, model: &str, case: &str, out: &mut String) {
    let mpc = study.get(model, case, "mpc");
    let _ = writeln!(
        out,
        "| controller | solves | fewer solves than MPC | total optimization time (ms) | ratio to MPC | mean horizon | settled RMSE (m) | paper (ms) | paper ratio |"
    );
    let _ = writeln!(out, "|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    let rows = PAPER_TABLE4
        .iter()
        .map(|(id, ms)| (*id, Some(*ms), model))
        .chain([("apst-raw-0.6", None, model)])
        .chain([
            ("nmpc-nominal", None, PHYSICS),
            ("nmpc-plant", None, PHYSICS),
        ]);
    for (id, paper_ms, row_model) in rows {
        let Some(o) = study.get(row_model, case, id) else {
            continue;
        };
        let (paper_ms, paper_ratio) = match paper_ms {
            Some(ms) => (format!("{ms:.0}"), format!("{:.3}", ms / PAPER_TABLE4[0].1)),
            None => ("–".into(), "–".into()),
        };
        let m = &o.metrics;
        let (fewer, ratio) = match mpc {
            Some(b) => (
                format!(
                    "{:.1} %",
                    100.0 * (1.0 - m.solves as f64 / b.metrics.solves as f64)
                ),
                format!("{:.3}", m.total_solve_time / b.metrics.total_solve_time),
            ),
            None => ("–".into(), "–".into()),
        };
        let _ = writeln!(
            out,
            "| {} | {} | {fewer} | {:.1} | {ratio} | {:.1} | {:.4} | {paper_ms} | {paper_ratio} |",
            o.controller,
            m.solves,
            m.total_solve_time * 1e3,
            m.mean_horizon,
            m.rmse_position_settled,
        );
    }
}

fn table5(study: &Study, model: &str, disturbed: bool, out: &mut String) {
    let suffix = if disturbed { "-disturbed" } else { "" };
    let _ = writeln!(
        out,
        "| trajectory | MPC max \\|x_e\\| | MPC max \\|y_e\\| | ESO-APST max \\|x_e\\| | ESO-APST max \\|y_e\\| | offset-free max \\|x_e\\| | offset-free max \\|y_e\\| | paper MPC | paper ESO-APST |"
    );
    let _ = writeln!(out, "|---|---:|---:|---:|---:|---:|---:|---|---|");
    for (case, p) in PAPER_TABLE5 {
        let id = format!("{case}{suffix}");
        let cell = |c: &str| {
            study
                .get(model, &id, c)
                .map(|o| (o.metrics.max_abs_xe_settled, o.metrics.max_abs_ye_settled))
                .map(|(x, y)| (format!("{x:.4}"), format!("{y:.4}")))
                .unwrap_or(("–".into(), "–".into()))
        };
        let (a, b, c) = (cell("mpc"), cell("eso-apst"), cell("eso-apst-of"));
        let _ = writeln!(
            out,
            "| {case} | {} | {} | {} | {} | {} | {} | {:.4} / {:.4} | {:.4} / {:.4} |",
            a.0, a.1, b.0, b.1, c.0, c.1, p[0], p[1], p[2], p[3]
        );
    }
}

fn claims(study: &Study, model: &str, out: &mut String) {
    let _ = writeln!(out, "| claim | case | measured | holds |");
    let _ = writeln!(out, "|---|---|---|---|");
    for case in [
        "circle",
        "double-lane-change",
        "square",
        "circle-disturbed",
        "double-lane-change-disturbed",
        "square-disturbed",
    ] {
        let Some(mpc) = study.get(model, case, "mpc") else {
            continue;
        };
        for id in ["apst-0.3", "apst-0.6", "apst-0.9", "apst-raw-0.6"] {
            let Some(o) = study.get(model, case, id) else {
                continue;
            };
            let fewer = 1.0 - o.metrics.solves as f64 / mpc.metrics.solves as f64;
            let ratio = o.metrics.total_solve_time / mpc.metrics.total_solve_time;
            let _ = writeln!(
                out,
                "| {id}: ≥ 59.8 % fewer solves, time ≤ 1/10 | {case} | {:.1} % fewer, time × {ratio:.3} | {} / {} |",
                100.0 * fewer,
                if fewer >= 0.598 { "yes" } else { "no" },
                if ratio <= 0.1 { "yes" } else { "no" }
            );
        }
    }
    for case in [
        "circle-disturbed",
        "double-lane-change-disturbed",
        "square-disturbed",
    ] {
        let Some(mpc) = study.get(model, case, "mpc") else {
            continue;
        };
        for id in ["eso-apst", "eso-apst-of"] {
            let Some(o) = study.get(model, case, id) else {
                continue;
            };
            let (a, b) = (
                o.metrics.rmse_position_settled,
                mpc.metrics.rmse_position_settled,
            );
            let (am, bm) = (
                o.metrics.max_position_error_settled,
                mpc.metrics.max_position_error_settled,
            );
            let _ = writeln!(
                out,
                "| {id}: lower tracking error than MPC under the disturbance (paper −46 %) | {case} | RMSE {a:.4} vs {b:.4} m ({}); max {am:.4} vs {bm:.4} m ({}) | {} |",
                pct(a, b),
                pct(am, bm),
                if a < b { "yes" } else { "no" }
            );
        }
    }
}

/// Every case: the learned periodic MPC of each model beside the two physics NMPCs.
fn nmpc_table(study: &Study, models: &[String], case_ids: &[(String, String)], out: &mut String) {
    let learned: Vec<String> = models.iter().map(|m| format!("MPC, model `{m}`")).collect();
    let _ = writeln!(
        out,
        "| case | {} | NMPC nominal | NMPC true parameters | NMPC nominal: solves / QPs / total ms / p50 ms | NMPC true: solves / QPs / total ms / p50 ms |",
        learned.join(" | ")
    );
    let _ = writeln!(
        out,
        "|---|{}---:|---:|---:|---:|",
        "---:|".repeat(models.len())
    );
    let rmse = |model: &str, case: &str, c: &str| {
        study
            .get(model, case, c)
            .map(|o| format!("{:.4}", o.metrics.rmse_position_settled))
            .unwrap_or_else(|| "–".into())
    };
    let cost = |case: &str, c: &str| {
        study
            .get(PHYSICS, case, c)
            .map(|o| {
                let qps: u64 = o
                    .run
                    .records
                    .iter()
                    .map(|r| u64::from(r.report.qp_solves))
                    .sum();
                format!(
                    "{} / {qps} / {:.1} / {:.3}",
                    o.metrics.solves,
                    o.metrics.total_solve_time * 1e3,
                    o.metrics.p50_solve_time * 1e3
                )
            })
            .unwrap_or_else(|| "–".into())
    };
    for (case, label) in case_ids {
        let cells: Vec<String> = models.iter().map(|m| rmse(m, case, "mpc")).collect();
        let _ = writeln!(
            out,
            "| {label} | {} | {} | {} | {} | {} |",
            cells.join(" | "),
            rmse(PHYSICS, case, "nmpc-nominal"),
            rmse(PHYSICS, case, "nmpc-plant"),
            cost(case, "nmpc-nominal"),
            cost(case, "nmpc-plant"),
        );
    }
}

fn all_runs(study: &Study, out: &mut String) {
    let _ = writeln!(
        out,
        "| model | case | controller | solves | fallbacks | total ms | p50 ms | p99 ms | mean N | max \\|x_e\\| | max \\|y_e\\| | settled max \\|x_e\\| | settled max \\|y_e\\| | RMSE | settled RMSE |"
    );
    let _ = writeln!(
        out,
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for o in &study.outcomes {
        let m = &o.metrics;
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {:.1} | {:.3} | {:.3} | {:.1} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
            o.model,
            o.case_label,
            o.controller,
            m.solves,
            m.fallbacks,
            m.total_solve_time * 1e3,
            m.p50_solve_time * 1e3,
            m.p99_solve_time * 1e3,
            m.mean_horizon,
            m.max_abs_xe,
            m.max_abs_ye,
            m.max_abs_xe_settled,
            m.max_abs_ye_settled,
            m.rmse_position,
            m.rmse_position_settled
        );
    }
}

fn disturbance_panels(run: &ClosedLoopRun, ts: f64) -> Vec<Panel> {
    ["Ẋ (m/s)", "Ẏ (m/s)", "θ̇ (rad/s)"]
        .iter()
        .enumerate()
        .map(|(c, label)| Panel {
            title: format!(
                "disturbance on {}",
                &label[..label.find(' ').unwrap_or(label.len())]
            ),
            x_label: "t (s)".into(),
            y_label: (*label).into(),
            series: vec![
                Series::new(
                    "true d_x",
                    run.records
                        .iter()
                        .map(|r| (r.t, r.true_disturbance[c]))
                        .collect(),
                    Style::Line,
                    0,
                ),
                Series::new(
                    "ESO d̂ / Ts",
                    run.records
                        .iter()
                        .filter_map(|r| r.report.disturbance.map(|d| (r.t, d[c] / ts)))
                        .collect(),
                    Style::Line,
                    2,
                ),
            ],
            ..Panel::default()
        })
        .collect()
}

fn figures(study: &Study, model: &str, dir: &Path, args: &PaperArgs) -> Result<Vec<String>> {
    let mut written = Vec::new();
    let get = |case: &str, c: &str| study.get(model, case, c).map(|o| &o.run);
    let mpc_cfg = ControllerConfig::mpc();
    let steps = (args.duration / mpc_cfg.ts).round() as usize;
    let mut save = |name: &str, title: String, panels: &[Panel], grid, cell| -> Result<()> {
        let path = dir.join(format!("{model}-{name}.png"));
        plot::save(&path, &title, panels, grid, cell)?;
        written.push(path.file_name().unwrap().to_string_lossy().into_owned());
        Ok(())
    };
    // Fig. 7: circle tracks, MPC vs APST-MPC
    for (case, fig) in [
        ("circle", "fig07-circle"),
        ("double-lane-change", "fig08-lane-change"),
    ] {
        let reference =
            reference_trajectory(&ReferenceConfig::by_name(case)?, &mpc_cfg, args.duration)?;
        if let (Some(a), Some(b)) = (get(case, "mpc"), get(case, "apst-0.3")) {
            let runs = [("MPC", a), ("APST-MPC ε = 0.3", b)];
            save(
                fig,
                format!("{case}: MPC vs APST-MPC (model {model})"),
                &[
                    track_panel("track", &reference, steps, &runs),
                    error_panel("position error", &runs),
                ],
                (1, 2),
                (620, 480),
            )?;
        }
    }
    // Fig. 11 and 13: trigger times and horizon; optimization times
    let names = [
        ("mpc", "MPC"),
        ("apst-0.3", "ε = 0.3"),
        ("apst-0.6", "ε = 0.6"),
        ("apst-0.9", "ε = 0.9"),
    ];
    let runs: Vec<(&str, &ClosedLoopRun)> = names
        .iter()
        .filter_map(|(id, l)| get("circle", id).map(|r| (*l, r)))
        .collect();
    save(
        "fig11-triggers",
        format!("circle: solves and horizon (model {model})"),
        &[trigger_panel(
            "trigger times (dots) at their horizon",
            &runs,
        )],
        (1, 1),
        (1000, 420),
    )?;
    save(
        "fig13-solve-times",
        format!("circle: optimization time per solve (model {model})"),
        &[solve_time_panel("optimization time", &runs)],
        (1, 1),
        (1000, 420),
    )?;
    // Fig. 14/15: under the disturbance, APST vs ESO-APST
    for (case, fig) in [
        ("circle-disturbed", "fig14-circle-disturbed"),
        (
            "double-lane-change-disturbed",
            "fig15-lane-change-disturbed",
        ),
    ] {
        let base = case.trim_end_matches("-disturbed");
        let reference =
            reference_trajectory(&ReferenceConfig::by_name(base)?, &mpc_cfg, args.duration)?;
        let runs: Vec<(&str, &ClosedLoopRun)> = [
            ("mpc", "MPC"),
            ("apst-0.6", "APST-MPC"),
            ("eso-apst", "ESO-APST-MPC"),
            ("eso-apst-of", "ESO offset-free"),
        ]
        .iter()
        .filter_map(|(id, l)| get(case, id).map(|r| (*l, r)))
        .collect();
        save(
            fig,
            format!("{base} with the disturbance (model {model})"),
            &[
                track_panel("track", &reference, steps, &runs),
                error_panel("position error", &runs),
            ],
            (1, 2),
            (620, 480),
        )?;
    }
    // Fig. 16: true vs estimated disturbance
    if let Some(run) = get("circle-disturbed", "eso-apst") {
        save(
            "fig16-disturbance",
            format!("circle: true disturbance vs ESO estimate (model {model})"),
            &disturbance_panels(run, mpc_cfg.ts),
            (3, 1),
            (1000, 260),
        )?;
    }
    Ok(written)
}

fn model_figure(study: &Study, models: &[String], dir: &Path, args: &PaperArgs) -> Result<String> {
    let mut panels = Vec::new();
    let cfg = ControllerConfig::mpc();
    let steps = (args.duration / cfg.ts).round() as usize;
    for (case, reference) in [
        ("circle-offset-0.3", ReferenceConfig::by_name("circle")?),
        (
            "circle-slow-0.4",
            ReferenceConfig::Circle(Circle {
                speed: 0.4,
                ..Circle::default()
            }),
        ),
        ("circle-disturbed", ReferenceConfig::by_name("circle")?),
    ] {
        let traj = reference_trajectory(&reference, &cfg, args.duration)?;
        let runs: Vec<(&str, &ClosedLoopRun)> = models
            .iter()
            .filter_map(|m| study.get(m, case, "mpc").map(|o| (m.as_str(), &o.run)))
            .collect();
        panels.push(track_panel(&format!("{case}, MPC"), &traj, steps, &runs));
    }
    let name = "models-mpc-tracks.png";
    plot::save(
        &dir.join(name),
        "the two models under periodic MPC",
        &panels,
        (1, 3),
        (520, 480),
    )?;
    Ok(name.into())
}

/// Runs `kmpc experiment`.
pub fn run(args: &ExperimentArgs) -> Result<()> {
    match args {
        ExperimentArgs::Paper(a) => paper(a),
    }
}

fn paper(args: &PaperArgs) -> Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create `{}`", args.out.display()))?;
    let ts = ControllerConfig::mpc().ts;
    let models: Vec<NamedModel> = vec![
        resolve_model(Some(&args.paper_model), ts).context("the paper's model (--paper-model)")?,
        resolve_model(Some(&args.model), ts).context("our model (--model)")?,
    ];
    let ctrls = controllers(args.eso_epsilon);
    let nmpcs = nmpc_controllers();
    let ids: Vec<&'static str> = ctrls.iter().map(|c| c.id).collect();
    let cases = cases(args, &ids)?;
    let sweep_runs = 2 * SWEEP_G_REF.len() * SWEEP_EPSILON.len();
    let total: usize = (cases.iter().map(|c| c.controllers.len()).sum::<usize>() + sweep_runs)
        * models.len()
        + cases.len() * nmpcs.len();
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:>40} [{bar:30}] {pos}/{len} runs ({eta})")
            .expect("valid template"),
    );
    let mut outcomes = Vec::with_capacity(total);
    for model in &models {
        for case in &cases {
            for id in &case.controllers {
                let ctrl = ctrls
                    .iter()
                    .find(|c| c.id == *id)
                    .expect("known controller");
                bar.set_message(format!("{} {} {}", model.name, case.id, ctrl.id));
                let (_, run) = simulate(&case.scenario, &ctrl.config, &model.model)
                    .with_context(|| format!("{} / {} / {}", model.name, case.id, ctrl.id))?;
                outcomes.push(Outcome {
                    model: model.name.clone(),
                    case: case.id.clone(),
                    case_label: case.label.clone(),
                    controller: ctrl.id.into(),
                    metrics: run.metrics,
                    run,
                });
                bar.inc(1);
            }
        }
    }
    // the physics baselines: no learned model, so once per case
    for case in &cases {
        for n in &nmpcs {
            bar.set_message(format!("{PHYSICS} {} {}", case.id, n.id));
            let (_, run) = simulate_nmpc(&case.scenario, &n.config)
                .with_context(|| format!("{PHYSICS} / {} / {}", case.id, n.id))?;
            outcomes.push(Outcome {
                model: PHYSICS.into(),
                case: case.id.clone(),
                case_label: case.label.clone(),
                controller: n.id.into(),
                metrics: run.metrics,
                run,
            });
            bar.inc(1);
        }
    }
    let mut sweep = Vec::new();
    for model in &models {
        for case in cases
            .iter()
            .filter(|c| c.id == "circle" || c.id == "double-lane-change")
        {
            for g_ref in SWEEP_G_REF {
                for epsilon in SWEEP_EPSILON {
                    let mut config = ControllerConfig::apst(epsilon);
                    config.trigger.g_ref = g_ref;
                    bar.set_message(format!("{} {} sweep", model.name, case.id));
                    let (_, run) = simulate(&case.scenario, &config, &model.model)?;
                    sweep.push(SweepOutcome {
                        model: model.name.clone(),
                        case: case.id.clone(),
                        g_ref,
                        epsilon,
                        metrics: run.metrics,
                    });
                    bar.inc(1);
                }
            }
        }
    }
    bar.finish_and_clear();
    let study = Study { outcomes };
    let names: Vec<String> = models.iter().map(|m| m.name.clone()).collect();

    let mut figs = Vec::new();
    for m in &names {
        figs.extend(figures(&study, m, &args.out, args)?);
    }
    figs.push(model_figure(&study, &names, &args.out, args)?);

    let mut md = String::new();
    let _ = writeln!(md, "# The paper's §5.2 on our plant\n");
    let _ = writeln!(
        md,
        "Written by `kmpc experiment paper --model {} --paper-model {} --out {} --seed {} --duration {} --settle-time {} --eso-epsilon {}` (release build). \
         Plant: the kinematic bicycle with the true parameters (ℓ = 0.55 m, ℓr = 0.30 m, K = 0.05), which the controller does not know; \
         the robot starts at the origin unless noted, away from the reference (paper §5.2). \
         Errors are in the world frame (the paper's x_e = X − X_r, y_e = Y − Y_r); \"settled\" ignores t < {} s (the initial transient). \
         Optimization time = building the condensed problem + Clarabel, per solve, on this machine (wall clock).\n",
        args.model,
        args.paper_model,
        args.out.display(),
        args.seed,
        args.duration,
        args.settle_time,
        args.eso_epsilon,
        args.settle_time
    );
    let _ = writeln!(md, "Models:\n");
    for m in &models {
        let _ = writeln!(md, "- {} — `{}`", m.describe(), m.source);
    }
    let _ = writeln!(md, "\nControllers:\n");
    for c in &ctrls {
        let _ = writeln!(
            md,
            "- `{}` {}: {}",
            c.id,
            c.label,
            describe_controller("", &c.config).trim()
        );
    }
    for n in &nmpcs {
        let _ = writeln!(
            md,
            "- `{}` {} (model `{PHYSICS}`, `kmpc run --controller nmpc --nmpc-params {}`): {}; \
             its reference is sampled for the bicycle it believes",
            n.id,
            n.label,
            n.params.name(),
            describe_nmpc("", &n.config)
        );
    }
    for m in &names {
        let _ = writeln!(md, "\n## Model `{m}`\n");
        let _ = writeln!(md, "### Table 4: total optimization time, circle\n");
        table4(&study, m, "circle", &mut md);
        let _ = writeln!(md, "\nDouble lane change:\n");
        table4(&study, m, "double-lane-change", &mut md);
        let _ = writeln!(
            md,
            "\n### Table 5: maximum tracking errors after t = {} s (m)\n\nWith the disturbance:\n",
            args.settle_time
        );
        table5(&study, m, true, &mut md);
        let _ = writeln!(md, "\nWithout it:\n");
        table5(&study, m, false, &mut md);
        let _ = writeln!(md, "\n### The paper's claims\n");
        claims(&study, m, &mut md);
        let _ = writeln!(
            md,
            "\n### The self-trigger's normalization\n\nAPST-MPC (our safeguards: interval ≤ 10, tube 0.03 m, N ≥ 10, regrowth) \
             with the rule `I ≤ ε Σ G_i / G_ref` at several `G_ref` (the default is {:.1e}, the stage cost of a 2 cm error under τ1 = 0.6; \
             `G_ref = 1` is the paper's raw rule):\n",
            apst_mpc::config::STAGE_COST_2CM
        );
        sweep_table(&sweep, m, &mut md);
    }
    let _ = writeln!(md, "\n## Cases that separate the models\n");
    let _ = writeln!(
        md,
        "| case | controller | {} |",
        names
            .iter()
            .map(|n| format!("{n}: settled RMSE / max error (m)"))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(md, "|---|---|{}", "---:|".repeat(names.len()));
    for case in [
        "circle-on-reference",
        "circle-offset-0.3",
        "circle-slow-0.4",
        "circle-disturbed",
    ] {
        for c in ["mpc", "apst-0.6", "eso-apst", "eso-apst-of"] {
            let cells: Vec<String> = names
                .iter()
                .map(|n| {
                    study
                        .get(n, case, c)
                        .map(|o| {
                            format!(
                                "{:.4} / {:.4}",
                                o.metrics.rmse_position_settled,
                                o.metrics.max_position_error_settled
                            )
                        })
                        .unwrap_or_else(|| "–".into())
                })
                .collect();
            let _ = writeln!(md, "| {case} | {c} | {} |", cells.join(" | "));
        }
    }
    let _ = writeln!(md, "\n## The physics NMPC baselines\n");
    let _ = writeln!(
        md,
        "Settled position RMSE (m, t ≥ {} s) of the learned periodic MPC with each model beside \
         the physics NMPC (SQP on the kinematic bicycle, the same Ts, horizon, box and weights) \
         on the nominal bicycle and on the robot's true parameters (an oracle: SPEC §4a's \
         tracking limit). Solves are the steps whose plan was used, QPs the Clarabel solves of \
         the SQP iterations; optimization time = rollout, sensitivities, condensing and the QPs.\n",
        args.settle_time
    );
    let case_ids: Vec<(String, String)> = cases
        .iter()
        .map(|c| (c.id.clone(), c.label.clone()))
        .collect();
    nmpc_table(&study, &names, &case_ids, &mut md);
    let _ = writeln!(md, "\n## Figures\n");
    for f in &figs {
        let _ = writeln!(md, "- [{f}]({f})");
    }
    let _ = writeln!(md, "\n## All runs\n");
    all_runs(&study, &mut md);
    crate::atomic_file::write_atomic(&args.out.join("report.md"), md.as_bytes())?;
    let json = serde_json::json!({
        "seed": args.seed,
        "duration_s": args.duration,
        "settle_time_s": args.settle_time,
        "models": models.iter().map(|m| serde_json::json!({"name": m.name, "source": m.source, "description": m.describe()})).collect::<Vec<_>>(),
        "controllers": ctrls.iter().map(|c| serde_json::json!({"id": c.id, "label": c.label, "config": c.config})).collect::<Vec<_>>(),
        "nmpc_controllers": nmpcs.iter().map(|n| serde_json::json!({"id": n.id, "label": n.label, "model": PHYSICS, "nmpc_params": n.params, "config": n.config})).collect::<Vec<_>>(),
        "runs": study.outcomes,
        "normalization_sweep": sweep,
    });
    crate::atomic_file::write_atomic(
        &args.out.join("results.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    println!(
        "{} runs; wrote {}/report.md, results.json and {} figures",
        study.outcomes.len(),
        args.out.display(),
        figs.len()
    );
    Ok(())
}
