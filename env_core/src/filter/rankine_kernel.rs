//! The Rankine kernel of the amplitude path: eq. (25) with the flow of eqs. (7)-(8),
//! `g = h(‖r‖/r_max, μ) t̂`, factored into prefix sums so that an update costs
//! `O(n_r n_μ + N n_μ)` and no transcendental call per node.
//!
//! Used when the flow offers [`AmplitudeKernel::Rankine`](crate::flow::AmplitudeKernel)
//! through [`FlowModel::amplitude_kernel`](crate::flow::FlowModel::amplitude_kernel).

use super::GridAxis;
use super::map_search::SKIP_CHUNK;
use crate::flow::{RankineVortex, Vec2};
use crate::lanes::{F8, Lanes, Real, SimdKernel, exp, with_simd};

/// Bounds inside which the factors `‖r‖^(−μ)`, `r_j^μ` (and their squares) are used.
const FACTOR_RANGE: std::ops::RangeInclusive<f64> = 1e-100..=1e100;

/// Spacing of the exactly computed anchors of `‖r‖^(−μ_l)` along a long `μ` axis.
const POW_ANCHOR: usize = 8;

/// `dst[i] = exp(arg(i))` by [`exp`] eight lanes at a time.
#[cfg_attr(not(debug_assertions), inline(always))]
fn exp_lanes_into(dst: &mut [f64], arg: impl Fn(usize) -> f64) {
    for (c, chunk) in dst.chunks_mut(8).enumerate() {
        let x = F8::from_fn(|k| if k < chunk.len() { arg(c * 8 + k) } else { 0.0 });
        chunk.copy_from_slice(&exp(x).0[..chunk.len()]);
    }
}

/// One row of the factored update: `a += (q q) sw + ia`, `b += q sc + ib` node by node (`Q²`
/// as `q * q` rather than a table: one memory stream less, and this loop is bound by loads
/// and stores). Four nodes at a time in explicit lanes: written as a zip of the five slices,
/// the compiler guarded the vector loop with a runtime overlap test of the two output rows
/// (~100 instructions per row, a third of the row's cost on a 50-node axis).
#[cfg_attr(not(debug_assertions), inline(always))]
fn add_row(a: &mut [f64], b: &mut [f64], q: &[f64], sw: &[f64], sc: &[f64], ia: f64, ib: f64) {
    type F4 = Lanes<4>;
    let n = a.len();
    let (q, sw, sc, b) = (&q[..n], &sw[..n], &sc[..n], &mut b[..n]);
    let (ia4, ib4) = (F4::splat(ia), F4::splat(ib));
    let four = |x: &[f64]| -> F4 { Lanes(<[f64; 4]>::try_from(x).expect("four nodes")) };
    let whole = n / 4 * 4;
    let rows = a[..whole].chunks_exact_mut(4).zip(b[..whole].chunks_exact_mut(4));
    let factors = q.chunks_exact(4).zip(sw.chunks_exact(4)).zip(sc.chunks_exact(4));
    for ((a4, b4), ((q4, sw4), sc4)) in rows.zip(factors) {
        // Every load before the stores: no overlap test needed.
        let (q4, av, bv) = (four(q4), four(a4), four(b4));
        let na = av + ((q4 * q4) * four(sw4) + ia4);
        let nb = bv + (q4 * four(sc4) + ib4);
        a4.copy_from_slice(&na.0);
        b4.copy_from_slice(&nb.0);
    }
    // The tail (two nodes on a 50-node axis) zipped too: indexed, its bounds checks cost
    // ~1 % of an episode's instructions (callgrind, `bench_env --steps 8`).
    let tail = a[whole..].iter_mut().zip(&mut b[whole..]);
    for ((a, b), ((q, sw), sc)) in tail.zip(q[whole..].iter().zip(&sw[whole..]).zip(&sc[whole..])) {
        *a += (q * q) * sw + ia;
        *b += q * sc + ib;
    }
}

/// One row of the prefix sums: `nw = pw + w (p p)`, `nc = pc + c p` node by node, and
/// whether every `p` lies inside [`FACTOR_RANGE`] (NaN: outside). Four nodes at a time in
/// explicit lanes, as [`add_row`] (the zip form ran scalar: ~10 instructions a node).
#[cfg_attr(not(debug_assertions), inline(always))]
fn prefix_row(nw: &mut [f64], nc: &mut [f64], pw: &[f64], pc: &[f64], p: &[f64], w: f64, c: f64) -> bool {
    type F4 = Lanes<4>;
    let n = p.len();
    let (nw, nc, pw, pc) = (&mut nw[..n], &mut nc[..n], &pw[..n], &pc[..n]);
    let (lo, hi) = (F4::splat(*FACTOR_RANGE.start()), F4::splat(*FACTOR_RANGE.end()));
    let (w4, c4) = (F4::splat(w), F4::splat(c));
    let four = |x: &[f64]| -> F4 { Lanes(<[f64; 4]>::try_from(x).expect("four nodes")) };
    let whole = n / 4 * 4;
    let mut inside = F4::less_eq(lo, hi);
    let outs = nw[..whole].chunks_exact_mut(4).zip(nc[..whole].chunks_exact_mut(4));
    let ins = pw.chunks_exact(4).zip(pc.chunks_exact(4)).zip(p.chunks_exact(4));
    for ((nw4, nc4), ((pw4, pc4), p4)) in outs.zip(ins) {
        let p4 = four(p4);
        inside = F4::and(inside, F4::and(F4::less_eq(lo, p4), F4::less_eq(p4, hi)));
        nw4.copy_from_slice(&(four(pw4) + w4 * (p4 * p4)).0);
        nc4.copy_from_slice(&(four(pc4) + c4 * p4).0);
    }
    let mut ok = !F4::any(F4::not(inside));
    for l in whole..n {
        ok &= FACTOR_RANGE.contains(&p[l]);
        nw[l] = pw[l] + w * (p[l] * p[l]);
        nc[l] = pc[l] + c * p[l];
    }
    ok
}

/// [`RankineKernel::update`] as a [`SimdKernel`].
struct KernelUpdate<'a> {
    kernel: &'a mut RankineKernel,
    a: &'a mut [f64],
    b: &'a mut [f64],
    ivx: f64,
    ivy: f64,
    positions: &'a [Vec2],
    measurements: &'a [f64],
}

impl SimdKernel for KernelUpdate<'_> {
    type Output = bool;
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn run(self) -> bool {
        self.kernel.update_here(self.a, self.b, self.ivx, self.ivy, self.positions, self.measurements)
    }
}

/// One measurement, prepared: radius, `w = t̂ᵀ Σ⁻¹ t̂` and `c = t̂ᵀ Σ⁻¹ α̃`.
#[derive(Clone, Copy, Debug, Default)]
struct Prepared {
    rad: f64,
    w: f64,
    c: f64,
}

/// The amplitude-path kernel of the Rankine vortex, `Ω' = (r_max, μ)` row-major.
///
/// Eq. (25) for the Rankine vortex: `g = h t̂`, `A += w h²`, `B += h c` summed over the
/// measurements `k` of the update. Inside the core (`‖r_k‖ ≤ r_j`) `h = ‖r_k‖ / r_j` for
/// every `μ`; outside, `h = (‖r_k‖/r_j)^(−μ_l) = P_kl Q_jl` with `P_kl = ‖r_k‖^(−μ_l)`
/// and the table `Q_jl = r_j^(μ_l)` computed once. With the measurements sorted by
/// decreasing radius, those outside the core of row `j` are the first `m_j`, so
///
/// ```text
/// ΔA_jl = Q_jl² Σ_{k<m_j} w_k P_kl² + r_j⁻² Σ_{k≥m_j} w_k ‖r_k‖²
/// ΔB_jl = Q_jl  Σ_{k<m_j} c_k P_kl  + r_j⁻¹ Σ_{k≥m_j} c_k ‖r_k‖
/// ```
///
/// from prefix sums over the sorted measurements: `O(n_r n_μ + N n_μ)` per update instead
/// of `O(N n_r n_μ)`, no transcendental call per node, a few ulps of error. Radii or
/// exponents so extreme that a factor leaves [`FACTOR_RANGE`] fall back to `powf` per node.
///
/// # Deferred bands
/// The rows with the same `m_j` form a *band* `m` (contiguous: `m_j` falls as `r_j`
/// grows), and every row of band `m` receives the same sums `S_m = (Σ_{k<m} w P², Σ_{k<m}
/// c P, Σ_{k≥m} w ‖r‖², Σ_{k≥m} c ‖r‖)`. The rows chosen at a fold as *frozen*
/// ([`RankineKernel::freeze`]; the filter freezes the rows whose log posterior lies far
/// below the best, which the MAP search leaves unread) are not added to row by row: while
/// band `m` keeps its frozen rows from one update to the next, its sums are accumulated
/// once (`O(n_μ)`) in [`Deferred`], and added to those rows (`O(rows · n_μ)`, the formula
/// above with `S_m` replaced by its accumulation) only when the band's rows change (a
/// vehicle crossed some `r_j`; a band that no longer exists — the fleet shrank — likewise),
/// before a direct-form update, or at the next fold ([`RankineKernel::flush`], at most
/// [`FOLD_UPDATES`](super::FOLD_UPDATES) updates later). The other rows are added to at
/// every update. A reader sees `total + (block + pending)` ([`RankineKernel::pending`],
/// [`RankineKernel::fill_sums`]), bit for bit the value the flush will store. Which rows
/// are frozen and when a band is flushed depend on the accumulators and the measurements
/// alone, never on what was read, so the accumulators' bits are a function of the update
/// sequence. The sums accumulated are the terms the rows would have received (sums of
/// non-negative `w P²` for `A`), grouped over at most one fold block: the rounding stays
/// within that of the block sums.
#[derive(Clone, Debug)]
pub(super) struct RankineKernel {
    /// `r_max` nodes `r_j` (non-decreasing) and `1/r_j`, `1/r_j²`.
    r_max: Vec<f64>,
    inv_r: Vec<f64>,
    inv_r2: Vec<f64>,
    /// `μ` nodes `μ_l` and their spacing `dμ`.
    mu: Vec<f64>,
    dmu: f64,
    /// `Q_jl = r_j^(μ_l)`, row-major over `(j, l)` (`Q_jl²` is formed as `Q_jl · Q_jl`
    /// where it is used).
    pow_r: Vec<f64>,
    /// Whether every `Q_jl` is inside [`FACTOR_RANGE`].
    factored: bool,
    /// Scratch, grown to the largest fleet seen (no allocation once it has been seen):
    /// prepared measurements in decreasing radius, `P_kl` of the current one, prefix sums
    /// `Σ w P²`, `Σ c P` (`(N + 1) × n_μ`) and suffix sums `Σ w ‖r‖²`, `Σ c ‖r‖` (`N + 1`).
    prepared: Vec<Prepared>,
    pow_rad: Vec<f64>,
    sum_wp: Vec<f64>,
    sum_cp: Vec<f64>,
    in_w: Vec<f64>,
    in_c: Vec<f64>,
    /// The bands' sums not yet added to the rows (struct docs, "Deferred bands").
    deferred: Deferred,
}

/// [`Deferred::row`] of a row whose block sums are complete.
const NO_BAND: u32 = u32::MAX;

/// The pending sums of the bands (see [`RankineKernel`], "Deferred bands"): per band `m`
/// (`m` measurements outside the cores of its rows), its rows and the accumulation of its
/// sums `S_m` since it last started.
#[derive(Clone, Debug, Default)]
struct Deferred {
    /// Rows `lo..hi` of each band with pending sums (`lo == hi`: none pending).
    range: Vec<(usize, usize)>,
    /// Scratch: the bands' rows at the current update.
    next: Vec<(usize, usize)>,
    /// `Σ_t Σ_{k<m} w_k P_kl²` and `Σ_t Σ_{k<m} c_k P_kl` (`n_μ` per band).
    w: Vec<f64>,
    c: Vec<f64>,
    /// `Σ_t Σ_{k≥m} w_k ‖r_k‖²` and `Σ_t Σ_{k≥m} c_k ‖r_k‖` per band.
    in_w: Vec<f64>,
    in_c: Vec<f64>,
    /// The band each `r_max` row belongs to, [`NO_BAND`] when none is pending.
    row: Vec<u32>,
    /// The rows whose updates are deferred (the others are added to at every update),
    /// chosen at every fold ([`RankineKernel::freeze`]).
    frozen: Vec<bool>,
    /// Whether some row is frozen.
    any_frozen: bool,
    /// Scratch: the rows not frozen and their bands at the current update (one slot per
    /// row, so that no update allocates).
    active: Vec<(usize, usize)>,
    /// The first and last row of each chunk of the MAP search
    /// ([`SKIP_CHUNK`](super::map_search::SKIP_CHUNK) nodes).
    chunk_rows: Vec<(usize, usize)>,
}

impl RankineKernel {
    pub(super) fn new(r_max: &[f64], mu: &GridAxis) -> Self {
        let (dmu, mu) = (mu.step(), mu.nodes());
        let n_mu = mu.len();
        let pow_r: Vec<f64> = r_max.iter().flat_map(|r| mu.iter().map(move |m| r.powf(*m))).collect();
        let factored = pow_r.iter().all(|x| FACTOR_RANGE.contains(x));
        Self {
            inv_r: r_max.iter().map(|r| 1.0 / r).collect(),
            inv_r2: r_max.iter().map(|r| 1.0 / (r * r)).collect(),
            r_max: r_max.to_vec(),
            pow_rad: vec![0.0; mu.len()],
            mu,
            dmu,
            pow_r,
            factored,
            prepared: Vec::new(),
            sum_wp: Vec::new(),
            sum_cp: Vec::new(),
            in_w: Vec::new(),
            in_c: Vec::new(),
            deferred: Deferred {
                row: vec![NO_BAND; r_max.len()],
                frozen: vec![false; r_max.len()],
                active: vec![(0, 0); r_max.len()],
                chunk_rows: (0..(r_max.len() * n_mu).div_ceil(SKIP_CHUNK))
                    .map(|c| {
                        let hi = ((c + 1) * SKIP_CHUNK).min(r_max.len() * n_mu);
                        (c * SKIP_CHUNK / n_mu, (hi - 1) / n_mu)
                    })
                    .collect(),
                ..Deferred::default()
            },
        }
    }

    /// `pow_rad[l] = ‖r‖^(−μ_l) = exp(−μ_l ln ‖r‖)`. On long axes, as the product of an
    /// anchor every [`POW_ANCHOR`] nodes and the powers `exp(−i dμ ln ‖r‖)`, `i <`
    /// [`POW_ANCHOR`]: `n_μ / 8 + 8` exponentials instead of `n_μ`, one more rounding. The
    /// exponentials are [`lanes::exp`](crate::lanes::exp) eight at a time (within 1 ulp
    /// of libm's; arguments outside `[−708, 709]` give factors outside [`FACTOR_RANGE`],
    /// which the caller detects).
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn fill_pow_rad(&mut self, ln_rad: f64) {
        let n = self.mu.len();
        if n < 2 * POW_ANCHOR {
            let mu = &self.mu;
            exp_lanes_into(&mut self.pow_rad, |l| -mu[l] * ln_rad);
            return;
        }
        let mut small = [0.0; POW_ANCHOR];
        exp_lanes_into(&mut small, |i| -(i as f64) * self.dmu * ln_rad);
        // Eight anchors (one batch of lanes) per block of 8 · POW_ANCHOR nodes.
        const BLOCK: usize = 8 * POW_ANCHOR;
        for (block, mu) in self.pow_rad.chunks_mut(BLOCK).zip(self.mu.chunks(BLOCK)) {
            let mut anchors = [0.0; 8];
            let n_anchors = block.len().div_ceil(POW_ANCHOR);
            exp_lanes_into(&mut anchors[..n_anchors], |c| -mu[c * POW_ANCHOR] * ln_rad);
            for (chunk, anchor) in block.chunks_mut(POW_ANCHOR).zip(anchors) {
                if chunk.len() == POW_ANCHOR {
                    chunk.copy_from_slice(&(F8::splat(anchor) * Lanes(small)).0);
                } else {
                    for (pr, s) in chunk.iter_mut().zip(small) {
                        *pr = anchor * s;
                    }
                }
            }
        }
    }

    /// One update of `(A, B)` by the measurements (struct docs), compiled for AVX2 where
    /// available ([`with_simd`]; the same bits). Returns whether the factored form was used
    /// (`false`: the direct form, some factor outside [`FACTOR_RANGE`]).
    pub(super) fn update(
        &mut self,
        a: &mut [f64],
        b: &mut [f64],
        ivx: f64,
        ivy: f64,
        positions: &[Vec2],
        measurements: &[f64],
    ) -> bool {
        with_simd(KernelUpdate { kernel: self, a, b, ivx, ivy, positions, measurements })
    }

    #[cfg_attr(not(debug_assertions), inline(always))]
    fn update_here(
        &mut self,
        a: &mut [f64],
        b: &mut [f64],
        ivx: f64,
        ivy: f64,
        positions: &[Vec2],
        measurements: &[f64],
    ) -> bool {
        let (n, n_mu) = (positions.len(), self.mu.len());
        if self.prepared.len() < n {
            self.prepared.resize(n, Prepared::default());
            self.sum_wp.resize((n + 1) * n_mu, 0.0);
            self.sum_cp.resize((n + 1) * n_mu, 0.0);
            self.in_w.resize(n + 1, 0.0);
            self.in_c.resize(n + 1, 0.0);
        }
        // Prepare: t̂ = (−y, x)/‖r‖ (a vehicle at the centre sees no flow for any Ω: w = c = 0).
        for ((slot, p), m) in self.prepared.iter_mut().zip(positions).zip(measurements.chunks_exact(2)) {
            let rad = (p.x * p.x + p.y * p.y).sqrt();
            *slot = if rad > 0.0 {
                let (tx, ty) = (-p.y / rad, p.x / rad);
                Prepared { rad, w: tx * tx * ivx + ty * ty * ivy, c: tx * m[0] * ivx + ty * m[1] * ivy }
            } else {
                Prepared::default()
            };
        }
        let prepared = &mut self.prepared[..n];
        prepared.sort_unstable_by(|x, y| y.rad.total_cmp(&x.rad));
        // Prefix sums over the measurements outside some core (rad > r_min).
        let r_min = self.r_max[0];
        let mut ok = self.factored;
        self.sum_wp[..n_mu].fill(0.0);
        self.sum_cp[..n_mu].fill(0.0);
        for k in 0..n {
            let Prepared { rad, w, c } = self.prepared[k];
            // Row k + 1 of the prefix sums, from row k.
            let lo = (k + 1) * n_mu;
            if rad > r_min && ok {
                self.fill_pow_rad(rad.ln());
                let (done_w, next_w) = self.sum_wp.split_at_mut(lo);
                let (done_c, next_c) = self.sum_cp.split_at_mut(lo);
                let (prev_w, prev_c) = (&done_w[lo - n_mu..], &done_c[lo - n_mu..]);
                ok = prefix_row(next_w, next_c, prev_w, prev_c, &self.pow_rad, w, c);
            } else {
                self.sum_wp.copy_within(lo - n_mu..lo, lo);
                self.sum_cp.copy_within(lo - n_mu..lo, lo);
            }
        }
        if !ok {
            self.flush(a, b);
            self.update_direct(a, b, n);
            return false;
        }
        // Suffix sums of the core terms.
        self.in_w[n] = 0.0;
        self.in_c[n] = 0.0;
        for k in (0..n).rev() {
            let Prepared { rad, w, c } = self.prepared[k];
            self.in_w[k] = self.in_w[k + 1] + w * (rad * rad);
            self.in_c[k] = self.in_c[k + 1] + c * rad;
        }
        // Rows in increasing r_j: the measurements outside its core are the first m_j.
        // The bands of this update (struct docs, "Deferred bands").
        let d = &mut self.deferred;
        if d.range.len() < n + 1 {
            d.range.resize(n + 1, (0, 0));
            d.next.resize(n + 1, (0, 0));
            d.w.resize((n + 1) * n_mu, 0.0);
            d.c.resize((n + 1) * n_mu, 0.0);
            d.in_w.resize(n + 1, 0.0);
            d.in_c.resize(n + 1, 0.0);
        }
        d.next.fill((0, 0));
        // Pass 1, every row: its band `m`; a frozen row only widens its band's span. A loop
        // apart from the rows' additions: once most rows are frozen, the rows it skips no
        // longer pay for the additions' live slices (callgrind: ~60 instructions per row
        // in one loop, mostly pointer bookkeeping spilled to the stack).
        let mut active = 0;
        let mut m = n;
        for (j, &r) in self.r_max.iter().enumerate() {
            while m > 0 && self.prepared[m - 1].rad <= r {
                m -= 1;
            }
            if d.frozen[j] {
                // Band m's frozen rows lie within `next[m]` (first to last frozen row).
                let band = &mut d.next[m];
                *band = if band.0 == band.1 { (j, j + 1) } else { (band.0, j + 1) };
            } else {
                d.active[active] = (j, m);
                active += 1;
            }
        }
        // Pass 2, the rows added to at this update, in row order.
        for &(j, m) in &d.active[..active] {
            let (ia, ib) = (self.in_w[m] * self.inv_r2[j], self.in_c[m] * self.inv_r[j]);
            let (arow, brow) = (&mut a[j * n_mu..(j + 1) * n_mu], &mut b[j * n_mu..(j + 1) * n_mu]);
            if m == 0 {
                for (a, b) in arow.iter_mut().zip(brow.iter_mut()) {
                    *a += ia;
                    *b += ib;
                }
                continue;
            }
            let (sw, sc) = (&self.sum_wp[m * n_mu..(m + 1) * n_mu], &self.sum_cp[m * n_mu..(m + 1) * n_mu]);
            add_row(arow, brow, &self.pow_r[j * n_mu..(j + 1) * n_mu], sw, sc, ia, ib);
        }
        // No frozen row (the first block after a reset, a broad posterior): no band holds or
        // gets anything (a fold's flush emptied them when the rows were chosen).
        let bands = if d.any_frozen { d.range.len() } else { 0 };
        for band in 0..bands {
            let (old, new) = (d.range[band], d.next[band]);
            let span = band * n_mu..(band + 1) * n_mu;
            if new.0 == new.1 {
                // Not a band of this update (m > n or no row): what it holds goes to its rows.
                if old.0 != old.1 {
                    Self::flush_band(&self.pow_r, &self.inv_r, &self.inv_r2, d, band, a, b);
                }
                continue;
            }
            let (sw, sc) = (&self.sum_wp[span.clone()], &self.sum_cp[span.clone()]);
            if old == new {
                for ((pw, pc), (&w, &c)) in
                    d.w[span.clone()].iter_mut().zip(&mut d.c[span]).zip(sw.iter().zip(sc))
                {
                    *pw += w;
                    *pc += c;
                }
                d.in_w[band] += self.in_w[band];
                d.in_c[band] += self.in_c[band];
            } else {
                if old.0 != old.1 {
                    Self::flush_band(&self.pow_r, &self.inv_r, &self.inv_r2, d, band, a, b);
                }
                d.w[span.clone()].copy_from_slice(sw);
                d.c[span].copy_from_slice(sc);
                d.in_w[band] = self.in_w[band];
                d.in_c[band] = self.in_c[band];
                d.range[band] = new;
                for (row, _) in
                    d.row[new.0..new.1].iter_mut().zip(&d.frozen[new.0..new.1]).filter(|(_, f)| **f)
                {
                    *row = band as u32;
                }
            }
        }
        true
    }

    /// Adds band `band`'s pending sums to its rows of `(A, B)` and marks it empty: row `j`
    /// node `l` gets `(Q_jl Q_jl) Σw + Σ_in w · r_j⁻²` and `Q_jl Σc + Σ_in c · r_j⁻¹`
    /// (band 0, every measurement inside the core: the second terms only), the values
    /// [`RankineKernel::pending`] reads. The band's rows keep their [`Deferred::row`]: the
    /// caller assigns them.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn flush_band(
        pow_r: &[f64],
        inv_r: &[f64],
        inv_r2: &[f64],
        d: &mut Deferred,
        band: usize,
        a: &mut [f64],
        b: &mut [f64],
    ) {
        let n_mu = pow_r.len() / inv_r.len();
        let (lo, hi) = d.range[band];
        let (pw, pc) = (&d.w[band * n_mu..(band + 1) * n_mu], &d.c[band * n_mu..(band + 1) * n_mu]);
        for j in (lo..hi).filter(|&j| d.frozen[j]) {
            let (ia, ib) = (d.in_w[band] * inv_r2[j], d.in_c[band] * inv_r[j]);
            let (arow, brow) = (&mut a[j * n_mu..(j + 1) * n_mu], &mut b[j * n_mu..(j + 1) * n_mu]);
            if band == 0 {
                for (a, b) in arow.iter_mut().zip(brow.iter_mut()) {
                    *a += ia;
                    *b += ib;
                }
                continue;
            }
            add_row(arow, brow, &pow_r[j * n_mu..(j + 1) * n_mu], pw, pc, ia, ib);
        }
        d.range[band] = (0, 0);
    }

    /// Adds every band's pending sums to its rows of `(A, B)` (the block sums): after it
    /// the accumulators are complete. Called before a fold and by the direct form.
    pub(super) fn flush(&mut self, a: &mut [f64], b: &mut [f64]) {
        let d = &mut self.deferred;
        for band in 0..d.range.len() {
            if d.range[band].0 != d.range[band].1 {
                Self::flush_band(&self.pow_r, &self.inv_r, &self.inv_r2, d, band, a, b);
            }
        }
        d.row.fill(NO_BAND);
    }

    /// Drops every pending sum and defers no row (back to the prior, with the accumulators).
    pub(super) fn clear(&mut self) {
        self.deferred.range.fill((0, 0));
        self.deferred.row.fill(NO_BAND);
        self.deferred.frozen.fill(false);
        self.deferred.any_frozen = false;
    }

    /// Chooses the rows whose updates are deferred until the next fold: `frozen(j)` for
    /// row `j`. Only right after a [`RankineKernel::flush`] (nothing pending).
    pub(super) fn freeze(&mut self, frozen: impl Fn(usize) -> bool) {
        debug_assert!(self.deferred.row.iter().all(|&r| r == NO_BAND), "freeze with sums pending");
        for (j, f) in self.deferred.frozen.iter_mut().enumerate() {
            *f = frozen(j);
        }
        self.deferred.any_frozen = self.deferred.frozen.contains(&true);
    }

    /// Whether some row of chunk `chunk` of the MAP search has sums pending.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(super) fn chunk_pending(&self, chunk: usize) -> bool {
        let d = &self.deferred;
        d.any_frozen && {
            let (lo, hi) = d.chunk_rows[chunk];
            d.row[lo..=hi].iter().any(|&b| b != NO_BAND)
        }
    }

    /// The pending `(ΔA, ΔB)` of node `j` (row-major over `(r_max, μ)`), the very values a
    /// flush adds to its block sums; `None` when nothing is pending for its row.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(super) fn pending(&self, j: usize) -> Option<(f64, f64)> {
        let n_mu = self.mu.len();
        let (r, l) = (j / n_mu, j % n_mu);
        let band = self.deferred.row[r];
        if band == NO_BAND {
            return None;
        }
        let (d, band) = (&self.deferred, band as usize);
        let (ia, ib) = (d.in_w[band] * self.inv_r2[r], d.in_c[band] * self.inv_r[r]);
        if band == 0 {
            return Some((ia, ib));
        }
        let q = self.pow_r[j];
        Some(((q * q) * d.w[band * n_mu + l] + ia, q * d.c[band * n_mu + l] + ib))
    }

    /// The complete sums `A = total + (block + pending)`, `B` likewise, of the nodes
    /// `lo..lo + out_a.len()` (row-major over `(r_max, μ)`) into `out_a`, `out_b`: the bits of
    /// [`TwoLevel::get`](super::TwoLevel) after a flush, one row segment at a time.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub(super) fn fill_sums(
        &self,
        a: &super::TwoLevel,
        b: &super::TwoLevel,
        lo: usize,
        out_a: &mut [f64],
        out_b: &mut [f64],
    ) {
        let n_mu = self.mu.len();
        let end = lo + out_a.len();
        let mut j = lo;
        while j < end {
            let r = j / n_mu;
            let seg = j..((r + 1) * n_mu).min(end);
            let (oa, ob) =
                (&mut out_a[seg.start - lo..seg.end - lo], &mut out_b[seg.start - lo..seg.end - lo]);
            let (at, ab, bt, bb) =
                (&a.total[seg.clone()], &a.block[seg.clone()], &b.total[seg.clone()], &b.block[seg.clone()]);
            let band = self.deferred.row[r];
            let sums = oa.iter_mut().zip(ob.iter_mut()).zip(at.iter().zip(ab)).zip(bt.iter().zip(bb));
            if band == NO_BAND {
                for (((oa, ob), (&at, &ab)), (&bt, &bb)) in sums {
                    *oa = at + ab;
                    *ob = bt + bb;
                }
            } else {
                let (d, band) = (&self.deferred, band as usize);
                let (ia, ib) = (d.in_w[band] * self.inv_r2[r], d.in_c[band] * self.inv_r[r]);
                if band == 0 {
                    for (((oa, ob), (&at, &ab)), (&bt, &bb)) in sums {
                        *oa = at + (ab + ia);
                        *ob = bt + (bb + ib);
                    }
                } else {
                    let l0 = band * n_mu + seg.start - r * n_mu;
                    let q = &self.pow_r[seg.clone()];
                    let (pw, pc) = (&d.w[l0..l0 + q.len()], &d.c[l0..l0 + q.len()]);
                    for ((((oa, ob), (&at, &ab)), (&bt, &bb)), ((&q, &pw), &pc)) in
                        sums.zip(q.iter().zip(pw).zip(pc))
                    {
                        *oa = at + (ab + ((q * q) * pw + ia));
                        *ob = bt + (bb + (q * pc + ib));
                    }
                }
            }
            j = seg.end;
        }
    }

    /// The direct form, for factors outside [`FACTOR_RANGE`]: `h = (‖r‖/r_j)^(−μ_l)` by
    /// `powf` per node and measurement (`prepared[..n]` holds the measurements).
    fn update_direct(&self, a: &mut [f64], b: &mut [f64], n: usize) {
        let n_mu = self.mu.len();
        for &Prepared { rad, w, c } in &self.prepared[..n] {
            let rows = a.chunks_exact_mut(n_mu).zip(b.chunks_exact_mut(n_mu));
            for (&r, (arow, brow)) in self.r_max.iter().zip(rows) {
                for ((a, b), &mu) in arow.iter_mut().zip(brow.iter_mut()).zip(&self.mu) {
                    let h = RankineVortex::profile(r, mu, rad);
                    *a += w * h * h;
                    *b += h * c;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `(A, B)` of one update by the kernel, and by the direct sums with
    /// `RankineVortex::profile`, for the given measurement set.
    fn kernel_vs_profile(r_max: &[f64], mu: &GridAxis, positions: &[Vec2], meas: &[f64]) -> (bool, f64) {
        let (ivx, ivy) = (100.0, 50.0);
        let mut k = RankineKernel::new(r_max, mu);
        let n = r_max.len() * mu.n;
        let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
        let factored = k.update(&mut a, &mut b, ivx, ivy, positions, meas);
        let mut worst: f64 = 0.0;
        for (j, &r) in r_max.iter().enumerate() {
            for (l, mu_l) in mu.nodes().into_iter().enumerate() {
                let (mut wa, mut wb) = (0.0, 0.0);
                for (p, m) in positions.iter().zip(meas.chunks_exact(2)) {
                    let rad = p.norm();
                    if rad == 0.0 {
                        continue;
                    }
                    let (tx, ty) = (-p.y / rad, p.x / rad);
                    let h = RankineVortex::profile(r, mu_l, rad);
                    wa += (tx * tx * ivx + ty * ty * ivy) * h * h;
                    wb += (tx * m[0] * ivx + ty * m[1] * ivy) * h;
                }
                let (ga, gb) = (a[j * mu.n + l], b[j * mu.n + l]);
                worst = worst.max((ga - wa).abs() / wa.abs().max(1e-300));
                worst = worst.max((gb - wb).abs() / (wb.abs() + 1e-12 * wa.abs()).max(1e-300));
            }
        }
        (factored, worst)
    }

    /// Forty updates of fleets of 1 to 6 vehicles whose radii cross `r_max` nodes (bands
    /// start, grow, move, vanish, one beyond the fleet), some rows deferred and some not,
    /// the choice changed halfway: after every update, reading through
    /// [`RankineKernel::pending`] gives the bits a flush stores, and the accumulators equal
    /// the direct sums with `RankineVortex::profile` over every update to 1e-12.
    #[test]
    fn deferred_bands_read_what_the_flush_stores() {
        let r_max: Vec<f64> = (0..12).map(|j| 4.0 + 4.0 * j as f64).collect();
        let mu = GridAxis::new(0.0, 1.5, 20);
        let mu_nodes = mu.nodes();
        let (ivx, ivy) = (100.0, 50.0);
        let mut k = RankineKernel::new(&r_max, &mu);
        let n = r_max.len() * mu.n;
        let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
        let (mut want_a, mut want_b) = (vec![0.0; n], vec![0.0; n]);
        // Deferred rows with gaps between them; halfway, a fold's flush and another choice.
        k.freeze(|j| j % 3 != 1);
        for t in 0..40 {
            if t == 20 {
                k.flush(&mut a, &mut b);
                assert!((0..n).all(|j| k.pending(j).is_none()));
                k.freeze(|j| j >= 4);
            }
            let fleet = [3, 3, 3, 6, 6, 1, 1, 4][t / 5];
            let positions: Vec<Vec2> = (0..fleet)
                .map(|i| {
                    let (ph, rad) = (0.3 * t as f64 + i as f64, 6.0 + 7.0 * i as f64 + 0.9 * t as f64 % 9.0);
                    Vec2::new(rad * ph.cos(), rad * ph.sin())
                })
                .collect();
            let meas: Vec<f64> = (0..2 * fleet).map(|i| 0.1 * (i as f64 - 2.5) + 0.01 * t as f64).collect();
            assert!(k.update(&mut a, &mut b, ivx, ivy, &positions, &meas));
            for (j, &r) in r_max.iter().enumerate() {
                for (l, &m) in mu_nodes.iter().enumerate() {
                    for (p, me) in positions.iter().zip(meas.chunks_exact(2)) {
                        let rad = p.norm();
                        let (tx, ty) = (-p.y / rad, p.x / rad);
                        let h = RankineVortex::profile(r, m, rad);
                        want_a[j * mu.n + l] += (tx * tx * ivx + ty * ty * ivy) * h * h;
                        want_b[j * mu.n + l] += (tx * me[0] * ivx + ty * me[1] * ivy) * h;
                    }
                }
            }
            let read: Vec<(f64, f64)> = (0..n)
                .map(|j| k.pending(j).map_or((a[j], b[j]), |(pa, pb)| (a[j] + pa, b[j] + pb)))
                .collect();
            let (mut flushed, mut fa, mut fb) = (k.clone(), a.clone(), b.clone());
            flushed.flush(&mut fa, &mut fb);
            for j in 0..n {
                assert_eq!(
                    (read[j].0.to_bits(), read[j].1.to_bits()),
                    (fa[j].to_bits(), fb[j].to_bits()),
                    "update {t}, node {j}"
                );
                assert!((fa[j] - want_a[j]).abs() <= 1e-12 * want_a[j].abs(), "update {t}, node {j}: A");
                assert!(
                    (fb[j] - want_b[j]).abs() <= 1e-12 * (want_b[j].abs() + want_a[j]),
                    "update {t}, node {j}: B"
                );
            }
            // Some updates keep a band: something is still pending.
            if t == 2 {
                assert!((0..n).any(|j| k.pending(j).is_some()));
            }
        }
    }

    #[test]
    fn rankine_kernel_matches_the_profile() {
        // Measurements inside some cores and outside others, two at the same radius, one at
        // the centre: the prefix-sum form equals the direct sums to a few ulps.
        let positions = [
            Vec2::new(30.0, -40.0),
            Vec2::new(3.0, 4.0),
            Vec2::new(-50.0, 0.0),
            Vec2::new(0.0, 0.0),
            Vec2::new(12.0, 9.0),
            Vec2::new(0.0, 120.0),
        ];
        let meas = [0.3, 0.2, -0.1, 0.05, 0.2, -0.3, 0.0, 0.0, 0.1, 0.1, -0.2, 0.0];
        let r_max = [2.0, 10.0, 15.0, 31.0, 64.0];
        let (factored, worst) = kernel_vs_profile(&r_max, &GridAxis::new(0.0, 1.5, 50), &positions, &meas);
        assert!(factored);
        assert!(worst < 1e-13, "factored kernel off by {worst}");
        // Long μ axes: several blocks of eight anchors, the last one partial.
        for n_mu in [64, 65, 300] {
            let (factored, worst) =
                kernel_vs_profile(&r_max, &GridAxis::new(0.0, 1.5, n_mu), &positions, &meas);
            assert!(factored, "{n_mu} μ nodes: the factored form must be used");
            assert!(worst < 1e-13, "factored kernel ({n_mu} μ nodes) off by {worst}");
        }
        let (factored, worst) = kernel_vs_profile(&r_max, &GridAxis::new(0.1, 0.9, 5), &positions, &meas);
        assert!(factored);
        assert!(worst < 1e-13, "factored kernel (short μ axis) off by {worst}");
        // Exponents so large that r_j^μ leaves the factor range: the direct fallback.
        let (factored, worst) = kernel_vs_profile(&r_max, &GridAxis::new(0.0, 80.0, 17), &positions, &meas);
        assert!(!factored);
        assert!(worst < 1e-13, "direct kernel off by {worst}");
        // No measurement at all, and one at the centre only: no change.
        let (_, worst) =
            kernel_vs_profile(&r_max, &GridAxis::new(0.0, 1.0, 20), &[Vec2::zeros()], &[0.0, 0.0]);
        assert_eq!(worst, 0.0);
    }
}
