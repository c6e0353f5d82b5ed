//! The planner's settings: the candidate grid `χ = (ρ, R)` of eq. (37), the gramian metric
//! (eqs. 19-20 and the alternatives of Section II-B), the horizon of each candidate's
//! gramian (21) and the initial condition of the candidate simulations.

use env_core::config::Validate;
use env_core::gramian::GramianMetrics;
use env_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// The gramian metric the planner optimises (Section II-B).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Metric {
    /// Eq. (19): minimise the unobservability index `ξ = 1/σ_min` (default: the paper's
    /// choice, "since it measures the least observable state").
    #[default]
    Xi,
    /// Eq. (20): minimise the estimation condition number `λ = σ_max/σ_min`.
    Condition,
    /// Maximise the trace of the gramian (Section II-B, the paper's refs. 7 and 20).
    Trace,
    /// Maximise the determinant of the gramian.
    Det,
    /// Maximise the largest singular value `σ_max`.
    SigmaMax,
}

impl Metric {
    /// The metric's value for one gramian (`ξ`, `λ`, trace, determinant or `σ_max`).
    pub fn value(self, m: &GramianMetrics) -> f64 {
        match self {
            Metric::Xi => m.xi,
            Metric::Condition => m.condition,
            Metric::Trace => m.trace,
            Metric::Det => m.det,
            Metric::SigmaMax => m.sigma_max,
        }
    }

    /// Whether smaller values are better (`ξ`, `λ`) or larger ones (trace, det, `σ_max`).
    pub fn minimised(self) -> bool {
        matches!(self, Metric::Xi | Metric::Condition)
    }

    /// The score the planner minimises: the value for minimised metrics, minus the value
    /// for maximised ones, and `+∞` for a singular gramian or a non-finite value (such a
    /// candidate is skipped).
    pub fn score(self, m: &GramianMetrics) -> f64 {
        let v = self.value(m);
        if m.singular || !v.is_finite() {
            f64::INFINITY
        } else if self.minimised() {
            v
        } else {
            -v
        }
    }

    /// The name used in configs and files (`xi`, `condition`, `trace`, `det`, `sigma_max`).
    pub fn name(self) -> &'static str {
        match self {
            Metric::Xi => "xi",
            Metric::Condition => "condition",
            Metric::Trace => "trace",
            Metric::Det => "det",
            Metric::SigmaMax => "sigma_max",
        }
    }

    /// The metric named `name` (see [`Metric::name`]).
    pub fn from_name(name: &str) -> Result<Self> {
        [Metric::Xi, Metric::Condition, Metric::Trace, Metric::Det, Metric::SigmaMax]
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| Error::config("planner.metric", name, "xi, condition, trace, det or sigma_max"))
    }
}

/// The integration horizon of each candidate's gramian.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Horizon {
    /// The decision interval `T_opt` of the view (default: Section IV plans over the
    /// next `T_opt = 50` s).
    #[default]
    TOpt,
    /// A fixed horizon (time, finite and > 0).
    Seconds(f64),
    /// `k` orbits of each candidate's circle at unit speed, `k · 2πR` (dimensionless `k`,
    /// finite and > 0): the Fig. 3 / Fig. 5 analysis, where each candidate flies its own
    /// circle once.
    Orbits(f64),
}

impl Horizon {
    /// The horizon (time) for a candidate of radius `radius`, given `T_opt`.
    pub fn for_radius(self, t_opt: f64, radius: f64) -> f64 {
        match self {
            Horizon::TOpt => t_opt,
            Horizon::Seconds(t) => t,
            Horizon::Orbits(k) => k * std::f64::consts::TAU * radius,
        }
    }

    /// Whether every candidate gets the same horizon.
    pub(super) fn uniform(self) -> bool {
        !matches!(self, Horizon::Orbits(_))
    }
}

/// Where the vehicles of each candidate's simulation start.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
#[non_exhaustive]
pub enum PlannerStart {
    /// From the view's current vehicle states, transients included (default: Table 1).
    #[default]
    Current,
    /// Each candidate's vehicles start *on* its own circle (centre `(0, ρ)`), at these polar
    /// angles about the centre (rad; `−π/2` is the point nearest the vortex centre),
    /// heading tangent to the circle in the estimated flow: the paper's Fig. 3 / Fig. 5
    /// setting, "to eliminate the effect of transient behavior". The view's states are
    /// ignored; `N` is the number of angles.
    OnCircle {
        /// One polar angle per vehicle (rad, finite).
        angles: Vec<f64>,
    },
}

/// Settings of the [`ObservabilityPlanner`](super::ObservabilityPlanner). Candidates are
/// every `(ρ, R)` of `rho × radius`, ordered radius-major: candidate `i · rho.len() + j` is
/// `(rho[j], radius[i])`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Candidate centre distances `ρ` (length; default `0, 2, …, 80`, the paper's sweep;
    /// each finite and ≥ 0, at least one). Must lie in the view's action bounds.
    pub rho: Vec<f64>,
    /// Candidate circle radii `R = |ω₀|⁻¹` (length; default `[10]`: Section IV holds
    /// `R = 10`; each finite and > 0, at least one). Must lie in the view's action bounds.
    pub radius: Vec<f64>,
    /// Horizon of the gramian (default `T_opt`).
    pub horizon: Horizon,
    /// Perturbation size `ε_i = eps_fraction · |Ω̂_i|` of eq. (21) (dimensionless; default
    /// `None`: the environment's gramian setting, 20 %, the paper's). Finite and > 0.
    pub eps_fraction: Option<f64>,
    /// The metric (default `xi`, eq. 19).
    pub metric: Metric,
    /// Initial condition of the candidate simulations (default: the current states).
    pub start: PlannerStart,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl PlannerConfig {
    /// Section IV: `ρ = 0, 2, …, 80`, `R = 10`, horizon `T_opt`, the environment's `ε`,
    /// metric `ξ`, from the current states.
    pub fn paper() -> Self {
        Self {
            rho: (0..=40).map(|k| 2.0 * f64::from(k)).collect(),
            radius: vec![10.0],
            horizon: Horizon::TOpt,
            eps_fraction: None,
            metric: Metric::Xi,
            start: PlannerStart::Current,
        }
    }

    /// `lo, lo + step, …` up to `hi` (inclusive, to `1e-9` relative rounding): a candidate
    /// grid. Errors unless `lo ≤ hi` are finite and `step > 0` gives at most 10⁶ values.
    pub fn grid(lo: f64, hi: f64, step: f64) -> Result<Vec<f64>> {
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(Error::config("grid", format!("[{lo}, {hi}]"), "finite [lo, hi] with lo <= hi"));
        }
        if !(step.is_finite() && step > 0.0) || (hi - lo) / step > 1e6 {
            return Err(Error::config("grid.step", step, "(0, +inf), at most 1e6 values"));
        }
        let n = ((hi - lo) / step * (1.0 + 1e-9)).floor() as usize;
        Ok((0..=n).map(|k| lo + k as f64 * step).collect())
    }

    /// Every candidate `(ρ, R)`, radius-major (see the type's docs).
    pub fn candidates(&self) -> Vec<(f64, f64)> {
        self.radius.iter().flat_map(|&r| self.rho.iter().map(move |&p| (p, r))).collect()
    }
}

impl Validate for PlannerConfig {
    fn validate(&self) -> Result<()> {
        if self.rho.is_empty() {
            return Err(Error::config("planner.rho", "[]", "at least one candidate"));
        }
        if let Some((k, v)) = self.rho.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v >= 0.0)) {
            return Err(Error::config(format!("planner.rho[{k}]"), v, "[0, +inf)"));
        }
        if self.radius.is_empty() {
            return Err(Error::config("planner.radius", "[]", "at least one candidate"));
        }
        if let Some((k, v)) = self.radius.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v > 0.0)) {
            return Err(Error::config(format!("planner.radius[{k}]"), v, "(0, +inf)"));
        }
        match self.horizon {
            Horizon::TOpt => {}
            Horizon::Seconds(t) if t.is_finite() && t > 0.0 => {}
            Horizon::Orbits(k) if k.is_finite() && k > 0.0 => {}
            Horizon::Seconds(t) => return Err(Error::config("planner.horizon.seconds", t, "(0, +inf)")),
            Horizon::Orbits(k) => return Err(Error::config("planner.horizon.orbits", k, "(0, +inf)")),
        }
        if let Some(e) = self.eps_fraction.filter(|e| !(e.is_finite() && *e > 0.0)) {
            return Err(Error::config("planner.eps_fraction", e, "(0, +inf)"));
        }
        if let PlannerStart::OnCircle { angles } = &self.start {
            if angles.is_empty() {
                return Err(Error::config("planner.start.on_circle.angles", "[]", "one angle per vehicle"));
            }
            if let Some((k, v)) = angles.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(Error::config(format!("planner.start.on_circle.angles[{k}]"), v, "finite (rad)"));
            }
        }
        Ok(())
    }
}
