//! A `RemoteVector` of 8 envs over two server processes (4 + 4): bit-identical to one local
//! batch of 8 (NEXT_STEP and SAME_STEP, the planner through `plan`); a killed server is
//! `ClientError::Lost` naming it and its envs within the timeout, the other keeps its batch.

mod common;

use common::{ServerProc, action, cheap};
use env_core::batch::{AutoReset, Batch};
use env_core::env::EnvConfig;
use env_server::client::{ClientError, MakeOptions, RemoteVector};
use std::time::{Duration, Instant};

fn bits32(x: &[f32]) -> Vec<u32> {
    x.iter().map(|v| v.to_bits()).collect()
}
fn bits64(x: &[f64]) -> Vec<u64> {
    x.iter().map(|v| v.to_bits()).collect()
}

fn compare(mode: AutoReset, planner: bool) {
    let a = ServerProc::start(&[]);
    let b = ServerProc::start_in(Some(&a.namespace), &[]);
    let conns = [a.connect(), b.connect()];
    let (n, seed) = (8, 21);
    let kw = cheap(10.0, 30.0, 8);
    let mut remote = RemoteVector::make(
        &conns,
        &MakeOptions { overrides: Some(kw.clone()), num_envs: n, autoreset: mode, ..Default::default() },
    )
    .unwrap();
    let split: Vec<(usize, usize, String)> =
        remote.parts().map(|(s, p)| (s, p.num_envs(), p.connection().server_id().to_string())).collect();
    assert_eq!(split, vec![(0, 4, a.id.clone()), (4, 4, b.id.clone())]);
    let cfg = env_core::config::with_overrides(&EnvConfig::paper(), &kw).unwrap();
    let mut batch = Batch::uniform(cfg, n, 1, mode).unwrap();
    let d = batch.obs_dim();
    let mut obs = vec![0.0f32; n * d];
    batch.reset(Some(seed), &mut obs).unwrap();
    assert_eq!(bits32(&remote.reset(Some(seed)).unwrap()), bits32(&obs));
    let (mut rewards, mut term, mut trunc) = (vec![0.0; n], vec![false; n], vec![false; n]);
    let mut ended = 0;
    for t in 0..7 {
        let actions: Vec<f64> = if planner && t < 2 {
            remote.plan("planner").unwrap()
        } else {
            (0..n).flat_map(|i| action(i, t)).collect()
        };
        batch.step(&actions, &mut obs, &mut rewards, &mut term, &mut trunc).unwrap();
        let r = remote.step(&actions, true).unwrap();
        assert_eq!(bits32(&r.obs), bits32(&obs), "obs at step {t}");
        assert_eq!(bits64(&r.rewards), bits64(&rewards), "rewards at step {t}");
        assert_eq!((&r.terminated, &r.truncated), (&term, &trunc), "flags at step {t}");
        assert_eq!(r.infos.as_ref().map(Vec::len), Some(n));
        if mode == AutoReset::SameStep {
            let has: Vec<bool> = (0..n).map(|i| batch.final_obs(i).is_some()).collect();
            assert_eq!(r.has_final.as_ref(), Some(&has), "has_final at step {t}");
        }
        ended += term.iter().zip(&trunc).filter(|(a, b)| **a || **b).count();
    }
    assert!(ended > 0, "the rollout must cross an episode end");
    remote.close().unwrap();
}

#[test]
fn eight_envs_over_two_servers_next_step_with_the_planner() {
    compare(AutoReset::NextStep, true);
}

#[test]
fn eight_envs_over_two_servers_same_step() {
    compare(AutoReset::SameStep, false);
}

#[test]
fn a_killed_server_is_lost_with_its_envs_only() {
    let a = ServerProc::start(&[]);
    let mut b = ServerProc::start_in(Some(&a.namespace), &[]);
    let timeout = Duration::from_secs(3);
    let conns = [
        env_server::client::Connection::open(&a.options(timeout)).unwrap(),
        env_server::client::Connection::open(&b.options(timeout)).unwrap(),
    ];
    let mut v = RemoteVector::make(
        &conns,
        &MakeOptions { overrides: Some(cheap(10.0, 30.0, 8)), num_envs: 7, ..Default::default() },
    )
    .unwrap();
    v.reset(Some(0)).unwrap();
    v.step(&[0.0; 14], false).unwrap();
    let nan = {
        let mut x = [0.0; 14];
        x[9] = f64::NAN;
        x
    };
    let err = v.step(&nan, false).unwrap_err();
    assert!(matches!(&err, ClientError::InvalidAction(m) if m.contains("env 4: component 1")), "{err}");
    b.kill();
    let t0 = Instant::now();
    let err = v.step(&[0.0; 14], false).unwrap_err();
    assert!(t0.elapsed() < timeout + Duration::from_secs(1), "{:?}", t0.elapsed());
    match &err {
        ClientError::Lost { server, envs, .. } => {
            assert_eq!((server.as_str(), envs.clone()), (b.id.as_str(), 4..7), "{err}");
        }
        e => panic!("expected Lost, got {e}"),
    }
    assert!(err.to_string().contains(&format!("server `{}` (envs 4..7", b.id)), "{err}");
    // The survivor still serves its batch (envs 0..4).
    let (_, first) = v.parts().next().unwrap();
    assert_eq!(first.fetch_spec().unwrap().num_envs, 4);
}
