//! The reference policies: a fixed formation, uniformly random formations, the planner with
//! hysteresis, and [`parse_policy`] for the command-line names of every policy.

use crate::Action;
use crate::planner::ObservabilityPlanner;
use crate::{Policy, Result};
use env_core::Error;
use env_core::env::{AgentView, TurnChoice, formation_to_action};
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

    fn act(&mut self, _obs: &[f32], view: &AgentView<'_>) -> Result<Action> {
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
        Ok(formation_to_action(&view.action, self.rho, self.radius, view.control.direction))
    }
}

/// An action drawn uniformly from `[−1, 1]^d` at every decision: `ρ` and `R` uniform within
/// the action bounds (and with `action.turn = "agent"` a third uniform component, so either
/// turning direction with probability ½; drawn after the first two, so the `(ρ, R)` draws
/// of the default action are unchanged).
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

    fn act(&mut self, _obs: &[f32], view: &AgentView<'_>) -> Result<Action> {
        let a = 2.0 * self.rng.random::<f64>() - 1.0;
        let b = 2.0 * self.rng.random::<f64>() - 1.0;
        Ok(match view.action.turn {
            TurnChoice::Agent => [a, b, 2.0 * self.rng.random::<f64>() - 1.0].into(),
            _ => [a, b].into(),
        })
    }
}

/// The observability planner with hysteresis: it plans every decision (Table 1) but leaves
/// the formation it holds only when the new optimum's unobservability index beats the held
/// formation's, evaluated in the same sweep from the same states, by at least `margin`
/// decades: `log10 ξ(held) − log10 ξ(χ*) ≥ margin` (or the held one is singular and `χ*` is
/// not). Otherwise it holds, so Theorem 2's formation can settle (it needs 360-520 s to
/// converge, longer than `T_opt`; the paper's planner often jumps across ρ between
/// decisions, the README's Figs. 7-8 notes). The held formation is always a candidate of
/// the sweep (it was chosen from it). `margin = 0` is the paper's planner.
#[derive(Clone, Debug)]
pub struct HysteresisPlanner {
    planner: ObservabilityPlanner,
    margin: f64,
    held: Option<(f64, f64, Action)>,
}

impl HysteresisPlanner {
    /// The paper's planner with a switching margin of `margin` decades of `ξ` (finite, ≥ 0).
    pub fn new(planner: ObservabilityPlanner, margin: f64) -> Result<Self> {
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(Error::config("hysteresis.margin", margin, "[0, +inf) decades of xi"));
        }
        Ok(Self { planner, margin, held: None })
    }
}

impl Policy for HysteresisPlanner {
    /// `hysteresis:MARGIN`.
    fn name(&self) -> String {
        format!("hysteresis:{}", self.margin)
    }

    fn reset(&mut self, seed: Option<u64>) {
        self.planner.reset(seed);
        self.held = None;
    }

    fn act(&mut self, obs: &[f32], view: &AgentView<'_>) -> Result<Action> {
        let action = self.planner.act(obs, view)?;
        let plan = self.planner.last_plan().expect("the planner keeps its plan");
        let best = &plan.candidates[plan.chosen];
        let held = self.held.and_then(|(rho, radius, a)| {
            plan.candidates.iter().find(|c| c.rho == rho && c.radius == radius).map(|c| (c, a))
        });
        let keep = match held {
            // A new episode (time 0) or a held formation outside this sweep: follow the plan.
            _ if view.time == 0.0 => false,
            None => false,
            Some((h, _)) => {
                let (xh, xb) = (h.metrics.xi, best.metrics.xi);
                let better = if xh.is_finite() {
                    xb.is_finite() && xh.log10() - xb.log10() >= self.margin
                } else {
                    xb.is_finite()
                };
                !better && !plan.fallback
            }
        };
        if keep {
            return Ok(held.expect("kept formations are held").1);
        }
        self.held = Some((best.rho, best.radius, action));
        Ok(action)
    }

    fn last_plan(&self) -> Option<&crate::Plan> {
        self.planner.last_plan()
    }
}

/// Posterior draws of `planner_avg` without `:K`.
pub const AVERAGED_DRAWS: usize = 8;

/// The policy named by `spec`:
///
/// | spec | policy |
/// |---|---|
/// | `planner` | [`ObservabilityPlanner::paper`] |
/// | `planner:METRIC` | the same with another [`crate::Metric`] (`xi`, `condition`, `trace`, `det`, `sigma_max`) |
/// | `fixed:RHO,R` | [`FixedPolicy`] |
/// | `hysteresis:MARGIN` | [`HysteresisPlanner`] on the paper's planner |
/// | `random` or `random:SEED` | [`RandomPolicy`] (seed 0 by default) |
/// | `ce:SCENARIO` | [`crate::CertaintyEquivalentPolicy`] on the shipped table of `SCENARIO` |
/// | `bayes:SCENARIO` | [`crate::BayesTablePolicy`] on the shipped table of `SCENARIO` |
/// | `eig` or `eig:K` | [`crate::InformationGainPolicy`] with `K` posterior draws (default [`crate::InfoGainConfig::default`]'s) |
/// | `planner_avg` or `planner_avg:K` | [`crate::AveragedPlanner`] with `K` posterior draws (default 8) |
pub fn parse_policy(spec: &str) -> Result<Box<dyn Policy>> {
    let allowed = "`planner`, `planner:METRIC`, `hysteresis:MARGIN`, `fixed:RHO,R`, `random[:SEED]`, `ce:SCENARIO`, \
         `bayes:SCENARIO`, `eig[:K]` or `planner_avg[:K]`";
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
        ("hysteresis", Some(m)) => {
            let margin: f64 = m.trim().parse().map_err(|_| bad())?;
            Ok(Box::new(HysteresisPlanner::new(ObservabilityPlanner::paper(), margin)?))
        }
        ("fixed", Some(a)) => {
            let (rho, radius) = a.split_once(',').ok_or_else(bad)?;
            let rho: f64 = rho.trim().parse().map_err(|_| bad())?;
            let radius: f64 = radius.trim().parse().map_err(|_| bad())?;
            Ok(Box::new(FixedPolicy::new(rho, radius)?))
        }
        ("random", None) => Ok(Box::new(RandomPolicy::new(0))),
        ("random", Some(s)) => Ok(Box::new(RandomPolicy::new(s.trim().parse().map_err(|_| bad())?))),
        ("ce", Some(name)) => Ok(Box::new(crate::CertaintyEquivalentPolicy::named(name.trim())?)),
        ("bayes", Some(name)) => Ok(Box::new(crate::BayesTablePolicy::named(name.trim())?)),
        ("eig", k) => {
            let mut config = crate::InfoGainConfig::default();
            if let Some(k) = k {
                config.draws = k.trim().parse().map_err(|_| bad())?;
            }
            Ok(Box::new(crate::InformationGainPolicy::new(config)?))
        }
        ("planner_avg", k) => {
            let draws = match k {
                Some(k) => k.trim().parse().map_err(|_| bad())?,
                None => AVERAGED_DRAWS,
            };
            Ok(Box::new(crate::AveragedPlanner::new(crate::PlannerConfig::paper(), draws)?))
        }
        _ => Err(bad()),
    }
}
