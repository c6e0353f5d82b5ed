//! Property tests of config merging and parsing (random JSON overrides never panic and
//! always give a valid config or a named error) and of the action mapping round trip.

use env_core::Error;
use env_core::config::{Validate, from_json_str, with_overrides};
use env_core::env::{ActionBounds, EnvConfig, ResetOptions, formation_to_action, map_action};
use proptest::prelude::*;
use serde_json::{Value, json};

/// Field names of the env config and its nested configs, plus junk, so random documents
/// reach deep validation as well as the unknown-key path.
const KEYS: &[&str] = &[
    "n_vehicles",
    "dynamics",
    "dt",
    "integrator",
    "turn_rate_limit",
    "max_estimated_flow",
    "t_opt",
    "t_final",
    "filter",
    "grid",
    "axes",
    "lower",
    "upper",
    "n",
    "sigma",
    "path",
    "truth",
    "kind",
    "flow",
    "model",
    "r_max",
    "v_max",
    "mu",
    "start",
    "centre",
    "spread",
    "x",
    "y",
    "states",
    "control",
    "gain",
    "direction",
    "controller",
    "informed",
    "action",
    "rho",
    "radius",
    "gramian",
    "eps_fraction",
    "eps_floor",
    "centring",
    "reward",
    "compute_xi_true",
    "xi_log10_cap",
    "position_scale",
    "position_clip",
    "fixed",
    "random_rankine",
    "cluster",
    "uniform",
    "rankine",
    "frameskip",
    "",
];

fn scalar() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::from),
        any::<i64>().prop_map(Value::from),
        (-1e6..1e6f64).prop_map(Value::from),
        prop_oneof![Just(0.0), Just(1e300), Just(-1e-300), Just(5e-324), Just(1.0), Just(50.0)]
            .prop_map(Value::from),
        prop::sample::select(KEYS).prop_map(Value::from),
    ]
}

fn document() -> impl Strategy<Value = Value> {
    scalar().prop_recursive(4, 48, 6, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..5).prop_map(Value::Array),
            prop::collection::btree_map(prop::sample::select(KEYS).prop_map(String::from), inner, 0..5)
                .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

/// The error of a bad document must name what is wrong.
fn assert_named(err: &Error) {
    match err {
        Error::Config { field, allowed, .. } => assert!(!field.is_empty() && !allowed.is_empty(), "{err}"),
        Error::Parse { message, .. } => assert!(!message.is_empty(), "{err}"),
        other => panic!("unexpected error kind from a config document: {other:?}"),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn random_overrides_give_a_valid_config_or_a_named_error(doc in document()) {
        match with_overrides(&EnvConfig::paper(), &doc) {
            Ok(cfg) => {
                prop_assert!(cfg.validate().is_ok());
                // What merged and validated round-trips through JSON unchanged.
                let text = serde_json::to_string(&cfg).unwrap();
                prop_assert_eq!(from_json_str::<EnvConfig>(&text).unwrap(), cfg);
            }
            Err(e) => assert_named(&e),
        }
    }

    #[test]
    fn random_documents_parse_or_give_a_named_error(doc in document()) {
        let text = doc.to_string();
        if let Err(e) = from_json_str::<EnvConfig>(&text) {
            assert_named(&e);
        }
        match ResetOptions::from_json(&text) {
            Ok(o) => {
                if let Err(e) = o.validate(&EnvConfig::paper()) {
                    assert_named(&e);
                    prop_assert!(e.field().is_some_and(|f| f.starts_with("options.")), "{}", e);
                }
            }
            Err(e) => {
                assert_named(&e);
                prop_assert!(e.field().is_some_and(|f| f.starts_with("options")), "{}", e);
            }
        }
    }

    #[test]
    fn action_mapping_round_trips_within_f32_steps(
        lo in 0.0..100.0f64, width in 1e-3..200.0f64, rlo in 0.1..50.0f64, rwidth in 1e-3..100.0f64,
        u in 0.0..=1.0f64, v in 0.0..=1.0f64,
    ) {
        let bounds = ActionBounds { rho: [lo, lo + width], radius: [rlo, rlo + rwidth], ..ActionBounds::default() };
        let (rho, radius) = (lo + u * width, rlo + v * rwidth);
        let a = formation_to_action(&bounds, rho, radius, Default::default());
        // The action is a float32 value inside the box ...
        prop_assert!(a.iter().all(|&x| f64::from(x as f32) == x && (-1.0..=1.0).contains(&x)));
        // ... that maps back to the formation within half an f32 step of the span, unclipped.
        let ((r2, rad2), clipped) = map_action(&bounds, &a);
        prop_assert_eq!(clipped, 0);
        prop_assert!((r2 - rho).abs() <= 1e-7 * width + 1e-12, "{} vs {}", r2, rho);
        prop_assert!((rad2 - radius).abs() <= 1e-7 * rwidth + 1e-12, "{} vs {}", rad2, radius);
        // And the action of the mapped formation is the action again, to one f32 step.
        let back = formation_to_action(&bounds, r2, rad2, Default::default());
        for (x, y) in a.iter().zip(back.iter()) {
            prop_assert!((x - y).abs() <= 2.0 * f64::from(f32::EPSILON), "{} vs {}", x, y);
        }
    }

    #[test]
    fn out_of_box_actions_are_clipped_and_counted(a in -10.0..10.0f64, b in -10.0..10.0f64) {
        let bounds = ActionBounds::default();
        let ((rho, radius), clipped) = map_action(&bounds, &[a, b]);
        let outside = u32::from(f64::from(a as f32).abs() > 1.0) + u32::from(f64::from(b as f32).abs() > 1.0);
        prop_assert_eq!(clipped, outside);
        prop_assert!((0.0..=80.0).contains(&rho) && (5.0..=40.0).contains(&radius));
    }
}

#[test]
fn null_overrides_mean_none_and_a_non_object_is_named() {
    assert_eq!(with_overrides(&EnvConfig::paper(), &Value::Null).unwrap(), EnvConfig::paper());
    let err = with_overrides(&EnvConfig::paper(), &json!([1, 2])).unwrap_err();
    assert_eq!(err.field(), Some("overrides"));
}

/// Regression: a config float printed to JSON parsed back 1 ulp off (serde_json without
/// `float_roundtrip`; found by the property test above with `xi_log10_cap`).
#[test]
fn config_json_round_trip_keeps_every_float_bit() {
    let mut cfg = EnvConfig::paper();
    cfg.xi_log10_cap = 130807.82873399765;
    cfg.position_scale = 100.0 + 1e-13;
    let text = serde_json::to_string(&cfg).unwrap();
    let back = from_json_str::<EnvConfig>(&text).unwrap();
    assert_eq!(back.xi_log10_cap.to_bits(), cfg.xi_log10_cap.to_bits());
    assert_eq!(back.position_scale.to_bits(), cfg.position_scale.to_bits());
    assert_eq!(back, cfg);
}
