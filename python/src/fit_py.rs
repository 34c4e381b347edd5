//! Model making and scoring: EDMD fitting (paper eqs. 5–8), the local linearization, and the
//! open-loop accuracy of Table 3 (`koopman::eval`).
use crate::arrays::finite_arg;
use crate::config::{config_arg, parse_config, to_python};
use crate::errors::model_err;
use crate::model_py::PyKoopmanModel;
use crate::sim_py::{dataset_from_dict, input_arg, state_arg};
use koopman::edmd::EdmdConfig;
use koopman::linearize::LinearizationConfig;
use pyo3::prelude::*;
use sim::BicycleParams;

/// `fit_edmd(data, config=None, observables_from=None)`: EDMD on a data set dict
/// (`x` (N, S+1, 3), `u` (N, S, 2), `dt`). `config` is an `EdmdConfig` dict or TOML text
/// (`dictionary`, `structure`, `input_map`, `regressors`, `output`, `ridge`, `rcond`, `threads`).
/// With `observables_from` (a model), its lift (e.g. a trained encoder) is kept and only the
/// matrices are fitted.
#[pyfunction]
#[pyo3(signature = (data, config=None, observables_from=None))]
pub fn fit_edmd(
    py: Python<'_>,
    data: &Bound<'_, PyAny>,
    config: Option<&Bound<'_, PyAny>>,
    observables_from: Option<&Bound<'_, PyKoopmanModel>>,
) -> PyResult<PyKoopmanModel> {
    let config: EdmdConfig = config_arg(config, "config")?;
    let data = dataset_from_dict(data, "data")?;
    let obs = observables_from.map(|m| m.get().model.observables.clone());
    let model = py
        .detach(|| match obs {
            Some(o) => koopman::edmd::fit_observables(&config, o, &data),
            None => koopman::edmd::fit(&config, &data),
        })
        .map_err(model_err)?;
    Ok(PyKoopmanModel { model })
}

/// `linearize(x0=(0,0,0), u0=(0.7,0), dt=0.02, params=None, input_map=False)`: the local
/// linearization of the nominal bicycle (Table 3's first row), `z = [X, Y, θ, 1]`.
#[pyfunction]
#[pyo3(signature = (x0=None, u0=None, dt=0.02, params=None, input_map=false))]
pub fn linearize(
    x0: Option<&Bound<'_, PyAny>>,
    u0: Option<&Bound<'_, PyAny>>,
    dt: f64,
    params: Option<&Bound<'_, PyAny>>,
    input_map: bool,
) -> PyResult<PyKoopmanModel> {
    let mut c = LinearizationConfig::default();
    if let Some(x0) = x0.filter(|v| !v.is_none()) {
        c.x0 = state_arg(x0, "x0")?;
    }
    if let Some(u0) = u0.filter(|v| !v.is_none()) {
        c.u0 = input_arg(u0, "u0")?;
    }
    c.dt = finite_arg(dt, "dt")?;
    if let Some(p) = params.filter(|v| !v.is_none()) {
        c.params = parse_config::<BicycleParams>(p, "params")?;
    }
    c.input_map = input_map;
    let model = koopman::linearize::linearize(&c).map_err(model_err)?;
    Ok(PyKoopmanModel { model })
}

/// `evaluate(model, data, horizon=None, short_horizon=25, threads=2)`: open-loop RMSE of
/// `[X, Y, θ]` from each trajectory's first state over `horizon` steps (default: all) and over
/// the first `short_horizon` (Table 3's metric is the heading's). Returns a dict.
#[pyfunction]
#[pyo3(signature = (model, data, horizon=None, short_horizon=25, threads=2))]
pub fn evaluate<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyKoopmanModel>,
    data: &Bound<'py, PyAny>,
    horizon: Option<usize>,
    short_horizon: usize,
    threads: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let data = dataset_from_dict(data, "data")?;
    let horizon = horizon.unwrap_or(data.steps);
    let m = &model.get().model;
    let metrics = py
        .detach(|| koopman::eval::evaluate(m, &data, horizon, short_horizon, threads.max(1)))
        .map_err(model_err)?;
    to_python(py, &metrics)
}

/// The default EDMD configuration as a dict.
#[pyfunction]
pub fn default_edmd_config(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    to_python(py, &EdmdConfig::default())
}

/// Registers the functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(fit_edmd, m)?)?;
    m.add_function(wrap_pyfunction!(linearize, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(default_edmd_config, m)?)?;
    Ok(())
}
