//! The server as a library, in this process: start, serve a client, stop (bounded in time),
//! after which the client fails fast.

mod common;

use common::cheap;
use env_server::client::{ClientError, ClientOptions, Connection, MakeOptions, RemoteBatch};
use env_server::server::{Server, ServerOptions};
use std::time::{Duration, Instant};

#[test]
fn an_in_process_server_serves_and_stops_cleanly() {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let namespace = format!("inproc{}", std::process::id());
    let opts = ServerOptions {
        listen: vec![endpoint.clone()],
        namespace: namespace.clone(),
        id: Some("lib".into()),
        max_envs: 8,
        ..ServerOptions::default()
    };
    let server = Server::start(&opts).unwrap();
    assert_eq!(
        server.ready_line(),
        format!("env_server ready: listening on {endpoint} namespace {namespace} id lib")
    );
    let conn = Connection::open(&ClientOptions {
        connect: vec![endpoint],
        namespace,
        server_id: None,
        timeout: Duration::from_secs(3),
        ..ClientOptions::default()
    })
    .unwrap();
    let mut b = RemoteBatch::make(
        &conn,
        &MakeOptions { overrides: Some(cheap(10.0, 30.0, 8)), num_envs: 2, ..Default::default() },
    )
    .unwrap();
    assert_eq!(server.envs_hosted(), 2);
    b.reset(Some(0)).unwrap();
    b.step(&[0.0; 4]).unwrap();

    // Stop must not hang: run it on a thread and bound it.
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(server.stop());
    });
    let freed = rx.recv_timeout(Duration::from_secs(15)).expect("Server::stop returned within 15 s");
    assert_eq!(freed, 2, "stop frees every env");
    let t0 = Instant::now();
    let err = b.step(&[0.0; 4]).unwrap_err();
    assert!(t0.elapsed() < Duration::from_secs(4), "{:?}", t0.elapsed());
    assert!(
        matches!(
            err,
            ClientError::ServerLost { .. } | ClientError::NoReply { .. } | ClientError::Timeout { .. }
        ),
        "{err}"
    );
    std::mem::forget(b);
}

/// Regression: Zenoh may deliver a server's liveliness token before the queryable behind it
/// (eclipse-zenoh/zenoh#588), and a request sent then matches no queryable: its query ends
/// at once with no reply. `Connection::open` returned on seeing the token, and the first
/// `make` failed with `NoReply` (seen behind a TLS router in CI). Here the token is up
/// 400 ms before the server's queryable: `open` must wait for the queryable (its `ping`),
/// and the `make` after it must succeed.
#[test]
fn a_token_seen_before_its_queryable_does_not_lose_the_first_request() {
    use env_server::protocol::alive_key;
    use zenoh::Wait;
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let namespace = format!("early{}", std::process::id());
    // A router whose own session declares the server's token ahead of the server.
    let router = zenoh::open(
        env_server::server::zenoh_config("router", std::slice::from_ref(&endpoint), &[], false).unwrap(),
    )
    .wait()
    .unwrap();
    let early = router.liveliness().declare_token(alive_key(&namespace, "late")).wait().unwrap();
    let opts = ServerOptions {
        listen: vec![],
        connect: vec![endpoint.clone()],
        mode: "client".into(),
        namespace: namespace.clone(),
        id: Some("late".into()),
        max_envs: 4,
        ..ServerOptions::default()
    };
    let server = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(400));
        Server::start(&opts).unwrap()
    });
    let t0 = Instant::now();
    let conn = Connection::open(&ClientOptions {
        connect: vec![endpoint],
        namespace,
        server_id: Some("late".into()),
        timeout: Duration::from_secs(10),
        ..ClientOptions::default()
    })
    .unwrap();
    let waited = t0.elapsed();
    let b = RemoteBatch::make(
        &conn,
        &MakeOptions { overrides: Some(cheap(10.0, 30.0, 8)), num_envs: 1, ..Default::default() },
    );
    let server = server.join().unwrap();
    assert!(b.is_ok(), "the first request after open: {:?} (open returned after {waited:?})", b.err());
    assert!(waited >= Duration::from_millis(300), "open returned after {waited:?}, before the queryable");
    drop(b);
    drop(early);
    server.stop();
}
