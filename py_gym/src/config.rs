//! Configs from Python: a named scenario or a config file, plus keyword overrides passed as
//! a JSON object (`env_core::config::with_overrides` merges and validates).

use crate::error::to_py;
use env_core::config::{from_path, with_overrides};
use env_core::env::EnvConfig;
use pyo3::prelude::*;

/// The env config of `scenario` (`"paper"`, `"random"`, `"hard"`, `"adaptive"`) or of the file `path`, with the JSON
/// object `overrides` applied.
pub fn env_config(scenario: &str, path: Option<&str>, overrides: Option<&str>) -> PyResult<EnvConfig> {
    let base = match path {
        Some(p) => from_path::<EnvConfig>(p).map_err(to_py)?,
        None => EnvConfig::named(scenario).map_err(to_py)?,
    };
    match overrides {
        None => Ok(base),
        Some(text) => {
            let value: serde_json::Value = serde_json::from_str(text)
                .map_err(|e| to_py(env_core::Error::Parse { format: "JSON", message: e.to_string() }))?;
            with_overrides(&base, &value).map_err(to_py)
        }
    }
}

/// The JSON text of a config (for `config_json()` and pickling).
pub fn to_json(config: &EnvConfig) -> String {
    serde_json::to_string(config).expect("configs always serialise")
}

/// A config from its JSON text.
pub fn from_json(text: &str) -> PyResult<EnvConfig> {
    env_core::config::from_json_str(text).map_err(to_py)
}
