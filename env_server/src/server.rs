//! The environment server: `env_core::batch::Batch`es served over Zenoh (protocol v1,
//! `docs/protocol.md`).
//!
//! One queryable on `vortex/<namespace>/<server_id>/*` receives every request; a pool of
//! worker threads handles them (requests on different batches run in parallel, requests on
//! one batch one after the other). Every request gets exactly one reply: a bad request gets
//! an error reply naming its cause, and a panic while serving a request is caught and
//! answered as an `internal` error — the server keeps serving.
//!
//! Leases: a batch made with a `client_id` is freed when the client's liveliness token
//! `vortex/<namespace>/clients/<client_id>` vanishes (the client closed its session, died
//! or lost its link); any batch untouched for longer than the idle lease is freed too.
//!
//! Security and robustness: links may be TLS with client certificates ([`TlsOptions`],
//! Zenoh's `transport/link/tls/*`); a request larger than
//! [`ServerOptions::max_request_bytes`] is refused unread; [`Server::stop`] (the binary calls
//! it on SIGTERM / SIGINT) withdraws the liveliness token first, so clients see the server
//! gone at once.

use crate::protocol::{self as p, ErrorBody, ErrorKind};
use baselines::{Policy, parse_policy};
use env_core::batch::{AutoReset, Batch};
use env_core::env::{EnvConfig, ResetOptions};
use std::collections::HashMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tracing::{debug, info, warn};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::query::{Query, Queryable};
use zenoh::sample::SampleKind;

/// Distinct policy specs one batch may hold state for (`plan`).
pub const MAX_POLICIES_PER_BATCH: usize = 8;
/// Longest policy spec accepted.
pub const MAX_POLICY_SPEC: usize = 256;
/// Default of [`ServerOptions::max_request_bytes`]: 4 MiB, ~1000× a `step` of 64 envs
/// (~1 KiB) and room for a `make` with a whole TOML config or per-env reset options.
pub const DEFAULT_MAX_REQUEST_BYTES: usize = 4 << 20;
/// Allowed range of [`ServerOptions::max_request_bytes`].
pub const MAX_REQUEST_BYTES_RANGE: (usize, usize) = (1 << 10, 1 << 30);

/// TLS of a Zenoh session (server or client): PEM files mapped onto Zenoh's
/// `transport/link/tls/*` config keys; they apply to `tls/HOST:PORT` endpoints (TLS 1.3).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TlsOptions {
    /// The CA certificate trusted for the other side (`root_ca_certificate`): a client
    /// verifies the server's certificate with it; a server with `client_auth` verifies
    /// client certificates with it.
    pub root_ca: Option<PathBuf>,
    /// This side's certificate (chain): `listen_certificate` and `connect_certificate`. A
    /// server's must name the host clients connect to (a DNS or IP subject alternative name:
    /// Zenoh verifies the name).
    pub cert: Option<PathBuf>,
    /// The private key of `cert`: `listen_private_key` and `connect_private_key`.
    pub key: Option<PathBuf>,
    /// Zenoh's `enable_mtls`: listening, refuse clients without a certificate signed by
    /// `root_ca`; connecting, present `cert`. The client sets it whenever it has a `cert`.
    pub client_auth: bool,
}

impl TlsOptions {
    /// Adds these settings to a Zenoh config; `endpoints` are the session's listen and
    /// connect endpoints (a `tls/` one to listen on needs `cert` and `key`).
    pub fn apply(&self, c: &mut zenoh::Config, listen: &[String]) -> Result<(), String> {
        let file = |what: &str, p: &Option<PathBuf>| -> Result<Option<String>, String> {
            let Some(p) = p else { return Ok(None) };
            if !Path::new(p).is_file() {
                return Err(format!("`{what}` = {}: no such file (a PEM file)", p.display()));
            }
            let abs = std::fs::canonicalize(p).map_err(|e| format!("`{what}` = {}: {e}", p.display()))?;
            Ok(Some(abs.to_string_lossy().into_owned()))
        };
        let ca = file("tls-root-ca", &self.root_ca)?;
        let cert = file("tls-cert", &self.cert)?;
        let key = file("tls-key", &self.key)?;
        if cert.is_some() != key.is_some() {
            return Err("`tls-cert` and `tls-key` go together: give both or neither".into());
        }
        if self.client_auth && ca.is_none() {
            return Err(
                "`tls-client-auth` needs `tls-root-ca` (the CA that signs the client certificates)".into()
            );
        }
        if cert.is_none() && listen.iter().any(|e| e.starts_with("tls/")) {
            return Err(
                "a `tls/` listen endpoint needs `tls-cert` and `tls-key` (the server's certificate)".into()
            );
        }
        let mut set = |k: &str, v: String| {
            c.insert_json5(&format!("transport/link/tls/{k}"), &v).map_err(|e| format!("tls {k}: {e}"))
        };
        let json = |s: &str| serde_json::to_string(s).expect("strings serialise");
        if let Some(ca) = &ca {
            set("root_ca_certificate", json(ca))?;
        }
        if let (Some(cert), Some(key)) = (&cert, &key) {
            set("listen_certificate", json(cert))?;
            set("listen_private_key", json(key))?;
            set("connect_certificate", json(cert))?;
            set("connect_private_key", json(key))?;
        }
        set("enable_mtls", self.client_auth.to_string())?;
        Ok(())
    }

    /// Whether any TLS setting is given.
    pub fn is_set(&self) -> bool {
        self.root_ca.is_some() || self.cert.is_some() || self.key.is_some() || self.client_auth
    }
}

/// How to run a server.
#[derive(Clone, Debug)]
pub struct ServerOptions {
    /// Zenoh endpoints to listen on (default `tcp/127.0.0.1:7447`).
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to (routers or peers).
    pub connect: Vec<String>,
    /// Zenoh mode: `peer` (default), `client` or `router`.
    pub mode: String,
    /// The namespace (second chunk of every key).
    pub namespace: String,
    /// The server id (third chunk); default: the Zenoh session id.
    pub id: Option<String>,
    /// Most envs hosted at once (summed over batches).
    pub max_envs: usize,
    /// Idle lease: a batch untouched this long is freed (`None`: never).
    pub idle_lease: Option<Duration>,
    /// Worker threads handling requests (0: one per core, at least 2).
    pub workers: usize,
    /// Zenoh multicast scouting (off by default).
    pub multicast: bool,
    /// TLS files for `tls/` endpoints (default none).
    pub tls: TlsOptions,
    /// Largest request payload served, in bytes (default [`DEFAULT_MAX_REQUEST_BYTES`],
    /// allowed [`MAX_REQUEST_BYTES_RANGE`]): a larger one gets a `capacity` error reply
    /// naming both sizes, without being decoded. Zenoh itself drops messages over
    /// `max(4 × this, 64 MiB)` (`transport/link/rx/max_message_size`), so a huge request is
    /// never buffered whole.
    pub max_request_bytes: usize,
}

impl Default for ServerOptions {
    fn default() -> Self {
        Self {
            listen: vec![p::DEFAULT_LISTEN.to_string()],
            connect: vec![],
            mode: "peer".into(),
            namespace: p::DEFAULT_NAMESPACE.into(),
            id: None,
            max_envs: 1024,
            idle_lease: Some(Duration::from_secs(600)),
            workers: 0,
            multicast: false,
            tls: TlsOptions::default(),
            max_request_bytes: DEFAULT_MAX_REQUEST_BYTES,
        }
    }
}

/// A failure of the server or of its set-up.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// A bad option (names it).
    #[error("invalid server option `{0}`: {1}")]
    Option(&'static str, String),
    /// Zenoh refused (open, declare).
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn zerr(e: impl std::fmt::Display) -> ServerError {
    ServerError::Zenoh(e.to_string())
}

/// The Zenoh config of a server or client: mode, endpoints, multicast scouting.
pub fn zenoh_config(
    mode: &str,
    listen: &[String],
    connect: &[String],
    multicast: bool,
) -> Result<zenoh::Config, String> {
    fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
        serde_json::to_string(v).expect("strings serialise")
    }
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", &json(mode)).map_err(|e| format!("mode: {e}"))?;
    if !listen.is_empty() {
        c.insert_json5("listen/endpoints", &json(listen)).map_err(|e| format!("listen: {e}"))?;
    }
    if !connect.is_empty() {
        c.insert_json5("connect/endpoints", &json(connect)).map_err(|e| format!("connect: {e}"))?;
    }
    c.insert_json5("scouting/multicast/enabled", if multicast { "true" } else { "false" })
        .map_err(|e| format!("scouting: {e}"))?;
    Ok(c)
}

/// An error reply in the making.
#[derive(Debug)]
pub(crate) struct Failure(ErrorBody);

impl Failure {
    fn new(kind: ErrorKind, cause: impl Into<String>, remedy: impl Into<String>) -> Self {
        Failure(ErrorBody::new(kind, cause, remedy))
    }
    fn protocol(cause: impl Into<String>) -> Self {
        Failure::new(ErrorKind::Protocol, cause, "send a MessagePack map as docs/protocol.md (v1) writes it")
    }
    fn not_found(id: u64) -> Self {
        Failure::new(
            ErrorKind::NotFound,
            format!("no env with env_id {id} on this server (closed, freed by its lease, or never made)"),
            "make a new env (`make`) and use the env_id of its reply",
        )
    }
    fn action(cause: impl Into<String>) -> Self {
        Failure::new(
            ErrorKind::Action,
            cause,
            "send `actions` as num_envs × action_dim (the spec's; 2, or 3 with action.turn = agent) finite f64, little-endian",
        )
    }
}

impl From<env_core::Error> for Failure {
    fn from(e: env_core::Error) -> Self {
        use env_core::Error as E;
        let (kind, remedy) = match &e {
            E::Action { .. } => {
                (ErrorKind::Action, "send finite action components (values outside [-1, 1] are clipped)")
            }
            E::EpisodeFinished { .. } => {
                (ErrorKind::Episode, "reset the env (`reset`, with a mask for one env) before stepping it")
            }
            E::Numerical { needs_reset: true, .. } => (
                ErrorKind::Numerical,
                "the env cannot continue: reset it (autoreset modes reset it on the next step)",
            ),
            E::Numerical { .. } => {
                (ErrorKind::Numerical, "nothing changed; try another action or reset the env")
            }
            _ => (ErrorKind::Config, "fix the named field (its allowed range is in the cause)"),
        };
        Failure::new(kind, e.to_string(), remedy)
    }
}

type Reply = Result<Vec<u8>, Failure>;

/// One hosted batch with its buffers and the state of the policies planning for it.
struct Hosted {
    batch: Batch,
    obs: Vec<f32>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    /// The seed of each env's current episode (for policies first used mid-episode).
    seeds: Vec<Option<u64>>,
    policies: HashMap<String, Vec<Box<dyn Policy>>>,
}

struct Entry {
    hosted: Mutex<Hosted>,
    num_envs: usize,
    owner: Option<String>,
    last_used: Mutex<Instant>,
}

#[derive(Default)]
struct Table {
    envs: HashMap<u64, Arc<Entry>>,
    used: usize,
}

impl Table {
    fn remove(&mut self, id: u64) -> Option<Arc<Entry>> {
        let e = self.envs.remove(&id)?;
        self.used -= e.num_envs;
        Some(e)
    }
}

struct State {
    id: String,
    max_envs: usize,
    max_request_bytes: usize,
    cores: usize,
    next_id: AtomicU64,
    table: Mutex<Table>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // The table and timestamps hold no invariant a panic can break half-way.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl State {
    fn entry(&self, id: u64) -> Result<Arc<Entry>, Failure> {
        let e = lock(&self.table).envs.get(&id).cloned().ok_or_else(|| Failure::not_found(id))?;
        *lock(&e.last_used) = Instant::now();
        Ok(e)
    }

    /// Runs `f` on batch `id`; a poisoned batch (a panic while serving it) is removed.
    fn with_hosted<T>(
        &self,
        id: u64,
        f: impl FnOnce(&mut Hosted) -> Result<T, Failure>,
    ) -> Result<T, Failure> {
        let e = self.entry(id)?;
        let mut guard = match e.hosted.lock() {
            Ok(g) => g,
            Err(_) => {
                lock(&self.table).remove(id);
                return Err(Failure::new(
                    ErrorKind::Internal,
                    format!("env {id} was lost to an internal error while serving an earlier request"),
                    "make a new env; please report the server log",
                ));
            }
        };
        f(&mut guard)
    }

    fn free_owner(&self, owner: &str) {
        let mut t = lock(&self.table);
        let ids: Vec<u64> =
            t.envs.iter().filter(|(_, e)| e.owner.as_deref() == Some(owner)).map(|(id, _)| *id).collect();
        for id in &ids {
            t.remove(*id);
        }
        if !ids.is_empty() {
            info!(client = owner, envs = ?ids, "client token vanished: envs freed");
        }
    }

    fn free_idle(&self, lease: Duration) {
        let mut t = lock(&self.table);
        let ids: Vec<u64> =
            t.envs.iter().filter(|(_, e)| lock(&e.last_used).elapsed() > lease).map(|(id, _)| *id).collect();
        for id in &ids {
            t.remove(*id);
        }
        if !ids.is_empty() {
            info!(envs = ?ids, lease_s = lease.as_secs_f64(), "idle lease expired: envs freed");
        }
    }
}

/// Decodes a request after checking its version.
fn decode<T: serde::de::DeserializeOwned>(op: &str, payload: &[u8]) -> Result<T, Failure> {
    if payload.is_empty() {
        return Err(Failure::protocol(format!(
            "`{op}`: empty payload (expected a MessagePack map with \"v\": 1)"
        )));
    }
    let env: p::Envelope = rmp_serde::from_slice(payload)
        .map_err(|e| Failure::protocol(format!("`{op}`: not a MessagePack map: {e}")))?;
    match env.v {
        None => {
            return Err(Failure::protocol(format!("`{op}`: missing field `v` (the protocol version, 1)")));
        }
        Some(v) if v.as_u64() != Some(u64::from(p::VERSION)) => {
            return Err(Failure::new(
                ErrorKind::Protocol,
                format!(
                    "`{op}`: unsupported protocol version v = {v}: this server speaks v = {}",
                    p::VERSION
                ),
                "send \"v\": 1 (docs/protocol.md)",
            ));
        }
        Some(_) => {}
    }
    rmp_serde::from_slice(payload).map_err(|e| Failure::protocol(format!("`{op}`: {e}")))
}

fn handle(state: &State, op: &str, payload: &[u8]) -> Reply {
    match op {
        "ping" => {
            let _: p::PingRequest = decode(op, payload)?;
            Ok(p::encode(&p::PingReply { v: p::VERSION, server_id: state.id.clone() }))
        }
        "make" => make(state, decode(op, payload)?),
        "spec" => {
            let r: p::EnvRequest = decode(op, payload)?;
            state.with_hosted(r.env_id, |h| Ok(p::encode(&spec(state, r.env_id, &h.batch))))
        }
        "reset" => reset(state, decode(op, payload)?),
        "step" => {
            let r: p::StepRequest = decode(op, payload)?;
            step(state, &r).map(|s| p::encode(&s))
        }
        "step_batch" => step_batch(state, decode(op, payload)?),
        "plan" => plan(state, decode(op, payload)?),
        "close" => {
            let r: p::EnvRequest = decode(op, payload)?;
            lock(&state.table).remove(r.env_id).ok_or_else(|| Failure::not_found(r.env_id))?;
            info!(env_id = r.env_id, "closed");
            Ok(p::encode(&p::CloseReply { v: p::VERSION, env_id: r.env_id, closed: true }))
        }
        #[cfg(feature = "fault-injection")]
        "__fault" => {
            let r: FaultRequest = decode(op, payload)?;
            state.with_hosted(r.env_id, |h| {
                if r.env >= h.batch.len() {
                    return Err(Failure::new(
                        ErrorKind::Config,
                        format!("`env` = {}: out of range", r.env),
                        "-",
                    ));
                }
                h.batch.inject_fault(r.env, r.step);
                Ok(p::encode(&p::CloseReply { v: p::VERSION, env_id: r.env_id, closed: false }))
            })
        }
        #[cfg(feature = "fault-injection")]
        "__panic" => {
            let r: p::EnvRequest = decode(op, payload)?;
            if r.env_id == 0 {
                panic!("injected panic outside any env");
            }
            state.with_hosted(r.env_id, |_| -> Reply {
                panic!("injected panic while serving env {}", r.env_id)
            })
        }
        other => Err(Failure::new(
            ErrorKind::NotFound,
            format!("unknown operation `{other}`"),
            format!("use one of {}", p::OPS.join(", ")),
        )),
    }
}

/// Test hook (feature `fault-injection`, op `__fault`): `Env::inject_fault(step)` on env
/// `env` of batch `env_id`.
#[cfg(feature = "fault-injection")]
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct FaultRequest {
    #[allow(dead_code)]
    v: u32,
    env_id: u64,
    env: usize,
    step: usize,
}

fn spec(state: &State, env_id: u64, batch: &Batch) -> p::SpecReply {
    let env = &batch.envs()[0];
    let (lo, hi) = env.observation_bounds();
    let cfg = env.config();
    p::SpecReply {
        v: p::VERSION,
        env_id,
        server_id: state.id.clone(),
        num_envs: batch.len(),
        obs_dim: batch.obs_dim(),
        action_dim: batch.action_dim(),
        obs_low: p::f32_bytes(&lo),
        obs_high: p::f32_bytes(&hi),
        action_low: p::f64_bytes(&vec![-1.0; batch.action_dim()]),
        action_high: p::f64_bytes(&vec![1.0; batch.action_dim()]),
        formation: p::FormationBounds { rho: cfg.action.rho, radius: cfg.action.radius },
        autoreset: batch.autoreset(),
        threads: batch.threads(),
        max_episode_steps: cfg.decisions(),
        config: serde_json::to_value(cfg).unwrap_or(serde_json::Value::Null),
    }
}

fn make(state: &State, r: p::MakeRequest) -> Reply {
    let n = r.num_envs.unwrap_or(1);
    let base = match (&r.scenario, &r.toml) {
        (Some(_), Some(_)) => {
            return Err(Failure::new(
                ErrorKind::Config,
                "`scenario` and `toml` both given",
                "give a named scenario or a TOML config, not both",
            ));
        }
        (_, Some(text)) => env_core::config::from_toml_str::<EnvConfig>(text)?,
        (s, None) => EnvConfig::named(s.as_deref().unwrap_or("paper"))?,
    };
    let cfg = match &r.overrides {
        Some(o) => env_core::config::with_overrides(&base, o)?,
        None => base,
    };
    let threads = match r.threads {
        None => n.clamp(1, state.cores),
        Some(t) if t <= state.cores => t,
        Some(t) => {
            return Err(Failure::new(
                ErrorKind::Config,
                format!("invalid `threads` = {t}: allowed [0, {}] (0: one per core)", state.cores),
                "ask for at most the server's cores",
            ));
        }
    };
    // Reserve the capacity first, so concurrent makes cannot overshoot it.
    {
        let mut t = lock(&state.table);
        if n > state.max_envs.saturating_sub(t.used) {
            return Err(Failure::new(
                ErrorKind::Capacity,
                format!(
                    "make of {n} envs refused: the server hosts {} of at most {} (--max-envs)",
                    t.used, state.max_envs
                ),
                "close envs you no longer need, ask for fewer, or use another server",
            ));
        }
        t.used += n;
    }
    let unreserve = |f: Failure| {
        lock(&state.table).used -= n;
        f
    };
    let batch = Batch::uniform(cfg, n, threads, r.autoreset.unwrap_or(AutoReset::NextStep))
        .map_err(|e| unreserve(e.into()))?;
    let id = state.next_id.fetch_add(1, Ordering::Relaxed);
    let reply = p::encode(&spec(state, id, &batch));
    let d = batch.obs_dim();
    let hosted = Hosted {
        batch,
        obs: vec![0.0; n * d],
        rewards: vec![0.0; n],
        terminated: vec![false; n],
        truncated: vec![false; n],
        seeds: vec![None; n],
        policies: HashMap::new(),
    };
    let entry = Entry {
        hosted: Mutex::new(hosted),
        num_envs: n,
        owner: r.client_id.clone(),
        last_used: Mutex::new(Instant::now()),
    };
    lock(&state.table).envs.insert(id, Arc::new(entry));
    info!(env_id = id, num_envs = n, threads, client = ?r.client_id, "made");
    Ok(reply)
}

fn infos_of(batch: &Batch) -> Vec<env_core::env::StepInfo> {
    (0..batch.len()).map(|i| batch.info(i).clone()).collect()
}

fn reset(state: &State, r: p::ResetRequest) -> Reply {
    state.with_hosted(r.env_id, |h| {
        let n = h.batch.len();
        let seeds: Vec<Option<u64>> = match (r.seed, &r.seeds) {
            (Some(_), Some(_)) => {
                return Err(Failure::new(
                    ErrorKind::Config,
                    "`seed` and `seeds` both given",
                    "give one base seed (env i gets seed + i) or one seed per env",
                ));
            }
            (Some(s), None) => (0..n).map(|i| Some(s.wrapping_add(i as u64))).collect(),
            (None, Some(v)) => v.clone(),
            (None, None) => vec![None; n],
        };
        let mask = r.mask.as_ref().map(|m| p::bools("mask", m)).transpose().map_err(Failure::protocol)?;
        let options: Vec<ResetOptions> = match &r.options {
            None | Some(serde_json::Value::Null) => vec![],
            Some(serde_json::Value::Array(list)) => list
                .iter()
                .enumerate()
                .map(|(i, o)| match o {
                    serde_json::Value::Null => Ok(ResetOptions::default()),
                    o => ResetOptions::from_json(&o.to_string()).map_err(|e| e.in_env(i)),
                })
                .collect::<Result<_, _>>()?,
            Some(o) => vec![ResetOptions::from_json(&o.to_string())?; n],
        };
        h.batch.reset_envs(&seeds, mask.as_deref(), &options, &mut h.obs)?;
        for i in (0..n).filter(|&i| mask.as_ref().is_none_or(|m| m[i])) {
            h.seeds[i] = seeds[i];
            for set in h.policies.values_mut() {
                set[i].reset(seeds[i]);
            }
        }
        debug!(env_id = r.env_id, "reset");
        Ok(p::encode(&p::ResetReply {
            v: p::VERSION,
            env_id: r.env_id,
            obs: p::f32_bytes(&h.obs),
            infos: r.infos.unwrap_or(true).then(|| infos_of(&h.batch)),
        }))
    })
}

fn step(state: &State, r: &p::StepRequest) -> Result<p::StepReply, Failure> {
    state.with_hosted(r.env_id, |h| {
        let n = h.batch.len();
        let actions = p::f64s("actions", &r.actions).map_err(Failure::action)?;
        let ad = h.batch.action_dim();
        if actions.len() != ad * n {
            return Err(Failure::action(format!(
                "`actions`: {} values, expected {} ({n} envs × {ad})",
                actions.len(),
                ad * n
            )));
        }
        let Hosted { batch, obs, rewards, terminated, truncated, policies, .. } = h;
        // Refusals (NaN, ended episode) come back before any env moved; after that each env
        // has its own result.
        let results = batch.step_each(&actions, obs, rewards, terminated, truncated)?;
        let d = batch.obs_dim();
        let mut failed = Vec::new();
        for (i, res) in results.into_iter().enumerate() {
            if let Err(e) = res {
                // Its rows are unspecified: zeros, so that nothing stale is mistaken for a result.
                obs[i * d..(i + 1) * d].fill(0.0);
                rewards[i] = 0.0;
                terminated[i] = false;
                truncated[i] = false;
                failed.push((i, Failure::from(e)));
            }
        }
        let ok = |i: usize| failed.iter().all(|(j, _)| *j != i);
        let was_reset: Vec<bool> = (0..n).map(|i| ok(i) && batch.was_reset(i)).collect();
        for i in (0..n).filter(|&i| was_reset[i]) {
            for set in policies.values_mut() {
                set[i].reset(None);
            }
        }
        let infos = r.infos.unwrap_or(true);
        let same = batch.autoreset() == AutoReset::SameStep;
        let (final_obs, has_final, final_infos) = if same {
            let d = batch.obs_dim();
            let mut fo = vec![0.0f32; n * d];
            let mut has = vec![false; n];
            for (i, row) in fo.chunks_mut(d).enumerate().filter(|(i, _)| ok(*i)) {
                if let Some(f) = batch.final_obs(i) {
                    row.copy_from_slice(f);
                    has[i] = true;
                }
            }
            let fi = infos.then(|| (0..n).map(|i| batch.final_info(i).filter(|_| ok(i)).cloned()).collect());
            (Some(p::f32_bytes(&fo)), Some(p::bool_bytes(&has)), fi)
        } else {
            (None, None, None)
        };
        let reply = p::StepReply {
            v: p::VERSION,
            env_id: r.env_id,
            obs: p::f32_bytes(obs),
            rewards: p::f64_bytes(rewards),
            terminated: p::bool_bytes(terminated),
            truncated: p::bool_bytes(truncated),
            was_reset: p::bool_bytes(&was_reset),
            infos: infos.then(|| infos_of(batch)),
            final_obs,
            has_final,
            final_infos,
        };
        if failed.is_empty() {
            return Ok(reply);
        }
        Err(partial_failure(r.env_id, batch, failed, reply))
    })
}

/// The error reply of a step in which some envs failed part-way (the others stepped): the
/// lowest failing env's error, every failed env, and the others' results (`partial`).
fn partial_failure(
    env_id: u64,
    batch: &Batch,
    failed: Vec<(usize, Failure)>,
    reply: p::StepReply,
) -> Failure {
    let envs: Vec<usize> = failed.iter().map(|(i, _)| *i).collect();
    let list: Vec<p::EnvFailure> = failed
        .iter()
        .map(|(i, Failure(e))| p::EnvFailure {
            env: *i,
            kind: e.kind,
            cause: e.cause.clone(),
            needs_reset: batch.needs_reset(*i),
        })
        .collect();
    let first = failed.into_iter().next().expect("at least one failure").1.0;
    let next = if batch.autoreset() == AutoReset::Disabled {
        format!("reset envs {envs:?} with a masked `reset` before stepping them")
    } else {
        format!("envs {envs:?} reset on the next step (`was_reset`)")
    };
    warn!(env_id, failed = ?envs, "step failed part-way for some envs; the others stepped");
    Failure(ErrorBody {
        kind: first.kind,
        cause: format!("{} (envs that failed: {envs:?}; the other envs of the batch stepped)", first.cause),
        remedy: format!("{next}; the other envs' results are in `partial` ({})", first.remedy),
        failed: Some(list),
        partial: Some(Box::new(reply)),
    })
}

fn step_batch(state: &State, r: p::StepBatchRequest) -> Reply {
    let mut seen = std::collections::HashSet::new();
    if let Some(dup) = r.steps.iter().find(|s| !seen.insert(s.env_id)) {
        return Err(Failure::new(
            ErrorKind::Config,
            format!("`steps`: env_id {} appears twice", dup.env_id),
            "step each env at most once per step_batch",
        ));
    }
    let results = r
        .steps
        .iter()
        .map(|s| match step(state, s) {
            Ok(reply) => p::StepResult::Ok(Box::new(reply)),
            Err(Failure(error)) => p::StepResult::Err(p::ErrorReply { v: p::VERSION, error }),
        })
        .collect();
    Ok(p::encode(&p::StepBatchReply { v: p::VERSION, results }))
}

fn plan(state: &State, r: p::PlanRequest) -> Reply {
    if r.policy.len() > MAX_POLICY_SPEC {
        return Err(Failure::new(
            ErrorKind::Config,
            format!("`policy`: a spec of {} bytes (at most {MAX_POLICY_SPEC})", r.policy.len()),
            "send a policy spec such as `planner`, `hysteresis:1` or `fixed:30,10`",
        ));
    }
    state.with_hosted(r.env_id, |h| {
        let n = h.batch.len();
        if !h.policies.contains_key(&r.policy) {
            if h.policies.len() >= MAX_POLICIES_PER_BATCH {
                return Err(Failure::new(
                    ErrorKind::Capacity,
                    format!("this env already holds {MAX_POLICIES_PER_BATCH} policies (the most per env)"),
                    "reuse a policy spec, or make a new env",
                ));
            }
            let mut set = Vec::with_capacity(n);
            for i in 0..n {
                let mut pol = parse_policy(&r.policy)?;
                pol.reset(h.seeds[i]);
                set.push(pol);
            }
            h.policies.insert(r.policy.clone(), set);
        }
        let Hosted { batch, obs, policies, .. } = h;
        let set = policies.get_mut(&r.policy).expect("inserted above");
        let (d, ad) = (batch.obs_dim(), batch.action_dim());
        let mut actions = vec![0.0; ad * n];
        for i in 0..n {
            if batch.needs_reset(i) {
                continue;
            }
            let env = &batch.envs()[i];
            let a = set[i].act(&obs[i * d..(i + 1) * d], &env.agent_view()).map_err(|e| e.in_env(i))?;
            actions[ad * i..ad * (i + 1)].copy_from_slice(&a);
        }
        Ok(p::encode(&p::PlanReply {
            v: p::VERSION,
            env_id: r.env_id,
            policy: set[0].name(),
            actions: p::f64_bytes(&actions),
        }))
    })
}

fn panic_message(e: &(dyn std::any::Any + Send)) -> String {
    e.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| e.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic".into())
}

fn serve_one(state: &State, query: Query) {
    let key = query.key_expr().as_str().to_string();
    let op = key.rsplit('/').next().unwrap_or("");
    let size = query.payload().map_or(0, |b| b.len());
    let payload = if size > state.max_request_bytes {
        None
    } else {
        Some(query.payload().map(|b| b.to_bytes().into_owned()).unwrap_or_default())
    };
    let reply = match payload {
        None => Err(Failure::new(
            ErrorKind::Capacity,
            format!(
                "`{op}`: a request of {size} bytes exceeds this server's --max-request-bytes = {} bytes",
                state.max_request_bytes
            ),
            "send smaller requests (fewer envs per step_batch, one options map instead of one per env), \
             or start the server with a larger --max-request-bytes",
        )),
        Some(payload) => serve_payload(state, op, &payload),
    };
    let bytes = match reply {
        Ok(b) => b,
        Err(Failure(error)) => {
            warn!(op, kind = error.kind.name(), cause = %error.cause, "error reply");
            p::encode(&p::ErrorReply { v: p::VERSION, error })
        }
    };
    if let Err(e) = query.reply(query.key_expr().clone(), bytes).wait() {
        warn!(op, "reply failed: {e}");
    }
}

/// Handles one decoded-size-checked payload; a panic is an `internal` error reply.
fn serve_payload(state: &State, op: &str, payload: &[u8]) -> Reply {
    match catch_unwind(AssertUnwindSafe(|| handle(state, op, payload))) {
        Ok(r) => r,
        Err(e) => Err(Failure::new(
            ErrorKind::Internal,
            format!("`{op}`: the server failed while serving this request: {}", panic_message(&*e)),
            "the server keeps serving; please report the request and the server log",
        )),
    }
}

/// A running server. [`Server::stop`] (or dropping it) shuts it down.
pub struct Server {
    id: String,
    namespace: String,
    locators: Vec<String>,
    session: Option<zenoh::Session>,
    queryable: Option<Queryable<FifoChannelHandler<Query>>>,
    token: Option<LivelinessToken>,
    client_sub: Option<zenoh::pubsub::Subscriber<()>>,
    workers: Vec<JoinHandle<()>>,
    reaper: Option<JoinHandle<()>>,
    stop_reaper: Option<std::sync::mpsc::Sender<()>>,
    state: Arc<State>,
}

impl std::fmt::Debug for Server {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Server").field("id", &self.id).field("locators", &self.locators).finish()
    }
}

impl Server {
    /// Opens the Zenoh session, declares the queryable and the liveliness token, and starts
    /// the workers. The server serves when this returns.
    pub fn start(opts: &ServerOptions) -> Result<Self, ServerError> {
        if opts.namespace.is_empty() || opts.namespace.contains(['/', '*', '$', '?', '#']) {
            return Err(ServerError::Option(
                "namespace",
                format!("{:?}: one key chunk, no / * $ ? #", opts.namespace),
            ));
        }
        if let Some(id) = &opts.id
            && (id.is_empty() || id.contains(['/', '*', '$', '?', '#']) || id == "clients")
        {
            return Err(ServerError::Option(
                "id",
                format!("{id:?}: one key chunk, no / * $ ? #, not `clients`"),
            ));
        }
        if opts.max_envs == 0 {
            return Err(ServerError::Option("max-envs", "0: allowed at least 1".into()));
        }
        let (lo, hi) = MAX_REQUEST_BYTES_RANGE;
        if !(lo..=hi).contains(&opts.max_request_bytes) {
            return Err(ServerError::Option(
                "max-request-bytes",
                format!("{}: allowed [{lo}, {hi}] bytes", opts.max_request_bytes),
            ));
        }
        let mut config = zenoh_config(&opts.mode, &opts.listen, &opts.connect, opts.multicast)
            .map_err(|e| ServerError::Option("zenoh config", e))?;
        opts.tls.apply(&mut config, &opts.listen).map_err(|e| ServerError::Option("tls", e))?;
        let zenoh_cap = (4 * opts.max_request_bytes).max(64 << 20);
        config
            .insert_json5("transport/link/rx/max_message_size", &zenoh_cap.to_string())
            .map_err(|e| ServerError::Option("zenoh config", format!("max_message_size: {e}")))?;
        let session = zenoh::open(config).wait().map_err(zerr)?;
        let id = opts.id.clone().unwrap_or_else(|| session.zid().to_string());
        let locators = opts.listen.clone();
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let state = Arc::new(State {
            id: id.clone(),
            max_envs: opts.max_envs,
            max_request_bytes: opts.max_request_bytes,
            cores,
            next_id: AtomicU64::new(1),
            table: Mutex::new(Table::default()),
        });
        let ns = &opts.namespace;
        let queryable = session.declare_queryable(format!("vortex/{ns}/{id}/*")).wait().map_err(zerr)?;
        let workers_n = if opts.workers == 0 { cores.max(2) } else { opts.workers };
        let workers = (0..workers_n)
            .map(|w| {
                let rx = queryable.handler().clone();
                let st = state.clone();
                std::thread::Builder::new()
                    .name(format!("env_server-w{w}"))
                    .spawn(move || {
                        while let Ok(q) = rx.recv() {
                            serve_one(&st, q);
                        }
                    })
                    .expect("spawn a worker thread")
            })
            .collect();
        let st = state.clone();
        let prefix = format!("vortex/{ns}/clients/");
        let client_sub = session
            .liveliness()
            .declare_subscriber(format!("{prefix}*"))
            .history(true)
            .callback(move |s| {
                if s.kind() == SampleKind::Delete
                    && let Some(client) = s.key_expr().as_str().strip_prefix(&prefix)
                {
                    st.free_owner(client);
                }
            })
            .wait()
            .map_err(zerr)?;
        // The reaper ticks until `stop_reaper` is dropped (at once, not after a tick).
        let (stop_reaper, ticks) = std::sync::mpsc::channel::<()>();
        let reaper = opts.idle_lease.map(|lease| {
            let st = state.clone();
            let tick = (lease / 4).clamp(Duration::from_millis(10), Duration::from_secs(1));
            std::thread::spawn(move || {
                while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = ticks.recv_timeout(tick) {
                    st.free_idle(lease);
                }
            })
        });
        let token = session.liveliness().declare_token(p::alive_key(ns, &id)).wait().map_err(zerr)?;
        info!(id, namespace = %ns, ?locators, max_envs = opts.max_envs, workers = workers_n, "serving");
        Ok(Self {
            id,
            namespace: ns.clone(),
            locators,
            session: Some(session),
            queryable: Some(queryable),
            token: Some(token),
            client_sub: Some(client_sub),
            workers,
            reaper,
            stop_reaper: Some(stop_reaper),
            state,
        })
    }

    /// The server id (third chunk of its keys).
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The endpoints the session listens on.
    pub fn locators(&self) -> &[String] {
        &self.locators
    }

    /// Envs hosted now.
    pub fn envs_hosted(&self) -> usize {
        lock(&self.state.table).used
    }

    /// `env_server ready: listening on <locators> namespace <ns> id <id>`.
    pub fn ready_line(&self) -> String {
        format!(
            "env_server ready: listening on {} namespace {} id {}",
            self.locators.join(","),
            self.namespace,
            self.id
        )
    }

    /// Blocks until the server stops (it never does on its own).
    pub fn wait(mut self) {
        for w in std::mem::take(&mut self.workers) {
            let _ = w.join();
        }
    }

    /// Withdraws the liveliness token (clients see the server gone at once) and the
    /// queryable, lets the workers finish the requests in hand (each gets its reply), frees
    /// every env, closes the session; returns the number of envs freed.
    pub fn stop(mut self) -> usize {
        self.shutdown()
    }

    fn shutdown(&mut self) -> usize {
        if self.session.is_none() {
            return 0;
        }
        if let Some(t) = self.token.take() {
            let _ = t.undeclare().wait();
        }
        if let Some(s) = self.client_sub.take() {
            let _ = s.undeclare().wait();
        }
        if let Some(q) = self.queryable.take() {
            let _ = q.undeclare().wait();
        }
        for w in std::mem::take(&mut self.workers) {
            let _ = w.join();
        }
        drop(self.stop_reaper.take());
        if let Some(r) = self.reaper.take() {
            let _ = r.join();
        }
        let freed = {
            let mut t = lock(&self.state.table);
            let (batches, envs) = (t.envs.len(), t.used);
            t.envs.clear();
            t.used = 0;
            info!(id = %self.id, batches, envs, "stopped: queryable and liveliness token withdrawn, envs freed");
            envs
        };
        if let Some(s) = self.session.take() {
            let _ = s.close().wait();
        }
        freed
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}
