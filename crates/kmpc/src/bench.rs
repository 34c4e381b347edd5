//! `kmpc bench`: the controller's speed targets: one solve at N = 25 with the
//! paper's dimensions (L = 13 lifted states, m = 2 inputs: median < 400 µs, p99 < 1 ms), and the
//! 20-second circle with periodic MPC under 1 s of total optimization time; and the same circle
//! with periodic MPC and APST-MPC side by side: the time per solve, the QPs and iterations per
//! solve, and the ratio of their total optimization times (the paper's Table 4 figure).
use crate::scenario::{NamedModel, Scenario, resolve_model, simulate};
use anyhow::{Context, Result};
use apst_mpc::{ControllerConfig, TriggerReason};
use clap::Args;
use serde::Serialize;
use sim::{DisturbanceConfig, ReferenceConfig};

/// Options of `kmpc bench`.
#[derive(Debug, Args)]
#[command(
    after_long_help = "Times the controller on this machine. (1) Periodic MPC at N = 25 on the \
                        analytic model with the paper's dimensions (L = 13, m = 2: 50 decision \
                        variables) tracking the 20 s circle from the origin, --repeats times: \
                        the distribution of the per-solve optimization time (building the \
                        condensed problem + Clarabel). (2) The same 20 s circle with periodic \
                        MPC on --model: its total optimization time. (3) The same circle on \
                        --model with periodic MPC and APST-MPC (ε = 0.6): per solve, the \
                        optimization time (median), the QPs and iterations (mean); \
                        the APST/MPC ratio of the total optimization times. (4) APST-MPC on the same \
                        circle: the wall-clock time of a step between triggers (no solve). \
                        Wall-clock times, \
                        and the thread's CPU time per solve (less sensitive to other load); the \
                        load average is printed because the machine is shared."
)]
pub struct BenchArgs {
    /// Model for the 20 s circle run (default, paper-linear, analytic or a file).
    #[arg(long, default_value = "default")]
    pub model: String,
    /// Repetitions of the 20 s run for the per-solve distribution.
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Instead of the timings above: write the relaxed QP of every solve of periodic MPC on
    /// --model along the 20 s circle (dense P, q, A, b of `min ½wᵀPw + qᵀw s.t. Aw ≤ b`),
    /// with Clarabel's solution and its median time over --repeats in-place solves, to this
    /// JSON file, for another solver to take (`scripts/second_solver.py`).
    #[arg(long, value_name = "FILE")]
    pub export_qps: Option<std::path::PathBuf>,
}

/// The thread's accumulated CPU time (ns) from /proc (Linux), if available.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

fn load_average() -> Option<String> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// The report.
#[derive(Debug, Serialize)]
struct Report {
    solve_n25_l13: SolveStats,
    /// The same with `[solver] unconstrained_first = false`: Clarabel at every solve.
    solve_n25_l13_clarabel_only: SolveStats,
    circle_periodic_total_s: Vec<CircleRun>,
    circle_per_solve: Vec<PerSolve>,
    /// APST-MPC's total optimization time over periodic MPC's (the solves without the
    /// feedback gains: what the paper's Table 4 compares), the median runs.
    apst_over_mpc_optimization_time: f64,
    /// The same with the feedback gains: the total solve time.
    apst_over_mpc_total_time: f64,
    /// Both ratios from the medians per solve (solves × median), which preemption on a
    /// shared machine moves less than the totals.
    apst_over_mpc_from_medians: Ratios,
    /// The total solve time's ratio with Clarabel at every solve (`unconstrained_first =
    /// false`).
    apst_over_mpc_total_time_clarabel_only: f64,
    /// `Controller::step` between triggers (no solve), APST-MPC on the circle, model --model.
    step_between_triggers: StepTimes,
    load_average: Option<String>,
    targets: Targets,
}

/// APST-MPC's time over periodic MPC's: the optimization, and with the feedback gains.
#[derive(Debug, Serialize)]
struct Ratios {
    optimization: f64,
    with_feedback_gains: f64,
}

#[derive(Debug, Serialize)]
struct SolveStats {
    solves: usize,
    median_s: f64,
    p99_s: f64,
    max_s: f64,
    mean_iterations: f64,
    cpu_per_solve_s: Option<f64>,
}

/// The distribution of a step's wall-clock time.
#[derive(Debug, Serialize)]
struct StepTimes {
    steps: usize,
    median_s: f64,
    p99_s: f64,
}

#[derive(Debug, Serialize)]
struct CircleRun {
    model: String,
    lifted_dim: usize,
    solves: usize,
    total_solve_time_s: f64,
}

/// One schedule's solves on the 20 s circle, the run with the median total of `--repeats`.
/// Medians over the solves (a mean on a shared machine is its preemptions).
#[derive(Debug, Serialize)]
struct PerSolve {
    schedule: String,
    solves: usize,
    /// The solves' time: the optimization and the feedback gains.
    total_solve_time_s: f64,
    /// The optimization's part (the condensed problem(s), the QPs, the plan).
    total_optimization_time_s: f64,
    /// The feedback gains' part.
    total_feedback_gain_time_s: f64,
    /// The controller's timer per solve: the optimization and the feedback gains.
    median_per_solve_s: f64,
    /// The optimization per solve.
    median_optimization_per_solve_s: f64,
    /// The feedback gains per solve (0 where a plan has none).
    median_feedback_gains_per_solve_s: f64,
    qp_solves_per_solve: f64,
    iterations_per_solve: f64,
    /// The breakdown: solves in which Clarabel ran (at least one interior-point iteration;
    /// the others took the direct solution of every QP), and their share of the total.
    solves_with_clarabel: usize,
    time_of_solves_with_clarabel_s: f64,
    /// The median of the solves without Clarabel.
    median_per_direct_solve_s: f64,
}

#[derive(Debug, Serialize)]
struct Targets {
    median_below_400us: bool,
    p99_below_1ms: bool,
    circle_below_1s: bool,
}

/// Runs `kmpc bench`.
pub fn run(args: &BenchArgs) -> Result<()> {
    if let Some(path) = &args.export_qps {
        let model = resolve_model(Some(&args.model), ControllerConfig::mpc().ts)?;
        let export = crate::bench_qps::export(&model, args.repeats)?;
        let text = serde_json::to_string(&export)?;
        crate::atomic_file::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!(
            "kmpc bench: {} QPs written to {}",
            export.qps.len(),
            path.display()
        );
        return Ok(());
    }
    let config = ControllerConfig::mpc();
    let scenario = Scenario {
        reference: ReferenceConfig::by_name("circle")?,
        disturbance: DisturbanceConfig::default(),
        start: [0.0; 3],
        duration: 20.0,
        settle_time: 5.0,
    };
    let analytic = resolve_model(Some("analytic"), config.ts)?;
    // warm-up run (page faults, solver setup caches)
    simulate(&scenario, &config, &analytic.model)?;
    let (stats, analytic_total) = one_solve_stats(&scenario, &config, &analytic, args.repeats)?;
    let periodic_clarabel = clarabel_only(&config);
    let (stats_clarabel, _) =
        one_solve_stats(&scenario, &periodic_clarabel, &analytic, args.repeats)?;
    let mut circle = vec![CircleRun {
        model: "analytic".into(),
        lifted_dim: analytic.model.lifted_dim(),
        solves: 400,
        total_solve_time_s: analytic_total,
    }];
    let model = resolve_model(Some(&args.model), config.ts)?;
    circle.push(circle_run(&scenario, &config, &model, args.repeats)?);
    let ratio = |configs: [ControllerConfig; 2]| -> Result<(Vec<PerSolve>, f64)> {
        let schedules = ["periodic", "self-triggered"]
            .into_iter()
            .zip(configs)
            .map(|(name, cfg)| per_solve(name, &scenario, &cfg, &model.model, args.repeats))
            .collect::<Result<Vec<_>>>()?;
        let r = schedules[1].total_solve_time_s / schedules[0].total_solve_time_s;
        Ok((schedules, r))
    };
    let (schedules, ratio_now) = ratio([ControllerConfig::mpc(), ControllerConfig::apst(0.6)])?;
    let (mpc, apst) = (&schedules[0], &schedules[1]);
    let from_medians =
        |f: fn(&PerSolve) -> f64| (apst.solves as f64 * f(apst)) / (mpc.solves as f64 * f(mpc));
    let ratio_optimization = apst.total_optimization_time_s / mpc.total_optimization_time_s;
    let from_medians = Ratios {
        optimization: from_medians(|p| p.median_optimization_per_solve_s),
        with_feedback_gains: from_medians(|p| p.median_per_solve_s),
    };
    let (_, ratio_clarabel) = ratio([
        clarabel_only(&ControllerConfig::mpc()),
        clarabel_only(&ControllerConfig::apst(0.6)),
    ])?;
    let steps = crate::bench_qps::steps_between_triggers(&model, args.repeats)?;
    let between = StepTimes {
        steps: steps.len(),
        median_s: quantile(&steps, 0.5),
        p99_s: quantile(&steps, 0.99),
    };
    let report = Report {
        circle_per_solve: schedules,
        apst_over_mpc_optimization_time: ratio_optimization,
        apst_over_mpc_total_time: ratio_now,
        apst_over_mpc_from_medians: from_medians,
        apst_over_mpc_total_time_clarabel_only: ratio_clarabel,
        step_between_triggers: between,
        solve_n25_l13_clarabel_only: stats_clarabel,
        targets: Targets {
            median_below_400us: stats.median_s < 400e-6,
            p99_below_1ms: stats.p99_s < 1e-3,
            circle_below_1s: circle.iter().all(|c| c.total_solve_time_s < 1.0),
        },
        solve_n25_l13: stats,
        circle_periodic_total_s: circle,
        load_average: load_average(),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_text(&report, args.repeats.max(1));
    }
    Ok(())
}

/// `config` with Clarabel at every solve (`[solver] unconstrained_first = false`).
fn clarabel_only(config: &ControllerConfig) -> ControllerConfig {
    let mut c = config.clone();
    c.solver.unconstrained_first = false;
    c
}

/// Every solve of `repeats` runs of periodic MPC on `model` (the analytic one: N = 25, L = 13):
/// the solve-time statistics, and the median run's total optimization time.
fn one_solve_stats(
    scenario: &Scenario,
    config: &ControllerConfig,
    model: &NamedModel,
    repeats: usize,
) -> Result<(SolveStats, f64)> {
    let mut times = Vec::new();
    let mut iterations = 0u64;
    let cpu0 = thread_cpu_ns();
    let mut totals = Vec::new();
    for _ in 0..repeats.max(1) {
        let (_, run) = simulate(scenario, config, &model.model)?;
        for r in run
            .records
            .iter()
            .filter(|r| r.report.trigger != TriggerReason::None)
        {
            times.push(r.report.solve_time);
            iterations += u64::from(r.report.iterations);
        }
        totals.push(run.metrics.total_solve_time);
    }
    let cpu = match (cpu0, thread_cpu_ns()) {
        (Some(a), Some(b)) => Some((b - a) as f64 * 1e-9),
        _ => None,
    };
    times.sort_by(f64::total_cmp);
    let n = times.len();
    let stats = SolveStats {
        solves: n,
        median_s: quantile(&times, 0.5),
        p99_s: quantile(&times, 0.99),
        max_s: times.last().copied().unwrap_or(0.0),
        mean_iterations: iterations as f64 / n.max(1) as f64,
        // the whole loop's CPU time (plant and bookkeeping included) per solve: an upper bound
        cpu_per_solve_s: cpu.map(|c| c / n.max(1) as f64),
    };
    totals.sort_by(f64::total_cmp);
    Ok((stats, quantile(&totals, 0.5)))
}

/// The 20 s circle with `config` on `model`, `repeats` times: the median total optimization
/// time.
fn circle_run(
    scenario: &Scenario,
    config: &ControllerConfig,
    model: &NamedModel,
    repeats: usize,
) -> Result<CircleRun> {
    let mut totals = Vec::new();
    let mut solves = 0;
    for _ in 0..repeats.max(1) {
        let (_, run) = simulate(scenario, config, &model.model)?;
        totals.push(run.metrics.total_solve_time);
        solves = run.metrics.solves;
    }
    totals.sort_by(f64::total_cmp);
    Ok(CircleRun {
        model: model.name.clone(),
        lifted_dim: model.model.lifted_dim(),
        solves,
        total_solve_time_s: quantile(&totals, 0.5),
    })
}

/// The report as text, each figure beside its target.
fn print_text(report: &Report, repeats: usize) {
    let s = &report.solve_n25_l13;
    let mark = |ok: bool| if ok { "met" } else { "NOT met" };
    println!(
        "one solve, periodic MPC, N = 25, L = 13, m = 2 ({} solves of the 20 s circle × {}):",
        s.solves, repeats
    );
    println!(
        "  median {:.0} µs (target < 400 µs: {}), p99 {:.0} µs (target < 1 ms: {}), max {:.0} µs, {:.1} iterations",
        s.median_s * 1e6,
        mark(report.targets.median_below_400us),
        s.p99_s * 1e6,
        mark(report.targets.p99_below_1ms),
        s.max_s * 1e6,
        s.mean_iterations
    );
    let c = &report.solve_n25_l13_clarabel_only;
    println!(
        "  Clarabel at every solve (unconstrained_first = false): median {:.0} µs, p99 {:.0} µs, {:.1} iterations",
        c.median_s * 1e6,
        c.p99_s * 1e6,
        c.mean_iterations
    );
    if let Some(c) = s.cpu_per_solve_s {
        println!(
            "  thread CPU time per solve (whole loop): {:.0} µs",
            c * 1e6
        );
    }
    for c in &report.circle_periodic_total_s {
        println!(
            "20 s circle, periodic MPC, model {} (L = {}): {} solves, total optimization time {:.3} s (median of {}; target < 1 s: {})",
            c.model,
            c.lifted_dim,
            c.solves,
            c.total_solve_time_s,
            repeats,
            mark(c.total_solve_time_s < 1.0)
        );
    }
    for p in &report.circle_per_solve {
        println!(
            "20 s circle, {} ({} solves, total {:.1} ms = optimization {:.1} + feedback gains {:.1}): \
             per solve median {:.0} µs (optimization {:.0}, gains {:.0}), {:.2} QPs, {:.1} \
             iterations",
            p.schedule,
            p.solves,
            p.total_solve_time_s * 1e3,
            p.total_optimization_time_s * 1e3,
            p.total_feedback_gain_time_s * 1e3,
            p.median_per_solve_s * 1e6,
            p.median_optimization_per_solve_s * 1e6,
            p.median_feedback_gains_per_solve_s * 1e6,
            p.qp_solves_per_solve,
            p.iterations_per_solve
        );
        println!(
            "  Clarabel ran in {} solves ({:.1} ms of the total); the others median {:.0} µs",
            p.solves_with_clarabel,
            p.time_of_solves_with_clarabel_s * 1e3,
            p.median_per_direct_solve_s * 1e6
        );
    }
    let m = &report.apst_over_mpc_from_medians;
    println!(
        "APST/MPC total optimization time: {:.3} (the paper's claim ≤ 0.10; from the medians \
         {:.3}); with the feedback gains: {:.3} (from the medians {:.3}); with the gains and \
         Clarabel at every solve: {:.3}",
        report.apst_over_mpc_optimization_time,
        m.optimization,
        report.apst_over_mpc_total_time,
        m.with_feedback_gains,
        report.apst_over_mpc_total_time_clarabel_only
    );
    let b = &report.step_between_triggers;
    println!(
        "a step between triggers (APST-MPC, circle, no solve; {} steps): median {:.2} µs, p99 {:.2} µs",
        b.steps,
        b.median_s * 1e6,
        b.p99_s * 1e6
    );
    if let Some(l) = &report.load_average {
        println!("load average {l} (shared machine)");
    }
}

/// The circle of `scenario` with `config` on `model`, `repeats` times: the run with the median
/// total optimization time, per solve.
fn per_solve(
    name: &str,
    scenario: &Scenario,
    config: &ControllerConfig,
    model: &koopman::KoopmanModel,
    repeats: usize,
) -> Result<PerSolve> {
    let mut runs = Vec::new();
    for _ in 0..repeats.max(1) {
        let (_, run) = simulate(scenario, config, model)?;
        let solved: Vec<_> = run
            .records
            .iter()
            .filter(|r| r.report.trigger != TriggerReason::None)
            .map(|r| r.report)
            .collect();
        runs.push((run.metrics.total_solve_time, solved));
    }
    runs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (total, solved) = runs.swap_remove(runs.len() / 2);
    let n = solved.len().max(1) as f64;
    let sorted = |f: &dyn Fn(&apst_mpc::StepReport) -> f64| {
        let mut v: Vec<f64> = solved.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let times = sorted(&|r| r.solve_time);
    let optimization = sorted(&|r| r.optimization_time());
    let gains = sorted(&|r| r.feedback_gain_time);
    let (clarabel, direct): (Vec<&apst_mpc::StepReport>, Vec<_>) =
        solved.iter().partition(|r| r.iterations > 0);
    let mut direct_times: Vec<f64> = direct.iter().map(|r| r.solve_time).collect();
    direct_times.sort_by(f64::total_cmp);
    Ok(PerSolve {
        schedule: name.into(),
        solves: solved.len(),
        total_solve_time_s: total,
        total_optimization_time_s: optimization.iter().sum(),
        total_feedback_gain_time_s: gains.iter().sum(),
        median_per_solve_s: quantile(&times, 0.5),
        median_optimization_per_solve_s: quantile(&optimization, 0.5),
        median_feedback_gains_per_solve_s: quantile(&gains, 0.5),
        qp_solves_per_solve: solved.iter().map(|r| f64::from(r.qp_solves)).sum::<f64>() / n,
        iterations_per_solve: solved.iter().map(|r| f64::from(r.iterations)).sum::<f64>() / n,
        solves_with_clarabel: clarabel.len(),
        time_of_solves_with_clarabel_s: clarabel.iter().map(|r| r.solve_time).sum(),
        median_per_direct_solve_s: quantile(&direct_times, 0.5),
    })
}
