//! Posterior summaries of eq. (23) normalised: [`PosteriorSummary`] (MAP, mean, standard
//! deviation, marginals, entropy) in one pass over the grid, and the 2-D log marginals of
//! [`GridFilter::log_marginal_2d`].
//!
//! With `e(Ω) = exp(L(Ω) − max L)`, `S = Σ e` and `T = Σ e (L − max L)`, the posterior
//! mass is `p = e / S` and its entropy `H = −Σ p ln p = ln S − T / S` (nats).

use super::amplitude::amp_log;
use super::grid::{stride, unravel_iter};
use super::{Core, GridFilter, LOG_FLOOR, exp_rel};
use crate::error::{Error, Result};

// ---------------------------------------------------------------------------------------

/// Posterior summaries, all computed in one pass over the grid by [`GridFilter::summary`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PosteriorSummary {
    /// Flat index of the MAP node (lowest flat index among exact ties).
    pub map_index: usize,
    /// The MAP estimate `Ω̂`, eq. (25) and the text after it.
    pub map: Vec<f64>,
    /// Posterior mean of each parameter (over the grid mass).
    pub mean: Vec<f64>,
    /// Posterior standard deviation of each parameter.
    pub std_dev: Vec<f64>,
    /// Marginal posterior mass of each axis, one `Vec` of `nᵢ` entries per axis, each
    /// summing to 1.
    pub marginals: Vec<Vec<f64>>,
    /// Entropy of the grid mass `−Σ p ln p` (nats); `ln(Π nᵢ)` for the uniform prior.
    pub entropy: f64,
}

impl PosteriorSummary {
    /// Total mass of the first marginal (1 up to rounding): a cheap sanity check.
    pub fn mass_total(&self) -> f64 {
        self.marginals.first().map_or(0.0, |m| m.iter().sum())
    }
}

impl GridFilter {
    /// MAP, mean, standard deviation, marginals and entropy in one pass over the grid
    /// (allocates one grid-sized buffer; call it when a summary is needed, not per
    /// measurement).
    pub fn summary(&self) -> PosteriorSummary {
        let mut out = PosteriorSummary::default();
        self.summary_into(&mut Vec::new(), &mut out);
        out
    }

    /// [`GridFilter::summary`] into `out`, with `scratch` as the grid-sized working buffer:
    /// once both have been sized by a first call, no allocation (the env calls this once
    /// per decision).
    pub fn summary_into(&self, scratch: &mut Vec<f64>, out: &mut PosteriorSummary) {
        scratch.resize(self.len, 0.0);
        let mass = &mut scratch[..];
        let map_index = self.map_index();
        // One pass: e = exp(L − max), S = Σ e, T = Σ e (L − max); p = e / S and
        // H = −Σ p ln p = ln S − T / S. The amplitude path skips the rows far below the
        // MAP (bit-identical: `AmpCore::exp_mass_into`).
        // Spans of `span` consecutive nodes known to be all zero (amplitude path).
        let mut zero = Vec::new();
        let mut span = self.len;
        let (sum, weighted) = match &self.core {
            Core::Amplitude(c) => {
                let v = &self.nodes[c.axis];
                let iv = (map_index / c.inner) % v.len();
                let j = (map_index / c.inner / v.len()) * c.inner + map_index % c.inner;
                let max = amp_log(v[iv], c.a.get(j), c.b.get(j), c.half_c());
                span = v.len() * c.inner;
                c.exp_mass_into(v, max, mass, &mut zero)
            }
            Core::Generic { .. } => {
                self.raw_log_posterior_into(mass);
                let max = mass.iter().copied().fold(LOG_FLOOR, f64::max);
                let (mut sum, mut weighted) = (0.0, 0.0);
                for l in mass.iter_mut() {
                    let d = *l - max;
                    let e = exp_rel(d);
                    sum += e;
                    weighted += e * d;
                    *l = e;
                }
                (sum, weighted)
            }
        };
        // Whether nodes `[lo, lo + n)` lie in one all-zero span: their mass is exactly 0,
        // and adding exact zeros leaves every sum below unchanged (bit-identical).
        let is_zero = |lo: usize, n: usize| {
            n > 0 && n <= span && lo / span == (lo + n - 1) / span && zero.get(lo / span) == Some(&true)
        };
        let inv = 1.0 / sum;
        for (k, block) in mass.chunks_mut(span).enumerate() {
            if !is_zero(k * span, block.len()) {
                for p in block {
                    *p *= inv;
                }
            }
        }
        let entropy = sum.ln() - weighted * inv;
        let m = self.shape.len();
        out.marginals.resize_with(m, Vec::new);
        for d in 0..m {
            let n = self.shape[d];
            let inner = stride(&self.shape, d);
            let marg = &mut out.marginals[d];
            marg.clear();
            marg.resize(n, 0.0);
            // Bin i of axis d sums the chunks k ≡ i (mod n) in increasing k, as
            // `marg[k % n] += Σ chunk_k` does, without a division per chunk.
            // Spans of zero mass skipped whole (a block, or a chunk of one).
            for (kb, block) in mass.chunks_exact(n * inner).enumerate() {
                let lo = kb * n * inner;
                if is_zero(lo, n * inner) {
                    continue;
                }
                // (Short chunks are summed without the test, which would cost more.)
                let check = inner >= 8 && span < self.len;
                for (i, (mi, chunk)) in marg.iter_mut().zip(block.chunks_exact(inner)).enumerate() {
                    if !(check && is_zero(lo + i * inner, inner)) {
                        *mi += chunk.iter().sum::<f64>();
                    }
                }
            }
        }
        out.mean.resize(m, 0.0);
        out.std_dev.resize(m, 0.0);
        for d in 0..m {
            let x = &self.nodes[d];
            let marg = &out.marginals[d];
            let mu: f64 = marg.iter().zip(x).map(|(p, x)| p * x).sum();
            let var: f64 = marg.iter().zip(x).map(|(p, x)| p * (x - mu) * (x - mu)).sum();
            out.mean[d] = mu;
            out.std_dev[d] = var.max(0.0).sqrt();
        }
        out.map_index = map_index;
        out.map.resize(m, 0.0);
        self.node_into(map_index, &mut out.map);
        out.entropy = if entropy.is_finite() { entropy.max(0.0) } else { 0.0 };
    }

    /// Entropy of the uniform prior, `ln(Π nᵢ)` (nats): the normaliser of the entropy.
    pub fn max_entropy(&self) -> f64 {
        (self.len as f64).ln()
    }

    /// The log of the 2-D marginal posterior mass of the axes `i < j`, row-major over
    /// `(i_i, i_j)` (`nᵢ · nⱼ` entries): `ln Σ_{other axes} p`, computed per cell as
    /// `max + ln Σ exp(l − max)` from the normalised log posterior
    /// ([`GridFilter::log_posterior_into`]), so cells of vanishing mass stay finite.
    ///
    /// Errors: `i ≥ j` or `j ≥ M` (field `axes`).
    pub fn log_marginal_2d(&self, i: usize, j: usize) -> Result<Vec<f64>> {
        let shape = &self.shape[..];
        if !(i < j && j < shape.len()) {
            return Err(Error::config("axes", format!("({i}, {j})"), format!("i < j < {}", shape.len())));
        }
        let mut logp = vec![0.0; self.len];
        self.log_posterior_into(&mut logp);
        let cells = shape[i] * shape[j];
        let cell_of = |flat: usize| {
            let (mut a, mut b) = (0, 0);
            for (d, k) in unravel_iter(flat, shape) {
                if d == i {
                    a = k;
                } else if d == j {
                    b = k;
                }
            }
            a * shape[j] + b
        };
        // Two passes: the maximum of each cell, then the sum of exp(l - max).
        let mut max = vec![f64::NEG_INFINITY; cells];
        for (flat, &l) in logp.iter().enumerate() {
            let c = cell_of(flat);
            max[c] = max[c].max(l);
        }
        let mut sum = vec![0.0; cells];
        for (flat, &l) in logp.iter().enumerate() {
            let c = cell_of(flat);
            sum[c] += (l - max[c]).exp();
        }
        Ok(max.iter().zip(&sum).map(|(m, s)| m + s.ln()).collect())
    }
}
