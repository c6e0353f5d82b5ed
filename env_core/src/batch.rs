//! Many environments stepped at once on a thread pool.
//!
//! A [`Batch`] owns `n` [`Env`]s (each with its own config; all with the same observation
//! length and action dimension) and a rayon pool. [`Batch::step`] validates first — every buffer length, every
//! env's action (a NaN anywhere is an [`Error::Action`] naming the env) and every env's
//! episode state — and no env moves when that fails. It then steps all envs in parallel,
//! writing observations, rewards and flags into the caller's buffers.
//!
//! # Run-time failures
//! A failure while stepping (a mid-segment [`Error::Numerical`]) does not stop the other
//! envs: every env is stepped, and the error returned is that of the **lowest failing env
//! index** (deterministic, whatever the threads' order). Envs that did not fail have
//! completed their step (their rows of the buffers are written, their autoreset done); a
//! failed env needs a reset ([`Batch::needs_reset`]) and its rows are unspecified; under
//! `NextStep` and `SameStep` it resets itself on the next call (reward 0, flags false,
//! [`Batch::was_reset`] set), under `Disabled` the caller resets it with
//! [`Batch::reset_envs`].
//!
//! # Autoreset ([`AutoReset`], Gymnasium's semantics)
//! * `NextStep` (default): an env that ended stays ended for one call; on the next
//!   [`Batch::step`] its action is ignored, it resets, and it reports its reset observation
//!   with reward 0 and both flags false ([`Batch::was_reset`] marks it).
//! * `SameStep`: an env that ends resets within the same call; the observation returned is
//!   the reset one, the final observation and info are kept ([`Batch::final_obs`],
//!   [`Batch::final_info`]).
//! * `Disabled`: no env resets itself; stepping an ended env is [`Error::EpisodeFinished`]
//!   (before any env moves); the caller resets the ended ones with [`Batch::reset_envs`]
//!   and a mask (Gymnasium's `AutoresetMode.DISABLED` with `options={"reset_mask": ...}`).
//!
//! # Threads
//! The pool is used only when the work of a call is worth the hand-off: a batch of one env
//! or on one thread, or whose envs' steps have recently cost less than
//! [`PARALLEL_MIN_WORK`] in total (a running estimate from the wall time of the last calls,
//! [`Batch::step`]), steps on the calling thread. The results are the same either way
//! (each env is independent); only the speed differs. In parallel, each of up to `threads`
//! participants steps its own contiguous block of envs first, then helps with what is
//! left of the others: an env is stepped by the same thread from call to call unless one
//! starts late (its filter's state then stays in one CPU's caches while the OS leaves the
//! thread there). Unpinned, the calling thread steps the first block itself and only the
//! other blocks are handed to pool workers; with any worker pinned, every worker is woken
//! and the caller waits.
//!
//! The pool's workers can be pinned one per CPU ([`PinThreads`]; default `Off`, as rayon,
//! OpenMP and PyTorch leave placement to the OS). Left to itself the OS may run both
//! workers of a two-worker pool on one CPU for a whole call after the calling thread has
//! worked alone (a training loop between rollouts; the one-env side of a paired
//! benchmark). Measured by the placement probe of `examples/host_probe.rs` on the README's
//! 2-vCPU VM: a job of four ~1.8 ms tasks right after 50–90 ms of the caller alone ran with
//! all four tasks on one CPU in 12 of 20 trials, 7.2 ms (median) against 3.6 ms right after
//! another job; pinned, in none of 20, 3.8 ms. `Auto` suits a process that owns the
//! machine's CPUs (or the CPUs it was given).
//!
//! # Seeding
//! [`Batch::reset`] with seed `s` seeds env `i` with `s + i`; [`Batch::reset_envs`] takes
//! one seed (or none) per env. Autoresets continue each env's own stream, so env `i`
//! reproduces a lone env seeded `s + i` bit for bit.

use crate::config::Validate;
use crate::env::{Env, EnvConfig, ResetOptions, StepInfo};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Largest thread pool a batch accepts (0 means one thread per core).
pub const MAX_THREADS: usize = 1024;

/// Smallest estimated work of one [`Batch::step`] call (the sum of its envs' steps, CPU
/// time) worth handing to the pool: 200 µs. Waking idle pool workers and collecting the
/// results costs tens of µs (more on a loaded machine), so a batch of cheap steps (short
/// segments, small grids) runs faster on the calling thread.
pub const PARALLEL_MIN_WORK: std::time::Duration = std::time::Duration::from_micros(200);

/// When an ended env of a batch is reset.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum AutoReset {
    /// On the step after the one that ended it (default; Gymnasium's `NEXT_STEP`).
    #[default]
    NextStep,
    /// Within the step that ended it, keeping the final observation and info
    /// (Gymnasium's `SAME_STEP`).
    SameStep,
    /// Never: the caller resets ended envs with [`Batch::reset_envs`] (Gymnasium's
    /// `DISABLED`).
    Disabled,
}

/// Whether a batch's pool workers are each pinned to one CPU (module docs, Threads).
/// Pinning is a placement hint only: results are the same either way. It is attempted on
/// Linux, Android and Windows (elsewhere, e.g. macOS, whose affinity tags are hints of
/// their own, nothing is pinned); a CPU the OS refuses leaves that worker unpinned
/// ([`Batch::pinned_threads`] counts the pinned ones).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum PinThreads {
    /// Pin worker `i` to the `i`-th CPU of the creating thread's affinity mask when the
    /// pool has exactly one worker per CPU of that mask and more than one. It compares
    /// counts only: it cannot see other pools or processes, and two such batches (or
    /// processes) pin their worker `i` to the same CPU — balanced while all are busy, but
    /// the OS can no longer move a worker off a CPU another load holds. A pool smaller or
    /// larger than the mask (e.g. a container's CPU quota below its mask) is left alone.
    Auto,
    /// Pin worker `i` to CPU `i mod m` of the `m` CPUs of the mask, whatever the counts
    /// (more workers than CPUs share them).
    On,
    /// Leave every worker to the OS (default).
    #[default]
    Off,
}

impl PinThreads {
    /// Every mode, by the name of its serde form (the Python `pin_threads` values).
    pub const NAMES: [(&'static str, PinThreads); 3] =
        [("auto", PinThreads::Auto), ("on", PinThreads::On), ("off", PinThreads::Off)];

    /// The mode of name `name` ([`PinThreads::NAMES`]), else an [`Error::Config`] of field
    /// `pin_threads` listing the names.
    pub fn from_name(name: &str) -> Result<Self> {
        Self::NAMES
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, p)| *p)
            .ok_or_else(|| Error::config("pin_threads", format!("{name:?}"), "\"off\", \"auto\" or \"on\""))
    }

    /// The CPU worker `worker` of a pool of `threads` workers is pinned to (`None`: left
    /// to the OS), given the creating thread's affinity mask `mask` (its CPUs' ids).
    pub fn cpu(self, worker: usize, threads: usize, mask: &[usize]) -> Option<usize> {
        let pin = match self {
            PinThreads::Auto => threads > 1 && threads == mask.len(),
            PinThreads::On => !mask.is_empty(),
            PinThreads::Off => false,
        };
        pin.then(|| mask[worker % mask.len()])
    }
}

/// One env's part of [`Batch::step`], with the autoreset of `mode`.
#[allow(clippy::too_many_arguments)]
fn step_one(
    mode: AutoReset,
    i: usize,
    env: &mut Env,
    slot: &mut Slot,
    action: &[f64],
    row: &mut [f32],
    final_row: &mut [f32],
    (reward, term, trunc): (&mut f64, &mut bool, &mut bool),
) -> Result<()> {
    slot.was_reset = false;
    slot.has_final = false;
    if mode != AutoReset::Disabled && slot.pending {
        slot.pending = false;
        slot.was_reset = true;
        *reward = 0.0;
        *term = false;
        *trunc = false;
        return env.reset(None, row).map_err(|e| e.in_env(i));
    }
    let (r, te, tr) = env.step(action, row).map_err(|e| {
        // A failed env resets on the next call (unless the caller resets it).
        slot.pending = mode != AutoReset::Disabled && env.needs_reset();
        e.in_env(i)
    })?;
    *reward = r;
    *term = te;
    *trunc = tr;
    if te || tr {
        match mode {
            AutoReset::NextStep => slot.pending = true,
            AutoReset::Disabled => {}
            AutoReset::SameStep => {
                final_row.copy_from_slice(row);
                slot.final_info.clone_from(env.info());
                slot.final_marginals.clone_from(&env.summary().marginals);
                slot.has_final = true;
                slot.was_reset = true;
                env.reset(None, row).map_err(|e| e.in_env(i))?;
            }
        }
    }
    Ok(())
}

/// Per-env bookkeeping of the autoreset.
#[derive(Clone, Debug, Default)]
struct Slot {
    /// The env ended (NextStep) or failed (NextStep, SameStep) in the previous call and
    /// resets in this one.
    pending: bool,
    /// The env was reset during the last call.
    was_reset: bool,
    /// SameStep: the env ended in the last call (its final obs/info are kept).
    has_final: bool,
    final_info: StepInfo,
    /// SameStep: the 1-D marginal posteriors at the end of the episode that ended.
    final_marginals: Vec<Vec<f64>>,
}

/// A batch of environments (see the [module docs](self)).
pub struct Batch {
    envs: Vec<Env>,
    slots: Vec<Slot>,
    final_obs: Vec<f32>,
    obs_dim: usize,
    action_dim: usize,
    autoreset: AutoReset,
    pool: rayon::ThreadPool,
    /// Workers pinned to a CPU ([`PinThreads`]).
    pinned: usize,
    /// Running estimate of one env step's CPU time (s), from the last calls of
    /// [`Batch::step`]; `None` before the first one (which uses the pool).
    step_cost: Option<f64>,
}

impl std::fmt::Debug for Batch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Batch")
            .field("n_envs", &self.envs.len())
            .field("threads", &self.pool.current_num_threads())
            .field("pinned_threads", &self.pinned)
            .field("autoreset", &self.autoreset)
            .finish()
    }
}

/// The `action.turn` giving actions of `dim` components, for error messages.
fn configs_turn(dim: usize) -> &'static str {
    if dim == 3 { "`agent`" } else { "`fixed`" }
}

/// Whether env `k` of `envs` was built from a config equal to `cfg`.
fn envs_cfg_eq(envs: &[Env], k: usize, cfg: &EnvConfig) -> bool {
    envs[k].config() == cfg
}

impl Batch {
    /// A batch of one env per config, on a pool of `threads` threads (0: one per core)
    /// left to the OS ([`PinThreads::Off`]). Every config is validated (errors are
    /// prefixed `envs[i]`); all must give the same observation length.
    pub fn new(configs: Vec<EnvConfig>, threads: usize, autoreset: AutoReset) -> Result<Self> {
        Self::with_pinning(configs, threads, autoreset, PinThreads::Off)
    }

    /// [`Batch::new`] with the workers pinned by `pin`.
    pub fn with_pinning(
        configs: Vec<EnvConfig>,
        threads: usize,
        autoreset: AutoReset,
        pin: PinThreads,
    ) -> Result<Self> {
        if configs.is_empty() {
            return Err(Error::config("num_envs", 0, "at least 1"));
        }
        let obs_dim = configs[0].obs_dim();
        let action_dim = configs[0].action_dim();
        let mut envs: Vec<Env> = Vec::with_capacity(configs.len());
        let mut validated: Vec<usize> = Vec::new();
        for (i, cfg) in configs.into_iter().enumerate() {
            if cfg.action_dim() != action_dim {
                return Err(Error::config(
                    format!("envs[{i}].action.turn"),
                    cfg.action.turn.name(),
                    format!(
                        "{} (the same action dimension in every env of a batch)",
                        configs_turn(action_dim)
                    ),
                ));
            }
            if cfg.obs_dim() != obs_dim {
                return Err(Error::config(
                    format!("envs[{i}].n_vehicles"),
                    cfg.n_vehicles,
                    format!("{} (the same N in every env of a batch)", (obs_dim - 11 - action_dim) / 4),
                ));
            }
            // Validate each distinct config once (a batch usually repeats one config): a
            // config equal to an earlier one was validated with it.
            let seen = validated.iter().any(|&k: &usize| envs_cfg_eq(&envs, k, &cfg));
            if !seen {
                cfg.validate().map_err(|e| e.in_env(i))?;
                validated.push(i);
            }
            envs.push(Env::new_validated(cfg).map_err(|e| e.in_env(i))?);
        }
        if threads > MAX_THREADS {
            return Err(Error::config("threads", threads, format!("[0, {MAX_THREADS}] (0: one per core)")));
        }
        let (pool, pinned) = build_pool(threads, pin)?;
        let n = envs.len();
        Ok(Self {
            envs,
            slots: vec![Slot::default(); n],
            final_obs: vec![0.0; n * obs_dim],
            obs_dim,
            action_dim,
            autoreset,
            pool,
            pinned,
            step_cost: None,
        })
    }

    /// `n` copies of one config.
    pub fn uniform(config: EnvConfig, n: usize, threads: usize, autoreset: AutoReset) -> Result<Self> {
        Self::new(vec![config; n], threads, autoreset)
    }

    /// The running estimate of one env step's CPU time from the last calls of
    /// [`Batch::step`] (`None` before the first): below [`PARALLEL_MIN_WORK`] for the whole
    /// batch, calls step on the calling thread (module docs, Threads).
    pub fn step_cost(&self) -> Option<std::time::Duration> {
        self.step_cost.map(std::time::Duration::from_secs_f64)
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.envs.len()
    }
    /// Whether the batch is empty (never: [`Batch::new`] rejects it).
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }
    /// Observation length of every env.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// Number of action components of every env (2, or 3 with `action.turn = "agent"`).
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }
    /// The autoreset mode.
    pub fn autoreset(&self) -> AutoReset {
        self.autoreset
    }
    /// Threads of the pool.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }
    /// Workers of the pool pinned to a CPU when it was built ([`PinThreads`]; 0 when none
    /// is), whether or not the batch's calls use the pool (a batch of one env or on one
    /// thread steps on the calling thread).
    pub fn pinned_threads(&self) -> usize {
        self.pinned
    }
    /// The envs.
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }
    /// Test hook (feature `fault-injection`): [`Env::inject_fault`] on env `i`.
    #[cfg(feature = "fault-injection")]
    pub fn inject_fault(&mut self, i: usize, step: usize) {
        self.envs[i].inject_fault(step);
    }
    /// The info of env `i` after the last call (for SameStep, that of its new episode
    /// when it was reset; see [`Batch::final_info`]).
    pub fn info(&self, i: usize) -> &StepInfo {
        self.envs[i].info()
    }
    /// Whether env `i` was reset during the last call.
    pub fn was_reset(&self, i: usize) -> bool {
        self.slots[i].was_reset
    }
    /// SameStep: the final observation of env `i` if it ended in the last call.
    pub fn final_obs(&self, i: usize) -> Option<&[f32]> {
        self.slots[i].has_final.then(|| &self.final_obs[i * self.obs_dim..(i + 1) * self.obs_dim])
    }
    /// SameStep: the final info of env `i` if it ended in the last call.
    pub fn final_info(&self, i: usize) -> Option<&StepInfo> {
        self.slots[i].has_final.then_some(&self.slots[i].final_info)
    }
    /// SameStep: the 1-D marginal posteriors (one per parameter axis) at the end of env
    /// `i`'s episode if it ended in the last call (the `marginals` of its final observation).
    pub fn final_marginals(&self, i: usize) -> Option<&[Vec<f64>]> {
        self.slots[i].has_final.then_some(self.slots[i].final_marginals.as_slice())
    }

    /// Resets every env (env `i` seeded `seed + i` when a seed is given), writing the
    /// observations row by row into `obs` (`len × obs_dim`).
    pub fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        let seeds: Vec<Option<u64>> =
            (0..self.envs.len()).map(|i| seed.map(|s| s.wrapping_add(i as u64))).collect();
        self.reset_envs(&seeds, None, &[], obs)
    }

    /// Resets the envs selected by `mask` (all when `None`), env `i` with `seeds[i]` (`None`:
    /// its stream continues) and `options[i]` (`options` empty: none; or one per env), writing
    /// their observations into their rows of `obs` (`len × obs_dim`; other rows untouched).
    /// Everything is checked before any env resets.
    pub fn reset_envs(
        &mut self,
        seeds: &[Option<u64>],
        mask: Option<&[bool]>,
        options: &[ResetOptions],
        obs: &mut [f32],
    ) -> Result<()> {
        let n = self.envs.len();
        self.check_len("obs", obs.len(), n * self.obs_dim)?;
        self.check_len("seeds", seeds.len(), n)?;
        if let Some(m) = mask {
            self.check_len("reset_mask", m.len(), n)?;
        }
        if !options.is_empty() {
            self.check_len("options", options.len(), n)?;
            for (i, (o, env)) in options.iter().zip(&self.envs).enumerate() {
                if mask.is_none_or(|m| m[i]) {
                    o.validate(env.config()).map_err(|e| e.in_env(i))?;
                }
            }
        }
        let none = ResetOptions::default();
        let d = self.obs_dim;
        let Self { envs, slots, pool, pinned, .. } = self;
        let jobs = envs.iter_mut().zip(slots.iter_mut()).zip(obs.chunks_mut(d));
        let results = on_workers(pool, *pinned == 0, jobs.collect(), |i, ((env, slot), row)| {
            if !mask.is_none_or(|m| m[i]) {
                slot.was_reset = false;
                slot.has_final = false;
                return Ok(());
            }
            *slot = Slot {
                final_info: std::mem::take(&mut slot.final_info),
                final_marginals: std::mem::take(&mut slot.final_marginals),
                ..Slot::default()
            };
            slot.was_reset = true;
            let opts = options.get(i).unwrap_or(&none);
            env.reset_with(seeds[i], opts, row).map_err(|e| e.in_env(i))
        });
        results.into_iter().collect()
    }

    /// Whether env `i` must be reset before it steps: its episode ended (and is not pending
    /// an autoreset) or its last segment failed part-way.
    pub fn needs_reset(&self, i: usize) -> bool {
        self.envs[i].needs_reset()
    }

    /// Steps every env with its action (`actions`: `len × action_dim`, row-major), writing
    /// observations (`len × obs_dim`), rewards and flags (`len` each). Every action is
    /// checked before any env moves. A run-time failure returns the error of the lowest
    /// failing env ([module docs](self)); [`Batch::step_each`] returns every env's.
    pub fn step(
        &mut self,
        actions: &[f64],
        obs: &mut [f32],
        rewards: &mut [f64],
        terminated: &mut [bool],
        truncated: &mut [bool],
    ) -> Result<()> {
        self.step_each(actions, obs, rewards, terminated, truncated)?.into_iter().collect()
    }

    /// [`Batch::step`] with one result per env: the outer error is a refusal before any env
    /// moved (buffer lengths, a NaN action, an ended episode); the inner result `i` is env
    /// `i`'s own (an `Err` is a run-time failure of that env only: it needs a reset and its
    /// rows are unspecified; every `Ok` env completed its step and autoreset). For callers
    /// that report every failed env and the others' results (the server's `step`).
    pub fn step_each(
        &mut self,
        actions: &[f64],
        obs: &mut [f32],
        rewards: &mut [f64],
        terminated: &mut [bool],
        truncated: &mut [bool],
    ) -> Result<Vec<Result<()>>> {
        let n = self.envs.len();
        let ad = self.action_dim;
        self.check_len("actions", actions.len(), ad * n)?;
        self.check_len("obs", obs.len(), n * self.obs_dim)?;
        self.check_len("rewards", rewards.len(), n)?;
        self.check_len("terminated", terminated.len(), n)?;
        self.check_len("truncated", truncated.len(), n)?;
        for (i, (a, env)) in actions.chunks_exact(ad).zip(&self.envs).enumerate() {
            // An env about to autoreset ignores its action, but a NaN is still refused.
            env.check_action(a).map_err(|e| e.in_env(i))?;
            if !self.slots[i].pending && env.needs_reset() {
                return Err(Error::EpisodeFinished { env: Some(i) });
            }
        }
        let d = self.obs_dim;
        let mode = self.autoreset;
        let threads = self.pool.current_num_threads();
        // The work of this call, estimated from the last ones (module docs, Threads).
        let small = self.step_cost.is_some_and(|c| c * (n as f64) < PARALLEL_MIN_WORK.as_secs_f64());
        let serial = n == 1 || threads == 1 || small;
        let start = std::time::Instant::now();
        let result = self.step_envs(serial, mode, d, actions, obs, rewards, terminated, truncated);
        // CPU time per env step: the wall time, times the threads busy when parallel.
        let busy = if serial { 1 } else { threads.min(n) };
        let cost = start.elapsed().as_secs_f64() * busy as f64 / n as f64;
        self.step_cost = Some(self.step_cost.map_or(cost, |c| 0.75 * c + 0.25 * cost));
        Ok(result)
    }

    /// The stepping part of [`Batch::step_each`] (inputs checked), on the calling thread or
    /// on the pool: one result per env, in env order.
    #[allow(clippy::too_many_arguments)]
    fn step_envs(
        &mut self,
        serial: bool,
        mode: AutoReset,
        d: usize,
        actions: &[f64],
        obs: &mut [f32],
        rewards: &mut [f64],
        terminated: &mut [bool],
        truncated: &mut [bool],
    ) -> Vec<Result<()>> {
        let n = self.envs.len();
        let ad = self.action_dim;
        let Self { envs, slots, final_obs, pool, pinned, .. } = self;
        if serial {
            // On the calling thread: a hand-off to an idle pool worker costs more than a
            // small env's step (tens of µs of wake-up) and gains nothing.
            let mut results = Vec::with_capacity(n);
            for i in 0..n {
                let row = i * d..(i + 1) * d;
                results.push(step_one(
                    mode,
                    i,
                    &mut envs[i],
                    &mut slots[i],
                    &actions[ad * i..ad * (i + 1)],
                    &mut obs[row.clone()],
                    &mut final_obs[row],
                    (&mut rewards[i], &mut terminated[i], &mut truncated[i]),
                ));
            }
            return results;
        }
        let jobs = envs
            .iter_mut()
            .zip(slots.iter_mut())
            .zip(actions.chunks(ad))
            .zip(obs.chunks_mut(d).zip(final_obs.chunks_mut(d)))
            .zip(rewards.iter_mut().zip(terminated.iter_mut().zip(truncated.iter_mut())));
        // In env order, whatever the threads' order: `step` returns the lowest failing index.
        on_workers(
            pool,
            *pinned == 0,
            jobs.collect(),
            |i, ((((env, slot), action), (row, final_row)), (reward, (term, trunc)))| {
                step_one(mode, i, env, slot, action, row, final_row, (reward, term, trunc))
            },
        )
    }

    fn check_len(&self, field: &str, got: usize, want: usize) -> Result<()> {
        if got == want {
            Ok(())
        } else {
            Err(Error::config(
                field,
                format!("buffer of {got}"),
                format!("{want} ({} envs)", self.envs.len()),
            ))
        }
    }
}

/// `f(i, item)` for every item of `items` on the workers of `pool` (and, when `caller_helps`,
/// on the calling thread), the results in item order.
///
/// The `u = min(t, n)` participants (`t` workers of the pool) share the `n` items:
/// participant `w` takes the `w`-th of `u` contiguous blocks first, in order, then what is
/// left of the other blocks, each from its end, so one that starts late has its items
/// taken by the others. With items of similar cost an item is run by the same participant
/// call after call (an env's filter state stays in one CPU's caches while the OS keeps that
/// thread there), where rayon's work stealing hands it to whichever worker takes it.
/// * `caller_helps` (unpinned pools): the calling thread is participant 0 and `u − 1` jobs
///   are spawned for the others — one worker fewer is handed work than threads run, so
///   the worker that takes a job mostly finds an idle CPU instead of queueing behind the
///   caller (README "Ninth round": a pool job right after the caller worked alone
///   otherwise often ran both workers on one vCPU of this VM). Rayon may still wake the
///   pool's spare worker for a few yields when a job is taken; it finds nothing to do;
/// * otherwise (some worker pinned): one job is broadcast to every worker, worker `w < u` is
///   participant `w`, the others return at once; the call returns when each has run.
fn on_workers<T: Send, R: Send>(
    pool: &rayon::ThreadPool,
    caller_helps: bool,
    items: Vec<T>,
    f: impl Fn(usize, T) -> R + Sync,
) -> Vec<R> {
    use std::sync::{Mutex, PoisonError};
    let n = items.len();
    let u = pool.current_num_threads().min(n);
    let todo: Vec<Mutex<Option<T>>> = items.into_iter().map(|x| Mutex::new(Some(x))).collect();
    let done: Vec<Mutex<Option<R>>> = (0..n).map(|_| Mutex::new(None)).collect();
    // No lock is held while `f` runs, so none can be poisoned (rayon catches a panic of
    // `f`, in a worker or in the caller's own part of the scope, and raises it here once
    // every participant is done).
    let take = |m: &Mutex<Option<T>>| m.lock().unwrap_or_else(PoisonError::into_inner).take();
    let participate = |w: usize| {
        let block = |v: usize| v * n / u..(v + 1) * n / u;
        let others = (1..u).flat_map(|k| block((w + k) % u).rev());
        for i in block(w).chain(others) {
            if let Some(item) = take(&todo[i]) {
                let r = f(i, item);
                *done[i].lock().unwrap_or_else(PoisonError::into_inner) = Some(r);
            }
        }
    };
    if caller_helps {
        let participate = &participate;
        pool.in_place_scope(|s| {
            for w in 1..u {
                s.spawn(move |_| participate(w));
            }
            if u > 0 {
                participate(0);
            }
        });
    } else {
        pool.broadcast(|ctx| {
            if ctx.index() < u {
                participate(ctx.index());
            }
        });
    }
    // Every item was taken by exactly one participant, and each visited every index.
    done.into_iter()
        .map(|m| m.into_inner().unwrap_or_else(PoisonError::into_inner).expect("every item run"))
        .collect()
}

/// The batch's pool of `threads` workers (0: one per core), each pinned by `pin` at its
/// start, and how many were pinned (every worker has started when this returns).
fn build_pool(threads: usize, pin: PinThreads) -> Result<(rayon::ThreadPool, usize)> {
    // The mask of the creating thread: the CPUs the process (or this thread) may run on.
    // Empty (nothing pinned) where pinning is not attempted, or when the pool is not to be.
    let attempted = cfg!(any(target_os = "linux", target_os = "android", target_os = "windows"));
    let mask: Vec<usize> = if attempted && pin != PinThreads::Off {
        core_affinity::get_core_ids().unwrap_or_default().iter().map(|c| c.id).collect()
    } else {
        Vec::new()
    };
    let pinned = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let counter = pinned.clone();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .start_handler(move |i| {
            // In the worker, registered before its start handler runs: `current_num_threads`
            // is its pool's size (`threads`, or the one per core that 0 asks for). Nothing
            // here may panic (a start handler's panic aborts the process): `cpu` indexes a
            // non-empty mask only, and a refused CPU is only not counted.
            if let Some(id) = pin.cpu(i, rayon::current_num_threads(), &mask) {
                if core_affinity::set_for_current(core_affinity::CoreId { id }) {
                    counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            }
        })
        .build()
        .map_err(|e| Error::config("threads", threads, format!("a thread count the OS allows ({e})")))?;
    // Each worker runs its start handler before it takes a job: once every worker has run
    // one, the count is final.
    pool.broadcast(|_| ());
    Ok((pool, pinned.load(std::sync::atomic::Ordering::Relaxed)))
}

#[cfg(test)]
mod tests {
    use super::on_workers;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    use std::time::{Duration, Instant};

    fn pool(threads: usize) -> rayon::ThreadPool {
        rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap()
    }

    #[test]
    fn on_workers_runs_every_item_once_and_returns_them_in_order() {
        for caller_helps in [true, false] {
            for threads in [1, 2, 3] {
                let pool = pool(threads);
                for n in 0..8 {
                    let runs: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(0)).collect();
                    let items: Vec<usize> = (0..n).map(|i| 10 * i).collect();
                    let out = on_workers(&pool, caller_helps, items, |i, x| {
                        runs[i].fetch_add(1, Ordering::Relaxed);
                        (i, x + 1)
                    });
                    let what = format!("caller_helps {caller_helps}, {threads} threads, {n} items");
                    assert_eq!(out, (0..n).map(|i| (i, 10 * i + 1)).collect::<Vec<_>>(), "{what}");
                    assert!(runs.iter().all(|r| r.load(Ordering::Relaxed) == 1), "{what}");
                }
            }
        }
    }

    /// Item 0 (the first of participant 0's block) waits until item 1 (the second) has
    /// run: only another participant taking what participant 0 has not reached ends the
    /// call.
    #[test]
    fn a_blocked_participants_items_are_taken_by_another() {
        for caller_helps in [true, false] {
            let pool = pool(2);
            let item1_done = AtomicBool::new(false);
            let out = on_workers(&pool, caller_helps, vec![(); 4], |i, ()| {
                if i == 0 {
                    let start = Instant::now();
                    while !item1_done.load(Ordering::Acquire) && start.elapsed() < Duration::from_secs(20) {
                        std::thread::sleep(Duration::from_millis(1));
                    }
                    return item1_done.load(Ordering::Acquire);
                }
                if i == 1 {
                    item1_done.store(true, Ordering::Release);
                }
                true
            });
            assert_eq!(out, vec![true; 4], "caller_helps {caller_helps}: item 0 gave up waiting for item 1");
        }
    }

    /// The first item of each block waits until every block's first item has started: no
    /// participant can take another's first item (it is held in its own first), so item
    /// `b·n/u` is run by participant `b` — pinned mode: worker `b`; caller mode: the calling
    /// thread for block 0, a pool worker for each other block, all distinct threads — and
    /// the workers not needed (`n < t`) run nothing.
    #[test]
    fn each_blocks_first_item_runs_on_its_own_participant() {
        for caller_helps in [true, false] {
            for (threads, n) in [(2, 4), (3, 7), (4, 2)] {
                let pool = pool(threads);
                let u = threads.min(n);
                let started = AtomicUsize::new(0);
                let out = on_workers(&pool, caller_helps, vec![(); n], |i, ()| {
                    let first = (0..u).any(|b| b * n / u == i);
                    if first {
                        started.fetch_add(1, Ordering::AcqRel);
                        let start = Instant::now();
                        while started.load(Ordering::Acquire) < u && start.elapsed() < Duration::from_secs(20)
                        {
                            std::thread::sleep(Duration::from_millis(1));
                        }
                    }
                    (first, rayon::current_thread_index(), std::thread::current().id())
                });
                let what = format!("caller_helps {caller_helps}, {threads} threads, {n} items");
                let firsts: Vec<_> = (0..u).map(|b| out[b * n / u]).collect();
                assert!(firsts.iter().all(|f| f.0), "{what}: {firsts:?}");
                let ids: std::collections::HashSet<_> = firsts.iter().map(|f| f.2).collect();
                assert_eq!(ids.len(), u, "{what}: one thread per block {firsts:?}");
                for (b, f) in firsts.iter().enumerate() {
                    if caller_helps {
                        // Block 0 on the calling thread (not a worker), the others on workers.
                        assert_eq!(f.1.is_some(), b > 0, "{what}: block {b}");
                    } else {
                        assert_eq!(f.1, Some(b), "{what}: block {b}");
                    }
                }
                if !caller_helps {
                    assert!(out.iter().all(|f| f.1.is_some_and(|w| w < u)), "{what}: {out:?}");
                }
            }
        }
    }

    /// Item 0 is the calling thread's own first item in caller mode.
    #[test]
    #[should_panic(expected = "item 0 failed")]
    fn a_panic_in_the_callers_own_item_reaches_the_caller() {
        let pool = pool(2);
        on_workers(&pool, true, vec![(); 4], |i, ()| assert!(i != 0, "item {i} failed"));
    }

    #[test]
    #[should_panic(expected = "item 2 failed")]
    fn a_panic_in_an_item_reaches_the_caller() {
        let pool = pool(2);
        on_workers(&pool, true, vec![(); 4], |i, ()| assert!(i != 2, "item {i} failed"));
    }

    #[test]
    #[should_panic(expected = "item 2 failed")]
    fn a_panic_in_an_item_of_a_broadcast_reaches_the_caller() {
        let pool = pool(2);
        on_workers(&pool, false, vec![(); 4], |i, ()| assert!(i != 2, "item {i} failed"));
    }
}
