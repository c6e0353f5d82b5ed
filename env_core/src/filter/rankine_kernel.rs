//! The Rankine kernel of the amplitude path: eq. (25) with the flow of eqs. (7)-(8),
//! `g = h(‖r‖/r_max, μ) t̂`, factored into prefix sums so that an update costs
//! `O(n_r n_μ + N n_μ)` and no transcendental call per node.
//!
//! Used when the flow offers [`AmplitudeKernel::Rankine`](crate::flow::AmplitudeKernel)
//! through [`FlowModel::amplitude_kernel`](crate::flow::FlowModel::amplitude_kernel).

use super::GridAxis;
use crate::flow::{RankineVortex, Vec2};
use crate::lanes::{F8, SimdKernel, exp, with_simd};

/// Bounds inside which the factors `‖r‖^(−μ)`, `r_j^μ` (and their squares) are used.
const FACTOR_RANGE: std::ops::RangeInclusive<f64> = 1e-100..=1e100;

/// Spacing of the exactly computed anchors of `‖r‖^(−μ_l)` along a long `μ` axis.
const POW_ANCHOR: usize = 8;

/// `dst[i] = exp(arg(i))` by [`exp`] eight lanes at a time.
#[inline(always)]
fn exp_lanes_into(dst: &mut [f64], arg: impl Fn(usize) -> f64) {
    for (c, chunk) in dst.chunks_mut(8).enumerate() {
        let x = F8::from_fn(|k| if k < chunk.len() { arg(c * 8 + k) } else { 0.0 });
        chunk.copy_from_slice(&exp(x).0[..chunk.len()]);
    }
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
    #[inline(always)]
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
}

impl RankineKernel {
    pub(super) fn new(r_max: &[f64], mu: &GridAxis) -> Self {
        let (dmu, mu) = (mu.step(), mu.nodes());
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
        }
    }

    /// `pow_rad[l] = ‖r‖^(−μ_l) = exp(−μ_l ln ‖r‖)`. On long axes, as the product of an
    /// anchor every [`POW_ANCHOR`] nodes and the powers `exp(−i dμ ln ‖r‖)`, `i <`
    /// [`POW_ANCHOR`]: `n_μ / 8 + 8` exponentials instead of `n_μ`, one more rounding. The
    /// exponentials are [`lanes::exp`](crate::lanes::exp) eight at a time (within 1 ulp
    /// of libm's; arguments outside `[−708, 709]` give factors outside [`FACTOR_RANGE`],
    /// which the caller detects).
    #[inline(always)]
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
                for (pr, s) in chunk.iter_mut().zip(small) {
                    *pr = anchor * s;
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

    #[inline(always)]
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
                // A fold rather than a short-circuiting `all`: one vectorised pass.
                let (lo_f, hi_f) = (*FACTOR_RANGE.start(), *FACTOR_RANGE.end());
                ok = self.pow_rad.iter().fold(true, |ok, &x| ok & (x >= lo_f) & (x <= hi_f));
                let (done_w, next_w) = self.sum_wp.split_at_mut(lo);
                let (done_c, next_c) = self.sum_cp.split_at_mut(lo);
                let (prev_w, prev_c) = (&done_w[lo - n_mu..], &done_c[lo - n_mu..]);
                let (next_w, next_c) = (&mut next_w[..n_mu], &mut next_c[..n_mu]);
                // Zipped slices of one length: no bounds check, the compiler vectorises.
                for ((((nw, nc), &pw), &pc), &p) in
                    next_w.iter_mut().zip(next_c.iter_mut()).zip(prev_w).zip(prev_c).zip(&self.pow_rad)
                {
                    *nw = pw + w * (p * p);
                    *nc = pc + c * p;
                }
            } else {
                self.sum_wp.copy_within(lo - n_mu..lo, lo);
                self.sum_cp.copy_within(lo - n_mu..lo, lo);
            }
        }
        if !ok {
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
        let mut m = n;
        let rows = a.chunks_exact_mut(n_mu).zip(b.chunks_exact_mut(n_mu));
        for (j, (arow, brow)) in rows.enumerate() {
            let r = self.r_max[j];
            while m > 0 && self.prepared[m - 1].rad <= r {
                m -= 1;
            }
            let (ia, ib) = (self.in_w[m] * self.inv_r2[j], self.in_c[m] * self.inv_r[j]);
            if m == 0 {
                for (a, b) in arow.iter_mut().zip(brow.iter_mut()) {
                    *a += ia;
                    *b += ib;
                }
                continue;
            }
            let (sw, sc) = (&self.sum_wp[m * n_mu..(m + 1) * n_mu], &self.sum_cp[m * n_mu..(m + 1) * n_mu]);
            let q = &self.pow_r[j * n_mu..(j + 1) * n_mu];
            // `Q²` as `q * q` here rather than loaded from a table (the same rounding as the
            // table had, one memory stream less: this loop is bound by loads and stores).
            for ((((a, b), &q), &sw), &sc) in arow.iter_mut().zip(brow.iter_mut()).zip(q).zip(sw).zip(sc) {
                *a += (q * q) * sw + ia;
                *b += q * sc + ib;
            }
        }
        true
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
