//! Builds the [`baselines::FormationTable`] of a scenario: the scenario's truth box cut into
//! cells, and in every cell each candidate fixed formation flown for a whole mission on the
//! same truths and seeds (paired), its mission-mean error averaged per cell.
//!
//! * **Cells:** `--r-bins × --v-bins × --mu-bins` equal bins of the scenario's truth box
//!   (`TruthConfig::RandomRankine`). The best formation follows `r_max` most (the scenario
//!   study: small ρ for small vortices, ρ ≈ 60–80 for large ones in `adaptive`), so `r_max`
//!   gets the finest bins.
//! * **Truths:** `--truths-per-cell` per cell. Truth `t` of cell `c` is flown on episode seed
//!   `s = seed_base + c · T + t` (the start, the initial estimate and the noise are that
//!   seed's), with `Ω` drawn uniformly inside the cell from stream 7 of the seed
//!   (`ResetOptions.truth`), so the draws do not depend on the env's. The default seeds
//!   `0..cells·T` are disjoint from the benchmark's (2 000 000 + k) and from the training-time
//!   evaluation (1 000 000 + k).
//! * **Candidates:** `--rho-grid × --radius-grid`, every one inside the action bounds.
//! * **Errors:** `mean_error[c][j]`, the mean over the cell's truths of the mission-mean error
//!   (the mean of `info.estimate_error` after each decision), and its standard error.
//!
//! ```text
//! cargo run --release --locked -p baselines --example formation_table -- --scenario adaptive
//! ```
//! writes `baselines/tables/adaptive.json` (the file compiled into the crate) and prints
//! the best formation per cell.

mod common;
use common::{Grid, mean, parse_grid};
mod progress;

use baselines::table::{TABLE_VERSION, TableAxis};
use baselines::{FormationTable, parse_policy};
use clap::Parser;
use env_core::env::{Env, EnvConfig, ResetOptions, TruthConfig};
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use std::process::ExitCode;

/// Builds a formation table (module docs).
#[derive(Parser, Debug)]
#[command(about = "Formation table: the best fixed formation per cell of a scenario's truth box")]
struct Args {
    /// Scenario with a drawn truth: `random`, `hard` or `adaptive`.
    #[arg(long, default_value = "adaptive")]
    scenario: String,
    /// Bins of r_max.
    #[arg(long, default_value_t = 14)]
    r_bins: usize,
    /// Bins of v_max.
    #[arg(long, default_value_t = 2)]
    v_bins: usize,
    /// Bins of mu.
    #[arg(long, default_value_t = 2)]
    mu_bins: usize,
    /// Truths drawn per cell.
    #[arg(long, default_value_t = 8)]
    truths_per_cell: usize,
    /// First episode seed.
    #[arg(long, default_value_t = 0)]
    seed_base: u64,
    /// Candidate centre distances ρ: `a,b,c` or `lo:hi:step`.
    #[arg(long, default_value = "0:80:10", value_parser = parse_grid)]
    rho_grid: Grid,
    /// Candidate radii R: `a,b,c` or `lo:hi:step`.
    #[arg(long, default_value = "5,10", value_parser = parse_grid)]
    radius_grid: Grid,
    /// Output file (default `baselines/tables/<scenario>.json`).
    #[arg(long)]
    out: Option<String>,
}

/// `n + 1` equal-width edges from `lo` to `hi`, each `(lo (n − k) + hi k) / n` (exact at both
/// ends, and 0.6 rather than 0.6000000000000001 for the middle of [0.2, 1]).
fn edges(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..=n).map(|k| (lo * (n - k) as f64 + hi * k as f64) / n as f64).collect()
}

fn run(args: Args) -> Result<(), String> {
    let config = EnvConfig::named(&args.scenario).map_err(|e| e.to_string())?;
    let TruthConfig::RandomRankine { r_max, v_max, mu } = config.truth.clone() else {
        return Err(format!(
            "scenario {:?} has a fixed truth: its table would be one cell, the best fixed formation",
            args.scenario
        ));
    };
    let bins = [args.r_bins, args.v_bins, args.mu_bins];
    if bins.contains(&0) || args.truths_per_cell < 2 {
        return Err("at least one bin per axis and two truths per cell".into());
    }
    if args.rho_grid.0.len() * args.radius_grid.0.len() < 2 {
        return Err("at least two candidate formations (--rho-grid × --radius-grid)".into());
    }
    let axes: Vec<TableAxis> = [("r_max", r_max), ("v_max", v_max), ("mu", mu)]
        .iter()
        .zip(bins)
        .map(|(&(name, [lo, hi]), n)| TableAxis { name: name.into(), edges: edges(lo, hi, n) })
        .collect();
    let candidates: Vec<(f64, f64)> =
        args.radius_grid.0.iter().flat_map(|&r| args.rho_grid.0.iter().map(move |&p| (p, r))).collect();
    let (b, rb) = (config.action.rho, config.action.radius);
    for &(rho, r) in &candidates {
        if !(b[0] <= rho && rho <= b[1] && rb[0] <= r && r <= rb[1]) {
            return Err(format!("formation ({rho}, {r}) outside the action bounds ρ ∈ {b:?}, R ∈ {rb:?}"));
        }
    }
    let cells: usize = bins.iter().product();
    let t = args.truths_per_cell;
    let nc = candidates.len();
    // Truth of (cell, k): uniform in the cell, from stream 7 of its episode seed.
    let seed_of = |c: usize, k: usize| args.seed_base + (c * t + k) as u64;
    let truth_of = |c: usize, k: usize| -> Vec<f64> {
        let mut rng = env_core::Rng::seed_from_u64(seed_of(c, k));
        rng.set_stream(7);
        let index = [c / (bins[1] * bins[2]), (c / bins[2]) % bins[1], c % bins[2]];
        index
            .iter()
            .zip(&axes)
            .map(|(&i, a)| a.edges[i] + (a.edges[i + 1] - a.edges[i]) * rng.random::<f64>())
            .collect()
    };
    let jobs: Vec<(usize, usize, usize)> =
        (0..cells).flat_map(|c| (0..t).flat_map(move |k| (0..nc).map(move |j| (c, k, j)))).collect();
    eprintln!(
        "formation table of {}: {cells} cells × {t} truths × {nc} candidates = {} missions",
        args.scenario,
        jobs.len()
    );
    let started = std::time::Instant::now();
    let bar = progress::bar(jobs.len() as u64, "missions");
    let results: Vec<Result<f64, String>> = jobs
        .par_iter()
        .map_init(
            || Env::new(config.clone()).expect("a named scenario is valid"),
            |env, &(c, k, j)| {
                let (rho, r) = candidates[j];
                let mut policy = parse_policy(&format!("fixed:{rho},{r}")).map_err(|e| e.to_string())?;
                let opts = ResetOptions { truth: Some(truth_of(c, k)), start: None };
                let mut obs = vec![0.0; env.obs_dim()];
                env.reset_with(Some(seed_of(c, k)), &opts, &mut obs).map_err(|e| e.to_string())?;
                let mut errors = Vec::new();
                loop {
                    let a = policy.act(&obs, &env.agent_view()).map_err(|e| e.to_string())?;
                    let (_, done, _) = env.step(&a, &mut obs).map_err(|e| e.to_string())?;
                    errors.push(env.info().estimate_error);
                    if done {
                        break;
                    }
                }
                bar.inc(1);
                Ok(mean(&errors))
            },
        )
        .collect();
    bar.finish_and_clear();
    let mut per = vec![vec![Vec::with_capacity(t); nc]; cells];
    for (&(c, _, j), r) in jobs.iter().zip(results) {
        per[c][j].push(r?);
    }
    let mean_error: Vec<Vec<f64>> = per.iter().map(|row| row.iter().map(|x| mean(x)).collect()).collect();
    let sem: Vec<Vec<f64>> = per
        .iter()
        .map(|row| {
            row.iter()
                .map(|x| {
                    let m = mean(x);
                    let var = x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() as f64 - 1.0);
                    (var / x.len() as f64).sqrt()
                })
                .collect()
        })
        .collect();
    let mut argv: Vec<String> = std::env::args().skip(1).collect();
    if argv.is_empty() {
        argv.push(format!("--scenario {}", args.scenario));
    }
    let table = FormationTable {
        version: TABLE_VERSION,
        scenario: args.scenario.clone(),
        command: format!(
            "cargo run --release --locked -p baselines --example formation_table -- {}",
            argv.join(" ")
        ),
        axes,
        candidates,
        truths_per_cell: t,
        seeds: format!("{}..{}", seed_of(0, 0), seed_of(cells - 1, t - 1) + 1),
        mean_error,
        sem,
    };
    table.validate().map_err(|e| e.to_string())?;
    let out = args.out.clone().unwrap_or_else(|| format!("baselines/tables/{}.json", args.scenario));
    common::write_output(&out, &(table.to_json() + "\n"))?;
    println!("| cell (r_max, v_max, mu) | best (ρ, R) | its error ± sem | runner-up | its error |");
    println!("|---|---|---|---|---|");
    for c in 0..cells {
        let row = &table.mean_error[c];
        let mut order: Vec<usize> = (0..nc).collect();
        order.sort_by(|&a, &b| row[a].total_cmp(&row[b]));
        let lo = |d: usize, i: usize| table.axes[d].edges[i];
        let idx = [c / (bins[1] * bins[2]), (c / bins[2]) % bins[1], c % bins[2]];
        println!(
            "| [{}, {}) × [{}, {}) × [{}, {}) | {:?} | {:.4} ± {:.4} | {:?} | {:.4} |",
            lo(0, idx[0]),
            lo(0, idx[0] + 1),
            lo(1, idx[1]),
            lo(1, idx[1] + 1),
            lo(2, idx[2]),
            lo(2, idx[2] + 1),
            table.candidates[order[0]],
            row[order[0]],
            table.sem[c][order[0]],
            table.candidates[order[1]],
            row[order[1]]
        );
    }
    eprintln!("wrote {out} in {:.0} s", started.elapsed().as_secs_f64());
    Ok(())
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
