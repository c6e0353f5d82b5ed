//! Fig. 5 of the paper through the planner's code path: the unobservability index
//! ξ = 1/σ_min (19) over the formation space χ = (ρ, R) normalised by r_max, with the
//! boundaries of the four pattern subsets of Fig. 4 and the minimum.
//!
//! Setting: as Fig. 3 (`examples/fig3.rs`), the flow known, Ω = (30, 0.7, 0.6) (Section
//! III's flow); [`ObservabilityPlanner`] with [`PlannerStart::OnCircle`] (one vehicle
//! started on each candidate's circle, centre (0, ρ), polar angle −π/2, no transient),
//! horizon one orbit 2πR of each candidate ([`Horizon::Orbits`]), ε = 20 %, Theorem 2 with
//! K = 0.1 counter-clockwise, RK4 with dt = 0.1. Candidates ρ = 0, 1, …, 80 (the action
//! range) and R = 2, 3, …, 60 (ρ/r_max ∈ [0, 2.67], R/r_max ∈ [0.067, 2], wide enough to show
//! all four pattern subsets). The R = 10 row is Fig. 3 exactly.
//!
//! The horizon grows with R (one orbit), so ξ of different rows integrates different times;
//! `log10_xi_per_time` gives `log10(ξ · T)`, the index of the time-averaged gramian `W / T`,
//! which compares rows on an equal footing (each row's minimum is the same in both).
//!
//! Pattern subsets (Fig. 4; distances of the circle's points from the vortex centre span
//! [|ρ − R|, ρ + R]): PS1 inside r_max (ρ + R < r_max), PS2 crossing r_max
//! (|ρ − R| < r_max < ρ + R), PS3 outside with the core outside the circle
//! (ρ − R > r_max), PS4 outside with the core inside the circle (R − ρ > r_max). In the
//! normalised plane the boundaries are the lines ρ/r_max + R/r_max = 1,
//! ρ/r_max − R/r_max = 1 and R/r_max − ρ/r_max = 1.
//!
//! Writes `out/fig5.json` = `{"rho_over_rmax": [...], "r_over_rmax": [...], "log10_xi":
//! [[...]], "settings": {...}, "minimum": {...}, "minimum_per_time": {...},
//! "log10_xi_per_time": [[...]], "rho_star_by_radius": [...]}`; `log10_xi[i][j]`
//! belongs to `r_over_rmax[i]` and `rho_over_rmax[j]` (`null` where the gramian is singular).
//! `examples/plot_fig5.py` draws it.
//!
//! ```text
//! cargo run --release -p baselines --example fig5 -- [--out out/fig5.json]
//! ```

mod common;

use baselines::{Horizon, ObservabilityPlanner, PlannerConfig, PlannerStart};
use clap::Parser;
use env_core::closed_loop::DynamicsConfig;
use env_core::env::{ActionBounds, AgentView, ControlConfig};
use env_core::flow::{AnyFlow, RankineVortex};
use env_core::gramian::GramianConfig;
use serde_json::json;
use std::f64::consts::FRAC_PI_2;
use std::process::ExitCode;

const OMEGA: [f64; 3] = [30.0, 0.7, 0.6];
const ANGLE: f64 = -FRAC_PI_2;
const RHO: [f64; 3] = [0.0, 80.0, 1.0];
const RADIUS: [f64; 3] = [2.0, 60.0, 1.0];

fn run(out: &str) -> Result<(), String> {
    let e = |e: env_core::Error| e.to_string();
    let config = PlannerConfig {
        rho: PlannerConfig::grid(RHO[0], RHO[1], RHO[2]).map_err(e)?,
        radius: PlannerConfig::grid(RADIUS[0], RADIUS[1], RADIUS[2]).map_err(e)?,
        horizon: Horizon::Orbits(1.0),
        start: PlannerStart::OnCircle { angles: vec![ANGLE] },
        ..PlannerConfig::paper()
    };
    let planner = ObservabilityPlanner::new(config.clone()).map_err(e)?;
    let control = ControlConfig::default();
    let gramian = GramianConfig::default();
    let input = AgentView {
        time: 0.0,
        t_opt: 50.0,
        decision: 0,
        episode_key: 0,
        states: &[],
        estimate: &OMEGA,
        filter: None,
        model: AnyFlow::Rankine(RankineVortex),
        dynamics: DynamicsConfig::default(),
        control: &control,
        action: ActionBounds {
            rho: [RHO[0], RHO[1]],
            radius: [RADIUS[0], RADIUS[1]],
            ..ActionBounds::default()
        },
        gramian,
    };
    let started = std::time::Instant::now();
    let plan = planner.plan(&input).map_err(e)?;
    let elapsed = started.elapsed().as_secs_f64();
    let r_max = OMEGA[0];
    let (nr, np) = (config.radius.len(), config.rho.len());
    let log10: Vec<Vec<Option<f64>>> = (0..nr)
        .map(|i| {
            (0..np)
                .map(|j| {
                    let xi = plan.candidates[i * np + j].metrics.xi;
                    xi.is_finite().then(|| xi.log10())
                })
                .collect()
        })
        .collect();
    let per_time: Vec<Vec<Option<f64>>> = (0..nr)
        .map(|i| {
            (0..np)
                .map(|j| {
                    let c = &plan.candidates[i * np + j];
                    c.metrics.xi.is_finite().then(|| (c.metrics.xi * c.horizon).log10())
                })
                .collect()
        })
        .collect();
    let per_time_best = plan
        .candidates
        .iter()
        .filter(|c| c.metrics.xi.is_finite())
        .min_by(|a, b| (a.metrics.xi * a.horizon).total_cmp(&(b.metrics.xi * b.horizon)))
        .ok_or("every gramian singular")?;
    // The best ρ for every radius (the minimum of each row).
    let by_radius: Vec<serde_json::Value> = (0..nr)
        .map(|i| {
            let row = &plan.candidates[i * np..(i + 1) * np];
            let best = baselines::planner::choose(row);
            json!({
                "radius": config.radius[i],
                "r_over_rmax": config.radius[i] / r_max,
                "rho_star": (!best.1).then(|| row[best.0].rho),
                "rho_star_over_rmax": (!best.1).then(|| row[best.0].rho / r_max),
                "log10_xi": (!best.1).then(|| row[best.0].metrics.xi.log10()),
            })
        })
        .collect();
    let best = plan.best();
    println!(
        "fig5: {} candidates in {elapsed:.1} s; minimum xi = {:.4e} at rho = {}, R = {} (rho/r_max = {:.3}, R/r_max = {:.3})",
        plan.candidates.len(),
        best.metrics.xi,
        best.rho,
        best.radius,
        best.rho / r_max,
        best.radius / r_max
    );
    println!(
        "  per unit time (xi * T): minimum at rho = {}, R = {} (rho/r_max = {:.3}, R/r_max = {:.3})",
        per_time_best.rho,
        per_time_best.radius,
        per_time_best.rho / r_max,
        per_time_best.radius / r_max
    );
    for r in [5.0, 10.0, 20.0, 30.0] {
        if let Some(i) = config.radius.iter().position(|&x| x == r) {
            println!(
                "  R = {r:>4} (R/r_max = {:.2}): rho* = {} (rho*/r_max = {})",
                r / r_max,
                by_radius[i]["rho_star"],
                by_radius[i]["rho_star_over_rmax"]
            );
        }
    }
    let singular = plan.candidates.iter().filter(|c| c.metrics.singular).count();
    println!("  singular (xi = inf): {singular} of {}", plan.candidates.len());
    let doc = json!({
        "rho_over_rmax": config.rho.iter().map(|p| p / r_max).collect::<Vec<_>>(),
        "r_over_rmax": config.radius.iter().map(|r| r / r_max).collect::<Vec<_>>(),
        "log10_xi": log10,
        "minimum": {
            "rho": best.rho, "radius": best.radius,
            "rho_over_rmax": best.rho / r_max, "r_over_rmax": best.radius / r_max,
            "xi": best.metrics.xi, "log10_xi": best.metrics.xi.log10(),
        },
        "minimum_per_time": {
            "rho": per_time_best.rho, "radius": per_time_best.radius,
            "rho_over_rmax": per_time_best.rho / r_max, "r_over_rmax": per_time_best.radius / r_max,
            "log10_xi_times_t": (per_time_best.metrics.xi * per_time_best.horizon).log10(),
        },
        "log10_xi_per_time": per_time,
        "rho_star_by_radius": by_radius,
        "settings": {
            "code_path": "baselines::ObservabilityPlanner::plan, start on_circle, horizon 1 orbit",
            "layout": "log10_xi[i][j]: r_over_rmax[i], rho_over_rmax[j]; null where singular",
            "omega": {"r_max": OMEGA[0], "v_max": OMEGA[1], "mu": OMEGA[2]},
            "rho": {"from": RHO[0], "to": RHO[1], "step": RHO[2]},
            "radius": {"from": RADIUS[0], "to": RADIUS[1], "step": RADIUS[2]},
            "n_vehicles": 1,
            "start": "on the circle centred at (0, rho), polar angle -pi/2 about the centre",
            "start_angle": ANGLE,
            "estimate": "equal to the truth",
            "horizon": "one orbit, 2 pi R",
            "control": control,
            "dynamics": input.dynamics,
            "gramian": gramian,
            "metric": "xi",
            "pattern_subsets": {
                "PS1": "rho + R < r_max (inside)",
                "PS2": "|rho - R| < r_max < rho + R (crossing)",
                "PS3": "rho - R > r_max (outside, core outside the circle)",
                "PS4": "R - rho > r_max (outside, core inside the circle)",
            },
        },
    });
    common::write_output(out, &doc.to_string())?;
    println!("wrote {out}");
    Ok(())
}

/// Fig. 5: ξ over the normalised formation space through the planner.
#[derive(Parser, Debug)]
#[command(about = "Fig. 5: unobservability index over the formation space (rho, R) / r_max")]
struct Args {
    /// Output JSON file (parent directories are created).
    #[arg(long, default_value = "out/fig5.json")]
    out: String,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args.out) {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("fig5: {msg}");
            ExitCode::FAILURE
        }
    }
}
