//! The host probe's loops, shared by `host_probe` and `bench_env --host-probe` (included
//! with `#[path]`; not an example of its own).

use std::hint::black_box;
use std::time::Instant;

/// Multiply–add rounds on 32 independent accumulators: bound by the arithmetic units'
/// throughput, not by latency or memory.
pub fn work(iters: u64) -> f64 {
    let mut acc = [0.0f64; 32];
    for (i, a) in acc.iter_mut().enumerate() {
        *a = 1.0 + i as f64 * 1e-3;
    }
    let (m, c) = (black_box(1.0 - 1e-9), black_box(1e-9));
    for _ in 0..iters {
        for a in &mut acc {
            *a = *a * m + c;
        }
    }
    acc.iter().sum()
}

/// Milliseconds of `threads` threads each running `f()` at once.
pub fn timed(threads: usize, f: &(dyn Fn() + Sync)) -> f64 {
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(f);
        }
    });
    t0.elapsed().as_secs_f64() * 1e3
}

/// The minimum, median and maximum of `xs` (not empty).
pub fn min_median_max(xs: &[f64]) -> [f64; 3] {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let mid = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
    [v[0], mid, v[n - 1]]
}
