//! Batches: env i of a batch equals a lone env seeded s + i, bit for bit, in both autoreset
//! modes; per-env configs; bad actions.

use env_core::Error;
use env_core::batch::{AutoReset, Batch, PinThreads};
use env_core::env::{Env, EnvConfig, RewardKind};

/// Short episodes (3 decisions) so a run of 8 steps crosses two autoresets.
fn short(mut cfg: EnvConfig) -> EnvConfig {
    cfg.t_final = 150.0;
    cfg
}

fn action(i: usize, t: usize) -> [f64; 2] {
    [((i * 7 + t * 3) % 11) as f64 / 5.0 - 1.0, ((i + t) % 5) as f64 / 2.0 - 1.0]
}

/// What a lone env seeded `seed` reports over `steps` batch steps under `mode`:
/// (obs, reward, terminated) per step, with the batch's autoreset emulated by hand.
fn lone_trace(
    cfg: EnvConfig,
    seed: u64,
    i: usize,
    steps: usize,
    mode: AutoReset,
) -> Vec<(Vec<f32>, f64, bool)> {
    let mut env = Env::new(cfg).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(seed), &mut obs).unwrap();
    let mut out = vec![];
    let mut pending = false;
    for t in 0..steps {
        if pending {
            env.reset(None, &mut obs).unwrap();
            pending = false;
            out.push((obs.clone(), 0.0, false));
            continue;
        }
        let (r, term, _) = env.step(&action(i, t), &mut obs).unwrap();
        if term {
            match mode {
                AutoReset::NextStep => pending = true,
                AutoReset::SameStep => env.reset(None, &mut obs).unwrap(),
                _ => unreachable!("the lone reference covers the autoreset modes"),
            }
        }
        out.push((obs.clone(), r, term));
    }
    out
}

#[test]
#[allow(clippy::needless_range_loop)] // t and i index the lone traces and the batch buffers alike
fn env_i_of_a_batch_equals_a_lone_env_seeded_s_plus_i() {
    let configs = vec![
        short(EnvConfig::random()),
        short(EnvConfig { reward: RewardKind::InformationGain, ..EnvConfig::paper() }),
        short(EnvConfig { reward: RewardKind::Unobservability, ..EnvConfig::random() }),
    ];
    let steps = 8;
    let seed = 100;
    // threads = 1 steps on the calling thread, 2 on the pool, pinned or not: all must agree
    // bit for bit.
    for (mode, threads, pin) in [
        (AutoReset::NextStep, 2, PinThreads::Off),
        (AutoReset::SameStep, 2, PinThreads::On),
        (AutoReset::SameStep, 1, PinThreads::Auto),
        (AutoReset::NextStep, 1, PinThreads::Off),
        (AutoReset::NextStep, 2, PinThreads::On),
    ] {
        let mut batch = Batch::with_pinning(configs.clone(), threads, mode, pin).unwrap();
        let (n, d) = (batch.len(), batch.obs_dim());
        let mut obs = vec![0.0; n * d];
        let (mut rew, mut term, mut trunc) = (vec![0.0; n], vec![false; n], vec![false; n]);
        batch.reset(Some(seed), &mut obs).unwrap();
        let lone: Vec<_> =
            (0..n).map(|i| lone_trace(configs[i].clone(), seed + i as u64, i, steps, mode)).collect();
        let mut resets_seen = 0;
        for t in 0..steps {
            let actions: Vec<f64> = (0..n).flat_map(|i| action(i, t)).collect();
            batch.step(&actions, &mut obs, &mut rew, &mut term, &mut trunc).unwrap();
            for i in 0..n {
                let (lo, lr, lt) = &lone[i][t];
                assert_eq!(&obs[i * d..(i + 1) * d], &lo[..], "{mode:?} env {i} step {t}");
                assert_eq!(rew[i].to_bits(), lr.to_bits(), "{mode:?} env {i} step {t}");
                assert_eq!(term[i], *lt, "{mode:?} env {i} step {t}");
                assert!(!trunc[i]);
                if mode == AutoReset::SameStep && term[i] {
                    let fo = batch.final_obs(i).expect("final obs kept");
                    assert_eq!(fo[fo.len() - 1], 1.0, "final obs is at the end of the mission");
                    assert_eq!(batch.final_info(i).unwrap().decision, 3);
                    assert_eq!(batch.info(i).decision, 0, "info of the new episode");
                }
                resets_seen += usize::from(batch.was_reset(i));
            }
        }
        assert!(resets_seen >= 3, "{mode:?}: the run must cross autoresets ({resets_seen})");
    }
}

/// A batch of cheap steps (one dt per decision, a 6³ grid) soon steps on the calling
/// thread (its estimated work is below `PARALLEL_MIN_WORK`), and its envs still equal lone
/// envs bit for bit across the switch from the pool.
#[test]
#[allow(clippy::needless_range_loop)]
fn a_batch_of_cheap_steps_leaves_the_pool_and_still_equals_lone_envs() {
    let mut cfg = EnvConfig::paper();
    cfg.t_opt = cfg.dynamics.dt;
    cfg.t_final = 20.0 * cfg.dynamics.dt;
    for axis in &mut cfg.filter.grid.axes {
        axis.n = 6;
    }
    let (steps, seed, mode) = (30, 7, AutoReset::NextStep);
    let mut batch = Batch::uniform(cfg.clone(), 4, 2, mode).unwrap();
    assert_eq!(batch.step_cost(), None);
    let (n, d) = (batch.len(), batch.obs_dim());
    let mut obs = vec![0.0; n * d];
    let (mut rew, mut term, mut trunc) = (vec![0.0; n], vec![false; n], vec![false; n]);
    batch.reset(Some(seed), &mut obs).unwrap();
    let lone: Vec<_> = (0..n).map(|i| lone_trace(cfg.clone(), seed + i as u64, i, steps, mode)).collect();
    for t in 0..steps {
        let actions: Vec<f64> = (0..n).flat_map(|i| action(i, t)).collect();
        batch.step(&actions, &mut obs, &mut rew, &mut term, &mut trunc).unwrap();
        for i in 0..n {
            let (lo, lr, lt) = &lone[i][t];
            assert_eq!(&obs[i * d..(i + 1) * d], &lo[..], "env {i} step {t}");
            assert_eq!(rew[i].to_bits(), lr.to_bits(), "env {i} step {t}");
            assert_eq!(term[i], *lt, "env {i} step {t}");
        }
    }
    let cost = batch.step_cost().expect("estimated after a step");
    // Unoptimised, these steps cost ~100× more and rightly stay in the pool.
    if !cfg!(debug_assertions) {
        assert!(cost * (n as u32) < env_core::batch::PARALLEL_MIN_WORK, "{cost:?} per env step");
    }
}

#[test]
fn a_nan_action_names_the_env_and_moves_no_env() {
    let mut batch = Batch::uniform(short(EnvConfig::paper()), 3, 2, AutoReset::NextStep).unwrap();
    let (n, d) = (batch.len(), batch.obs_dim());
    let mut obs = vec![0.0; n * d];
    let (mut rew, mut term, mut trunc) = (vec![0.0; n], vec![false; n], vec![false; n]);
    batch.reset(Some(1), &mut obs).unwrap();
    let before: Vec<String> =
        batch.envs().iter().map(|e| format!("{:?}", e.closed_loop().states())).collect();
    let actions = [0.0, 0.0, 0.0, f64::NAN, 0.0, 0.0];
    let err = batch.step(&actions, &mut obs, &mut rew, &mut term, &mut trunc).unwrap_err();
    assert!(matches!(err, Error::Action { env: Some(1), component: 1, .. }), "{err}");
    assert!(err.to_string().contains("env 1"), "{err}");
    let after: Vec<String> = batch.envs().iter().map(|e| format!("{:?}", e.closed_loop().states())).collect();
    assert_eq!(before, after);
    // Wrong buffer sizes are named errors too.
    let err = batch.step(&actions[..4], &mut obs, &mut rew, &mut term, &mut trunc).unwrap_err();
    assert_eq!(err.field(), Some("actions"));
}

#[test]
fn mixed_vehicle_counts_are_rejected() {
    let mut other = EnvConfig::paper();
    other.n_vehicles = 4;
    let err = Batch::new(vec![EnvConfig::paper(), other], 1, AutoReset::NextStep).unwrap_err();
    assert_eq!(err.field(), Some("envs[1].n_vehicles"));
}

#[test]
fn huge_thread_count_is_a_config_error_not_a_hang() {
    let err = Batch::uniform(EnvConfig::paper(), 1, usize::MAX, AutoReset::NextStep).unwrap_err();
    assert_eq!(err.field(), Some("threads"), "{err}");
}

/// Regression: in unoptimised builds the lane kernels' stack frames grew past 1 MB (every
/// always-inlined lane operation kept slots of its own), and stepping an env overflowed the
/// 2 MB stack of a spawned thread — a test thread, a pool worker. `make test` also runs
/// this test unoptimised (`make debug-stack-test`), where it failed before the fix.
#[test]
fn stepping_fits_in_the_default_stack_of_a_spawned_thread() {
    let mut cfg = EnvConfig::paper();
    cfg.t_opt = cfg.dynamics.dt;
    for axis in &mut cfg.filter.grid.axes {
        axis.n = 6;
    }
    let run = move || {
        let mut env = Env::new(cfg.clone()).unwrap();
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(Some(3), &mut obs).unwrap();
        for t in 0..3 {
            env.step(&action(0, t), &mut obs).unwrap();
        }
        // Two envs on two threads: the first call has no cost estimate, so it uses the pool.
        let mut batch = Batch::uniform(cfg, 2, 2, AutoReset::NextStep).unwrap();
        let (n, d) = (batch.len(), batch.obs_dim());
        let mut obs = vec![0.0; n * d];
        let (mut rew, mut term, mut trunc) = (vec![0.0; n], vec![false; n], vec![false; n]);
        batch.reset(Some(3), &mut obs).unwrap();
        for t in 0..3 {
            let actions: Vec<f64> = (0..n).flat_map(|i| action(i, t)).collect();
            batch.step(&actions, &mut obs, &mut rew, &mut term, &mut trunc).unwrap();
        }
        obs.iter().all(|x| x.is_finite())
    };
    let spawned = std::thread::Builder::new().stack_size(2 << 20).spawn(run).unwrap();
    assert!(spawned.join().expect("the stepping thread ended normally"));
}

#[test]
fn pin_threads_pins_a_pool_of_one_worker_per_cpu_of_the_mask() {
    let mask = [3, 5, 8];
    let cpus = |pin: PinThreads, threads: usize| -> Vec<Option<usize>> {
        (0..threads).map(|i| pin.cpu(i, threads, &mask)).collect()
    };
    assert_eq!(cpus(PinThreads::Auto, 3), [Some(3), Some(5), Some(8)]);
    // A pool smaller or larger than the mask, or of one worker, is left to the OS.
    assert_eq!(cpus(PinThreads::Auto, 2), [None, None]);
    assert_eq!(cpus(PinThreads::Auto, 4), [None; 4]);
    assert_eq!(PinThreads::Auto.cpu(0, 1, &[7]), None);
    assert_eq!(cpus(PinThreads::On, 4), [Some(3), Some(5), Some(8), Some(3)]);
    assert_eq!(cpus(PinThreads::Off, 3), [None; 3]);
    // No mask (an OS without affinity calls): nothing pinned, whatever the mode.
    assert_eq!(PinThreads::On.cpu(0, 2, &[]), None);
    assert_eq!(PinThreads::default(), PinThreads::Off);
    for (name, pin) in PinThreads::NAMES {
        assert_eq!(serde_json::to_string(&pin).unwrap(), format!("\"{name}\""));
        assert_eq!(PinThreads::from_name(name).unwrap(), pin);
    }
    let e = PinThreads::from_name("yes").unwrap_err().to_string();
    assert!(e.contains("`pin_threads`") && e.contains(r#""off", "auto" or "on""#), "{e}");
}

/// On Linux a thread may pin itself to any CPU of its own mask: `On` pins every worker,
/// `Off` none, and `Auto` exactly when the pool has one worker per CPU of the mask.
#[test]
#[cfg(target_os = "linux")]
fn batch_workers_are_pinned_as_the_mode_says() {
    let mask = core_affinity::get_core_ids().expect("sched_getaffinity");
    let cfg = short(EnvConfig::paper());
    let pinned = |threads: usize, pin: PinThreads| {
        let b = Batch::with_pinning(vec![cfg.clone()], threads, AutoReset::NextStep, pin).unwrap();
        (b.threads(), b.pinned_threads())
    };
    assert_eq!(pinned(3, PinThreads::On), (3, 3));
    assert_eq!(pinned(2, PinThreads::Off), (2, 0));
    let (threads, n) = pinned(mask.len(), PinThreads::Auto);
    assert_eq!(n, if threads > 1 { threads } else { 0 }, "mask {mask:?}");
    assert_eq!(pinned(mask.len() + 1, PinThreads::Auto), (mask.len() + 1, 0));
    // `Batch::new` is `Off`.
    let b = Batch::new(vec![cfg.clone()], mask.len(), AutoReset::NextStep).unwrap();
    assert_eq!(b.pinned_threads(), 0);
}
