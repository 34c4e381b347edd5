//! A small study (the circle without and with the disturbance, 3 s per run, a two-point sweep)
//! and its report: every table is checked against the runs it came from.
use super::*;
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
    assert_eq!(s.outcomes.len() + s.sweep.len(), plan.runs(2));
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
                   --out /results/small --seed 7 --duration 3 --settle-time 1 --eso-epsilon 0.6";
    assert_eq!(md.matches(command).count(), 2);
    assert!(md.contains("- [a.png](a.png)"));
    // no history in the report: it says what is
    assert!(!md.contains("until") && !md.contains("2026"), "{md}");
    // tables() checks every table's rule and widths
    let t = tables(&md);
    assert_eq!(t.len(), 12, "{:?}", t.keys());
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
                m.total_solve_time * 1e3,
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
            printed(&row[5], o.total_solve_time / mpc.total_solve_time, 3);
            printed(&row[7], v(o.rmse_position_settled), 4);
        }
        // the paper's column: its milliseconds and their ratio to its MPC
        assert_eq!(rows[1][8..], ["31986", "1.000"]);
        assert_eq!(rows[3][8..], ["1808", "0.057"]);
        assert_eq!(rows[5][8..], ["–", "–"]);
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
            let faster = o.total_solve_time / mpc.total_solve_time <= 0.1;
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
    }
    let plain = small_args("results/experiment".into()).to_command_line();
    assert_eq!(
        plain,
        "kmpc experiment paper --model default --paper-model paper-linear --out \
         results/experiment --seed 7 --duration 3 --settle-time 1 --eso-epsilon 0.6"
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
