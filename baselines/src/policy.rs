//! The reference policies: a fixed formation and uniformly random formations, and
//! [`parse_policy`] for the command-line names of every policy.

use crate::planner::ObservabilityPlanner;
use crate::{Policy, Result};
use env_core::Error;
use env_core::env::{AgentView, formation_to_action};
use rand::{RngExt, SeedableRng};

/// Always the same formation `χ = (ρ, R)`.
///
/// The formation must lie inside the environment's action bounds: [`Policy::act`] returns
/// an error naming the field otherwise (it does not clip silently).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixedPolicy {
    rho: f64,
    radius: f64,
}

impl FixedPolicy {
    /// The formation `(rho, radius)` (length): `ρ` finite and ≥ 0, `R` finite and > 0.
    pub fn new(rho: f64, radius: f64) -> Result<Self> {
        if !(rho.is_finite() && rho >= 0.0) {
            return Err(Error::config("fixed.rho", rho, "[0, +inf)"));
        }
        if !(radius.is_finite() && radius > 0.0) {
            return Err(Error::config("fixed.radius", radius, "(0, +inf)"));
        }
        Ok(Self { rho, radius })
    }

    /// Centre distance `ρ` (length).
    pub fn rho(&self) -> f64 {
        self.rho
    }

    /// Circle radius `R` (length).
    pub fn radius(&self) -> f64 {
        self.radius
    }
}

impl Policy for FixedPolicy {
    /// `fixed:RHO,R`.
    fn name(&self) -> String {
        format!("fixed:{},{}", self.rho, self.radius)
    }

    fn act(&mut self, _obs: &[f32], view: &AgentView<'_>) -> Result<[f64; 2]> {
        let [lo, hi] = view.action.rho;
        if !(lo <= self.rho && self.rho <= hi) {
            return Err(Error::config("fixed.rho", self.rho, format!("[{lo}, {hi}] (the action bounds)")));
        }
        let [lo, hi] = view.action.radius;
        if !(lo <= self.radius && self.radius <= hi) {
            return Err(Error::config(
                "fixed.radius",
                self.radius,
                format!("[{lo}, {hi}] (the action bounds)"),
            ));
        }
        Ok(formation_to_action(&view.action, self.rho, self.radius))
    }
}

/// An action drawn uniformly from `[−1, 1]²` at every decision: `ρ` and `R` uniform within
/// the action bounds.
///
/// The stream is ChaCha8 seeded with `seed`; [`Policy::reset`] with an episode seed `s`
/// restarts it on stream `s` (so episode `s` draws the same actions whatever ran before),
/// without a seed it continues.
#[derive(Clone, Debug)]
pub struct RandomPolicy {
    seed: u64,
    rng: env_core::Rng,
}

impl RandomPolicy {
    /// A random policy with its own seed.
    pub fn new(seed: u64) -> Self {
        Self { seed, rng: env_core::Rng::seed_from_u64(seed) }
    }

    /// The policy's own seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }
}

impl Policy for RandomPolicy {
    /// `random:SEED`.
    fn name(&self) -> String {
        format!("random:{}", self.seed)
    }

    fn reset(&mut self, seed: Option<u64>) {
        if let Some(s) = seed {
            self.rng = env_core::Rng::seed_from_u64(self.seed);
            self.rng.set_stream(s);
        }
    }

    fn act(&mut self, _obs: &[f32], _view: &AgentView<'_>) -> Result<[f64; 2]> {
        let a = 2.0 * self.rng.random::<f64>() - 1.0;
        let b = 2.0 * self.rng.random::<f64>() - 1.0;
        Ok([a, b])
    }
}

/// The policy named by `spec`:
///
/// | spec | policy |
/// |---|---|
/// | `planner` | [`ObservabilityPlanner::paper`] |
/// | `planner:METRIC` | the same with another [`crate::Metric`] (`xi`, `condition`, `trace`, `det`, `sigma_max`) |
/// | `fixed:RHO,R` | [`FixedPolicy`] |
/// | `random` or `random:SEED` | [`RandomPolicy`] (seed 0 by default) |
pub fn parse_policy(spec: &str) -> Result<Box<dyn Policy>> {
    let allowed = "`planner`, `planner:METRIC`, `fixed:RHO,R`, `random` or `random:SEED`";
    let bad = || Error::config("policy", spec, allowed);
    let (kind, arg) = match spec.split_once(':') {
        Some((k, a)) => (k, Some(a)),
        None => (spec, None),
    };
    match (kind, arg) {
        ("planner", None) => Ok(Box::new(ObservabilityPlanner::paper())),
        ("planner", Some(m)) => {
            let metric = crate::Metric::from_name(m)?;
            let config = crate::PlannerConfig { metric, ..crate::PlannerConfig::paper() };
            Ok(Box::new(ObservabilityPlanner::new(config)?))
        }
        ("fixed", Some(a)) => {
            let (rho, radius) = a.split_once(',').ok_or_else(bad)?;
            let rho: f64 = rho.trim().parse().map_err(|_| bad())?;
            let radius: f64 = radius.trim().parse().map_err(|_| bad())?;
            Ok(Box::new(FixedPolicy::new(rho, radius)?))
        }
        ("random", None) => Ok(Box::new(RandomPolicy::new(0))),
        ("random", Some(s)) => Ok(Box::new(RandomPolicy::new(s.trim().parse().map_err(|_| bad())?))),
        _ => Err(bad()),
    }
}
