//! The observability planner: the Fig. 3 choice, agreement with env_core's gramian sweep,
//! blindness to the truth, determinism across thread counts, metrics, the fallback, and
//! named errors.

use baselines::{Horizon, Metric, ObservabilityPlanner, Plan, PlannerConfig, PlannerStart, Policy};
use env_core::closed_loop::DynamicsConfig;
use env_core::config::StartConfig;
use env_core::env::{ActionBounds, AgentView, ControlConfig, Env, EnvConfig, TruthConfig};
use env_core::flow::{AnyFlow, FlowConfig, RankineVortex};
use env_core::formation::FormationConfig;
use env_core::gramian::{ClosedLoopSystem, ControlFlow, GramianConfig, sweep_with};
use std::f64::consts::{FRAC_PI_2, PI};

const FIG3_OMEGA: [f64; 3] = [30.0, 0.7, 0.6];

fn fig3_planner(step: f64) -> ObservabilityPlanner {
    ObservabilityPlanner::new(PlannerConfig {
        rho: PlannerConfig::grid(0.0, 80.0, step).unwrap(),
        radius: vec![10.0],
        horizon: Horizon::Orbits(1.0),
        start: PlannerStart::OnCircle { angles: vec![-FRAC_PI_2] },
        ..PlannerConfig::paper()
    })
    .unwrap()
}

fn fig3_input(control: &ControlConfig) -> AgentView<'_> {
    AgentView {
        time: 0.0,
        t_opt: 50.0,
        decision: 0,
        episode_key: 0,
        states: &[],
        estimate: &FIG3_OMEGA,
        filter: None,
        model: AnyFlow::Rankine(RankineVortex),
        dynamics: DynamicsConfig::default(),
        control,
        action: ActionBounds::default(),
        gramian: GramianConfig::default(),
    }
}

/// The paper's Fig. 3 setting (vehicle on the circle, known flow Ω = (30, 0.7, 0.6),
/// R = 10, one orbit, ε = 20 %): the planner's ρ* is in [25, 40] (the paper: 35).
#[test]
fn fig3_setting_choice_is_between_25_and_40() {
    let control = ControlConfig::default();
    let plan = fig3_planner(1.0).plan(&fig3_input(&control)).unwrap();
    assert!(!plan.fallback);
    let star = plan.rho();
    eprintln!("fig3 through the planner: rho* = {star}, xi* = {:.4e}", plan.best().metrics.xi);
    assert!((25.0..=40.0).contains(&star), "rho* = {star}");
    // Inside r_max − R the gramian is singular (μ unobservable): skipped, never chosen.
    for c in plan.candidates.iter().filter(|c| c.rho + c.radius < 30.0) {
        assert!(c.metrics.singular && c.score == f64::INFINITY, "rho = {}: {:?}", c.rho, c.metrics);
    }
    // One orbit of R = 10 is integrated over round(2π·10 / 0.1) = 628 steps.
    assert!((plan.best().horizon - 62.8).abs() < 1e-9);
}

/// The planner's on-circle analysis is env_core's Fig. 3 system, bit for bit.
#[test]
fn on_circle_plan_equals_env_core_on_circle_sweep() {
    let control = ControlConfig::default();
    let plan = fig3_planner(4.0).plan(&fig3_input(&control)).unwrap();
    let rhos: Vec<f64> = plan.candidates.iter().map(|c| c.rho).collect();
    let cfg = GramianConfig { horizon: 2.0 * PI * 10.0, ..Default::default() };
    let direct = sweep_with(
        &rhos,
        |&rho| {
            ClosedLoopSystem::on_circle(
                AnyFlow::Rankine(RankineVortex),
                &FIG3_OMEGA,
                &FormationConfig { rho, radius: 10.0, ..Default::default() },
                DynamicsConfig::default(),
                &[-FRAC_PI_2],
                ControlFlow::Estimate,
            )
        },
        &cfg,
    );
    for (c, d) in plan.candidates.iter().zip(direct) {
        assert_eq!(c.metrics, d.unwrap().metrics, "rho = {}", c.rho);
    }
}

fn paper_env(truth: [f64; 3]) -> Env {
    let cfg = EnvConfig {
        truth: TruthConfig::Fixed { flow: FlowConfig::rankine(truth[0], truth[1], truth[2]) },
        ..EnvConfig::paper()
    };
    Env::new(cfg).unwrap()
}

fn plan_after_reset(env: &mut Env, seed: u64, planner: &ObservabilityPlanner) -> Plan {
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(seed), &mut obs).unwrap();
    planner.plan(&env.agent_view()).unwrap()
}

/// Two episodes that differ only in the true flow (same seed: same start, same initial
/// estimate) get the same plan: the planner cannot see the truth.
#[test]
fn plan_does_not_depend_on_the_truth() {
    let planner = ObservabilityPlanner::paper();
    let mut a = paper_env([30.0, 0.5, 0.8]);
    let mut b = paper_env([60.0, 0.3, 0.4]);
    let pa = plan_after_reset(&mut a, 11, &planner);
    let pb = plan_after_reset(&mut b, 11, &planner);
    assert_ne!(a.info().truth, b.info().truth);
    assert_eq!(a.agent_view().estimate, b.agent_view().estimate);
    assert_eq!(pa, pb);
    assert_eq!(pa.candidates.len(), 41);
}

/// The plan is a pure function of the view: the same on 1 and 2 threads and when repeated.
#[test]
fn plan_is_identical_for_any_thread_count() {
    let planner = ObservabilityPlanner::paper();
    let mut env = paper_env([30.0, 0.5, 0.8]);
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(Some(5), &mut obs).unwrap();
    env.step(&[-0.25, -0.714_285_714_285_714_3], &mut obs).unwrap(); // ρ = 30, R = 10
    let view = env.agent_view();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let p1 = one.install(|| planner.plan(&view).unwrap());
    let p2 = two.install(|| planner.plan(&view).unwrap());
    let p3 = planner.plan(&view).unwrap();
    assert_eq!(p1, p2);
    assert_eq!(p1, p3);
    // The estimate after 50 s of data differs from the random initial draw.
    assert_eq!(p1.estimate, view.estimate);
    assert_eq!(p1.time, 50.0);
}

/// Every metric's choice is the best of its own values among the non-singular candidates.
#[test]
fn each_metric_chooses_its_own_optimum() {
    let control = ControlConfig::default();
    let input = fig3_input(&control);
    let mut choices = Vec::new();
    for metric in [Metric::Xi, Metric::Condition, Metric::Trace, Metric::Det, Metric::SigmaMax] {
        let planner =
            ObservabilityPlanner::new(PlannerConfig { metric, ..fig3_planner(1.0).config().clone() })
                .unwrap();
        let plan = planner.plan(&input).unwrap();
        let usable: Vec<_> = plan.candidates.iter().filter(|c| !c.metrics.singular).collect();
        assert!(!usable.is_empty());
        let best = usable.iter().map(|c| metric.value(&c.metrics)).fold(
            if metric.minimised() { f64::INFINITY } else { f64::NEG_INFINITY },
            |a, b| {
                if metric.minimised() { a.min(b) } else { a.max(b) }
            },
        );
        assert_eq!(metric.value(&plan.best().metrics), best, "{metric:?}");
        assert!(!plan.best().metrics.singular);
        eprintln!("metric {}: rho* = {}", metric.name(), plan.rho());
        choices.push(plan.rho());
    }
    // The metric matters: here ξ and λ pick 33, the trace and σ_max 31, the determinant 34.
    assert!(choices.iter().any(|&c| c != choices[0]), "{choices:?}");
    assert_eq!(Metric::from_name("sigma_max").unwrap(), Metric::SigmaMax);
    assert_eq!(Metric::from_name("nope").unwrap_err().field(), Some("planner.metric"));
}

/// An estimate r̂_max = 100 puts every candidate circle (ρ + R ≤ 90) inside the estimated
/// core: every gramian is singular and the fallback picks the largest σ_max.
#[test]
fn all_singular_falls_back_to_the_largest_sigma_max() {
    let estimate = [100.0, 0.5, 0.8];
    let control = ControlConfig::default();
    let states = StartConfig::Cluster { centre: [0.0, 70.0], spread: 10.0 }
        .sample(5, &mut <env_core::Rng as rand::SeedableRng>::seed_from_u64(3));
    let input = AgentView { states: &states, estimate: &estimate, ..fig3_input(&control) };
    let plan = ObservabilityPlanner::paper().plan(&input).unwrap();
    assert!(plan.candidates.iter().all(|c| c.metrics.singular), "{:?}", plan.curve().xi);
    assert!(plan.fallback);
    let top = plan.candidates.iter().map(|c| c.metrics.sigma_max).fold(0.0, f64::max);
    assert_eq!(plan.best().metrics.sigma_max, top);
    assert!(plan.curve().xi.iter().all(Option::is_none));
    eprintln!("fallback: rho = {}", plan.rho());
    // The same input with a plausible estimate has usable candidates and no fallback.
    let estimate = [30.0, 0.5, 0.8];
    let plan = ObservabilityPlanner::paper().plan(&AgentView { estimate: &estimate, ..input }).unwrap();
    assert!(!plan.fallback && !plan.best().metrics.singular);
}

/// An estimate at the edge of the prior box, v̂_max = 1 (not a moderate flow), still plans.
#[test]
fn estimate_at_unit_flow_speed_still_plans() {
    let estimate = [30.0, 1.0, 0.8];
    let control = ControlConfig::default();
    let states = StartConfig::Cluster { centre: [0.0, 70.0], spread: 10.0 }
        .sample(5, &mut <env_core::Rng as rand::SeedableRng>::seed_from_u64(4));
    let input = AgentView { states: &states, estimate: &estimate, ..fig3_input(&control) };
    let config = PlannerConfig { rho: vec![20.0, 40.0, 60.0], ..PlannerConfig::paper() };
    let plan = ObservabilityPlanner::new(config).unwrap().plan(&input).unwrap();
    assert_eq!(plan.candidates.len(), 3);
    assert!(plan.candidates.iter().all(|c| c.metrics.sigma_max.is_finite() && c.metrics.sigma_max > 0.0));
}

/// Candidates over several radii, ordered radius-major; the orbit horizon follows R.
#[test]
fn radius_candidates_and_orbit_horizons() {
    let control = ControlConfig::default();
    let config = PlannerConfig {
        rho: vec![30.0, 40.0],
        radius: vec![5.0, 20.0],
        ..fig3_planner(1.0).config().clone()
    };
    assert_eq!(config.candidates(), vec![(30.0, 5.0), (40.0, 5.0), (30.0, 20.0), (40.0, 20.0)]);
    let plan = ObservabilityPlanner::new(config).unwrap().plan(&fig3_input(&control)).unwrap();
    let h: Vec<f64> = plan.candidates.iter().map(|c| c.horizon).collect();
    assert!((h[0] - 31.4).abs() < 1e-9 && (h[1] - 31.4).abs() < 1e-9, "{h:?}");
    assert!((h[2] - 125.7).abs() < 1e-9 && (h[3] - 125.7).abs() < 1e-9, "{h:?}");
    let curve = plan.curve();
    assert_eq!(curve.radius, vec![5.0, 5.0, 20.0, 20.0]);
    assert_eq!(curve.rho, vec![30.0, 40.0, 30.0, 40.0]);
}

/// Bad settings and inputs are named errors, not panics.
#[test]
fn bad_settings_are_named_errors() {
    let field = |c: PlannerConfig| ObservabilityPlanner::new(c).unwrap_err().field().map(String::from);
    let p = PlannerConfig::paper;
    assert_eq!(field(PlannerConfig { rho: vec![], ..p() }).as_deref(), Some("planner.rho"));
    assert_eq!(field(PlannerConfig { rho: vec![1.0, -2.0], ..p() }).as_deref(), Some("planner.rho[1]"));
    assert_eq!(field(PlannerConfig { radius: vec![f64::NAN], ..p() }).as_deref(), Some("planner.radius[0]"));
    assert_eq!(field(PlannerConfig { radius: vec![], ..p() }).as_deref(), Some("planner.radius"));
    assert_eq!(
        field(PlannerConfig { horizon: Horizon::Seconds(0.0), ..p() }).as_deref(),
        Some("planner.horizon.seconds")
    );
    assert_eq!(
        field(PlannerConfig { horizon: Horizon::Orbits(f64::INFINITY), ..p() }).as_deref(),
        Some("planner.horizon.orbits")
    );
    assert_eq!(
        field(PlannerConfig { eps_fraction: Some(-0.1), ..p() }).as_deref(),
        Some("planner.eps_fraction")
    );
    assert_eq!(
        field(PlannerConfig { start: PlannerStart::OnCircle { angles: vec![] }, ..p() }).as_deref(),
        Some("planner.start.on_circle.angles")
    );
    assert!(PlannerConfig::grid(0.0, 1.0, 0.0).is_err());
    assert_eq!(PlannerConfig::grid(0.0, 80.0, 2.0).unwrap(), PlannerConfig::paper().rho);

    // At plan time: candidates outside the action bounds, a bad estimate, a bad T_opt.
    let control = ControlConfig::default();
    let states = [env_core::vehicle::VehicleState::new(0.0, 70.0, 0.0)];
    let input = AgentView { states: &states, ..fig3_input(&control) };
    let wide = ObservabilityPlanner::new(PlannerConfig { rho: vec![10.0, 90.0], ..p() }).unwrap();
    assert_eq!(wide.plan(&input).unwrap_err().field(), Some("planner.rho[1]"));
    let big = ObservabilityPlanner::new(PlannerConfig { radius: vec![50.0], ..p() }).unwrap();
    assert_eq!(big.plan(&input).unwrap_err().field(), Some("planner.radius[0]"));
    let bad = [f64::NAN, 0.5, 0.8];
    let e = ObservabilityPlanner::paper().plan(&AgentView { estimate: &bad, ..input }).unwrap_err();
    assert_eq!(e.field(), Some("estimate.r_max"));
    let e = ObservabilityPlanner::paper().plan(&AgentView { t_opt: 0.0, ..input }).unwrap_err();
    assert_eq!(e.field(), Some("t_opt"));
    // Informed flags for 5 vehicles but one state.
    let five = ControlConfig { informed: Some(vec![true; 5]), ..ControlConfig::default() };
    let e = ObservabilityPlanner::paper().plan(&AgentView { control: &five, ..input }).unwrap_err();
    assert_eq!(e.field(), Some("control.informed"), "{e}");
}

/// The planner as a policy in the environment: its action flies its plan's formation.
#[test]
fn planner_policy_flies_its_plan() {
    let mut env = Env::new(EnvConfig { t_final: 100.0, ..EnvConfig::paper() }).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    let mut planner = ObservabilityPlanner::paper();
    env.reset(Some(1), &mut obs).unwrap();
    planner.reset(Some(1));
    assert!(planner.last_plan().is_none());
    assert_eq!(planner.name(), "planner");
    for t in [0.0, 50.0] {
        let action = planner.act(&obs, &env.agent_view()).unwrap();
        let plan = planner.last_plan().unwrap().clone();
        assert_eq!(plan.time, t);
        assert_eq!(action, plan.action);
        env.step(&action, &mut obs).unwrap();
        // The action is rounded to f32 (the action space's dtype): within f32 steps of the plan.
        assert!(
            (env.info().rho - plan.rho()).abs() < 5e-6 && (env.info().radius - plan.radius()).abs() < 5e-6
        );
    }
    assert!(env.is_done());
}
