//! [`FormationTable`]: cells of a scenario's truth box → the mission-mean error of every
//! candidate fixed formation there, built offline (`examples/formation_table.rs`) and read by
//! the certainty-equivalent and Bayesian table policies ([`crate::table_policy`]).
//!
//! # The file
//! JSON, one per scenario, shipped inside the crate (`baselines/tables/<scenario>.json`,
//! compiled in with `include_str!`, so the Python package and the server hold the same bytes
//! and a server finds a table by scenario name, never by a client's path):
//!
//! | field | what |
//! |---|---|
//! | `version` | [`TABLE_VERSION`] |
//! | `scenario` | the scenario the table was built on (`EnvConfig::named`) |
//! | `command` | the command that wrote the file |
//! | `axes` | per parameter of `Ω`, its name and bin edges (`n + 1` increasing values) |
//! | `candidates` | the fixed formations `(ρ, R)` flown in every cell |
//! | `truths_per_cell`, `seeds` | how many truths were drawn per cell and from which episode seeds |
//! | `mean_error[c][j]` | the mean over the cell's truths of candidate `j`'s mission-mean error in cell `c` (cells row-major over `axes`) |
//! | `sem[c][j]` | its standard error (sample standard deviation / √truths) |
//!
//! # Cells of a point
//! Bin `i` of an axis with edges `e` holds `e[i] ≤ x < e[i+1]`; a point below the first edge
//! or at or above the last is put in the nearest bin (the MAP and the grid's nodes can lie
//! outside the scenario's truth box, which is inside the prior box).

use env_core::filter::GridFilter;
use env_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// The version of the table file format.
pub const TABLE_VERSION: u32 = 1;

/// The tables shipped with the crate: `(scenario, JSON text)`.
const SHIPPED: &[(&str, &str)] = &[
    ("adaptive", include_str!("../tables/adaptive.json")),
    ("hard", include_str!("../tables/hard.json")),
    ("random", include_str!("../tables/random.json")),
];

/// One axis of the cells: a parameter's name and its bin edges.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableAxis {
    /// The parameter (`r_max`, `v_max`, `mu`).
    pub name: String,
    /// `n + 1` increasing finite edges of the `n` bins.
    pub edges: Vec<f64>,
}

impl TableAxis {
    /// Number of bins.
    pub fn bins(&self) -> usize {
        self.edges.len().saturating_sub(1)
    }

    /// The bin of `x` (module docs: clamped to the nearest bin outside the edges).
    pub fn bin(&self, x: f64) -> usize {
        let inner = &self.edges[1..self.edges.len() - 1];
        inner.partition_point(|&e| e <= x)
    }
}

/// The table (module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FormationTable {
    /// [`TABLE_VERSION`].
    pub version: u32,
    /// The scenario the table was built on.
    pub scenario: String,
    /// The command that wrote the table.
    pub command: String,
    /// The axes of the cells, one per parameter of `Ω`, in the model's order.
    pub axes: Vec<TableAxis>,
    /// The candidate formations `(ρ, R)` (length).
    pub candidates: Vec<(f64, f64)>,
    /// Truths drawn per cell.
    pub truths_per_cell: usize,
    /// The episode seeds the truths were flown on (a range, e.g. `0..448`: one per truth, every
    /// candidate flown on each).
    pub seeds: String,
    /// Mean mission-mean error, `[cell][candidate]`.
    pub mean_error: Vec<Vec<f64>>,
    /// Standard error of `mean_error`, `[cell][candidate]`.
    pub sem: Vec<Vec<f64>>,
}

impl FormationTable {
    /// The table shipped for `scenario`; an error listing the shipped names otherwise.
    pub fn named(scenario: &str) -> Result<Self> {
        let (_, text) = SHIPPED.iter().find(|(n, _)| *n == scenario).ok_or_else(|| {
            let names: Vec<&str> = SHIPPED.iter().map(|(n, _)| *n).collect();
            Error::config("table", scenario, format!("a shipped table: {}", names.join(", ")))
        })?;
        Self::from_json(text)
    }

    /// The names of the shipped tables.
    pub fn shipped() -> Vec<&'static str> {
        SHIPPED.iter().map(|(n, _)| *n).collect()
    }

    /// Parses and validates a table.
    pub fn from_json(text: &str) -> Result<Self> {
        let table: Self = serde_json::from_str(text)
            .map_err(|e| Error::Parse { format: "JSON", message: format!("formation table: {e}") })?;
        table.validate()?;
        Ok(table)
    }

    /// The table as pretty JSON (what [`FormationTable::from_json`] reads back).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a table serialises")
    }

    /// Checks the shapes: a supported version, ≥ 2 increasing finite edges per axis, ≥ 1
    /// candidate, one row of `mean_error` and `sem` per cell with one finite value per
    /// candidate.
    pub fn validate(&self) -> Result<()> {
        if self.version != TABLE_VERSION {
            return Err(Error::config("table.version", self.version, format!("{TABLE_VERSION}")));
        }
        if self.axes.is_empty() {
            return Err(Error::config("table.axes", "[]", "at least one axis"));
        }
        for (i, a) in self.axes.iter().enumerate() {
            let ok = a.edges.len() >= 2
                && a.edges.iter().all(|e| e.is_finite())
                && a.edges.windows(2).all(|w| w[0] < w[1]);
            if !ok {
                return Err(Error::config(
                    format!("table.axes[{i}].edges"),
                    format!("{:?}", a.edges),
                    "at least 2 increasing finite values",
                ));
            }
        }
        if self.candidates.is_empty() {
            return Err(Error::config("table.candidates", "[]", "at least one formation"));
        }
        let (cells, k) = (self.cells(), self.candidates.len());
        for (name, rows) in [("mean_error", &self.mean_error), ("sem", &self.sem)] {
            if rows.len() != cells {
                return Err(Error::config(
                    format!("table.{name}"),
                    format!("{} rows", rows.len()),
                    format!("one row per cell ({cells})"),
                ));
            }
            for (c, row) in rows.iter().enumerate() {
                if row.len() != k || !row.iter().all(|x| x.is_finite()) {
                    return Err(Error::config(
                        format!("table.{name}[{c}]"),
                        format!("{} values", row.len()),
                        format!("{k} finite values (one per candidate)"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Number of cells, the product of the axes' bins.
    pub fn cells(&self) -> usize {
        self.axes.iter().map(TableAxis::bins).product()
    }

    /// The cell of the point `omega` (row-major over the axes; module docs).
    pub fn cell_of(&self, omega: &[f64]) -> usize {
        self.axes.iter().zip(omega).fold(0, |c, (a, &x)| c * a.bins() + a.bin(x))
    }

    /// The candidate of least mean error in `cell` (the first among equals).
    pub fn best(&self, cell: usize) -> usize {
        argmin(&self.mean_error[cell])
    }

    /// The posterior mass of every cell: each grid node's mass added to the cell of the
    /// node ([`FormationTable::cell_of`]). The filter's axes must be the table's, in order.
    pub fn cell_masses(&self, filter: &GridFilter) -> Result<Vec<f64>> {
        let shape = filter.shape();
        if shape.len() != self.axes.len() {
            return Err(Error::config(
                "table.axes",
                format!("{} axes", self.axes.len()),
                format!("one per parameter of the env's model ({})", shape.len()),
            ));
        }
        // The cell of each node, per axis: the node's bin times the stride of the axis in
        // the cell index.
        let mut node_part: Vec<Vec<usize>> = Vec::with_capacity(shape.len());
        let mut stride = 1;
        for (d, a) in self.axes.iter().enumerate().rev() {
            node_part.push(filter.axis_nodes(d).iter().map(|&x| a.bin(x) * stride).collect());
            stride *= a.bins();
        }
        node_part.reverse();
        let p = filter.posterior();
        let mut masses = vec![0.0; self.cells()];
        let mut index = vec![0usize; shape.len()];
        for &mass in &p {
            let cell: usize = index.iter().zip(&node_part).map(|(&i, part)| part[i]).sum();
            masses[cell] += mass;
            // Row-major increment of the multi-index.
            for d in (0..shape.len()).rev() {
                index[d] += 1;
                if index[d] < shape[d] {
                    break;
                }
                index[d] = 0;
            }
        }
        Ok(masses)
    }

    /// The expected error of every candidate under the cell masses `masses`:
    /// `E[e_j] = Σ_c masses[c] · mean_error[c][j]`.
    pub fn expected_error(&self, masses: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.candidates.len()];
        for (m, row) in masses.iter().zip(&self.mean_error) {
            if *m > 0.0 {
                for (o, e) in out.iter_mut().zip(row) {
                    *o += m * e;
                }
            }
        }
        out
    }
}

/// The index of the least value (the first among equals).
pub(crate) fn argmin(x: &[f64]) -> usize {
    let mut best = 0;
    for (j, &v) in x.iter().enumerate() {
        if v < x[best] {
            best = j;
        }
    }
    best
}
