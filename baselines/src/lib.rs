//! # baselines
//!
//! Policies for the vortex-gym environment ([`env_core::env::Env`]): the paper's
//! observability planner (DeVries, Majumdar, Paley, ICUAS 2012, Table 1), the policies an
//! active-sensing engineer writes first (they read the posterior), and simple references.
//!
//! | type | what it does |
//! |---|---|
//! | [`ObservabilityPlanner`] | Table 1 / eq. (37): sweeps candidate formations `χ = (ρ, R)`, simulates the closed loop (1) from the current vehicle states over the horizon with the current MAP estimate as the nominal flow, computes the empirical gramian (21) of each and picks the smallest unobservability index `ξ` (19) (or another metric) |
//! | [`FixedPolicy`] | always the same formation `(ρ, R)` |
//! | [`HysteresisPlanner`] | the planner, leaving the held formation only for an optimum at least `margin` decades of `ξ` better, so the formation can settle |
//! | [`RandomPolicy`] | a formation drawn uniformly from the action box at every decision (seeded) |
//! | [`CertaintyEquivalentPolicy`] | the best fixed formation of the [`FormationTable`] cell holding the MAP |
//! | [`BayesTablePolicy`] | the formation of least posterior-expected table error (QMDP-style) |
//! | [`InformationGainPolicy`] | the largest expected entropy drop over the next segment, simulated with the env's filter under posterior draws |
//! | [`AveragedPlanner`] | the planner's `log ξ` averaged over posterior draws instead of taken at the MAP |
//!
//! Every policy implements [`Policy`]: the observation and the environment's
//! [`AgentView`] in, an [`Action`] in `[−1, 1]^d` out (`d = 2`, `(ρ, R)`; `d = 3` with
//! `action.turn = "agent"`, the third component's sign the turning direction: the policies
//! here turn `control.direction`, the planner's paper sign). The view holds what an agent could know
//! (vehicle states, the posterior and its MAP, the settings of the closed loop) and never
//! the true flow, so no policy can read the truth: that is enforced by the types. The same
//! trait drives the Rust rollouts (`examples/rollout.rs`, `examples/policy_study.rs`), the
//! server and the Python package.
//!
//! ```
//! use baselines::{ObservabilityPlanner, Policy};
//! use env_core::env::{Env, EnvConfig};
//!
//! let mut env = Env::new(EnvConfig { t_final: 50.0, ..EnvConfig::paper() }).unwrap();
//! let mut obs = vec![0.0; env.obs_dim()];
//! env.reset(Some(3), &mut obs).unwrap();
//! let mut planner = ObservabilityPlanner::paper();
//! planner.reset(Some(3));
//! let action = planner.act(&obs, &env.agent_view()).unwrap();
//! let plan = planner.last_plan().unwrap();
//! assert_eq!(plan.candidates.len(), 41); // ρ = 0, 2, …, 80 with R = 10
//! let (_, terminated, _) = env.step(&action, &mut obs).unwrap();
//! assert!(terminated);
//! assert!((env.info().rho - plan.rho()).abs() < 5e-6); // actions are f32 values
//! ```

pub mod averaged;
pub mod info_gain;
pub mod planner;
pub mod policy;
pub mod posterior;
pub mod table;
pub mod table_policy;

pub use averaged::AveragedPlanner;
pub use env_core::{Error, Result};
pub use info_gain::{InfoGainConfig, InformationGainPolicy};
pub use planner::{
    CandidateResult, Horizon, Metric, ObservabilityPlanner, Plan, PlannerConfig, PlannerStart,
};
pub use policy::{FixedPolicy, HysteresisPlanner, RandomPolicy, parse_policy};
pub use table::FormationTable;
pub use table_policy::{BayesTablePolicy, CertaintyEquivalentPolicy};

pub use env_core::env::Action;
use env_core::env::AgentView;

/// A decision rule of the environment: observation and agent view in, action out.
///
/// Call [`Policy::reset`] after every [`env_core::env::Env::reset`] (with the same seed) and
/// [`Policy::act`] before every [`env_core::env::Env::step`], with the observation the
/// environment wrote and its [`env_core::env::Env::agent_view`]. The action is in
/// `[−1, 1]^d` (`d = view.action.dim()`) and maps affinely to the physical formation
/// `(ρ, R)` within `view.action`, plus the turn sign when `d = 3`
/// ([`env_core::env::formation_to_action`]).
///
/// The trait is object safe (`Box<dyn Policy>`) and `Send`, so servers and thread pools can
/// hold policies.
pub trait Policy: Send {
    /// A short name for tables and files, e.g. `planner`, `fixed:30,10`, `random:0`.
    fn name(&self) -> String;

    /// Starts an episode. With `seed` (the episode's seed), a stochastic policy re-seeds so
    /// the episode is reproducible; deterministic policies ignore it. Default: nothing.
    fn reset(&mut self, seed: Option<u64>) {
        let _ = seed;
    }

    /// The action for the decision at `view.time`. `obs` is the environment's observation
    /// vector (layout in [`env_core::env`]); `view` what the agent may know. Errors name the
    /// cause (a formation outside the action bounds, a bad setting), never panic.
    fn act(&mut self, obs: &[f32], view: &AgentView<'_>) -> Result<Action>;

    /// The planner's analysis behind the last action (every candidate and its gramian
    /// metrics), for policies that plan; `None` otherwise (default).
    fn last_plan(&self) -> Option<&Plan> {
        None
    }
}

impl<P: Policy + ?Sized> Policy for Box<P> {
    fn name(&self) -> String {
        (**self).name()
    }
    fn reset(&mut self, seed: Option<u64>) {
        (**self).reset(seed);
    }
    fn act(&mut self, obs: &[f32], view: &AgentView<'_>) -> Result<Action> {
        (**self).act(obs, view)
    }
    fn last_plan(&self) -> Option<&Plan> {
        (**self).last_plan()
    }
}
