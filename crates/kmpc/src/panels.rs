//! The figure panels of a closed-loop run, shared by `kmpc run --plot`, `kmpc experiment`
//! and `kmpc replay --plot`: the track, the tracking errors (linear and logarithmic), the
//! trigger schedule, the solve times and the commands; and the figure of one run.
use crate::plot::{Panel, Row, Series, Style};
use apst_mpc::ClosedLoopRun;
use sim::ReferenceTrajectory;

/// The track panel: reference and runs.
pub fn track_panel(
    title: &str,
    reference: &ReferenceTrajectory,
    steps: usize,
    runs: &[(&str, &ClosedLoopRun)],
) -> Panel {
    let mut series = vec![Series::new(
        "reference",
        reference
            .points
            .iter()
            .take(steps)
            .map(|p| (p.state[0], p.state[1]))
            .collect(),
        Style::Thin,
        0,
    )];
    for (i, (name, run)) in runs.iter().enumerate() {
        series.push(Series::new(
            *name,
            run.records
                .iter()
                .map(|r| (r.state[0], r.state[1]))
                .collect(),
            Style::Line,
            i + 1,
        ));
    }
    Panel {
        title: title.into(),
        x_label: "X (m)".into(),
        y_label: "Y (m)".into(),
        series,
        equal_aspect: true,
        ..Panel::default()
    }
}

/// Position error `sqrt(x_e² + y_e²)` of each record (m).
fn position_error(run: &ClosedLoopRun) -> Vec<(f64, f64)> {
    run.records
        .iter()
        .map(|r| (r.t, (r.error[0].powi(2) + r.error[1].powi(2)).sqrt()))
        .collect()
}

/// Position error `sqrt(x_e² + y_e²)` over time (m, a linear axis: the approach).
pub fn error_panel(title: &str, runs: &[(&str, &ClosedLoopRun)]) -> Panel {
    Panel {
        title: title.into(),
        x_label: "t (s)".into(),
        y_label: "position error (m)".into(),
        series: runs
            .iter()
            .enumerate()
            .map(|(i, (name, run))| Series::new(*name, position_error(run), Style::Line, i + 1))
            .collect(),
        ..Panel::default()
    }
}

/// Position error over time in millimetres on a logarithmic axis: the approach (a metre)
/// and the settled error (micrometres to millimetres) on one axis.
pub fn error_log_panel(title: &str, runs: &[(&str, &ClosedLoopRun)]) -> Panel {
    Panel {
        title: title.into(),
        x_label: "t (s)".into(),
        y_label: "position error (mm, log scale)".into(),
        series: runs
            .iter()
            .enumerate()
            .map(|(i, (name, run))| {
                let mm = position_error(run)
                    .into_iter()
                    .map(|(t, e)| (t, e * 1e3))
                    .collect();
                Series::new(*name, mm, Style::Line, i + 1)
            })
            .collect(),
        log_y: true,
        ..Panel::default()
    }
}

/// The solves of one run (dots at the horizon they solved with) over time (Fig. 11): a strip
/// with whole-number ticks, drawn in `color`, over `t_range` (s) when given.
pub fn trigger_strip(
    title: &str,
    run: &ClosedLoopRun,
    color: usize,
    t_range: Option<(f64, f64)>,
) -> Panel {
    Panel {
        title: title.into(),
        x_label: "t (s)".into(),
        y_label: "horizon N".into(),
        series: vec![Series::new(
            "",
            run.records
                .iter()
                .filter(|r| r.report.solved)
                .map(|r| (r.t, r.report.horizon as f64))
                .collect(),
            Style::Points,
            color,
        )],
        x_range: t_range,
        integer_y: true,
        ..Panel::default()
    }
}

/// One [`trigger_strip`] per run, on one time axis, titled with its solves.
pub fn trigger_strips(runs: &[(&str, &ClosedLoopRun)]) -> Vec<Panel> {
    let end = runs
        .iter()
        .filter_map(|(_, r)| r.records.last().map(|l| l.t))
        .fold(0.0, f64::max);
    let t_range = Some((-0.01 * end, 1.01 * end));
    runs.iter()
        .enumerate()
        .map(|(i, (name, run))| {
            let title = format!("{name}: {} solves", run.metrics.solves);
            trigger_strip(&title, run, i + 1, t_range)
        })
        .collect()
}

/// Trigger times (dots at the solved horizon) of one run over time: [`trigger_strip`] with
/// the run's solves in its legend, over the whole run.
pub fn trigger_panel(title: &str, runs: &[(&str, &ClosedLoopRun)]) -> Panel {
    let end = runs
        .iter()
        .filter_map(|(_, r)| r.records.last().map(|l| l.t))
        .fold(0.0, f64::max);
    let mut panel = Panel {
        title: title.into(),
        x_label: "t (s)".into(),
        y_label: "horizon N".into(),
        integer_y: true,
        x_range: Some((-0.05 * end, 1.05 * end)),
        ..Panel::default()
    };
    for (i, (name, run)) in runs.iter().enumerate() {
        let mut strip = trigger_strip("", run, i + 1, None);
        strip.series[0].name = format!("{name} ({} solves)", run.metrics.solves);
        panel.series.append(&mut strip.series);
    }
    panel
}

/// The commands `v` and `δ` of a run over time, beside the reference's feed-forward.
pub fn command_panels(
    run: &ClosedLoopRun,
    reference: &ReferenceTrajectory,
    steps: usize,
) -> [Panel; 2] {
    let end = run.records.last().map_or(0.0, |r| r.t);
    let panel = |i: usize, title: &str, y_label: &str| Panel {
        title: title.into(),
        x_label: "t (s)".into(),
        y_label: y_label.into(),
        series: vec![
            Series::new(
                "reference feed-forward",
                reference
                    .points
                    .iter()
                    .take(steps)
                    .filter(|p| p.t <= end)
                    .map(|p| (p.t, p.input[i]))
                    .collect(),
                Style::Thin,
                0,
            ),
            Series::new(
                "command",
                run.records.iter().map(|r| (r.t, r.report.u[i])).collect(),
                Style::Line,
                1,
            ),
        ],
        ..Panel::default()
    };
    [
        panel(0, "speed command v", "v (m/s)"),
        panel(1, "steering command δ", "δ (rad)"),
    ]
}

/// The figure of one run (`kmpc replay --plot`): the track; the position error, linear and
/// logarithmic; the commands v and δ; the solve times; and the solves at their horizon.
pub fn save_run_figure(
    path: &std::path::Path,
    title: &str,
    reference: &ReferenceTrajectory,
    steps: usize,
    name: &str,
    run: &ClosedLoopRun,
) -> anyhow::Result<()> {
    const WIDTH: u32 = 1240;
    let runs = [(name, run)];
    let track = [track_panel("track", reference, steps, &runs)];
    let errors = [
        error_panel("position error", &runs),
        error_log_panel("position error, log scale", &runs),
    ];
    let commands = command_panels(run, reference, steps);
    let solves = [
        trigger_panel("solves (dots) at their horizon", &runs),
        solve_time_panel("optimization time per solve", &runs),
    ];
    let track_height = crate::plot::equal_aspect_height(&track[0], WIDTH, (300, 620));
    let rows = [
        Row {
            panels: &track,
            height: track_height,
        },
        Row {
            panels: &errors,
            height: 380,
        },
        Row {
            panels: &commands,
            height: 320,
        },
        Row {
            panels: &solves,
            height: 320,
        },
    ];
    crate::plot::save_rows(path, title, WIDTH, &rows)
}

/// Optimization time per solve over time (Fig. 13): the solve without the feedback gains.
pub fn solve_time_panel(title: &str, runs: &[(&str, &ClosedLoopRun)]) -> Panel {
    Panel {
        title: title.into(),
        x_label: "t (s)".into(),
        y_label: "optimization time (ms)".into(),
        series: runs
            .iter()
            .enumerate()
            .map(|(i, (name, run))| {
                Series::new(
                    format!(
                        "{name} (total {:.0} ms)",
                        run.metrics.total_optimization_time * 1e3
                    ),
                    run.records
                        .iter()
                        .filter(|r| r.report.trigger != apst_mpc::TriggerReason::None)
                        .map(|r| (r.t, r.report.optimization_time() * 1e3))
                        .collect(),
                    Style::Points,
                    i + 1,
                )
            })
            .collect(),
        ..Panel::default()
    }
}
