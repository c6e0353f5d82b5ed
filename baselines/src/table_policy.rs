//! The table policies: certainty equivalence on a [`FormationTable`] and its Bayesian
//! (QMDP-style) form.
//!
//! The table holds, per cell of the truth box, the mission-mean error of every candidate
//! formation flown for a **whole mission from the scenario's start**. Both policies read it
//! at every decision, mid-mission included, from wherever the vehicles are: that is the
//! certainty-equivalence assumption (act as if the rest of the mission were a fresh one in
//! the estimated cell), not a property of the table.

use crate::table::{FormationTable, argmin};
use crate::{Action, Policy};
use env_core::env::AgentView;
use env_core::{Error, Result};
use std::sync::Arc;

/// Checks that the table has one axis per parameter of the estimate and that every
/// candidate lies in the view's action bounds.
fn check_bounds(table: &FormationTable, view: &AgentView<'_>, policy: &str) -> Result<()> {
    if table.axes.len() != view.estimate.len() {
        return Err(Error::config(
            format!("{policy}.table.axes"),
            format!("{} axes", table.axes.len()),
            format!("one per parameter of the env's model ({})", view.estimate.len()),
        ));
    }
    crate::posterior::check_candidates(policy, &table.candidates, view)
}

/// Certainty-equivalent formation policy: the best fixed formation of the cell that holds
/// the current MAP `Ω̂`,
///
/// `χ = argmin_j mean_error[cell(Ω̂)][j]`.
///
/// Cost per decision: one cell lookup and one argmin over the candidates (< 1 µs). Settings:
/// the table (by scenario name, [`FormationTable::named`]); nothing else.
#[derive(Clone, Debug)]
pub struct CertaintyEquivalentPolicy {
    table: Arc<FormationTable>,
}

impl CertaintyEquivalentPolicy {
    /// The policy on `table`, validated ([`FormationTable::validate`]).
    pub fn new(table: FormationTable) -> Result<Self> {
        table.validate()?;
        Ok(Self { table: Arc::new(table) })
    }

    /// The policy on the shipped table of `scenario`.
    pub fn named(scenario: &str) -> Result<Self> {
        Self::new(FormationTable::named(scenario)?)
    }

    /// The table.
    pub fn table(&self) -> &FormationTable {
        &self.table
    }
}

impl Policy for CertaintyEquivalentPolicy {
    /// `ce:SCENARIO`.
    fn name(&self) -> String {
        format!("ce:{}", self.table.scenario)
    }

    fn act(&mut self, _obs: &[f32], view: &AgentView<'_>) -> Result<Action> {
        check_bounds(&self.table, view, "ce")?;
        let (rho, radius) = self.table.candidates[self.table.best(self.table.cell_of(view.estimate))];
        Ok(view.action_for(rho, radius))
    }
}

/// Bayesian table policy (QMDP-style): the formation of least posterior-expected table
/// error,
///
/// `χ = argmin_j Σ_c P(Ω ∈ c | data) · mean_error[c][j]`,
///
/// the cell masses `P(Ω ∈ c | data)` summed over the grid's nodes
/// ([`FormationTable::cell_masses`]). Where the posterior is concentrated in one cell it is
/// the certainty-equivalent policy; where it is spread (the first decisions) it hedges
/// across the cells instead of trusting the MAP.
///
/// Cost per decision: one pass over the posterior grid (~1 ms for 50³) plus cells ×
/// candidates products. Settings: the table, as [`CertaintyEquivalentPolicy`].
#[derive(Clone, Debug)]
pub struct BayesTablePolicy {
    table: Arc<FormationTable>,
}

impl BayesTablePolicy {
    /// The policy on `table`, validated ([`FormationTable::validate`]).
    pub fn new(table: FormationTable) -> Result<Self> {
        table.validate()?;
        Ok(Self { table: Arc::new(table) })
    }

    /// The policy on the shipped table of `scenario`.
    pub fn named(scenario: &str) -> Result<Self> {
        Self::new(FormationTable::named(scenario)?)
    }

    /// The posterior-expected error of every candidate at `view`.
    pub fn expected_errors(&self, view: &AgentView<'_>) -> Result<Vec<f64>> {
        check_bounds(&self.table, view, "bayes")?;
        let filter = crate::posterior::posterior(view, "bayes")?;
        let masses = self.table.cell_masses(filter)?;
        Ok(self.table.expected_error(&masses))
    }
}

impl Policy for BayesTablePolicy {
    /// `bayes:SCENARIO`.
    fn name(&self) -> String {
        format!("bayes:{}", self.table.scenario)
    }

    fn act(&mut self, _obs: &[f32], view: &AgentView<'_>) -> Result<Action> {
        check_bounds(&self.table, view, "bayes")?;
        let expected = self.expected_errors(view)?;
        let (rho, radius) = self.table.candidates[argmin(&expected)];
        Ok(view.action_for(rho, radius))
    }
}
