//! `env_server serve`: vortex-gym environments over Eclipse Zenoh (protocol v1,
//! `docs/protocol.md`). Prints one ready line to stdout when it serves; logs go to stderr
//! (`RUST_LOG` filters them, default `info,zenoh=warn`).

use clap::{Parser, Subcommand};
use env_server::cli::{Running, ServeArgs};
use std::io::Write;
use std::process::ExitCode;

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

fn main() -> ExitCode {
    env_server::cli::init_logging();
    let Command::Serve(a) = Cli::parse().command;
    let server = match Running::start(&a) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("env_server: {e}");
            return ExitCode::from(if e.starts_with("invalid") { 2 } else { 1 });
        }
    };
    println!("{}", server.ready_line());
    let _ = std::io::stdout().flush();
    server.wait();
    ExitCode::SUCCESS
}
