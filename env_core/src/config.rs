//! Configuration documents (TOML or JSON) and their validation.
//!
//! Every config struct rejects unknown keys and is validated when built: the error names
//! the field by its dotted path and the allowed range.

use crate::closed_loop::{ClosedLoop, DynamicsConfig};
use crate::error::{Error, Result};
use crate::flow::{AnyFlow, FlowConfig, FlowModel};
use crate::formation::{FormationConfig, FormationControl, check_interval, check_range};
use crate::vehicle::VehicleState;
use rand::{Rng, RngExt};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::Path;

/// Largest fleet a config accepts: far beyond the paper's 5-6 vehicles, small enough that
/// per-vehicle buffers can never exhaust memory or overflow the observation length.
pub const MAX_VEHICLES: usize = 10_000;

/// Checks `1 ≤ n ≤ MAX_VEHICLES`.
pub(crate) fn check_vehicles(n: usize) -> Result<()> {
    if (1..=MAX_VEHICLES).contains(&n) {
        Ok(())
    } else {
        Err(Error::config("n_vehicles", n, format!("[1, {MAX_VEHICLES}]")))
    }
}

/// A config document that can check itself.
pub trait Validate {
    /// Checks every field; the error names the first bad one.
    fn validate(&self) -> Result<()>;
}

/// A parse error whose message starts with the path of the offending key (`formation.control.controller:
/// unknown variant ...`): serde's own messages name unknown keys but not where a bad value
/// sits, so every document goes through `serde_path_to_error`.
fn parse_error<E: std::fmt::Display>(format: &'static str, err: serde_path_to_error::Error<E>) -> Error {
    let path = err.path().to_string();
    let inner = err.into_inner().to_string();
    let message = if path == "." || path.is_empty() { inner } else { format!("`{path}`: {inner}") };
    Error::Parse { format, message }
}

/// Deserialises `de`, naming the path of the first bad key or value.
fn deserialize<'de, T: DeserializeOwned, D>(format: &'static str, de: D) -> Result<T>
where
    D: serde::Deserializer<'de>,
    D::Error: std::fmt::Display,
{
    serde_path_to_error::deserialize(de).map_err(|e| parse_error(format, e))
}

/// Parses and validates a TOML document.
pub fn from_toml_str<T: DeserializeOwned + Validate>(text: &str) -> Result<T> {
    let de = toml::Deserializer::parse(text)
        .map_err(|e| Error::Parse { format: "TOML", message: e.message().to_string() })?;
    let value: T = deserialize("TOML", de)?;
    value.validate()?;
    Ok(value)
}

/// Parses and validates a JSON document.
pub fn from_json_str<T: DeserializeOwned + Validate>(text: &str) -> Result<T> {
    let mut de = serde_json::Deserializer::from_str(text);
    let value: T = deserialize("JSON", &mut de)?;
    de.end().map_err(|e| Error::Parse { format: "JSON", message: e.to_string() })?;
    value.validate()?;
    Ok(value)
}

/// Reads, parses and validates a config file: JSON if the name ends in `.json`, TOML
/// otherwise.
pub fn from_path<T: DeserializeOwned + Validate>(path: impl AsRef<Path>) -> Result<T> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::Io { path: path.display().to_string(), message: e.to_string() })?;
    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json")) {
        from_json_str(&text)
    } else {
        from_toml_str(&text)
    }
}

/// Applies `overrides` (a JSON object, e.g. keyword arguments from Python or a server
/// request) to `base` and validates the result: objects merge key by key, recursively; any
/// other value replaces the base value. A tagged object (with a `kind` or `model` key) whose
/// tag differs from the base's replaces it whole, so switching variants works
/// (`{"start": {"kind": "fixed", "states": [...]}}`). Unknown keys are rejected by name.
pub fn with_overrides<T: Serialize + DeserializeOwned + Validate>(
    base: &T,
    overrides: &serde_json::Value,
) -> Result<T> {
    // JSON `null` (e.g. from a client) means no overrides.
    let empty = serde_json::Value::Object(serde_json::Map::new());
    let overrides = if overrides.is_null() { &empty } else { overrides };
    if !overrides.is_object() {
        return Err(Error::config("overrides", overrides, "a JSON object of config fields"));
    }
    let mut value =
        serde_json::to_value(base).map_err(|e| Error::Parse { format: "JSON", message: e.to_string() })?;
    merge(&mut value, overrides);
    let merged: T = deserialize("JSON", value)?;
    merged.validate()?;
    Ok(merged)
}

fn merge(base: &mut serde_json::Value, over: &serde_json::Value) {
    use serde_json::Value;
    match (base, over) {
        (Value::Object(b), Value::Object(o)) => {
            let retagged =
                ["kind", "model"].iter().any(|tag| o.get(*tag).is_some_and(|t| b.get(*tag) != Some(t)));
            if retagged {
                *b = o.clone();
                return;
            }
            for (k, v) in o {
                match b.get_mut(k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (slot, v) => *slot = v.clone(),
    }
}

/// Where the vehicles start. Random kinds draw headings uniformly in `[−π, π)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
#[non_exhaustive]
pub enum StartConfig {
    /// Positions uniform in the box `x ∈ [x0, x1]`, `y ∈ [y0, y1]` (length).
    Uniform {
        /// `[x0, x1]`, with `x0 ≤ x1`.
        x: [f64; 2],
        /// `[y0, y1]`, with `y0 ≤ y1`.
        y: [f64; 2],
    },
    /// Positions uniform in a disc of radius `spread` about `centre` (length).
    Cluster {
        /// Centre of the cluster.
        centre: [f64; 2],
        /// Radius of the disc, ≥ 0.
        spread: f64,
    },
    /// Given states, one per vehicle.
    Fixed {
        /// The states.
        states: Vec<VehicleState>,
    },
}

impl Default for StartConfig {
    /// Uniform in `[−50, 50]²`: the random starts of the paper's Fig. 2.
    fn default() -> Self {
        StartConfig::Uniform { x: [-50.0, 50.0], y: [-50.0, 50.0] }
    }
}

impl StartConfig {
    /// Checks the fields for `n` vehicles.
    pub fn validate(&self, n: usize) -> Result<()> {
        match self {
            StartConfig::Uniform { x, y } => {
                for (name, [lo, hi]) in [("x", x), ("y", y)] {
                    check_interval(name, [*lo, *hi])?;
                }
                Ok(())
            }
            StartConfig::Cluster { centre, spread } => {
                if !centre.iter().all(|c| c.is_finite()) {
                    return Err(Error::config("centre", format!("{centre:?}"), "finite coordinates"));
                }
                check_range("spread", *spread, 0.0, false, "[0, +inf)")
            }
            StartConfig::Fixed { states } => {
                if states.len() != n {
                    return Err(Error::config(
                        "states",
                        format!("{} states", states.len()),
                        format!("one per vehicle ({n})"),
                    ));
                }
                if let Some(k) = states.iter().position(|s| !s.is_finite()) {
                    return Err(Error::config(
                        format!("states[{k}]"),
                        format!("{:?}", states[k]),
                        "finite x, y, theta",
                    ));
                }
                Ok(())
            }
        }
    }

    /// Draws `n` initial states.
    pub fn sample<R: Rng + ?Sized>(&self, n: usize, rng: &mut R) -> Vec<VehicleState> {
        match self {
            StartConfig::Fixed { states } => states.clone(),
            StartConfig::Uniform { x, y } => (0..n)
                .map(|_| {
                    let px = x[0] + (x[1] - x[0]) * rng.random::<f64>();
                    let py = y[0] + (y[1] - y[0]) * rng.random::<f64>();
                    VehicleState::new(px, py, heading(rng))
                })
                .collect(),
            StartConfig::Cluster { centre, spread } => (0..n)
                .map(|_| {
                    // Uniform in the disc: radius ∝ √U.
                    let rad = spread * rng.random::<f64>().sqrt();
                    let ang = 2.0 * PI * rng.random::<f64>();
                    VehicleState::new(centre[0] + rad * ang.cos(), centre[1] + rad * ang.sin(), heading(rng))
                })
                .collect(),
        }
    }
}

fn heading<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    -PI + 2.0 * PI * rng.random::<f64>()
}

/// A complete closed-loop simulation: fleet, true flow, estimate, control, start.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClosedLoopConfig {
    /// Number of vehicles `N` (default 6, the paper's Fig. 2). Must be ≥ 1.
    pub n_vehicles: usize,
    /// True flow `f(·; Ω)` (default: the Rankine vortex with `Ω = (30, 0.5, 0.8)`,
    /// Section IV). Its maximum speed must be below 1 (moderate flow).
    pub flow: FlowConfig,
    /// Flow the controller believes, `Ω̂` (default: `None`, the truth: a known flow as in
    /// Section III). Same model as `flow`; any point of its domain.
    pub estimate: Option<FlowConfig>,
    /// Integration and actuation.
    pub dynamics: DynamicsConfig,
    /// Formation controller.
    pub formation: FormationConfig,
    /// Initial states (default: uniform in `[−50, 50]²`).
    pub start: StartConfig,
}

impl Default for ClosedLoopConfig {
    fn default() -> Self {
        Self {
            n_vehicles: 6,
            flow: FlowConfig::default(),
            estimate: None,
            dynamics: DynamicsConfig::default(),
            formation: FormationConfig::default(),
            start: StartConfig::default(),
        }
    }
}

impl Validate for ClosedLoopConfig {
    fn validate(&self) -> Result<()> {
        check_vehicles(self.n_vehicles)?;
        self.flow.validate(true).map_err(|e| e.in_field("flow"))?;
        if let Some(est) = &self.estimate {
            if est.model() != self.flow.model() {
                return Err(Error::config(
                    "estimate.model",
                    est.model().name(),
                    format!("the model of `flow` ({})", self.flow.model().name()),
                ));
            }
            est.validate(false).map_err(|e| e.in_field("estimate"))?;
        }
        self.dynamics.validate().map_err(|e| e.in_field("dynamics"))?;
        self.formation.validate(self.n_vehicles).map_err(|e| e.in_field("formation"))?;
        self.start.validate(self.n_vehicles).map_err(|e| e.in_field("start"))?;
        Ok(())
    }
}

impl ClosedLoopConfig {
    /// Validates and builds the closed loop, drawing random starts from `rng`.
    pub fn build<R: Rng + ?Sized>(&self, rng: &mut R) -> Result<ClosedLoop<AnyFlow>> {
        self.validate()?;
        let truth = self.flow.omega();
        let estimate = self.estimate.as_ref().map_or_else(|| truth.clone(), |e| e.omega());
        let control = FormationControl::new(&self.formation, self.n_vehicles)?;
        let states = self.start.sample(self.n_vehicles, rng);
        ClosedLoop::new(self.flow.model(), truth, estimate, control, self.dynamics, states)
    }
}
