//! `koopman_mpc.mpc`: the APST-MPC controller of the `apst_mpc` crate (paper §4,
//! docs/design.md#mpc) and its closed-loop runner on the simulated plant.
use crate::arrays::{Dim, array_arg, to_numpy};
use crate::config::{config_arg, to_python};
use crate::errors::KmpcError;
use crate::model_py::PyKoopmanModel;
use crate::sim_py::{reference_trajectory, state_arg};
use apst_mpc::{Controller, ControllerConfig, RunConfig};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sim::{DisturbanceConfig, Input, PlantConfig, ReferencePoint, State};
use std::sync::Mutex;

pyo3::create_exception!(
    _native,
    MpcError,
    KmpcError,
    "An error of the `apst_mpc` crate (controller configuration, model, reference)."
);

fn mpc_err(e: apst_mpc::MpcError) -> PyErr {
    MpcError::new_err(e.to_string())
}

/// A configuration: `None` (periodic MPC), a preset name (`"mpc"`, `"apst:EPS"`,
/// `"eso-apst:EPS"`, `"mpc-no-observer"`, `"apst-no-observer:EPS"`, `"paper:EPS"`), a dict or
/// TOML text of `ControllerConfig`.
fn controller_config(obj: Option<&Bound<'_, PyAny>>) -> PyResult<ControllerConfig> {
    if let Some(o) = obj.filter(|o| !o.is_none())
        && let Ok(text) = o.extract::<String>()
        && !text.contains('=')
        && !text.contains('[')
    {
        let (name, eps) = match text.split_once(':') {
            Some((n, e)) => {
                let eps: f64 = e.trim().parse().map_err(|_| {
                    PyValueError::new_err(format!(
                        "argument `config`: `{e}` in `{text}` is not a number"
                    ))
                })?;
                (n.trim(), eps)
            }
            None => (text.trim(), 0.6),
        };
        return match name {
            "mpc" => Ok(ControllerConfig::mpc()),
            "apst" => Ok(ControllerConfig::apst(eps)),
            "eso-apst" => Ok(ControllerConfig::eso_apst(eps)),
            "mpc-no-observer" => Ok(ControllerConfig::mpc_without_observer()),
            "apst-no-observer" => Ok(ControllerConfig::apst_without_observer(eps)),
            "paper" => Ok(ControllerConfig::paper(eps)),
            other => Err(PyValueError::new_err(format!(
                "argument `config`: unknown preset `{other}` (allowed: mpc, apst:EPS, eso-apst:EPS, mpc-no-observer, apst-no-observer:EPS, paper:EPS, or a dict / TOML text)"
            ))),
        };
    }
    config_arg(obj, "config")
}

/// Periodic MPC or APST-MPC on a lifted model (`apst_mpc::Controller`).
#[pyclass(module = "koopman_mpc._native", name = "Controller", unsendable)]
pub struct PyController {
    inner: Mutex<Controller>,
}

#[pymethods]
impl PyController {
    /// `Controller(model, config=None)`; the model's `dt` must equal the config's `ts`.
    #[new]
    #[pyo3(signature = (model, config=None))]
    fn new(model: &Bound<'_, PyKoopmanModel>, config: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let config = controller_config(config)?;
        let c = Controller::new(config, model.get().model.clone()).map_err(mpc_err)?;
        Ok(Self {
            inner: Mutex::new(c),
        })
    }

    /// One control step at sample `k` from the measured state `x` (3,) with the reference
    /// window `x_r` (K, 3), `u_r` (K, 2) from sample `k` on (K ≥ 1; shorter than `N0 + 1` holds
    /// the last point). Returns the step report as a dict (`u`, `solved`, `trigger`, `horizon`,
    /// `solve_time`, `cost`, `disturbance`, …; `feedback_gain_time`, the part of `solve_time`
    /// that computed the feedback gains, only where it is not 0).
    fn step<'py>(
        &self,
        py: Python<'py>,
        k: usize,
        x: &Bound<'py, PyAny>,
        x_r: &Bound<'py, PyAny>,
        u_r: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let x = state_arg(x, "x")?;
        let xr = array_arg(x_r, "x_r", &[Dim::Any("K"), Dim::Is(3)])?;
        let n = xr.shape[0];
        let ur = array_arg(u_r, "u_r", &[Dim::Is(n), Dim::Is(2)])?;
        let dt = self
            .inner
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .config()
            .ts;
        let window: Vec<ReferencePoint> = (0..n)
            .map(|i| ReferencePoint {
                t: (k + i) as f64 * dt,
                state: State::new(xr.data[3 * i], xr.data[3 * i + 1], xr.data[3 * i + 2]),
                input: Input::new(ur.data[2 * i], ur.data[2 * i + 1]),
                curvature: 0.0,
            })
            .collect();
        let report = self
            .inner
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .step(k, &x, &window)
            .map_err(mpc_err)?;
        to_python(py, &report)
    }

    /// Forgets the plan, the observer and the schedule.
    fn reset(&self) {
        self.inner.lock().unwrap_or_else(|p| p.into_inner()).reset();
    }

    /// The horizon the next solve will use.
    #[getter]
    fn horizon(&self) -> usize {
        self.inner
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .horizon()
    }

    /// The configuration as a dict.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(
            py,
            self.inner
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .config(),
        )
    }
}

/// `run_closed_loop(model, reference="circle", config=None, run=None, plant=None,
/// disturbance=None)`: the controller on the simulated plant (`apst_mpc::run_closed_loop`).
/// `run` is a `RunConfig` dict (`steps`, `initial_state`, `settle_time`). Returns `metrics`
/// (dict) and per-step arrays `t`, `state`, `reference`, `error`, `u`, `solved`, `horizon`,
/// `solve_time` (the optimization and the feedback gains), `optimization_time` and
/// `feedback_gain_time` (its two parts).
#[pyfunction]
#[pyo3(signature = (model, reference=None, config=None, run=None, plant=None, disturbance=None))]
pub fn run_closed_loop<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyKoopmanModel>,
    reference: Option<&Bound<'py, PyAny>>,
    config: Option<&Bound<'py, PyAny>>,
    run: Option<&Bound<'py, PyAny>>,
    plant: Option<&Bound<'py, PyAny>>,
    disturbance: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let config = controller_config(config)?;
    let run: RunConfig = config_arg(run, "run")?;
    let plant_cfg: PlantConfig = config_arg(plant, "plant")?;
    let dist: DisturbanceConfig = config_arg(disturbance, "disturbance")?;
    let ts = config.ts;
    let duration = (run.steps + config.horizon + 1) as f64 * ts;
    let trajectory = match reference {
        Some(r) if !r.is_none() => reference_trajectory(r, ts, duration, None, None)?,
        _ => reference_trajectory(
            &"circle".into_pyobject(py)?.into_any(),
            ts,
            duration,
            None,
            None,
        )?,
    };
    let d = dist.build().map_err(crate::errors::sim_err)?;
    let plant = sim::Plant::new(plant_cfg, ts)
        .map_err(crate::errors::sim_err)?
        .with_disturbance(d);
    let mut controller = Controller::new(config, model.get().model.clone()).map_err(mpc_err)?;
    let result = py
        .detach(|| apst_mpc::run_closed_loop(&plant, &trajectory, &mut controller, &run))
        .map_err(mpc_err)?;
    let n = result.records.len();
    let out = PyDict::new(py);
    let col = |f: &dyn Fn(&apst_mpc::StepRecord) -> Vec<f64>,
               width: usize|
     -> PyResult<Bound<'py, numpy::PyArrayDyn<f64>>> {
        let data: Vec<f64> = result.records.iter().flat_map(f).collect();
        if width == 1 {
            to_numpy(py, data, &[n])
        } else {
            to_numpy(py, data, &[n, width])
        }
    };
    out.set_item("t", col(&|r| vec![r.t], 1)?)?;
    out.set_item("state", col(&|r| r.state.to_vec(), 3)?)?;
    out.set_item("reference", col(&|r| r.reference.to_vec(), 3)?)?;
    out.set_item("error", col(&|r| r.error.to_vec(), 3)?)?;
    out.set_item("u", col(&|r| r.report.u.to_vec(), 2)?)?;
    out.set_item(
        "solved",
        col(&|r| vec![if r.report.solved { 1.0 } else { 0.0 }], 1)?,
    )?;
    out.set_item("horizon", col(&|r| vec![r.report.horizon as f64], 1)?)?;
    out.set_item("solve_time", col(&|r| vec![r.report.solve_time], 1)?)?;
    out.set_item(
        "optimization_time",
        col(&|r| vec![r.report.optimization_time()], 1)?,
    )?;
    out.set_item(
        "feedback_gain_time",
        col(&|r| vec![r.report.feedback_gain_time], 1)?,
    )?;
    out.set_item(
        "final_state",
        to_numpy(py, result.final_state.to_vec(), &[3])?,
    )?;
    out.set_item("metrics", to_python(py, &result.metrics)?)?;
    Ok(out)
}

/// Registers the MPC classes and functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("MpcError", m.py().get_type::<MpcError>())?;
    m.add_class::<PyController>()?;
    m.add_function(wrap_pyfunction!(run_closed_loop, m)?)?;
    Ok(())
}
