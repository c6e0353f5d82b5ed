"""A stable-baselines3 ``VecEnv`` over the Rust batch (SB3 cannot take a Gymnasium VectorEnv)."""

from __future__ import annotations

from typing import Any, Iterable, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from . import _core
from ._core import ActionError
from .envs import make_core_env

__all__ = ["VortexVecEnv"]


class VortexVecEnv(VecEnv):
    """``num_envs`` vortex-sampling envs in Rust threads, as a stable-baselines3 ``VecEnv``.

    Finished envs reset within the same step (SB3's convention): ``infos[i]`` then carries
    ``"terminal_observation"`` and ``"TimeLimit.truncated"``. ``seed(s)`` seeds env ``i``
    with ``s + i`` at the next ``reset()``, like SB3's own vector envs. Keyword arguments are
    those of :class:`vortex_gym.VortexSamplingEnv` (``scenario``, ``config``, any
    ``EnvConfig`` field) plus ``threads`` (0 = one per core).
    """

    def __init__(self, num_envs: int = 4, scenario: str = "paper", threads: int = 0, config: str | None = None, **kwargs: Any):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise _core.ConfigError(f"invalid `num_envs` = {num_envs!r}: allowed an integer >= 1")
        template = make_core_env(scenario, config, **kwargs)
        self.core = _core.Batch([template.config_json()] * int(num_envs), int(threads), "same_step")
        low, high = template.observation_bounds()
        observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        # Attributes the VecEnv API reads per env (get_attr / set_attr); needed by the base
        # constructor already (it reads "render_mode").
        self._attrs: list[dict[str, Any]] = [
            {"render_mode": None, "scenario": scenario, "config_json": template.config_json()} for _ in range(int(num_envs))
        ]
        super().__init__(int(num_envs), observation_space, action_space)
        d = self.core.obs_dim
        self._obs = np.zeros((self.num_envs, d), dtype=np.float32)
        self._rewards = np.zeros(self.num_envs, dtype=np.float64)
        self._terminated = np.zeros(self.num_envs, dtype=np.bool_)
        self._truncated = np.zeros(self.num_envs, dtype=np.bool_)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = getattr(self, "_seeds", [None] * self.num_envs)
        seed = seeds[0] if seeds and seeds[0] is not None else None
        self.core.reset(self._obs, None if seed is None else int(seed))
        self._reset_seeds()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        try:
            a = np.ascontiguousarray(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 2))
        except (TypeError, ValueError) as err:
            raise ActionError(f"invalid `actions`: {err}: allowed shape ({self.num_envs}, 2)") from None
        self._actions = a

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise _core.VortexGymError("step_wait() without step_async()")
        actions, self._actions = self._actions, None
        self.core.step(actions, self._obs, self._rewards, self._terminated, self._truncated)
        ended = self.core.final_mask()
        infos: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            info = dict(self.core.final_info(i)) if ended[i] else dict(self.core.info(i))
            if ended[i]:
                info["terminal_observation"] = self.core.final_obs(i)
                info["TimeLimit.truncated"] = bool(self._truncated[i] and not self._terminated[i])
            infos.append(info)
        dones = self._terminated | self._truncated
        return self._obs.copy(), self._rewards.astype(np.float32), dones.copy(), infos

    def close(self) -> None:
        pass

    def _indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(len(self._attrs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        out = []
        for i in self._indices(indices):
            if attr_name not in self._attrs[i]:
                raise AttributeError(f"VortexVecEnv env {i} has no attribute {attr_name!r}")
            out.append(self._attrs[i][attr_name])
        return out

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for i in self._indices(indices):
            self._attrs[i][attr_name] = value

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        targets = list(self._indices(indices))
        if method_name == "info":
            return [self.core.info(i) for i in targets]
        raise AttributeError(f"VortexVecEnv envs have no method {method_name!r} (available: 'info')")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
