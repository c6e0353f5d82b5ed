"""Property tests (hypothesis): config merging and parsing from Python never panics and
never raises anything but a ConfigError naming a field it was given, and ``reset(seed=...)``
accepts exactly the seeds of ``[0, 2**64)``."""

import ast
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import vortex_gym
from conftest import cheap
from vortex_gym.envs import config_fields

#: An 8³ grid and 4 decisions: a successful build is cheap. Random overrides merge into it
#: (deeply, so a random `filter` leaves this small grid in place).
CHEAP = cheap(10.0, 40.0)
SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)

#: Names met inside the config (grid axes excluded: a random node count could ask for GBs).
NESTED_KEYS = ["dt", "integrator", "turn_rate_limit", "sigma", "kind", "flow", "model", "r_max", "v_max", "mu",
               "centre", "spread", "gain", "direction", "informed", "rho", "radius", "eps_fraction"]

leaves = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**80), max_value=2**80),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4),
    st.sampled_from(["fixed", "random_rankine", "rankine", "cluster", "rk4", "estimate_error", "information_gain"]),
    st.builds(np.float32, st.floats(width=32, allow_nan=True, allow_infinity=True)),
    st.builds(np.int64, st.integers(min_value=-(2**63), max_value=2**63 - 1)),
    st.builds(np.bool_, st.booleans()),
)
keys = st.one_of(st.sampled_from(NESTED_KEYS), st.text(min_size=1, max_size=3).filter(lambda k: k not in ("axes", "grid")))
values = st.recursive(
    leaves,
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(keys, inner, max_size=3)),
    max_leaves=8,
)
top_keys = st.one_of(st.sampled_from(sorted(config_fields())), st.sampled_from(sorted(config_fields())), st.text(min_size=1, max_size=6))
kwargs_strategy = st.dictionaries(top_keys, values, max_size=3).filter(lambda d: not set(d) & {"scenario", "render_mode", "config", "observation"})


def named_fields(message):
    """The field names a message mentions: backticked paths (their dotted/indexed parts) and
    the keyword of an unexpected-argument message."""
    names = {ast.literal_eval(m) for m in re.findall(r"unexpected keyword argument (.+)$", message)}
    for path in re.findall(r"`([^`]+)`", message):
        names.update(p for p in re.split(r"[.\[\]]", path) if p)
    return names


def all_keys(value):
    if isinstance(value, dict):
        out = set(map(str, value))
        for v in value.values():
            out |= all_keys(v)
        return out
    if isinstance(value, (list, tuple)):
        return set().union(*map(all_keys, value)) if value else set()
    return set()


@SETTINGS
@given(kwargs_strategy)
def test_random_kwargs_build_an_env_or_raise_a_config_error_naming_a_field(kwargs):
    overrides = {**CHEAP, **kwargs}
    if isinstance(overrides.get("filter"), dict) and "filter" in kwargs:
        overrides["filter"] = {**kwargs["filter"], "grid": CHEAP["filter"]["grid"]}
    try:
        env = vortex_gym.VortexSamplingEnv(**overrides)
    except vortex_gym.ConfigError as err:
        message = str(err)
        event(f"{type(err).__name__}: {message.split(':')[0][:40]}")
        assert named_fields(message) & (set(overrides) | all_keys(overrides)), message
        return
    event("built")
    # Built: the env is valid and resets into its observation space.
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert np.isfinite(info["time"])


numbers = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-100, max_value=100),
    st.builds(np.float64, st.floats(min_value=-1e3, max_value=1e3)),
    st.builds(np.int32, st.integers(min_value=-(2**31), max_value=2**31 - 1)),
)
#: Type-correct shapes with random numbers, to reach the Rust validation of values.
typed_kwargs = st.fixed_dictionaries(
    {},
    optional={
        "n_vehicles": st.integers(min_value=-3, max_value=40),
        "t_opt": numbers,
        "xi_log10_cap": numbers,
        "position_scale": numbers,
        "dynamics": st.fixed_dictionaries({}, optional={"dt": numbers, "turn_rate_limit": numbers}),
        "truth": st.builds(lambda r, v, m: {"kind": "fixed", "flow": {"model": "rankine", "r_max": r, "v_max": v, "mu": m}},
                           numbers, numbers, numbers),
        "start": st.builds(lambda x, y, s: {"kind": "cluster", "centre": [x, y], "spread": s}, numbers, numbers, numbers),
        "control": st.fixed_dictionaries({}, optional={"gain": numbers}),
    },
)


@SETTINGS
@given(typed_kwargs)
def test_typed_random_values_build_an_env_or_raise_a_config_error_naming_a_field(kwargs):
    test_random_kwargs_build_an_env_or_raise_a_config_error_naming_a_field.hypothesis.inner_test(kwargs)


@SETTINGS
@given(st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, 2**64 - 1, 2**64, -1]),
    st.builds(np.uint64, st.integers(min_value=0, max_value=2**64 - 1)),
    st.builds(np.int64, st.integers(min_value=-(2**63), max_value=2**63 - 1)),
    st.floats(allow_nan=True),
    st.booleans(),
    st.text(max_size=3),
))
def test_reset_seed_is_accepted_exactly_in_range(seed):
    env = ENV
    valid = not isinstance(seed, (bool, np.bool_, float, str)) and 0 <= int(seed) < 2**64
    if valid:
        obs, _ = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
    else:
        with pytest.raises(vortex_gym.ConfigError, match="`seed`"):
            env.reset(seed=seed)


ENV = vortex_gym.VortexSamplingEnv(**CHEAP)
