//! Property tests of the grid filter (eqs. (23)-(25)): the amplitude path's MAP search
//! (row skip test and windowed row search) equals the full-grid argmax with the lowest flat
//! index among ties, on random grid shapes (axes of a single node included) and random
//! measurement runs with exact ties; the flat-index helpers round-trip.
//!
//! `cargo test --release -p env_core --test filter_props` (well under 20 s; proptest
//! shrinks a failure to a small grid and run).

mod common;
use common::OpaqueRankine;
use env_core::filter::{
    FilterConfig, FilterPath, GridAxis, GridFilter, GridSpec, ravel, unravel, unravel_iter,
};
use env_core::flow::{FlowModel, FlowSample, Mat2, ParamSpec, RankineVortex, Vec2};
use proptest::prelude::*;

/// A uniform flow `f = v (cos θ, sin θ)`, `Ω = (v, θ)`: linear in the *first* parameter,
/// which may be negative (the amplitude axis spans 0, the row search sees both signs).
#[derive(Debug, Clone, Copy)]
struct Beam;

const BEAM_SPECS: [ParamSpec; 2] = [
    ParamSpec {
        name: "v",
        unit: "length / time",
        description: "signed speed",
        min: -1.0,
        max: 1.0,
        min_open: false,
        max_open: false,
    },
    ParamSpec {
        name: "theta",
        unit: "rad",
        description: "heading",
        min: -4.0,
        max: 4.0,
        min_open: false,
        max_open: false,
    },
];

impl FlowModel for Beam {
    fn name(&self) -> &'static str {
        "beam"
    }
    fn params(&self) -> &'static [ParamSpec] {
        &BEAM_SPECS
    }
    fn velocity(&self, omega: &[f64], _r: Vec2) -> Vec2 {
        let (s, c) = omega[1].sin_cos();
        Vec2::new(omega[0] * c, omega[0] * s)
    }
    fn sample(&self, omega: &[f64], r: Vec2) -> FlowSample {
        FlowSample { velocity: self.velocity(omega, r), jacobian: Mat2::zeros() }
    }
    fn max_speed(&self, omega: &[f64]) -> f64 {
        omega[0].abs()
    }
    fn amplitude_index(&self) -> Option<usize> {
        Some(0)
    }
}

/// The full-grid argmax of the unnormalised log posterior, lowest flat index among ties.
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

/// An axis of `n` nodes on `[lo, hi]` (the midpoint for `n = 1`).
fn axis(lo: f64, hi: f64, n: usize) -> GridAxis {
    GridAxis::new(lo, hi, n)
}

/// One measurement step: positions (a coarse lattice, so that radii repeat exactly, the
/// origin and points inside every core included) and measurements (a coarse lattice too:
/// zeros and repeated values give exact ties).
fn step() -> impl Strategy<Value = (Vec<Vec2>, Vec<f64>)> {
    prop::collection::vec(((-8i32..=8, -8i32..=8), (-4i32..=4, -4i32..=4)), 1..=4).prop_map(|v| {
        let positions = v.iter().map(|&((x, y), _)| Vec2::new(x as f64 * 5.0, y as f64 * 5.0)).collect();
        let meas = v.iter().flat_map(|&(_, (u, w))| [u as f64 * 0.1, w as f64 * 0.1]).collect();
        (positions, meas)
    })
}

/// Runs `steps` through `filter`, checking the MAP against the full-grid argmax after
/// every update (and for the prior).
fn check_run(mut filter: GridFilter, steps: &[(Vec<Vec2>, Vec<f64>)]) -> Result<(), TestCaseError> {
    prop_assert_eq!(filter.path(), FilterPath::Amplitude);
    prop_assert_eq!(filter.map_index(), full_argmax(&filter));
    for (t, (p, m)) in steps.iter().enumerate() {
        filter.update(p, m).unwrap();
        let (got, want) = (filter.map_index(), full_argmax(&filter));
        prop_assert_eq!(got, want, "update {}", t);
    }
    Ok(())
}

fn config(axes: Vec<GridAxis>, sigma: f64) -> FilterConfig {
    FilterConfig { grid: GridSpec { axes }, sigma: [sigma, sigma], path: FilterPath::Amplitude }
}

/// A Rankine grid `(r_max, v_max, μ)` of random shape, single-node axes included.
fn rankine_axes() -> impl Strategy<Value = Vec<GridAxis>> {
    (1usize..=7, 1usize..=14, 1usize..=6, 1u32..=5).prop_map(|(nr, nv, nm, top)| {
        vec![axis(5.0, 60.0, nr), axis(0.0, 0.2 * top as f64, nv), axis(0.0, 1.5, nm)]
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// The Rankine kernel's accumulators: MAP search = full-grid argmax at every update.
    #[test]
    fn map_equals_full_argmax_rankine_kernel(
        axes in rankine_axes(),
        sigma in prop::sample::select(vec![0.02, 0.1, 1.0]),
        steps in prop::collection::vec(step(), 0..=25),
    ) {
        check_run(GridFilter::new(RankineVortex, &config(axes, sigma)).unwrap(), &steps)?;
    }

    /// The shape kernel (no amplitude kernel offered): the same.
    #[test]
    fn map_equals_full_argmax_shape_kernel(
        axes in rankine_axes(),
        sigma in prop::sample::select(vec![0.02, 0.1, 1.0]),
        steps in prop::collection::vec(step(), 0..=25),
    ) {
        check_run(GridFilter::new(OpaqueRankine, &config(axes, sigma)).unwrap(), &steps)?;
    }

    /// A signed amplitude on the first axis (`outer = 1`), a symmetric amplitude grid.
    #[test]
    fn map_equals_full_argmax_signed_amplitude_first(
        nv in 1usize..=21,
        nt in 1usize..=9,
        sigma in prop::sample::select(vec![0.05, 0.3]),
        steps in prop::collection::vec(step(), 0..=25),
    ) {
        let axes = vec![axis(-1.0, 1.0, nv), axis(-3.0, 3.0, nt)];
        check_run(GridFilter::new(Beam, &config(axes, sigma)).unwrap(), &steps)?;
    }

    /// `unravel` inverts `ravel` and `unravel_iter` yields the same digits, last axis
    /// first, on random shapes (axes of one node included).
    #[test]
    fn ravel_unravel_round_trip(
        shape in prop::collection::vec(1usize..=7, 1..=5),
        seed in any::<u64>(),
    ) {
        let len: usize = shape.iter().product();
        let flat = (seed % len as u64) as usize;
        let mut index = vec![usize::MAX; shape.len()];
        unravel(flat, &shape, &mut index);
        for (i, n) in index.iter().zip(&shape) {
            prop_assert!(i < n);
        }
        prop_assert_eq!(ravel(&index, &shape), flat);
        let digits: Vec<(usize, usize)> = unravel_iter(flat, &shape).collect();
        let want: Vec<(usize, usize)> = index.iter().copied().enumerate().rev().collect();
        prop_assert_eq!(digits, want);
        // And the other way round: indices -> flat -> indices.
        let back: Vec<usize> = index.iter().zip(&shape).map(|(&i, &n)| (i + 1) % n).collect();
        let mut again = vec![0; shape.len()];
        unravel(ravel(&back, &shape), &shape, &mut again);
        prop_assert_eq!(again, back);
    }

    /// The filter's node numbering uses the same helpers: `node(flat)` has the axis nodes
    /// of `unravel(flat)`, and `flat_index` is `ravel`.
    #[test]
    fn filter_nodes_follow_unravel(axes in rankine_axes(), seed in any::<u64>()) {
        let filter = GridFilter::new(RankineVortex, &config(axes, 0.1)).unwrap();
        let flat = (seed % filter.len() as u64) as usize;
        let mut index = [0; 3];
        unravel(flat, filter.shape(), &mut index);
        let omega = filter.node(flat);
        for d in 0..3 {
            prop_assert_eq!(omega[d], filter.axis_nodes(d)[index[d]]);
        }
        prop_assert_eq!(filter.flat_index(&index), flat);
    }
}
