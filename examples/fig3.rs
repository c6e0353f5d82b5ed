//! Fig. 3(a) of the paper through the planner's code path: the unobservability index
//! ξ = 1/σ_min (19) of the empirical gramian (21) versus the distance ρ of a circular
//! sampling formation from the vortex centre, in the Rankine vortex Ω = (30, 0.7, 0.6),
//! circles of radius R = 10, and the planner's choice ρ* (eq. 37).
//!
//! Setting (Section III-B, "the initial position of the vehicle is located on the desired
//! circle"; the flow is known): [`ObservabilityPlanner`] with
//! [`PlannerStart::OnCircle`] (ONE vehicle started on each candidate's circle, centre
//! (0, ρ), polar angle −π/2 about it: the point nearest the vortex centre, so there is no
//! transient) and the estimate equal to the truth; control Theorem 2 (for one vehicle the
//! same as Theorem 1) with K = 0.1, counter-clockwise; RK4 with dt = 0.1; horizon one orbit,
//! T = 2πR (integrated over round(T / dt) = 628 steps, i.e. 62.8); ε = 20 % (the paper's)
//! and 1 % of each parameter; candidates ρ = 0, 1, …, 80.
//!
//! Prints ρ* for both ε and writes `out/fig3.json`:
//! `{"eps_0.2": {"rho": [...], "xi": [... number, or null where ξ = +∞], "rho_star": ...,
//! "sigma_min": [...], "sigma_max": [...], "condition": [...], "fallback": false}, "eps_0.01": {...},
//! "settings": {...}}`. `examples/plot_fig3.py` draws it.
//!
//! ```text
//! cargo run --release -p baselines --example fig3 -- [--centring central|nominal] [--out PATH]
//! ```

mod common;

use baselines::{Horizon, ObservabilityPlanner, PlannerConfig, PlannerStart};
use clap::Parser;
use env_core::closed_loop::DynamicsConfig;
use env_core::env::{ActionBounds, AgentView, ControlConfig};
use env_core::flow::{AnyFlow, RankineVortex};
use env_core::gramian::{Centring, ControlFlow, GramianConfig};
use serde_json::json;
use std::f64::consts::{FRAC_PI_2, PI};
use std::process::ExitCode;

const OMEGA: [f64; 3] = [30.0, 0.7, 0.6];
const RADIUS: f64 = 10.0;
const ANGLE: f64 = -FRAC_PI_2;
const RHO_MAX: f64 = 80.0;

/// Fig. 3(a): ξ versus ρ through the planner, for ε = 20 % and 1 %.
#[derive(Parser, Debug)]
#[command(about = "Fig. 3(a): unobservability index versus formation distance, through the planner")]
struct Args {
    /// Differences of the empirical gramian (21): `central` (±ε_i, default) or `nominal`
    /// (+ε_i against the nominal run).
    #[arg(long, default_value = "central", value_parser = parse_centring)]
    centring: Centring,
    /// Output JSON file (parent directories are created).
    #[arg(long, default_value = "out/fig3.json")]
    out: String,
}

fn parse_centring(text: &str) -> Result<Centring, String> {
    match text {
        "central" => Ok(Centring::Central),
        "nominal" => Ok(Centring::Nominal),
        other => Err(format!("`{other}`, allowed central or nominal")),
    }
}

fn curve(eps: f64, centring: Centring) -> Result<serde_json::Value, String> {
    let config = PlannerConfig {
        rho: PlannerConfig::grid(0.0, RHO_MAX, 1.0).map_err(|e| e.to_string())?,
        radius: vec![RADIUS],
        horizon: Horizon::Orbits(1.0),
        eps_fraction: Some(eps),
        start: PlannerStart::OnCircle { angles: vec![ANGLE] },
        ..PlannerConfig::paper()
    };
    let planner = ObservabilityPlanner::new(config).map_err(|e| e.to_string())?;
    let control = ControlConfig::default();
    let input = AgentView {
        time: 0.0,
        t_opt: 2.0 * PI * RADIUS,
        decision: 0,
        episode_key: 0,
        states: &[],
        estimate: &OMEGA,
        filter: None,
        model: AnyFlow::Rankine(RankineVortex),
        dynamics: DynamicsConfig::default(),
        control: &control,
        action: ActionBounds { rho: [0.0, RHO_MAX], radius: [RADIUS, RADIUS], ..ActionBounds::default() },
        gramian: GramianConfig { centring, control: ControlFlow::Estimate, ..Default::default() },
    };
    let plan = planner.plan(&input).map_err(|e| e.to_string())?;
    let rhos: Vec<f64> = plan.candidates.iter().map(|c| c.rho).collect();
    let xi: Vec<f64> = plan.candidates.iter().map(|c| c.metrics.xi).collect();
    let finite = |v: &[f64]| v.iter().map(|x| x.is_finite().then_some(*x)).collect::<Vec<_>>();
    println!("eps = {eps}: log10 xi by rho (inf = singular gramian)");
    for row in (0..rhos.len()).collect::<Vec<_>>().chunks(10) {
        let cells: String =
            row.iter()
                .map(|&k| {
                    if xi[k].is_finite() {
                        format!("{:>7.2}", xi[k].log10())
                    } else {
                        format!("{:>7}", "inf")
                    }
                })
                .collect();
        println!("  rho {:>2}..{:>2}: {cells}", rhos[row[0]], rhos[row[row.len() - 1]]);
    }
    if plan.fallback {
        println!("  every gramian singular: fallback rho = {}\n", plan.rho());
    } else {
        println!("  planner: rho* = {} (xi = {:.4e})\n", plan.rho(), plan.best().metrics.xi);
    }
    let pick = |f: fn(&env_core::gramian::GramianMetrics) -> f64| {
        plan.candidates.iter().map(|c| f(&c.metrics)).collect::<Vec<f64>>()
    };
    Ok(json!({
        "rho": rhos,
        "xi": finite(&xi),
        "sigma_min": pick(|m| m.sigma_min),
        "sigma_max": pick(|m| m.sigma_max),
        "condition": finite(&pick(|m| m.condition)),
        "rho_star": (!plan.fallback).then(|| plan.rho()),
        "fallback": plan.fallback,
        "horizon_integrated": plan.best().horizon,
    }))
}

fn main() -> ExitCode {
    let args = Args::parse();
    let mut out = serde_json::Map::new();
    for (key, eps) in [("eps_0.2", 0.2), ("eps_0.01", 0.01)] {
        match curve(eps, args.centring) {
            Ok(v) => {
                out.insert(key.into(), v);
            }
            Err(msg) => {
                eprintln!("fig3: {msg}");
                return ExitCode::FAILURE;
            }
        }
    }
    let dynamics = DynamicsConfig::default();
    let horizon = 2.0 * PI * RADIUS;
    let steps = (horizon / dynamics.dt).round();
    out.insert(
        "settings".into(),
        json!({
            "code_path": "baselines::ObservabilityPlanner::plan, start on_circle, horizon 1 orbit",
            "omega": {"r_max": OMEGA[0], "v_max": OMEGA[1], "mu": OMEGA[2]},
            "radius": RADIUS,
            "gain": ControlConfig::default().gain,
            "controller": "theorem2",
            "direction": 1,
            "n_vehicles": 1,
            "start": "on the circle centred at (0, rho), polar angle -pi/2 about the centre",
            "start_angle": ANGLE,
            "estimate": "equal to the truth",
            "control_flow": ControlFlow::Estimate,
            "centring": args.centring,
            "metric": "xi",
            "dynamics": dynamics,
            "horizon": horizon,
            "steps": steps,
            "horizon_integrated": steps * dynamics.dt,
            "eps_floor": GramianConfig::default().eps_floor,
        }),
    );
    match common::write_output(&args.out, &serde_json::Value::Object(out).to_string()) {
        Ok(()) => {
            println!("wrote {}", args.out);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("fig3: cannot write {e}");
            ExitCode::FAILURE
        }
    }
}
