//! The policy study: the `paper` scenario (Section IV: Ω = (30, 0.5, 0.8), N = 5, start
//! clustered about (0, 70), random initial estimate, T_opt = 50 s, T_final = 400 s) over
//! seeds 0..20 for the planner (Table 1), fixed ρ = 30, 0 and 60 (R = 10), and random
//! formations. Every policy flies the same 20 episodes (same seed: same start, initial
//! estimate and measurement noise), so the comparison is paired.
//!
//! Per episode: the final normalised estimate error ‖(Ω̂ − Ω)/span‖ at t = 400 s, and the
//! time until the error stays below 5 %: the first time t ∈ {0, 10, 20, …, 400} from which
//! the error at every later such time is < 0.05 (`null` when the final error is not). To
//! see the error every 10 s (`--resolution`), the environment is stepped in 10 s segments
//! while every policy still decides every T_opt = 50 s (the action is held in between, the
//! planner's horizon is 50 s): the mission is bit-identical to 50 s steps (the noise is
//! drawn per dt step; `baselines/tests/policy.rs` pins it).
//! Summaries: mean and a 95 % bootstrap percentile interval of the mean (10 000 resamples,
//! seeded); for the time, episodes that never stay below 5 % count as 450 s (one decision
//! past the end, so that mean is a lower bound) and the number that reach it is given.
//! Paired comparisons: the mean per-seed difference (planner − other) with its bootstrap
//! interval, and per-seed wins / ties / losses.
//!
//! Writes `out/policy_study.json` = `{"<policy>": {"final_error": [...per seed],
//! "time_to_5pct": [...], "seeds": [...], "t": [...], "error": [[... per t] per seed]}}` and the
//! markdown tables to `out/policy_study.md` (also printed).
//!
//! ```text
//! cargo run --release -p baselines --example policy_study -- [--seeds 0..20] \
//!     [--policies 'planner;fixed:30,10;...'] [--resolution 10] [--out out/policy_study.json]
//! ```
//! (`--policies` is split at `;`, e.g. `--policies 'planner;fixed:30,10'`.)

mod common;
use common::{Seeds, interval, mean, parse_seeds};
mod progress;

use baselines::{Horizon, Metric, ObservabilityPlanner, PlannerConfig, Policy, parse_policy};
use clap::Parser;
use env_core::env::AgentView;
use env_core::env::{Env, EnvConfig};
use rayon::prelude::*;
use serde_json::json;
use std::fmt::Write as _;
use std::process::ExitCode;

const DEFAULT_POLICIES: [&str; 5] = ["planner", "fixed:30,10", "fixed:0,10", "fixed:60,10", "random"];
const THRESHOLD: f64 = 0.05;

/// The paired policy study of the paper scenario.
#[derive(Parser, Debug)]
#[command(about = "Policy study: every policy over the same seeds of the paper scenario, paired comparisons")]
struct Args {
    /// Seeds `A..B` (end excluded; at least two).
    #[arg(long, default_value = "0..20", value_parser = parse_seeds)]
    seeds: Seeds,
    /// Policies separated by `;` (the first is compared with each other one), e.g.
    /// `planner;fixed:30,10`. Default `planner;fixed:30,10;fixed:0,10;fixed:60,10;random`.
    #[arg(long, value_delimiter = ';')]
    policies: Vec<String>,
    /// Interval at which the error is recorded (s; must divide T_opt = 50).
    #[arg(long, default_value_t = 10.0)]
    resolution: f64,
    /// Output JSON file; the markdown tables go next to it (`.md`).
    #[arg(long, default_value = "out/policy_study.json")]
    out: String,
}

/// A policy that decides every `every` environment steps and holds its action in between.
struct Every {
    inner: Box<dyn Policy>,
    every: usize,
    count: usize,
    last: baselines::Action,
}

impl Policy for Every {
    fn name(&self) -> String {
        self.inner.name()
    }
    fn reset(&mut self, seed: Option<u64>) {
        self.count = 0;
        self.inner.reset(seed);
    }
    fn act(&mut self, obs: &[f32], view: &AgentView<'_>) -> baselines::Result<baselines::Action> {
        if self.count % self.every == 0 {
            self.last = self.inner.act(obs, view)?;
        }
        self.count += 1;
        Ok(self.last)
    }
}

/// The policy named `spec`, deciding every T_opt; a planner plans over T_opt = 50 s.
fn policy(spec: &str, every: usize) -> Result<Box<dyn Policy>, String> {
    let inner: Box<dyn Policy> = if spec == "planner" || spec.starts_with("planner:") {
        let metric = match spec.split_once(':') {
            Some((_, m)) => Metric::from_name(m).map_err(|e| e.to_string())?,
            None => Metric::Xi,
        };
        let horizon = Horizon::Seconds(EnvConfig::paper().t_opt);
        let cfg = PlannerConfig { metric, horizon, ..PlannerConfig::paper() };
        Box::new(ObservabilityPlanner::new(cfg).map_err(|e| e.to_string())?)
    } else {
        parse_policy(spec).map_err(|e| e.to_string())?
    };
    Ok(Box::new(Every { inner, every, count: 0, last: [0.0; 2].into() }))
}

/// One episode: the error after reset and after every segment.
struct Episode {
    errors: Vec<f64>,
    times: Vec<f64>,
}

fn episode(spec: &str, seed: u64, resolution: f64) -> Result<Episode, String> {
    let paper = EnvConfig::paper();
    let every = (paper.t_opt / resolution).round() as usize;
    let mut env = Env::new(EnvConfig { t_opt: resolution, ..paper }).map_err(|e| e.to_string())?;
    let mut policy = policy(spec, every)?;
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(seed), &mut obs).map_err(|e| e.to_string())?;
    policy.reset(Some(seed));
    let mut errors = vec![env.info().estimate_error];
    let mut times = vec![0.0];
    loop {
        let action = policy.act(&obs, &env.agent_view()).map_err(|e| format!("{spec}, seed {seed}: {e}"))?;
        let (_, terminated, _) = env.step(&action, &mut obs).map_err(|e| e.to_string())?;
        errors.push(env.info().estimate_error);
        times.push(env.info().time);
        if terminated {
            return Ok(Episode { errors, times });
        }
    }
}

/// The first time from which every later error is below the threshold.
fn time_to_threshold(ep: &Episode) -> Option<f64> {
    let mut t = None;
    for (k, &e) in ep.errors.iter().enumerate().rev() {
        if e < THRESHOLD {
            t = Some(ep.times[k]);
        } else {
            break;
        }
    }
    t
}

fn fmt_ci(x: &[f64], digits: usize, seed: u64) -> String {
    let (lo, hi) = interval(x, seed);
    format!("{:.*} [{:.*}, {:.*}]", digits, mean(x), digits, lo, digits, hi)
}

fn run(mut args: Args) -> Result<(), String> {
    if args.policies.is_empty() {
        args.policies = DEFAULT_POLICIES.iter().map(|s| s.to_string()).collect();
    }
    args.policies = args.policies.iter().map(|s| s.trim().to_string()).collect();
    let seeds = std::mem::take(&mut args.seeds.0);
    let t_opt = EnvConfig::paper().t_opt;
    let k = (t_opt / args.resolution).round();
    if !(k >= 1.0 && (k * args.resolution - t_opt).abs() < 1e-9) {
        return Err(format!("--resolution {}: must divide T_opt = {t_opt}", args.resolution));
    }
    for p in &args.policies {
        policy(p, 1)?;
    }
    let jobs: Vec<(usize, u64)> =
        (0..args.policies.len()).flat_map(|p| seeds.iter().map(move |&s| (p, s))).collect();
    let progress = progress::bar(jobs.len() as u64, "episodes");
    let started = std::time::Instant::now();
    let results: Vec<Result<Episode, String>> = jobs
        .par_iter()
        .map(|&(p, seed)| {
            let r = episode(&args.policies[p], seed, args.resolution);
            progress.inc(1);
            r
        })
        .collect();
    progress.finish_and_clear();
    let elapsed = started.elapsed().as_secs_f64();
    let mut by_policy: Vec<Vec<Episode>> = args.policies.iter().map(|_| Vec::new()).collect();
    for (&(p, _), r) in jobs.iter().zip(results) {
        by_policy[p].push(r?);
    }

    let never = EnvConfig::paper().t_final + EnvConfig::paper().t_opt;
    let mut json_out = serde_json::Map::new();
    let mut finals: Vec<Vec<f64>> = Vec::new();
    let mut times: Vec<Vec<f64>> = Vec::new();
    let mut md = String::new();
    let n = seeds.len();
    let _ = writeln!(
        md,
        "| policy | final error, mean [95 % CI] | time to stay < 5 % (s), mean [95 % CI] | reach 5 % | final error < 5 % |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    for (p, eps) in by_policy.iter().enumerate() {
        let name = policy(&args.policies[p], 1)?.name();
        let fin: Vec<f64> = eps.iter().map(|e| *e.errors.last().expect("one decision at least")).collect();
        let ttt: Vec<Option<f64>> = eps.iter().map(time_to_threshold).collect();
        let ttt_c: Vec<f64> = ttt.iter().map(|t| t.unwrap_or(never)).collect();
        let reached = ttt.iter().filter(|t| t.is_some()).count();
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {reached}/{n} | {}/{n} |",
            fmt_ci(&fin, 3, 1),
            fmt_ci(&ttt_c, 0, 2),
            fin.iter().filter(|&&e| e < THRESHOLD).count()
        );
        json_out.insert(
            name,
            json!({
                "final_error": fin,
                "time_to_5pct": ttt,
                "seeds": seeds,
                "t": eps[0].times,
                "error": eps.iter().map(|e| e.errors.clone()).collect::<Vec<_>>(),
            }),
        );
        finals.push(fin);
        times.push(ttt_c);
    }
    let _ = writeln!(
        md,
        "\nPaired against `{}` (difference = it − other, per seed; negative is better for it):\n",
        args.policies[0]
    );
    let _ = writeln!(
        md,
        "| other | final error diff, mean [95 % CI] | wins / ties / losses | time diff (s), mean [95 % CI] | wins / ties / losses |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    let wtl = |d: &[f64], tol: f64| {
        let w = d.iter().filter(|&&x| x < -tol).count();
        let l = d.iter().filter(|&&x| x > tol).count();
        format!("{w} / {} / {l}", d.len() - w - l)
    };
    for p in 1..by_policy.len() {
        let name = policy(&args.policies[p], 1)?.name();
        let df: Vec<f64> = finals[0].iter().zip(&finals[p]).map(|(a, b)| a - b).collect();
        let dt: Vec<f64> = times[0].iter().zip(&times[p]).map(|(a, b)| a - b).collect();
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} | {} |",
            fmt_ci(&df, 3, 3),
            wtl(&df, 1e-9),
            fmt_ci(&dt, 0, 4),
            wtl(&dt, 1e-9)
        );
    }
    let _ = writeln!(
        md,
        "\n{} episodes ({} policies × {} seeds, seeds {}..{}; error seen every {} s) in {elapsed:.0} s on {} threads.",
        jobs.len(),
        args.policies.len(),
        n,
        seeds[0],
        seeds[n - 1] + 1,
        args.resolution,
        rayon::current_num_threads()
    );
    print!("{md}");
    common::write_output(&args.out, &serde_json::Value::Object(json_out).to_string())?;
    let md_path = std::path::Path::new(&args.out).with_extension("md");
    common::write_output(&md_path, &md)?;
    println!("wrote {} and {}", args.out, md_path.display());
    Ok(())
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("policy_study: {msg}");
            ExitCode::from(2)
        }
    }
}
