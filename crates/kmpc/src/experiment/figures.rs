//! The figures of `kmpc experiment paper`, like the paper's Figs. 7, 8, 11 and 13–16, and the
//! two models' tracks side by side: PNGs in the output directory, from a finished [`Study`].
use super::{CaseId, Ctrl, PHYSICS, PaperArgs, Study, Track, slow_circle};
use crate::panels::{error_panel, solve_time_panel, track_panel, trigger_panel};
use crate::plot::{self, Panel, Series, Style};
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
