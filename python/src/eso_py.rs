//! `koopman_mpc.eso`: the extended state observer of the `eso` crate (paper §3,
//! docs/design.md#observer) and the input compensator `u_d = (CB)† d̂` (eq. 29).
use crate::arrays::{Dim, array_arg, finite_arg, to_numpy};
use crate::config::{config_arg, to_python};
use crate::errors::KmpcError;
use crate::sim_py::state_arg;
use eso::{Compensator, EsoConfig, EsoStatus};
use nalgebra::{DMatrix, Vector3};
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Mutex;

/// A numpy array returned to Python.
type NdArray<'py> = Bound<'py, PyArrayDyn<f64>>;

fn eso_err(e: eso::EsoError) -> PyErr {
    EsoError::new_err(e.to_string())
}

pyo3::create_exception!(
    _native,
    EsoError,
    KmpcError,
    "An error of the `eso` crate (observer, certificate, compensator)."
);

/// The extended state observer (`eso::Eso`) of the three output channels X, Y, θ.
#[pyclass(module = "koopman_mpc._native", name = "Eso")]
pub struct PyEso {
    inner: Mutex<eso::Eso>,
}

impl PyEso {
    fn lock(&self) -> std::sync::MutexGuard<'_, eso::Eso> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }
}

fn vec3_to_numpy<'py>(py: Python<'py>, v: &Vector3<f64>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    to_numpy(py, v.as_slice().to_vec(), &[3])
}

#[pymethods]
impl PyEso {
    /// `Eso(config=None)`: an `EsoConfig` dict or TOML text (`form`, `gains`, `feedback`,
    /// `pinv_tolerance`); default: integrating form, both poles of each channel at 0.8.
    #[new]
    #[pyo3(signature = (config=None))]
    fn new(config: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let config: EsoConfig = config_arg(config, "config")?;
        let inner = eso::Eso::new(&config).map_err(eso_err)?;
        Ok(Self {
            inner: Mutex::new(inner),
        })
    }

    /// The paper's preset (eq. 23, both poles at ω = 1/2).
    #[staticmethod]
    fn paper() -> PyResult<Self> {
        let inner = eso::Eso::new(&EsoConfig::paper()).map_err(eso_err)?;
        Ok(Self {
            inner: Mutex::new(inner),
        })
    }

    /// Restarts at `ŷ = y0` (3,), `d̂ = 0`.
    fn reset(&self, y0: &Bound<'_, PyAny>) -> PyResult<()> {
        let y0 = state_arg(y0, "y0")?;
        self.lock().reset(&y0);
        Ok(())
    }

    /// One sample with the measured output `y` (3,) and the model's one-step prediction
    /// `y_nominal_next = C(A φ(y) + B w)` (3,). Returns True when the sample was used; a
    /// non-finite argument is rejected (False) and the state kept.
    fn update(
        &self,
        y_measured: &Bound<'_, PyAny>,
        y_nominal_next: &Bound<'_, PyAny>,
    ) -> PyResult<bool> {
        // non-finite values are the observer's business (a rejected sample), not a ValueError
        let read = |obj: &Bound<'_, PyAny>, name: &str| -> PyResult<Vector3<f64>> {
            let np = obj.py().import("numpy")?;
            let a = np
                .getattr("asarray")?
                .call1((obj, np.getattr("float64")?))?;
            let shape: Vec<usize> = a.getattr("shape")?.extract()?;
            if shape != [3] {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "argument `{name}`: expected shape (3,), got {shape:?}"
                )));
            }
            let v: Vec<f64> = a.call_method0("tolist")?.extract()?;
            Ok(Vector3::new(v[0], v[1], v[2]))
        };
        let y = read(y_measured, "y_measured")?;
        let yn = read(y_nominal_next, "y_nominal_next")?;
        Ok(matches!(self.lock().update(&y, &yn), EsoStatus::Accepted))
    }

    /// `d̂` (3,): the disturbance estimate for the next step.
    #[getter]
    fn disturbance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        vec3_to_numpy(py, self.lock().disturbance())
    }

    /// `ŷ` (3,): the estimate of the next output.
    #[getter]
    fn estimate<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        vec3_to_numpy(py, self.lock().estimate())
    }

    /// `(E1, E2)` per channel, arrays (3,).
    #[getter]
    fn gains<'py>(&self, py: Python<'py>) -> PyResult<(NdArray<'py>, NdArray<'py>)> {
        let g = *self.lock().gains();
        Ok((vec3_to_numpy(py, &g.e1)?, vec3_to_numpy(py, &g.e2)?))
    }

    /// The configuration as a dict.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, self.lock().config())
    }

    /// Samples rejected so far.
    #[getter]
    fn rejected_count(&self) -> u64 {
        self.lock().rejected_count()
    }

    /// Spectral radius of the error matrix `Φ` (eq. 24).
    #[getter]
    fn spectral_radius(&self) -> f64 {
        self.lock().spectral_radius()
    }

    /// `Φ` (6, 6) of the error system (eq. 24).
    fn error_matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let m = self.lock().error_matrix();
        let data: Vec<f64> = (0..6)
            .flat_map(|i| (0..6).map(move |j| (i, j)))
            .map(|(i, j)| m[(i, j)])
            .collect();
        to_numpy(py, data, &[6, 6])
    }

    /// Theorem 1's certificate for a bound on the disturbance change (integrating form) or
    /// level (paper form): a dict with `S`, `spectral_radius`, `lambda_min_s`, `ultimate_bound`, ….
    fn certificate<'py>(
        &self,
        py: Python<'py>,
        delta_d_bound: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let delta = finite_arg(delta_d_bound, "delta_d_bound")?;
        let c = self.lock().certificate(delta).map_err(eso_err)?;
        let d = PyDict::new(py);
        let mat = |m: &DMatrix<f64>| {
            let data: Vec<f64> = (0..m.nrows())
                .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
                .collect();
            to_numpy(py, data, &[m.nrows(), m.ncols()])
        };
        d.set_item("phi", mat(&c.phi)?)?;
        d.set_item("S", mat(&c.s)?)?;
        d.set_item("D", mat(&c.d)?)?;
        d.set_item("spectral_radius", c.spectral_radius)?;
        d.set_item("residual", c.residual)?;
        d.set_item("lambda_min_s", c.lambda_min_s)?;
        d.set_item("lambda_max_s", c.lambda_max_s)?;
        d.set_item("lambda_min_d", c.lambda_min_d)?;
        d.set_item("alpha3", c.alpha3)?;
        d.set_item("gamma", c.gamma)?;
        d.set_item("lyapunov_decay", c.lyapunov_decay)?;
        d.set_item("delta_d_bound", c.delta_d_bound)?;
        d.set_item("level", c.level)?;
        d.set_item("ultimate_bound", c.ultimate_bound)?;
        d.set_item("peak_bound", c.peak_bound)?;
        Ok(d)
    }
}

/// `u_d = (CB)† d̂` (eq. 29) with an SVD pseudo-inverse (`eso::Compensator`).
#[pyclass(module = "koopman_mpc._native", name = "Compensator")]
pub struct PyCompensator {
    inner: Mutex<Compensator>,
}

#[pymethods]
impl PyCompensator {
    /// `Compensator(cb, tolerance=1e-6)` with `CB` (3, m).
    #[new]
    #[pyo3(signature = (cb, tolerance=1e-6))]
    fn new(cb: &Bound<'_, PyAny>, tolerance: f64) -> PyResult<Self> {
        let a = array_arg(cb, "cb", &[Dim::Is(3), Dim::Any("m")])?;
        let m = DMatrix::from_row_slice(3, a.shape[1], &a.data);
        let inner = Compensator::new(&m, tolerance).map_err(eso_err)?;
        Ok(Self {
            inner: Mutex::new(inner),
        })
    }

    /// Replaces `CB` (the bilinear model's `C B_k`), same shape.
    fn update(&self, cb: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let m = inner.input_dim();
        let a = array_arg(cb, "cb", &[Dim::Is(3), Dim::Is(m)])?;
        inner
            .update(&DMatrix::from_row_slice(3, m, &a.data))
            .map_err(eso_err)
    }

    /// `u_d = (CB)† d̂` (m,) for `d̂` (3,).
    fn compensation<'py>(
        &self,
        py: Python<'py>,
        d_hat: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let d = state_arg(d_hat, "d_hat")?;
        let u = self
            .inner
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .compensation(&d);
        let n = u.len();
        to_numpy(py, u.as_slice().to_vec(), &[n])
    }

    /// The part of `d̂` that the compensation cancels (its projection on `range(CB)`).
    fn cancelled<'py>(
        &self,
        py: Python<'py>,
        d_hat: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let d = state_arg(d_hat, "d_hat")?;
        let c = self
            .inner
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .cancelled(&d);
        vec3_to_numpy(py, &c)
    }

    /// Rank of `CB` at the tolerance.
    #[getter]
    fn rank(&self) -> usize {
        self.inner.lock().unwrap_or_else(|p| p.into_inner()).rank()
    }
}

/// Registers the ESO classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("EsoError", m.py().get_type::<EsoError>())?;
    m.add_class::<PyEso>()?;
    m.add_class::<PyCompensator>()?;
    Ok(())
}
