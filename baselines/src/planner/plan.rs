//! What a decision produces: every candidate's gramian metrics, the choice
//! `χ* = argmin ξ(χ)` of eq. (37) and, when every gramian is singular, the fallback
//! (module docs of [`crate::planner`]).

use super::config::Metric;
use env_core::gramian::GramianMetrics;
use serde::Serialize;

/// One candidate's analysis.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CandidateResult {
    /// Centre distance `ρ` (length).
    pub rho: f64,
    /// Circle radius `R` (length).
    pub radius: f64,
    /// Horizon actually integrated (time; `round(T / dt) · dt`).
    pub horizon: f64,
    /// Metrics of the gramian (19)-(20).
    pub metrics: GramianMetrics,
    /// [`Metric::score`] of the planner's metric (`+∞`: skipped).
    pub score: f64,
}

/// The planner's analysis at one decision: every candidate and the choice.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Plan {
    /// Mission time of the decision (time).
    pub time: f64,
    /// The estimate the analysis was made on.
    pub estimate: Vec<f64>,
    /// The metric optimised.
    pub metric: Metric,
    /// Every candidate, in [`PlannerConfig::candidates`](super::PlannerConfig::candidates) order.
    pub candidates: Vec<CandidateResult>,
    /// Index of the chosen candidate.
    pub chosen: usize,
    /// Whether every candidate was singular and the fallback chose (module docs).
    pub fallback: bool,
    /// The action in `[−1, 1]^d` for the chosen formation (with `action.turn = "agent"`,
    /// the third component is `control.direction`'s sign: the planner keeps the paper's).
    pub action: env_core::env::Action,
}

/// A plan's curve, as written to files: one entry per candidate, `null` (`None`) where a
/// value is infinite.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanCurve {
    /// Mission time of the decision (time).
    pub t: f64,
    /// `ρ` of every candidate.
    pub rho: Vec<f64>,
    /// `R` of every candidate.
    pub radius: Vec<f64>,
    /// `ξ` of every candidate (`None` where singular).
    pub xi: Vec<Option<f64>>,
    /// The planner's metric.
    pub metric: Metric,
    /// The metric's value of every candidate (`None` where not finite).
    pub value: Vec<Option<f64>>,
    /// Index of the chosen candidate.
    pub chosen: usize,
    /// Whether the fallback chose.
    pub fallback: bool,
}

impl Plan {
    /// The chosen candidate.
    pub fn best(&self) -> &CandidateResult {
        &self.candidates[self.chosen]
    }

    /// `ρ*` (length).
    pub fn rho(&self) -> f64 {
        self.best().rho
    }

    /// `R*` (length).
    pub fn radius(&self) -> f64 {
        self.best().radius
    }

    /// The curve of the plan ([`PlanCurve`]).
    pub fn curve(&self) -> PlanCurve {
        let finite = |x: f64| x.is_finite().then_some(x);
        PlanCurve {
            t: self.time,
            rho: self.candidates.iter().map(|c| c.rho).collect(),
            radius: self.candidates.iter().map(|c| c.radius).collect(),
            xi: self.candidates.iter().map(|c| finite(c.metrics.xi)).collect(),
            metric: self.metric,
            value: self.candidates.iter().map(|c| finite(self.metric.value(&c.metrics))).collect(),
            chosen: self.chosen,
            fallback: self.fallback,
        }
    }
}

/// Eq. (37), `χ* = argmin ξ(χ)` over the candidates, generalised to any [`Metric`]'s
/// score. The chosen candidate: the smallest finite score (the first among equals), else the
/// fallback, the largest `σ_max` (the first among equals; candidate 0 when none is
/// positive and finite). Returns `(index, fallback)`.
pub fn choose(candidates: &[CandidateResult]) -> (usize, bool) {
    let mut best: Option<(usize, f64)> = None;
    for (k, c) in candidates.iter().enumerate() {
        if c.score.is_finite() && best.is_none_or(|(_, b)| c.score < b) {
            best = Some((k, c.score));
        }
    }
    if let Some((k, _)) = best {
        return (k, false);
    }
    let mut top: Option<(usize, f64)> = None;
    for (k, c) in candidates.iter().enumerate() {
        let s = c.metrics.sigma_max;
        if s.is_finite() && s > 0.0 && top.is_none_or(|(_, b)| s > b) {
            top = Some((k, s));
        }
    }
    (top.map_or(0, |(k, _)| k), true)
}
