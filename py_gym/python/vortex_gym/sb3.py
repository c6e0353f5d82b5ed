"""stable-baselines3 ``VecEnv`` classes (SB3 cannot take a Gymnasium VectorEnv): :class:`VortexVecEnv`
over the Rust batch in this process, :class:`RemoteVecEnv` over envs on ``env_server`` processes."""

from __future__ import annotations

from typing import Any, Iterable, Sequence

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from . import _core
from .envs import check_kwargs, check_seed
from .vector import BatchBuffers

__all__ = ["VortexVecEnv", "RemoteVecEnv"]


class _VecEnvPlumbing(VecEnv):
    """What both adapters share of SB3's VecEnv API: per-env attribute dicts (``_attrs``),
    index selection, no wrappers, no images."""

    _attrs: list[dict[str, Any]]

    def _indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        out = []
        for i in self._indices(indices):
            if attr_name not in self._attrs[i]:
                raise AttributeError(f"{type(self).__name__} env {i} has no attribute {attr_name!r}")
            out.append(self._attrs[i][attr_name])
        return out

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for i in self._indices(indices):
            self._attrs[i][attr_name] = value

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]


class VortexVecEnv(_VecEnvPlumbing):
    """``num_envs`` vortex-sampling envs in Rust threads, as a stable-baselines3 ``VecEnv``.

    Finished envs reset within the same step (SB3's convention): ``infos[i]`` then carries
    ``"terminal_observation"``, and every info carries ``"TimeLimit.truncated"`` like
    ``DummyVecEnv``'s; ``reset_infos`` holds the reset info of each env's current episode.
    ``seed(s)`` seeds env ``i`` with ``s + i`` at the next ``reset()``, like SB3's own vector
    envs. Keyword arguments are those of :class:`vortex_gym.VortexSamplingEnv` (``scenario``,
    ``config``, ``observation``: ``"vector"`` or ``"dict"`` — the marginal posteriors too, for
    SB3's ``MultiInputPolicy`` —, any ``EnvConfig`` field, e.g. ``action={"turn": "agent"}``)
    plus ``threads`` (0 = one per core) and ``pin_threads`` (``"off"``, the default, ``"auto"`` or ``"on"``, as
    for :class:`vortex_gym.vector.VortexVectorEnv`).
    """

    def __init__(
        self,
        num_envs: int = 4,
        scenario: str = "paper",
        threads: int = 0,
        config: str | None = None,
        observation: str = "vector",
        pin_threads: str = "off",
        **kwargs: Any,
    ):
        check_kwargs(kwargs, f"{type(self).__name__}.__init__")
        self._buf = BatchBuffers(num_envs, scenario, config, threads, "same_step", kwargs, observation, pin_threads)
        self.core = self._buf.core
        # Attributes the VecEnv API reads per env (get_attr / set_attr); needed by the base
        # constructor already (it reads "render_mode").
        self._attrs: list[dict[str, Any]] = [
            {"render_mode": None, "scenario": scenario, "config_json": self._buf.config_json}
            for _ in range(self._buf.num_envs)
        ]
        super().__init__(self._buf.num_envs, self._buf.single_observation_space, self._buf.single_action_space)
        self._actions: np.ndarray | None = None

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is not None:
            check_seed(seed)
            check_seed(int(seed) + self.num_envs - 1, "seed + num_envs - 1")
        return super().seed(seed)

    def reset(self) -> np.ndarray:
        seeds = [check_seed(s) for s in self._seeds] if self._seeds else None
        self.core.reset(self._buf.obs, seeds)
        self._reset_seeds()
        self.reset_infos = [self.core.info(i) for i in range(self.num_envs)]
        return self._buf.observation()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = self._buf.actions(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise _core.VortexGymError("step_wait() without step_async()")
        actions, self._actions = self._actions, None
        b = self._buf
        b.step(actions)
        ended = self.core.final_mask()
        infos: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            if ended[i]:
                info = self.core.final_info(i)
                info["terminal_observation"] = self._buf.final_observation(i)
                self.reset_infos[i] = self.core.info(i)
            else:
                info = self.core.info(i)
            info["TimeLimit.truncated"] = bool(b.truncated[i] and not b.terminated[i])
            infos.append(info)
        dones = b.terminated | b.truncated
        return b.observation(), b.rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        targets = list(self._indices(indices))
        if method_name == "info":
            return [self.core.info(i) for i in targets]
        raise AttributeError(f"VortexVecEnv envs have no method {method_name!r} (available: 'info')")



def _info_dict(row: dict[str, Any]) -> dict[str, Any]:
    """A server's info map as :class:`VortexVecEnv` has it (``_core`` ``info_dict``): vectors
    as float64 arrays, flags as ints, a missing optional field (``xi_true``) left out."""
    out: dict[str, Any] = {}
    for key, value in row.items():
        if value is None:
            continue
        if isinstance(value, list):
            out[key] = np.asarray(value, dtype=np.float64)
        elif isinstance(value, bool):
            out[key] = int(value)
        else:
            out[key] = value
    return out


class RemoteVecEnv(_VecEnvPlumbing):
    """``num_envs`` vortex-sampling envs on ``env_server`` processes, as a stable-baselines3 ``VecEnv``:
    the SB3 face of :class:`vortex_gym.remote.RemoteVectorEnv` (same arguments: ``endpoints``,
    ``namespace``, ``timeout``, ``scenario``, any ``EnvConfig`` field...), with the
    conventions of :class:`VortexVecEnv` (same-step resets, ``terminal_observation``,
    ``TimeLimit.truncated``, ``reset_infos``, ``seed(s)`` → env ``i`` seeded ``s + i``): the
    same seeds give the same observations, rewards, dones and infos as ``VortexVecEnv``.
    ``self.venv`` is the Gymnasium vector env underneath (baselines find it there)."""

    def __init__(self, num_envs: int = 4, scenario: str = "paper", **kwargs: Any):
        from gymnasium.vector import AutoresetMode

        from .remote import RemoteVectorEnv

        if "autoreset_mode" in kwargs:
            raise TypeError("RemoteVecEnv resets finished envs within the step (SB3's convention): no `autoreset_mode`")
        self.venv = RemoteVectorEnv(num_envs, scenario, AutoresetMode.SAME_STEP, **kwargs)
        n = self.venv.num_envs
        self._attrs: list[dict[str, Any]] = [{"render_mode": None, "scenario": scenario} for _ in range(n)]
        super().__init__(n, self.venv.single_observation_space, self.venv.single_action_space)
        self._actions: np.ndarray | None = None
        self._infos: list[dict[str, Any]] = [{} for _ in range(n)]

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is not None:
            check_seed(seed)
            check_seed(int(seed) + self.num_envs - 1, "seed + num_envs - 1")
        return super().seed(seed)

    def reset(self) -> np.ndarray:
        seeds = [check_seed(s) for s in self._seeds] if self._seeds else None
        obs, rows, _ = self.venv.reset_raw(seed=seeds)
        self._reset_seeds()
        self._infos = [_info_dict(r) for r in rows]
        self.reset_infos = [dict(i) for i in self._infos]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = self.venv._actions(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise _core.VortexGymError("step_wait() without step_async()")
        actions, self._actions = self._actions, None
        r = self.venv.step_raw(actions)
        self._infos = [_info_dict(row) for row in r["infos"]]
        infos: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            if r["has_final"][i]:
                info = _info_dict(r["final_infos"][i])
                info["terminal_observation"] = r["final_obs"][i].copy()
                self.reset_infos[i] = dict(self._infos[i])
            else:
                info = dict(self._infos[i])
            info["TimeLimit.truncated"] = bool(r["truncated"][i] and not r["terminated"][i])
            infos.append(info)
        dones = r["terminated"] | r["truncated"]
        return r["obs"], r["rewards"].astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        if method_name == "info":
            return [dict(self._infos[i]) for i in self._indices(indices)]
        raise AttributeError(f"RemoteVecEnv envs have no method {method_name!r} (available: 'info')")

