"""The Gymnasium environment :class:`VortexSamplingEnv` over the Rust core."""

from __future__ import annotations

import functools
import json
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _core
from .exceptions import ActionError, ConfigError, UnknownArgumentError

__all__ = [
    "VortexSamplingEnv",
    "make_core_env",
    "config_overrides",
    "config_fields",
    "check_kwargs",
    "check_seed",
    "options_json",
    "PYTHON_ARGUMENTS",
]

#: The keyword arguments of :class:`VortexSamplingEnv` that are not config fields.
PYTHON_ARGUMENTS = frozenset({"scenario", "render_mode", "config", "observation"})

PARAM_NAMES = ("r_max", "v_max", "mu")


def _plain(value: Any, path: str) -> Any:
    """``value`` as plain JSON data (numpy scalars and arrays converted); a non-finite float
    or an unsupported type raises :class:`ConfigError` naming its dotted ``path``."""
    if isinstance(value, dict):
        return {str(k): _plain(v, f"{path}.{k}" if path else str(k)) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{path}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, str, int)):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"invalid `{path}` = {value}: allowed a finite number")
        return value
    raise ConfigError(f"invalid `{path}` = {value!r}: allowed a number, string, bool, list or dict")


def config_overrides(kwargs: dict[str, Any]) -> str | None:
    """The JSON object of config fields given as keyword arguments (None when empty).

    Nested fields are given as dicts, e.g. ``dynamics={"dt": 0.05}``; numpy scalars and
    arrays are accepted. Unknown keys and bad values raise :class:`vortex_gym.ConfigError`
    naming the field.
    """
    if not kwargs:
        return None
    return json.dumps(_plain(kwargs, ""), allow_nan=False)


def options_json(options: dict[str, Any] | None) -> str | None:
    """The JSON object of ``reset`` options (``truth``, ``start``), None when there are none.
    Unknown keys and bad values raise :class:`vortex_gym.ConfigError` naming the field and the
    allowed keys (checked by the core)."""
    if not options:
        return None
    if not isinstance(options, dict):
        raise ConfigError(f"invalid `options` = {options!r}: allowed None or a dict with the keys 'truth', 'start'")
    return json.dumps(_plain(options, "options"), allow_nan=False)


@functools.cache
def config_fields() -> frozenset[str]:
    """The top-level fields of the Rust ``EnvConfig``, read from the core once (the keys of a
    default env's ``config_json()``), so they never drift from the Rust struct."""
    return frozenset(json.loads(_core.Env("paper").config_json()))


def check_kwargs(kwargs: dict[str, Any], caller: str, extra: frozenset[str] = frozenset()) -> None:
    """Raises :class:`UnknownArgumentError` (a ``ConfigError`` and a ``TypeError``) worded like
    Python's own for the first key of ``kwargs`` that is neither a config field nor in ``extra``.

    Parameters
    ----------
    kwargs : dict
        The keyword arguments meant as config overrides.
    caller : str
        The callable named in the message, e.g. ``"VortexSamplingEnv.__init__"``.
    extra : frozenset of str
        Further accepted names.
    """
    allowed = config_fields() | extra
    for key in kwargs:
        if key not in allowed:
            raise UnknownArgumentError(f"{caller}() got an unexpected keyword argument {key!r}")


def check_seed(seed: Any, field: str = "seed") -> int | None:
    """``seed`` as an int in ``[0, 2**64)`` (or None), else :class:`ConfigError` naming it."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ConfigError(f"invalid `{field}` = {seed!r}: allowed None or an integer in [0, 2**64)")
    seed = int(seed)
    if not 0 <= seed < 2**64:
        raise ConfigError(f"invalid `{field}` = {seed}: allowed None or an integer in [0, 2**64)")
    return seed


def make_core_env(scenario: str = "paper", config: str | None = None, **kwargs: Any) -> _core.Env:
    """A validated core env of ``scenario`` (or the config file ``config``) with ``kwargs`` applied."""
    return _core.Env(scenario, None if config is None else str(config), config_overrides(kwargs))


#: What the action components are, by action dimension (``action.turn``: fixed, agent).
ACTION_COMPONENTS = {2: "(rho, radius)", 3: "(rho, radius, turn)"}


def as_action(action: Any, dim: int = 2) -> np.ndarray:
    """``action`` as a float64 array of shape ``(dim,)`` (2, or 3 with ``action={"turn":
    "agent"}``), or :class:`ActionError` naming the problem."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ActionError(f"invalid `action`: {err}: allowed a float array of shape ({dim},)") from None
    if a.shape != (dim,):
        a = a.reshape(-1) if a.size == dim else a
    if a.shape != (dim,):
        raise ActionError(
            f"invalid `action`: shape {np.shape(action)}: allowed shape ({dim},) = {ACTION_COMPONENTS[dim]} in [-1, 1]"
        )
    return np.ascontiguousarray(a)


def marginal_spaces(core: Any) -> dict[str, spaces.Box]:
    """The ``marginal_<param>`` entries of the dict observation of ``core`` (an ``Env``):
    one ``Box(0, 1, (n_i,), float32)`` per parameter axis, ``n_i`` its grid nodes."""
    return {
        f"marginal_{name}": spaces.Box(0.0, 1.0, (len(core.grid_nodes(i)),), dtype=np.float32)
        for i, name in enumerate(core.param_names())
    }


class VortexSamplingEnv(gym.Env):
    """Multi-vehicle sampling of a Rankine vortex: choose where the sensors fly.

    ## Description
    A fleet of ``N`` unit-speed vehicles circles in a Rankine vortex with unknown parameters
    ``Ω = (r_max, v_max, μ)`` (DeVries, Majumdar & Paley, ICUAS 2012). Every decision the
    agent picks a circular formation — centre distance ``ρ`` from the vortex centre and radius
    ``R`` — which Theorem 2 formation control then flies for ``T_opt`` seconds (default 50 s,
    500 steps of ``dt = 0.1``), using the current estimate of the flow. At every step each
    vehicle measures the flow with Gaussian noise (``σ = 0.1`` per axis) and a recursive
    Bayesian grid filter (50³ grid) updates the posterior over ``Ω``.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``, mapped affinely to ``ρ ∈ [0, 80]`` and ``R ∈ [5, 40]``
    (configurable through ``action={"rho": [lo, hi], "radius": [lo, hi]}``); every formation
    turns ``control["direction"]`` (default ``+1``: counter-clockwise, ``ω₀ = +1/R``).
    With ``action={"turn": "agent"}`` the agent also picks the turning direction, the sign
    of ``ω₀`` (it moves the optimum, the README's Fig. 3 notes):

    ================  ==========================  =====================================
    ``action.turn``   space                       components
    ================  ==========================  =====================================
    ``"fixed"``       ``Box(-1, 1, (2,))``        ``ρ``, ``R`` (default)
    ``"agent"``       ``Box(-1, 1, (3,))``        ``ρ``, ``R``, turn: ``≥ 0`` (the tie 0
                                                  included) counter-clockwise,
                                                  ``< 0`` clockwise
    ================  ==========================  =====================================

    The core rounds every action to float32 first, so float32 and float64 actions of the
    same value fly the same formation; the baselines' actions are float32 and lie in the
    space (with ``"agent"`` they turn ``control["direction"]``: the planner keeps the
    paper's sign). Values outside ``[-1, 1]`` are clipped (counted in
    ``info["action_clipped"]``); NaN or infinite values raise
    :class:`vortex_gym.ActionError`. The physical ``(ρ, R)`` applied are in ``info``.

    ## Observation Space
    ``Box(float32)`` of ``11 + 4N + d`` entries, ``d`` the action dimension (33 for
    ``N = 5`` and the default ``d = 2``):

    ============  ===========================================================  ==========
    index         value                                                        range
    ============  ===========================================================  ==========
    0, 1, 2       estimate (MAP) of r_max, v_max, μ, normalised by the grid box [0, 1]
    3, 4, 5       posterior mean, normalised likewise                          [0, 1]
    6, 7, 8       posterior standard deviation / grid span                     [0, 0.5]
    9             posterior entropy / ln(grid size)                            [0, 1]
    10+4k, 11+4k  vehicle k position x/100, y/100 (clipped)                    [-5, 5]
    12+4k, 13+4k  vehicle k inertial course cos γ, sin γ                       [-1, 1]
    10+4N ..      previous action (0 after reset), d entries                   [-1, 1]
    10+4N+d       fraction of the mission elapsed, t / T_final                 [0, 1]
    ============  ===========================================================  ==========

    With ``observation="dict"`` the observation is a ``Dict`` with ``"vector"`` (the above) and
    ``"marginal_r_max"``, ``"marginal_v_max"``, ``"marginal_mu"``: the three 1-D marginal
    posteriors over the grid nodes (also offered by the vector envs, ``observation="dict"``,
    for SB3's ``MultiInputPolicy``).

    ## Rewards
    Chosen by ``reward=``, each named after the info field it comes from:

    - ``"estimate_error"`` (default): ``−info["estimate_error"]``, ``−‖(Ω̂ − Ω) / span‖₂``
      after the segment;
    - ``"unobservability"``: ``−min(log10 info["xi_true"], xi_log10_cap = 12)``, ``ξ`` the
      unobservability index of the empirical observability gramian (eq. 21) about the true
      ``Ω`` over the segment just flown; a singular gramian (e.g. a formation inside
      ``r_max``) scores ``−12``;
    - ``"information_gain"``: ``info["information_gain"]``, the drop of the posterior
      entropy over the segment (nats).

    ## Info
    ================  =========  ===========================================================
    key               type       value
    ================  =========  ===========================================================
    time              float      mission time after the step (s)
    decision          int        decisions taken in this episode
    truth             (3,) f64   true ``Ω = (r_max, v_max, μ)``
    map               (3,) f64   MAP estimate ``Ω̂`` after the step (after reset: the random
                                 initial estimate)
    rho, radius       float      physical formation applied (NaN after reset: none yet)
    action_clipped    int        action components clipped to ``[-1, 1]`` (0-d)
    estimate_error    float      ``‖(Ω̂ − Ω) / span‖₂``, ``span`` the grid box
    entropy           float      posterior entropy after the step (nats)
    information_gain  float      drop of the posterior entropy over the step (nats; 0 after
                                 reset)
    xi_true           float      ``ξ`` of the gramian about the truth over the segment
                                 (``inf`` when singular); present only when computed: for
                                 ``reward="unobservability"`` or with ``compute_xi_true=True``
                                 (6 closed-loop runs per step, ~60 % of a default step)
    saturated         int        (vehicle, dt) pairs with a saturated turn rate
    clipped           int        (vehicle, dt) pairs with a clipped estimated flow
    ================  =========  ===========================================================

    ## Starting State
    Vehicles clustered (radius 10) about ``(0, 70)``, outside ``r_max``, headings uniform;
    uniform prior; the initial estimate is a grid node drawn at random. ``paper``: truth
    ``Ω = (30, 0.5, 0.8)``; ``random``: truth drawn per episode from
    ``r_max ∈ [15, 50]``, ``v_max ∈ [0.2, 0.8]``, ``μ ∈ [0.2, 1]``; ``hard``: truth drawn
    from ``r_max ∈ [10, 80]``, ``v_max ∈ [0.1, 0.8]``, ``μ ∈ [0.2, 1]``, ``N = 3`` vehicles,
    ``σ = 0.3``, the cluster about ``(0, 100)``, ``R ∈ [5, 10]``; ``adaptive``: as ``hard``
    but the truth drawn from ``r_max ∈ [10, 80]``, ``v_max ∈ [0.3, 0.8]``, ``μ ∈ [0.2, 1]``,
    ``σ = 0.1`` and the cluster (radius 5) about ``(0, 45)``: inside the core when
    ``r_max > 50``, outside when ``r_max < 40``.

    ## Reset Options
    ``reset(seed=..., options={...})`` takes ``truth`` (``[r_max, v_max, μ]``: evaluate on a
    chosen flow, a moderate flow inside the prior grid) and ``start`` (a start config, e.g.
    ``{"kind": "cluster", "centre": [0, 70], "spread": 10}``, ``{"kind": "uniform", "x":
    [x0, x1], "y": [y0, y1]}`` or ``{"kind": "fixed", "states": [{"x":.., "y":..,
    "theta":..}, ...]}``). Other keys raise :class:`vortex_gym.ConfigError` naming the
    allowed ones. The episode's other draws (initial estimate, noise) are those of the same
    seed without options.

    ## Episode End
    ``terminated`` when the mission time ``T_final`` (default 400 s: 8 decisions) is reached;
    ``truncated`` only from wrappers (none is registered by default).

    ## Arguments
    ``gymnasium.make("vortex_gym/VortexSampling-v0", **kwargs)`` (random truth),
    ``"vortex_gym/VortexSamplingPaper-v0"`` (the paper's truth) or
    ``"vortex_gym/VortexSamplingHard-v0"`` (the hard benchmark scenario) or
    ``"vortex_gym/VortexSamplingAdaptive-v0"`` (the best fixed formation depends on the
    truth). Keyword arguments:

    - ``render_mode``: ``None`` or ``"rgb_array"`` (the paper's Fig. 7/8 four panels);
    - ``config``: path of a TOML/JSON config file (replaces the scenario);
    - ``observation``: ``"vector"`` (default) or ``"dict"``;
    - any field of the Rust ``EnvConfig``: ``n_vehicles``, ``t_opt``, ``t_final``,
      ``reward``, ``dynamics={"dt": ..., "turn_rate_limit": ...}``,
      ``filter={"sigma": [sx, sy], "grid": {"axes": [...]}}``,
      ``truth={"kind": "fixed", "flow": {"model": "rankine", "r_max": ..., "v_max": ...,
      "mu": ...}}``, ``start={"kind": "cluster", "centre": [x, y], "spread": s}``,
      ``control={"gain": ..., "direction": ±1, "informed": [...]}``,
      ``action={"rho": [lo, hi], "radius": [lo, hi], "turn": "fixed" | "agent"}``, ``gramian``,
      ``xi_log10_cap``, ``compute_xi_true``, ``position_scale``, ``position_clip``.

    Invalid values raise :class:`vortex_gym.ConfigError` (a ``ValueError``) naming the field
    and the allowed range (e.g. a true ``v_max ≥ 1`` breaks the moderate-flow model); an
    unknown keyword raises :class:`vortex_gym.UnknownArgumentError` (a ``ConfigError`` and a
    ``TypeError``, worded like Python's); an unreadable ``config`` file raises
    :class:`vortex_gym.ConfigFileError` (a ``ConfigError`` and an ``OSError`` with
    ``filename``).

    ## Version History
    - v0: initial release.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        scenario: str = "paper",
        render_mode: str | None = None,
        config: str | None = None,
        observation: str = "vector",
        **kwargs: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"invalid `render_mode` = {render_mode!r}: allowed None or 'rgb_array'")
        if observation not in ("vector", "dict"):
            raise ConfigError(f"invalid `observation` = {observation!r}: allowed 'vector' or 'dict'")
        check_kwargs(kwargs, f"{type(self).__name__}.__init__")
        self.scenario = scenario
        self.render_mode = render_mode
        self.observation_mode = observation
        self.core = make_core_env(scenario, config, **kwargs)
        low, high = self.core.observation_bounds()
        vector = spaces.Box(low, high, dtype=np.float32)
        if observation == "dict":
            self.observation_space = spaces.Dict({"vector": vector, **marginal_spaces(self.core)})
        else:
            self.observation_space = vector
        self.action_dim = self.core.action_dim
        self.action_space = spaces.Box(-1.0, 1.0, (self.action_dim,), dtype=np.float32)
        if render_mode == "rgb_array":
            self.core.set_record_trajectory(True)
        self._last_plan: tuple[np.ndarray, np.ndarray] | dict[str, Any] | None = None

    # Gymnasium API ---------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        seed = check_seed(seed)
        super().reset(seed=seed)
        obs, info = self.core.reset(seed, options_json(options))
        self._last_plan = None
        return self._observe(obs), info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.core.step(as_action(action, self.action_dim))
        return self._observe(obs), float(reward), bool(terminated), bool(truncated), info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .render import render_mission

        return render_mission(self.core, plan=self._last_plan)

    def close(self) -> None:
        pass

    # Helpers ---------------------------------------------------------------------------

    def _observe(self, obs: np.ndarray):
        if self.observation_mode == "vector":
            return obs
        out = {"vector": obs}
        for name, marg in zip(self.core.param_names(), self.core.marginals()):
            out[f"marginal_{name}"] = np.asarray(marg, dtype=np.float32)
        return out

    def set_plan(self, rho: np.ndarray, xi: np.ndarray, analysis: dict[str, Any] | None = None) -> None:
        """Record the ξ-versus-ρ curve of the current plan, drawn in panel (c) by ``render()``.

        ``analysis``, the planner's full dict (``Policy.last_plan()``), adds its time, chosen
        candidate and estimate; without it they are taken from the env's current state.
        """
        if analysis is not None:
            self._last_plan = dict(analysis)
        else:
            self._last_plan = (np.asarray(rho, dtype=np.float64), np.asarray(xi, dtype=np.float64))

    @property
    def config(self) -> dict[str, Any]:
        """The full, validated configuration as a dict."""
        return json.loads(self.core.config_json())

    def __repr__(self) -> str:
        return f"<VortexSamplingEnv scenario={self.scenario!r} {self.core!r}>"
