//! What the examples share: writing their output file, seed ranges, value grids, bootstrap
//! intervals.
//! Each example uses a part of it.
#![allow(dead_code)]

use std::path::Path;

/// Writes `contents` to `path`, creating its parent directories first. The error names
/// the path.
pub fn write_output(path: impl AsRef<Path>, contents: &str) -> Result<(), String> {
    let path = path.as_ref();
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(path, contents).map_err(|e| format!("{}: {e}", path.display()))
}

/// A range of seeds `A..B` (a newtype so clap takes it as one value).
#[derive(Clone, Debug)]
pub struct Seeds(pub Vec<u64>);

/// Parses `A..B` (end excluded; at least two seeds).
pub fn parse_seeds(text: &str) -> Result<Seeds, String> {
    let (a, b) = text.split_once("..").ok_or("A..B")?;
    let a: u64 = a.parse().map_err(|e| format!("{a}: {e}"))?;
    let b: u64 = b.parse().map_err(|e| format!("{b}: {e}"))?;
    if b < a + 2 {
        return Err("at least two seeds".into());
    }
    Ok(Seeds((a..b).collect()))
}

/// Resamples of the bootstrap intervals.
pub const BOOTSTRAP: usize = 10_000;

/// The mean of `x`.
pub fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// 95 % bootstrap percentile interval of the mean of `x` ([`BOOTSTRAP`] resamples, seeded).
pub fn interval(x: &[f64], seed: u64) -> (f64, f64) {
    use rand::{RngExt, SeedableRng};
    let mut rng = env_core::Rng::seed_from_u64(seed);
    let n = x.len();
    let mut means: Vec<f64> =
        (0..BOOTSTRAP).map(|_| (0..n).map(|_| x[rng.random_range(0..n)]).sum::<f64>() / n as f64).collect();
    means.sort_by(f64::total_cmp);
    (means[(0.025 * BOOTSTRAP as f64) as usize], means[(0.975 * BOOTSTRAP as f64) as usize - 1])
}

/// A grid of values, `a,b,c` or `lo:hi:step` (a newtype so clap takes it as one value).
#[derive(Clone, Debug)]
pub struct Grid(pub Vec<f64>);

/// Parses `a,b,c` or `lo:hi:step` (`hi` included when on the step).
pub fn parse_grid(text: &str) -> Result<Grid, String> {
    let num = |s: &str| s.trim().parse::<f64>().map_err(|e| format!("{s}: {e}"));
    let v: Vec<f64> = if text.contains(':') {
        let p: Vec<&str> = text.split(':').collect();
        if p.len() != 3 {
            return Err("lo:hi:step".into());
        }
        let (lo, hi, step) = (num(p[0])?, num(p[1])?, num(p[2])?);
        if !(step > 0.0 && hi >= lo) {
            return Err("lo:hi:step with hi >= lo, step > 0".into());
        }
        let n = ((hi - lo) / step + 1e-9).floor() as usize;
        (0..=n).map(|k| lo + step * k as f64).collect()
    } else {
        text.split(',').map(num).collect::<Result<_, _>>()?
    };
    if v.is_empty() {
        return Err("at least one value".into());
    }
    Ok(Grid(v))
}
