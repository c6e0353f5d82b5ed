//! Run-time failures through the server (feature `fault-injection`): a mid-segment
//! numerical failure is a `numerical` error reply naming the env, which autoresets on the
//! next step; a panic while serving a request is an `internal` error reply and the server
//! keeps serving (an env whose request panicked is dropped with a clear error).
#![cfg(feature = "fault-injection")]

mod common;

use common::{ServerProc, cheap};
use env_server::client::{ClientError, MakeOptions, RemoteBatch};
use env_server::protocol::ErrorKind;

fn kind(e: ClientError) -> (ErrorKind, String) {
    match e {
        ClientError::Remote { kind, cause, .. } => (kind, cause),
        other => panic!("expected an error reply, got {other}"),
    }
}

#[test]
fn a_numerical_failure_is_an_error_reply_and_the_env_autoresets() {
    let server = ServerProc::start(&[]);
    let conn = server.connect();
    let mut b = RemoteBatch::make(
        &conn,
        &MakeOptions { overrides: Some(cheap(10.0, 50.0, 8)), num_envs: 3, ..Default::default() },
    )
    .unwrap();
    b.reset(Some(0)).unwrap();
    let r: env_server::protocol::CloseReply = conn
        .call("__fault", &serde_json::json!({"v": 1, "env_id": b.env_id(), "env": 1, "step": 3}))
        .unwrap();
    assert!(!r.closed);
    let (k, c) = kind(b.step(&[0.0; 6]).unwrap_err());
    assert_eq!(k, ErrorKind::Numerical);
    assert!(c.contains("env 1"), "{c}");
    let out = b.step(&[0.0; 6]).unwrap();
    assert_eq!(out.was_reset, vec![false, true, false], "env 1 resets itself on the next step");
    assert_eq!(out.rewards[1], 0.0);
    b.step(&[0.0; 6]).unwrap();
}

#[test]
fn a_panic_while_serving_is_an_internal_error_and_the_server_keeps_serving() {
    let mut server = ServerProc::start(&[]);
    let conn = server.connect();
    let mk = || {
        RemoteBatch::make(
            &conn,
            &MakeOptions { overrides: Some(cheap(10.0, 50.0, 8)), num_envs: 2, ..Default::default() },
        )
        .unwrap()
    };
    let (mut a, mut b) = (mk(), mk());
    a.reset(Some(0)).unwrap();
    b.reset(Some(0)).unwrap();
    // Outside any env.
    let e = conn.call::<serde_json::Value>("__panic", &serde_json::json!({"v": 1, "env_id": 0})).unwrap_err();
    let (k, c) = kind(e);
    assert_eq!(k, ErrorKind::Internal);
    assert!(c.contains("injected panic"), "{c}");
    // Inside env a: a is lost (internal, then not_found), b is untouched.
    let e = conn
        .call::<serde_json::Value>("__panic", &serde_json::json!({"v": 1, "env_id": a.env_id()}))
        .unwrap_err();
    assert_eq!(kind(e).0, ErrorKind::Internal);
    let (k, c) = kind(a.step(&[0.0; 4]).unwrap_err());
    assert_eq!(k, ErrorKind::Internal);
    assert!(c.contains("lost"), "{c}");
    assert_eq!(kind(a.step(&[0.0; 4]).unwrap_err()).0, ErrorKind::NotFound);
    b.step(&[0.0; 4]).unwrap();
    assert!(server.running());
    b.close().unwrap();
}
