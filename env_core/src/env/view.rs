//! [`AgentView`]: what an agent could know at a decision point — never the truth.

use super::action::{Action, formation_to_action};
use super::config::{ActionBounds, ControlConfig};
use crate::closed_loop::DynamicsConfig;
use crate::filter::GridFilter;
use crate::flow::AnyFlow;
use crate::gramian::GramianConfig;
use crate::vehicle::VehicleState;

/// What an agent could know at a decision point: the vehicles, the estimate and posterior,
/// and the settings that shape the closed loop — never the true flow. Planners receive this
/// type, so they cannot read the truth by construction.
///
/// [`Env::agent_view`](super::Env::agent_view) fills every field. A view can also be written
/// by hand for an analysis from chosen states and a chosen estimate (the Fig. 3 / Fig. 5
/// sweeps of the planner), with `filter: None` as there is no posterior.
#[derive(Clone, Copy, Debug)]
pub struct AgentView<'a> {
    /// Mission time (time).
    pub time: f64,
    /// Decision interval `T_opt` (time).
    pub t_opt: f64,
    /// Index of this decision in the episode (0 at the first decision after a reset).
    pub decision: usize,
    /// A key of the episode: a hash of the env's random stream as it was when the episode's
    /// draws began ([`Env::episode_key`](super::Env::episode_key)). It is the same for the
    /// same episode in-process, in a batch and through the server (autoresets included, as
    /// they continue each env's stream), and differs between episodes of different streams
    /// (two resets with the same seed share it, whatever their `ResetOptions`); stochastic
    /// policies derive their draws from it and [`AgentView::decision`], so they need no state of
    /// their own to reproduce. 0 for a view written by hand.
    pub episode_key: u64,
    /// Vehicle states.
    pub states: &'a [VehicleState],
    /// The estimate `Ω̂` the controller flies on (the MAP; the random initial draw before
    /// the first measurement).
    pub estimate: &'a [f64],
    /// The posterior (`Some` from [`Env::agent_view`](super::Env::agent_view); `None` for a
    /// view written by hand without one).
    pub filter: Option<&'a GridFilter>,
    /// The flow model (its parameters are unknown to the agent).
    pub model: AnyFlow,
    /// Integration and actuation settings.
    pub dynamics: DynamicsConfig,
    /// Controller settings.
    pub control: &'a ControlConfig,
    /// Physical bounds of the action and who picks the turning direction.
    pub action: ActionBounds,
    /// Gramian settings of the environment.
    pub gramian: GramianConfig,
}

impl AgentView<'_> {
    /// The action that maps to the physical formation `(ρ, R)` (clipped to the bounds)
    /// turning `control.direction`: the inverse of
    /// [`Env::action_to_formation`](super::Env::action_to_formation); with
    /// `action.turn = "agent"` its third component is `control.direction`'s sign.
    pub fn action_for(&self, rho: f64, radius: f64) -> Action {
        formation_to_action(&self.action, rho, radius, self.control.direction)
    }
}
