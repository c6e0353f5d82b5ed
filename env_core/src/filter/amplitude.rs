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
use super::{FilterConfig, LOG_CEIL, LOG_FLOOR, TwoLevel, clamp_log};
use crate::flow::{AmplitudeKernel, FlowModel, RankineVortex, Vec2};
use crate::lanes::{Lanes, Mask, Real, SimdKernel, exp, with_simd};

/// Log posterior of the amplitude path at amplitude `v`, from the accumulators `a`, `b`
/// and half the measurement-only sum `half_c = ½ Σ α̃ᵀ Σ⁻¹ α̃`: eq. (25) as
/// `−½ v² A + v B − ½ C`, the same sum of log-likelihoods as the generic path. The single
/// formula used for the materialised log posterior and the MAP search alike, so both agree
/// bit for bit.
#[cfg_attr(not(debug_assertions), inline(always))]
pub(super) fn amp_log(v: f64, a: f64, b: f64, half_c: f64) -> f64 {
    clamp_log(v * b - 0.5 * (v * v) * a - half_c)
}

/// [`amp_log`] lane by lane: the same operations in the same order, and the clamp by
/// selects (NaN to the floor), so every lane carries [`amp_log`]'s bits.
#[cfg_attr(not(debug_assertions), inline(always))]
pub(super) fn amp_log_lanes<T: Real>(v: T, a: T, b: T, half_c: T) -> T {
    let x = v * b - T::splat(0.5) * (v * v) * a - half_c;
    let x = T::select(T::less_eq(T::splat(LOG_FLOOR), x), x, T::splat(LOG_FLOOR));
    T::select(T::less_eq(x, T::splat(LOG_CEIL)), x, T::splat(LOG_CEIL))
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
    /// The MAP's log posterior at the last fold (NaN before the first): how fast the best
    /// value falls ([`AmpCore::choose_frozen`]).
    fold_top: f64,
    /// No update since the prior ([`AmpCore::is_flat`]).
    pub(super) prior: bool,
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
            fold_top: f64::NAN,
            prior: true,
        }
    }

    /// Back to the uniform prior: `A = B = C = 0`.
    pub(super) fn clear(&mut self) {
        self.a.clear();
        self.b.clear();
        self.c = [0.0; 2];
        self.dormancy.clear();
        self.fold_top = f64::NAN;
        self.prior = true;
        if let Kernel::Rankine(k) = &mut self.kernel {
            k.clear();
        }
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
                k.update(&mut self.a.block, &mut self.b.block, ivx, ivy, positions, measurements);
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
        self.prior = false;
    }

    /// Folds the block sums of `A`, `B`, `C` into their totals ([`TwoLevel::fold`]), the
    /// kernel's deferred sums first added to the blocks; then chooses the rows the kernel
    /// defers next ([`AmpCore::choose_frozen`]; `v` = the amplitude nodes).
    pub(super) fn fold(&mut self, v: &[f64]) {
        if let Kernel::Rankine(k) = &mut self.kernel {
            k.flush(&mut self.a.block, &mut self.b.block);
        }
        self.a.fold(|x| x);
        self.b.fold(|x| x);
        self.c = [self.c[0] + self.c[1], 0.0];
        self.choose_frozen(v);
    }

    /// The rows of `r_max` whose updates the Rankine kernel defers until the next fold
    /// ([`RankineKernel::freeze`]): those where every node's peak `B²/2A − ½C` lies below
    /// the MAP's value by more than twice what that value fell over the last block, plus 1
    /// — rows the MAP search is unlikely to read before the next fold. A function of the
    /// accumulators alone (the MAP does not depend on where its search starts), never of
    /// what was read, so the accumulators' bits stay a function of the update sequence.
    /// Only a choice of work: any choice gives the same posterior up to rounding.
    fn choose_frozen(&mut self, v: &[f64]) {
        if !matches!(self.kernel, Kernel::Rankine(_)) {
            return;
        }
        let (map, nv, inner, half_c) = (self.map_index(v), v.len(), self.inner, self.half_c());
        let (a, b) = self.sums((map / inner / nv) * inner + map % inner);
        let best = amp_log(v[(map / inner) % nv], a, b, half_c);
        let margin = 2.0 * (self.fold_top - best) + 1.0;
        self.fold_top = best;
        // Every node of row `o` below: `a > 0` and `b² < 2a (best − margin + ½C)`.
        let t2 = 2.0 * ((best - margin) + half_c);
        let ok = best > LOG_FLOOR && t2.is_finite() && margin.is_finite() && margin >= 0.0;
        let (at, bt) = (&self.a.total, &self.b.total);
        let Kernel::Rankine(k) = &mut self.kernel else { return };
        k.freeze(|o| {
            ok && (o * inner..(o + 1) * inner)
                .fold(true, |f, j| f & (at[j] > 0.0) & (bt[j] * bt[j] < at[j] * t2))
        });
    }

    /// The accumulators `(A, B)` of node `j` of the grid of `Ω'`: `total + block`, plus what
    /// the kernel holds deferred for the node ([`RankineKernel::pending`]) — the value every
    /// reader uses.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(super) fn sums(&self, j: usize) -> (f64, f64) {
        let (at, ab, bt, bb) = (self.a.total[j], self.a.block[j], self.b.total[j], self.b.block[j]);
        match &self.kernel {
            Kernel::Rankine(k) => match k.pending(j) {
                Some((pa, pb)) => (at + (ab + pa), bt + (bb + pb)),
                None => (at + ab, bt + bb),
            },
            Kernel::Shape => (at + ab, bt + bb),
        }
    }

    /// Whether the kernel holds deferred sums for some row of chunk `chunk` of the MAP
    /// search ([`SKIP_CHUNK`](super::map_search::SKIP_CHUNK) rows of `Ω'`).
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(super) fn chunk_deferred(&self, chunk: usize) -> bool {
        match &self.kernel {
            Kernel::Rankine(k) => k.chunk_pending(chunk),
            Kernel::Shape => false,
        }
    }

    /// Whether the state is the prior (no update since [`AmpCore::new`] or
    /// [`AmpCore::clear`]): every accumulator 0, `L = −½C` at every node, the posterior
    /// uniform. Only on amplitude axes where `v²` is finite (else `½v²·0` is NaN at the
    /// largest nodes, which the clamp sends to the floor: not uniform).
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(super) fn is_flat(&self) -> bool {
        self.prior && (self.v_abs_max * self.v_abs_max).is_finite()
    }

    /// [`AmpCore::sums`] of the nodes `lo..lo + out_a.len()` into `out_a`, `out_b`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(super) fn fill_sums(&self, lo: usize, out_a: &mut [f64], out_b: &mut [f64]) {
        match &self.kernel {
            Kernel::Rankine(k) => k.fill_sums(&self.a, &self.b, lo, out_a, out_b),
            Kernel::Shape => {
                let hi = lo + out_a.len();
                let (at, ab) = (&self.a.total[lo..hi], &self.a.block[lo..hi]);
                let (bt, bb) = (&self.b.total[lo..hi], &self.b.block[lo..hi]);
                for i in 0..out_a.len() {
                    out_a[i] = at[i] + ab[i];
                    out_b[i] = bt[i] + bb[i];
                }
            }
        }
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
        // The accumulators of 32 inner nodes at a time (no allocation).
        const SPAN: usize = 32;
        let (mut a, mut b) = ([0.0; SPAN], [0.0; SPAN]);
        for o in 0..self.outer {
            for i0 in (0..self.inner).step_by(SPAN) {
                let len = (self.inner - i0).min(SPAN);
                self.fill_sums(o * self.inner + i0, &mut a[..len], &mut b[..len]);
                for (iv, &vv) in v.iter().enumerate() {
                    let row = (o * nv + iv) * self.inner + i0;
                    for ((d, &aj), &bj) in out[row..row + len].iter_mut().zip(&a).zip(&b) {
                        *d = amp_log(vv, aj, bj, half_c);
                    }
                }
            }
        }
    }
}

/// The posterior mass of the amplitude path summed the ways the summary needs it
/// ([`AmpCore::mass_sums`]): `e = exp(L − max)` over every node, by span of the outer axes,
/// by amplitude node and by index of the inner axes.
#[derive(Clone, Debug, Default)]
pub(super) struct MassSums {
    /// `Σ e` over each span `o` of the outer axes (the `n_a · inner` nodes of `o`).
    pub(super) outer: Vec<f64>,
    /// `Σ e` at each amplitude node.
    pub(super) amp: Vec<f64>,
    /// `Σ e` at each flat index of the inner axes.
    pub(super) inner: Vec<f64>,
    /// `S = Σ e` (the sum of `outer`, in order).
    pub(super) sum: f64,
    /// `T = Σ e (L − max)`.
    pub(super) weighted: f64,
}

/// Lanes of the summary's mass pass.
const MASS_LANES: usize = 4;
type MassLanes = Lanes<MASS_LANES>;

/// [`AmpCore::mass_sums`] as a [`SimdKernel`].
struct MassPass<'a> {
    core: &'a AmpCore,
    v: &'a [f64],
    max: f64,
}

impl SimdKernel for MassPass<'_> {
    type Output = MassSums;
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn run(self) -> MassSums {
        self.core.mass_sums_here(self.v, self.max)
    }
}

/// The lanes of `x` added in lane order.
#[cfg_attr(not(debug_assertions), inline(always))]
fn lane_sum<const W: usize>(x: Lanes<W>) -> f64 {
    x.0.iter().fold(0.0, |s, &e| s + e)
}

impl AmpCore {
    /// The summary's pass over the grid (no grid-sized buffer): the mass
    /// `e = exp(L − max)` of every node, `L` by [`amp_log`] at the amplitude nodes `v` and
    /// `max` the largest (clamped) log posterior (the MAP node's value), summed as
    /// [`MassSums`] says.
    ///
    /// `e` is [`lanes::exp`](crate::lanes::exp) (within 1 ulp of libm's) where
    /// `L − max ≥ −708`, and exactly 0 below (mass under `e⁻⁷⁰⁸ ≈ 3·10⁻³⁰⁸` of the MAP
    /// node's). Evaluated [`MASS_LANES`] nodes of the inner axes at a time, compiled for
    /// AVX2 where available (the same bits: [`with_simd`]); each sum is accumulated in a
    /// fixed order (lanes, then lanes in order), so the result does not depend on the
    /// instruction set. Nodes of zero mass add exact zeros, which leave every sum
    /// unchanged, so their work is skipped: a row of `Ω'` whose every computed value lies
    /// below `max − 1000` (the MAP search's [`SkipTest`]) is not evaluated, nor a whole
    /// span of such rows; for a group of lanes all below `−708` only `L` is evaluated (no
    /// `exp`, no sums).
    ///
    /// The prior ([`AmpCore::is_flat`], at every reset) is not evaluated: every `e` is
    /// `exp(0) = 1`, so every sum is a count (exact in `f64`), `T = 0` — the bits the pass
    /// gives (test `flat_mass_sums_are_the_pass_bits`).
    pub(super) fn mass_sums(&self, v: &[f64], max: f64) -> MassSums {
        if self.is_flat() {
            let (nv, inner, outer) = (v.len(), self.inner, self.outer);
            return MassSums {
                outer: vec![(nv * inner) as f64; outer],
                amp: vec![(outer * inner) as f64; nv],
                inner: vec![(outer * nv) as f64; inner],
                sum: (outer * nv * inner) as f64,
                weighted: 0.0,
            };
        }
        with_simd(MassPass { core: self, v, max })
    }

    /// [`AmpCore::mass_sums`], compiled inside [`MassPass`]'s kernel.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn mass_sums_here(&self, v: &[f64], max: f64) -> MassSums {
        const W: usize = MASS_LANES;
        let s = MassLanes::splat;
        let inner = self.inner;
        let groups = inner.div_ceil(W);
        let half_c = self.half_c();
        let t = max - 1000.0;
        let test = (max - t >= 800.0).then(|| SkipTest::new(t, half_c, self.v_abs_max));
        let mut out = MassSums {
            outer: vec![0.0; self.outer],
            amp: vec![0.0; v.len()],
            inner: vec![0.0; inner],
            sum: 0.0,
            weighted: 0.0,
        };
        // One span of the outer axes at a time: its rows' `A`, `B` and live flags in lanes
        // (the lanes past `inner` are dead), and the inner sums in lanes.
        let (mut a, mut b) = (vec![s(0.0); groups], vec![s(0.0); groups]);
        let mut live = vec![Mask([0; W]); groups];
        let mut inner_sum = vec![s(0.0); groups];
        let mut weighted = s(0.0);
        let (half_c_l, max_l, floor) = (s(half_c), s(max), s(-708.0));
        // The span's accumulators (`AmpCore::fill_sums`: what the kernel defers included).
        let (mut row_a, mut row_b) = (vec![0.0; inner], vec![0.0; inner]);
        for o in 0..self.outer {
            self.fill_sums(o * inner, &mut row_a, &mut row_b);
            let mut any = false;
            for (g, ((ag, bg), lg)) in a.iter_mut().zip(b.iter_mut()).zip(live.iter_mut()).enumerate() {
                for k in 0..W {
                    let i = g * W + k;
                    let (aj, bj, on) = if i < inner {
                        let (aj, bj) = (row_a[i], row_b[i]);
                        (aj, bj, test.is_none_or(|t| !t.skips(aj, bj)))
                    } else {
                        (0.0, 0.0, false)
                    };
                    ag.0[k] = aj;
                    bg.0[k] = bj;
                    lg.0[k] = if on { !0 } else { 0 };
                    any |= on;
                }
            }
            if !any {
                continue;
            }
            let mut span = 0.0;
            for (&vv, amp) in v.iter().zip(out.amp.iter_mut()) {
                let vl = s(vv);
                let mut line = s(0.0);
                for g in 0..groups {
                    let d = amp_log_lanes(vl, a[g], b[g], half_c_l) - max_l;
                    let on = MassLanes::and(live[g], MassLanes::less_eq(floor, d));
                    if !MassLanes::any(on) {
                        continue;
                    }
                    let e = MassLanes::select(on, exp(d), s(0.0));
                    line = line + e;
                    inner_sum[g] = inner_sum[g] + e;
                    weighted = weighted + e * d;
                }
                let l = lane_sum(line);
                span += l;
                *amp += l;
            }
            out.outer[o] = span;
        }
        for (g, x) in inner_sum.iter().enumerate() {
            for (k, &e) in x.0.iter().enumerate().take(inner.saturating_sub(g * W)) {
                out.inner[g * W + k] = e;
            }
        }
        out.sum = out.outer.iter().fold(0.0, |acc, &x| acc + x);
        out.weighted = lane_sum(weighted);
        out
    }
}

/// Amplitude path for any amplitude model, eq. (25) with `g = f(r; Ω' with Ω_a = 1)`:
/// `A += gᵀ Σ⁻¹ g`, `B += gᵀ Σ⁻¹ α̃` at every node `j` of the grid of `Ω'`
/// (`reduced_shape`: the grid's shape with `n_a = 1`), `O(Π_{i≠a} nᵢ · N)` per update.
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lanes::F4;

    /// The flat shortcut of `mass_sums` gives the bits of the full pass (the prior of the
    /// paper grid and of a small grid, with and without `C`).
    #[test]
    fn flat_mass_sums_are_the_pass_bits() {
        use crate::filter::{FilterConfig, GridAxis, GridSpec};
        let small = GridSpec {
            axes: vec![GridAxis::new(2.0, 9.0, 7), GridAxis::new(0.1, 1.0, 5), GridAxis::new(0.0, 1.0, 3)],
        };
        for grid in [GridSpec::paper(), small] {
            let config = FilterConfig { grid, ..FilterConfig::default() };
            let shape = config.grid.shape();
            let nodes: Vec<Vec<f64>> = config.grid.axes.iter().map(GridAxis::nodes).collect();
            let mut core = AmpCore::new(&RankineVortex, &config, &shape, &nodes, RankineVortex::V_MAX);
            for c in [0.0, 3.7] {
                // (`C` of updates at the centre: still `A = B = 0`, `L = −½C` everywhere.)
                core.c = [c, 0.0];
                assert!(core.is_flat());
                let v = &nodes[RankineVortex::V_MAX];
                let max = amp_log(v[0], 0.0, 0.0, core.half_c());
                let (short, full) = (core.mass_sums(v, max), with_simd(MassPass { core: &core, v, max }));
                let bits = |m: &MassSums| {
                    let mut b: Vec<u64> =
                        m.outer.iter().chain(&m.amp).chain(&m.inner).map(|x| x.to_bits()).collect();
                    b.extend([m.sum.to_bits(), m.weighted.to_bits()]);
                    b
                };
                assert_eq!(bits(&short), bits(&full), "grid {shape:?}, C {c}");
            }
        }
    }

    /// `amp_log_lanes` carries `amp_log`'s bits in every lane, clamped and NaN inputs
    /// included (the summary's mass pass and the MAP search must agree on the MAP's value).
    #[test]
    fn amp_log_lanes_gives_the_scalar_bits() {
        let values =
            [0.0, -0.0, 1e-300, 0.37, -2.5, 7.0, 1e150, -1e200, f64::INFINITY, f64::NEG_INFINITY, f64::NAN];
        let mut n = 0;
        for &v in &values {
            for &a in &values {
                for &b in &values {
                    let c = [0.0, 3.5, -1e299, f64::NAN];
                    let l = amp_log_lanes(F4::splat(v), F4::splat(a), F4::splat(b), crate::lanes::Lanes(c));
                    for (k, &half_c) in c.iter().enumerate() {
                        assert_eq!(
                            l.0[k].to_bits(),
                            amp_log(v, a, b, half_c).to_bits(),
                            "v {v} a {a} b {b} ½C {half_c}"
                        );
                        n += 1;
                    }
                }
            }
        }
        assert_eq!(n, 4 * values.len().pow(3));
    }
}
