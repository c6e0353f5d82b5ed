//! Scripted rollouts: runs episodes of a scenario under a policy and writes one JSON object
//! per decision to `out/<name>.jsonl`:
//! `{seed, episode, policy, t, action: {rho, radius}, map, truth, error, xi_true, reward,
//! planner_curve}`, where `t` is the time at the end of the decision's segment, `xi_true`
//! the unobservability index of the segment about the truth (`null` where singular), and
//! `planner_curve` (only when the planner ran) `{t, rho: [...], radius: [...],
//! xi: [... null where infinite], metric, value: [...], chosen, fallback}`: the planner's
//! analysis at the start of the segment. Prints a summary table; a progress bar on stderr
//! for runs longer than a few seconds.
//!
//! Policies: `planner` (the observability planner of Table 1, `planner:METRIC` for another
//! metric), `fixed:RHO,R`, `random` / `random:SEED` (see `baselines::parse_policy`).
//! Seeds: `--seeds 0,1,2` or `--seeds 0..5` (end excluded); each seed's first episode is
//! `reset(seed)`, its further episodes continue the stream.
//!
//! ```text
//! cargo run --release -p baselines --example rollout -- \
//!     [--scenario paper|random] [--policy planner|fixed:RHO,R|random[:SEED]] \
//!     [--seeds 0,1,2 | --seeds 0..5] [--episodes E] \
//!     [--reward estimate_error|unobservability|information_gain] [--name NAME] [--out PATH]
//! ```
//! `--fixed RHO,R` is short for `--policy fixed:RHO,R`. The default name is
//! `rollout_<policy>` (e.g. `out/rollout_planner.jsonl`).

use baselines::progress::Progress;
use baselines::{Policy, parse_policy};
use env_core::env::{Env, EnvConfig, RewardKind};
use serde_json::json;
use std::io::Write;
use std::process::ExitCode;

struct Args {
    scenario: String,
    policy: String,
    seeds: Vec<u64>,
    episodes: usize,
    reward: RewardKind,
    name: Option<String>,
    out: Option<String>,
}

fn parse_seeds(text: &str) -> Result<Vec<u64>, String> {
    if let Some((a, b)) = text.split_once("..") {
        let a: u64 = a.trim().parse().map_err(|e| format!("--seeds {a}: {e}"))?;
        let b: u64 = b.trim().parse().map_err(|e| format!("--seeds {b}: {e}"))?;
        return Ok((a..b).collect());
    }
    text.split(',').map(|s| s.trim().parse().map_err(|e| format!("--seeds {s}: {e}"))).collect()
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        scenario: "paper".into(),
        policy: "fixed:30,10".into(),
        seeds: (0..5).collect(),
        episodes: 1,
        reward: RewardKind::EstimateError,
        name: None,
        out: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--scenario" => args.scenario = value()?,
            "--policy" => args.policy = value()?,
            "--fixed" => args.policy = format!("fixed:{}", value()?),
            "--seeds" => args.seeds = parse_seeds(&value()?)?,
            "--episodes" => args.episodes = value()?.parse().map_err(|e| format!("--episodes: {e}"))?,
            "--reward" => {
                args.reward =
                    serde_json::from_value(json!(value()?)).map_err(|e| format!("--reward: {e}"))?;
            }
            "--name" => args.name = Some(value()?),
            "--out" => args.out = Some(value()?),
            "-h" | "--help" => return Err("see the doc comment of examples/rollout.rs for the flags".into()),
            other => return Err(format!("unknown argument {other}")),
        }
    }
    if args.episodes == 0 {
        return Err("--episodes: at least 1".into());
    }
    if args.seeds.is_empty() {
        return Err("--seeds: at least one seed".into());
    }
    Ok(args)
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
    let mut policy: Box<dyn Policy> = parse_policy(&args.policy).map_err(|e| e.to_string())?;
    let name = args.name.clone().unwrap_or_else(|| format!("rollout_{}", slug(&policy.name())));
    let path = args.out.clone().unwrap_or_else(|| format!("out/{name}.jsonl"));
    if let Some(dir) = std::path::Path::new(&path).parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let file = std::fs::File::create(&path).map_err(|e| format!("{path}: {e}"))?;
    let mut out = std::io::BufWriter::new(file);
    let mut obs = vec![0.0; env.obs_dim()];
    let progress = Progress::new("decisions", (args.seeds.len() * args.episodes * decisions) as u64);
    let started = std::time::Instant::now();
    println!("scenario {}, policy {}", args.scenario, policy.name());
    println!(
        "{:>6} {:>8} {:>12} {:>12} {:>28} {:>22}",
        "seed", "episode", "final error", "return", "final MAP", "formations rho (R)"
    );
    let mut finals = Vec::new();
    for &seed in &args.seeds {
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
            progress.println(&format!(
                "{seed:>6} {episode:>8} {:>12.4} {ret:>12.4} {map:>28}   {} {radius}",
                info.estimate_error,
                rhos.join(",")
            ));
        }
    }
    progress.finish();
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
    match parse_args().and_then(|a| run(&a)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("rollout: {msg}");
            ExitCode::from(2)
        }
    }
}
