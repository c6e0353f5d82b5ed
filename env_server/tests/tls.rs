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
