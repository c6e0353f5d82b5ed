//! The reinforcement-learning environment: one decision is one formation `χ = (ρ, R)` flown
//! for `T_opt` seconds of the paper's Table 1 loop.
//!
//! Every `dt` of a decision segment:
//! 1. the estimated flow from the current estimate `Ω̂` (the MAP of the filter);
//! 2. Theorem 2 control (33) towards the action's formation;
//! 3. the truth dynamics (one RK4 step of the closed loop);
//! 4. noisy measurements `α̃_k = f(r_k; Ω) + η_k`, `η_k ~ N(0, σ²)` per axis, at every vehicle;
//! 5. the grid filter update (25) and the new MAP `Ω̂`.
//!
//! # Action
//! `Box(−1, 1, (2,))`, mapped affinely to `ρ ∈ [rho_min, rho_max]` (default `[0, 80]`) and
//! `R ∈ [radius_min, radius_max]` (default `[5, 40]`): `x = lo + (a + 1)/2 · (hi − lo)`.
//! Components outside `[−1, 1]` are clipped and counted in [`StepInfo::action_clipped`];
//! a NaN or infinite component is an [`Error::Action`] and leaves the state unchanged.
//!
//! # Observation
//! `13 + 4N` values (`f32` at the boundary), every one inside [`Env::observation_bounds`]:
//!
//! | index | value | range |
//! |---|---|---|
//! | `0..3` | MAP `(r̂_max, v̂_max, μ̂)`, normalised `(x − lo)/(hi − lo)` by the grid box | `[0, 1]` |
//! | `3..6` | posterior mean, normalised likewise | `[0, 1]` |
//! | `6..9` | posterior standard deviation / `(hi − lo)` | `[0, 0.5]` |
//! | `9` | posterior entropy / `ln(grid size)` | `[0, 1]` |
//! | `10 + 4k .. 14 + 4k` | vehicle `k`: `x/L`, `y/L` (clipped to `±pos_clip`), `cos γ`, `sin γ` | `[−pos_clip, pos_clip]`, `[−1, 1]` |
//! | `10 + 4N, 11 + 4N` | previous action (0 after reset) | `[−1, 1]` |
//! | `12 + 4N` | fraction of the mission elapsed `t / T_final` | `[0, 1]` |
//!
//! `L` is [`EnvConfig::position_scale`] (default 100), `pos_clip` is
//! [`EnvConfig::position_clip`] (default 5), `γ` is the inertial course (11).
//!
//! # Reward ([`RewardKind`])
//! * `estimate_error` (default): `−‖(Ω̂ − Ω) / span‖₂` after the segment, `span` the grid box.
//! * `unobservability`: `−min(log10 ξ, xi_log10_cap)` with `ξ` the unobservability index of
//!   the empirical gramian (21) about the true `Ω` over the segment just flown (from the
//!   states at its start, with the applied `χ`, the controller on the true flow);
//!   `ξ = +∞` (singular gramian, e.g. a formation inside `r_max`) gives `−xi_log10_cap`.
//! * `information_gain`: the drop in posterior entropy over the segment (nats).
//!
//! [`StepInfo`] carries all three figures whatever the choice.
//!
//! # Episode end
//! `terminated` once `t ≥ T_final` (default 400 s: 8 decisions); `truncated` is never set
//! here (only by wrappers). Stepping a finished episode is [`Error::EpisodeFinished`].
//!
//! # Seeding
//! [`Env::reset`] with a seed re-seeds the episode stream (ChaCha8): the same seed gives a
//! bit-identical episode. Without a seed the stream continues. The draws happen in a fixed
//! order: truth (random scenario), start states, initial estimate, then the measurement
//! noise of every step.

use crate::closed_loop::{ClosedLoop, DynamicsConfig};
use crate::config::{StartConfig, Validate};
use crate::error::{Error, Result};
use crate::filter::{FilterConfig, GridFilter};
use crate::flow::{AnyFlow, FlowConfig, FlowModel, Vec2};
pub use crate::formation::ControlConfig;
use crate::formation::{FormationControl, check_interval, check_range};
use crate::gramian::{ClosedLoopSystem, GramianConfig, empirical_gramian};
use crate::vehicle::{VehicleState, inertial_velocity};
use rand::{Rng, RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

/// The reward returned by [`Env::step`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardKind {
    /// Minus the normalised estimate error after the segment (default).
    #[default]
    EstimateError,
    /// Minus log10 of the unobservability index of the segment, capped.
    Unobservability,
    /// Drop of the posterior entropy over the segment (nats).
    InformationGain,
}

/// Where the true flow of an episode comes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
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

    fn model(&self) -> AnyFlow {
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

    fn draw<R: Rng + ?Sized>(&self, rng: &mut R, out: &mut [f64]) {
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

/// Bounds of the physical formation an action maps to.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActionBounds {
    /// `[ρ_min, ρ_max]`: centre distance (length; default `[0, 80]`, the paper's sweep).
    pub rho: [f64; 2],
    /// `[R_min, R_max]`: circle radius `|ω₀|⁻¹` (length; default `[5, 40]`: tighter circles
    /// need turn rates beyond the vehicles' in the outer flow, wider ones leave the vortex).
    pub radius: [f64; 2],
}

impl Default for ActionBounds {
    fn default() -> Self {
        Self { rho: [0.0, 80.0], radius: [5.0, 40.0] }
    }
}

/// Configuration of one environment. [`EnvConfig::paper`] and [`EnvConfig::random`] are the
/// two named scenarios; every field can be changed from them.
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

    /// A named scenario: `"paper"` or `"random"`.
    pub fn named(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "random" => Ok(Self::random()),
            other => Err(Error::config("scenario", other, "`paper` or `random`")),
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

    /// Length of the observation vector, `13 + 4N`.
    pub fn obs_dim(&self) -> usize {
        13 + 4 * self.n_vehicles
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

/// What [`Env::reset`] and [`Env::step`] report besides the observation. All figures are
/// computed whatever the reward.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepInfo {
    /// Mission time after the step (time).
    pub time: f64,
    /// Decisions taken in this episode.
    pub decision: usize,
    /// True parameters `Ω`.
    pub truth: Vec<f64>,
    /// MAP estimate `Ω̂` after the step.
    pub map: Vec<f64>,
    /// Physical formation applied `(ρ, R)` (length; NaN after reset).
    pub rho: f64,
    /// See `rho`.
    pub radius: f64,
    /// Action components clipped to `[−1, 1]` in this step (0, 1 or 2).
    pub action_clipped: u32,
    /// Normalised estimate error `‖(Ω̂ − Ω) / span‖₂` after the step.
    pub estimate_error: f64,
    /// Unobservability index `ξ` of the segment about the truth (`+∞` when singular; NaN
    /// after reset).
    pub xi_true: f64,
    /// `−min(log10 ξ, cap)`, the `unobservability` reward (NaN after reset).
    pub unobservability_reward: f64,
    /// Posterior entropy after the step (nats).
    pub entropy: f64,
    /// Drop of the posterior entropy over the step (nats; 0 after reset).
    pub entropy_drop: f64,
    /// (vehicle, dt-step) pairs with a saturated turn rate in this step.
    pub saturated: u64,
    /// (vehicle, dt-step) pairs with a clipped estimated flow in this step.
    pub clipped: u64,
}

/// What an agent could know at a decision point: the vehicles, the estimate and posterior,
/// and the settings that shape the closed loop — never the true flow. Planners receive this
/// type, so they cannot read the truth by construction.
///
/// [`Env::agent_view`] fills every field. A view can also be written by hand for an analysis
/// from chosen states and a chosen estimate (the Fig. 3 / Fig. 5 sweeps of the planner),
/// with `filter: None` as there is no posterior.
#[derive(Clone, Copy, Debug)]
pub struct AgentView<'a> {
    /// Mission time (time).
    pub time: f64,
    /// Decision interval `T_opt` (time).
    pub t_opt: f64,
    /// Vehicle states.
    pub states: &'a [VehicleState],
    /// The estimate `Ω̂` the controller flies on (the MAP; the random initial draw before
    /// the first measurement).
    pub estimate: &'a [f64],
    /// The posterior (`Some` from [`Env::agent_view`]; `None` for a view written by hand
    /// without one).
    pub filter: Option<&'a GridFilter>,
    /// The flow model (its parameters are unknown to the agent).
    pub model: AnyFlow,
    /// Integration and actuation settings.
    pub dynamics: DynamicsConfig,
    /// Controller settings.
    pub control: &'a ControlConfig,
    /// Physical bounds of the action.
    pub action: ActionBounds,
    /// Gramian settings of the environment.
    pub gramian: GramianConfig,
}

impl AgentView<'_> {
    /// The action in `[−1, 1]²` that maps to the physical formation `(ρ, R)` (clipped to
    /// the bounds): the inverse of [`Env::action_to_formation`].
    pub fn action_for(&self, rho: f64, radius: f64) -> [f64; 2] {
        formation_to_action(&self.action, rho, radius)
    }
}

/// The action in `[−1, 1]²` for the physical formation `(ρ, R)`, clipped to the bounds.
pub fn formation_to_action(bounds: &ActionBounds, rho: f64, radius: f64) -> [f64; 2] {
    let to_unit = |x: f64, [lo, hi]: [f64; 2]| {
        if hi > lo { (2.0 * (x - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0) } else { 0.0 }
    };
    [to_unit(rho, bounds.rho), to_unit(radius, bounds.radius)]
}

/// The span normalising a parameter's error and observation: `upper − lower`, or 1 (the
/// parameter's own unit) for an axis of one node, whose parameter is known.
fn axis_span(lower: f64, upper: f64) -> f64 {
    if upper > lower { upper - lower } else { 1.0 }
}

fn push_positions(out: &mut Vec<f32>, states: &[VehicleState]) {
    for s in states {
        out.push(s.x as f32);
        out.push(s.y as f32);
    }
}

/// Normal deviate by the Box–Muller transform (two uniforms per draw; the second deviate is
/// discarded so the stream position does not depend on parity).
#[inline]
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// One environment (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct Env {
    config: EnvConfig,
    rng: crate::Rng,
    sim: ClosedLoop<AnyFlow>,
    filter: GridFilter,
    /// Grid box `lo` and `span = hi − lo` of each parameter.
    lo: Vec<f64>,
    span: Vec<f64>,
    /// Working memory, sized once.
    positions: Vec<Vec2>,
    measurements: Vec<f64>,
    map: Vec<f64>,
    prev_action: [f64; 2],
    decision: usize,
    done: bool,
    needs_reset: bool,
    entropy: f64,
    /// Posterior summary of the last reset or step, and its grid-sized working buffer
    /// (reused: no allocation per decision).
    summary: crate::filter::PosteriorSummary,
    summary_scratch: Vec<f64>,
    info: StepInfo,
    /// The stream as it was when the current episode's draws began (or now, before the
    /// first reset), and the actions since: enough to rebuild the env exactly.
    episode_rng: crate::Rng,
    actions: Vec<[f64; 2]>,
    /// Positions of every vehicle after every dt step of the episode, `x, y` interleaved per
    /// vehicle, when recording is on (for rendering).
    trajectory: Option<Vec<f32>>,
}

/// The complete state of an [`Env`] in a serialisable form: its config, the episode stream
/// and the actions of the current episode. [`Env::restore`] replays them, which reproduces
/// the env bit for bit (every step is deterministic given the stream). Used for pickling.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSnapshot {
    /// The env's config.
    pub config: EnvConfig,
    /// ChaCha8 key (hex) of the episode stream.
    pub rng_seed: String,
    /// ChaCha8 stream number.
    pub rng_stream: u64,
    /// ChaCha8 word position `(high 64 bits, low 64 bits)` where the episode's draws began.
    pub rng_word_pos: [u64; 2],
    /// Whether the episode was reset (otherwise the env awaits its first reset).
    pub reset: bool,
    /// Actions stepped since the reset.
    pub actions: Vec<[f64; 2]>,
    /// Whether trajectories are recorded ([`Env::set_record_trajectory`]).
    #[serde(default)]
    pub record_trajectory: bool,
}

impl Env {
    /// Validates `config` and builds the environment (seeded from the OS until the first
    /// [`Env::reset`] with a seed).
    pub fn new(config: EnvConfig) -> Result<Self> {
        config.validate()?;
        let mut rng = crate::Rng::from_rng(&mut rand::rng());
        let model = config.truth.model();
        let m = model.dim();
        let mut truth = vec![0.0; m];
        config.truth.draw(&mut rng, &mut truth);
        let n = config.n_vehicles;
        let states = config.start.sample(n, &mut rng);
        let (b, r) = (config.action.rho, config.action.radius);
        let control = FormationControl::new(&config.control.formation(b[0], r[0]), n)?;
        let sim = ClosedLoop::new(model, truth.clone(), truth.clone(), control, config.dynamics, states)?;
        let filter = GridFilter::new(model, &config.filter)?;
        let lo: Vec<f64> = config.filter.grid.axes.iter().map(|a| a.lower).collect();
        let span: Vec<f64> = config.filter.grid.axes.iter().map(|a| axis_span(a.lower, a.upper)).collect();
        Ok(Self {
            sim,
            filter,
            lo,
            span,
            positions: vec![Vec2::zeros(); n],
            measurements: vec![0.0; 2 * n],
            map: truth,
            prev_action: [0.0; 2],
            decision: 0,
            done: false,
            needs_reset: true,
            entropy: 0.0,
            summary: Default::default(),
            summary_scratch: Vec::new(),
            info: StepInfo::default(),
            episode_rng: rng.clone(),
            actions: Vec::with_capacity(config.decisions().min(1024)),
            trajectory: None,
            rng,
            config,
        })
    }

    /// The env's complete state ([`EnvSnapshot`]).
    pub fn snapshot(&self) -> EnvSnapshot {
        let pos = self.episode_rng.get_word_pos();
        EnvSnapshot {
            config: self.config.clone(),
            rng_seed: self.episode_rng.get_seed().iter().map(|b| format!("{b:02x}")).collect(),
            rng_stream: self.episode_rng.get_stream(),
            rng_word_pos: [(pos >> 64) as u64, pos as u64],
            reset: !self.needs_reset,
            actions: self.actions.clone(),
            record_trajectory: self.trajectory.is_some(),
        }
    }

    /// Rebuilds an env from a [`EnvSnapshot`] by replaying its episode: the result equals the
    /// snapshotted env bit for bit (observations, infos, the stream).
    pub fn restore(snapshot: &EnvSnapshot) -> Result<Self> {
        let mut env = Env::new(snapshot.config.clone())?;
        let hex = &snapshot.rng_seed;
        let mut seed = [0u8; 32];
        if hex.len() != 64 || !hex.is_ascii() {
            return Err(Error::config("rng_seed", hex, "64 hexadecimal digits"));
        }
        for (i, b) in seed.iter_mut().enumerate() {
            *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16)
                .map_err(|_| Error::config("rng_seed", hex, "64 hexadecimal digits"))?;
        }
        let mut rng = crate::Rng::from_seed(seed);
        rng.set_stream(snapshot.rng_stream);
        rng.set_word_pos((u128::from(snapshot.rng_word_pos[0]) << 64) | u128::from(snapshot.rng_word_pos[1]));
        env.rng = rng.clone();
        env.episode_rng = rng;
        env.set_record_trajectory(snapshot.record_trajectory);
        if snapshot.reset {
            let mut obs = vec![0.0; env.obs_dim()];
            env.reset(None, &mut obs)?;
            for (k, a) in snapshot.actions.iter().enumerate() {
                env.step(a, &mut obs).map_err(|e| e.in_field(&format!("actions[{k}]")))?;
            }
        } else if !snapshot.actions.is_empty() {
            return Err(Error::config("actions", snapshot.actions.len(), "none before the first reset"));
        }
        Ok(env)
    }

    /// Turns recording of the vehicles' positions after every dt step on or off (off by
    /// default; the renderer turns it on). Takes effect from the next reset.
    pub fn set_record_trajectory(&mut self, on: bool) {
        self.trajectory = on.then(Vec::new);
    }

    /// The recorded positions of the episode so far: `steps × N × 2` values (`x, y`), the
    /// reset positions first; `None` when recording is off.
    pub fn trajectory(&self) -> Option<&[f32]> {
        self.trajectory.as_deref()
    }

    /// The natural log of the 2-D marginal posterior over axes `(i, j)` (`i < j`), summed
    /// over the other axes in log space (log-sum-exp, so cells whose mass underflows in
    /// linear space keep finite logs): `n_i × n_j` values, row-major; their `exp` sums to 1.
    /// Panels (a)-(b) of Figs. 7-8.
    pub fn log_marginal_2d(&self, i: usize, j: usize) -> Result<Vec<f64>> {
        let shape = self.filter.shape().to_vec();
        if !(i < j && j < shape.len()) {
            return Err(Error::config("axes", format!("({i}, {j})"), format!("i < j < {}", shape.len())));
        }
        let mut logp = vec![0.0; self.filter.len()];
        self.filter.log_posterior_into(&mut logp);
        let cells = shape[i] * shape[j];
        let cell_of = |flat: usize| {
            let (mut rest, mut a, mut b) = (flat, 0, 0);
            for d in (0..shape.len()).rev() {
                let k = rest % shape[d];
                rest /= shape[d];
                if d == i {
                    a = k;
                } else if d == j {
                    b = k;
                }
            }
            a * shape[j] + b
        };
        // Two passes: the maximum of each cell, then the sum of exp(l - max).
        let mut max = vec![f64::NEG_INFINITY; cells];
        for (flat, &l) in logp.iter().enumerate() {
            let c = cell_of(flat);
            max[c] = max[c].max(l);
        }
        let mut sum = vec![0.0; cells];
        for (flat, &l) in logp.iter().enumerate() {
            let c = cell_of(flat);
            sum[c] += (l - max[c]).exp();
        }
        Ok(max.iter().zip(&sum).map(|(m, s)| m + s.ln()).collect())
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }
    /// Length of the observation vector, `13 + 4N`.
    pub fn obs_dim(&self) -> usize {
        self.config.obs_dim()
    }
    /// The closed loop (truth, estimate, vehicles): the simulator's full state.
    pub fn closed_loop(&self) -> &ClosedLoop<AnyFlow> {
        &self.sim
    }
    /// The grid filter.
    pub fn filter(&self) -> &GridFilter {
        &self.filter
    }
    /// The info of the last reset or step.
    pub fn info(&self) -> &StepInfo {
        &self.info
    }
    /// What an agent could know now ([`AgentView`]: no truth).
    pub fn agent_view(&self) -> AgentView<'_> {
        AgentView {
            time: self.sim.time(),
            t_opt: self.config.t_opt,
            states: self.sim.states(),
            estimate: &self.map,
            filter: Some(&self.filter),
            model: *self.sim.model(),
            dynamics: self.config.dynamics,
            control: &self.config.control,
            action: self.config.action,
            gramian: self.config.gramian,
        }
    }

    /// Whether the episode has ended (a step now is an error until [`Env::reset`]).
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Lower and upper bounds of every observation entry (module docs' table).
    pub fn observation_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let d = self.obs_dim();
        let (mut lo, mut hi) = (vec![0.0_f32; d], vec![1.0_f32; d]);
        hi[6..9].fill(0.5);
        let clip = self.config.position_clip as f32;
        for k in 0..self.config.n_vehicles {
            let base = 10 + 4 * k;
            lo[base] = -clip;
            hi[base] = clip;
            lo[base + 1] = -clip;
            hi[base + 1] = clip;
            lo[base + 2] = -1.0;
            lo[base + 3] = -1.0;
        }
        let a = 10 + 4 * self.config.n_vehicles;
        lo[a] = -1.0;
        lo[a + 1] = -1.0;
        (lo, hi)
    }

    /// Starts an episode; with `seed`, re-seeds the episode stream first. Writes the first
    /// observation into `obs` (length [`Env::obs_dim`]).
    pub fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        self.check_obs_len(obs)?;
        if let Some(s) = seed {
            self.rng = crate::Rng::seed_from_u64(s);
        }
        self.episode_rng.clone_from(&self.rng);
        self.actions.clear();
        let m = self.sim.model().dim();
        let mut truth = [0.0; 8];
        self.config.truth.draw(&mut self.rng, &mut truth[..m]);
        self.sim.set_truth(&truth[..m])?;
        let states = self.config.start.sample(self.config.n_vehicles, &mut self.rng);
        self.sim.reset_states(&states, 0.0)?;
        // Initial estimate: a grid node drawn uniformly (Section IV: "selected randomly").
        self.filter.reset();
        let node = self.rng.random_range(0..self.filter.len());
        self.filter.node_into(node, &mut self.map);
        self.sim.set_estimate(&self.map)?;
        self.prev_action = [0.0; 2];
        self.decision = 0;
        self.done = false;
        self.needs_reset = false;
        self.filter.summary_into(&mut self.summary_scratch, &mut self.summary);
        self.entropy = self.summary.entropy;
        self.info = StepInfo {
            time: 0.0,
            decision: 0,
            truth: truth[..m].to_vec(),
            map: self.map.clone(),
            rho: f64::NAN,
            radius: f64::NAN,
            action_clipped: 0,
            estimate_error: self.estimate_error(),
            xi_true: f64::NAN,
            unobservability_reward: f64::NAN,
            entropy: self.entropy,
            entropy_drop: 0.0,
            saturated: 0,
            clipped: 0,
        };
        if let Some(tr) = &mut self.trajectory {
            tr.clear();
            push_positions(tr, self.sim.states());
        }
        self.write_obs(obs);
        Ok(())
    }

    /// Checks an action without changing any state: every component finite.
    pub fn check_action(action: &[f64]) -> Result<()> {
        if action.len() != 2 {
            return Err(Error::config(
                "action",
                format!("{} values", action.len()),
                "exactly 2 values (rho, radius)",
            ));
        }
        if let Some(i) = action.iter().position(|a| !a.is_finite()) {
            return Err(Error::Action { env: None, component: i, value: action[i] });
        }
        Ok(())
    }

    /// The physical formation `(ρ, R)` an action maps to, after clipping to `[−1, 1]`;
    /// also the number of clipped components.
    pub fn action_to_formation(&self, action: &[f64]) -> ((f64, f64), u32) {
        let mut clipped = 0;
        let mut x = [0.0; 2];
        for (i, (&a, [lo, hi])) in
            action.iter().zip([self.config.action.rho, self.config.action.radius]).enumerate()
        {
            let c = a.clamp(-1.0, 1.0);
            clipped += u32::from(c != a);
            x[i] = lo + 0.5 * (c + 1.0) * (hi - lo);
        }
        ((x[0], x[1]), clipped)
    }

    /// One decision: flies the action's formation for `T_opt` (module docs). Writes the
    /// observation into `obs`; returns `(reward, terminated, truncated)`; the info is
    /// [`Env::info`].
    pub fn step(&mut self, action: &[f64], obs: &mut [f32]) -> Result<(f64, bool, bool)> {
        self.check_obs_len(obs)?;
        Self::check_action(action)?;
        if self.done || self.needs_reset {
            return Err(Error::EpisodeFinished { env: None });
        }
        let ((rho, radius), action_clipped) = self.action_to_formation(action);

        // ξ about the truth over the segment about to be flown: from the states at its
        // start, with the applied χ, the controller on the true flow. Computed first, so that
        // an error leaves the env untouched.
        let mut gcfg = self.config.gramian;
        gcfg.horizon = self.config.t_opt;
        let mut system = ClosedLoopSystem::from_loop(&self.sim, &self.info.truth, gcfg.control)?;
        system.set_formation(rho, radius)?;
        system.set_estimate(&self.info.truth)?;
        let xi = empirical_gramian(&system, &gcfg)?.metrics.xi;
        let unobs = -(xi.log10().min(self.config.xi_log10_cap));

        self.sim.control_mut().set_formation(rho, radius);
        let counters0 = self.sim.counters();
        let sigma = self.config.filter.sigma;
        let entropy_before = self.entropy;
        for _ in 0..self.config.steps_per_decision() {
            self.sim.step();
            self.sim.true_flow_into(&mut self.measurements);
            for (k, s) in self.sim.states().iter().enumerate() {
                self.positions[k] = s.position();
                self.measurements[2 * k] += sigma[0] * standard_normal(&mut self.rng);
                self.measurements[2 * k + 1] += sigma[1] * standard_normal(&mut self.rng);
            }
            self.filter.update(&self.positions, &self.measurements)?;
            self.filter.map_into(&mut self.map);
            self.sim.set_estimate(&self.map)?;
            if let Some(tr) = &mut self.trajectory {
                push_positions(tr, self.sim.states());
            }
        }

        self.filter.summary_into(&mut self.summary_scratch, &mut self.summary);
        self.entropy = self.summary.entropy;
        self.decision += 1;
        self.actions.push([action[0], action[1]]);
        self.prev_action = [action[0].clamp(-1.0, 1.0), action[1].clamp(-1.0, 1.0)];
        self.done = self.decision >= self.config.decisions();
        let counters = self.sim.counters();
        let error = self.estimate_error();
        let entropy_drop = entropy_before - self.entropy;
        self.info.time = self.sim.time();
        self.info.decision = self.decision;
        self.info.map.copy_from_slice(&self.map);
        self.info.rho = rho;
        self.info.radius = radius;
        self.info.action_clipped = action_clipped;
        self.info.estimate_error = error;
        self.info.xi_true = xi;
        self.info.unobservability_reward = unobs;
        self.info.entropy = self.entropy;
        self.info.entropy_drop = entropy_drop;
        self.info.saturated = counters.saturated - counters0.saturated;
        self.info.clipped = counters.clipped - counters0.clipped;
        let reward = match self.config.reward {
            RewardKind::EstimateError => 0.0 - error, // no −0.0
            RewardKind::Unobservability => unobs,
            RewardKind::InformationGain => entropy_drop,
        };
        self.write_obs(obs);
        Ok((reward, self.done, false))
    }

    /// `‖(Ω̂ − Ω) / span‖₂`.
    fn estimate_error(&self) -> f64 {
        self.map
            .iter()
            .zip(self.sim.truth())
            .zip(&self.span)
            .map(|((e, t), s)| ((e - t) / s).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    fn check_obs_len(&self, obs: &[f32]) -> Result<()> {
        if obs.len() != self.obs_dim() {
            return Err(Error::config(
                "obs",
                format!("buffer of {}", obs.len()),
                format!("{} (13 + 4 N)", self.obs_dim()),
            ));
        }
        Ok(())
    }

    fn write_obs(&self, obs: &mut [f32]) {
        let s = &self.summary;
        let unit = |x: f64| x.clamp(0.0, 1.0) as f32;
        for d in 0..3.min(self.lo.len()) {
            // The estimate the controller flies on: the MAP, or the random initial draw
            // before the first measurement.
            obs[d] = unit((self.map[d] - self.lo[d]) / self.span[d]);
            obs[3 + d] = unit((s.mean[d] - self.lo[d]) / self.span[d]);
            obs[6 + d] = (s.std_dev[d] / self.span[d]).clamp(0.0, 0.5) as f32;
        }
        obs[9] = unit(s.entropy / self.filter.max_entropy().max(f64::MIN_POSITIVE));
        let (scale, clip) = (self.config.position_scale, self.config.position_clip);
        let model = self.sim.model();
        for (k, st) in self.sim.states().iter().enumerate() {
            let base = 10 + 4 * k;
            let v = inertial_velocity(st.theta, model.velocity(self.sim.truth(), st.position()));
            let speed = v.norm().max(f64::MIN_POSITIVE);
            obs[base] = (st.x / scale).clamp(-clip, clip) as f32;
            obs[base + 1] = (st.y / scale).clamp(-clip, clip) as f32;
            obs[base + 2] = (v.x / speed).clamp(-1.0, 1.0) as f32;
            obs[base + 3] = (v.y / speed).clamp(-1.0, 1.0) as f32;
        }
        let a = 10 + 4 * self.config.n_vehicles;
        obs[a] = self.prev_action[0] as f32;
        obs[a + 1] = self.prev_action[1] as f32;
        obs[a + 2] = unit(self.sim.time() / self.config.t_final);
    }
}
