//! Figs. 7 and 8 of the paper: the Section IV mission flown by the observability planner
//! (Table 1), snapshots at t = 20 s and t = 400 s.
//!
//! Mission: the `paper` scenario (Ω = (30, 0.5, 0.8), N = 5 starting clustered about
//! (0, 70) outside r_max, uniform prior on the 50³ grid, random initial estimate, noise
//! σ = 0.1), the planner re-planning every T_opt = 50 s over ρ = 0, 2, …, 80 with R = 10 and a
//! 50 s horizon from the current states and the current MAP. The environment is stepped in
//! 1 s segments (the action held between decisions) so the trajectories and the snapshot
//! at 20 s can be recorded; that flies bit for bit the mission of 50 s steps.
//!
//! Each snapshot (`out/fig7.json` at t = 20 s, `out/fig8.json` at t = 400 s):
//! `{"t", "seed", "truth", "map", "axes": {"r_max", "v_max", "mu"}, "log10_marginal_r_v":
//! [[...]] (index [r_max][v_max], summed over μ), "log10_marginal_r_mu": [[...]] (index
//! [r_max][μ], summed over v_max), "plan": {t, rho, radius, xi (null where infinite), chosen,
//! fallback, rho_star, estimate}, "trajectories": [[[x, y], ...] per vehicle, every 1 s],
//! "states": [{x, y, course}], "formation": {rho, radius, centres}, "flow": {x, y, truth,
//! estimate}, "converged_from"}`. Log marginals are log10 of the grid mass, by log-sum-exp
//! of the normalised log posterior (so tiny masses keep their logarithm). The plan of Fig. 7(c) is the initial analysis (t = 0); that of Fig. 8(c) the
//! analysis the planner makes at t = 400 s with the final estimate. `examples/plot_fig78.py`
//! draws both.
//!
//! ```text
//! cargo run --release -p baselines --example fig78 -- [--seed S] [--out-dir out]
//! ```

mod common;

use baselines::{Horizon, ObservabilityPlanner, Plan, PlannerConfig, Policy};
use clap::Parser;
use env_core::env::{Env, EnvConfig};
use env_core::flow::{FlowModel, Vec2};
use env_core::vehicle::inertial_velocity;
use serde_json::{Value, json};
use std::process::ExitCode;

const SNAPSHOT_EARLY: f64 = 20.0;
const RESOLUTION: f64 = 1.0;

/// log10 of the 2-D marginal posteriors p(r_max, v_max) (summed over μ) and p(r_max, μ)
/// (summed over v_max), by log-sum-exp over the normalised log posterior (row-major over
/// (r_max, v_max, μ)), so masses far below the `f64` range keep their logarithm.
fn log10_marginals(env: &Env) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let filter = env.filter();
    let shape = filter.shape().to_vec();
    let (nr, nv, nm) = (shape[0], shape[1], shape[2]);
    let mut l = vec![0.0; filter.len()];
    filter.log_posterior_into(&mut l);
    let at = |i: usize, j: usize, k: usize| l[(i * nv + j) * nm + k];
    let lse = |it: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = it.collect();
        let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln()) / std::f64::consts::LN_10
    };
    let rv = (0..nr).map(|i| (0..nv).map(|j| lse(&mut (0..nm).map(|k| at(i, j, k)))).collect()).collect();
    let rm = (0..nr).map(|i| (0..nm).map(|k| lse(&mut (0..nv).map(|j| at(i, j, k)))).collect()).collect();
    (rv, rm)
}

fn plan_json(plan: &Plan) -> Value {
    let mut v = serde_json::to_value(plan.curve()).expect("serialisable");
    v["rho_star"] = json!(plan.rho());
    v["estimate"] = json!(plan.estimate);
    v["radius_star"] = json!(plan.radius());
    v
}

fn snapshot(env: &Env, seed: u64, plan: &Plan, traj: &[Vec<[f64; 2]>], converged_from: f64) -> Value {
    let info = env.info();
    let sim = env.closed_loop();
    let model = *sim.model();
    let (rv, rm) = log10_marginals(env);
    let filter = env.filter();
    let states: Vec<Value> = sim
        .states()
        .iter()
        .map(|s| {
            let v = inertial_velocity(s.theta, model.velocity(&info.truth, s.position()));
            json!({"x": s.x, "y": s.y, "course": v.y.atan2(v.x)})
        })
        .collect();
    let centres: Vec<[f64; 2]> = sim.centres().iter().map(|c| [c.x, c.y]).collect();
    let grid: Vec<f64> = (0..=16).map(|k| -80.0 + 10.0 * f64::from(k)).collect();
    let field = |omega: &[f64]| {
        let mut out = Vec::new();
        for &y in &grid {
            for &x in &grid {
                let f = model.velocity(omega, Vec2::new(x, y));
                out.push([f.x, f.y]);
            }
        }
        out
    };
    json!({
        "t": info.time,
        "seed": seed,
        "truth": info.truth,
        "map": info.map,
        "axes": {"r_max": filter.axis_nodes(0), "v_max": filter.axis_nodes(1), "mu": filter.axis_nodes(2)},
        "log10_marginal_r_v": rv,
        "log10_marginal_r_mu": rm,
        "plan": plan_json(plan),
        "trajectories": traj,
        "states": states,
        "formation": {"rho": sim.control().rho, "radius": sim.control().radius(), "centres": centres},
        "flow": {"x": grid, "y": grid, "truth": field(&info.truth), "estimate": field(&info.map),
                 "layout": "row-major over y then x"},
        "converged_from": converged_from,
    })
}

fn run(seed: u64, out_dir: &str) -> Result<(), String> {
    let e = |e: env_core::Error| e.to_string();
    let paper = EnvConfig::paper();
    let (t_opt, t_final) = (paper.t_opt, paper.t_final);
    let every = (t_opt / RESOLUTION).round() as usize;
    let mut env = Env::new(EnvConfig { t_opt: RESOLUTION, ..paper }).map_err(e)?;
    let mut planner = ObservabilityPlanner::new(PlannerConfig {
        horizon: Horizon::Seconds(t_opt),
        ..PlannerConfig::paper()
    })
    .map_err(e)?;
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(seed), &mut obs).map_err(e)?;
    planner.reset(Some(seed));
    let n = env.config().n_vehicles;
    let mut traj: Vec<Vec<[f64; 2]>> = env.closed_loop().states().iter().map(|s| vec![[s.x, s.y]]).collect();
    let mut plans: Vec<Plan> = Vec::new();
    let mut action = baselines::Action::from([0.0; 2]);
    let mut early: Option<Value> = None;
    println!("seed {seed}: truth {:?}, initial estimate {:?}", env.info().truth, env.info().map);
    for step in 0.. {
        if step % every == 0 {
            action = planner.act(&obs, &env.agent_view()).map_err(e)?;
            let plan = planner.last_plan().expect("the planner keeps its plan").clone();
            println!(
                "  t = {:>5.1}: estimate ({:.1}, {:.2}, {:.2}) -> rho* = {} (xi = {:.3e}{})",
                plan.time,
                plan.estimate[0],
                plan.estimate[1],
                plan.estimate[2],
                plan.rho(),
                plan.best().metrics.xi,
                if plan.fallback { ", fallback" } else { "" }
            );
            plans.push(plan);
        }
        let (_, terminated, _) = env.step(&action, &mut obs).map_err(e)?;
        for (k, s) in env.closed_loop().states().iter().enumerate().take(n) {
            traj[k].push([s.x, s.y]);
        }
        let t = env.info().time;
        if early.is_none() && (t - SNAPSHOT_EARLY).abs() < 1e-9 {
            early = Some(snapshot(&env, seed, &plans[0], &traj, 0.0));
        }
        if terminated {
            break;
        }
    }
    // Fig. 8(c): the analysis the planner makes at t = 400 s on the final estimate.
    let last = planner.plan(&env.agent_view()).map_err(e)?;
    let r_max = env.info().truth[0];
    println!(
        "  t = {t_final}: estimate {:?}, error {:.4}; analysis rho* = {} (rho*/r_max = {:.3}, R/r_max = {:.3})",
        env.info().map,
        env.info().estimate_error,
        last.rho(),
        last.rho() / r_max,
        last.radius() / r_max
    );
    let converged_from = t_final - 2.0 * std::f64::consts::PI * last.radius();
    let late = snapshot(&env, seed, &last, &traj, converged_from);
    for (name, doc) in [("fig7", early.ok_or("no snapshot at 20 s")?), ("fig8", late)] {
        let path = format!("{out_dir}/{name}.json");
        common::write_output(&path, &doc.to_string())?;
        println!("wrote {path}");
    }
    Ok(())
}

/// Figs. 7 and 8: the Section IV mission flown by the planner.
#[derive(Parser, Debug)]
#[command(
    about = "Figs. 7 and 8: the paper mission flown by the observability planner, snapshots at 20 s and 400 s"
)]
struct Args {
    /// Episode seed (truth draws, start, initial estimate, noise).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Directory of fig7.json and fig8.json (created).
    #[arg(long, default_value = "out")]
    out_dir: String,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(args.seed, &args.out_dir) {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("fig78: {msg}");
            ExitCode::FAILURE
        }
    }
}
