//! TLS with client certificates on loopback: a CA, a server certificate (IP SAN
//! 127.0.0.1) and client certificates generated here with `rcgen`; the server listens on a
//! `tls/` endpoint and requires client auth. A client with a certificate of the CA makes and
//! steps envs; clients without a certificate, with one of another CA, or not trusting the
//! server's CA are refused with [`ClientError::Connect`] within their timeout (no hang), and
//! the server keeps serving.

mod common;

use common::{ServerProc, cheap};
use env_server::client::{ClientError, Connection, MakeOptions, RemoteBatch};
use env_server::server::TlsOptions;
use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair, KeyUsagePurpose};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A directory removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let d = std::env::temp_dir().join(format!("vortex-tls-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A CA: its certificate written to `dir/<name>-ca.pem`, and an issuer to sign with.
fn ca(dir: &Path, name: &str) -> (PathBuf, Issuer<'static, KeyPair>) {
    let mut params = CertificateParams::new(Vec::<String>::new()).unwrap();
    params.distinguished_name.push(DnType::CommonName, format!("{name} test CA"));
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let key = KeyPair::generate().unwrap();
    let cert = params.self_signed(&key).unwrap();
    let path = dir.join(format!("{name}-ca.pem"));
    std::fs::write(&path, cert.pem()).unwrap();
    (path, Issuer::new(params, key))
}

/// A leaf certificate for `sans`, signed by `issuer`: (cert, key) PEM files.
fn leaf(dir: &Path, name: &str, sans: &[&str], issuer: &Issuer<'_, KeyPair>) -> (PathBuf, PathBuf) {
    let mut params = CertificateParams::new(sans.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap();
    params.distinguished_name.push(DnType::CommonName, name);
    let key = KeyPair::generate().unwrap();
    let cert = params.signed_by(&key, issuer).unwrap();
    let (c, k) = (dir.join(format!("{name}.pem")), dir.join(format!("{name}.key")));
    std::fs::write(&c, cert.pem()).unwrap();
    std::fs::write(&k, key.serialize_pem()).unwrap();
    (c, k)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn a_client_with_a_certificate_steps_and_others_are_refused() {
    let dir = TempDir::new("mtls");
    let (ca_pem, issuer) = ca(&dir.0, "good");
    let (srv_cert, srv_key) = leaf(&dir.0, "server", &["127.0.0.1", "localhost"], &issuer);
    let (cli_cert, cli_key) = leaf(&dir.0, "client", &["trainer"], &issuer);
    let (rogue_ca, rogue) = ca(&dir.0, "rogue");
    let (rogue_cert, rogue_key) = leaf(&dir.0, "rogue-client", &["trainer"], &rogue);

    let mut server = ServerProc::start_on(
        "tls",
        &[
            "--tls-root-ca",
            s(&ca_pem),
            "--tls-cert",
            s(&srv_cert),
            "--tls-key",
            s(&srv_key),
            "--tls-client-auth",
        ],
    );
    assert!(server.endpoint.starts_with("tls/127.0.0.1:"), "{}", server.endpoint);
    let timeout = Duration::from_secs(5);
    let with = |tls: TlsOptions| env_server::client::ClientOptions { tls, ..server.options(timeout) };

    // A valid client certificate: make, reset, step, plan, close.
    let good = TlsOptions {
        root_ca: Some(ca_pem.clone()),
        cert: Some(cli_cert.clone()),
        key: Some(cli_key.clone()),
        client_auth: false, // implied by `cert`
    };
    let conn = Connection::open(&with(good.clone())).expect("a client with a certificate of the CA connects");
    let mut b = RemoteBatch::make(
        &conn,
        &MakeOptions { overrides: Some(cheap(10.0, 30.0, 8)), num_envs: 2, ..Default::default() },
    )
    .unwrap();
    b.reset(Some(3)).unwrap();
    let out = b.step(&[0.1, -0.2, 0.3, 0.4]).unwrap();
    assert_eq!(out.obs.len(), 2 * b.obs_dim());
    assert!(out.rewards.iter().all(|r| r.is_finite()), "{:?}", out.rewards);

    // Refused: no certificate; a certificate of another CA; not trusting the server's CA.
    let refused = [
        ("no client certificate", TlsOptions { root_ca: Some(ca_pem.clone()), ..Default::default() }),
        (
            "a certificate of another CA",
            TlsOptions {
                root_ca: Some(ca_pem.clone()),
                cert: Some(rogue_cert),
                key: Some(rogue_key),
                client_auth: true,
            },
        ),
        (
            "trusting another CA only",
            TlsOptions {
                root_ca: Some(rogue_ca),
                cert: Some(cli_cert),
                key: Some(cli_key),
                client_auth: true,
            },
        ),
    ];
    for (what, tls) in refused {
        let t0 = Instant::now();
        let err = Connection::open(&with(tls)).expect_err(what);
        let took = t0.elapsed();
        assert!(took < timeout + Duration::from_secs(1), "{what}: took {took:?}");
        assert!(matches!(err, ClientError::Connect { .. }), "{what}: {err}");
        let msg = err.to_string();
        eprintln!("refused ({what}) after {took:?}: {msg}");
        assert!(msg.contains("cannot connect") && msg.contains(&server.endpoint), "{what}: {msg}");
    }
    // A plain TCP client cannot talk to a TLS endpoint either.
    let mut plain = server.options(timeout);
    plain.connect = vec![server.endpoint.replacen("tls/", "tcp/", 1)];
    let t0 = Instant::now();
    assert!(Connection::open(&plain).is_err(), "plain TCP against a TLS listener");
    assert!(t0.elapsed() < timeout + Duration::from_secs(1), "{:?}", t0.elapsed());

    // The server kept serving the good client.
    let again = b.step(&[0.0; 4]).unwrap();
    assert!(again.rewards.iter().all(|r| r.is_finite()));
    assert!(server.running());
    b.close().unwrap();
}

#[test]
fn tls_options_are_checked_and_named() {
    let dir = TempDir::new("opts");
    let (ca_pem, issuer) = ca(&dir.0, "good");
    let (cert, key) = leaf(&dir.0, "server", &["127.0.0.1"], &issuer);
    let mut c = zenoh::Config::default();
    let listen = vec!["tls/127.0.0.1:1".to_string()];
    let err = TlsOptions::default().apply(&mut c, &listen).unwrap_err();
    assert!(err.contains("tls-cert") && err.contains("tls-key"), "{err}");
    let err = TlsOptions { cert: Some(cert.clone()), ..Default::default() }.apply(&mut c, &[]).unwrap_err();
    assert!(err.contains("go together"), "{err}");
    let err =
        TlsOptions { client_auth: true, cert: Some(cert.clone()), key: Some(key.clone()), root_ca: None }
            .apply(&mut c, &listen)
            .unwrap_err();
    assert!(err.contains("tls-root-ca"), "{err}");
    let missing = dir.0.join("nope.pem");
    let err = TlsOptions { root_ca: Some(missing), ..Default::default() }.apply(&mut c, &[]).unwrap_err();
    assert!(err.contains("tls-root-ca") && err.contains("nope.pem"), "{err}");
    let ok = TlsOptions { root_ca: Some(ca_pem), cert: Some(cert), key: Some(key), client_auth: true };
    ok.apply(&mut c, &listen).unwrap();
    let json = c.to_string();
    for k in ["root_ca_certificate", "listen_certificate", "listen_private_key", "connect_certificate"] {
        assert!(json.contains(k), "{k} missing in the Zenoh config");
    }
    let got: Option<bool> =
        serde_json::from_str(&c.get_json("transport/link/tls/enable_mtls").unwrap()).unwrap();
    assert_eq!(got, Some(true));
}

/// `env_server serve` with `args` behind a router (no listen endpoint): waits for its ready
/// line; killed on drop.
struct Behind(std::process::Child);

impl Behind {
    fn start(args: &[&str]) -> Result<Self, String> {
        use std::io::{BufRead, BufReader};
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_env_server"))
            .arg("serve")
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let (out, err) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
        let (tx, rx) = std::sync::mpsc::channel();
        let tx2 = tx.clone();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                let _ = tx.send(Ok(l));
            }
        });
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                let _ = tx2.send(Err(l));
            }
        });
        let mut stderr = String::new();
        let deadline = Instant::now() + Duration::from_secs(30);
        while let Ok(line) = rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
            match line {
                Ok(l) if l.starts_with("env_server ready") => return Ok(Self(child)),
                Ok(_) => {}
                Err(l) => {
                    stderr.push_str(&l);
                    stderr.push('\n');
                    if let Ok(Some(_)) = child.try_wait() {
                        break;
                    }
                }
            }
            if let Ok(Some(_)) = child.try_wait() {
                break;
            }
        }
        let _ = child.kill();
        let status = child.wait().unwrap();
        Err(format!("{status}: {stderr}"))
    }
}

impl Drop for Behind {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn servers_behind_a_tls_router_with_client_certificates() {
    let dir = TempDir::new("router");
    let (ca_pem, issuer) = ca(&dir.0, "good");
    let (rt_cert, rt_key) = leaf(&dir.0, "router", &["127.0.0.1"], &issuer);
    let (sv_cert, sv_key) = leaf(&dir.0, "server", &["gpu1"], &issuer);
    let (cl_cert, cl_key) = leaf(&dir.0, "trainer", &["trainer"], &issuer);
    let (_, rogue) = ca(&dir.0, "rogue");
    let (rg_cert, rg_key) = leaf(&dir.0, "rogue-server", &["gpu9"], &rogue);
    let tls_args = |cert: &Path, key: &Path| {
        vec![
            "--tls-root-ca".to_string(),
            s(&ca_pem).into(),
            "--tls-cert".into(),
            s(cert).into(),
            "--tls-key".into(),
            s(key).into(),
            "--tls-client-auth".into(),
        ]
    };
    // The router (env_server --mode router --max-envs 0: a bare Zenoh router hosting no
    // envs), listening on TLS with client auth.
    let router_args: Vec<String> = vec!["--mode".into(), "router".into(), "--max-envs".into(), "0".into()]
        .into_iter()
        .chain(tls_args(&rt_cert, &rt_key))
        .collect();
    let router = ServerProc::start_on("tls", &router_args.iter().map(String::as_str).collect::<Vec<_>>());
    let ns = router.namespace.clone();
    let behind = |id: &str, cert: &Path, key: &Path| {
        let mut a: Vec<String> = vec![
            "--mode",
            "client",
            "--connect",
            &router.endpoint,
            "--namespace",
            &ns,
            "--id",
            id,
            "--max-envs",
            "8",
        ]
        .into_iter()
        .map(String::from)
        .collect();
        a.extend(tls_args(cert, key));
        Behind::start(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let _gpu1 =
        behind("gpu1", &sv_cert, &sv_key).expect("a server with a certificate of the CA joins the router");
    // A server whose certificate another CA signed cannot join: it exits with an error.
    let err =
        behind("gpu9", &rg_cert, &rg_key).err().expect("a server of another CA is refused by the router");
    assert!(err.contains("exit status: 1"), "{err}");

    let opts = env_server::client::ClientOptions {
        server_id: Some("gpu1".into()),
        tls: TlsOptions {
            root_ca: Some(ca_pem.clone()),
            cert: Some(cl_cert),
            key: Some(cl_key),
            client_auth: false,
        },
        ..router.options(Duration::from_secs(10))
    };
    let conn = Connection::open(&opts).expect("a trainer with a certificate reaches gpu1 through the router");
    let mut b = RemoteBatch::make(
        &conn,
        &MakeOptions { overrides: Some(cheap(10.0, 30.0, 8)), num_envs: 2, ..Default::default() },
    )
    .unwrap();
    assert_eq!(b.spec().server_id, "gpu1");
    b.reset(Some(0)).unwrap();
    assert!(b.step(&[0.0; 4]).unwrap().rewards.iter().all(|r| r.is_finite()));
    b.close().unwrap();
    // Without a client certificate the router refuses the trainer.
    let no_cert = env_server::client::ClientOptions {
        tls: TlsOptions { root_ca: Some(ca_pem), ..Default::default() },
        ..opts.clone()
    };
    assert!(matches!(Connection::open(&no_cert), Err(ClientError::Connect { .. })));
}
