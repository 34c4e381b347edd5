//! Python exceptions for Rust errors: all derive from `KmpcError`, itself a `ValueError`.
use pyo3::PyErr;
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;

create_exception!(
    _native,
    KmpcError,
    PyValueError,
    "An error reported by the Rust code of koopman-mpc (its message is the Rust error's)."
);
create_exception!(
    _native,
    SimError,
    KmpcError,
    "An error of the `sim` crate (plant, references, data sets)."
);
create_exception!(
    _native,
    ModelError,
    KmpcError,
    "An error of the `koopman` crate (model, fitting, file format)."
);

/// `sim::SimError` → `SimError`.
pub fn sim_err(e: sim::SimError) -> PyErr {
    SimError::new_err(e.to_string())
}

/// `koopman::KoopmanError` → `ModelError`.
pub fn model_err(e: koopman::KoopmanError) -> PyErr {
    ModelError::new_err(e.to_string())
}
