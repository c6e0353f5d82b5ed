//! Server loss, leases and discovery: a killed server makes the client fail within its
//! timeout (never hang); a client's envs are freed when its liveliness token vanishes; idle
//! envs are freed after the idle lease; a client finds a server by namespace alone.

mod common;

use common::{ServerProc, cheap};
use env_server::client::{ClientError, ClientOptions, Connection, MakeOptions, RemoteBatch};
use env_server::protocol::{self as p, ErrorKind};
use std::time::{Duration, Instant};

fn raw_make(conn: &Connection, client_id: Option<String>) -> u64 {
    let req = p::MakeRequest { v: 1, overrides: Some(cheap(10.0, 30.0, 8)), client_id, ..Default::default() };
    conn.call::<p::SpecReply>("make", &req).unwrap().env_id
}

fn spec(conn: &Connection, env_id: u64) -> Result<p::SpecReply, ClientError> {
    conn.call("spec", &p::EnvRequest { v: 1, env_id })
}

#[test]
fn a_killed_server_fails_the_client_within_its_timeout() {
    let mut server = ServerProc::start(&[]);
    let timeout = Duration::from_secs(3);
    let conn = Connection::open(&server.options(timeout)).unwrap();
    let mut b = RemoteBatch::make(
        &conn,
        &MakeOptions { overrides: Some(cheap(10.0, 30.0, 8)), num_envs: 2, ..Default::default() },
    )
    .unwrap();
    b.reset(Some(0)).unwrap();
    server.kill();
    let t0 = Instant::now();
    let err = b.step(&[0.0; 4]).unwrap_err();
    let took = t0.elapsed();
    assert!(took < timeout + Duration::from_secs(1), "took {took:?}: {err}");
    assert!(
        matches!(
            err,
            ClientError::ServerLost { .. } | ClientError::NoReply { .. } | ClientError::Timeout { .. }
        ),
        "{err}"
    );
    // Later calls fail fast once the server's token is seen to vanish.
    let deadline = Instant::now() + Duration::from_secs(10);
    while !conn.server_lost() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(conn.server_lost(), "the server's liveliness token should vanish");
    let t0 = Instant::now();
    let err = b.step(&[0.0; 4]).unwrap_err();
    assert!(matches!(err, ClientError::ServerLost { .. }), "{err}");
    assert!(t0.elapsed() < Duration::from_millis(100));
    std::mem::forget(b); // no best-effort close to a dead server
}

#[test]
fn no_server_is_an_error_within_the_timeout() {
    let server = ServerProc::start(&[]);
    let mut opts = server.options(Duration::from_secs(2));
    opts.server_id = Some("nobody".into());
    let t0 = Instant::now();
    let err = Connection::open(&opts).unwrap_err();
    assert!(matches!(err, ClientError::NoReply { .. }), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(4), "{:?}", t0.elapsed());
}

#[test]
fn a_vanished_client_token_frees_its_envs() {
    let server = ServerProc::start(&[]);
    let a = server.connect();
    let b = server.connect();
    let owned = raw_make(&a, Some(a.client_id().to_string()));
    let unowned = raw_make(&a, None);
    assert!(spec(&b, owned).is_ok());
    drop(a); // closes the session: its token vanishes
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        match spec(&b, owned) {
            Err(ClientError::Remote { kind: ErrorKind::NotFound, .. }) => break,
            Ok(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
            other => panic!("env {owned} not freed after its client left: {other:?}"),
        }
    }
    assert!(spec(&b, unowned).is_ok(), "an env without client_id has only the idle lease");
}

#[test]
fn idle_envs_are_freed_after_the_lease() {
    let server = ServerProc::start(&["--lease-secs", "0.4"]);
    let conn = server.connect();
    let id = raw_make(&conn, None);
    let kept = raw_make(&conn, None);
    // Touch `kept` more often than the lease; leave `id` alone.
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(1200) {
        spec(&conn, kept).unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
    match spec(&conn, id) {
        Err(ClientError::Remote { kind: ErrorKind::NotFound, .. }) => {}
        other => panic!("idle env not freed: {other:?}"),
    }
    assert!(spec(&conn, kept).is_ok());
}

#[test]
fn a_client_finds_a_server_by_namespace() {
    let server = ServerProc::start(&[]);
    let opts = ClientOptions { server_id: None, ..server.options(Duration::from_secs(10)) };
    let conn = Connection::open(&opts).unwrap();
    assert_eq!(conn.server_id(), server.id);
    let b = RemoteBatch::make(
        &conn,
        &MakeOptions { overrides: Some(cheap(10.0, 30.0, 8)), ..Default::default() },
    )
    .unwrap();
    assert_eq!(b.spec().server_id, server.id);
    assert_eq!(b.fetch_spec().unwrap(), *b.spec());
    b.close().unwrap();
}

#[test]
fn step_batch_steps_several_batches_and_reports_errors_per_item() {
    let server = ServerProc::start(&[]);
    let conn = server.connect();
    let mk = || {
        RemoteBatch::make(
            &conn,
            &MakeOptions { overrides: Some(cheap(10.0, 30.0, 8)), num_envs: 2, ..Default::default() },
        )
        .unwrap()
    };
    let (mut x, mut y) = (mk(), mk());
    x.reset(Some(0)).unwrap();
    y.reset(Some(0)).unwrap();
    let item =
        |env_id, a: &[f64]| p::StepRequest { v: None, env_id, actions: p::f64_bytes(a), infos: Some(false) };
    let req = p::StepBatchRequest {
        v: 1,
        steps: vec![
            item(x.env_id(), &[0.1; 4]),
            item(y.env_id(), &[0.1, f64::NAN, 0.0, 0.0]),
            item(12345, &[0.0; 4]),
        ],
    };
    let r: p::StepBatchReply = conn.call("step_batch", &req).unwrap();
    assert_eq!(r.results.len(), 3);
    let p::StepResult::Ok(first) = &r.results[0] else { panic!("{:?}", r.results[0]) };
    assert_eq!(first.env_id, x.env_id());
    assert!(first.infos.is_none());
    let p::StepResult::Err(e) = &r.results[1] else { panic!("{:?}", r.results[1]) };
    assert_eq!(e.error.kind, ErrorKind::Action);
    let p::StepResult::Err(e) = &r.results[2] else { panic!("{:?}", r.results[2]) };
    assert_eq!(e.error.kind, ErrorKind::NotFound);
    // The same step in-line gives the same observation as step_batch did for x... on y.
    let again = y.step(&[0.1; 4]).unwrap();
    assert_eq!(again.obs, p::f32s("obs", &first.obs).unwrap(), "x and y are seeded alike");
}

#[cfg(unix)]
#[test]
fn sigterm_and_sigint_stop_the_server_cleanly_and_clients_see_it_gone() {
    for sig in ["TERM", "INT"] {
        let mut server = ServerProc::start(&[]);
        let timeout = Duration::from_secs(5);
        let conn = Connection::open(&server.options(timeout)).unwrap();
        let mut b = RemoteBatch::make(
            &conn,
            &MakeOptions { overrides: Some(cheap(10.0, 30.0, 8)), num_envs: 2, ..Default::default() },
        )
        .unwrap();
        b.reset(Some(0)).unwrap();
        b.step(&[0.0; 4]).unwrap();
        let t0 = Instant::now();
        server.signal(sig);
        // The token is withdrawn first: the client knows before the process exits.
        while !conn.server_lost() && t0.elapsed() < Duration::from_secs(2) {
            std::thread::sleep(Duration::from_millis(2));
        }
        let lost = t0.elapsed();
        assert!(conn.server_lost(), "SIG{sig}: the client did not see the server's token vanish within 2 s");
        let status = server.wait_exit(Duration::from_secs(10)).expect("the server exits within 10 s");
        eprintln!(
            "SIG{sig}: the client saw the server gone after {lost:?}, it exited after {:?}",
            t0.elapsed()
        );
        assert_eq!(status.code(), Some(0), "SIG{sig}: {status:?}");
        let t1 = Instant::now();
        let err = b.step(&[0.0; 4]).unwrap_err();
        assert!(matches!(err, ClientError::ServerLost { .. }), "{err}");
        assert!(t1.elapsed() < Duration::from_millis(100));
        std::mem::forget(b);
    }
}

#[cfg(unix)]
#[test]
fn a_request_in_flight_at_sigterm_still_gets_its_reply() {
    let mut server = ServerProc::start(&[]);
    let conn = Connection::open(&server.options(Duration::from_secs(60))).unwrap();
    // The paper config: the planner sweeps 41 formations per env, one env after another on
    // one thread: ~45 ms a sweep since issue 11's speed work (hundreds of ms when this test
    // was written, when two envs were enough; with two, the plan could end before the
    // signal sent 50 ms in — a CI flake). Sixteen keep the request in flight ~0.7 s.
    let mut b =
        RemoteBatch::make(&conn, &MakeOptions { num_envs: 16, threads: Some(1), ..Default::default() })
            .unwrap();
    b.reset(Some(0)).unwrap();
    let t0 = Instant::now();
    let worker = std::thread::spawn(move || {
        let r = b.plan("planner");
        std::mem::forget(b);
        (r, t0.elapsed())
    });
    std::thread::sleep(Duration::from_millis(50));
    server.signal("TERM");
    let signalled = t0.elapsed();
    let (r, took) = worker.join().unwrap();
    assert!(took > signalled, "the plan ended before the signal ({took:?}): nothing was in flight");
    let actions = r.expect("the request in flight when SIGTERM arrived is answered");
    assert_eq!(actions.len(), 32);
    assert!(actions.iter().all(|a| a.abs() <= 1.0), "{actions:?}");
    assert_eq!(server.wait_exit(Duration::from_secs(30)).and_then(|s| s.code()), Some(0));
}
