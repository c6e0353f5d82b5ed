//! The recursive Bayesian grid filter of eqs. (23)-(25).
//!
//! The parameters `Ω` of a [`FlowModel`] are estimated on a box grid ([`GridSpec`]) over
//! their bounds. The prior is uniform over the grid nodes (Section II-C: no information
//! besides the bounds). After every measurement step of all `N` vehicles the posterior is
//! multiplied by the Gaussian likelihood (24) of each vehicle's noisy flow measurement
//! `α̃_k = f(r_k; Ω) + η_k`, `η_k ~ N(0, Σ)`, `Σ = diag(σ_x², σ_y²)`, and renormalised (25).
//!
//! | file | what it holds | equation |
//! |---|---|---|
//! | `mod.rs` | [`GridFilter`]: state, measurement checks, update dispatch, log posterior, normalisation, MAP entry points; [`LOG_FLOOR`], [`LOG_CEIL`], the two-level sums | (23), (25) |
//! | `grid.rs` | [`GridAxis`], [`GridSpec`], [`MAX_NODES`]; flat indices: [`ravel`], [`unravel`], [`unravel_iter`], [`stride`] | the grid over `Ω` (Section IV) |
//! | `config.rs` | [`FilterConfig`] (grid, `σ`, path), [`FilterPath`] and their validation | `Σ = diag(σ_x², σ_y²)` of (24) |
//! | `generic.rs` | the generic update: brute force over the full grid | (24)-(25) |
//! | `amplitude.rs` | the amplitude path: accumulators `A`, `B`, `C`, `L = −½v²A + vB − ½C`, the shape kernel `g = f(r; Ω_a = 1)` | (25) |
//! | `rankine_kernel.rs` | the factored Rankine kernel of the amplitude path (prefix sums over measurements sorted by radius; the updates of rows far below the best deferred by band until a band change or the fold) | (7)-(8) in (25) |
//! | `map_search.rs` | the MAP search: full scan (generic), row skip test and windowed row search (amplitude) | `Ω̂`, after (25) |
//! | `summary.rs` | [`PosteriorSummary`]: MAP, mean, standard deviation, marginals, entropy; 2-D log marginals | (23) normalised |
//!
//! Everything is kept in log space: the state is an *unnormalised* log posterior
//! `L(Ω) = Σ_t Σ_k −½ (f_k(Ω) − α̃_k)ᵀ Σ⁻¹ (f_k(Ω) − α̃_k)` (the uniform prior is `log 1 = 0`
//! everywhere; the constants `−log(2π σ_x σ_y)` of (24) are the same at every node and are
//! dropped, they cancel in the coefficient `β`). Summaries normalise on demand by
//! subtracting the maximum before exponentiating, so the posterior stays finite and sums
//! to 1 even when every likelihood underflows in linear space. Log values are clamped to
//! `[LOG_FLOOR, LOG_CEIL]`, so not even an overflowing residual can produce a NaN.
//!
//! Two update paths share one interface ([`GridFilter`]), chosen by [`FilterPath`]:
//!
//! * **generic**: brute force over the full grid, any [`FlowModel`]: for every node and
//!   every measurement the model's flow is evaluated and the log-likelihood added,
//!   `O(Π nᵢ · N)` per update.
//! * **amplitude**: exact, for flows linear in one amplitude parameter `v = Ω_a`
//!   ([`FlowModel::amplitude_index`]), `f(r; Ω) = v · g(r; Ω')` with `Ω'` the other
//!   parameters. Then `L(Ω', v) = −½ v² A(Ω') + v B(Ω') − ½ C`, with the two accumulators
//!   `A = Σ gᵀ Σ⁻¹ g` and `B = Σ gᵀ Σ⁻¹ α̃` kept over the grid of `Ω'` only, and the scalar
//!   `C = Σ α̃ᵀ Σ⁻¹ α̃` (PAPER_NOTES.md, filter section). This is not an approximation.
//!   For the Rankine vortex `g = h(‖r‖/r_max, μ) t̂` with `t̂` independent of `Ω`, so
//!   `A += w h²`, `B += h c` with `w = Σᵢ t̂ᵢ²/σᵢ²`, `c = Σᵢ t̂ᵢ α̃ᵢ/σᵢ²`; outside the core
//!   `h = (‖r‖/r_max)^(−μ) = ‖r‖^(−μ) · r_max^μ` factors into a per-measurement and a
//!   precomputed table, and with the measurements sorted by radius the sums over them
//!   become prefix sums: `O(n_r n_μ + N n_μ)` per update, a multiply-add or two per node
//!   and no transcendental call (≈ 2 µs for 50³ and N = 5 when every row is updated; rows
//!   far below the best value get their sums only when their band changes or the block is
//!   folded — the same terms, grouped); a flow offers this kernel through
//!   [`FlowModel::amplitude_kernel`]. Other amplitude models get `g` from
//!   [`FlowModel::velocity`] at `Ω_a = 1`, `O(Π_{i≠a} nᵢ · N)` per update.
//!
//! Both paths keep their running sums in two levels (a block folded into a total every
//! 32 updates), so over a whole mission the two agree to better than 1e-9 in the
//! normalised log posterior.
//!
//! Layout and tie-break: grid nodes are numbered by a *flat index*, row-major over the axes
//! in the order of [`FlowModel::params`] (the last axis varies fastest; [`ravel`] and
//! [`unravel`] convert). The MAP is the node
//! of largest log posterior; among exactly equal values, the **lowest flat index** wins
//! (exact ties are common, PAPER_NOTES.md). Both paths use the same rule, and the
//! amplitude path's `O(grid²)` search gives the same node as a full-grid argmax of its own
//! log posterior.
//!
//! ```
//! use env_core::filter::{FilterConfig, GridFilter};
//! use env_core::flow::{FlowModel, RankineVortex, Vec2};
//!
//! let mut filter = GridFilter::new(RankineVortex, &FilterConfig::default()).unwrap();
//! let truth = [30.0, 0.5, 0.8];
//! let positions = [Vec2::new(20.0, 5.0), Vec2::new(-10.0, 40.0)];
//! let mut measurements = [0.0; 4];
//! for (k, p) in positions.iter().enumerate() {
//!     let f = RankineVortex.velocity(&truth, *p);
//!     measurements[2 * k] = f.x;
//!     measurements[2 * k + 1] = f.y;
//! }
//! filter.update(&positions, &measurements).unwrap();
//! let summary = filter.summary();
//! assert!((summary.mass_total() - 1.0).abs() < 1e-12);
//! ```

mod amplitude;
mod config;
mod generic;
mod grid;
mod map_search;
mod rankine_kernel;
mod summary;

pub use config::{FilterConfig, FilterPath};
pub use grid::{GridAxis, GridSpec, MAX_NODES, ravel, stride, unravel, unravel_iter};
pub use summary::PosteriorSummary;

use crate::error::{Error, Result};
use crate::flow::{FlowModel, Vec2};
use amplitude::AmpCore;
use grid::node_from_flat;
use std::sync::Arc;

/// Lowest value a log posterior entry takes: far below any reachable finite value, it
/// keeps every entry finite (an overflowing residual or a NaN flow maps here).
pub const LOG_FLOOR: f64 = -1e300;
/// Highest value a log posterior entry takes (only reachable through overflow).
pub const LOG_CEIL: f64 = 1e300;

/// `x` clamped to `[LOG_FLOOR, LOG_CEIL]`, NaN to the floor: every log posterior entry of
/// both paths passes through it.
#[cfg_attr(not(debug_assertions), inline(always))]
#[allow(clippy::manual_clamp)] // `f64::clamp` keeps NaN; this must map it to the floor
fn clamp_log(x: f64) -> f64 {
    // `f64::max` returns the other operand for NaN, so NaN also maps to the floor.
    x.max(LOG_FLOOR).min(LOG_CEIL)
}

/// `exp(d)` for `d ≤ 0`, skipping the call where it is exactly 0 (`d < −746`; most of a
/// sharp posterior) or exactly 1 (`d = 0`), bit-identical to `f64::exp` otherwise.
#[cfg_attr(not(debug_assertions), inline(always))]
fn exp_rel(d: f64) -> f64 {
    // `d == 0` (the MAP node; every node of a flat posterior, e.g. the prior at reset):
    // exp(0) = 1 exactly, without the call.
    if d < -746.0 {
        0.0
    } else if d == 0.0 {
        1.0
    } else {
        d.exp()
    }
}

/// Updates between two folds of a [`TwoLevel`] sum.
const FOLD_UPDATES: u32 = 32;

/// A per-node running sum kept in two levels for accuracy: the hot path adds into `block`,
/// which is folded into `total` every [`FOLD_UPDATES`] updates. The rounding error then
/// grows like `√(terms per block) + √(blocks)` instead of `√(terms)`, which keeps the two
/// filter paths within 1e-9 of each other over long missions, for free on the hot path.
#[derive(Clone, Debug)]
struct TwoLevel {
    /// Sum of every folded block.
    total: Vec<f64>,
    /// Sum since the last fold.
    block: Vec<f64>,
}

impl TwoLevel {
    /// `n` zero sums.
    fn new(n: usize) -> Self {
        Self { total: vec![0.0; n], block: vec![0.0; n] }
    }

    /// Every sum back to 0 (no allocation).
    fn clear(&mut self) {
        self.total.fill(0.0);
        self.block.fill(0.0);
    }

    /// `total += block; block = 0`, each total passed through `map`.
    fn fold(&mut self, map: impl Fn(f64) -> f64) {
        for (t, b) in self.total.iter_mut().zip(self.block.iter_mut()) {
            *t = map(*t + *b);
            *b = 0.0;
        }
    }

    /// The running sum of node `j`, `total + block`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn get(&self, j: usize) -> f64 {
        self.total[j] + self.block[j]
    }
}

// ---------------------------------------------------------------------------------------
// The filter
// ---------------------------------------------------------------------------------------

/// The state of the path in use.
#[derive(Clone, Debug)]
enum Core {
    /// The full unnormalised log posterior, flat row-major.
    Generic { log_post: TwoLevel },
    /// The two accumulators.
    Amplitude(Box<AmpCore>),
}

/// The recursive Bayesian grid filter, eqs. (23)-(25). See the [module docs](self).
///
/// Built once per mission; [`GridFilter::update`] never allocates.
#[derive(Clone, Debug)]
pub struct GridFilter {
    model: Arc<dyn FlowModel>,
    config: FilterConfig,
    path: FilterPath,
    shape: Vec<usize>,
    nodes: Vec<Vec<f64>>,
    len: usize,
    /// `[1/σ_x², 1/σ_y²]`.
    inv_var: [f64; 2],
    updates: u64,
    measurements: u64,
    /// Scratch `Ω` of one node.
    omega: Vec<f64>,
    core: Core,
}

impl GridFilter {
    /// A filter for `model` with the uniform prior, after validating `config` against it
    /// ([`FilterConfig::validate_for`]; field names as in the config, e.g. `grid.axes[1].n`).
    pub fn new<M: FlowModel + 'static>(model: M, config: &FilterConfig) -> Result<Self> {
        // A flow offering the Rankine kernel is the Rankine vortex, whose domain is the
        // box of its parameter specs: the per-axis checks then cover every node.
        config.validate_inner(&model, FilterConfig::box_domain(&model))?;
        let path = config.resolve_path(&model)?;
        let shape = config.grid.shape();
        let nodes: Vec<Vec<f64>> = config.grid.axes.iter().map(GridAxis::nodes).collect();
        let len = config.grid.len();
        let m = shape.len();
        let core = match path {
            FilterPath::Amplitude => {
                let axis = model.amplitude_index().expect("resolved amplitude path");
                Core::Amplitude(Box::new(AmpCore::new(&model, config, &shape, &nodes, axis)))
            }
            _ => Core::Generic { log_post: TwoLevel::new(len) },
        };
        let [sx, sy] = config.sigma;
        Ok(Self {
            model: Arc::new(model),
            config: config.clone(),
            path,
            shape,
            nodes,
            len,
            inv_var: [1.0 / (sx * sx), 1.0 / (sy * sy)],
            updates: 0,
            measurements: 0,
            omega: vec![0.0; m],
            core,
        })
    }

    /// Back to the uniform prior (no allocation).
    pub fn reset(&mut self) {
        match &mut self.core {
            Core::Generic { log_post } => log_post.clear(),
            Core::Amplitude(c) => c.clear(),
        }
        self.updates = 0;
        self.measurements = 0;
    }

    /// The model.
    pub fn model(&self) -> &dyn FlowModel {
        &*self.model
    }

    /// The configuration the filter was built from.
    pub fn config(&self) -> &FilterConfig {
        &self.config
    }

    /// The update path in use: `Generic` or `Amplitude` (never `Auto`).
    pub fn path(&self) -> FilterPath {
        self.path
    }

    /// Number of nodes on each axis.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// Total number of grid nodes `Π nᵢ`.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always `false`: a validated grid has at least one node.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nodes of axis `axis`, increasing.
    pub fn axis_nodes(&self, axis: usize) -> &[f64] {
        &self.nodes[axis]
    }

    /// Writes the parameters `Ω` of node `flat` into `omega` (`M` entries).
    pub fn node_into(&self, flat: usize, omega: &mut [f64]) {
        node_from_flat(flat, &self.shape, &self.nodes, omega);
    }

    /// The parameters `Ω` of node `flat`.
    pub fn node(&self, flat: usize) -> Vec<f64> {
        let mut omega = vec![0.0; self.shape.len()];
        self.node_into(flat, &mut omega);
        omega
    }

    /// The flat (row-major) index of the node with per-axis indices `index`.
    pub fn flat_index(&self, index: &[usize]) -> usize {
        ravel(index, &self.shape)
    }

    /// Number of updates (measurement steps) since the prior.
    pub fn n_updates(&self) -> u64 {
        self.updates
    }

    /// Number of vehicle measurements assimilated since the prior.
    pub fn n_measurements(&self) -> u64 {
        self.measurements
    }

    /// Eq. (25): multiplies the posterior by the likelihood (24) of one measurement step of
    /// all `N` vehicles (`positions[k]` = `r_k`, `measurements` = `α̃` as `2N` numbers
    /// `f̃_x,1, f̃_y,1, f̃_x,2, …`), in log space.
    ///
    /// Errors (the state is unchanged): `measurements` of length ≠ `2N`, a non-finite
    /// `positions[k]` or `measurements[k]`. Never allocates.
    pub fn update(&mut self, positions: &[Vec2], measurements: &[f64]) -> Result<()> {
        if measurements.len() != 2 * positions.len() {
            return Err(Error::config(
                "measurements",
                format!("{} values", measurements.len()),
                format!("2 per vehicle position ({})", 2 * positions.len()),
            ));
        }
        if let Some(k) = positions.iter().position(|p| !(p.x.is_finite() && p.y.is_finite())) {
            let p = positions[k];
            return Err(Error::config(
                format!("positions[{k}]"),
                format!("({}, {})", p.x, p.y),
                "finite x, y",
            ));
        }
        if let Some(k) = measurements.iter().position(|m| !m.is_finite()) {
            return Err(Error::config(
                format!("measurements[{k}]"),
                measurements[k],
                "a finite flow component",
            ));
        }
        let [ivx, ivy] = self.inv_var;
        match &mut self.core {
            Core::Generic { log_post } => generic::generic_update(
                &*self.model,
                &self.shape,
                &self.nodes,
                &mut self.omega,
                &mut log_post.block,
                ivx,
                ivy,
                positions,
                measurements,
            ),
            Core::Amplitude(core) => {
                core.update(&*self.model, &self.nodes, &mut self.omega, ivx, ivy, positions, measurements)
            }
        }
        self.updates += 1;
        if self.updates % u64::from(FOLD_UPDATES) == 0 {
            match &mut self.core {
                Core::Generic { log_post } => log_post.fold(clamp_log),
                Core::Amplitude(c) => c.fold(&self.nodes[c.axis]),
            }
        }
        self.measurements += positions.len() as u64;
        Ok(())
    }

    /// The unnormalised log posterior `L` of every node (row-major) into `out`
    /// (`len()` entries): the sum of the log-likelihoods (24) of all measurements so far,
    /// without their constant `−log(2π σ_x σ_y)`, the same in both paths up to rounding.
    /// Equal up to one additive constant to [`GridFilter::log_posterior_into`].
    ///
    /// # Panics
    /// If `out.len() != self.len()`.
    pub fn raw_log_posterior_into(&self, out: &mut [f64]) {
        assert_eq!(out.len(), self.len, "output length must be the grid size");
        match &self.core {
            Core::Generic { log_post } => {
                for (j, d) in out.iter_mut().enumerate() {
                    *d = clamp_log(log_post.get(j));
                }
            }
            Core::Amplitude(c) => c.raw_log_posterior_into(&self.nodes[c.axis], out),
        }
    }

    /// Eqs. (23)/(25) normalised: the log of the posterior mass of every node (row-major),
    /// `L − max L − ln Σ exp(L − max L)`, into `out` (`len()` entries). Finite; `exp` of it
    /// sums to 1.
    pub fn log_posterior_into(&self, out: &mut [f64]) {
        self.raw_log_posterior_into(out);
        let max = out.iter().copied().fold(LOG_FLOOR, f64::max);
        let sum: f64 = out.iter().map(|&l| exp_rel(l - max)).sum();
        let ln_sum = sum.ln();
        for l in out.iter_mut() {
            // (L − max) first: exact near the peak, whatever the size of max.
            *l = (*l - max) - ln_sum;
        }
    }

    /// The normalised log posterior, [`GridFilter::log_posterior_into`].
    pub fn log_posterior(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.len];
        self.log_posterior_into(&mut out);
        out
    }

    /// The posterior mass of every node (row-major), summing to 1, into `out`.
    pub fn posterior_into(&self, out: &mut [f64]) {
        self.raw_log_posterior_into(out);
        let max = out.iter().copied().fold(LOG_FLOOR, f64::max);
        let mut sum = 0.0;
        for l in out.iter_mut() {
            *l = exp_rel(*l - max);
            sum += *l;
        }
        let inv = 1.0 / sum;
        for p in out.iter_mut() {
            *p *= inv;
        }
    }

    /// The posterior mass of every node, [`GridFilter::posterior_into`].
    pub fn posterior(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.len];
        self.posterior_into(&mut out);
        out
    }

    /// Flat index of the MAP node: the largest log posterior, the lowest flat index among
    /// exact ties. Generic path: one scan of the grid. Amplitude path: `O(Π_{i≠a} nᵢ)`,
    /// using the concavity of `L` in the amplitude: the row of the last MAP is searched
    /// first, then every row whose peak `B²/2A` (plus a rounding margin) is not below the
    /// best so far, tested without a division (`SkipTest`, vectorised over chunks of
    /// rows), at a few nodes around `v* = B/A` (the full row where rounding could
    /// matter); nearly every row is skipped (~2 µs for 50³). It returns the same node as
    /// an argmax of [`GridFilter::raw_log_posterior_into`] with the same tie-break,
    /// whatever row it starts from.
    pub fn map_index(&self) -> usize {
        match &self.core {
            Core::Generic { log_post } => map_search::generic_map(log_post, self.len),
            Core::Amplitude(c) => c.map_index(&self.nodes[c.axis]),
        }
    }

    /// The MAP estimate `Ω̂` ([`GridFilter::map_index`]) into `omega`.
    pub fn map_into(&self, omega: &mut [f64]) {
        self.node_into(self.map_index(), omega);
    }

    /// The MAP estimate `Ω̂`, the paper's "best estimate of the flow-field parameters".
    pub fn map(&self) -> Vec<f64> {
        self.node(self.map_index())
    }
}
