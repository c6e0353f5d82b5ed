//! The closed-loop system of eq. (1): `N` vehicles in the true flow `f(·; Ω)`, steered by
//! the formation controller through the *estimated* flow `f(·; Ω̂)`.
//!
//! One evaluation of the closed-loop vector field, for every vehicle `k`:
//! 1. estimated flow `f̂_k`, Jacobian `Ĵ_k` at `r_k` from `Ω̂` (clipped below unit speed);
//! 2. estimated inertial velocity `ṙ̂_k = (cos θ_k, sin θ_k) + f̂_k` (eqs. 12-13);
//! 3. circle centres (26) and course-rate commands `v_k` (eq. 28 or 33) from `r`, `ṙ̂`;
//! 4. turn rate `u_k` from the derived eq. (16) with `f̂_k`, `Ĵ_k`, clamped to the limit;
//! 5. truth derivative `(cos θ_k + f_x, sin θ_k + f_y, u_k)` with the true `f(r_k; Ω)`.
//!
//! The vector field is integrated with RK4 (default) or Euler at step `dt`; the control is
//! re-evaluated at every stage (continuous feedback, `Ω̂` held over the step). No step
//! allocates.

pub(crate) mod lanes;

use crate::error::{Error, Result};
use crate::flow::{FlowModel, LaneFlow, RankineLanes, RankineVortex, Sample, Vec2};
use crate::formation::{FormationControl, check_range};
use crate::lanes::{Real, sin_cos};
use crate::vehicle::{
    CourseRate, VehicleState, clip_estimated_flow, clip_lanes, course_rate_lanes, inertial_velocity,
};
use serde::{Deserialize, Serialize};

/// Numerical integration scheme.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Integrator {
    /// Classical 4th-order Runge-Kutta (default: error O(dt⁴), keeps the Lyapunov
    /// functions monotone to ~1e-9 at dt = 0.1).
    #[default]
    Rk4,
    /// Forward Euler, the scheme the paper names for its filter loop (eq. 25).
    Euler,
}

/// Integration and actuation settings of the vehicles.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DynamicsConfig {
    /// Integration step `dt` (time; default 0.1 s, DESIGN.md). Also the measurement
    /// interval of the filter. Must be finite and > 0.
    pub dt: f64,
    /// Integration scheme (default `rk4`).
    pub integrator: Integrator,
    /// Turn-rate limit `|u| ≤ u_max` (rad / time; default 5). Commands beyond it are
    /// saturated and counted. The default does not bind in the paper's Fig. 2 runs
    /// (largest |u| seen there: see the README) but stops an estimate far from the truth
    /// from spinning the vehicles arbitrarily fast. Must be finite and > 0.
    pub turn_rate_limit: f64,
    /// Largest estimated flow speed the controller uses (length / time; default 0.95).
    /// Faster estimates (possible anywhere in the prior box, which reaches v_max = 1) are
    /// scaled down to it and counted: eq. (16) is singular at unit flow speed. Must be in
    /// (0, 1).
    pub max_estimated_flow: f64,
}

impl Default for DynamicsConfig {
    fn default() -> Self {
        Self { dt: 0.1, integrator: Integrator::Rk4, turn_rate_limit: 5.0, max_estimated_flow: 0.95 }
    }
}

impl DynamicsConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        check_range("dt", self.dt, 0.0, true, "(0, +inf)")?;
        check_range("turn_rate_limit", self.turn_rate_limit, 0.0, true, "(0, +inf)")?;
        let m = self.max_estimated_flow;
        if !(m.is_finite() && m > 0.0 && m < 1.0) {
            return Err(Error::config("max_estimated_flow", m, "(0, 1)"));
        }
        Ok(())
    }
}

/// Cumulative event counters of a closed loop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LoopCounters {
    /// Integration steps taken.
    pub steps: u64,
    /// (vehicle, step) pairs in which the turn rate was saturated at some stage.
    pub saturated: u64,
    /// (vehicle, step) pairs in which the estimated flow was clipped at some stage.
    pub clipped: u64,
}

/// Per-vehicle working memory of one vector-field evaluation, one lane or several: what
/// steps 1-2 give the controller (step 3) and steps 4-5. Shared by the vehicle-by-vehicle
/// field and the SIMD lanes ([`lanes`]), so both run the same sequence.
#[derive(Clone, Debug)]
pub(crate) struct FieldScratch<T> {
    pos: Vec<[T; 2]>,
    /// `(cos θ, sin θ)` of every vehicle: computed once per evaluation, used by the estimated
    /// and the true velocity alike.
    heading: Vec<[T; 2]>,
    /// The true flow at every vehicle.
    truth: Vec<[T; 2]>,
    vel: Vec<[T; 2]>,
    centres: Vec<[T; 2]>,
    commands: Vec<T>,
    gains: Vec<T>,
    drifts: Vec<T>,
    speed: Vec<T>,
    inv_speed: Vec<T>,
}

impl<T: Real> FieldScratch<T> {
    pub(crate) fn new(n: usize) -> Self {
        let (z, z2) = (T::splat(0.0), [T::splat(0.0); 2]);
        Self {
            pos: vec![z2; n],
            heading: vec![z2; n],
            truth: vec![z2; n],
            vel: vec![z2; n],
            centres: vec![z2; n],
            commands: vec![z; n],
            gains: vec![z; n],
            drifts: vec![z; n],
            speed: vec![z; n],
            inv_speed: vec![z; n],
        }
    }

    /// Keeps vehicle `k`'s position, true flow and steps 1-2 ([`vehicle_terms`]).
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(crate) fn record(&mut self, k: usize, pos: [T; 2], truth: [T; 2], t: &VehicleTerms<T>) {
        self.pos[k] = pos;
        self.truth[k] = truth;
        self.heading[k] = t.heading;
        self.vel[k] = t.vel;
        self.gains[k] = t.course.gain;
        self.drifts[k] = t.course.drift;
        self.speed[k] = t.course.speed;
        self.inv_speed[k] = t.course.inv_speed;
    }

    /// Step 3: every vehicle's course-rate command, formation `(ρ, ω₀)` per lane.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(crate) fn command(&mut self, control: &FormationControl, rho: T, omega0: T) {
        let Self { pos, vel, speed, inv_speed, centres, commands, .. } = self;
        control.commands_lanes(rho, omega0, pos, vel, speed, inv_speed, centres, commands);
    }

    /// Steps 4-5 of vehicle `k`: `(ẋ, ẏ, θ̇)` and whether the turn rate saturated.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(crate) fn derivative(&self, k: usize, limit: f64) -> ([T; 3], T::Mask) {
        let (u, saturated) = turn_rate(self.commands[k], self.gains[k], self.drifts[k], limit);
        let [dx, dy] = derivative_xy(self.heading[k], self.truth[k]);
        ([dx, dy, u], saturated)
    }
}

/// The vehicle-by-vehicle field's memory: [`FieldScratch`] and the step's flags.
#[derive(Clone, Debug)]
struct Scratch {
    field: FieldScratch<f64>,
    saturated: Vec<bool>,
    clipped: Vec<bool>,
}

impl Scratch {
    fn new(n: usize) -> Self {
        Self { field: FieldScratch::new(n), saturated: vec![false; n], clipped: vec![false; n] }
    }
}

/// The closed loop (1) of `N` vehicles: truth `Ω`, estimate `Ω̂`, formation controller.
#[derive(Clone, Debug)]
pub struct ClosedLoop<F: FlowModel> {
    model: F,
    truth: Vec<f64>,
    estimate: Vec<f64>,
    control: FormationControl,
    dynamics: DynamicsConfig,
    states: Vec<VehicleState>,
    /// Time of the last reset and steps since then: `time = t0 + steps · dt`, exact on the
    /// dt grid (no accumulated rounding).
    t0: f64,
    steps_since_reset: u64,
    counters: LoopCounters,
    stages: [Vec<VehicleState>; 4],
    probe: Vec<VehicleState>,
    scratch: Scratch,
    /// The true flow at `states`, when [`ClosedLoop::measure_true_flow`] computed it since
    /// the states or the truth last changed: the next step's first RK4 stage uses it
    /// instead of evaluating the flow again (the same call on the same inputs, so
    /// bit-identical).
    truth_at_states: Vec<Vec2>,
    truth_cached: bool,
    /// The truth and the estimate prepared for the Rankine formulas when the model is a
    /// lane flow ([`FlowModel::lane_flow`]): the field then calls them directly, as the
    /// SIMD lanes do ([`lanes`]).
    prepared: Option<Prepared>,
}

/// [`ClosedLoop::prepared`]: truth, estimate, and whether they share `r_max` and `μ`.
#[derive(Clone, Copy, Debug)]
struct Prepared {
    truth: RankineLanes<f64>,
    estimate: RankineLanes<f64>,
    shared: bool,
}

impl Prepared {
    fn of<F: FlowModel>(model: &F, truth: &[f64], estimate: &[f64]) -> Option<Self> {
        (model.lane_flow() == Some(LaneFlow::Rankine)).then(|| Prepared {
            truth: RankineLanes::of(truth),
            estimate: RankineLanes::of(estimate),
            shared: RankineVortex::shares_profile(truth, estimate),
        })
    }
}

impl<F: FlowModel> ClosedLoop<F> {
    /// A closed loop from validated parts. `truth` must be a moderate flow of `model`;
    /// `estimate` any point of the model's domain; `states` one per vehicle, finite.
    pub fn new(
        model: F,
        truth: Vec<f64>,
        estimate: Vec<f64>,
        control: FormationControl,
        dynamics: DynamicsConfig,
        states: Vec<VehicleState>,
    ) -> Result<Self> {
        model.validate(&truth).map_err(|e| e.in_field("flow"))?;
        model.check_moderate(&truth).map_err(|e| e.in_field("flow"))?;
        model.validate(&estimate).map_err(|e| e.in_field("estimate"))?;
        dynamics.validate().map_err(|e| e.in_field("dynamics"))?;
        let n = states.len();
        if n == 0 {
            return Err(Error::config("n_vehicles", 0, "at least 1"));
        }
        if control.informed.len() != n {
            return Err(Error::config(
                "formation.control.informed",
                format!("{} flags", control.informed.len()),
                format!("one flag per vehicle ({n})"),
            ));
        }
        if let Some(k) = states.iter().position(|s| !s.is_finite()) {
            return Err(Error::config(
                format!("start.states[{k}]"),
                format!("{:?}", states[k]),
                "finite x, y, theta",
            ));
        }
        let blank = vec![VehicleState::default(); n];
        let prepared = Prepared::of(&model, &truth, &estimate);
        Ok(Self {
            model,
            truth,
            estimate,
            control,
            dynamics,
            t0: 0.0,
            steps_since_reset: 0,
            counters: LoopCounters::default(),
            stages: [blank.clone(), blank.clone(), blank.clone(), blank.clone()],
            probe: blank,
            scratch: Scratch::new(n),
            truth_at_states: vec![Vec2::zeros(); n],
            truth_cached: false,
            prepared,
            states,
        })
    }

    /// The flow model.
    pub fn model(&self) -> &F {
        &self.model
    }
    /// True parameters `Ω`.
    pub fn truth(&self) -> &[f64] {
        &self.truth
    }
    /// Parameters `Ω̂` the controller uses.
    pub fn estimate(&self) -> &[f64] {
        &self.estimate
    }
    /// The formation controller.
    pub fn control(&self) -> &FormationControl {
        &self.control
    }
    /// Mutable access to the formation controller (to change `χ` between steps).
    pub fn control_mut(&mut self) -> &mut FormationControl {
        &mut self.control
    }
    /// Integration and actuation settings.
    pub fn dynamics(&self) -> &DynamicsConfig {
        &self.dynamics
    }
    /// Vehicle states.
    pub fn states(&self) -> &[VehicleState] {
        &self.states
    }
    /// Number of vehicles `N`.
    pub fn n_vehicles(&self) -> usize {
        self.states.len()
    }
    /// Simulated time (time units), `t0 + steps · dt`.
    pub fn time(&self) -> f64 {
        self.t0 + self.steps_since_reset as f64 * self.dynamics.dt
    }
    /// Event counters since construction.
    pub fn counters(&self) -> LoopCounters {
        self.counters
    }

    /// Replaces the estimate `Ω̂` used by the controller from the next step on.
    pub fn set_estimate(&mut self, estimate: &[f64]) -> Result<()> {
        self.model.validate(estimate).map_err(|e| e.in_field("estimate"))?;
        self.estimate.copy_from_slice(estimate);
        if let Some(p) = &mut self.prepared {
            p.estimate = RankineLanes::of(estimate);
            p.shared = self.truth[0] == estimate[0] && self.truth[2] == estimate[2];
        }
        Ok(())
    }

    /// Replaces the true parameters `Ω` from the next step on. Checks the model's domain
    /// only, not the moderate-flow bound: perturbation analyses (the empirical gramian)
    /// may step slightly past it, and the truth dynamics stay well defined there.
    pub fn set_truth(&mut self, truth: &[f64]) -> Result<()> {
        self.model.validate(truth).map_err(|e| e.in_field("flow"))?;
        self.truth.copy_from_slice(truth);
        self.prepared = Prepared::of(&self.model, &self.truth, &self.estimate);
        self.truth_cached = false;
        Ok(())
    }

    /// Replaces the vehicle states (same `N`) and sets the time.
    pub fn reset_states(&mut self, states: &[VehicleState], time: f64) -> Result<()> {
        if states.len() != self.states.len() {
            return Err(Error::config(
                "states",
                format!("{} states", states.len()),
                format!("{} (one per vehicle)", self.states.len()),
            ));
        }
        self.states.copy_from_slice(states);
        self.truth_cached = false;
        self.t0 = time;
        self.steps_since_reset = 0;
        Ok(())
    }

    /// Advances the closed loop by one step `dt`.
    ///
    /// A lane flow's loop of at most `VEHICLE_LANES` (8) vehicles steps them in SIMD
    /// lanes, bit for bit the vehicle-by-vehicle step (tests).
    pub fn step(&mut self) {
        if self.prepared.is_some() && self.states.len() <= lanes::VEHICLE_LANES {
            lanes::step_vehicles(self);
        } else {
            self.step_one_by_one();
        }
    }

    /// [`ClosedLoop::step`] vehicle by vehicle.
    fn step_one_by_one(&mut self) {
        let h = self.dynamics.dt;
        let n = self.states.len();
        self.scratch.saturated.iter_mut().for_each(|b| *b = false);
        self.scratch.clipped.iter_mut().for_each(|b| *b = false);
        match self.dynamics.integrator {
            Integrator::Euler => {
                self.eval_into(0, false);
                let k1 = &self.stages[0];
                for (s, d) in self.states.iter_mut().zip(k1) {
                    *s = s.add_scaled(d, h);
                }
            }
            Integrator::Rk4 => {
                self.eval_into(0, false);
                for (stage, frac) in [(1, 0.5), (2, 0.5), (3, 1.0)] {
                    for k in 0..n {
                        self.probe[k] = self.states[k].add_scaled(&self.stages[stage - 1][k], frac * h);
                    }
                    self.eval_into(stage, true);
                }
                let [k1, k2, k3, k4] = &self.stages;
                for k in 0..n {
                    let s = &mut self.states[k];
                    s.x = rk4_combine(s.x, h, k1[k].x, k2[k].x, k3[k].x, k4[k].x);
                    s.y = rk4_combine(s.y, h, k1[k].y, k2[k].y, k3[k].y, k4[k].y);
                    s.theta = rk4_combine(s.theta, h, k1[k].theta, k2[k].theta, k3[k].theta, k4[k].theta);
                }
            }
        }
        for s in &mut self.states {
            s.theta = wrap_angle(s.theta);
        }
        self.truth_cached = false;
        self.steps_since_reset += 1;
        self.counters.steps += 1;
        self.counters.saturated += self.scratch.saturated.iter().filter(|&&b| b).count() as u64;
        self.counters.clipped += self.scratch.clipped.iter().filter(|&&b| b).count() as u64;
    }

    /// Evaluates the vector field at `self.states` (or `self.probe` when `at_probe`) into
    /// `self.stages[stage]`.
    fn eval_into(&mut self, stage: usize, at_probe: bool) {
        let Self {
            model, truth, estimate, control, dynamics, states, stages, probe, scratch, prepared, ..
        } = self;
        let at = if at_probe { &*probe } else { &*states };
        let cached = (!at_probe && self.truth_cached).then_some(&self.truth_at_states[..]);
        let flow = FieldFlow { model, truth, estimate, prepared: prepared.as_ref() };
        closed_loop_field(&flow, control, dynamics, at, cached, scratch, &mut stages[stage]);
    }

    /// Circle centres (26) of all vehicles at the current state, computed like the
    /// controller does (from the estimated flow), written into `out`.
    pub fn centres_into(&self, out: &mut [Vec2]) {
        for (c, s) in out.iter_mut().zip(&self.states) {
            let mut sample = self.model.sample(&self.estimate, s.position());
            clip_estimated_flow(&mut sample, self.dynamics.max_estimated_flow);
            let vel = inertial_velocity(s.theta, sample.velocity);
            *c = crate::formation::circle_centre(s.position(), vel, self.control.omega0);
        }
    }

    /// Circle centres (26) at the current state (allocates; for reporting).
    pub fn centres(&self) -> Vec<Vec2> {
        let mut out = vec![Vec2::zeros(); self.states.len()];
        self.centres_into(&mut out);
        out
    }

    /// The controller's Lyapunov function, eq. (29) or (32), at the current state.
    pub fn lyapunov(&self) -> f64 {
        self.control.lyapunov(&self.centres())
    }

    /// The true flow at every vehicle, `α = (f_1, …, f_N)` of eq. (22), written into `out`
    /// (2N numbers: `f_x,1, f_y,1, f_x,2, …`).
    pub fn true_flow_into(&self, out: &mut [f64]) {
        flow_at(&self.model, &self.truth, &self.states, out);
    }

    /// [`ClosedLoop::true_flow_into`], also kept for the next [`ClosedLoop::step`], whose
    /// first RK4 (or Euler) stage evaluates the true flow at the same states: the
    /// measurement of the segment and the output of the gramian's runs then cost no flow
    /// evaluation of their own. Bit-identical to `true_flow_into` followed by `step`.
    pub fn measure_true_flow(&mut self, out: &mut [f64]) {
        if self.prepared.is_some() && self.states.len() <= lanes::VEHICLE_LANES {
            lanes::measure_vehicles(self, out);
            self.truth_cached = true;
            return;
        }
        for (k, s) in self.states.iter().enumerate() {
            let f = match &self.prepared {
                Some(p) => {
                    let scale = RankineVortex::scale(&p.truth, s.x, s.y);
                    Vec2::new(-scale * s.y, scale * s.x)
                }
                None => self.model.velocity(&self.truth, s.position()),
            };
            self.truth_at_states[k] = f;
            out[2 * k] = f.x;
            out[2 * k + 1] = f.y;
        }
        self.truth_cached = true;
    }
}

/// Writes the flow `f(r_k; Ω)` at every vehicle into `out` (2N numbers), eq. (22).
pub fn flow_at<F: FlowModel + ?Sized>(model: &F, omega: &[f64], states: &[VehicleState], out: &mut [f64]) {
    for (k, s) in states.iter().enumerate() {
        let f = model.velocity(omega, s.position());
        out[2 * k] = f.x;
        out[2 * k + 1] = f.y;
    }
}

/// The closed-loop vector field of eq. (1) at `states` (steps 1-5 of the module docs),
/// written into `out`; saturation and clip flags are OR-ed into the scratch flags.
/// `truth_flow`, when given, is the true flow at `states` (computed by the same call).
/// The arithmetic is that of the SIMD lanes ([`lanes`]), one lane wide.
fn closed_loop_field<F: FlowModel>(
    flow: &FieldFlow<'_, F>,
    control: &FormationControl,
    dynamics: &DynamicsConfig,
    states: &[VehicleState],
    truth_flow: Option<&[Vec2]>,
    scratch: &mut Scratch,
    out: &mut [VehicleState],
) {
    for (k, s) in states.iter().enumerate() {
        // The truth's flow at r with the estimate's sample (shared work where the model
        // allows, bit-identical), unless the step's first stage already has it.
        let (est, f) = flow.pair(s, truth_flow.map(|t| t[k]));
        let t = vehicle_terms(s.theta, est, dynamics.max_estimated_flow);
        scratch.clipped[k] |= t.clipped;
        scratch.field.record(k, [s.x, s.y], f, &t);
    }
    scratch.field.command(control, control.rho, control.omega0);
    for (k, o) in out.iter_mut().enumerate().take(states.len()) {
        let ([x, y, u], saturated) = scratch.field.derivative(k, dynamics.turn_rate_limit);
        scratch.saturated[k] |= saturated;
        *o = VehicleState { x, y, theta: u };
    }
}

/// The flows of one field evaluation: the model's methods, or the prepared Rankine
/// formulas of a lane flow.
struct FieldFlow<'a, F> {
    model: &'a F,
    truth: &'a [f64],
    estimate: &'a [f64],
    prepared: Option<&'a Prepared>,
}

impl<F: FlowModel> FieldFlow<'_, F> {
    /// The estimate's sample and the truth's velocity at the vehicle `s` (`truth` when
    /// already known).
    #[inline]
    fn pair(&self, s: &VehicleState, truth: Option<Vec2>) -> (Sample<f64>, [f64; 2]) {
        match (self.prepared, truth) {
            (Some(p), Some(f)) => (RankineVortex::sample_lanes(&p.estimate, s.x, s.y), [f.x, f.y]),
            (Some(p), None) => RankineVortex::pair_lanes(&p.estimate, &p.truth, s.x, s.y, p.shared),
            (None, Some(f)) => (Sample::from(self.model.sample(self.estimate, s.position())), [f.x, f.y]),
            (None, None) => {
                let (est, f) = self.model.sample_and_velocity(self.estimate, self.truth, s.position());
                (Sample::from(est), [f.x, f.y])
            }
        }
    }
}

/// One vehicle's part of the vector field before the controller (steps 1-2 and the
/// coefficients of step 4), one lane or several.
#[derive(Clone, Copy, Debug)]
pub(crate) struct VehicleTerms<T: Real> {
    /// `(cos θ, sin θ)`.
    pub heading: [T; 2],
    /// Estimated inertial velocity `ṙ̂` (eqs. 12-13).
    pub vel: [T; 2],
    /// Coefficients of eq. (16) and the speed `‖ṙ̂‖`.
    pub course: CourseRate<T>,
    /// Whether the estimated flow was clipped.
    pub clipped: T::Mask,
}

/// Steps 1-2 of the module docs and eq. (16)'s coefficients for one vehicle of heading
/// `theta` in the estimated flow `est` (clipped below `max_flow`), one lane or several.
#[cfg_attr(not(debug_assertions), inline(always))]
pub(crate) fn vehicle_terms<T: Real>(theta: T, mut est: Sample<T>, max_flow: f64) -> VehicleTerms<T> {
    let clipped = clip_lanes(&mut est, max_flow);
    let (s, c) = sin_cos(theta);
    let vel = [c + est.vx, s + est.vy];
    let course = course_rate_lanes(vel, &est);
    VehicleTerms { heading: [c, s], vel, course, clipped }
}

/// Step 4: the turn rate `u = (v − drift) / gain` for the course-rate command `v`,
/// saturated at `±limit`; and whether it was.
#[cfg_attr(not(debug_assertions), inline(always))]
pub(crate) fn turn_rate<T: Real>(v: T, gain: T, drift: T, limit: f64) -> (T, T::Mask) {
    let u = (v - drift) / gain;
    let saturated = T::less(T::splat(limit), u.abs());
    let capped = T::select(T::less(u, T::splat(0.0)), T::splat(-limit), T::splat(limit));
    (T::select(saturated, capped, u), saturated)
}

/// Step 5, position part: `(cos θ + f_x, sin θ + f_y)` with the true flow `f`.
#[cfg_attr(not(debug_assertions), inline(always))]
pub(crate) fn derivative_xy<T: Real>(heading: [T; 2], f: [T; 2]) -> [T; 2] {
    [heading[0] + f[0], heading[1] + f[1]]
}

/// RK4's update of one coordinate: `s + h/6 (k₁ + 2k₂ + 2k₃ + k₄)`.
#[cfg_attr(not(debug_assertions), inline(always))]
pub(crate) fn rk4_combine<T: Real>(s: T, h: f64, k1: T, k2: T, k3: T, k4: T) -> T {
    let two = T::splat(2.0);
    s + T::splat(h / 6.0) * (k1 + two * k2 + two * k3 + k4)
}

/// Wraps an angle into `[−π, π)`.
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if (-PI..PI).contains(&a) { a } else { (a + PI).rem_euclid(TAU) - PI }
}
