//! The figures of `kmpc experiment paper`, like the paper's Figs. 7, 8, 11 and 13–16, and the
//! two models' tracks side by side: PNGs in the output directory, from a finished [`Study`].
use super::robot_report::{DELAY_FIGURE, NOISE_FIGURE, seeds_words};
use super::robot_sweep::{CTRLS, RobotCase, RobotPoint, SeedStats, over_seeds};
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
    figs.extend(robot_figures(study, args)?);
    Ok(figs)
}

/// The realistic robot's sweeps on the circle: the settled RMSE against the command delay and
/// against the pose noise, where the plan runs them.
fn robot_figures(study: &Study, args: &PaperArgs) -> Result<Vec<String>> {
    let plan = &study.plan.robot;
    let seeds = seeds_words(args, plan.seeds);
    let sweeps = [
        (
            DELAY_FIGURE,
            plan.delay_points(),
            format!("circle, realistic robot: settled RMSE against the command delay; {seeds}"),
            "command delay d (steps of 50 ms)",
        ),
        (
            NOISE_FIGURE,
            plan.noise_points(),
            format!("circle, realistic robot: settled RMSE against the pose noise; {seeds}"),
            "position noise σ_p (cm); σ_θ = σ_p · 1 rad/m",
        ),
    ];
    let mut written = Vec::new();
    for (name, points, title, x_label) in sweeps {
        if points.is_empty() {
            continue;
        }
        let x = |p: &RobotPoint| {
            if name == DELAY_FIGURE {
                p.delay as f64
            } else {
                100.0 * p.position_std
            }
        };
        let mut panel = sweep_panel(study, &points, x);
        panel.title = format!("settled RMSE of the true pose, t ≥ {} s", args.settle_time);
        panel.x_label = x_label.into();
        panel.integer_x = name == DELAY_FIGURE;
        let cell = (1000, 520);
        plot::save(&args.out.join(name), &title, &[panel], (1, 1), cell)?;
        written.push(name.to_string());
    }
    Ok(written)
}

/// The settled RMSE (mm) of each sweep controller at `points` (`x`: a point's abscissa):
/// the mean over the seeds as a line, and each seed as a dot where there are several; a
/// logarithmic axis where the values span more than a decade.
pub(super) fn sweep_panel(
    study: &Study,
    points: &[RobotPoint],
    x: impl Fn(&RobotPoint) -> f64,
) -> Panel {
    let mut series = Vec::new();
    for (i, c) in CTRLS.iter().enumerate() {
        let stats: Vec<(f64, SeedStats)> = points
            .iter()
            .filter_map(|p| {
                let case = RobotCase {
                    track: Track::Circle,
                    disturbed: false,
                    point: *p,
                };
                let s = over_seeds(&study.robot, &case, *c, |m| m.rmse_position_settled)?;
                Some((x(p), s))
            })
            .collect();
        let mean = stats.iter().map(|(x, s)| (*x, 1e3 * s.mean)).collect();
        series.push(Series::new(c.legend(), mean, Style::Marked, i + 1));
        if study.plan.robot.seeds > 1 {
            let dots = stats
                .iter()
                .flat_map(|(x, s)| s.values.iter().map(move |v| (*x, 1e3 * v)))
                .collect();
            series.push(Series::new("", dots, Style::Points, i + 1));
        }
    }
    let values: Vec<f64> = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .filter(|v| *v > 0.0 && v.is_finite())
        .collect();
    let (lo, hi) = values.iter().fold((f64::INFINITY, 0.0_f64), |(lo, hi), v| {
        (lo.min(*v), hi.max(*v))
    });
    let log_y = hi > 10.0 * lo;
    Panel {
        y_label: if log_y {
            "settled RMSE (mm, log scale)".into()
        } else {
            "settled RMSE (mm)".into()
        },
        series,
        log_y,
        // the errors grow with the delay and the noise: the lower right is free
        legend_lower: true,
        y_range: (!log_y).then_some((0.0, 1.1 * hi.max(1e-3))),
        ..Panel::default()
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
