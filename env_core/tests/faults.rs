//! Transactional steps and run-time failures (needs the `fault-injection` feature, which
//! `make test` enables): a mid-segment failure marks the env as needing a reset and says so;
//! a batch steps every env, reports the lowest failing index, and the others complete.

use env_core::Error;
use env_core::batch::{AutoReset, Batch};
use env_core::env::{Env, EnvConfig};

/// A cheap config: 5 s decisions, 4 decisions, a 10³ grid.
fn cheap() -> EnvConfig {
    let mut cfg = EnvConfig { t_opt: 5.0, t_final: 20.0, ..EnvConfig::paper() };
    for axis in &mut cfg.filter.grid.axes {
        axis.n = 10;
    }
    cfg
}

#[test]
fn mid_segment_failure_marks_the_env_as_needing_reset_and_says_so() {
    let mut env = Env::new(cheap()).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(4), &mut obs).unwrap();
    env.step(&[0.0, 0.0], &mut obs).unwrap();
    let t_before = env.closed_loop().time();
    env.inject_fault(17);
    let err = env.step(&[0.0, 0.0], &mut obs).unwrap_err();
    assert!(matches!(err, Error::Numerical { needs_reset: true, env: None, .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains("filter update at step 17") && msg.contains("call reset()"), "{msg}");
    // The env stopped where the segment failed, and refuses to step on.
    assert!((env.closed_loop().time() - (t_before + 1.8)).abs() < 1e-9, "{}", env.closed_loop().time());
    assert!(env.needs_reset());
    assert!(matches!(env.step(&[0.0, 0.0], &mut obs), Err(Error::EpisodeFinished { env: None })));
    // A reset makes it whole again: the same seed gives the same episode as a fresh env.
    env.reset(Some(4), &mut obs).unwrap();
    let mut fresh = Env::new(cheap()).unwrap();
    let mut obs2 = vec![0.0; fresh.obs_dim()];
    fresh.reset(Some(4), &mut obs2).unwrap();
    for _ in 0..4 {
        let a = env.step(&[0.3, -0.2], &mut obs).unwrap();
        let b = fresh.step(&[0.3, -0.2], &mut obs2).unwrap();
        assert_eq!(a, b);
        assert_eq!(obs, obs2);
    }
}

#[test]
fn errors_checked_before_the_segment_leave_the_env_untouched() {
    let mut env = Env::new(cheap()).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(2), &mut obs).unwrap();
    // Debug text: the info's NaN placeholders (rho, radius after reset) compare equal.
    let state = |env: &Env, obs: &[f32]| format!("{:?}", (env.snapshot(), obs, env.info()));
    let before = state(&env, &obs);
    assert!(matches!(env.step(&[f64::NAN, 0.0], &mut obs), Err(Error::Action { component: 0, .. })));
    assert!(env.step(&[0.0], &mut obs).is_err());
    assert!(env.step(&[0.0, 0.0], &mut [0.0; 3]).is_err());
    assert_eq!(state(&env, &obs), before);
    assert!(!env.needs_reset());
    env.step(&[0.0, 0.0], &mut obs).unwrap();
}

fn batch(n: usize, mode: AutoReset) -> (Batch, Vec<f32>) {
    let b = Batch::uniform(cheap(), n, 2, mode).unwrap();
    let obs = vec![0.0; n * b.obs_dim()];
    (b, obs)
}

#[test]
fn batch_run_time_failure_names_the_lowest_failing_env_and_the_others_complete() {
    let n = 4;
    let (mut b, mut obs) = batch(n, AutoReset::NextStep);
    b.reset(Some(10), &mut obs).unwrap();
    let (mut r, mut te, mut tr) = (vec![0.0; n], vec![false; n], vec![false; n]);
    let actions = vec![0.1; 2 * n];
    // Faults in envs 3 and 1 (set in that order): the error names env 1 every time.
    b.inject_fault(3, 2);
    b.inject_fault(1, 40);
    let err = b.step(&actions, &mut obs, &mut r, &mut te, &mut tr).unwrap_err();
    assert!(matches!(err, Error::Numerical { env: Some(1), needs_reset: true, .. }), "{err:?}");
    assert!(b.needs_reset(1) && b.needs_reset(3));
    // Envs 0 and 2 completed their step: equal to lone envs seeded 10 and 12.
    let d = b.obs_dim();
    for i in [0, 2] {
        let mut env = Env::new(cheap()).unwrap();
        let mut o = vec![0.0; d];
        env.reset(Some(10 + i as u64), &mut o).unwrap();
        let (ri, _, _) = env.step(&[0.1, 0.1], &mut o).unwrap();
        assert_eq!(&obs[i * d..(i + 1) * d], &o[..], "env {i}");
        assert_eq!(r[i], ri);
        assert_eq!(b.info(i), env.info());
    }
    // NextStep: the failed envs reset on the next call (reward 0, flags false).
    b.step(&actions, &mut obs, &mut r, &mut te, &mut tr).unwrap();
    assert!(b.was_reset(1) && b.was_reset(3) && !b.was_reset(0));
    assert_eq!((r[1], te[1], r[3], te[3]), (0.0, false, 0.0, false));
}

#[test]
fn batch_validates_every_action_and_episode_before_any_env_moves() {
    let n = 3;
    let (mut b, mut obs) = batch(n, AutoReset::Disabled);
    b.reset(Some(0), &mut obs).unwrap();
    let (mut r, mut te, mut tr) = (vec![0.0; n], vec![false; n], vec![false; n]);
    let before: Vec<_> = b.envs().iter().map(Env::snapshot).collect();
    let mut actions = vec![0.0; 2 * n];
    actions[5] = f64::INFINITY;
    let err = b.step(&actions, &mut obs, &mut r, &mut te, &mut tr).unwrap_err();
    assert!(matches!(err, Error::Action { env: Some(2), component: 1, .. }), "{err:?}");
    assert_eq!(b.envs().iter().map(Env::snapshot).collect::<Vec<_>>(), before);
    // Disabled: an ended env is refused before any env moves; a masked reset revives it.
    actions[5] = 0.0;
    for _ in 0..4 {
        b.step(&actions, &mut obs, &mut r, &mut te, &mut tr).unwrap();
    }
    assert!(te.iter().all(|&t| t));
    let before: Vec<_> = b.envs().iter().map(Env::snapshot).collect();
    let err = b.step(&actions, &mut obs, &mut r, &mut te, &mut tr).unwrap_err();
    assert!(matches!(err, Error::EpisodeFinished { env: Some(0) }), "{err:?}");
    assert_eq!(b.envs().iter().map(Env::snapshot).collect::<Vec<_>>(), before);
    let kept = obs[..b.obs_dim()].to_vec();
    b.reset_envs(&[None, Some(7), Some(9)], Some(&[false, true, true]), &[], &mut obs).unwrap();
    assert_eq!(&obs[..b.obs_dim()], &kept[..], "a masked-out env's row is untouched");
    assert!(!b.was_reset(0) && b.was_reset(1) && b.needs_reset(0) && !b.needs_reset(2));
    let mut lone = Env::new(cheap()).unwrap();
    let mut o = vec![0.0; b.obs_dim()];
    lone.reset(Some(9), &mut o).unwrap();
    assert_eq!(&obs[2 * b.obs_dim()..], &o[..]);
}
