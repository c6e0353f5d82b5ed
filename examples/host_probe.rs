//! What the host gives this machine's cores right now: a throughput-bound arithmetic loop
//! (32 independent multiply–add chains, no memory traffic) and a cache-bound one (a chase
//! of dependent loads through a 4 MB buffer: beyond L2, within L3), each timed on one
//! thread and on two threads at once, in alternating rounds. Prints one JSON line.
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
//! A host whose neighbours load the shared caches or memory slows the cache-bound loop (and
//! the filter, whose accumulators are read every dt) while the arithmetic one keeps its time.
//!
//! `stream`: a bandwidth-bound loop (sums over a 64 MB buffer, twice this VM's L3; two
//! threads read one buffer each), on one and two threads like the others: it slows, and its
//! speed-up falls, when the host's neighbours load the memory bus.
//!
//! `l2`: a load-bound loop (16 accumulators) over a 384 KB buffer per thread, three
//! quarters of one core's L2: its speed-up falls when the two threads share one core's
//! caches (two vCPUs on SMT siblings of one host core).
//!
//! `placement`: where the OS runs a two-worker rayon pool's job right after the calling
//! thread has worked alone (as a training loop does between rollouts): the main thread runs
//! the arithmetic loop for `2 × iters` rounds, then a job of four tasks of `iters / 16`
//! rounds each goes to the pool; per trial the job's time and, on Linux, whether all four
//! tasks ended on one CPU (`/proc/thread-self/stat`) — `trials_on_one_cpu` — and of those,
//! how many had tasks of both workers (`of_which_both_workers`: two workers time-sliced on
//! one CPU, not one worker that took every task). Once with the workers left to the OS, once
//! pinned one per CPU as `env_core::batch::PinThreads::On` pins a `Batch`'s, trials
//! alternating; `after_job_ms` is the same job right after another job (both workers warm).
//!
//! `make bench` runs this probe before and after its figures and records both.

#[path = "probe_loops.rs"]
mod probe_loops;

use env_core::batch::PinThreads;
use probe_loops::{buffers, l2_job, min_median_max, stream_job, timed, work};
use rayon::prelude::*;
use serde_json::json;
use std::hint::black_box;
use std::time::Instant;

/// Entries of the chased buffer: 4 MB of `u32`.
const CHASE_LEN: usize = 1 << 20;

/// A random cycle through `CHASE_LEN` entries (Sattolo's shuffle, a fixed LCG): each entry
/// holds the index of the next.
fn chase_buffer() -> Vec<u32> {
    let mut next: Vec<u32> = (0..CHASE_LEN as u32).collect();
    let mut state = 0x2545_f491_4f6c_dd1du64;
    for i in (1..CHASE_LEN).rev() {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        let j = (state >> 33) as usize % i;
        next.swap(i, j);
    }
    next
}

/// `loads` dependent loads along the cycle of `next`: bound by cache latency.
fn chase(next: &[u32], loads: u64) -> u32 {
    let mut i = 0u32;
    for _ in 0..loads {
        i = next[i as usize];
    }
    i
}

/// One loop's rounds: one thread, two threads, their speed-up.
fn rounds_of(rounds: usize, f: &(dyn Fn() + Sync)) -> serde_json::Value {
    timed(2, f); // wake both cores
    let (mut one, mut two) = (Vec::new(), Vec::new());
    for r in 0..rounds {
        // The side going first alternates.
        if r % 2 == 1 {
            two.push(timed(2, f));
        }
        one.push(timed(1, f));
        if r % 2 == 0 {
            two.push(timed(2, f));
        }
    }
    let speedup: Vec<f64> = one.iter().zip(&two).map(|(a, b)| 2.0 * a / b).collect();
    json!({
        "one_thread_ms": one,
        "two_threads_ms": two,
        "one_thread_ms_min_median_max": min_median_max(&one),
        "two_threads_ms_min_median_max": min_median_max(&two),
        "speedup": speedup,
        "speedup_min_median_max": min_median_max(&speedup),
    })
}

/// The CPU the calling thread runs on (Linux: field 39 of `/proc/thread-self/stat`).
fn current_cpu() -> Option<usize> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // Fields after the command name (in parentheses, which may hold spaces): state is field 3.
    stat[stat.rfind(')')? + 2..].split(' ').nth(36)?.parse().ok()
}

/// A pool of two workers, pinned one per CPU of the mask (`PinThreads::On`) or not.
fn pool_of_two(pin: bool) -> rayon::ThreadPool {
    let mask: Vec<usize> = core_affinity::get_core_ids().unwrap_or_default().iter().map(|c| c.id).collect();
    rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .start_handler(move |i| {
            if let Some(id) = pin.then(|| PinThreads::On.cpu(i, 2, &mask)).flatten() {
                core_affinity::set_for_current(core_affinity::CoreId { id });
            }
        })
        .build()
        .expect("a pool of two threads")
}

/// Milliseconds of a job of four equal tasks on `pool`; whether they all ended on one CPU
/// (`None`: not known); whether two workers ran them.
fn job(pool: &rayon::ThreadPool, iters: u64) -> (f64, Option<bool>, bool) {
    let t0 = Instant::now();
    let ran: Vec<(Option<usize>, Option<usize>)> = pool.install(|| {
        (0..4)
            .into_par_iter()
            .map(|_| {
                black_box(work(black_box(iters / 16)));
                (current_cpu(), rayon::current_thread_index())
            })
            .collect()
    });
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    let one_cpu = ran.iter().all(|r| r.0.is_some()).then(|| ran.iter().all(|r| r.0 == ran[0].0));
    (ms, one_cpu, ran.iter().any(|r| r.1 != ran[0].1))
}

/// The placement probe (module docs): `trials` per pool, alternating.
fn placement(trials: usize, iters: u64) -> serde_json::Value {
    let pools = [("unpinned", pool_of_two(false)), ("pinned", pool_of_two(true))];
    let mut out = json!({});
    // Per pool: times after lone work, trials on one CPU, of which with both workers, times after a job.
    let mut rec: Vec<(Vec<f64>, usize, usize, Vec<f64>)> = vec![(Vec::new(), 0, 0, Vec::new()); 2];
    for t in 0..trials {
        for k in [t % 2, 1 - t % 2] {
            let pool = &pools[k].1;
            job(pool, iters);
            rec[k].3.push(job(pool, iters).0); // right after a job
            black_box(work(black_box(2 * iters))); // the calling thread alone
            let (ms, one_cpu, both) = job(pool, iters);
            rec[k].0.push(ms);
            rec[k].1 += usize::from(one_cpu == Some(true));
            rec[k].2 += usize::from(one_cpu == Some(true) && both);
        }
    }
    for (k, (name, _)) in pools.iter().enumerate() {
        out[*name] = json!({
            "after_lone_work_ms": rec[k].0,
            "after_lone_work_ms_min_median_max": min_median_max(&rec[k].0),
            "after_job_ms_min_median_max": min_median_max(&rec[k].3),
            "trials_on_one_cpu": rec[k].1,
            "of_which_both_workers": rec[k].2,
            "trials": trials,
        });
    }
    out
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
    let next = chase_buffer();
    let arithmetic = rounds_of(rounds, &|| {
        black_box(work(black_box(iters)));
    });
    // Of the arithmetic loop's order of time at ~40 ns a load.
    let loads = (iters / 8).max(1);
    let cache = rounds_of(rounds, &|| {
        black_box(chase(black_box(&next), loads));
    });
    let mut v = arithmetic;
    v["bench"] = json!("host_probe");
    v["iters"] = json!(iters);
    v["cache"] = cache;
    v["cache"]["loads"] = json!(loads);
    v["cache"]["buffer_bytes"] = json!(CHASE_LEN * 4);
    // One pass over 64 MB per 5 M arithmetic rounds (~6 ms at 10 GB/s).
    let bufs = buffers(probe_loops::STREAM_LEN);
    let passes = (iters / 5_000_000).max(1);
    v["stream"] = rounds_of(rounds, &stream_job(&bufs, passes));
    v["stream"]["passes"] = json!(passes);
    v["stream"]["buffer_bytes"] = json!(probe_loops::STREAM_LEN * 8);
    drop(bufs);
    // ~1 GB of loads per 10 M arithmetic rounds.
    let bufs_l2 = buffers(probe_loops::L2_LEN);
    let passes_l2 = (iters * probe_loops::L2_PASSES / 10_000_000).max(1);
    v["l2"] = rounds_of(rounds, &l2_job(&bufs_l2, passes_l2));
    v["l2"]["passes"] = json!(passes_l2);
    v["l2"]["buffer_bytes"] = json!(probe_loops::L2_LEN * 8);
    v["placement"] = placement(4 * rounds, iters);
    println!("{v}");
}
