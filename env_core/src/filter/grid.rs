//! The parameter grid: [`GridAxis`], [`GridSpec`] and the row-major numbering of its nodes
//! ([`ravel`], [`unravel`], [`unravel_iter`]), shared by every part of the filter.
//!
//! Nodes are numbered by a *flat index*, row-major over the axes in the order of
//! [`FlowModel::params`] (the last axis varies fastest): the node with per-axis indices
//! `(i_0, …, i_{M−1})` on a grid of shape `(n_0, …, n_{M−1})` has the flat index
//! `Σ_d i_d Π_{e>d} n_e`, the digits of a mixed-radix number.

use crate::error::{Error, Result};
use crate::flow::FlowModel;
use serde::{Deserialize, Serialize};

/// Largest number of grid nodes accepted (`2²⁶ ≈ 6.7e7`, 512 MiB of `f64`).
pub const MAX_NODES: usize = 1 << 26;

/// The flat (row-major, last axis fastest) index of the node with per-axis indices
/// `index` on a grid of shape `shape`: `Σ_d index[d] Π_{e>d} shape[e]`. The inverse of
/// [`unravel`].
///
/// ```
/// use env_core::filter::{ravel, unravel};
/// let shape = [4, 1, 3];
/// assert_eq!(ravel(&[2, 0, 1], &shape), 7);
/// let mut index = [0; 3];
/// unravel(7, &shape, &mut index);
/// assert_eq!(index, [2, 0, 1]);
/// ```
///
/// `index[d] < shape[d]` is not checked (a larger index aliases another node); extra
/// entries of the longer slice are ignored.
#[inline]
pub fn ravel(index: &[usize], shape: &[usize]) -> usize {
    index.iter().zip(shape).fold(0, |acc, (&i, &n)| acc * n + i)
}

/// The per-axis indices of the node with flat index `flat` (row-major over `shape`) into
/// `index` (`shape.len()` entries): `index[d] = ⌊flat / Π_{e>d} n_e⌋ mod n_d`. The inverse
/// of [`ravel`] for `flat < Π n_d`; see [`unravel_iter`] for the allocation-free form.
///
/// # Panics
/// If `index` is shorter than `shape`, or `shape` holds a 0.
#[inline]
pub fn unravel(flat: usize, shape: &[usize], index: &mut [usize]) {
    for (d, i) in unravel_iter(flat, shape) {
        index[d] = i;
    }
}

/// The per-axis indices of the node with flat index `flat` (row-major over `shape`), as
/// `(axis d, index i_d)` pairs, **last axis first** (the order in which the digits come
/// out of the divisions): the single decoder of flat indices of the crate, used for the
/// nodes of the filter and its marginals without allocating.
///
/// ```
/// use env_core::filter::unravel_iter;
/// let digits: Vec<_> = unravel_iter(7, &[4, 1, 3]).collect();
/// assert_eq!(digits, [(2, 1), (1, 0), (0, 2)]);
/// ```
///
/// # Panics
/// While iterating, if `shape` holds a 0.
#[inline]
pub fn unravel_iter(flat: usize, shape: &[usize]) -> impl Iterator<Item = (usize, usize)> + '_ {
    let mut rem = flat;
    shape.iter().enumerate().rev().map(move |(d, &n)| {
        let i = rem % n;
        rem /= n;
        (d, i)
    })
}

/// The stride of axis `axis` in the row-major numbering of a grid of shape `shape`:
/// `Π_{e>axis} shape[e]`, the flat-index distance between two nodes one step apart on that
/// axis (1 for the last axis). Node `flat` has index `⌊flat / stride⌋ mod shape[axis]` on it.
///
/// ```
/// use env_core::filter::stride;
/// assert_eq!(stride(&[4, 1, 3], 0), 3);
/// assert_eq!(stride(&[4, 1, 3], 2), 1);
/// ```
///
/// # Panics
/// If `axis >= shape.len()`.
#[inline]
pub fn stride(shape: &[usize], axis: usize) -> usize {
    shape[axis + 1..].iter().product()
}

/// Writes the parameters of node `flat` (row-major over `shape`) into `omega`:
/// `omega[d] = nodes[d][i_d]` with the indices of [`unravel_iter`].
#[inline]
pub(super) fn node_from_flat(flat: usize, shape: &[usize], nodes: &[Vec<f64>], omega: &mut [f64]) {
    for (d, i) in unravel_iter(flat, shape) {
        omega[d] = nodes[d][i];
    }
}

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
    pub(super) fn validate_for_model(&self, model: &dyn FlowModel, box_domain: bool) -> Result<()> {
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
