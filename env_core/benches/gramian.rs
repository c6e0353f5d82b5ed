//! The empirical gramian (21) of one Section IV decision segment: N = 5 vehicles clustered
//! at (0, 60) (disc of radius 5, seeded), Theorem 2 formation ρ = 30, R = 10, Ω = (30, 0.5,
//! 0.8) with the estimate equal to the truth, RK4 with dt = 0.1, horizon T_opt = 50 s
//! (500 steps, 6 perturbed runs in lockstep). Also one planner sweep over 41 ρ values
//! (0, 2, …, 80) in parallel. The setup is outside the timed part.
//!
//! ```text
//! cargo bench -p env_core --bench gramian
//! ```

use criterion::{Criterion, criterion_main};
use env_core::config::{ClosedLoopConfig, StartConfig};
use env_core::flow::FlowConfig;
use env_core::formation::FormationConfig;
use env_core::gramian::{ClosedLoopSystem, ControlFlow, GramianConfig, empirical_gramian, sweep_formations};
use rand::SeedableRng;
use std::hint::black_box;

fn system() -> ClosedLoopSystem<env_core::flow::AnyFlow> {
    let cfg = ClosedLoopConfig {
        n_vehicles: 5,
        flow: FlowConfig::rankine(30.0, 0.5, 0.8),
        estimate: None,
        formation: FormationConfig { rho: 30.0, radius: 10.0, ..Default::default() },
        start: StartConfig::Cluster { centre: [0.0, 60.0], spread: 5.0 },
        ..Default::default()
    };
    let mut rng = env_core::Rng::seed_from_u64(2012);
    let sim = cfg.build(&mut rng).expect("valid config");
    ClosedLoopSystem::from_loop(&sim, sim.estimate(), ControlFlow::Estimate).expect("valid nominal")
}

fn bench(c: &mut Criterion) {
    let sys = system();
    let cfg = GramianConfig { horizon: 50.0, ..Default::default() };
    c.bench_function("gramian_n5_50s", |b| {
        b.iter(|| empirical_gramian(black_box(&sys), &cfg).unwrap().metrics.xi)
    });
    let candidates: Vec<(f64, f64)> = (0..=40).map(|k| (2.0 * k as f64, 10.0)).collect();
    c.bench_function("sweep_41_rho_n5_50s", |b| {
        b.iter(|| sweep_formations(black_box(&sys), &candidates, &cfg).len())
    });
}

/// The benchmark group (written out instead of `criterion_group!`, whose generated `pub fn`
/// has no doc comment).
fn benches() {
    let mut criterion = Criterion::default().sample_size(30).configure_from_args();
    bench(&mut criterion);
}

criterion_main!(benches);
