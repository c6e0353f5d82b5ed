//! `env_server serve`: vortex-gym environments over Eclipse Zenoh (protocol v1,
//! `docs/protocol.md`). Prints one ready line to stdout when it serves; logs go to stderr
//! (`RUST_LOG` filters them, default `info,zenoh=warn`). SIGTERM, SIGINT (Ctrl-C) or SIGHUP
//! stop it cleanly (liveliness token and queryable withdrawn, envs freed, exit 0); a second
//! signal during that exits at once with status 130.

use clap::{Parser, Subcommand};
use env_server::server::{DEFAULT_MAX_REQUEST_BYTES, Server, ServerOptions, TlsOptions};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(name = "env_server", version, about = "vortex-gym environments over Eclipse Zenoh")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Serve environments until SIGTERM / SIGINT (then stop cleanly, exit 0).
    Serve(ServeArgs),
}

#[derive(Parser, Debug)]
struct ServeArgs {
    /// Zenoh endpoint to listen on (repeatable; default tcp/127.0.0.1:7447).
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to: a router or other peers (repeatable).
    #[arg(long)]
    connect: Vec<String>,
    /// Zenoh mode.
    #[arg(long, default_value = "peer", value_parser = ["peer", "client", "router"])]
    mode: String,
    /// Namespace: the second chunk of every key (`vortex/<namespace>/<id>/...`).
    #[arg(long, default_value = "vortex")]
    namespace: String,
    /// Server id: the third chunk of every key (default: the Zenoh session id).
    #[arg(long)]
    id: Option<String>,
    /// Most envs hosted at once, summed over batches.
    #[arg(long, default_value_t = 1024)]
    max_envs: usize,
    /// Idle lease in seconds: a batch untouched this long is freed (0: never).
    #[arg(long, default_value_t = 600.0)]
    lease_secs: f64,
    /// Worker threads handling requests (0: one per core, at least 2).
    #[arg(long, default_value_t = 0)]
    workers: usize,
    /// Enable Zenoh multicast scouting (off by default).
    #[arg(long)]
    multicast: bool,
    /// Largest request payload served, in bytes (1 KiB to 1 GiB); a larger request gets a
    /// `capacity` error reply naming both sizes.
    #[arg(long, default_value_t = DEFAULT_MAX_REQUEST_BYTES)]
    max_request_bytes: usize,
    /// TLS: the CA certificate (PEM) that signed the certificates of the other side
    /// (Zenoh `transport/link/tls/root_ca_certificate`).
    #[arg(long, value_name = "PEM")]
    tls_root_ca: Option<PathBuf>,
    /// TLS: this server's certificate (PEM), with the host name or IP clients dial as a
    /// subject alternative name (`listen_certificate`, and `connect_certificate` towards
    /// a router). Needed for `tls/` endpoints.
    #[arg(long, value_name = "PEM")]
    tls_cert: Option<PathBuf>,
    /// TLS: the private key of --tls-cert (PEM; `listen_private_key`, `connect_private_key`).
    #[arg(long, value_name = "PEM")]
    tls_key: Option<PathBuf>,
    /// TLS: refuse clients without a certificate signed by --tls-root-ca (mutual TLS,
    /// `enable_mtls`; towards a router it presents --tls-cert).
    #[arg(long)]
    tls_client_auth: bool,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .init();
    let Command::Serve(a) = Cli::parse().command;
    if !(a.lease_secs.is_finite() && a.lease_secs >= 0.0) {
        eprintln!("env_server: invalid --lease-secs {}: allowed a finite number >= 0", a.lease_secs);
        return ExitCode::from(2);
    }
    let listen = if a.listen.is_empty() && a.mode != "client" {
        vec![env_server::protocol::DEFAULT_LISTEN.to_string()]
    } else {
        a.listen
    };
    let opts = ServerOptions {
        listen,
        connect: a.connect,
        mode: a.mode,
        namespace: a.namespace,
        id: a.id,
        max_envs: a.max_envs,
        idle_lease: (a.lease_secs > 0.0).then(|| Duration::from_secs_f64(a.lease_secs)),
        workers: a.workers,
        multicast: a.multicast,
        tls: TlsOptions {
            root_ca: a.tls_root_ca,
            cert: a.tls_cert,
            key: a.tls_key,
            client_auth: a.tls_client_auth,
        },
        max_request_bytes: a.max_request_bytes,
    };
    // Before the session opens, so no signal finds the process without its handler.
    let (tx, stop) = std::sync::mpsc::channel::<()>();
    static SIGNALLED: AtomicBool = AtomicBool::new(false);
    if let Err(e) = ctrlc::set_handler(move || {
        if SIGNALLED.swap(true, Ordering::SeqCst) {
            // A second signal while stopping: give up on the clean stop.
            std::process::exit(130);
        }
        let _ = tx.send(());
    }) {
        eprintln!("env_server: cannot install the SIGTERM/SIGINT handler: {e}");
        return ExitCode::from(1);
    }
    let server = match Server::start(&opts) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("env_server: {e}");
            return ExitCode::from(1);
        }
    };
    println!("{}", server.ready_line());
    let _ = std::io::stdout().flush();
    let _ = stop.recv();
    tracing::info!("signal received: stopping");
    let freed = server.stop();
    tracing::info!(envs_freed = freed, "exit");
    ExitCode::SUCCESS
}
