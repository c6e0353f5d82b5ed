//! `vortex_gym._core.serve`: the env server of the `env_server` crate (one implementation:
//! the same [`env_server::cli::ServeArgs`] and [`env_server::server::Server`] as
//! `cargo run -p env_server -- serve`), run from Python with the GIL released.

use crate::error::{ConfigError, ServerError, VortexGymError};
use env_server::cli::{self, Running};
use pyo3::prelude::*;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::{Duration, Instant};

/// How often the waiting loop takes the GIL to let Python handle signals (Ctrl-C).
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// Serves until interrupted (`KeyboardInterrupt`, or any exception a signal handler raises)
/// or, with `stop_after`, for that many seconds; then stops the server and returns (or
/// re-raises the exception). `argv`: the options of `env_server serve` (`--listen`,
/// `--connect`, `--mode`, `--namespace`, `--id`, `--max-envs`, `--lease-secs`,
/// `--workers`, `--multicast`, `--max-request-bytes`, `--tls-root-ca`, `--tls-cert`,
/// `--tls-key`, `--tls-client-auth`). Prints the ready line to stdout once it serves.
#[pyfunction]
#[pyo3(signature = (argv, stop_after = None))]
pub fn serve(py: Python<'_>, argv: Vec<String>, stop_after: Option<f64>) -> PyResult<()> {
    if let Some(t) = stop_after
        && !(t.is_finite() && t >= 0.0)
    {
        return Err(ConfigError::new_err(format!(
            "invalid `stop_after` = {t}: allowed a finite number of seconds >= 0, or None"
        )));
    }
    let args = match cli::parse(std::iter::once("vortex-gym serve".to_string()).chain(argv)) {
        Ok(a) => a,
        Err(e) if !e.use_stderr() => {
            // --help / --version
            let _ = e.print();
            return Ok(());
        }
        Err(e) => return Err(ConfigError::new_err(e.to_string())),
    };
    cli::init_logging();
    let started = py
        .detach(|| catch_unwind(AssertUnwindSafe(|| Running::start(&args))))
        .map_err(|_| VortexGymError::new_err("internal error while starting the server (please report)"))?;
    let running = match started {
        Ok(r) => r,
        Err(e) if e.starts_with("invalid") => return Err(ConfigError::new_err(e)),
        Err(e) => return Err(ServerError::new_err(format!("the server did not start: {e}"))),
    };
    {
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "{}", running.ready_line());
        let _ = out.flush();
    }
    let start = Instant::now();
    let result = loop {
        py.detach(|| std::thread::sleep(SIGNAL_POLL));
        if let Err(e) = py.check_signals() {
            break Err(e);
        }
        if stop_after.is_some_and(|t| start.elapsed().as_secs_f64() >= t) {
            break Ok(());
        }
    };
    py.detach(|| catch_unwind(AssertUnwindSafe(|| running.stop())))
        .map_err(|_| VortexGymError::new_err("internal error while stopping the server (please report)"))?;
    result
}
