"""The native vector env: a Rust batch as a :class:`gymnasium.vector.VectorEnv`."""

from __future__ import annotations

import json
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from . import _core
from ._core import ActionError
from .envs import check_kwargs, check_seed, make_core_env, marginal_spaces, options_json

#: The observation options of the vector envs (those of :class:`vortex_gym.VortexSamplingEnv`).
OBSERVATIONS = ("vector", "dict")

__all__ = ["VortexVectorEnv", "BatchBuffers", "make_vector_env"]

_MODES = {
    AutoresetMode.NEXT_STEP: "next_step",
    AutoresetMode.SAME_STEP: "same_step",
    AutoresetMode.DISABLED: "disabled",
}


def _mode_of(mode: Any) -> AutoresetMode:
    if isinstance(mode, str):
        for m in _MODES:
            if mode in (m.value, m.name, _MODES[m]):
                return m
    elif mode in _MODES:
        return mode
    raise _core.ConfigError(
        f"invalid `autoreset_mode` = {mode!r}: allowed AutoresetMode.NEXT_STEP, SAME_STEP or DISABLED"
    )


#: Info fields that are NaN placeholders where they do not exist (``rho``, ``radius``
#: until the first step of an episode; ``xi_true`` after a reset, or where not computed).
_PLACEHOLDERS = ("rho", "radius", "xi_true")


def _with_masks(infos: dict[str, np.ndarray], all_true: np.ndarray, only: np.ndarray | None = None) -> dict[str, Any]:
    """Gymnasium's vectorised infos: every key with its ``_key`` mask. The mask is False where
    a placeholder field (``rho``, ``radius``, ``xi_true``) is NaN, i.e. does not exist; the
    other keys share one read-only all-True mask. ``only``: the envs that report (a masked
    reset), the others' masks are False."""
    out: dict[str, Any] = {}
    for key, value in infos.items():
        out[key] = value
        mask = ~np.isnan(value) if key in _PLACEHOLDERS else all_true
        out[f"_{key}"] = mask if only is None else mask & only
    return out


def seed_list(seed: Any, num_envs: int) -> list[int | None]:
    """One seed (or None) per env, as Gymnasium's vector envs take them: None (every stream
    continues), an int ``s`` (env ``i`` gets ``s + i``) or a list of ``num_envs`` ints or
    Nones. Anything else is a :class:`ConfigError` naming ``seed``."""
    if seed is None:
        return [None] * num_envs
    if isinstance(seed, (list, tuple, np.ndarray)):
        if len(seed) != num_envs:
            raise _core.ConfigError(
                f"invalid `seed` = a list of {len(seed)}: allowed an int, None or a list of num_envs = {num_envs} seeds"
            )
        return [check_seed(s, f"seed[{i}]") for i, s in enumerate(seed)]
    s = check_seed(seed)
    if s + num_envs > 2**64:
        raise _core.ConfigError(f"invalid `seed` = {s}: allowed s with s + num_envs <= 2**64 (env i gets s + i)")
    return [s + i for i in range(num_envs)]


def reset_mask_of(options: dict[str, Any], num_envs: int) -> np.ndarray | None:
    """The ``reset_mask`` option (a bool array of shape ``(num_envs,)`` with a True), removed
    from ``options``; None when absent."""
    if "reset_mask" not in options:
        return None
    mask = options.pop("reset_mask")
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (num_envs,) or not mask.any():
        raise _core.ConfigError(
            f"invalid `options.reset_mask` = {mask!r}: allowed a numpy bool array of shape ({num_envs},) with at least one True"
        )
    return mask


def reset_arguments(venv: gym.vector.VectorEnv, seed: Any, options: dict[str, Any] | None):
    """The per-env seeds, the ``reset_mask`` (or None) and the remaining options of a vector
    env's ``reset``, seeding ``venv``'s own generator from the first seed of a full reset."""
    seeds = seed_list(seed, venv.num_envs)
    options = dict(options or {})
    mask = reset_mask_of(options, venv.num_envs)
    if mask is None and seeds[0] is not None:
        venv._np_random, venv._np_random_seed = gym.utils.seeding.np_random(seeds[0])
    return seeds, mask, options


class BatchBuffers:
    """A Rust batch of ``num_envs`` copies of one validated config, its spaces and the
    preallocated arrays Rust writes into: the common core of the Gymnasium vector env and
    the SB3 adapter.

    ``observation="dict"`` gives the single env's dict observation, batched: ``"vector"``
    ``(num_envs, obs_dim)`` and ``"marginal_<param>"`` ``(num_envs, n_i)``, the 1-D
    marginal posteriors (float32, written by Rust into one preallocated array of which the
    entries are column slices)."""

    def __init__(
        self,
        num_envs: Any,
        scenario: str,
        config: str | None,
        threads: Any,
        autoreset: str,
        kwargs: dict[str, Any],
        observation: str = "vector",
        pin_threads: str = "off",
    ):
        if observation not in OBSERVATIONS:
            raise _core.ConfigError(f"invalid `observation` = {observation!r}: allowed 'vector' or 'dict'")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or not 1 <= num_envs <= 100_000:
            raise _core.ConfigError(f"invalid `num_envs` = {num_envs!r}: allowed an integer in [1, 100000]")
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 0:
            raise _core.ConfigError(f"invalid `threads` = {threads!r}: allowed an integer >= 0 (0: one per core)")
        template = make_core_env(scenario, config, **kwargs)
        self.config_json = template.config_json()
        # The core checks the name (one list of names, in Rust); a non-string goes as its repr,
        # which no name matches, so it gets the same ConfigError.
        pin = pin_threads if isinstance(pin_threads, str) else repr(pin_threads)
        self.core = _core.Batch([self.config_json] * int(num_envs), int(threads), autoreset, pin)
        self.num_envs = int(num_envs)
        low, high = template.observation_bounds()
        self.observation_mode = observation
        vector = gym.spaces.Box(low, high, dtype=np.float32)
        self.marginal_spaces = marginal_spaces(template) if observation == "dict" else {}
        self.single_observation_space: gym.spaces.Space[Any] = (
            gym.spaces.Dict({"vector": vector, **self.marginal_spaces}) if observation == "dict" else vector
        )
        self.action_dim = self.core.action_dim
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (self.action_dim,), dtype=np.float32)
        d = self.core.obs_dim
        self.obs = np.zeros((self.num_envs, d), dtype=np.float32)
        widths = [s.shape[0] for s in self.marginal_spaces.values()]
        self.marginals = np.zeros((self.num_envs, sum(widths)), dtype=np.float32)
        edges = np.cumsum([0, *widths])
        self._slices = {key: slice(int(a), int(b)) for key, a, b in zip(self.marginal_spaces, edges[:-1], edges[1:])}
        self.rewards = np.zeros(self.num_envs, dtype=np.float64)
        self.terminated = np.zeros(self.num_envs, dtype=np.bool_)
        self.truncated = np.zeros(self.num_envs, dtype=np.bool_)
        self.all_true = np.ones(self.num_envs, dtype=np.bool_)
        self.all_true.flags.writeable = False

    def actions(self, actions: Any) -> np.ndarray:
        """``actions`` as a C-contiguous float64 ``(num_envs, action_dim)`` array, or ActionError."""
        shape = (self.num_envs, self.action_dim)
        try:
            a = np.ascontiguousarray(np.asarray(actions, dtype=np.float64))
        except (TypeError, ValueError) as err:
            raise ActionError(f"invalid `actions`: {err}: allowed a float array of shape {shape}") from None
        if a.shape != shape:
            raise ActionError(f"invalid `actions`: shape {a.shape}: allowed shape {shape}")
        return a

    def observation(self, copy: bool = True) -> Any:
        """The observations of every env after the last call: the ``obs`` array, or with
        ``observation="dict"`` the dict of ``"vector"`` and the marginals (read from Rust
        now). Copies unless ``copy=False`` (then views of the buffers, overwritten by the
        next call)."""
        if self.observation_mode == "vector":
            return self.obs.copy() if copy else self.obs
        self.core.marginals_into(self.marginals)
        out = {"vector": self.obs, **{key: self.marginals[:, s] for key, s in self._slices.items()}}
        return {k: v.copy() for k, v in out.items()} if copy else out

    def final_observation(self, i: int) -> Any:
        """SameStep: the final observation of env ``i`` if it ended in the last call (None
        otherwise), in the observation mode's form."""
        vec = self.core.final_obs(i)
        if vec is None or self.observation_mode == "vector":
            return vec
        margs = self.core.final_marginals(i)
        assert margs is not None
        return {"vector": vec, **{key: np.asarray(m, dtype=np.float32) for key, m in zip(self.marginal_spaces, margs)}}

    def step(self, actions: Any) -> None:
        self.core.step(self.actions(actions), self.obs, self.rewards, self.terminated, self.truncated)


class VortexVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` vortex-sampling envs stepped in Rust threads, the GIL released.

    Created by ``gymnasium.make_vec(id, num_envs, vectorization_mode="vector_entry_point")``.
    ``reset(seed=s)`` seeds env ``i`` with ``s + i``; ``reset(seed=[s0, s1, ...])`` gives each
    env its own seed (None: its stream continues). ``reset(options=...)`` takes the single
    env's options (``truth``, ``start``, applied to every env reset) and ``reset_mask`` (a bool
    array: reset only those envs; the others keep their state and observation rows).
    Observations are written by Rust into one preallocated ``(num_envs, obs_dim)`` float32
    array; ``step`` returns copies (``copy=False`` returns the buffers themselves,
    overwritten by the next call).

    Arguments: ``num_envs``; ``autoreset_mode`` (``AutoresetMode.NEXT_STEP``, the default;
    ``SAME_STEP``, which puts ``final_obs`` / ``final_info`` in the infos; or ``DISABLED``:
    stepping an ended env raises :class:`~vortex_gym.EpisodeError` before any env moves,
    reset the ended ones with ``reset(options={"reset_mask": terminated | truncated})``);
    ``threads`` (Rust worker threads, 0 = one per core); ``pin_threads`` (``"off"``, the
    default: placement left to the OS; ``"auto"``: each worker pinned to one CPU when there
    is one worker per CPU the process may run on, for a process that owns its CPUs;
    ``"on"``; Linux and Windows only, see ``env_core::batch::PinThreads``); ``copy``; ``scenario``, ``config``
    and any ``EnvConfig`` field, as for :class:`vortex_gym.VortexSamplingEnv`;
    ``observation`` (``"vector"``, default, or ``"dict"``: the single env's dict observation
    with the 1-D marginal posteriors, batched; for SB3's ``MultiInputPolicy``).
    """

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str = "paper",
        autoreset_mode: Any = AutoresetMode.NEXT_STEP,
        threads: int = 0,
        copy: bool = True,
        config: str | None = None,
        render_mode: str | None = None,
        pin_threads: str = "off",
        **kwargs: Any,
    ) -> None:
        check_kwargs(kwargs, f"{type(self).__name__}.__init__", extra=frozenset({"observation"}))
        if render_mode is not None:
            raise _core.ConfigError("invalid `render_mode` for the vector env: allowed None (render single envs)")
        observation = kwargs.pop("observation", "vector")
        mode = _mode_of(autoreset_mode)
        self._buf = BatchBuffers(num_envs, scenario, config, threads, _MODES[mode], kwargs, observation, pin_threads)
        self.core = self._buf.core
        self.num_envs = self._buf.num_envs
        self.copy = copy
        self.render_mode = None
        self.metadata = {"autoreset_mode": mode, "render_modes": []}
        self.single_observation_space = self._buf.single_observation_space
        self.single_action_space = self._buf.single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        seeds, mask, options = reset_arguments(self, seed, options)
        self.core.reset(
            self._buf.obs,
            seeds,
            None if mask is None else mask.tolist(),
            options_json(options),
        )
        infos = _with_masks(self.core.infos(), self._buf.all_true, mask)
        return self._buf.observation(self.copy), infos

    def step(self, actions: Any):
        self._buf.step(actions)
        infos = _with_masks(self.core.infos(), self._buf.all_true)
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            ended = self.core.final_mask()
            if ended.any():
                final_obs = np.empty(self.num_envs, dtype=object)
                for i in np.flatnonzero(ended):
                    final_obs[i] = self._buf.final_observation(int(i))
                infos["final_obs"] = final_obs
                infos["_final_obs"] = ended.copy()
                finals = [self.core.final_info(int(i)) if ended[i] else None for i in range(self.num_envs)]
                keys = next(f for f in finals if f is not None).keys()
                final_info: dict[str, Any] = {}
                for key in keys:
                    rows = [np.asarray(f[key]) if f is not None else None for f in finals]
                    proto = next(r for r in rows if r is not None)
                    arr = np.zeros((self.num_envs, *proto.shape), dtype=proto.dtype)
                    for i, r in enumerate(rows):
                        if r is not None:
                            arr[i] = r
                    final_info[key] = arr
                    final_info[f"_{key}"] = ended.copy()
                infos["final_info"] = final_info
                infos["_final_info"] = ended.copy()
        b = self._buf
        return b.observation(self.copy), self._out(b.rewards), self._out(b.terminated), self._out(b.truncated), infos

    def _out(self, arr: np.ndarray) -> np.ndarray:
        return arr.copy() if self.copy else arr

    @property
    def config(self) -> dict[str, Any]:
        """The full, validated configuration of every env, as a dict."""
        return json.loads(self._buf.config_json)

    def close_extras(self, **kwargs: Any) -> None:
        pass

    def __repr__(self) -> str:
        return f"<VortexVectorEnv {self.core!r}>"


def make_vector_env(num_envs: int = 1, *, endpoints: str | Sequence[str] | None = None, **kwargs: Any) -> gym.vector.VectorEnv:
    """The ``vector_entry_point`` of the registered ids: a :class:`VortexVectorEnv` in this
    process, or with ``endpoints=[...]`` (Zenoh endpoints of ``env_server`` processes or of a
    router) a :class:`vortex_gym.remote.RemoteVectorEnv` spreading the envs over them::

        gymnasium.make_vec("vortex_gym/VortexSampling-v0", 8, vectorization_mode="vector_entry_point",
                           endpoints=["tcp/hostA:7447", "tcp/hostB:7447"])

    Gymnasium passes a vector entry point only keyword arguments (``vector_kwargs`` are for
    its own Sync/AsyncVectorEnv and are refused in this mode), so ``endpoints`` and the
    remote options (``namespace``, ``timeout``, ``server_ids``, ``num_servers``) go there
    beside the config fields."""
    if endpoints is None:
        return VortexVectorEnv(num_envs, **kwargs)
    from .remote import RemoteVectorEnv

    if kwargs.get("render_mode", None) is None:
        kwargs.pop("render_mode", None)  # remote envs do not render
    return RemoteVectorEnv(num_envs, endpoints=endpoints, **kwargs)
