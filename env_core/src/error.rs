//! The one error type of `env_core`.
//!
//! Every error caused by input names the offending field (as a dotted config path such as
//! `flow.v_max` or `formation.informed`) and, where there is one, the allowed range, so
//! bindings can map it to a clear exception without re-wording it.

use std::fmt::Display;

/// Errors of `env_core`.
///
/// | variant | cause | state after it |
/// |---|---|---|
/// | [`Error::Config`], [`Error::Parse`], [`Error::Io`] | bad input: a value, a document, a file | unchanged |
/// | [`Error::Action`] | a NaN or infinite action component | unchanged |
/// | [`Error::EpisodeFinished`] | `step` on an ended (or never reset, or failed) episode | unchanged |
/// | [`Error::Numerical`] | a numerical failure at run time (non-finite gramian, state or measurement) | unchanged, or the env needs a reset when `needs_reset` |
///
/// New variants may be added (`#[non_exhaustive]`): match with a wildcard arm.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration value outside its allowed range, of the wrong length, or not finite.
    #[error("invalid `{field}` = {value}: allowed {allowed}")]
    Config {
        /// Dotted path of the field, e.g. `dynamics.dt`.
        field: String,
        /// The rejected value, as written.
        value: String,
        /// The allowed range or set, in words or interval notation.
        allowed: String,
    },
    /// A config document that cannot be parsed (syntax, wrong type, unknown key).
    /// serde's message names the key, e.g. ``unknown field `foo` ``.
    #[error("cannot parse {format} config: {message}")]
    Parse {
        /// `"TOML"` or `"JSON"`.
        format: &'static str,
        /// The parser's message, naming the key.
        message: String,
    },
    /// An action with a NaN or infinite component. The environment's state is unchanged.
    #[error("invalid action{}: component {component} = {value}: allowed a finite number (finite values outside [-1, 1] are clipped)", env_suffix(*.env))]
    Action {
        /// Index of the environment in its batch (`None` for a lone environment).
        env: Option<usize>,
        /// Index of the bad component (0: ρ, 1: R, 2: the turn with `action.turn = "agent"`).
        component: usize,
        /// The value given.
        value: f64,
    },
    /// `step` on an episode that has ended (or was never reset): call `reset` first.
    #[error("step on a finished episode{}: call reset() first", env_suffix(*.env))]
    EpisodeFinished {
        /// Index of the environment in its batch (`None` for a lone environment).
        env: Option<usize>,
    },
    /// A numerical failure at run time: a non-finite gramian, vehicle state or measurement.
    /// Not caused by a bad value the caller could name; the message says what failed.
    /// When `needs_reset` is set the failure happened part-way through a decision segment:
    /// the env is left mid-segment and refuses to step ([`Error::EpisodeFinished`]) until it
    /// is reset. Otherwise nothing changed.
    #[error("numerical failure{}: {what}: {message}{}", env_suffix(*.env), if *.needs_reset { "; the episode cannot continue: call reset()" } else { "; the state is unchanged" })]
    Numerical {
        /// Index of the environment in its batch (`None` for a lone environment).
        env: Option<usize>,
        /// What failed, e.g. `filter update at t = 12.3`.
        what: String,
        /// The underlying message.
        message: String,
        /// Whether the env was left mid-segment and must be reset before it steps again.
        needs_reset: bool,
    },
    /// A config file that cannot be read.
    #[error("cannot read config file `{path}`: {message}")]
    Io {
        /// The path given.
        path: String,
        /// The operating system's message.
        message: String,
    },
}

impl Error {
    /// A [`Error::Config`] for `field` holding `value`, with the allowed range `allowed`.
    pub fn config(field: impl Into<String>, value: impl Display, allowed: impl Into<String>) -> Self {
        let value = value.to_string();
        // f64's Display never uses an exponent: 1e-151 would print 150 digits.
        let value = match value.parse::<f64>() {
            Ok(x) if value.len() > 24 => format!("{x:e}"),
            _ => value,
        };
        Error::Config { field: field.into(), value, allowed: allowed.into() }
    }

    /// Prefixes the field path of a [`Error::Config`] with `parent` (`v_max` → `flow.v_max`).
    pub fn in_field(self, parent: &str) -> Self {
        match self {
            Error::Config { field, value, allowed } => {
                Error::Config { field: format!("{parent}.{field}"), value, allowed }
            }
            other => other,
        }
    }

    /// Attaches the index of the environment in its batch to an action or episode error,
    /// and the prefix `envs[i]` to a config error.
    pub fn in_env(self, i: usize) -> Self {
        match self {
            Error::Action { component, value, .. } => Error::Action { env: Some(i), component, value },
            Error::EpisodeFinished { .. } => Error::EpisodeFinished { env: Some(i) },
            Error::Numerical { what, message, needs_reset, .. } => {
                Error::Numerical { env: Some(i), what, message, needs_reset }
            }
            other @ Error::Config { .. } => other.in_field(&format!("envs[{i}]")),
            other => other,
        }
    }

    /// A [`Error::Numerical`] for `what` failing with `cause` (its message).
    pub fn numerical(what: impl Into<String>, cause: impl Display, needs_reset: bool) -> Self {
        Error::Numerical { env: None, what: what.into(), message: cause.to_string(), needs_reset }
    }

    /// Whether the env that raised this error must be reset before it steps again.
    pub fn needs_reset(&self) -> bool {
        matches!(self, Error::Numerical { needs_reset: true, .. })
    }

    /// The index of the env in its batch that raised this error, if it names one.
    pub fn env_index(&self) -> Option<usize> {
        match self {
            Error::Action { env, .. } | Error::EpisodeFinished { env } | Error::Numerical { env, .. } => *env,
            Error::Config { field, .. } => {
                field.strip_prefix("envs[").and_then(|r| r.split(']').next()).and_then(|i| i.parse().ok())
            }
            _ => None,
        }
    }

    /// The dotted field path of a [`Error::Config`], if this is one.
    pub fn field(&self) -> Option<&str> {
        match self {
            Error::Config { field, .. } => Some(field),
            _ => None,
        }
    }
}

fn env_suffix(env: Option<usize>) -> String {
    env.map(|i| format!(" of env {i}")).unwrap_or_default()
}

/// Result alias of `env_core`.
pub type Result<T, E = Error> = std::result::Result<T, E>;
