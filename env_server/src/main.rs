//! `env_server serve`: vortex-gym environments over Eclipse Zenoh (protocol v1,
//! `docs/protocol.md`). Prints one ready line to stdout when it serves; logs go to stderr
//! (`RUST_LOG` filters them, default `info,zenoh=warn`).

use clap::{Parser, Subcommand};
use env_server::server::{Server, ServerOptions};
use std::io::Write;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(name = "env_server", version, about = "vortex-gym environments over Eclipse Zenoh")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Serve environments until killed.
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
    };
    let server = match Server::start(&opts) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("env_server: {e}");
            return ExitCode::from(1);
        }
    };
    println!("{}", server.ready_line());
    let _ = std::io::stdout().flush();
    server.wait();
    ExitCode::SUCCESS
}
