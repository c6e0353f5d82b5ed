//! What the host gives this machine's cores right now: a throughput-bound arithmetic loop
//! (32 independent multiply–add chains, no memory traffic) timed on one thread and on two
//! threads at once, in alternating rounds. Prints one JSON line.
//!
//! ```text
//! cargo run --release --locked -q -p env_core --example host_probe -- [--rounds R] [--iters N]
//! ```
//!
//! On dedicated cores one thread's time is stable and two threads take the same time as one
//! (`speedup` = 2 × one thread's time / two threads' time ≈ 2). On a virtual machine whose
//! cores share execution units with load it cannot see (an SMT sibling busy on the host),
//! one thread's time moves between rounds and `speedup` falls below 2 — and so do the
//! throughput figures and the multi-thread speed-ups of every benchmark run at that moment.
//! `make bench` runs this probe before and after its figures and records both.

use serde_json::json;
use std::hint::black_box;
use std::time::Instant;

/// Multiply–add rounds on 32 independent accumulators: bound by the arithmetic units'
/// throughput, not by latency or memory.
fn work(iters: u64) -> f64 {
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

/// Milliseconds of `threads` threads each running `work(iters)` at once.
fn timed(threads: usize, iters: u64) -> f64 {
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| black_box(work(black_box(iters))));
        }
    });
    t0.elapsed().as_secs_f64() * 1e3
}

fn min_median_max(xs: &[f64]) -> [f64; 3] {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let mid = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
    [v[0], mid, v[n - 1]]
}

fn main() {
    let mut rounds = 5usize;
    let mut iters = 5_000_000u64;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let value = args.next().and_then(|v| v.parse::<u64>().ok()).filter(|&v| v >= 1);
        match (a.as_str(), value) {
            ("--rounds", Some(v)) => rounds = v as usize,
            ("--iters", Some(v)) => iters = v,
            _ => {
                eprintln!("host_probe: usage: host_probe [--rounds R ≥ 1] [--iters N ≥ 1], got {a:?}");
                std::process::exit(2);
            }
        }
    }
    timed(2, iters / 10); // wake both cores
    let (mut one, mut two) = (Vec::new(), Vec::new());
    for r in 0..rounds {
        // The side going first alternates.
        if r % 2 == 1 {
            two.push(timed(2, iters));
        }
        one.push(timed(1, iters));
        if r % 2 == 0 {
            two.push(timed(2, iters));
        }
    }
    let speedup: Vec<f64> = one.iter().zip(&two).map(|(a, b)| 2.0 * a / b).collect();
    let v = json!({
        "bench": "host_probe",
        "iters": iters,
        "one_thread_ms": one,
        "two_threads_ms": two,
        "one_thread_ms_min_median_max": min_median_max(&one),
        "two_threads_ms_min_median_max": min_median_max(&two),
        "speedup": speedup,
        "speedup_min_median_max": min_median_max(&speedup),
    });
    println!("{v}");
}
