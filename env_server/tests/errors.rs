//! Bad requests get error replies naming their cause, and the server keeps serving:
//! malformed payloads, wrong or missing version, unknown fields / env ids / operations,
//! wrong action shape, NaN actions, bad configs, `make` over `--max-envs`.

mod common;

use common::{ServerProc, cheap};
use env_server::client::{ClientError, MakeOptions, RemoteBatch, decode_reply};
use env_server::protocol::{self as p, ErrorKind};

/// The error of a raw request (panics on anything but an error reply).
fn raw_error(conn: &env_server::client::Connection, op: &str, payload: Vec<u8>) -> (ErrorKind, String) {
    let bytes = conn.call_raw(op, payload).expect("a reply");
    match decode_reply::<serde_json::Value>(op, &bytes) {
        Err(ClientError::Remote { kind, cause, remedy, .. }) => {
            assert!(!remedy.is_empty());
            (kind, cause)
        }
        other => panic!("`{op}`: expected an error reply, got {other:?}"),
    }
}

fn remote_error(e: ClientError) -> (ErrorKind, String) {
    match e {
        ClientError::Remote { kind, cause, .. } => (kind, cause),
        other => panic!("expected an error reply, got {other}"),
    }
}

fn mp(v: serde_json::Value) -> Vec<u8> {
    rmp_serde::to_vec_named(&v).unwrap()
}

#[test]
fn bad_requests_get_error_replies_and_the_server_keeps_serving() {
    let server = ServerProc::start(&["--max-envs", "4"]);
    let conn = server.connect();
    let kw = cheap(10.0, 30.0, 8);
    let mut b = RemoteBatch::make(
        &conn,
        &MakeOptions { overrides: Some(kw.clone()), num_envs: 2, ..Default::default() },
    )
    .unwrap();
    b.reset(Some(0)).unwrap();
    let id = b.env_id();

    // Malformed payloads.
    let (k, c) = raw_error(&conn, "step", vec![0xc1, 0xff, 0x00]);
    assert_eq!(k, ErrorKind::Protocol, "{c}");
    assert!(c.contains("MessagePack"), "{c}");
    let (k, c) = raw_error(&conn, "reset", vec![]);
    assert_eq!(k, ErrorKind::Protocol, "{c}");
    assert!(c.contains("empty payload"), "{c}");
    let (k, c) = raw_error(&conn, "spec", mp(serde_json::json!([1, 2, 3])));
    assert_eq!(k, ErrorKind::Protocol, "{c}");
    // Version.
    let (k, c) = raw_error(&conn, "spec", mp(serde_json::json!({"env_id": id})));
    assert_eq!(k, ErrorKind::Protocol);
    assert!(c.contains("missing field `v`"), "{c}");
    let (k, c) = raw_error(&conn, "spec", mp(serde_json::json!({"v": 2, "env_id": id})));
    assert_eq!(k, ErrorKind::Protocol);
    assert!(c.contains("v = 2") && c.contains("v = 1"), "{c}");
    // Unknown field, missing field, wrong type.
    let (k, c) = raw_error(&conn, "spec", mp(serde_json::json!({"v": 1, "env_id": id, "envid": 3})));
    assert_eq!(k, ErrorKind::Protocol);
    assert!(c.contains("envid"), "{c}");
    let (k, c) = raw_error(&conn, "close", mp(serde_json::json!({"v": 1})));
    assert_eq!(k, ErrorKind::Protocol);
    assert!(c.contains("env_id"), "{c}");
    let (k, c) = raw_error(&conn, "spec", mp(serde_json::json!({"v": 1, "env_id": "three"})));
    assert_eq!(k, ErrorKind::Protocol, "{c}");
    // Unknown env id and operation.
    let (k, c) = raw_error(&conn, "spec", mp(serde_json::json!({"v": 1, "env_id": 999})));
    assert_eq!(k, ErrorKind::NotFound);
    assert!(c.contains("999"), "{c}");
    let (k, c) = raw_error(&conn, "teleport", mp(serde_json::json!({"v": 1})));
    assert_eq!(k, ErrorKind::NotFound);
    assert!(c.contains("teleport"), "{c}");

    // Wrong action shape: 3 values for 2 envs, and a byte string of 12 bytes.
    let (k, c) = remote_error(b.step(&[0.0, 0.0, 0.0]).unwrap_err());
    assert_eq!(k, ErrorKind::Action);
    assert!(c.contains("3 values") && c.contains("expected 4"), "{c}");
    let req = p::StepRequest {
        v: Some(1),
        env_id: id,
        actions: serde_bytes::ByteBuf::from(vec![0u8; 12]),
        infos: None,
    };
    let (k, c) = raw_error(&conn, "step", p::encode(&req));
    assert_eq!(k, ErrorKind::Action);
    assert!(c.contains("12 bytes"), "{c}");
    // NaN in env 1, component 1: named, and no env moved.
    let (k, c) = remote_error(b.step(&[0.0, 0.0, 0.5, f64::NAN]).unwrap_err());
    assert_eq!(k, ErrorKind::Action);
    assert!(c.contains("env 1") && c.contains("component 1"), "{c}");
    // A bad mask byte, both seed kinds, a bad reset option.
    let req = serde_json::json!({"v": 1, "env_id": id, "mask": serde_bytes::ByteBuf::from(vec![1u8, 7])});
    let (k, c) = raw_error(&conn, "reset", rmp_serde::to_vec_named(&req).unwrap());
    assert_eq!(k, ErrorKind::Protocol);
    assert!(c.contains("mask[1]"), "{c}");
    let (k, c) =
        raw_error(&conn, "reset", mp(serde_json::json!({"v": 1, "env_id": id, "seed": 1, "seeds": [1, 2]})));
    assert_eq!(k, ErrorKind::Config, "{c}");
    let (k, c) = raw_error(
        &conn,
        "reset",
        mp(serde_json::json!({"v": 1, "env_id": id, "options": {"truht": [1, 2, 3]}})),
    );
    assert_eq!(k, ErrorKind::Config);
    assert!(c.contains("truht"), "{c}");
    // A bad policy spec.
    let (k, c) = remote_error(b.plan("oracle").unwrap_err());
    assert_eq!(k, ErrorKind::Config);
    assert!(c.contains("policy") && c.contains("planner"), "{c}");

    // Bad configs name the field.
    let bad = |o: serde_json::Value| {
        remote_error(
            RemoteBatch::make(&conn, &MakeOptions { overrides: Some(o), num_envs: 1, ..Default::default() })
                .unwrap_err(),
        )
    };
    let (k, c) = bad(serde_json::json!({"t_final": -1.0}));
    assert_eq!(k, ErrorKind::Config);
    assert!(c.contains("t_final"), "{c}");
    let (k, c) = bad(serde_json::json!({"flow_model": 1}));
    assert_eq!(k, ErrorKind::Config);
    assert!(c.contains("flow_model"), "{c}");
    let (k, c) = remote_error(
        RemoteBatch::make(&conn, &MakeOptions { scenario: Some("mars".into()), ..Default::default() })
            .unwrap_err(),
    );
    assert_eq!(k, ErrorKind::Config);
    assert!(c.contains("scenario"), "{c}");

    // Capacity: 2 hosted of 4; 3 more refused, 2 more fit, then 1 more refused.
    let mk = |n| {
        RemoteBatch::make(
            &conn,
            &MakeOptions { overrides: Some(kw.clone()), num_envs: n, ..Default::default() },
        )
    };
    let (k, c) = remote_error(mk(3).unwrap_err());
    assert_eq!(k, ErrorKind::Capacity);
    assert!(c.contains("--max-envs") && c.contains("at most 4"), "{c}");
    let b2 = mk(2).unwrap();
    assert_eq!(remote_error(mk(1).unwrap_err()).0, ErrorKind::Capacity);
    b2.close().unwrap();
    let b3 = mk(1).unwrap();

    // After all that, the first batch still steps normally.
    let out = b.step(&[0.1, 0.2, 0.3, 0.4]).unwrap();
    assert_eq!(out.rewards.len(), 2);
    assert!(out.rewards.iter().all(|r| r.is_finite()));
    // Closing twice: the second is not_found.
    let id3 = b3.env_id();
    b3.close().unwrap();
    let (k, _) = raw_error(&conn, "close", mp(serde_json::json!({"v": 1, "env_id": id3})));
    assert_eq!(k, ErrorKind::NotFound);
    b.close().unwrap();
}

#[test]
fn episode_errors_under_disabled_autoreset_and_masked_reset() {
    let server = ServerProc::start(&[]);
    let conn = server.connect();
    let mut b = RemoteBatch::make(
        &conn,
        &MakeOptions {
            overrides: Some(cheap(10.0, 20.0, 8)),
            num_envs: 2,
            autoreset: env_core::batch::AutoReset::Disabled,
            ..Default::default()
        },
    )
    .unwrap();
    // Never reset: an episode error.
    let (k, c) = remote_error(b.step(&[0.0; 4]).unwrap_err());
    assert_eq!(k, ErrorKind::Episode, "{c}");
    b.reset(Some(1)).unwrap();
    b.step(&[0.0; 4]).unwrap();
    let last = b.step(&[0.0; 4]).unwrap();
    assert!(last.truncated.iter().chain(&last.terminated).any(|&x| x), "2 decisions end the episode");
    let (k, c) = remote_error(b.step(&[0.0; 4]).unwrap_err());
    assert_eq!(k, ErrorKind::Episode);
    assert!(c.contains("reset"), "{c}");
    // A masked reset of both envs with per-env seeds and options.
    let req = p::ResetRequest {
        seeds: Some(vec![Some(5), None]),
        mask: Some(p::bool_bytes(&[true, true])),
        options: Some(serde_json::json!([{"truth": [30.0, 0.5, 0.8]}, null])),
        ..Default::default()
    };
    let (obs, infos) = b.reset_with(&req).unwrap();
    assert_eq!(obs.len(), 2 * b.obs_dim());
    assert_eq!(infos.unwrap()[0].truth, vec![30.0, 0.5, 0.8]);
    b.step(&[0.0; 4]).unwrap();
}

#[test]
fn an_oversized_request_is_refused_naming_the_cap_and_the_server_keeps_serving() {
    let server = ServerProc::start(&["--max-request-bytes", "4096"]);
    let conn = server.connect();
    let mut b = RemoteBatch::make(
        &conn,
        &MakeOptions { overrides: Some(cheap(10.0, 30.0, 8)), num_envs: 2, ..Default::default() },
    )
    .unwrap();
    b.reset(Some(0)).unwrap();
    // 1000 f64 actions for 2 envs: 8000 bytes of actions, over the cap before any decoding.
    let req =
        p::StepRequest { v: Some(1), env_id: b.env_id(), actions: p::f64_bytes(&[0.0; 1000]), infos: None };
    let bytes = p::encode(&req);
    let (k, c) = raw_error(&conn, "step", bytes.clone());
    assert_eq!(k, ErrorKind::Capacity, "{c}");
    assert!(c.contains(&format!("{} bytes", bytes.len())) && c.contains("--max-request-bytes = 4096"), "{c}");
    // Garbage over the cap is refused the same way (the size check comes first).
    let (k, c) = raw_error(&conn, "make", vec![0xc1; 5000]);
    assert_eq!(k, ErrorKind::Capacity, "{c}");
    assert!(c.contains("5000 bytes"), "{c}");
    // The same batch keeps stepping; a request just under the cap is decoded normally.
    b.step(&[0.1; 4]).unwrap();
    let under = p::StepRequest { actions: p::f64_bytes(&[0.0; 500]), ..req };
    assert!(p::encode(&under).len() <= 4096);
    let (k, c) = raw_error(&conn, "step", p::encode(&under));
    assert_eq!(k, ErrorKind::Action, "{c}");
    assert!(c.contains("500 values"), "{c}");
}

#[test]
fn bad_server_options_are_refused_by_name() {
    use env_server::server::{Server, ServerError, ServerOptions};
    let opts = ServerOptions { max_request_bytes: 10, ..ServerOptions::default() };
    let err = Server::start(&opts).unwrap_err();
    assert!(matches!(err, ServerError::Option("max-request-bytes", _)), "{err}");
    assert!(err.to_string().contains("1024"), "{err}");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_env_server"))
        .args(["serve", "--listen", "tls/127.0.0.1:1", "--namespace", "badopts"])
        .output()
        .unwrap();
    // A bad option is a usage error (status 2), as a bad --lease-secs.
    assert_eq!(out.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(msg.contains("tls-cert"), "{msg}");
}
