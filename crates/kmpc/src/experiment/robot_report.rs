//! The realistic robot's sweeps in report.md (under "On a realistic robot"): Table 5 under the
//! paper's disturbance beside the paper's real robot, and the settled error against the
//! command delay and against the pose noise, each figure with a table of its numbers.
use super::report::{PAPER_TABLE5, heading, mm, paragraph, ratio, table};
use super::robot_sweep::{CTRLS, RobotCase, RobotPoint, SeedStats, over_seeds};
use super::{Ctrl, PaperArgs, Study, Track};
use apst_mpc::Metrics;

/// The delay sweep's figure.
pub(super) const DELAY_FIGURE: &str = "realistic-delay.png";
/// The noise sweep's figure.
pub(super) const NOISE_FIGURE: &str = "realistic-noise.png";

/// What the seeds are, in words: "the mean over 5 noise seeds (7–11)" or "one noise seed (7)".
pub(super) fn seeds_words(args: &PaperArgs, seeds: usize) -> String {
    if seeds == 1 {
        format!("one noise seed ({})", args.seed)
    } else {
        format!(
            "the mean over {seeds} noise seeds ({}–{})",
            args.seed,
            args.seed + seeds as u64 - 1
        )
    }
}

/// The sections of the sweeps, each where the plan runs it (`figs`: the figures written).
pub(super) fn robot_sections(md: &mut String, study: &Study, args: &PaperArgs, figs: &[String]) {
    if !study.plan.robot.disturbed.is_empty() {
        table5_section(md, study, args);
    }
    let p = RobotPoint::preset();
    let quick = if args.quick {
        " Quick mode (`--quick`): one noise seed and fewer points than the full report."
    } else {
        ""
    };
    let dots = if study.plan.robot.seeds > 1 {
        " (the lines; the dots are the single seeds, the table gives their range)"
    } else {
        ""
    };
    let common = format!(
        "The circle from the origin, {} s, on the realistic robot; settled RMSE of the true \
         pose (t ≥ {} s), {}{dots}. Each controller is told the robot's delay, lags and rate \
         limits, and our observer the noise level, as `kmpc run --robot realistic` does.{quick}",
        args.duration,
        args.settle_time,
        seeds_words(args, study.plan.robot.seeds)
    );
    let points = study.plan.robot.delay_points();
    if !points.is_empty() {
        heading(md, 3, "Settled RMSE against the command delay");
        figure(
            md,
            figs,
            DELAY_FIGURE,
            "settled RMSE against the command delay",
        );
        paragraph(
            md,
            &format!(
                "{common} The delay d varies (steps of 50 ms); the rest is the preset \
                 (σ_p = {} cm, σ_θ = {} rad, the heading wrapped, τ = (0.2, 0.1) s, rates \
                 (2 m/s², 2 rad/s)).",
                100.0 * p.position_std,
                p.heading_std()
            ),
        );
        sweep_table(md, study, "command delay d (steps)", &points, |p| {
            p.delay.to_string()
        });
    }
    let points = study.plan.robot.noise_points();
    if !points.is_empty() {
        heading(md, 3, "Settled RMSE against the pose noise");
        figure(
            md,
            figs,
            NOISE_FIGURE,
            "settled RMSE against the pose noise",
        );
        paragraph(
            md,
            &format!(
                "{common} The position noise σ_p varies, the heading's with it in the \
                 preset's proportion (σ_θ = σ_p · 1 rad/m); the rest is the preset (d = {} \
                 step, the heading wrapped, the same lags and rates).",
                p.delay
            ),
        );
        sweep_table(md, study, "σ_p (cm) / σ_θ (rad)", &points, |p| {
            format!(
                "{} / {}",
                to_millionths(100.0 * p.position_std),
                to_millionths(p.heading_std())
            )
        });
    }
}

/// `x` rounded to a millionth, without trailing zeros (`0.015`, not `0.014999999999999998`).
pub(super) fn to_millionths(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

/// `![alt](name)` where the figure was written.
fn figure(md: &mut String, figs: &[String], name: &str, alt: &str) {
    if figs.iter().any(|f| f == name) {
        paragraph(md, &format!("![{alt}]({name})"));
    }
}

/// The circle's case on the robot `point`, without the disturbance.
fn circle(point: RobotPoint) -> RobotCase {
    RobotCase {
        track: Track::Circle,
        disturbed: false,
        point,
    }
}

/// The settled RMSE over the seeds.
fn rmse(m: &Metrics) -> Option<f64> {
    m.rmse_position_settled
}

/// A sweep's table: a row per robot (`label` its first cell), each controller's settled RMSE
/// (mm: the mean over the seeds, their range where there are several), then ours ÷ the NMPC
/// with the true parameters.
fn sweep_table(
    md: &mut String,
    study: &Study,
    first: &str,
    points: &[RobotPoint],
    label: impl Fn(&RobotPoint) -> String,
) {
    let mut head = vec![first.to_string()];
    head.extend(
        CTRLS
            .iter()
            .map(|c| format!("{}: settled RMSE (mm)", c.legend())),
    );
    head.push("ours ÷ NMPC true parameters".into());
    let rows: Vec<Vec<String>> = points
        .iter()
        .map(|p| {
            let case = circle(*p);
            let stats = CTRLS.map(|c| over_seeds(&study.robot, &case, c, rmse));
            let mut row = vec![label(p)];
            row.extend(
                stats
                    .iter()
                    .map(|s| s.as_ref().map_or("–".into(), mm_stats)),
            );
            row.push(match (&stats[0], &stats[2]) {
                (Some(ours), Some(nmpc)) => format!("× {}", ratio(ours.mean / nmpc.mean)),
                _ => "–".into(),
            });
            row
        })
        .collect();
    table(md, "lrrrr", &head, &rows);
}

/// The mean in millimetres, and the range over the seeds where there are several.
fn mm_stats(s: &SeedStats) -> String {
    if s.seeds > 1 {
        format!("{} ({}–{})", mm(s.mean), mm(s.min), mm(s.max))
    } else {
        mm(s.mean)
    }
}

/// The paper's real robot's ESO-APST-MPC, max |x_e| and max |y_e| after 5 s (Table 5, m).
fn paper_real_robot(track: Track) -> Option<[f64; 2]> {
    PAPER_TABLE5
        .iter()
        .find(|(t, _)| *t == track)
        .and_then(|(_, v)| v.map(|v| [v[2], v[3]]))
}

/// Whether `ours` (max |x_e|, max |y_e|) is at or below the paper's on both.
fn verdict(ours: [f64; 2], paper: [f64; 2]) -> &'static str {
    match (ours[0] <= paper[0], ours[1] <= paper[1]) {
        (true, true) => "met",
        (false, true) => "missed (x_e)",
        (true, false) => "missed (y_e)",
        (false, false) => "missed (x_e and y_e)",
    }
}

/// Table 5 on the realistic robot under the paper's disturbance: the product default's max
/// |x_e| and |y_e| after the settle time (mean over the seeds, and the worst seed) beside the
/// NMPCs' and the paper's real robot, met or missed per reference.
fn table5_section(md: &mut String, study: &Study, args: &PaperArgs) {
    heading(
        md,
        3,
        "Table 5 on the realistic robot, with the paper's disturbance",
    );
    paragraph(
        md,
        &format!(
            "Each reference from the origin, {} s, on the realistic robot with the paper's \
             disturbance (seed {}); max |x_e| / max |y_e| of the true pose after t = {} s (m), \
             {}, beside the paper's ESO-APST-MPC on its real robot (Table 5). \"met\": ours \
             at or below the paper's on both.",
            args.duration,
            args.seed,
            args.settle_time,
            seeds_words(args, study.plan.robot.seeds)
        ),
    );
    let head = [
        "reference".to_string(),
        format!("{} `{}`", Ctrl::Apst06.legend(), Ctrl::Apst06.id()),
        "ours, the worst seed".into(),
        Ctrl::NmpcNominal.legend().into(),
        Ctrl::NmpcPlant.legend().into(),
        "paper's real robot (ESO-APST-MPC)".into(),
        "ours at or below the paper's".into(),
    ];
    let rows = study
        .plan
        .robot
        .disturbed
        .iter()
        .map(|&track| table5_row(study, track))
        .collect::<Vec<_>>();
    table(md, "lrrrrrl", &head, &rows);
}

/// One row of [`table5_section`].
fn table5_row(study: &Study, track: Track) -> Vec<String> {
    let case = RobotCase {
        track,
        disturbed: true,
        point: RobotPoint::preset(),
    };
    let max_errors = |c: Ctrl| {
        let x = over_seeds(&study.robot, &case, c, |m| m.max_abs_xe_settled)?;
        let y = over_seeds(&study.robot, &case, c, |m| m.max_abs_ye_settled)?;
        Some((x, y))
    };
    let pair = |a: f64, b: f64| format!("{a:.4} / {b:.4}");
    let mean = |c: Ctrl| max_errors(c).map_or("–".into(), |(x, y)| pair(x.mean, y.mean));
    let ours = max_errors(Ctrl::Apst06);
    let paper = paper_real_robot(track);
    let worst = ours
        .as_ref()
        .map_or("–".into(), |(x, y)| pair(x.max, y.max));
    let paper_cell = paper.map_or("–".into(), |p| pair(p[0], p[1]));
    let met = match (&ours, paper) {
        (Some((x, y)), Some(p)) => verdict([x.mean, y.mean], p).to_string(),
        (_, None) => "no paper value".into(),
        (None, _) => "–".into(),
    };
    vec![
        track.label().to_string(),
        mean(Ctrl::Apst06),
        worst,
        mean(Ctrl::NmpcNominal),
        mean(Ctrl::NmpcPlant),
        paper_cell,
        met,
    ]
}
