"""The native vector env: a Rust batch as a :class:`gymnasium.vector.VectorEnv`."""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from . import _core
from ._core import ActionError
from .envs import make_core_env

__all__ = ["VortexVectorEnv"]

_MODES = {AutoresetMode.NEXT_STEP: "next_step", AutoresetMode.SAME_STEP: "same_step"}


def _mode_of(mode: Any) -> AutoresetMode:
    if isinstance(mode, str):
        for m in _MODES:
            if mode in (m.value, m.name, _MODES[m]):
                return m
    elif mode in _MODES:
        return mode
    raise _core.ConfigError(f"invalid `autoreset_mode` = {mode!r}: allowed AutoresetMode.NEXT_STEP or SAME_STEP")


def _with_masks(infos: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in infos.items():
        out[key] = value
        out[f"_{key}"] = mask.copy()
    return out


class VortexVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` vortex-sampling envs stepped in Rust threads, the GIL released.

    Created by ``gymnasium.make_vec(id, num_envs, vectorization_mode="vector_entry_point")``.
    Env ``i`` is seeded ``seed + i`` by ``reset(seed=seed)``. Observations are written by Rust
    into one preallocated ``(num_envs, obs_dim)`` float32 array; ``step`` returns copies
    (``copy=False`` returns the buffers themselves, overwritten by the next call).

    Arguments: ``num_envs``; ``autoreset_mode`` (``AutoresetMode.NEXT_STEP``, the default, or
    ``SAME_STEP``, which puts ``final_obs`` / ``final_info`` in the infos); ``threads``
    (Rust worker threads, 0 = one per core); ``copy``; ``scenario``, ``config`` and any
    ``EnvConfig`` field, as for :class:`vortex_gym.VortexSamplingEnv`.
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
        **kwargs: Any,
    ) -> None:
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise _core.ConfigError(f"invalid `num_envs` = {num_envs!r}: allowed an integer >= 1")
        if render_mode is not None:
            raise _core.ConfigError("invalid `render_mode` for the vector env: allowed None (render single envs)")
        mode = _mode_of(autoreset_mode)
        template = make_core_env(scenario, config, **kwargs)
        self.core = _core.Batch([template.config_json()] * int(num_envs), int(threads), _MODES[mode])
        self.num_envs = int(num_envs)
        self.copy = copy
        self.render_mode = None
        self.metadata = {"autoreset_mode": mode, "render_modes": []}
        low, high = template.observation_bounds()
        self.single_observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        d = self.core.obs_dim
        self._obs = np.zeros((self.num_envs, d), dtype=np.float32)
        self._rewards = np.zeros(self.num_envs, dtype=np.float64)
        self._terminated = np.zeros(self.num_envs, dtype=np.bool_)
        self._truncated = np.zeros(self.num_envs, dtype=np.bool_)

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None):
        if seed is not None and not isinstance(seed, (int, np.integer)):
            seeds = list(seed)
            if len(seeds) != self.num_envs or any(s != seeds[0] + i for i, s in enumerate(seeds)):
                raise _core.ConfigError("invalid `seed` list: allowed an int s (env i gets s + i) or [s, s+1, ...]")
            seed = seeds[0]
        if seed is not None:
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(int(seed))
        self.core.reset(self._obs, None if seed is None else int(seed))
        mask = np.ones(self.num_envs, dtype=np.bool_)
        return self._out(self._obs), _with_masks(self.core.infos(), mask)

    def step(self, actions: Any):
        try:
            a = np.ascontiguousarray(np.asarray(actions, dtype=np.float64))
        except (TypeError, ValueError) as err:
            raise ActionError(f"invalid `actions`: {err}: allowed a float array of shape ({self.num_envs}, 2)") from None
        if a.shape != (self.num_envs, 2):
            raise ActionError(f"invalid `actions`: shape {a.shape}: allowed shape ({self.num_envs}, 2)")
        self.core.step(a, self._obs, self._rewards, self._terminated, self._truncated)
        infos = _with_masks(self.core.infos(), np.ones(self.num_envs, dtype=np.bool_))
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            ended = self.core.final_mask()
            if ended.any():
                final_obs = np.empty(self.num_envs, dtype=object)
                for i in np.flatnonzero(ended):
                    final_obs[i] = self.core.final_obs(int(i))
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
        return (
            self._out(self._obs),
            self._out(self._rewards),
            self._out(self._terminated),
            self._out(self._truncated),
            infos,
        )

    def _out(self, arr: np.ndarray) -> np.ndarray:
        return arr.copy() if self.copy else arr

    def close_extras(self, **kwargs: Any) -> None:
        pass

    def __repr__(self) -> str:
        return f"<VortexVectorEnv {self.core!r}>"
