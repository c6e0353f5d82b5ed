//! Decentralised control to circular formations (Section III-A, eqs. 26-36).
//!
//! A circular formation is `χ = (ρ, R)`: circles of radius `R = |ω₀|⁻¹` whose centre lies
//! at distance `ρ` from the origin. The sign of `ω₀` is the turning direction.
//!
//! Reading notes applied (PAPER_NOTES.md): the factor printed `r_kᵀ r_k` in (28), (30),
//! (31), (33)-(36) is `ṙ_k · r_k`, and the first term of (33) is `ṙ_k · (c_k − c̄)`.

use crate::error::{Error, Result};
use crate::flow::Vec2;
use crate::lanes::{Lanes, Real};
use serde::{Deserialize, Serialize};

/// Turning direction of the circles, the sign of `ω₀`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "i8", into = "i8")]
pub enum TurnDirection {
    /// `ω₀ = +1/R`: counter-clockwise, with the vortex (default: the natural choice; the
    /// paper does not state its sign).
    #[default]
    CounterClockwise,
    /// `ω₀ = −1/R`: clockwise, against the vortex.
    Clockwise,
}

impl TurnDirection {
    /// `+1.0` or `−1.0`.
    pub fn sign(self) -> f64 {
        match self {
            TurnDirection::CounterClockwise => 1.0,
            TurnDirection::Clockwise => -1.0,
        }
    }
}

impl TryFrom<i8> for TurnDirection {
    type Error = String;
    fn try_from(v: i8) -> std::result::Result<Self, String> {
        match v {
            1 => Ok(TurnDirection::CounterClockwise),
            -1 => Ok(TurnDirection::Clockwise),
            other => {
                Err(format!("turning direction must be 1 (counter-clockwise) or -1 (clockwise), got {other}"))
            }
        }
    }
}

impl From<TurnDirection> for i8 {
    fn from(d: TurnDirection) -> i8 {
        d.sign() as i8
    }
}

/// Which control law steers the vehicles.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Controller {
    /// Theorem 1, eq. (28): every vehicle to its own circle at distance `ρ`.
    Theorem1,
    /// Theorem 2, eq. (33): all vehicles to one circle at distance `ρ` (default: the
    /// paper's sampling formation).
    #[default]
    Theorem2,
}

/// The formation controller's settings other than the formation `χ = (ρ, R)`: gain,
/// turning direction, control law and informed flags. The environment holds one (each
/// action sets `χ`); a [`FormationConfig`] is one of these plus `χ`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Control gain `K` of eqs. (28) and (33) (1 / length²·time-ish; default 0.1, the
    /// paper's value). Must be finite and > 0.
    pub gain: f64,
    /// Turning direction, `1` (counter-clockwise, default) or `-1`.
    pub direction: TurnDirection,
    /// Control law (default `theorem2`, Section IV).
    pub controller: Controller,
    /// Informed flags `a_k0` of eq. (32): which vehicles know `ρ` (Theorem 2 only). `None`
    /// (default) informs every vehicle (DESIGN.md); otherwise one flag per vehicle, at
    /// least one set.
    pub informed: Option<Vec<bool>>,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            gain: 0.1,
            direction: TurnDirection::CounterClockwise,
            controller: Controller::Theorem2,
            informed: None,
        }
    }
}

impl ControlConfig {
    /// Checks every field for a fleet of `n` vehicles.
    pub fn validate(&self, n: usize) -> Result<()> {
        check_range("gain", self.gain, 0.0, true, "(0, +inf)")?;
        if let Some(flags) = &self.informed {
            if flags.len() != n {
                return Err(Error::config(
                    "informed",
                    format!("{} flags", flags.len()),
                    format!("one flag per vehicle ({n})"),
                ));
            }
            if !flags.iter().any(|&a| a) {
                return Err(Error::config(
                    "informed",
                    "no vehicle informed",
                    "at least one `true` (otherwise ρ is never enforced)",
                ));
            }
        }
        Ok(())
    }

    /// The formation config of the formation `(rho, radius)` under these settings.
    pub fn formation(&self, rho: f64, radius: f64) -> FormationConfig {
        FormationConfig { rho, radius, control: self.clone() }
    }
}

/// Configuration of the formation controller: the formation `χ = (ρ, R)` and the other
/// settings ([`ControlConfig`], nested under `control`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FormationConfig {
    /// Distance `ρ` of the formation centre from the origin (length; default 30, the paper's
    /// Fig. 2). Must be finite and ≥ 0.
    pub rho: f64,
    /// Circle radius `R = |ω₀|⁻¹` (length; default 10, the paper's value throughout).
    /// Must be finite and > 0.
    pub radius: f64,
    /// Gain, turning direction, law and informed flags (default [`ControlConfig::default`]:
    /// Theorem 2, `K = 0.1`, counter-clockwise, every vehicle informed).
    pub control: ControlConfig,
}

impl Default for FormationConfig {
    fn default() -> Self {
        Self { rho: 30.0, radius: 10.0, control: ControlConfig::default() }
    }
}

impl FormationConfig {
    /// Checks every field for a fleet of `n` vehicles.
    pub fn validate(&self, n: usize) -> Result<()> {
        check_range("rho", self.rho, 0.0, false, "[0, +inf)")?;
        check_range("radius", self.radius, 0.0, true, "(0, +inf)")?;
        self.control.validate(n).map_err(|e| e.in_field("control"))
    }
}

/// Checks that `value` is finite and above `min` (strictly when `open`).
pub(crate) fn check_range(field: &str, value: f64, min: f64, open: bool, allowed: &str) -> Result<()> {
    let ok = value.is_finite() && if open { value > min } else { value >= min };
    if ok { Ok(()) } else { Err(Error::config(field, value, allowed)) }
}

/// Checks that `[lo, hi]` is a finite interval with `lo ≤ hi`.
pub(crate) fn check_interval(field: &str, [lo, hi]: [f64; 2]) -> Result<()> {
    if lo.is_finite() && hi.is_finite() && lo <= hi {
        Ok(())
    } else {
        Err(Error::config(field, format!("[{lo}, {hi}]"), "finite [lo, hi] with lo <= hi"))
    }
}

/// The formation controller of Theorems 1 and 2, built from a validated
/// [`FormationConfig`].
#[derive(Clone, Debug, PartialEq)]
pub struct FormationControl {
    /// Centre distance `ρ` (length).
    pub rho: f64,
    /// Signed circle rate `ω₀ = ±1/R` (1 / length).
    pub omega0: f64,
    /// Gain `K`.
    pub gain: f64,
    /// Control law.
    pub controller: Controller,
    /// Informed flags `a_k0`, as 0.0 / 1.0, one per vehicle.
    pub informed: Vec<f64>,
}

impl FormationControl {
    /// Validates `config` for `n` vehicles and builds the controller.
    pub fn new(config: &FormationConfig, n: usize) -> Result<Self> {
        config.validate(n).map_err(|e| e.in_field("formation"))?;
        let control = &config.control;
        let informed = match &control.informed {
            Some(flags) => flags.iter().map(|&a| if a { 1.0 } else { 0.0 }).collect(),
            None => vec![1.0; n],
        };
        Ok(Self {
            rho: config.rho,
            omega0: control.direction.sign() / config.radius,
            gain: control.gain,
            controller: control.controller,
            informed,
        })
    }

    /// Changes the formation `χ = (ρ, R)` keeping the turning direction.
    pub fn set_formation(&mut self, rho: f64, radius: f64) {
        self.rho = rho;
        self.omega0 = self.omega0.signum() / radius;
    }

    /// Changes the turning direction (the sign of `ω₀`) keeping `ρ` and `R`.
    pub fn set_direction(&mut self, direction: TurnDirection) {
        self.omega0 = direction.sign() * self.omega0.abs();
    }

    /// Circle radius `R = |ω₀|⁻¹` (length).
    pub fn radius(&self) -> f64 {
        1.0 / self.omega0.abs()
    }

    /// Course-rate commands `v_k` for all vehicles, from their positions `r_k` and (estimated)
    /// inertial velocities `ṙ_k`; writes the circle centres of eq. (26) into `centres`.
    ///
    /// Theorem 1, eq. (28): `v_k = ω₀ s_k [1 + K (ṙ_k·r_k)(1 − ρ/‖c_k‖)]`.
    /// Theorem 2, eq. (33): `v_k = ω₀ s_k (1 + K [ṙ_k·(c_k − c̄) + a_k0 (1 − ρ/‖c_k‖) ṙ_k·r_k])`.
    ///
    /// `(1 − ρ/‖c‖)(ṙ·r)` is evaluated as `ṙ·c − ρ ṙ·ĉ` (equal, because `c − r ⊥ ṙ`), which
    /// stays bounded as `c → 0`; at `c = 0` exactly, `ĉ` is taken as 0.
    pub fn course_rate_commands(&self, pos: &[Vec2], vel: &[Vec2], centres: &mut [Vec2], out: &mut [f64]) {
        let n = pos.len();
        debug_assert!(vel.len() == n && centres.len() == n && out.len() == n);
        let pos: Vec<[f64; 2]> = pos.iter().map(|p| [p.x, p.y]).collect();
        let vel: Vec<[f64; 2]> = vel.iter().map(|v| [v.x, v.y]).collect();
        let speed: Vec<f64> = vel.iter().map(|v| (v[0] * v[0] + v[1] * v[1]).sqrt()).collect();
        let inv_speed: Vec<f64> = speed.iter().map(|s| 1.0 / s).collect();
        let mut c = vec![[0.0; 2]; n];
        self.commands_lanes(self.rho, self.omega0, &pos, &vel, &speed, &inv_speed, &mut c, out);
        for (dst, c) in centres.iter_mut().zip(c) {
            *dst = Vec2::new(c[0], c[1]);
        }
    }

    /// [`FormationControl::course_rate_commands`] in components, one lane or several
    /// ([`crate::lanes`]), with this controller's gain, law and informed flags and the given
    /// `ρ`, `ω₀` (per lane), the speeds `‖ṙ_k‖` and their inverses. No allocation.
    #[allow(clippy::too_many_arguments)]
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(crate) fn commands_lanes<T: Real>(
        &self,
        rho: T,
        omega0: T,
        pos: &[[T; 2]],
        vel: &[[T; 2]],
        speed: &[T],
        inv_speed: &[T],
        centres: &mut [[T; 2]],
        out: &mut [T],
    ) {
        let n = pos.len();
        let inv_omega0 = T::splat(1.0) / omega0;
        let (mut mx, mut my) = (T::splat(0.0), T::splat(0.0));
        for k in 0..n {
            let c = centre_lanes(pos[k], vel[k], inv_speed[k] * inv_omega0);
            centres[k] = c;
            mx = mx + c[0];
            my = my + c[1];
        }
        let nf = T::splat(n as f64);
        let mean = [mx / nf, my / nf];
        for k in 0..n {
            out[k] =
                self.command(centres[k], vel[k], speed[k], rho, omega0, mean, T::splat(self.informed[k]));
        }
    }

    /// Eq. (28) or (33) for one vehicle (one lane or several) from its centre `c`,
    /// velocity `v`, speed `s`, the formation's `ρ`, `ω₀`, the mean centre and its informed
    /// flag.
    #[allow(clippy::too_many_arguments)]
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn command<T: Real>(
        &self,
        c: [T; 2],
        v: [T; 2],
        s: T,
        rho: T,
        omega0: T,
        mean: [T; 2],
        informed: T,
    ) -> T {
        let (zero, one, gain) = (T::splat(0.0), T::splat(1.0), T::splat(self.gain));
        // (1 − ρ/‖c‖)(ṙ·r) = ṙ·c − ρ ṙ·ĉ, 0 at c = 0.
        let norm = (c[0] * c[0] + c[1] * c[1]).sqrt();
        let along = v[0] * c[0] + v[1] * c[1];
        let radial = T::select(T::less(zero, norm), along - rho * along * (one / norm), zero);
        let x = match self.controller {
            Controller::Theorem1 => radial,
            Controller::Theorem2 => v[0] * (c[0] - mean[0]) + v[1] * (c[1] - mean[1]) + informed * radial,
        };
        omega0 * s * (one + gain * x)
    }

    /// [`FormationControl::commands_lanes`] with the vehicles in lanes: lane `k < n` is
    /// vehicle `k` (lanes `≥ n` are ignored), `ρ`, `ω₀` this controller's. The mean centre
    /// is summed lane by lane in vehicle order, so every lane carries the bits of
    /// `commands_lanes` at one lane. Returns the commands and the centres.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(crate) fn commands_vehicle_lanes<const W: usize>(
        &self,
        n: usize,
        pos: [Lanes<W>; 2],
        vel: [Lanes<W>; 2],
        speed: Lanes<W>,
        inv_speed: Lanes<W>,
        informed: Lanes<W>,
    ) -> (Lanes<W>, [Lanes<W>; 2]) {
        let s = Lanes::<W>::splat;
        let inv_omega0 = 1.0 / self.omega0;
        let c = centre_lanes(pos, vel, inv_speed * s(inv_omega0));
        let (mut mx, mut my) = (0.0, 0.0);
        for k in 0..n {
            mx += c[0].0[k];
            my += c[1].0[k];
        }
        let nf = n as f64;
        let mean = [s(mx / nf), s(my / nf)];
        (self.command(c, vel, speed, s(self.rho), s(self.omega0), mean, informed), c)
    }

    /// The Lyapunov function of the active control law: eq. (29) for Theorem 1, eq. (32)
    /// for Theorem 2, from the circle centres.
    pub fn lyapunov(&self, centres: &[Vec2]) -> f64 {
        match self.controller {
            Controller::Theorem1 => lyapunov_theorem1(centres, self.rho),
            Controller::Theorem2 => lyapunov_theorem2(centres, self.rho, &self.informed),
        }
    }
}

/// Eq. (26): the instantaneous circle centre `c = r + (ω₀ s)⁻¹ (−ẏ, ẋ)`.
#[inline]
pub fn circle_centre(r: Vec2, rdot: Vec2, omega0: f64) -> Vec2 {
    let s = (rdot.x * rdot.x + rdot.y * rdot.y).sqrt();
    let c = centre_lanes([r.x, r.y], [rdot.x, rdot.y], (1.0 / s) * (1.0 / omega0));
    Vec2::new(c[0], c[1])
}

/// Eq. (26) in components, one lane or several ([`crate::lanes`]), with
/// `scale = (1/s)(1/ω₀)`: `c = r + scale · (−ẏ, ẋ)`.
#[cfg_attr(not(debug_assertions), inline(always))]
pub(crate) fn centre_lanes<T: Real>(r: [T; 2], rdot: [T; 2], scale: T) -> [T; 2] {
    [r[0] + (-rdot[1]) * scale, r[1] + rdot[0] * scale]
}

/// A state on the circle of centre `centre` and signed rate `omega0` (radius `1/|ω₀|`), at
/// polar angle `angle` about the centre, heading such that the inertial velocity in the flow
/// `f(r; Ω)` is tangent to the circle in the turning direction: its centre (26) is `centre`.
pub fn state_on_circle<F: crate::flow::FlowModel + ?Sized>(
    model: &F,
    omega: &[f64],
    centre: Vec2,
    omega0: f64,
    angle: f64,
) -> crate::vehicle::VehicleState {
    let radius = 1.0 / omega0.abs();
    let r = centre + Vec2::new(angle.cos(), angle.sin()) * radius;
    // Counter-clockwise (ω₀ > 0): course = angle + π/2; clockwise: angle − π/2.
    let gamma = angle + omega0.signum() * std::f64::consts::FRAC_PI_2;
    let theta = crate::vehicle::heading_for_course(model.velocity(omega, r), gamma);
    crate::vehicle::VehicleState::new(r.x, r.y, theta)
}

/// Eq. (29): `V = Σ ½ (‖c_k‖ − ρ)²`.
pub fn lyapunov_theorem1(centres: &[Vec2], rho: f64) -> f64 {
    centres.iter().map(|c| 0.5 * (c.norm() - rho).powi(2)).sum()
}

/// Eq. (32): `V = ½ Σ [c_kᵀ (P_k c) + a_k0 (‖c_k‖ − ρ)²]`, where
/// `Σ c_kᵀ (P_k c) = Σ ‖c_k − c̄‖²` (P is the centring projection `I − 11ᵀ/N`).
pub fn lyapunov_theorem2(centres: &[Vec2], rho: f64, informed: &[f64]) -> f64 {
    let n = centres.len() as f64;
    let mean = centres.iter().fold(Vec2::zeros(), |a, c| a + c) / n;
    centres
        .iter()
        .zip(informed)
        .map(|(c, a)| 0.5 * ((c - mean).norm_squared() + a * (c.norm() - rho).powi(2)))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_is_one_radius_left_of_velocity() {
        // Moving east at the origin, counter-clockwise circles of radius 10: centre at (0, 10).
        let c = circle_centre(Vec2::zeros(), Vec2::new(1.7, 0.0), 0.1);
        assert!((c - Vec2::new(0.0, 10.0)).norm() < 1e-12);
        let c = circle_centre(Vec2::zeros(), Vec2::new(1.7, 0.0), -0.1);
        assert!((c - Vec2::new(0.0, -10.0)).norm() < 1e-12);
    }

    #[test]
    fn on_target_formation_commands_pure_circling() {
        // All vehicles on one circle centred at distance ρ: v_k = ω₀ s_k.
        let cfg = FormationConfig::default();
        let ctl = FormationControl::new(&cfg, 3).unwrap();
        let centre = Vec2::new(0.0, 30.0);
        let mut pos = Vec::new();
        let mut vel = Vec::new();
        for k in 0..3 {
            let a = k as f64 * 2.0;
            let offset = Vec2::new(a.cos(), a.sin()) * 10.0;
            pos.push(centre + offset);
            // Counter-clockwise tangent, speed 1.3.
            vel.push(Vec2::new(-offset.y, offset.x) / 10.0 * 1.3);
        }
        let mut centres = vec![Vec2::zeros(); 3];
        let mut v = vec![0.0; 3];
        ctl.course_rate_commands(&pos, &vel, &mut centres, &mut v);
        for k in 0..3 {
            assert!((centres[k] - centre).norm() < 1e-12);
            assert!((v[k] - 0.13).abs() < 1e-12);
        }
        assert!(ctl.lyapunov(&centres) < 1e-20);
    }

    #[test]
    fn direction_rejects_zero() {
        assert!(TurnDirection::try_from(0).is_err());
        assert_eq!(TurnDirection::try_from(-1), Ok(TurnDirection::Clockwise));
    }
}
