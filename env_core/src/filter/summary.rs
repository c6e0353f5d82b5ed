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
    /// (call it when a summary is needed, not per measurement).
    pub fn summary(&self) -> PosteriorSummary {
        let mut out = PosteriorSummary::default();
        self.summary_into(&mut Vec::new(), &mut out);
        out
    }

    /// [`GridFilter::summary`] into `out`, with `scratch` as the grid-sized working buffer
    /// of the generic path (once sized by a first call, not allocated again). The
    /// amplitude path needs no grid buffer (`scratch` stays untouched): one pass over its
    /// accumulators (`AmpCore::mass_sums`), which allocates a few small vectors per call
    /// (of the amplitude axis's length and of the products of the axes before and after
    /// it: 50 entries each on the paper's grid). The env calls this once per decision and
    /// at reset.
    pub fn summary_into(&self, scratch: &mut Vec<f64>, out: &mut PosteriorSummary) {
        let map_index = self.map_index();
        let m = self.shape.len();
        out.marginals.resize_with(m, Vec::new);
        for (marg, &n) in out.marginals.iter_mut().zip(&self.shape) {
            marg.clear();
            marg.resize(n, 0.0);
        }
        // e = exp(L − max), S = Σ e, T = Σ e (L − max); p = e / S and
        // H = −Σ p ln p = ln S − T / S. The marginals are first summed in `e`, then scaled.
        let (sum, weighted) = match &self.core {
            Core::Amplitude(c) => {
                // One pass over the accumulators, no grid buffer (`AmpCore::mass_sums`).
                let v = &self.nodes[c.axis];
                let iv = (map_index / c.inner) % v.len();
                let j = (map_index / c.inner / v.len()) * c.inner + map_index % c.inner;
                let (a, b) = c.sums(j);
                let max = amp_log(v[iv], a, b, c.half_c());
                let sums = c.mass_sums(v, max);
                // The outer spans and the inner indices are row-major over the axes
                // before and after the amplitude axis.
                let (before, after) = (&self.shape[..c.axis], &self.shape[c.axis + 1..]);
                for (d, marg) in out.marginals.iter_mut().enumerate() {
                    if d == c.axis {
                        marg.copy_from_slice(&sums.amp);
                        continue;
                    }
                    let (axes, d_in, span_sums) = if d < c.axis {
                        (before, d, &sums.outer)
                    } else {
                        (after, d - c.axis - 1, &sums.inner)
                    };
                    let inner = stride(axes, d_in);
                    for (k, &x) in span_sums.iter().enumerate() {
                        marg[(k / inner) % axes[d_in]] += x;
                    }
                }
                (sums.sum, sums.weighted)
            }
            Core::Generic { .. } => {
                scratch.resize(self.len, 0.0);
                let mass = &mut scratch[..];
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
                for (d, marg) in out.marginals.iter_mut().enumerate() {
                    let (n, inner) = (self.shape[d], stride(&self.shape, d));
                    // Bin i of axis d sums the chunks k ≡ i (mod n) in increasing k.
                    for block in mass.chunks_exact(n * inner) {
                        for (mi, chunk) in marg.iter_mut().zip(block.chunks_exact(inner)) {
                            *mi += chunk.iter().sum::<f64>();
                        }
                    }
                }
                (sum, weighted)
            }
        };
        let inv = 1.0 / sum;
        for p in out.marginals.iter_mut().flatten() {
            *p *= inv;
        }
        let entropy = sum.ln() - weighted * inv;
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
