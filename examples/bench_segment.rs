//! The Rust side of the NumPy comparison (`benches/numpy_reference.py`, DESIGN.md "Figures the
//! project must reach"): one 50 s decision segment and one planner sweep, recorded for the
//! agreement checks and timed.
//!
//! ```text
//! cargo run --release --locked -q -p env_core --example bench_segment -- \
//!     [--seed S] [--rho RHO] [--radius R] [--repeats K] [--generic-steps G] \
//!     [--planner-seed P] [--planner-repeats J] [--planner-threads 1,2] [--no-record] [--out PATH]
//! ```
//!
//! # The segment
//! The paper scenario (N = 5, dt = 0.1, RK4, Theorem 2, σ = 0.1, 50³ grid, two-accumulator
//! filter), reset with `--seed` (default 0), then 500 dt steps of the formation `(ρ, R)`
//! (default 30, 10), each exactly the body of the loop of `Env::step`:
//! RK4 step of the closed loop on the current estimate → true flow at every vehicle + σ·η →
//! `GridFilter::update` → `GridFilter::map_index` → the MAP node as the new estimate.
//! Nothing else: no gramian about the truth and no posterior summary (`Env::step` does both
//! once per segment; the NumPy side does neither). The example first checks that its loop is
//! `Env::step`'s: the same seed through `Env::step` gives bit-identical final states and MAP.
//!
//! Recorded (unless `--no-record`): start states, initial estimate, the standard normal
//! deviates η drawn (ChaCha8, the env's stream after its reset draws), the trajectory after
//! every step, the MAP flat index after every step, the counters and the final normalised
//! log posterior.
//!
//! Timed (`--repeats`, default 20, after 2 untimed warm-ups; median and min reported), each
//! from the same start (closed loop cloned, filter reset with the clock stopped):
//! * `segment_predrawn`: the 500 steps with the recorded η read from memory: the **same work
//!   as the NumPy segment**, which is handed the same η;
//! * `segment_drawn`: the 500 steps drawing η from ChaCha8 as `Env::step` does;
//! * `segment_generic`: the first `--generic-steps` (default 20) steps on the brute-force
//!   `generic` filter path (information: Rust brute force against NumPy brute force).
//!
//! # The planner sweep
//! Table 1's sweep as `baselines::ObservabilityPlanner::plan` runs it (`nominal_system` +
//! `sweep_formations` + the choice), built from `env_core` alone: 41 candidates
//! `ρ = 0, 2, …, 80`, `R = 10`, from the paper scenario's start of `--planner-seed` (default
//! 2012, the criterion bench's), estimate `Ω̂ = (30, 0.5, 0.8)`, horizon 50 s (500 RK4 steps),
//! 6 perturbed runs (eq. 21, ε = 0.2 |Ω̂|, central differences). Timed on a rayon pool of
//! 1 and of 2 threads (`--planner-repeats`, default 5, after one warm-up each). Recorded:
//! the states, every candidate's gramian and metrics.
//!
//! Prints a one-line summary to stderr and writes the JSON to `--out` (default
//! `target/bench_numpy/rust.json`).

use clap::Parser;
use env_core::closed_loop::{ClosedLoop, DynamicsConfig};
use env_core::env::segment::Noise;
use env_core::env::{ControlConfig, Env, EnvConfig, SegmentBuffers, fly_segment, formation_to_action};
use env_core::filter::{FilterPath, GridFilter};
use env_core::flow::{AnyFlow, FlowModel, RankineVortex};
use env_core::formation::FormationControl;
use env_core::gramian::{ClosedLoopSystem, ControlFlow, GramianConfig, argmin_xi, sweep_formations};
use env_core::vehicle::VehicleState;
use rand::{RngExt, SeedableRng};
use serde_json::{Value, json};
use std::hint::black_box;
use std::process::ExitCode;
use std::time::Instant;

/// The Rust side of the NumPy comparison (module docs).
#[derive(Parser, Debug)]
#[command(
    about = "One 50 s decision segment and one planner sweep, recorded and timed (NumPy comparison)",
    allow_negative_numbers = true
)]
struct Args {
    /// Seed of the paper scenario's reset for the segment.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Formation distance ρ flown by the segment (length).
    #[arg(long, default_value_t = 30.0)]
    rho: f64,
    /// Formation radius R flown by the segment (length).
    #[arg(long, default_value_t = 10.0)]
    radius: f64,
    /// Timed repeats of each segment variant (0 counts as 1; after 2 untimed warm-ups).
    #[arg(long, default_value_t = 20)]
    repeats: usize,
    /// dt steps of the timed brute-force `generic` filter segment.
    #[arg(long, default_value_t = 20)]
    generic_steps: usize,
    /// Seed of the paper scenario's start for the planner sweep (the criterion bench's).
    #[arg(long, default_value_t = 2012)]
    planner_seed: u64,
    /// Timed repeats of the planner sweep per pool size (after one warm-up each).
    #[arg(long, default_value_t = 5)]
    planner_repeats: usize,
    /// Pool sizes the planner sweep is timed on, comma-separated (one pool each). `1` alone,
    /// with `RAYON_NUM_THREADS=1`, makes an instruction count under callgrind repeatable (no
    /// idle worker spinning).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    planner_threads: Vec<usize>,
    /// Do not record noise, trajectory, MAP indices and posterior in the output.
    #[arg(long = "no-record", action = clap::ArgAction::SetFalse)]
    record: bool,
    /// Output JSON file (parent directories are created).
    #[arg(long, default_value = "target/bench_numpy/rust.json")]
    out: String,
}

fn parse_args() -> Args {
    let mut a = Args::parse();
    a.repeats = a.repeats.max(1);
    a
}

fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn stats(ms: &[f64]) -> Value {
    json!({
        "median_ms": median(ms),
        "min_ms": ms.iter().copied().fold(f64::INFINITY, f64::min),
        "repeats_ms": ms,
    })
}

/// What one segment records (only when asked).
#[derive(Default)]
struct Record {
    noise: Vec<f64>,
    trajectory: Vec<f64>,
    map_index: Vec<usize>,
}

fn push_states(out: &mut Vec<f64>, states: &[VehicleState]) {
    for s in states {
        out.extend_from_slice(&[s.x, s.y, s.theta]);
    }
}

/// A source of standard normal deviates for one segment that can start over.
trait Restart: Noise {
    /// Back to the first deviate of the segment.
    fn restart(&mut self);
}

/// Deviates drawn from ChaCha8 as `Env::step` draws them, from a given stream position.
struct Drawn {
    start: env_core::Rng,
    rng: env_core::Rng,
}

impl Noise for Drawn {
    #[inline]
    fn next_normal(&mut self) -> f64 {
        self.rng.next_normal()
    }
}

impl Restart for Drawn {
    fn restart(&mut self) {
        self.rng.clone_from(&self.start);
    }
}

/// Deviates read from memory (the recorded ones: what the NumPy side is handed).
struct Predrawn<'a> {
    z: &'a [f64],
    i: usize,
}

impl Noise for Predrawn<'_> {
    #[inline]
    fn next_normal(&mut self) -> f64 {
        let z = self.z[self.i];
        self.i += 1;
        z
    }
}

impl Restart for Predrawn<'_> {
    fn restart(&mut self) {
        self.i = 0;
    }
}

/// The segment loop of `Env::step` itself ([`fly_segment`]), `steps` times, recording the
/// deviates, MAP indices and states when `record` is given.
fn segment<N: Noise>(
    sim: &mut ClosedLoop<AnyFlow>,
    filter: &mut GridFilter,
    sigma: [f64; 2],
    steps: usize,
    noise: &mut N,
    buf: &mut SegmentBuffers,
    mut record: Option<&mut Record>,
) -> Result<(), String> {
    if let Some(r) = record.as_deref_mut() {
        push_states(&mut r.trajectory, sim.states());
    }
    fly_segment(sim, filter, sigma, steps, noise, buf, |s| {
        if let Some(r) = record.as_deref_mut() {
            r.noise.extend_from_slice(s.deviates);
            r.map_index.push(s.map_index);
            push_states(&mut r.trajectory, s.sim.states());
        }
    })
    .map_err(|e| e.to_string())
}

/// Milliseconds of `repeats` segments of `steps` steps on the filter path `path`, each from
/// the start `st` (loop cloned, filter reset and noise restarted with the clock stopped),
/// after two untimed warm-ups.
fn time_segment<N: Restart>(
    cfg: &EnvConfig,
    st: &Start,
    path: FilterPath,
    steps: usize,
    repeats: usize,
    noise: &mut N,
) -> Result<Vec<f64>, String> {
    let mut fcfg = cfg.filter.clone();
    fcfg.path = path;
    let mut filter = GridFilter::new(AnyFlow::Rankine(RankineVortex), &fcfg).map_err(|e| e.to_string())?;
    let n = cfg.n_vehicles;
    let mut buf = SegmentBuffers::new(n, st.map.clone());
    let mut ms = Vec::with_capacity(repeats);
    for rep in 0..repeats + 2 {
        let mut sim = st.sim.clone();
        filter.reset();
        noise.restart();
        let t0 = Instant::now();
        segment(&mut sim, &mut filter, cfg.filter.sigma, steps, noise, &mut buf, None)?;
        let dt = t0.elapsed().as_secs_f64() * 1e3;
        black_box((&sim, &buf.map));
        if rep >= 2 {
            ms.push(dt);
        }
    }
    Ok(ms)
}

/// The start of the segment: the loop after `Env::reset(seed)`, the estimate, and the env's
/// stream positioned after its reset draws (start states, initial node).
struct Start {
    sim: ClosedLoop<AnyFlow>,
    map: Vec<f64>,
    node: usize,
    rng: env_core::Rng,
    action: env_core::env::Action,
    rho: f64,
    radius: f64,
}

fn start(cfg: &EnvConfig, seed: u64, rho: f64, radius: f64) -> Result<(Start, Env), String> {
    let err = |e: env_core::Error| e.to_string();
    let mut env = Env::new(cfg.clone()).map_err(err)?;
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(seed), &mut obs).map_err(err)?;
    // The formation the env applies for the action of (ρ, R) (the affine map may round).
    let action = formation_to_action(&cfg.action, rho, radius, cfg.control.direction);
    let ((rho, radius), _) = env.action_to_formation(&action);
    // Replay the reset's draws on a fresh stream: the truth is fixed (no draw), then the
    // start states, then the initial node.
    let mut rng = env_core::Rng::seed_from_u64(seed);
    let states = cfg.start.sample(cfg.n_vehicles, &mut rng);
    let len = env.filter().len();
    let node: usize = rng.random_range(0..len);
    if states != env.closed_loop().states() || env.filter().node(node) != env.info().map {
        return Err("replaying Env::reset's draws did not reproduce its start".into());
    }
    let mut sim = env.closed_loop().clone();
    sim.control_mut().set_formation(rho, radius);
    let map = env.info().map.clone();
    sim.set_estimate(&map).map_err(err)?;
    Ok((Start { sim, map, node, rng, action, rho, radius }, env))
}

fn run(args: &Args) -> Result<Value, String> {
    let err = |e: env_core::Error| e.to_string();
    let cfg = EnvConfig::paper();
    let n = cfg.n_vehicles;
    let steps = cfg.steps_per_decision();
    let sigma = cfg.filter.sigma;
    let model = AnyFlow::Rankine(RankineVortex);
    let (st, mut env) = start(&cfg, args.seed, args.rho, args.radius)?;

    // 1. The recorded segment, and the check that it is Env::step's.
    let mut filter = GridFilter::new(model, &cfg.filter).map_err(err)?;
    let mut sim = st.sim.clone();
    let mut drawn = Drawn { start: st.rng.clone(), rng: st.rng.clone() };
    let mut buf = SegmentBuffers::new(n, st.map.clone());
    let mut rec = Record::default();
    segment(&mut sim, &mut filter, sigma, steps, &mut drawn, &mut buf, Some(&mut rec))?;
    let map = buf.map.clone();
    let mut obs = vec![0.0; env.obs_dim()];
    env.step(&st.action, &mut obs).map_err(err)?;
    let same_as_env = env.closed_loop().states() == sim.states() && env.info().map == map;
    if !same_as_env {
        return Err("the segment loop differs from Env::step's (final states or MAP)".into());
    }
    let (c0, c1) = (st.sim.counters(), sim.counters());
    let final_log_posterior = filter.log_posterior();

    // 2. Timings of the segment.
    let mut predrawn = Predrawn { z: &rec.noise, i: 0 };
    let t_predrawn = time_segment(&cfg, &st, FilterPath::Auto, steps, args.repeats, &mut predrawn)?;
    let t_drawn = time_segment(&cfg, &st, FilterPath::Auto, steps, args.repeats, &mut drawn)?;
    let generic_steps = args.generic_steps.min(steps);
    let t_generic = if generic_steps > 0 {
        let reps = args.repeats.min(3);
        time_segment(&cfg, &st, FilterPath::Generic, generic_steps, reps, &mut predrawn)?
    } else {
        Vec::new()
    };

    // 3. The planner sweep.
    let planner = planner_sweep(args)?;

    let mut doc = json!({
        "bench": "bench_segment",
        "seed": args.seed,
        "n_vehicles": n,
        "steps": steps,
        "dt": cfg.dynamics.dt,
        "turn_rate_limit": cfg.dynamics.turn_rate_limit,
        "max_estimated_flow": cfg.dynamics.max_estimated_flow,
        "gain": cfg.control.gain,
        "rho": st.rho,
        "radius": st.radius,
        "sigma": sigma,
        "truth": env.info().truth,
        "grid": cfg.filter.grid.axes.iter().map(|a| json!([a.lower, a.upper, a.n])).collect::<Vec<_>>(),
        "initial_node": st.node,
        "initial_estimate": st.map,
        "same_as_env_step": same_as_env,
        "final_map": map,
        "counters": {"saturated": c1.saturated - c0.saturated, "clipped": c1.clipped - c0.clipped},
        "timing": {
            "segment_predrawn": stats(&t_predrawn),
            "segment_drawn": stats(&t_drawn),
            "segment_generic": {"steps": generic_steps, "stats": stats(&t_generic)},
            "repeats": args.repeats,
        },
        "planner": planner,
    });
    if args.record {
        doc["start_states"] = json!(st.sim.states().iter().map(|s| [s.x, s.y, s.theta]).collect::<Vec<_>>());
        doc["noise"] = json!(rec.noise);
        doc["trajectory"] = json!(rec.trajectory);
        doc["map_index"] = json!(rec.map_index);
        doc["final_log_posterior"] = json!(final_log_posterior);
    }
    Ok(doc)
}

/// Table 1's sweep from the planner seed's start states on the converged estimate, recorded
/// and timed on 1 and 2 threads.
fn planner_sweep(args: &Args) -> Result<Value, String> {
    let err = |e: env_core::Error| e.to_string();
    let cfg = EnvConfig::paper();
    let mut env = Env::new(cfg.clone()).map_err(err)?;
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(args.planner_seed), &mut obs).map_err(err)?;
    let states = env.closed_loop().states().to_vec();
    let estimate = [30.0, 0.5, 0.8];
    let model = AnyFlow::Rankine(RankineVortex);
    let control_cfg = ControlConfig::default();
    let dynamics = DynamicsConfig::default();
    let candidates: Vec<(f64, f64)> = (0..=40).map(|k| (2.0 * f64::from(k), 10.0)).collect();
    let gcfg = GramianConfig { horizon: cfg.t_opt, ..GramianConfig::default() };
    // `ObservabilityPlanner::plan` with `PlannerConfig::paper()`: the nominal loop (template
    // formation = the first candidate), the sweep, the argmin of ξ.
    let plan = || -> Result<(Vec<env_core::gramian::Gramian>, Option<usize>), String> {
        model.check_moderate(&estimate).map_err(err)?;
        let control =
            FormationControl::new(&control_cfg.formation(candidates[0].0, candidates[0].1), states.len())
                .map_err(err)?;
        let sim =
            ClosedLoop::new(model, estimate.to_vec(), estimate.to_vec(), control, dynamics, states.clone())
                .map_err(err)?;
        let system = ClosedLoopSystem::from_loop(&sim, &estimate, ControlFlow::Estimate).map_err(err)?;
        let grams: Vec<_> = sweep_formations(&system, &candidates, &gcfg)
            .into_iter()
            .collect::<Result<_, _>>()
            .map_err(err)?;
        let best = argmin_xi(grams.iter().map(|g| g.metrics.xi));
        Ok((grams, best))
    };
    let mut timings = serde_json::Map::new();
    for &threads in &args.planner_threads {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|e| e.to_string())?;
        let mut ms = Vec::new();
        for rep in 0..args.planner_repeats + 1 {
            let t0 = Instant::now();
            let out = pool.install(plan)?;
            let dt = t0.elapsed().as_secs_f64() * 1e3;
            black_box(out);
            if rep >= 1 {
                ms.push(dt);
            }
        }
        timings.insert(format!("threads_{threads}"), stats(&ms));
    }
    let (grams, best) = plan()?;
    let finite = |x: f64| if x.is_finite() { json!(x) } else { Value::Null };
    Ok(json!({
        "seed": args.planner_seed,
        "states": states.iter().map(|s| [s.x, s.y, s.theta]).collect::<Vec<_>>(),
        "estimate": estimate,
        "rho": candidates.iter().map(|c| c.0).collect::<Vec<_>>(),
        "radius": candidates[0].1,
        "horizon_steps": grams[0].steps,
        "runs": grams[0].runs,
        "eps": grams[0].eps,
        "xi": grams.iter().map(|g| finite(g.metrics.xi)).collect::<Vec<_>>(),
        "sigma_min": grams.iter().map(|g| g.metrics.sigma_min).collect::<Vec<_>>(),
        "sigma_max": grams.iter().map(|g| g.metrics.sigma_max).collect::<Vec<_>>(),
        "singular": grams.iter().map(|g| g.metrics.singular).collect::<Vec<_>>(),
        "w": grams.iter().map(|g| g.w.iter().copied().collect::<Vec<f64>>()).collect::<Vec<_>>(),
        "chosen": best,
        "timing": timings,
    }))
}

fn main() -> ExitCode {
    let args = parse_args();
    match run(&args) {
        Ok(doc) => {
            if let Some(dir) = std::path::Path::new(&args.out).parent() {
                if let Err(e) = std::fs::create_dir_all(dir) {
                    eprintln!("bench_segment: {}: {e}", dir.display());
                    return ExitCode::FAILURE;
                }
            }
            if let Err(e) = std::fs::write(&args.out, doc.to_string()) {
                eprintln!("bench_segment: {}: {e}", args.out);
                return ExitCode::FAILURE;
            }
            let t = &doc["timing"];
            let p = &doc["planner"]["timing"];
            eprintln!(
                "bench_segment: segment {:.3} ms (pre-drawn noise), {:.3} ms (drawn); planner sweep {:.1} ms (1 thread), {:.1} ms (2 threads); wrote {}",
                t["segment_predrawn"]["median_ms"].as_f64().unwrap_or(f64::NAN),
                t["segment_drawn"]["median_ms"].as_f64().unwrap_or(f64::NAN),
                p["threads_1"]["median_ms"].as_f64().unwrap_or(f64::NAN),
                p["threads_2"]["median_ms"].as_f64().unwrap_or(f64::NAN),
                args.out
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("bench_segment: {e}");
            ExitCode::FAILURE
        }
    }
}
