//! The report of `kmpc experiment paper`: report.md (tables beside the paper's), results.json
//! (every run's metrics and configuration) and the figures (`figures.rs`), written from a
//! finished [`Study`] and nothing else: no run happens here.
//!
//! report.md is one function per section; each table is its cells (`Vec<Vec<String>>`), built
//! from the study, then written by [`table`].
use super::{CaseId, Ctrl, Outcome, PHYSICS, PaperArgs, Study, SweepOutcome, Track};
use crate::scenario::{describe_controller, describe_nmpc};
use anyhow::Result;
use apst_mpc::ControllerConfig;
use apst_mpc::config::{
    STAGE_COST_2CM, STAGE_COST_20_MICRONS, STAGE_COST_HALF_MM, STAGE_COST_TENTH_MM,
};
use std::fmt::Write as _;

/// Writes DIR/report.md, DIR/results.json and DIR/*.png for `study` (DIR = `args.out`).
pub(super) fn write_report(study: &Study, args: &PaperArgs) -> Result<()> {
    let figs = super::figures::write_figures(study, args)?;
    let md = markdown(study, args, &figs);
    crate::atomic_file::write_atomic(&args.out.join("report.md"), md.as_bytes())?;
    let json = serde_json::to_string_pretty(&results_json(study, args))?;
    crate::atomic_file::write_atomic(&args.out.join("results.json"), json.as_bytes())?;
    println!(
        "{} runs; wrote {}/report.md, results.json and {} figures",
        study.outcomes.len(),
        args.out.display(),
        figs.len()
    );
    Ok(())
}

/// report.md: the overview, the setup, each model's tables, the separating cases, the NMPC
/// baselines, the figures (`figs`: their file names) and every run.
pub(super) fn markdown(study: &Study, args: &PaperArgs, figs: &[String]) -> String {
    let mut md = String::new();
    heading(&mut md, 1, "The paper's §5.2 on our plant");
    overview_section(&mut md, study, args);
    if !study.plan.realistic.is_empty() {
        realistic_section(&mut md, study, args);
        super::robot_report::robot_sections(&mut md, study, args, figs);
    }
    setup_section(&mut md, study, args);
    for (i, m) in study.model_names().iter().enumerate() {
        model_section(&mut md, study, args, m, i == 0);
    }
    if study.plan.separating {
        separating_section(&mut md, study);
    }
    nmpc_section(&mut md, study, args);
    heading(&mut md, 2, "Figures");
    for f in figs {
        let _ = writeln!(md, "- [{f}]({f})");
    }
    md.push('\n');
    heading(&mut md, 2, "All runs");
    table(&mut md, ALL_RUNS_ALIGN, &ALL_RUNS_HEAD, &all_runs(study));
    md
}

/// `# text` at `level`, then a blank line.
pub(super) fn heading(md: &mut String, level: usize, text: &str) {
    let _ = writeln!(md, "{} {text}\n", "#".repeat(level));
}

/// `text` as a paragraph (a blank line after it).
pub(super) fn paragraph(md: &mut String, text: &str) {
    let _ = writeln!(md, "{text}\n");
}

/// A Markdown table: the header `head`, the rule (`align`: one `l` or `r` per column, left-
/// or right-aligned), the `rows`, then a blank line.
pub(super) fn table<S: AsRef<str>>(md: &mut String, align: &str, head: &[S], rows: &[Vec<String>]) {
    debug_assert_eq!(align.len(), head.len());
    let line = |md: &mut String, cells: &mut dyn Iterator<Item = &str>| {
        md.push('|');
        for c in cells {
            let _ = write!(md, " {c} |");
        }
        md.push('\n');
    };
    line(md, &mut head.iter().map(AsRef::as_ref));
    md.push('|');
    for a in align.chars() {
        md.push_str(if a == 'r' { "---:|" } else { "---|" });
    }
    md.push('\n');
    for row in rows {
        debug_assert_eq!(row.len(), head.len(), "{row:?}");
        line(md, &mut row.iter().map(String::as_str));
    }
    md.push('\n');
}

/// The first section: every controller on every reference with our model.
fn overview_section(md: &mut String, study: &Study, args: &PaperArgs) {
    let ours = &study.models[0].name;
    heading(
        md,
        2,
        &format!("Every controller on every reference (model `{ours}`)"),
    );
    paragraph(
        md,
        &format!(
            "From the origin (the reference starts elsewhere, paper §5.2), {} s each, without \
             and with the paper's disturbance; the learned-model controllers with model \
             `{ours}`, the physics NMPCs on the bicycle itself. Each cell: **settled position \
             RMSE (mm, t ≥ {} s)** (× the best physics NMPC's RMSE on that case; under the \
             disturbance that is the one told the true disturbance) · solves (for the \
             self-triggered controllers: how many of them the tube, the early trigger, called) \
             · total optimization time (wall clock, this machine). ★ = the product's default \
             controller (`ControllerConfig::apst(0.6)`, `kmpc run --controller apst`). `{}` \
             (release build).",
            args.duration,
            args.settle_time,
            args.to_command_line()
        ),
    );
    let tracks = &study.plan.tracks;
    let mut head = vec!["controller".to_string()];
    head.extend(tracks.iter().map(|t| t.label().to_string()));
    let align = "l".repeat(head.len());
    let rows = overview(study, ours, args.seed, tracks, |t, d| t.case(d));
    table(md, &align, &head, &rows);
}

/// The second section: the overview's table on the realistic robot.
fn realistic_section(md: &mut String, study: &Study, args: &PaperArgs) {
    let ours = &study.models[0].name;
    heading(md, 2, "On a realistic robot");
    paragraph(
        md,
        &format!(
            "The same runs on the realistic robot (`kmpc run --robot realistic`, \
             docs/design.md \"A realistic robot\"): the pose measured with noise (σ = 1 cm, \
             0.01 rad; noise seed {}, one seed per case), the heading reported wrapped to \
             (−π, π], each command acting a step late through actuators that lag (τ = 0.2 s \
             for v, 0.1 s for δ) and are rate-limited (2 m/s², 2 rad/s). The errors are those \
             of the true pose. Every controller sees the same measured pose and is told the \
             robot's delay, lags and rate limits (its actuation model, as `kmpc run --robot \
             realistic` does); the learned ones' observers are told the noise level. Cells \
             as in the first table (× the best physics NMPC on the same case).",
            args.seed
        ),
    );
    let tracks = &study.plan.realistic;
    let mut head = vec!["controller".to_string()];
    head.extend(tracks.iter().map(|t| t.label().to_string()));
    let align = "l".repeat(head.len());
    let rows = overview(study, ours, args.seed, tracks, |track, disturbed| {
        CaseId::Realistic { track, disturbed }
    });
    table(md, &align, &head, &rows);
}

/// The overview's rows on `tracks` (`case` names the case of a track, with or without the
/// disturbance): a title row per disturbance, then each controller.
fn overview(
    study: &Study,
    model: &str,
    seed: u64,
    tracks: &[Track],
    case: impl Fn(Track, bool) -> CaseId,
) -> Vec<Vec<String>> {
    let mut rows = Vec::new();
    for disturbed in [false, true] {
        let title = if disturbed {
            format!("**with the paper's disturbance (seed {seed})**")
        } else {
            "**no disturbance**".into()
        };
        rows.push([vec![title], vec![String::new(); tracks.len()]].concat());
        for c in Ctrl::ALL {
            let label = if c == Ctrl::Apst06 {
                format!("**★ {}** `{}`", c.label(), c.id())
            } else {
                format!("{} `{}`", c.label(), c.id())
            };
            let cells = tracks
                .iter()
                .map(|t| overview_cell(study, model, case(*t, disturbed), c));
            rows.push(std::iter::once(label).chain(cells).collect());
        }
    }
    rows
}

/// One cell of the overview: settled RMSE (mm, × the best NMPC's) · solves (tube) · time.
fn overview_cell(study: &Study, model: &str, case: CaseId, c: Ctrl) -> String {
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
        m.total_optimization_time * 1e3
    )
}

/// The plant, the error and time definitions, the models and every controller.
fn setup_section(md: &mut String, study: &Study, args: &PaperArgs) {
    heading(md, 2, "Setup");
    paragraph(
        md,
        &format!(
            "Written by `{}` (release build). Plant: the kinematic bicycle with the true \
             parameters (ℓ = 0.55 m, ℓr = 0.30 m, K = 0.05), which the controller does not \
             know; the robot starts at the origin unless noted, away from the reference \
             (paper §5.2). Errors are in the world frame (the paper's x_e = X − X_r, \
             y_e = Y − Y_r); \"settled\" ignores t < {} s (the initial transient). \
             Optimization time = building the condensed problem(s), solving the QPs (the direct \
             solution or Clarabel) and evaluating the plan, per solve, on this machine (wall \
             clock): the time the paper's Table 4 compares; the feedback gains along a \
             self-triggered plan (the feedback law's, computed after the optimization) are timed \
             apart, and Table 4 and the claims show the ratio with them too. The table of all \
             runs times the whole solve, the gains included.",
            args.to_command_line(),
            args.settle_time
        ),
    );
    paragraph(md, "Models:");
    for m in &study.models {
        let _ = writeln!(md, "- {} — `{}`", m.describe(), m.source);
    }
    md.push('\n');
    paragraph(md, "Controllers:");
    for c in Ctrl::ALL {
        let _ = writeln!(md, "- {}", describe_ctrl(c, args.eso_epsilon));
    }
    md.push('\n');
}

/// A controller of the setup's list: its id, label and configuration.
fn describe_ctrl(c: Ctrl, eso_epsilon: f64) -> String {
    if let Some(config) = c.config(eso_epsilon) {
        let config = describe_controller("", &config);
        return format!("`{}` {}: {}", c.id(), c.label(), config.trim());
    }
    let params = c.nmpc_params().expect("a controller is learned or an NMPC");
    format!(
        "`{}` {} (model `{PHYSICS}`, `kmpc run --controller nmpc --nmpc-params {}`): {}; \
         its reference is sampled for the bicycle it believes",
        c.id(),
        c.label(),
        params.name(),
        describe_nmpc("", &params.config())
    )
}

/// Model `model`'s Tables 4 and 5, the paper's claims and the normalization sweep.
fn model_section(md: &mut String, study: &Study, args: &PaperArgs, model: &str, ours: bool) {
    let whose = if ours { "ours" } else { "the paper's" };
    heading(md, 2, &format!("Model `{model}` ({whose})"));
    heading(md, 3, "Table 4: total optimization time");
    paragraph(
        md,
        "Solves and time against `mpc` (the same controller, periodic); tube triggers = \
         solves the early trigger called.",
    );
    for track in [Track::Circle, Track::DoubleLaneChange] {
        if study.has_case(track.case(false)) {
            paragraph(md, &format!("{}:", capitalized(track.label())));
            table(md, TABLE4_ALIGN, &TABLE4_HEAD, &table4(study, model, track));
        }
    }
    heading(
        md,
        3,
        &format!(
            "Table 5: maximum tracking errors after t = {} s (m)",
            args.settle_time
        ),
    );
    paragraph(
        md,
        "Each cell: max |x_e| / max |y_e|. The paper's MPC is `mpc-no-observer`, its \
         ESO-APST-MPC `eso-apst`; ours carries the observer in `apst-0.6`.",
    );
    let mut head: Vec<String> = vec!["trajectory".into()];
    head.extend(TABLE5_COLS.map(|c| format!("{} `{}`", c.legend(), c.id())));
    head.extend(["paper MPC".into(), "paper ESO-APST-MPC".into()]);
    for (disturbed, title) in [(true, "With the disturbance:"), (false, "Without it:")] {
        paragraph(md, title);
        table(md, "lrrrrll", &head, &table5(study, model, disturbed));
    }
    heading(md, 3, "The paper's claims");
    paragraph(
        md,
        "\"≥ 59.8 % fewer triggers\": APST-MPC against MPC (`mpc`, the same controller solving \
         every step). \"−46 % tracking error\": ESO-APST-MPC against MPC without an observer \
         under the disturbance — ours (`apst-0.6`, offset-free observer) and the paper's form \
         (`eso-apst`); \"yes\" = at least 46 % lower.",
    );
    let mut rows = trigger_claims(study, model);
    rows.extend(error_claims(study, model));
    table(md, "llll", &["claim", "cases", "measured", "holds"], &rows);
    sweep_section(md, study, model);
}

/// `s` with its first letter in capitals.
fn capitalized(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}

/// The paper's Table 4 (ms), by controller.
const PAPER_TABLE4: [(Ctrl, f64); 4] = [
    (Ctrl::Mpc, 31986.0),
    (Ctrl::Apst03, 2885.0),
    (Ctrl::Apst06, 1808.0),
    (Ctrl::Apst09, 1580.0),
];
/// The paper's Table 5 (max |x_e|, |y_e| of its MPC, then of its ESO-APST-MPC; m).
pub(super) const PAPER_TABLE5: [(Track, Option<[f64; 4]>); 4] = [
    (Track::Circle, Some([0.1354, 0.1991, 0.0333, 0.0724])),
    (
        Track::DoubleLaneChange,
        Some([0.1339, 0.1775, 0.0251, 0.0958]),
    ),
    (Track::Square, Some([0.1349, 0.1508, 0.0602, 0.0914])),
    (Track::FigureEight, None),
];
/// Our controllers in Table 5.
const TABLE5_COLS: [Ctrl; 4] = [Ctrl::MpcNoObserver, Ctrl::Apst06, Ctrl::EsoApst, Ctrl::Mpc];
/// The paper's tracking-error reduction of ESO-APST-MPC against MPC (abstract).
const PAPER_ERROR_REDUCTION: f64 = 0.4603;
/// The paper's least reduction of the triggers of APST-MPC against MPC (abstract).
const PAPER_FEWER_TRIGGERS: f64 = 0.598;

const TABLE4_ALIGN: &str = "lrrrrrrrrrrr";
const TABLE4_HEAD: [&str; 12] = [
    "controller",
    "solves",
    "tube triggers",
    "fewer solves than MPC",
    "total optimization time (ms)",
    "ratio to MPC",
    "feedback gains (ms)",
    "ratio to MPC with the gains",
    "mean horizon",
    "settled RMSE (m)",
    "paper (ms)",
    "paper ratio",
];

/// Table 4 on `track` (no disturbance): the paper's four controllers, then ours and the NMPCs.
fn table4(study: &Study, model: &str, track: Track) -> Vec<Vec<String>> {
    let case = track.case(false);
    let mpc = study.get(model, case, Ctrl::Mpc).map(|o| o.metrics);
    let others = [
        Ctrl::ApstRaw,
        Ctrl::EsoApst,
        Ctrl::MpcNoObserver,
        Ctrl::NmpcNominal,
        Ctrl::NmpcPlant,
    ];
    let rows = PAPER_TABLE4
        .iter()
        .map(|(c, ms)| (*c, Some(*ms)))
        .chain(others.map(|c| (c, None)));
    let mut out = Vec::new();
    for (c, paper_ms) in rows {
        let Some(o) = study.get(model, case, c) else {
            continue;
        };
        let m = &o.metrics;
        let (paper_ms, paper_ratio) = match paper_ms {
            Some(ms) => (format!("{ms:.0}"), format!("{:.3}", ms / PAPER_TABLE4[0].1)),
            None => ("–".into(), "–".into()),
        };
        let (fewer, time_ratio, with_gains) = match mpc {
            Some(b) => (
                format!("{:.1} %", 100.0 * fewer_solves(m.solves, b.solves)),
                format!(
                    "{:.3}",
                    m.total_optimization_time / b.total_optimization_time
                ),
                format!("{:.3}", m.total_solve_time / b.total_solve_time),
            ),
            None => ("–".into(), "–".into(), "–".into()),
        };
        out.push(vec![
            format!("{} `{}`", c.label(), c.id()),
            m.solves.to_string(),
            tube_cell(c, o),
            fewer,
            format!("{:.1}", m.total_optimization_time * 1e3),
            time_ratio,
            format!("{:.1}", m.total_feedback_gain_time * 1e3),
            with_gains,
            format!("{:.1}", v(m.mean_horizon)),
            format!("{:.4}", v(m.rmse_position_settled)),
            paper_ms,
            paper_ratio,
        ]);
    }
    out
}

/// The fraction of `baseline`'s solves that `solves` saves.
fn fewer_solves(solves: usize, baseline: usize) -> f64 {
    1.0 - solves as f64 / baseline as f64
}

/// Table 5 for the study's tracks, with or without the disturbance.
fn table5(study: &Study, model: &str, disturbed: bool) -> Vec<Vec<String>> {
    let pair = |a: f64, b: f64| format!("{a:.4} / {b:.4}");
    PAPER_TABLE5
        .iter()
        .filter(|(track, _)| study.plan.tracks.contains(track))
        .map(|(track, paper)| {
            let case = track.case(disturbed);
            let mut row = vec![track.label().to_string()];
            row.extend(TABLE5_COLS.iter().map(|c| {
                study.get(model, case, *c).map_or("–".into(), |o| {
                    pair(
                        v(o.metrics.max_abs_xe_settled),
                        v(o.metrics.max_abs_ye_settled),
                    )
                })
            }));
            match paper {
                Some(p) => row.extend([pair(p[0], p[1]), pair(p[2], p[3])]),
                None => row.extend(["–".into(), "–".into()]),
            }
            row
        })
        .collect()
}

/// The claim "≥ 59.8 % fewer triggers, time ≤ 1/10": each APST-MPC variant against `mpc`,
/// over the study's tracks, without and then with the disturbance.
fn trigger_claims(study: &Study, model: &str) -> Vec<Vec<String>> {
    let tracks = &study.plan.tracks;
    let labels = tracks
        .iter()
        .map(|t| t.label())
        .collect::<Vec<_>>()
        .join(" / ");
    let mut rows = Vec::new();
    for disturbed in [false, true] {
        for c in Ctrl::APST {
            let (mut fewer, mut times, mut tubes) = (Vec::new(), Vec::new(), Vec::new());
            let mut with_gains = Vec::new();
            for track in tracks {
                let case = track.case(disturbed);
                let (Some(mpc), Some(o)) =
                    (study.get(model, case, Ctrl::Mpc), study.get(model, case, c))
                else {
                    continue;
                };
                fewer.push(fewer_solves(o.metrics.solves, mpc.metrics.solves));
                let (m, b) = (&o.metrics, &mpc.metrics);
                times.push(m.total_optimization_time / b.total_optimization_time);
                with_gains.push(m.total_solve_time / b.total_solve_time);
                tubes.push(o.tube_triggers.to_string());
            }
            if fewer.is_empty() {
                continue;
            }
            let joined = |v: &[f64], f: &dyn Fn(f64) -> String| {
                v.iter().map(|x| f(*x)).collect::<Vec<_>>().join(" / ")
            };
            let n = fewer.len();
            let fewer_held = fewer.iter().filter(|f| **f >= PAPER_FEWER_TRIGGERS).count();
            let time_held = times.iter().filter(|t| **t <= 0.1).count();
            rows.push(vec![
                format!(
                    "`{}` vs `mpc`: ≥ 59.8 % fewer solves, optimization time ≤ 1/10",
                    c.id()
                ),
                format!("{labels}, {}", disturbance_words(disturbed)),
                format!(
                    "{} % fewer (tube triggers {}); optimization time × {} (with the feedback \
                     gains × {})",
                    joined(&fewer, &|f| format!("{:.1}", 100.0 * f)),
                    tubes.join(" / "),
                    joined(&times, &|t| format!("{t:.3}")),
                    joined(&with_gains, &|t| format!("{t:.3}")),
                ),
                format!("{fewer_held} of {n} / {time_held} of {n}"),
            ]);
        }
    }
    rows
}

fn disturbance_words(disturbed: bool) -> &'static str {
    if disturbed {
        "disturbance"
    } else {
        "no disturbance"
    }
}

/// The claim "−46 % tracking error under the disturbance": ours and the paper's ESO-APST-MPC
/// against MPC without an observer, per track, and their mean over the paper's three.
fn error_claims(study: &Study, model: &str) -> Vec<Vec<String>> {
    let mut rows = Vec::new();
    for c in [Ctrl::Apst06, Ctrl::EsoApst] {
        let claim = format!(
            "`{}` vs `mpc-no-observer`: tracking error under the disturbance −46 %",
            c.id()
        );
        let mut changes = Vec::new();
        for track in &study.plan.tracks {
            let case = track.case(true);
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
            if Track::PAPER.contains(track) {
                changes.push(a / b - 1.0);
            }
            rows.push(vec![
                claim.clone(),
                case.to_string(),
                format!(
                    "RMSE {a:.4} vs {b:.4} m ({}); max {am:.4} vs {bm:.4} m ({})",
                    pct(a, b),
                    pct(am, bm)
                ),
                holds_46(a / b - 1.0).into(),
            ]);
        }
        if changes.len() == Track::PAPER.len() {
            let mean = changes.iter().sum::<f64>() / changes.len() as f64;
            rows.push(vec![
                claim,
                "mean over the paper's three".into(),
                format!("RMSE {:+.1} %", 100.0 * mean),
                holds_46(mean).into(),
            ]);
        }
    }
    rows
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

/// The self-trigger's normalization: APST-MPC at each `G_ref` and ε of the sweep.
fn sweep_section(md: &mut String, study: &Study, model: &str) {
    heading(md, 3, "The self-trigger's normalization");
    let d = ControllerConfig::apst(0.6);
    paragraph(
        md,
        &format!(
            "APST-MPC (our safeguards: interval {}–{}, tube {} m, N ≥ {}, {:?} horizon) with \
             the rule `I ≤ ε Σ G_i / G_ref` at several `G_ref`: the default is {:.1e} = \
             0.6 · (20 µm)², the stage cost of a 20 µm error under the paper's τ1 = 0.6; \
             {:.1e}, {:.1e} and {:.1e} are those of a 0.1 mm, a 0.5 mm and a 2 cm error; \
             `G_ref = 1` is the paper's raw rule.",
            d.trigger.min_interval,
            d.trigger.max_interval,
            d.trigger.tube,
            d.adaptive_horizon.min,
            d.adaptive_horizon.rule,
            STAGE_COST_20_MICRONS,
            STAGE_COST_TENTH_MM,
            STAGE_COST_HALF_MM,
            STAGE_COST_2CM,
        ),
    );
    let mut head = vec!["case".to_string(), "G_ref".into()];
    let epsilons = &study.plan.sweep_epsilon;
    head.extend(
        epsilons
            .iter()
            .map(|e| format!("ε = {e}: solves / settled RMSE (m)")),
    );
    let align = format!("lr{}", "r".repeat(epsilons.len()));
    table(md, &align, &head, &sweep_table(study, model));
}

/// The sweep's rows: each path × `G_ref`, a cell per ε.
fn sweep_table(study: &Study, model: &str) -> Vec<Vec<String>> {
    let find = |case: CaseId, g: f64, e: f64| -> Option<&SweepOutcome> {
        study
            .sweep
            .iter()
            .find(|o| o.model == model && o.case == case && o.g_ref == g && o.epsilon == e)
    };
    let default_g_ref = apst_mpc::TriggerConfig::default().g_ref;
    let mut rows = Vec::new();
    for path in &study.plan.sweep_paths {
        let case = path.case(false);
        for &g in &study.plan.sweep_g_ref {
            let mark = if g == default_g_ref { " (default)" } else { "" };
            let mut row = vec![case.to_string(), format!("{g:.1e}{mark}")];
            row.extend(study.plan.sweep_epsilon.iter().map(|&e| {
                find(case, g, e).map_or("–".into(), |o| {
                    format!(
                        "{} / {:.4}",
                        o.metrics.solves,
                        v(o.metrics.rmse_position_settled)
                    )
                })
            }));
            rows.push(row);
        }
    }
    rows
}

/// The cases that separate the models: settled RMSE and max error of each model.
fn separating_section(md: &mut String, study: &Study) {
    heading(md, 2, "Cases that separate the models");
    let names = study.model_names();
    let mut head = vec!["case".to_string(), "controller".into()];
    head.extend(
        names
            .iter()
            .map(|n| format!("{n}: settled RMSE / max error (m)")),
    );
    let mut rows = Vec::new();
    for case in CaseId::SEPARATING
        .into_iter()
        .chain([Track::Circle.case(true)])
    {
        for c in Ctrl::SEPARATING {
            let mut row = vec![case.to_string(), format!("`{}`", c.id())];
            row.extend(names.iter().map(|n| {
                study.get(n, case, c).map_or("–".into(), |o| {
                    format!(
                        "{:.4} / {:.4}",
                        v(o.metrics.rmse_position_settled),
                        v(o.metrics.max_position_error_settled)
                    )
                })
            }));
            rows.push(row);
        }
    }
    let align = format!("ll{}", "r".repeat(names.len()));
    table(md, &align, &head, &rows);
}

/// The physics NMPC baselines beside the learned APST-MPC and MPC, on every case.
fn nmpc_section(md: &mut String, study: &Study, args: &PaperArgs) {
    heading(md, 2, "The physics NMPC baselines");
    paragraph(
        md,
        &format!(
            "Settled position RMSE (m, t ≥ {} s) of the learned APST-MPC (the product default) \
             and periodic MPC with each model beside the physics NMPC (SQP on the kinematic \
             bicycle, the same Ts, horizon, box and weights) on the nominal bicycle and on the \
             robot's true parameters (an oracle: the tracking limit of \
             docs/design.md#yardsticks). Solves are the steps whose plan was used, QPs the \
             Clarabel solves of the SQP iterations; optimization time = rollout, \
             sensitivities, condensing and the QPs.",
            args.settle_time
        ),
    );
    let names = study.model_names();
    let mut head = vec!["case".to_string()];
    for m in &names {
        head.extend(NMPC_LEARNED.map(|c| format!("{}, model `{m}`", c.legend())));
    }
    head.extend(
        [
            "NMPC nominal",
            "NMPC true parameters",
            "NMPC nominal: solves / QPs / total ms / p50 ms",
            "NMPC true: solves / QPs / total ms / p50 ms",
        ]
        .map(String::from),
    );
    let align = format!("l{}", "r".repeat(head.len() - 1));
    table(md, &align, &head, &nmpc_table(study, &names));
}

/// The learned controllers of the NMPC table.
const NMPC_LEARNED: [Ctrl; 2] = [Ctrl::Apst06, Ctrl::Mpc];

/// The NMPC table's rows: each case, the learned controllers of each model beside the two
/// physics NMPCs and what those cost.
fn nmpc_table(study: &Study, models: &[String]) -> Vec<Vec<String>> {
    let rmse = |model: &str, case: CaseId, c: Ctrl| {
        study.get(model, case, c).map_or("–".into(), |o| {
            format!("{:.4}", v(o.metrics.rmse_position_settled))
        })
    };
    let cost = |case: CaseId, c: Ctrl| {
        study.get(PHYSICS, case, c).map_or("–".into(), |o| {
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
    };
    study
        .cases
        .iter()
        .map(|case| {
            let case = case.id;
            let mut row = vec![case.label()];
            for m in models {
                row.extend(NMPC_LEARNED.map(|c| rmse(m, case, c)));
            }
            row.extend([
                rmse(PHYSICS, case, Ctrl::NmpcNominal),
                rmse(PHYSICS, case, Ctrl::NmpcPlant),
                cost(case, Ctrl::NmpcNominal),
                cost(case, Ctrl::NmpcPlant),
            ]);
            row
        })
        .collect()
}

const ALL_RUNS_ALIGN: &str = "lllrrrrrrrrrrrrr";
const ALL_RUNS_HEAD: [&str; 16] = [
    "model",
    "case",
    "controller",
    "solves",
    "tube",
    "fallbacks",
    "total ms",
    "p50 ms",
    "p99 ms",
    "mean N",
    "max \\|x_e\\|",
    "max \\|y_e\\|",
    "settled max \\|x_e\\|",
    "settled max \\|y_e\\|",
    "RMSE",
    "settled RMSE",
];

/// Every run, in the study's order, with its metrics.
fn all_runs(study: &Study) -> Vec<Vec<String>> {
    let m4 = |x: f64| format!("{x:.4}");
    study
        .outcomes
        .iter()
        .map(|o| {
            let m = &o.metrics;
            vec![
                o.model.clone(),
                o.case_label.clone(),
                o.controller.id().into(),
                m.solves.to_string(),
                tube_cell(o.controller, o),
                m.fallbacks.to_string(),
                format!("{:.1}", m.total_solve_time * 1e3),
                format!("{:.3}", v(m.p50_solve_time) * 1e3),
                format!("{:.3}", v(m.p99_solve_time) * 1e3),
                format!("{:.1}", v(m.mean_horizon)),
                m4(v(m.max_abs_xe)),
                m4(v(m.max_abs_ye)),
                m4(v(m.max_abs_xe_settled)),
                m4(v(m.max_abs_ye_settled)),
                m4(v(m.rmse_position)),
                m4(v(m.rmse_position_settled)),
            ]
        })
        .collect()
}

/// The tube triggers of a self-triggered run, "–" for the others.
fn tube_cell(c: Ctrl, o: &Outcome) -> String {
    if c.is_self_triggered() {
        o.tube_triggers.to_string()
    } else {
        "–".into()
    }
}

fn pct(a: f64, b: f64) -> String {
    if b == 0.0 {
        "–".into()
    } else {
        format!("{:+.1} %", 100.0 * (a - b) / b)
    }
}

/// A length in millimetres to three significant digits.
pub(super) fn mm(x: f64) -> String {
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
pub(super) fn ratio(r: f64) -> String {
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

/// results.json: the command, the settings, the models, every controller's configuration,
/// every run and the normalization sweep.
fn results_json(study: &Study, args: &PaperArgs) -> serde_json::Value {
    use serde_json::json;
    let models: Vec<_> = study
        .models
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let role = if i == 0 { "ours" } else { "paper" };
            json!({"name": m.name, "role": role, "source": m.source, "description": m.describe()})
        })
        .collect();
    let controllers: Vec<_> = Ctrl::LEARNED
        .iter()
        .map(|c| json!({"id": c, "label": c.label(), "config": c.config(args.eso_epsilon)}))
        .collect();
    let nmpcs: Vec<_> = Ctrl::NMPC
        .iter()
        .map(|c| {
            json!({
                "id": c,
                "label": c.label(),
                "model": PHYSICS,
                "nmpc_params": c.nmpc_params().expect("an NMPC"),
                "config": c.nmpc_config(),
            })
        })
        .collect();
    json!({
        "command": args.to_command_line(),
        "seed": args.seed,
        "duration_s": args.duration,
        "settle_time_s": args.settle_time,
        "models": models,
        "product_default": Ctrl::Apst06,
        "controllers": controllers,
        "nmpc_controllers": nmpcs,
        "runs": study.outcomes,
        "normalization_sweep": study.sweep,
        "realistic_robot_sweeps": {
            "noise_seeds": study.plan.robot.seeds,
            "runs": study.robot,
        },
    })
}

/// A metric of the study as a number. The study refuses a settle time at or past its duration
/// and each of its runs solves, so every metric is measured; one that were not would show as
/// `NaN`, never as a made-up 0.
fn v(x: Option<f64>) -> f64 {
    x.unwrap_or(f64::NAN)
}
