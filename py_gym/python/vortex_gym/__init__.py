"""vortex_gym: observability-based multi-vehicle sampling of a Rankine vortex, for Gymnasium.

A fast Rust core (``vortex_gym._core``) simulates the paper of DeVries, Majumdar and Paley
(ICUAS 2012): vehicles in a Rankine vortex, a recursive Bayesian grid filter, circular
formation control and the empirical observability gramian. This package exposes it as

- :class:`VortexSamplingEnv`, registered as ``vortex_gym/VortexSampling-v0`` (random truth)
  ``vortex_gym/VortexSamplingPaper-v0`` (the paper's Section IV mission),
  ``vortex_gym/VortexSamplingHard-v0`` (the hard benchmark scenario) and
  ``vortex_gym/VortexSamplingAdaptive-v0`` (launched from a site the core may or may not
  cover: the best fixed formation depends on the truth);
- :class:`VortexVectorEnv`, the native vector env behind
  ``gymnasium.make_vec(id, n, vectorization_mode="vector_entry_point")``; with
  ``endpoints=[...]`` there, :class:`vortex_gym.remote.RemoteVectorEnv`: the envs on
  ``env_server`` processes (``vortex-gym serve``), spread over several;
- ``vortex_gym.sb3.VortexVecEnv`` (``RemoteVecEnv`` on servers), stable-baselines3 ``VecEnv`` classes;
- ``vortex_gym.baselines``: the paper's observability planner and simple policies.

Every error is a :class:`VortexGymError` and also the matching built-in exception
(``ConfigError`` is a ``ValueError``, ``EpisodeError`` a ``gymnasium.error.ResetNeeded``,
...): see :mod:`vortex_gym.exceptions`.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

# The exception classes first: the native module imports them when it is initialised.
from .exceptions import (
    ActionError,
    ConfigError,
    ConfigFileError,
    EpisodeError,
    NumericalError,
    ServerError,
    UnknownArgumentError,
    VortexGymError,
)
from ._core import __version__
from .envs import VortexSamplingEnv
from .vector import VortexVectorEnv

__all__ = [
    "ActionError",
    "ConfigError",
    "ConfigFileError",
    "EpisodeError",
    "NumericalError",
    "ServerError",
    "UnknownArgumentError",
    "VortexGymError",
    "VortexSamplingEnv",
    "VortexVectorEnv",
    "ENV_IDS",
    "__version__",
]

#: The registered environment ids.
ENV_IDS = (
    "vortex_gym/VortexSampling-v0",
    "vortex_gym/VortexSamplingPaper-v0",
    "vortex_gym/VortexSamplingHard-v0",
    "vortex_gym/VortexSamplingAdaptive-v0",
)

for _id, _scenario in zip(ENV_IDS, ("random", "paper", "hard", "adaptive")):
    if _id not in registry:
        register(
            id=_id,
            entry_point="vortex_gym.envs:VortexSamplingEnv",
            vector_entry_point="vortex_gym.vector:make_vector_env",
            kwargs={"scenario": _scenario},
        )
