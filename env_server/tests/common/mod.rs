//! Test helpers: a server as a child process of the built binary (its own free port, its
//! own namespace, multicast off), stopped when dropped; cheap configs.
#![allow(dead_code)]

use env_server::client::{ClientOptions, Connection};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// A running `env_server serve` child, killed on drop.
pub struct ServerProc {
    child: Child,
    /// The endpoint it listens on (from its ready line).
    pub endpoint: String,
    /// Its namespace (unique per test).
    pub namespace: String,
    /// Its id.
    pub id: String,
}

impl ServerProc {
    /// Starts a server on a free port with extra CLI arguments and waits for its ready line
    /// (≤ 30 s); retries on another port when the port was taken meanwhile.
    pub fn start(extra: &[&str]) -> Self {
        Self::start_with("tcp", None, extra)
    }

    /// [`ServerProc::start`] in the namespace of another server (`None`: a new one).
    pub fn start_in(namespace: Option<&str>, extra: &[&str]) -> Self {
        Self::start_with("tcp", namespace, extra)
    }

    /// [`ServerProc::start`] with a listen endpoint of another Zenoh scheme (`tls`).
    pub fn start_on(scheme: &str, extra: &[&str]) -> Self {
        Self::start_with(scheme, None, extra)
    }

    /// Starts a server listening on `<scheme>/127.0.0.1:<free port>` in `namespace` (`None`:
    /// a new one) with extra CLI arguments; retries on another port when it was taken.
    pub fn start_with(scheme: &str, namespace: Option<&str>, extra: &[&str]) -> Self {
        for _ in 0..4 {
            if let Some(s) = Self::try_start(scheme, namespace, extra) {
                return s;
            }
        }
        panic!("env_server did not start on 4 free ports");
    }

    fn try_start(scheme: &str, ns: Option<&str>, extra: &[&str]) -> Option<Self> {
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let listen = format!("{scheme}/127.0.0.1:{port}");
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let namespace = ns.map_or_else(|| format!("t{}x{n}", std::process::id()), str::to_string);
        let id = format!("srv{n}");
        let mut child = Command::new(env!("CARGO_BIN_EXE_env_server"))
            .args(["serve", "--listen", &listen, "--namespace", &namespace, "--id", &id])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn env_server");
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let line = match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(l) => l,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                // Exited before its ready line (e.g. the port was taken): try another.
                let _ = child.kill();
                let _ = child.wait();
                return None;
            }
            Err(e) => {
                let _ = child.kill();
                panic!("no ready line from env_server within 30 s: {e}");
            }
        };
        // A route-only router (`--mode router --max-envs 0`) prints `routing on <endpoints>`.
        let routing = line.starts_with("env_server ready: routing on ");
        assert!(routing || line.starts_with("env_server ready: listening on "), "{line}");
        let endpoint = line
            .split_whitespace()
            .nth(4)
            .and_then(|l| l.split(',').find(|e| e.starts_with(&format!("{scheme}/127.0.0.1:"))))
            .unwrap_or_else(|| panic!("no {scheme}/127.0.0.1 locator in {line}"))
            .to_string();
        assert!(routing || line.ends_with(&format!("namespace {namespace} id {id}")), "{line}");
        assert_eq!(endpoint, listen);
        Some(Self { child, endpoint, namespace, id })
    }

    /// Client options for this server with a request timeout.
    pub fn options(&self, timeout: Duration) -> ClientOptions {
        ClientOptions {
            connect: vec![self.endpoint.clone()],
            namespace: self.namespace.clone(),
            server_id: Some(self.id.clone()),
            timeout,
            ..ClientOptions::default()
        }
    }

    /// A connection with a 20 s timeout.
    pub fn connect(&self) -> Arc<Connection> {
        Connection::open(&self.options(Duration::from_secs(20))).expect("connect")
    }

    /// Kills the server (SIGKILL) and reaps it.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Whether the process still runs.
    pub fn running(&mut self) -> bool {
        self.child.try_wait().map(|s| s.is_none()).unwrap_or(false)
    }

    /// Sends a signal (`TERM`, `INT`, ...) with the `kill` utility.
    #[cfg(unix)]
    pub fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .args([&format!("-{sig}"), &self.child.id().to_string()])
            .status()
            .expect("run kill")
            .success();
        assert!(ok, "kill -{sig} failed");
    }

    /// Waits up to `timeout` for the process to exit; its status, or `None` if it still runs.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            if std::time::Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for ServerProc {
    fn drop(&mut self) {
        self.kill();
    }
}

/// A cheap mission: an `n`³ grid, decisions of `t_opt`, `t_final` in all.
pub fn cheap(t_opt: f64, t_final: f64, n: usize) -> serde_json::Value {
    serde_json::json!({
        "t_opt": t_opt, "t_final": t_final,
        "filter": {"grid": {"axes": [
            {"lower": 2.0, "upper": 100.0, "n": n},
            {"lower": 0.02, "upper": 1.0, "n": n},
            {"lower": 0.02, "upper": 1.0, "n": n},
        ]}}
    })
}

/// A reproducible action of env `i` at step `t` (covering the box and beyond).
pub fn action(i: usize, t: usize) -> [f64; 2] {
    [((i * 7 + t * 3) % 11) as f64 / 4.0 - 1.25, ((i + t) % 5) as f64 / 2.0 - 1.0]
}
