//! The decision segment: the one loop that flies a formation for `T_opt`, used by
//! [`Env::step`](super::Env::step) and by the segment benchmark (`examples/bench_segment.rs`).
//!
//! Every `dt` ([`fly_segment`]):
//! 1. one RK4 step of the closed loop (1), the controller (33) on the current estimate;
//! 2. noisy measurements `α̃_k = f(r_k; Ω) + σ ⊙ η_k`, `η_k ~ N(0, I)` (two deviates per
//!    vehicle, x then y, from the [`Noise`] source);
//! 3. the grid filter update (23)-(25);
//! 4. the new MAP `Ω̂` becomes the controller's estimate.

use crate::closed_loop::ClosedLoop;
use crate::error::{Error, Result};
use crate::filter::GridFilter;
use crate::flow::{AnyFlow, Vec2};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;

/// A source of standard normal deviates.
pub trait Noise {
    /// The next deviate.
    fn next_normal(&mut self) -> f64;
}

impl Noise for crate::Rng {
    #[inline]
    fn next_normal(&mut self) -> f64 {
        standard_normal(self)
    }
}

/// A standard normal deviate: `rand_distr`'s ziggurat [`StandardNormal`] (one `u64` from
/// `rng` per deviate nearly always; `exp`/`ln` only in the rare wedge and tail cases), the
/// same stream for the x and y components. Deterministic for a seeded `rng` (the ziggurat
/// tables are constants; its rare `exp`/`ln` come from the pure-Rust `libm`).
///
/// (Until the Speed change this was Box–Muller with the second deviate discarded: two
/// uniforms, `ln`, `sqrt` and `cos` per deviate; rollouts changed once then.)
#[inline]
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    rng.sample(StandardNormal)
}

/// Working memory of a segment, sized once for `N` vehicles (no allocation per step).
#[derive(Clone, Debug)]
pub struct SegmentBuffers {
    /// Vehicle positions after the step.
    pub positions: Vec<Vec2>,
    /// Noisy measurements `α̃`, `x, y` per vehicle.
    pub measurements: Vec<f64>,
    /// The standard normal deviates of the step, `x, y` per vehicle.
    pub deviates: Vec<f64>,
    /// The MAP `Ω̂` after the step.
    pub map: Vec<f64>,
    /// Test hook (feature `fault-injection`): the step of the next segment whose first
    /// measurement is made NaN (then cleared).
    #[cfg(feature = "fault-injection")]
    pub fault_at: Option<usize>,
}

impl SegmentBuffers {
    /// Buffers for `n` vehicles and a model of `m` parameters, the estimate set to `map`.
    pub fn new(n: usize, map: Vec<f64>) -> Self {
        Self {
            positions: vec![Vec2::zeros(); n],
            measurements: vec![0.0; 2 * n],
            deviates: vec![0.0; 2 * n],
            map,
            #[cfg(feature = "fault-injection")]
            fault_at: None,
        }
    }
}

/// What [`fly_segment`] hands its observer after every step.
#[derive(Clone, Copy, Debug)]
pub struct SegmentStep<'a> {
    /// Index of the step in the segment (0-based).
    pub step: usize,
    /// The closed loop after the step (its estimate already the new MAP).
    pub sim: &'a ClosedLoop<AnyFlow>,
    /// The deviates drawn in the step.
    pub deviates: &'a [f64],
    /// Flat grid index of the new MAP.
    pub map_index: usize,
}

/// Flies `steps` dt steps of the current formation (module docs), calling `observe` after
/// each. The noise is `σ = sigma` per axis.
///
/// Errors: a non-finite vehicle state or measurement stops the segment at the step where it
/// happened, with an [`Error::Numerical`] whose `needs_reset` is set: the loop and the
/// filter are then part-way through the segment.
pub fn fly_segment<N: Noise + ?Sized>(
    sim: &mut ClosedLoop<AnyFlow>,
    filter: &mut GridFilter,
    sigma: [f64; 2],
    steps: usize,
    noise: &mut N,
    buf: &mut SegmentBuffers,
    mut observe: impl FnMut(SegmentStep<'_>),
) -> Result<()> {
    for step in 0..steps {
        sim.step();
        sim.measure_true_flow(&mut buf.measurements);
        for (k, s) in sim.states().iter().enumerate() {
            buf.positions[k] = s.position();
            let (ex, ey) = (noise.next_normal(), noise.next_normal());
            buf.deviates[2 * k] = ex;
            buf.deviates[2 * k + 1] = ey;
            buf.measurements[2 * k] += sigma[0] * ex;
            buf.measurements[2 * k + 1] += sigma[1] * ey;
        }
        #[cfg(feature = "fault-injection")]
        if buf.fault_at == Some(step) {
            buf.fault_at = None;
            buf.measurements[0] = f64::NAN;
        }
        let t = sim.time();
        let at = |what: &str| format!("{what} at step {step} of the segment (t = {t})");
        filter
            .update(&buf.positions, &buf.measurements)
            .map_err(|e| Error::numerical(at("filter update"), e, true))?;
        let map_index = filter.map_index();
        filter.node_into(map_index, &mut buf.map);
        sim.set_estimate(&buf.map).map_err(|e| Error::numerical(at("estimate hand-off"), e, true))?;
        observe(SegmentStep { step, sim, deviates: &buf.deviates, map_index });
    }
    Ok(())
}
