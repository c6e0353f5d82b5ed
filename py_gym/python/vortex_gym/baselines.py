"""Baseline policies with stable-baselines3's ``predict`` signature.

:class:`ObservabilityPlanner` is the paper's Table 1 planner: every decision it simulates
the closed loop from the vehicles' current states over ``T_opt`` with the current estimate,
for every candidate formation ``ρ ∈ {0, 2, …, 80}`` (``R = 10``), computes the empirical
observability gramian (eq. 21) and picks the smallest unobservability index ``ξ``. It reads
only the agent-side view of the env it is given (vehicle states, estimate, posterior) —
never the truth. :class:`FixedPolicy` flies one formation; :class:`RandomPolicy` draws
uniform actions.

The policies that read the posterior (Rust ``baselines``; formulas and costs in their doc
comments):

- :class:`CertaintyEquivalentPolicy`: the best fixed formation of the formation-table cell
  holding the MAP (tables built offline per scenario, shipped in the package);
- :class:`BayesTablePolicy`: the formation of least posterior-expected table error
  (QMDP-style);
- :class:`InformationGainPolicy`: the largest expected entropy drop over the next segment,
  simulated with the env's own filter under posterior draws;
- :class:`AveragedPlanner`: the planner's ``log10 ξ`` averaged over posterior draws instead
  of taken at the MAP.

Their draws come from a stream derived from the episode and the decision, so they are
bit-identical in-process, in a vector env and on a server (``plan``), autoresets included.

All of them take the env they act in — a :class:`~vortex_gym.VortexSamplingEnv` (wrapped or
not), a :class:`~vortex_gym.VortexVectorEnv` or a :class:`~vortex_gym.sb3.VortexVecEnv`
(possibly inside ``VecMonitor`` and similar) — so that ``evaluate_policy(policy, env)`` runs
them like trained agents::

    from stable_baselines3.common.evaluation import evaluate_policy
    env = VecMonitor(VortexVecEnv(num_envs=4))
    evaluate_policy(ObservabilityPlanner(env), env, n_eval_episodes=8)
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from . import _core
from .envs import check_seed, config_overrides

__all__ = [
    "ObservabilityPlanner",
    "HysteresisPlanner",
    "FixedPolicy",
    "RandomPolicy",
    "CertaintyEquivalentPolicy",
    "BayesTablePolicy",
    "InformationGainPolicy",
    "AveragedPlanner",
    "BaselinePolicy",
    "formation_tables",
]


def _find_core(env: Any) -> tuple[Any, Any]:
    """The Rust core (``_core.Env`` or ``_core.Batch``) behind ``env`` and the Python env
    that owns it, unwrapping Gymnasium and SB3 wrappers."""
    seen = 0
    while env is not None and seen < 32:
        core = getattr(env, "core", None)
        if isinstance(core, (_core.Env, _core.Batch)):
            return core, env
        env = getattr(env, "venv", None) or getattr(env, "env", None) or getattr(env, "unwrapped", None)
        seen += 1
    raise _core.ConfigError("invalid `env`: allowed a vortex_gym env, vector env or SB3 VecEnv (possibly wrapped)")


def _find_remote(env: Any) -> Any:
    """The :class:`vortex_gym.remote.RemoteVectorEnv` behind ``env`` (unwrapping Gymnasium
    and SB3 wrappers and :class:`vortex_gym.sb3.RemoteVecEnv`), or None."""
    remote = sys.modules.get("vortex_gym.remote")
    if remote is None:  # not imported: no remote env exists
        return None
    seen = 0
    while env is not None and seen < 32:
        if isinstance(env, remote.RemoteVectorEnv):
            return env
        env = getattr(env, "venv", None) or getattr(env, "env", None) or getattr(env, "unwrapped", None)
        seen += 1
    return None


class BaselinePolicy:
    """A Rust baseline policy acting on ``env``, with SB3's ``predict`` signature.

    On a remote env (:class:`vortex_gym.remote.RemoteVectorEnv`, or
    :class:`vortex_gym.sb3.RemoteVecEnv`) the policy runs on the servers, next to the envs
    (protocol op ``plan`` with ``spec``, one policy instance per env), and ``predict``
    returns the actions it sent back: the same actions as the policy in this process on a
    local env with the same seeds.
    """

    def __init__(self, env: Any, core_policy: _core.Policy, spec: str | None = None) -> None:
        self.core_policy = core_policy
        self.spec = spec
        self._remote = _find_remote(env)
        if self._remote is not None:
            if spec is None:
                raise _core.ConfigError(
                    f"invalid `env`: {type(self).__name__} with these settings has no policy spec a server can run "
                    "(protocol v1 `plan` takes a spec of `baselines::parse_policy`: `planner`, `planner:METRIC`, `hysteresis:M`, "
                    "`fixed:RHO,R`, `random:SEED`, `ce:TABLE`, `bayes:TABLE`, `eig:K`, `planner_avg:K`)"
                )
            self._core, self._owner = None, self._remote
            return
        self._core, self._owner = _find_core(env)

    @property
    def name(self) -> str:
        return self.core_policy.name

    def reset(self, seed: int | None = None) -> None:
        """Starts an episode (a random policy restarts its stream from ``seed``)."""
        self.core_policy.reset(check_seed(seed))

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """The action(s) for the env's current state: ``(actions, None)``.

        ``observation`` is ``(obs_dim,)`` for a single env or ``(num_envs, obs_dim)`` for a
        vector env (or a dict observation, of which ``"vector"`` is read); the actions have
        the matching shape ``(d,)`` / ``(num_envs, d)``, ``d`` the env's action dimension (2,
        or 3 with ``action={"turn": "agent"}``: the policies then turn
        ``control["direction"]``, the planner's paper sign).
        The actions are float32, the dtype of the action space, so they lie in it
        (``env.action_space.contains(action)``). The Rust core rounds every action to float32
        before it maps it to a formation, so these fly exactly what the Rust policy flies in
        a Rust rollout. ``state``, ``episode_start`` and ``deterministic`` are accepted for
        SB3 compatibility (the planner is deterministic; the random policy draws from its
        seeded stream either way).
        """
        if isinstance(observation, dict):
            observation = observation["vector"]
        try:
            obs = np.ascontiguousarray(np.asarray(observation, dtype=np.float32))
        except (TypeError, ValueError) as err:
            raise _core.VortexGymError(f"invalid `observation`: {err}") from None
        if self._remote is not None:
            n, d = self._remote.num_envs, self._remote.obs_dim
            if obs.shape != (n, d):
                raise _core.VortexGymError(f"invalid `observation`: shape {obs.shape}: allowed ({n}, {d})")
            # The servers plan on each env's last observation, which is `observation`.
            # A server plans its envs one after another: eig takes up to ~1 s per env.
            timeout = max(self._remote.timeout, 60.0, 1.5 * n)
            return self._remote.plan(self.spec, timeout=timeout).astype(np.float32), None
        d = self._core.obs_dim
        if isinstance(self._core, _core.Env):
            if obs.shape == (1, d):
                return self.predict(obs[0])[0][None, :], None
            if obs.shape != (d,):
                raise _core.VortexGymError(f"invalid `observation`: shape {obs.shape}: allowed ({d},) or (1, {d})")
            action = np.asarray(self.core_policy.act_env(self._core, obs), dtype=np.float32)
            self._record_plan()
            return action, None
        n = len(self._core)
        if obs.shape != (n, d):
            raise _core.VortexGymError(f"invalid `observation`: shape {obs.shape}: allowed ({n}, {d})")
        actions = np.stack([self.core_policy.act_batch(self._core, i, obs[i]) for i in range(n)])
        return actions.astype(np.float32), None

    def last_plan(self) -> dict[str, Any] | None:
        """The planner's last analysis (``rho``, ``radius``, ``xi``, ``chosen``, ...), or None."""
        return self.core_policy.last_plan()

    def _record_plan(self) -> None:
        plan = self.core_policy.last_plan()
        setter = getattr(self._owner, "set_plan", None)
        if plan is not None and setter is not None:
            setter(plan["rho"], plan["xi"], analysis=plan)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}>"


class ObservabilityPlanner(BaselinePolicy):
    """The paper's observability planner (Table 1) acting on ``env``.

    Keyword arguments override its settings: ``rho`` (candidate centre distances, default
    ``0, 2, …, 80``), ``radius`` (candidate radii, default ``[10]``), ``metric`` (``"xi"``
    default, ``"condition"``, ``"trace"``, ``"det"``, ``"sigma_max"``), ``eps_fraction``,
    ``horizon``, ``start``. Invalid values raise :class:`vortex_gym.ConfigError`.
    """

    def __init__(self, env: Any, **settings: Any) -> None:
        config = config_overrides(settings)
        metric = settings.get("metric", "xi")
        # A server's `plan` takes the planner with its default settings and a metric.
        spec = None if set(settings) - {"metric"} else ("planner" if metric == "xi" else f"planner:{metric}")
        super().__init__(env, _core.Policy.planner(config), spec)


class HysteresisPlanner(BaselinePolicy):
    """The paper's planner with hysteresis: it plans every decision but leaves the formation
    it holds only when the new optimum's ξ is at least ``margin`` decades better than the
    held formation's in the same sweep, so Theorem 2's formation can settle. ``margin=0`` is
    the paper's planner. (Rust: ``baselines::HysteresisPlanner``.)"""

    def __init__(self, env: Any, margin: float = 1.0) -> None:
        margin = float(margin)
        if not (margin >= 0.0 and margin != float("inf")):
            raise _core.ConfigError(f"invalid `margin` = {margin}: allowed [0, +inf) decades of xi")
        spec = f"hysteresis:{margin!r}"
        super().__init__(env, _core.Policy.parse(spec), spec)


class FixedPolicy(BaselinePolicy):
    """Always the formation ``(rho, radius)`` (physical units, inside the env's action bounds)."""

    def __init__(self, env: Any, rho: float = 30.0, radius: float = 10.0) -> None:
        rho, radius = float(rho), float(radius)
        super().__init__(env, _core.Policy.fixed(rho, radius), f"fixed:{rho!r},{radius!r}")


class RandomPolicy(BaselinePolicy):
    """Uniform random actions in ``[-1, 1]²``, reproducible from ``seed``."""

    def __init__(self, env: Any, seed: int = 0) -> None:
        seed = check_seed(seed) or 0
        super().__init__(env, _core.Policy.random(seed), f"random:{seed}")


def formation_tables() -> list[str]:
    """The scenarios with a shipped formation table (``ce:`` / ``bayes:`` policies)."""
    return list(_core.formation_tables())


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise _core.ConfigError(f"invalid `{name}` = {value!r}: allowed an integer >= 1")
    return int(value)


def _table_name(table: Any) -> str:
    if not isinstance(table, str) or table not in formation_tables():
        raise _core.ConfigError(f"invalid `table` = {table!r}: allowed a shipped table: {', '.join(formation_tables())}")
    return table


class CertaintyEquivalentPolicy(BaselinePolicy):
    """Certainty equivalence on a formation table: at every decision, the best fixed
    formation of the table cell that holds the current MAP.

    ``table`` names a shipped table (:func:`formation_tables`: ``"adaptive"``, ``"hard"``,
    ``"random"``),
    built offline by ``examples/formation_table.rs`` on seeds disjoint from the benchmark's:
    per cell of the scenario's truth box, the mission-mean error of every candidate formation
    flown for a whole mission. Reading those whole-mission optima mid-mission is the
    certainty-equivalence assumption. (Rust: ``baselines::CertaintyEquivalentPolicy``.)
    """

    def __init__(self, env: Any, table: str) -> None:
        spec = f"ce:{_table_name(table)}"
        super().__init__(env, _core.Policy.parse(spec), spec)


class BayesTablePolicy(BaselinePolicy):
    """The formation table read under the whole posterior (QMDP-style): the candidate of
    least ``Σ_cell P(Ω ∈ cell | data) · error[cell, candidate]``, instead of trusting the
    MAP's cell. (Rust: ``baselines::BayesTablePolicy``.)"""

    def __init__(self, env: Any, table: str) -> None:
        spec = f"bayes:{_table_name(table)}"
        super().__init__(env, _core.Policy.parse(spec), spec)


class InformationGainPolicy(BaselinePolicy):
    """Greedy expected information gain: for each candidate ``(ρ, R)`` of ``ρ ∈ {0, 10, …,
    80}``, ``R ∈ {5, 10}``, the expected drop of the posterior entropy over the next segment,
    estimated by flying the segment with the env's own filter under ``draws`` truths drawn
    from the posterior (the same draws and noise for every candidate); the maximiser is
    flown. (Rust: ``baselines::InformationGainPolicy``.)"""

    def __init__(self, env: Any, draws: int = 32) -> None:
        spec = f"eig:{_positive_int('draws', draws)}"
        super().__init__(env, _core.Policy.parse(spec), spec)


class AveragedPlanner(BaselinePolicy):
    """The paper's planner with ``log10 ξ`` averaged over ``draws`` posterior draws instead
    of evaluated at the MAP; candidates with fewer singular draws first. (Rust:
    ``baselines::AveragedPlanner``.)"""

    def __init__(self, env: Any, draws: int = 8) -> None:
        spec = f"planner_avg:{_positive_int('draws', draws)}"
        super().__init__(env, _core.Policy.parse(spec), spec)
