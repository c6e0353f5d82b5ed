//! The MAP search of both paths: the node `Ω̂` of largest log posterior (eq. (25) and the
//! text after it, "the best estimate of the flow-field parameters"), the **lowest flat
//! index** among exact ties.
//!
//! * generic path: one scan of the materialised log posterior ([`generic_map`]);
//! * amplitude path ([`AmpCore::map_index`]): `O(Π_{i≠a} nᵢ)` from the accumulators,
//!   using the concavity of `L(Ω', v) = −½ v² A + v B − ½ C` in the amplitude: the row of
//!   `Ω'` of the last MAP ([`RowHint`]) is searched first, then only the rows that pass a
//!   division-free bound on their peak `B²/2A` ([`SkipTest`], vectorised over chunks of
//!   [`SKIP_CHUNK`] rows), each at a few nodes around `v* = B/A` ([`RowSearch`]). A chunk
//!   whose rows were all far below the best value when last tested is not even read
//!   ([`Dormancy`]: the log-likelihood increments of eq. (24) are never positive, so a
//!   row's bound stays valid across updates). It returns the same node as an argmax of
//!   the materialised log posterior with the same tie-break, whatever row it starts from.

use super::amplitude::{AmpCore, amp_log};
use super::{LOG_FLOOR, TwoLevel, clamp_log};
use crate::lanes::{SimdKernel, with_simd};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

/// A row index remembered across MAP searches (`&self`), only ever a starting point: the
/// search returns the same node whatever it holds. Relaxed atomic, so the filter stays
/// `Sync`.
#[derive(Debug, Default)]
pub(super) struct RowHint(AtomicUsize);

impl Clone for RowHint {
    fn clone(&self) -> Self {
        Self(AtomicUsize::new(self.0.load(Ordering::Relaxed)))
    }
}

/// Generic path: the flat index of the largest `clamp_log(L)` over the `len` nodes of
/// `log_post`, the lowest among exact ties.
pub(super) fn generic_map(log_post: &TwoLevel, len: usize) -> usize {
    let mut best = 0;
    let mut best_l = clamp_log(log_post.get(0));
    for i in 1..len {
        let l = clamp_log(log_post.get(i));
        if l > best_l {
            best = i;
            best_l = l;
        }
    }
    best
}

impl AmpCore {
    /// Amplitude path: the flat index (over the full grid) of the MAP node, from the
    /// accumulators, with `v` the amplitude nodes. See the [module docs](self).
    pub(super) fn map_index(&self, v: &[f64]) -> usize {
        with_simd(MapSearch { core: self, v })
    }

    /// [`AmpCore::map_index`], compiled inside [`MapSearch`]'s kernel.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn map_index_here(&self, v: &[f64]) -> usize {
        let c = self;
        // The prior: every node ties (`L = −½C`), the lowest flat index wins.
        if c.is_flat() {
            return 0;
        }
        let nv = v.len();
        let rows = RowSearch::new(v, c.dv, c.v_abs_max, c.window_ok);
        let half_c = c.half_c();
        let inner = c.inner;
        let n_rows = c.a.total.len();
        // Every row's accumulators come from `AmpCore::sums` / `fill_sums`: the same sums
        // as the full grid's, so the values match it bit for bit.
        // Start from the row of the last MAP (the posterior moves little between
        // two searches): its value makes nearly every other row fail the test below.
        let seed = c.map_row.0.load(Ordering::Relaxed).min(n_rows - 1);
        let (sa, sb) = c.sums(seed);
        let (mut best, mut best_l) = row_argmax(c, &rows, seed, sa, sb, half_c);
        let mut test = SkipTest::new(best_l, half_c, c.v_abs_max);
        let dormancy = &c.dormancy;
        let mut asleep_below = dormancy.threshold(best_l);
        let mut lo = 0;
        // Bounds are computed when the last search found a quarter of the chunks asleep
        // (a sharp posterior) and on every 8th search otherwise: on a broad posterior
        // (few chunks ever sleep) their divisions would be wasted.
        let calls = dormancy.calls.fetch_add(1, Ordering::Relaxed);
        let n_chunks = n_rows.div_ceil(SKIP_CHUNK);
        let bounding =
            dormancy.enabled && (calls % 8 == 0 || 4 * dormancy.asleep.load(Ordering::Relaxed) >= n_chunks);
        let mut asleep = 0;
        let (at, ab) = (&c.a.total[..], &c.a.block[..]);
        let (bt, bb) = (&c.b.total[..], &c.b.block[..]);
        // A chunk's sums are read as `total + block`. Where the kernel holds some deferred
        // (and for a partial last chunk) they are first completed into buffers
        // (`AmpCore::fill_sums`), read as `buffer + 0`: exact, the sums are never −0.
        let (mut ca, mut cb, zero) = ([0.0; SKIP_CHUNK], [0.0; SKIP_CHUNK], [0.0; SKIP_CHUNK]);
        for (chunk, bound) in dormancy.bounds[..n_chunks].iter().enumerate() {
            let hi = (lo + SKIP_CHUNK).min(n_rows);
            // A dormant chunk: every computed value of its rows is below `best_l`.
            if f64::from_bits(bound.load(Ordering::Relaxed)) < asleep_below {
                asleep += 1;
                lo = hi;
                continue;
            }
            let len = hi - lo;
            let sums = if len == SKIP_CHUNK && !c.chunk_deferred(chunk) {
                ChunkSums {
                    at: chunk_at(at, lo),
                    ab: chunk_at(ab, lo),
                    bt: chunk_at(bt, lo),
                    bb: chunk_at(bb, lo),
                }
            } else {
                c.fill_sums(lo, &mut ca[..len], &mut cb[..len]);
                ChunkSums { at: &ca, ab: &zero, bt: &cb, bb: &zero }
            };
            // Branch-free test of a whole chunk first (nearly all chunks are skipped), as a
            // bit mask of the rows that may reach the best: only those are visited, without
            // a branch per row.
            let mut live = test.live_rows(&sums, len);
            let all_skip = live == 0;
            if (lo..hi).contains(&seed) {
                live &= !(1 << (seed - lo));
            }
            while live != 0 {
                let i = live.trailing_zeros() as usize;
                live &= live - 1;
                let (a, b) = sums.get(i);
                if !rows.may_reach(a, b, half_c, best_l) {
                    continue;
                }
                let (flat, l) = row_argmax(c, &rows, lo + i, a, b, half_c);
                if l > best_l || (l == best_l && flat < best) {
                    best = flat;
                    best_l = l;
                    test = SkipTest::new(best_l, half_c, c.v_abs_max);
                    asleep_below = dormancy.threshold(best_l);
                    // The rows left to visit, against the new best.
                    live &= test.live_rows(&sums, len);
                }
            }
            // Only a chunk below the best can fall asleep: the others hold a row within
            // the margin of it, so their bound is not worth its divisions.
            if bounding && all_skip {
                let b = if len == SKIP_CHUNK {
                    sums.bound(c.v_abs_max)
                } else {
                    (0..len).fold(f64::NEG_INFINITY, |m, i| {
                        let (a, b) = sums.get(i);
                        m.max(row_bound(a, b, c.v_abs_max))
                    })
                };
                bound.store(finish_bound(b, half_c).to_bits(), Ordering::Relaxed);
            }
            lo = hi;
        }
        dormancy.asleep.store(asleep, Ordering::Relaxed);
        c.map_row.0.store((best / inner / nv) * inner + best % inner, Ordering::Relaxed);
        best
    }
}

/// Row `j`'s argmax as (flat index over the full grid, value), from its accumulators `a`,
/// `b` ([`AmpCore::sums`]: the same sums as the full grid, so the values match it bit for
/// bit). (A function, not a closure, so that it is compiled inside the AVX2 kernel.)
#[cfg_attr(not(debug_assertions), inline(always))]
fn row_argmax(c: &AmpCore, rows: &RowSearch<'_>, j: usize, a: f64, b: f64, half_c: f64) -> (usize, f64) {
    let (inner, nv) = (c.inner, rows.v.len());
    let (iv, l) = rows.argmax(a, b, half_c);
    (((j / inner) * nv + iv) * inner + j % inner, l)
}

/// [`AmpCore::map_index`] as a [`SimdKernel`]: the chunk tests and bounds compiled for
/// AVX2 where available (the same bits: every operation is exactly rounded).
struct MapSearch<'a> {
    core: &'a AmpCore,
    v: &'a [f64],
}

impl SimdKernel for MapSearch<'_> {
    type Output = usize;
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn run(self) -> usize {
        self.core.map_index_here(self.v)
    }
}

/// Rows tested at once by the MAP search of the amplitude path: a chunk's fixed costs (its
/// dormancy bound, the deferred-row check, the mask loop) against how finely chunks fall
/// asleep. Measured on the paper grid (callgrind, `bench_env --steps 8 --warmup 0`): 64
/// rows take the MAP searches of an episode from 29.4 M instructions (32 rows) to 25.0 M;
/// 128 (a `u128` mask) cost the episode 27 % more instructions than 32.
pub(super) const SKIP_CHUNK: usize = 64;
const _: () = assert!(SKIP_CHUNK <= 64, "a chunk's live rows are the bits of a u64");

/// The MAP search's test of a row against the best value `t` found so far, without a
/// division: whether every computed `amp_log(v, a, b, half_c)` of the row (`|v| ≤ vm`) is
/// below `t`.
///
/// The computed values exceed the exact ones by at most `5ε S`, `S = vm|b| + ½vm²a + ½C`
/// (see [`RowSearch::argmax`]), and the exact ones are at most the peak `P − ½C`,
/// `P = b²/(2a)`, of the concave quadratic (`a > 0`). The row is skipped when
/// `b² (1 + 64ε) < 2a ((t + ½C − 64ε ½C) − 64ε (vm|b| + ½vm²a))`, evaluated as
/// `b² < a (t₀ − (k_b |b| + k_a a))` with the constants `t₀, k_b, k_a` of the right side
/// scaled by `s = 2 / (1 + 64ε)` once. With every rounding of that test (a few ε relative
/// to its terms) a skip implies `t > P − ½C + 50ε (P + S)`, far above every computed value
/// of the row. Never skips when `t` is the clamped floor (the clamped values of the row
/// would tie it), when `t₀` is not finite, for `a ≤ 0` or a non-finite `a` (the product
/// is then excluded, `−∞` or NaN) or `b` (`b²` is `+∞` or NaN, never below).
#[derive(Clone, Copy)]
pub(super) struct SkipTest {
    /// `s (t + ½C − 64ε ½C)`, or NaN (never skip).
    t0: f64,
    /// `s 64ε vm` and `s 32ε vm²`.
    kb: f64,
    ka: f64,
}

impl SkipTest {
    const K: f64 = 64.0 * f64::EPSILON;

    pub(super) fn new(t: f64, half_c: f64, vm: f64) -> Self {
        let s = 2.0 / (1.0 + Self::K);
        let t0 = s * ((t + half_c) - Self::K * half_c.abs());
        let t0 = if t > LOG_FLOOR && t0.is_finite() { t0 } else { f64::NAN };
        Self { t0, kb: s * (Self::K * vm), ka: s * (0.5 * Self::K * (vm * vm)) }
    }

    /// Whether the row with accumulators `a`, `b` cannot reach or tie `t` (branch-free).
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(super) fn skips(&self, a: f64, b: f64) -> bool {
        let rhs = a * (self.t0 - (self.kb * b.abs() + self.ka * a));
        (b * b < rhs) & (a > 0.0)
    }

    /// Bit `i` set when row `i` of the chunk `sums` (the first `len ≤` [`SKIP_CHUNK`] rows in
    /// use) is not skipped ([`SkipTest::skips`]): a fixed trip count the compiler
    /// vectorises, the bits past `len` cleared. (A method, not a closure, so that it is
    /// compiled inside the AVX2 kernel.)
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn live_rows(&self, sums: &ChunkSums<'_>, len: usize) -> u64 {
        let mut live = 0;
        for i in 0..SKIP_CHUNK {
            let (a, b) = sums.get(i);
            live |= u64::from(!self.skips(a, b)) << i;
        }
        if len < SKIP_CHUNK { live & ((1 << len) - 1) } else { live }
    }
}

/// The accumulators of one chunk of [`SKIP_CHUNK`] rows, `A = at + ab`, `B = bt + bb`.
struct ChunkSums<'a> {
    at: &'a [f64; SKIP_CHUNK],
    ab: &'a [f64; SKIP_CHUNK],
    bt: &'a [f64; SKIP_CHUNK],
    bb: &'a [f64; SKIP_CHUNK],
}

impl ChunkSums<'_> {
    /// `(A, B)` of row `i` of the chunk.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn get(&self, i: usize) -> (f64, f64) {
        (self.at[i] + self.ab[i], self.bt[i] + self.bb[i])
    }

    /// The largest [`row_bound`] of the chunk (a fixed trip count the compiler vectorises).
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn bound(&self, vm: f64) -> f64 {
        let mut m = f64::NEG_INFINITY;
        for i in 0..SKIP_CHUNK {
            let (a, b) = self.get(i);
            m = m.max(row_bound(a, b, vm));
        }
        m
    }
}

/// `x[lo..lo + SKIP_CHUNK]` as an array.
#[cfg_attr(not(debug_assertions), inline(always))]
fn chunk_at(x: &[f64], lo: usize) -> &[f64; SKIP_CHUNK] {
    x[lo..lo + SKIP_CHUNK].try_into().expect("a whole chunk")
}

/// Which chunks of [`SKIP_CHUNK`] rows the MAP search may leave unread, and why that is
/// exact (for the Rankine kernel, whose profile `h ≤ 1`).
///
/// Each update adds to every node's `L = −½v²A + vB − ½C` the log-likelihood (24) of the
/// step, `Σₖ −½ (v gₖ − α̃ₖ)ᵀ Σ⁻¹ (v gₖ − α̃ₖ)`, which is never positive (the increments
/// `gᵀΣ⁻¹g`, `gᵀΣ⁻¹α̃`, `α̃ᵀΣ⁻¹α̃` of one measurement satisfy Cauchy–Schwarz). So an upper
/// bound on a row's values, taken when the chunk was last tested (the peak `B²/2A − ½C`
/// plus a rounding margin, [`row_bound`], [`finish_bound`]), bounds its values at every
/// later update, up to the rounding of the accumulated sums. That rounding is at most a few
/// ε times `S = v_m Σ|c| + ½v_m² Σ w + ½C` per update (with `h ≤ 1`, every `|B| ≤ Σ|c|`
/// and `A ≤ Σ w` over all measurements so far, `|cₖ| ≤ |α̃ₓ|/σₓ² + |α̃ᵧ|/σᵧ²`,
/// `wₖ ≤ max 1/σ²`); the margin [`Dormancy::threshold`] subtracts is
/// `(1e-8 + 1e-13 n_updates) S`, orders of magnitude above it. A chunk whose bound is below
/// `best − margin` holds no row that can reach or tie the best value: skipping it returns
/// the same node. Only the update path maintains `S` ([`Dormancy::record`]); a chunk bound
/// is `+∞` (always tested) until the chunk is first tested, and after [`Dormancy::clear`].
#[derive(Debug)]
pub(super) struct Dormancy {
    /// Whether the kernel's `h ≤ 1` bound holds (the Rankine kernel).
    pub(super) enabled: bool,
    /// One bound per chunk (`f64` bits, relaxed atomics: the filter stays `Sync`; any
    /// stored value is a valid bound of the current state).
    bounds: Vec<AtomicU64>,
    /// MAP searches so far (the one each fold makes to choose the kernel's frozen rows
    /// included), and the chunks found asleep by the last one (when bounds are computed,
    /// [`AmpCore::map_index`]; they never change which node is returned).
    calls: AtomicUsize,
    asleep: AtomicUsize,
    /// `Σ (|α̃ₓ|/σₓ² + |α̃ᵧ|/σᵧ²)` and `Σ max(1/σₓ², 1/σᵧ²)` over every measurement since
    /// the prior, `½C` is the core's.
    sum_c: f64,
    sum_w: f64,
    /// `v_m = max |v|` and `½C`, as of the last record.
    v_abs_max: f64,
    half_c: f64,
    /// Updates since the prior.
    updates: u64,
}

impl Clone for Dormancy {
    fn clone(&self) -> Self {
        Self {
            bounds: self.bounds.iter().map(|b| AtomicU64::new(b.load(Ordering::Relaxed))).collect(),
            calls: AtomicUsize::new(self.calls.load(Ordering::Relaxed)),
            asleep: AtomicUsize::new(self.asleep.load(Ordering::Relaxed)),
            ..*self
        }
    }
}

impl Dormancy {
    pub(super) fn new(n_rows: usize, v_abs_max: f64, enabled: bool) -> Self {
        let inf = f64::INFINITY.to_bits();
        Self {
            enabled,
            bounds: (0..n_rows.div_ceil(SKIP_CHUNK)).map(|_| AtomicU64::new(inf)).collect(),
            calls: AtomicUsize::new(0),
            asleep: AtomicUsize::new(0),
            sum_c: 0.0,
            sum_w: 0.0,
            v_abs_max,
            half_c: 0.0,
            updates: 0,
        }
    }

    /// Back to the prior: every chunk tested again.
    pub(super) fn clear(&mut self) {
        for b in &mut self.bounds {
            *b.get_mut() = f64::INFINITY.to_bits();
        }
        *self.calls.get_mut() = 0;
        *self.asleep.get_mut() = 0;
        self.sum_c = 0.0;
        self.sum_w = 0.0;
        self.half_c = 0.0;
        self.updates = 0;
    }

    /// Accounts for one update with `measurements` (`x, y` per vehicle), `1/σ²` = `ivx`,
    /// `ivy`, after which `½C` is `half_c`.
    pub(super) fn record(&mut self, measurements: &[f64], ivx: f64, ivy: f64, half_c: f64) {
        let w = ivx.max(ivy);
        for m in measurements.chunks_exact(2) {
            self.sum_c += m[0].abs() * ivx + m[1].abs() * ivy;
            self.sum_w += w;
        }
        self.half_c = half_c;
        self.updates += 1;
    }

    /// The value below which a chunk bound proves the chunk cannot reach or tie `best` (a
    /// computed value of the current state): `best − margin`, or `−∞` (test every chunk).
    #[inline]
    fn threshold(&self, best: f64) -> f64 {
        let vm = self.v_abs_max;
        let scale = vm * self.sum_c + 0.5 * (vm * vm) * self.sum_w + self.half_c.abs();
        let margin = (1e-8 + 1e-13 * self.updates as f64) * scale + 1e-12 * best.abs() + 1e-300;
        let t = best - margin;
        if self.enabled && best > LOG_FLOOR && t.is_finite() { t } else { f64::NEG_INFINITY }
    }
}

/// Upper bound of a row's peak `B²/2A` with margins for every rounding of its computed
/// values (`+∞` when `A ≤ 0`, a sum is not finite, or the peak overflows).
#[cfg_attr(not(debug_assertions), inline(always))]
fn row_bound(a: f64, b: f64, vm: f64) -> f64 {
    let p = (b * b) / (a + a);
    let u = p * (1.0 + 1e-12) + 1e-12 * (vm * b.abs() + 0.5 * (vm * vm) * a);
    if a > 0.0 && u < f64::INFINITY { u } else { f64::INFINITY }
}

/// A chunk's bound on its computed values from its largest [`row_bound`]: `peak − ½C`
/// plus a margin for `½C`.
#[inline]
fn finish_bound(peak: f64, half_c: f64) -> f64 {
    let b = peak - half_c + 1e-12 * (half_c.abs() + peak.abs());
    if b.is_finite() { b } else { f64::INFINITY }
}

/// The per-row MAP search of the amplitude path over the amplitude nodes `v`.
pub(super) struct RowSearch<'a> {
    v: &'a [f64],
    dv: f64,
    inv_dv: f64,
    v_abs_max: f64,
    window_ok: bool,
}

impl<'a> RowSearch<'a> {
    pub(super) fn new(v: &'a [f64], dv: f64, v_abs_max: f64, window_ok: bool) -> Self {
        Self { v, dv, inv_dv: if dv > 0.0 { 1.0 / dv } else { 0.0 }, v_abs_max, window_ok }
    }

    /// `amp_log` over `v[lo..hi]`: the first index of the largest value, and the value.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(super) fn scan(&self, lo: usize, hi: usize, a: f64, b: f64, half_c: f64) -> (usize, f64) {
        let mut best = lo;
        let mut best_l = amp_log(self.v[lo], a, b, half_c);
        for (i, &vi) in self.v[..hi].iter().enumerate().skip(lo + 1) {
            let l = amp_log(vi, a, b, half_c);
            if l > best_l {
                best = i;
                best_l = l;
            }
        }
        (best, best_l)
    }

    /// Whether the row with accumulators `a`, `b` may reach or tie `t` (a computed value):
    /// `false` only when every computed `amp_log` of the row is below `t`, tested at one
    /// node.
    ///
    /// [`SkipTest`] bounds a row by its peak `P − ½C`, but on the paper grid the amplitude
    /// posterior of a row is far narrower than `dv`: the best node sits up to
    /// `½a(dv/2)²` below the peak, and most rows that pass the skip test fall short of `t`
    /// ([`AmpCore::map_index`] searched ~67 rows per search for ~2 improvements on the
    /// first segment after a reset). Here `centre` is the node [`RowSearch::argmax`]
    /// centres its window on. In exact arithmetic the nearest node `n*` to `v* = b/a`
    /// holds the row's largest value; `centre` differs from it only when `v*` lies within
    /// `δ` of a midpoint, `δ ≤ 32ε(|v*| + v_m)` covering the rounding of `pos` and of the
    /// nodes, and then `L(n*) − L(centre) ≤ a·dv·δ·(1 + o(1))`. Every computed value is
    /// within `5εS` of the exact one (`S = v_m|b| + ½v_m²a + ½C`, [`RowSearch::argmax`]),
    /// so every computed value of the row is at most
    /// `L̂(centre) + 10εS + 32ε dv (|b| + a v_m)`; the margin used is over six times that.
    /// The clamp to `[LOG_FLOOR, LOG_CEIL]` is monotone and 1-Lipschitz, so the bound holds
    /// for the clamped values too. `true` (search the row) whenever [`RowSearch::argmax`]
    /// would not use its window or `t` is the floor.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(super) fn may_reach(&self, a: f64, b: f64, half_c: f64, t: f64) -> bool {
        let Some((centre, scale)) = self.centre(a, b, half_c).filter(|_| t > LOG_FLOOR) else {
            return true;
        };
        const K: f64 = 64.0 * f64::EPSILON;
        let margin = K * scale + (4.0 * K) * (self.dv * (b.abs() + a * self.v_abs_max));
        let reach = amp_log(self.v[centre], a, b, half_c) + margin;
        reach.partial_cmp(&t) != Some(std::cmp::Ordering::Less)
    }

    /// The node nearest to `v* = b / a` (the cast rounds; clamped to the axis) and the
    /// rounding scale `S = v_m|b| + ½v_m²a + ½C` of the row's computed values; `None`
    /// where neither [`RowSearch::argmax`]'s window nor [`RowSearch::may_reach`] applies:
    /// no window on this axis, `a ≤ 0`, a non-finite sum, or `S ≥ 1e299`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn centre(&self, a: f64, b: f64, half_c: f64) -> Option<(usize, f64)> {
        if !(self.window_ok && a > 0.0 && a.is_finite() && b.is_finite() && half_c.is_finite()) {
            return None;
        }
        let vm = self.v_abs_max;
        let scale = vm * b.abs() + 0.5 * vm * vm * a + half_c.abs();
        if scale.is_nan() || scale >= 1e299 {
            return None;
        }
        let pos = ((b / a - self.v[0]) * self.inv_dv).clamp(0.0, (self.v.len() - 1) as f64);
        Some(((pos + 0.5) as usize, scale))
    }

    /// Argmax over `v` of `amp_log(v, a, b, half_c)`, lowest index among ties.
    ///
    /// `L(v)` is a concave quadratic with its peak at `v* = b / a`. Let `n` be a node
    /// within half a step (plus rounding) of `v*`: every node two or more steps from `n`
    /// is below `L(n)` by at least `a·dv²` in exact arithmetic. When the rounding error of
    /// the computed values (`≤ 5ε(|v||b| + ½v²a + ½C)`) is far below that gap, only the
    /// five nodes around `n` can hold the computed maximum, and scanning them gives the
    /// same index as scanning the row; otherwise (tiny `a`, huge values, non-finite sums,
    /// a short or degenerate axis) the whole row is scanned.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(super) fn argmax(&self, a: f64, b: f64, half_c: f64) -> (usize, f64) {
        let n = self.v.len();
        let centre = match self.centre(a, b, half_c) {
            Some((centre, scale)) if 16.0 * f64::EPSILON * scale < a * self.dv * self.dv => centre,
            _ => return self.scan(0, n, a, b, half_c),
        };
        // Five nodes holding centre ± 2 (shifted inward at the ends; `window_ok` ⇒ n > 5),
        // a fixed trip count the compiler unrolls into branch-free selects.
        let lo = centre.saturating_sub(2).min(n - 5);
        let w: &[f64; 5] = self.v[lo..lo + 5].try_into().expect("five nodes");
        let mut best = 0;
        let mut best_l = amp_log(w[0], a, b, half_c);
        for (k, &vk) in w.iter().enumerate().skip(1) {
            let l = amp_log(vk, a, b, half_c);
            if l > best_l {
                best = k;
                best_l = l;
            }
        }
        if best_l <= LOG_FLOOR { self.scan(0, n, a, b, half_c) } else { (lo + best, best_l) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::{FilterConfig, GridAxis, GridSpec};
    use crate::flow::RankineVortex;
    use proptest::prelude::*;

    /// A random posterior: shape, top amplitude node, `(A, B, total share of A, of B)` per
    /// row of `Ω'`, `C`, and the row the search starts from.
    type Posterior = (Vec<usize>, f64, Vec<(f64, f64, f64, f64)>, f64, usize);

    /// Random accumulators on a random grid `(r_max, v_max, μ)`: exact ties come from the
    /// small sets the values are drawn from (equal rows, `A = B = 0` rows, equal peaks).
    fn posterior() -> impl Strategy<Value = Posterior> {
        (1usize..=5, 1usize..=13, 1usize..=5, 1u32..=4).prop_flat_map(|(nr, nv, nm, top)| {
            let n = nr * nm;
            let a = prop::sample::select(vec![0.0, 1e-9, 0.25, 1.0, 3.0, 400.0, 1e6]);
            let b = prop::sample::select(vec![0.0, -2.0, 0.5, 1.0, 7.0, 150.0, -1e5]);
            let split = prop::sample::select(vec![0.0, 0.5, 1.0]);
            let row = (a, b, split.clone(), split);
            (
                Just(vec![nr, nv, nm]),
                Just(0.25 * top as f64),
                prop::collection::vec(row, n..=n),
                prop::sample::select(vec![0.0, 3.0, 1e3, 1e7]),
                0..n,
            )
        })
    }

    /// A mission-like run on the default 50³ grid (truth `(30, 0.7, 0.6)`, five vehicles
    /// circling at ρ = 30, R = 10, noisy measurements): the MAP search equals the full-grid
    /// argmax after every update, and most chunks are dormant once the posterior is sharp
    /// (so the test exercises the dormant path, not only the full one).
    #[test]
    fn dormant_chunks_keep_the_map_on_a_mission_run() {
        use crate::filter::GridFilter;
        use crate::flow::{FlowModel, Vec2};
        use rand::SeedableRng;
        let mut filter = GridFilter::new(RankineVortex, &FilterConfig::default()).unwrap();
        let mut rng = crate::Rng::seed_from_u64(3);
        let truth = [30.0, 0.7, 0.6];
        let mut raw = vec![0.0; filter.len()];
        let (mut positions, mut meas) = (vec![Vec2::zeros(); 5], vec![0.0; 10]);
        let mut asleep_at_end = 0;
        for t in 0..600 {
            for (k, p) in positions.iter_mut().enumerate() {
                let a = 0.01 * t as f64 + k as f64 * std::f64::consts::TAU / 5.0;
                *p = Vec2::new(10.0 * a.cos(), 30.0 + 10.0 * a.sin());
                let f = RankineVortex.velocity(&truth, *p);
                meas[2 * k] = f.x + 0.1 * crate::env::standard_normal(&mut rng);
                meas[2 * k + 1] = f.y + 0.1 * crate::env::standard_normal(&mut rng);
            }
            filter.update(&positions, &meas).unwrap();
            let got = filter.map_index();
            filter.raw_log_posterior_into(&mut raw);
            let want = (0..raw.len()).fold(0, |b, i| if raw[i] > raw[b] { i } else { b });
            assert_eq!(got, want, "update {t}");
            if let crate::filter::Core::Amplitude(c) = &filter.core {
                let best = raw[want];
                let th = c.dormancy.threshold(best);
                asleep_at_end = c
                    .dormancy
                    .bounds
                    .iter()
                    .filter(|b| f64::from_bits(b.load(Ordering::Relaxed)) < th)
                    .count();
            }
        }
        let chunks = 2500usize.div_ceil(SKIP_CHUNK);
        assert!(asleep_at_end * 2 > chunks, "{asleep_at_end} of {chunks} chunks dormant");
    }

    /// The one-node test refuses a sharp row whose best node is well below the threshold
    /// though its peak is above it (what it is for), and keeps it at its own maximum.
    #[test]
    fn the_one_node_test_refuses_a_row_whose_peak_falls_between_nodes() {
        let axis = GridAxis::new(0.0, 1.0, 51);
        let v = axis.nodes();
        let rows = RowSearch::new(&v, axis.step(), 1.0, true);
        // Peak at v* = 0.51 (half-way between two nodes), width 1/sqrt(a) = 0.001.
        let (a, half_c) = (1e6, 0.0);
        let b = 0.51 * a;
        let peak = b * b / (2.0 * a);
        let (_, best) = rows.scan(0, 51, a, b, half_c);
        assert!(peak - best > 10.0, "peak {peak}, best node {best}");
        assert!(rows.may_reach(a, b, half_c, best));
        assert!(!rows.may_reach(a, b, half_c, best + 1e-6 * peak));
        // A skip test at the same threshold lets it through (the peak is above it).
        assert!(!SkipTest::new(best + 1e-6 * peak, half_c, 1.0).skips(a, b));
    }

    proptest! {
        // Cheap cases, and the ties near a midpoint that the margin is for are rare: with no
        // margin this fails within a few thousand cases.
        #![proptest_config(ProptestConfig::with_cases(16384))]

        /// `RowSearch::may_reach` refuses a row only when every computed value of it is
        /// below the threshold: thresholds at, just above and just below the row's maximum.
        #[test]
        fn a_row_refused_by_the_one_node_test_is_below_the_threshold(
            n in 6usize..=60,
            lo in -2.0f64..0.5,
            width in prop::sample::select(vec![0.1, 1.0, 3.0]),
            a in prop::sample::select(vec![1e-12, 0.5, 2.0, 1e4, 1e9, 1e14]),
            b in -1e6f64..1e6,
            mid in prop::option::of((0usize..60, prop::sample::select(vec![-1e-9, -1e-15, 0.0, 1e-15, 1e-9]))),
            half_c in prop::sample::select(vec![0.0, 1.0, 1e5, 1e12]),
            above in prop::sample::select(vec![-1.0, -1e-12, 0.0, 1e-15, 1e-12, 1e-9, 1.0, 1e3]),
        ) {
            let axis = GridAxis::new(lo, lo + width, n);
            let v = axis.nodes();
            // Or the peak near a midpoint between two nodes (where the window's centre and
            // the best node may differ).
            let b = mid.map_or(b, |(k, off)| a * (v[k.min(n - 2)] + 0.5 * axis.step() + off));
            let vm = axis.lower.abs().max(axis.upper.abs());
            let window_ok = 400.0 * f64::EPSILON * vm < axis.step();
            let rows = RowSearch::new(&v, axis.step(), vm, window_ok);
            let (_, best) = rows.scan(0, n, a, b, half_c);
            let t = best + above * best.abs().max(1.0);
            if !rows.may_reach(a, b, half_c, t) {
                prop_assert!(best < t, "refused a row reaching {best} at t = {t}");
            }
            if above <= 0.0 {
                prop_assert!(rows.may_reach(a, b, half_c, t));
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// `AmpCore::map_index` (skip test + row search, from any starting row) equals the
        /// argmax of the materialised log posterior, lowest flat index on ties.
        #[test]
        fn map_search_equals_full_argmax_on_random_posteriors(
            (shape, v_top, rows, c, seed) in posterior()
        ) {
            let grid = GridSpec {
                axes: vec![
                    GridAxis::new(5.0, 60.0, shape[0]),
                    GridAxis::new(0.0, v_top, shape[1]),
                    GridAxis::new(0.0, 1.5, shape[2]),
                ],
            };
            let config = FilterConfig { grid, ..FilterConfig::default() };
            let nodes: Vec<Vec<f64>> = config.grid.axes.iter().map(GridAxis::nodes).collect();
            let mut core = AmpCore::new(&RankineVortex, &config, &shape, &nodes, RankineVortex::V_MAX);
            // Each sum split between its total and its block, as after a partial block.
            for (j, &(a, b, sa, sb)) in rows.iter().enumerate() {
                core.a.total[j] = a * sa;
                core.a.block[j] = a - a * sa;
                core.b.total[j] = b * sb;
                core.b.block[j] = b - b * sb;
            }
            core.c = [c, 0.5 * c];
            // Accumulators written by hand: not the prior.
            core.prior = false;
            core.map_row.0.store(seed, Ordering::Relaxed);
            let v = &nodes[RankineVortex::V_MAX];
            let mut raw = vec![0.0; shape.iter().product()];
            core.raw_log_posterior_into(v, &mut raw);
            let mut want = 0;
            for (i, &l) in raw.iter().enumerate() {
                if l > raw[want] {
                    want = i;
                }
            }
            prop_assert_eq!(core.map_index(v), want);
            // Again from the row it stored: the same node.
            prop_assert_eq!(core.map_index(v), want);
        }

        /// `RowSearch::argmax` equals the scan of the whole row.
        #[test]
        fn row_search_equals_scan(
            n in 1usize..=40,
            lo in -2.0f64..0.5,
            width in prop::sample::select(vec![1e-6, 0.1, 1.0, 3.0]),
            a in prop::sample::select(vec![0.0, 1e-12, 0.5, 2.0, 1e4, 1e9]),
            b in -1e4f64..1e4,
            half_c in prop::sample::select(vec![0.0, 1.0, 1e5]),
        ) {
            let axis = GridAxis::new(lo, lo + width, n);
            let v = axis.nodes();
            let dv = axis.step();
            let vm = axis.lower.abs().max(axis.upper.abs());
            let window_ok = n > 5 && dv > 0.0 && 400.0 * f64::EPSILON * vm < dv;
            let rows = RowSearch::new(&v, dv, vm, window_ok);
            prop_assert_eq!(rows.argmax(a, b, half_c), rows.scan(0, n, a, b, half_c));
        }
    }
}
