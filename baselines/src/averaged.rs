//! The posterior-averaged observability planner: the paper's criterion (37) averaged over
//! the posterior instead of evaluated at the MAP.
//!
//! The paper's planner scores each candidate `χ_j` by `log ξ_j(Ω̂)`, the unobservability
//! index of the empirical gramian (21) about the MAP `Ω̂`. Here `K` nodes `Ω_k` are drawn from
//! the posterior (23) and each candidate is scored by
//!
//! `S_j = (1/|F_j|) Σ_{k ∈ F_j} log10 ξ_j(Ω_k)`,  `F_j = {k : the gramian of χ_j about Ω_k is not singular}`,
//!
//! each `ξ_j(Ω_k)` computed exactly as the planner computes `ξ_j(Ω̂)` (the planner of
//! [`crate::PlannerConfig::paper`] on the view with `Ω_k` in place of the estimate: its
//! candidates, horizon, `ε` and closed loop).
//!
//! **Singular draws**, handled as the planner handles singular candidates: a singular
//! gramian (`ξ = +∞`, some direction of `Ω` unseen) is not averaged in, it counts against
//! the candidate. Candidates are ranked first by their number of singular draws `K − |F_j|`
//! (fewer is better; with one draw this is the planner's "skip singular candidates"), then by
//! `S_j`; the first among equals wins. When every draw of every candidate is singular, the
//! planner's fallback applies to the average: the largest mean `log10 σ_max` over the draws.
//!
//! Draws come from [`crate::posterior::decision_rng`] (bit-identical in-process, batched and
//! served). Cost per decision: `K` planner sweeps (each 41 candidates × 7 closed-loop runs
//! in parallel).

use crate::planner::{ObservabilityPlanner, PlannerConfig};
use crate::posterior::{NodeSampler, decision_rng, posterior};
use crate::{Action, Policy};
use env_core::env::AgentView;
use env_core::{Error, Result};

/// Salt of the policy's stream ([`crate::posterior::decision_rng`]).
const SALT: u64 = 0x4156_4721; // "AVG!"

/// The posterior-averaged planner (module docs).
#[derive(Clone, Debug)]
pub struct AveragedPlanner {
    planner: ObservabilityPlanner,
    draws: usize,
}

/// One candidate's score over the draws.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AveragedScore {
    /// Centre distance ρ (length).
    pub rho: f64,
    /// Radius R (length).
    pub radius: f64,
    /// Draws whose gramian was singular.
    pub singular: usize,
    /// Mean `log10 ξ` over the other draws (`+∞` when every draw was singular).
    pub mean_log10_xi: f64,
    /// Mean `log10 σ_max` over every draw (the fallback's score).
    pub mean_log10_sigma_max: f64,
}

impl AveragedPlanner {
    /// `draws` (≥ 1) posterior draws per decision, the planner of `config`.
    pub fn new(config: PlannerConfig, draws: usize) -> Result<Self> {
        if draws == 0 {
            return Err(Error::config("planner_avg.draws", 0, "at least 1"));
        }
        Ok(Self { planner: ObservabilityPlanner::new(config)?, draws })
    }

    /// Every candidate's score at `view` (module docs), in the planner's candidate order.
    pub fn scores(&self, view: &AgentView<'_>) -> Result<Vec<AveragedScore>> {
        let filter = posterior(view, "planner_avg")?;
        let sampler = NodeSampler::new(filter);
        let mut rng = decision_rng(view, SALT);
        let mut scores: Vec<AveragedScore> = Vec::new();
        for k in 0..self.draws {
            let omega = filter.node(sampler.draw(&mut rng));
            let plan = self
                .planner
                .plan(&AgentView { estimate: &omega, ..*view })
                .map_err(|e| e.in_field(&format!("planner_avg.draw[{k}]")))?;
            if scores.is_empty() {
                scores = plan
                    .candidates
                    .iter()
                    .map(|c| AveragedScore {
                        rho: c.rho,
                        radius: c.radius,
                        singular: 0,
                        mean_log10_xi: 0.0,
                        mean_log10_sigma_max: 0.0,
                    })
                    .collect();
            }
            for (s, c) in scores.iter_mut().zip(&plan.candidates) {
                if c.metrics.singular || !c.metrics.xi.is_finite() {
                    s.singular += 1;
                } else {
                    s.mean_log10_xi += c.metrics.xi.log10();
                }
                s.mean_log10_sigma_max += c.metrics.sigma_max.max(f64::MIN_POSITIVE).log10();
            }
        }
        for s in &mut scores {
            let seen = self.draws - s.singular;
            s.mean_log10_xi = if seen == 0 { f64::INFINITY } else { s.mean_log10_xi / seen as f64 };
            s.mean_log10_sigma_max /= self.draws as f64;
        }
        Ok(scores)
    }
}

/// The chosen candidate (module docs): fewest singular draws, then least mean `log10 ξ`;
/// the largest mean `log10 σ_max` when every draw of every candidate is singular.
pub fn choose_averaged(scores: &[AveragedScore], draws: usize) -> usize {
    if scores.iter().all(|s| s.singular == draws) {
        let mut best = 0;
        for (j, s) in scores.iter().enumerate() {
            if s.mean_log10_sigma_max > scores[best].mean_log10_sigma_max {
                best = j;
            }
        }
        return best;
    }
    let mut best = 0;
    for (j, s) in scores.iter().enumerate() {
        let b = &scores[best];
        if (s.singular, s.mean_log10_xi) < (b.singular, b.mean_log10_xi) {
            best = j;
        }
    }
    best
}

impl Policy for AveragedPlanner {
    /// `planner_avg:K`.
    fn name(&self) -> String {
        format!("planner_avg:{}", self.draws)
    }

    fn act(&mut self, _obs: &[f32], view: &AgentView<'_>) -> Result<Action> {
        let scores = self.scores(view)?;
        let c = scores[choose_averaged(&scores, self.draws)];
        Ok(view.action_for(c.rho, c.radius))
    }
}
