//! The recursive Bayesian grid filter of eqs. (23)-(25).
//!
//! The parameters `Ω` of a [`FlowModel`] are estimated on a box grid ([`GridSpec`]) over
//! their bounds. The prior is uniform over the grid nodes (Section II-C: no information
//! besides the bounds). After every measurement step of all `N` vehicles the posterior is
//! multiplied by the Gaussian likelihood (24) of each vehicle's noisy flow measurement
//! `α̃_k = f(r_k; Ω) + η_k`, `η_k ~ N(0, Σ)`, `Σ = diag(σ_x², σ_y²)`, and renormalised (25).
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
//!   and no transcendental call (≈ 2 µs for 50³ and N = 5). Other amplitude models get `g`
//!   from [`FlowModel::velocity`] at `Ω_a = 1`, `O(Π_{i≠a} nᵢ · N)` per update.
//!
//! Both paths keep their running sums in two levels (a block folded into a total every
//! 32 updates), so over a whole mission the two agree to better than 1e-9 in the
//! normalised log posterior.
//!
//! Layout and tie-break: grid nodes are numbered by a *flat index*, row-major over the axes
//! in the order of [`FlowModel::params`] (the last axis varies fastest). The MAP is the node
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

use crate::config::Validate;
use crate::error::{Error, Result};
use crate::flow::{AnyFlow, FlowModel, RankineVortex, Vec2};
use serde::{Deserialize, Serialize};
use std::any::Any;
use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Lowest value a log posterior entry takes: far below any reachable finite value, it
/// keeps every entry finite (an overflowing residual or a NaN flow maps here).
pub const LOG_FLOOR: f64 = -1e300;
/// Highest value a log posterior entry takes (only reachable through overflow).
pub const LOG_CEIL: f64 = 1e300;
/// Largest number of grid nodes accepted (`2²⁶ ≈ 6.7e7`, 512 MiB of `f64`).
pub const MAX_NODES: usize = 1 << 26;

#[inline(always)]
#[allow(clippy::manual_clamp)] // `f64::clamp` keeps NaN; this must map it to the floor
fn clamp_log(x: f64) -> f64 {
    // `f64::max` returns the other operand for NaN, so NaN also maps to the floor.
    x.max(LOG_FLOOR).min(LOG_CEIL)
}

/// Log posterior of the amplitude path at amplitude `v`, from the accumulators `a`, `b`
/// and half the measurement-only sum `half_c = ½ Σ α̃ᵀ Σ⁻¹ α̃`: `−½ v² A + v B − ½ C`, the
/// same sum of log-likelihoods as the generic path. The single formula used for the
/// materialised log posterior and the MAP search alike, so both agree bit for bit.
#[inline(always)]
fn amp_log(v: f64, a: f64, b: f64, half_c: f64) -> f64 {
    clamp_log(v * b - 0.5 * (v * v) * a - half_c)
}

/// `exp(d)` for `d ≤ 0`, skipping the call where it is exactly 0 (`d < −746`; most of a
/// sharp posterior), bit-identical to `f64::exp` otherwise.
#[inline(always)]
fn exp_rel(d: f64) -> f64 {
    if d < -746.0 { 0.0 } else { d.exp() }
}

/// Updates between two folds of a [`TwoLevel`] sum.
const FOLD_UPDATES: u32 = 32;

/// A per-node running sum kept in two levels for accuracy: the hot path adds into `block`,
/// which is folded into `total` every [`FOLD_UPDATES`] updates. The rounding error then
/// grows like `√(terms per block) + √(blocks)` instead of `√(terms)`, which keeps the two
/// filter paths within 1e-9 of each other over long missions, for free on the hot path.
#[derive(Clone, Debug)]
struct TwoLevel {
    total: Vec<f64>,
    block: Vec<f64>,
}

impl TwoLevel {
    fn new(n: usize) -> Self {
        Self { total: vec![0.0; n], block: vec![0.0; n] }
    }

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

    #[inline(always)]
    fn get(&self, j: usize) -> f64 {
        self.total[j] + self.block[j]
    }
}

// ---------------------------------------------------------------------------------------
// Grid specification
// ---------------------------------------------------------------------------------------

/// One axis of the box grid: `n` nodes spaced evenly from `lower` to `upper`, both
/// included (`n = 1`: the single node is the midpoint).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridAxis {
    /// First node (unit of the parameter). Must be finite, `≤ upper`, inside the
    /// parameter's domain.
    pub lower: f64,
    /// Last node (unit of the parameter). Must be finite, `≥ lower`, inside the
    /// parameter's domain.
    pub upper: f64,
    /// Number of nodes, at least 1.
    pub n: usize,
}

impl GridAxis {
    /// An axis of `n` nodes from `lower` to `upper`.
    pub const fn new(lower: f64, upper: f64, n: usize) -> Self {
        Self { lower, upper, n }
    }

    /// Spacing of the nodes (0 for `n ≤ 1`).
    pub fn step(&self) -> f64 {
        if self.n <= 1 { 0.0 } else { (self.upper - self.lower) / (self.n - 1) as f64 }
    }

    /// Node `i`: `lower + i · step`, the last node exactly `upper`; the midpoint if `n = 1`.
    pub fn node(&self, i: usize) -> f64 {
        if self.n == 1 {
            0.5 * (self.lower + self.upper)
        } else if i + 1 == self.n {
            self.upper
        } else {
            self.lower + self.step() * i as f64
        }
    }

    /// All `n` nodes, in increasing order.
    pub fn nodes(&self) -> Vec<f64> {
        (0..self.n).map(|i| self.node(i)).collect()
    }

    /// Checks `n ≥ 1` and finite `lower ≤ upper` (field names relative to the axis).
    pub fn validate(&self) -> Result<()> {
        if self.n == 0 {
            return Err(Error::config("n", 0, "at least 1 node"));
        }
        if !self.lower.is_finite() {
            return Err(Error::config("lower", self.lower, "a finite number"));
        }
        if !self.upper.is_finite() {
            return Err(Error::config("upper", self.upper, "a finite number"));
        }
        if self.lower > self.upper {
            return Err(Error::config("upper", self.upper, format!("at least lower = {}", self.lower)));
        }
        if self.n > 1 && self.lower == self.upper {
            return Err(Error::config(
                "upper",
                self.upper,
                format!("above lower = {} when n > 1 (distinct nodes)", self.lower),
            ));
        }
        Ok(())
    }
}

/// A box grid over the parameters `Ω`: one [`GridAxis`] per parameter, in the order of
/// [`FlowModel::params`]. Any shape is allowed; nodes are numbered row-major (last axis
/// fastest).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    /// The axes, one per parameter of the model.
    pub axes: Vec<GridAxis>,
}

impl Default for GridSpec {
    /// The paper's grid for the Rankine vortex, [`GridSpec::paper`].
    fn default() -> Self {
        Self::paper()
    }
}

impl GridSpec {
    /// The 50 × 50 × 50 grid of Section IV for the Rankine vortex `(r_max, v_max, μ)`:
    /// `r_max ∈ [2, 100]` (step 2; `r_max = 0` is degenerate), `v_max ∈ [0.02, 1]` and
    /// `μ ∈ [0.02, 1]` (steps 0.02), covering the paper's prior box
    /// `(0, 100] × [0.01, 1] × [0, 1]` and holding its truth `(30, 0.5, 0.8)` as a node.
    pub fn paper() -> Self {
        Self {
            axes: vec![
                GridAxis::new(2.0, 100.0, 50),
                GridAxis::new(0.02, 1.0, 50),
                GridAxis::new(0.02, 1.0, 50),
            ],
        }
    }

    /// Number of nodes on each axis.
    pub fn shape(&self) -> Vec<usize> {
        self.axes.iter().map(|a| a.n).collect()
    }

    /// Total number of nodes `Π nᵢ` (saturating).
    pub fn len(&self) -> usize {
        self.axes.iter().fold(1usize, |acc, a| acc.saturating_mul(a.n))
    }

    /// Whether the grid has no node (some axis has `n = 0`; such a grid fails validation).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Model-independent checks: at least one axis, every axis valid, at most
    /// [`MAX_NODES`] nodes. Field names relative to the grid (`axes[1].n`).
    pub fn validate_shape(&self) -> Result<()> {
        if self.axes.is_empty() {
            return Err(Error::config("axes", "[]", "one axis per model parameter"));
        }
        for (i, axis) in self.axes.iter().enumerate() {
            axis.validate().map_err(|e| e.in_field(&format!("axes[{i}]")))?;
        }
        let len = self.len();
        if len > MAX_NODES {
            return Err(Error::config("axes", format!("{len} nodes"), format!("at most {MAX_NODES} nodes")));
        }
        Ok(())
    }

    /// Full checks for `model`: [`GridSpec::validate_shape`], one axis per parameter, and
    /// every node inside the model's parameter domain ([`FlowModel::validate`]).
    pub fn validate(&self, model: &dyn FlowModel) -> Result<()> {
        self.validate_for_model(model, false)
    }

    /// [`GridSpec::validate`]; with `box_domain` (a model whose domain is the box of its
    /// [`ParamSpec`](crate::flow::ParamSpec)s, such as the Rankine vortex) the per-axis
    /// checks already cover every node and the node-by-node [`FlowModel::validate`] is
    /// skipped (it costs ~1.5 ms on 50³).
    fn validate_for_model(&self, model: &dyn FlowModel, box_domain: bool) -> Result<()> {
        self.validate_shape()?;
        let specs = model.params();
        if self.axes.len() != specs.len() {
            return Err(Error::config(
                "axes",
                format!("{} axes", self.axes.len()),
                format!("exactly {} axes for the {} model", specs.len(), model.name()),
            ));
        }
        // Per axis, against the parameter's range: the error names the end that is out.
        for (i, (axis, spec)) in self.axes.iter().zip(specs).enumerate() {
            for (end, value) in [("lower", axis.lower), ("upper", axis.upper)] {
                if !spec.contains(value) {
                    return Err(Error::config(
                        format!("axes[{i}].{end}"),
                        value,
                        format!("inside the domain of {}: {}", spec.name, spec.range_text()),
                    ));
                }
            }
            if let Some(x) = axis.nodes().into_iter().find(|&x| !spec.contains(x)) {
                return Err(Error::config(
                    format!("axes[{i}]"),
                    format!("node {x}"),
                    format!("nodes inside the domain of {}: {}", spec.name, spec.range_text()),
                ));
            }
        }
        if box_domain {
            return Ok(());
        }
        // Every node against the model's own check (a model may restrict more than a box).
        let nodes: Vec<Vec<f64>> = self.axes.iter().map(GridAxis::nodes).collect();
        let shape = self.shape();
        let mut omega = vec![0.0; shape.len()];
        for flat in 0..self.len() {
            node_from_flat(flat, &shape, &nodes, &mut omega);
            if let Err(e) = model.validate(&omega) {
                return Err(Error::config(
                    "axes",
                    format!("node {omega:?}"),
                    format!("nodes in the domain ({e})"),
                ));
            }
        }
        Ok(())
    }
}

/// Writes the parameters of node `flat` (row-major over `shape`) into `omega`.
fn node_from_flat(flat: usize, shape: &[usize], nodes: &[Vec<f64>], omega: &mut [f64]) {
    let mut rem = flat;
    for d in (0..shape.len()).rev() {
        omega[d] = nodes[d][rem % shape[d]];
        rem /= shape[d];
    }
}

// ---------------------------------------------------------------------------------------
// Filter configuration
// ---------------------------------------------------------------------------------------

/// Which update path the filter uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FilterPath {
    /// `amplitude` when the model has an amplitude parameter
    /// ([`FlowModel::amplitude_index`] is `Some`), else `generic` (default: the fastest
    /// exact path available).
    #[default]
    Auto,
    /// Brute force over the full grid, any model: `O(Π nᵢ · N)` per update.
    Generic,
    /// The exact two-accumulator update for flows linear in an amplitude parameter:
    /// `O(Π_{i≠a} nᵢ · N)` per update, `O(n_r n_μ + N n_μ)` for the Rankine vortex. An
    /// error for models without one.
    Amplitude,
}

impl fmt::Display for FilterPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FilterPath::Auto => "auto",
            FilterPath::Generic => "generic",
            FilterPath::Amplitude => "amplitude",
        })
    }
}

/// Settings of the grid filter, as written in configs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// The parameter grid (default: the paper's 50³ grid for the Rankine vortex,
    /// [`GridSpec::paper`]). The prior is uniform over its nodes.
    pub grid: GridSpec,
    /// Measurement noise standard deviations `[σ_x, σ_y]` of eq. (24) (length / time;
    /// default `[0.1, 0.1]`, DESIGN.md: the paper does not give σ). Each must be finite,
    /// in `[1e-150, 1e150]` so that `σ⁻²` is a normal finite number.
    pub sigma: [f64; 2],
    /// Update path (default `auto`).
    pub path: FilterPath,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self { grid: GridSpec::paper(), sigma: [0.1, 0.1], path: FilterPath::Auto }
    }
}

impl Validate for FilterConfig {
    /// Model-independent checks (grid shape, σ). [`FilterConfig::validate_for`] adds the
    /// checks against a model.
    fn validate(&self) -> Result<()> {
        self.grid.validate_shape().map_err(|e| e.in_field("grid"))?;
        for (i, &s) in self.sigma.iter().enumerate() {
            if !(s.is_finite() && (1e-150..=1e150).contains(&s)) {
                return Err(Error::config(format!("sigma[{i}]"), s, "[1e-150, 1e150] (a positive finite σ)"));
            }
        }
        Ok(())
    }
}

impl FilterConfig {
    /// All checks for `model`: [`Validate::validate`], the grid against the model's
    /// parameters and domain, and the path (`amplitude` needs an amplitude parameter).
    pub fn validate_for(&self, model: &dyn FlowModel) -> Result<()> {
        self.validate_inner(model, false)
    }

    fn validate_inner(&self, model: &dyn FlowModel, box_domain: bool) -> Result<()> {
        Validate::validate(self)?;
        self.grid.validate_for_model(model, box_domain).map_err(|e| e.in_field("grid"))?;
        self.resolve_path(model).map(|_| ())
    }

    /// The path used for `model`: `Generic` or `Amplitude`, never `Auto`.
    pub fn resolve_path(&self, model: &dyn FlowModel) -> Result<FilterPath> {
        match (self.path, model.amplitude_index()) {
            (FilterPath::Generic, _) | (FilterPath::Auto, None) => Ok(FilterPath::Generic),
            (FilterPath::Auto | FilterPath::Amplitude, Some(a)) if a < model.dim() => {
                Ok(FilterPath::Amplitude)
            }
            _ => Err(Error::config(
                "path",
                self.path,
                format!("`auto` or `generic`: the {} model has no amplitude parameter", model.name()),
            )),
        }
    }
}

// ---------------------------------------------------------------------------------------
// The filter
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

/// Shape kernel of the amplitude path: how `g(r; Ω')` is obtained.
#[derive(Clone, Debug)]
enum Kernel {
    /// The Rankine vortex: `g = h t̂`, `h` from the radial profile, factored (see
    /// [`RankineKernel`]).
    Rankine(Box<RankineKernel>),
    /// Any amplitude model: `g = f(r; Ω' with Ω_a = 1)` from [`FlowModel::velocity`].
    Shape,
}

/// State of the amplitude path (boxed in [`Core`]: much larger than the generic state).
#[derive(Clone, Debug)]
struct AmpCore {
    /// Index `a` of the amplitude parameter.
    axis: usize,
    /// `Π_{d<a} n_d`.
    outer: usize,
    /// `Π_{d>a} n_d`.
    inner: usize,
    /// Accumulator `A(Ω') = Σ gᵀ Σ⁻¹ g`, over the grid without the amplitude axis.
    a: TwoLevel,
    /// Accumulator `B(Ω') = Σ gᵀ Σ⁻¹ α̃`.
    b: TwoLevel,
    /// `C = Σ α̃ᵀ Σ⁻¹ α̃` (the same at every node), as `[total, block]`.
    c: [f64; 2],
    /// Whether the windowed MAP search is safe on this amplitude axis (uniform enough,
    /// more than 5 nodes).
    window_ok: bool,
    /// `max |v|` over the amplitude nodes.
    v_abs_max: f64,
    /// The row of `Ω'` of the last MAP found: where the next MAP search starts.
    map_row: RowHint,
    kernel: Kernel,
}

/// A row index remembered across MAP searches (`&self`), only ever a starting point: the
/// search returns the same node whatever it holds. Relaxed atomic, so the filter stays
/// `Sync`.
#[derive(Debug, Default)]
struct RowHint(AtomicUsize);

impl Clone for RowHint {
    fn clone(&self) -> Self {
        Self(AtomicUsize::new(self.0.load(Ordering::Relaxed)))
    }
}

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

/// Whether `model` is the Rankine vortex (by type), for the specialised kernel.
fn is_rankine(model: &dyn Any) -> bool {
    model.downcast_ref::<RankineVortex>().is_some()
        || matches!(model.downcast_ref::<AnyFlow>(), Some(AnyFlow::Rankine(_)))
}

impl GridFilter {
    /// A filter for `model` with the uniform prior, after validating `config` against it
    /// ([`FilterConfig::validate_for`]; field names as in the config, e.g. `grid.axes[1].n`).
    pub fn new<M: FlowModel + 'static>(model: M, config: &FilterConfig) -> Result<Self> {
        let rankine = is_rankine(&model);
        config.validate_inner(&model, rankine)?;
        let path = config.resolve_path(&model)?;
        let shape = config.grid.shape();
        let nodes: Vec<Vec<f64>> = config.grid.axes.iter().map(GridAxis::nodes).collect();
        let len = config.grid.len();
        let m = shape.len();
        let core = match path {
            FilterPath::Amplitude => {
                let axis = model.amplitude_index().expect("resolved amplitude path");
                let outer: usize = shape[..axis].iter().product();
                let inner: usize = shape[axis + 1..].iter().product();
                let amp = &config.grid.axes[axis];
                let v_abs_max = amp.lower.abs().max(amp.upper.abs());
                let dv = amp.step();
                let window_ok = amp.n > 5 && dv > 0.0 && 400.0 * f64::EPSILON * v_abs_max < dv;
                let kernel = if rankine && axis == RankineVortex::V_MAX {
                    let mu = &config.grid.axes[RankineVortex::MU];
                    Kernel::Rankine(Box::new(RankineKernel::new(&nodes[RankineVortex::R_MAX], mu)))
                } else {
                    Kernel::Shape
                };
                Core::Amplitude(Box::new(AmpCore {
                    axis,
                    outer,
                    inner,
                    a: TwoLevel::new(outer * inner),
                    b: TwoLevel::new(outer * inner),
                    c: [0.0; 2],
                    window_ok,
                    v_abs_max,
                    map_row: RowHint::default(),
                    kernel,
                }))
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
            Core::Amplitude(c) => {
                c.a.clear();
                c.b.clear();
                c.c = [0.0; 2];
            }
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
        index.iter().zip(&self.shape).fold(0, |acc, (&i, &n)| acc * n + i)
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
            Core::Generic { log_post } => generic_update(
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
                core.c[1] +=
                    measurements.chunks_exact(2).map(|m| m[0] * m[0] * ivx + m[1] * m[1] * ivy).sum::<f64>();
                match &mut core.kernel {
                    Kernel::Rankine(k) => {
                        k.update(&mut core.a.block, &mut core.b.block, ivx, ivy, positions, measurements)
                    }
                    Kernel::Shape => shape_update(
                        &*self.model,
                        &self.shape,
                        &self.nodes,
                        core.axis,
                        &mut self.omega,
                        &mut core.a.block,
                        &mut core.b.block,
                        ivx,
                        ivy,
                        positions,
                        measurements,
                    ),
                }
            }
        }
        self.updates += 1;
        if self.updates % u64::from(FOLD_UPDATES) == 0 {
            match &mut self.core {
                Core::Generic { log_post } => log_post.fold(clamp_log),
                Core::Amplitude(c) => {
                    c.a.fold(|x| x);
                    c.b.fold(|x| x);
                    c.c = [c.c[0] + c.c[1], 0.0];
                }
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
            Core::Amplitude(c) => {
                let v = &self.nodes[c.axis];
                let nv = v.len();
                let half_c = 0.5 * (c.c[0] + c.c[1]);
                for o in 0..c.outer {
                    for (iv, &vv) in v.iter().enumerate() {
                        let dst = &mut out[(o * nv + iv) * c.inner..(o * nv + iv + 1) * c.inner];
                        for (i, d) in dst.iter_mut().enumerate() {
                            let j = o * c.inner + i;
                            *d = amp_log(vv, c.a.get(j), c.b.get(j), half_c);
                        }
                    }
                }
            }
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
            Core::Generic { log_post } => {
                let mut best = 0;
                let mut best_l = clamp_log(log_post.get(0));
                for i in 1..self.len {
                    let l = clamp_log(log_post.get(i));
                    if l > best_l {
                        best = i;
                        best_l = l;
                    }
                }
                best
            }
            Core::Amplitude(c) => {
                let v = &self.nodes[c.axis];
                let nv = v.len();
                let rows = RowSearch::new(v, self.config.grid.axes[c.axis].step(), c.v_abs_max, c.window_ok);
                let half_c = 0.5 * (c.c[0] + c.c[1]);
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
    }

    /// The MAP estimate `Ω̂` ([`GridFilter::map_index`]) into `omega`.
    pub fn map_into(&self, omega: &mut [f64]) {
        self.node_into(self.map_index(), omega);
    }

    /// The MAP estimate `Ω̂`, the paper's "best estimate of the flow-field parameters".
    pub fn map(&self) -> Vec<f64> {
        self.node(self.map_index())
    }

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
        self.raw_log_posterior_into(mass);
        let map_index = self.map_index();
        // One pass: e = exp(L − max), S = Σ e, T = Σ e (L − max); p = e / S and
        // H = −Σ p ln p = ln S − T / S.
        let max = mass.iter().copied().fold(LOG_FLOOR, f64::max);
        let (mut sum, mut weighted) = (0.0, 0.0);
        for l in mass.iter_mut() {
            let d = *l - max;
            let e = exp_rel(d);
            sum += e;
            weighted += e * d;
            *l = e;
        }
        let inv = 1.0 / sum;
        for p in mass.iter_mut() {
            *p *= inv;
        }
        let entropy = sum.ln() - weighted * inv;
        let m = self.shape.len();
        out.marginals.resize_with(m, Vec::new);
        for d in 0..m {
            let n = self.shape[d];
            let inner: usize = self.shape[d + 1..].iter().product();
            let marg = &mut out.marginals[d];
            marg.clear();
            marg.resize(n, 0.0);
            for (k, chunk) in mass.chunks_exact(inner).enumerate() {
                marg[k % n] += chunk.iter().sum::<f64>();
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

    /// Posterior mean of each parameter ([`GridFilter::summary`]).
    pub fn mean(&self) -> Vec<f64> {
        self.summary().mean
    }

    /// Posterior standard deviation of each parameter ([`GridFilter::summary`]).
    pub fn std_dev(&self) -> Vec<f64> {
        self.summary().std_dev
    }

    /// Marginal posterior mass of each axis ([`GridFilter::summary`]).
    pub fn marginals(&self) -> Vec<Vec<f64>> {
        self.summary().marginals
    }

    /// Entropy of the grid mass in nats ([`GridFilter::summary`]).
    pub fn entropy(&self) -> f64 {
        self.summary().entropy
    }

    /// Entropy of the uniform prior, `ln(Π nᵢ)` (nats): the normaliser of the entropy.
    pub fn max_entropy(&self) -> f64 {
        (self.len as f64).ln()
    }
}

/// Rows tested at once by the MAP search of the amplitude path.
const SKIP_CHUNK: usize = 32;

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
struct SkipTest {
    /// `s (t + ½C − 64ε ½C)`, or NaN (never skip).
    t0: f64,
    /// `s 64ε vm` and `s 32ε vm²`.
    kb: f64,
    ka: f64,
}

impl SkipTest {
    const K: f64 = 64.0 * f64::EPSILON;

    fn new(t: f64, half_c: f64, vm: f64) -> Self {
        let s = 2.0 / (1.0 + Self::K);
        let t0 = s * ((t + half_c) - Self::K * half_c.abs());
        let t0 = if t > LOG_FLOOR && t0.is_finite() { t0 } else { f64::NAN };
        Self { t0, kb: s * (Self::K * vm), ka: s * (0.5 * Self::K * (vm * vm)) }
    }

    /// Whether the row with accumulators `a`, `b` cannot reach or tie `t` (branch-free).
    #[inline(always)]
    fn skips(&self, a: f64, b: f64) -> bool {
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
struct RowSearch<'a> {
    v: &'a [f64],
    dv: f64,
    inv_dv: f64,
    v_abs_max: f64,
    window_ok: bool,
}

impl<'a> RowSearch<'a> {
    fn new(v: &'a [f64], dv: f64, v_abs_max: f64, window_ok: bool) -> Self {
        Self { v, dv, inv_dv: if dv > 0.0 { 1.0 / dv } else { 0.0 }, v_abs_max, window_ok }
    }

    /// `amp_log` over `v[lo..hi]`: the first index of the largest value, and the value.
    #[inline(always)]
    fn scan(&self, lo: usize, hi: usize, a: f64, b: f64, half_c: f64) -> (usize, f64) {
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
    fn argmax(&self, a: f64, b: f64, half_c: f64) -> (usize, f64) {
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

/// Generic path of eq. (25): for every node, add the log-likelihood (24) of each
/// measurement, `−½ Σ_k (f_k − α̃_k)ᵀ Σ⁻¹ (f_k − α̃_k)`.
#[allow(clippy::too_many_arguments)]
fn generic_update(
    model: &dyn FlowModel,
    shape: &[usize],
    nodes: &[Vec<f64>],
    omega: &mut [f64],
    log_post: &mut [f64],
    ivx: f64,
    ivy: f64,
    positions: &[Vec2],
    measurements: &[f64],
) {
    let last = shape.len() - 1;
    let n_last = shape[last];
    for (row, chunk) in log_post.chunks_exact_mut(n_last).enumerate() {
        // Ω of the row (all axes but the last), row-major.
        let mut rem = row;
        for d in (0..last).rev() {
            omega[d] = nodes[d][rem % shape[d]];
            rem /= shape[d];
        }
        for (l, &x) in chunk.iter_mut().zip(&nodes[last]) {
            omega[last] = x;
            let mut chi2 = 0.0;
            for (p, m) in positions.iter().zip(measurements.chunks_exact(2)) {
                let f = model.velocity(omega, *p);
                let (dx, dy) = (f.x - m[0], f.y - m[1]);
                chi2 += dx * dx * ivx + dy * dy * ivy;
            }
            *l = clamp_log(*l - 0.5 * chi2);
        }
    }
}

/// Amplitude path for any amplitude model: `g = f(r; Ω' with Ω_a = 1)`,
/// `A += gᵀ Σ⁻¹ g`, `B += gᵀ Σ⁻¹ α̃`.
#[allow(clippy::too_many_arguments)]
fn shape_update(
    model: &dyn FlowModel,
    shape: &[usize],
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
        let mut rem = j;
        for d in (0..shape.len()).rev() {
            if d != axis {
                omega[d] = nodes[d][rem % shape[d]];
                rem /= shape[d];
            }
        }
        for (p, m) in positions.iter().zip(measurements.chunks_exact(2)) {
            let g = model.velocity(omega, *p);
            *aj += g.x * g.x * ivx + g.y * g.y * ivy;
            *bj += g.x * m[0] * ivx + g.y * m[1] * ivy;
        }
    }
}

/// Spacing of the exactly computed anchors of `‖r‖^(−μ_l)` along a long `μ` axis.
const POW_ANCHOR: usize = 8;

/// Bounds inside which the factors `‖r‖^(−μ)`, `r_j^μ` (and their squares) are used.
const FACTOR_RANGE: std::ops::RangeInclusive<f64> = 1e-100..=1e100;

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
struct RankineKernel {
    /// `r_max` nodes `r_j` (non-decreasing) and `1/r_j`, `1/r_j²`.
    r_max: Vec<f64>,
    inv_r: Vec<f64>,
    inv_r2: Vec<f64>,
    /// `μ` nodes `μ_l` and their spacing `dμ`.
    mu: Vec<f64>,
    dmu: f64,
    /// `Q_jl = r_j^(μ_l)` and `Q_jl²`, row-major over `(j, l)`.
    pow_r: Vec<f64>,
    pow_r2: Vec<f64>,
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
    fn new(r_max: &[f64], mu: &GridAxis) -> Self {
        let (dmu, mu) = (mu.step(), mu.nodes());
        let pow_r: Vec<f64> = r_max.iter().flat_map(|r| mu.iter().map(move |m| r.powf(*m))).collect();
        let factored = pow_r.iter().all(|x| FACTOR_RANGE.contains(x));
        Self {
            inv_r: r_max.iter().map(|r| 1.0 / r).collect(),
            inv_r2: r_max.iter().map(|r| 1.0 / (r * r)).collect(),
            r_max: r_max.to_vec(),
            pow_rad: vec![0.0; mu.len()],
            pow_r2: pow_r.iter().map(|q| q * q).collect(),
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
    /// [`POW_ANCHOR`]: `n_μ / 8 + 8` calls to `exp` instead of `n_μ`, one more rounding.
    fn fill_pow_rad(&mut self, ln_rad: f64) {
        let n = self.mu.len();
        if n < 2 * POW_ANCHOR {
            for (pr, &mu) in self.pow_rad.iter_mut().zip(&self.mu) {
                *pr = (-mu * ln_rad).exp();
            }
            return;
        }
        let mut small = [0.0; POW_ANCHOR];
        for (i, s) in small.iter_mut().enumerate() {
            *s = (-(i as f64) * self.dmu * ln_rad).exp();
        }
        for (chunk, anchor_mu) in self.pow_rad.chunks_mut(POW_ANCHOR).zip(self.mu.iter().step_by(POW_ANCHOR))
        {
            let anchor = (-anchor_mu * ln_rad).exp();
            for (pr, s) in chunk.iter_mut().zip(small) {
                *pr = anchor * s;
            }
        }
    }

    fn update(
        &mut self,
        a: &mut [f64],
        b: &mut [f64],
        ivx: f64,
        ivy: f64,
        positions: &[Vec2],
        measurements: &[f64],
    ) {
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
                ok = self.pow_rad.iter().all(|x| FACTOR_RANGE.contains(x));
                let (done_w, next_w) = self.sum_wp.split_at_mut(lo);
                let (done_c, next_c) = self.sum_cp.split_at_mut(lo);
                let (prev_w, prev_c) = (&done_w[lo - n_mu..], &done_c[lo - n_mu..]);
                for l in 0..n_mu {
                    let p = self.pow_rad[l];
                    next_w[l] = prev_w[l] + w * (p * p);
                    next_c[l] = prev_c[l] + c * p;
                }
            } else {
                self.sum_wp.copy_within(lo - n_mu..lo, lo);
                self.sum_cp.copy_within(lo - n_mu..lo, lo);
            }
        }
        if !ok {
            return self.update_direct(a, b, n);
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
            let (q, q2) = (&self.pow_r[j * n_mu..(j + 1) * n_mu], &self.pow_r2[j * n_mu..(j + 1) * n_mu]);
            for l in 0..n_mu {
                arow[l] += q2[l] * sw[l] + ia;
                brow[l] += q[l] * sc[l] + ib;
            }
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

    #[test]
    fn axis_nodes_inclusive_and_midpoint() {
        let a = GridAxis::new(2.0, 100.0, 50);
        let n = a.nodes();
        assert_eq!(n.len(), 50);
        assert_eq!(n[0], 2.0);
        assert_eq!(n[49], 100.0);
        assert_eq!(n[14], 30.0);
        assert_eq!(GridAxis::new(1.0, 3.0, 1).nodes(), vec![2.0]);
        assert_eq!(GridAxis::new(0.0, 0.0, 0).validate().unwrap_err().field(), Some("n"));
    }

    /// `(A, B)` of one update by the kernel, and by the direct sums with
    /// `RankineVortex::profile`, for the given measurement set.
    fn kernel_vs_profile(r_max: &[f64], mu: &GridAxis, positions: &[Vec2], meas: &[f64]) -> (bool, f64) {
        let (ivx, ivy) = (100.0, 50.0);
        let mut k = RankineKernel::new(r_max, mu);
        let n = r_max.len() * mu.n;
        let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
        k.update(&mut a, &mut b, ivx, ivy, positions, meas);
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
        (k.factored, worst)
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

    #[test]
    fn rankine_detection() {
        assert!(is_rankine(&RankineVortex));
        assert!(is_rankine(&AnyFlow::Rankine(RankineVortex)));
        assert!(!is_rankine(&3.0_f64));
    }
}
