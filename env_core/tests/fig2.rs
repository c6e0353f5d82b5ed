//! Fig. 2 of the paper: N = 6, Ω = (30, 0.7, 0.6), R = 10, K = 0.1, ρ = 30, random starts
//! in [−50, 50]². Theorem 1 (28) and Theorem 2 (33) converge, and their Lyapunov functions
//! (29) / (32) never increase except on steps that cross r_max (where the flow's Jacobian
//! jumps and RK4 loses its order).

use env_core::Rng;
use env_core::closed_loop::ClosedLoop;
use env_core::config::{ClosedLoopConfig, StartConfig};
use env_core::flow::{AnyFlow, FlowConfig};
use env_core::formation::{ControlConfig, Controller, FormationConfig};
use rand::SeedableRng;

const SEEDS: [u64; 6] = [1, 2, 3, 4, 5, 6];
const R_MAX: f64 = 30.0;

fn fig2(controller: Controller, seed: u64) -> ClosedLoop<AnyFlow> {
    let informed = match controller {
        Controller::Theorem1 => None,
        Controller::Theorem2 => Some(vec![true, true, true, false, false, false]),
    };
    let cfg = ClosedLoopConfig {
        n_vehicles: 6,
        flow: FlowConfig::rankine(R_MAX, 0.7, 0.6),
        estimate: None,
        formation: FormationConfig {
            rho: 30.0,
            radius: 10.0,
            control: ControlConfig { gain: 0.1, controller, informed, ..Default::default() },
        },
        start: StartConfig::Uniform { x: [-50.0, 50.0], y: [-50.0, 50.0] },
        ..Default::default()
    };
    cfg.build(&mut Rng::seed_from_u64(seed)).unwrap()
}

/// Whether any vehicle's path over the last step (RK4 probes reach up to h·|ṙ| ≤ 0.2 from
/// the start) may have crossed r_max.
fn crossed_r_max(
    before: &[env_core::vehicle::VehicleState],
    after: &[env_core::vehicle::VehicleState],
) -> bool {
    const REACH: f64 = 0.2;
    before.iter().zip(after).any(|(a, b)| {
        let (ra, rb) = (a.position().norm(), b.position().norm());
        ra.min(rb) - REACH <= R_MAX && ra.max(rb) + REACH >= R_MAX
    })
}

/// Steps the loop for `seconds`, checking V is non-increasing on every step that does not
/// cross r_max; returns the number of crossing steps skipped.
fn run_checking_lyapunov(sim: &mut ClosedLoop<AnyFlow>, seconds: f64) -> usize {
    let steps = (seconds / sim.dynamics().dt).round() as usize;
    let mut skipped = 0;
    let mut v = sim.lyapunov();
    for i in 0..steps {
        let before = sim.states().to_vec();
        sim.step();
        let v_new = sim.lyapunov();
        if crossed_r_max(&before, sim.states()) {
            skipped += 1;
        } else {
            // Round-off / O(dt⁵) slack only.
            assert!(v_new <= v + 1e-9 * v.max(1.0), "step {i}: V rose from {v} to {v_new} away from r_max");
        }
        v = v_new;
    }
    assert_eq!(sim.counters().saturated, 0, "the default turn-rate limit must not bind in Fig. 2");
    skipped
}

#[test]
fn theorem1_every_centre_reaches_rho_within_300s() {
    for seed in SEEDS {
        let mut sim = fig2(Controller::Theorem1, seed);
        let v0 = sim.lyapunov();
        run_checking_lyapunov(&mut sim, 300.0);
        for (k, c) in sim.centres().iter().enumerate() {
            assert!((c.norm() - 30.0).abs() < 0.1, "seed {seed}, vehicle {k}: |c| = {} at 300 s", c.norm());
        }
        assert!(sim.lyapunov() < 1e-3 * v0);
        // And they stay there.
        for _ in 0..1000 {
            sim.step();
            assert!(sim.centres().iter().all(|c| (c.norm() - 30.0).abs() < 0.1), "seed {seed} left the set");
        }
    }
}

#[test]
fn theorem2_gathers_centres_on_one_circle_within_700s() {
    for seed in SEEDS {
        let mut sim = fig2(Controller::Theorem2, seed);
        run_checking_lyapunov(&mut sim, 700.0);
        let c = sim.centres();
        for (k, ck) in c.iter().enumerate() {
            assert!((ck.norm() - 30.0).abs() < 0.1, "seed {seed}, vehicle {k}: |c| = {} at 700 s", ck.norm());
            for (j, cj) in c.iter().enumerate() {
                assert!(
                    (ck - cj).norm() < 0.1,
                    "seed {seed}: centres {k} and {j} are {} apart",
                    (ck - cj).norm()
                );
            }
        }
    }
}

#[test]
fn theorem1_alone_does_not_gather_the_centres() {
    // Theorem 1 leaves each vehicle on its own circle (different azimuths): the test above
    // for Theorem 2 is not passed trivially by any controller.
    let mut sim = fig2(Controller::Theorem1, 1);
    for _ in 0..7000 {
        sim.step();
    }
    let c = sim.centres();
    let spread = c.iter().flat_map(|a| c.iter().map(move |b| (a - b).norm())).fold(0.0, f64::max);
    assert!(spread > 1.0, "spread {spread}");
}
