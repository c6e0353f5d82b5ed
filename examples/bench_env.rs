//! Steps per second of the Rust environment alone: one [`Env`] or a [`Batch`] of `K` envs,
//! for any scenario and config overrides. Prints one JSON line; `examples/bench_python.py`
//! compares it with the same config stepped through Python.
//!
//! ```text
//! cargo run --release --locked -q -p env_core --example bench_env -- \
//!     [--scenario paper|random|hard] [--overrides JSON] [--steps N] [--warmup W] [--repeats R] \
//!     [--batch K --threads T --pin off|auto|on [--pair K0 [--host-probe N]]] [--seed S] [--action A0,A1]
//! ```
//!
//! * Seeded (`--seed`, default 0; a batch seeds env `i` with `seed + i`); the envs are built
//!   and reset before the clock starts, then `--warmup` steps (default 2) run untimed.
//! * One *repeat* times `--steps` env steps (default 16; a batch rounds up to whole calls of
//!   `K` steps). Resets are **not** timed: a single env is timed in stretches between
//!   episode ends and reset with the clock stopped; a batch (next-step autoreset) is timed
//!   call by call, and the call after every env has ended — which only resets, stepping
//!   nothing — runs with the clock stopped. `resets_in_timing` in the output counts envs
//!   reset inside a timed call (0 unless the envs of a batch end at different calls).
//! * `us_per_step` and `steps_per_s` are the median over `--repeats` (default 1); a batch
//!   counts env steps, so `steps_per_s` is its throughput.
//! * `--pair K0` (with `--batch K`): the speed-up of the batch over a batch of `K0` envs,
//!   robust to a noisy host. Both batches are built and warmed up, then timed in
//!   alternation, repeat by repeat (the side going first alternates), so that each pair of
//!   repeats shares the host's state; `pair.speedup_repeats[i]` is the `K0` batch's µs per
//!   env step of pair `i` over the main batch's, reported as min–median–max. The order is
//!   `K K0 | K0 K | K K0 | …`, so the main batch of an even pair follows its own block and
//!   that of an odd pair follows two `K0` blocks: `pair.speedup_median_even_odd` is the
//!   median of each (what a batch pays after idling while the other ran).
//! * `--host-probe N` (with `--pair`): after each pair, the host probe's arithmetic loop
//!   (`examples/probe_loops.rs`, `N` rounds) on one thread and on two at once;
//!   `pair.host_speedup_repeats[i]` is its two-thread speed-up right after pair `i`, and
//!   `pair.corr_speedup_host` the correlation of the pairs' speed-ups with it: whether the
//!   batch's speed-up moves with what the host gives two threads at that moment; the same
//!   for the probe's streaming loop (one pass over 64 MB per thread: memory bandwidth),
//!   `pair.host_stream_speedup_repeats` and `pair.corr_speedup_host_stream`; and for a
//!   load-bound loop over 384 KB per thread (three quarters of a core's L2: what two threads
//!   lose when they share one core's caches), `pair.host_l2_speedup_repeats` and
//!   `pair.corr_speedup_host_l2`.

#[path = "probe_loops.rs"]
mod probe_loops;

use clap::Parser;
use env_core::batch::{AutoReset, Batch, PinThreads};
use env_core::config::with_overrides;
use env_core::env::{Env, EnvConfig};
use serde_json::{Value, json};
use std::hint::black_box;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Steps per second of the Rust environment (module docs).
#[derive(Parser, Debug)]
#[command(about = "Steps per second of one Env or a Batch of K envs; prints one JSON line")]
struct Args {
    /// Scenario: `paper`, `random` or `hard`.
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// Config overrides as a JSON object, e.g. `{"t_opt": 0.1}`.
    #[arg(long, default_value = "{}", value_parser = parse_json)]
    overrides: Value,
    /// Env steps timed per repeat (≥ 1; a batch rounds up to whole calls of K steps).
    #[arg(long, default_value_t = 16, value_parser = at_least_one)]
    steps: usize,
    /// Untimed steps before the first repeat (per env).
    #[arg(long, default_value_t = 2)]
    warmup: usize,
    /// Timed repeats (≥ 1); the median is reported.
    #[arg(long, default_value_t = 1, value_parser = at_least_one)]
    repeats: usize,
    /// 0: a lone `Env`; K ≥ 1: a `Batch` of K envs.
    #[arg(long, default_value_t = 0)]
    batch: usize,
    /// Threads of the batch's pool (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Pinning of the batch's pool workers: `off` (the library's default), `auto` or `on` (`env_core::batch::PinThreads`)
    #[arg(long, default_value = "off", value_parser = parse_pin)]
    pin: PinThreads,
    /// With `--pair`: rounds of the host probe's arithmetic loop run on one and two threads after each pair, then its streaming loop (0: none)
    #[arg(long, default_value_t = 0)]
    host_probe: u64,
    /// With `--batch K`: also a batch of `K0` envs, timed in alternation with it (0: none).
    #[arg(long, default_value_t = 0)]
    pair: usize,
    /// Seed (a batch seeds env `i` with `seed + i`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The action held at every step, `A0,A1` in [−1, 1]² (default `-0.25,-5/7`: ρ = 30,
    /// R = 10 under the default action bounds, the criterion bench's action).
    #[arg(long, default_value = "-0.25,-0.7142857142857143", value_parser = parse_action, allow_hyphen_values = true)]
    action: [f64; 2],
}

fn parse_json(text: &str) -> Result<Value, String> {
    serde_json::from_str(text).map_err(|e| e.to_string())
}

fn at_least_one(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(0) => Err("at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

fn parse_action(text: &str) -> Result<[f64; 2], String> {
    let parts: Vec<f64> = text
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| e.to_string())?;
    match parts[..] {
        [a, b] => Ok([a, b]),
        _ => Err(format!("two comma-separated values, got {text:?}")),
    }
}

fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// One timed repeat: (env steps, time stepping, envs reset inside the timing).
type Repeat = (usize, Duration, usize);

/// A lone env: `steps` steps, the clock stopped around every reset.
fn run_env(env: &mut Env, obs: &mut [f32], action: &[f64; 2], steps: usize) -> Result<Repeat, String> {
    let mut elapsed = Duration::ZERO;
    let mut done = 0;
    while done < steps {
        if env.is_done() {
            env.reset(None, obs).map_err(|e| e.to_string())?;
        }
        let t0 = Instant::now();
        while done < steps {
            let (_, terminated, truncated) = env.step(action, obs).map_err(|e| e.to_string())?;
            black_box(&*obs);
            done += 1;
            if terminated || truncated {
                break;
            }
        }
        elapsed += t0.elapsed();
    }
    Ok((done, elapsed, 0))
}

/// Buffers of a batch step.
struct BatchBufs {
    actions: Vec<f64>,
    obs: Vec<f32>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
}

impl BatchBufs {
    fn step(&mut self, batch: &mut Batch) -> Result<(), String> {
        batch
            .step(&self.actions, &mut self.obs, &mut self.rewards, &mut self.terminated, &mut self.truncated)
            .map_err(|e| e.to_string())?;
        black_box(&self.obs);
        Ok(())
    }
}

/// Pearson's correlation of `x` and `y` (equal lengths; `NaN`, printed as `null`, when
/// either is constant).
fn correlation(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let cov: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let vx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    let vy: f64 = y.iter().map(|b| (b - my).powi(2)).sum();
    cov / (vx * vy).sqrt()
}

fn parse_pin(s: &str) -> Result<PinThreads, String> {
    PinThreads::from_name(s).map_err(|e| e.to_string())
}

/// A batch: calls until `steps` env steps are timed; a call where every env only resets
/// (next-step autoreset after all ended) runs with the clock stopped.
fn run_batch(batch: &mut Batch, bufs: &mut BatchBufs, steps: usize) -> Result<Repeat, String> {
    let n = batch.len();
    let (mut elapsed, mut done, mut resets) = (Duration::ZERO, 0, 0);
    while done < steps {
        if bufs.terminated.iter().zip(&bufs.truncated).all(|(a, b)| *a || *b) {
            bufs.step(batch)?; // the reset-only call
            continue;
        }
        let t0 = Instant::now();
        bufs.step(batch)?;
        elapsed += t0.elapsed();
        let reset_here = (0..n).filter(|&i| batch.was_reset(i)).count();
        resets += reset_here;
        done += n - reset_here;
    }
    Ok((done, elapsed, resets))
}

/// µs per env step of each repeat.
fn per_step_us(repeats: &[Repeat]) -> Vec<f64> {
    repeats.iter().map(|(s, t, _)| t.as_secs_f64() * 1e6 / *s as f64).collect()
}

/// A batch of `n` envs of `cfg`, reset with `--seed` and stepped `--warmup` steps per env.
fn warm_batch(cfg: &EnvConfig, args: &Args, n: usize) -> Result<(Batch, BatchBufs), String> {
    let mut batch = Batch::with_pinning(vec![cfg.clone(); n], args.threads, AutoReset::NextStep, args.pin)
        .map_err(|e| e.to_string())?;
    let mut bufs = BatchBufs {
        actions: (0..n).flat_map(|_| args.action).collect(),
        obs: vec![0.0; n * batch.obs_dim()],
        rewards: vec![0.0; n],
        terminated: vec![false; n],
        truncated: vec![false; n],
    };
    batch.reset(Some(args.seed), &mut bufs.obs).map_err(|e| e.to_string())?;
    if args.warmup > 0 {
        run_batch(&mut batch, &mut bufs, args.warmup * n)?;
    }
    Ok((batch, bufs))
}

/// Two-thread speed-up of `f` right now (`--host-probe`): `2 ×` one thread's time over two
/// threads' (each thread runs `f()` once).
fn speedup_once(f: &(dyn Fn() + Sync)) -> f64 {
    let one = probe_loops::timed(1, f);
    2.0 * one / probe_loops::timed(2, f)
}

fn run(args: &Args) -> Result<Value, String> {
    let base = EnvConfig::named(&args.scenario).map_err(|e| e.to_string())?;
    let cfg = with_overrides(&base, &args.overrides).map_err(|e| e.to_string())?;
    if args.pair > 0 && args.batch == 0 {
        return Err("--pair K0 compares two batches: give --batch K as well".into());
    }
    if args.host_probe > 0 && args.pair == 0 {
        return Err("--host-probe N runs after each pair: give --pair K0 as well".into());
    }
    let decisions = cfg.decisions();
    let dt_steps = cfg.steps_per_decision();
    let cells: usize = cfg.filter.grid.axes.iter().map(|a| a.n).product();
    let mut repeats: Vec<Repeat> = Vec::with_capacity(args.repeats);
    let mut pair: Vec<Repeat> = Vec::new();
    let (mut host, mut host_stream, mut host_l2): (Vec<f64>, Vec<f64>, Vec<f64>) = Default::default();
    // The streaming loop's buffers (128 MB), only with `--host-probe`.
    let probe_bufs = |len| probe_loops::buffers(if args.host_probe > 0 { len } else { 0 });
    let (bufs_stream, bufs_l2) = (probe_bufs(probe_loops::STREAM_LEN), probe_bufs(probe_loops::L2_LEN));
    let (threads, pinned);
    if args.batch == 0 {
        (threads, pinned) = (1, 0);
        let mut env = Env::new(cfg).map_err(|e| e.to_string())?;
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(Some(args.seed), &mut obs).map_err(|e| e.to_string())?;
        if args.warmup > 0 {
            run_env(&mut env, &mut obs, &args.action, args.warmup)?;
        }
        for _ in 0..args.repeats {
            repeats.push(run_env(&mut env, &mut obs, &args.action, args.steps)?);
        }
    } else {
        let (mut batch, mut bufs) = warm_batch(&cfg, args, args.batch)?;
        (threads, pinned) = (batch.threads(), batch.pinned_threads());
        let mut other = match args.pair {
            0 => None,
            k0 => Some(warm_batch(&cfg, args, k0)?),
        };
        for r in 0..args.repeats {
            match &mut other {
                None => repeats.push(run_batch(&mut batch, &mut bufs, args.steps)?),
                Some((b0, bufs0)) => {
                    // The side going first alternates, so neither always follows the other.
                    if r % 2 == 1 {
                        pair.push(run_batch(b0, bufs0, args.steps)?);
                    }
                    repeats.push(run_batch(&mut batch, &mut bufs, args.steps)?);
                    if r % 2 == 0 {
                        pair.push(run_batch(b0, bufs0, args.steps)?);
                    }
                    if args.host_probe > 0 {
                        let f = || {
                            black_box(probe_loops::work(black_box(args.host_probe)));
                        };
                        host.push(speedup_once(&f));
                        host_stream.push(speedup_once(&probe_loops::stream_job(&bufs_stream, 1)));
                        host_l2.push(speedup_once(&probe_loops::l2_job(&bufs_l2, probe_loops::L2_PASSES)));
                    }
                }
            }
        }
    }
    let us = per_step_us(&repeats);
    let us_per_step = median(&us);
    let k = args.batch.max(1);
    let pair = (!pair.is_empty()).then(|| {
        let us0 = per_step_us(&pair);
        let speedup: Vec<f64> = us0.iter().zip(&us).map(|(a, b)| a / b).collect();
        let lo = speedup.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = speedup.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let host_mmm = (!host.is_empty()).then(|| probe_loops::min_median_max(&host));
        let even_odd = [0, 1].map(|parity| {
            let side: Vec<f64> = speedup.iter().skip(parity).step_by(2).copied().collect();
            (!side.is_empty()).then(|| median(&side))
        });
        json!({
            "batch": args.pair,
            "host_speedup_repeats": host,
            "host_speedup_min_median_max": host_mmm,
            "corr_speedup_host": (!host.is_empty()).then(|| correlation(&speedup, &host)),
            "host_stream_speedup_repeats": host_stream,
            "host_stream_speedup_min_median_max": (!host_stream.is_empty()).then(|| probe_loops::min_median_max(&host_stream)),
            "corr_speedup_host_stream": (!host_stream.is_empty()).then(|| correlation(&speedup, &host_stream)),
            "host_l2_speedup_repeats": host_l2,
            "host_l2_speedup_min_median_max": (!host_l2.is_empty()).then(|| probe_loops::min_median_max(&host_l2)),
            "corr_speedup_host_l2": (!host_l2.is_empty()).then(|| correlation(&speedup, &host_l2)),
            "us_per_step": median(&us0),
            "us_per_step_repeats": us0,
            "resets_in_timing": pair.iter().map(|r| r.2).sum::<usize>(),
            "speedup_repeats": speedup,
            "speedup_min_median_max": [lo, median(&speedup), hi],
            "speedup_median_even_odd": even_odd,
        })
    });
    Ok(json!({
        "bench": if args.batch == 0 { "env" } else { "batch" },
        "scenario": args.scenario,
        "overrides": args.overrides,
        "batch": args.batch,
        "threads": threads,
        "pinned_threads": pinned,
        "seed": args.seed,
        "action": args.action,
        "decisions_per_episode": decisions,
        "dt_steps_per_decision": dt_steps,
        "grid_cells": cells,
        "warmup": args.warmup,
        "repeats": args.repeats,
        "steps": repeats.iter().map(|r| r.0).sum::<usize>(),
        "seconds": repeats.iter().map(|r| r.1.as_secs_f64()).sum::<f64>(),
        "resets_timed": false,
        "resets_in_timing": repeats.iter().map(|r| r.2).sum::<usize>(),
        "us_per_step": us_per_step,
        "us_per_step_repeats": us,
        "us_per_call": us_per_step * k as f64,
        "steps_per_s": 1e6 / us_per_step,
        "pair": pair,
    }))
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(v) => {
            println!("{v}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("bench_env: {e}");
            ExitCode::FAILURE
        }
    }
}
