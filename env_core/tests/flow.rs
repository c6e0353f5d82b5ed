//! The Rankine vortex, eqs. (7)-(8): continuity, bound, Jacobian, origin.

use env_core::flow::{FlowModel, RankineVortex, Vec2};

const OMEGAS: [[f64; 3]; 4] = [[30.0, 0.7, 0.6], [30.0, 0.5, 0.8], [5.0, 0.99, 0.0], [80.0, 0.3, 1.0]];

fn on_circle(radius: f64, angle: f64) -> Vec2 {
    Vec2::new(radius * angle.cos(), radius * angle.sin())
}

#[test]
fn velocity_is_continuous_at_r_max() {
    for omega in OMEGAS {
        let r_max = omega[0];
        for i in 0..24 {
            let a = i as f64 * 0.27;
            let inside = RankineVortex.velocity(&omega, on_circle(r_max * (1.0 - 1e-9), a));
            let outside = RankineVortex.velocity(&omega, on_circle(r_max * (1.0 + 1e-9), a));
            assert!((inside - outside).norm() < 1e-8 * omega[1].max(1e-3), "Ω = {omega:?}, angle {a}");
            // Both equal v_max t̂ at r_max.
            let expect = Vec2::new(-a.sin(), a.cos()) * omega[1];
            assert!((inside - expect).norm() < 1e-8);
        }
    }
}

#[test]
fn speed_never_exceeds_v_max() {
    for omega in OMEGAS {
        let mut seen_max: f64 = 0.0;
        for i in 0..400 {
            for j in 0..16 {
                let r = on_circle(i as f64 * 0.5, j as f64 * 0.4);
                let s = RankineVortex.velocity(&omega, r).norm();
                assert!(s <= omega[1] * (1.0 + 1e-12), "Ω = {omega:?} at {r:?}: {s}");
                seen_max = seen_max.max(s);
            }
        }
        assert!((seen_max - omega[1]).abs() < 1e-9, "max reached at r_max");
        assert_eq!(RankineVortex.max_speed(&omega), omega[1]);
    }
}

#[test]
fn jacobian_matches_central_differences() {
    let h = 1e-6;
    for omega in OMEGAS {
        for (rad, a) in
            [(0.3, 0.1), (10.0, 2.0), (0.7 * omega[0], -1.0), (1.3 * omega[0], 0.5), (3.0 * omega[0], 4.0)]
        {
            let r = on_circle(rad, a);
            let sample = RankineVortex.sample(&omega, r);
            assert_eq!(sample.velocity, RankineVortex.velocity(&omega, r));
            for (col, e) in [Vec2::new(h, 0.0), Vec2::new(0.0, h)].into_iter().enumerate() {
                let fd = (RankineVortex.velocity(&omega, r + e) - RankineVortex.velocity(&omega, r - e))
                    / (2.0 * h);
                let an = sample.jacobian.column(col);
                assert!((fd - an).norm() < 1e-7, "Ω = {omega:?}, r = {r:?}, col {col}: fd {fd:?} vs {an:?}");
            }
        }
    }
}

#[test]
fn finite_at_origin() {
    for omega in OMEGAS {
        let s = RankineVortex.sample(&omega, Vec2::zeros());
        assert_eq!(s.velocity, Vec2::zeros());
        assert!(s.jacobian.iter().all(|v| v.is_finite()));
        // Solid-body rotation: J = (v_max / r_max) [[0, -1], [1, 0]].
        let a = omega[1] / omega[0];
        assert!((s.jacobian[(1, 0)] - a).abs() < 1e-15 && (s.jacobian[(0, 1)] + a).abs() < 1e-15);
    }
}

#[test]
fn jacobian_jumps_at_r_max() {
    // The reason monotone-Lyapunov tests must skip r_max crossings.
    let omega = [30.0, 0.7, 0.6];
    let r_in = RankineVortex.sample(&omega, on_circle(30.0 - 1e-9, 0.3)).jacobian;
    let r_out = RankineVortex.sample(&omega, on_circle(30.0 + 1e-9, 0.3)).jacobian;
    assert!((r_in - r_out).norm() > 1e-3);
}
