//! `kmpc eso certify`: the observer's gains and its ISS certificate (Theorem 1) for a model.
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use eso::{Certificate, Compensator, DisturbanceInput, Eso, EsoConfig, EsoForm, GainDesign};
use koopman::{InputMap, KoopmanModel, Structure};
use nalgebra::{DMatrix, DVector, Matrix2};
use serde::Serialize;
use sim::State;
use std::path::PathBuf;

/// Options of `kmpc eso`.
#[derive(Debug, Args)]
#[command(about = "Extended state observer tools (paper §3)")]
pub struct EsoArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: EsoCommand,
}

/// The `kmpc eso` subcommands.
#[derive(Debug, Subcommand)]
pub enum EsoCommand {
    /// Gains, stability and the ISS bound of the observer for a model.
    Certify(CertifyArgs),
}

/// The observer form on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormArg {
    /// d̂(k+1) = d̂(k) − E2 e1 (docs/design.md#observer): a constant disturbance is estimated
    /// exactly.
    Integrating,
    /// d̂(k+1) = −E2 e1 (the paper's eq. 23): biased by ω²/(1 − ω)² for a constant disturbance.
    Paper,
}

/// Options of `kmpc eso certify`.
#[derive(Debug, Args)]
#[command(
    after_long_help = "Design the extended state observer of the paper's §3 for a model by pole \
                  placement (both poles of each output channel X, Y, θ at ω per sample) and \
                  certify it (Theorem 1): the error system's spectral radius, the solution S of \
                  the Lyapunov equation Φᵀ S Φ − S = −I (eq. 27) and its extreme eigenvalues, \
                  and the ultimate bound on the estimation error ‖[ŷ − y; d̂ − d]‖ for a bound \
                  on the disturbance's change per sample (integrating form) or on the \
                  disturbance itself (paper form). Also reports what the input compensation \
                  u = u_n − (CB)† d̂ (eqs. 29, 41) can cancel: the singular values and rank of \
                  C B (for a bilinear model C B(z) at several headings) and the output direction \
                  it cannot reach, which is left to feedback or to offset-free MPC."
)]
pub struct CertifyArgs {
    /// Model: a built-in name (default, paper-linear, deep-koopman, analytic) or a file (from
    /// `kmpc model fit`; docs/model-format.md).
    #[arg(long)]
    pub model: PathBuf,
    /// Pole radius per sample, in (0, 1): one value for all channels or three (X,Y,θ) separated
    /// by commas. Smaller is faster; the time constant is −dt / ln ω.
    #[arg(long, value_delimiter = ',', num_args = 1.., required = true)]
    pub omega: Vec<f64>,
    /// Observer form.
    #[arg(long, value_enum, default_value_t = FormArg::Integrating)]
    pub form: FormArg,
    /// Bound δ on ‖Δd‖ = ‖d(k+1) − d(k)‖ per sample (integrating form) or on ‖d‖ (paper form),
    /// in output units. Default: the paper's scenario held over the model's dt, ±0.1 on each of
    /// Ẋ, Ẏ, θ̇ (a jump of 2·0.1·√3·dt; for the paper form the level 0.1·√3·dt).
    #[arg(long)]
    pub delta_d: Option<f64>,
    /// Relative tolerance of the pseudo-inverse (CB)†.
    #[arg(long, default_value_t = 1e-6)]
    pub pinv_tolerance: f64,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// One output channel of the observer.
#[derive(Debug, Clone, Serialize)]
pub struct ChannelReport {
    /// X, Y or θ.
    pub name: &'static str,
    /// Designed pole radius.
    pub omega: f64,
    /// Gain E1.
    pub e1: f64,
    /// Gain E2.
    pub e2: f64,
    /// Spectral radius of the channel's 2×2 error matrix.
    pub spectral_radius: f64,
    /// Samples until ‖Φᵢᵏ‖₂ ≤ 1e-3 (an error shrinks a thousandfold).
    pub settle_samples: usize,
    /// The same in seconds (model dt).
    pub settle_s: f64,
}

/// What `u_d = (CB)† d̂` can cancel at one lifted state.
#[derive(Debug, Clone, Serialize)]
pub struct CbReport {
    /// The state `x = [X, Y, θ]` at which `C B(φ(x))` is evaluated.
    pub state: [f64; 3],
    /// Singular values of C B, largest first.
    pub singular_values: Vec<f64>,
    /// Numerical rank at the tolerance.
    pub rank: usize,
    /// Unit output directions (X, Y, θ) that the compensation cancels: a basis of range(CB).
    pub range_basis: Vec<[f64; 3]>,
    /// The unit direction it cannot cancel, when the rank is 2.
    pub uncancellable: Option<[f64; 3]>,
}

/// Everything `kmpc eso certify` reports.
#[derive(Debug, Clone, Serialize)]
pub struct CertifyReport {
    /// The model file.
    pub model: PathBuf,
    /// Model kind.
    pub kind: &'static str,
    /// linear or bilinear.
    pub structure: &'static str,
    /// Input map of the model.
    pub input_map: &'static str,
    /// Lifted dimension L.
    pub lifted_dim: usize,
    /// Model inputs m.
    pub inputs: usize,
    /// Sample time (s).
    pub dt: f64,
    /// integrating or paper.
    pub form: &'static str,
    /// Per-channel design.
    pub channels: Vec<ChannelReport>,
    /// Spectral radius of the 6×6 error matrix (eq. 24).
    pub spectral_radius: f64,
    /// λmin(S) of eq. 27 with D = I.
    pub lambda_min_s: f64,
    /// λmax(S).
    pub lambda_max_s: f64,
    /// max |Φᵀ S Φ − S + D|.
    pub lyapunov_residual: f64,
    /// α3 of eq. 26.
    pub alpha3: f64,
    /// γ of eq. 26.
    pub gamma: f64,
    /// Contraction of X = eᵀSe per sample.
    pub lyapunov_decay: f64,
    /// The bound δ used.
    pub delta_d: f64,
    /// What δ bounds: "increment" (‖Δd‖) or "level" (‖d‖).
    pub delta_d_bounds: &'static str,
    /// Ultimate bound on ‖e‖ from Theorem 1.
    pub ultimate_bound: f64,
    /// The tighter impulse-response bound on ‖e‖.
    pub peak_bound: f64,
    /// C B facts, one per evaluated state.
    pub cb: Vec<CbReport>,
    /// max over the evaluated states of |C A φ(x) − x|: the one-step prediction at rest
    /// (w = 0), ideally 0.
    pub zero_input_drift: f64,
}

const CHANNELS: [&str; 3] = ["X", "Y", "θ"];

fn omega3(values: &[f64]) -> Result<[f64; 3]> {
    match values {
        [w] => Ok([*w; 3]),
        [a, b, c] => Ok([*a, *b, *c]),
        _ => bail!(
            "--omega takes one value or three (X,Y,θ) separated by commas, got {}",
            values.len()
        ),
    }
}

/// Samples until the spectral norm of `Φᵢᵏ` is at most `1e-3`.
fn settle_samples(e1: f64, e2: f64, coupling: f64) -> usize {
    let phi = Matrix2::new(-e1, 1.0, -e2, coupling);
    let mut p = Matrix2::identity();
    for k in 1..=1_000_000 {
        p = phi * p;
        let s = p.singular_values();
        if s[0].max(s[1]) <= 1e-3 {
            return k;
        }
    }
    usize::MAX
}

fn cb_report(cb: &DMatrix<f64>, x: &State, tolerance: f64) -> Result<CbReport> {
    let comp = Compensator::new(cb, tolerance).context("C B")?;
    let svd = cb.clone().svd(true, false);
    let u = svd.u.context("SVD of C B")?;
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let range_basis: Vec<[f64; 3]> = order
        .iter()
        .take(comp.rank())
        .map(|&j| [u[(0, j)], u[(1, j)], u[(2, j)]])
        .collect();
    let uncancellable = (comp.rank() == 2).then(|| {
        let a = nalgebra::Vector3::from(range_basis[0]);
        let b = nalgebra::Vector3::from(range_basis[1]);
        let mut n = a.cross(&b).normalize();
        // sign convention: largest component positive
        if n[n.iamax()] < 0.0 {
            n = -n;
        }
        [n[0], n[1], n[2]]
    });
    Ok(CbReport {
        state: [x[0], x[1], x[2]],
        singular_values: comp.singular_values(),
        rank: comp.rank(),
        range_basis,
        uncancellable,
    })
}

/// The states at which `C B(z)` is evaluated: the origin at four headings for a bilinear model
/// (its `B(z)` depends on the state), the origin alone for a linear one.
fn sample_states(model: &KoopmanModel) -> Vec<State> {
    match model.structure() {
        Structure::Linear => vec![State::zeros()],
        Structure::Bilinear => (0..4)
            .map(|i| State::new(0.0, 0.0, i as f64 * std::f64::consts::FRAC_PI_2))
            .collect(),
    }
}

/// Computes the report of `kmpc eso certify`.
pub fn certify(args: &CertifyArgs) -> Result<CertifyReport> {
    let (model, _) = crate::model_file::load_named(
        &args.model,
        apst_mpc::ControllerConfig::default().ts,
        crate::model_file::DEFAULT_HORIZON,
    )?;
    let omega = omega3(&args.omega)?;
    let form = match args.form {
        FormArg::Integrating => EsoForm::Integrating,
        FormArg::Paper => EsoForm::Paper,
    };
    let config = EsoConfig {
        form,
        gains: GainDesign::Bandwidth { omega },
        pinv_tolerance: args.pinv_tolerance,
        ..EsoConfig::default()
    };
    let observer = Eso::new(&config).context("--omega / --form / --pinv-tolerance")?;
    let amplitude = 0.1 * 3f64.sqrt() * model.dt;
    let delta_d = match (args.delta_d, form) {
        (Some(d), _) => d,
        (None, EsoForm::Integrating) => 2.0 * amplitude,
        (None, EsoForm::Paper) => amplitude,
    };
    let cert: Certificate = observer
        .certificate(delta_d)
        .context("--delta-d must be a finite number ≥ 0")?;
    let gains = observer.gains();
    let radius = observer.channel_spectral_radius();
    let coupling = if form == EsoForm::Integrating {
        1.0
    } else {
        0.0
    };
    let channels = (0..3)
        .map(|i| {
            let n = settle_samples(gains.e1[i], gains.e2[i], coupling);
            ChannelReport {
                name: CHANNELS[i],
                omega: omega[i],
                e1: gains.e1[i],
                e2: gains.e2[i],
                spectral_radius: radius[i],
                settle_samples: n,
                settle_s: n as f64 * model.dt,
            }
        })
        .collect();
    let ca = model.ca();
    let mut cb_at = DMatrix::zeros(model.lifted_dim(), model.input_dim());
    let mut cb = Vec::new();
    let mut zero_input_drift: f64 = 0.0;
    for x in sample_states(&model) {
        let z = model.lift(&x);
        model.input_matrix_at(&z, &mut cb_at);
        cb.push(cb_report(&(&model.c * &cb_at), &x, args.pinv_tolerance)?);
        let at_rest: DVector<f64> = &ca * &z;
        for i in 0..3 {
            zero_input_drift = zero_input_drift.max((at_rest[i] - x[i]).abs());
        }
    }
    Ok(CertifyReport {
        model: args.model.clone(),
        kind: model.kind.name(),
        structure: model.structure().name(),
        input_map: match model.input_map {
            InputMap::Identity => "identity (w = [v, δ])",
            InputMap::SpeedYawRate { .. } => "speed-yaw-rate (w = [v, v tan δ / ℓ])",
            InputMap::RearSpeedYawRate { .. } => {
                "rear-speed-yaw-rate (w = [v cos β, v cos β tan δ / ℓ])"
            }
        },
        lifted_dim: model.lifted_dim(),
        inputs: model.input_dim(),
        dt: model.dt,
        form: match form {
            EsoForm::Integrating => "integrating",
            EsoForm::Paper => "paper",
        },
        channels,
        spectral_radius: cert.spectral_radius,
        lambda_min_s: cert.lambda_min_s,
        lambda_max_s: cert.lambda_max_s,
        lyapunov_residual: cert.residual,
        alpha3: cert.alpha3,
        gamma: cert.gamma,
        lyapunov_decay: cert.lyapunov_decay,
        delta_d,
        delta_d_bounds: match cert.input {
            DisturbanceInput::Increment => "increment",
            DisturbanceInput::Level => "level",
        },
        ultimate_bound: cert.ultimate_bound,
        peak_bound: cert.peak_bound,
        cb,
        zero_input_drift,
    })
}

/// Four significant digits, in scientific notation outside `[1e-3, 1e4)`.
fn num(x: f64) -> String {
    let a = x.abs();
    if x == 0.0 || !x.is_finite() {
        format!("{x}")
    } else if (1e-3..1e4).contains(&a) {
        let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
        format!("{x:.decimals$}")
    } else {
        format!("{x:.3e}")
    }
}

fn vec3(v: &[f64; 3]) -> String {
    format!("({:+.3}, {:+.3}, {:+.3})", v[0], v[1], v[2])
}

fn print_text(r: &CertifyReport) {
    println!(
        "model     {}: {}, {}, L = {}, m = {}, dt = {} s, input map {}",
        r.model.display(),
        r.kind,
        r.structure,
        r.lifted_dim,
        r.inputs,
        r.dt,
        r.input_map
    );
    let form = match r.form {
        "integrating" => "integrating form d̂⁺ = d̂ − E2 e1 (docs/design.md#observer)",
        _ => "paper form d̂⁺ = −E2 e1 (eq. 23)",
    };
    println!("observer  {form}, linear feedback, both poles of each channel at ω");
    println!("          channel      ω        E1        E2   |λ|max   error ÷1000 in");
    for c in &r.channels {
        println!(
            "          {:<7} {:>6.3} {:>9.4} {:>9.4} {:>8.4}   {} samples ({:.2} s)",
            c.name, c.omega, c.e1, c.e2, c.spectral_radius, c.settle_samples, c.settle_s
        );
    }
    println!(
        "stability error system (eq. 24) spectral radius {:.4} < 1: Schur stable",
        r.spectral_radius
    );
    println!(
        "Lyapunov Φᵀ S Φ − S = −I (eq. 27): S ≻ 0, λmin(S) = {}, λmax(S) = {}, \
         residual {:.1e}",
        num(r.lambda_min_s),
        num(r.lambda_max_s),
        r.lyapunov_residual
    );
    println!(
        "ISS       X = eᵀSe (eq. 28): X⁺ − X ≤ −{}‖e‖² + {}‖w‖² (eq. 26), X shrinks by \
         {:.5} per sample",
        num(r.alpha3),
        num(r.gamma),
        r.lyapunov_decay
    );
    let what = if r.delta_d_bounds == "increment" {
        "‖Δd‖ = ‖d(k+1) − d(k)‖"
    } else {
        "‖d‖"
    };
    println!("          for {what} ≤ δ = {}:", num(r.delta_d));
    println!(
        "            ‖[ŷ − y; d̂ − d]‖ ≤ {} ultimately (Theorem 1, Lyapunov bound)",
        num(r.ultimate_bound)
    );
    println!(
        "            ‖[ŷ − y; d̂ − d]‖ ≤ {} from a zero error, and ultimately (impulse-response \
         bound)",
        num(r.peak_bound)
    );
    println!(
        "cancel    u = u_n − (CB)† d̂ (eqs. 29, 41) in model-input space; directions in (X, Y, θ):"
    );
    for c in &r.cb {
        let sv: Vec<String> = c.singular_values.iter().map(|s| num(*s)).collect();
        print!(
            "          at x = {}: σ(CB) = [{}], rank {}",
            vec3(&c.state),
            sv.join(", "),
            c.rank
        );
        match &c.uncancellable {
            Some(n) => println!("; cannot cancel {}", vec3(n)),
            None if c.rank < 3 => {
                let basis: Vec<String> = c.range_basis.iter().map(vec3).collect();
                println!("; cancels only span{{{}}}", basis.join(", "))
            }
            None => println!(),
        }
    }
    println!(
        "          the uncancelled part of d̂ is left to feedback, or to offset-free MPC (d̂ in the \
         prediction)"
    );
    println!(
        "at rest   one-step prediction with w = 0: max |C A φ(x) − x| = {} (ideally 0)",
        num(r.zero_input_drift)
    );
}

/// Runs `kmpc eso`.
pub fn run(args: &EsoArgs) -> Result<()> {
    match &args.command {
        EsoCommand::Certify(a) => {
            let report = certify(a)?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print_text(&report);
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use koopman::linearize::{LinearizationConfig, linearize};

    fn args(model: PathBuf, omega: Vec<f64>, form: FormArg) -> CertifyArgs {
        CertifyArgs {
            model,
            omega,
            form,
            delta_d: None,
            pinv_tolerance: 1e-6,
            json: true,
        }
    }

    fn saved_linearization(dir: &std::path::Path) -> PathBuf {
        let path = dir.join("lin.safetensors");
        let model = linearize(&LinearizationConfig::default()).unwrap();
        crate::model_file::save(&path, &model).unwrap();
        path
    }

    #[test]
    fn certifies_a_linearized_model() {
        let dir = tempfile::tempdir().unwrap();
        let path = saved_linearization(dir.path());
        let r = certify(&args(path, vec![0.7, 0.8, 0.9], FormArg::Integrating)).unwrap();
        assert!((r.spectral_radius - 0.9).abs() < 1e-6);
        assert_eq!(r.channels.len(), 3);
        assert!((r.channels[1].e1 - (1.0 - 1.6)).abs() < 1e-12);
        assert!((r.channels[2].e2 - 0.01).abs() < 1e-12);
        assert!(r.channels[0].settle_samples < r.channels[2].settle_samples);
        assert!(r.lambda_min_s > 0.0 && r.lambda_max_s >= r.lambda_min_s);
        assert!((r.delta_d - 2.0 * 0.1 * 3f64.sqrt() * 0.02).abs() < 1e-15);
        assert!(r.peak_bound > 0.0 && r.peak_bound <= r.ultimate_bound);
        assert_eq!(r.delta_d_bounds, "increment");
        // the linearized bicycle at θ = 0: CB reaches speed (X) and yaw, not sideways (Y)
        assert_eq!(r.cb.len(), 1);
        assert_eq!(r.cb[0].rank, 2);
        let n = r.cb[0].uncancellable.unwrap();
        assert!(n[1] > 0.9, "uncancellable direction {n:?}");
        let json = serde_json::to_value(&r).unwrap();
        assert!(json["ultimate_bound"].as_f64().unwrap() > 0.0);
    }

    #[test]
    fn numbers_print_with_four_significant_digits() {
        assert_eq!(num(6.957_63), "6.958");
        assert_eq!(num(0.017_320_5), "0.01732");
        assert_eq!(num(3321.6), "3322");
        assert_eq!(num(12_345.0), "1.234e4");
        assert_eq!(num(7.1e-15), "7.100e-15");
        assert_eq!(num(0.0), "0");
    }

    #[test]
    fn paper_form_and_bad_arguments() {
        let dir = tempfile::tempdir().unwrap();
        let path = saved_linearization(dir.path());
        let r = certify(&args(path.clone(), vec![0.5], FormArg::Paper)).unwrap();
        assert_eq!(r.form, "paper");
        assert_eq!(r.delta_d_bounds, "level");
        assert!((r.channels[0].e1 + 1.0).abs() < 1e-12);
        let e = format!(
            "{:#}",
            certify(&args(path.clone(), vec![0.5, 0.6], FormArg::Paper)).unwrap_err()
        );
        assert!(e.contains("--omega"), "{e}");
        let e = format!(
            "{:#}",
            certify(&args(path.clone(), vec![1.2], FormArg::Integrating)).unwrap_err()
        );
        assert!(e.contains("omega") && e.contains("(0, 1)"), "{e}");
        let mut a = args(path, vec![0.8], FormArg::Integrating);
        a.delta_d = Some(-1.0);
        assert!(certify(&a).is_err());
        let e = format!(
            "{:#}",
            certify(&args(
                dir.path().join("nope.safetensors"),
                vec![0.8],
                FormArg::Integrating
            ))
            .unwrap_err()
        );
        assert!(e.contains("nope.safetensors"), "{e}");
    }
}
