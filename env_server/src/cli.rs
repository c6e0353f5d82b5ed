//! The `serve` command line, one definition for `env_server serve` (this crate's binary) and
//! `vortex-gym serve` / `python -m vortex_gym.serve` (the Python bindings parse the same
//! [`ServeArgs`] and run the same [`Server`]).
//!
//! `--mode router --max-envs 0` runs a plain Zenoh router that hosts no envs: servers
//! (`--connect` to it) and clients meet there (see the README's "Envs on several servers").

use crate::server::{
    DEFAULT_MAX_REQUEST_BYTES, Server, ServerError, ServerOptions, TlsOptions, zenoh_config,
};
use clap::Parser;
use std::path::PathBuf;
use std::time::Duration;
use zenoh::Wait;

/// The options of `serve` (shared by the Rust binary and the Python bindings).
#[derive(Parser, Debug, Clone)]
#[command(about = "Serve vortex-gym environments over Eclipse Zenoh until stopped")]
pub struct ServeArgs {
    /// Zenoh endpoint to listen on (repeatable; default tcp/127.0.0.1:7447, none in client mode).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Zenoh endpoint to connect to: a router or other peers (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Zenoh mode.
    #[arg(long, default_value = "peer", value_parser = ["peer", "client", "router"])]
    pub mode: String,
    /// Namespace: the second chunk of every key (`vortex/<namespace>/<id>/...`).
    #[arg(long, default_value = "vortex")]
    pub namespace: String,
    /// Server id: the third chunk of every key (default: the Zenoh session id).
    #[arg(long)]
    pub id: Option<String>,
    /// Most envs hosted at once, summed over batches (0 with `--mode router`: route only).
    #[arg(long, default_value_t = 1024)]
    pub max_envs: usize,
    /// Idle lease in seconds: a batch untouched this long is freed (0: never).
    #[arg(long, default_value_t = 600.0)]
    pub lease_secs: f64,
    /// Worker threads handling requests (0: one per core, at least 2).
    #[arg(long, default_value_t = 0)]
    pub workers: usize,
    /// Enable Zenoh multicast scouting (off by default).
    #[arg(long)]
    pub multicast: bool,
    /// Largest request payload served, in bytes (1 KiB to 1 GiB); a larger request gets a
    /// `capacity` error reply naming both sizes.
    #[arg(long, default_value_t = DEFAULT_MAX_REQUEST_BYTES)]
    pub max_request_bytes: usize,
    /// TLS: the CA certificate (PEM) that signed the certificates of the other side
    /// (Zenoh `transport/link/tls/root_ca_certificate`).
    #[arg(long, value_name = "PEM")]
    pub tls_root_ca: Option<PathBuf>,
    /// TLS: this server's certificate (PEM), with the host name or IP clients dial as a
    /// subject alternative name (`listen_certificate`, and `connect_certificate` towards
    /// a router). Needed for `tls/` endpoints.
    #[arg(long, value_name = "PEM")]
    pub tls_cert: Option<PathBuf>,
    /// TLS: the private key of --tls-cert (PEM; `listen_private_key`, `connect_private_key`).
    #[arg(long, value_name = "PEM")]
    pub tls_key: Option<PathBuf>,
    /// TLS: refuse clients without a certificate signed by --tls-root-ca (mutual TLS,
    /// `enable_mtls`; towards a router it presents --tls-cert).
    #[arg(long)]
    pub tls_client_auth: bool,
}

impl ServeArgs {
    /// The endpoints to listen on: the default one unless given (none in client mode).
    fn listen(&self) -> Vec<String> {
        if self.listen.is_empty() && self.mode != "client" {
            vec![crate::protocol::DEFAULT_LISTEN.to_string()]
        } else {
            self.listen.clone()
        }
    }

    /// The TLS files given (`--tls-*`).
    fn tls(&self) -> TlsOptions {
        TlsOptions {
            root_ca: self.tls_root_ca.clone(),
            cert: self.tls_cert.clone(),
            key: self.tls_key.clone(),
            client_auth: self.tls_client_auth,
        }
    }

    /// Whether these options ask for a router hosting no envs.
    pub fn route_only(&self) -> bool {
        self.mode == "router" && self.max_envs == 0
    }

    /// The server options, or a message naming the bad option and its allowed range.
    pub fn options(&self) -> Result<ServerOptions, String> {
        if !(self.lease_secs.is_finite() && self.lease_secs >= 0.0) {
            return Err(format!("invalid --lease-secs {}: allowed a finite number >= 0", self.lease_secs));
        }
        if self.max_envs == 0 {
            return Err(format!(
                "invalid --max-envs 0 with --mode {}: allowed >= 1 (0 only with --mode router: route, host no envs)",
                self.mode
            ));
        }
        Ok(ServerOptions {
            listen: self.listen(),
            connect: self.connect.clone(),
            mode: self.mode.clone(),
            namespace: self.namespace.clone(),
            id: self.id.clone(),
            max_envs: self.max_envs,
            idle_lease: (self.lease_secs > 0.0).then(|| Duration::from_secs_f64(self.lease_secs)),
            workers: self.workers,
            multicast: self.multicast,
            tls: self.tls(),
            max_request_bytes: self.max_request_bytes,
        })
    }
}

/// What `serve` runs: an env server, or (`--mode router --max-envs 0`) a bare Zenoh router.
#[derive(Debug)]
pub enum Running {
    /// An env server.
    Server(Box<Server>),
    /// A Zenoh router hosting no envs, and its listen endpoints.
    Router(zenoh::Session, Vec<String>),
}

impl Running {
    /// Starts what `args` ask for; the error names the bad option or Zenoh's refusal.
    pub fn start(args: &ServeArgs) -> Result<Self, String> {
        if args.route_only() {
            let listen = args.listen();
            let mut config = zenoh_config("router", &listen, &args.connect, args.multicast)?;
            args.tls().apply(&mut config, &listen).map_err(|e| ServerError::Option("tls", e).to_string())?;
            let session = zenoh::open(config).wait().map_err(|e| format!("zenoh: {e}"))?;
            tracing::info!(?listen, "routing (hosting no envs)");
            return Ok(Running::Router(session, listen));
        }
        Server::start(&args.options()?).map(|s| Running::Server(Box::new(s))).map_err(|e| e.to_string())
    }

    /// The line printed on stdout once it serves: `env_server ready: listening on ...`
    /// (the server's, see [`Server::ready_line`]), or `env_server ready: routing on <endpoints>`.
    pub fn ready_line(&self) -> String {
        match self {
            Running::Server(s) => s.ready_line(),
            Running::Router(_, listen) => format!("env_server ready: routing on {}", listen.join(",")),
        }
    }

    /// Blocks until it stops (it never does on its own).
    pub fn wait(self) {
        match self {
            Running::Server(s) => s.wait(),
            Running::Router(_session, _) => loop {
                std::thread::park();
            },
        }
    }

    /// Stops: withdraws the server's token and queryable, lets the requests in hand finish
    /// and frees every env (or closes the router's session); returns the number of envs freed
    /// (0 for a router).
    pub fn stop(self) -> usize {
        match self {
            Running::Server(s) => s.stop(),
            Running::Router(session, _) => {
                let _ = session.close().wait();
                0
            }
        }
    }
}

/// Parses `serve`'s options from `argv` (its first item is the program name). The error is
/// clap's: `--help` and `--version` are errors too, whose text is the help to print.
pub fn parse<I, T>(argv: I) -> Result<ServeArgs, clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    ServeArgs::try_parse_from(argv)
}

/// Structured logs (`tracing`) to stderr, filtered by `RUST_LOG` (default `info,zenoh=warn`);
/// does nothing if a subscriber is set already.
pub fn init_logging() {
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_route_only() {
        let a = parse(["serve"]).unwrap();
        let o = a.options().unwrap();
        assert_eq!(o.listen, vec![crate::protocol::DEFAULT_LISTEN.to_string()]);
        assert_eq!(
            (o.mode.as_str(), o.max_envs, o.idle_lease),
            ("peer", 1024, Some(Duration::from_secs(600)))
        );
        assert!(!a.route_only());
        let c = parse(["serve", "--mode", "client", "--connect", "tcp/10.0.0.1:7447"]).unwrap();
        assert!(c.options().unwrap().listen.is_empty(), "a client listens nowhere by default");
        assert!(parse(["serve", "--mode", "router", "--max-envs", "0"]).unwrap().route_only());
        assert!(!parse(["serve", "--mode", "peer", "--max-envs", "0"]).unwrap().route_only());
    }

    #[test]
    fn tls_and_request_cap_options() {
        let a = parse(["serve"]).unwrap();
        let o = a.options().unwrap();
        assert_eq!((o.tls, o.max_request_bytes), (TlsOptions::default(), DEFAULT_MAX_REQUEST_BYTES));
        let a = parse([
            "serve",
            "--listen",
            "tls/127.0.0.1:7448",
            "--tls-root-ca",
            "ca.pem",
            "--tls-cert",
            "server.pem",
            "--tls-key",
            "server.key",
            "--tls-client-auth",
            "--max-request-bytes",
            "65536",
        ])
        .unwrap();
        let o = a.options().unwrap();
        assert_eq!(
            o.tls,
            TlsOptions {
                root_ca: Some("ca.pem".into()),
                cert: Some("server.pem".into()),
                key: Some("server.key".into()),
                client_auth: true,
            }
        );
        assert_eq!(o.max_request_bytes, 65536);
        // The route-only router takes the TLS files too: a missing one is named.
        let r =
            parse(["serve", "--mode", "router", "--max-envs", "0", "--tls-root-ca", "/nonexistent/ca.pem"])
                .unwrap();
        let e = Running::start(&r).unwrap_err();
        assert!(e.starts_with("invalid") && e.contains("tls-root-ca") && e.contains("no such file"), "{e}");
        let e = parse(["serve", "--max-request-bytes", "lots"]).unwrap_err().to_string();
        assert!(e.contains("--max-request-bytes"), "{e}");
    }

    #[test]
    fn bad_options_are_named() {
        let e = parse(["serve", "--lease-secs=-1"]).unwrap().options().unwrap_err();
        assert!(e.contains("--lease-secs") && e.contains(">= 0"), "{e}");
        let e = parse(["serve", "--mode", "bridge"]).unwrap_err().to_string();
        assert!(e.contains("bridge") && e.contains("router"), "{e}");
        let e = Running::start(&parse(["serve", "--max-envs", "0"]).unwrap()).unwrap_err();
        assert!(e.contains("--max-envs 0 with --mode peer") && e.contains("router"), "{e}");
    }
}
