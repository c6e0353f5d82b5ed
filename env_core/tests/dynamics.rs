//! Vehicles in a moderate flow: eqs. (10)-(13), (16) (derived form), (18) and the control
//! pipeline of the closed loop.

use env_core::Rng;
use env_core::closed_loop::{ClosedLoop, DynamicsConfig, Integrator};
use env_core::flow::{FlowModel, RankineVortex, Vec2};
use env_core::formation::{FormationConfig, FormationControl};
use env_core::vehicle::{
    VehicleState, achieved_course_rate, course_rate_coefficients, heading_for_course, inertial_velocity,
    speed_and_course, speed_on_course, turn_rate_for_course_rate,
};
use rand::{RngExt, SeedableRng};

const OMEGA: [f64; 3] = [30.0, 0.7, 0.6];

fn random_state(rng: &mut Rng) -> VehicleState {
    VehicleState::new(
        rng.random_range(-80.0..80.0),
        rng.random_range(-80.0..80.0),
        rng.random_range(-3.2..3.2),
    )
}

#[test]
fn achieved_course_rate_equals_command_when_estimate_is_truth() {
    let mut rng = Rng::seed_from_u64(11);
    for _ in 0..2000 {
        let s = random_state(&mut rng);
        let v_cmd: f64 = rng.random_range(-1.0..1.0);
        let sample = RankineVortex.sample(&OMEGA, s.position());
        let (gain, drift) = course_rate_coefficients(s.theta, &sample);
        assert!(gain > 0.0, "eq. (16) invertible in a moderate flow");
        let u = turn_rate_for_course_rate(v_cmd, gain, drift);
        let achieved = achieved_course_rate(s.theta, &sample, u);
        assert!((achieved - v_cmd).abs() < 1e-6, "state {s:?}: commanded {v_cmd}, achieved {achieved}");
    }
}

#[test]
fn printed_eq16_without_inverse_speed_misses_the_command() {
    // PAPER_NOTES.md: the printed (16) lacks s⁻¹ on the drift; using it would miss v_k.
    let s = VehicleState::new(35.0, 5.0, 0.4);
    let sample = RankineVortex.sample(&OMEGA, s.position());
    let (gain, drift) = course_rate_coefficients(s.theta, &sample);
    let speed = inertial_velocity(s.theta, sample.velocity).norm();
    let u_printed = turn_rate_for_course_rate(0.1, gain, drift * speed);
    assert!((achieved_course_rate(s.theta, &sample, u_printed) - 0.1).abs() > 1e-4);
}

#[test]
fn speed_from_eq18_equals_inertial_speed() {
    let mut rng = Rng::seed_from_u64(12);
    for _ in 0..2000 {
        let s = random_state(&mut rng);
        let f = RankineVortex.velocity(&OMEGA, s.position());
        let (speed, gamma) = speed_and_course(inertial_velocity(s.theta, f));
        assert!((speed_on_course(f, gamma) - speed).abs() < 1e-12, "state {s:?}");
        // And eq. (18) inverted gives the heading back.
        let theta = heading_for_course(f, gamma);
        assert!((env_core::closed_loop::wrap_angle(theta - s.theta)).abs() < 1e-9);
    }
}

#[test]
fn zero_flow_gives_unit_speed() {
    let zero = [30.0, 0.0, 0.6];
    let mut rng = Rng::seed_from_u64(13);
    for _ in 0..200 {
        let s = random_state(&mut rng);
        let f = RankineVortex.velocity(&zero, s.position());
        assert_eq!(f, Vec2::zeros());
        assert!((inertial_velocity(s.theta, f).norm() - 1.0).abs() < 1e-15);
    }
}

fn one_vehicle_loop(dynamics: DynamicsConfig, estimate: [f64; 3]) -> ClosedLoop<RankineVortex> {
    let control = FormationControl::new(&FormationConfig::default(), 1).unwrap();
    ClosedLoop::new(
        RankineVortex,
        OMEGA.to_vec(),
        estimate.to_vec(),
        control,
        dynamics,
        vec![VehicleState::new(45.0, -10.0, 2.0)],
    )
    .unwrap()
}

#[test]
fn rk4_course_rate_tracks_command_over_a_step() {
    // Integrate a tiny step with RK4 and compare Δγ / dt with the command at the start.
    let dynamics = DynamicsConfig { dt: 1e-4, ..Default::default() };
    let mut sim = one_vehicle_loop(dynamics, OMEGA);
    for _ in 0..50 {
        let s0 = sim.states()[0];
        let f0 = RankineVortex.velocity(&OMEGA, s0.position());
        let (_, g0) = speed_and_course(inertial_velocity(s0.theta, f0));
        // Command the controller would issue now.
        let centres = [Vec2::zeros()];
        let mut c = centres;
        let mut v = [0.0];
        sim.control().course_rate_commands(
            &[s0.position()],
            &[inertial_velocity(s0.theta, f0)],
            &mut c,
            &mut v,
        );
        sim.step();
        let s1 = sim.states()[0];
        let f1 = RankineVortex.velocity(&OMEGA, s1.position());
        let (_, g1) = speed_and_course(inertial_velocity(s1.theta, f1));
        let rate = env_core::closed_loop::wrap_angle(g1 - g0) / 1e-4;
        assert!((rate - v[0]).abs() < 1e-3 * v[0].abs().max(1.0), "{rate} vs {}", v[0]);
    }
}

#[test]
fn euler_and_rk4_agree_for_small_steps() {
    let mut a = one_vehicle_loop(
        DynamicsConfig { dt: 0.001, integrator: Integrator::Euler, ..Default::default() },
        OMEGA,
    );
    let mut b = one_vehicle_loop(DynamicsConfig { dt: 0.001, ..Default::default() }, OMEGA);
    for _ in 0..5000 {
        a.step();
        b.step();
    }
    let (sa, sb) = (a.states()[0], b.states()[0]);
    assert!((sa.position() - sb.position()).norm() < 0.05, "{sa:?} vs {sb:?}");
    assert!((a.time() - 5.0).abs() < 1e-9);
}

#[test]
fn estimate_at_unit_speed_is_clipped_and_counted_not_nan() {
    // The prior box reaches v_max = 1: the controller must stay finite.
    let mut sim = one_vehicle_loop(DynamicsConfig::default(), [30.0, 1.0, 0.0]);
    for _ in 0..500 {
        sim.step();
        assert!(sim.states()[0].is_finite());
    }
    assert!(sim.counters().clipped > 0, "estimate above the limit must be clipped");
    let mut sim = one_vehicle_loop(DynamicsConfig::default(), [30.0, 3.0, 0.0]);
    for _ in 0..500 {
        sim.step();
        assert!(sim.states()[0].is_finite());
    }
    assert!(sim.counters().clipped > 0);
}

#[test]
fn turn_rate_limit_saturates_and_counts() {
    let dynamics = DynamicsConfig { turn_rate_limit: 0.05, ..Default::default() };
    let mut sim = one_vehicle_loop(dynamics, OMEGA);
    let mut prev = sim.states()[0].theta;
    for _ in 0..300 {
        sim.step();
        let th = sim.states()[0].theta;
        assert!(env_core::closed_loop::wrap_angle(th - prev).abs() <= 0.05 * 0.1 + 1e-12);
        prev = th;
    }
    assert!(sim.counters().saturated > 0);
    assert_eq!(sim.counters().steps, 300);
}
