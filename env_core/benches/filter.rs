//! One update of the Bayesian grid filter (eq. 25) on the paper's 50³ grid with N = 5
//! measurements, both paths; seeded inputs, built outside the timed part.
//!
//! `cargo bench -p env_core --bench filter`

#![allow(missing_docs)] // criterion_group! generates undocumented items

use criterion::{Criterion, criterion_group, criterion_main};
use env_core::Rng;
use env_core::filter::{FilterConfig, FilterPath, GridFilter};
use env_core::flow::{FlowModel, RankineVortex, Vec2};
use rand::{RngExt, SeedableRng};
use std::hint::black_box;

/// Five vehicles around the formation circle ρ = 30, R = 10 (inside and outside r_max = 30),
/// with noisy measurements of the paper's truth (30, 0.5, 0.8).
fn inputs() -> (Vec<Vec2>, Vec<f64>) {
    let mut rng = Rng::seed_from_u64(2012);
    let truth = [30.0, 0.5, 0.8];
    let mut positions = Vec::new();
    let mut measurements = Vec::new();
    for k in 0..5 {
        let phi = 2.0 * std::f64::consts::PI * k as f64 / 5.0 + rng.random::<f64>();
        let p = Vec2::new(30.0, 0.0) + 10.0 * Vec2::new(phi.cos(), phi.sin());
        let f = RankineVortex.velocity(&truth, p);
        positions.push(p);
        measurements.push(f.x + 0.1 * (rng.random::<f64>() - 0.5));
        measurements.push(f.y + 0.1 * (rng.random::<f64>() - 0.5));
    }
    (positions, measurements)
}

fn bench_update(c: &mut Criterion) {
    let (positions, measurements) = inputs();
    for (name, path) in [
        ("update_50cubed_n5_amplitude", FilterPath::Amplitude),
        ("update_50cubed_n5_generic", FilterPath::Generic),
    ] {
        let config = FilterConfig { path, ..FilterConfig::default() };
        let mut filter = GridFilter::new(RankineVortex, &config).unwrap();
        // The cost does not depend on the state; warm up anyway.
        filter.update(&positions, &measurements).unwrap();
        let mut group = c.benchmark_group("filter");
        if path == FilterPath::Generic {
            group.sample_size(20);
        }
        group.bench_function(name, |b| {
            b.iter(|| {
                filter.update(black_box(&positions), black_box(&measurements)).unwrap();
            })
        });
        group.finish();
    }
    // Summaries on demand (both paths materialise the 50³ log posterior).
    let mut filter = GridFilter::new(RankineVortex, &FilterConfig::default()).unwrap();
    for _ in 0..100 {
        filter.update(&positions, &measurements).unwrap();
    }
    c.bench_function("filter/map_index_50cubed_amplitude", |b| b.iter(|| black_box(filter.map_index())));
    c.bench_function("filter/summary_50cubed_amplitude", |b| b.iter(|| black_box(filter.summary())));
}

criterion_group!(benches, bench_update);
criterion_main!(benches);
