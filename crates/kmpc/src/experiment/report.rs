//! The report of `kmpc experiment paper`: report.md (tables beside the paper's), results.json
//! (every run's metrics and configuration) and the figures, written from a finished [`Study`]
//! and nothing else: no run happens here.
use super::{
    CaseId, Ctrl, Outcome, PHYSICS, PaperArgs, SWEEP_EPSILON, SWEEP_G_REF, SWEEP_PATHS, Study,
    SweepOutcome, Track, slow_circle,
};
use crate::panels::{error_panel, solve_time_panel, track_panel, trigger_panel};
use crate::plot::{self, Panel, Series, Style};
use crate::scenario::{describe_controller, describe_nmpc};
use anyhow::Result;
use apst_mpc::closed_loop::horizon_extended_reference;
use apst_mpc::config::{
    STAGE_COST_2CM, STAGE_COST_20_MICRONS, STAGE_COST_HALF_MM, STAGE_COST_TENTH_MM,
};
use apst_mpc::{ClosedLoopRun, ControllerConfig};
use std::fmt::Write as _;
use std::path::Path;

/// Writes DIR/report.md, DIR/results.json and DIR/*.png for `study` (DIR = `args.out`).
pub(super) fn write_report(study: &Study, args: &PaperArgs) -> Result<()> {
    let models = &study.models;
    let names = study.model_names();
    let ours = names[0].clone();
    let mut figs = Vec::new();
    for m in &names {
        figs.extend(figures(study, m, &args.out, args)?);
    }
    figs.push(model_figure(study, &names, &args.out, args)?);

    let command = format!(
        "kmpc experiment paper --model {} --paper-model {} --out {} --seed {} --duration {} --settle-time {} --eso-epsilon {}",
        args.model,
        args.paper_model,
        args.out.display(),
        args.seed,
        args.duration,
        args.settle_time,
        args.eso_epsilon,
    );
    let mut md = String::new();
    let _ = writeln!(md, "# The paper's §5.2 on our plant\n");
    let _ = writeln!(
        md,
        "## Every controller on every reference (model `{ours}`)\n"
    );
    let _ = writeln!(
        md,
        "From the origin (the reference starts elsewhere, paper §5.2), {} s each, without and with \
         the paper's disturbance; the learned-model controllers with model `{ours}`, the physics \
         NMPCs on the bicycle itself. Each cell: **settled position RMSE (mm, t ≥ {} s)** (× the \
         best physics NMPC's RMSE on that case; under the disturbance that is the one told the \
         true disturbance) · solves (for the self-triggered \
         controllers: how many of them the tube, the early trigger, called) · total \
         optimization time (wall clock, this machine). ★ = the product's default controller \
         (`ControllerConfig::apst(0.6)`, `kmpc run --controller apst`). `{command}` (release \
         build).\n",
        args.duration, args.settle_time
    );
    overview(study, &ours, args.seed, &mut md);
    let _ = writeln!(md, "\n## Setup\n");
    let _ = writeln!(
        md,
        "Written by `{command}` (release build). \
         Plant: the kinematic bicycle with the true parameters (ℓ = 0.55 m, ℓr = 0.30 m, K = 0.05), which the controller does not know; \
         the robot starts at the origin unless noted, away from the reference (paper §5.2). \
         Errors are in the world frame (the paper's x_e = X − X_r, y_e = Y − Y_r); \"settled\" ignores t < {} s (the initial transient). \
         Optimization time = building the condensed problem + Clarabel, per solve, on this machine (wall clock).\n",
        args.settle_time
    );
    let _ = writeln!(md, "Models:\n");
    for m in models {
        let _ = writeln!(md, "- {} — `{}`", m.describe(), m.source);
    }
    let _ = writeln!(md, "\nControllers:\n");
    for c in Ctrl::ALL {
        if let Some(config) = c.config(args.eso_epsilon) {
            let _ = writeln!(
                md,
                "- `{}` {}: {}",
                c.id(),
                c.label(),
                describe_controller("", &config).trim()
            );
        } else if let Some(params) = c.nmpc_params() {
            let _ = writeln!(
                md,
                "- `{}` {} (model `{PHYSICS}`, `kmpc run --controller nmpc --nmpc-params {}`): {}; \
                 its reference is sampled for the bicycle it believes",
                c.id(),
                c.label(),
                params.name(),
                describe_nmpc("", &params.config())
            );
        }
    }
    let defaults = ControllerConfig::apst(0.6);
    for m in &names {
        let whose = if *m == ours { "ours" } else { "the paper's" };
        let _ = writeln!(md, "\n## Model `{m}` ({whose})\n");
        let _ = writeln!(
            md,
            "### Table 4: total optimization time, circle\n\n\
             Solves and time against `mpc` (the same controller, periodic); tube triggers = \
             solves the early trigger called.\n"
        );
        table4(study, m, Track::Circle.case(false), &mut md);
        let _ = writeln!(md, "\nDouble lane change:\n");
        table4(study, m, Track::DoubleLaneChange.case(false), &mut md);
        let _ = writeln!(
            md,
            "\n### Table 5: maximum tracking errors after t = {} s (m)\n\n\
             Each cell: max |x_e| / max |y_e|. The paper's MPC is `mpc-no-observer`, its \
             ESO-APST-MPC `eso-apst`; ours carries the observer in `apst-0.6`.\n\n\
             With the disturbance:\n",
            args.settle_time
        );
        table5(study, m, true, &mut md);
        let _ = writeln!(md, "\nWithout it:\n");
        table5(study, m, false, &mut md);
        let _ = writeln!(
            md,
            "\n### The paper's claims\n\n\
             \"≥ 59.8 % fewer triggers\": APST-MPC against MPC (`mpc`, the same controller \
             solving every step). \"−46 % tracking error\": ESO-APST-MPC against MPC without an \
             observer under the disturbance — ours (`apst-0.6`, offset-free observer) and the \
             paper's form (`eso-apst`); \"yes\" = at least 46 % lower.\n"
        );
        claims(study, m, &mut md);
        let _ = writeln!(
            md,
            "\n### The self-trigger's normalization\n\nAPST-MPC (our safeguards: interval {}–{}, tube {} m, N ≥ {}, {:?} horizon) \
             with the rule `I ≤ ε Σ G_i / G_ref` at several `G_ref` (the default is {:.1e} = 0.6 · (20 µm)², the stage cost of a 20 µm error under the paper's τ1 = 0.6; \
             {:.1e}, of a 0.1 mm error, was the default until the relifted prediction (2026-12-20), {:.1e}, of a 0.5 mm error, until 2026-12-19; {:.1e} is the first build's, of a 2 cm error; \
             `G_ref = 1` is the paper's raw rule):\n",
            defaults.trigger.min_interval,
            defaults.trigger.max_interval,
            defaults.trigger.tube,
            defaults.adaptive_horizon.min,
            defaults.adaptive_horizon.rule,
            STAGE_COST_20_MICRONS,
            STAGE_COST_TENTH_MM,
            STAGE_COST_HALF_MM,
            STAGE_COST_2CM,
        );
        sweep_table(&study.sweep, m, &mut md);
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
    for case in CaseId::SEPARATING
        .into_iter()
        .chain([Track::Circle.case(true)])
    {
        for c in Ctrl::SEPARATING {
            let cells: Vec<String> = names
                .iter()
                .map(|n| {
                    study
                        .get(n, case, c)
                        .map(|o| {
                            format!(
                                "{:.4} / {:.4}",
                                v(o.metrics.rmse_position_settled),
                                v(o.metrics.max_position_error_settled)
                            )
                        })
                        .unwrap_or_else(|| "–".into())
                })
                .collect();
            let _ = writeln!(md, "| {case} | `{}` | {} |", c.id(), cells.join(" | "));
        }
    }
    let _ = writeln!(md, "\n## The physics NMPC baselines\n");
    let _ = writeln!(
        md,
        "Settled position RMSE (m, t ≥ {} s) of the learned APST-MPC (the product default) and \
         periodic MPC with each model beside the physics NMPC (SQP on the kinematic bicycle, the \
         same Ts, horizon, box and weights) on the nominal bicycle and on the robot's true \
         parameters (an oracle: the tracking limit of docs/design.md#yardsticks). Solves are the \
         steps whose plan was used, QPs the Clarabel solves of the SQP iterations; optimization \
         time = rollout, sensitivities, condensing and the QPs.\n",
        args.settle_time
    );
    let cases: Vec<CaseId> = study.cases.iter().map(|c| c.id).collect();
    nmpc_table(study, &names, &cases, &mut md);
    let _ = writeln!(md, "\n## Figures\n");
    for f in &figs {
        let _ = writeln!(md, "- [{f}]({f})");
    }
    let _ = writeln!(md, "\n## All runs\n");
    all_runs(study, &mut md);
    crate::atomic_file::write_atomic(&args.out.join("report.md"), md.as_bytes())?;
    let json = serde_json::json!({
        "command": command,
        "seed": args.seed,
        "duration_s": args.duration,
        "settle_time_s": args.settle_time,
        "models": models.iter().enumerate().map(|(i, m)| serde_json::json!({"name": m.name, "role": if i == 0 { "ours" } else { "paper" }, "source": m.source, "description": m.describe()})).collect::<Vec<_>>(),
        "product_default": Ctrl::Apst06,
        "controllers": Ctrl::LEARNED.iter().map(|c| serde_json::json!({"id": c, "label": c.label(), "config": c.config(args.eso_epsilon)})).collect::<Vec<_>>(),
        "nmpc_controllers": Ctrl::NMPC.iter().map(|c| {
            let params = c.nmpc_params().expect("an NMPC");
            serde_json::json!({"id": c, "label": c.label(), "model": PHYSICS, "nmpc_params": params, "config": c.nmpc_config()})
        }).collect::<Vec<_>>(),
        "runs": study.outcomes,
        "normalization_sweep": study.sweep,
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

fn sweep_table(sweep: &[SweepOutcome], model: &str, out: &mut String) {
    let _ = writeln!(
        out,
        "| case | G_ref | {} |",
        SWEEP_EPSILON
            .map(|e| format!("ε = {e}: solves / settled RMSE (m)"))
            .join(" | ")
    );
    let _ = writeln!(out, "|---|---:|{}", "---:|".repeat(SWEEP_EPSILON.len()));
    for path in SWEEP_PATHS {
        let case = path.case(false);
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
                                o.metrics.solves,
                                v(o.metrics.rmse_position_settled)
                            )
                        })
                        .unwrap_or_else(|| "–".into())
                })
                .collect();
            let mark = if g == apst_mpc::TriggerConfig::default().g_ref {
                " (default)"
            } else {
                ""
            };
            let _ = writeln!(out, "| {case} | {g:.1e}{mark} | {} |", cells.join(" | "));
        }
    }
}

/// The tube triggers of a self-triggered run, "–" for the others.
fn tube_cell(c: Ctrl, o: &Outcome) -> String {
    if c.is_self_triggered() {
        o.tube_triggers.to_string()
    } else {
        "–".into()
    }
}

/// The paper's Table 4 (ms) and Table 5 (max |x_e|, |y_e|, m).
const PAPER_TABLE4: [(Ctrl, f64); 4] = [
    (Ctrl::Mpc, 31986.0),
    (Ctrl::Apst03, 2885.0),
    (Ctrl::Apst06, 1808.0),
    (Ctrl::Apst09, 1580.0),
];
const PAPER_TABLE5: [(Track, Option<[f64; 4]>); 4] = [
    (Track::Circle, Some([0.1354, 0.1991, 0.0333, 0.0724])),
    (
        Track::DoubleLaneChange,
        Some([0.1339, 0.1775, 0.0251, 0.0958]),
    ),
    (Track::Square, Some([0.1349, 0.1508, 0.0602, 0.0914])),
    (Track::FigureEight, None),
];
/// The paper's tracking-error reduction of ESO-APST-MPC against MPC (abstract).
const PAPER_ERROR_REDUCTION: f64 = 0.4603;
/// The paper's least reduction of the triggers of APST-MPC against MPC (abstract).
const PAPER_FEWER_TRIGGERS: f64 = 0.598;

fn pct(a: f64, b: f64) -> String {
    if b == 0.0 {
        "–".into()
    } else {
        format!("{:+.1} %", 100.0 * (a - b) / b)
    }
}

/// A metric of the study as a number. The study refuses a settle time at or past its duration
/// and each of its runs solves, so every metric is measured; one that were not would show as
/// `NaN`, never as a made-up 0.
fn v(x: Option<f64>) -> f64 {
    x.unwrap_or(f64::NAN)
}

/// A length in millimetres to three significant digits.
fn mm(x: f64) -> String {
    let v = x * 1e3;
    if !v.is_finite() {
        "–".into()
    } else if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 10.0 {
        format!("{v:.1}")
    } else if v >= 1.0 {
        format!("{v:.2}")
    } else if v >= 0.1 {
        format!("{v:.3}")
    } else {
        format!("{v:.4}")
    }
}

/// A ratio to two or three significant digits.
fn ratio(r: f64) -> String {
    if !r.is_finite() {
        "–".into()
    } else if r >= 10.0 {
        format!("{r:.0}")
    } else if r >= 1.0 {
        format!("{r:.1}")
    } else {
        format!("{r:.2}")
    }
}

/// The first table of the report: every controller on every reference, from the origin,
/// without and with the disturbance, with `model` for the learned controllers.
fn overview(study: &Study, model: &str, seed: u64, out: &mut String) {
    let _ = writeln!(
        out,
        "| controller | {} |",
        Track::ALL.map(|p| p.label()).join(" | ")
    );
    let _ = writeln!(out, "|---|{}", "---|".repeat(Track::ALL.len()));
    for disturbed in [false, true] {
        let _ = writeln!(
            out,
            "| **{}** |{}",
            if disturbed {
                format!("with the paper's disturbance (seed {seed})")
            } else {
                "no disturbance".into()
            },
            " |".repeat(Track::ALL.len())
        );
        for c in Ctrl::ALL {
            let cells: Vec<String> = Track::ALL
                .iter()
                .map(|p| {
                    let case = p.case(disturbed);
                    let Some(o) = study.get(model, case, c) else {
                        return "–".into();
                    };
                    let m = &o.metrics;
                    let rel = study
                        .best_nmpc(case)
                        .map(|b| format!(" (× {})", ratio(v(m.rmse_position_settled) / b)))
                        .unwrap_or_default();
                    let tube = if c.is_self_triggered() {
                        format!(" ({} tube)", o.tube_triggers)
                    } else {
                        String::new()
                    };
                    let rmse = mm(v(m.rmse_position_settled));
                    let rmse = if c == Ctrl::Apst06 {
                        format!("**{rmse}**")
                    } else {
                        rmse
                    };
                    format!(
                        "{rmse}{rel} · {}{tube} · {:.1} ms",
                        m.solves,
                        m.total_solve_time * 1e3
                    )
                })
                .collect();
            let label = if c == Ctrl::Apst06 {
                format!("**★ {}**", c.label())
            } else {
                c.label().to_string()
            };
            let _ = writeln!(out, "| {label} `{}` | {} |", c.id(), cells.join(" | "));
        }
    }
}

fn table4(study: &Study, model: &str, case: CaseId, out: &mut String) {
    let mpc = study.get(model, case, Ctrl::Mpc);
    let _ = writeln!(
        out,
        "| controller | solves | tube triggers | fewer solves than MPC | total optimization time (ms) | ratio to MPC | mean horizon | settled RMSE (m) | paper (ms) | paper ratio |"
    );
    let _ = writeln!(out, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let rows = PAPER_TABLE4.iter().map(|(c, ms)| (*c, Some(*ms))).chain(
        [
            Ctrl::ApstRaw,
            Ctrl::EsoApst,
            Ctrl::MpcNoObserver,
            Ctrl::NmpcNominal,
            Ctrl::NmpcPlant,
        ]
        .map(|c| (c, None)),
    );
    for (c, paper_ms) in rows {
        let Some(o) = study.get(model, case, c) else {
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
            "| {} `{}` | {} | {} | {fewer} | {:.1} | {ratio} | {:.1} | {:.4} | {paper_ms} | {paper_ratio} |",
            c.label(),
            c.id(),
            m.solves,
            tube_cell(c, o),
            m.total_solve_time * 1e3,
            v(m.mean_horizon),
            v(m.rmse_position_settled),
        );
    }
}

fn table5(study: &Study, model: &str, disturbed: bool, out: &mut String) {
    let cols = [Ctrl::MpcNoObserver, Ctrl::Apst06, Ctrl::EsoApst, Ctrl::Mpc];
    let _ = writeln!(
        out,
        "| trajectory | {} | paper MPC | paper ESO-APST-MPC |",
        cols.map(|c| format!("{} `{}`", c.legend(), c.id()))
            .join(" | ")
    );
    let _ = writeln!(out, "|---|{}---|---|", "---:|".repeat(cols.len()));
    for (path, p) in PAPER_TABLE5 {
        let id = path.case(disturbed);
        let cells: Vec<String> = cols
            .iter()
            .map(|c| {
                study
                    .get(model, id, *c)
                    .map(|o| {
                        format!(
                            "{:.4} / {:.4}",
                            v(o.metrics.max_abs_xe_settled),
                            v(o.metrics.max_abs_ye_settled)
                        )
                    })
                    .unwrap_or_else(|| "–".into())
            })
            .collect();
        let (pm, pe) = match p {
            Some(p) => (
                format!("{:.4} / {:.4}", p[0], p[1]),
                format!("{:.4} / {:.4}", p[2], p[3]),
            ),
            None => ("–".into(), "–".into()),
        };
        let _ = writeln!(
            out,
            "| {} | {} | {pm} | {pe} |",
            path.label(),
            cells.join(" | ")
        );
    }
}

fn claims(study: &Study, model: &str, out: &mut String) {
    let _ = writeln!(out, "| claim | cases | measured | holds |");
    let _ = writeln!(out, "|---|---|---|---|");
    for disturbed in [false, true] {
        for c in Ctrl::APST {
            let mut fewer = Vec::new();
            let mut times = Vec::new();
            let mut tubes = Vec::new();
            for path in Track::ALL {
                let case = path.case(disturbed);
                let (Some(mpc), Some(o)) =
                    (study.get(model, case, Ctrl::Mpc), study.get(model, case, c))
                else {
                    continue;
                };
                fewer.push(1.0 - o.metrics.solves as f64 / mpc.metrics.solves as f64);
                times.push(o.metrics.total_solve_time / mpc.metrics.total_solve_time);
                tubes.push(o.tube_triggers.to_string());
            }
            if fewer.is_empty() {
                continue;
            }
            let _ = writeln!(
                out,
                "| `{}` vs `mpc`: ≥ 59.8 % fewer solves, time ≤ 1/10 | {}, {} | {} % fewer (tube triggers {}); time × {} | {} of {n} / {} of {n} |",
                c.id(),
                Track::ALL.map(|p| p.label()).join(" / "),
                if disturbed {
                    "disturbance"
                } else {
                    "no disturbance"
                },
                fewer
                    .iter()
                    .map(|f| format!("{:.1}", 100.0 * f))
                    .collect::<Vec<_>>()
                    .join(" / "),
                tubes.join(" / "),
                times
                    .iter()
                    .map(|t| format!("{t:.3}"))
                    .collect::<Vec<_>>()
                    .join(" / "),
                fewer.iter().filter(|f| **f >= PAPER_FEWER_TRIGGERS).count(),
                times.iter().filter(|t| **t <= 0.1).count(),
                n = fewer.len(),
            );
        }
    }
    for c in [Ctrl::Apst06, Ctrl::EsoApst] {
        let mut changes = Vec::new();
        for path in Track::ALL {
            let case = path.case(true);
            let (Some(base), Some(o)) = (
                study.get(model, case, Ctrl::MpcNoObserver),
                study.get(model, case, c),
            ) else {
                continue;
            };
            let (a, b) = (
                v(o.metrics.rmse_position_settled),
                v(base.metrics.rmse_position_settled),
            );
            let (am, bm) = (
                v(o.metrics.max_position_error_settled),
                v(base.metrics.max_position_error_settled),
            );
            if Track::PAPER.contains(&path) {
                changes.push(a / b - 1.0);
            }
            let _ = writeln!(
                out,
                "| `{}` vs `mpc-no-observer`: tracking error under the disturbance −46 % | {case} | RMSE {a:.4} vs {b:.4} m ({}); max {am:.4} vs {bm:.4} m ({}) | {} |",
                c.id(),
                pct(a, b),
                pct(am, bm),
                holds_46(a / b - 1.0)
            );
        }
        if changes.len() == Track::PAPER.len() {
            let mean = changes.iter().sum::<f64>() / changes.len() as f64;
            let _ = writeln!(
                out,
                "| `{}` vs `mpc-no-observer`: tracking error under the disturbance −46 % | mean over the paper's three | RMSE {:+.1} % | {} |",
                c.id(),
                100.0 * mean,
                holds_46(mean)
            );
        }
    }
}

/// Whether a relative change of the tracking error is the paper's −46 % or better.
fn holds_46(change: f64) -> &'static str {
    if change <= -PAPER_ERROR_REDUCTION {
        "yes"
    } else if change < 0.0 {
        "lower, by less"
    } else {
        "no"
    }
}

/// Every case: the learned controllers of each model beside the two physics NMPCs.
fn nmpc_table(study: &Study, models: &[String], cases: &[CaseId], out: &mut String) {
    let learned = [Ctrl::Apst06, Ctrl::Mpc];
    let heads: Vec<String> = models
        .iter()
        .flat_map(|m| learned.map(|c| format!("{}, model `{m}`", c.legend())))
        .collect();
    let _ = writeln!(
        out,
        "| case | {} | NMPC nominal | NMPC true parameters | NMPC nominal: solves / QPs / total ms / p50 ms | NMPC true: solves / QPs / total ms / p50 ms |",
        heads.join(" | ")
    );
    let _ = writeln!(
        out,
        "|---|{}---:|---:|---:|---:|",
        "---:|".repeat(heads.len())
    );
    let rmse = |model: &str, case: CaseId, c: Ctrl| {
        study
            .get(model, case, c)
            .map(|o| format!("{:.4}", v(o.metrics.rmse_position_settled)))
            .unwrap_or_else(|| "–".into())
    };
    let cost = |case: CaseId, c: Ctrl| {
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
                    v(o.metrics.p50_solve_time) * 1e3
                )
            })
            .unwrap_or_else(|| "–".into())
    };
    for &case in cases {
        let label = case.label();
        let cells: Vec<String> = models
            .iter()
            .flat_map(|m| learned.map(|c| rmse(m, case, c)))
            .collect();
        let _ = writeln!(
            out,
            "| {label} | {} | {} | {} | {} | {} |",
            cells.join(" | "),
            rmse(PHYSICS, case, Ctrl::NmpcNominal),
            rmse(PHYSICS, case, Ctrl::NmpcPlant),
            cost(case, Ctrl::NmpcNominal),
            cost(case, Ctrl::NmpcPlant),
        );
    }
}

fn all_runs(study: &Study, out: &mut String) {
    let _ = writeln!(
        out,
        "| model | case | controller | solves | tube | fallbacks | total ms | p50 ms | p99 ms | mean N | max \\|x_e\\| | max \\|y_e\\| | settled max \\|x_e\\| | settled max \\|y_e\\| | RMSE | settled RMSE |"
    );
    let _ = writeln!(
        out,
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for o in &study.outcomes {
        let m = &o.metrics;
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {:.1} | {:.3} | {:.3} | {:.1} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
            o.model,
            o.case_label,
            o.controller.id(),
            m.solves,
            tube_cell(o.controller, o),
            m.fallbacks,
            m.total_solve_time * 1e3,
            v(m.p50_solve_time) * 1e3,
            v(m.p99_solve_time) * 1e3,
            v(m.mean_horizon),
            v(m.max_abs_xe),
            v(m.max_abs_ye),
            v(m.max_abs_xe_settled),
            v(m.max_abs_ye_settled),
            v(m.rmse_position),
            v(m.rmse_position_settled)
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

/// The runs of `ctrls` on `case` (the learned ones with `model`), labelled for a legend.
fn runs_of<'a>(
    study: &'a Study,
    model: &str,
    case: CaseId,
    ctrls: &[Ctrl],
) -> Vec<(&'static str, &'a ClosedLoopRun)> {
    ctrls
        .iter()
        .filter_map(|c| study.get(model, case, *c).map(|o| (c.legend(), &o.run)))
        .collect()
}

fn figures(study: &Study, model: &str, dir: &Path, args: &PaperArgs) -> Result<Vec<String>> {
    let mut written = Vec::new();
    let mpc_cfg = ControllerConfig::mpc();
    let steps = (args.duration / mpc_cfg.ts).round() as usize;
    let mut save = |name: &str, title: String, panels: &[Panel], grid, cell| -> Result<()> {
        let path = dir.join(format!("{model}-{name}.png"));
        plot::save(&path, &title, panels, grid, cell)?;
        written.push(path.file_name().unwrap().to_string_lossy().into_owned());
        Ok(())
    };
    // Figs. 7 and 8: tracks, MPC vs APST-MPC, with the physics NMPC
    for (path, fig) in [
        (Track::Circle, "fig07-circle"),
        (Track::DoubleLaneChange, "fig08-lane-change"),
    ] {
        let reference = horizon_extended_reference(&path.reference()?, &mpc_cfg, args.duration)?;
        let runs = runs_of(
            study,
            model,
            path.case(false),
            &[
                Ctrl::MpcNoObserver,
                Ctrl::Mpc,
                Ctrl::Apst06,
                Ctrl::NmpcNominal,
                Ctrl::NmpcPlant,
            ],
        );
        if runs.is_empty() {
            continue;
        }
        save(
            fig,
            format!(
                "{}: MPC vs APST-MPC and the physics NMPC (model {model})",
                path.label()
            ),
            &[
                track_panel("track", &reference, steps, &runs),
                error_panel("position error", &runs),
            ],
            (1, 2),
            (620, 480),
        )?;
    }
    // Figs. 11 and 13: trigger times and horizon; optimization times
    let runs = runs_of(
        study,
        model,
        Track::Circle.case(false),
        &[Ctrl::Mpc, Ctrl::Apst03, Ctrl::Apst06, Ctrl::Apst09],
    );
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
    // Figs. 14 and 15: under the disturbance, the paper's baseline vs ours and the paper's
    // ESO-APST-MPC, with the physics NMPC
    for (path, fig) in [
        (Track::Circle, "fig14-circle-disturbed"),
        (Track::DoubleLaneChange, "fig15-lane-change-disturbed"),
    ] {
        let reference = horizon_extended_reference(&path.reference()?, &mpc_cfg, args.duration)?;
        let runs = runs_of(
            study,
            model,
            path.case(true),
            &[
                Ctrl::MpcNoObserver,
                Ctrl::Apst06,
                Ctrl::EsoApst,
                Ctrl::NmpcNominal,
                Ctrl::NmpcPlant,
            ],
        );
        save(
            fig,
            format!("{} with the disturbance (model {model})", path.label()),
            &[
                track_panel("track", &reference, steps, &runs),
                error_panel("position error", &runs),
            ],
            (1, 2),
            (620, 480),
        )?;
    }
    // Fig. 16: true vs estimated disturbance (the paper's form estimates it in the world frame)
    if let Some(o) = study.get(model, Track::Circle.case(true), Ctrl::EsoApst) {
        save(
            "fig16-disturbance",
            format!("circle: true disturbance vs ESO estimate, ESO-APST-MPC (model {model})"),
            &disturbance_panels(&o.run, mpc_cfg.ts),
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
    let circle = Track::Circle.reference()?;
    for (case, reference) in [
        (CaseId::Offset, circle.clone()),
        (CaseId::Slow, slow_circle()),
        (Track::Circle.case(true), circle),
    ] {
        let traj = horizon_extended_reference(&reference, &cfg, args.duration)?;
        let mut runs: Vec<(&str, &ClosedLoopRun)> = models
            .iter()
            .filter_map(|m| study.get(m, case, Ctrl::Mpc).map(|o| (m.as_str(), &o.run)))
            .collect();
        runs.extend(runs_of(study, PHYSICS, case, &[Ctrl::NmpcNominal]));
        panels.push(track_panel(&format!("{case}, MPC"), &traj, steps, &runs));
    }
    let name = "models-mpc-tracks.png";
    plot::save(
        &dir.join(name),
        "the two models under periodic MPC (ours), and the physics NMPC",
        &panels,
        (1, 3),
        (520, 480),
    )?;
    Ok(name.into())
}
