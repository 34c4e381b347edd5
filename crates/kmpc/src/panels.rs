//! The figure panels of a closed-loop run, shared by `kmpc run --plot`, `kmpc experiment`
//! and `kmpc replay --plot`: the track, the tracking errors, the trigger schedule and the
//! solve times.
use crate::plot::{Panel, Series, Style};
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
        y_range: None,
    }
}

/// Position error `sqrt(x_e² + y_e²)` over time.
pub fn error_panel(title: &str, runs: &[(&str, &ClosedLoopRun)]) -> Panel {
    Panel {
        title: title.into(),
        x_label: "t (s)".into(),
        y_label: "position error (m)".into(),
        series: runs
            .iter()
            .enumerate()
            .map(|(i, (name, run))| {
                Series::new(
                    *name,
                    run.records
                        .iter()
                        .map(|r| (r.t, (r.error[0].powi(2) + r.error[1].powi(2)).sqrt()))
                        .collect(),
                    Style::Line,
                    i + 1,
                )
            })
            .collect(),
        ..Panel::default()
    }
}

/// Trigger times (dots at the solved horizon) over time (Fig. 11).
pub fn trigger_panel(title: &str, runs: &[(&str, &ClosedLoopRun)]) -> Panel {
    Panel {
        title: title.into(),
        x_label: "t (s)".into(),
        y_label: "horizon at the trigger".into(),
        series: runs
            .iter()
            .enumerate()
            .map(|(i, (name, run))| {
                // offset by run so that coinciding dots stay visible
                let dy = 0.25 * i as f64;
                Series::new(
                    format!("{name} ({} solves)", run.metrics.solves),
                    run.records
                        .iter()
                        .filter(|r| r.report.solved)
                        .map(|r| (r.t, r.report.horizon as f64 + dy))
                        .collect(),
                    Style::Points,
                    i + 1,
                )
            })
            .collect(),
        ..Panel::default()
    }
}

/// Optimization time per solve over time (Fig. 13).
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
                        run.metrics.total_solve_time * 1e3
                    ),
                    run.records
                        .iter()
                        .filter(|r| r.report.trigger != apst_mpc::TriggerReason::None)
                        .map(|r| (r.t, r.report.solve_time * 1e3))
                        .collect(),
                    Style::Points,
                    i + 1,
                )
            })
            .collect(),
        ..Panel::default()
    }
}
