//! The policies that read the posterior: the formation tables (file round trip, cells, cell
//! masses), the certainty-equivalent and Bayesian table policies, the information-gain
//! policy (its estimate's standard error falls like 1/√K; thread-count independence) and the
//! posterior-averaged planner.

use baselines::averaged::{AveragedScore, choose_averaged};
use baselines::table::TableAxis;
use baselines::{
    BayesTablePolicy, CertaintyEquivalentPolicy, FormationTable, InfoGainConfig, InformationGainPolicy,
    Policy, parse_policy,
};
use env_core::env::{Env, EnvConfig};
use rand::SeedableRng;

/// The paper's config on a small grid and short decisions (cheap to fly).
fn cheap(grid: usize, t_opt: f64) -> EnvConfig {
    let v = serde_json::json!({
        "t_opt": t_opt, "t_final": 4.0 * t_opt,
        "filter": {"grid": {"axes": [
            {"lower": 2.0, "upper": 100.0, "n": grid},
            {"lower": 0.02, "upper": 1.0, "n": grid},
            {"lower": 0.02, "upper": 1.0, "n": grid}]}}
    });
    env_core::config::with_overrides(&EnvConfig::adaptive(), &v).unwrap()
}

/// An env after one decision of the fixed formation (40, 10): a posterior that is no longer
/// the prior.
fn stepped(config: EnvConfig, seed: u64) -> (Env, Vec<f32>) {
    let mut env = Env::new(config).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(seed), &mut obs).unwrap();
    let a = env.agent_view().action_for(40.0, 10.0);
    env.step(&a, &mut obs).unwrap();
    (env, obs)
}

#[test]
fn shipped_tables_round_trip_through_their_file_format() {
    assert_eq!(FormationTable::shipped(), ["adaptive", "hard", "random"]);
    for name in FormationTable::shipped() {
        let table = FormationTable::named(name).unwrap();
        assert_eq!(table.scenario, name);
        assert!(table.command.contains("formation_table"), "{}", table.command);
        let again = FormationTable::from_json(&table.to_json()).unwrap();
        assert_eq!(again, table, "{name}");
        // Bit for bit, not only ==: the errors are exact f64 in the file.
        let bits =
            |t: &FormationTable| t.mean_error.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&again), bits(&table));
    }
    let e = FormationTable::named("nowhere").unwrap_err().to_string();
    assert!(e.contains("table") && e.contains("adaptive"), "{e}");
}

#[test]
fn a_malformed_table_names_the_field() {
    let mut t = FormationTable::named("adaptive").unwrap();
    t.mean_error.pop();
    let e = FormationTable::from_json(&t.to_json()).unwrap_err().to_string();
    assert!(e.contains("table.mean_error"), "{e}");
    let mut t = FormationTable::named("adaptive").unwrap();
    t.sem[3][1] = f64::NAN;
    // NaN is written as null in JSON: a parse error, not a silent table.
    assert!(FormationTable::from_json(&t.to_json()).is_err());
    let mut t = FormationTable::named("adaptive").unwrap();
    t.axes[0].edges = vec![5.0, 5.0];
    let e = FormationTable::from_json(&t.to_json()).unwrap_err().to_string();
    assert!(e.contains("table.axes[0].edges"), "{e}");
    let text = FormationTable::named("adaptive").unwrap().to_json().replacen('{', "{\"extra\": 1,", 1);
    assert!(FormationTable::from_json(&text).is_err(), "unknown fields are refused");
    // A table built by hand is validated by the policies too (no panic in the cell lookup).
    let mut t = FormationTable::named("adaptive").unwrap();
    t.axes[1].edges = vec![0.5];
    let e = CertaintyEquivalentPolicy::new(t.clone()).unwrap_err().to_string();
    assert!(e.contains("table.axes[1].edges"), "{e}");
    assert!(BayesTablePolicy::new(t).is_err());
}

#[test]
fn cells_clamp_points_outside_the_box_to_the_nearest_bin() {
    let a = TableAxis { name: "r_max".into(), edges: vec![10.0, 20.0, 30.0, 40.0] };
    assert_eq!(
        [a.bin(-5.0), a.bin(10.0), a.bin(19.99), a.bin(20.0), a.bin(39.0), a.bin(40.0), a.bin(99.0)],
        [0, 0, 0, 1, 2, 2, 2]
    );
    let t = FormationTable::named("adaptive").unwrap();
    let (nv, nm) = (t.axes[1].bins(), t.axes[2].bins());
    // Row-major over (r_max, v_max, mu).
    assert_eq!(t.cell_of(&[2.0, 0.02, 0.02]), 0);
    assert_eq!(t.cell_of(&[100.0, 1.0, 1.0]), t.cells() - 1);
    assert_eq!(t.cell_of(&[t.axes[0].edges[1], 0.0, 0.0]), nv * nm);
}

#[test]
fn cell_masses_add_each_nodes_posterior_to_its_cell() {
    let table = FormationTable::named("adaptive").unwrap();
    let (env, _) = stepped(cheap(10, 20.0), 3);
    let filter = env.filter();
    let masses = table.cell_masses(filter).unwrap();
    let p = filter.posterior();
    let mut brute = vec![0.0; table.cells()];
    for (j, &m) in p.iter().enumerate() {
        brute[table.cell_of(&filter.node(j))] += m;
    }
    assert_eq!(masses.len(), table.cells());
    for (a, b) in masses.iter().zip(&brute) {
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    }
    assert!((masses.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    // A one-hot mass gives the cell's row.
    let mut one = vec![0.0; table.cells()];
    one[5] = 1.0;
    assert_eq!(table.expected_error(&one), table.mean_error[5]);
}

#[test]
fn certainty_equivalence_flies_the_best_formation_of_the_maps_cell() {
    let table = FormationTable::named("adaptive").unwrap();
    let (env, obs) = stepped(EnvConfig::adaptive(), 5);
    let view = env.agent_view();
    let (rho, radius) = table.candidates[table.best(table.cell_of(view.estimate))];
    let mut ce = CertaintyEquivalentPolicy::named("adaptive").unwrap();
    assert_eq!(ce.name(), "ce:adaptive");
    assert_eq!(ce.act(&obs, &view).unwrap(), view.action_for(rho, radius));
    // The Bayesian policy's choice is the least posterior-expected error.
    let mut bayes = BayesTablePolicy::named("adaptive").unwrap();
    let expected = bayes.expected_errors(&view).unwrap();
    let j = (0..expected.len()).min_by(|&a, &b| expected[a].total_cmp(&expected[b])).unwrap();
    let (rho, radius) = table.candidates[j];
    assert_eq!(bayes.act(&obs, &view).unwrap(), view.action_for(rho, radius));
}

#[test]
fn table_candidates_outside_the_action_bounds_are_an_error() {
    let v = serde_json::json!({"action": {"radius": [20.0, 40.0]}});
    let config = env_core::config::with_overrides(&cheap(6, 10.0), &v).unwrap();
    let (env, obs) = stepped(config, 1);
    let e = parse_policy("ce:adaptive").unwrap().act(&obs, &env.agent_view()).unwrap_err().to_string();
    assert!(e.contains("ce.candidates") && e.contains("action bounds"), "{e}");
}

/// Sample standard deviation.
fn sd(x: &[f64]) -> f64 {
    let m = x.iter().sum::<f64>() / x.len() as f64;
    (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() as f64 - 1.0)).sqrt()
}

#[test]
fn information_gain_standard_error_falls_like_one_over_root_k() {
    // One candidate, 48 independent streams per K; sd(K) ∝ 1/√K, so the ratios of the
    // standard deviations for K = 2, 8, 32 are 2 (each estimated from 48 samples: ±15 %
    // per ratio; the bounds 1.4–2.9 are −30 %, +45 %: a ratio of sample sds is skewed).
    let (env, _) = stepped(cheap(12, 10.0), 9);
    let view = env.agent_view();
    let cfg = InfoGainConfig { rho: vec![30.0], radius: vec![10.0], draws: 1 };
    let policy = InformationGainPolicy::new(cfg).unwrap();
    let estimates = |k: usize| -> Vec<f64> {
        (0..48u64)
            .map(|m| {
                let mut rng = env_core::Rng::seed_from_u64(1_000 + 97 * k as u64 + m);
                policy.expected_gains(&view, k, &mut rng).unwrap()[0]
            })
            .collect()
    };
    let (s2, s8, s32) = (sd(&estimates(2)), sd(&estimates(8)), sd(&estimates(32)));
    eprintln!("sd(2) = {s2}, sd(8) = {s8}, sd(32) = {s32}");
    assert!(s32 > 0.0, "the estimate must vary with the draws");
    for (name, ratio) in [("sd(2)/sd(8)", s2 / s8), ("sd(8)/sd(32)", s8 / s32)] {
        assert!((1.4..=2.9).contains(&ratio), "{name} = {ratio} (expected 2 ± 0.6): {s2} {s8} {s32}");
    }
    assert!((2.8..=5.8).contains(&(s2 / s32)), "sd(2)/sd(32) = {} (expected 4)", s2 / s32);
}

#[test]
fn information_gain_does_not_depend_on_the_thread_count() {
    let (env, obs) = stepped(cheap(10, 10.0), 4);
    let view = env.agent_view();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut p = parse_policy("eig:6").unwrap();
            let a = p.act(&obs, &view).unwrap();
            (a, p.name())
        })
    };
    let (a1, name) = run(1);
    let (a2, _) = run(2);
    assert_eq!(name, "eig:6");
    assert_eq!(a1, a2);
    let cfg = InfoGainConfig { draws: 6, ..InfoGainConfig::default() };
    let mut p = InformationGainPolicy::new(cfg).unwrap();
    let a = p.act(&obs, &view).unwrap();
    assert_eq!(a, a1, "act is a pure function of the view");
    let gains = p.last_gains().to_vec();
    assert_eq!(gains.len(), 18);
    assert!(gains.iter().all(|g| g.is_finite()), "{gains:?}");
    p.act(&obs, &view).unwrap();
    let bits = |g: &[f64]| g.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(p.last_gains()), bits(&gains), "the same view draws the same futures");
}

#[test]
fn averaged_planner_ranks_by_singular_draws_then_mean_log_xi() {
    let s = |singular, xi, smax| AveragedScore {
        rho: 0.0,
        radius: 10.0,
        singular,
        mean_log10_xi: xi,
        mean_log10_sigma_max: smax,
    };
    // Fewer singular draws first, whatever the mean.
    assert_eq!(choose_averaged(&[s(1, 1.0, 0.0), s(0, 5.0, 0.0), s(0, 4.0, 0.0)], 4), 2);
    // Every draw of every candidate singular: the largest mean log σ_max.
    assert_eq!(choose_averaged(&[s(4, f64::INFINITY, 1.0), s(4, f64::INFINITY, 3.0)], 4), 1);
    // Ties go to the first.
    assert_eq!(choose_averaged(&[s(0, 2.0, 0.0), s(0, 2.0, 0.0)], 4), 0);
}

#[test]
fn averaged_planner_is_a_pure_function_of_the_view_and_checks_its_settings() {
    let (env, obs) = stepped(cheap(6, 10.0), 2);
    let view = env.agent_view();
    let mut avg = parse_policy("planner_avg:3").unwrap();
    let a = avg.act(&obs, &view).unwrap();
    assert_eq!(avg.name(), "planner_avg:3");
    assert_eq!(a, avg.act(&obs, &view).unwrap(), "a pure function of the view");
    let e = parse_policy("planner_avg:0").err().unwrap().to_string();
    assert!(e.contains("planner_avg.draws"), "{e}");
    let e = parse_policy("eig:x").err().unwrap().to_string();
    assert!(e.contains("eig[:K]"), "{e}");
}
