//! Protocol v1 of the environment server: key expressions, message types and the array
//! encoding. `docs/protocol.md` is the normative description; this module is its Rust form
//! (shared by [`crate::server`] and [`crate::client`]).
//!
//! Every request and reply is one MessagePack **map** (string keys) with `"v": 1`. Arrays of
//! numbers travel as little-endian byte strings (MessagePack `bin`): observations `f32`,
//! actions and rewards `f64`, flags and masks one byte per env (0 or 1).

use env_core::batch::AutoReset;
use env_core::env::StepInfo;
use serde::{Deserialize, Serialize};
use serde_bytes::ByteBuf;

/// The protocol version this crate speaks (the `v` of every message).
pub const VERSION: u32 = 1;

/// Default namespace (the second chunk of every key expression).
pub const DEFAULT_NAMESPACE: &str = "vortex";

/// Default listen endpoint of a server.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// The operations of a server, each a queryable at `vortex/<namespace>/<server_id>/<op>`.
pub const OPS: [&str; 8] = ["ping", "make", "spec", "reset", "step", "step_batch", "plan", "close"];

/// `vortex/<namespace>/<server_id>/<op>`: the key expression of a request.
pub fn op_key(namespace: &str, server_id: &str, op: &str) -> String {
    format!("vortex/{namespace}/{server_id}/{op}")
}

/// `vortex/<namespace>/<server_id>/alive`: the server's liveliness token.
pub fn alive_key(namespace: &str, server_id: &str) -> String {
    format!("vortex/{namespace}/{server_id}/alive")
}

/// `vortex/<namespace>/clients/<client_id>`: a client's liveliness token (its lease).
pub fn client_key(namespace: &str, client_id: &str) -> String {
    format!("vortex/{namespace}/clients/{client_id}")
}

/// The class of an error reply (`error.kind`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorKind {
    /// A bad config value, config document, option, seed list, mask or policy spec.
    Config,
    /// A NaN / infinite action component or actions of the wrong shape.
    Action,
    /// A step on a finished (or never reset) episode.
    Episode,
    /// A numerical failure at run time.
    Numerical,
    /// A message that is not protocol v1 (not MessagePack, wrong `v`, missing or unknown
    /// field, wrong type).
    Protocol,
    /// The server's `--max-envs` (or another limit) would be exceeded.
    Capacity,
    /// An unknown env id or operation.
    NotFound,
    /// A bug of the server (a panic while serving the request); the server keeps serving.
    Internal,
}

impl ErrorKind {
    /// The protocol name (`config`, `action`, ...).
    pub fn name(self) -> &'static str {
        match self {
            ErrorKind::Config => "config",
            ErrorKind::Action => "action",
            ErrorKind::Episode => "episode",
            ErrorKind::Numerical => "numerical",
            ErrorKind::Protocol => "protocol",
            ErrorKind::Capacity => "capacity",
            ErrorKind::NotFound => "not_found",
            ErrorKind::Internal => "internal",
        }
    }
}

/// The body of an error reply.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorBody {
    /// The class of the error.
    pub kind: ErrorKind,
    /// What went wrong, naming the field and the allowed range where there is one.
    pub cause: String,
    /// What the client can do about it.
    pub remedy: String,
    /// A `step` that failed part-way for some envs only: every failed env (ascending; the
    /// first is the one `cause` names). Absent on every other error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failed: Option<Vec<EnvFailure>>,
    /// With `failed`: the step reply of the whole batch, whose rows of the envs that did not
    /// fail are their results (they have stepped); rows of failed envs are zeros.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub partial: Option<Box<StepReply>>,
}

impl ErrorBody {
    /// An error without per-env parts.
    pub fn new(kind: ErrorKind, cause: impl Into<String>, remedy: impl Into<String>) -> Self {
        Self { kind, cause: cause.into(), remedy: remedy.into(), failed: None, partial: None }
    }
}

/// One env of a batch that failed during a `step` (the other envs of the batch stepped).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvFailure {
    /// The env's index in the batch.
    pub env: usize,
    /// The class of its error (`numerical`, or `internal`).
    pub kind: ErrorKind,
    /// Its error, as `cause` of an error reply.
    pub cause: String,
    /// Whether it must be reset before it steps again: under `next_step` / `same_step` the
    /// next `step` resets it (reported with `was_reset`), under `disabled` the client resets
    /// it with a masked `reset`. False: nothing changed in it.
    pub needs_reset: bool,
}

/// `{"v": 1, "error": {...}}`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ErrorReply {
    /// Protocol version.
    pub v: u32,
    /// The error.
    pub error: ErrorBody,
}

/// `make`: a new batch of envs.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MakeRequest {
    /// Protocol version.
    pub v: u32,
    /// `"paper"` (default) or `"random"`: the base config.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<String>,
    /// A whole config as a TOML document (instead of `scenario`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub toml: Option<String>,
    /// Config fields merged into the base, as Python's keyword arguments
    /// (`{"t_final": 600.0, "flow": {"v_max": 0.5}}`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overrides: Option<serde_json::Value>,
    /// Envs in the batch (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_envs: Option<usize>,
    /// `"next_step"` (default), `"same_step"` or `"disabled"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub autoreset: Option<AutoReset>,
    /// Threads stepping the batch (default `min(num_envs, cores)`; 0: one per core).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub threads: Option<usize>,
    /// The client's id: the batch is freed when `vortex/<ns>/clients/<client_id>` vanishes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub client_id: Option<String>,
}

/// The request of `ping`: a readiness round trip, touching no env.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PingRequest {
    /// Protocol version.
    pub v: u32,
}

/// The reply of `ping`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PingReply {
    /// Protocol version.
    pub v: u32,
    /// The server's id.
    pub server_id: String,
}

/// A request naming one batch: `spec` and `close`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvRequest {
    /// Protocol version.
    pub v: u32,
    /// The batch.
    pub env_id: u64,
}

/// Bounds of the physical formation an action maps to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FormationBounds {
    /// `[ρ_min, ρ_max]`.
    pub rho: [f64; 2],
    /// `[R_min, R_max]`.
    pub radius: [f64; 2],
}

/// The reply of `make` and `spec`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpecReply {
    /// Protocol version.
    pub v: u32,
    /// The batch's id (for every later request).
    pub env_id: u64,
    /// The server hosting it.
    pub server_id: String,
    /// Envs in the batch.
    pub num_envs: usize,
    /// Observation length per env.
    pub obs_dim: usize,
    /// Action length per env (2; 3 with `action.turn = "agent"`).
    pub action_dim: usize,
    /// Observation lower bounds (`f32`, `obs_dim`).
    pub obs_low: ByteBuf,
    /// Observation upper bounds (`f32`, `obs_dim`).
    pub obs_high: ByteBuf,
    /// Action lower bounds (`f64`, `action_dim`: `[-1, -1]`, or `[-1, -1, -1]`).
    pub action_low: ByteBuf,
    /// Action upper bounds (`f64`, `action_dim`: `[1, 1]`, or `[1, 1, 1]`).
    pub action_high: ByteBuf,
    /// The physical formation the action box maps to.
    pub formation: FormationBounds,
    /// The autoreset mode.
    pub autoreset: AutoReset,
    /// Threads stepping the batch.
    pub threads: usize,
    /// Decisions per episode.
    pub max_episode_steps: usize,
    /// The full config of the envs (as JSON would write it).
    pub config: serde_json::Value,
}

/// `reset`.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResetRequest {
    /// Protocol version.
    pub v: u32,
    /// The batch.
    pub env_id: u64,
    /// Env `i` seeded `seed + i` (exclusive with `seeds`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// One seed (or nil: the env's stream continues) per env (exclusive with `seed`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seeds: Option<Vec<Option<u64>>>,
    /// One byte per env: reset env `i` iff `mask[i] == 1` (default: all).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask: Option<ByteBuf>,
    /// Reset options: one map for every env, or a list of one map (or nil) per env.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub options: Option<serde_json::Value>,
    /// Whether the reply carries `infos` (default true).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub infos: Option<bool>,
}

/// The reply of `reset`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResetReply {
    /// Protocol version.
    pub v: u32,
    /// The batch.
    pub env_id: u64,
    /// Observations (`f32`, `num_envs × obs_dim`, row-major; rows of unmasked envs are
    /// their last observation).
    pub obs: ByteBuf,
    /// One info map per env (unless `infos: false` was asked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub infos: Option<Vec<StepInfo>>,
}

/// `step`, and one item of `step_batch`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepRequest {
    /// Protocol version (omitted inside `step_batch`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub v: Option<u32>,
    /// The batch.
    pub env_id: u64,
    /// Actions (`f64`, `num_envs × action_dim`, row-major).
    pub actions: ByteBuf,
    /// Whether the reply carries `infos` (default true).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub infos: Option<bool>,
}

/// The reply of `step`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepReply {
    /// Protocol version.
    pub v: u32,
    /// The batch.
    pub env_id: u64,
    /// Observations (`f32`, `num_envs × obs_dim`).
    pub obs: ByteBuf,
    /// Rewards (`f64`, `num_envs`).
    pub rewards: ByteBuf,
    /// Terminated flags (one byte per env).
    pub terminated: ByteBuf,
    /// Truncated flags (one byte per env).
    pub truncated: ByteBuf,
    /// Whether env `i` was reset during this step (one byte per env).
    pub was_reset: ByteBuf,
    /// One info map per env (unless `infos: false` was asked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub infos: Option<Vec<StepInfo>>,
    /// `same_step` only: final observations (`f32`, `num_envs × obs_dim`; zero rows where
    /// `has_final[i] == 0`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_obs: Option<ByteBuf>,
    /// `same_step` only: whether env `i` ended in this step (one byte per env).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub has_final: Option<ByteBuf>,
    /// `same_step` only, with infos: the final info of env `i` (nil where it did not end).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_infos: Option<Vec<Option<StepInfo>>>,
}

/// `step_batch`: several batches of this server stepped in one round trip.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepBatchRequest {
    /// Protocol version.
    pub v: u32,
    /// One step per batch (each batch at most once).
    pub steps: Vec<StepRequest>,
}

/// One result of `step_batch`: a step reply or an error reply.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(untagged)]
pub enum StepResult {
    /// The step's reply.
    Ok(Box<StepReply>),
    /// The step's error (that batch did not step, or failed).
    Err(ErrorReply),
}

/// The reply of `step_batch`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepBatchReply {
    /// Protocol version.
    pub v: u32,
    /// One result per item of `steps`, in order.
    pub results: Vec<StepResult>,
}

/// `plan`: the actions of a baseline policy for every env of a batch, computed next to it.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanRequest {
    /// Protocol version.
    pub v: u32,
    /// The batch.
    pub env_id: u64,
    /// A policy spec of `baselines::parse_policy`: `planner`, `planner:METRIC`,
    /// `hysteresis:MARGIN`, `fixed:RHO,R`, `random`, `random:SEED`.
    pub policy: String,
}

/// The reply of `plan`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanReply {
    /// Protocol version.
    pub v: u32,
    /// The batch.
    pub env_id: u64,
    /// The policy's name.
    pub policy: String,
    /// Actions (`f64`, `num_envs × action_dim`; zeros for envs that need a reset).
    pub actions: ByteBuf,
}

/// The reply of `close`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CloseReply {
    /// Protocol version.
    pub v: u32,
    /// The batch.
    pub env_id: u64,
    /// Always true.
    pub closed: bool,
}

/// Only `v` (and `error`) of any message, to check the version before the rest.
#[derive(Clone, Debug, Deserialize)]
pub struct Envelope {
    /// Protocol version, if present.
    #[serde(default)]
    pub v: Option<serde_json::Value>,
    /// The error of an error reply.
    #[serde(default)]
    pub error: Option<ErrorBody>,
}

/// `f32`s as a little-endian byte string.
pub fn f32_bytes(xs: &[f32]) -> ByteBuf {
    ByteBuf::from(xs.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>())
}

/// `f64`s as a little-endian byte string.
pub fn f64_bytes(xs: &[f64]) -> ByteBuf {
    ByteBuf::from(xs.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>())
}

/// Flags as one byte (0 or 1) each.
pub fn bool_bytes(xs: &[bool]) -> ByteBuf {
    ByteBuf::from(xs.iter().map(|&b| u8::from(b)).collect::<Vec<u8>>())
}

/// A little-endian `f32` byte string; `field` names it in the error.
pub fn f32s(field: &str, b: &[u8]) -> Result<Vec<f32>, String> {
    if b.len() % 4 != 0 {
        return Err(format!("`{field}`: {} bytes is not a whole number of f32 (4 bytes each)", b.len()));
    }
    Ok(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
}

/// A little-endian `f64` byte string; `field` names it in the error.
pub fn f64s(field: &str, b: &[u8]) -> Result<Vec<f64>, String> {
    if b.len() % 8 != 0 {
        return Err(format!("`{field}`: {} bytes is not a whole number of f64 (8 bytes each)", b.len()));
    }
    Ok(b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect())
}

/// One byte per flag, each 0 or 1; `field` names it in the error.
pub fn bools(field: &str, b: &[u8]) -> Result<Vec<bool>, String> {
    b.iter()
        .enumerate()
        .map(|(i, &x)| match x {
            0 => Ok(false),
            1 => Ok(true),
            other => Err(format!("`{field}[{i}]` = {other}: allowed 0 or 1 (one byte per env)")),
        })
        .collect()
}

/// A message as MessagePack (a map with string keys).
pub fn encode<T: Serialize>(msg: &T) -> Vec<u8> {
    rmp_serde::to_vec_named(msg).expect("protocol messages always serialise")
}
