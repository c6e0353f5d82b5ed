//! [`EnvSnapshot`]: an env's complete state in a serialisable form (for pickling), and its
//! exact replay.

use super::Env;
use super::config::{EnvConfig, ResetOptions};
use crate::error::{Error, Result};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

/// The complete state of an [`Env`] in a serialisable form: its config, the episode stream,
/// the reset options and the actions of the current episode. [`Env::restore`] replays them,
/// which reproduces the env bit for bit (every step is deterministic given the stream).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSnapshot {
    /// The env's config.
    pub config: EnvConfig,
    /// ChaCha8 key (hex) of the episode stream.
    pub rng_seed: String,
    /// ChaCha8 stream number.
    pub rng_stream: u64,
    /// ChaCha8 word position `(high 64 bits, low 64 bits)` where the episode's draws began.
    pub rng_word_pos: [u64; 2],
    /// Whether the episode was reset (otherwise the env awaits its first reset).
    pub reset: bool,
    /// The options of the episode's reset.
    #[serde(default)]
    pub options: ResetOptions,
    /// Actions stepped since the reset (each of the config's action dimension).
    pub actions: Vec<Vec<f64>>,
    /// Whether trajectories are recorded ([`Env::set_record_trajectory`]).
    #[serde(default)]
    pub record_trajectory: bool,
}

impl Env {
    /// The env's complete state ([`EnvSnapshot`]).
    pub fn snapshot(&self) -> EnvSnapshot {
        let pos = self.episode_rng.get_word_pos();
        EnvSnapshot {
            config: self.config.clone(),
            rng_seed: self.episode_rng.get_seed().iter().map(|b| format!("{b:02x}")).collect(),
            rng_stream: self.episode_rng.get_stream(),
            rng_word_pos: [(pos >> 64) as u64, pos as u64],
            reset: !self.needs_reset,
            options: self.options.clone(),
            actions: self.actions.iter().map(|a| a.to_vec()).collect(),
            record_trajectory: self.trajectory.is_some(),
        }
    }

    /// Rebuilds an env from a [`EnvSnapshot`] by replaying its episode: the result equals the
    /// snapshotted env bit for bit (observations, infos, the stream).
    pub fn restore(snapshot: &EnvSnapshot) -> Result<Self> {
        let mut env = Env::new(snapshot.config.clone())?;
        let hex = &snapshot.rng_seed;
        let mut seed = [0u8; 32];
        if hex.len() != 64 || !hex.is_ascii() {
            return Err(Error::config("rng_seed", hex, "64 hexadecimal digits"));
        }
        for (i, b) in seed.iter_mut().enumerate() {
            *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16)
                .map_err(|_| Error::config("rng_seed", hex, "64 hexadecimal digits"))?;
        }
        let mut rng = crate::Rng::from_seed(seed);
        rng.set_stream(snapshot.rng_stream);
        rng.set_word_pos((u128::from(snapshot.rng_word_pos[0]) << 64) | u128::from(snapshot.rng_word_pos[1]));
        env.rng = rng.clone();
        env.episode_rng = rng;
        env.set_record_trajectory(snapshot.record_trajectory);
        if snapshot.reset {
            let mut obs = vec![0.0; env.obs_dim()];
            env.reset_with(None, &snapshot.options, &mut obs)?;
            for (k, a) in snapshot.actions.iter().enumerate() {
                env.step(a, &mut obs).map_err(|e| e.in_field(&format!("actions[{k}]")))?;
            }
        } else if !snapshot.actions.is_empty() || !snapshot.options.is_empty() {
            return Err(Error::config("actions", snapshot.actions.len(), "none before the first reset"));
        }
        Ok(env)
    }
}
