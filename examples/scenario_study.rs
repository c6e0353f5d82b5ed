//! The scenario study: does the formation matter in a scenario? Every fixed formation of a
//! grid, a diagnostic oracle and the paper's planner fly the same seeds of one scenario
//! (`paper`, `random`, `hard` or `adaptive`, optionally with `--overrides`), paired per seed.
//!
//! **Mission-mean error** of an episode: the mean of `info.estimate_error`
//! (`‖(Ω̂ − Ω)/span‖₂`, `span` the prior grid box) after each of the episode's
//! `D = T_final / T_opt` decisions, `(1/D) Σ_{d=1..D} e(d · T_opt)` (the error of the random
//! initial estimate at `t = 0` is not included). Lower is better; it rewards both a fast and
//! a lasting convergence.
//!
//! * **Fixed formations**: every `(ρ, R)` of `--rho-grid × --radius-grid` held for the whole
//!   mission, on seeds `--seeds` (seed `s` draws the truth, start, initial estimate and
//!   noise). Best and worst by the mean over seeds; their ratio.
//! * **Oracle** (a diagnostic, never a policy: it reads the truth): for seed `s` with truth
//!   `Ω_s`, the fixed formation with the smallest mean mission-mean error over the `K`
//!   (`--oracle-seeds`) *other* episodes seeded `10 000 + s·K + k` (`k < K`) with the same
//!   truth (`ResetOptions { truth: Some(Ω_s) }`), then scored on seed `s`. Its gain over the
//!   best fixed formation is `1 − oracle / best fixed` (of the means over seeds). The same
//!   oracle chosen from only the first 1, 2, 4, … of its `K` selection episodes is reported
//!   too (how much the noise of its own choice costs it), and the share of the best fixed
//!   formation's per-seed variance that is left when the truth is held (the variance over
//!   one seed's selection episodes, averaged over seeds, over the variance across seeds).
//! * **Planner**: `parse_policy("planner")` ([`baselines::ObservabilityPlanner::paper`]:
//!   ρ = 0, 2, …, 80 with R = 10, ξ over the next T_opt), on the same seeds.
//!
//! Summaries are means with a 95 % bootstrap percentile interval (10 000 resamples, seeded);
//! paired differences are per seed.
//!
//! Writes `--out` (JSON: the config, the formations, per-seed truths, mission-mean, final and
//! per-decision errors of every formation, the oracle's selection scores, choices and
//! scores, the planner's) and the markdown
//! tables next to it (`.md`, also printed).
//!
//! ```text
//! nice cargo run --release --locked -p baselines --example scenario_study -- \
//!     --scenario hard --seeds 0..50 --rho-grid 0:80:5 --radius-grid 5,10,20,40 \
//!     --oracle-seeds 4 --out out/scenario_study_hard.json
//! ```

mod common;
use common::{Grid, Seeds, interval, mean, parse_grid, parse_seeds};
mod progress;

use baselines::{Policy, parse_policy};
use clap::Parser;
use env_core::env::{Env, EnvConfig, ResetOptions};
use rayon::prelude::*;
use serde_json::json;
use std::fmt::Write as _;
use std::process::ExitCode;

/// First seed of the oracle's selection episodes.
const ORACLE_BASE: u64 = 10_000;

/// The scenario study (module docs).
#[derive(Parser, Debug)]
#[command(about = "Scenario study: fixed formations, a truth-aware oracle and the planner on the same seeds")]
struct Args {
    /// Scenario: `paper`, `random`, `hard` or `adaptive` (`EnvConfig::named`).
    #[arg(long, default_value = "hard")]
    scenario: String,
    /// JSON overrides of the scenario's config (merged as `env_core::config::with_overrides`),
    /// e.g. `'{"n_vehicles": 3}'`; for trying designs.
    #[arg(long)]
    overrides: Option<String>,
    /// Seeds `A..B` (end excluded; at least two).
    #[arg(long, default_value = "0..50", value_parser = parse_seeds)]
    seeds: Seeds,
    /// Centre distances ρ of the fixed formations: `a,b,c` or `lo:hi:step`.
    #[arg(long, default_value = "0:80:5", value_parser = parse_grid)]
    rho_grid: Grid,
    /// Radii R of the fixed formations: `a,b,c` or `lo:hi:step`.
    #[arg(long, default_value = "5,10,20,40", value_parser = parse_grid)]
    radius_grid: Grid,
    /// Number K of selection episodes per seed of the oracle (0: no oracle).
    #[arg(long, default_value_t = 4)]
    oracle_seeds: u64,
    /// Skip the planner.
    #[arg(long)]
    no_planner: bool,
    /// Output JSON file; the markdown goes next to it (`.md`).
    #[arg(long, default_value = "out/scenario_study.json")]
    out: String,
}

/// One episode's errors after each decision, and its truth.
struct Episode {
    errors: Vec<f64>,
    truth: Vec<f64>,
}

impl Episode {
    fn mission_mean(&self) -> f64 {
        mean(&self.errors)
    }
}

fn episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    seed: u64,
    options: &ResetOptions,
) -> Result<Episode, String> {
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset_with(Some(seed), options, &mut obs).map_err(|e| e.to_string())?;
    policy.reset(Some(seed));
    let truth = env.info().truth.clone();
    let mut errors = Vec::with_capacity(env.config().decisions());
    loop {
        let action = policy
            .act(&obs, &env.agent_view())
            .map_err(|e| format!("{}, seed {seed}: {e}", policy.name()))?;
        let (_, terminated, _) = env.step(&action, &mut obs).map_err(|e| e.to_string())?;
        errors.push(env.info().estimate_error);
        if terminated {
            return Ok(Episode { errors, truth });
        }
    }
}

fn fmt_ci(x: &[f64], seed: u64) -> String {
    let (lo, hi) = interval(x, seed);
    format!("{:.4} [{:.4}, {:.4}]", mean(x), lo, hi)
}

/// What one job runs.
#[derive(Clone, Copy, Debug)]
enum Job {
    /// Fixed formation `f` on evaluation seed index `i`.
    Fixed { f: usize, i: usize },
    /// Fixed formation `f` on selection episode `k` of evaluation seed index `i`.
    Select { f: usize, i: usize, k: u64 },
    /// The planner on evaluation seed index `i`.
    Planner { i: usize },
}

fn run_jobs(
    config: &EnvConfig,
    jobs: &[Job],
    seeds: &[u64],
    formations: &[(f64, f64)],
    truths: &[Vec<f64>],
    k_total: u64,
) -> Result<Vec<Episode>, String> {
    let progress = progress::bar(jobs.len() as u64, "episodes");
    let out: Vec<Result<Episode, String>> = jobs
        .par_iter()
        .map_init(
            || Env::new(config.clone()).expect("config validated"),
            |env, job| {
                let r = match *job {
                    Job::Fixed { f, i } => {
                        let (rho, r) = formations[f];
                        let mut p = parse_policy(&format!("fixed:{rho},{r}")).map_err(|e| e.to_string())?;
                        episode(env, &mut p, seeds[i], &ResetOptions::default())
                    }
                    Job::Select { f, i, k } => {
                        let (rho, r) = formations[f];
                        let mut p = parse_policy(&format!("fixed:{rho},{r}")).map_err(|e| e.to_string())?;
                        let opts = ResetOptions { truth: Some(truths[i].clone()), start: None };
                        episode(env, &mut p, ORACLE_BASE + seeds[i] * k_total + k, &opts)
                    }
                    Job::Planner { i } => {
                        let mut p = parse_policy("planner").map_err(|e| e.to_string())?;
                        episode(env, &mut p, seeds[i], &ResetOptions::default())
                    }
                };
                progress.inc(1);
                r
            },
        )
        .collect();
    progress.finish_and_clear();
    out.into_iter().collect()
}

/// The oracle's choice per seed from the first `k` selection episodes of `sel`
/// (`[seed][formation][episode]`): the formation with the smallest mean over them.
fn oracle_choice(sel: &[Vec<Vec<f64>>], k: usize) -> Vec<usize> {
    sel.iter()
        .map(|row| {
            let m: Vec<f64> = row.iter().map(|eps| mean(&eps[..k])).collect();
            (0..m.len()).min_by(|&a, &b| m[a].total_cmp(&m[b])).expect("a formation")
        })
        .collect()
}

/// Sample variance of `x` (`n − 1` in the denominator).
fn variance(x: &[f64]) -> f64 {
    let m = mean(x);
    x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() as f64 - 1.0)
}

fn run(args: Args) -> Result<(), String> {
    let base = EnvConfig::named(&args.scenario).map_err(|e| e.to_string())?;
    let config = match &args.overrides {
        Some(text) => {
            let v: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("--overrides: {e}"))?;
            env_core::config::with_overrides(&base, &v).map_err(|e| format!("--overrides: {e}"))?
        }
        None => base,
    };
    Env::new(config.clone()).map_err(|e| e.to_string())?;
    let seeds = args.seeds.0.clone();
    let n = seeds.len();
    let formations: Vec<(f64, f64)> =
        args.rho_grid.0.iter().flat_map(|&rho| args.radius_grid.0.iter().map(move |&r| (rho, r))).collect();
    let (b, rb) = (config.action.rho, config.action.radius);
    for &(rho, r) in &formations {
        if !(b[0] <= rho && rho <= b[1] && rb[0] <= r && r <= rb[1]) {
            return Err(format!("formation ({rho}, {r}) outside the action bounds ρ ∈ {b:?}, R ∈ {rb:?}"));
        }
    }
    let nf = formations.len();
    let k_total = args.oracle_seeds;
    let started = std::time::Instant::now();

    // Stage 1: every fixed formation and the planner on the evaluation seeds.
    let mut jobs: Vec<Job> = (0..nf).flat_map(|f| (0..n).map(move |i| Job::Fixed { f, i })).collect();
    if !args.no_planner {
        jobs.extend((0..n).map(|i| Job::Planner { i }));
    }
    let eps = run_jobs(&config, &jobs, &seeds, &formations, &[], k_total)?;
    let mut fixed = vec![vec![0.0; n]; nf]; // [formation][seed] mission-mean
    let mut fixed_final = vec![vec![0.0; n]; nf];
    let mut fixed_errors = vec![vec![Vec::new(); n]; nf]; // [formation][seed][decision]
    let mut planner = Vec::new();
    let mut planner_final = Vec::new();
    let mut truths = vec![Vec::new(); n];
    for (job, ep) in jobs.iter().zip(&eps) {
        match *job {
            Job::Fixed { f, i } => {
                fixed[f][i] = ep.mission_mean();
                fixed_final[f][i] = *ep.errors.last().expect("a decision");
                fixed_errors[f][i].clone_from(&ep.errors);
                truths[i].clone_from(&ep.truth);
            }
            Job::Planner { .. } => {
                planner.push(ep.mission_mean());
                planner_final.push(*ep.errors.last().expect("a decision"));
            }
            Job::Select { .. } => unreachable!(),
        }
    }
    let t_stage1 = started.elapsed().as_secs_f64();

    // Stage 2: the oracle's selection episodes (same truth, other noise seeds).
    let mut choice = Vec::new();
    let mut oracle = Vec::new();
    // [seed][formation][k]: mission-mean of selection episode k.
    let mut sel = vec![vec![vec![0.0; k_total as usize]; nf]; n];
    if k_total > 0 {
        let jobs: Vec<Job> = (0..nf)
            .flat_map(|f| (0..n).flat_map(move |i| (0..k_total).map(move |k| Job::Select { f, i, k })))
            .collect();
        let eps = run_jobs(&config, &jobs, &seeds, &formations, &truths, k_total)?;
        for (job, ep) in jobs.iter().zip(&eps) {
            if let Job::Select { f, i, k } = *job {
                sel[i][f][k as usize] = ep.mission_mean();
            }
        }
        choice = oracle_choice(&sel, k_total as usize);
        oracle = choice.iter().enumerate().map(|(i, &f)| fixed[f][i]).collect();
    }
    let elapsed = started.elapsed().as_secs_f64();

    // Summaries.
    let means: Vec<f64> = fixed.iter().map(|x| mean(x)).collect();
    let mut order: Vec<usize> = (0..nf).collect();
    order.sort_by(|&a, &b| means[a].total_cmp(&means[b]));
    let (best, worst) = (order[0], order[nf - 1]);
    let name = |f: usize| format!("ρ = {}, R = {}", formations[f].0, formations[f].1);
    let in_sample: Vec<f64> =
        (0..n).map(|i| (0..nf).map(|f| fixed[f][i]).fold(f64::INFINITY, f64::min)).collect();

    let mut md = String::new();
    let _ = writeln!(
        md,
        "## Scenario `{}`{}: {} seeds ({}..{}), {} fixed formations, oracle K = {}\n",
        args.scenario,
        if args.overrides.is_some() { " (with overrides)" } else { "" },
        n,
        seeds[0],
        seeds[n - 1] + 1,
        nf,
        k_total
    );
    if let Some(o) = &args.overrides {
        let _ = writeln!(md, "Overrides: `{o}`\n");
    }
    let _ = writeln!(md, "| figure | value |");
    let _ = writeln!(md, "|---|---|");
    let _ = writeln!(md, "| best fixed ({}) mission-mean error | {} |", name(best), fmt_ci(&fixed[best], 1));
    let _ =
        writeln!(md, "| worst fixed ({}) mission-mean error | {} |", name(worst), fmt_ci(&fixed[worst], 2));
    let _ = writeln!(md, "| worst / best | {:.2} |", means[worst] / means[best]);
    if !oracle.is_empty() {
        let mo = mean(&oracle);
        let _ = writeln!(md, "| oracle (K = {k_total}) mission-mean error | {} |", fmt_ci(&oracle, 3));
        let _ = writeln!(
            md,
            "| oracle gain 1 − oracle / best fixed | {:.1} % |",
            100.0 * (1.0 - mo / means[best])
        );
        let d: Vec<f64> = oracle.iter().zip(&fixed[best]).map(|(a, b)| a - b).collect();
        let _ = writeln!(md, "| oracle − best fixed, paired | {} |", fmt_ci(&d, 4));
        // The same oracle from fewer selection episodes (the first k of the K): how much
        // of its gain is lost to the noise of its own choice.
        let mut k = 1;
        while k < k_total as usize {
            let o: Vec<f64> = oracle_choice(&sel, k).iter().enumerate().map(|(i, &f)| fixed[f][i]).collect();
            let _ = writeln!(
                md,
                "| oracle gain from the first {k} of its K selection episodes | {:.1} % |",
                100.0 * (1.0 - mean(&o) / means[best])
            );
            k *= 2;
        }
        if k_total >= 2 {
            // Variance of the best fixed formation's per-seed score: the part left when the
            // truth is held (the selection episodes of one seed share its truth) against
            // the whole across seeds (truth, start, initial estimate and noise all drawn).
            let within = mean(&sel.iter().map(|row| variance(&row[best])).collect::<Vec<_>>());
            let total = variance(&fixed[best]);
            let _ = writeln!(
                md,
                "| best fixed: variance with the truth held / across seeds | {:.2e} / {:.2e} ({:.0} % not explained by the truth) |",
                within,
                total,
                100.0 * within / total
            );
        }
    }
    let _ = writeln!(
        md,
        "| per-seed best fixed, in sample (optimistic bound) | {} ({:.1} % below best fixed) |",
        fmt_ci(&in_sample, 5),
        100.0 * (1.0 - mean(&in_sample) / means[best])
    );
    if !planner.is_empty() {
        let _ = writeln!(md, "| planner mission-mean error | {} |", fmt_ci(&planner, 6));
        let d: Vec<f64> = planner.iter().zip(&fixed[best]).map(|(a, b)| a - b).collect();
        let _ = writeln!(md, "| planner − best fixed, paired | {} |", fmt_ci(&d, 7));
        if !oracle.is_empty() {
            let d: Vec<f64> = planner.iter().zip(&oracle).map(|(a, b)| a - b).collect();
            let _ = writeln!(md, "| planner − oracle, paired | {} |", fmt_ci(&d, 8));
        }
        let _ = writeln!(md, "| planner final error | {} |", fmt_ci(&planner_final, 9));
    }
    let _ = writeln!(md, "| best fixed final error | {} |", fmt_ci(&fixed_final[best], 10));

    let _ = writeln!(md, "\nFixed formations, best five and worst three (mean mission-mean error):\n");
    let _ = writeln!(md, "| rank | ρ | R | mean | final error mean |");
    let _ = writeln!(md, "|---|---|---|---|---|");
    for (rank, &f) in order.iter().enumerate() {
        if rank < 5 || rank + 3 >= nf {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.4} | {:.4} |",
                rank + 1,
                formations[f].0,
                formations[f].1,
                means[f],
                mean(&fixed_final[f])
            );
        }
    }

    // By r_max: the best fixed formation within each third of the seeds sorted by r_max.
    let mut by_r: Vec<usize> = (0..n).collect();
    by_r.sort_by(|&a, &b| truths[a][0].total_cmp(&truths[b][0]));
    let spread = truths.iter().map(|t| t[0]).fold(f64::NEG_INFINITY, f64::max)
        - truths.iter().map(|t| t[0]).fold(f64::INFINITY, f64::min);
    if spread > 0.0 {
        let _ = writeln!(
            md,
            "\nBy r_max (seeds in thirds by the truth's r_max): best fixed formation within each group\n"
        );
        let _ = writeln!(
            md,
            "| r_max range | seeds | best fixed (ρ, R) | its mean | overall best's mean | oracle mean |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|");
        for g in 0..3 {
            let idx = &by_r[g * n / 3..(g + 1) * n / 3];
            if idx.is_empty() {
                continue;
            }
            let gm = |f: usize| idx.iter().map(|&i| fixed[f][i]).sum::<f64>() / idx.len() as f64;
            let gb = (0..nf).min_by(|&a, &b| gm(a).total_cmp(&gm(b))).expect("a formation");
            let om = if oracle.is_empty() {
                f64::NAN
            } else {
                idx.iter().map(|&i| oracle[i]).sum::<f64>() / idx.len() as f64
            };
            let _ = writeln!(
                md,
                "| {:.1}–{:.1} | {} | ({}, {}) | {:.4} | {:.4} | {:.4} |",
                truths[idx[0]][0],
                truths[idx[idx.len() - 1]][0],
                idx.len(),
                formations[gb].0,
                formations[gb].1,
                gm(gb),
                gm(best),
                om
            );
        }
    }
    let _ = writeln!(
        md,
        "\n{} fixed + {} planner + {} selection episodes in {elapsed:.0} s (stage 1 {t_stage1:.0} s) on {} threads.",
        nf * n,
        planner.len(),
        nf as u64 * n as u64 * k_total,
        rayon::current_num_threads()
    );
    print!("{md}");

    let out = json!({
        "scenario": args.scenario,
        "overrides": args.overrides,
        "config": config,
        "seeds": seeds,
        "truths": truths,
        "formations": formations,
        "fixed_mission_mean": fixed,
        "fixed_final": fixed_final,
        "fixed_errors": fixed_errors,
        "best_fixed": formations[best],
        "worst_fixed": formations[worst],
        "ratio_worst_best": means[worst] / means[best],
        "oracle_seeds": k_total,
        "oracle_choice": choice.iter().map(|&f| formations[f]).collect::<Vec<_>>(),
        "oracle_mission_mean": oracle,
        "oracle_selection_mission_mean": sel,
        "planner_mission_mean": planner,
        "planner_final": planner_final,
        "elapsed_s": elapsed,
    });
    common::write_output(&args.out, &out.to_string())?;
    let md_path = std::path::Path::new(&args.out).with_extension("md");
    common::write_output(&md_path, &md)?;
    println!("wrote {} and {}", args.out, md_path.display());
    Ok(())
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("scenario_study: {msg}");
            ExitCode::from(2)
        }
    }
}
