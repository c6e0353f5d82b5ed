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
//! [`ClosedLoopSystem::from_loop`] of a [`ClosedLoop`] on the estimate, swept with
//! [`sweep_formations`] (candidates in parallel on rayon's pool).
//!
//! # What the planner sees
//! [`ObservabilityPlanner::plan`] takes a [`PlannerInput`]: vehicle states, the estimate,
//! the flow model (its family, not its parameters) and the settings of the closed loop and
//! of the gramian. The only ways to get one are [`PlannerInput::from`] an
//! [`AgentView`] (which has no truth) or writing the fields by hand; neither type has a
//! field for the true flow, so the planner cannot use it.
//!
//! # Singular candidates and the fallback
//! A candidate whose gramian is singular ([`GramianMetrics::singular`]: some direction of
//! `Ω` leaves no trace in the outputs, e.g. `μ` for a formation that stays inside `r̂_max`)
//! is skipped, whatever the metric: its `ξ` is `+∞`. When **every** candidate is singular
//! the planner falls back to the candidate with the **largest `σ_max`** (the first among
//! equals) and flags the plan ([`Plan::fallback`]). Reasons:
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

use crate::Policy;
use env_core::closed_loop::{ClosedLoop, DynamicsConfig};
use env_core::config::Validate;
use env_core::env::{ActionBounds, AgentView, ControlConfig, formation_to_action};
use env_core::flow::{AnyFlow, FlowModel, Vec2};
use env_core::formation::{FormationControl, state_on_circle};
use env_core::gramian::{
    ClosedLoopSystem, Gramian, GramianConfig, GramianMetrics, sweep_formations, sweep_with,
};
use env_core::vehicle::VehicleState;
use env_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// The gramian metric the planner optimises (Section II-B).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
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
pub enum Horizon {
    /// The decision interval `T_opt` of the input (default: Section IV plans over the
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
    fn uniform(self) -> bool {
        !matches!(self, Horizon::Orbits(_))
    }
}

/// Where the vehicles of each candidate's simulation start.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum PlannerStart {
    /// From the input's current vehicle states, transients included (default: Table 1).
    #[default]
    Current,
    /// Each candidate's vehicles start *on* its own circle (centre `(0, ρ)`), at these polar
    /// angles about the centre (rad; `−π/2` is the point nearest the vortex centre),
    /// heading tangent to the circle in the estimated flow: the paper's Fig. 3 / Fig. 5
    /// setting, "to eliminate the effect of transient behavior". The input's states are
    /// ignored; `N` is the number of angles.
    OnCircle {
        /// One polar angle per vehicle (rad, finite).
        angles: Vec<f64>,
    },
}

/// Settings of the [`ObservabilityPlanner`]. Candidates are every `(ρ, R)` of
/// `rho × radius`, ordered radius-major: candidate `i · rho.len() + j` is
/// `(rho[j], radius[i])`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Candidate centre distances `ρ` (length; default `0, 2, …, 80`, the paper's sweep;
    /// each finite and ≥ 0, at least one). Must lie in the input's action bounds.
    pub rho: Vec<f64>,
    /// Candidate circle radii `R = |ω₀|⁻¹` (length; default `[10]`: Section IV holds
    /// `R = 10`; each finite and > 0, at least one). Must lie in the input's action bounds.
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

/// What the planner may know at a decision: everything of an [`AgentView`] the closed loop
/// needs, and no truth (there is no field for it).
#[derive(Clone, Copy, Debug)]
pub struct PlannerInput<'a> {
    /// Mission time (time), recorded in the plan.
    pub time: f64,
    /// Decision interval `T_opt` (time): the default horizon.
    pub t_opt: f64,
    /// Current vehicle states (the initial condition of every candidate simulation).
    pub states: &'a [VehicleState],
    /// The current estimate `Ω̂` (the MAP): the nominal flow of the gramian, and the flow
    /// the controller flies on.
    pub estimate: &'a [f64],
    /// The flow model (the family; its parameters are the estimate).
    pub model: AnyFlow,
    /// Integration and actuation settings.
    pub dynamics: DynamicsConfig,
    /// Controller settings (gain, turning direction, law, informed flags).
    pub control: &'a ControlConfig,
    /// Physical bounds of the action: every candidate must lie inside.
    pub action: ActionBounds,
    /// Gramian settings (`ε`, floor, centring, controller flow of the perturbed runs); the
    /// horizon is the planner's ([`PlannerConfig::horizon`]).
    pub gramian: GramianConfig,
}

impl<'a> From<&AgentView<'a>> for PlannerInput<'a> {
    fn from(view: &AgentView<'a>) -> Self {
        Self {
            time: view.time,
            t_opt: view.t_opt,
            states: view.states,
            estimate: view.estimate,
            model: view.model,
            dynamics: view.dynamics,
            control: view.control,
            action: view.action,
            gramian: view.gramian,
        }
    }
}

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
    /// Every candidate, in [`PlannerConfig::candidates`] order.
    pub candidates: Vec<CandidateResult>,
    /// Index of the chosen candidate.
    pub chosen: usize,
    /// Whether every candidate was singular and the fallback chose (module docs).
    pub fallback: bool,
    /// The action in `[−1, 1]²` for the chosen formation.
    pub action: [f64; 2],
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

/// The chosen candidate: the smallest finite score (the first among equals), else the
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

    /// [`ObservabilityPlanner::plan`] on what an agent view holds.
    pub fn plan_view(&self, view: &AgentView<'_>) -> Result<Plan> {
        self.plan(&PlannerInput::from(view))
    }

    /// Table 1's analysis at one decision (module docs): every candidate's gramian about the
    /// estimate, and the choice. A pure function of `input` and the settings.
    ///
    /// Errors (named fields): an estimate outside the model's domain, a candidate outside
    /// the action bounds, a non-positive `T_opt` with the default horizon, a state count
    /// that does not fit the controller's informed flags, a gramian that cannot be formed.
    pub fn plan(&self, input: &PlannerInput<'_>) -> Result<Plan> {
        let cfg = &self.config;
        let model = input.model;
        model.validate(input.estimate).map_err(|e| e.in_field("estimate"))?;
        let [rho_lo, rho_hi] = input.action.rho;
        let [r_lo, r_hi] = input.action.radius;
        for (k, &rho) in cfg.rho.iter().enumerate() {
            if !(rho_lo <= rho && rho <= rho_hi) {
                return Err(Error::config(
                    format!("planner.rho[{k}]"),
                    rho,
                    format!("[{rho_lo}, {rho_hi}] (the action bounds)"),
                ));
            }
        }
        for (k, &r) in cfg.radius.iter().enumerate() {
            if !(r_lo <= r && r <= r_hi) {
                return Err(Error::config(
                    format!("planner.radius[{k}]"),
                    r,
                    format!("[{r_lo}, {r_hi}] (the action bounds)"),
                ));
            }
        }
        if cfg.horizon == Horizon::TOpt && !(input.t_opt.is_finite() && input.t_opt > 0.0) {
            return Err(Error::config("t_opt", input.t_opt, "(0, +inf) (the planner's horizon)"));
        }
        let mut gcfg = input.gramian;
        if let Some(e) = cfg.eps_fraction {
            gcfg.eps_fraction = e;
        }

        // Groups of candidates sharing a horizon: all of them, or one group per radius.
        let groups: Vec<Vec<(f64, f64)>> = if cfg.horizon.uniform() {
            vec![cfg.candidates()]
        } else {
            cfg.radius.iter().map(|&r| cfg.rho.iter().map(|&p| (p, r)).collect()).collect()
        };
        let template = match &cfg.start {
            PlannerStart::Current => {
                let (rho, radius) = (cfg.rho[0], cfg.radius[0]);
                Some(nominal_system(input, input.states.to_vec(), rho, radius)?)
            }
            PlannerStart::OnCircle { .. } => None,
        };
        let mut candidates = Vec::with_capacity(cfg.rho.len() * cfg.radius.len());
        for group in &groups {
            let mut g = gcfg;
            g.horizon = cfg.horizon.for_radius(input.t_opt, group[0].1);
            let results: Vec<Result<Gramian>> = match (&cfg.start, &template) {
                (PlannerStart::Current, Some(system)) => sweep_formations(system, group, &g),
                (PlannerStart::OnCircle { angles }, _) => {
                    sweep_with(group, |&(rho, radius)| on_circle_system(input, angles, rho, radius), &g)
                }
                (PlannerStart::Current, None) => unreachable!("the template is built for `current`"),
            };
            for (&(rho, radius), r) in group.iter().zip(results) {
                let gram =
                    r.map_err(|e| e.in_field(&format!("planner.candidate(rho={rho}, radius={radius})")))?;
                let score = cfg.metric.score(&gram.metrics);
                candidates.push(CandidateResult {
                    rho,
                    radius,
                    horizon: gram.horizon,
                    metrics: gram.metrics,
                    score,
                });
            }
        }
        let (chosen, fallback) = choose(&candidates);
        let c = &candidates[chosen];
        let action = formation_to_action(&input.action, c.rho, c.radius);
        Ok(Plan {
            time: input.time,
            estimate: input.estimate.to_vec(),
            metric: cfg.metric,
            candidates,
            chosen,
            fallback,
            action,
        })
    }
}

/// The planner's nominal closed loop: vehicles from `states`, controller and truth dynamics
/// on the estimate, formation `(rho, radius)`; as a gramian system about the estimate.
fn nominal_system(
    input: &PlannerInput<'_>,
    states: Vec<VehicleState>,
    rho: f64,
    radius: f64,
) -> Result<ClosedLoopSystem<AnyFlow>> {
    let n = states.len();
    let control =
        FormationControl::new(&input.control.formation(rho, radius), n).map_err(|e| e.in_field("control"))?;
    // `ClosedLoop::new` requires a moderate truth; the gramian system replaces it by the
    // estimate at once (`from_loop` checks only the model's domain), so an estimate at the
    // edge of the prior (v̂_max = 1) can be planned on. The stand-in is never simulated.
    let stand_in = moderate_stand_in(&input.model, input.estimate)?;
    let sim =
        ClosedLoop::new(input.model, stand_in, input.estimate.to_vec(), control, input.dynamics, states)?;
    ClosedLoopSystem::from_loop(&sim, input.estimate, input.gramian.control)
}

/// The estimate when it is a moderate flow; otherwise the estimate with its amplitude
/// parameter set to zero (a still flow), when the model has one.
fn moderate_stand_in(model: &AnyFlow, estimate: &[f64]) -> Result<Vec<f64>> {
    let err = match model.check_moderate(estimate) {
        Ok(()) => return Ok(estimate.to_vec()),
        Err(e) => e,
    };
    if let Some(a) = model.amplitude_index() {
        let mut still = estimate.to_vec();
        still[a] = 0.0;
        if model.validate(&still).is_ok() && model.check_moderate(&still).is_ok() {
            return Ok(still);
        }
    }
    Err(err.in_field("estimate"))
}

/// The Fig. 3 / Fig. 5 system of one candidate: vehicles on the circle of centre `(0, ρ)`
/// at `angles`, heading tangent in the estimated flow ([`state_on_circle`]).
fn on_circle_system(
    input: &PlannerInput<'_>,
    angles: &[f64],
    rho: f64,
    radius: f64,
) -> Result<ClosedLoopSystem<AnyFlow>> {
    let omega0 = input.control.direction.sign() / radius;
    let centre = Vec2::new(0.0, rho);
    let states: Vec<VehicleState> =
        angles.iter().map(|&a| state_on_circle(&input.model, input.estimate, centre, omega0, a)).collect();
    nominal_system(input, states, rho, radius)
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
    fn act(&mut self, _obs: &[f32], view: &AgentView<'_>) -> Result<[f64; 2]> {
        let plan = self.plan_view(view)?;
        let action = plan.action;
        self.last = Some(plan);
        Ok(action)
    }

    fn last_plan(&self) -> Option<&Plan> {
        self.last.as_ref()
    }
}
