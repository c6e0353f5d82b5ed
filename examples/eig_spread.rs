//! How many posterior draws the information-gain policy needs: at decision points of seeded
//! episodes of a scenario (the fixed formation (40, 10) flown up to each), the expected
//! gains of every candidate are estimated from `M` independent streams for each `K` of
//! `--draws`, and the table reports per `K`:
//!
//! * the wall time of one estimate (all candidates, rayon's pool);
//! * the standard deviation of one candidate's estimate over the streams (median over the
//!   candidates and decision points), and of the difference between two candidates (common
//!   random numbers make it smaller);
//! * how often an estimate picks the candidate the reference (the mean over the `M` streams
//!   at the largest `K`, so `M ×` that `K` draws) picks, and the reference gain lost when it
//!   does not.
//!
//! ```text
//! cargo run --release --locked -p baselines --example eig_spread -- --scenario adaptive
//! ```

use baselines::{InfoGainConfig, InformationGainPolicy, Policy, parse_policy};
use clap::Parser;
use env_core::env::{Env, EnvConfig};
use rand::SeedableRng;
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(about = "Spread of the expected-information-gain estimate against the number of draws")]
struct Args {
    /// Scenario (`EnvConfig::named`).
    #[arg(long, default_value = "adaptive")]
    scenario: String,
    /// Episode seeds (one decision point per seed and decision of `--decisions`).
    #[arg(long, default_value_t = 3)]
    episodes: u64,
    /// Decisions at which the gains are estimated (0 = the first).
    #[arg(long, value_delimiter = ',', default_value = "0,2,5")]
    decisions: Vec<usize>,
    /// Draws K to compare.
    #[arg(long, value_delimiter = ',', default_value = "8,24,48")]
    draws: Vec<usize>,
    /// Independent streams per K.
    #[arg(long, default_value_t = 6)]
    streams: u64,
}

fn sd(x: &[f64]) -> f64 {
    let m = x.iter().sum::<f64>() / x.len() as f64;
    (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() as f64 - 1.0)).sqrt()
}

fn median(mut x: Vec<f64>) -> f64 {
    x.sort_by(f64::total_cmp);
    x[x.len() / 2]
}

fn argmax(x: &[f64]) -> usize {
    (0..x.len()).fold(0, |b, j| if x[j] > x[b] { j } else { b })
}

fn main() {
    let args = Args::parse();
    if args.streams < 2 || args.draws.is_empty() || args.decisions.is_empty() {
        eprintln!("error: at least two --streams, one --draws and one --decisions value");
        std::process::exit(2);
    }
    let config = EnvConfig::named(&args.scenario).expect("a scenario");
    let policy = InformationGainPolicy::new(InfoGainConfig::default()).expect("default settings");
    let kmax = *args.draws.iter().max().expect("draws");
    // [K] → per point: estimates [stream][candidate], and the seconds per estimate.
    let mut est: Vec<Vec<Vec<Vec<f64>>>> = vec![Vec::new(); args.draws.len()];
    let mut secs = vec![Vec::new(); args.draws.len()];
    for seed in 0..args.episodes {
        let mut env = Env::new(config.clone()).expect("valid");
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(Some(900 + seed), &mut obs).expect("reset");
        let mut fixed = parse_policy("fixed:40,10").expect("spec");
        for d in 0..=*args.decisions.iter().max().expect("decisions") {
            if args.decisions.contains(&d) {
                let view = env.agent_view();
                for (i, &k) in args.draws.iter().enumerate() {
                    let mut point = Vec::new();
                    for m in 0..args.streams {
                        let mut rng = env_core::Rng::seed_from_u64(7_000 + 131 * m + k as u64);
                        let t0 = Instant::now();
                        point.push(policy.expected_gains(&view, k, &mut rng).expect("gains"));
                        secs[i].push(t0.elapsed().as_secs_f64());
                    }
                    est[i].push(point);
                }
            }
            let a = fixed.act(&obs, &env.agent_view()).expect("act");
            env.step(&a, &mut obs).expect("step");
        }
    }
    let imax = args.draws.iter().position(|&k| k == kmax).expect("kmax");
    println!(
        "| K | s / estimate (median) | sd of a candidate's gain (nats, median) | sd of a difference of two | picks the reference's choice | reference gain lost when not (nats, mean) |"
    );
    println!("|---|---|---|---|---|---|");
    for (i, &k) in args.draws.iter().enumerate() {
        let (mut sds, mut dsds, mut agree, mut lost, mut total) = (Vec::new(), Vec::new(), 0, 0.0, 0);
        for (p, point) in est[i].iter().enumerate() {
            let c = point[0].len();
            let reference: Vec<f64> = (0..c)
                .map(|j| est[imax][p].iter().map(|s| s[j]).sum::<f64>() / est[imax][p].len() as f64)
                .collect();
            let best = argmax(&reference);
            for j in 0..c {
                sds.push(sd(&point.iter().map(|s| s[j]).collect::<Vec<_>>()));
                let other = (j + 1) % c;
                dsds.push(sd(&point.iter().map(|s| s[j] - s[other]).collect::<Vec<_>>()));
            }
            for s in point {
                let pick = argmax(s);
                total += 1;
                if pick == best {
                    agree += 1;
                } else {
                    lost += reference[best] - reference[pick];
                }
            }
        }
        // The largest K is the reference itself (its own streams): no agreement to report.
        let (picks, loss) = if i == imax {
            ("— (the reference)".to_string(), "—".to_string())
        } else {
            (format!("{agree}/{total}"), format!("{:.4}", lost / total as f64))
        };
        println!(
            "| {k} | {:.3} | {:.4} | {:.4} | {picks} | {loss} |",
            median(secs[i].clone()),
            median(sds),
            median(dsds)
        );
    }
}
