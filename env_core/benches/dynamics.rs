//! One RK4 step of N = 5 vehicles with control (Theorem 2, estimate ≠ truth), seeded.
//!
//! `cargo bench -p env_core --bench dynamics`

#![allow(missing_docs)] // criterion_group! generates undocumented items

use criterion::{Criterion, criterion_group, criterion_main};
use env_core::Rng;
use env_core::closed_loop::Integrator;
use env_core::config::{ClosedLoopConfig, StartConfig};
use env_core::flow::FlowConfig;
use rand::SeedableRng;
use std::hint::black_box;

fn bench_step(c: &mut Criterion) {
    for (name, integrator) in [("rk4_step_n5", Integrator::Rk4), ("euler_step_n5", Integrator::Euler)] {
        let mut cfg = ClosedLoopConfig {
            n_vehicles: 5,
            flow: FlowConfig::rankine(30.0, 0.5, 0.8),
            estimate: Some(FlowConfig::rankine(40.0, 0.6, 0.5)),
            start: StartConfig::Cluster { centre: [0.0, 60.0], spread: 10.0 },
            ..Default::default()
        };
        cfg.dynamics.integrator = integrator;
        let mut sim = cfg.build(&mut Rng::seed_from_u64(42)).unwrap();
        // Warm up into the closed-loop regime (vehicles spread over inside and outside r_max).
        for _ in 0..300 {
            sim.step();
        }
        c.bench_function(name, |b| {
            b.iter(|| {
                sim.step();
                black_box(sim.states());
            })
        });
    }
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
