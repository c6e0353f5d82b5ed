//! The reference policies and the policy names.

use baselines::{FixedPolicy, Policy, RandomPolicy, parse_policy};
use env_core::env::{ActionBounds, Env, EnvConfig};

fn env() -> (Env, Vec<f32>) {
    let mut env = Env::new(EnvConfig { t_final: 50.0, ..EnvConfig::paper() }).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(0), &mut obs).unwrap();
    (env, obs)
}

#[test]
fn fixed_policy_maps_to_its_formation_and_rejects_out_of_bounds() {
    let (mut env, mut obs) = env();
    let mut p = FixedPolicy::new(30.0, 10.0).unwrap();
    assert_eq!(p.name(), "fixed:30,10");
    let a = p.act(&obs, &env.agent_view()).unwrap();
    let ((rho, radius), clipped) = env.action_to_formation(&a);
    // Actions are f32 values (the action space's dtype): the formation within f32 steps.
    assert!(a.iter().all(|&x| f64::from(x as f32) == x));
    assert!((rho - 30.0).abs() < 5e-6 && (radius - 10.0).abs() < 5e-6 && clipped == 0);
    env.step(&a, &mut obs).unwrap();
    assert!((env.info().rho - 30.0).abs() < 5e-6);
    assert!(p.last_plan().is_none());

    let (env, obs) = self::env();
    let e = FixedPolicy::new(90.0, 10.0).unwrap().act(&obs, &env.agent_view()).unwrap_err();
    assert_eq!(e.field(), Some("fixed.rho"));
    let e = FixedPolicy::new(30.0, 2.0).unwrap().act(&obs, &env.agent_view()).unwrap_err();
    assert_eq!(e.field(), Some("fixed.radius"));
    assert_eq!(FixedPolicy::new(f64::NAN, 10.0).unwrap_err().field(), Some("fixed.rho"));
    assert_eq!(FixedPolicy::new(30.0, 0.0).unwrap_err().field(), Some("fixed.radius"));
    // The bounds are the view's: a wider box accepts ρ = 90.
    let mut view = env.agent_view();
    view.action = ActionBounds { rho: [0.0, 100.0], ..ActionBounds::default() };
    assert!(FixedPolicy::new(90.0, 10.0).unwrap().act(&obs, &view).is_ok());
}

#[test]
fn random_policy_is_seeded_per_episode_and_inside_the_box() {
    let (env, obs) = env();
    let view = env.agent_view();
    let draw =
        |p: &mut RandomPolicy, n: usize| (0..n).map(|_| p.act(&obs, &view).unwrap()).collect::<Vec<_>>();
    let mut p = RandomPolicy::new(7);
    assert_eq!(p.name(), "random:7");
    p.reset(Some(3));
    let a = draw(&mut p, 50);
    assert!(a.iter().flatten().all(|x| (-1.0..=1.0).contains(x)));
    // Spread over the box, not stuck.
    let mean: f64 = a.iter().map(|x| x[0]).sum::<f64>() / 50.0;
    assert!(mean.abs() < 0.35, "mean {mean}");
    // Episode 3 again after other episodes: the same actions.
    p.reset(Some(4));
    let b = draw(&mut p, 8);
    p.reset(Some(3));
    assert_eq!(draw(&mut p, 50), a);
    assert_ne!(b, a[..8].to_vec());
    // Another policy seed: other actions; no seed at reset: the stream continues.
    let mut q = RandomPolicy::new(8);
    q.reset(Some(3));
    assert_ne!(draw(&mut q, 8), a[..8].to_vec());
    let mut r = RandomPolicy::new(7);
    r.reset(Some(3));
    let first = draw(&mut r, 4);
    r.reset(None);
    assert_eq!(draw(&mut r, 4), a[4..8].to_vec());
    assert_eq!(first, a[..4].to_vec());
}

#[test]
fn policy_names_parse_or_name_the_field() {
    assert_eq!(parse_policy("planner").unwrap().name(), "planner");
    assert_eq!(parse_policy("planner:condition").unwrap().name(), "planner:condition");
    assert_eq!(parse_policy("fixed:30,10").unwrap().name(), "fixed:30,10");
    assert_eq!(parse_policy("fixed: 0.5 , 12").unwrap().name(), "fixed:0.5,12");
    assert_eq!(parse_policy("random").unwrap().name(), "random:0");
    assert_eq!(parse_policy("random:42").unwrap().name(), "random:42");
    for bad in ["", "plan", "fixed", "fixed:30", "fixed:a,b", "random:x", "planner:"] {
        let e = parse_policy(bad).err().unwrap_or_else(|| panic!("`{bad}` parsed"));
        assert!(matches!(e.field(), Some("policy" | "planner.metric")), "`{bad}`: {e}");
    }
    assert_eq!(parse_policy("fixed:-1,10").err().unwrap().field(), Some("fixed.rho"));
    // Boxed policies are policies.
    let mut boxed = parse_policy("fixed:40,10").unwrap();
    let (env, obs) = env();
    let a = boxed.act(&obs, &env.agent_view()).unwrap();
    let (rho, radius) = env.action_to_formation(&a).0;
    assert!((rho - 40.0).abs() < 5e-6 && (radius - 10.0).abs() < 5e-6, "{rho} {radius}");
}

/// Stepping the mission in 10 s segments, with the planner deciding every 50 s over a 50 s
/// horizon (what `examples/policy_study.rs` and `examples/fig78.rs` do to see the error more
/// often), flies bit for bit the mission of 50 s steps.
#[test]
fn short_segments_with_held_actions_fly_the_same_mission() {
    use baselines::{Horizon, ObservabilityPlanner, PlannerConfig};
    let coarse_cfg = EnvConfig { t_final: 100.0, ..EnvConfig::paper() };
    let fine_cfg = EnvConfig { t_opt: 10.0, ..coarse_cfg.clone() };
    let mut coarse = Env::new(coarse_cfg).unwrap();
    let mut fine = Env::new(fine_cfg).unwrap();
    let (mut oc, mut of) = (vec![0.0; coarse.obs_dim()], vec![0.0; fine.obs_dim()]);
    coarse.reset(Some(9), &mut oc).unwrap();
    fine.reset(Some(9), &mut of).unwrap();
    let mut pc = ObservabilityPlanner::paper();
    let mut pf = ObservabilityPlanner::new(PlannerConfig {
        horizon: Horizon::Seconds(50.0),
        ..PlannerConfig::paper()
    })
    .unwrap();
    for _ in 0..2 {
        let a = pc.act(&oc, &coarse.agent_view()).unwrap();
        let b = pf.act(&of, &fine.agent_view()).unwrap();
        assert_eq!(a, b);
        coarse.step(&a, &mut oc).unwrap();
        for _ in 0..5 {
            fine.step(&b, &mut of).unwrap();
        }
        assert_eq!(coarse.info().map, fine.info().map);
        assert_eq!(coarse.info().estimate_error, fine.info().estimate_error);
        assert_eq!(coarse.closed_loop().states(), fine.closed_loop().states());
        assert_eq!(coarse.info().time, fine.info().time);
    }
    assert!(coarse.is_done() && fine.is_done());
}

#[test]
fn hysteresis_zero_is_the_planner_and_a_huge_margin_leaves_only_singular_formations() {
    use baselines::{HysteresisPlanner, ObservabilityPlanner};
    let cfg = EnvConfig { t_opt: 10.0, t_final: 80.0, ..EnvConfig::paper() };
    // Per decision: the action, and whether the previous action's formation was singular
    // (ξ = ∞) in this decision's sweep.
    let run = |policy: &mut dyn Policy| {
        let mut env = Env::new(cfg.clone()).unwrap();
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(Some(5), &mut obs).unwrap();
        policy.reset(Some(5));
        let mut out: Vec<(baselines::Action, bool)> = vec![];
        for _ in 0..8 {
            let a = policy.act(&obs, &env.agent_view()).unwrap();
            let plan = policy.last_plan().unwrap();
            let prev_singular = out.last().is_some_and(|(p, _)| {
                let ((rho, radius), _) = env.action_to_formation(p);
                plan.candidates
                    .iter()
                    .find(|c| (c.rho - rho).abs() < 1e-4 && (c.radius - radius).abs() < 1e-4)
                    .is_some_and(|c| !c.metrics.xi.is_finite())
            });
            out.push((a, prev_singular));
            env.step(&a, &mut obs).unwrap();
        }
        out
    };
    let planner = run(&mut ObservabilityPlanner::paper());
    let zero = run(&mut HysteresisPlanner::new(ObservabilityPlanner::paper(), 0.0).unwrap());
    assert_eq!(zero, planner);
    let held = run(&mut HysteresisPlanner::new(ObservabilityPlanner::paper(), 1e6).unwrap());
    for w in held.windows(2) {
        // A move happens only away from a formation that turned singular.
        assert!(w[0].0 == w[1].0 || w[1].1, "{held:?}");
    }
    let moves = |a: &[(baselines::Action, bool)]| a.windows(2).filter(|w| w[0].0 != w[1].0).count();
    assert!(moves(&held) < moves(&planner), "held {held:?}, planner {planner:?}");
    assert_eq!(parse_policy("hysteresis:0.5").unwrap().name(), "hysteresis:0.5");
    assert!(parse_policy("hysteresis:-1").is_err());
}

/// With `action.turn = "agent"` every policy's action has three components: the planner,
/// the fixed and the hysteresis policies turn `control.direction` (the paper's sign) and
/// choose the same `(ρ, R)` as with the default action; the random policy draws either sign.
#[test]
fn policies_act_in_both_action_modes() {
    use env_core::env::TurnChoice;
    use env_core::formation::TurnDirection;
    let make = |turn: TurnChoice, direction: TurnDirection| {
        let mut cfg = EnvConfig { t_final: 100.0, ..EnvConfig::paper() };
        cfg.action.turn = turn;
        cfg.control.direction = direction;
        let mut env = Env::new(cfg).unwrap();
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(Some(4), &mut obs).unwrap();
        (env, obs)
    };
    for direction in [TurnDirection::CounterClockwise, TurnDirection::Clockwise] {
        let (fixed_env, fixed_obs) = make(TurnChoice::Fixed, direction);
        let (mut env, mut obs) = make(TurnChoice::Agent, direction);
        for spec in ["planner", "hysteresis:1", "fixed:30,10"] {
            let a2 = parse_policy(spec).unwrap().act(&fixed_obs, &fixed_env.agent_view()).unwrap();
            let a3 = parse_policy(spec).unwrap().act(&obs, &env.agent_view()).unwrap();
            assert_eq!(a2.len(), 2, "{spec}");
            assert_eq!(a3.as_slice(), &[a2[0], a2[1], direction.sign()], "{spec}");
            assert_eq!(env.action_direction(&a3), direction);
        }
        let (_, done, _) = env
            .step(&parse_policy("planner").unwrap().act(&obs, &env.agent_view()).unwrap(), &mut obs)
            .unwrap();
        assert!(!done);
        assert_eq!(env.closed_loop().control().omega0.signum(), direction.sign());
    }
    let (env, obs) = make(TurnChoice::Agent, TurnDirection::CounterClockwise);
    let mut random = RandomPolicy::new(0);
    let draws: Vec<f64> = (0..64).map(|_| random.act(&obs, &env.agent_view()).unwrap()[2]).collect();
    assert!(draws.iter().any(|&t| t < 0.0) && draws.iter().any(|&t| t >= 0.0));
    // The (ρ, R) draws of the default action are unchanged by the option: the same first draw.
    let (fixed_env, fixed_obs) = make(TurnChoice::Fixed, TurnDirection::CounterClockwise);
    let a = RandomPolicy::new(7).act(&fixed_obs, &fixed_env.agent_view()).unwrap();
    let b = RandomPolicy::new(7).act(&obs, &env.agent_view()).unwrap();
    assert_eq!(a.as_slice(), &b[..2]);
}
