//! One environment step (one 50 s decision of the paper scenario, default 50³ grid) — as
//! configured by default (no `xi_true`) and with `compute_xi_true = true` (what every step
//! cost before `xi_true` became opt-in: the 6-run gramian about the truth) — and a batch of
//! 4 envs on 2 threads. Seeded; construction and reset outside the timed part.
//!
//! `cargo bench -p env_core --bench env`

#![allow(missing_docs)] // criterion_group! generates undocumented items

use criterion::{Criterion, criterion_group, criterion_main};
use env_core::batch::{AutoReset, Batch};
use env_core::env::{Env, EnvConfig};
use std::hint::black_box;

/// ρ = 30, R = 10 under the default action bounds.
const ACTION: [f64; 2] = [-0.25, -5.0 / 7.0];

fn bench_env(c: &mut Criterion) {
    let mut group = c.benchmark_group("env");
    group.sample_size(20);
    for (name, xi) in [("step_paper_50cubed", false), ("step_paper_50cubed_xi_true", true)] {
        let mut env = Env::new(EnvConfig { compute_xi_true: xi, ..EnvConfig::paper() }).unwrap();
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(Some(0), &mut obs).unwrap();
        group.bench_function(name, |b| {
            b.iter(|| {
                if env.is_done() {
                    env.reset(None, &mut obs).unwrap();
                }
                black_box(env.step(&ACTION, &mut obs).unwrap());
            })
        });
    }
    let mut batch = Batch::uniform(EnvConfig::paper(), 4, 2, AutoReset::NextStep).unwrap();
    let (n, d) = (batch.len(), batch.obs_dim());
    let mut bobs = vec![0.0; n * d];
    let (mut rew, mut term, mut trunc) = (vec![0.0; n], vec![false; n], vec![false; n]);
    let actions: Vec<f64> = (0..n).flat_map(|_| ACTION).collect();
    batch.reset(Some(0), &mut bobs).unwrap();
    group.bench_function("batch4_threads2_step", |b| {
        b.iter(|| {
            batch.step(&actions, &mut bobs, &mut rew, &mut term, &mut trunc).unwrap();
            black_box(&rew);
        })
    });
    group.finish();
}

criterion_group!(benches, bench_env);
criterion_main!(benches);
