//! Greedy expected information gain, infotaxis' analogue for the grid filter: the formation
//! whose next segment is expected to shrink the posterior's entropy the most.
//!
//! For candidate `χ_j` and `K` truths `Ω_k ~ p(Ω | data)` drawn from the posterior (23),
//!
//! `ÊIG_j = H(p) − (1/K) Σ_k H(p_{j,k})`,
//!
//! where `p_{j,k}` is the posterior after flying `χ_j` for `T_opt` from the vehicles' current
//! states, with the truth dynamics and measurements on `Ω_k` (noise of the env's `σ`), the
//! controller on the current MAP and, every `dt`, the env's own filter update (a clone of the
//! current filter) and MAP hand-off — exactly the env's segment loop
//! ([`env_core::env::fly_segment`]). `H` is the grid entropy (nats). The policy flies
//! `argmax_j ÊIG_j` (the first among equals).
//!
//! * **Common random numbers:** draw `k` uses the same truth and the same noise stream for
//!   every candidate, so the candidates are compared on the same futures and the differences
//!   `ÊIG_i − ÊIG_j` are much less noisy than each estimate.
//! * **Draws:** from [`crate::posterior::decision_rng`] (the episode's key and the decision),
//!   so in-process, batched and served runs are bit-identical, autoresets included.
//! * **Parallel:** the `K × candidates` segments run on rayon's pool, each result in its own
//!   slot; the sums are taken in `k` order afterwards, so the choice does not depend on the
//!   number of threads.
//! * **Truths at `v_max = 1`** (the paper grid's last node, not a moderate flow) fly at the
//!   next node below ([`crate::posterior::moderate_node`]).
//!
//! Cost per decision: `K × candidates` simulated segments of `T_opt / dt` filter updates
//! (the defaults: 18 × 32 = 576 segments; `docs/benchmark.md` reports the wall time per
//! decision the benchmark measured). The estimate's standard error falls like `1/√K`
//! (`baselines/tests/posterior_policies.rs`).

use crate::posterior::{NodeSampler, decision_rng, moderate_node, posterior};
use crate::table::argmin;
use crate::{Action, Policy};
use env_core::Rng;
use env_core::closed_loop::ClosedLoop;
use env_core::env::{AgentView, SegmentBuffers, fly_segment};
use env_core::formation::FormationControl;
use env_core::{Error, Result};
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;

/// Salt of the policy's stream ([`crate::posterior::decision_rng`]).
const SALT: u64 = 0x4549_4721; // "EIG!"

/// Settings of [`InformationGainPolicy`].
#[derive(Clone, Debug, PartialEq)]
pub struct InfoGainConfig {
    /// Candidate centre distances ρ (length; default `0, 10, …, 80`: the paper's sweep range
    /// every 10, the formation tables' candidates; every halving of the step doubles the
    /// simulated segments).
    pub rho: Vec<f64>,
    /// Candidate radii R (length; default `[5, 10]`: the `hard` / `adaptive` bounds).
    pub radius: Vec<f64>,
    /// Posterior draws `K` per candidate (default 32: 576 simulated segments with the 18
    /// default candidates). Measured with `examples/eig_spread.rs` on `adaptive` (3 episodes
    /// × 3 decision points, 6 streams): the standard deviation of the difference of two
    /// candidates' estimates is 0.108 / 0.067 / 0.059 / 0.044 nats at K = 8 / 16 / 24 / 48,
    /// and K = 8 / 16 / 24 pick the choice of the 6 × 48-draw mean in 36 / 42 / 46 of 54
    /// estimates. K = 48 took 0.62–0.69 s per decision there, but 1.0 s per decision in the
    /// benchmark (`make study`, 50-env batches; 1.1 s on `hard`), at the 1 s budget of one
    /// decision on 2 cores; K = 32 takes 630 ms there (675 ms on `hard`).
    pub draws: usize,
}

impl Default for InfoGainConfig {
    fn default() -> Self {
        Self { rho: (0..=8).map(|k| 10.0 * k as f64).collect(), radius: vec![5.0, 10.0], draws: 32 }
    }
}

impl InfoGainConfig {
    /// The candidates `ρ × R`, ρ fastest.
    pub fn candidates(&self) -> Vec<(f64, f64)> {
        self.radius.iter().flat_map(|&r| self.rho.iter().map(move |&p| (p, r))).collect()
    }

    fn validate(&self) -> Result<()> {
        if self.draws == 0 {
            return Err(Error::config("eig.draws", 0, "at least 1"));
        }
        for (name, v) in [("eig.rho", &self.rho), ("eig.radius", &self.radius)] {
            if v.is_empty() || !v.iter().all(|x| x.is_finite() && *x >= 0.0) {
                return Err(Error::config(name, format!("{v:?}"), "at least one finite value ≥ 0"));
            }
        }
        Ok(())
    }
}

/// The greedy expected-information-gain policy (module docs).
#[derive(Clone, Debug)]
pub struct InformationGainPolicy {
    config: InfoGainConfig,
    last: Vec<f64>,
}

impl InformationGainPolicy {
    /// The policy with validated settings.
    pub fn new(config: InfoGainConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config, last: Vec::new() })
    }

    /// The settings.
    pub fn config(&self) -> &InfoGainConfig {
        &self.config
    }

    /// The expected gains `ÊIG_j` of the last decision, in [`InfoGainConfig::candidates`]
    /// order (nats; empty before the first).
    pub fn last_gains(&self) -> &[f64] {
        &self.last
    }

    /// `ÊIG_j` of every candidate at `view` from `draws` posterior draws taken from `rng`
    /// (module docs); [`Policy::act`] calls it with [`InfoGainConfig::draws`] and the
    /// decision's stream.
    pub fn expected_gains(&self, view: &AgentView<'_>, draws: usize, rng: &mut Rng) -> Result<Vec<f64>> {
        let filter = posterior(view, "eig")?;
        let n = view.states.len();
        view.control.validate(n).map_err(|e| e.in_field("control"))?;
        let candidates = self.config.candidates();
        crate::posterior::check_candidates("eig", &candidates, view)?;
        let sampler = NodeSampler::new(filter);
        let futures: Vec<(Vec<f64>, u64)> = (0..draws)
            .map(|_| {
                let node = sampler.draw(rng);
                let noise_seed = rng.random::<u64>();
                moderate_node(filter, node).map(|truth| (truth, noise_seed))
            })
            .collect::<Result<_>>()?;
        let steps = (view.t_opt / view.dynamics.dt).round() as usize;
        let sigma = filter.config().sigma;
        let h0 = filter.summary().entropy;
        let jobs: Vec<(usize, usize)> =
            (0..candidates.len()).flat_map(|j| (0..draws).map(move |k| (j, k))).collect();
        let entropies: Vec<Result<f64>> = jobs
            .par_iter()
            .map(|&(j, k)| {
                let (rho, radius) = candidates[j];
                let (truth, seed) = &futures[k];
                let control = FormationControl::new(&view.control.formation(rho, radius), n)?;
                let mut sim = ClosedLoop::new(
                    view.model,
                    truth.clone(),
                    view.estimate.to_vec(),
                    control,
                    view.dynamics,
                    view.states.to_vec(),
                )?;
                sim.reset_states(view.states, view.time)?;
                let mut f = filter.clone();
                let mut buf = SegmentBuffers::new(n, view.estimate.to_vec());
                let mut noise = Rng::seed_from_u64(*seed);
                fly_segment(&mut sim, &mut f, sigma, steps, &mut noise, &mut buf, |_| {}).map_err(|e| {
                    e.in_field(&format!("eig.candidate(rho={rho}, radius={radius}), draw {k}"))
                })?;
                Ok(f.summary().entropy)
            })
            .collect();
        let mut gains = vec![0.0; candidates.len()];
        for (&(j, _), h) in jobs.iter().zip(entropies) {
            gains[j] += h0 - h?;
        }
        for g in &mut gains {
            *g /= draws as f64;
        }
        Ok(gains)
    }
}

impl Policy for InformationGainPolicy {
    /// `eig:K`.
    fn name(&self) -> String {
        format!("eig:{}", self.config.draws)
    }

    fn act(&mut self, _obs: &[f32], view: &AgentView<'_>) -> Result<Action> {
        let mut rng = decision_rng(view, SALT);
        let gains = self.expected_gains(view, self.config.draws, &mut rng)?;
        let neg: Vec<f64> = gains.iter().map(|g| -g).collect();
        let (rho, radius) = self.config.candidates()[argmin(&neg)];
        self.last = gains;
        Ok(view.action_for(rho, radius))
    }
}
