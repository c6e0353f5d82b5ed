//! The one action mapping, both ways: an action `a ∈ [−1, 1]^d` (the agent's `float32`) to
//! the physical formation `χ = (ρ, R)` and, with [`TurnChoice::Agent`], the turning
//! direction (the sign of `ω₀`); and back.
//!
//! | `action.turn` | `d` | components | sign of `ω₀` |
//! |---|---|---|---|
//! | `fixed` (default) | 2 | `(ρ, R)` | `control.direction` for the whole episode (default `+1`, counter-clockwise) |
//! | `agent` | 3 | `(ρ, R, turn)` | `+1` (counter-clockwise) when `turn ≥ 0`, `−1` (clockwise) when `turn < 0` |
//!
//! The tie `turn = 0` (and `−0`) is counter-clockwise, the default direction, so an
//! untrained policy that outputs zeros flies what `fixed` flies by default. The sign moves
//! the optimum of the planner's index (README, Fig. 3 notes: with and against the vortex
//! are different sampling paths), which is why an agent may want to choose it.
//!
//! Forward ([`map_action`], [`action_turn`]): every component is first rounded to `f32`,
//! the dtype of the action space (`Box(−1, 1, (d,), float32)`), so an agent's `float32`
//! action and the `float64` of the same value fly the same formation, in Rust and in Python
//! alike; then clipped to `[−1, 1]` (counted) and mapped affinely,
//! `x = lo + (a + 1)/2 · (hi − lo)`; the turn component only by its sign.
//!
//! Backward ([`formation_to_action`]): `a = 2 (x − lo)/(hi − lo) − 1`, clipped, then
//! rounded to `f32`, so a policy's action lies in the action space exactly; the turn
//! component is `±1`.

use super::config::{ActionBounds, TurnChoice};
use crate::error::{Error, Result};
use crate::formation::TurnDirection;

/// Number of action components of the default action, `(ρ, R)`
/// ([`TurnChoice::Fixed`]); see [`ActionBounds::dim`] for the configured one.
pub const ACTION_DIM: usize = 2;

/// Largest number of action components, `(ρ, R, turn)` ([`TurnChoice::Agent`]).
pub const MAX_ACTION_DIM: usize = 3;

/// An action of [`ActionBounds::dim`] components (2 or 3), held without allocation.
/// Dereferences to the slice of its components.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Action {
    values: [f64; MAX_ACTION_DIM],
    dim: usize,
}

impl Action {
    /// The action of the components `values` (at most [`MAX_ACTION_DIM`]; more are an
    /// [`Error::Config`] naming `action`).
    pub fn from_slice(values: &[f64]) -> Result<Self> {
        if values.len() > MAX_ACTION_DIM {
            return Err(Error::config(
                "action",
                format!("{} values", values.len()),
                format!("at most {MAX_ACTION_DIM} values"),
            ));
        }
        let mut out = [0.0; MAX_ACTION_DIM];
        out[..values.len()].copy_from_slice(values);
        Ok(Self { values: out, dim: values.len() })
    }

    /// The components.
    pub fn as_slice(&self) -> &[f64] {
        &self.values[..self.dim]
    }
}

impl From<[f64; 2]> for Action {
    fn from(a: [f64; 2]) -> Self {
        Self { values: [a[0], a[1], 0.0], dim: 2 }
    }
}

impl From<[f64; 3]> for Action {
    fn from(values: [f64; 3]) -> Self {
        Self { values, dim: 3 }
    }
}

impl std::ops::Deref for Action {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        self.as_slice()
    }
}

impl<'a> IntoIterator for &'a Action {
    type Item = &'a f64;
    type IntoIter = std::slice::Iter<'a, f64>;
    fn into_iter(self) -> Self::IntoIter {
        self.as_slice().iter()
    }
}

impl<const N: usize> PartialEq<[f64; N]> for Action {
    fn eq(&self, other: &[f64; N]) -> bool {
        self.as_slice() == other.as_slice()
    }
}

/// Serialised as the sequence of its components (like `[f64; 2]` before the turn option).
impl serde::Serialize for Action {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        self.as_slice().serialize(serializer)
    }
}

/// What the components of an action of `dim` components are, for error messages.
fn components(dim: usize) -> &'static str {
    if dim == 3 { "(rho, radius, turn)" } else { "(rho, radius)" }
}

/// Checks an action without changing any state: [`ActionBounds::dim`] finite components.
pub fn check_action(bounds: &ActionBounds, action: &[f64]) -> Result<()> {
    let d = bounds.dim();
    if action.len() != d {
        return Err(Error::config(
            "action",
            format!("{} values", action.len()),
            format!("exactly {d} values {} (action.turn = {})", components(d), bounds.turn.name()),
        ));
    }
    if let Some(i) = action.iter().position(|a| !a.is_finite()) {
        return Err(Error::Action { env: None, component: i, value: action[i] });
    }
    Ok(())
}

/// The action as the env applies it: each component rounded to `f32` and clipped to
/// `[−1, 1]`; also the number of clipped components.
pub fn quantise_action(action: &[f64]) -> (Action, u32) {
    let mut out = [0.0; MAX_ACTION_DIM];
    let mut clipped = 0;
    for (o, &a) in out.iter_mut().zip(action) {
        let q = f64::from(a as f32);
        let c = q.clamp(-1.0, 1.0);
        clipped += u32::from(c != q);
        *o = c;
    }
    (Action { values: out, dim: action.len().min(MAX_ACTION_DIM) }, clipped)
}

/// The physical formation `(ρ, R)` an action maps to (module docs), and the number of
/// clipped components (the turn component included). `action` must have passed
/// [`check_action`].
pub fn map_action(bounds: &ActionBounds, action: &[f64]) -> ((f64, f64), u32) {
    let (a, clipped) = quantise_action(action);
    let x = |c: f64, [lo, hi]: [f64; 2]| lo + 0.5 * (c + 1.0) * (hi - lo);
    ((x(a.values[0], bounds.rho), x(a.values[1], bounds.radius)), clipped)
}

/// The turning direction an action picks: `None` with [`TurnChoice::Fixed`] (the
/// controller keeps `control.direction`); with [`TurnChoice::Agent`] the sign of the third
/// component rounded to `f32` (module docs: `≥ 0`, `−0` included, is counter-clockwise).
/// `action` must have passed [`check_action`].
pub fn action_turn(bounds: &ActionBounds, action: &[f64]) -> Option<TurnDirection> {
    match bounds.turn {
        TurnChoice::Fixed => None,
        TurnChoice::Agent => Some(if (action[2] as f32) < 0.0 {
            TurnDirection::Clockwise
        } else {
            TurnDirection::CounterClockwise
        }),
    }
}

/// The action for the physical formation `(ρ, R)` flown turning `direction`: `(ρ, R)` in
/// `[−1, 1]`, clipped to the bounds and rounded to `f32` (so it lies in the `float32`
/// action space), and with [`TurnChoice::Agent`] the third component `direction.sign()`
/// (`±1`). With [`TurnChoice::Fixed`] `direction` is not part of the action (the env flies
/// `control.direction`).
pub fn formation_to_action(bounds: &ActionBounds, rho: f64, radius: f64, direction: TurnDirection) -> Action {
    let to_unit = |x: f64, [lo, hi]: [f64; 2]| {
        let a = if hi > lo { (2.0 * (x - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0) } else { 0.0 };
        f64::from(a as f32)
    };
    let (p, r) = (to_unit(rho, bounds.rho), to_unit(radius, bounds.radius));
    match bounds.turn {
        TurnChoice::Fixed => [p, r].into(),
        TurnChoice::Agent => [p, r, direction.sign()].into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turn_component_sign_and_tie() {
        let b = ActionBounds { turn: TurnChoice::Agent, ..ActionBounds::default() };
        let turn = |t: f64| action_turn(&b, &[0.0, 0.0, t]);
        assert_eq!(turn(0.0), Some(TurnDirection::CounterClockwise));
        assert_eq!(turn(-0.0), Some(TurnDirection::CounterClockwise));
        assert_eq!(turn(1e-3), Some(TurnDirection::CounterClockwise));
        assert_eq!(turn(-1e-3), Some(TurnDirection::Clockwise));
        assert_eq!(turn(-7.0), Some(TurnDirection::Clockwise));
        // Below f32's smallest subnormal the f32 rounding gives −0: counter-clockwise.
        assert_eq!(turn(-1e-50), Some(TurnDirection::CounterClockwise));
        assert_eq!(action_turn(&ActionBounds::default(), &[0.0, 0.0]), None);
    }

    #[test]
    fn formation_to_action_has_the_configured_dim() {
        let fixed = ActionBounds::default();
        let agent = ActionBounds { turn: TurnChoice::Agent, ..fixed };
        let a = formation_to_action(&fixed, 40.0, 5.0, TurnDirection::Clockwise);
        assert_eq!(a, [0.0, -1.0]);
        let a = formation_to_action(&agent, 40.0, 5.0, TurnDirection::Clockwise);
        assert_eq!(a, [0.0, -1.0, -1.0]);
        assert_eq!(action_turn(&agent, &a), Some(TurnDirection::Clockwise));
        assert!(check_action(&agent, &a).is_ok());
        let e = check_action(&agent, &[0.0, 0.0]).unwrap_err().to_string();
        assert!(e.contains("action") && e.contains("exactly 3 values") && e.contains("agent"), "{e}");
    }
}
