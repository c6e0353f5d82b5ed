//! The empirical observability gramian (21): against the analytic gramian of linear
//! systems, its symmetry and positivity on the closed loop, its settings, the parallel
//! sweep, and the paper's Fig. 3.

use env_core::Rng;
use env_core::closed_loop::{ClosedLoop, DynamicsConfig};
use env_core::config::{Validate, from_json_str, from_toml_str};
use env_core::flow::{AnyFlow, FlowConfig, RankineVortex};
use env_core::formation::{ControlConfig, Controller, FormationConfig, FormationControl, TurnDirection};
use env_core::gramian::{
    Centring, ClosedLoopSystem, ControlFlow, GramianConfig, GramianMetrics, PerturbedSystem, Sides,
    SystemRun, argmin_xi, empirical_gramian, sweep_formations, sweep_with,
};
use env_core::vehicle::VehicleState;
use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use std::f64::consts::{FRAC_PI_2, PI};

// ---------------------------------------------------------------------------------------
// A linear test system: ẋ = A x, y = C x, the "parameters" being the initial state x(0).
// Stepped with the exact transition matrix Φ = e^{A dt}, so the only discretisation error
// of the empirical gramian is the trapezoidal rule's.
// ---------------------------------------------------------------------------------------

struct Linear {
    /// e^{A dt}.
    phi: DMatrix<f64>,
    c: DMatrix<f64>,
    x0: Vec<f64>,
    dt: f64,
    /// Parameters must be ≥ this, entry-wise (to exercise one-sided differences).
    lower: f64,
}

struct LinearRun {
    phi: DMatrix<f64>,
    c: DMatrix<f64>,
    x: Vec<f64>,
    tmp: Vec<f64>,
}

impl SystemRun for LinearRun {
    fn output_into(&mut self, out: &mut [f64]) {
        for (r, o) in out.iter_mut().enumerate() {
            *o = (0..self.x.len()).map(|k| self.c[(r, k)] * self.x[k]).sum();
        }
    }
    fn step(&mut self) {
        for r in 0..self.x.len() {
            self.tmp[r] = (0..self.x.len()).map(|k| self.phi[(r, k)] * self.x[k]).sum();
        }
        std::mem::swap(&mut self.x, &mut self.tmp);
    }
}

impl PerturbedSystem for Linear {
    type Run = LinearRun;
    fn nominal(&self) -> &[f64] {
        &self.x0
    }
    fn output_dim(&self) -> usize {
        self.c.nrows()
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn admissible(&self, params: &[f64]) -> bool {
        params.iter().all(|p| p.is_finite() && *p >= self.lower)
    }
    fn start(&self, params: &[f64]) -> env_core::Result<LinearRun> {
        Ok(LinearRun {
            phi: self.phi.clone(),
            c: self.c.clone(),
            x: params.to_vec(),
            tmp: vec![0.0; params.len()],
        })
    }
}

/// Damped rotation `A = [[−a, w], [−w, −a]]`, `C = [1, 0]`:
/// `e^{At} = e^{−at} [[cos wt, sin wt], [−sin wt, cos wt]]`.
fn rotation_system(a: f64, w: f64, dt: f64, x0: Vec<f64>) -> Linear {
    let (e, (s, c)) = ((-a * dt).exp(), (w * dt).sin_cos());
    Linear {
        phi: DMatrix::from_row_slice(2, 2, &[e * c, e * s, -e * s, e * c]),
        c: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        x0,
        dt,
        lower: f64::NEG_INFINITY,
    }
}

/// Closed form of `∫₀ᵀ e^{Aᵀt} CᵀC e^{At} dt` for [`rotation_system`]: with
/// `C e^{At} = e^{−at} (cos wt, sin wt)`, the integrand is
/// `½ e^{−2at} [[1 + cos 2wt, sin 2wt], [sin 2wt, 1 − cos 2wt]]`;
/// `I₀ = ∫ e^{−2at}`, `I_c + i I_s = ∫ e^{zt} = (e^{zT} − 1) / z` with `z = −2a + 2iw`.
fn rotation_gramian(a: f64, w: f64, t: f64) -> DMatrix<f64> {
    let i0 = (1.0 - (-2.0 * a * t).exp()) / (2.0 * a);
    let (zr, zi) = (-2.0 * a, 2.0 * w);
    let m = (-2.0 * a * t).exp();
    let (pr, pi) = (m * (2.0 * w * t).cos() - 1.0, m * (2.0 * w * t).sin());
    let den = zr * zr + zi * zi;
    let (ic, is) = ((pr * zr + pi * zi) / den, (pi * zr - pr * zi) / den);
    DMatrix::from_row_slice(2, 2, &[0.5 * (i0 + ic), 0.5 * is, 0.5 * is, 0.5 * (i0 - ic)])
}

fn max_abs(m: &DMatrix<f64>) -> f64 {
    m.iter().fold(0.0_f64, |a, x| a.max(x.abs()))
}

fn cfg(horizon: f64) -> GramianConfig {
    GramianConfig { horizon, ..Default::default() }
}

#[test]
fn linear_rotation_equals_analytic_gramian_within_the_trapezoid_error() {
    let (a, w, t) = (0.1, 1.0, 10.0);
    let exact = rotation_gramian(a, w, t);
    let mut errors = Vec::new();
    for h in [0.1, 0.05, 0.025] {
        let g = empirical_gramian(&rotation_system(a, w, h, vec![1.0, -2.0]), &cfg(t)).unwrap();
        assert_eq!(g.steps, (t / h).round() as usize);
        assert_eq!(g.runs, 4, "central differences need 2M runs, no nominal");
        assert!((g.w.clone() - g.w.transpose()).norm() == 0.0);
        // Composite trapezoid: |error| ≤ T h² / 12 · max |f''|. Every entry of the integrand
        // is ½ (e^{−2at} ± Re or Im e^{zt}), so |f''| ≤ ½ ((2a)² + |z|²) = 4a² + 2w².
        let bound = t * h * h / 12.0 * (4.0 * a * a + 2.0 * w * w);
        let err = max_abs(&(g.w - &exact));
        assert!(err <= bound, "h = {h}: error {err:.3e} above the trapezoid bound {bound:.3e}");
        eprintln!("rotation h = {h}: max error {err:.3e}, trapezoid bound {bound:.3e}");
        errors.push(err);
    }
    // Second order: halving h divides the error by ~4 (a rectangle rule, or a wrong weight on
    // the first or last sample, would give ~2).
    for pair in errors.windows(2) {
        let ratio = pair[0] / pair[1];
        assert!((3.6..4.4).contains(&ratio), "convergence ratio {ratio} (errors {errors:?})");
    }
}

/// `A = V Λ V⁻¹` with real eigenvalues, `C` 2 × 3: closed-form gramian
/// `V⁻ᵀ [ (VᵀCᵀCV)_kl (e^{(λ_k+λ_l)T} − 1)/(λ_k+λ_l) ] V⁻¹`.
#[test]
fn linear_diagonalisable_matches_euler_maclaurin_to_fourth_order() {
    let lambda = [-0.3, -0.1, 0.05];
    let v = DMatrix::from_row_slice(3, 3, &[1.0, 0.4, -0.2, 0.3, 1.0, 0.5, -0.6, 0.2, 1.0]);
    let vinv = v.clone().try_inverse().unwrap();
    let c = DMatrix::from_row_slice(2, 3, &[1.0, -0.5, 0.2, 0.0, 0.7, 1.0]);
    let expm = |t: f64| {
        &v * DMatrix::from_diagonal(&DVector::from_iterator(3, lambda.iter().map(|l| (l * t).exp()))) * &vinv
    };
    let a = &v * DMatrix::from_diagonal(&DVector::from_row_slice(&lambda)) * &vinv;
    let (t, h) = (20.0, 0.1);
    let hmat = v.transpose() * c.transpose() * &c * &v;
    let inner = DMatrix::from_fn(3, 3, |k, l| {
        let s = lambda[k] + lambda[l];
        hmat[(k, l)] * ((s * t).exp() - 1.0) / s
    });
    let exact = vinv.transpose() * inner * &vinv;
    let sys =
        Linear { phi: expm(h), c: c.clone(), x0: vec![0.5, 2.0, -1.0], dt: h, lower: f64::NEG_INFINITY };
    let g = empirical_gramian(&sys, &cfg(t)).unwrap();
    // Euler-Maclaurin: trapezoid − integral = h²/12 [F'(T) − F'(0)] − h⁴/720 [F'''(T) − F'''(0)] + O(h⁶),
    // with F(t) = e^{Aᵀt} CᵀC e^{At} and F⁽ᵏ⁾ = Σ_j binom(k, j) (Aᵀ)ʲ F A^{k−j}.
    let f_at = |t: f64| expm(t).transpose() * c.transpose() * &c * expm(t);
    let d1 = |f: &DMatrix<f64>| a.transpose() * f + f * &a;
    let d3 = |f: &DMatrix<f64>| d1(&d1(&d1(f)));
    let (f0, ft) = (f_at(0.0), f_at(t));
    let h2 = (d1(&ft) - d1(&f0)) * (h * h / 12.0);
    let h4 = (d3(&ft) - d3(&f0)) * (h.powi(4) / 720.0);
    let raw = max_abs(&(g.w.clone() - &exact));
    let residual = max_abs(&(g.w.clone() - &exact - &h2));
    eprintln!(
        "diagonalisable: raw error {raw:.3e}, after the h² term {residual:.3e}, h⁴ term {:.3e}",
        max_abs(&h4)
    );
    assert!(
        raw > 10.0 * residual,
        "the h² term must explain the error: raw {raw:.3e}, residual {residual:.3e}"
    );
    assert!(
        residual <= 2.0 * max_abs(&h4) + 1e-12 * max_abs(&exact),
        "residual {residual:.3e} beyond the h⁴ term {:.3e}",
        max_abs(&h4)
    );
    // Exactness in the parameters: another nominal point and ε give the same W.
    let other = Linear { x0: vec![-3.0, 0.1, 7.0], ..sys };
    let g2 = empirical_gramian(&other, &GramianConfig { eps_fraction: 0.9, ..cfg(t) }).unwrap();
    assert!(max_abs(&(g2.w - &g.w)) < 1e-11 * max_abs(&g.w));
    // The nominal-centred (emgr) form agrees for a linear response.
    let g3 = empirical_gramian(&other, &GramianConfig { centring: Centring::Nominal, ..cfg(t) }).unwrap();
    assert_eq!(g3.runs, 7);
    assert!(max_abs(&(g3.w - &g.w)) < 1e-11 * max_abs(&g.w));
}

#[test]
fn parameter_at_zero_uses_the_floor_and_a_one_sided_difference() {
    let (a, w, t) = (0.1, 1.0, 10.0);
    let mut sys = rotation_system(a, w, 0.05, vec![0.0, 1.0]);
    sys.lower = 0.0;
    let cfg = GramianConfig { eps_floor: 1e-2, ..cfg(t) };
    let g = empirical_gramian(&sys, &cfg).unwrap();
    assert_eq!(g.eps, vec![1e-2, 0.2]);
    assert_eq!(g.sides, vec![Sides::PlusOnly, Sides::Both]);
    assert_eq!(g.runs, 4, "3 perturbed + the nominal");
    let central = empirical_gramian(&rotation_system(a, w, 0.05, vec![0.0, 1.0]), &cfg).unwrap();
    assert!(max_abs(&(g.w.clone() - &central.w)) < 1e-10 * max_abs(&central.w));
    let nominal = empirical_gramian(&sys, &GramianConfig { centring: Centring::Nominal, ..cfg }).unwrap();
    assert!(max_abs(&(nominal.w - &central.w)) < 1e-10 * max_abs(&central.w));
    // Both sides out of the domain: an error naming the parameter.
    sys.lower = 0.5;
    sys.x0 = vec![0.5, 1.0];
    let cfg = GramianConfig { eps_fraction: 2.0, ..cfg };
    assert!(empirical_gramian(&sys, &cfg).is_ok(), "0.5 + 1 is admissible");
    sys.lower = 0.5;
    struct Boxed(Linear);
    impl PerturbedSystem for Boxed {
        type Run = LinearRun;
        fn nominal(&self) -> &[f64] {
            self.0.nominal()
        }
        fn output_dim(&self) -> usize {
            self.0.output_dim()
        }
        fn dt(&self) -> f64 {
            self.0.dt
        }
        fn admissible(&self, p: &[f64]) -> bool {
            p.iter().all(|x| (0.4..=0.6).contains(x) || *x == 1.0)
        }
        fn param_name(&self, i: usize) -> String {
            ["first", "second"][i].into()
        }
        fn start(&self, p: &[f64]) -> env_core::Result<LinearRun> {
            self.0.start(p)
        }
    }
    let err =
        empirical_gramian(&Boxed(sys), &GramianConfig { eps_fraction: 2.0, ..GramianConfig::default() })
            .unwrap_err();
    assert_eq!(err.field(), Some("first"), "{err}");
}

// ---------------------------------------------------------------------------------------
// The closed loop.
// ---------------------------------------------------------------------------------------

fn mission_loop(n: usize, seed: u64, estimate: [f64; 3]) -> ClosedLoop<AnyFlow> {
    let mut rng = Rng::seed_from_u64(seed);
    let states: Vec<VehicleState> = (0..n)
        .map(|_| {
            VehicleState::new(
                rng.random_range(-5.0..5.0),
                60.0 + rng.random_range(-5.0..5.0),
                rng.random_range(-PI..PI),
            )
        })
        .collect();
    let control = FormationControl::new(&FormationConfig { rho: 30.0, ..Default::default() }, n).unwrap();
    let truth = FlowConfig::rankine(30.0, 0.5, 0.8);
    ClosedLoop::new(
        truth.model(),
        truth.omega(),
        estimate.to_vec(),
        control,
        DynamicsConfig::default(),
        states,
    )
    .unwrap()
}

#[test]
fn closed_loop_gramian_is_symmetric_psd_and_its_metrics_are_consistent() {
    let sim = mission_loop(3, 5, [30.0, 0.5, 0.8]);
    let mut rng = Rng::seed_from_u64(9);
    for centring in [Centring::Central, Centring::Nominal] {
        for control in [ControlFlow::Estimate, ControlFlow::Perturbed] {
            let sys = ClosedLoopSystem::from_loop(&sim, sim.truth(), control).unwrap();
            let g = empirical_gramian(&sys, &GramianConfig { centring, control, ..cfg(50.0) }).unwrap();
            let w = &g.w;
            assert_eq!(w.shape(), (3, 3));
            assert_eq!(g.steps, 500);
            assert_eq!(g.eps, vec![6.0, 0.1, 0.16000000000000003]);
            for i in 0..3 {
                for j in 0..3 {
                    assert_eq!(w[(i, j)], w[(j, i)]);
                }
                assert!(w[(i, i)] > 0.0);
            }
            for _ in 0..200 {
                let x = DVector::from_fn(3, |_, _| rng.random_range(-1.0..1.0));
                let q = (x.transpose() * w * &x)[(0, 0)];
                assert!(q >= -1e-12 * w.norm(), "xᵀWx = {q} for x = {x}");
            }
            let m = g.metrics;
            let eig = nalgebra::SymmetricEigen::new(w.clone()).eigenvalues;
            assert!(eig.iter().all(|&e| e > -1e-12 * m.sigma_max), "{eig}");
            assert!((m.trace - eig.sum()).abs() < 1e-9 * m.trace);
            assert!(
                (m.det - w.determinant()).abs() <= 1e-6 * m.det.abs().max(1e-300),
                "{} {}",
                m.det,
                w.determinant()
            );
            assert!(!m.singular && m.xi.is_finite());
            assert!((m.xi * m.sigma_min - 1.0).abs() < 1e-12);
            assert!((m.condition - m.sigma_max / m.sigma_min).abs() < 1e-9 * m.condition);
            assert!(m.sigma_min <= m.sigma_max);
        }
    }
}

#[test]
fn perturbed_runs_keep_the_estimate_unless_told_otherwise() {
    // Estimate far from the truth: the control flow setting must change the gramian.
    let sim = mission_loop(2, 6, [50.0, 0.3, 0.4]);
    let est = ClosedLoopSystem::from_loop(&sim, sim.truth(), ControlFlow::Estimate).unwrap();
    let per = ClosedLoopSystem::from_loop(&sim, sim.truth(), ControlFlow::Perturbed).unwrap();
    let p = [36.0, 0.5, 0.8];
    assert_eq!(est.start(&p).unwrap().estimate(), &[50.0, 0.3, 0.4]);
    assert_eq!(est.start(&p).unwrap().truth(), &p);
    assert_eq!(per.start(&p).unwrap().estimate(), &p);
    let a = empirical_gramian(&est, &cfg(30.0)).unwrap();
    let b = empirical_gramian(&per, &cfg(30.0)).unwrap();
    assert!(max_abs(&(a.w.clone() - &b.w)) > 1e-3 * max_abs(&a.w));
    // About the estimate (what the planner does): the nominal is the estimate.
    let plan = ClosedLoopSystem::from_loop(&sim, sim.estimate(), ControlFlow::Estimate).unwrap();
    assert_eq!(plan.nominal(), &[50.0, 0.3, 0.4]);
    assert_eq!(plan.output_dim(), 4);
    assert_eq!(plan.param_name(2), "mu");
    assert!(!plan.admissible(&[-1.0, 0.3, 0.4]));
}

#[test]
fn nominal_centring_differs_where_outputs_are_nearly_collinear() {
    // One vehicle circling entirely outside r_max: r_max and v_max enter the flow only through
    // v_max r_max^μ, so their sensitivities are collinear to first order; the two centrings
    // then disagree by orders of magnitude in σ_min (DESIGN.md), while agreeing on σ_max.
    let sys = fig3_system(60.0);
    let c = empirical_gramian(&sys, &fig3_cfg(0.2)).unwrap().metrics;
    let n = empirical_gramian(&sys, &GramianConfig { centring: Centring::Nominal, ..fig3_cfg(0.2) })
        .unwrap()
        .metrics;
    assert!((c.sigma_max / n.sigma_max - 1.0).abs() < 0.1, "{c:?} {n:?}");
    assert!(n.sigma_min > 100.0 * c.sigma_min, "central {:.3e}, nominal {:.3e}", c.sigma_min, n.sigma_min);
}

#[test]
fn sweep_equals_one_by_one_and_names_bad_candidates() {
    let sim = mission_loop(3, 7, [30.0, 0.5, 0.8]);
    let sys = ClosedLoopSystem::from_loop(&sim, sim.estimate(), ControlFlow::Estimate).unwrap();
    let candidates: Vec<(f64, f64)> =
        (0..8).map(|k| (10.0 + 5.0 * k as f64, 10.0)).chain([(30.0, 0.0)]).collect();
    let cfg = cfg(20.0);
    let results = sweep_formations(&sys, &candidates, &cfg);
    assert_eq!(results.len(), candidates.len());
    for (k, (&(rho, radius), r)) in candidates.iter().zip(&results).enumerate() {
        if radius == 0.0 {
            let err = r.as_ref().unwrap_err();
            assert_eq!(err.field(), Some(format!("candidates[{k}].radius").as_str()), "{err}");
            continue;
        }
        let mut one = sys.clone();
        one.set_formation(rho, radius).unwrap();
        let g = empirical_gramian(&one, &cfg).unwrap();
        assert_eq!(r.as_ref().unwrap().w, g.w, "candidate {k}: parallel and serial differ");
    }
    // The candidates differ: the sweep really changes the formation.
    let w0 = &results[0].as_ref().unwrap().w;
    assert!(results[1..8].iter().all(|r| r.as_ref().unwrap().w != *w0));
}

#[test]
fn metrics_of_singular_and_degenerate_matrices() {
    let m = GramianMetrics::from_matrix(&DMatrix::from_row_slice(2, 2, &[4.0, 0.0, 0.0, 0.0])).unwrap();
    assert!(m.singular && m.xi == f64::INFINITY && m.condition == f64::INFINITY);
    assert_eq!((m.sigma_min, m.sigma_max, m.trace, m.det), (0.0, 4.0, 4.0, 0.0));
    // Round-off below zero is clamped.
    let m =
        GramianMetrics::from_matrix(&DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0 - 1e-17])).unwrap();
    assert!(m.sigma_min >= 0.0 && m.singular);
    let m = GramianMetrics::from_matrix(&DMatrix::zeros(3, 3)).unwrap();
    assert!(m.singular && m.xi.is_infinite());
    let m = GramianMetrics::from_matrix(&DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 2.0])).unwrap();
    assert!((m.sigma_min - 1.0).abs() < 1e-14 && (m.sigma_max - 3.0).abs() < 1e-14);
    assert!((m.xi - 1.0).abs() < 1e-14 && (m.condition - 3.0).abs() < 1e-13 && (m.det - 3.0).abs() < 1e-13);
    assert!(GramianMetrics::from_matrix(&DMatrix::from_element(2, 2, f64::NAN)).is_err());
    assert!(GramianMetrics::from_matrix(&DMatrix::zeros(2, 3)).is_err());
    assert_eq!(argmin_xi([f64::INFINITY, 3.0, f64::NAN, 2.0, 2.0, 5.0]), Some(3));
    assert_eq!(argmin_xi([f64::INFINITY, f64::NAN]), None);
}

#[test]
fn config_defaults_and_named_errors() {
    let d = GramianConfig::default();
    assert_eq!((d.horizon, d.eps_fraction, d.eps_floor), (50.0, 0.2, 1e-3));
    assert_eq!((d.centring, d.control), (Centring::Central, ControlFlow::Estimate));
    assert_eq!(from_toml_str::<GramianConfig>("").unwrap(), d);
    let parsed: GramianConfig =
        from_toml_str("horizon = 62.5\ncentring = \"nominal\"\ncontrol = \"perturbed\"").unwrap();
    assert_eq!(
        (parsed.horizon, parsed.centring, parsed.control),
        (62.5, Centring::Nominal, ControlFlow::Perturbed)
    );
    assert!(from_json_str::<GramianConfig>(r#"{"eps": 0.1}"#).unwrap_err().to_string().contains("eps"));
    for (field, bad) in [
        ("eps_fraction", GramianConfig { eps_fraction: 0.0, ..d }),
        ("eps_fraction", GramianConfig { eps_fraction: f64::NAN, ..d }),
        ("eps_fraction", GramianConfig { eps_fraction: f64::INFINITY, ..d }),
        ("eps_floor", GramianConfig { eps_floor: -1.0, ..d }),
        ("horizon", GramianConfig { horizon: 0.0, ..d }),
        ("horizon", GramianConfig { horizon: f64::NAN, ..d }),
    ] {
        assert_eq!(bad.validate().unwrap_err().field(), Some(field));
        let err = empirical_gramian(&rotation_system(0.1, 1.0, 0.1, vec![1.0, 1.0]), &bad).unwrap_err();
        assert_eq!(err.field(), Some(format!("gramian.{field}").as_str()));
    }
    // A horizon shorter than dt still integrates one step.
    let g = empirical_gramian(&rotation_system(0.1, 1.0, 0.1, vec![1.0, 1.0]), &cfg(0.01)).unwrap();
    assert_eq!((g.steps, g.horizon), (1, 0.1));
}

// ---------------------------------------------------------------------------------------
// Fig. 3: Ω = (30, 0.7, 0.6), R = 10, one vehicle started on the circle of centre (0, ρ) at
// polar angle −π/2 about it (the point nearest the vortex centre), Theorem 2 (one vehicle:
// Theorem 1) with K = 0.1, counter-clockwise, estimate = truth, horizon one orbit 2πR
// (= 62.83…, integrated over round(2πR / dt) = 628 steps of dt = 0.1), ε = 20 %.
// ---------------------------------------------------------------------------------------

fn fig3_system(rho: f64) -> ClosedLoopSystem<AnyFlow> {
    let formation = FormationConfig {
        rho,
        radius: 10.0,
        control: ControlConfig {
            gain: 0.1,
            direction: TurnDirection::CounterClockwise,
            controller: Controller::Theorem2,
            informed: None,
        },
    };
    ClosedLoopSystem::on_circle(
        AnyFlow::Rankine(RankineVortex),
        &[30.0, 0.7, 0.6],
        &formation,
        DynamicsConfig::default(),
        &[-FRAC_PI_2],
        ControlFlow::Estimate,
    )
    .unwrap()
}

fn fig3_cfg(eps: f64) -> GramianConfig {
    GramianConfig { horizon: 2.0 * PI * 10.0, eps_fraction: eps, ..Default::default() }
}

#[test]
fn fig3_starts_on_the_circle() {
    let sys = fig3_system(35.0);
    let s = sys.template().states()[0];
    assert!((s.x - 0.0).abs() < 1e-12 && (s.y - 25.0).abs() < 1e-12);
    let c = sys.template().centres()[0];
    assert!((c - env_core::flow::Vec2::new(0.0, 35.0)).norm() < 1e-9, "centre {c}");
    let g = empirical_gramian(&sys, &fig3_cfg(0.2)).unwrap();
    assert_eq!(g.steps, 628);
    assert!((g.horizon - 62.8).abs() < 1e-9);
    assert_eq!(g.eps, vec![6.0, 0.7 * 0.2, 0.6 * 0.2]);
}

#[test]
fn fig3_unobservability_versus_rho() {
    let rhos: Vec<f64> = (0..=80).map(f64::from).collect();
    let xi: Vec<f64> = sweep_with(&rhos, |&rho| Ok(fig3_system(rho)), &fig3_cfg(0.2))
        .into_iter()
        .map(|r| r.unwrap().metrics.xi)
        .collect();
    // Inside r_max (ρ + R < r_max) the flow does not depend on μ: exact zero row, ξ = +∞.
    for (rho, &x) in xi.iter().enumerate().take(20) {
        assert_eq!(x, f64::INFINITY, "rho = {rho}: xi = {x}");
    }
    let star = argmin_xi(xi.iter().copied()).expect("some finite xi");
    let min = xi[star];
    assert!((25..=40).contains(&star), "rho* = {star}, xi = {xi:?}");
    assert!(min.is_finite() && min > 0.0);
    for (rho, &x) in xi.iter().enumerate().skip(50) {
        assert!(x >= 100.0 * min, "rho = {rho}: xi = {x:.3e} vs min {min:.3e} at {star}");
    }
    eprintln!("fig3: rho* = {star}, xi* = {min:.4e}");
}
