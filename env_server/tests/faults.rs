//! Run-time failures through the server (feature `fault-injection`): a mid-segment
//! numerical failure is a `numerical` error reply naming the env, which autoresets on the
//! next step; the reply lists every failed env and carries the other envs' results
//! (`partial`), equal to a batch without the fault; a panic while serving a request is an
//! `internal` error reply and the server keeps serving (an env whose request panicked is
//! dropped with a clear error).
#![cfg(feature = "fault-injection")]

mod common;

use common::{ServerProc, cheap};
use env_server::client::{ClientError, Connection, MakeOptions, PartialStep, RemoteBatch, StepOutput};
use env_server::protocol::{self as p, ErrorKind};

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

fn inject(conn: &Connection, b: &RemoteBatch, env: usize, step: usize) {
    let _: p::CloseReply = conn
        .call("__fault", &serde_json::json!({"v": 1, "env_id": b.env_id(), "env": env, "step": step}))
        .unwrap();
}

fn partial(e: ClientError) -> (ErrorKind, String, PartialStep) {
    match e {
        ClientError::Remote { kind, cause, partial: Some(p), .. } => (kind, cause, *p),
        other => panic!("expected an error reply with `partial`, got {other:?}"),
    }
}

/// Rows of env `i` of a step output (obs row, reward, flags, was_reset).
fn row(o: &StepOutput, d: usize, i: usize) -> (Vec<f32>, f64, bool, bool, bool) {
    (o.obs[i * d..(i + 1) * d].to_vec(), o.rewards[i], o.terminated[i], o.truncated[i], o.was_reset[i])
}

#[test]
fn a_step_failing_for_some_envs_returns_the_others_results() {
    use env_core::batch::AutoReset;
    let server = ServerProc::start(&[]);
    let conn = server.connect();
    for mode in [AutoReset::NextStep, AutoReset::SameStep, AutoReset::Disabled] {
        let mk = || {
            RemoteBatch::make(
                &conn,
                &MakeOptions {
                    overrides: Some(cheap(10.0, 40.0, 8)),
                    num_envs: 4,
                    autoreset: mode,
                    threads: Some(2),
                    ..Default::default()
                },
            )
            .unwrap()
        };
        let (mut faulty, mut reference) = (mk(), mk());
        let d = faulty.obs_dim();
        faulty.reset(Some(7)).unwrap();
        reference.reset(Some(7)).unwrap();
        let actions: Vec<f64> = (0..4).flat_map(|i| common::action(i, 0)).collect();
        inject(&conn, &faulty, 1, 2);
        inject(&conn, &faulty, 3, 0);
        let (k, cause, part) = partial(faulty.step(&actions).unwrap_err());
        let want = reference.step(&actions).unwrap();
        assert_eq!(k, ErrorKind::Numerical, "{mode:?}: {cause}");
        assert!(cause.contains("env 1") && cause.contains("[1, 3]"), "{mode:?}: {cause}");
        let failed: Vec<usize> = part.failed.iter().map(|f| f.env).collect();
        assert_eq!(failed, vec![1, 3], "{mode:?}");
        assert!(
            part.failed.iter().all(|f| f.needs_reset && f.kind == ErrorKind::Numerical),
            "{:?}",
            part.failed
        );
        assert!(part.failed[1].cause.contains("env 3"), "{:?}", part.failed[1]);
        // The envs that did not fail stepped exactly as without the fault.
        for i in [0, 2] {
            assert_eq!(row(&part.output, d, i), row(&want, d, i), "{mode:?}: env {i}");
        }
        assert_eq!(
            part.output.infos.as_ref().unwrap()[0].time,
            want.infos.as_ref().unwrap()[0].time,
            "{mode:?}"
        );
        for i in [1, 3] {
            assert_eq!(
                row(&part.output, d, i),
                (vec![0.0; d], 0.0, false, false, false),
                "{mode:?}: env {i}"
            );
        }
        if mode == AutoReset::Disabled {
            // The failed envs must be reset by the client; then the batch steps again.
            let (k, c) = kind(faulty.step(&actions).unwrap_err());
            assert_eq!(k, ErrorKind::Episode, "{c}");
            let req = p::ResetRequest {
                mask: Some(p::bool_bytes(&[false, true, false, true])),
                ..Default::default()
            };
            faulty.reset_with(&req).unwrap();
            faulty.step(&actions).unwrap();
        } else {
            // The failed envs reset themselves on the next step; the others go on as the
            // reference does.
            let next = faulty.step(&actions).unwrap();
            let want = reference.step(&actions).unwrap();
            assert_eq!(next.was_reset, vec![false, true, false, true], "{mode:?}");
            for i in [0, 2] {
                assert_eq!(row(&next, d, i), row(&want, d, i), "{mode:?}: env {i} after the failure");
            }
        }
        faulty.close().unwrap();
        reference.close().unwrap();
    }
}

#[test]
fn step_batch_carries_the_partial_results_of_a_failing_batch() {
    let server = ServerProc::start(&[]);
    let conn = server.connect();
    let mk = || {
        RemoteBatch::make(
            &conn,
            &MakeOptions { overrides: Some(cheap(10.0, 40.0, 8)), num_envs: 2, ..Default::default() },
        )
        .unwrap()
    };
    let (mut a, mut b) = (mk(), mk());
    a.reset(Some(0)).unwrap();
    b.reset(Some(0)).unwrap();
    inject(&conn, &a, 0, 1);
    let item =
        |env_id| p::StepRequest { v: None, env_id, actions: p::f64_bytes(&[0.2; 4]), infos: Some(false) };
    let r: p::StepBatchReply = conn
        .call("step_batch", &p::StepBatchRequest { v: 1, steps: vec![item(a.env_id()), item(b.env_id())] })
        .unwrap();
    let p::StepResult::Err(e) = &r.results[0] else { panic!("{:?}", r.results[0]) };
    assert_eq!(e.error.kind, ErrorKind::Numerical);
    let failed = e.error.failed.as_ref().expect("failed envs listed");
    assert_eq!(failed.iter().map(|f| f.env).collect::<Vec<_>>(), vec![0]);
    let part = e.error.partial.as_ref().expect("partial results");
    let p::StepResult::Ok(other) = &r.results[1] else { panic!("{:?}", r.results[1]) };
    // Env 1 of `a` and env 1 of `b` are seeded alike and got the same action.
    let d = a.obs_dim();
    let (pa, pb) = (p::f32s("obs", &part.obs).unwrap(), p::f32s("obs", &other.obs).unwrap());
    assert_eq!(pa[d..2 * d], pb[d..2 * d]);
    assert_eq!(pa[..d], vec![0.0; d][..]);
    assert_eq!(a.step(&[0.2; 4]).unwrap().was_reset, vec![true, false]);
}

#[test]
fn a_remote_vector_step_failing_on_one_server_gives_global_indices_and_every_servers_rows() {
    use env_server::client::RemoteVector;
    let a = ServerProc::start(&[]);
    let b = ServerProc::start_in(Some(&a.namespace), &[]);
    let conns = [a.connect(), b.connect()];
    let opts = MakeOptions { overrides: Some(cheap(10.0, 40.0, 8)), num_envs: 5, ..Default::default() };
    let (mut faulty, mut reference) =
        (RemoteVector::make(&conns, &opts).unwrap(), RemoteVector::make(&conns, &opts).unwrap());
    let d = faulty.obs_dim();
    faulty.reset(Some(3)).unwrap();
    reference.reset(Some(3)).unwrap();
    // Envs 0..3 on a, 3..5 on b: env 1 of b's batch is env 4 of the vector.
    let (start, part) = faulty.parts().nth(1).map(|(s, p)| (s, p.env_id())).unwrap();
    assert_eq!(start, 3);
    let _: p::CloseReply =
        conns[1].call("__fault", &serde_json::json!({"v": 1, "env_id": part, "env": 1, "step": 1})).unwrap();
    let actions: Vec<f64> = (0..5).flat_map(|i| common::action(i, 0)).collect();
    let (k, cause, got) = partial(faulty.step(&actions, true).unwrap_err());
    let want = reference.step(&actions, true).unwrap();
    assert_eq!(k, ErrorKind::Numerical, "{cause}");
    assert!(cause.contains(&format!("`{}`", b.id)) && cause.contains("[4]"), "{cause}");
    assert_eq!(got.failed.iter().map(|f| f.env).collect::<Vec<_>>(), vec![4]);
    // Server a's envs (no failure) and b's env 3 stepped as without the fault.
    for i in 0..4 {
        assert_eq!(row(&got.output, d, i), row(&want, d, i), "env {i}");
    }
    assert!(got.output.obs[4 * d..].iter().all(|&x| x == 0.0) && got.output.rewards[4] == 0.0);
    assert_eq!(got.output.infos.as_ref().map(Vec::len), Some(5));
    // Env 4 resets itself on the next step (NEXT_STEP); the vector goes on.
    let next = faulty.step(&actions, false).unwrap();
    assert_eq!(next.was_reset, vec![false, false, false, false, true]);
}
