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

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(4096))]

    /// Eqs. (7)-(8) as written, `f = v_max (ρ/r_max)^(−μ) t̂` outside the core with `powf`,
    /// and the Jacobian `a [[k x y, −1 + k y²], [1 − k x², −k x y]]`, `a = v_max (ρ/r_max)^(−μ)/ρ`,
    /// `k = (μ + 1)/ρ²`: the model's sample (one exponential of `−(μ (ln ρ − ln r_max) + ln ρ)`
    /// and a division by `ρ²`) agrees within 1e-13 of the field's scale, far out too (the
    /// two roundings differ by ~1e-15).
    #[test]
    fn sample_matches_the_textbook_formulas(
        r_max in 1.0f64..100.0,
        v_max in 0.0f64..1.0,
        mu in 0.0f64..5.0,
        q in 0.0f64..30.0,
        angle in -3.2f64..3.2,
    ) {
        let omega = [r_max, v_max, mu];
        let rad = r_max * q;
        let r = on_circle(rad, angle);
        let got = RankineVortex.sample(&omega, r);
        let rho = r.norm();
        let (a, k) = if rho <= r_max {
            (v_max / r_max, 0.0)
        } else {
            (v_max * (rho / r_max).powf(-mu) / rho, (mu + 1.0) / (rho * rho))
        };
        let (x, y) = (r.x, r.y);
        let want_v = Vec2::new(-a * y, a * x);
        let want_j = [a * k * x * y, a * (k * y * y - 1.0), a * (1.0 - k * x * x), -a * k * x * y];
        let got_j = [got.jacobian[(0, 0)], got.jacobian[(0, 1)], got.jacobian[(1, 0)], got.jacobian[(1, 1)]];
        // Relative to the speed and to `a (1 + k ρ²)`, the Jacobian's scale.
        let scale_v = (a * rho).max(f64::MIN_POSITIVE);
        let scale_j = (a * (1.0 + k * rho * rho)).max(f64::MIN_POSITIVE);
        proptest::prop_assert!((got.velocity - want_v).norm() <= 1e-13 * scale_v, "{:?} vs {:?}", got.velocity, want_v);
        for (g, w) in got_j.iter().zip(want_j) {
            proptest::prop_assert!((g - w).abs() <= 1e-13 * scale_j, "{got_j:?} vs {want_j:?}");
        }
    }
}
