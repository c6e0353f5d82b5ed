//! Fig. 2 of the paper: N = 6 vehicles in the Rankine vortex Ω = (30, 0.7, 0.6), circles of
//! radius R = 10, gain K = 0.1, ρ = 30, from random starts in [−50, 50]²;
//! (a) Theorem 1, eq. (28); (b) Theorem 2, eq. (33) with a = (1, 1, 1, 0, 0, 0).
//!
//! Prints every vehicle's circle-centre distance ‖c_k‖ every 50 s and the first time all of
//! them are (and stay) converged; writes `out/fig2.json` with, for each controller, the time
//! series of every ‖c_k‖, the Lyapunov value and the trajectories.
//!
//! ```text
//! cargo run --release -p env_core --example fig2 -- [--seed S] [--duration T] [--out PATH]
//! ```

mod common;

use clap::Parser;
use env_core::config::{ClosedLoopConfig, StartConfig};
use env_core::flow::FlowConfig;
use env_core::formation::{ControlConfig, Controller, FormationConfig};
use env_core::{Rng, closed_loop::ClosedLoop, flow::AnyFlow};
use rand::SeedableRng;
use serde_json::json;
use std::process::ExitCode;

/// Convergence tolerance on the centres (length), as in the tests.
const TOL: f64 = 0.1;

/// Fig. 2: both controllers from the same random starts.
#[derive(Parser, Debug)]
#[command(
    about = "Fig. 2: formation control (Theorems 1 and 2) in the Rankine vortex",
    allow_negative_numbers = true
)]
struct Args {
    /// Seed of the random starts in [−50, 50]².
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulated time (s, > 0).
    #[arg(long, default_value_t = 800.0, value_parser = positive_seconds)]
    duration: f64,
    /// Output JSON file (parent directories are created).
    #[arg(long, default_value = "out/fig2.json")]
    out: String,
}

fn positive_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(t) if t.is_finite() && t > 0.0 => Ok(t),
        Ok(t) => Err(format!("a positive number of seconds, got {t}")),
        Err(e) => Err(e.to_string()),
    }
}

/// The Fig. 2 configuration for one controller.
pub fn fig2_config(controller: Controller) -> ClosedLoopConfig {
    let informed = match controller {
        Controller::Theorem1 => None,
        Controller::Theorem2 => Some(vec![true, true, true, false, false, false]),
    };
    ClosedLoopConfig {
        n_vehicles: 6,
        flow: FlowConfig::rankine(30.0, 0.7, 0.6),
        estimate: None,
        formation: FormationConfig {
            rho: 30.0,
            radius: 10.0,
            control: ControlConfig { gain: 0.1, controller, informed, ..Default::default() },
        },
        start: StartConfig::Uniform { x: [-50.0, 50.0], y: [-50.0, 50.0] },
        ..Default::default()
    }
}

/// Whether the centres are converged: Theorem 1, every | ‖c_k‖ − ρ | < TOL; Theorem 2,
/// additionally every centre within TOL of every other.
fn converged(sim: &ClosedLoop<AnyFlow>) -> bool {
    let rho = sim.control().rho;
    let c = sim.centres();
    let radial = c.iter().all(|ck| (ck.norm() - rho).abs() < TOL);
    match sim.control().controller {
        Controller::Theorem1 => radial,
        Controller::Theorem2 => radial && c.iter().all(|a| c.iter().all(|b| (a - b).norm() < TOL)),
    }
}

fn run(controller: Controller, args: &Args) -> Result<serde_json::Value, String> {
    let cfg = fig2_config(controller);
    let mut rng = Rng::seed_from_u64(args.seed);
    let mut sim = cfg.build(&mut rng).map_err(|e| e.to_string())?;
    let dt = sim.dynamics().dt;
    let steps = (args.duration / dt).round() as usize;
    let every_50 = (50.0 / dt).round() as usize;
    let record = (1.0 / dt).round() as usize; // one sample per second in the JSON
    let n = sim.n_vehicles();
    let (mut t, mut dist, mut lyap, mut xs, mut ys) =
        (vec![], vec![vec![]; n], vec![], vec![vec![]; n], vec![vec![]; n]);
    let mut converged_since: Option<f64> = None;
    let mut max_turn_rate = 0.0_f64;
    println!("{controller:?}: |c_k| every 50 s (rho = 30)");
    println!("{:>7} {}", "t [s]", (1..=n).map(|k| format!("{:>8}", format!("|c_{k}|"))).collect::<String>());
    for i in 0..=steps {
        if i % record == 0 {
            t.push(sim.time());
            let c = sim.centres();
            for k in 0..n {
                dist[k].push(c[k].norm());
                xs[k].push(sim.states()[k].x);
                ys[k].push(sim.states()[k].y);
            }
            lyap.push(sim.lyapunov());
        }
        if i % every_50 == 0 {
            let c = sim.centres();
            println!(
                "{:>7.0} {}",
                sim.time(),
                c.iter().map(|ck| format!("{:>8.3}", ck.norm())).collect::<String>()
            );
        }
        match (converged(&sim), converged_since) {
            (true, None) => converged_since = Some(sim.time()),
            (false, Some(_)) => converged_since = None,
            _ => {}
        }
        if i < steps {
            let before = sim.states().to_vec();
            sim.step();
            for (a, b) in before.iter().zip(sim.states()) {
                let dtheta = env_core::closed_loop::wrap_angle(b.theta - a.theta);
                max_turn_rate = max_turn_rate.max((dtheta / dt).abs());
            }
        }
    }
    match converged_since {
        Some(tc) => println!("converged (within {TOL}) from t = {tc:.1} s on"),
        None => println!("not converged within {TOL} by t = {:.0} s", sim.time()),
    }
    println!(
        "saturated steps: {}, largest mean |u| over a step: {max_turn_rate:.3} rad/s\n",
        sim.counters().saturated
    );
    Ok(json!({
        "controller": controller,
        "t": t,
        "centre_distance": dist,
        "lyapunov": lyap,
        "x": xs,
        "y": ys,
        "converged_at": converged_since,
        "saturated_steps": sim.counters().saturated,
        "config": cfg,
    }))
}

fn main() -> ExitCode {
    let args = Args::parse();
    let mut out = serde_json::Map::new();
    for (key, controller) in [("theorem1", Controller::Theorem1), ("theorem2", Controller::Theorem2)] {
        match run(controller, &args) {
            Ok(v) => {
                out.insert(key.into(), v);
            }
            Err(msg) => {
                eprintln!("fig2: {msg}");
                return ExitCode::FAILURE;
            }
        }
    }
    out.insert("seed".into(), json!(args.seed));
    out.insert("tolerance".into(), json!(TOL));
    let doc = serde_json::Value::Object(out).to_string();
    match common::write_output(&args.out, &doc) {
        Ok(()) => {
            println!("wrote {}", args.out);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("fig2: cannot write {e}");
            ExitCode::FAILURE
        }
    }
}
