//! The figures of `kmpc experiment paper`, like the paper's Figs. 7, 8, 11 and 13–16, and the
//! two models' tracks side by side: PNGs in the output directory, from a finished [`Study`].
use super::{CaseId, Ctrl, PHYSICS, PaperArgs, Study, Track, slow_circle};
use crate::panels::{error_log_panel, error_panel, solve_time_panel, track_panel, trigger_strips};
use crate::plot::{self, Panel, Row, Series, Style};
use anyhow::Result;
use apst_mpc::closed_loop::horizon_extended_reference;
use apst_mpc::{ClosedLoopRun, ControllerConfig};
use std::path::Path;

/// Writes every figure of `study` into `args.out`; their file names.
pub(super) fn write_figures(study: &Study, args: &PaperArgs) -> Result<Vec<String>> {
    let names = study.model_names();
    let mut figs = Vec::new();
    for m in &names {
        figs.extend(figures(study, m, &args.out, args)?);
    }
    if study.plan.separating {
        figs.push(model_figure(study, &names, &args.out, args)?);
    }
    Ok(figs)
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

/// The width of the experiment's figures (pixels).
const WIDTH: u32 = 1500;

/// A track beside (or, when the path is much wider than high, above) its position errors,
/// linear and logarithmic: Figs. 7, 8, 14 and 15.
fn track_figure(path: &Path, title: &str, track: Panel, errors: [Panel; 2]) -> Result<()> {
    let [linear, log] = errors;
    let wide = plot::equal_aspect_height(&track, WIDTH, (1, 10_000)) < WIDTH / 2;
    if wide {
        let height = plot::equal_aspect_height(&track, WIDTH, (260, 600));
        let track = [track];
        let errors = [linear, log];
        let rows = [
            Row {
                panels: &track,
                height,
            },
            Row {
                panels: &errors,
                height: 420,
            },
        ];
        plot::save_rows(path, title, WIDTH, &rows)
    } else {
        let panels = [track, linear, log];
        let rows = [Row {
            panels: &panels,
            height: 480,
        }];
        plot::save_rows(path, title, WIDTH, &rows)
    }
}

/// Figs. 7, 8, 11, 13, 14, 15 and 16 of `model`'s runs, where the study holds them.
fn figures(study: &Study, model: &str, dir: &Path, args: &PaperArgs) -> Result<Vec<String>> {
    let mut written = Vec::new();
    let mpc_cfg = ControllerConfig::mpc();
    let steps = (args.duration / mpc_cfg.ts).round() as usize;
    let file = |name: &str| format!("{model}-{name}.png");
    // Figs. 7, 8 (no disturbance: MPC vs APST-MPC, with the physics NMPC), 14 and 15 (with
    // it: the paper's baseline vs ours and the paper's ESO-APST-MPC, with the physics NMPC)
    let undisturbed = [
        Ctrl::MpcNoObserver,
        Ctrl::Mpc,
        Ctrl::Apst06,
        Ctrl::NmpcNominal,
        Ctrl::NmpcPlant,
    ];
    let disturbed = [
        Ctrl::MpcNoObserver,
        Ctrl::Apst06,
        Ctrl::EsoApst,
        Ctrl::NmpcNominal,
        Ctrl::NmpcPlant,
    ];
    for (track, with, fig, ctrls) in [
        (Track::Circle, false, "fig07-circle", &undisturbed),
        (
            Track::DoubleLaneChange,
            false,
            "fig08-lane-change",
            &undisturbed,
        ),
        (Track::Circle, true, "fig14-circle-disturbed", &disturbed),
        (
            Track::DoubleLaneChange,
            true,
            "fig15-lane-change-disturbed",
            &disturbed,
        ),
    ] {
        let runs = runs_of(study, model, track.case(with), ctrls);
        if runs.is_empty() {
            continue;
        }
        let reference = horizon_extended_reference(&track.reference()?, &mpc_cfg, args.duration)?;
        let title = if with {
            format!("{} with the disturbance (model {model})", track.label())
        } else {
            format!(
                "{}: MPC vs APST-MPC and the physics NMPC (model {model})",
                track.label()
            )
        };
        track_figure(
            &dir.join(file(fig)),
            &title,
            track_panel("track", &reference, steps, &runs),
            [
                error_panel("position error", &runs),
                error_log_panel("position error, log scale", &runs),
            ],
        )?;
        written.push(file(fig));
    }
    written.extend(solve_figures(study, model, dir)?);
    // Fig. 16: true vs estimated disturbance (the paper's form estimates it in the world frame)
    if let Some(o) = study.get(model, Track::Circle.case(true), Ctrl::EsoApst) {
        plot::save(
            &dir.join(file("fig16-disturbance")),
            &format!("circle: true disturbance vs ESO estimate, ESO-APST-MPC (model {model})"),
            &disturbance_panels(&o.run, mpc_cfg.ts),
            (3, 1),
            (1000, 260),
        )?;
        written.push(file("fig16-disturbance"));
    }
    Ok(written)
}

/// Figs. 11 and 13 on the circle: the solves at their horizon, one strip per controller;
/// the optimization time per solve.
fn solve_figures(study: &Study, model: &str, dir: &Path) -> Result<Vec<String>> {
    let runs = runs_of(
        study,
        model,
        Track::Circle.case(false),
        &[Ctrl::Mpc, Ctrl::Apst03, Ctrl::Apst06, Ctrl::Apst09],
    );
    if runs.is_empty() {
        return Ok(Vec::new());
    }
    let strips = trigger_strips(&runs);
    let rows: Vec<Row<'_>> = strips
        .chunks(1)
        .map(|panels| Row {
            panels,
            height: 170,
        })
        .collect();
    let (triggers, times) = (
        format!("{model}-fig11-triggers.png"),
        format!("{model}-fig13-solve-times.png"),
    );
    let title = format!("circle: each controller's solves at their horizon (model {model})");
    plot::save_rows(&dir.join(&triggers), &title, 1000, &rows)?;
    plot::save(
        &dir.join(&times),
        &format!("circle: optimization time per solve (model {model})"),
        &[solve_time_panel("optimization time", &runs)],
        (1, 1),
        (1000, 420),
    )?;
    Ok(vec![triggers, times])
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
