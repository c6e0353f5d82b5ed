//! The `action.turn` option: with `"agent"` a third action component's sign is the sign of
//! `ω₀` (the turning direction); the default `"fixed"` keeps the two-component action.

use env_core::batch::{AutoReset, Batch};
use env_core::config::{Validate, from_json_str, with_overrides};
use env_core::env::{ActionBounds, Env, EnvConfig, TurnChoice, formation_to_action};
use env_core::filter::{GridAxis, GridSpec};
use env_core::formation::TurnDirection;

/// The paper's mission on a coarse grid, 2 decisions of 50 s (fast in debug builds too).
fn cheap(turn: TurnChoice) -> EnvConfig {
    let mut cfg = EnvConfig::paper();
    cfg.filter.grid = GridSpec {
        axes: vec![
            GridAxis { lower: 2.0, upper: 100.0, n: 8 },
            GridAxis { lower: 0.02, upper: 1.0, n: 8 },
            GridAxis { lower: 0.02, upper: 1.0, n: 8 },
        ],
    };
    cfg.t_final = 100.0;
    cfg.action.turn = turn;
    cfg
}

/// Mean angular velocity (rad / time) of the vehicles about the formation centre (the mean
/// of their circle centres (26) at the end) over the last half of the segment just flown,
/// from the recorded positions: `((p − c) × Δp) / (|p − c|² dt)`.
fn angular_velocity(env: &Env) -> f64 {
    let n = env.config().n_vehicles;
    let dt = env.config().dynamics.dt;
    let tr = env.trajectory().expect("recording is on");
    let steps = tr.len() / (2 * n);
    let centres = env.closed_loop().centres();
    let c = centres.iter().fold([0.0, 0.0], |a, c| [a[0] + c.x / n as f64, a[1] + c.y / n as f64]);
    let at = |t: usize, k: usize| [f64::from(tr[2 * (t * n + k)]), f64::from(tr[2 * (t * n + k) + 1])];
    let (mut sum, mut count) = (0.0, 0);
    for t in steps - env.config().steps_per_decision() / 2..steps - 1 {
        for k in 0..n {
            let (p, q) = (at(t, k), at(t + 1, k));
            let r = [p[0] - c[0], p[1] - c[1]];
            let d = [q[0] - p[0], q[1] - p[1]];
            sum += (r[0] * d[1] - r[1] * d[0]) / ((r[0] * r[0] + r[1] * r[1]) * dt);
            count += 1;
        }
    }
    sum / f64::from(count)
}

fn fly(cfg: EnvConfig, action: &[f64]) -> (Env, Vec<f32>) {
    let mut env = Env::new(cfg).unwrap();
    env.set_record_trajectory(true);
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(11), &mut obs).unwrap();
    env.step(action, &mut obs).unwrap();
    (env, obs)
}

#[test]
fn default_is_fixed_with_two_components() {
    let cfg = EnvConfig::paper();
    assert_eq!(cfg.action.turn, TurnChoice::Fixed);
    assert_eq!((cfg.action_dim(), cfg.obs_dim()), (2, 33));
    assert_eq!(EnvConfig::hard().action.turn, TurnChoice::Fixed);
    let agent = cheap(TurnChoice::Agent);
    assert_eq!((agent.action_dim(), agent.obs_dim()), (3, 34));
    // A config without the key is the default; the key round-trips.
    let json = serde_json::to_value(&agent).unwrap();
    assert_eq!(json["action"]["turn"], "agent");
    let b: ActionBounds = serde_json::from_str(r#"{"rho": [0, 80], "radius": [5, 40]}"#).unwrap();
    assert_eq!(b, ActionBounds::default());
}

#[test]
fn bad_turn_and_wrong_action_length_are_named_errors() {
    let e =
        with_overrides(&EnvConfig::paper(), &serde_json::json!({"action": {"turn": "both"}})).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("action.turn") && msg.contains("agent"), "{msg}");
    let e = from_json_str::<EnvConfig>(r#"{"action": {"turn": 1}}"#).unwrap_err().to_string();
    assert!(e.contains("action.turn"), "{e}");

    let mut obs = vec![0.0; 34];
    let mut env = Env::new(cheap(TurnChoice::Agent)).unwrap();
    env.reset(Some(0), &mut obs).unwrap();
    let before = obs.clone();
    let e = env.step(&[0.0, 0.0], &mut obs).unwrap_err().to_string();
    assert!(e.contains("action") && e.contains("exactly 3 values") && e.contains("turn"), "{e}");
    let e = env.step(&[0.0, 0.0, f64::NAN], &mut obs).unwrap_err().to_string();
    assert!(e.contains("component 2") || e.contains("2"), "{e}");
    assert_eq!(obs, before);
    let mut fixed = Env::new(cheap(TurnChoice::Fixed)).unwrap();
    let mut o2 = vec![0.0; 33];
    fixed.reset(Some(0), &mut o2).unwrap();
    let e = fixed.step(&[0.0, 0.0, 1.0], &mut o2).unwrap_err().to_string();
    assert!(e.contains("exactly 2 values"), "{e}");
}

#[test]
fn the_sign_flips_the_turning_direction() {
    // ρ = 40, R = 10: outside the core (r_max = 30), one full segment of 50 s.
    let (p, r) = (0.0, -5.0 / 7.0);
    let (ccw, obs_ccw) = fly(cheap(TurnChoice::Agent), &[p, r, 0.5]);
    let (cw, obs_cw) = fly(cheap(TurnChoice::Agent), &[p, r, -0.5]);
    let (w_ccw, w_cw) = (angular_velocity(&ccw), angular_velocity(&cw));
    // Of the order of 1/R = 0.1 rad/s once on the circle (less against the vortex's flow,
    // 0.03 here); the sign is the turn's.
    assert!(w_ccw > 0.01, "counter-clockwise: {w_ccw}");
    assert!(w_cw < -0.01, "clockwise: {w_cw}");
    assert!(ccw.closed_loop().control().omega0 > 0.0 && cw.closed_loop().control().omega0 < 0.0);
    // The tie 0 is counter-clockwise, as `fixed` flies by default, bit for bit (the
    // observations differ only in the previous action's third entry).
    let (tie, obs_tie) = fly(cheap(TurnChoice::Agent), &[p, r, 0.0]);
    let (fixed, obs_fixed) = fly(cheap(TurnChoice::Fixed), &[p, r]);
    assert_eq!(tie.trajectory(), fixed.trajectory());
    let l = tie.layout();
    assert_eq!(obs_tie[..l.prev_action().start], obs_fixed[..l.prev_action().start]);
    assert_eq!(obs_tie[l.time()], obs_fixed[fixed.layout().time()]);
    assert_eq!(&obs_ccw[l.prev_action()], &[p as f32, r as f32, 0.5]);
    assert_eq!(&obs_cw[l.prev_action()], &[p as f32, r as f32, -0.5]);
    // `turn < 0` flies what `fixed` flies with control.direction = −1.
    let mut minus = cheap(TurnChoice::Fixed);
    minus.control.direction = TurnDirection::Clockwise;
    let (fixed_cw, _) = fly(minus, &[p, r]);
    assert_eq!(cw.trajectory(), fixed_cw.trajectory());
    assert_eq!(cw.info(), fixed_cw.info());
}

#[test]
fn turn_changes_between_decisions_and_replays_bit_for_bit() {
    let mut env = Env::new(cheap(TurnChoice::Agent)).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(5), &mut obs).unwrap();
    env.step(&[0.0, -0.7, -1.0], &mut obs).unwrap();
    assert!(env.closed_loop().control().omega0 < 0.0);
    let snap = env.snapshot();
    let back = Env::restore(&snap).unwrap();
    assert_eq!(back.info(), env.info());
    assert_eq!(back.closed_loop().states(), env.closed_loop().states());
    env.step(&[0.0, -0.7, 1.0], &mut obs).unwrap();
    assert!(env.closed_loop().control().omega0 > 0.0);
    // A new episode starts turning control.direction again.
    env.reset(Some(5), &mut obs).unwrap();
    assert!(env.closed_loop().control().omega0 > 0.0);
}

#[test]
fn formation_to_action_round_trips_with_the_turn() {
    let cfg = cheap(TurnChoice::Agent);
    let env = Env::new(cfg.clone()).unwrap();
    for d in [TurnDirection::CounterClockwise, TurnDirection::Clockwise] {
        let a = formation_to_action(&cfg.action, 30.0, 10.0, d);
        assert_eq!(a.len(), 3);
        assert_eq!(env.action_direction(&a), d);
        let ((rho, radius), clipped) = env.action_to_formation(&a);
        assert!((rho - 30.0).abs() < 1e-5 && (radius - 10.0).abs() < 1e-5 && clipped == 0);
    }
    // Clipping counts the turn component too.
    assert_eq!(env.action_to_formation(&[0.0, 0.0, -3.0]).1, 1);
    assert!(cfg.validate().is_ok());
}

#[test]
fn a_batch_needs_one_action_dimension() {
    let e = Batch::new(vec![cheap(TurnChoice::Fixed), cheap(TurnChoice::Agent)], 1, AutoReset::NextStep)
        .unwrap_err()
        .to_string();
    assert!(e.contains("envs[1].action.turn"), "{e}");
    let mut b = Batch::uniform(cheap(TurnChoice::Agent), 2, 1, AutoReset::NextStep).unwrap();
    assert_eq!(b.action_dim(), 3);
    let mut obs = vec![0.0; 2 * 34];
    b.reset(Some(0), &mut obs).unwrap();
    let (mut r, mut te, mut tr) = (vec![0.0; 2], vec![false; 2], vec![false; 2]);
    let e = b.step(&[0.0; 4], &mut obs, &mut r, &mut te, &mut tr).unwrap_err().to_string();
    assert!(e.contains("actions"), "{e}");
    b.step(&[0.0, -0.7, -1.0, 0.0, -0.7, 1.0], &mut obs, &mut r, &mut te, &mut tr).unwrap();
    assert!(b.envs()[0].closed_loop().control().omega0 < 0.0);
    assert!(b.envs()[1].closed_loop().control().omega0 > 0.0);
}
