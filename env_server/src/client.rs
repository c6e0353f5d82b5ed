//! The Rust client: a [`Connection`] to one server and [`RemoteBatch`]es on it; a
//! [`RemoteVector`] spreads envs over several connections (servers) and steps them at once.
//!
//! Every request has a deadline ([`ClientOptions::timeout`]): a server that does not answer
//! in time is a [`ClientError::Timeout`], one that is gone (no queryable answers, or its
//! liveliness token vanished) a [`ClientError::NoReply`] / [`ClientError::ServerLost`]. A
//! call never blocks longer than its timeout (plus a small grace).
//!
//! [`Connection::open`] returns once the server answers a `ping` (its queryable is routed,
//! not only its liveliness token seen).
//!
//! The connection declares the client's liveliness token `vortex/<ns>/clients/<id>`: the
//! server frees this client's envs when the token vanishes (the connection is dropped, the
//! process dies or the link is lost).

use crate::protocol::{self as p, ErrorKind};
use crate::server::TlsOptions;
use env_core::batch::AutoReset;
use env_core::env::StepInfo;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::sample::SampleKind;

/// Errors of the client.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ClientError {
    /// The server answered with an error reply.
    #[error("server error ({kind}) on `{op}`: {cause} (remedy: {remedy})", kind = kind.name())]
    Remote {
        /// The operation.
        op: String,
        /// The class of the error.
        kind: ErrorKind,
        /// What went wrong.
        cause: String,
        /// What to do about it.
        remedy: String,
        /// A `step` that failed for some envs only: which failed, and the others' results.
        partial: Option<Box<PartialStep>>,
    },
    /// The session could not be opened: no link to any endpoint (nothing listens there,
    /// or a TLS handshake was refused).
    #[error(
        "cannot connect to {endpoints:?}: {cause} (is the server running there? a `tls/` endpoint \
         needs the server's CA (`root_ca`) and, if it requires client auth, a certificate that CA signed)"
    )]
    Connect {
        /// The endpoints tried.
        endpoints: Vec<String>,
        /// Zenoh's error.
        cause: String,
    },
    /// No reply within the timeout.
    #[error(
        "`{op}`: no reply from server `{server}` within {after:?} (server overloaded, hung or unreachable)"
    )]
    Timeout {
        /// The operation.
        op: String,
        /// The server id.
        server: String,
        /// The timeout.
        after: Duration,
    },
    /// The request reached no server (none serves the key).
    #[error("`{key}`: no server answered (it is not running, or its id or namespace differ)")]
    NoReply {
        /// The key expression asked.
        key: String,
    },
    /// The server's liveliness token vanished: it stopped or the link broke.
    #[error("server `{server}` is gone (its liveliness token vanished); make envs on a running server")]
    ServerLost {
        /// The server id.
        server: String,
    },
    /// A [`RemoteVector`]'s server failed (timed out, vanished, answered nothing): the envs
    /// it held are lost; the other servers keep theirs.
    #[error("server `{server}` (envs {}..{} of the vector) is lost: {cause}", envs.start, envs.end)]
    Lost {
        /// The server id.
        server: String,
        /// The envs of the vector it held.
        envs: std::ops::Range<usize>,
        /// What happened.
        cause: Box<ClientError>,
    },
    /// Actions refused by the client before anything was sent (names the env and component).
    #[error("{0}")]
    InvalidAction(String),
    /// A reply that is not protocol v1.
    #[error("protocol violation: {0}")]
    Protocol(String),
    /// Zenoh failed (open, declare, send).
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// Result alias of the client.
pub type Result<T, E = ClientError> = std::result::Result<T, E>;

fn zerr(e: impl std::fmt::Display) -> ClientError {
    ClientError::Zenoh(e.to_string())
}

/// How to reach a server.
#[derive(Clone, Debug)]
pub struct ClientOptions {
    /// Zenoh endpoints to connect to (the server's, or a router's).
    pub connect: Vec<String>,
    /// Zenoh mode of the client session (`client` by default).
    pub mode: String,
    /// The namespace.
    pub namespace: String,
    /// The server id; `None`: the first server found alive in the namespace.
    pub server_id: Option<String>,
    /// Deadline of each request.
    pub timeout: Duration,
    /// TLS files for `tls/` endpoints: `root_ca` (the server's CA) and, for a server that
    /// requires client auth, `cert` and `key` (`client_auth` is implied by `cert`).
    pub tls: TlsOptions,
}

impl Default for ClientOptions {
    fn default() -> Self {
        Self {
            connect: vec![p::DEFAULT_LISTEN.to_string()],
            mode: "client".into(),
            namespace: p::DEFAULT_NAMESPACE.into(),
            server_id: None,
            timeout: Duration::from_secs(10),
            tls: TlsOptions::default(),
        }
    }
}

/// A session to one server (shared by the [`RemoteBatch`]es on it).
pub struct Connection {
    session: zenoh::Session,
    namespace: String,
    server_id: String,
    client_id: String,
    timeout: Duration,
    lost: Arc<AtomicBool>,
    _token: LivelinessToken,
    _server_watch: zenoh::pubsub::Subscriber<()>,
}

impl std::fmt::Debug for Connection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Connection")
            .field("server_id", &self.server_id)
            .field("client_id", &self.client_id)
            .finish()
    }
}

impl Connection {
    /// Opens a session, finds the server (by id, or the first alive in the namespace),
    /// declares this client's liveliness token and watches the server's.
    pub fn open(opts: &ClientOptions) -> Result<Arc<Self>> {
        let mut config =
            crate::server::zenoh_config(&opts.mode, &[], &opts.connect, false).map_err(ClientError::Zenoh)?;
        let tls =
            TlsOptions { client_auth: opts.tls.client_auth || opts.tls.cert.is_some(), ..opts.tls.clone() };
        tls.apply(&mut config, &[]).map_err(|e| ClientError::Zenoh(format!("tls: {e}")))?;
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| ClientError::Connect { endpoints: opts.connect.clone(), cause: e.to_string() })?;
        let ns = &opts.namespace;
        let pattern = p::alive_key(ns, opts.server_id.as_deref().unwrap_or("*"));
        let deadline = Instant::now() + opts.timeout;
        // The link may take a moment after `open`: ask until the deadline.
        let server_id = loop {
            let replies = session
                .liveliness()
                .get(&pattern)
                .timeout(Duration::from_millis(500))
                .wait()
                .map_err(zerr)?;
            let mut found = None;
            while let Ok(Some(r)) = replies.recv_deadline(Instant::now() + Duration::from_secs(1)) {
                if let Ok(s) = r.result() {
                    let key = s.key_expr().as_str();
                    found = key.strip_suffix("/alive").and_then(|k| k.rsplit('/').next()).map(str::to_string);
                    break;
                }
            }
            if let Some(id) = found {
                break id;
            }
            if Instant::now() >= deadline {
                return Err(ClientError::NoReply { key: pattern });
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let client_id = format!("{}-{}", session.zid(), std::process::id());
        let token = session.liveliness().declare_token(p::client_key(ns, &client_id)).wait().map_err(zerr)?;
        let lost = Arc::new(AtomicBool::new(false));
        let flag = lost.clone();
        let watch = session
            .liveliness()
            .declare_subscriber(p::alive_key(ns, &server_id))
            .history(true)
            .callback(move |s| {
                if s.kind() == SampleKind::Delete {
                    flag.store(true, Ordering::SeqCst);
                }
            })
            .wait()
            .map_err(zerr)?;
        let conn = Self {
            session,
            namespace: ns.clone(),
            server_id,
            client_id,
            timeout: opts.timeout,
            lost,
            _token: token,
            _server_watch: watch,
        };
        conn.await_queryable(deadline)?;
        Ok(Arc::new(conn))
    }

    /// `ping` until the server's queryable answers, or `deadline`. Zenoh may propagate a
    /// liveliness token before the queryable declared ahead of it (eclipse-zenoh/zenoh#588):
    /// a request sent then matches no queryable, and its query ends at once with no reply —
    /// a `make` right after `open` failed with [`ClientError::NoReply`] behind a router. Any
    /// reply proves the route: an error reply too (a server without `ping` answers
    /// `not_found`).
    fn await_queryable(&self, deadline: Instant) -> Result<()> {
        let ping = p::encode(&p::PingRequest { v: p::VERSION });
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let err = match self.call_raw_timeout(
                "ping",
                ping.clone(),
                left.clamp(Duration::from_millis(50), Duration::from_millis(500)),
            ) {
                Ok(_) => return Ok(()),
                Err(e @ (ClientError::NoReply { .. } | ClientError::Timeout { .. })) => e,
                Err(e) => return Err(e),
            };
            if Instant::now() >= deadline {
                return Err(err);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The server's id.
    pub fn server_id(&self) -> &str {
        &self.server_id
    }

    /// This client's id (its envs are freed when its token vanishes).
    pub fn client_id(&self) -> &str {
        &self.client_id
    }

    /// Whether the server's liveliness token vanished.
    pub fn server_lost(&self) -> bool {
        self.lost.load(Ordering::SeqCst)
    }

    /// Sends raw bytes to `op` and returns the raw reply (no decoding): for tests and
    /// foreign payloads.
    pub fn call_raw(&self, op: &str, payload: Vec<u8>) -> Result<Vec<u8>> {
        self.call_raw_timeout(op, payload, self.timeout)
    }

    fn call_raw_timeout(&self, op: &str, payload: Vec<u8>, timeout: Duration) -> Result<Vec<u8>> {
        self.send(op, payload, timeout)?.recv()
    }

    /// Sends a request without waiting for its reply (which [`Pending::recv`] returns): for
    /// requests to several servers at once.
    pub fn send(&self, op: &str, payload: Vec<u8>, timeout: Duration) -> Result<Pending<'_>> {
        if self.server_lost() {
            return Err(ClientError::ServerLost { server: self.server_id.clone() });
        }
        let key = p::op_key(&self.namespace, &self.server_id, op);
        let start = Instant::now();
        let replies = self.session.get(&key).payload(payload).timeout(timeout).wait().map_err(zerr)?;
        Ok(Pending { conn: self, op: op.to_string(), key, start, timeout, replies })
    }

    fn timeout_error(&self, op: &str, after: Duration) -> ClientError {
        if self.server_lost() {
            return ClientError::ServerLost { server: self.server_id.clone() };
        }
        ClientError::Timeout { op: op.into(), server: self.server_id.clone(), after }
    }

    /// Sends `request` to `op` and decodes the reply (an error reply is
    /// [`ClientError::Remote`]).
    pub fn call<T: DeserializeOwned>(&self, op: &str, request: &impl Serialize) -> Result<T> {
        decode_reply(op, &self.call_raw(op, p::encode(request))?)
    }
}

/// A request sent by [`Connection::send`], its reply not yet received.
pub struct Pending<'a> {
    conn: &'a Connection,
    op: String,
    key: String,
    start: Instant,
    timeout: Duration,
    replies: FifoChannelHandler<zenoh::query::Reply>,
}

impl Pending<'_> {
    /// Waits for the reply (at most until the request's timeout, plus a small grace).
    pub fn recv(self) -> Result<Vec<u8>> {
        let Pending { conn, op, key, start, timeout, replies } = self;
        // Zenoh ends the query at its timeout; the grace only guards against a lost end.
        match replies.recv_deadline(start + timeout + Duration::from_millis(500)) {
            Ok(Some(reply)) => match reply.into_result() {
                Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
                Err(e) => Err(ClientError::Protocol(format!(
                    "`{op}`: a Zenoh error reply: {}",
                    String::from_utf8_lossy(&e.payload().to_bytes())
                ))),
            },
            Ok(None) => Err(conn.timeout_error(&op, timeout)),
            Err(_) if start.elapsed() >= timeout.mul_f64(0.9) => Err(conn.timeout_error(&op, timeout)),
            Err(_) if conn.server_lost() => Err(ClientError::ServerLost { server: conn.server_id.clone() }),
            Err(_) => Err(ClientError::NoReply { key }),
        }
    }
}

/// Decodes a reply: an error reply becomes [`ClientError::Remote`].
pub fn decode_reply<T: DeserializeOwned>(op: &str, bytes: &[u8]) -> Result<T> {
    let env: p::Envelope =
        rmp_serde::from_slice(bytes).map_err(|e| ClientError::Protocol(format!("`{op}` reply: {e}")))?;
    if env.v.as_ref().and_then(|v| v.as_u64()) != Some(u64::from(p::VERSION)) {
        return Err(ClientError::Protocol(format!("`{op}` reply: v = {:?}, expected {}", env.v, p::VERSION)));
    }
    if let Some(e) = env.error {
        let partial = match (e.failed, e.partial) {
            (Some(failed), Some(reply)) => {
                Some(Box::new(PartialStep { failed, output: StepOutput::from_reply(*reply)? }))
            }
            _ => None,
        };
        return Err(ClientError::Remote {
            op: op.into(),
            kind: e.kind,
            cause: e.cause,
            remedy: e.remedy,
            partial,
        });
    }
    rmp_serde::from_slice(bytes).map_err(|e| ClientError::Protocol(format!("`{op}` reply: {e}")))
}

/// What to make: a config like Python's keyword arguments or a TOML document.
#[derive(Clone, Debug, Default)]
pub struct MakeOptions {
    /// `paper` (default) or `random`.
    pub scenario: Option<String>,
    /// A whole config as TOML (instead of `scenario`).
    pub toml: Option<String>,
    /// Config fields merged into the base.
    pub overrides: Option<serde_json::Value>,
    /// Envs in the batch (default 1).
    pub num_envs: usize,
    /// The autoreset mode.
    pub autoreset: AutoReset,
    /// Threads stepping the batch (default: the server's choice).
    pub threads: Option<usize>,
}

/// What a step returns (decoded arrays).
#[derive(Clone, Debug, PartialEq)]
pub struct StepOutput {
    /// Observations, `num_envs × obs_dim`.
    pub obs: Vec<f32>,
    /// Rewards.
    pub rewards: Vec<f64>,
    /// Terminated flags.
    pub terminated: Vec<bool>,
    /// Truncated flags.
    pub truncated: Vec<bool>,
    /// Envs reset during this step.
    pub was_reset: Vec<bool>,
    /// Infos (when asked).
    pub infos: Option<Vec<StepInfo>>,
    /// `same_step`: final observations (rows of envs that ended).
    pub final_obs: Option<Vec<f32>>,
    /// `same_step`: envs that ended in this step.
    pub has_final: Option<Vec<bool>>,
    /// `same_step`: their final infos.
    pub final_infos: Option<Vec<Option<StepInfo>>>,
}

impl StepOutput {
    /// Decodes a step reply.
    pub fn from_reply(r: p::StepReply) -> Result<Self> {
        let pe = ClientError::Protocol;
        Ok(Self {
            obs: p::f32s("obs", &r.obs).map_err(pe)?,
            rewards: p::f64s("rewards", &r.rewards).map_err(pe)?,
            terminated: p::bools("terminated", &r.terminated).map_err(pe)?,
            truncated: p::bools("truncated", &r.truncated).map_err(pe)?,
            was_reset: p::bools("was_reset", &r.was_reset).map_err(pe)?,
            infos: r.infos,
            final_obs: r.final_obs.map(|b| p::f32s("final_obs", &b)).transpose().map_err(pe)?,
            has_final: r.has_final.map(|b| p::bools("has_final", &b)).transpose().map_err(pe)?,
            final_infos: r.final_infos,
        })
    }
}

/// What a `step` that failed for some envs returned for the others (see
/// [`ClientError::Remote`]): the failed envs need a reset (the next step does it under the
/// autoreset modes); the rows of the others in `output` are their results.
#[derive(Clone, Debug, PartialEq)]
pub struct PartialStep {
    /// The envs that failed, ascending.
    pub failed: Vec<p::EnvFailure>,
    /// The whole batch's step output; rows of failed envs are zeros.
    pub output: StepOutput,
}

/// A batch of envs on a server.
#[derive(Debug)]
pub struct RemoteBatch {
    conn: Arc<Connection>,
    spec: p::SpecReply,
    closed: bool,
}

impl RemoteBatch {
    /// Makes a batch on the server of `conn`.
    pub fn make(conn: &Arc<Connection>, opts: &MakeOptions) -> Result<Self> {
        let req = p::MakeRequest {
            v: p::VERSION,
            scenario: opts.scenario.clone(),
            toml: opts.toml.clone(),
            overrides: opts.overrides.clone(),
            num_envs: Some(opts.num_envs.max(1)),
            autoreset: Some(opts.autoreset),
            threads: opts.threads,
            client_id: Some(conn.client_id.clone()),
        };
        let spec: p::SpecReply = conn.call("make", &req)?;
        Ok(Self { conn: conn.clone(), spec, closed: false })
    }

    /// The batch's id on its server.
    pub fn env_id(&self) -> u64 {
        self.spec.env_id
    }
    /// The spec the server sent with `make`.
    pub fn spec(&self) -> &p::SpecReply {
        &self.spec
    }
    /// Envs in the batch.
    pub fn num_envs(&self) -> usize {
        self.spec.num_envs
    }
    /// Observation length per env.
    pub fn obs_dim(&self) -> usize {
        self.spec.obs_dim
    }
    /// The connection.
    pub fn connection(&self) -> &Arc<Connection> {
        &self.conn
    }

    /// Asks the server for the spec again.
    pub fn fetch_spec(&self) -> Result<p::SpecReply> {
        self.conn.call("spec", &p::EnvRequest { v: p::VERSION, env_id: self.env_id() })
    }

    /// Resets every env (env `i` seeded `seed + i`); the observations.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>> {
        let r = p::ResetRequest {
            v: p::VERSION,
            env_id: self.env_id(),
            seed,
            infos: Some(false),
            ..Default::default()
        };
        self.reset_with(&r).map(|(obs, _)| obs)
    }

    /// A full reset request (its `v` and `env_id` are set here); observations and infos.
    pub fn reset_with(&mut self, req: &p::ResetRequest) -> Result<(Vec<f32>, Option<Vec<StepInfo>>)> {
        let req = p::ResetRequest { v: p::VERSION, env_id: self.env_id(), ..req.clone() };
        let r: p::ResetReply = self.conn.call("reset", &req)?;
        Ok((p::f32s("obs", &r.obs).map_err(ClientError::Protocol)?, r.infos))
    }

    /// Steps every env (`actions`: `num_envs × action_dim`), with infos.
    pub fn step(&mut self, actions: &[f64]) -> Result<StepOutput> {
        self.step_opts(actions, true)
    }

    /// Steps every env; `infos`: whether the reply carries them.
    pub fn step_opts(&mut self, actions: &[f64], infos: bool) -> Result<StepOutput> {
        let req = p::StepRequest {
            v: Some(p::VERSION),
            env_id: self.env_id(),
            actions: p::f64_bytes(actions),
            infos: Some(infos),
        };
        StepOutput::from_reply(self.conn.call("step", &req)?)
    }

    /// The actions of the policy `spec` (`planner`, `hysteresis:1`, `fixed:30,10`, ...) for
    /// every env, computed on the server (`num_envs × action_dim`).
    pub fn plan(&mut self, policy: &str) -> Result<Vec<f64>> {
        let req = p::PlanRequest { v: p::VERSION, env_id: self.env_id(), policy: policy.into() };
        let r: p::PlanReply = self.conn.call("plan", &req)?;
        p::f64s("actions", &r.actions).map_err(ClientError::Protocol)
    }

    /// Frees the batch on the server.
    pub fn close(mut self) -> Result<()> {
        self.closed = true;
        let _: p::CloseReply =
            self.conn.call("close", &p::EnvRequest { v: p::VERSION, env_id: self.env_id() })?;
        Ok(())
    }
}

impl Drop for RemoteBatch {
    fn drop(&mut self) {
        if !self.closed && !self.conn.server_lost() {
            // Best effort, without waiting: the leases free it otherwise.
            let req = p::encode(&p::EnvRequest { v: p::VERSION, env_id: self.env_id() });
            let key = p::op_key(&self.conn.namespace, &self.conn.server_id, "close");
            let _ = self.conn.session.get(key).payload(req).timeout(Duration::from_secs(1)).wait();
        }
    }
}

/// The step outputs of consecutive blocks of envs joined in env order (an optional field
/// stays only if every block has it).
fn join_outputs(outs: Vec<StepOutput>) -> StepOutput {
    fn join<T>(a: &mut Option<Vec<T>>, b: Option<Vec<T>>) {
        match (a.as_mut(), b) {
            (Some(a), Some(b)) => a.extend(b),
            _ => *a = None,
        }
    }
    let mut it = outs.into_iter();
    let mut o = it.next().expect("at least one part");
    for s in it {
        o.obs.extend(s.obs);
        o.rewards.extend(s.rewards);
        o.terminated.extend(s.terminated);
        o.truncated.extend(s.truncated);
        o.was_reset.extend(s.was_reset);
        join(&mut o.infos, s.infos);
        join(&mut o.final_obs, s.final_obs);
        join(&mut o.has_final, s.has_final);
        join(&mut o.final_infos, s.final_infos);
    }
    o
}

/// `num_envs` envs spread over several servers: one [`RemoteBatch`] per connection, in
/// contiguous blocks (the first `num_envs % servers` blocks one env larger), every request
/// sent to all servers before any reply is awaited. Env `i` of the vector is seeded
/// `seed + i` whatever the split, so a rollout equals the one of one batch of `num_envs`.
///
/// A server that fails (timeout, vanished, no queryable) is [`ClientError::Lost`] naming it
/// and the envs it held; the other batches stay on their servers.
#[derive(Debug)]
pub struct RemoteVector {
    parts: Vec<RemoteBatch>,
    starts: Vec<usize>,
    num_envs: usize,
    obs_dim: usize,
    action_dim: usize,
}

impl RemoteVector {
    /// Makes `opts.num_envs` envs over `conns` (at most one block per connection; fewer
    /// envs than connections use the first ones).
    pub fn make(conns: &[Arc<Connection>], opts: &MakeOptions) -> Result<Self> {
        let n = opts.num_envs.max(1);
        if conns.is_empty() {
            return Err(ClientError::Protocol("RemoteVector::make: no connection given".into()));
        }
        let k = conns.len().min(n);
        let (base, extra) = (n / k, n % k);
        let mut parts = Vec::with_capacity(k);
        let mut starts = Vec::with_capacity(k);
        let mut start = 0;
        for (j, conn) in conns.iter().take(k).enumerate() {
            let m = base + usize::from(j < extra);
            parts.push(RemoteBatch::make(conn, &MakeOptions { num_envs: m, ..opts.clone() })?);
            starts.push(start);
            start += m;
        }
        let (obs_dim, action_dim) = (parts[0].obs_dim(), parts[0].spec().action_dim);
        if let Some(p) = parts.iter().find(|p| (p.obs_dim(), p.spec().action_dim) != (obs_dim, action_dim)) {
            return Err(ClientError::Protocol(format!(
                "server `{}` made envs with obs_dim {}, action_dim {} != {obs_dim}, {action_dim}: mixed server versions?",
                p.conn.server_id(),
                p.obs_dim(),
                p.spec().action_dim
            )));
        }
        Ok(Self { parts, starts, num_envs: n, obs_dim, action_dim })
    }

    /// Envs in the vector.
    pub fn num_envs(&self) -> usize {
        self.num_envs
    }
    /// Observation length per env.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// Action components per env (the spec's: 2, or 3 with `action.turn = "agent"`).
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }
    /// The batches, in env order, with the index of each one's first env.
    pub fn parts(&self) -> impl Iterator<Item = (usize, &RemoteBatch)> {
        self.starts.iter().copied().zip(&self.parts)
    }

    fn range(&self, j: usize) -> std::ops::Range<usize> {
        self.starts[j]..self.starts[j] + self.parts[j].num_envs()
    }

    /// Sends `requests[j]` to part `j`, all before any reply is awaited; the decoded replies
    /// in part order. Transport failures become [`ClientError::Lost`] (the first failing
    /// part's, after every reply arrived or timed out).
    fn call_all<T: DeserializeOwned>(&self, op: &str, requests: Vec<Vec<u8>>) -> Result<Vec<T>> {
        self.call_each(op, requests).into_iter().collect()
    }

    /// [`RemoteVector::call_all`] with every part's own result (transport failures as
    /// [`ClientError::Lost`]).
    fn call_each<T: DeserializeOwned>(&self, op: &str, requests: Vec<Vec<u8>>) -> Vec<Result<T>> {
        let lost = |j: usize, cause: ClientError| match cause {
            ClientError::Remote { .. } | ClientError::Protocol(_) => cause,
            c => ClientError::Lost {
                server: self.parts[j].conn.server_id().to_string(),
                envs: self.range(j),
                cause: Box::new(c),
            },
        };
        let pending: Vec<Result<Pending<'_>>> =
            self.parts.iter().zip(requests).map(|(b, r)| b.conn.send(op, r, b.conn.timeout)).collect();
        pending
            .into_iter()
            .enumerate()
            .map(|(j, p)| {
                p.and_then(Pending::recv)
                    .and_then(|bytes| decode_reply::<T>(op, &bytes))
                    .map_err(|e| lost(j, e))
            })
            .collect()
    }

    /// Resets every env (env `i` seeded `seed + i`); the observations.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>> {
        let requests = (0..self.parts.len())
            .map(|j| {
                p::encode(&p::ResetRequest {
                    v: p::VERSION,
                    env_id: self.parts[j].env_id(),
                    seeds: seed.map(|s| self.range(j).map(|i| Some(s + i as u64)).collect()),
                    infos: Some(false),
                    ..Default::default()
                })
            })
            .collect();
        let replies: Vec<p::ResetReply> = self.call_all("reset", requests)?;
        let mut obs = Vec::with_capacity(self.num_envs * self.obs_dim);
        for r in replies {
            obs.extend(p::f32s("obs", &r.obs).map_err(ClientError::Protocol)?);
        }
        Ok(obs)
    }

    /// Steps every env (`actions`: `num_envs × action_dim`); `infos`: whether the replies
    /// carry them. The outputs of the parts joined in env order.
    pub fn step(&mut self, actions: &[f64], infos: bool) -> Result<StepOutput> {
        let ad = self.action_dim;
        if actions.len() != ad * self.num_envs {
            return Err(ClientError::InvalidAction(format!(
                "invalid `actions`: {} components: allowed num_envs × action_dim = {} × {ad} = {}",
                actions.len(),
                self.num_envs,
                ad * self.num_envs
            )));
        }
        if let Some(k) = actions.iter().position(|a| !a.is_finite()) {
            return Err(ClientError::InvalidAction(format!(
                "invalid action of env {}: component {} = {}: allowed a finite number; no env stepped",
                k / ad,
                k % ad,
                actions[k]
            )));
        }
        let requests = (0..self.parts.len())
            .map(|j| {
                let r = self.range(j);
                p::encode(&p::StepRequest {
                    v: Some(p::VERSION),
                    env_id: self.parts[j].env_id(),
                    actions: p::f64_bytes(&actions[ad * r.start..ad * r.end]),
                    infos: Some(infos),
                })
            })
            .collect();
        let results: Vec<Result<p::StepReply>> = self.call_each("step", requests);
        // An error that is not a partly failed step (a lost server, a refused step) wins.
        if results.iter().any(|r| !matches!(r, Ok(_) | Err(ClientError::Remote { partial: Some(_), .. }))) {
            return Err(results
                .into_iter()
                .find_map(|r| r.err().filter(|e| !matches!(e, ClientError::Remote { partial: Some(_), .. })))
                .expect("an error"));
        }
        let (mut outs, mut failed, mut first) = (Vec::with_capacity(self.parts.len()), Vec::new(), None);
        for (j, r) in results.into_iter().enumerate() {
            match r {
                Ok(reply) => outs.push(StepOutput::from_reply(reply)?),
                Err(ClientError::Remote { op, kind, cause, remedy, partial: Some(ps) }) => {
                    let start = self.starts[j];
                    failed.extend(ps.failed.into_iter().map(|f| p::EnvFailure { env: start + f.env, ..f }));
                    outs.push(ps.output);
                    let server = self.parts[j].conn.server_id().to_string();
                    first.get_or_insert((op, kind, cause, remedy, server, start));
                }
                Err(e) => return Err(e),
            }
        }
        let joined = join_outputs(outs);
        match first {
            None => Ok(joined),
            Some((op, kind, cause, remedy, server, start)) => {
                let global: Vec<usize> = failed.iter().map(|f| f.env).collect();
                let cause = if self.parts.len() == 1 {
                    cause
                } else {
                    format!(
                        "{cause} [on server `{server}`: its env i is env {start}+i here; envs that failed, over \
                         all servers: {global:?}]"
                    )
                };
                Err(ClientError::Remote {
                    op,
                    kind,
                    cause,
                    remedy,
                    partial: Some(Box::new(PartialStep { failed, output: joined })),
                })
            }
        }
    }

    /// The actions of the policy `spec` for every env, computed on the servers at once.
    pub fn plan(&mut self, policy: &str) -> Result<Vec<f64>> {
        let requests = self
            .parts
            .iter()
            .map(|b| p::encode(&p::PlanRequest { v: p::VERSION, env_id: b.env_id(), policy: policy.into() }))
            .collect();
        let replies: Vec<p::PlanReply> = self.call_all("plan", requests)?;
        let mut out = Vec::with_capacity(self.action_dim * self.num_envs);
        for r in replies {
            out.extend(p::f64s("actions", &r.actions).map_err(ClientError::Protocol)?);
        }
        Ok(out)
    }

    /// Frees every batch (the first error is returned after all were tried).
    pub fn close(self) -> Result<()> {
        let mut first = Ok(());
        for b in self.parts {
            if let Err(e) = b.close()
                && first.is_ok()
            {
                first = Err(e);
            }
        }
        first
    }
}
