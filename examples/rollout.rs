//! Scripted rollouts: runs episodes of a scenario under a policy and writes one JSON object
//! per decision to `out/<name>.jsonl`:
//! `{seed, episode, policy, t, action: {rho, radius}, map, truth, error, xi_true, reward,
//! planner_curve}`, where `t` is the time at the end of the decision's segment, `xi_true`
//! the unobservability index of the segment about the truth (`null` where singular), and
//! `planner_curve` (only when the planner ran) `{t, rho: [...], radius: [...],
//! xi: [... null where infinite], metric, value: [...], chosen, fallback}`: the planner's
//! analysis at the start of the segment. Prints a summary table, and a progress bar on
//! stderr when it is a terminal.
//!
//! Policies: `planner` (the observability planner of Table 1, `planner:METRIC` for another
//! metric), `fixed:RHO,R`, `random` / `random:SEED` (see `baselines::parse_policy`).
//! Seeds: `--seeds 0,1,2` or `--seeds 0..5` (end excluded); each seed's first episode is
//! `reset(seed)`, its further episodes continue the stream.
//!
//! ```text
//! cargo run --release -p baselines --example rollout -- \
//!     [--scenario paper|random|hard] [--policy planner|fixed:RHO,R|random[:SEED]] \
//!     [--seeds 0,1,2 | --seeds 0..5] [--episodes E] \
//!     [--reward estimate_error|unobservability|information_gain] [--name NAME] [--out PATH]
//! ```
//! `--fixed RHO,R` is short for `--policy fixed:RHO,R`. The default name is
//! `rollout_<policy>` (e.g. `out/rollout_planner.jsonl`).

mod progress;

use baselines::{Policy, parse_policy};
use clap::Parser;
use env_core::env::{Env, EnvConfig, RewardKind};
use serde_json::json;
use std::io::Write;
use std::process::ExitCode;

/// Scripted rollouts of a policy in a scenario.
#[derive(Parser, Debug)]
#[command(about = "Runs episodes of a scenario under a policy; one JSON line per decision")]
struct Args {
    /// Scenario: `paper` (Section IV), `random` (truth drawn per episode) or `hard`.
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// Policy: `planner`, `planner:METRIC`, `fixed:RHO,R` (lengths) or `random[:SEED]`.
    #[arg(long, default_value = "fixed:30,10")]
    policy: String,
    /// Short for `--policy fixed:RHO,R`.
    #[arg(long, value_name = "RHO,R", conflicts_with = "policy")]
    fixed: Option<String>,
    /// Episode seeds: `0,1,2` or `0..5` (end excluded); at least one.
    #[arg(long, default_value = "0..5", value_parser = parse_seeds)]
    seeds: Seeds,
    /// Episodes per seed (≥ 1); the first is `reset(seed)`, the others continue the stream.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Reward: `estimate_error`, `unobservability` or `information_gain`.
    #[arg(long, default_value = "estimate_error", value_parser = parse_reward)]
    reward: RewardKind,
    /// Output name (default `rollout_<policy>`): the file is `out/<name>.jsonl`.
    #[arg(long)]
    name: Option<String>,
    /// Output file (overrides `--name` for the path).
    #[arg(long)]
    out: Option<String>,
}

/// A list of seeds (a newtype so clap takes it as one value).
#[derive(Clone, Debug)]
struct Seeds(Vec<u64>);

fn parse_seeds(text: &str) -> Result<Seeds, String> {
    let seeds: Vec<u64> = if let Some((a, b)) = text.split_once("..") {
        let a: u64 = a.trim().parse().map_err(|e| format!("{a}: {e}"))?;
        let b: u64 = b.trim().parse().map_err(|e| format!("{b}: {e}"))?;
        (a..b).collect()
    } else {
        text.split(',')
            .map(|s| s.trim().parse().map_err(|e| format!("{s}: {e}")))
            .collect::<Result<_, _>>()?
    };
    if seeds.is_empty() {
        return Err("at least one seed".into());
    }
    Ok(Seeds(seeds))
}

fn parse_reward(text: &str) -> Result<RewardKind, String> {
    serde_json::from_value(json!(text)).map_err(|e| e.to_string())
}

/// A file-name-safe form of a policy name (`fixed:30,10` → `fixed_30_10`).
fn slug(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '.' || c == '-' { c } else { '_' }).collect()
}

fn finite(x: f64) -> serde_json::Value {
    if x.is_finite() { json!(x) } else { json!(null) }
}

fn run(args: &Args) -> Result<(), String> {
    let cfg =
        EnvConfig { reward: args.reward, ..EnvConfig::named(&args.scenario).map_err(|e| e.to_string())? };
    let decisions = cfg.decisions();
    let mut env = Env::new(cfg).map_err(|e| e.to_string())?;
    let spec = args.fixed.as_ref().map_or_else(|| args.policy.clone(), |f| format!("fixed:{f}"));
    let mut policy: Box<dyn Policy> = parse_policy(&spec).map_err(|e| e.to_string())?;
    let name = args.name.clone().unwrap_or_else(|| format!("rollout_{}", slug(&policy.name())));
    let path = args.out.clone().unwrap_or_else(|| format!("out/{name}.jsonl"));
    if let Some(dir) = std::path::Path::new(&path).parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let file = std::fs::File::create(&path).map_err(|e| format!("{path}: {e}"))?;
    let mut out = std::io::BufWriter::new(file);
    let mut obs = vec![0.0; env.obs_dim()];
    let seeds = &args.seeds.0;
    let progress = progress::bar(seeds.len() as u64 * args.episodes * decisions as u64, "decisions");
    let started = std::time::Instant::now();
    println!("scenario {}, policy {}", args.scenario, policy.name());
    println!(
        "{:>6} {:>8} {:>12} {:>12} {:>28} {:>22}",
        "seed", "episode", "final error", "return", "final MAP", "formations rho (R)"
    );
    let mut finals = Vec::new();
    for &seed in seeds {
        for episode in 0..args.episodes {
            let episode_seed = (episode == 0).then_some(seed);
            env.reset(episode_seed, &mut obs).map_err(|e| e.to_string())?;
            policy.reset(episode_seed);
            let mut ret = 0.0;
            let mut formations = Vec::new();
            loop {
                let action = policy.act(&obs, &env.agent_view()).map_err(|e| e.to_string())?;
                let curve = policy.last_plan().map(|p| p.curve());
                let (reward, terminated, _) = env.step(&action, &mut obs).map_err(|e| e.to_string())?;
                ret += reward;
                let info = env.info();
                formations.push((info.rho, info.radius));
                let mut line = json!({
                    "seed": seed, "episode": episode, "policy": policy.name(), "t": info.time,
                    "action": {"rho": info.rho, "radius": info.radius},
                    "map": info.map, "truth": info.truth, "error": info.estimate_error,
                    "xi_true": info.xi_true.map(finite), "reward": reward,
                });
                if let Some(c) = curve {
                    line["planner_curve"] = serde_json::to_value(c).map_err(|e| e.to_string())?;
                }
                writeln!(out, "{line}").map_err(|e| e.to_string())?;
                progress.inc(1);
                if terminated {
                    break;
                }
            }
            let info = env.info();
            finals.push(info.estimate_error);
            let map = format!("({:.1}, {:.2}, {:.2})", info.map[0], info.map[1], info.map[2]);
            let rhos: Vec<String> = formations.iter().map(|(r, _)| format!("{r:.0}")).collect();
            let radii: Vec<f64> = formations.iter().map(|f| f.1).collect();
            let radius = if radii.iter().all(|r| (r - radii[0]).abs() < 1e-9) {
                format!("({:.1})", radii[0])
            } else {
                "(varies)".into()
            };
            progress.suspend(|| {
                println!(
                    "{seed:>6} {episode:>8} {:>12.4} {ret:>12.4} {map:>28}   {} {radius}",
                    info.estimate_error,
                    rhos.join(",")
                )
            });
        }
    }
    progress.finish_and_clear();
    out.flush().map_err(|e| e.to_string())?;
    let n = finals.len() as f64;
    let mean = finals.iter().sum::<f64>() / n;
    let below = finals.iter().filter(|&&e| e < 0.05).count();
    println!(
        "{} episodes: mean final error {mean:.4}, {below} below 5 %, {:.1} s",
        finals.len(),
        started.elapsed().as_secs_f64()
    );
    println!("wrote {path}");
    Ok(())
}

fn main() -> ExitCode {
    match run(&Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("rollout: {msg}");
            ExitCode::from(2)
        }
    }
}
