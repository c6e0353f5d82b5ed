"""The semantics a Gymnasium user relies on: policies act inside the action space, reset
options, arbitrary seed lists, DISABLED autoreset with a reset mask, xi_true on request."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import vortex_gym
from conftest import cheap
from vortex_gym.baselines import FixedPolicy, ObservabilityPlanner, RandomPolicy

#: A cheap config: 5 s decisions, 4 per episode, a 12³ grid.
CHEAP = cheap(5.0, 20.0, n=12)
PAPER = "vortex_gym/VortexSamplingPaper-v0"
RANDOM = "vortex_gym/VortexSampling-v0"


def policies(env):
    return [ObservabilityPlanner(env), FixedPolicy(env, 30.0, 10.0), FixedPolicy(env, 80.0, 5.0), RandomPolicy(env, 3)]


def test_every_baseline_acts_inside_the_action_space_single_and_vector():
    env = gym.make(RANDOM, **CHEAP)
    for policy in policies(env):
        obs, _ = env.reset(seed=1)
        for _ in range(4):
            action, _ = policy.predict(obs)
            assert action.dtype == np.float32 and env.action_space.contains(action), (policy.name, action)
            obs, *_ = env.step(action)
    venv = gym.make_vec(RANDOM, 3, vectorization_mode="vector_entry_point", **CHEAP)
    for policy in policies(venv):
        obs, _ = venv.reset(seed=1)
        actions, _ = policy.predict(obs)
        assert venv.action_space.contains(actions), policy.name


def test_float32_and_float64_actions_fly_the_same_formation():
    a64 = np.array([0.123456789012345, -0.3333333333333333])
    env32, env64 = gym.make(PAPER, **CHEAP), gym.make(PAPER, **CHEAP)
    env32.reset(seed=0)
    env64.reset(seed=0)
    o32, r32, *_, i32 = env32.step(a64.astype(np.float32))
    o64, r64, *_, i64 = env64.step(a64)
    np.testing.assert_array_equal(o32, o64)
    assert r32 == r64 and i32["rho"] == i64["rho"] and i32["radius"] == i64["radius"]


def test_reset_option_truth_sets_the_flow_and_keeps_the_other_draws():
    env = gym.make(RANDOM, **CHEAP)
    _, plain = env.reset(seed=3)
    obs, info = env.reset(seed=3, options={"truth": [40.0, 0.3, 0.5]})
    np.testing.assert_array_equal(info["truth"], [40.0, 0.3, 0.5])
    # The initial estimate (drawn after the truth) is the same as without the option.
    np.testing.assert_array_equal(info["map"], plain["map"])
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    np.testing.assert_array_equal(info["truth"], [40.0, 0.3, 0.5])


def test_reset_option_start_places_the_vehicles():
    env = gym.make(PAPER, **CHEAP)
    states = [{"x": 50.0 + k, "y": -40.0, "theta": 0.5 * k} for k in range(5)]
    env.reset(seed=0, options={"start": {"kind": "fixed", "states": states}})
    got = env.unwrapped.core.states()
    np.testing.assert_array_equal(got, [[s["x"], s["y"], s["theta"]] for s in states])
    # A random start kind is reproducible with the seed.
    opts = {"start": {"kind": "cluster", "centre": [0.0, -70.0], "spread": 5.0}}
    env.reset(seed=7, options=opts)
    a = env.unwrapped.core.states()
    env.reset(seed=7, options=opts)
    np.testing.assert_array_equal(a, env.unwrapped.core.states())
    assert np.all(np.hypot(a[:, 0], a[:, 1] + 70.0) <= 5.0)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"frameskip": 2}, r"unknown field `frameskip`.*`truth`.*`start`"),
        ({"truth": [30.0, 1.5, 0.5]}, r"options\.truth\.v_max"),
        ({"truth": [500.0, 0.5, 0.5]}, r"options\.truth\.r_max.*prior grid"),
        ({"truth": [30.0, 0.5]}, r"options\.truth"),
        ({"start": {"kind": "cluster", "centre": [0.0, 1.0], "spread": -1.0}}, r"options\.start"),
        ({"truth": [30.0, float("nan"), 0.5]}, r"options\.truth\[1\]"),
    ],
)
def test_bad_reset_options_are_config_errors_naming_the_field(options, match):
    env = gym.make(PAPER, **CHEAP)
    env.reset(seed=0)
    before = env.unwrapped.core.snapshot_json()
    with pytest.raises(vortex_gym.ConfigError, match=match):
        env.reset(seed=1, options=options)
    assert env.unwrapped.core.snapshot_json() == before


def test_pickling_keeps_the_reset_options():
    env = gym.make(RANDOM, **CHEAP).unwrapped
    env.reset(seed=2, options={"truth": [25.0, 0.6, 0.9]})
    env.step(np.array([0.5, 0.5], dtype=np.float32))
    twin = pickle.loads(pickle.dumps(env))
    a = env.step(np.array([-0.5, 0.1], dtype=np.float32))
    b = twin.step(np.array([-0.5, 0.1], dtype=np.float32))
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1] and a[4]["truth"].tolist() == [25.0, 0.6, 0.9] == b[4]["truth"].tolist()


def single_obs(seed, env_id=RANDOM):
    env = gym.make(env_id, **CHEAP)
    return env.reset(seed=seed)[0]


def test_vector_reset_takes_any_seed_list():
    venv = gym.make_vec(RANDOM, 3, vectorization_mode="vector_entry_point", **CHEAP)
    obs, _ = venv.reset(seed=[11, 4, 2**63])
    for i, s in enumerate([11, 4, 2**63]):
        np.testing.assert_array_equal(obs[i], single_obs(s))
    obs, _ = venv.reset(seed=[None, 5, None])
    np.testing.assert_array_equal(obs[1], single_obs(5))
    with pytest.raises(vortex_gym.ConfigError, match="seed"):
        venv.reset(seed=[1, 2])
    with pytest.raises(vortex_gym.ConfigError, match=r"seed\[1\]"):
        venv.reset(seed=[1, -2, 3])


def test_vector_reset_options_apply_to_every_env():
    venv = gym.make_vec(RANDOM, 2, vectorization_mode="vector_entry_point", **CHEAP)
    _, infos = venv.reset(seed=0, options={"truth": [35.0, 0.4, 0.6]})
    np.testing.assert_array_equal(infos["truth"], [[35.0, 0.4, 0.6]] * 2)
    with pytest.raises(vortex_gym.ConfigError, match="unknown field"):
        venv.reset(options={"bogus": 1})


def test_disabled_autoreset_refuses_ended_envs_and_resets_by_mask():
    venv = gym.make_vec(
        PAPER, 3, vectorization_mode="vector_entry_point", autoreset_mode=AutoresetMode.DISABLED, **CHEAP
    )
    assert venv.metadata["autoreset_mode"] == AutoresetMode.DISABLED
    obs, _ = venv.reset(seed=0)
    zeros = np.zeros((3, 2), dtype=np.float32)
    for _ in range(4):
        obs, _, term, trunc, _ = venv.step(zeros)
    assert term.all()
    with pytest.raises(vortex_gym.EpisodeError, match="env 0"):
        venv.step(zeros)
    mask = np.array([False, True, False])
    new, infos = venv.reset(seed=[None, 9, None], options={"reset_mask": mask})
    np.testing.assert_array_equal(new[0], obs[0])
    np.testing.assert_array_equal(new[1], single_obs(9, PAPER))
    assert infos["_time"].tolist() == [False, True, False]
    with pytest.raises(vortex_gym.EpisodeError, match="env 0"):
        venv.step(zeros)
    venv.reset(options={"reset_mask": np.array([True, False, True])})
    venv.step(zeros)
    with pytest.raises(vortex_gym.ConfigError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.zeros(3, dtype=bool)})


def test_xi_true_only_on_request_or_for_its_reward():
    for kw, present in (({}, False), ({"compute_xi_true": True}, True), ({"reward": "unobservability"}, True)):
        env = gym.make(PAPER, **CHEAP, **kw)
        _, info = env.reset(seed=0)
        assert "xi_true" not in info
        _, r, _, _, info = env.step(np.zeros(2, dtype=np.float32))
        assert ("xi_true" in info) == present, kw
        if kw.get("reward") == "unobservability":
            assert r == -min(np.log10(info["xi_true"]), 12.0)
