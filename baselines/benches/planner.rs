//! One planner sweep of Table 1: 41 candidates `ρ = 0, 2, …, 80` with `R = 10`, N = 5
//! vehicles from the paper scenario's seeded start (cluster about (0, 70)), horizon
//! `T_opt = 50` s (500 RK4 steps, 6 perturbed runs per candidate), metric `ξ`.
//!
//! * `planner_sweep_41_n5_50s`: the estimate converged to the paper's truth
//!   `Ω̂ = (30, 0.5, 0.8)` (the typical decision), on rayon's default pool (all cores);
//! * `…_1thread`: the same on one thread;
//! * `…_initial_estimate`: the episode's random initial estimate (seed 2012:
//!   `Ω̂ = (76, 0.62, 0.36)`, the vehicles inside `r̂_max`, where the flow is cheaper to
//!   evaluate: no `powf`), all cores.
//!
//! The environment and its view are built outside the timed part.
//!
//! ```text
//! cargo bench -p baselines --bench planner
//! ```
#![allow(missing_docs)]

use baselines::ObservabilityPlanner;
use criterion::{Criterion, criterion_group, criterion_main};
use env_core::env::{AgentView, Env, EnvConfig};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut env = Env::new(EnvConfig::paper()).expect("paper config");
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(2012), &mut obs).expect("reset");
    let initial = env.agent_view();
    let converged = AgentView { estimate: &[30.0, 0.5, 0.8], ..initial };
    let planner = ObservabilityPlanner::paper();
    assert_eq!(planner.config().candidates().len(), 41);
    c.bench_function("planner_sweep_41_n5_50s", |b| {
        b.iter(|| planner.plan(black_box(&converged)).expect("plan").chosen)
    });
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
    c.bench_function("planner_sweep_41_n5_50s_1thread", |b| {
        b.iter(|| one.install(|| planner.plan(black_box(&converged)).expect("plan").chosen))
    });
    eprintln!("initial estimate of seed 2012: {:?}", initial.estimate);
    c.bench_function("planner_sweep_41_n5_50s_initial_estimate", |b| {
        b.iter(|| planner.plan(black_box(&initial)).expect("plan").chosen)
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
