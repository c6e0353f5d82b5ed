//! The reinforcement-learning environment: one decision is one formation `χ = (ρ, R)` flown
//! for `T_opt` seconds of the paper's Table 1 loop.
//!
//! | file | what it holds | paper |
//! |---|---|---|
//! | [`config`] | [`EnvConfig`], the scenarios, [`ResetOptions`], validation | Section IV |
//! | [`action`] | the action mapping `a ↔ (ρ, R)` (and the sign of `ω₀` with `action.turn = "agent"`) | (26), `ω₀ = ±1/R` |
//! | [`segment`] | the decision segment loop: dynamics, noisy measurements, filter, MAP | (1), (24)-(25) |
//! | [`observation`] | the observation layout [`ObsLayout`] | |
//! | [`info`] | [`StepInfo`] and the rewards | (19), (21) |
//! | [`view`] | [`AgentView`]: what a policy may know | Table 1 |
//! | [`snapshot`] | [`EnvSnapshot`]: exact replay, for pickling | |
//! | `mod.rs` | [`Env`]: reset, step, accessors | |
//!
//! Every `dt` of a decision segment ([`segment::fly_segment`]):
//! 1. the estimated flow from the current estimate `Ω̂` (the MAP of the filter);
//! 2. Theorem 2 control (33) towards the action's formation;
//! 3. the truth dynamics (one RK4 step of the closed loop);
//! 4. noisy measurements `α̃_k = f(r_k; Ω) + η_k`, `η_k ~ N(0, σ²)` per axis, at every vehicle;
//! 5. the grid filter update (25) and the new MAP `Ω̂`.
//!
//! # Action
//! `Box(−1, 1, (d,), float32)`, `d = 2` by default: `(ρ, R)`, mapped affinely to
//! `ρ ∈ [rho_min, rho_max]` (default `[0, 80]`) and `R ∈ [radius_min, radius_max]` (default
//! `[5, 40]`): `x = lo + (a + 1)/2 · (hi − lo)` ([`action`]); every formation turns
//! `control.direction` (default counter-clockwise, `ω₀ = +1/R`). With
//! `action.turn = "agent"` ([`TurnChoice::Agent`]) `d = 3`: the third component's sign is
//! the sign of `ω₀` (`≥ 0`, the tie included: counter-clockwise; `< 0`: clockwise). Each component is rounded to `f32` first
//! (the action space's dtype), so `float32` and `float64` actions of the same value fly the
//! same formation. Components outside `[−1, 1]` are clipped and counted in
//! [`StepInfo::action_clipped`]; a NaN or infinite component is an [`Error::Action`] and
//! leaves the state unchanged.
//!
//! # Observation
//! `13 + 4N` values (`11 + 4N + d` for an action of `d` components; `f32` at the boundary),
//! every one inside [`Env::observation_bounds`] ([`ObsLayout`]):
//!
//! | index | value | range |
//! |---|---|---|
//! | `0..3` | MAP `(r̂_max, v̂_max, μ̂)`, normalised `(x − lo)/(hi − lo)` by the grid box | `[0, 1]` |
//! | `3..6` | posterior mean, normalised likewise | `[0, 1]` |
//! | `6..9` | posterior standard deviation / `(hi − lo)` | `[0, 0.5]` |
//! | `9` | posterior entropy / `ln(grid size)` | `[0, 1]` |
//! | `10 + 4k .. 14 + 4k` | vehicle `k`: `x/L`, `y/L` (clipped to `±pos_clip`), `cos γ`, `sin γ` | `[−pos_clip, pos_clip]`, `[−1, 1]` |
//! | `10 + 4N .. 10 + 4N + d` | previous action (0 after reset), `d` entries | `[−1, 1]` |
//! | `10 + 4N + d` | fraction of the mission elapsed `t / T_final` | `[0, 1]` |
//!
//! `L` is [`EnvConfig::position_scale`] (default 100), `pos_clip` is
//! [`EnvConfig::position_clip`] (default 5), `γ` is the inertial course (11).
//!
//! # Reward ([`RewardKind`]), named after the [`StepInfo`] field it comes from
//! * `estimate_error` (default): `−estimate_error = −‖(Ω̂ − Ω) / span‖₂` after the segment,
//!   `span` the grid box.
//! * `unobservability`: `−min(log10 xi_true, xi_log10_cap)` with `xi_true` the
//!   unobservability index `ξ` of the empirical gramian (21) about the true `Ω` over the
//!   segment just flown (from the states at its start, with the applied `χ`, the controller
//!   on the true flow); `ξ = +∞` (singular gramian, e.g. a formation inside `r_max`) gives
//!   `−xi_log10_cap`.
//! * `information_gain`: `information_gain`, the drop in posterior entropy over the segment
//!   (nats).
//!
//! `xi_true` (6 closed-loop runs of the segment, the costliest part of a step) is computed
//! only for the `unobservability` reward or when [`EnvConfig::compute_xi_true`] is set.
//!
//! # Errors and state
//! [`Env::step`] is transactional for everything that can be checked first: the observation
//! buffer, the action, the episode's state and the gramian (when computed) are checked
//! before any state changes, and an error there leaves the env untouched. A failure that can
//! only happen part-way through the segment (a non-finite vehicle state or measurement) is
//! an [`Error::Numerical`] with `needs_reset` set: the env stays where the segment stopped
//! and refuses to step ([`Error::EpisodeFinished`]) until [`Env::reset`].
//!
//! # Episode end
//! `terminated` once `t ≥ T_final` (default 400 s: 8 decisions); `truncated` is never set
//! here (only by wrappers). Stepping a finished episode is [`Error::EpisodeFinished`].
//!
//! # Seeding
//! [`Env::reset`] with a seed re-seeds the episode stream (ChaCha8): the same seed gives a
//! bit-identical episode. Without a seed the stream continues. The draws happen in a fixed
//! order: truth (random scenario), start states, initial estimate, then the measurement
//! noise of every step ([`ResetOptions`] replace draws without moving the stream).

pub mod action;
pub mod config;
pub mod info;
pub mod observation;
pub mod segment;
pub mod snapshot;
pub mod view;

pub use action::{Action, action_turn, check_action, formation_to_action, map_action};
pub use config::{
    ActionBounds, ControlConfig, EnvConfig, MAX_DECISIONS, MAX_STEPS_PER_DECISION, ResetOptions, RewardKind,
    TruthConfig, TurnChoice,
};
pub use info::{StepInfo, unobservability_reward};
pub use observation::{ObsLayout, ObsSource};
pub use segment::{SegmentBuffers, fly_segment, standard_normal};
pub use snapshot::EnvSnapshot;
pub use view::AgentView;

use crate::closed_loop::ClosedLoop;
use crate::error::{Error, Result};
use crate::filter::{GridFilter, PosteriorSummary};
use crate::flow::{AnyFlow, FlowModel};
use crate::formation::FormationControl;
use crate::gramian::{ClosedLoopSystem, empirical_gramian};
use crate::vehicle::{VehicleState, inertial_velocity};
use rand::{RngExt, SeedableRng};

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

/// One environment (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct Env {
    config: EnvConfig,
    layout: ObsLayout,
    rng: crate::Rng,
    sim: ClosedLoop<AnyFlow>,
    filter: GridFilter,
    /// Grid box `lo` and `span = hi − lo` of each parameter.
    lo: Vec<f64>,
    span: Vec<f64>,
    /// Working memory of the segment loop, sized once (its `map` is the current estimate).
    buf: SegmentBuffers,
    /// Inertial course of each vehicle, for the observation.
    courses: Vec<[f64; 2]>,
    prev_action: Action,
    decision: usize,
    done: bool,
    /// Never reset yet.
    needs_reset: bool,
    /// A segment failed part-way (Error::Numerical with needs_reset): reset to go on.
    failed: bool,
    /// Posterior summary of the last reset or step (computed once per step, reused by the
    /// observation, `summary()` and the bindings) and the grid-sized working buffer the
    /// generic filter path needs for it (empty on the amplitude path).
    summary: PosteriorSummary,
    summary_scratch: Vec<f64>,
    info: StepInfo,
    /// The stream as it was when the current episode's draws began (or now, before the
    /// first reset), the options of its reset and the actions since: enough to rebuild the
    /// env exactly.
    episode_rng: crate::Rng,
    options: ResetOptions,
    actions: Vec<Action>,
    /// Positions of every vehicle after every dt step of the episode, `x, y` interleaved per
    /// vehicle, when recording is on (for rendering).
    trajectory: Option<Vec<f32>>,
}

impl Env {
    /// Validates `config` and builds the environment (seeded from the OS until the first
    /// [`Env::reset`] with a seed).
    pub fn new(config: EnvConfig) -> Result<Self> {
        use crate::config::Validate;
        config.validate()?;
        Self::new_validated(config)
    }

    /// [`Env::new`] for a config already validated (a [`Batch`](crate::batch::Batch)
    /// validates each distinct config once).
    pub(crate) fn new_validated(config: EnvConfig) -> Result<Self> {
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
            layout: config.layout(),
            sim,
            filter,
            lo,
            span,
            buf: SegmentBuffers::new(n, truth),
            courses: vec![[0.0; 2]; n],
            prev_action: action::quantise_action(&[0.0; action::MAX_ACTION_DIM][..config.action.dim()]).0,
            decision: 0,
            done: false,
            needs_reset: true,
            failed: false,
            summary: Default::default(),
            summary_scratch: Vec::new(),
            info: StepInfo::default(),
            episode_rng: rng.clone(),
            options: ResetOptions::default(),
            actions: Vec::with_capacity(config.decisions().min(1024)),
            trajectory: None,
            rng,
            config,
        })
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
    /// over the other axes in log space: `n_i × n_j` values, row-major; their `exp` sums to
    /// 1 ([`GridFilter::log_marginal_2d`]). Panels (a)-(b) of Figs. 7-8.
    pub fn log_marginal_2d(&self, i: usize, j: usize) -> Result<Vec<f64>> {
        self.filter.log_marginal_2d(i, j)
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }
    /// Length of the observation vector, `13 + 4N` (`11 + 4N + d` for an action of `d`
    /// components).
    pub fn obs_dim(&self) -> usize {
        self.config.obs_dim()
    }
    /// Number of action components, 2 or 3 ([`ActionBounds::dim`]).
    pub fn action_dim(&self) -> usize {
        self.config.action.dim()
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
            decision: self.decision,
            episode_key: self.episode_key(),
            states: self.sim.states(),
            estimate: &self.buf.map,
            filter: Some(&self.filter),
            model: *self.sim.model(),
            dynamics: self.config.dynamics,
            control: &self.config.control,
            action: self.config.action,
            gramian: self.config.gramian,
        }
    }

    /// The key of the current episode ([`AgentView::episode_key`]): SplitMix64 folded over
    /// the seed, stream and word position of the stream as it was when the episode's draws
    /// began. A pure function of the env's state, so a replayed, batched or served episode
    /// has the same key.
    pub fn episode_key(&self) -> u64 {
        let r = &self.episode_rng;
        let mut words: Vec<u64> = r
            .get_seed()
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect();
        let pos = r.get_word_pos();
        words.extend([r.get_stream(), pos as u64, (pos >> 64) as u64]);
        words.iter().fold(0x9E37_79B9_7F4A_7C15, |h, &w| crate::splitmix64(h ^ w))
    }

    /// Whether the episode has ended (a step now is an error until [`Env::reset`]).
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Whether a step now would be refused until [`Env::reset`]: the episode ended, was never
    /// started, or its last segment failed part-way.
    pub fn needs_reset(&self) -> bool {
        self.done || self.needs_reset || self.failed
    }

    /// The posterior summary (MAP, mean, standard deviation, marginals, entropy) of the last
    /// reset or step, computed once per step.
    pub fn summary(&self) -> &PosteriorSummary {
        &self.summary
    }

    /// The observation layout.
    pub fn layout(&self) -> ObsLayout {
        self.layout
    }

    /// Lower and upper bounds of every observation entry (module docs' table).
    pub fn observation_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        self.layout.bounds(self.config.position_clip)
    }

    /// Starts an episode; with `seed`, re-seeds the episode stream first. Writes the first
    /// observation into `obs` (length [`Env::obs_dim`]).
    pub fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        self.reset_with(seed, &ResetOptions::default(), obs)
    }

    /// [`Env::reset`] with per-episode [`ResetOptions`] (a chosen truth, a chosen start).
    /// The options are checked before any state changes.
    pub fn reset_with(&mut self, seed: Option<u64>, options: &ResetOptions, obs: &mut [f32]) -> Result<()> {
        self.check_obs_len(obs)?;
        options.validate(&self.config)?;
        if let Some(s) = seed {
            self.rng = crate::Rng::seed_from_u64(s);
        }
        self.episode_rng.clone_from(&self.rng);
        self.options.clone_from(options);
        self.actions.clear();
        let m = self.sim.model().dim();
        let mut truth = [0.0; 8];
        self.config.truth.draw(&mut self.rng, &mut truth[..m]);
        if let Some(t) = &options.truth {
            truth[..m].copy_from_slice(t);
        }
        self.sim.set_truth(&truth[..m])?;
        let mut states = self.config.start.sample(self.config.n_vehicles, &mut self.rng);
        if let Some(start) = &options.start {
            let mut own = self.rng.clone();
            own.set_stream(1);
            states = start.sample(self.config.n_vehicles, &mut own);
        }
        self.sim.reset_states(&states, 0.0)?;
        // Initial estimate: a grid node drawn uniformly (Section IV: "selected randomly").
        self.filter.reset();
        let node = self.rng.random_range(0..self.filter.len());
        self.filter.node_into(node, &mut self.buf.map);
        self.sim.set_estimate(&self.buf.map)?;
        self.prev_action = action::quantise_action(&[0.0; action::MAX_ACTION_DIM][..self.action_dim()]).0;
        // Every episode starts turning `control.direction` (an agent's turn of the last
        // episode is forgotten, so a replayed episode matches bit for bit).
        self.sim.control_mut().set_direction(self.config.control.direction);
        self.decision = 0;
        self.done = false;
        self.needs_reset = false;
        self.failed = false;
        self.filter.summary_into(&mut self.summary_scratch, &mut self.summary);
        self.info = StepInfo {
            time: 0.0,
            decision: 0,
            truth: truth[..m].to_vec(),
            map: self.buf.map.clone(),
            rho: f64::NAN,
            radius: f64::NAN,
            action_clipped: 0,
            estimate_error: self.estimate_error(),
            entropy: self.summary.entropy,
            information_gain: 0.0,
            xi_true: None,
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

    /// Checks an action without changing any state: [`Env::action_dim`] components, every
    /// one finite ([`action::check_action`]).
    pub fn check_action(&self, action: &[f64]) -> Result<()> {
        check_action(&self.config.action, action)
    }

    /// Checks everything a step with `action` checks before it changes any state, except the
    /// gramian: the action and the episode's state.
    pub fn check_step(&self, action: &[f64]) -> Result<()> {
        self.check_action(action)?;
        if self.needs_reset() {
            return Err(Error::EpisodeFinished { env: None });
        }
        Ok(())
    }

    /// The physical formation `(ρ, R)` an action maps to ([`action::map_action`]: rounded
    /// to `f32`, clipped to `[−1, 1]`); also the number of clipped components.
    pub fn action_to_formation(&self, action: &[f64]) -> ((f64, f64), u32) {
        map_action(&self.config.action, action)
    }

    /// The turning direction an action flies: the action's with `action.turn = "agent"`
    /// ([`action::action_turn`]), otherwise the controller's (`control.direction`).
    pub fn action_direction(&self, action: &[f64]) -> crate::formation::TurnDirection {
        action_turn(&self.config.action, action).unwrap_or(self.config.control.direction)
    }

    /// Test hook (feature `fault-injection`): make the first measurement of step `step` of
    /// the next segment NaN, to drive the mid-segment failure path.
    #[cfg(feature = "fault-injection")]
    pub fn inject_fault(&mut self, step: usize) {
        self.buf.fault_at = Some(step);
    }

    /// One decision: flies the action's formation for `T_opt` (module docs). Writes the
    /// observation into `obs`; returns `(reward, terminated, truncated)`; the info is
    /// [`Env::info`]. Transactional except for mid-segment numerical failures (module docs).
    pub fn step(&mut self, action: &[f64], obs: &mut [f32]) -> Result<(f64, bool, bool)> {
        self.check_obs_len(obs)?;
        self.check_step(action)?;
        let ((rho, radius), action_clipped) = self.action_to_formation(action);
        let direction = self.action_direction(action);

        // ξ about the truth over the segment about to be flown: from the states at its
        // start, with the applied χ, the controller on the true flow. Computed first, so that
        // an error leaves the env untouched; only when needed.
        let xi =
            if self.config.xi_true_needed() { Some(self.xi_true(rho, radius, direction)?) } else { None };

        self.sim.control_mut().set_formation(rho, radius);
        if self.config.action.turn == TurnChoice::Agent {
            self.sim.control_mut().set_direction(direction);
        }
        let counters0 = self.sim.counters();
        let entropy_before = self.summary.entropy;
        let trajectory = &mut self.trajectory;
        let flown = fly_segment(
            &mut self.sim,
            &mut self.filter,
            self.config.filter.sigma,
            self.config.steps_per_decision(),
            &mut self.rng,
            &mut self.buf,
            |s| {
                if let Some(tr) = trajectory.as_mut() {
                    push_positions(tr, s.sim.states());
                }
            },
        );
        if let Err(e) = flown {
            self.failed = true;
            return Err(e);
        }

        self.filter.summary_into(&mut self.summary_scratch, &mut self.summary);
        self.decision += 1;
        let (applied, _) = action::quantise_action(action);
        self.actions.push(Action::from_slice(action)?);
        self.prev_action = applied;
        self.done = self.decision >= self.config.decisions();
        let counters = self.sim.counters();
        self.info.time = self.sim.time();
        self.info.decision = self.decision;
        self.info.map.copy_from_slice(&self.buf.map);
        self.info.rho = rho;
        self.info.radius = radius;
        self.info.action_clipped = action_clipped;
        self.info.estimate_error = self.estimate_error();
        self.info.entropy = self.summary.entropy;
        self.info.information_gain = entropy_before - self.summary.entropy;
        self.info.xi_true = xi;
        self.info.saturated = counters.saturated - counters0.saturated;
        self.info.clipped = counters.clipped - counters0.clipped;
        let reward = match (self.config.reward, xi) {
            (RewardKind::Unobservability, Some(xi)) => unobservability_reward(xi, self.config.xi_log10_cap),
            (RewardKind::InformationGain, _) => self.info.information_gain,
            _ => 0.0 - self.info.estimate_error, // no −0.0
        };
        self.write_obs(obs);
        Ok((reward, self.done, false))
    }

    /// `ξ` of the gramian (21) about the truth over the segment about to be flown with
    /// `(rho, radius)`. A non-finite gramian is an [`Error::Numerical`] (state unchanged).
    fn xi_true(&self, rho: f64, radius: f64, direction: crate::formation::TurnDirection) -> Result<f64> {
        let mut gcfg = self.config.gramian;
        gcfg.horizon = self.config.t_opt;
        let mut system = ClosedLoopSystem::from_loop(&self.sim, &self.info.truth, gcfg.control)?;
        system.set_formation(rho, radius)?;
        if self.config.action.turn == TurnChoice::Agent {
            system.set_direction(direction);
        }
        system.set_estimate(&self.info.truth)?;
        let g = empirical_gramian(&system, &gcfg)?;
        if g.metrics.xi.is_nan() {
            return Err(Error::numerical(
                format!("gramian about the truth for (rho, radius) = ({rho}, {radius})"),
                "a NaN unobservability index (a non-finite gramian)",
                false,
            ));
        }
        Ok(g.metrics.xi)
    }

    /// `‖(Ω̂ − Ω) / span‖₂`.
    fn estimate_error(&self) -> f64 {
        self.buf
            .map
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
                format!("{} (11 + 4 N + action dim)", self.obs_dim()),
            ));
        }
        Ok(())
    }

    fn write_obs(&mut self, obs: &mut [f32]) {
        let model = self.sim.model();
        for (c, st) in self.courses.iter_mut().zip(self.sim.states()) {
            let v = inertial_velocity(st.theta, model.velocity(self.sim.truth(), st.position()));
            let speed = v.norm().max(f64::MIN_POSITIVE);
            *c = [v.x / speed, v.y / speed];
        }
        let src = ObsSource {
            map: &self.buf.map,
            summary: &self.summary,
            lo: &self.lo,
            span: &self.span,
            max_entropy: self.filter.max_entropy(),
            states: self.sim.states(),
            courses: &self.courses,
            position_scale: self.config.position_scale,
            position_clip: self.config.position_clip,
            prev_action: &self.prev_action,
            time_fraction: self.sim.time() / self.config.t_final,
        };
        self.layout.write(&src, obs);
    }
}
