//! The one table from `env_core::Error` to the Python exception tree, and the one helper
//! that runs Rust work with the GIL released, maps its errors and turns panics into
//! `VortexGymError` (no panic crosses the FFI boundary as anything else).
//!
//! The exception classes are defined in Python (`vortex_gym/exceptions.py`, where each
//! also derives from the matching built-in: `ConfigError` is a `ValueError`, ...) and
//! imported here with `import_exception!`. [`register`] imports every class once, fallibly,
//! when `_core` is initialised, so the lazy lookups behind `new_err` cannot fail (and so
//! cannot panic) afterwards.

use pyo3::prelude::*;
use pyo3::types::PyType;
use pyo3::{PyErr, import_exception};
use std::panic::{AssertUnwindSafe, catch_unwind};

/// The Python module that defines the exception classes.
const MODULE: &str = "vortex_gym.exceptions";

import_exception!(vortex_gym.exceptions, VortexGymError);
import_exception!(vortex_gym.exceptions, ConfigError);
import_exception!(vortex_gym.exceptions, UnknownArgumentError);
import_exception!(vortex_gym.exceptions, ConfigFileError);
import_exception!(vortex_gym.exceptions, ActionError);
import_exception!(vortex_gym.exceptions, EpisodeError);
import_exception!(vortex_gym.exceptions, NumericalError);
import_exception!(vortex_gym.exceptions, ServerError);

/// The error table: every `env_core::Error` variant to its exception class.
pub fn to_py(err: env_core::Error) -> PyErr {
    use env_core::Error as E;
    let msg = err.to_string();
    match err {
        E::Config { .. } | E::Parse { .. } => ConfigError::new_err(msg),
        E::Io { path, .. } => ConfigFileError::new_err((msg, path)),
        E::Action { .. } => ActionError::new_err(msg),
        E::EpisodeFinished { .. } => EpisodeError::new_err(msg),
        E::Numerical { .. } => NumericalError::new_err(msg),
        _ => VortexGymError::new_err(msg),
    }
}

/// Runs `f` with the GIL released, mapping its error through [`to_py`] and a panic to
/// `VortexGymError` ("internal error", a bug to report).
pub fn detached<T, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    T: Send,
    F: FnOnce() -> env_core::Result<T> + Send,
{
    py.detach(|| catch_unwind(AssertUnwindSafe(f))).map_err(panic_to_py)?.map_err(to_py)
}

/// Runs `f` holding the GIL (for short work that builds Python objects), with the same
/// panic guard as [`detached`].
pub fn guarded<T, F>(f: F) -> PyResult<T>
where
    F: FnOnce() -> PyResult<T>,
{
    catch_unwind(AssertUnwindSafe(f)).map_err(panic_to_py)?
}

fn panic_to_py(payload: Box<dyn std::any::Any + Send>) -> PyErr {
    let what = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into());
    VortexGymError::new_err(format!("internal error in the Rust core (please report): {what}"))
}

/// Reads an imported exception class (from the cache once [`register`] has run).
type ClassOf = fn(Python<'_>) -> Bound<'_, PyType>;

/// Imports every exception class from [`MODULE`] (an error, not a panic, if one is missing)
/// and re-exports it from `_core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let module = py.import(MODULE)?;
    let classes: [(&str, ClassOf); 8] = [
        ("VortexGymError", |py| py.get_type::<VortexGymError>()),
        ("ConfigError", |py| py.get_type::<ConfigError>()),
        ("UnknownArgumentError", |py| py.get_type::<UnknownArgumentError>()),
        ("ConfigFileError", |py| py.get_type::<ConfigFileError>()),
        ("ActionError", |py| py.get_type::<ActionError>()),
        ("EpisodeError", |py| py.get_type::<EpisodeError>()),
        ("NumericalError", |py| py.get_type::<NumericalError>()),
        ("ServerError", |py| py.get_type::<ServerError>()),
    ];
    for (name, get) in classes {
        // Checked first, so `get` (whose failure would panic) only reads the cache.
        module.getattr(name)?.cast_into::<PyType>()?;
        m.add(name, get(py))?;
    }
    Ok(())
}
