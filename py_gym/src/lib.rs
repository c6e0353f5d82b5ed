//! `vortex_gym._core`: the native module of the Python package `vortex_gym`.
//!
//! Thin bindings over `env_core` and `baselines`, one file per core module (`env`,
//! `batch`, `baselines`), one error table (`error`); `serve` runs the `env_server` crate's
//! server. The bindings translate types and
//! release the GIL; they never compute physics.

mod baselines;
mod batch;
mod config;
mod env;
mod error;
mod serve;

use pyo3::prelude::*;

/// The native module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    error::register(m)?;
    m.add_class::<env::PyEnv>()?;
    m.add_class::<batch::PyBatch>()?;
    m.add_class::<baselines::PyPolicy>()?;
    m.add_function(wrap_pyfunction!(baselines::formation_tables, m)?)?;
    m.add_function(wrap_pyfunction!(serve::serve, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
