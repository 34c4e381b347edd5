//! The options of `kmpc model fit | eval` and `kmpc import` for a robot's own log (`koopman::robot_logs`):
//! reconstruct the actuators' values from the commands sent, and smooth the noisy poses
//! before a fit.
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use koopman::robot_logs::{ActuationModel, Smoother, reconstruct_actuators, smooth_poses};
use sim::Dataset;
use sim::actuators::ActuatorConfig;

/// A named actuation model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ActuationArg {
    /// The commands are the inputs (nothing reconstructed).
    None,
    /// The simulated robot's preset `realistic`: d = 1 step, τ = (0.2, 0.1) s, rates (2 m/s², 2 rad/s).
    Realistic,
}

/// How the inputs of a log are turned into the actuators' values (fit and eval alike).
#[derive(Debug, Args, Default, Clone)]
pub struct ActuationArgs {
    /// Replay the commands sent through this actuation model and use the actuators' values
    /// that acted as the model's input (a log holding commands, not actuator states).
    /// --command-delay, --actuator-lag and --actuator-rate replace its parts.
    #[arg(long, value_enum)]
    pub actuation: Option<ActuationArg>,
    /// Command delay d (steps, 0..=5) of the actuation model.
    #[arg(long, allow_hyphen_values = true)]
    pub command_delay: Option<i64>,
    /// Actuator lags τ_v,τ_δ (s, each in [0, 10]) of the actuation model.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub actuator_lag: Option<Vec<f64>>,
    /// Actuator rate limits (m/s², rad/s, each in (0, 1000]) of the actuation model.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub actuator_rate: Option<Vec<f64>>,
}

fn pair(name: &str, v: &[f64]) -> Result<[f64; 2]> {
    <[f64; 2]>::try_from(v)
        .map_err(|_| anyhow::anyhow!("--{name} needs 2 comma-separated numbers, got {}", v.len()))
}

impl ActuationArgs {
    /// The actuation model these options name (the identity without any).
    pub fn model(&self) -> Result<ActuationModel> {
        let mut m = match self.actuation {
            None | Some(ActuationArg::None) => ActuationModel::default(),
            Some(ActuationArg::Realistic) => ActuationModel::realistic(),
        };
        if let Some(d) = self.command_delay {
            if !(0..=sim::delay::MAX_DELAY as i64).contains(&d) {
                bail!("--command-delay must be in 0..=5 steps (got {d})");
            }
            m.delay = d as usize;
        }
        if let Some(v) = &self.actuator_lag {
            m.actuators.time_constant = pair("actuator-lag", v)?;
        }
        if let Some(v) = &self.actuator_rate {
            m.actuators = ActuatorConfig {
                rate_limit: Some(pair("actuator-rate", v)?),
                ..m.actuators
            };
        }
        m.validate().map_err(|e| {
            anyhow::anyhow!("{e} (from --actuation, --actuator-lag or --actuator-rate)")
        })?;
        Ok(m)
    }

    /// `data` with its commands replaced by the actuators' values (unchanged without a model).
    pub fn apply(&self, data: Dataset) -> Result<Dataset> {
        let m = self.model()?;
        if m.is_identity() {
            return Ok(data);
        }
        reconstruct_actuators(&m, &data).context("reconstructing the actuators' values")
    }

    /// The model in words, for the model file's provenance.
    pub fn describe(&self) -> Result<String> {
        let m = self.model()?;
        Ok(if m.is_identity() {
            "none".into()
        } else {
            format!(
                "delay {} steps, lag {:?} s, rate {:?}",
                m.delay, m.actuators.time_constant, m.actuators.rate_limit
            )
        })
    }
}

/// `--smooth` and `--smooth-order` of `kmpc model fit`.
#[derive(Debug, Args, Default, Clone)]
pub struct SmoothArgs {
    /// Smooth each trajectory's measured poses before the fit with a Savitzky-Golay filter of
    /// this window (odd, 3..=101 samples; non-causal, an offline fit's way around the bias of
    /// least squares on noisy poses).
    #[arg(long, allow_hyphen_values = true)]
    pub smooth: Option<i64>,
    /// Degree of the smoother's local polynomial (below the window minus 1).
    #[arg(long, default_value_t = 3, requires = "smooth")]
    pub smooth_order: usize,
}

impl SmoothArgs {
    /// The smoother these options name, if any.
    pub fn smoother(&self) -> Result<Option<Smoother>> {
        let Some(w) = self.smooth else {
            return Ok(None);
        };
        if !(3..=101).contains(&w) || w % 2 == 0 {
            bail!("--smooth must be an odd window of 3..=101 samples (got {w})");
        }
        let s = Smoother {
            half_width: (w as usize - 1) / 2,
            order: self.smooth_order,
        };
        s.validate()
            .map_err(|e| anyhow::anyhow!("--smooth-order {}: {e}", self.smooth_order))?;
        Ok(Some(s))
    }

    /// `data` with smoothed poses (unchanged without `--smooth`).
    pub fn apply(&self, data: Dataset) -> Result<Dataset> {
        match self.smoother()? {
            None => Ok(data),
            Some(s) => smooth_poses(&s, &data).context("smoothing the poses (--smooth)"),
        }
    }
}
