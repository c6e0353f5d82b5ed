//! The RL environment: determinism, bounds, rewards, the paper scenario, bad input.

use env_core::Error;
use env_core::config::StartConfig;
use env_core::env::{Env, EnvConfig, RewardKind, TruthConfig};

/// The action that maps to the physical formation (ρ, R) under the default bounds.
fn action_for(rho: f64, radius: f64) -> [f64; 2] {
    [2.0 * rho / 80.0 - 1.0, 2.0 * (radius - 5.0) / 35.0 - 1.0]
}

fn run_episode(env: &mut Env, seed: u64, action: [f64; 2]) -> (Vec<Vec<f32>>, Vec<f64>) {
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(seed), &mut obs).unwrap();
    let mut all = vec![obs.clone()];
    let mut rewards = vec![];
    loop {
        let (r, term, trunc) = env.step(&action, &mut obs).unwrap();
        assert!(!trunc);
        all.push(obs.clone());
        rewards.push(r);
        if term {
            break;
        }
    }
    (all, rewards)
}

#[test]
fn paper_fixed_formation_estimates_the_truth() {
    let mut env = Env::new(EnvConfig::paper()).unwrap();
    let mut good = 0;
    for seed in 0..5 {
        let t0 = std::time::Instant::now();
        let (_, rewards) = run_episode(&mut env, seed, action_for(30.0, 10.0));
        let info = env.info();
        eprintln!(
            "seed {seed}: final error {:.4}, map {:?}, xi {:?}, rewards {:?} ({:?})",
            info.estimate_error,
            info.map,
            info.xi_true,
            rewards,
            t0.elapsed()
        );
        assert_eq!(rewards.len(), 8);
        // Actions are rounded to f32 (the action space's dtype): R = 10 within f32 steps.
        assert!((info.rho - 30.0).abs() < 1e-5 && (info.radius - 10.0).abs() < 1e-5);
        if info.estimate_error < 0.05 {
            good += 1;
        }
    }
    assert!(good >= 4, "{good} of 5 seeds below 5 % error");
}

#[test]
fn same_seed_is_bit_identical_for_three_episodes() {
    let mut a = Env::new(EnvConfig::random()).unwrap();
    let mut b = Env::new(EnvConfig::random()).unwrap();
    let actions = [[0.3, -0.5], [-1.0, 1.0], [0.9, 0.1]];
    for (ep, action) in actions.iter().enumerate() {
        // First episode seeded, the next two continue the stream (Gymnasium semantics).
        let seed = (ep == 0).then_some(7);
        let mut oa = vec![0.0; a.obs_dim()];
        let mut ob = vec![0.0; b.obs_dim()];
        a.reset(seed, &mut oa).unwrap();
        b.reset(seed, &mut ob).unwrap();
        assert_eq!(oa, ob);
        loop {
            let ra = a.step(action, &mut oa).unwrap();
            let rb = b.step(action, &mut ob).unwrap();
            assert_eq!(ra.0.to_bits(), rb.0.to_bits(), "episode {ep}");
            assert_eq!(oa, ob, "episode {ep}");
            assert_eq!(a.info(), b.info());
            if ra.1 {
                break;
            }
        }
    }
    // A different seed gives a different episode.
    let mut oa = vec![0.0; a.obs_dim()];
    let mut ob = vec![0.0; b.obs_dim()];
    a.reset(Some(7), &mut oa).unwrap();
    b.reset(Some(8), &mut ob).unwrap();
    assert_ne!(oa, ob);
}

fn assert_in_bounds(env: &Env, obs: &[f32]) {
    let (lo, hi) = env.observation_bounds();
    for (i, &o) in obs.iter().enumerate() {
        assert!(o.is_finite() && lo[i] <= o && o <= hi[i], "obs[{i}] = {o} outside [{}, {}]", lo[i], hi[i]);
    }
}

#[test]
fn observations_in_bounds_and_rewards_finite_in_every_mode() {
    // Includes a formation entirely inside r_max (ρ = 5, R = 5: singular gramian, ξ = ∞)
    // and out-of-box actions (clipped).
    let actions = [[-0.875, -1.0], [5.0, -3.0], [1.0, 1.0], [-0.25, -0.714]];
    for reward in [RewardKind::EstimateError, RewardKind::Unobservability, RewardKind::InformationGain] {
        let mut env = Env::new(EnvConfig { reward, ..EnvConfig::random() }).unwrap();
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(Some(3), &mut obs).unwrap();
        assert_in_bounds(&env, &obs);
        for (k, a) in actions.iter().cycle().take(8).enumerate() {
            let (r, _, _) = env.step(a, &mut obs).unwrap();
            assert!(r.is_finite(), "{reward:?} step {k}: reward {r}");
            assert_in_bounds(&env, &obs);
            let info = env.info();
            assert!(info.estimate_error.is_finite() && info.information_gain.is_finite());
            // ξ about the truth only where the reward needs it.
            assert_eq!(info.xi_true.is_some(), reward == RewardKind::Unobservability);
            if k % 4 == 1 {
                assert_eq!(info.action_clipped, 2);
                assert_eq!((info.rho, info.radius), (80.0, 5.0));
            }
        }
    }
}

#[test]
fn formation_inside_r_max_has_infinite_xi_and_capped_reward() {
    // Start in the core and circle inside it: ρ = 5, R = 5 keeps every vehicle within
    // r ≈ 12 < r_max = 30, where the flow does not depend on μ.
    let cfg = EnvConfig {
        reward: RewardKind::Unobservability,
        start: env_core::config::StartConfig::Cluster { centre: [0.0, 5.0], spread: 2.0 },
        ..EnvConfig::paper()
    };
    let mut env = Env::new(cfg).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(1), &mut obs).unwrap();
    let inside = action_for(5.0, 5.0);
    for _ in 0..3 {
        let (r, _, _) = env.step(&inside, &mut obs).unwrap();
        assert!(env.closed_loop().states().iter().all(|s| s.position().norm() < 30.0));
        assert_eq!(env.info().xi_true, Some(f64::INFINITY));
        assert_eq!(r, -12.0);
    }
}

#[test]
fn bad_actions_are_named_errors_and_change_nothing() {
    let mut env = Env::new(EnvConfig::paper()).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    // Step before reset.
    assert!(matches!(env.step(&[0.0, 0.0], &mut obs), Err(Error::EpisodeFinished { env: None })));
    env.reset(Some(2), &mut obs).unwrap();
    let snapshot =
        |env: &Env, obs: &[f32]| format!("{:?} {:?} {obs:?}", env.closed_loop().states(), env.info());
    let before = snapshot(&env, &obs);
    for (bad, comp) in [([f64::NAN, 0.0], 0), ([0.0, f64::INFINITY], 1), ([f64::NEG_INFINITY, 0.0], 0)] {
        let err = env.step(&bad, &mut obs).unwrap_err();
        match &err {
            Error::Action { env: None, component, .. } => assert_eq!(*component, comp),
            other => panic!("{other}"),
        }
        assert!(err.to_string().contains("component"));
    }
    assert!(env.step(&[0.0], &mut obs).is_err());
    assert_eq!(snapshot(&env, &obs), before);
    // Finish the episode; one more step is an error.
    for _ in 0..8 {
        env.step(&[0.0, 0.0], &mut obs).unwrap();
    }
    assert!(env.is_done());
    assert!(matches!(env.step(&[0.0, 0.0], &mut obs), Err(Error::EpisodeFinished { .. })));
}

#[test]
fn invalid_env_configs_name_the_field() {
    use env_core::config::from_toml_str;
    for (doc, field) in [
        ("n_vehicles = 0", "n_vehicles"),
        ("t_opt = 0.0", "t_opt"),
        ("t_opt = 0.05", "t_opt"),
        ("t_final = 420.0", "t_final"),
        (
            "truth = { kind = \"fixed\", flow = { model = \"rankine\", r_max = 30.0, v_max = 1.2, mu = 0.8 } }",
            "truth.flow.v_max",
        ),
        (
            "truth = { kind = \"random_rankine\", r_max = [10.0, 40.0], v_max = [0.2, 1.0], mu = [0.0, 1.0] }",
            "truth.v_max",
        ),
        ("filter = { sigma = [0.0, 0.1] }", "filter.sigma[0]"),
        ("action = { rho = [10.0, 5.0] }", "action.rho"),
        ("action = { radius = [0.0, 5.0] }", "action.radius"),
        ("xi_log10_cap = nan", "xi_log10_cap"),
        ("dynamics = { dt = -1.0 }", "dynamics.dt"),
        ("control = { gain = 0.0 }", "control.gain"),
    ] {
        let err = from_toml_str::<EnvConfig>(doc).expect_err(doc);
        assert_eq!(err.field(), Some(field), "{doc}: {err}");
    }
    let err = from_toml_str::<EnvConfig>("rewrad = \"estimate_error\"").unwrap_err();
    assert!(err.to_string().contains("unknown field `rewrad`"), "{err}");
}

#[test]
fn snapshot_restores_bit_for_bit_mid_episode_and_before_reset() {
    let mut env = Env::new(EnvConfig::random()).unwrap();
    // Before any reset: the restored env draws the same first episode.
    let fresh = Env::restore(&env.snapshot()).unwrap();
    let mut a = vec![0.0; env.obs_dim()];
    let mut b = a.clone();
    let mut fresh = fresh;
    env.reset(None, &mut a).unwrap();
    fresh.reset(None, &mut b).unwrap();
    assert_eq!(a, b);
    env.step(&[0.2, -0.4], &mut a).unwrap();
    env.step(&[-0.7, 0.9], &mut a).unwrap();
    let snap = env.snapshot();
    let json = serde_json::to_string(&snap).unwrap();
    let mut copy = Env::restore(&serde_json::from_str(&json).unwrap()).unwrap();
    assert_eq!(format!("{:?}", copy.info()), format!("{:?}", env.info()));
    for _ in 0..3 {
        let ra = env.step(&[0.1, 0.1], &mut a).unwrap();
        let rb = copy.step(&[0.1, 0.1], &mut b).unwrap();
        assert_eq!(a, b);
        assert_eq!(ra.0.to_bits(), rb.0.to_bits());
    }
    // Corrupt snapshots are named errors.
    let mut bad = snap.clone();
    bad.rng_seed = "zz".into();
    assert_eq!(Env::restore(&bad).unwrap_err().field(), Some("rng_seed"));
}

#[test]
fn trajectory_and_marginals_for_rendering() {
    let mut env = Env::new(EnvConfig::paper()).unwrap();
    env.set_record_trajectory(true);
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(4), &mut obs).unwrap();
    env.step(&action_for(30.0, 10.0), &mut obs).unwrap();
    let n = env.config().n_vehicles;
    let tr = env.trajectory().unwrap();
    assert_eq!(tr.len(), (1 + env.config().steps_per_decision()) * n * 2);
    let last = &tr[tr.len() - 2 * n..];
    for (k, s) in env.closed_loop().states().iter().enumerate() {
        assert_eq!((last[2 * k], last[2 * k + 1]), (s.x as f32, s.y as f32));
    }
    let logm = env.log_marginal_2d(0, 2).unwrap();
    assert_eq!(logm.len(), 50 * 50);
    assert!(logm.iter().all(|l| l.is_finite()), "log space keeps underflowing cells finite");
    let m: Vec<f64> = logm.iter().map(|l| l.exp()).collect();
    assert!((m.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    // Its r_max marginal equals the filter's 1-D marginal.
    let one = &env.filter().summary().marginals[0];
    for i in 0..50 {
        let row: f64 = m[i * 50..(i + 1) * 50].iter().sum();
        assert!((row - one[i]).abs() < 1e-9);
    }
    assert!(env.log_marginal_2d(2, 1).is_err());
}

// Regression tests of the review (one per bug, named after what broke).

#[test]
fn huge_t_final_is_a_config_error_not_an_allocation_abort() {
    let err = Env::new(EnvConfig { t_final: 1e18, ..EnvConfig::paper() }).unwrap_err();
    assert_eq!(err.field(), Some("t_final"), "{err}");
}

#[test]
fn huge_fleet_is_a_config_error_not_an_overflow() {
    for n in [10_001, 1 << 62] {
        let err = Env::new(EnvConfig { n_vehicles: n, ..EnvConfig::paper() }).unwrap_err();
        assert_eq!(err.field(), Some("n_vehicles"), "{err}");
    }
}

#[test]
fn huge_t_opt_is_a_config_error_before_any_step() {
    let err = Env::new(EnvConfig { t_opt: 2e8, t_final: 2e8, ..EnvConfig::paper() }).unwrap_err();
    assert_eq!(err.field(), Some("t_opt"), "{err}");
}

#[test]
fn overflowing_eps_fraction_is_a_config_error_not_a_failing_step() {
    let mut cfg = EnvConfig::paper();
    cfg.gramian.eps_fraction = 1e308;
    let err = Env::new(cfg).unwrap_err();
    assert_eq!(err.field(), Some("gramian.eps_fraction"), "{err}");
}

#[test]
fn one_node_axis_gives_a_finite_error_and_reward() {
    use env_core::filter::GridAxis;
    let mut cfg = EnvConfig::paper();
    cfg.filter.grid.axes[0] = GridAxis::new(30.0, 30.0, 1);
    let mut env = Env::new(cfg).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(0), &mut obs).unwrap();
    assert!(env.info().estimate_error.is_finite());
    let (r, _, _) = env.step(&action_for(30.0, 10.0), &mut obs).unwrap();
    assert!(r.is_finite() && obs.iter().all(|o| o.is_finite()));
    // n > 1 nodes on a zero-width axis are all the same node: rejected by name.
    let mut cfg = EnvConfig::paper();
    cfg.filter.grid.axes[0] = GridAxis::new(30.0, 30.0, 5);
    assert_eq!(Env::new(cfg).unwrap_err().field(), Some("filter.grid.axes[0].upper"));
}

#[test]
fn huge_position_clip_is_a_config_error_not_an_infinite_bound() {
    let err = Env::new(EnvConfig { position_clip: 1e39, ..EnvConfig::paper() }).unwrap_err();
    assert_eq!(err.field(), Some("position_clip"));
}

#[test]
fn random_truth_box_outside_the_prior_grid_is_rejected() {
    use env_core::env::TruthConfig;
    let truth = TruthConfig::RandomRankine { r_max: [1000.0, 1000.0], v_max: [0.2, 0.5], mu: [0.2, 1.0] };
    let err = Env::new(EnvConfig { truth, ..EnvConfig::paper() }).unwrap_err();
    assert_eq!(err.field(), Some("truth.r_max"), "{err}");
}

#[test]
fn snapshot_keeps_trajectory_recording() {
    let mut env = Env::new(EnvConfig::paper()).unwrap();
    env.set_record_trajectory(true);
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(1), &mut obs).unwrap();
    let copy = Env::restore(&env.snapshot()).unwrap();
    assert_eq!(copy.trajectory().map(<[f32]>::len), env.trajectory().map(<[f32]>::len));
}

#[test]
fn tiny_values_print_compactly_in_errors() {
    let mut cfg = EnvConfig::paper();
    cfg.filter.sigma = [1e-200, 0.1];
    let msg = Env::new(cfg).unwrap_err().to_string();
    assert!(msg.contains("1e-200") && msg.len() < 200, "{msg}");
}

#[test]
fn named_scenarios_build_and_hard_draws_inside_its_box_outside_the_start() {
    for name in ["paper", "random", "hard", "adaptive"] {
        Env::new(EnvConfig::named(name).unwrap()).unwrap();
    }
    let err = EnvConfig::named("easy").unwrap_err().to_string();
    assert!(err.contains("`paper`, `random`, `hard` or `adaptive`"), "{err}");
    let hard = EnvConfig::named("hard").unwrap();
    assert_eq!(hard, EnvConfig::hard());
    assert_eq!((hard.n_vehicles, hard.filter.sigma, hard.action.radius), (3, [0.3, 0.3], [5.0, 10.0]));
    let mut env = Env::new(hard).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    for seed in 0..20 {
        env.reset(Some(seed), &mut obs).unwrap();
        let t = env.info().truth.clone();
        assert!(
            (10.0..=80.0).contains(&t[0]) && (0.1..=0.8).contains(&t[1]) && (0.2..=1.0).contains(&t[2]),
            "seed {seed}: {t:?}"
        );
        for s in env.closed_loop().states() {
            assert!(s.x.hypot(s.y) > t[0], "seed {seed}: a vehicle starts inside r_max");
        }
    }
}

#[test]
fn adaptive_scenario_is_hard_with_a_start_the_core_may_cover_and_paper_noise() {
    let a = EnvConfig::named("adaptive").unwrap();
    assert_eq!(a, EnvConfig::adaptive());
    // Pinned values (README "Scenario study" measures the scenario with exactly these).
    assert_eq!(a.filter.sigma, [0.1, 0.1]);
    assert_eq!(a.start, StartConfig::Cluster { centre: [0.0, 45.0], spread: 5.0 });
    assert_eq!(
        a.truth,
        TruthConfig::RandomRankine { r_max: [10.0, 80.0], v_max: [0.3, 0.8], mu: [0.2, 1.0] }
    );
    // Everything else is `hard`'s: same N (so the observation length, and a policy of one
    // acts in the other), action bounds, mission and grid.
    let hard = EnvConfig::hard();
    let back = EnvConfig {
        filter: hard.filter.clone(),
        truth: hard.truth.clone(),
        start: hard.start.clone(),
        ..a.clone()
    };
    assert_eq!(back, hard);
    assert_eq!(a.obs_dim(), hard.obs_dim());
    // A JSON round trip gives the same config.
    let json = serde_json::to_string(&a).unwrap();
    assert_eq!(serde_json::from_str::<EnvConfig>(&json).unwrap(), a);
    // The start is inside the core of some truths and outside that of others.
    let mut env = Env::new(a).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    let (mut inside, mut outside) = (0, 0);
    for seed in 0..40 {
        env.reset(Some(seed), &mut obs).unwrap();
        let t = env.info().truth.clone();
        assert!(
            (10.0..=80.0).contains(&t[0]) && (0.3..=0.8).contains(&t[1]) && (0.2..=1.0).contains(&t[2]),
            "seed {seed}: {t:?}"
        );
        for s in env.closed_loop().states() {
            let d = s.x.hypot(s.y);
            assert!((40.0..=50.0).contains(&d), "seed {seed}: start at distance {d}");
            if d < t[0] { inside += 1 } else { outside += 1 }
        }
    }
    assert!(inside > 20 && outside > 20, "inside {inside}, outside {outside}");
}
