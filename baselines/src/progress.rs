//! A minimal progress bar on stderr for the long-running examples (rollouts, the policy
//! study), with no dependency.
//!
//! Nothing is drawn during the first [`Progress::DELAY`]: short runs stay silent. After it,
//! on a terminal the bar is redrawn in place at most ten times a second; when stderr is not
//! a terminal (logs, CI) a plain line is printed at most every ten seconds. Safe to share
//! between threads (`inc(&self)`).

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// A progress bar counting `done` out of `total` units.
#[derive(Debug)]
pub struct Progress {
    label: String,
    total: u64,
    start: Instant,
    tty: bool,
    state: Mutex<State>,
}

#[derive(Debug)]
struct State {
    done: u64,
    last_draw: Option<Instant>,
    /// `done` at the last draw.
    drawn: u64,
}

impl Progress {
    /// Time before anything is drawn (2 s).
    pub const DELAY: Duration = Duration::from_secs(2);

    /// A bar for `total` units, labelled `label` (e.g. `episodes`).
    pub fn new(label: impl Into<String>, total: u64) -> Self {
        Self {
            label: label.into(),
            total,
            start: Instant::now(),
            tty: std::io::stderr().is_terminal(),
            state: Mutex::new(State { done: 0, last_draw: None, drawn: 0 }),
        }
    }

    /// Counts `n` more units done and redraws when due.
    pub fn inc(&self, n: u64) {
        let Ok(mut st) = self.state.lock() else { return };
        st.done = (st.done + n).min(self.total);
        let now = Instant::now();
        if now - self.start < Self::DELAY {
            return;
        }
        let every = if self.tty { Duration::from_millis(100) } else { Duration::from_secs(10) };
        let due =
            st.last_draw.is_none_or(|t| now - t >= every) || (st.done == self.total && st.drawn < self.total);
        if !due || (st.last_draw.is_some() && st.done == st.drawn) {
            return;
        }
        st.last_draw = Some(now);
        st.drawn = st.done;
        self.draw(st.done, now);
    }

    /// Prints `line` to stdout without tearing the bar: on a terminal the bar is cleared
    /// first and redrawn after the line.
    pub fn println(&self, line: &str) {
        let Ok(st) = self.state.lock() else {
            println!("{line}");
            return;
        };
        let shown = self.tty && st.last_draw.is_some();
        if shown {
            let mut err = std::io::stderr().lock();
            let _ = write!(err, "\r\x1b[K");
            let _ = err.flush();
        }
        println!("{line}");
        if shown {
            self.draw(st.done, Instant::now());
        }
    }

    /// Units done so far.
    pub fn done(&self) -> u64 {
        self.state.lock().map_or(0, |s| s.done)
    }

    /// Ends the bar (a final line when anything was drawn).
    pub fn finish(&self) {
        let Ok(st) = self.state.lock() else { return };
        if st.last_draw.is_some() {
            if st.drawn != st.done {
                self.draw(st.done, Instant::now());
            }
            if self.tty {
                eprintln!();
            }
        }
    }

    fn draw(&self, done: u64, now: Instant) {
        let elapsed = (now - self.start).as_secs_f64();
        let frac = if self.total > 0 { done as f64 / self.total as f64 } else { 1.0 };
        let eta = if done > 0 { elapsed / frac - elapsed } else { f64::NAN };
        let width = 30;
        let filled = ((frac * width as f64).round() as usize).min(width);
        let bar: String = "#".repeat(filled) + &".".repeat(width - filled);
        let line = format!(
            "[{bar}] {done}/{} {} {:.0} s elapsed, ~{:.0} s left",
            self.total, self.label, elapsed, eta
        );
        let mut err = std::io::stderr().lock();
        let _ = if self.tty { write!(err, "\r{line}") } else { writeln!(err, "{line}") };
        let _ = err.flush();
    }
}
