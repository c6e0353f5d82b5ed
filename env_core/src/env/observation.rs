//! The one observation layout: `11 + 4N + d` values (`d` the action dimension: `13 + 4N`
//! by default), `f32` at the boundary (module table of [`crate::env`]). [`ObsLayout`] names every index range; [`ObsLayout::bounds`] and
//! [`ObsLayout::write`] are the only code that knows the order.

use crate::filter::PosteriorSummary;
use crate::vehicle::VehicleState;
use std::ops::Range;

/// Index ranges of the observation vector for `N` vehicles and actions of `d` components.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ObsLayout {
    n_vehicles: usize,
    action_dim: usize,
}

impl ObsLayout {
    /// MAP `(r̂_max, v̂_max, μ̂)`, normalised by the grid box, in `[0, 1]`.
    pub const MAP: Range<usize> = 0..3;
    /// Posterior mean, normalised likewise, in `[0, 1]`.
    pub const MEAN: Range<usize> = 3..6;
    /// Posterior standard deviation / grid span, in `[0, 0.5]`.
    pub const STD: Range<usize> = 6..9;
    /// Posterior entropy / `ln(grid size)`, in `[0, 1]`.
    pub const ENTROPY: usize = 9;
    /// First index of the vehicles' block (4 values per vehicle).
    pub const VEHICLES: usize = 10;

    /// The layout for `n_vehicles` vehicles and the default action `(ρ, R)` (`d = 2`).
    pub const fn new(n_vehicles: usize) -> Self {
        Self::with_action_dim(n_vehicles, super::action::ACTION_DIM)
    }

    /// The layout for `n_vehicles` vehicles and actions of `action_dim` components (2, or 3
    /// when the agent picks the turning direction: the previous action has `d` entries).
    pub const fn with_action_dim(n_vehicles: usize, action_dim: usize) -> Self {
        Self { n_vehicles, action_dim }
    }

    /// Length of the vector, `11 + 4N + d` (`13 + 4N` for `d = 2`).
    pub const fn dim(&self) -> usize {
        11 + 4 * self.n_vehicles + self.action_dim
    }

    /// Vehicle `k`: `x/L`, `y/L` (clipped to `±pos_clip`), `cos γ`, `sin γ`.
    pub const fn vehicle(&self, k: usize) -> Range<usize> {
        Self::VEHICLES + 4 * k..Self::VEHICLES + 4 * k + 4
    }

    /// The previous action (0 after reset; applied: rounded to `f32`, clipped), in
    /// `[−1, 1]`: `d` entries.
    pub const fn prev_action(&self) -> Range<usize> {
        10 + 4 * self.n_vehicles..10 + 4 * self.n_vehicles + self.action_dim
    }

    /// The fraction of the mission elapsed, `t / T_final`, in `[0, 1]`.
    pub const fn time(&self) -> usize {
        10 + 4 * self.n_vehicles + self.action_dim
    }

    /// Lower and upper bound of every entry (`position_clip` bounds the scaled positions).
    pub fn bounds(&self, position_clip: f64) -> (Vec<f32>, Vec<f32>) {
        let d = self.dim();
        let (mut lo, mut hi) = (vec![0.0_f32; d], vec![1.0_f32; d]);
        hi[Self::STD].fill(0.5);
        let clip = position_clip as f32;
        for k in 0..self.n_vehicles {
            let v = self.vehicle(k);
            lo[v.start..v.start + 2].fill(-clip);
            hi[v.start..v.start + 2].fill(clip);
            lo[v.start + 2..v.end].fill(-1.0);
        }
        lo[self.prev_action()].fill(-1.0);
        (lo, hi)
    }

    /// Writes the observation into `obs` (length [`ObsLayout::dim`]).
    pub fn write(&self, src: &ObsSource<'_>, obs: &mut [f32]) {
        let unit = |x: f64| x.clamp(0.0, 1.0) as f32;
        let s = src.summary;
        for d in 0..3.min(src.lo.len()) {
            // The estimate the controller flies on: the MAP, or the random initial draw
            // before the first measurement.
            obs[Self::MAP.start + d] = unit((src.map[d] - src.lo[d]) / src.span[d]);
            obs[Self::MEAN.start + d] = unit((s.mean[d] - src.lo[d]) / src.span[d]);
            obs[Self::STD.start + d] = (s.std_dev[d] / src.span[d]).clamp(0.0, 0.5) as f32;
        }
        obs[Self::ENTROPY] = unit(s.entropy / src.max_entropy.max(f64::MIN_POSITIVE));
        let (scale, clip) = (src.position_scale, src.position_clip);
        for (k, (st, course)) in src.states.iter().zip(src.courses).enumerate() {
            let base = self.vehicle(k).start;
            obs[base] = (st.x / scale).clamp(-clip, clip) as f32;
            obs[base + 1] = (st.y / scale).clamp(-clip, clip) as f32;
            obs[base + 2] = course[0].clamp(-1.0, 1.0) as f32;
            obs[base + 3] = course[1].clamp(-1.0, 1.0) as f32;
        }
        for (o, &a) in obs[self.prev_action()].iter_mut().zip(src.prev_action) {
            *o = a as f32;
        }
        obs[self.time()] = unit(src.time_fraction);
    }
}

/// What [`ObsLayout::write`] reads.
#[derive(Clone, Copy, Debug)]
pub struct ObsSource<'a> {
    /// The estimate the controller flies on.
    pub map: &'a [f64],
    /// The posterior summary of the last reset or step.
    pub summary: &'a PosteriorSummary,
    /// Grid box lower corner and span of each parameter.
    pub lo: &'a [f64],
    /// See `lo`.
    pub span: &'a [f64],
    /// `ln(grid size)`.
    pub max_entropy: f64,
    /// Vehicle states.
    pub states: &'a [VehicleState],
    /// Inertial course `(cos γ, sin γ)` of each vehicle (11).
    pub courses: &'a [[f64; 2]],
    /// Length dividing positions, and the bound of the scaled positions.
    pub position_scale: f64,
    /// See `position_scale`.
    pub position_clip: f64,
    /// The previous action, clipped (its [`ObsLayout::prev_action`] entries).
    pub prev_action: &'a [f64],
    /// `t / T_final`.
    pub time_fraction: f64,
}
