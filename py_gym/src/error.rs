//! The one table from `env_core::Error` to the Python exception tree, and the one helper
//! that runs Rust work with the GIL released, maps its errors and turns panics into
//! `VortexGymError` (no panic crosses the FFI boundary as anything else).

use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::{PyErr, create_exception};
use std::panic::{AssertUnwindSafe, catch_unwind};

create_exception!(vortex_gym, VortexGymError, PyException, "Root of every error raised by vortex_gym.");
create_exception!(
    vortex_gym,
    ConfigError,
    VortexGymError,
    "An invalid configuration value or an unknown key; the message names the field and the allowed range."
);
create_exception!(
    vortex_gym,
    ActionError,
    VortexGymError,
    "An action that is not a finite array of the action space's shape; the message names the component."
);
create_exception!(
    vortex_gym,
    EpisodeError,
    VortexGymError,
    "step() on an episode that has ended (or was never reset): call reset() first."
);
create_exception!(
    vortex_gym,
    NumericalError,
    VortexGymError,
    "A numerical failure at run time (a non-finite gramian, vehicle state or measurement)."
);
create_exception!(
    vortex_gym,
    ServerError,
    VortexGymError,
    "A remote environment server failed or is unreachable."
);

/// The error table: every `env_core::Error` variant to its exception class.
pub fn to_py(err: env_core::Error) -> PyErr {
    use env_core::Error as E;
    let msg = err.to_string();
    match err {
        E::Config { .. } | E::Parse { .. } | E::Io { .. } => ConfigError::new_err(msg),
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

/// Registers the exception classes in the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("VortexGymError", py.get_type::<VortexGymError>())?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("ActionError", py.get_type::<ActionError>())?;
    m.add("EpisodeError", py.get_type::<EpisodeError>())?;
    m.add("NumericalError", py.get_type::<NumericalError>())?;
    m.add("ServerError", py.get_type::<ServerError>())?;
    Ok(())
}
