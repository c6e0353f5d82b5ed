//! Configuration: TOML and JSON round trips, and every invalid case rejected with an error
//! naming the field.

use env_core::Error;
use env_core::config::{ClosedLoopConfig, from_json_str, from_path, from_toml_str};

fn field_of(err: Error) -> String {
    match err {
        Error::Config { field, .. } => field,
        other => panic!("expected a config error, got {other}"),
    }
}

const PAPER_FIG2_TOML: &str = r#"
n_vehicles = 6
flow = { model = "rankine", r_max = 30.0, v_max = 0.7, mu = 0.6 }

[dynamics]
dt = 0.1
integrator = "rk4"

[formation]
rho = 30.0
radius = 10.0

[formation.control]
gain = 0.1
direction = 1
controller = "theorem2"
informed = [true, true, true, false, false, false]

[start]
kind = "uniform"
x = [-50.0, 50.0]
y = [-50.0, 50.0]
"#;

#[test]
fn toml_and_json_give_the_same_config() {
    let from_toml: ClosedLoopConfig = from_toml_str(PAPER_FIG2_TOML).unwrap();
    let json = serde_json::to_string(&from_toml).unwrap();
    let from_json: ClosedLoopConfig = from_json_str(&json).unwrap();
    assert_eq!(from_toml, from_json);
    assert_eq!(
        from_toml.formation.control.informed.as_deref(),
        Some(&[true, true, true, false, false, false][..])
    );
    // Defaults fill what is left out.
    let minimal: ClosedLoopConfig = from_toml_str("n_vehicles = 3").unwrap();
    assert_eq!(minimal.dynamics.dt, 0.1);
}

#[test]
fn files_load_by_extension() {
    let dir = std::env::temp_dir().join(format!("vortex-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let toml_path = dir.join("fig2.toml");
    std::fs::write(&toml_path, PAPER_FIG2_TOML).unwrap();
    let cfg: ClosedLoopConfig = from_path(&toml_path).unwrap();
    let json_path = dir.join("fig2.json");
    std::fs::write(&json_path, serde_json::to_string(&cfg).unwrap()).unwrap();
    assert_eq!(from_path::<ClosedLoopConfig>(&json_path).unwrap(), cfg);
    let missing = from_path::<ClosedLoopConfig>(dir.join("nope.toml")).unwrap_err();
    assert!(matches!(missing, Error::Io { .. }));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Each invalid case: (TOML document, field the error must name).
const INVALID: &[(&str, &str)] = &[
    // v_max ≥ 1 breaks the moderate-flow model.
    (r#"flow = { model = "rankine", r_max = 30.0, v_max = 1.0, mu = 0.6 }"#, "flow.v_max"),
    (r#"flow = { model = "rankine", r_max = 30.0, v_max = 1.5, mu = 0.6 }"#, "flow.v_max"),
    (r#"flow = { model = "rankine", r_max = 0.0, v_max = 0.5, mu = 0.6 }"#, "flow.r_max"),
    (r#"flow = { model = "rankine", r_max = 30.0, v_max = 0.5, mu = -0.1 }"#, "flow.mu"),
    (r#"flow = { model = "rankine", r_max = inf, v_max = 0.5, mu = 0.6 }"#, "flow.r_max"),
    (r#"flow = { model = "rankine", r_max = nan, v_max = 0.5, mu = 0.6 }"#, "flow.r_max"),
    ("dynamics = { dt = 0.0 }", "dynamics.dt"),
    ("dynamics = { dt = -0.1 }", "dynamics.dt"),
    ("dynamics = { dt = nan }", "dynamics.dt"),
    ("dynamics = { dt = inf }", "dynamics.dt"),
    ("dynamics = { turn_rate_limit = 0.0 }", "dynamics.turn_rate_limit"),
    ("dynamics = { max_estimated_flow = 1.0 }", "dynamics.max_estimated_flow"),
    ("n_vehicles = 0", "n_vehicles"),
    ("formation = { rho = -1.0 }", "formation.rho"),
    ("formation = { rho = nan }", "formation.rho"),
    ("formation = { radius = 0.0 }", "formation.radius"),
    ("formation = { control = { gain = inf } }", "formation.control.gain"),
    (
        "n_vehicles = 2\nformation = { control = { informed = [true, false, true] } }",
        "formation.control.informed",
    ),
    ("n_vehicles = 2\nformation = { control = { informed = [false, false] } }", "formation.control.informed"),
    (r#"start = { kind = "cluster", centre = [0.0, 60.0], spread = -1.0 }"#, "start.spread"),
    (r#"start = { kind = "uniform", x = [10.0, -10.0], y = [0.0, 1.0] }"#, "start.x"),
    (r#"estimate = { model = "rankine", r_max = 30.0, v_max = nan, mu = 0.6 }"#, "estimate.v_max"),
];

#[test]
fn invalid_values_name_their_field() {
    for (doc, field) in INVALID {
        let err = from_toml_str::<ClosedLoopConfig>(doc).expect_err(doc);
        let message = err.to_string();
        assert_eq!(field_of(err), *field, "document: {doc}");
        assert!(message.contains(field) && message.contains("allowed"), "{message}");
    }
}

#[test]
fn estimate_may_exceed_unit_speed_but_truth_may_not() {
    // The prior box reaches v_max = 1: an estimate there is legal (the controller clips it).
    from_toml_str::<ClosedLoopConfig>(
        r#"estimate = { model = "rankine", r_max = 30.0, v_max = 1.0, mu = 0.6 }"#,
    )
    .unwrap();
}

#[test]
fn unknown_keys_are_rejected_by_name() {
    for (doc, key) in [
        ("n_vehicle = 3", "n_vehicle"),
        ("dynamics = { dt = 0.1, step = 2 }", "step"),
        ("formation = { rho = 30.0, omega = 0.1 }", "omega"),
        // The controller settings sit under `formation.control`, not flat.
        ("formation = { rho = 30.0, gain = 0.1 }", "gain"),
        ("formation = { control = { gain = 0.1, rho = 30.0 } }", "rho"),
        (r#"flow = { model = "rankine", r_max = 30.0, v_max = 0.5, mu = 0.6, x0 = 1.0 }"#, "x0"),
        (r#"start = { kind = "cluster", centre = [0.0, 0.0], spread = 1.0, n = 3 }"#, "n"),
    ] {
        let err = from_toml_str::<ClosedLoopConfig>(doc).expect_err(doc);
        let message = err.to_string();
        assert!(matches!(err, Error::Parse { .. }), "{doc}: {message}");
        assert!(message.contains(&format!("unknown field `{key}`")), "{doc}: {message}");
        let json = toml::from_str::<toml::Value>(doc).map(|v| serde_json::to_string(&v).unwrap()).unwrap();
        let message = from_json_str::<ClosedLoopConfig>(&json).unwrap_err().to_string();
        assert!(message.contains(&format!("unknown field `{key}`")), "JSON {json}: {message}");
    }
}

#[test]
fn bad_enum_values_are_rejected() {
    for (doc, path) in [
        ("formation = { control = { direction = 0 } }", "formation.control.direction"),
        (r#"formation = { control = { controller = "theorem3" } }"#, "formation.control.controller"),
        (r#"dynamics = { integrator = "rk45" }"#, "dynamics.integrator"),
        (r#"flow = { model = "lamb_oseen", r_max = 30.0, v_max = 0.5, mu = 0.6 }"#, "flow.model"),
        ("n_vehicles = -2", "n_vehicles"),
    ] {
        let err = from_toml_str::<ClosedLoopConfig>(doc).expect_err(doc);
        assert!(matches!(err, Error::Parse { .. }), "{doc}");
        // The message names where the bad value sits.
        assert!(err.to_string().contains(&format!("`{path}`")), "{doc}: {err}");
    }
}

#[test]
fn overrides_merge_deeply_and_switch_variants() {
    use env_core::config::with_overrides;
    use serde_json::json;
    let base = ClosedLoopConfig::default();
    let cfg = with_overrides(&base, &json!({"dynamics": {"dt": 0.05}, "formation": {"rho": 40.0}})).unwrap();
    assert_eq!(cfg.dynamics.dt, 0.05);
    assert_eq!(cfg.dynamics.turn_rate_limit, base.dynamics.turn_rate_limit, "siblings kept");
    assert_eq!(cfg.formation.rho, 40.0);
    assert_eq!(cfg.formation.radius, base.formation.radius);
    let cfg =
        with_overrides(&base, &json!({"start": {"kind": "cluster", "centre": [0.0, 60.0], "spread": 3.0}}))
            .unwrap();
    assert!(matches!(cfg.start, env_core::config::StartConfig::Cluster { .. }));
    // Unknown keys and bad values are named.
    let err = with_overrides(&base, &json!({"dynamics": {"dtt": 0.1}})).unwrap_err();
    assert!(err.to_string().contains("unknown field `dtt`"), "{err}");
    let err = with_overrides(&base, &json!({"flow": {"v_max": 1.0}})).unwrap_err();
    assert_eq!(err.field(), Some("flow.v_max"));
    assert!(with_overrides(&base, &json!([1, 2])).is_err());
}

#[test]
fn null_overrides_mean_no_overrides() {
    let base = ClosedLoopConfig::default();
    assert_eq!(env_core::config::with_overrides(&base, &serde_json::Value::Null).unwrap(), base);
}
