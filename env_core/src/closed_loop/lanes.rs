//! Two uses of SIMD lanes ([`crate::lanes`]) in the closed loop (1):
//! - one loop's vehicles, one per lane ([`step_vehicles`]): the env's own loop, every step;
//! - up to [`LANES`] loops stepped together, one per lane ([`trajectories`]): the gramian's
//!   perturbed runs, which share the vehicles' count, the controller's law, gain and
//!   informed flags and the integration settings, and differ in their truth `Ω`, estimate
//!   `Ω̂` and formation `(ρ, ω₀)`.
//!
//! Every formula is the generic one the vehicle-by-vehicle [`ClosedLoop`] step calls, in the
//! same order (vector field, RK4 or Euler, angle wrap, the cached true flow of the first
//! stage, the mean centre summed in vehicle order), so every lane carries the bits of that
//! step; the tests check it.

use super::{
    ClosedLoop, DynamicsConfig, FieldScratch, Integrator, derivative_xy, rk4_combine, turn_rate,
    vehicle_terms, wrap_angle,
};
use crate::flow::{FlowModel, LaneFlow, RankineLanes, RankineVortex, Sample};
use crate::formation::FormationControl;
use crate::lanes::{Lanes, Real, SimdKernel, with_simd};

/// Width of a lane group.
pub(crate) const LANES: usize = 8;

/// Vehicle states of every lane, one vector per coordinate.
#[derive(Clone)]
struct States<const W: usize> {
    x: Vec<Lanes<W>>,
    y: Vec<Lanes<W>>,
    th: Vec<Lanes<W>>,
}

impl<const W: usize> States<W> {
    fn new(n: usize) -> Self {
        Self {
            x: vec![Lanes::<W>::splat(0.0); n],
            y: vec![Lanes::<W>::splat(0.0); n],
            th: vec![Lanes::<W>::splat(0.0); n],
        }
    }
}

/// Up to [`LANES`] Rankine closed loops of `n` vehicles each, in lanes (padding lanes repeat
/// the last loop).
struct LaneLoops<'a, const W: usize> {
    control: &'a FormationControl,
    dynamics: DynamicsConfig,
    truth: RankineLanes<Lanes<W>>,
    estimate: RankineLanes<Lanes<W>>,
    /// Whether every lane's truth and estimate share `r_max` and `μ` (one profile each).
    shared: bool,
    rho: Lanes<W>,
    omega0: Lanes<W>,
    states: States<W>,
    stages: [States<W>; 4],
    probe: States<W>,
    /// The true flow at `states` when `cached`, for the next step's first stage.
    truth_at: Vec<[Lanes<W>; 2]>,
    cached: bool,
    /// The estimated flow's sample at `states` when `estimate_cached` (set with the true
    /// flow by [`LaneLoops::measure_true_flow`]: the lanes' estimates never change, so the
    /// next step's first stage reuses it; [`RankineVortex::pair_lanes`] shares `‖r‖`'s
    /// logarithm and the profile between the two, with the bits of each computed apart).
    estimate_at: Vec<Sample<Lanes<W>>>,
    estimate_cached: bool,
    field: FieldScratch<Lanes<W>>,
}

/// Most vehicles of one loop [`step_vehicles`] takes (one AVX2 register pair).
pub(crate) const VEHICLE_LANES: usize = 8;

/// One number per vehicle.
type V = Lanes<VEHICLE_LANES>;

/// [`ClosedLoop::step`] of a lane-flow loop (`prepared` set) of at most
/// [`VEHICLE_LANES`] vehicles, the vehicles in lanes (padding lanes repeat the last
/// vehicle and are ignored): states, counters and time as the vehicle-by-vehicle step.
pub(super) fn step_vehicles<F: FlowModel>(l: &mut ClosedLoop<F>) {
    with_simd(StepVehicles(l));
}

/// [`ClosedLoop::measure_true_flow`] of a lane-flow loop of at most [`VEHICLE_LANES`]
/// vehicles, the vehicles in lanes (the same bits as vehicle by vehicle): eq. (22) into
/// `out`, kept in `truth_at_states` (the caller marks it cached).
pub(super) fn measure_vehicles<F: FlowModel>(l: &mut ClosedLoop<F>, out: &mut [f64]) {
    with_simd(MeasureVehicles(l, out));
}

struct MeasureVehicles<'a, F: FlowModel>(&'a mut ClosedLoop<F>, &'a mut [f64]);

impl<F: FlowModel> SimdKernel for MeasureVehicles<'_, F> {
    type Output = ();
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn run(self) {
        let (l, out) = (self.0, self.1);
        let last = l.states.len() - 1;
        let p = l.prepared.expect("measure_vehicles needs a lane flow").truth;
        let truth = RankineLanes::<V>::splat(&p);
        let x = V::from_fn(|k| l.states[k.min(last)].x);
        let y = V::from_fn(|k| l.states[k.min(last)].y);
        let s = RankineVortex::scale(&truth, x, y);
        let (fx, fy) = (-s * y, s * x);
        for (k, f) in l.truth_at_states.iter_mut().enumerate() {
            *f = crate::flow::Vec2::new(fx.0[k], fy.0[k]);
            out[2 * k] = fx.0[k];
            out[2 * k + 1] = fy.0[k];
        }
    }
}

struct StepVehicles<'a, F: FlowModel>(&'a mut ClosedLoop<F>);

/// A vehicle field evaluation: `(ẋ, ẏ, θ̇)` per lane, and the saturation and clip masks.
type Field = ([V; 3], <V as Real>::Mask, <V as Real>::Mask);

/// [`wrap_angle`] of every lane (the scalar function, lane by lane, only when some lane
/// left `[−π, π)`: rare, and the same bits).
#[cfg_attr(not(debug_assertions), inline(always))]
fn wrap_lanes<const W: usize>(th: Lanes<W>) -> Lanes<W> {
    use std::f64::consts::PI;
    let outside = Lanes::<W>::or(th.less(Lanes::splat(-PI)), Lanes::<W>::less_eq(Lanes::splat(PI), th));
    if Lanes::<W>::any(outside) { Lanes::<W>::from_fn(|i| wrap_angle(th.0[i])) } else { th }
}

/// An RK4 probe state `s + fh · k`.
#[cfg_attr(not(debug_assertions), inline(always))]
fn probe(s: [V; 3], k: &[V; 3], fh: f64) -> [V; 3] {
    let fh = V::splat(fh);
    [s[0] + fh * k[0], s[1] + fh * k[1], s[2] + fh * k[2]]
}

/// What [`step_vehicles`]' field evaluations share.
struct VehicleField<'a> {
    truth: RankineLanes<V>,
    estimate: RankineLanes<V>,
    shared: bool,
    informed: V,
    n: usize,
    control: &'a FormationControl,
    dynamics: DynamicsConfig,
}

impl VehicleField<'_> {
    /// The vector field at `(x, y, θ)` per lane, `f` the true flow there when known.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn eval(&self, x: V, y: V, th: V, f: Option<[V; 2]>) -> Field {
        let (est, f) = match f {
            Some(f) => (RankineVortex::sample_lanes(&self.estimate, x, y), f),
            None => RankineVortex::pair_lanes(&self.estimate, &self.truth, x, y, self.shared),
        };
        let t = vehicle_terms(th, est, self.dynamics.max_estimated_flow);
        let (v, _) = self.control.commands_vehicle_lanes(
            self.n,
            [x, y],
            t.vel,
            t.course.speed,
            t.course.inv_speed,
            self.informed,
        );
        let (u, saturated) = turn_rate(v, t.course.gain, t.course.drift, self.dynamics.turn_rate_limit);
        let [dx, dy] = derivative_xy(t.heading, f);
        ([dx, dy, u], saturated, t.clipped)
    }
}

impl<F: FlowModel> SimdKernel for StepVehicles<'_, F> {
    type Output = ();
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn run(self) {
        let l = self.0;
        let n = l.states.len();
        let last = n - 1;
        let prep = l.prepared.expect("step_vehicles needs a lane flow");
        let (truth, estimate, shared) =
            (RankineLanes::<V>::splat(&prep.truth), RankineLanes::<V>::splat(&prep.estimate), prep.shared);
        let informed = V::from_fn(|k| l.control.informed[k.min(last)]);
        let gather = |f: &dyn Fn(usize) -> f64| V::from_fn(|k| f(k.min(last)));
        let x = gather(&|k| l.states[k].x);
        let y = gather(&|k| l.states[k].y);
        let th = gather(&|k| l.states[k].theta);
        let cached = l
            .truth_cached
            .then(|| [gather(&|k| l.truth_at_states[k].x), gather(&|k| l.truth_at_states[k].y)]);
        let (control, dynamics) = (&l.control, l.dynamics);
        let ctx = VehicleField { truth, estimate, shared, informed, n, control, dynamics };
        let h = dynamics.dt;
        let (x, y, th, saturated, clipped) = match dynamics.integrator {
            Integrator::Euler => {
                let ([dx, dy, du], sat, clip) = ctx.eval(x, y, th, cached);
                let hs = V::splat(h);
                (x + hs * dx, y + hs * dy, th + hs * du, sat, clip)
            }
            Integrator::Rk4 => {
                let (k1, s1, c1) = ctx.eval(x, y, th, cached);
                let [px, py, pt] = probe([x, y, th], &k1, 0.5 * h);
                let (k2, s2, c2) = ctx.eval(px, py, pt, None);
                let [px, py, pt] = probe([x, y, th], &k2, 0.5 * h);
                let (k3, s3, c3) = ctx.eval(px, py, pt, None);
                let [px, py, pt] = probe([x, y, th], &k3, h);
                let (k4, s4, c4) = ctx.eval(px, py, pt, None);
                let sat = V::or(V::or(s1, s2), V::or(s3, s4));
                let clip = V::or(V::or(c1, c2), V::or(c3, c4));
                (
                    rk4_combine(x, h, k1[0], k2[0], k3[0], k4[0]),
                    rk4_combine(y, h, k1[1], k2[1], k3[1], k4[1]),
                    rk4_combine(th, h, k1[2], k2[2], k3[2], k4[2]),
                    sat,
                    clip,
                )
            }
        };
        let th = wrap_lanes(th);
        for (k, s) in l.states.iter_mut().enumerate() {
            (s.x, s.y, s.theta) = (x.0[k], y.0[k], th.0[k]);
        }
        l.truth_cached = false;
        l.steps_since_reset += 1;
        l.counters.steps += 1;
        l.counters.saturated += saturated.0[..n].iter().filter(|&&m| m != 0).count() as u64;
        l.counters.clipped += clipped.0[..n].iter().filter(|&&m| m != 0).count() as u64;
    }
}

/// Whether the loop's truth and estimate share `r_max` and `μ`: one flow profile serves
/// both ([`RankineVortex::pair_lanes`]).
pub(crate) fn shares_profile<F: FlowModel>(l: &ClosedLoop<F>) -> bool {
    RankineVortex::shares_profile(&l.truth, &l.estimate)
}

/// Whether `loops` can share lanes: at most [`LANES`] of them, at least one, all of a lane
/// flow, the same number of vehicles, integration settings and controller (law, gain,
/// informed flags).
fn compatible<F: FlowModel>(loops: &[ClosedLoop<F>]) -> bool {
    let Some(first) = loops.first() else { return false };
    loops.len() <= LANES
        && loops.iter().all(|l| {
            l.model.lane_flow() == Some(LaneFlow::Rankine)
                && l.states.len() == first.states.len()
                && l.dynamics == first.dynamics
                && l.control.gain.to_bits() == first.control.gain.to_bits()
                && l.control.controller == first.control.controller
                && l.control.informed == first.control.informed
                && l.truth_cached == first.truth_cached
        })
}

impl<'a, const W: usize> LaneLoops<'a, W> {
    /// The loops' current state in lanes (`compatible(loops)` must hold).
    fn gather<F: FlowModel>(loops: &'a [ClosedLoop<F>]) -> Self {
        let first = &loops[0];
        let n = first.states.len();
        let lane = |i: usize| &loops[i.min(loops.len() - 1)];
        let param = |get: &dyn Fn(&ClosedLoop<F>) -> f64| Lanes::<W>::from_fn(|i| get(lane(i)));
        let truth =
            RankineLanes::new([param(&|l| l.truth[0]), param(&|l| l.truth[1]), param(&|l| l.truth[2])]);
        let estimate = RankineLanes::new([
            param(&|l| l.estimate[0]),
            param(&|l| l.estimate[1]),
            param(&|l| l.estimate[2]),
        ]);
        let shared = loops.iter().all(shares_profile);
        let mut states = States::new(n);
        for k in 0..n {
            states.x[k] = Lanes::<W>::from_fn(|i| lane(i).states[k].x);
            states.y[k] = Lanes::<W>::from_fn(|i| lane(i).states[k].y);
            states.th[k] = Lanes::<W>::from_fn(|i| lane(i).states[k].theta);
        }
        let truth_at = (0..n)
            .map(|k| {
                let f = |c: usize| Lanes::<W>::from_fn(|i| lane(i).truth_at_states[k][c]);
                [f(0), f(1)]
            })
            .collect();
        Self {
            control: &first.control,
            dynamics: first.dynamics,
            truth,
            estimate,
            shared,
            rho: param(&|l| l.control.rho),
            omega0: param(&|l| l.control.omega0),
            states,
            stages: [States::new(n), States::new(n), States::new(n), States::new(n)],
            probe: States::new(n),
            truth_at,
            cached: first.truth_cached,
            estimate_at: Vec::with_capacity(n),
            estimate_cached: false,
            field: FieldScratch::new(n),
        }
    }

    /// [`ClosedLoop::measure_true_flow`] of every lane: eq. (22) into
    /// `out[lane][at..at + 2N]`, kept for the next step with the estimated flow's sample
    /// there.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn measure_true_flow(&mut self, out: &mut [Vec<f64>], at: usize) {
        self.estimate_at.clear();
        for k in 0..self.states.x.len() {
            let (x, y) = (self.states.x[k], self.states.y[k]);
            let (est, f) = RankineVortex::pair_lanes(&self.estimate, &self.truth, x, y, self.shared);
            self.estimate_at.push(est);
            self.truth_at[k] = f;
            for (i, o) in out.iter_mut().enumerate() {
                o[at + 2 * k] = f[0].0[i];
                o[at + 2 * k + 1] = f[1].0[i];
            }
        }
        self.cached = true;
        self.estimate_cached = true;
    }

    /// [`ClosedLoop::step`] of every lane.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn step(&mut self) {
        let h = self.dynamics.dt;
        let n = self.states.x.len();
        match self.dynamics.integrator {
            Integrator::Euler => {
                self.field(0, false);
                let k1 = &self.stages[0];
                for k in 0..n {
                    let hs = Lanes::<W>::splat(h);
                    self.states.x[k] = self.states.x[k] + hs * k1.x[k];
                    self.states.y[k] = self.states.y[k] + hs * k1.y[k];
                    self.states.th[k] = self.states.th[k] + hs * k1.th[k];
                }
            }
            Integrator::Rk4 => {
                self.field(0, false);
                for (stage, frac) in [(1, 0.5), (2, 0.5), (3, 1.0)] {
                    let fh = Lanes::<W>::splat(frac * h);
                    for k in 0..n {
                        let d = &self.stages[stage - 1];
                        self.probe.x[k] = self.states.x[k] + fh * d.x[k];
                        self.probe.y[k] = self.states.y[k] + fh * d.y[k];
                        self.probe.th[k] = self.states.th[k] + fh * d.th[k];
                    }
                    self.field(stage, true);
                }
                let [k1, k2, k3, k4] = &self.stages;
                for k in 0..n {
                    let s = &mut self.states;
                    s.x[k] = rk4_combine(s.x[k], h, k1.x[k], k2.x[k], k3.x[k], k4.x[k]);
                    s.y[k] = rk4_combine(s.y[k], h, k1.y[k], k2.y[k], k3.y[k], k4.y[k]);
                    s.th[k] = rk4_combine(s.th[k], h, k1.th[k], k2.th[k], k3.th[k], k4.th[k]);
                }
            }
        }
        for th in &mut self.states.th {
            *th = wrap_lanes(*th);
        }
        self.cached = false;
        self.estimate_cached = false;
    }

    /// The vector field at the states (or the probe) into `stages[stage]`, as
    /// `closed_loop_field`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn field(&mut self, stage: usize, at_probe: bool) {
        let n = self.states.x.len();
        let use_cache = !at_probe && self.cached;
        let max_flow = self.dynamics.max_estimated_flow;
        let at = if at_probe { &self.probe } else { &self.states };
        for k in 0..n {
            let (x, y, th) = (at.x[k], at.y[k], at.th[k]);
            let (est, f) = if use_cache && self.estimate_cached {
                (self.estimate_at[k], self.truth_at[k])
            } else if use_cache {
                (RankineVortex::sample_lanes(&self.estimate, x, y), self.truth_at[k])
            } else {
                RankineVortex::pair_lanes(&self.estimate, &self.truth, x, y, self.shared)
            };
            let t = vehicle_terms(th, est, max_flow);
            self.field.record(k, [x, y], f, &t);
        }
        self.field.command(self.control, self.rho, self.omega0);
        let limit = self.dynamics.turn_rate_limit;
        let out = &mut self.stages[stage];
        for k in 0..n {
            let ([dx, dy, u], _) = self.field.derivative(k, limit);
            out.x[k] = dx;
            out.y[k] = dy;
            out.th[k] = u;
        }
    }
}

/// The outputs (eq. 22, `2N` per grid point, time-major) of every loop at
/// `t = 0, 1, …, steps`, each loop's as [`ClosedLoop::measure_true_flow`] then
/// [`ClosedLoop::step`] give them on its own, bit for bit; `None` when the loops cannot
/// share lanes (`compatible`). The loops themselves are not advanced.
pub(crate) fn trajectories<F: FlowModel>(loops: &[ClosedLoop<F>], steps: usize) -> Option<Vec<Vec<f64>>> {
    if !compatible(loops) {
        return None;
    }
    let p = 2 * loops[0].states.len();
    let mut out: Vec<Vec<f64>> = loops.iter().map(|_| vec![0.0; (steps + 1) * p]).collect();
    // A small group in four lanes (half the work of eight: the sweep's last group).
    if loops.len() <= LANES / 2 {
        with_simd(Simulate::<{ LANES / 2 }> { lanes: LaneLoops::gather(loops), out: &mut out, steps, p });
    } else {
        with_simd(Simulate::<LANES> { lanes: LaneLoops::gather(loops), out: &mut out, steps, p });
    }
    Some(out)
}

/// The loop of [`trajectories`], as a [`SimdKernel`] (compiled for AVX2 where available).
struct Simulate<'a, 'b, const W: usize> {
    lanes: LaneLoops<'a, W>,
    out: &'b mut [Vec<f64>],
    steps: usize,
    p: usize,
}

impl<const W: usize> SimdKernel for Simulate<'_, '_, W> {
    type Output = ();
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn run(mut self) {
        for t in 0..=self.steps {
            if t > 0 {
                self.lanes.step();
            }
            self.lanes.measure_true_flow(self.out, t * self.p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::closed_loop::Integrator;
    use crate::flow::{AnyFlow, RankineVortex};
    use crate::formation::{ControlConfig, Controller, FormationConfig};
    use crate::vehicle::VehicleState;
    use rand::{RngExt, SeedableRng};

    /// A loop of `n` vehicles with random states near the vortex, truth and estimate.
    fn random_loop(
        rng: &mut crate::Rng,
        n: usize,
        control: &ControlConfig,
        dynamics: DynamicsConfig,
    ) -> ClosedLoop<AnyFlow> {
        let truth =
            vec![rng.random_range(10.0..50.0), rng.random_range(0.1..0.9), rng.random_range(0.0..1.5)];
        // Half the loops estimate the truth's r_max and μ (the shared profile), some an
        // estimate faster than the clip limit.
        let estimate = if rng.random::<bool>() {
            vec![truth[0], rng.random_range(0.1..0.99), truth[2]]
        } else {
            vec![rng.random_range(10.0..50.0), rng.random_range(0.1..0.99), rng.random_range(0.0..1.5)]
        };
        let formation = FormationConfig {
            rho: rng.random_range(0.0..80.0),
            radius: rng.random_range(5.0..40.0),
            control: control.clone(),
        };
        let ctl = FormationControl::new(&formation, n).unwrap();
        let states = (0..n)
            .map(|_| {
                VehicleState::new(
                    rng.random_range(-90.0..90.0),
                    rng.random_range(-90.0..90.0),
                    rng.random_range(-3.1..3.1),
                )
            })
            .collect();
        ClosedLoop::new(AnyFlow::Rankine(RankineVortex), truth, estimate, ctl, dynamics, states).unwrap()
    }

    fn scalar_trajectory(mut l: ClosedLoop<AnyFlow>, steps: usize) -> Vec<f64> {
        let p = 2 * l.n_vehicles();
        let mut out = vec![0.0; (steps + 1) * p];
        for (t, y) in out.chunks_exact_mut(p).enumerate() {
            if t > 0 {
                l.step();
            }
            l.measure_true_flow(y);
        }
        out
    }

    /// 1 to 4 loops in lanes give every loop's own trajectory bit for bit: both laws (mixed
    /// informed flags), RK4 and Euler, a binding turn-rate limit, clipped estimates, shared
    /// and separate profiles, vehicles inside and outside the core, angle wraps.
    #[test]
    fn lanes_are_bit_identical_to_loops_stepped_alone() {
        let mut rng = crate::Rng::seed_from_u64(11);
        let mut checked = 0;
        for case in 0..24 {
            let n = 1 + case % 5;
            let controller = if case % 2 == 0 { Controller::Theorem2 } else { Controller::Theorem1 };
            let informed = (case % 3 == 0).then(|| (0..n).map(|k| k % 2 == 0).collect());
            let control = ControlConfig { controller, informed, ..Default::default() };
            let dynamics = DynamicsConfig {
                integrator: if case % 4 == 3 { Integrator::Euler } else { Integrator::Rk4 },
                turn_rate_limit: if case % 3 == 1 { 0.3 } else { 5.0 },
                ..Default::default()
            };
            let count = 1 + case % LANES;
            let loops: Vec<_> = (0..count).map(|_| random_loop(&mut rng, n, &control, dynamics)).collect();
            let steps = 300;
            let got = trajectories(&loops, steps).expect("compatible loops");
            for (i, l) in loops.into_iter().enumerate() {
                let want = scalar_trajectory(l, steps);
                let same = got[i].iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "case {case}, lane {i} of {count}");
                checked += 1;
            }
        }
        assert_eq!(checked, (0..24).map(|c| 1 + c % LANES).sum::<usize>());
    }

    /// The vehicles-in-lanes step gives the vehicle-by-vehicle step's states, counters and
    /// time, bit for bit, for 1 to 8 vehicles, both laws, RK4 and Euler, binding turn-rate
    /// limits, clipped estimates, with and without the cached true flow.
    #[test]
    fn vehicles_in_lanes_step_as_one_by_one() {
        let mut rng = crate::Rng::seed_from_u64(13);
        for case in 0..32 {
            let n = 1 + case % VEHICLE_LANES;
            let controller = if case % 2 == 0 { Controller::Theorem2 } else { Controller::Theorem1 };
            let informed = (case % 3 == 0).then(|| (0..n).map(|k| k % 2 == 1 || n == 1).collect());
            let control = ControlConfig { controller, informed, ..Default::default() };
            let dynamics = DynamicsConfig {
                integrator: if case % 4 == 3 { Integrator::Euler } else { Integrator::Rk4 },
                turn_rate_limit: if case % 3 == 1 { 0.3 } else { 5.0 },
                ..Default::default()
            };
            let mut a = random_loop(&mut rng, n, &control, dynamics);
            let mut b = a.clone();
            let mut out = vec![0.0; 2 * n];
            for t in 0..400 {
                if t % 3 == 0 {
                    a.measure_true_flow(&mut out);
                    // The lanes' measurement = the model's velocity vehicle by vehicle.
                    let mut want = vec![0.0; 2 * n];
                    crate::closed_loop::flow_at(b.model(), b.truth(), b.states(), &mut want);
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&out), bits(&want), "case {case}, step {t}: measurement");
                    b.measure_true_flow(&mut out);
                }
                step_vehicles(&mut a);
                b.step_one_by_one();
                let bits = |l: &ClosedLoop<AnyFlow>| {
                    l.states().iter().flat_map(|s| [s.x, s.y, s.theta]).map(f64::to_bits).collect::<Vec<_>>()
                };
                assert_eq!(bits(&a), bits(&b), "case {case}, step {t}");
            }
            assert_eq!(a.counters(), b.counters(), "case {case}");
            assert_eq!(a.time().to_bits(), b.time().to_bits());
        }
    }

    #[test]
    fn loops_that_cannot_share_lanes_are_refused() {
        let mut rng = crate::Rng::seed_from_u64(12);
        let control = ControlConfig::default();
        let d = DynamicsConfig::default();
        let a = random_loop(&mut rng, 3, &control, d);
        let b = random_loop(&mut rng, 2, &control, d);
        assert!(trajectories(&[a.clone(), b], 3).is_none(), "different N");
        let c = random_loop(&mut rng, 3, &control, DynamicsConfig { dt: 0.05, ..d });
        assert!(trajectories(&[a.clone(), c], 3).is_none(), "different dt");
        assert!(trajectories(&vec![a.clone(); LANES + 1], 3).is_none(), "more than LANES");
        assert!(trajectories::<AnyFlow>(&[], 3).is_none(), "none");
        assert!(trajectories(&[a], 3).is_some());
    }
}
