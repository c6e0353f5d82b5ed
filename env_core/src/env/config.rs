//! [`EnvConfig`]: the settings of one environment, its named scenarios and their
//! validation (every error names the dotted field and the allowed range).

use super::observation::ObsLayout;
use crate::closed_loop::DynamicsConfig;
use crate::config::{StartConfig, Validate};
use crate::error::{Error, Result};
use crate::filter::FilterConfig;
use crate::flow::{AnyFlow, FlowConfig, FlowModel};
pub use crate::formation::ControlConfig;
use crate::formation::{check_interval, check_range};
use crate::gramian::GramianConfig;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// The reward returned by [`Env::step`](super::Env::step). Each is named after the info
/// field it is computed from ([`StepInfo`](super::StepInfo)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum RewardKind {
    /// `−estimate_error`: minus the normalised estimate error after the segment (default).
    #[default]
    EstimateError,
    /// `−min(log10 xi_true, xi_log10_cap)`: minus log10 of the unobservability index of the
    /// segment about the truth, capped. Turns the `xi_true` computation on.
    Unobservability,
    /// `information_gain`: the drop of the posterior entropy over the segment (nats).
    InformationGain,
}

/// Where the true flow of an episode comes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
#[non_exhaustive]
pub enum TruthConfig {
    /// The same flow every episode.
    Fixed {
        /// The flow (a moderate flow: `v_max < 1`).
        flow: FlowConfig,
    },
    /// A Rankine vortex drawn uniformly per episode from the box
    /// `r_max × v_max × mu` (each `[lo, hi]`).
    RandomRankine {
        /// `[lo, hi]` of `r_max` (length).
        r_max: [f64; 2],
        /// `[lo, hi]` of `v_max` (length / time), `hi < 1`.
        v_max: [f64; 2],
        /// `[lo, hi]` of `μ`.
        mu: [f64; 2],
    },
}

impl TruthConfig {
    /// The paper's Section IV truth, `Ω = (30, 0.5, 0.8)`.
    pub fn paper() -> Self {
        TruthConfig::Fixed { flow: FlowConfig::rankine(30.0, 0.5, 0.8) }
    }

    /// The `random` scenario's box: `r_max ∈ [15, 50]`, `v_max ∈ [0.2, 0.8]`,
    /// `μ ∈ [0.2, 1]` — inside the paper's prior `(0, 100] × [0.01, 1] × [0, 1]`, away from its
    /// edges (where the grid cannot bracket the truth), with `r_max ≤ 50` so the default
    /// start cluster (distance ≥ 60 from the centre) is outside `r_max`.
    pub fn random() -> Self {
        TruthConfig::RandomRankine { r_max: [15.0, 50.0], v_max: [0.2, 0.8], mu: [0.2, 1.0] }
    }

    /// The `hard` scenario's box: `r_max ∈ [10, 80]`, `v_max ∈ [0.1, 0.8]`, `μ ∈ [0.2, 1]`:
    /// wider than [`TruthConfig::random`] in `r_max` (the best centre distance moves with
    /// `r_max`) and down to weak vortices (`v_max = 0.1`, a signal of the order of the
    /// `hard` noise σ = 0.3 per axis: where to sample matters most when the flow is weak);
    /// inside the prior grid and away from its edges; `r_max ≤ 80` keeps the `hard` start
    /// (distance ≥ 90) outside the core.
    pub fn hard() -> Self {
        TruthConfig::RandomRankine { r_max: [10.0, 80.0], v_max: [0.1, 0.8], mu: [0.2, 1.0] }
    }

    /// The `adaptive` scenario's box: `r_max ∈ [10, 80]` as [`TruthConfig::hard`] (the
    /// best centre distance moves with `r_max`, and the start at distance 45 is inside the
    /// core for about half of the box, outside for the other half), `v_max ∈ [0.3, 0.8]`:
    /// a vortex that stands out of the noise (`v_max ≥ 3σ` at the core edge with σ = 0.1),
    /// so the outcome is decided by where the vehicles sample, not by a weak signal (in
    /// `hard`, with `v_max` down to 0.1 and σ = 0.3, 70 % of the per-seed variance of the
    /// best fixed formation is left when the truth is held); `μ ∈ [0.2, 1]` as `random`.
    pub fn adaptive() -> Self {
        TruthConfig::RandomRankine { r_max: [10.0, 80.0], v_max: [0.3, 0.8], mu: [0.2, 1.0] }
    }

    /// The flow model of the truth (its family).
    pub fn model(&self) -> AnyFlow {
        match self {
            TruthConfig::Fixed { flow } => flow.model(),
            TruthConfig::RandomRankine { .. } => FlowConfig::rankine(1.0, 0.5, 1.0).model(),
        }
    }

    fn validate(&self) -> Result<()> {
        match self {
            TruthConfig::Fixed { flow } => flow.validate(true).map_err(|e| e.in_field("flow")),
            TruthConfig::RandomRankine { r_max, v_max, mu } => {
                for (name, [lo, hi]) in [("r_max", r_max), ("v_max", v_max), ("mu", mu)] {
                    check_interval(name, [*lo, *hi])?;
                }
                // Both corners must be valid moderate flows.
                FlowConfig::rankine(r_max[0], v_max[0], mu[0]).validate(true)?;
                FlowConfig::rankine(r_max[1], v_max[1], mu[1]).validate(true)
            }
        }
    }

    pub(crate) fn draw<R: Rng + ?Sized>(&self, rng: &mut R, out: &mut [f64]) {
        match self {
            TruthConfig::Fixed { flow } => out.copy_from_slice(&flow.omega()),
            TruthConfig::RandomRankine { r_max, v_max, mu } => {
                for (o, [lo, hi]) in out.iter_mut().zip([r_max, v_max, mu]) {
                    *o = lo + (hi - lo) * rng.random::<f64>();
                }
            }
        }
    }
}

/// Who picks the turning direction, the sign of `ω₀` (the mapping:
/// [`action`](super::action)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum TurnChoice {
    /// The action is `(ρ, R)`; every formation turns `control.direction` (default: the
    /// paper's actions are formations `χ = (ρ, R)` of one turning direction).
    #[default]
    Fixed,
    /// The action is `(ρ, R, turn)`: the sign of `turn` is the sign of `ω₀` (`≥ 0`:
    /// counter-clockwise, `< 0`: clockwise), chosen at every decision; `control.direction`
    /// is then only the direction before the first decision (and the one the planner
    /// plans with).
    Agent,
}

impl TurnChoice {
    /// `"fixed"` or `"agent"`, as in the config.
    pub fn name(self) -> &'static str {
        match self {
            TurnChoice::Fixed => "fixed",
            TurnChoice::Agent => "agent",
        }
    }
}

/// The action's meaning: bounds of the physical formation an action maps to, and whether
/// the action also picks the turning direction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActionBounds {
    /// `[ρ_min, ρ_max]`: centre distance (length; default `[0, 80]`, the paper's sweep).
    pub rho: [f64; 2],
    /// `[R_min, R_max]`: circle radius `|ω₀|⁻¹` (length; default `[5, 40]`: tighter circles
    /// need turn rates beyond the vehicles' in the outer flow, wider ones leave the vortex).
    pub radius: [f64; 2],
    /// Who picks the sign of `ω₀`: `"fixed"` (default: `control.direction`, the action is
    /// `(ρ, R)`, as before this option existed) or `"agent"` (a third action component whose
    /// sign is the sign of `ω₀`: the turning direction moves the optimum, Fig. 3 notes).
    pub turn: TurnChoice,
}

impl Default for ActionBounds {
    fn default() -> Self {
        Self { rho: [0.0, 80.0], radius: [5.0, 40.0], turn: TurnChoice::Fixed }
    }
}

impl ActionBounds {
    /// Number of action components: 2 with [`TurnChoice::Fixed`], 3 with
    /// [`TurnChoice::Agent`].
    pub fn dim(&self) -> usize {
        match self.turn {
            TurnChoice::Fixed => 2,
            TurnChoice::Agent => 3,
        }
    }
}

/// Configuration of one environment. [`EnvConfig::paper`], [`EnvConfig::random`],
/// [`EnvConfig::hard`] and [`EnvConfig::adaptive`] are the named scenarios; every field can
/// be changed from them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// Number of vehicles `N` (default 5, Section IV).
    pub n_vehicles: usize,
    /// Integration (default RK4, `dt = 0.1`, which is also the measurement interval).
    pub dynamics: DynamicsConfig,
    /// Decision interval `T_opt` (time; default 50 s, Section IV). A multiple of `dt`.
    pub t_opt: f64,
    /// Mission length `T_final` (time; default 400 s, Section IV). A multiple of `t_opt`.
    pub t_final: f64,
    /// Grid filter: grid over the prior box (default the paper's 50³ grid), noise
    /// `σ = [0.1, 0.1]` (also the noise actually added to the measurements), path.
    pub filter: FilterConfig,
    /// The true flow (default: the paper's `Ω = (30, 0.5, 0.8)`).
    pub truth: TruthConfig,
    /// Initial states (default: a cluster of radius 10 about `(0, 70)`, outside `r_max`).
    pub start: StartConfig,
    /// Controller settings (default Theorem 2, `K = 0.1`, all informed, counter-clockwise).
    pub control: ControlConfig,
    /// Physical bounds of the action.
    pub action: ActionBounds,
    /// Gramian of the `unobservability` reward and of `info.xi_true` (ε = 20 %, eq. 21);
    /// its `horizon` is ignored: the segment is `t_opt` long.
    pub gramian: GramianConfig,
    /// The reward (default `estimate_error`).
    pub reward: RewardKind,
    /// Compute `info.xi_true`, the unobservability index `ξ` of the gramian (21) about the
    /// true `Ω` over each segment, even when the reward does not need it (default `false`:
    /// it is 6 extra closed-loop runs of the segment, ~60 % of a default step). Always on
    /// when `reward = "unobservability"`.
    pub compute_xi_true: bool,
    /// Cap of `log10 ξ` in the `unobservability` reward (default 12): a singular gramian
    /// (`ξ = +∞`) scores `−12`, and no finite `ξ` is punished harder.
    pub xi_log10_cap: f64,
    /// Length `L` dividing vehicle positions in the observation (default 100, the prior's
    /// `r_max` bound).
    pub position_scale: f64,
    /// Bound of the scaled positions in the observation (default 5); beyond it they are
    /// clipped.
    pub position_clip: f64,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl EnvConfig {
    /// The paper's Section IV mission: `Ω = (30, 0.5, 0.8)`, `N = 5`, start clustered outside
    /// `r_max`, uniform prior on the 50³ grid, random initial estimate, `T_opt = 50`,
    /// `T_final = 400`.
    pub fn paper() -> Self {
        Self {
            n_vehicles: 5,
            dynamics: DynamicsConfig::default(),
            t_opt: 50.0,
            t_final: 400.0,
            filter: FilterConfig::default(),
            truth: TruthConfig::paper(),
            start: StartConfig::Cluster { centre: [0.0, 70.0], spread: 10.0 },
            control: ControlConfig::default(),
            action: ActionBounds::default(),
            gramian: GramianConfig::default(),
            reward: RewardKind::EstimateError,
            compute_xi_true: false,
            xi_log10_cap: 12.0,
            position_scale: 100.0,
            position_clip: 5.0,
        }
    }

    /// The `random` scenario: as [`EnvConfig::paper`], the truth drawn per episode from
    /// [`TruthConfig::random`].
    pub fn random() -> Self {
        Self { truth: TruthConfig::random(), ..Self::paper() }
    }

    /// The `hard` scenario, meant to make the formation matter (the study
    /// `examples/scenario_study.rs` measures how much). As [`EnvConfig::paper`] except:
    ///
    /// | knob | value | reason |
    /// |---|---|---|
    /// | truth | drawn per episode from [`TruthConfig::hard`]: `r_max ∈ [10, 80]`, `v_max ∈ [0.1, 0.8]`, `μ ∈ [0.2, 1]` | a wide `r_max` range moves the informative radii (the core edge) from episode to episode, so no single circle sits on them for every truth; weak vortices (`v_max` down to 0.1) make the signal comparable to the noise |
    /// | `n_vehicles` | 3 | fewer vehicles sample fewer radii at a time, so where the circle is matters more (N = 5 in the paper) |
    /// | `filter.sigma` | `[0.3, 0.3]` (also the noise added) | three times the default 0.1: one pass through the core edge on the way in no longer pins `Ω`, the vehicles must loiter at informative radii |
    /// | `start` | cluster of radius 10 about `(0, 100)` | outside the largest `r_max` (80) by ≥ 10, as the paper starts outside `r_max` |
    /// | `action.radius` | `[5, 10]` | the paper's planner flies `R = 10`; with `R ≤ 10` a circle spans at most 20 in radius, so it cannot straddle every `r_max` of the box at once and `ρ` must track `r_max` (with `R` up to 40 a wide circle was a near-universal answer in the study) |
    ///
    /// `T_opt = 50`, `T_final = 400` (8 decisions), the grid (50³), the controller and the
    /// action's `ρ ∈ [0, 80]` are the paper's.
    pub fn hard() -> Self {
        Self {
            n_vehicles: 3,
            filter: FilterConfig { sigma: [0.3, 0.3], ..FilterConfig::default() },
            truth: TruthConfig::hard(),
            start: StartConfig::Cluster { centre: [0.0, 100.0], spread: 10.0 },
            action: ActionBounds { rho: [0.0, 80.0], radius: [5.0, 10.0], ..ActionBounds::default() },
            ..Self::paper()
        }
    }

    /// The `adaptive` scenario, where the best fixed formation depends on the truth (the
    /// study `examples/scenario_study.rs` measures it; README "Scenario study"). As
    /// [`EnvConfig::hard`] (N = 3, `R ∈ [5, 10]`, `ρ ∈ [0, 80]`, `T_opt = 50`,
    /// `T_final = 400`, so a policy of one acts in the other) except:
    ///
    /// | knob | value | reason |
    /// |---|---|---|
    /// | `start` | cluster of radius 5 about `(0, 45)` | vehicles launched from a fixed site (a ship, a mooring) that the vortex, of unknown size, may or may not cover: at distance 40–50 the start is inside the core when `r_max > 50` and outside when `r_max < 40`. To see both the core and the outer flow (all of `Ω`, PAPER_NOTES "gramian") the vehicles must cross `r_max`: inward when it is small, outward when it is large, so no single `ρ` is right for every truth. With the paper's start outside every core, the way in crosses `r_max` for any `ρ` below it and a small `ρ` is safe for every truth |
    /// | truth | [`TruthConfig::adaptive`]: `r_max ∈ [10, 80]`, `v_max ∈ [0.3, 0.8]`, `μ ∈ [0.2, 1]` | the `r_max` range of `hard` (from 4 to 16 circle radii `R = 5`, on both sides of the start); strong enough vortices that the signal, not the noise, decides |
    /// | `filter.sigma` | `[0.1, 0.1]` (the paper's default) | with `hard`'s σ = 0.3 the well-placed formations converge slowly and the mission-mean error is dominated by the first decisions, common to every formation |
    /// | `n_vehicles`, `action` | 3, `ρ ∈ [0, 80]`, `R ∈ [5, 10]` (as `hard`) | `R ≤ 10`: a circle spans at most 20 in radius, so it cannot reach both a small and a large core; `ρ ∈ [0, 80]` is the paper's sweep and covers the box (`ρ + R ≥ r_max` for every truth), nothing beyond |
    pub fn adaptive() -> Self {
        Self {
            filter: FilterConfig { sigma: [0.1, 0.1], ..FilterConfig::default() },
            truth: TruthConfig::adaptive(),
            start: StartConfig::Cluster { centre: [0.0, 45.0], spread: 5.0 },
            ..Self::hard()
        }
    }

    /// A named scenario: `"paper"`, `"random"`, `"hard"` or `"adaptive"`.
    pub fn named(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "random" => Ok(Self::random()),
            "hard" => Ok(Self::hard()),
            "adaptive" => Ok(Self::adaptive()),
            other => Err(Error::config("scenario", other, "`paper`, `random`, `hard` or `adaptive`")),
        }
    }

    /// Number of `dt` steps in one decision.
    pub fn steps_per_decision(&self) -> usize {
        (self.t_opt / self.dynamics.dt).round() as usize
    }

    /// Number of decisions in one episode.
    pub fn decisions(&self) -> usize {
        (self.t_final / self.t_opt).round() as usize
    }

    /// Length of the observation vector, `11 + 4N + d` with `d` the action dimension
    /// (`13 + 4N` by default; [`ObsLayout`]).
    pub fn obs_dim(&self) -> usize {
        self.layout().dim()
    }

    /// The observation layout of this config.
    pub fn layout(&self) -> ObsLayout {
        ObsLayout::with_action_dim(self.n_vehicles, self.action.dim())
    }

    /// Number of action components ([`ActionBounds::dim`]).
    pub fn action_dim(&self) -> usize {
        self.action.dim()
    }

    /// Whether a step computes `info.xi_true`: asked for, or needed by the reward.
    pub fn xi_true_needed(&self) -> bool {
        self.compute_xi_true || self.reward == RewardKind::Unobservability
    }

    /// Checks a truth `Ω` given for one episode (`reset(options={"truth": ...})`): valid
    /// parameters of the truth's model, a moderate flow, inside the prior grid box.
    pub fn check_truth(&self, omega: &[f64]) -> Result<()> {
        let model = self.truth.model();
        model.validate(omega)?;
        model.check_moderate(omega)?;
        for (axis, (spec, &x)) in self.filter.grid.axes.iter().zip(model.params().iter().zip(omega)) {
            if x < axis.lower || x > axis.upper {
                return Err(Error::config(
                    spec.name,
                    x,
                    format!("inside the prior grid [{}, {}]", axis.lower, axis.upper),
                ));
            }
        }
        Ok(())
    }
}

/// Most `dt` steps in one decision (`t_opt / dt`): one decision must stay a bounded
/// amount of work (1e7 steps ≈ minutes).
pub const MAX_STEPS_PER_DECISION: usize = 10_000_000;
/// Most decisions in one episode (`t_final / t_opt`).
pub const MAX_DECISIONS: usize = 1_000_000;

/// Whether `a` is a whole multiple of `b` (to 1e-9 relative).
fn is_multiple(a: f64, b: f64) -> bool {
    let k = (a / b).round();
    k >= 1.0 && (a - k * b).abs() <= 1e-9 * a.abs()
}

impl Validate for EnvConfig {
    fn validate(&self) -> Result<()> {
        crate::config::check_vehicles(self.n_vehicles)?;
        self.dynamics.validate().map_err(|e| e.in_field("dynamics"))?;
        check_range("t_opt", self.t_opt, 0.0, true, "(0, +inf), a multiple of dynamics.dt")?;
        if !is_multiple(self.t_opt, self.dynamics.dt) {
            return Err(Error::config(
                "t_opt",
                self.t_opt,
                format!("a multiple of dynamics.dt = {}", self.dynamics.dt),
            ));
        }
        if self.steps_per_decision() > MAX_STEPS_PER_DECISION {
            return Err(Error::config(
                "t_opt",
                self.t_opt,
                format!("at most {MAX_STEPS_PER_DECISION} steps of dynamics.dt = {}", self.dynamics.dt),
            ));
        }
        check_range("t_final", self.t_final, 0.0, true, "(0, +inf), a multiple of t_opt")?;
        if !is_multiple(self.t_final, self.t_opt) {
            return Err(Error::config(
                "t_final",
                self.t_final,
                format!("a multiple of t_opt = {}", self.t_opt),
            ));
        }
        if self.decisions() > MAX_DECISIONS {
            return Err(Error::config(
                "t_final",
                self.t_final,
                format!("at most {MAX_DECISIONS} decisions of t_opt"),
            ));
        }
        self.truth.validate().map_err(|e| e.in_field("truth"))?;
        if let TruthConfig::RandomRankine { r_max, v_max, mu } = &self.truth {
            // The box the truth is drawn from must lie inside the prior grid (DESIGN.md).
            for (i, (name, [lo, hi])) in
                [("r_max", r_max), ("v_max", v_max), ("mu", mu)].into_iter().enumerate()
            {
                if let Some(axis) = self.filter.grid.axes.get(i) {
                    if *lo < axis.lower || *hi > axis.upper {
                        return Err(Error::config(
                            format!("truth.{name}"),
                            format!("[{lo}, {hi}]"),
                            format!("inside the prior grid [{}, {}]", axis.lower, axis.upper),
                        ));
                    }
                }
            }
        }
        self.filter.validate_for(&self.truth.model()).map_err(|e| e.in_field("filter"))?;
        self.start.validate(self.n_vehicles).map_err(|e| e.in_field("start"))?;
        let (b, r) = (self.action.rho, self.action.radius);
        if !(b[0].is_finite() && b[1].is_finite() && 0.0 <= b[0] && b[0] <= b[1]) {
            return Err(Error::config(
                "action.rho",
                format!("[{}, {}]", b[0], b[1]),
                "finite [lo, hi], 0 <= lo <= hi",
            ));
        }
        if !(r[0].is_finite() && r[1].is_finite() && 0.0 < r[0] && r[0] <= r[1]) {
            return Err(Error::config(
                "action.radius",
                format!("[{}, {}]", r[0], r[1]),
                "finite [lo, hi], 0 < lo <= hi",
            ));
        }
        self.control.validate(self.n_vehicles).map_err(|e| e.in_field("control"))?;
        self.gramian.validate().map_err(|e| e.in_field("gramian"))?;
        check_range("xi_log10_cap", self.xi_log10_cap, 0.0, true, "(0, +inf)")?;
        check_range("position_scale", self.position_scale, 0.0, true, "(0, +inf)")?;
        if !(self.position_clip > 0.0 && self.position_clip <= 1e6) {
            // Beyond 1e6 the f32 observation bounds lose meaning (and overflow at 3.4e38).
            return Err(Error::config("position_clip", self.position_clip, "(0, 1e6]"));
        }
        Ok(())
    }
}

/// What [`Env::reset_with`](super::Env::reset_with) may change for one episode (Python's
/// `reset(options=...)`). Unknown keys are an error naming the allowed ones.
///
/// The episode's random draws are made in the same order whatever the options (truth,
/// start, initial estimate, then the measurement noise): a given option replaces its draw,
/// which is still made, so the same seed gives the same initial estimate and the same noise
/// with or without options. A `start` option of a random kind draws from its own stream
/// (the episode's key, ChaCha stream 1).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResetOptions {
    /// The true `Ω` of this episode, in the order of the model's parameters (Rankine:
    /// `[r_max, v_max, mu]`): a moderate flow inside the prior grid box. `None`: drawn from
    /// [`EnvConfig::truth`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth: Option<Vec<f64>>,
    /// The vehicles' start of this episode. `None`: [`EnvConfig::start`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<StartConfig>,
}

impl ResetOptions {
    /// The allowed keys, for error messages.
    pub const KEYS: &'static str = "`truth` ([r_max, v_max, mu]) and `start` (a start config: `{\"kind\": \"cluster\", \"centre\": [x, y], \"spread\": s}`, `uniform` or `fixed`)";

    /// Options from a JSON object (Python's `reset(options=...)`, the server's `reset`). An
    /// unknown key or a bad value is an [`Error::Config`] naming `options` and the allowed
    /// keys. Not yet checked against an env's config ([`ResetOptions::validate`]).
    pub fn from_json(text: &str) -> Result<Self> {
        let de = &mut serde_json::Deserializer::from_str(text);
        serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let field = if path == "." || path.is_empty() {
                "options".to_string()
            } else {
                format!("options.{path}")
            };
            Error::config(
                field,
                e.into_inner(),
                format!("a JSON object with at most the keys {}", Self::KEYS),
            )
        })
    }

    /// Whether no option is set.
    pub fn is_empty(&self) -> bool {
        self.truth.is_none() && self.start.is_none()
    }

    /// Checks the options against `config` (errors name `options.truth.<param>` or
    /// `options.start.<field>`).
    pub fn validate(&self, config: &EnvConfig) -> Result<()> {
        if let Some(t) = &self.truth {
            config.check_truth(t).map_err(|e| e.in_field("options.truth"))?;
        }
        if let Some(s) = &self.start {
            s.validate(config.n_vehicles).map_err(|e| e.in_field("options.start"))?;
        }
        Ok(())
    }
}
