//! # env_core
//!
//! The simulation core of vortex-gym: a faithful, fast implementation of DeVries, Majumdar
//! and Paley, *Observability-based Optimization of Coordinated Sampling Trajectories for
//! Flowfield Estimation* (ICUAS 2012).
//!
//! | module | paper |
//! |---|---|
//! | [`flow`] | parameterised flowfields, the Rankine vortex (6)-(8) |
//! | [`vehicle`] | self-propelled vehicles in a moderate flow (9)-(18) |
//! | [`formation`] | circular formation control, Theorems 1 and 2 (26)-(36) |
//! | [`closed_loop`] | the closed-loop system (1) and its integration |
//! | [`filter`] | the recursive Bayesian grid filter (23)-(25) |
//! | [`gramian`] | the empirical observability gramian (21) and metrics (19)-(20) |
//! | [`config`] | TOML / JSON configuration, validated |
//! | [`lanes`] | one number or four SIMD lanes: `exp`, `ln`, `sin_cos` written once for both |
//!
//! Units: the vehicle's speed relative to the flow is 1; lengths and times share one
//! arbitrary unit (the paper's figures use r_max = 30, circles of radius 10).
//!
//! ```
//! use env_core::config::ClosedLoopConfig;
//! use rand::SeedableRng;
//!
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
//! let mut sim = ClosedLoopConfig::default().build(&mut rng).unwrap();
//! for _ in 0..100 {
//!     sim.step();
//! }
//! assert!((sim.time() - 10.0).abs() < 1e-9);
//! ```

pub mod batch;
pub mod closed_loop;
pub mod config;
pub mod env;
pub mod error;
pub mod filter;
pub mod flow;
pub mod formation;
pub mod gramian;
pub mod lanes;
pub mod vehicle;

pub use error::{Error, Result};

/// The RNG of every random draw in the crate: ChaCha8, seeded from a `u64`, so streams are
/// reproducible across platforms and crate versions.
pub type Rng = rand_chacha::ChaCha8Rng;

/// SplitMix64's finaliser (Steele, Lea, Flood 2014): a bijective mix of 64 bits, for
/// deriving independent seeds from keys ([`env::Env::episode_key`]).
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
