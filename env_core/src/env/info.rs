//! [`StepInfo`]: what a reset or step reports besides the observation, and the rewards
//! computed from it. One name per quantity: each reward is named after the info field it
//! is computed from.
//!
//! | field | unit | after reset | reward |
//! |---|---|---|---|
//! | `time` | time | 0 | |
//! | `decision` | count | 0 | |
//! | `truth` | `Ω` | the episode's truth | |
//! | `map` | `Ω` | the random initial estimate | |
//! | `rho`, `radius` | length | NaN (no formation yet) | |
//! | `action_clipped` | count (0-2) | 0 | |
//! | `estimate_error` | 1 | error of the initial estimate | `estimate_error`: `−estimate_error` |
//! | `entropy` | nats | `ln(grid size)` | |
//! | `information_gain` | nats | 0 | `information_gain`: `information_gain` |
//! | `xi_true` | 1 | `None` | `unobservability`: `−min(log10 xi_true, cap)` |
//! | `saturated`, `clipped` | (vehicle, dt) pairs | 0 | |

use super::config::RewardKind;
use serde::{Deserialize, Serialize};

/// What [`Env::reset`](super::Env::reset) and [`Env::step`](super::Env::step) report
/// besides the observation (module table).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct StepInfo {
    /// Mission time after the step (time).
    pub time: f64,
    /// Decisions taken in this episode.
    pub decision: usize,
    /// True parameters `Ω`.
    pub truth: Vec<f64>,
    /// MAP estimate `Ω̂` after the step.
    pub map: Vec<f64>,
    /// Physical formation applied `(ρ, R)` (length; NaN after reset: no formation yet).
    pub rho: f64,
    /// See `rho`.
    pub radius: f64,
    /// Action components clipped to `[−1, 1]` in this step (0, 1 or 2).
    pub action_clipped: u32,
    /// Normalised estimate error `‖(Ω̂ − Ω) / span‖₂` after the step (`span` the grid box).
    pub estimate_error: f64,
    /// Posterior entropy after the step (nats).
    pub entropy: f64,
    /// Drop of the posterior entropy over the step (nats; 0 after reset).
    pub information_gain: f64,
    /// Unobservability index `ξ` (19) of the empirical gramian (21) about the truth over the
    /// segment just flown (`+∞` when singular). `None` after reset, and unless the reward
    /// needs it or [`EnvConfig::compute_xi_true`](super::EnvConfig::compute_xi_true) is set.
    pub xi_true: Option<f64>,
    /// (vehicle, dt-step) pairs with a saturated turn rate in this step.
    pub saturated: u64,
    /// (vehicle, dt-step) pairs with a clipped estimated flow in this step.
    pub clipped: u64,
}

/// `−min(log10 ξ, cap)`: the `unobservability` reward of an unobservability index (`ξ = +∞`,
/// a singular gramian, scores `−cap`).
pub fn unobservability_reward(xi: f64, cap: f64) -> f64 {
    -(xi.log10().min(cap))
}

impl StepInfo {
    /// The reward of kind `kind` for this step (`cap`: the `xi_log10_cap`). `None` when
    /// the kind needs `xi_true` and it was not computed.
    pub fn reward(&self, kind: RewardKind, cap: f64) -> Option<f64> {
        match kind {
            RewardKind::EstimateError => Some(0.0 - self.estimate_error), // no −0.0
            RewardKind::InformationGain => Some(self.information_gain),
            RewardKind::Unobservability => self.xi_true.map(|xi| unobservability_reward(xi, cap)),
        }
    }
}
