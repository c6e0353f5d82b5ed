//! The recursive Bayesian grid filter, eqs. (23)-(25).
//!
//! `cargo test --release -p env_core --test filter`

mod common;
use common::OpaqueRankine;
use env_core::config::{ClosedLoopConfig, StartConfig, from_json_str, from_toml_str};
use env_core::error::Error;
use env_core::filter::{FilterConfig, FilterPath, GridAxis, GridFilter, GridSpec};
use env_core::flow::{FlowConfig, FlowModel, FlowSample, Mat2, ParamSpec, RankineVortex, Vec2};
use env_core::formation::FormationConfig;
use env_core::{Result, Rng};
use rand::{RngExt, SeedableRng};
use std::f64::consts::PI;

/// A standard normal draw (Box–Muller; one of the pair is used, the stream stays simple
/// and reproducible without another dependency).
fn normal(rng: &mut Rng) -> f64 {
    let u1 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

/// A uniform flow `f = (u, w)`: no amplitude parameter.
#[derive(Debug, Clone, Copy)]
struct Uniform;

const UNIFORM_SPECS: [ParamSpec; 2] = [
    ParamSpec {
        name: "u",
        unit: "length / time",
        description: "east",
        min: -1.0,
        max: 1.0,
        min_open: false,
        max_open: false,
    },
    ParamSpec {
        name: "w",
        unit: "length / time",
        description: "north",
        min: -1.0,
        max: 1.0,
        min_open: false,
        max_open: false,
    },
];

impl FlowModel for Uniform {
    fn name(&self) -> &'static str {
        "uniform"
    }
    fn params(&self) -> &'static [ParamSpec] {
        &UNIFORM_SPECS
    }
    fn velocity(&self, omega: &[f64], _r: Vec2) -> Vec2 {
        Vec2::new(omega[0], omega[1])
    }
    fn sample(&self, omega: &[f64], r: Vec2) -> FlowSample {
        FlowSample { velocity: self.velocity(omega, r), jacobian: Mat2::zeros() }
    }
    fn max_speed(&self, omega: &[f64]) -> f64 {
        omega[0].hypot(omega[1])
    }
}

/// A uniform flow restricted to moderate speeds, `u² + w² < 1`: a domain that is not a box.
#[derive(Debug, Clone, Copy)]
struct ModerateUniform;

impl FlowModel for ModerateUniform {
    fn name(&self) -> &'static str {
        "moderate_uniform"
    }
    fn params(&self) -> &'static [ParamSpec] {
        &UNIFORM_SPECS
    }
    fn velocity(&self, omega: &[f64], r: Vec2) -> Vec2 {
        Uniform.velocity(omega, r)
    }
    fn sample(&self, omega: &[f64], r: Vec2) -> FlowSample {
        Uniform.sample(omega, r)
    }
    fn max_speed(&self, omega: &[f64]) -> f64 {
        Uniform.max_speed(omega)
    }
    fn validate(&self, omega: &[f64]) -> Result<()> {
        if omega.len() == 2 && omega[0].hypot(omega[1]) < 1.0 {
            Ok(())
        } else {
            Err(Error::config("omega", format!("{omega:?}"), "u² + w² < 1"))
        }
    }
}

fn config(axes: Vec<GridAxis>, sigma: f64, path: FilterPath) -> FilterConfig {
    FilterConfig { grid: GridSpec { axes }, sigma: [sigma, sigma], path }
}

/// The small grid of the agreement tests, 12 × 11 × 10 (r_max, v_max, μ).
fn small_axes() -> Vec<GridAxis> {
    vec![GridAxis::new(8.0, 52.0, 12), GridAxis::new(0.1, 1.0, 11), GridAxis::new(0.1, 1.0, 10)]
}

/// Three vehicles moving on circles of radius 15 centred 25 from the vortex centre (radii
/// from 10 to 40: they cross r_max = 30 every lap), measuring the truth with noise σ.
struct Circles {
    t: f64,
    positions: Vec<Vec2>,
    measurements: Vec<f64>,
}

impl Circles {
    fn new() -> Self {
        Self { t: 0.0, positions: vec![Vec2::zeros(); 3], measurements: vec![0.0; 6] }
    }

    fn step(&mut self, truth: &[f64], sigma: f64, rng: &mut Rng) {
        self.t += 0.1;
        for k in 0..3 {
            let a = 2.0 * PI * k as f64 / 3.0;
            let centre = 25.0 * Vec2::new(a.cos(), a.sin());
            let phase = self.t / 15.0 * (1.0 + 0.1 * k as f64) + a;
            let p = centre + 15.0 * Vec2::new(phase.cos(), phase.sin());
            let f = RankineVortex.velocity(truth, p);
            self.positions[k] = p;
            self.measurements[2 * k] = f.x + sigma * normal(rng);
            self.measurements[2 * k + 1] = f.y + sigma * normal(rng);
        }
    }
}

/// Full-grid argmax of the raw log posterior, lowest flat index among ties.
fn full_argmax(filter: &GridFilter) -> usize {
    let mut raw = vec![0.0; filter.len()];
    filter.raw_log_posterior_into(&mut raw);
    let mut best = 0;
    for (i, &l) in raw.iter().enumerate() {
        if l > raw[best] {
            best = i;
        }
    }
    best
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn assert_normalised(filter: &GridFilter) {
    let lp = filter.log_posterior();
    assert!(lp.iter().all(|l| l.is_finite()), "non-finite log posterior");
    let p = filter.posterior();
    assert!(p.iter().all(|x| x.is_finite() && *x >= 0.0));
    let total: f64 = p.iter().sum();
    assert!((total - 1.0).abs() < 1e-12, "posterior sums to {total}");
    let total_exp: f64 = lp.iter().map(|l| l.exp()).sum();
    assert!((total_exp - 1.0).abs() < 1e-12, "exp(log posterior) sums to {total_exp}");
    let s = filter.summary();
    for (d, m) in s.marginals.iter().enumerate() {
        assert_eq!(m.len(), filter.shape()[d]);
        let t: f64 = m.iter().sum();
        assert!((t - 1.0).abs() < 1e-12, "marginal {d} sums to {t}");
    }
    assert!(s.mean.iter().chain(&s.std_dev).all(|x| x.is_finite()));
    assert!(s.entropy.is_finite() && s.entropy >= 0.0 && s.entropy <= filter.max_entropy() + 1e-9);
}

/// Runs both paths (and the opaque-model amplitude path) side by side for `steps` steps and
/// returns the largest normalised-log-posterior difference seen.
fn agreement_run(axes: Vec<GridAxis>, steps: usize, check_every: usize, seed: u64) -> f64 {
    let truth = [30.0, 0.5, 0.8];
    let mut rng = Rng::seed_from_u64(seed);
    let mut amp = GridFilter::new(RankineVortex, &config(axes.clone(), 0.1, FilterPath::Amplitude)).unwrap();
    let mut gen_ = GridFilter::new(RankineVortex, &config(axes.clone(), 0.1, FilterPath::Generic)).unwrap();
    let mut opaque = GridFilter::new(OpaqueRankine, &config(axes, 0.1, FilterPath::Auto)).unwrap();
    assert_eq!(amp.path(), FilterPath::Amplitude);
    assert_eq!(gen_.path(), FilterPath::Generic);
    assert_eq!(opaque.path(), FilterPath::Amplitude);
    let mut circles = Circles::new();
    let mut worst: f64 = 0.0;
    for step in 1..=steps {
        circles.step(&truth, 0.1, &mut rng);
        for f in [&mut amp, &mut gen_, &mut opaque] {
            f.update(&circles.positions, &circles.measurements).unwrap();
        }
        if step % check_every == 0 || step == steps {
            let (la, lg, lo) = (amp.log_posterior(), gen_.log_posterior(), opaque.log_posterior());
            worst = worst.max(max_abs_diff(&la, &lg)).max(max_abs_diff(&lo, &lg));
            // The O(grid²) MAP search is the full-grid argmax with the lowest-index tie-break.
            assert_eq!(amp.map_index(), full_argmax(&amp), "step {step}");
            assert_eq!(opaque.map_index(), full_argmax(&opaque), "step {step}");
            assert_eq!(gen_.map_index(), full_argmax(&gen_), "step {step}");
            // Both paths agree on the MAP up to rounding: its log posterior in the other path
            // is the maximum to 1e-9.
            let lg_max = lg.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert!((lg[amp.map_index()] - lg_max).abs() < 1e-9);
        }
    }
    assert_eq!(amp.n_updates(), steps as u64);
    assert_eq!(amp.n_measurements(), 3 * steps as u64);
    worst
}

#[test]
fn amplitude_path_equals_generic_path_over_1000_steps() {
    let worst = agreement_run(small_axes(), 1000, 50, 11);
    println!("largest |Δ normalised log posterior| over 1000 steps, 12x11x10: {worst:.3e}");
    assert!(worst < 1e-9, "paths differ by {worst}");
}

#[test]
fn amplitude_path_equals_generic_path_on_a_fine_mu_axis() {
    // 50 μ nodes: the geometric progression runs its full length.
    let axes = vec![GridAxis::new(10.0, 50.0, 6), GridAxis::new(0.05, 1.0, 7), GridAxis::new(0.02, 1.0, 50)];
    let worst = agreement_run(axes, 1000, 250, 12);
    println!("largest |Δ normalised log posterior| over 1000 steps, 6x7x50: {worst:.3e}");
    assert!(worst < 1e-9, "paths differ by {worst}");
}

#[test]
fn map_search_matches_full_argmax_with_ties() {
    for path in [FilterPath::Amplitude, FilterPath::Generic] {
        let mut f = GridFilter::new(RankineVortex, &config(small_axes(), 0.1, path)).unwrap();
        // Uniform prior: every node ties, the lowest flat index wins.
        assert_eq!(f.map_index(), 0);
        // A vehicle at the centre sees no flow whatever Ω: still flat.
        f.update(&[Vec2::zeros()], &[0.0, 0.0]).unwrap();
        assert_eq!(f.map_index(), 0);
        assert_eq!(f.map(), vec![8.0, 0.1, 0.1]);
        // Inside the core only v_max / r_max is seen: μ ties exactly (lowest μ index wins).
        let p = Vec2::new(3.0, 4.0);
        let fl = RankineVortex.velocity(&[32.0, 0.6, 0.5], p);
        f.update(&[p], &[fl.x, fl.y]).unwrap();
        let map = f.map_index();
        assert_eq!(map, full_argmax(&f));
        assert_eq!(map % 10, 0, "{path}: μ index of the MAP should be 0 among exact ties");
    }
    // Random short runs over random grids: windowed search == full argmax.
    let mut rng = Rng::seed_from_u64(99);
    for trial in 0..40 {
        let nv = 1 + trial % 13;
        let axes = vec![GridAxis::new(5.0, 60.0, 7), GridAxis::new(0.0, 1.0, nv), GridAxis::new(0.0, 1.5, 9)];
        let mut f = GridFilter::new(
            RankineVortex,
            &config(axes, 0.05 + 0.5 * rng.random::<f64>(), FilterPath::Amplitude),
        )
        .unwrap();
        let truth = [10.0 + 40.0 * rng.random::<f64>(), rng.random::<f64>(), 1.5 * rng.random::<f64>()];
        for _ in 0..(trial % 7) {
            let p = Vec2::new(80.0 * rng.random::<f64>() - 40.0, 80.0 * rng.random::<f64>() - 40.0);
            let fl = RankineVortex.velocity(&truth, p);
            f.update(&[p], &[fl.x + 0.1 * normal(&mut rng), fl.y + 0.1 * normal(&mut rng)]).unwrap();
            assert_eq!(f.map_index(), full_argmax(&f), "trial {trial}");
        }
    }
}

#[test]
fn posterior_sums_to_one_and_summaries_are_consistent() {
    let truth = [30.0, 0.5, 0.8];
    for path in [FilterPath::Amplitude, FilterPath::Generic] {
        let mut f = GridFilter::new(RankineVortex, &config(small_axes(), 0.1, path)).unwrap();
        let prior = f.summary();
        assert!((prior.entropy - f.max_entropy()).abs() < 1e-9, "uniform prior entropy");
        assert!((prior.marginals[0][3] - 1.0 / 12.0).abs() < 1e-15);
        assert!((prior.mean[0] - 30.0).abs() < 1e-12, "prior mean of r_max is the box centre");
        assert_normalised(&f);
        let mut rng = Rng::seed_from_u64(5);
        let mut circles = Circles::new();
        for _ in 0..300 {
            circles.step(&truth, 0.1, &mut rng);
            f.update(&circles.positions, &circles.measurements).unwrap();
        }
        assert_normalised(&f);
        let s = f.summary();
        assert!(s.entropy < prior.entropy - 1.0, "{path}: the data must reduce the entropy");
        // Mean and std agree with a direct computation over the grid.
        let p = f.posterior();
        let mut omega = [0.0; 3];
        let (mut mean, mut second) = ([0.0; 3], [0.0; 3]);
        for (i, &pi) in p.iter().enumerate() {
            f.node_into(i, &mut omega);
            for ((m, q), x) in mean.iter_mut().zip(second.iter_mut()).zip(omega) {
                *m += pi * x;
                *q += pi * x * x;
            }
        }
        for (d, (m, q)) in mean.iter().zip(second).enumerate() {
            assert!((m - s.mean[d]).abs() < 1e-9 * (1.0 + m.abs()), "{path}: mean {d}");
            let sd = (q - m * m).max(0.0).sqrt();
            assert!(
                (sd - s.std_dev[d]).abs() < 1e-6 * (1.0 + m.abs()),
                "{path}: std {d}: {sd} vs {}",
                s.std_dev[d]
            );
        }
        assert_eq!(s.map, f.map());
        // Row-major: axis 0 slowest; shape 12 × 11 × 10.
        assert_eq!(f.flat_index(&[1, 2, 3]), 110 + 2 * 10 + 3);
        assert_eq!(f.node(133), vec![f.axis_nodes(0)[1], f.axis_nodes(1)[2], f.axis_nodes(2)[3]]);
        // Reset returns to the prior.
        f.reset();
        assert_eq!(f.n_updates(), 0);
        assert!((f.summary().entropy - f.max_entropy()).abs() < 1e-9);
    }
}

#[test]
fn paper_section_iv_map_within_one_grid_step_at_400s() {
    let truth = [30.0, 0.5, 0.8];
    let grid = GridSpec::paper();
    let steps: Vec<f64> = grid.axes.iter().map(GridAxis::step).collect();
    let mut hits = 0;
    for seed in 0..5u64 {
        let mut rng = Rng::seed_from_u64(1000 + seed);
        let mut sim = ClosedLoopConfig {
            n_vehicles: 5,
            flow: FlowConfig::rankine(30.0, 0.5, 0.8),
            estimate: None,
            formation: FormationConfig { rho: 30.0, radius: 10.0, ..Default::default() },
            start: StartConfig::Cluster { centre: [0.0, 60.0], spread: 5.0 },
            ..Default::default()
        }
        .build(&mut rng)
        .unwrap();
        let mut filter = GridFilter::new(RankineVortex, &FilterConfig::default()).unwrap();
        assert_eq!(filter.path(), FilterPath::Amplitude);
        let mut buf = vec![0.0; 10];
        let mut positions = vec![Vec2::zeros(); 5];
        while sim.time() < 400.0 - 1e-9 {
            sim.step();
            sim.true_flow_into(&mut buf);
            for (k, s) in sim.states().iter().enumerate() {
                positions[k] = s.position();
            }
            for m in buf.iter_mut() {
                *m += 0.1 * normal(&mut rng);
            }
            filter.update(&positions, &buf).unwrap();
        }
        let map = filter.map();
        let ok = (0..3).all(|d| (map[d] - truth[d]).abs() <= steps[d] * (1.0 + 1e-9));
        let s = filter.summary();
        println!(
            "seed {seed}: t = {:.1}, MAP {map:?}, mean {:?}, std {:?}, H = {:.3}",
            sim.time(),
            s.mean,
            s.std_dev,
            s.entropy
        );
        assert_normalised(&filter);
        hits += usize::from(ok);
    }
    assert!(hits >= 4, "MAP within one grid step of the truth for {hits} of 5 seeds");
}

#[test]
fn bad_measurements_give_named_errors_and_leave_the_state_unchanged() {
    for path in [FilterPath::Amplitude, FilterPath::Generic] {
        let mut f = GridFilter::new(RankineVortex, &config(small_axes(), 0.1, path)).unwrap();
        let p = [Vec2::new(20.0, 10.0), Vec2::new(-35.0, 5.0)];
        f.update(&p, &[0.1, -0.2, 0.05, 0.3]).unwrap();
        let before = f.log_posterior();
        let cases: [(&[Vec2], &[f64], &str); 5] = [
            (&p, &[0.1, f64::NAN, 0.0, 0.0], "measurements[1]"),
            (&p, &[0.1, 0.2, f64::INFINITY, 0.0], "measurements[2]"),
            (&p, &[0.1, 0.2, 0.0], "measurements"),
            (&p[..1], &[0.1, 0.2, 0.0, 0.0], "measurements"),
            (&[Vec2::new(1.0, 2.0), Vec2::new(f64::NAN, 0.0)], &[0.0; 4], "positions[1]"),
        ];
        for (pos, meas, field) in cases {
            let err = f.update(pos, meas).unwrap_err();
            assert_eq!(err.field(), Some(field), "{path}: {err}");
            assert!(!err.to_string().is_empty());
        }
        assert_eq!(f.n_updates(), 1);
        assert_eq!(f.log_posterior(), before, "{path}: state changed by a rejected update");
    }
}

fn field_of(r: Result<GridFilter>) -> String {
    r.unwrap_err().field().expect("a config error").to_string()
}

#[test]
fn bad_configs_give_named_errors() {
    // A grid of size 0.
    let mut axes = small_axes();
    axes[1].n = 0;
    assert_eq!(
        field_of(GridFilter::new(RankineVortex, &config(axes, 0.1, FilterPath::Auto))),
        "grid.axes[1].n"
    );
    // Wrong number of axes.
    assert_eq!(
        field_of(GridFilter::new(RankineVortex, &config(small_axes()[..2].to_vec(), 0.1, FilterPath::Auto))),
        "grid.axes"
    );
    // Nodes outside the domain: r_max = 0 is degenerate, v_max < 0 is not a speed.
    let mut axes = small_axes();
    axes[0].lower = 0.0;
    assert_eq!(
        field_of(GridFilter::new(RankineVortex, &config(axes, 0.1, FilterPath::Auto))),
        "grid.axes[0].lower"
    );
    let mut axes = small_axes();
    axes[1].lower = -0.1;
    assert_eq!(
        field_of(GridFilter::new(RankineVortex, &config(axes, 0.1, FilterPath::Auto))),
        "grid.axes[1].lower"
    );
    // Reversed and non-finite bounds.
    let mut axes = small_axes();
    axes[2] = GridAxis::new(1.0, 0.5, 3);
    assert_eq!(
        field_of(GridFilter::new(RankineVortex, &config(axes, 0.1, FilterPath::Auto))),
        "grid.axes[2].upper"
    );
    let mut axes = small_axes();
    axes[0].upper = f64::NAN;
    assert_eq!(
        field_of(GridFilter::new(RankineVortex, &config(axes, 0.1, FilterPath::Auto))),
        "grid.axes[0].upper"
    );
    // σ must be positive and finite.
    for s in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let mut c = config(small_axes(), 0.1, FilterPath::Auto);
        c.sigma[1] = s;
        assert_eq!(field_of(GridFilter::new(RankineVortex, &c)), "sigma[1]");
    }
    // The amplitude path needs an amplitude parameter.
    let uniform_axes = vec![GridAxis::new(-0.5, 0.5, 11), GridAxis::new(-0.5, 0.5, 11)];
    assert_eq!(
        field_of(GridFilter::new(Uniform, &config(uniform_axes.clone(), 0.1, FilterPath::Amplitude))),
        "path"
    );
    let f = GridFilter::new(Uniform, &config(uniform_axes, 0.1, FilterPath::Auto)).unwrap();
    assert_eq!(f.path(), FilterPath::Generic);
    // Every node is checked against the model's own domain, not only the axis ends.
    let corners = vec![GridAxis::new(-0.8, 0.8, 5), GridAxis::new(-0.8, 0.8, 5)];
    assert_eq!(
        field_of(GridFilter::new(ModerateUniform, &config(corners, 0.1, FilterPath::Auto))),
        "grid.axes"
    );
    let inside = vec![GridAxis::new(-0.7, 0.7, 5), GridAxis::new(-0.7, 0.7, 5)];
    assert!(GridFilter::new(ModerateUniform, &config(inside, 0.1, FilterPath::Auto)).is_ok());
    // Config documents: unknown keys are rejected, known ones parse and validate.
    let err = from_toml_str::<FilterConfig>("sigma = [0.1, 0.1]\nfoo = 1\n").unwrap_err();
    assert!(matches!(err, Error::Parse { .. }) && err.to_string().contains("foo"), "{err}");
    let err =
        from_json_str::<FilterConfig>(r#"{"grid": {"axes": [{"lower": 1, "upper": 2, "n": 3, "m": 1}]}}"#)
            .unwrap_err();
    assert!(err.to_string().contains('m'), "{err}");
    let err =
        from_toml_str::<FilterConfig>("[grid]\naxes = [{ lower = 1.0, upper = 2.0, n = 0 }]\n").unwrap_err();
    assert_eq!(err.field(), Some("grid.axes[0].n"));
    let c: FilterConfig =
        from_toml_str("path = \"generic\"\nsigma = [0.2, 0.3]\n[grid]\naxes = [{ lower = 10.0, upper = 50.0, n = 5 }, { lower = 0.1, upper = 0.9, n = 3 }, { lower = 0.0, upper = 1.0, n = 1 }]\n")
            .unwrap();
    let f = GridFilter::new(RankineVortex, &c).unwrap();
    assert_eq!(f.path(), FilterPath::Generic);
    assert_eq!(f.shape(), &[5, 3, 1]);
    assert_eq!(f.axis_nodes(2), &[0.5]);
    assert_eq!(FilterConfig::default().grid, GridSpec::paper());
}

#[test]
fn generic_path_estimates_a_non_amplitude_model() {
    let axes = vec![GridAxis::new(-0.5, 0.5, 21), GridAxis::new(-0.5, 0.5, 21)];
    let mut f = GridFilter::new(Uniform, &config(axes, 0.2, FilterPath::Auto)).unwrap();
    let mut rng = Rng::seed_from_u64(3);
    for _ in 0..200 {
        let m = [0.25 + 0.2 * normal(&mut rng), -0.1 + 0.2 * normal(&mut rng)];
        f.update(&[Vec2::new(1.0, 2.0)], &m).unwrap();
    }
    let map = f.map();
    assert!((map[0] - 0.25).abs() <= 0.05 + 1e-12 && (map[1] + 0.1).abs() <= 0.05 + 1e-12, "{map:?}");
    assert_normalised(&f);
}

#[test]
fn underflowing_likelihoods_keep_the_posterior_finite() {
    // σ = 1e-3 and a grid far from the truth (30, 0.5, 0.8): every linear-space likelihood
    // is exp(−10⁴…10⁵) = 0.
    let truth = [30.0, 0.5, 0.8];
    let axes = vec![GridAxis::new(60.0, 100.0, 9), GridAxis::new(0.01, 0.1, 8), GridAxis::new(0.0, 0.2, 7)];
    for path in [FilterPath::Amplitude, FilterPath::Generic] {
        let mut f = GridFilter::new(RankineVortex, &config(axes.clone(), 1e-3, path)).unwrap();
        let mut rng = Rng::seed_from_u64(8);
        let mut circles = Circles::new();
        for _ in 0..500 {
            circles.step(&truth, 1e-3, &mut rng);
            f.update(&circles.positions, &circles.measurements).unwrap();
        }
        let mut raw = vec![0.0; f.len()];
        f.raw_log_posterior_into(&mut raw);
        let raw_max = raw.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert!(raw_max < -1e4, "{path}: the likelihood must underflow in linear space ({raw_max})");
        assert!(raw_max.exp() == 0.0);
        assert_normalised(&f);
        let s = f.summary();
        assert!(s.map.iter().all(|x| x.is_finite()));
        assert_eq!(s.map_index, full_argmax(&f));
    }
}

#[test]
fn update_timing_paper_grid() {
    // Not an assertion on speed (that is the criterion bench); a smoke run of 50³ × 5.
    let mut f = GridFilter::new(RankineVortex, &FilterConfig::default()).unwrap();
    let positions: Vec<Vec2> = (0..5).map(|k| Vec2::new(20.0 + 5.0 * k as f64, 10.0)).collect();
    let measurements = vec![0.1; 10];
    let n = 2000;
    let t0 = std::time::Instant::now();
    for _ in 0..n {
        f.update(&positions, &measurements).unwrap();
    }
    println!("amplitude update 50^3 x 5: {:.2} us", t0.elapsed().as_secs_f64() * 1e6 / n as f64);
    assert_normalised(&f);
}

#[test]
fn amplitude_path_equals_generic_path_over_a_full_mission() {
    // 4000 steps (400 s at dt = 0.1): the accumulators' rounding must not grow past 1e-9
    // (naive running sums reach ~4e-9 here; the two-level sums stay near 4e-10).
    let worst = agreement_run(small_axes(), 4000, 500, 13);
    println!("largest |Δ normalised log posterior| over 4000 steps, 12x11x10: {worst:.3e}");
    assert!(worst < 1e-9, "paths differ by {worst}");
}

#[test]
fn summary_into_with_reused_buffers_equals_a_fresh_summary() {
    use env_core::filter::{FilterConfig, GridAxis, GridFilter, GridSpec, PosteriorSummary};
    use env_core::flow::{FlowModel, RankineVortex, Vec2};
    let grid = GridSpec {
        axes: vec![GridAxis::new(5.0, 60.0, 12), GridAxis::new(0.1, 0.9, 9), GridAxis::new(0.1, 1.0, 10)],
    };
    let mut filter =
        GridFilter::new(RankineVortex, &FilterConfig { grid, ..FilterConfig::default() }).unwrap();
    let (mut scratch, mut out) = (Vec::new(), PosteriorSummary::default());
    for k in 0..5 {
        let p = [Vec2::new(20.0 + k as f64, 10.0), Vec2::new(-35.0, 5.0 * k as f64)];
        let mut m = [0.0; 4];
        for (i, pi) in p.iter().enumerate() {
            let f = RankineVortex.velocity(&[30.0, 0.5, 0.8], *pi);
            m[2 * i] = f.x + 0.01 * k as f64;
            m[2 * i + 1] = f.y;
        }
        filter.update(&p, &m).unwrap();
        filter.summary_into(&mut scratch, &mut out);
        assert_eq!(out, filter.summary(), "update {k}");
    }
}

#[test]
fn map_search_matches_full_argmax_at_every_update_of_a_long_noisy_run() {
    // 2000 updates of 5 moving vehicles, the MAP checked after every one against the
    // full-grid argmax (lowest flat index among ties), on the paper's 50³ grid and on a
    // 30×40×30 grid (the Rankine kernel and the generic shape kernel). The first 30 updates
    // see the flow inside every core only (r < r_min): μ ties exactly on every row. A
    // reset halfway and a clone check that the search's starting row never changes it.
    let truth = [33.0, 0.47, 0.71];
    let small = vec![GridAxis::new(4.0, 90.0, 30), GridAxis::new(0.05, 1.0, 40), GridAxis::new(0.0, 1.2, 30)];
    let mut filters = vec![
        GridFilter::new(RankineVortex, &FilterConfig::default()).unwrap(),
        GridFilter::new(RankineVortex, &config(small.clone(), 0.1, FilterPath::Amplitude)).unwrap(),
        GridFilter::new(OpaqueRankine, &config(small, 0.1, FilterPath::Auto)).unwrap(),
    ];
    assert!(filters.iter().all(|f| f.path() == FilterPath::Amplitude));
    let mut rng = Rng::seed_from_u64(2026);
    let (mut positions, mut measurements) = (vec![Vec2::zeros(); 5], vec![0.0; 10]);
    for step in 0..2000 {
        if step == 1000 {
            for f in &mut filters {
                f.reset();
                assert_eq!(f.map_index(), 0, "uniform prior after reset");
            }
        }
        let t = 0.1 * step as f64;
        for k in 0..5 {
            let phase = 2.0 * PI * k as f64 / 5.0 + t / (8.0 + k as f64);
            let p = if step % 1000 < 30 {
                1.5 * Vec2::new(phase.cos(), phase.sin())
            } else {
                let centre = Vec2::new(30.0 * (t / 40.0).cos(), 25.0 * (t / 55.0).sin());
                centre + (10.0 + 5.0 * (t / 13.0).sin()) * Vec2::new(phase.cos(), phase.sin())
            };
            let fl = RankineVortex.velocity(&truth, p);
            positions[k] = p;
            measurements[2 * k] = fl.x + 0.1 * normal(&mut rng);
            measurements[2 * k + 1] = fl.y + 0.1 * normal(&mut rng);
        }
        for (i, f) in filters.iter_mut().enumerate() {
            f.update(&positions, &measurements).unwrap();
            let map = f.map_index();
            assert_eq!(map, full_argmax(f), "filter {i}, update {step}");
            if step % 1000 < 30 {
                assert_eq!(map % f.shape()[2], 0, "filter {i}, update {step}: μ ties, lowest index");
            }
            if step % 250 == 0 {
                assert_eq!(f.clone().map_index(), map, "filter {i}, update {step}: clone");
            }
        }
    }
}

#[test]
fn log_marginal_2d_is_the_log_of_the_pairwise_marginal_mass() {
    let truth = [30.0, 0.5, 0.8];
    let mut filter = GridFilter::new(RankineVortex, &config(small_axes(), 0.1, FilterPath::Auto)).unwrap();
    let mut rng = Rng::seed_from_u64(5);
    let mut circles = Circles::new();
    for _ in 0..60 {
        circles.step(&truth, 0.1, &mut rng);
        filter.update(&circles.positions, &circles.measurements).unwrap();
    }
    let shape = filter.shape().to_vec();
    let logp = filter.log_posterior();
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        let got = filter.log_marginal_2d(i, j).unwrap();
        assert_eq!(got.len(), shape[i] * shape[j]);
        // The same cells visited by nested loops over the per-axis indices (row-major,
        // so in flat order): the same sums in the same order, bit for bit.
        let cells = shape[i] * shape[j];
        let (mut max, mut sum) = (vec![f64::NEG_INFINITY; cells], vec![0.0; cells]);
        for pass in 0..2 {
            let mut flat = 0;
            for a in 0..shape[0] {
                for b in 0..shape[1] {
                    for c in 0..shape[2] {
                        let idx = [a, b, c];
                        let cell = idx[i] * shape[j] + idx[j];
                        let l = logp[flat];
                        if pass == 0 {
                            max[cell] = max[cell].max(l);
                        } else {
                            sum[cell] += (l - max[cell]).exp();
                        }
                        flat += 1;
                    }
                }
            }
        }
        let want: Vec<f64> = max.iter().zip(&sum).map(|(m, s)| m + s.ln()).collect();
        assert_eq!(got, want, "axes ({i}, {j})");
        let total: f64 = got.iter().map(|l| l.exp()).sum();
        assert!((total - 1.0).abs() < 1e-12, "axes ({i}, {j}): mass {total}");
    }
    for (i, j) in [(1, 0), (1, 1), (0, 3)] {
        assert_eq!(filter.log_marginal_2d(i, j).unwrap_err().field(), Some("axes"));
    }
}

/// A flow linear in one of four parameters, the amplitude `Ω[amp]`, with the other three
/// `(p₀, p₁, p₂)` (in order) shaping it: `f = Ω[amp] (cos p₀ + 0.02 p₁ x, sin p₀ + 0.02 p₂ y)`.
/// Puts the amplitude axis first, inside or last of a 4-axis grid (the amplitude path's
/// outer and inner spans then cover several axes).
#[derive(Debug, Clone, Copy)]
struct Linear4 {
    /// Index of the amplitude parameter.
    amp: usize,
}

const LINEAR4_SPECS: [ParamSpec; 4] = [
    ParamSpec {
        name: "p0",
        unit: "-",
        description: "first",
        min: -1.0,
        max: 1.0,
        min_open: false,
        max_open: false,
    },
    ParamSpec {
        name: "p1",
        unit: "-",
        description: "second",
        min: -1.0,
        max: 1.0,
        min_open: false,
        max_open: false,
    },
    ParamSpec {
        name: "p2",
        unit: "-",
        description: "third",
        min: -1.0,
        max: 1.0,
        min_open: false,
        max_open: false,
    },
    ParamSpec {
        name: "p3",
        unit: "-",
        description: "fourth",
        min: -1.0,
        max: 1.0,
        min_open: false,
        max_open: false,
    },
];

impl Linear4 {
    fn shape(&self, omega: &[f64], r: Vec2) -> Vec2 {
        let mut p = [0.0; 3];
        let mut k = 0;
        for (i, &w) in omega.iter().enumerate() {
            if i != self.amp {
                p[k] = w;
                k += 1;
            }
        }
        Vec2::new(p[0].cos() + 0.02 * p[1] * r.x, p[0].sin() + 0.02 * p[2] * r.y)
    }
}

impl FlowModel for Linear4 {
    fn name(&self) -> &'static str {
        "linear4"
    }
    fn params(&self) -> &'static [ParamSpec] {
        &LINEAR4_SPECS
    }
    fn velocity(&self, omega: &[f64], r: Vec2) -> Vec2 {
        omega[self.amp] * self.shape(omega, r)
    }
    fn sample(&self, omega: &[f64], r: Vec2) -> FlowSample {
        FlowSample { velocity: self.velocity(omega, r), jacobian: Mat2::zeros() }
    }
    fn max_speed(&self, omega: &[f64]) -> f64 {
        omega[self.amp].abs() * 3.0
    }
    fn amplitude_index(&self) -> Option<usize> {
        Some(self.amp)
    }
}

/// The summary by the definition: one scalar pass over the materialised log posterior in
/// flat order with libm's `exp` (mass below `e^−708` of the MAP's taken as 0, as the
/// summary defines it), `(entropy, marginals)`.
fn reference_summary(filter: &GridFilter) -> (f64, Vec<Vec<f64>>) {
    let mut mass = vec![0.0; filter.len()];
    filter.raw_log_posterior_into(&mut mass);
    let max = mass.iter().copied().fold(env_core::filter::LOG_FLOOR, f64::max);
    let (mut sum, mut weighted) = (0.0, 0.0);
    for l in mass.iter_mut() {
        let d = *l - max;
        let e = if d < -708.0 { 0.0 } else { d.exp() };
        sum += e;
        weighted += e * d;
        *l = e;
    }
    let inv = 1.0 / sum;
    mass.iter_mut().for_each(|p| *p *= inv);
    let entropy = sum.ln() - weighted * inv;
    let shape = filter.shape().to_vec();
    let marginals = (0..shape.len())
        .map(|d| {
            let inner: usize = shape[d + 1..].iter().product();
            let mut m = vec![0.0; shape[d]];
            for (k, chunk) in mass.chunks_exact(inner).enumerate() {
                m[k % shape[d]] += chunk.iter().sum::<f64>();
            }
            m
        })
        .collect();
    (entropy.max(0.0), marginals)
}

/// `filter.summary()` against [`reference_summary`]: the entropy to 1e-12, every marginal
/// bin to 1e-11 relative (tail bins included).
fn assert_summary_matches_reference(filter: &GridFilter, what: &str) {
    let (entropy, marginals) = reference_summary(filter);
    let s = filter.summary();
    let tol = 1e-12 * (1.0 + entropy.abs());
    assert!((s.entropy - entropy).abs() < tol, "{what}: entropy {} vs {entropy}", s.entropy);
    for (d, (got, want)) in s.marginals.iter().zip(&marginals).enumerate() {
        assert_eq!(got.len(), want.len());
        for (k, (g, w)) in got.iter().zip(want).enumerate() {
            assert!((g - w).abs() <= 1e-11 * w + 1e-300, "{what}: marginal {d}[{k}]: {g} vs {w}");
        }
    }
}

/// The amplitude path's summary (one lane pass over the accumulators, rows and lanes of
/// zero mass skipped) equals the definition to rounding, from the flat prior to a sharp
/// posterior: on the paper's grid and on one whose inner axis is not a multiple of the lane
/// count (the amplitude axis in the middle), and on 4-axis grids with the amplitude axis
/// first, second or last (outer and inner spans over several axes).
#[test]
fn summary_mass_pass_matches_the_full_pass() {
    let truth = [30.0, 0.5, 0.8];
    let odd = vec![GridAxis::new(5.0, 60.0, 13), GridAxis::new(0.0, 2.0, 17), GridAxis::new(0.0, 1.5, 7)];
    for axes in [FilterConfig::default().grid.axes, odd] {
        let mut rng = Rng::seed_from_u64(77);
        let mut filter = GridFilter::new(RankineVortex, &config(axes, 0.1, FilterPath::Amplitude)).unwrap();
        let mut circles = Circles::new();
        for step in 0..600 {
            if step % 50 == 0 || step < 5 {
                assert_summary_matches_reference(&filter, &format!("Rankine, step {step}"));
            }
            circles.step(&truth, 0.1, &mut rng);
            filter.update(&circles.positions, &circles.measurements).unwrap();
        }
    }
    let sizes = [5, 6, 7, 3];
    for amp in [0, 1, 3] {
        let model = Linear4 { amp };
        let axes: Vec<GridAxis> = sizes.iter().map(|&n| GridAxis::new(-1.0, 1.0, n)).collect();
        let mut filter = GridFilter::new(model, &config(axes, 0.2, FilterPath::Amplitude)).unwrap();
        assert_eq!(filter.path(), FilterPath::Amplitude);
        let truth = [0.3, -0.4, 0.5, 0.6];
        let mut rng = Rng::seed_from_u64(amp as u64);
        for step in 0..200 {
            if step % 40 == 0 || step < 3 {
                assert_summary_matches_reference(&filter, &format!("Linear4 amp {amp}, step {step}"));
            }
            let positions: Vec<Vec2> = (0..3)
                .map(|k| Vec2::new(10.0 * (0.1 * step as f64 + k as f64).cos(), 5.0 * k as f64))
                .collect();
            let measurements: Vec<f64> = positions
                .iter()
                .flat_map(|&p| {
                    let f = model.velocity(&truth, p);
                    [f.x + 0.2 * normal(&mut rng), f.y + 0.2 * normal(&mut rng)]
                })
                .collect();
            filter.update(&positions, &measurements).unwrap();
        }
    }
}

#[test]
fn reading_the_posterior_never_changes_its_bits() {
    // The Rankine kernel defers updates of rows far from the best value and adds them at
    // band changes and folds: what is read (MAP searches, summaries, the posterior) must
    // never change the accumulators. Two filters get the same 400 updates of 1 to 6
    // vehicles crossing r_max nodes; one is read after every update, the other only at
    // the checks; both must agree bit for bit there.
    let truth = [30.0, 0.5, 0.8];
    let mut rng = Rng::seed_from_u64(77);
    let mut read = GridFilter::new(RankineVortex, &FilterConfig::default()).unwrap();
    let mut quiet = read.clone();
    let (mut a, mut b) = (vec![0.0; read.len()], vec![0.0; read.len()]);
    for step in 0..400 {
        let n = [5, 5, 2, 6, 1, 5, 3, 5][step / 50];
        let t = 0.1 * step as f64;
        let (mut positions, mut measurements) = (Vec::new(), Vec::new());
        for k in 0..n {
            let phase = 2.0 * PI * k as f64 / n as f64 + t / 9.0;
            let p =
                Vec2::new(8.0, 30.0) + (12.0 + 3.0 * (t / 7.0).sin()) * Vec2::new(phase.cos(), phase.sin());
            let f = RankineVortex.velocity(&truth, p);
            positions.push(p);
            measurements.extend([f.x + 0.1 * normal(&mut rng), f.y + 0.1 * normal(&mut rng)]);
        }
        read.update(&positions, &measurements).unwrap();
        quiet.update(&positions, &measurements).unwrap();
        let map = read.map_index();
        let _ = read.summary();
        if step % 7 == 0 {
            read.raw_log_posterior_into(&mut a);
        }
        if step % 100 == 99 {
            read.raw_log_posterior_into(&mut a);
            quiet.raw_log_posterior_into(&mut b);
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "update {step}");
            assert_eq!(quiet.map_index(), map, "update {step}");
            assert_eq!(quiet.summary(), read.summary(), "update {step}");
        }
    }
}
