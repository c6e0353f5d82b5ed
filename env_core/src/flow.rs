//! Parameterised flowfields (eq. 6) and the Rankine vortex (eqs. 7-8).
//!
//! A [`FlowModel`] is a *stateless* description of a family of planar, time-invariant
//! flowfields `f(r; Ω)` parameterised by a vector `Ω ∈ ℝᴹ`. Parameters are passed as
//! slices so the same model serves the truth dynamics, the controller's estimate, the
//! perturbed runs of the empirical gramian (21) and every node of the Bayesian grid (25)
//! without copies. All lengths and times are in the paper's units: the vehicle's speed
//! relative to the flow is 1.

use crate::error::Error;
use crate::lanes::{Lanes, Real, exp, ln};
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};
use std::fmt::Debug;

/// A planar vector (position, velocity or flow), in length units or length per time.
pub type Vec2 = Vector2<f64>;
/// A 2 × 2 matrix: the flow's spatial Jacobian `∂f/∂r`, in 1 / time.
pub type Mat2 = Matrix2<f64>;

/// Name, unit, meaning and admissible range of one flow parameter `Ω_i`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamSpec {
    /// Short name, used in configs and error messages (e.g. `"v_max"`).
    pub name: &'static str,
    /// Physical unit in the paper's normalisation.
    pub unit: &'static str,
    /// One-line meaning.
    pub description: &'static str,
    /// Lower end of the admissible range.
    pub min: f64,
    /// Upper end of the admissible range (may be `+∞`).
    pub max: f64,
    /// Whether `min` itself is excluded.
    pub min_open: bool,
    /// Whether `max` itself is excluded.
    pub max_open: bool,
}

impl ParamSpec {
    /// Whether `value` is finite and inside the admissible range.
    pub fn contains(&self, value: f64) -> bool {
        value.is_finite()
            && (if self.min_open { value > self.min } else { value >= self.min })
            && (if self.max_open { value < self.max } else { value <= self.max })
    }

    /// The admissible range in interval notation, e.g. `"[0, 1)"`.
    pub fn range_text(&self) -> String {
        format!(
            "{}{}, {}{}",
            if self.min_open { "(" } else { "[" },
            self.min,
            self.max,
            if self.max_open { ")" } else { "]" }
        )
    }
}

/// Flow velocity and its spatial Jacobian at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlowSample {
    /// Flow velocity `f = (f_x, f_y)` (length / time).
    pub velocity: Vec2,
    /// Spatial Jacobian `J_f = ∂f/∂r` (1 / time); `ḟ = J_f ṙ`.
    pub jacobian: Mat2,
}

/// A [`FlowSample`] in components, one lane or several ([`crate::lanes`]): velocity
/// `(vx, vy)` and Jacobian `[[jxx, jxy], [jyx, jyy]]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample<T> {
    /// Flow velocity, x component.
    pub vx: T,
    /// Flow velocity, y component.
    pub vy: T,
    /// `∂f_x/∂x`.
    pub jxx: T,
    /// `∂f_x/∂y`.
    pub jxy: T,
    /// `∂f_y/∂x`.
    pub jyx: T,
    /// `∂f_y/∂y`.
    pub jyy: T,
}

impl<T: Real> Sample<T> {
    /// `m ? self : other`, component by component.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn select(self, m: T::Mask, other: Self) -> Self {
        Self {
            vx: T::select(m, self.vx, other.vx),
            vy: T::select(m, self.vy, other.vy),
            jxx: T::select(m, self.jxx, other.jxx),
            jxy: T::select(m, self.jxy, other.jxy),
            jyx: T::select(m, self.jyx, other.jyx),
            jyy: T::select(m, self.jyy, other.jyy),
        }
    }
}

impl From<FlowSample> for Sample<f64> {
    #[inline]
    fn from(s: FlowSample) -> Self {
        let (v, j) = (s.velocity, s.jacobian);
        Self { vx: v.x, vy: v.y, jxx: j[(0, 0)], jxy: j[(0, 1)], jyx: j[(1, 0)], jyy: j[(1, 1)] }
    }
}

impl From<Sample<f64>> for FlowSample {
    #[inline]
    fn from(s: Sample<f64>) -> Self {
        FlowSample { velocity: Vec2::new(s.vx, s.vy), jacobian: Mat2::new(s.jxx, s.jxy, s.jyx, s.jyy) }
    }
}

/// A flow whose closed-loop runs may be stepped several at a time in SIMD lanes
/// ([`FlowModel::lane_flow`], [`crate::lanes`]). New lane flows are added as variants.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum LaneFlow {
    /// The Rankine vortex: [`RankineVortex::scale`], [`RankineVortex::sample_lanes`] and
    /// [`RankineVortex::pair_lanes`].
    Rankine,
}

/// An exact, specialised update kernel of the Bayesian filter's amplitude path that a flow
/// can offer through [`FlowModel::amplitude_kernel`].
///
/// The filter's amplitude path (eq. (25) with `f(r; Ω) = Ω_a · g(r; Ω')`) keeps two
/// accumulators `A = Σ gᵀ Σ⁻¹ g`, `B = Σ gᵀ Σ⁻¹ α̃` over the grid of `Ω'`. Without a
/// kernel it evaluates `g` by [`FlowModel::velocity`] at `Ω_a = 1` for every node and
/// measurement; a kernel computes the same sums from the structure of the flow, much
/// faster. New kernels are added as variants (and implemented in `filter`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum AmplitudeKernel {
    /// The Rankine vortex of eqs. (7)-(8) with the parameters of [`RankineVortex`]
    /// (`Ω = (r_max, v_max, μ)` in that order, amplitude `v_max`): `g = h(‖r‖/r_max, μ) t̂`
    /// with `h` = [`RankineVortex::profile`] and `t̂ = (−y, x)/‖r‖`. A flow returning it
    /// must compute exactly that flow, and its domain must be the box of its
    /// [`ParamSpec`]s (the filter then skips its node-by-node [`FlowModel::validate`]).
    /// The filter's factored kernel costs `O(n_r n_μ + N n_μ)` per update instead of
    /// `O(n_r n_μ N)` flow evaluations.
    Rankine,
}

/// A family of time-invariant planar flowfields `f(r; Ω)`, eq. (6).
///
/// Implementors must be cheap to call: the closed loop evaluates the flow several times per
/// vehicle per integration step, the filter once per grid node per measurement.
///
/// Hooks for the Bayesian filter (eqs. (23)-(25)), all with defaults, so a new model needs
/// only the required methods and the filter needs no change for it:
/// [`FlowModel::amplitude_index`] (a parameter the flow is linear in: the exact
/// two-accumulator update, else brute force over the grid) and
/// [`FlowModel::amplitude_kernel`] (an exact specialised kernel for that update, else `g`
/// from [`FlowModel::velocity`]).
pub trait FlowModel: Send + Sync + Debug {
    /// Model name as written in configs (e.g. `"rankine"`).
    fn name(&self) -> &'static str;

    /// Specification of every parameter, in the order of `Ω`. `M = params().len()`.
    fn params(&self) -> &'static [ParamSpec];

    /// Number of parameters `M`.
    fn dim(&self) -> usize {
        self.params().len()
    }

    /// Flow velocity `f(r; Ω)`.
    fn velocity(&self, omega: &[f64], r: Vec2) -> Vec2;

    /// Flow velocity and spatial Jacobian `∂f/∂r` at `r`.
    fn sample(&self, omega: &[f64], r: Vec2) -> FlowSample;

    /// `(self.sample(a, r), self.velocity(b, r))`: the closed loop's per-vehicle pair (the
    /// controller's estimate `a`, the truth `b`, at the same point). A model may share work
    /// between the two, bit-identically to the separate calls (the default makes them).
    #[inline]
    fn sample_and_velocity(&self, a: &[f64], b: &[f64], r: Vec2) -> (FlowSample, Vec2) {
        (self.sample(a, r), self.velocity(b, r))
    }

    /// Supremum of `|f(r; Ω)|` over the plane. The moderate-flow model (Section II-A)
    /// needs it strictly below the vehicle's unit speed.
    fn max_speed(&self, omega: &[f64]) -> f64;

    /// Checks that the flow is *moderate*, `sup |f| < 1` (Section II-A): the vehicles
    /// (unit speed) can always make headway, and eq. (16) stays invertible. Required of
    /// the true flow; an estimate may violate it (the controller clips it instead).
    fn check_moderate(&self, omega: &[f64]) -> Result<(), Error> {
        let speed = self.max_speed(omega);
        if speed < 1.0 {
            Ok(())
        } else {
            Err(Error::config(
                "omega",
                format!("max flow speed {speed}"),
                "below 1, the vehicle speed (moderate-flow model)",
            ))
        }
    }

    /// Index `a` of an amplitude parameter when the flow is linear in it,
    /// `f(r; Ω) = Ω_a · g(r; Ω without Ω_a)`; `None` otherwise. The Bayesian filter uses
    /// it for its exact two-accumulator update (PAPER_NOTES.md, filter section).
    fn amplitude_index(&self) -> Option<usize> {
        None
    }

    /// An exact specialised kernel of the filter's amplitude path for this flow
    /// ([`AmplitudeKernel`]); `None` (the default) lets the filter compute
    /// `g = f(r; Ω with Ω_a = 1)` from [`FlowModel::velocity`], exact for any flow with an
    /// [`amplitude_index`](FlowModel::amplitude_index). Only consulted when that is `Some`.
    fn amplitude_kernel(&self) -> Option<AmplitudeKernel> {
        None
    }

    /// Whether closed-loop runs of this flow may be stepped four at a time in SIMD lanes
    /// (the gramian's runs; [`crate::lanes`]). `Some(LaneFlow::Rankine)` promises that
    /// [`FlowModel::velocity`], [`FlowModel::sample`] and
    /// [`FlowModel::sample_and_velocity`] are [`RankineVortex`]'s, bit for bit. `None` (the
    /// default): runs are stepped one by one.
    fn lane_flow(&self) -> Option<LaneFlow> {
        None
    }

    /// Checks that `omega` has `M` entries, each finite and inside the domain where the
    /// model's formula is defined (see [`ParamSpec`]).
    ///
    /// The error names the parameter (e.g. `v_max`); callers prefix the config path with
    /// [`Error::in_field`].
    fn validate(&self, omega: &[f64]) -> Result<(), Error> {
        let specs = self.params();
        if omega.len() != specs.len() {
            return Err(Error::config(
                "omega",
                format!("{} values", omega.len()),
                format!("exactly {} values for the {} model", specs.len(), self.name()),
            ));
        }
        for (spec, &value) in specs.iter().zip(omega) {
            if !spec.contains(value) {
                return Err(Error::config(spec.name, value, spec.range_text()));
            }
        }
        Ok(())
    }
}

/// The Rankine vortex centred at the origin, eqs. (7)-(8), with `Ω = (r_max, v_max, μ)`.
///
/// ```text
/// f(r) = v_max · h(‖r‖) · t̂(r),   t̂ = (−y, x) / ‖r‖,
/// h(ρ) = ρ / r_max            for ρ ≤ r_max   (solid-body core)
/// h(ρ) = (ρ / r_max)^(−μ)     for ρ > r_max   (decaying outer flow)
/// ```
///
/// `f` is continuous at `‖r‖ = r_max` (both branches give `v_max t̂`), its Jacobian jumps
/// there, and `|f| ≤ v_max` everywhere when `μ ≥ 0`. Inside the core the flow is
/// `(v_max / r_max)(−y, x)`, smooth through the origin, where it is zero.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RankineVortex;

impl RankineVortex {
    /// Index of `r_max` in `Ω`.
    pub const R_MAX: usize = 0;
    /// Index of `v_max` in `Ω`.
    pub const V_MAX: usize = 1;
    /// Index of `μ` in `Ω`.
    pub const MU: usize = 2;

    const SPECS: [ParamSpec; 3] = [
        ParamSpec {
            name: "r_max",
            unit: "length",
            description: "radius of maximum flow speed (edge of the solid-body core)",
            min: 0.0,
            max: f64::INFINITY,
            min_open: true,
            max_open: true,
        },
        ParamSpec {
            name: "v_max",
            unit: "length / time (vehicle speed = 1)",
            description: "maximum flow speed, reached at r = r_max (below 1 for the truth: moderate flow)",
            min: 0.0,
            max: f64::INFINITY,
            min_open: false,
            max_open: true,
        },
        ParamSpec {
            name: "mu",
            unit: "dimensionless",
            description: "decay exponent of the outer flow, |f| = v_max (r / r_max)^(-mu)",
            min: 0.0,
            max: f64::INFINITY,
            min_open: false,
            max_open: true,
        },
    ];

    /// Radial profile `h(‖r‖ / r_max, μ)` of eqs. (7)-(8), so that
    /// `f = v_max · h · t̂`. Used by the filter's amplitude path.
    #[inline]
    pub fn profile(r_max: f64, mu: f64, radius: f64) -> f64 {
        let q = radius / r_max;
        if q <= 1.0 { q } else { q.powf(-mu) }
    }

    /// Eqs. (7)-(8) as `f = s · (−y, x)` for the prepared parameters `p`, one lane or
    /// several ([`crate::lanes`]): `s = v_max / r_max` inside the core,
    /// `s = v_max (ρ / r_max)^(−μ) / ρ` outside, as `v_max exp(−(μ (ln ρ − ln r_max) + ln ρ))`
    /// ([`RankineLanes`]).
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn scale<T: Real>(p: &RankineLanes<T>, x: T, y: T) -> T {
        let rad2 = x * x + y * y;
        let inside = T::less_eq(rad2, p.r_max2);
        if !T::any(T::not(inside)) {
            return p.core;
        }
        let outer = OuterPoint::new(rad2);
        T::select(inside, p.core, outer.scale(p, outer.profile_over_rad(p)))
    }

    /// Velocity and Jacobian of eqs. (7)-(8) for the prepared parameters `p`, one lane or
    /// several. Inside the core `J = (v_max / r_max) [[0, −1], [1, 0]]`; outside, with
    /// `a = v_max (ρ / r_max)^(−μ) / ρ` and `k = (μ + 1) / ρ²`,
    /// `J = a [[k x y, −1 + k y²], [1 − k x², −k x y]]`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn sample_lanes<T: Real>(p: &RankineLanes<T>, x: T, y: T) -> Sample<T> {
        let rad2 = x * x + y * y;
        let inside = T::less_eq(rad2, p.r_max2);
        let core = Self::core_sample(p, x, y);
        if !T::any(T::not(inside)) {
            return core;
        }
        let outer = OuterPoint::new(rad2);
        core.select(inside, outer.sample(p, outer.profile_over_rad(p), x, y))
    }

    /// `(sample of a, velocity of b)` at one point, one lane or several: the closed loop's
    /// per-vehicle pair (estimate, truth), sharing `‖r‖²` and `ln ‖r‖`, and the profile
    /// over the radius itself when `a` and `b` have the same `r_max` and `μ` in every lane.
    /// Bit-identical to [`RankineVortex::sample_lanes`] and [`RankineVortex::scale`] called
    /// apart.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn pair_lanes<T: Real>(
        a: &RankineLanes<T>,
        b: &RankineLanes<T>,
        x: T,
        y: T,
        shared: bool,
    ) -> (Sample<T>, [T; 2]) {
        let rad2 = x * x + y * y;
        let (in_a, in_b) = (T::less_eq(rad2, a.r_max2), T::less_eq(rad2, b.r_max2));
        let core = Self::core_sample(a, x, y);
        if !T::any(T::not(T::and(in_a, in_b))) {
            return (core, [-b.core * y, b.core * x]);
        }
        let outer = OuterPoint::new(rad2);
        let pw_a = outer.profile_over_rad(a);
        let pw_b = if shared { pw_a } else { outer.profile_over_rad(b) };
        let sample = core.select(in_a, outer.sample(a, pw_a, x, y));
        let s = T::select(in_b, b.core, outer.scale(b, pw_b));
        (sample, [-s * y, s * x])
    }

    /// Whether parameter vectors `a` and `b` share `r_max` and `μ`, hence the profile over
    /// the radius `(ρ / r_max)^(−μ) / ρ` at every point ([`RankineVortex::pair_lanes`]'s `shared`).
    pub fn shares_profile(a: &[f64], b: &[f64]) -> bool {
        a[0] == b[0] && a[2] == b[2]
    }

    #[cfg_attr(not(debug_assertions), inline(always))]
    fn core_sample<T: Real>(p: &RankineLanes<T>, x: T, y: T) -> Sample<T> {
        let (a, zero) = (p.core, T::splat(0.0));
        Sample { vx: -a * y, vy: a * x, jxx: zero, jxy: -a, jyx: a, jyy: zero }
    }
}

/// Rankine parameters `(r_max, v_max, μ)` prepared for [`RankineVortex::scale`],
/// [`RankineVortex::sample_lanes`] and [`RankineVortex::pair_lanes`], one lane or several:
/// what depends on the parameters alone is computed once (`r_max²`, `v_max / r_max`,
/// `ln r_max`, `μ + 1`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RankineLanes<T> {
    /// `r_max²`.
    pub r_max2: T,
    /// `v_max`.
    pub v_max: T,
    /// `μ`.
    pub mu: T,
    /// `μ + 1`.
    pub mu1: T,
    /// `v_max / r_max`, the core's rate.
    pub core: T,
    /// `ln r_max` ([`crate::lanes::ln`]).
    pub ln_r: T,
}

impl<T: Real> RankineLanes<T> {
    /// Prepares `p = (r_max, v_max, μ)`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn new(p: [T; 3]) -> Self {
        let [r_max, v_max, mu] = p;
        Self {
            r_max2: r_max * r_max,
            v_max,
            mu,
            mu1: mu + T::splat(1.0),
            core: v_max / r_max,
            ln_r: ln(r_max),
        }
    }
}

impl<const W: usize> RankineLanes<Lanes<W>> {
    /// The same parameters in every lane.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn splat(p: &RankineLanes<f64>) -> Self {
        let s = Lanes::<W>::splat;
        Self {
            r_max2: s(p.r_max2),
            v_max: s(p.v_max),
            mu: s(p.mu),
            mu1: s(p.mu1),
            core: s(p.core),
            ln_r: s(p.ln_r),
        }
    }
}

impl RankineLanes<f64> {
    /// Prepares the first three entries of `omega`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn of(omega: &[f64]) -> Self {
        Self::new([omega[0], omega[1], omega[2]])
    }
}

/// What a point outside the core shares between parameter vectors: `ln ρ = ½ ln ‖r‖²`,
/// and `‖r‖²` itself for the Jacobian's `1/ρ²` (no square root: `ρ` itself is never
/// needed).
#[derive(Clone, Copy)]
struct OuterPoint<T> {
    rad2: T,
    ln_rad: T,
}

impl<T: Real> OuterPoint<T> {
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn new(rad2: T) -> Self {
        Self { rad2, ln_rad: T::splat(0.5) * ln(rad2) }
    }
    /// Eq. (8)'s profile over the radius, one exponential for the profile and `1/ρ`
    /// together: `(ρ / r_max)^(−μ) / ρ = exp(−(μ (ln ρ − ln r_max) + ln ρ))`. (The
    /// exponential's clamp at −708 binds only where `μ ln(ρ / r_max) + ln ρ > 708`.)
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn profile_over_rad(&self, p: &RankineLanes<T>) -> T {
        exp(-(p.mu * (self.ln_rad - p.ln_r) + self.ln_rad))
    }
    /// `a = v_max · (ρ / r_max)^(−μ) / ρ`, from [`OuterPoint::profile_over_rad`]'s value `q`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn scale(&self, p: &RankineLanes<T>, q: T) -> T {
        p.v_max * q
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn sample(&self, p: &RankineLanes<T>, q: T, x: T, y: T) -> Sample<T> {
        let a = self.scale(p, q);
        let k = p.mu1 / self.rad2;
        let one = T::splat(1.0);
        Sample {
            vx: -a * y,
            vy: a * x,
            jxx: a * k * x * y,
            jxy: a * (k * y * y - one),
            jyx: a * (one - k * x * x),
            jyy: -a * k * x * y,
        }
    }
}

impl FlowModel for RankineVortex {
    fn name(&self) -> &'static str {
        "rankine"
    }

    fn params(&self) -> &'static [ParamSpec] {
        &Self::SPECS
    }

    /// Eqs. (7)-(8) in Cartesian form: `f = v_max h(ρ) (−y, x) / ρ` ([`RankineVortex::scale`]).
    #[inline]
    fn velocity(&self, omega: &[f64], r: Vec2) -> Vec2 {
        let s = Self::scale(&RankineLanes::of(omega), r.x, r.y);
        Vec2::new(-s * r.y, s * r.x)
    }

    /// Velocity of eqs. (7)-(8) and its Jacobian ([`RankineVortex::sample_lanes`]).
    #[inline]
    fn sample(&self, omega: &[f64], r: Vec2) -> FlowSample {
        Self::sample_lanes(&RankineLanes::of(omega), r.x, r.y).into()
    }

    /// The estimate's sample and the truth's velocity at one point
    /// ([`RankineVortex::pair_lanes`]): when `a` and `b` share `r_max` and `μ` (the
    /// estimate on the truth's node; the gramian's `v_max ± ε` runs) the profile over the
    /// radius `(ρ / r_max)^(−μ) / ρ` is computed once; the results are those of the separate calls,
    /// bit for bit (same operations on the same values).
    #[inline]
    fn sample_and_velocity(&self, a: &[f64], b: &[f64], r: Vec2) -> (FlowSample, Vec2) {
        let shared = Self::shares_profile(a, b);
        let (sample, v) = Self::pair_lanes(&RankineLanes::of(a), &RankineLanes::of(b), r.x, r.y, shared);
        (sample.into(), Vec2::new(v[0], v[1]))
    }

    /// Runs of the Rankine vortex may be stepped in SIMD lanes: the three methods above are
    /// the generic formulas of [`RankineVortex::scale`], [`RankineVortex::sample_lanes`] and
    /// [`RankineVortex::pair_lanes`] at one lane.
    fn lane_flow(&self) -> Option<LaneFlow> {
        Some(LaneFlow::Rankine)
    }

    /// `v_max`, reached on the circle `‖r‖ = r_max` (for `μ ≥ 0`).
    fn max_speed(&self, omega: &[f64]) -> f64 {
        omega[1]
    }

    fn check_moderate(&self, omega: &[f64]) -> Result<(), Error> {
        if omega[1] < 1.0 {
            Ok(())
        } else {
            Err(Error::config(
                "v_max",
                omega[1],
                "[0, 1): the flow must stay slower than the vehicles (moderate-flow model)",
            ))
        }
    }

    /// The Rankine flow is linear in `v_max`.
    fn amplitude_index(&self) -> Option<usize> {
        Some(Self::V_MAX)
    }

    /// The factored Rankine kernel, [`AmplitudeKernel::Rankine`].
    fn amplitude_kernel(&self) -> Option<AmplitudeKernel> {
        Some(AmplitudeKernel::Rankine)
    }
}

/// Any flow model of the crate, dispatched statically (one `match` per call, inlined).
/// Configs build this; new models are added as variants.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum AnyFlow {
    /// The Rankine vortex, eqs. (7)-(8).
    Rankine(RankineVortex),
}

macro_rules! dispatch {
    ($self:ident, $m:ident => $e:expr) => {
        match $self {
            AnyFlow::Rankine($m) => $e,
        }
    };
}

impl FlowModel for AnyFlow {
    fn name(&self) -> &'static str {
        dispatch!(self, m => m.name())
    }
    fn params(&self) -> &'static [ParamSpec] {
        dispatch!(self, m => m.params())
    }
    #[inline]
    fn velocity(&self, omega: &[f64], r: Vec2) -> Vec2 {
        dispatch!(self, m => m.velocity(omega, r))
    }
    #[inline]
    fn sample(&self, omega: &[f64], r: Vec2) -> FlowSample {
        dispatch!(self, m => m.sample(omega, r))
    }
    #[inline]
    fn sample_and_velocity(&self, a: &[f64], b: &[f64], r: Vec2) -> (FlowSample, Vec2) {
        dispatch!(self, m => m.sample_and_velocity(a, b, r))
    }
    fn max_speed(&self, omega: &[f64]) -> f64 {
        dispatch!(self, m => m.max_speed(omega))
    }
    fn check_moderate(&self, omega: &[f64]) -> Result<(), Error> {
        dispatch!(self, m => m.check_moderate(omega))
    }
    fn amplitude_index(&self) -> Option<usize> {
        dispatch!(self, m => m.amplitude_index())
    }
    fn amplitude_kernel(&self) -> Option<AmplitudeKernel> {
        dispatch!(self, m => m.amplitude_kernel())
    }
    fn lane_flow(&self) -> Option<LaneFlow> {
        dispatch!(self, m => m.lane_flow())
    }
}

/// Parameters `Ω = (r_max, v_max, μ)` of the Rankine vortex, as written in configs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RankineParams {
    /// Radius of maximum flow speed (length; must be > 0).
    pub r_max: f64,
    /// Maximum flow speed (length / time; the truth must be in [0, 1)).
    pub v_max: f64,
    /// Decay exponent of the outer flow (dimensionless; must be ≥ 0).
    pub mu: f64,
}

/// A flow model and its parameters, as written in configs:
/// `{ model = "rankine", r_max = 30, v_max = 0.5, mu = 0.8 }`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case")]
#[non_exhaustive]
pub enum FlowConfig {
    /// The Rankine vortex, eqs. (7)-(8).
    Rankine(RankineParams),
}

impl Default for FlowConfig {
    /// The truth of the paper's Section IV mission: `Ω = (30, 0.5, 0.8)`.
    fn default() -> Self {
        FlowConfig::Rankine(RankineParams { r_max: 30.0, v_max: 0.5, mu: 0.8 })
    }
}

impl FlowConfig {
    /// The Rankine vortex with `Ω = (r_max, v_max, μ)`.
    pub fn rankine(r_max: f64, v_max: f64, mu: f64) -> Self {
        FlowConfig::Rankine(RankineParams { r_max, v_max, mu })
    }

    /// The model.
    pub fn model(&self) -> AnyFlow {
        match self {
            FlowConfig::Rankine(_) => AnyFlow::Rankine(RankineVortex),
        }
    }

    /// The parameter vector `Ω`, in the order of [`FlowModel::params`].
    pub fn omega(&self) -> Vec<f64> {
        match self {
            FlowConfig::Rankine(p) => vec![p.r_max, p.v_max, p.mu],
        }
    }

    /// Checks every parameter against the model's domain and, for a true flow
    /// (`truth = true`), the moderate-flow condition.
    pub fn validate(&self, truth: bool) -> Result<(), Error> {
        let (model, omega) = (self.model(), self.omega());
        model.validate(&omega)?;
        if truth {
            model.check_moderate(&omega)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rankine_names_and_ranges() {
        let names: Vec<_> = RankineVortex.params().iter().map(|p| p.name).collect();
        assert_eq!(names, ["r_max", "v_max", "mu"]);
        assert_eq!(RankineVortex.params()[0].range_text(), "(0, inf)");
        assert!(RankineVortex.validate(&[30.0, 0.7, 0.6]).is_ok());
        assert!(RankineVortex.check_moderate(&[30.0, 0.7, 0.6]).is_ok());
        let err = RankineVortex.check_moderate(&[30.0, 1.0, 0.6]).unwrap_err();
        assert_eq!(err.field(), Some("v_max"));
        assert!(RankineVortex.validate(&[0.0, 0.5, 0.6]).is_err());
        assert!(RankineVortex.validate(&[30.0, 0.5]).is_err());
        assert!(RankineVortex.validate(&[30.0, f64::NAN, 0.6]).is_err());
    }

    #[test]
    fn rankine_offers_its_amplitude_kernel() {
        assert_eq!(RankineVortex.amplitude_kernel(), Some(AmplitudeKernel::Rankine));
        assert_eq!(AnyFlow::Rankine(RankineVortex).amplitude_kernel(), Some(AmplitudeKernel::Rankine));
        // The default: a model that overrides nothing offers no kernel.
        #[derive(Debug)]
        struct Still;
        impl FlowModel for Still {
            fn name(&self) -> &'static str {
                "still"
            }
            fn params(&self) -> &'static [ParamSpec] {
                &[]
            }
            fn velocity(&self, _: &[f64], _: Vec2) -> Vec2 {
                Vec2::zeros()
            }
            fn sample(&self, _: &[f64], _: Vec2) -> FlowSample {
                FlowSample { velocity: Vec2::zeros(), jacobian: Mat2::zeros() }
            }
            fn max_speed(&self, _: &[f64]) -> f64 {
                0.0
            }
        }
        assert_eq!(Still.amplitude_kernel(), None);
        assert_eq!(Still.amplitude_index(), None);
    }

    #[test]
    fn sample_and_velocity_is_bit_identical_to_the_separate_calls() {
        let pairs: [([f64; 3], [f64; 3]); 4] = [
            ([30.0, 0.5, 0.8], [30.0, 0.5, 0.8]),
            ([30.0, 0.5, 0.8], [30.0, 0.6, 0.8]),
            ([30.0, 0.5, 0.8], [36.0, 0.5, 0.8]),
            ([30.0, 0.5, 0.8], [30.0, 0.5, 0.96]),
        ];
        for (a, b) in pairs {
            for &(x, y) in &[(0.0, 0.0), (3.0, -4.0), (21.2, 21.2), (30.0, 0.0), (-50.0, 70.0), (1e-3, 90.0)]
            {
                let r = Vec2::new(x, y);
                let m = AnyFlow::Rankine(RankineVortex);
                let (s, v) = m.sample_and_velocity(&a, &b, r);
                let (s0, v0) = (m.sample(&a, r), m.velocity(&b, r));
                let bits = |z: &[f64]| z.iter().map(|q| q.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(s.velocity.as_slice()), bits(s0.velocity.as_slice()), "{a:?} {b:?} {r:?}");
                assert_eq!(bits(s.jacobian.as_slice()), bits(s0.jacobian.as_slice()), "{a:?} {b:?} {r:?}");
                assert_eq!(bits(v.as_slice()), bits(v0.as_slice()), "{a:?} {b:?} {r:?}");
            }
        }
    }

    #[test]
    fn profile_matches_velocity_magnitude() {
        let omega = [30.0, 0.7, 0.6];
        for &rad in &[0.5, 10.0, 29.9, 30.0, 30.1, 75.0] {
            let f = RankineVortex.velocity(&omega, Vec2::new(rad * 0.6, rad * 0.8));
            let h = RankineVortex::profile(30.0, 0.6, rad);
            assert!((f.norm() - 0.7 * h).abs() < 1e-12, "radius {rad}");
        }
    }
}
