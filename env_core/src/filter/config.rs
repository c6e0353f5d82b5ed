//! Settings of the filter as written in configs: [`FilterConfig`] (grid, noise `σ` of
//! eq. (24), update path) and [`FilterPath`], with their validation against a model.

use super::GridSpec;
use crate::config::Validate;
use crate::error::{Error, Result};
use crate::flow::{AmplitudeKernel, FlowModel};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Which update path the filter uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum FilterPath {
    /// `amplitude` when the model has an amplitude parameter
    /// ([`FlowModel::amplitude_index`] is `Some`), else `generic` (default: the fastest
    /// exact path available).
    #[default]
    Auto,
    /// Brute force over the full grid, any model: `O(Π nᵢ · N)` per update.
    Generic,
    /// The exact two-accumulator update for flows linear in an amplitude parameter:
    /// `O(Π_{i≠a} nᵢ · N)` per update, `O(n_r n_μ + N n_μ)` for the Rankine vortex. An
    /// error for models without one.
    Amplitude,
}

impl fmt::Display for FilterPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FilterPath::Auto => "auto",
            FilterPath::Generic => "generic",
            FilterPath::Amplitude => "amplitude",
        })
    }
}

/// Settings of the grid filter, as written in configs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// The parameter grid (default: the paper's 50³ grid for the Rankine vortex,
    /// [`GridSpec::paper`]). The prior is uniform over its nodes.
    pub grid: GridSpec,
    /// Measurement noise standard deviations `[σ_x, σ_y]` of eq. (24) (length / time;
    /// default `[0.1, 0.1]`, DESIGN.md: the paper does not give σ). Each must be finite,
    /// in `[1e-150, 1e150]` so that `σ⁻²` is a normal finite number.
    pub sigma: [f64; 2],
    /// Update path (default `auto`).
    pub path: FilterPath,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self { grid: GridSpec::paper(), sigma: [0.1, 0.1], path: FilterPath::Auto }
    }
}

impl Validate for FilterConfig {
    /// Model-independent checks (grid shape, σ). [`FilterConfig::validate_for`] adds the
    /// checks against a model.
    fn validate(&self) -> Result<()> {
        self.grid.validate_shape().map_err(|e| e.in_field("grid"))?;
        for (i, &s) in self.sigma.iter().enumerate() {
            if !(s.is_finite() && (1e-150..=1e150).contains(&s)) {
                return Err(Error::config(format!("sigma[{i}]"), s, "[1e-150, 1e150] (a positive finite σ)"));
            }
        }
        Ok(())
    }
}

impl FilterConfig {
    /// All checks for `model`: [`Validate::validate`], the grid against the model's
    /// parameters and domain, and the path (`amplitude` needs an amplitude parameter).
    ///
    /// A flow offering the Rankine kernel ([`AmplitudeKernel::Rankine`]) is the Rankine
    /// vortex, whose domain is the box of its parameter specs: the per-axis checks cover
    /// every node and the node-by-node check (~1.5 ms on 50³) is skipped, as in
    /// [`GridFilter::new`](super::GridFilter::new).
    pub fn validate_for(&self, model: &dyn FlowModel) -> Result<()> {
        self.validate_inner(model, Self::box_domain(model))
    }

    /// Whether `model`'s domain is the box of its parameter specs (it offers the Rankine
    /// kernel, whose contract says so).
    pub(super) fn box_domain(model: &dyn FlowModel) -> bool {
        matches!(model.amplitude_kernel(), Some(AmplitudeKernel::Rankine))
    }

    pub(super) fn validate_inner(&self, model: &dyn FlowModel, box_domain: bool) -> Result<()> {
        Validate::validate(self)?;
        self.grid.validate_for_model(model, box_domain).map_err(|e| e.in_field("grid"))?;
        self.resolve_path(model).map(|_| ())
    }

    /// The path used for `model`: `Generic` or `Amplitude`, never `Auto`.
    pub fn resolve_path(&self, model: &dyn FlowModel) -> Result<FilterPath> {
        match (self.path, model.amplitude_index()) {
            (FilterPath::Generic, _) | (FilterPath::Auto, None) => Ok(FilterPath::Generic),
            (FilterPath::Auto | FilterPath::Amplitude, Some(a)) if a < model.dim() => {
                Ok(FilterPath::Amplitude)
            }
            _ => Err(Error::config(
                "path",
                self.path,
                format!("`auto` or `generic`: the {} model has no amplitude parameter", model.name()),
            )),
        }
    }
}
