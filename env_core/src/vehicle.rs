//! Self-propelled vehicles in a moderate flow (Section II-A, eqs. 9-18).
//!
//! Each vehicle moves at unit speed relative to the flow with heading `θ`, and steers its
//! turn rate `u = θ̇`. The truth dynamics are
//!
//! ```text
//! ẋ = cos θ + f_x(x, y; Ω),   ẏ = sin θ + f_y(x, y; Ω),   θ̇ = u.
//! ```
//!
//! Path planning commands the rate `v = γ̇` of the inertial course `γ` instead; the derived
//! form of eq. (16) (PAPER_NOTES.md) converts one into the other.

use crate::flow::{FlowSample, Mat2, Sample, Vec2};
use crate::lanes::Real;
use serde::{Deserialize, Serialize};

/// The true state of one vehicle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleState {
    /// Position east (length).
    pub x: f64,
    /// Position north (length).
    pub y: f64,
    /// Heading relative to the flow, `θ` (rad, counter-clockwise from east).
    pub theta: f64,
}

impl VehicleState {
    /// A state from its position and heading.
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    /// The position `r = (x, y)`.
    #[inline]
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }

    /// Unit vector of the flow-relative velocity, `(cos θ, sin θ)` ([`crate::lanes::sin_cos`],
    /// the closed loop's own: the same bits in a SIMD lane).
    #[inline]
    pub fn heading(&self) -> Vec2 {
        let (s, c) = crate::lanes::sin_cos(self.theta);
        Vec2::new(c, s)
    }

    /// `self + h · d`, component-wise (used by the integrators).
    #[inline]
    pub(crate) fn add_scaled(&self, d: &VehicleState, h: f64) -> VehicleState {
        VehicleState { x: self.x + h * d.x, y: self.y + h * d.y, theta: self.theta + h * d.theta }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }
}

/// Eqs. (12)-(13): the inertial velocity `ṙ = (cos θ + f_x, sin θ + f_y)`.
#[inline]
pub fn inertial_velocity(theta: f64, flow: Vec2) -> Vec2 {
    let (s, c) = theta.sin_cos();
    Vec2::new(c + flow.x, s + flow.y)
}

/// The heading `θ` that puts a unit-speed vehicle on inertial course `γ` in the flow `f`
/// (`|f| < 1`): from eq. (18), `s` is the speed on that course and
/// `(cos θ, sin θ) = s (cos γ, sin γ) − f` (eqs. 12-13 solved for `θ`).
#[inline]
pub fn heading_for_course(flow: Vec2, gamma: f64) -> f64 {
    let s = speed_on_course(flow, gamma);
    let (sg, cg) = gamma.sin_cos();
    (s * sg - flow.y).atan2(s * cg - flow.x)
}

/// Eqs. (10)-(11): inertial speed `s = ‖ṙ‖` and course `γ = atan2(ẏ, ẋ)`.
#[inline]
pub fn speed_and_course(velocity: Vec2) -> (f64, f64) {
    (velocity.norm(), velocity.y.atan2(velocity.x))
}

/// Eq. (18): the inertial speed of a unit-speed vehicle on course `γ` in a moderate flow
/// `f` (`|f| < 1`): `s = f_x cos γ + f_y sin γ + √(1 − (f_y cos γ − f_x sin γ)²)`.
#[inline]
pub fn speed_on_course(flow: Vec2, gamma: f64) -> f64 {
    let (sg, cg) = gamma.sin_cos();
    let along = flow.x * cg + flow.y * sg;
    let across = flow.y * cg - flow.x * sg;
    along + (1.0 - across * across).max(0.0).sqrt()
}

/// The course-rate relation of eq. (16) in its derived form (PAPER_NOTES.md):
///
/// ```text
/// γ̇ = (1 − s⁻¹ (f_x cos γ + f_y sin γ)) u + s⁻¹ (ḟ_y cos γ − ḟ_x sin γ),   ḟ = J_f ṙ,
/// ```
///
/// returned as the pair `(gain, drift)` with `γ̇ = gain · u + drift`. In a moderate flow
/// `gain = (1 + f · (cos θ, sin θ)) / s² > 0`, so the relation is invertible.
#[inline]
pub fn course_rate_coefficients(theta: f64, sample: &FlowSample) -> (f64, f64) {
    let rdot = inertial_velocity(theta, sample.velocity);
    course_rate_coefficients_with(rdot, &sample.velocity, &sample.jacobian)
}

/// [`course_rate_coefficients`] from an already computed inertial velocity `ṙ`.
#[inline]
pub(crate) fn course_rate_coefficients_with(rdot: Vec2, flow: &Vec2, jac: &Mat2) -> (f64, f64) {
    let c =
        course_rate_lanes([rdot.x, rdot.y], &Sample::from(FlowSample { velocity: *flow, jacobian: *jac }));
    (c.gain, c.drift)
}

/// Eq. (16)'s coefficients and the speed they come from, one lane or several.
#[derive(Clone, Copy, Debug)]
pub(crate) struct CourseRate<T> {
    /// `γ̇ = gain · u + drift`.
    pub gain: T,
    pub drift: T,
    /// `s = ‖ṙ‖` and `1/s`.
    pub speed: T,
    pub inv_speed: T,
}

/// [`course_rate_coefficients`] in components, one lane or several ([`crate::lanes`]):
/// `s = ‖ṙ‖`, `(cos γ, sin γ) = ṙ / s`, `ḟ = J ṙ`, `gain = 1 − (f · (cos γ, sin γ)) / s`,
/// `drift = (ḟ_y cos γ − ḟ_x sin γ) / s`, the divisions as products with `1/s`.
#[cfg_attr(not(debug_assertions), inline(always))]
pub(crate) fn course_rate_lanes<T: Real>(rdot: [T; 2], f: &Sample<T>) -> CourseRate<T> {
    let speed = (rdot[0] * rdot[0] + rdot[1] * rdot[1]).sqrt();
    let inv_speed = T::splat(1.0) / speed;
    let (cg, sg) = (rdot[0] * inv_speed, rdot[1] * inv_speed);
    let fdx = f.jxx * rdot[0] + f.jxy * rdot[1];
    let fdy = f.jyx * rdot[0] + f.jyy * rdot[1];
    let gain = T::splat(1.0) - (f.vx * cg + f.vy * sg) * inv_speed;
    let drift = (fdy * cg - fdx * sg) * inv_speed;
    CourseRate { gain, drift, speed, inv_speed }
}

/// Inverse of eq. (16): the turn rate `u` that achieves the course rate `v`,
/// `u = (v − drift) / gain`.
#[inline]
pub fn turn_rate_for_course_rate(v: f64, gain: f64, drift: f64) -> f64 {
    (v - drift) / gain
}

/// Truth dynamics (9): `(ẋ, ẏ, θ̇) = (cos θ + f_x, sin θ + f_y, u)`.
#[inline]
pub fn state_derivative(state: &VehicleState, flow: Vec2, u: f64) -> VehicleState {
    let v = inertial_velocity(state.theta, flow);
    VehicleState { x: v.x, y: v.y, theta: u }
}

/// The course rate a vehicle *achieves* under the true flow when it applies turn rate `u`:
/// `γ̇ = (ẋ ÿ − ẏ ẍ) / s²` with `r̈ = u (−sin θ, cos θ) + J_f ṙ`. Independent of eq. (16);
/// used to check the control pipeline.
pub fn achieved_course_rate(theta: f64, truth: &FlowSample, u: f64) -> f64 {
    let rdot = inertial_velocity(theta, truth.velocity);
    let (s, c) = theta.sin_cos();
    let rddot = Vec2::new(-s, c) * u + truth.jacobian * rdot;
    (rdot.x * rddot.y - rdot.y * rddot.x) / rdot.norm_squared()
}

/// Caps the magnitude of an *estimated* flow at `limit` (< 1), scaling the Jacobian by the
/// same factor. Returns whether it clipped.
///
/// The controller's estimate may come from anywhere in the prior box, including
/// `v_max ≈ 1`, where the inversion of eq. (16) becomes singular. Clipping keeps the
/// control finite; the caller counts every clip.
#[inline]
pub fn clip_estimated_flow(sample: &mut FlowSample, limit: f64) -> bool {
    let mut lanes = Sample::from(*sample);
    let clipped = clip_lanes(&mut lanes, limit);
    *sample = lanes.into();
    clipped
}

/// [`clip_estimated_flow`] in components, one lane or several ([`crate::lanes`]): the
/// factor `limit / ‖f‖` where `‖f‖² > limit²`, else 1 (an exact no-op).
#[cfg_attr(not(debug_assertions), inline(always))]
pub(crate) fn clip_lanes<T: Real>(f: &mut Sample<T>, limit: f64) -> T::Mask {
    let speed2 = f.vx * f.vx + f.vy * f.vy;
    let clip = T::less(T::splat(limit * limit), speed2);
    if !T::any(clip) {
        return clip;
    }
    let k = T::select(clip, T::splat(limit) / speed2.sqrt(), T::splat(1.0));
    f.vx = f.vx * k;
    f.vy = f.vy * k;
    f.jxx = f.jxx * k;
    f.jxy = f.jxy * k;
    f.jyx = f.jyx * k;
    f.jyy = f.jyy * k;
    clip
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_flow_gives_unit_speed_and_identity_course_map() {
        let sample = FlowSample { velocity: Vec2::zeros(), jacobian: Mat2::zeros() };
        for k in 0..16 {
            let theta = k as f64 * 0.4;
            let (s, gamma) = speed_and_course(inertial_velocity(theta, sample.velocity));
            assert!((s - 1.0).abs() < 1e-15);
            assert!((speed_on_course(sample.velocity, gamma) - 1.0).abs() < 1e-15);
            assert_eq!(course_rate_coefficients(theta, &sample), (1.0, 0.0));
        }
    }
}
