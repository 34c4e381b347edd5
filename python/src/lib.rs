//! # koopman_mpc_native — the Python extension of koopman-mpc
//!
//! The same Rust code the daemon runs, behind numpy arrays: the plant, references and data sets
//! of the `sim` crate, and the lifted models of the `koopman` crate. The Python package
//! `koopman_mpc` (python/koopman_mpc) wraps this module (`koopman_mpc._native`).
//!
//! Conventions: arrays are float64 with checked shapes (a wrong shape or dtype raises a
//! `ValueError` naming the argument); configurations are dicts or TOML text deserialized into
//! the Rust config structs (unknown keys are errors); Rust errors raise `KmpcError` (a
//! `ValueError`) subclasses carrying the Rust message.
#![warn(missing_docs)]

mod arrays;
mod config;
mod errors;
mod eso_py;
mod fit_py;
mod model_py;
mod mpc_py;
mod sim_py;

use pyo3::prelude::*;

/// The native module `koopman_mpc._native`.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("KmpcError", py.get_type::<errors::KmpcError>())?;
    m.add("SimError", py.get_type::<errors::SimError>())?;
    m.add("ModelError", py.get_type::<errors::ModelError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    sim_py::register(m)?;
    model_py::register(m)?;
    fit_py::register(m)?;
    eso_py::register(m)?;
    mpc_py::register(m)?;
    Ok(())
}
