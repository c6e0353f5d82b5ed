//! The MAP search of both paths: the node `Ω̂` of largest log posterior (eq. (25) and the
//! text after it, "the best estimate of the flow-field parameters"), the **lowest flat
//! index** among exact ties.
//!
//! * generic path: one scan of the materialised log posterior ([`generic_map`]);
//! * amplitude path ([`AmpCore::map_index`]): `O(Π_{i≠a} nᵢ)` from the accumulators,
//!   using the concavity of `L(Ω', v) = −½ v² A + v B − ½ C` in the amplitude: the row of
//!   `Ω'` of the last MAP ([`RowHint`]) is searched first, then only the rows that pass a
//!   division-free bound on their peak `B²/2A` ([`SkipTest`], vectorised over chunks of
//!   [`SKIP_CHUNK`] rows), each at a few nodes around `v* = B/A` ([`RowSearch`]). It
//!   returns the same node as an argmax of the materialised log posterior with the same
//!   tie-break, whatever row it starts from.

use super::amplitude::{AmpCore, amp_log};
use super::{LOG_FLOOR, TwoLevel, clamp_log};
use std::sync::atomic::{AtomicUsize, Ordering};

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
        let c = self;
        let nv = v.len();
        let rows = RowSearch::new(v, c.dv, c.v_abs_max, c.window_ok);
        let half_c = c.half_c();
        let inner = c.inner;
        let n_rows = c.a.total.len();
        // Row j's argmax as (flat index, value). `TwoLevel::get` gives the same sums
        // as the full grid, so the values match it bit for bit.
        let row_max = |j: usize| {
            let (iv, l) = rows.argmax(c.a.get(j), c.b.get(j), half_c);
            (((j / inner) * nv + iv) * inner + j % inner, l)
        };
        // Start from the row of the last MAP (the posterior moves little between
        // two searches): its value makes nearly every other row fail the test below.
        let seed = c.map_row.0.load(Ordering::Relaxed).min(n_rows - 1);
        let (mut best, mut best_l) = row_max(seed);
        let mut test = SkipTest::new(best_l, half_c, c.v_abs_max);
        let (at, ab) = (&c.a.total[..], &c.a.block[..]);
        let (bt, bb) = (&c.b.total[..n_rows], &c.b.block[..n_rows]);
        let mut lo = 0;
        while lo < n_rows {
            let hi = (lo + SKIP_CHUNK).min(n_rows);
            // Branch-free test of a whole chunk first: nearly all chunks are skipped.
            let all_skip = if hi - lo == SKIP_CHUNK {
                let chunk = |x| chunk_at(x, lo);
                test.skips_chunk(chunk(at), chunk(ab), chunk(bt), chunk(bb))
            } else {
                (lo..hi).fold(true, |all, j| all & test.skips(at[j] + ab[j], bt[j] + bb[j]))
            };
            if !all_skip {
                for j in lo..hi {
                    if j == seed || test.skips(at[j] + ab[j], bt[j] + bb[j]) {
                        continue;
                    }
                    let (flat, l) = row_max(j);
                    if l > best_l || (l == best_l && flat < best) {
                        best = flat;
                        best_l = l;
                        test = SkipTest::new(best_l, half_c, c.v_abs_max);
                    }
                }
            }
            lo = hi;
        }
        c.map_row.0.store((best / inner / nv) * inner + best % inner, Ordering::Relaxed);
        best
    }
}

/// Rows tested at once by the MAP search of the amplitude path.
pub(super) const SKIP_CHUNK: usize = 32;

/// `x[lo..lo + SKIP_CHUNK]` as an array.
#[inline(always)]
fn chunk_at(x: &[f64], lo: usize) -> &[f64; SKIP_CHUNK] {
    x[lo..lo + SKIP_CHUNK].try_into().expect("a whole chunk")
}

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
    #[inline(always)]
    pub(super) fn skips(&self, a: f64, b: f64) -> bool {
        let rhs = a * (self.t0 - (self.kb * b.abs() + self.ka * a));
        (b * b < rhs) & (a > 0.0)
    }

    /// [`SkipTest::skips`] for every row of a chunk (`a = at + ab`, `b = bt + bb`), a fixed
    /// trip count the compiler vectorises.
    #[inline(always)]
    fn skips_chunk(
        &self,
        at: &[f64; SKIP_CHUNK],
        ab: &[f64; SKIP_CHUNK],
        bt: &[f64; SKIP_CHUNK],
        bb: &[f64; SKIP_CHUNK],
    ) -> bool {
        let mut all = true;
        for i in 0..SKIP_CHUNK {
            all &= self.skips(at[i] + ab[i], bt[i] + bb[i]);
        }
        all
    }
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
    #[inline(always)]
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

    /// Argmax over `v` of `amp_log(v, a, b, half_c)`, lowest index among ties.
    ///
    /// `L(v)` is a concave quadratic with its peak at `v* = b / a`. Let `n` be a node
    /// within half a step (plus rounding) of `v*`: every node two or more steps from `n`
    /// is below `L(n)` by at least `a·dv²` in exact arithmetic. When the rounding error of
    /// the computed values (`≤ 5ε(|v||b| + ½v²a + ½C)`) is far below that gap, only the
    /// five nodes around `n` can hold the computed maximum, and scanning them gives the
    /// same index as scanning the row; otherwise (tiny `a`, huge values, non-finite sums,
    /// a short or degenerate axis) the whole row is scanned.
    #[inline]
    pub(super) fn argmax(&self, a: f64, b: f64, half_c: f64) -> (usize, f64) {
        let n = self.v.len();
        if !(self.window_ok && a > 0.0 && a.is_finite() && b.is_finite() && half_c.is_finite()) {
            return self.scan(0, n, a, b, half_c);
        }
        let vm = self.v_abs_max;
        let scale = vm * b.abs() + 0.5 * vm * vm * a + half_c.abs();
        if !(scale < 1e299 && 16.0 * f64::EPSILON * scale < a * self.dv * self.dv) {
            return self.scan(0, n, a, b, half_c);
        }
        // Nearest node to v* (the cast rounds: `pos` is clamped to [0, n − 1]).
        let pos = ((b / a - self.v[0]) * self.inv_dv).clamp(0.0, (n - 1) as f64);
        let centre = (pos + 0.5) as usize;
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
