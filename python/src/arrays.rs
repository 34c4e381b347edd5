//! Conversion of array arguments: float64 numpy arrays (or nested sequences) of a checked
//! shape in, numpy arrays out. Every error names the argument.
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{
    IntoPyArray, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// One expected dimension: a fixed size or any size.
#[derive(Debug, Clone, Copy)]
pub enum Dim {
    /// Exactly this many.
    Is(usize),
    /// Any number (named in the message, e.g. `N`).
    Any(&'static str),
}

fn describe(shape: &[Dim]) -> String {
    let parts: Vec<String> = shape
        .iter()
        .map(|d| match d {
            Dim::Is(n) => n.to_string(),
            Dim::Any(name) => (*name).to_string(),
        })
        .collect();
    if parts.len() == 1 {
        format!("({},)", parts[0])
    } else {
        format!("({})", parts.join(", "))
    }
}

fn shape_text(shape: &[usize]) -> String {
    if shape.len() == 1 {
        format!("({},)", shape[0])
    } else {
        let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        format!("({})", parts.join(", "))
    }
}

/// A checked float64 array: its data in row-major (C) order and its shape.
#[derive(Debug, Clone)]
pub struct Array {
    /// Values, row-major.
    pub data: Vec<f64>,
    /// Shape.
    pub shape: Vec<usize>,
}

/// Reads `obj` as a float64 array of shape `expected` with finite values.
///
/// A numpy array must have dtype float64 (no silent casts); lists and tuples are converted
/// with `numpy.asarray(obj, dtype=float64)`.
pub fn array_arg(obj: &Bound<'_, PyAny>, name: &str, expected: &[Dim]) -> PyResult<Array> {
    let want = describe(expected);
    let arr: PyReadonlyArrayDyn<'_, f64> = if let Ok(untyped) = obj.cast::<PyUntypedArray>() {
        match obj.extract::<PyReadonlyArrayDyn<'_, f64>>() {
            Ok(a) => a,
            Err(_) => {
                return Err(PyValueError::new_err(format!(
                    "argument `{name}`: expected a float64 array of shape {want}, got dtype {} \
                     (convert with .astype(numpy.float64))",
                    untyped.dtype()
                )));
            }
        }
    } else {
        asarray_f64(obj, name, &format!("a float64 array of shape {want}"))?.readonly()
    };
    let shape = arr.shape().to_vec();
    let matches = shape.len() == expected.len()
        && shape.iter().zip(expected).all(|(s, d)| match d {
            Dim::Is(n) => s == n,
            Dim::Any(_) => true,
        });
    if !matches {
        return Err(PyValueError::new_err(format!(
            "argument `{name}`: expected shape {want}, got {}",
            shape_text(&shape)
        )));
    }
    let view = arr.as_array();
    let data: Vec<f64> = view.iter().copied().collect();
    if let Some(p) = data.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "argument `{name}`: non-finite value at flat index {p}"
        )));
    }
    Ok(Array { data, shape })
}

/// `numpy.asarray(obj, dtype=float64)` (lists, tuples, scalars); when that fails the error
/// names the argument and says what it should be (`expected`, e.g. "a float or a float array").
pub fn asarray_f64<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    expected: &str,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let np = obj.py().import("numpy")?;
    let converted = np
        .getattr("asarray")?
        .call1((obj, np.getattr("float64")?))
        .map_err(|e| {
            PyValueError::new_err(format!("argument `{name}`: expected {expected}: {e}"))
        })?;
    converted
        .cast_into::<PyArrayDyn<f64>>()
        .map_err(|_| PyValueError::new_err(format!("argument `{name}`: expected {expected}")))
}

/// A numpy array of `shape` holding `data` (row-major).
pub fn to_numpy<'py>(
    py: Python<'py>,
    data: Vec<f64>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let arr = ArrayD::from_shape_vec(IxDyn(shape), data)
        .map_err(|e| PyValueError::new_err(format!("internal shape error: {e}")))?;
    Ok(arr.into_pyarray(py))
}

/// Reads a float scalar argument, finite.
pub fn finite_arg(value: f64, name: &str) -> PyResult<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(PyValueError::new_err(format!(
            "argument `{name}`: must be finite, got {value}"
        )))
    }
}
