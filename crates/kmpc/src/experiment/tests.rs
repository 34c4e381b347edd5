//! A small study (the circle without and with the disturbance, 3 s per run, a two-point sweep)
//! and its report: every table is checked against the runs it came from.
use super::robot_sweep::RobotPoint;
use super::*;
use crate::plot;
use std::collections::BTreeMap;
use std::sync::OnceLock;

const OURS: &str = "default";
const PAPERS: &str = "paper-linear";

fn small_args(out: PathBuf) -> PaperArgs {
    PaperArgs {
        model: OURS.into(),
        paper_model: PAPERS.into(),
        out,
        seed: 7,
        duration: 3.0,
        settle_time: 1.0,
        eso_epsilon: 0.6,
        noise_seeds: 2,
        quick: false,
        jobs: 2,
    }
}

fn small_plan() -> Plan {
    Plan {
        tracks: vec![Track::Circle],
        separating: false,
        sweep_paths: vec![Track::Circle],
        sweep_g_ref: vec![STAGE_COST_20_MICRONS, 1.0],
        sweep_epsilon: vec![0.3, 0.9],
        realistic: vec![Track::Circle],
        robot: small_robot_plan(),
    }
}

/// Two delays and two noise levels (each besides the preset's), the disturbed circle, two
/// noise seeds.
fn small_robot_plan() -> RobotSweepPlan {
    RobotSweepPlan {
        delays: vec![0, 2],
        position_stds: vec![0.0, 0.02],
        disturbed: vec![Track::Circle],
        seeds: 2,
    }
}

/// The small study, run once for all the tests here.
fn study() -> &'static Study {
    static STUDY: OnceLock<Study> = OnceLock::new();
    STUDY.get_or_init(|| run_study(&small_args(PathBuf::from("unused")), small_plan()).unwrap())
}

/// The tables of `md` by the headings above them: `(## heading, ### heading)` → tables, each
/// its rows of cells (the header first, the rule checked and left out).
fn tables(md: &str) -> BTreeMap<(String, String), Vec<Vec<Vec<String>>>> {
    let mut out: BTreeMap<(String, String), Vec<Vec<Vec<String>>>> = BTreeMap::new();
    let (mut h2, mut h3) = (String::new(), String::new());
    let mut current: Option<Vec<Vec<String>>> = None;
    for line in md.lines().chain([""]) {
        if let Some(t) = line.strip_prefix("## ") {
            (h2, h3) = (t.to_string(), String::new());
        } else if let Some(t) = line.strip_prefix("### ") {
            h3 = t.to_string();
        }
        if line.starts_with('|') {
            current.get_or_insert_with(Vec::new).push(cells(line));
            continue;
        }
        if let Some(rows) = current.take() {
            assert!(rows.len() >= 2, "a table without a rule under {h2} / {h3}");
            let width = rows[0].len();
            assert!(
                rows[1].iter().all(|c| c == "---" || c == "---:"),
                "the second row is not a rule: {:?}",
                rows[1]
            );
            for r in &rows {
                assert_eq!(
                    r.len(),
                    width,
                    "a row of another width under {h2} / {h3}: {r:?}"
                );
            }
            let mut rows = rows;
            rows.remove(1);
            out.entry((h2.clone(), h3.clone())).or_default().push(rows);
        }
    }
    out
}

/// The cells of a table row, split at the `|` that are not escaped (`\|`).
fn cells(line: &str) -> Vec<String> {
    let inner = line
        .trim()
        .strip_prefix('|')
        .and_then(|l| l.strip_suffix('|'))
        .unwrap_or_else(|| panic!("a table row that does not start and end with |: {line}"));
    let mut out = vec![String::new()];
    let mut escaped = false;
    for c in inner.chars() {
        if c == '|' && !escaped {
            out.push(String::new());
        } else {
            out.last_mut().unwrap().push(c);
        }
        escaped = c == '\\';
    }
    out.iter().map(|c| c.trim().to_string()).collect()
}

fn num(s: &str) -> f64 {
    s.trim()
        .trim_end_matches('%')
        .trim()
        .parse()
        .unwrap_or_else(|_| panic!("not a number: {s:?}"))
}

/// `|a − b|` is within the rounding of a value printed with `decimals` decimals.
fn printed(cell: &str, value: f64, decimals: i32) {
    let tol = 0.5 * 10f64.powi(-decimals) + 1e-12;
    assert!(
        (num(cell) - value).abs() <= tol,
        "{cell:?} is not {value} to {decimals} decimals"
    );
}

fn report() -> String {
    let args = small_args(PathBuf::from("/results/small"));
    report::markdown(study(), &args, &["a.png".to_string()])
}

#[test]
fn the_study_makes_every_planned_run_once_in_order() {
    let s = study();
    let plan = small_plan();
    assert_eq!(
        s.outcomes.len() + s.sweep.len() + s.robot.len(),
        plan.runs(2)
    );
    let cases = plan.cases();
    assert_eq!(
        s.cases.iter().map(|c| c.id).collect::<Vec<_>>(),
        cases,
        "the circle without and with the disturbance, on the ideal and the realistic robot"
    );
    for c in &s.cases {
        let realistic = matches!(c.id, CaseId::Realistic { .. });
        assert_eq!(
            c.plant.robot == Some(sim::RobotPreset::Realistic),
            realistic,
            "{}",
            c.id
        );
    }
    // each model × case × learned controller, then the NMPCs once per case, each once
    let mut expected = Vec::new();
    for m in [OURS, PAPERS] {
        for c in &cases {
            expected.extend(c.controllers().iter().map(|k| (m.to_string(), *c, *k)));
        }
    }
    for c in &cases {
        expected.extend(Ctrl::NMPC.map(|k| (PHYSICS.to_string(), *c, k)));
    }
    let got: Vec<_> = s
        .outcomes
        .iter()
        .map(|o| (o.model.clone(), o.case, o.controller))
        .collect();
    assert_eq!(got, expected);
    for o in &s.outcomes {
        assert_eq!(o.metrics.steps, 60, "3 s at Ts = 0.05 s");
        assert_eq!(o.metrics.settle_time, 1.0);
        assert_eq!(o.tube_triggers, tube_triggers(&o.run));
        assert!(v(o.metrics.rmse_position_settled).is_finite());
    }
    // the sweep: each model × path × G_ref × ε, the ε and G_ref that were asked for
    assert_eq!(s.sweep.len(), 2 * 2 * 2);
    for o in &s.sweep {
        assert!(plan.sweep_g_ref.contains(&o.g_ref) && plan.sweep_epsilon.contains(&o.epsilon));
    }
}

/// `m` without its wall-clock times.
fn untimed(mut m: Metrics) -> Metrics {
    m.total_solve_time = 0.0;
    m.total_optimization_time = 0.0;
    m.total_feedback_gain_time = 0.0;
    m.p50_solve_time = None;
    m.p99_solve_time = None;
    m.max_solve_time = None;
    m
}

#[test]
fn the_study_on_one_thread_is_the_same_bits_as_on_two() {
    let two = study();
    let args = PaperArgs {
        jobs: 1,
        ..small_args(PathBuf::from("unused"))
    };
    let one = run_study(&args, small_plan()).unwrap();
    let runs = |s: &Study| {
        let learned = s.outcomes.iter().map(|o| {
            let key = format!("{} {} {}", o.model, o.case, o.controller.id());
            (key, untimed(o.metrics), o.run.final_state.map(f64::to_bits))
        });
        let sweep = s.sweep.iter().map(|o| {
            let key = format!("{} {} {} {}", o.model, o.case, o.g_ref, o.epsilon);
            (key, untimed(o.metrics), [0; 3])
        });
        let robot = s.robot.iter().map(|r| {
            let key = format!("{:?} {} {}", r.case, r.seed, r.controller.id());
            (key, untimed(r.metrics), [0; 3])
        });
        learned.chain(sweep).chain(robot).collect::<Vec<_>>()
    };
    let (a, b) = (runs(&one), runs(two));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x, y);
    }
}

#[test]
fn the_report_has_its_sections_in_order_and_well_formed_tables() {
    let md = report();
    let headings: Vec<&str> = md.lines().filter(|l| l.starts_with('#')).collect();
    let model = |m: &str, whose: &str| {
        [
            format!("## Model `{m}` ({whose})"),
            "### Table 4: total optimization time".into(),
            "### Table 5: maximum tracking errors after t = 1 s (m)".into(),
            "### The paper's claims".into(),
            "### The self-trigger's normalization".into(),
        ]
    };
    let mut expected = vec![
        "# The paper's §5.2 on our plant".to_string(),
        format!("## Every controller on every reference (model `{OURS}`)"),
        "## On a realistic robot".into(),
        "### Table 5 on the realistic robot, with the paper's disturbance".into(),
        "### Settled RMSE against the command delay".into(),
        "### Settled RMSE against the pose noise".into(),
        "## Setup".into(),
    ];
    expected.extend(model(OURS, "ours"));
    expected.extend(model(PAPERS, "the paper's"));
    expected.extend([
        "## The physics NMPC baselines".into(),
        "## Figures".into(),
        "## All runs".into(),
    ]);
    assert_eq!(headings, expected);
    // the separating cases did not run: no section for them
    assert!(!md.contains("Cases that separate the models"));
    // the command that runs it again, in the overview and the setup
    let command = "kmpc experiment paper --model default --paper-model paper-linear \
                   --out /results/small --seed 7 --duration 3 --settle-time 1 --eso-epsilon 0.6 \
                   --noise-seeds 2";
    assert_eq!(md.matches(command).count(), 2);
    assert!(md.contains("- [a.png](a.png)"));
    // no history in the report: it says what is
    assert!(!md.contains("until") && !md.contains("2026"), "{md}");
    // tables() checks every table's rule and widths
    let t = tables(&md);
    assert_eq!(t.len(), 15, "{:?}", t.keys());
}

#[test]
fn every_run_row_is_its_metrics() {
    let s = study();
    let t = tables(&report());
    let runs = &t[&("All runs".to_string(), String::new())][0];
    assert_eq!(runs[0][0], "model");
    assert_eq!(runs.len() - 1, s.outcomes.len());
    for (row, o) in runs[1..].iter().zip(&s.outcomes) {
        let m = &o.metrics;
        assert_eq!(
            row[..3],
            [o.model.clone(), o.case.label(), o.controller.id().into()]
        );
        assert_eq!(num(&row[3]) as usize, m.solves);
        if o.controller.is_self_triggered() {
            assert_eq!(num(&row[4]) as usize, o.tube_triggers);
        } else {
            assert_eq!(row[4], "–");
        }
        assert_eq!(num(&row[5]) as usize, m.fallbacks);
        printed(&row[6], m.total_solve_time * 1e3, 1);
        printed(&row[9], v(m.mean_horizon), 1);
        for (cell, v) in row[10..].iter().zip([
            v(m.max_abs_xe),
            v(m.max_abs_ye),
            v(m.max_abs_xe_settled),
            v(m.max_abs_ye_settled),
            v(m.rmse_position),
            v(m.rmse_position_settled),
        ]) {
            printed(cell, v, 4);
        }
    }
}

#[test]
fn the_overview_cells_are_the_runs_beside_the_best_nmpc() {
    check_overview(
        &format!("Every controller on every reference (model `{OURS}`)"),
        |disturbed| Track::Circle.case(disturbed),
    );
}

#[test]
fn the_realistic_robot_table_is_the_realistic_runs_beside_the_best_nmpc() {
    check_overview("On a realistic robot", |disturbed| CaseId::Realistic {
        track: Track::Circle,
        disturbed,
    });
    // the realistic robot's runs are other runs than the ideal robot's
    let s = study();
    let ideal = s
        .get(OURS, Track::Circle.case(false), Ctrl::Apst06)
        .unwrap();
    let real = s
        .get(
            OURS,
            CaseId::Realistic {
                track: Track::Circle,
                disturbed: false,
            },
            Ctrl::Apst06,
        )
        .unwrap();
    assert_ne!(
        ideal.metrics.rmse_position_settled,
        real.metrics.rmse_position_settled
    );
}

/// The overview-shaped table under `## heading`: each controller's cell on the circle's case
/// (`case(disturbed)`) is its run beside the best NMPC of that case.
fn check_overview(heading: &str, case: impl Fn(bool) -> CaseId) {
    let s = study();
    let t = tables(&report());
    let key = (heading.to_string(), String::new());
    let rows = &t[&key][0];
    assert_eq!(rows[0], ["controller", "circle"]);
    // a title row, the controllers, a title row, the controllers
    assert_eq!(rows.len(), 1 + 2 * (1 + Ctrl::ALL.len()));
    assert_eq!(rows[1][0], "**no disturbance**");
    assert_eq!(rows[12][0], "**with the paper's disturbance (seed 7)**");
    for (disturbed, first) in [(false, 2), (true, 13)] {
        let case = case(disturbed);
        let best = Ctrl::NMPC
            .iter()
            .map(|c| {
                v(s.get(PHYSICS, case, *c)
                    .unwrap()
                    .metrics
                    .rmse_position_settled)
            })
            .fold(f64::INFINITY, f64::min);
        for (row, c) in rows[first..].iter().zip(Ctrl::ALL) {
            assert!(row[0].ends_with(&format!("`{}`", c.id())), "{row:?}");
            let o = s.get(OURS, case, c).unwrap();
            // "RMSE (× ratio) · solves[ (k tube)] · time ms", the default's RMSE in bold
            let parts: Vec<&str> = row[1].split(" · ").collect();
            assert_eq!(parts.len(), 3, "{row:?}");
            let (rmse, rel) = parts[0].split_once(" (× ").unwrap();
            let rmse = num(rmse.trim_matches('*')) * 1e-3;
            let m = &o.metrics;
            assert!(
                (rmse / v(m.rmse_position_settled) - 1.0).abs() < 5e-3,
                "{row:?}"
            );
            let rel = num(rel.trim_end_matches(')'));
            assert!(
                (rel / (v(m.rmse_position_settled) / best) - 1.0).abs() < 0.05,
                "{row:?}"
            );
            let solves = parts[1].split(' ').next().unwrap();
            assert_eq!(num(solves) as usize, m.solves);
            if c.is_self_triggered() {
                assert!(parts[1].ends_with(&format!("({} tube)", o.tube_triggers)));
            }
            printed(
                parts[2].trim_end_matches(" ms"),
                m.total_optimization_time * 1e3,
                1,
            );
        }
    }
}

#[test]
fn table_4_compares_each_controller_with_periodic_mpc() {
    let s = study();
    let t = tables(&report());
    for m in [OURS, PAPERS] {
        let whose = if m == OURS { "ours" } else { "the paper's" };
        let key = (
            format!("Model `{m}` ({whose})"),
            "Table 4: total optimization time".to_string(),
        );
        let tables4 = &t[&key];
        assert_eq!(
            tables4.len(),
            1,
            "the circle only: the lane change did not run"
        );
        let case = Track::Circle.case(false);
        let mpc = s.get(m, case, Ctrl::Mpc).unwrap().metrics;
        let ctrls = [
            Ctrl::Mpc,
            Ctrl::Apst03,
            Ctrl::Apst06,
            Ctrl::Apst09,
            Ctrl::ApstRaw,
            Ctrl::EsoApst,
            Ctrl::MpcNoObserver,
            Ctrl::NmpcNominal,
            Ctrl::NmpcPlant,
        ];
        let rows = &tables4[0];
        assert_eq!(rows.len() - 1, ctrls.len());
        for (row, c) in rows[1..].iter().zip(ctrls) {
            let o = s.get(m, case, c).unwrap().metrics;
            assert!(row[0].ends_with(&format!("`{}`", c.id())));
            assert_eq!(num(&row[1]) as usize, o.solves);
            printed(
                &row[3],
                100.0 * (1.0 - o.solves as f64 / mpc.solves as f64),
                1,
            );
            printed(&row[4], o.total_optimization_time * 1e3, 1);
            printed(
                &row[5],
                o.total_optimization_time / mpc.total_optimization_time,
                3,
            );
            printed(&row[6], o.total_feedback_gain_time * 1e3, 1);
            printed(&row[7], o.total_solve_time / mpc.total_solve_time, 3);
            printed(&row[9], v(o.rmse_position_settled), 4);
            // the gains are apart from the optimization: periodic MPC computes none
            if !c.is_self_triggered() {
                assert_eq!(o.total_feedback_gain_time, 0.0, "{row:?}");
            }
        }
        // the paper's column: its milliseconds and their ratio to its MPC
        assert_eq!(rows[1][10..], ["31986", "1.000"]);
        assert_eq!(rows[3][10..], ["1808", "0.057"]);
        assert_eq!(rows[5][10..], ["–", "–"]);
    }
}

#[test]
fn the_claims_count_the_cases_that_hold() {
    let s = study();
    let t = tables(&report());
    let key = (
        format!("Model `{OURS}` (ours)"),
        "The paper's claims".to_string(),
    );
    let rows = &t[&key][0];
    assert_eq!(rows[0], ["claim", "cases", "measured", "holds"]);
    // per disturbance × APST variant one trigger row, then the two error claims on the
    // disturbed circle (no mean: the lane change and the square did not run)
    assert_eq!(rows.len() - 1, 2 * Ctrl::APST.len() + 2);
    let mut i = 1;
    for disturbed in [false, true] {
        let case = Track::Circle.case(disturbed);
        let mpc = s.get(OURS, case, Ctrl::Mpc).unwrap().metrics;
        for c in Ctrl::APST {
            let o = s.get(OURS, case, c).unwrap().metrics;
            let fewer = 1.0 - o.solves as f64 / mpc.solves as f64;
            let faster = o.total_optimization_time / mpc.total_optimization_time <= 0.1;
            let expected = format!(
                "{} of 1 / {} of 1",
                usize::from(fewer >= 0.598),
                usize::from(faster)
            );
            assert!(rows[i][0].starts_with(&format!("`{}` vs `mpc`", c.id())));
            assert_eq!(rows[i][3], expected, "{:?}", rows[i]);
            i += 1;
        }
    }
    let case = Track::Circle.case(true);
    let base = s.get(OURS, case, Ctrl::MpcNoObserver).unwrap().metrics;
    for c in [Ctrl::Apst06, Ctrl::EsoApst] {
        let o = s.get(OURS, case, c).unwrap().metrics;
        let change = v(o.rmse_position_settled) / v(base.rmse_position_settled) - 1.0;
        let holds = if change <= -0.4603 {
            "yes"
        } else if change < 0.0 {
            "lower, by less"
        } else {
            "no"
        };
        assert_eq!(rows[i][1], "circle-disturbed");
        assert_eq!(rows[i][3], holds, "{:?}", rows[i]);
        i += 1;
    }
}

#[test]
fn the_sweep_table_is_the_sweep() {
    let s = study();
    let t = tables(&report());
    let key = (
        format!("Model `{PAPERS}` (the paper's)"),
        "The self-trigger's normalization".to_string(),
    );
    let rows = &t[&key][0];
    assert_eq!(
        rows[0][2..],
        [
            "ε = 0.3: solves / settled RMSE (m)",
            "ε = 0.9: solves / settled RMSE (m)"
        ]
    );
    assert_eq!(rows.len() - 1, 2);
    assert_eq!(rows[1][1], format!("{STAGE_COST_20_MICRONS:.1e} (default)"));
    assert_eq!(rows[2][1], "1.0e0");
    for (row, g) in rows[1..].iter().zip([STAGE_COST_20_MICRONS, 1.0]) {
        for (cell, e) in row[2..].iter().zip([0.3, 0.9]) {
            let o = s
                .sweep
                .iter()
                .find(|o| o.model == PAPERS && o.g_ref == g && o.epsilon == e)
                .unwrap();
            let (solves, rmse) = cell.split_once(" / ").unwrap();
            assert_eq!(num(solves) as usize, o.metrics.solves);
            printed(rmse, v(o.metrics.rmse_position_settled), 4);
        }
    }
}

#[test]
fn write_report_writes_the_markdown_the_json_and_the_figures() {
    let dir = tempfile::tempdir().unwrap();
    let args = small_args(dir.path().to_path_buf());
    report::write_report(study(), &args).unwrap();
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("results.json")).unwrap()).unwrap();
    assert_eq!(json["command"], args.to_command_line());
    assert_eq!(
        json["runs"].as_array().unwrap().len(),
        study().outcomes.len()
    );
    assert_eq!(json["normalization_sweep"].as_array().unwrap().len(), 8);
    let first = &json["runs"][0];
    assert_eq!(first["controller"], "apst-0.6");
    assert_eq!(first["case"], "circle");
    assert_eq!(
        first["metrics"]["solves"],
        study().outcomes[0].metrics.solves
    );
    // the sweeps' figures: embedded in their sections, 1000 × 520 pixels under a title
    for f in [robot_report::DELAY_FIGURE, robot_report::NOISE_FIGURE] {
        assert_eq!(md.matches(&format!("]({f})")).count(), 2, "{f}");
        let bytes = std::fs::read(dir.path().join(f)).unwrap();
        let be = |b: &[u8]| u32::from_be_bytes(b.try_into().unwrap());
        assert_eq!((be(&bytes[16..20]), be(&bytes[20..24])), (1000, 520 + 36));
    }
    let sweeps = &json["realistic_robot_sweeps"];
    assert_eq!(sweeps["noise_seeds"], 2);
    assert_eq!(
        sweeps["runs"].as_array().unwrap().len(),
        small_robot_plan().runs()
    );
    assert_eq!(sweeps["runs"][0]["case"]["track"], "circle");
    assert_eq!(sweeps["runs"][0]["case"]["point"]["delay"], 0);
    assert_eq!(sweeps["runs"][0]["controller"], "apst-0.6");
    // every figure the report links is there and is a PNG
    let figs: Vec<&str> = md
        .lines()
        .filter_map(|l| l.strip_prefix("- [")?.split(']').next())
        .collect();
    assert!(figs.len() >= 2 * 3, "{figs:?}");
    for f in figs {
        let bytes = std::fs::read(dir.path().join(f)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{f}");
    }
}

/// The words of a shell command line with single-quoted parts (as
/// [`PaperArgs::to_command_line`] writes them).
fn shell_words(line: &str) -> Vec<String> {
    let mut words = Vec::new();
    let mut word: Option<String> = None;
    let (mut quoted, mut escaped) = (false, false);
    for c in line.chars() {
        match c {
            c if escaped => {
                word.get_or_insert_with(String::new).push(c);
                escaped = false;
            }
            '\\' if !quoted => escaped = true,
            '\'' => {
                quoted = !quoted;
                word.get_or_insert_with(String::new);
            }
            ' ' if !quoted => words.extend(word.take()),
            c => word.get_or_insert_with(String::new).push(c),
        }
    }
    words.extend(word);
    words
}

#[derive(clap::Parser)]
struct Kmpc {
    #[command(subcommand)]
    command: Top,
}

#[derive(clap::Subcommand)]
enum Top {
    #[command(subcommand)]
    Experiment(ExperimentArgs),
}

#[test]
fn the_command_line_parses_back_to_the_same_options() {
    use clap::Parser;
    for out in ["results/experiment", "/tmp/a dir/it's here"] {
        let args = PaperArgs {
            model: "models/my model.safetensors".into(),
            paper_model: PAPERS.into(),
            out: out.into(),
            seed: 11,
            duration: 12.5,
            settle_time: 2.0,
            eso_epsilon: 0.35,
            noise_seeds: 3,
            quick: out.contains(' '),
            jobs: 0,
        };
        let line = args.to_command_line();
        let Top::Experiment(ExperimentArgs::Paper(back)) =
            Kmpc::try_parse_from(shell_words(&line)).unwrap().command;
        assert_eq!(
            (back.model, back.paper_model, back.out),
            (args.model, args.paper_model, args.out)
        );
        assert_eq!(
            (back.seed, back.duration, back.settle_time, back.eso_epsilon),
            (11, 12.5, 2.0, 0.35)
        );
        assert_eq!((back.noise_seeds, back.quick), (3, args.quick));
    }
    let plain = small_args("results/experiment".into()).to_command_line();
    assert_eq!(
        plain,
        "kmpc experiment paper --model default --paper-model paper-linear --out \
         results/experiment --seed 7 --duration 3 --settle-time 1 --eso-epsilon 0.6 \
         --noise-seeds 2"
    );
}

/// The figures of the circle and the lane change (20-s runs, the separating cases, no sweep),
/// written into the directory `$KMPC_FIGURES`, to look at them:
/// `KMPC_FIGURES=/tmp/figs cargo test -p kmpc --lib -- --ignored figures_for_review`.
#[test]
#[ignore = "a minute or two of 20-s runs; writes figures to look at"]
fn figures_for_review() {
    let Some(dir) = std::env::var_os("KMPC_FIGURES") else {
        eprintln!("set KMPC_FIGURES to a directory");
        return;
    };
    let args = PaperArgs {
        duration: 20.0,
        settle_time: 5.0,
        ..small_args(PathBuf::from(dir))
    };
    let plan = Plan {
        tracks: vec![Track::Circle, Track::DoubleLaneChange],
        separating: true,
        sweep_paths: vec![],
        sweep_g_ref: vec![],
        sweep_epsilon: vec![],
        realistic: vec![Track::Circle],
        robot: RobotSweepPlan::quick(),
    };
    std::fs::create_dir_all(&args.out).unwrap();
    let study = run_study(&args, plan).unwrap();
    let figs = figures::write_figures(&study, &args).unwrap();
    eprintln!("wrote {figs:?}");
}

/// A metric the small study must have measured (every run has settled steps and solves).
fn v(x: Option<f64>) -> f64 {
    x.expect("the small study measures every metric")
}

#[test]
fn the_robot_sweeps_run_each_case_seed_and_controller_once_in_order() {
    let s = study();
    let plan = small_robot_plan();
    let preset = RobotPoint::preset();
    assert_eq!((preset.delay, preset.position_std), (1, 0.01));
    let point = |delay, position_std| RobotPoint {
        delay,
        position_std,
    };
    let circle = |p| robot_sweep::RobotCase {
        track: Track::Circle,
        disturbed: false,
        point: p,
    };
    // the delay sweep, then the noise sweep less the preset (run already), then Table 5
    let cases = plan.cases();
    assert_eq!(
        cases,
        [
            circle(point(0, 0.01)),
            circle(point(2, 0.01)),
            circle(point(1, 0.0)),
            circle(point(1, 0.02)),
            robot_sweep::RobotCase {
                track: Track::Circle,
                disturbed: true,
                point: preset,
            },
        ]
    );
    let mut expected = Vec::new();
    for c in &cases {
        for seed in [7u64, 8] {
            expected.extend(robot_sweep::CTRLS.map(|k| (*c, seed, k)));
        }
    }
    let got: Vec<_> = s
        .robot
        .iter()
        .map(|r| (r.case, r.seed, r.controller))
        .collect();
    assert_eq!(got, expected);
    for r in &s.robot {
        assert_eq!(r.metrics.steps, 60, "3 s at Ts = 0.05 s");
        assert!(v(r.metrics.rmse_position_settled).is_finite());
    }
    // two seeds are two noise sequences
    let of = |seed| {
        s.robot
            .iter()
            .find(|r| r.seed == seed && r.controller == Ctrl::Apst06)
            .unwrap()
            .metrics
    };
    assert_ne!(of(7).rmse_position_settled, of(8).rmse_position_settled);
    // the preset's point on seed --seed is the realistic table's run, bit for bit
    let table5 = s
        .robot
        .iter()
        .find(|r| r.case.disturbed && r.seed == 7 && r.controller == Ctrl::Apst06)
        .unwrap();
    let realistic = CaseId::Realistic {
        track: Track::Circle,
        disturbed: true,
    };
    assert_eq!(
        table5.metrics.rmse_position_settled,
        s.get(OURS, realistic, Ctrl::Apst06)
            .unwrap()
            .metrics
            .rmse_position_settled
    );
}

#[test]
fn a_sweep_robot_is_the_preset_with_its_delay_and_noise() {
    let preset = RobotPreset::Realistic.parts();
    assert_eq!(RobotPoint::preset().plant(7).robot_parts(), preset);
    assert_eq!(
        RobotPoint::preset().plant(7).robot_parts(),
        realistic_robot(7).robot_parts()
    );
    let p = RobotPoint {
        delay: 3,
        position_std: 0.015,
    }
    .plant(9);
    assert_eq!(p.seed, 9);
    let parts = p.robot_parts();
    assert_eq!(parts.delay, 3);
    assert_eq!(parts.actuators, preset.actuators);
    let m = parts.measurement;
    assert_eq!(m.heading, sim::HeadingReport::Wrapped);
    assert_eq!(m.position_std, 0.015);
    assert!((m.heading_std - 0.015).abs() < 1e-15, "σ_θ in proportion");
    // the controllers are told the robot's delay and its noise
    let apst = learned_config(Ctrl::Apst06, 0.6, &p);
    assert_eq!(apst.actuation.unwrap().delay_steps, 3);
    assert_eq!(apst.observer.eso.measurement_noise, [0.015, m.heading_std]);
    let nmpc = nmpc_config_on(Ctrl::NmpcPlant, &p);
    assert_eq!(nmpc.actuation.unwrap().delay_steps, 3);
    // σ_θ in the noise table's first column, to a millionth
    let sigma = RobotPoint {
        delay: 1,
        position_std: 0.015,
    };
    let shown = robot_report::to_millionths(sigma.heading_std());
    assert_eq!(format!("{shown}"), "0.015");
    let full = RobotSweepPlan::full(5);
    assert_eq!(full.cases().len(), 4 + 5 - 1 + 4);
    assert_eq!(full.runs(), 12 * 5 * 3);
    assert_eq!(RobotSweepPlan::quick().runs(), (3 + 3 - 1 + 4) * 3);
}

/// The cells of a sweep table's row: each controller's "mean (min–max)" in mm.
fn sweep_cells(row: &[String]) -> Vec<(f64, f64, f64)> {
    row[1..4]
        .iter()
        .map(|c| {
            let (mean, range) = c.split_once(" (").unwrap_or_else(|| panic!("{c:?}"));
            let (lo, hi) = range.trim_end_matches(')').split_once('–').unwrap();
            (num(mean), num(lo), num(hi))
        })
        .collect()
}

/// `cell` (mm, printed by `report::mm` to three significant digits) is `b` m.
fn close_mm(cell: f64, b: f64) {
    assert!(
        (cell - 1e3 * b).abs() <= 1e-2 * (1e3 * b).abs() + 1e-4,
        "{cell} mm is not {b} m"
    );
}

#[test]
fn the_sweep_tables_are_the_mean_and_range_over_the_seeds() {
    let s = study();
    let t = tables(&report());
    for (title, first, points) in [
        (
            "Settled RMSE against the command delay",
            "command delay d (steps)",
            small_robot_plan().delay_points(),
        ),
        (
            "Settled RMSE against the pose noise",
            "σ_p (cm) / σ_θ (rad)",
            small_robot_plan().noise_points(),
        ),
    ] {
        let key = ("On a realistic robot".to_string(), title.to_string());
        let rows = &t[&key][0];
        assert_eq!(rows[0][0], first);
        assert_eq!(rows[0][1], "APST-MPC ε = 0.6 (ours): settled RMSE (mm)");
        assert_eq!(rows.len() - 1, points.len());
        for (row, p) in rows[1..].iter().zip(&points) {
            let case = robot_sweep::RobotCase {
                track: Track::Circle,
                disturbed: false,
                point: *p,
            };
            let cells = sweep_cells(row);
            for (cell, c) in cells.iter().zip(robot_sweep::CTRLS) {
                let values: Vec<f64> = s
                    .robot
                    .iter()
                    .filter(|r| r.case == case && r.controller == c)
                    .map(|r| v(r.metrics.rmse_position_settled))
                    .collect();
                assert_eq!(values.len(), 2);
                close_mm(cell.0, (values[0] + values[1]) / 2.0);
                close_mm(cell.1, values[0].min(values[1]));
                close_mm(cell.2, values[0].max(values[1]));
            }
            let r = num(row[4].trim_start_matches("× "));
            // two or three significant digits of a ratio of rounded means
            assert!(
                (r / (cells[0].0 / cells[2].0) - 1.0).abs() < 0.06,
                "{row:?}"
            );
        }
        // the delay's first column is the delay; the noise's, σ_p in cm and σ_θ
        if first.starts_with("command") {
            assert_eq!([&rows[1][0], &rows[2][0]], ["0", "2"]);
        } else {
            assert_eq!([&rows[1][0], &rows[2][0]], ["0 / 0", "2 / 0.02"]);
        }
    }
}

#[test]
fn the_realistic_table_5_is_beside_the_papers_real_robot() {
    let s = study();
    let t = tables(&report());
    let key = (
        "On a realistic robot".to_string(),
        "Table 5 on the realistic robot, with the paper's disturbance".to_string(),
    );
    let rows = &t[&key][0];
    assert_eq!(rows.len(), 2, "the circle only");
    let row = &rows[1];
    assert_eq!(row[0], "circle");
    assert_eq!(row[5], "0.0333 / 0.0724", "the paper's real robot");
    let runs: Vec<&RobotRun> = s
        .robot
        .iter()
        .filter(|r| r.case.disturbed && r.controller == Ctrl::Apst06)
        .collect();
    assert_eq!(runs.len(), 2);
    let x: Vec<f64> = runs
        .iter()
        .map(|r| v(r.metrics.max_abs_xe_settled))
        .collect();
    let y: Vec<f64> = runs
        .iter()
        .map(|r| v(r.metrics.max_abs_ye_settled))
        .collect();
    let (mx, my) = ((x[0] + x[1]) / 2.0, (y[0] + y[1]) / 2.0);
    let (cx, cy) = row[1].split_once(" / ").unwrap();
    printed(cx, mx, 4);
    printed(cy, my, 4);
    let (wx, wy) = row[2].split_once(" / ").unwrap();
    printed(wx, x[0].max(x[1]), 4);
    printed(wy, y[0].max(y[1]), 4);
    let expected = match (mx <= 0.0333, my <= 0.0724) {
        (true, true) => "met",
        (false, true) => "missed (x_e)",
        (true, false) => "missed (y_e)",
        (false, false) => "missed (x_e and y_e)",
    };
    assert_eq!(row[6], expected);
}

#[test]
fn a_sweep_figure_is_logarithmic_only_where_its_values_span_a_decade() {
    let s = study();
    let points = small_robot_plan().noise_points();
    let panel = figures::sweep_panel(s, &points, |p| 100.0 * p.position_std);
    // a mean line per controller, and its seeds' dots
    assert_eq!(panel.series.len(), 2 * robot_sweep::CTRLS.len());
    assert_eq!(panel.series[0].name, Ctrl::Apst06.legend());
    assert_eq!(panel.series[0].style, plot::Style::Marked);
    assert_eq!(panel.series[1].name, "");
    assert_eq!(panel.series[1].points.len(), 2 * points.len());
    assert_eq!(panel.series[0].points[1].0, 2.0, "σ_p in cm");
    let values: Vec<f64> = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .collect();
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, 0.0_f64), |(a, b), v| (a.min(*v), b.max(*v)));
    assert_eq!(panel.log_y, hi > 10.0 * lo, "{lo} {hi}");
    assert_eq!(panel.y_label.contains("log scale"), panel.log_y);
}
