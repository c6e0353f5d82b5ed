"""The Gymnasium env: checkers, determinism, pickling, spaces, bad input."""

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import vortex_gym
from conftest import PAPER_ACTION, actions


def test_gymnasium_check_env_passes_without_warnings(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)


def test_sb3_check_env_passes_without_warnings(env_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env.unwrapped, warn=True)


def rollout(env, seed, acts):
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info["estimate_error"])]
    for a in acts:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, info["estimate_error"]))
        if term or trunc:
            break
    return out


def assert_same(a, b):
    assert len(a) == len(b)
    for (oa, ra, ea), (ob, rb, eb) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb and ea == eb


def test_same_seed_same_trajectory_and_different_seed_differs(env_id):
    acts = actions(8, seed=1)
    a = rollout(gym.make(env_id), 11, acts)
    b = rollout(gym.make(env_id), 11, acts)
    assert_same(a, b)
    c = rollout(gym.make(env_id), 12, acts)
    assert not np.array_equal(a[0][0], c[0][0])


def test_pickle_round_trip_mid_episode(env_id):
    # Gymnasium's classic_control test: a pickled env continues exactly like the original.
    env = gym.make(env_id).unwrapped
    env.reset(seed=3)
    env.step(actions(1)[0])
    copy = pickle.loads(pickle.dumps(env))
    for a in actions(3, seed=9):
        oa, ra, ta, _, ia = env.step(a)
        ob, rb, tb, _, ib = copy.step(a)
        np.testing.assert_array_equal(oa, ob)
        assert (ra, ta) == (rb, tb)
        np.testing.assert_array_equal(ia["map"], ib["map"])
    # A fresh, never-reset env pickles too and then draws the same first episode.
    fresh = gym.make(env_id).unwrapped
    twin = pickle.loads(pickle.dumps(fresh))
    np.testing.assert_array_equal(fresh.reset()[0], twin.reset()[0])


def test_observations_inside_the_box_and_rewards_finite():
    for reward in ("estimate_error", "unobservability", "information_gain"):
        env = gym.make("vortex_gym/VortexSampling-v0", reward=reward)
        obs, _ = env.reset(seed=5)
        assert env.observation_space.contains(obs)
        for a in actions(8, seed=2):
            obs, r, term, _, info = env.step(a)
            assert env.observation_space.contains(obs), reward
            assert np.isfinite(r)
            for key in ("estimate_error", "information_gain", "entropy"):
                assert np.isfinite(info[key])
            # xi_true only where the reward needs it (it is 6 gramian runs per step).
            assert ("xi_true" in info) == (reward == "unobservability")
            if term:
                break
        assert term


def test_dict_observation_carries_the_marginals():
    env = gym.make("vortex_gym/VortexSamplingPaper-v0", observation="dict")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(PAPER_ACTION)
    assert env.observation_space.contains(obs)
    for name in ("r_max", "v_max", "mu"):
        m = obs[f"marginal_{name}"]
        assert m.shape == (50,) and abs(float(m.sum()) - 1.0) < 1e-5


def test_paper_mission_with_the_paper_formation_finds_the_truth():
    env = gym.make("vortex_gym/VortexSamplingPaper-v0")
    env.reset(seed=0)
    for _ in range(8):
        _, _, term, _, info = env.step(PAPER_ACTION)
    assert term
    assert info["estimate_error"] < 0.05
    assert info["rho"] == pytest.approx(30.0) and info["radius"] == pytest.approx(10.0)
    np.testing.assert_allclose(info["truth"], [30.0, 0.5, 0.8])


def test_kwargs_reach_the_config():
    env = gym.make("vortex_gym/VortexSampling-v0", n_vehicles=3, t_final=100.0, dynamics={"dt": 0.2})
    assert env.observation_space.shape == (13 + 4 * 3,)
    cfg = env.unwrapped.config
    assert cfg["dynamics"]["dt"] == 0.2 and cfg["dynamics"]["integrator"] == "rk4"
    env.reset(seed=0)
    _, _, term, _, _ = env.step([0, 0])
    assert not term
    _, _, term, _, info = env.step([0, 0])
    assert term and info["time"] == pytest.approx(100.0)


def test_config_file_is_accepted(tmp_path):
    path = tmp_path / "mission.toml"
    path.write_text('n_vehicles = 4\nreward = "information_gain"\n[truth]\nkind = "fixed"\nflow = { model = "rankine", r_max = 25.0, v_max = 0.4, mu = 0.5 }\n')
    env = gym.make("vortex_gym/VortexSampling-v0", config=str(path))
    assert env.observation_space.shape == (29,)
    _, info = env.reset(seed=1)
    np.testing.assert_allclose(info["truth"], [25.0, 0.4, 0.5])
    with pytest.raises(vortex_gym.ConfigFileError, match="cannot read config file"):
        gym.make("vortex_gym/VortexSampling-v0", config=str(tmp_path / "missing.toml"))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"foo": 1}, "unexpected keyword argument 'foo'"),
        ({"dynamics": {"dtt": 0.1}}, "unknown field `dtt`"),
        ({"truth": {"kind": "fixed", "flow": {"model": "rankine", "r_max": 30.0, "v_max": 1.0, "mu": 0.8}}}, "truth.flow.v_max"),
        ({"n_vehicles": 0}, "n_vehicles"),
        ({"dynamics": {"dt": -0.1}}, "dynamics.dt"),
        ({"filter": {"grid": {"axes": [{"lower": 2, "upper": 100, "n": 0}, {"lower": 0.02, "upper": 1, "n": 50}, {"lower": 0.02, "upper": 1, "n": 50}]}}}, "filter.grid.axes[0].n"),
        ({"observation": "image"}, "observation"),
    ],
)
def test_bad_config_raises_config_error_naming_the_field(kwargs, field):
    with pytest.raises(vortex_gym.ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        gym.make("vortex_gym/VortexSampling-v0", **kwargs)


def test_unsupported_render_mode_is_a_config_error():
    with pytest.raises(vortex_gym.ConfigError, match="render_mode"):
        vortex_gym.VortexSamplingEnv(render_mode="human")


def test_bad_actions_raise_action_error_and_change_nothing():
    env = gym.make("vortex_gym/VortexSamplingPaper-v0").unwrapped
    env.reset(seed=2)
    before = env.core.snapshot_json()
    for bad, pattern in [
        ([np.nan, 0.0], "component 0 = NaN"),
        ([0.0, np.inf], "component 1 = inf"),
        ([0.0, 0.0, 0.0], r"shape \(3,\)"),
        (np.zeros((2, 2)), r"shape \(2, 2\)"),
        ("ab", "action"),
    ]:
        with pytest.raises(vortex_gym.ActionError, match=pattern):
            env.step(bad)
    assert env.core.snapshot_json() == before
    assert issubclass(vortex_gym.ActionError, vortex_gym.VortexGymError)


def test_step_after_the_end_raises_episode_error():
    env = gym.make("vortex_gym/VortexSamplingPaper-v0", t_final=50.0).unwrapped
    with pytest.raises(vortex_gym.EpisodeError, match="reset"):
        env.step([0, 0])
    env.reset(seed=0)
    *_, term, _, _ = env.step([0, 0])
    assert term
    with pytest.raises(vortex_gym.EpisodeError):
        env.step([0, 0])


def test_adaptive_id_builds_the_adaptive_scenario_with_hard_observation_length():
    # The registered id is the Rust `EnvConfig::adaptive` (pinned in env_core/tests/env.rs):
    # hard's N = 3 and bounds, the paper's noise, the start about (0, 45).
    import json

    env = gym.make("vortex_gym/VortexSamplingAdaptive-v0").unwrapped
    hard = gym.make("vortex_gym/VortexSamplingHard-v0").unwrapped
    assert env.scenario == "adaptive"
    cfg, hcfg = json.loads(env.core.config_json()), json.loads(hard.core.config_json())
    assert cfg["filter"]["sigma"] == [0.1, 0.1]
    assert cfg["start"] == {"kind": "cluster", "centre": [0.0, 45.0], "spread": 5.0}
    assert cfg["truth"] == {"kind": "random_rankine", "r_max": [10.0, 80.0], "v_max": [0.3, 0.8], "mu": [0.2, 1.0]}
    for key in ("filter", "start", "truth"):
        del cfg[key], hcfg[key]
    assert cfg == hcfg
    assert env.observation_space == hard.observation_space
    assert env.action_space == hard.action_space
    # A named-scenario round trip: the same config from `scenario="adaptive"`.
    assert vortex_gym.VortexSamplingEnv(scenario="adaptive").core.config_json() == env.core.config_json()
    _, info = env.reset(seed=5)
    r = np.hypot(*env.core.states()[:, :2].T)
    assert np.all((r >= 40.0) & (r <= 50.0)), r
    assert 10.0 <= info["truth"][0] <= 80.0
