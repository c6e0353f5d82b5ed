//! The one action mapping, both ways: an action `a ∈ [−1, 1]²` (the agent's `float32`) to
//! the physical formation `χ = (ρ, R)`, and back.
//!
//! Forward ([`map_action`]): every component is first rounded to `f32`, the dtype of the
//! action space (`Box(−1, 1, (2,), float32)`), so an agent's `float32` action and the
//! `float64` of the same value fly the same formation, in Rust and in Python alike; then
//! clipped to `[−1, 1]` (counted) and mapped affinely,
//! `x = lo + (a + 1)/2 · (hi − lo)`.
//!
//! Backward ([`formation_to_action`]): `a = 2 (x − lo)/(hi − lo) − 1`, clipped, then
//! rounded to `f32`, so a policy's action lies in the action space exactly.

use super::config::ActionBounds;
use crate::error::{Error, Result};

/// Number of action components: `(ρ, R)`.
pub const ACTION_DIM: usize = 2;

/// Checks an action without changing any state: two finite components.
pub fn check_action(action: &[f64]) -> Result<()> {
    if action.len() != ACTION_DIM {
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

/// The action as the env applies it: each component rounded to `f32` and clipped to
/// `[−1, 1]`; also the number of clipped components.
pub fn quantise_action(action: &[f64]) -> ([f64; ACTION_DIM], u32) {
    let mut out = [0.0; ACTION_DIM];
    let mut clipped = 0;
    for (o, &a) in out.iter_mut().zip(action) {
        let q = f64::from(a as f32);
        let c = q.clamp(-1.0, 1.0);
        clipped += u32::from(c != q);
        *o = c;
    }
    (out, clipped)
}

/// The physical formation `(ρ, R)` an action maps to (module docs), and the number of
/// clipped components. `action` must have passed [`check_action`].
pub fn map_action(bounds: &ActionBounds, action: &[f64]) -> ((f64, f64), u32) {
    let (a, clipped) = quantise_action(action);
    let x = |c: f64, [lo, hi]: [f64; 2]| lo + 0.5 * (c + 1.0) * (hi - lo);
    ((x(a[0], bounds.rho), x(a[1], bounds.radius)), clipped)
}

/// The action in `[−1, 1]²` for the physical formation `(ρ, R)`, clipped to the bounds and
/// rounded to `f32` (so it lies in the `float32` action space).
pub fn formation_to_action(bounds: &ActionBounds, rho: f64, radius: f64) -> [f64; ACTION_DIM] {
    let to_unit = |x: f64, [lo, hi]: [f64; 2]| {
        let a = if hi > lo { (2.0 * (x - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0) } else { 0.0 };
        f64::from(a as f32)
    };
    [to_unit(rho, bounds.rho), to_unit(radius, bounds.radius)]
}
