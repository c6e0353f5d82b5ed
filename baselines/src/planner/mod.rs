//! The observability planner of Table 1 (Section IV) and eq. (37).
//!
//! At every decision (`t mod T_opt = 0`) the planner
//! 1. takes the current MAP estimate `Ω̂` as the nominal flow and the current vehicle states
//!    as the initial condition (transients included: Section IV, "the initial positions of
//!    each particle are used to calculate (21)");
//! 2. for every candidate formation `χ = (ρ, R)` ([`PlannerConfig::rho`] ×
//!    [`PlannerConfig::radius`]) simulates the closed loop (1), controller and truth
//!    dynamics both on `Ω̂` (the planner cannot know anything better), perturbs `Ω̂ ± ε_i e_i`
//!    and computes the empirical observability gramian (21) over the horizon
//!    ([`Horizon`], default `T_opt`);
//! 3. picks `χ* = argmin ξ(χ)`, eq. (37), with `ξ = 1/σ_min` (19) or another metric of the
//!    gramian ([`Metric`]), skipping singular gramians.
//!
//! The gramians are [`env_core::gramian`]'s: the nominal loop is
//! [`ClosedLoopSystem::from_loop`](env_core::gramian::ClosedLoopSystem::from_loop) of a
//! [`ClosedLoop`](env_core::closed_loop::ClosedLoop) on the estimate, swept with
//! [`sweep_formations`](env_core::gramian::sweep_formations) (candidates in parallel on
//! rayon's pool).
//!
//! # Files
//! | file | what | equation |
//! |---|---|---|
//! | `mod.rs` | [`ObservabilityPlanner`] (one decision: check, sweep, choose) and its [`Policy`] impl | Table 1 |
//! | `config.rs` | [`PlannerConfig`] (candidate grid `ρ × R`), [`Metric`], [`Horizon`], [`PlannerStart`] | (19), (20), (37) |
//! | `sweep.rs` | checks of the view; each candidate's nominal closed loop on `Ω̂` and its gramian, swept in parallel | (1), (21) |
//! | `plan.rs` | [`CandidateResult`], [`Plan`], [`PlanCurve`], [`choose`] (argmin and the fallback) | (37) |
//!
//! # What the planner sees
//! [`ObservabilityPlanner::plan`] takes an [`AgentView`]: vehicle states, the estimate, the
//! flow model (its family, not its parameters) and the settings of the closed loop and of
//! the gramian. [`env_core::env::Env::agent_view`] gives one at a decision; the Fig. 3 /
//! Fig. 5 sweeps write one by hand (`filter: None`, chosen states and estimate). The type has
//! no field for the true flow, so the planner cannot use it. The posterior
//! ([`AgentView::filter`]) is not used: the planner needs only its MAP, the estimate.
//!
//! # Singular candidates and the fallback
//! A candidate whose gramian is singular
//! ([`GramianMetrics::singular`](env_core::gramian::GramianMetrics::singular): some
//! direction of `Ω` leaves no trace in the outputs, e.g. `μ` for a formation that stays
//! inside `r̂_max`) is skipped, whatever the metric: its `ξ` is `+∞`. When **every**
//! candidate is singular the planner falls back to the candidate with the **largest
//! `σ_max`** (the first among equals) and flags the plan ([`Plan::fallback`]). Reasons:
//! * no candidate observes every parameter, so none is better by the chosen metric; `σ_max`
//!   is the information about the best-observed combination of parameters, and more of it
//!   still sharpens the posterior along that combination;
//! * the typical case is an estimate `r̂_max` so large that every candidate circle lies
//!   inside it (rank-one gramians, flow `v̂_max r / r̂_max`): there `σ_max` grows with the
//!   distance from the centre, so the fallback flies the widest reachable formation, which
//!   is where the measurements can show that `r̂_max` is too large;
//! * it is a pure function of the input, unlike "keep the previous formation" (which needs
//!   memory, and has no answer at the first decision).
//!
//! # Determinism
//! Each candidate's gramian is computed by one thread from the same template; the results
//! are collected in candidate order and the choice is made sequentially (strictly smaller
//! score wins, so ties go to the first candidate). The plan is therefore a pure function of
//! the input, identical for any number of threads.

mod config;
mod plan;
mod sweep;

pub use config::{Horizon, Metric, PlannerConfig, PlannerStart};
pub use plan::{CandidateResult, Plan, PlanCurve, choose};

use crate::Policy;
use env_core::Result;
use env_core::config::Validate;
use env_core::env::{AgentView, formation_to_action};

/// The observability planner (module docs). As a [`Policy`] it plans at every call of
/// [`Policy::act`] and keeps the last [`Plan`].
#[derive(Clone, Debug)]
pub struct ObservabilityPlanner {
    config: PlannerConfig,
    last: Option<Plan>,
}

impl ObservabilityPlanner {
    /// A planner with validated settings.
    pub fn new(config: PlannerConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config, last: None })
    }

    /// The planner of Section IV ([`PlannerConfig::paper`]).
    pub fn paper() -> Self {
        Self { config: PlannerConfig::paper(), last: None }
    }

    /// The settings.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// Table 1's analysis at one decision (module docs): every candidate's gramian about the
    /// estimate, and the choice. A pure function of `view` and the settings.
    ///
    /// Errors (named fields): an estimate outside the model's domain, a candidate outside
    /// the action bounds, a non-positive `T_opt` with the default horizon, a state count
    /// that does not fit the controller's informed flags, a gramian that cannot be formed.
    pub fn plan(&self, view: &AgentView<'_>) -> Result<Plan> {
        let cfg = &self.config;
        sweep::check_view(cfg, view)?;
        let candidates = sweep::evaluate(cfg, view)?;
        let (chosen, fallback) = choose(&candidates);
        let c = &candidates[chosen];
        // The paper's sign: the planner plans and flies `control.direction`.
        let action = formation_to_action(&view.action, c.rho, c.radius, view.control.direction);
        Ok(Plan {
            time: view.time,
            estimate: view.estimate.to_vec(),
            metric: cfg.metric,
            candidates,
            chosen,
            fallback,
            action,
        })
    }
}

impl Policy for ObservabilityPlanner {
    /// `planner`, or `planner:<metric>` for a metric other than `ξ`.
    fn name(&self) -> String {
        match self.config.metric {
            Metric::Xi => "planner".into(),
            m => format!("planner:{}", m.name()),
        }
    }

    fn reset(&mut self, _seed: Option<u64>) {
        self.last = None;
    }

    /// Plans on the view ([`ObservabilityPlanner::plan`]) and returns the chosen
    /// formation's action; the observation is not used.
    fn act(&mut self, _obs: &[f32], view: &AgentView<'_>) -> Result<crate::Action> {
        let plan = self.plan(view)?;
        let action = plan.action;
        self.last = Some(plan);
        Ok(action)
    }

    fn last_plan(&self) -> Option<&Plan> {
        self.last.as_ref()
    }
}
