//! The amplitude path of eq. (25): the exact two-accumulator update for flows linear in one
//! amplitude parameter, and its shape kernels.
//!
//! For `f(r; Ω) = v · g(r; Ω')` (`v = Ω_a`, [`FlowModel::amplitude_index`], `Ω'` the other
//! parameters) the log posterior of eq. (25) is a quadratic in `v`,
//!
//! ```text
//! L(Ω', v) = −½ v² A(Ω') + v B(Ω') − ½ C,
//! A = Σ gᵀ Σ⁻¹ g,   B = Σ gᵀ Σ⁻¹ α̃,   C = Σ α̃ᵀ Σ⁻¹ α̃,
//! ```
//!
//! summed over every measurement so far: the same sum of log-likelihoods (24) as the
//! generic path, not an approximation. Only `A` and `B` are kept, over the grid of `Ω'`
//! (without the amplitude axis), and the scalar `C`. How `g` is obtained is the
//! [`Kernel`]: the factored Rankine kernel ([`RankineKernel`]) when the flow offers it
//! ([`FlowModel::amplitude_kernel`]), else `g = f(r; Ω' with Ω_a = 1)` from
//! [`FlowModel::velocity`] ([`shape_update`]).

use super::grid::{GridAxis, stride, unravel_iter};
use super::map_search::{Dormancy, RowHint, SkipTest};
use super::rankine_kernel::RankineKernel;
use super::{FilterConfig, TwoLevel, clamp_log};
use crate::flow::{AmplitudeKernel, FlowModel, RankineVortex, Vec2};

/// Log posterior of the amplitude path at amplitude `v`, from the accumulators `a`, `b`
/// and half the measurement-only sum `half_c = ½ Σ α̃ᵀ Σ⁻¹ α̃`: eq. (25) as
/// `−½ v² A + v B − ½ C`, the same sum of log-likelihoods as the generic path. The single
/// formula used for the materialised log posterior and the MAP search alike, so both agree
/// bit for bit.
#[inline(always)]
pub(super) fn amp_log(v: f64, a: f64, b: f64, half_c: f64) -> f64 {
    clamp_log(v * b - 0.5 * (v * v) * a - half_c)
}

/// Shape kernel of the amplitude path: how `g(r; Ω')` is obtained.
#[derive(Clone, Debug)]
pub(super) enum Kernel {
    /// The Rankine vortex, eqs. (7)-(8): `g = h t̂`, `h` from the radial profile, factored
    /// (see [`RankineKernel`]). Chosen when the flow offers
    /// [`AmplitudeKernel::Rankine`] and its amplitude is `v_max`.
    Rankine(Box<RankineKernel>),
    /// Any amplitude model: `g = f(r; Ω' with Ω_a = 1)` from [`FlowModel::velocity`].
    Shape,
}

/// State of the amplitude path (boxed in the filter's core: much larger than the generic
/// state).
#[derive(Clone, Debug)]
pub(super) struct AmpCore {
    /// Index `a` of the amplitude parameter.
    pub(super) axis: usize,
    /// `Π_{d<a} n_d`.
    pub(super) outer: usize,
    /// `Π_{d>a} n_d`.
    pub(super) inner: usize,
    /// The grid's shape with `n_a` replaced by 1: the shape of the grid of `Ω'`, whose
    /// flat indices number the accumulators (row-major, as the full grid).
    pub(super) reduced_shape: Vec<usize>,
    /// Accumulator `A(Ω') = Σ gᵀ Σ⁻¹ g`, over the grid without the amplitude axis.
    pub(super) a: TwoLevel,
    /// Accumulator `B(Ω') = Σ gᵀ Σ⁻¹ α̃`.
    pub(super) b: TwoLevel,
    /// `C = Σ α̃ᵀ Σ⁻¹ α̃` (the same at every node), as `[total, block]`.
    pub(super) c: [f64; 2],
    /// Spacing `dv` of the amplitude nodes (0 for a single node).
    pub(super) dv: f64,
    /// Whether the windowed MAP search is safe on this amplitude axis (uniform enough,
    /// more than 5 nodes).
    pub(super) window_ok: bool,
    /// `max |v|` over the amplitude nodes.
    pub(super) v_abs_max: f64,
    /// The row of `Ω'` of the last MAP found: where the next MAP search starts.
    pub(super) map_row: RowHint,
    /// The chunks of rows the MAP search may leave unread (Rankine kernel only).
    pub(super) dormancy: Dormancy,
    /// How `g` is computed.
    pub(super) kernel: Kernel,
}

impl AmpCore {
    /// The state of the uniform prior for `model` with amplitude parameter `axis`, on the
    /// grid of `config` (`shape`, per-axis `nodes`).
    pub(super) fn new(
        model: &dyn FlowModel,
        config: &FilterConfig,
        shape: &[usize],
        nodes: &[Vec<f64>],
        axis: usize,
    ) -> Self {
        let outer: usize = shape[..axis].iter().product();
        let inner = stride(shape, axis);
        let mut reduced_shape = shape.to_vec();
        reduced_shape[axis] = 1;
        let amp: &GridAxis = &config.grid.axes[axis];
        let v_abs_max = amp.lower.abs().max(amp.upper.abs());
        let dv = amp.step();
        let window_ok = amp.n > 5 && dv > 0.0 && 400.0 * f64::EPSILON * v_abs_max < dv;
        let kernel = match model.amplitude_kernel() {
            Some(AmplitudeKernel::Rankine) if axis == RankineVortex::V_MAX => {
                let mu = &config.grid.axes[RankineVortex::MU];
                Kernel::Rankine(Box::new(RankineKernel::new(&nodes[RankineVortex::R_MAX], mu)))
            }
            _ => Kernel::Shape,
        };
        // The bound behind dormant chunks needs `h ≤ 1`: the Rankine profile with `μ ≥ 0`.
        let dormancy = Dormancy::new(outer * inner, v_abs_max, matches!(kernel, Kernel::Rankine(_)));
        Self {
            axis,
            outer,
            inner,
            reduced_shape,
            a: TwoLevel::new(outer * inner),
            b: TwoLevel::new(outer * inner),
            c: [0.0; 2],
            dv,
            window_ok,
            v_abs_max,
            map_row: RowHint::default(),
            dormancy,
            kernel,
        }
    }

    /// Back to the uniform prior: `A = B = C = 0`.
    pub(super) fn clear(&mut self) {
        self.a.clear();
        self.b.clear();
        self.c = [0.0; 2];
        self.dormancy.clear();
    }

    /// Eq. (25) on the accumulators: `C += Σ α̃ᵀ Σ⁻¹ α̃`, and `A`, `B` by the kernel, for
    /// one measurement step (inputs already checked). `omega` is scratch (`M` entries).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn update(
        &mut self,
        model: &dyn FlowModel,
        nodes: &[Vec<f64>],
        omega: &mut [f64],
        ivx: f64,
        ivy: f64,
        positions: &[Vec2],
        measurements: &[f64],
    ) {
        self.c[1] += measurements.chunks_exact(2).map(|m| m[0] * m[0] * ivx + m[1] * m[1] * ivy).sum::<f64>();
        match &mut self.kernel {
            Kernel::Rankine(k) => {
                k.update(&mut self.a.block, &mut self.b.block, ivx, ivy, positions, measurements)
            }
            Kernel::Shape => shape_update(
                model,
                &self.reduced_shape,
                nodes,
                self.axis,
                omega,
                &mut self.a.block,
                &mut self.b.block,
                ivx,
                ivy,
                positions,
                measurements,
            ),
        }
        let half_c = self.half_c();
        self.dormancy.record(measurements, ivx, ivy, half_c);
    }

    /// Folds the block sums of `A`, `B`, `C` into their totals ([`TwoLevel::fold`]).
    pub(super) fn fold(&mut self) {
        self.a.fold(|x| x);
        self.b.fold(|x| x);
        self.c = [self.c[0] + self.c[1], 0.0];
    }

    /// `½ C`, the measurement-only term of eq. (25) in this path.
    #[inline]
    pub(super) fn half_c(&self) -> f64 {
        0.5 * (self.c[0] + self.c[1])
    }

    /// The unnormalised log posterior of every node of the full grid (row-major) into
    /// `out`, by [`amp_log`] at the amplitude nodes `v`.
    pub(super) fn raw_log_posterior_into(&self, v: &[f64], out: &mut [f64]) {
        let nv = v.len();
        let half_c = self.half_c();
        for o in 0..self.outer {
            for (iv, &vv) in v.iter().enumerate() {
                let dst = &mut out[(o * nv + iv) * self.inner..(o * nv + iv + 1) * self.inner];
                for (i, d) in dst.iter_mut().enumerate() {
                    let j = o * self.inner + i;
                    *d = amp_log(vv, self.a.get(j), self.b.get(j), half_c);
                }
            }
        }
    }
}

/// Amplitude path for any amplitude model, eq. (25) with `g = f(r; Ω' with Ω_a = 1)`:
/// `A += gᵀ Σ⁻¹ g`, `B += gᵀ Σ⁻¹ α̃` at every node `j` of the grid of `Ω'`
/// (`reduced_shape`: the grid's shape with `n_a = 1`), `O(Π_{i≠a} nᵢ · N)` per update.
impl AmpCore {
    /// The summary's pass over the grid: `e = exp(L − max)` of every node into `out` (flat
    /// grid order) and `(Σ e, Σ e (L − max))` summed in flat order, `max` the largest
    /// (clamped) log posterior (the MAP node's value).
    ///
    /// A row of `Ω'` whose every computed value lies below `t = max − 1000` (the MAP
    /// search's [`SkipTest`], which bounds the computed values of a row by its peak) has
    /// `L − max < −800` at every node, where [`exp_rel`](super::exp_rel) gives exactly 0:
    /// its nodes are written as 0 without evaluation. Adding those zeros leaves both sums
    /// unchanged, so the result is bit-identical to the full pass. No skip when `max` is
    /// so large that `max − t` is not about 1000 (then every row is evaluated).
    ///
    /// `zero[o]` is set when the whole span `o` of the outer axes (`n_a · inner`
    /// consecutive nodes) was written as 0 that way, so that the summary can skip it.
    pub(super) fn exp_mass_into(
        &self,
        v: &[f64],
        max: f64,
        out: &mut [f64],
        zero: &mut Vec<bool>,
    ) -> (f64, f64) {
        zero.clear();
        zero.resize(self.outer, false);
        let nv = v.len();
        let inner = self.inner;
        let half_c = self.half_c();
        let t = max - 1000.0;
        let test = (max - t >= 800.0).then(|| SkipTest::new(t, half_c, self.v_abs_max));
        let mut live = vec![true; inner];
        let (mut sum, mut weighted) = (0.0, 0.0);
        for o in 0..self.outer {
            let mut any = false;
            for (i, l) in live.iter_mut().enumerate() {
                let j = o * inner + i;
                *l = test.is_none_or(|t| !t.skips(self.a.get(j), self.b.get(j)));
                any |= *l;
            }
            let block = &mut out[o * nv * inner..(o + 1) * nv * inner];
            if !any {
                block.fill(0.0);
                zero[o] = true;
                continue;
            }
            for (iv, &vv) in v.iter().enumerate() {
                let dst = &mut block[iv * inner..(iv + 1) * inner];
                for (i, d) in dst.iter_mut().enumerate() {
                    if !live[i] {
                        *d = 0.0;
                        continue;
                    }
                    let j = o * inner + i;
                    let diff = amp_log(vv, self.a.get(j), self.b.get(j), half_c) - max;
                    let e = super::exp_rel(diff);
                    sum += e;
                    weighted += e * diff;
                    *d = e;
                }
            }
        }
        (sum, weighted)
    }
}

#[allow(clippy::too_many_arguments)]
pub(super) fn shape_update(
    model: &dyn FlowModel,
    reduced_shape: &[usize],
    nodes: &[Vec<f64>],
    axis: usize,
    omega: &mut [f64],
    a: &mut [f64],
    b: &mut [f64],
    ivx: f64,
    ivy: f64,
    positions: &[Vec2],
    measurements: &[f64],
) {
    omega[axis] = 1.0;
    for (j, (aj, bj)) in a.iter_mut().zip(b.iter_mut()).enumerate() {
        for (d, i) in unravel_iter(j, reduced_shape) {
            if d != axis {
                omega[d] = nodes[d][i];
            }
        }
        for (p, m) in positions.iter().zip(measurements.chunks_exact(2)) {
            let g = model.velocity(omega, *p);
            *aj += g.x * g.x * ivx + g.y * g.y * ivy;
            *bj += g.x * m[0] * ivx + g.y * m[1] * ivy;
        }
    }
}
