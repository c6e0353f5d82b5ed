//! `env_server serve`: vortex-gym environments over Eclipse Zenoh (protocol v1,
//! `docs/protocol.md`). Prints one ready line to stdout when it serves; logs go to stderr
//! (`RUST_LOG` filters them, default `info,zenoh=warn`). SIGTERM, SIGINT (Ctrl-C) or SIGHUP
//! stop it cleanly (liveliness token and queryable withdrawn, envs freed, exit 0); a second
//! signal during that exits at once with status 130. The options are [`ServeArgs`]
//! (`env_server::cli`, shared with `python -m vortex_gym.serve`).

use clap::{Parser, Subcommand};
use env_server::cli::{Running, ServeArgs};
use std::io::Write;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Parser, Debug)]
#[command(name = "env_server", version, about = "vortex-gym environments over Eclipse Zenoh")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Serve environments until SIGTERM / SIGINT.
    Serve(ServeArgs),
}

fn main() -> ExitCode {
    env_server::cli::init_logging();
    let Command::Serve(a) = Cli::parse().command;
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
    let running = match Running::start(&a) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("env_server: {e}");
            return ExitCode::from(if e.starts_with("invalid") { 2 } else { 1 });
        }
    };
    println!("{}", running.ready_line());
    let _ = std::io::stdout().flush();
    let _ = stop.recv();
    tracing::info!("signal received: stopping");
    let freed = running.stop();
    tracing::info!(envs_freed = freed, "exit");
    ExitCode::SUCCESS
}
