//! The generic path of eq. (25): brute force over the full grid, for any [`FlowModel`].
//!
//! For every node `Ω` and every measurement `k` of the update the model's flow is
//! evaluated and the log-likelihood (24) added, without its constant `−log(2π σ_x σ_y)`:
//! `L(Ω) += −½ Σ_k (f(r_k; Ω) − α̃_k)ᵀ Σ⁻¹ (f(r_k; Ω) − α̃_k)`, `O(Π nᵢ · N)` per update.

use super::clamp_log;
use super::grid::unravel_iter;
use crate::flow::{FlowModel, Vec2};

/// Eqs. (24)-(25), generic path: for every node, add the log-likelihood (24) of each
/// measurement, `−½ Σ_k (f_k − α̃_k)ᵀ Σ⁻¹ (f_k − α̃_k)`, into `log_post` (row-major,
/// clamped to `[LOG_FLOOR, LOG_CEIL]`). `omega` is scratch (`M` entries).
#[allow(clippy::too_many_arguments)]
pub(super) fn generic_update(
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
        for (d, i) in unravel_iter(row, &shape[..last]) {
            omega[d] = nodes[d][i];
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
