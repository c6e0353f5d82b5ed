//! Remote rollouts are bit-identical to in-process `Batch` rollouts with the same seeds:
//! NEXT_STEP and SAME_STEP autoresets (crossing episode ends), and the planner via `plan`.

mod common;

use baselines::{Policy, parse_policy};
use common::{ServerProc, action, cheap};
use env_core::batch::{AutoReset, Batch};
use env_core::env::{EnvConfig, StepInfo};
use env_server::client::{MakeOptions, RemoteBatch};

fn bits32(x: &[f32]) -> Vec<u32> {
    x.iter().map(|v| v.to_bits()).collect()
}
fn bits64(x: &[f64]) -> Vec<u64> {
    x.iter().map(|v| v.to_bits()).collect()
}
/// Infos compared through their encoding (NaN fields compare by bits).
fn enc(infos: &[StepInfo]) -> Vec<u8> {
    rmp_serde::to_vec(infos).unwrap()
}

fn local(cfg: &serde_json::Value, n: usize, mode: AutoReset) -> Batch {
    let cfg = env_core::config::with_overrides(&EnvConfig::paper(), cfg).unwrap();
    Batch::uniform(cfg, n, 1, mode).unwrap()
}

fn infos(b: &Batch) -> Vec<StepInfo> {
    (0..b.len()).map(|i| b.info(i).clone()).collect()
}

/// `steps` steps of scripted (or planned) actions, remote and local, compared step by step.
fn compare(mode: AutoReset, policy: Option<&str>, n: usize, steps: usize, seed: u64) {
    let server = ServerProc::start(&[]);
    let conn = server.connect();
    let kw = cheap(10.0, 30.0, 8);
    let mut remote = RemoteBatch::make(
        &conn,
        &MakeOptions { overrides: Some(kw.clone()), num_envs: n, autoreset: mode, ..Default::default() },
    )
    .unwrap();
    let mut batch = local(&kw, n, mode);
    let d = batch.obs_dim();
    assert_eq!(remote.obs_dim(), d);
    assert_eq!(remote.num_envs(), n);
    assert_eq!(remote.spec().autoreset, mode);

    let mut obs = vec![0.0f32; n * d];
    batch.reset(Some(seed), &mut obs).unwrap();
    let robs = remote.reset(Some(seed)).unwrap();
    assert_eq!(bits32(&robs), bits32(&obs), "reset obs");

    let mut policies: Vec<Box<dyn Policy>> = match policy {
        Some(spec) => (0..n).map(|_| parse_policy(spec).unwrap()).collect(),
        None => vec![],
    };
    for (i, p) in policies.iter_mut().enumerate() {
        p.reset(Some(seed + i as u64));
    }
    let (mut rewards, mut term, mut trunc) = (vec![0.0; n], vec![false; n], vec![false; n]);
    let mut ended = 0;
    let mut resets = 0;
    for t in 0..steps {
        let actions: Vec<f64> = match policy {
            None => (0..n).flat_map(|i| action(i, t)).collect(),
            Some(_) => {
                let mut a = vec![0.0; 2 * n];
                for i in 0..n {
                    if !batch.needs_reset(i) {
                        let view = batch.envs()[i].agent_view();
                        let x = policies[i].act(&obs[i * d..(i + 1) * d], &view).unwrap();
                        a[2 * i..2 * i + 2].copy_from_slice(&x);
                    }
                }
                let ra = remote.plan(policy.unwrap()).unwrap();
                assert_eq!(bits64(&ra), bits64(&a), "planned actions at step {t}");
                ra
            }
        };
        batch.step(&actions, &mut obs, &mut rewards, &mut term, &mut trunc).unwrap();
        let r = remote.step(&actions).unwrap();
        assert_eq!(bits32(&r.obs), bits32(&obs), "obs at step {t}");
        assert_eq!(bits64(&r.rewards), bits64(&rewards), "rewards at step {t}");
        assert_eq!(r.terminated, term, "terminated at step {t}");
        assert_eq!(r.truncated, trunc, "truncated at step {t}");
        let was: Vec<bool> = (0..n).map(|i| batch.was_reset(i)).collect();
        assert_eq!(r.was_reset, was, "was_reset at step {t}");
        assert_eq!(enc(r.infos.as_ref().unwrap()), enc(&infos(&batch)), "infos at step {t}");
        if mode == AutoReset::SameStep {
            let has: Vec<bool> = (0..n).map(|i| batch.final_obs(i).is_some()).collect();
            assert_eq!(r.has_final.as_ref().unwrap(), &has, "has_final at step {t}");
            let fo = r.final_obs.as_ref().unwrap();
            for i in (0..n).filter(|&i| has[i]) {
                assert_eq!(bits32(&fo[i * d..(i + 1) * d]), bits32(batch.final_obs(i).unwrap()));
                let fi = r.final_infos.as_ref().unwrap()[i].clone().unwrap();
                assert_eq!(enc(&[fi]), enc(&[batch.final_info(i).unwrap().clone()]));
            }
        } else {
            assert!(r.final_obs.is_none() && r.has_final.is_none());
        }
        for i in 0..n {
            if was[i] {
                resets += 1;
                for p in policies.iter_mut().skip(i).take(1) {
                    p.reset(None);
                }
            }
            ended += usize::from(term[i] || trunc[i]);
        }
    }
    assert!(ended > 0 && resets > 0, "the rollout must cross an episode end and an autoreset");
    remote.close().unwrap();
}

#[test]
fn next_step_rollout_is_bit_identical() {
    compare(AutoReset::NextStep, None, 3, 8, 7);
}

#[test]
fn same_step_rollout_is_bit_identical() {
    compare(AutoReset::SameStep, None, 3, 7, 11);
}

#[test]
fn planner_via_plan_is_bit_identical() {
    compare(AutoReset::NextStep, Some("planner"), 2, 5, 3);
}

#[test]
fn hysteresis_planner_via_plan_same_step() {
    compare(AutoReset::SameStep, Some("hysteresis:1"), 2, 4, 5);
}

/// The policies that read the posterior draw from the episode's key and the decision: the
/// same actions through `plan` as in-process, across an autoreset (the key of the new
/// episode comes from the continued stream).
#[test]
fn posterior_policies_via_plan_are_bit_identical_across_autoresets() {
    compare(AutoReset::NextStep, Some("ce:adaptive"), 2, 5, 13);
    compare(AutoReset::SameStep, Some("bayes:adaptive"), 2, 5, 17);
    compare(AutoReset::NextStep, Some("eig:3"), 2, 5, 19);
    compare(AutoReset::SameStep, Some("planner_avg:2"), 2, 4, 23);
}
