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

/// Entries of each buffer of the streaming loop: 64 MB of `f64`, twice the L3 of the
/// README's VM, so every pass comes from memory.
pub const STREAM_LEN: usize = 1 << 23;

/// Two buffers of `len` entries, one per thread of a two-thread round ([`STREAM_LEN`] for
/// the streaming loop, [`L2_LEN`] for the cache-resident one).
pub fn buffers(len: usize) -> [Vec<f64>; 2] {
    [vec![1.0; len], vec![2.0; len]]
}

/// Entries of each buffer of the cache-resident loop: 384 KB of `f64`, three quarters of the
/// L2 of one core of the README's VM (a worker's two envs of the paper's grid read ~100 KB
/// each every dt): one thread's buffer stays in its core's L2, two threads sharing one core's
/// L2 (two vCPUs on SMT siblings) cannot both keep theirs there.
pub const L2_LEN: usize = 3 << 14;

/// Passes of the cache-resident loop per call in `bench_env --host-probe` (~1 GB of loads).
pub const L2_PASSES: u64 = 2700;

/// `passes` sums over `buf` with `K` independent accumulators, summed at the end.
fn sum_passes<const K: usize>(buf: &[f64], passes: u64) -> f64 {
    let mut acc = [0.0f64; K];
    for _ in 0..passes {
        for c in buf.chunks_exact(K) {
            for (a, x) in acc.iter_mut().zip(c) {
                *a += x;
            }
        }
    }
    acc.iter().sum()
}

/// [`sum_passes`] with 16 accumulators (eight two-lane chains, more than the adders'
/// latency needs): bound by the loads, i.e. by the cache holding `buf`.
pub fn l2_sum(buf: &[f64], passes: u64) -> f64 {
    sum_passes::<16>(buf, passes)
}

/// [`sum_passes`] with four accumulators: bound by memory bandwidth over a buffer larger
/// than the caches.
pub fn stream(buf: &[f64], passes: u64) -> f64 {
    sum_passes::<4>(buf, passes)
}

/// A closure for [`timed`] streaming through one of `bufs` per call, the buffers handed out
/// in turn (two threads at once read different buffers).
pub fn stream_job(bufs: &[Vec<f64>; 2], passes: u64) -> impl Fn() + Sync + '_ {
    in_turn(bufs, passes, stream)
}

/// [`stream_job`] with [`l2_sum`]: the cache-resident loop.
pub fn l2_job(bufs: &[Vec<f64>; 2], passes: u64) -> impl Fn() + Sync + '_ {
    in_turn(bufs, passes, l2_sum)
}

/// A closure running `sum` over one of `bufs` per call, the buffers handed out in turn.
fn in_turn(bufs: &[Vec<f64>; 2], passes: u64, sum: fn(&[f64], u64) -> f64) -> impl Fn() + Sync + '_ {
    let turn = std::sync::atomic::AtomicUsize::new(0);
    move || {
        let i = turn.fetch_add(1, std::sync::atomic::Ordering::Relaxed) % 2;
        black_box(sum(black_box(&bufs[i]), passes));
    }
}
