//! What the posterior-reading policies share: the posterior of a view, draws of `Ω` from it
//! (eq. 23 normalised), and the decision's random stream.
//!
//! # The decision's stream
//! A policy that draws (the information-gain policy, the posterior-averaged planner) takes
//! its draws from [`decision_rng`]: ChaCha8 seeded with `splitmix64(episode_key ⊕ salt)` on
//! stream `decision` ([`AgentView::episode_key`], [`AgentView::decision`]). It is a pure
//! function of the view, so the same episode gives the same draws in-process, in a batch,
//! through the server's `plan` and after autoresets, and the policy holds no state.

use env_core::env::AgentView;
use env_core::filter::GridFilter;
use env_core::{Error, Result, Rng};
use rand::{RngExt, SeedableRng};

/// The posterior of `view`, or a config error naming `policy` when the view has none (a
/// view written by hand).
pub fn posterior<'a>(view: &AgentView<'a>, policy: &str) -> Result<&'a GridFilter> {
    view.filter.ok_or_else(|| {
        Error::config(
            "view.filter",
            "None",
            format!("a posterior: `{policy}` reads it (act on an env's agent_view)"),
        )
    })
}

/// Checks that every candidate formation `(ρ, R)` lies in the view's action bounds; the
/// error names `{policy}.candidates[j]`.
pub fn check_candidates(policy: &str, candidates: &[(f64, f64)], view: &AgentView<'_>) -> Result<()> {
    let ([rl, rh], [al, ah]) = (view.action.rho, view.action.radius);
    for (j, &(rho, radius)) in candidates.iter().enumerate() {
        if !(rl <= rho && rho <= rh && al <= radius && radius <= ah) {
            return Err(Error::config(
                format!("{policy}.candidates[{j}]"),
                format!("({rho}, {radius})"),
                format!("rho in [{rl}, {rh}] and radius in [{al}, {ah}] (the env's action bounds)"),
            ));
        }
    }
    Ok(())
}

/// The random stream of the decision `view.decision` of the episode `view.episode_key`,
/// for the policy identified by `salt` (module docs).
pub fn decision_rng(view: &AgentView<'_>, salt: u64) -> Rng {
    let mut rng = Rng::seed_from_u64(env_core::splitmix64(view.episode_key ^ salt));
    rng.set_stream(view.decision as u64);
    rng
}

/// Draws grid nodes from the posterior mass `p` of a filter: the cumulative sums once, then
/// `O(log len)` per draw (inverse transform: the first node whose cumulative mass exceeds
/// a uniform `u ∈ [0, 1)`).
#[derive(Clone, Debug)]
pub struct NodeSampler {
    cdf: Vec<f64>,
}

impl NodeSampler {
    /// The sampler of `filter`'s posterior (one pass over the grid: ~0.3 ms for 50³).
    pub fn new(filter: &GridFilter) -> Self {
        let mut cdf = filter.posterior();
        let mut acc = 0.0;
        for p in cdf.iter_mut() {
            acc += *p;
            *p = acc;
        }
        Self { cdf }
    }

    /// One node's flat index.
    pub fn draw(&self, rng: &mut Rng) -> usize {
        let total = *self.cdf.last().expect("a grid has nodes");
        let u = rng.random::<f64>() * total;
        self.cdf.partition_point(|&c| c <= u).min(self.cdf.len() - 1)
    }
}

/// Node `flat` of `filter` as a truth a closed loop can fly: the node itself when it is a
/// moderate flow, else the node with its amplitude parameter lowered to the largest node of
/// its axis that is (the paper's grid ends at `v_max = 1`, where the moderate-flow model
/// breaks; the draw moves one grid step, to 0.98).
pub fn moderate_node(filter: &GridFilter, flat: usize) -> Result<Vec<f64>> {
    let model = filter.model();
    let mut omega = filter.node(flat);
    if model.check_moderate(&omega).is_ok() {
        return Ok(omega);
    }
    if let Some(a) = model.amplitude_index() {
        for &v in filter.axis_nodes(a).iter().rev() {
            if v < omega[a] {
                omega[a] = v;
                if model.check_moderate(&omega).is_ok() {
                    return Ok(omega);
                }
            }
        }
    }
    model.check_moderate(&omega).map_err(|e| e.in_field("posterior draw"))?;
    Ok(omega)
}
