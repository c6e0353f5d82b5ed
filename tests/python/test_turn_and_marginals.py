"""Two options of the Python envs: ``action={"turn": "agent"}`` (a third action component
whose sign is the turning direction) and the dict observation with the marginal posteriors
in the vector envs (for SB3's MultiInputPolicy), each checked against the single env."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import vortex_gym
from conftest import cheap
from vortex_gym.baselines import FixedPolicy, ObservabilityPlanner, RandomPolicy
from vortex_gym.sb3 import VortexVecEnv
from vortex_gym.vector import VortexVectorEnv

AGENT = {"action": {"turn": "agent"}}
KW = cheap(25.0, 50.0, n=8)  # 2 decisions per episode on an 8³ grid


def test_turn_option_spaces_check_env_and_default_unchanged():
    default = vortex_gym.VortexSamplingEnv("hard")
    assert default.action_space.shape == (2,) and default.observation_space.shape == (13 + 4 * 3,)
    assert default.config["action"]["turn"] == "fixed"
    env = gym.make("vortex_gym/VortexSamplingHard-v0", **AGENT)
    assert env.action_space.shape == (3,) and env.observation_space.shape == (14 + 4 * 3,)
    cfg = env.unwrapped.config["action"]
    assert cfg == {"rho": [0.0, 80.0], "radius": [5.0, 10.0], "turn": "agent"}  # merged, bounds kept
    check_env(gym.make("vortex_gym/VortexSampling-v0", **AGENT, **KW).unwrapped, skip_render_check=True)


def test_turn_errors_name_the_field():
    with pytest.raises(vortex_gym.ConfigError, match=r"action\.turn.*`fixed` or `agent`"):
        vortex_gym.VortexSamplingEnv(action={"turn": "clockwise"})
    env = vortex_gym.VortexSamplingEnv(**AGENT, **KW)
    env.reset(seed=0)
    with pytest.raises(vortex_gym.ActionError, match=r"allowed shape \(3,\) = \(rho, radius, turn\)"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(vortex_gym.ActionError, match="component 2"):
        env.step(np.array([0.0, 0.0, np.nan]))
    with pytest.raises(vortex_gym.ActionError, match=r"allowed shape \(2,\)"):
        vortex_gym.VortexSamplingEnv(**KW).step(np.zeros(3, np.float32))


def _course_turn(env, action):
    """The signed course change (rad) of vehicle 0 over the second half of one decision, from
    the recorded positions: positive counter-clockwise."""
    env.core.set_record_trajectory(True)
    env.reset(seed=3)
    env.step(np.asarray(action, np.float32))
    p = env.core.trajectory()[:, 0, :].astype(np.float64)
    d = np.diff(p[len(p) // 2 :], axis=0)
    cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
    dot = (d[:-1] * d[1:]).sum(axis=1)
    return float(np.arctan2(cross, dot).sum())


def test_the_turn_sign_flips_the_turning_direction():
    kw = cheap(50.0, 100.0, n=8)
    env = vortex_gym.VortexSamplingEnv(**AGENT, **kw)
    ccw = _course_turn(env, [0.0, -5 / 7, 1.0])
    cw = _course_turn(env, [0.0, -5 / 7, -1.0])
    tie = _course_turn(env, [0.0, -5 / 7, 0.0])
    assert ccw > 0.5 and cw < -0.5, (ccw, cw)  # over 25 s at ~0.1 rad/s: a turn of > 0.5 rad
    assert tie == ccw  # the tie is counter-clockwise, bit for bit
    fixed_ccw = _course_turn(vortex_gym.VortexSamplingEnv(**kw), [0.0, -5 / 7])
    fixed_cw = _course_turn(vortex_gym.VortexSamplingEnv(control={"direction": -1}, **kw), [0.0, -5 / 7])
    assert (fixed_ccw, fixed_cw) == (ccw, cw)


def test_baselines_produce_valid_actions_with_the_turn_option():
    env = vortex_gym.VortexSamplingEnv(**AGENT, **KW)
    obs, _ = env.reset(seed=1)
    for policy in (ObservabilityPlanner(env), FixedPolicy(env, 30.0, 10.0), RandomPolicy(env, 0)):
        a, _ = policy.predict(obs)
        assert a.shape == (3,) and env.action_space.contains(a), policy
    a, _ = ObservabilityPlanner(env).predict(obs)
    assert a[2] == 1.0  # the planner keeps the paper's sign (control.direction = +1)
    venv = VortexVectorEnv(2, "paper", **AGENT, **KW)
    obs, _ = venv.reset(seed=0)
    a, _ = ObservabilityPlanner(venv).predict(obs)
    assert a.shape == (2, 3) and venv.action_space.contains(a)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_env_with_the_turn_option_equals_single_envs(mode):
    n, steps = 3, 5
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1.2, 1.2, size=(steps, n, 3)).astype(np.float32)
    venv = VortexVectorEnv(n, "random", autoreset_mode=mode, **AGENT, **KW)
    assert venv.single_action_space.shape == (3,) and venv.action_space.shape == (n, 3)
    obs, _ = venv.reset(seed=10)
    singles = [vortex_gym.VortexSamplingEnv("random", **AGENT, **KW) for _ in range(n)]
    sobs = [e.reset(seed=10 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(sobs))
    pending = [False] * n
    for t in range(steps):
        obs, rew, term, _, _ = venv.step(acts[t])
        for i, e in enumerate(singles):
            if pending[i]:
                o, _ = e.reset()
                r, te = 0.0, False
                pending[i] = False
            else:
                o, r, te, _, _ = e.step(acts[t, i])
                if te:
                    if mode == AutoresetMode.SAME_STEP:
                        o, _ = e.reset()
                    else:
                        pending[i] = True
            np.testing.assert_array_equal(obs[i], o)
            assert rew[i] == r and term[i] == te
    with pytest.raises(vortex_gym.ActionError, match=r"allowed shape \(3, 3\)"):
        venv.step(np.zeros((n, 2)))


def _dict_equal(a, b):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_dict_observation_vector_env_equals_single_envs(mode):
    n, steps = 2, 5
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, size=(steps, n, 2)).astype(np.float32)
    venv = VortexVectorEnv(n, "random", autoreset_mode=mode, observation="dict", **KW)
    single = vortex_gym.VortexSamplingEnv("random", observation="dict", **KW)
    assert venv.single_observation_space == single.observation_space
    assert set(venv.observation_space.spaces) == {"vector", "marginal_r_max", "marginal_v_max", "marginal_mu"}
    assert venv.observation_space["marginal_mu"].shape == (n, 8)
    singles = [vortex_gym.VortexSamplingEnv("random", observation="dict", **KW) for _ in range(n)]
    obs, _ = venv.reset(seed=20)
    assert venv.observation_space.contains(obs)
    for i, e in enumerate(singles):
        _dict_equal({k: v[i] for k, v in obs.items()}, e.reset(seed=20 + i)[0])
    pending = [False] * n
    for t in range(steps):
        obs, _, term, _, infos = venv.step(acts[t])
        assert venv.observation_space.contains(obs)
        for i, e in enumerate(singles):
            if pending[i]:
                o, _ = e.reset()
                pending[i] = False
            else:
                o, _, te, _, _ = e.step(acts[t, i])
                if te and mode == AutoresetMode.SAME_STEP:
                    _dict_equal(infos["final_obs"][i], o)
                    o, _ = e.reset()
                elif te:
                    pending[i] = True
            _dict_equal({k: v[i] for k, v in obs.items()}, o)
    # The marginals are distributions over the grid nodes.
    np.testing.assert_allclose(obs["marginal_r_max"].sum(axis=1), 1.0, rtol=1e-5)


def test_dict_observation_sb3_adapter_equals_single_envs_with_terminal_observations():
    n = 2
    venv = VortexVecEnv(n, "random", observation="dict", **AGENT, **KW)
    single = vortex_gym.VortexSamplingEnv("random", observation="dict", **AGENT, **KW)
    assert venv.observation_space == single.observation_space and venv.action_space.shape == (3,)
    venv.seed(30)
    obs = venv.reset()
    singles = [vortex_gym.VortexSamplingEnv("random", observation="dict", **AGENT, **KW) for _ in range(n)]
    for i, e in enumerate(singles):
        _dict_equal({k: v[i] for k, v in obs.items()}, e.reset(seed=30 + i)[0])
    a = np.array([[0.1, -0.2, -0.5], [0.5, 0.3, 0.5]], np.float32)
    for _ in range(2):
        obs, _, dones, infos = venv.step(a)
        for i, e in enumerate(singles):
            o, _, te, _, _ = e.step(a[i])
            if te:
                assert dones[i]
                _dict_equal(infos[i]["terminal_observation"], o)
                o, _ = e.reset()
            _dict_equal({k: v[i] for k, v in obs.items()}, o)
    assert dones.all()


def test_vector_env_rejects_an_unknown_observation():
    with pytest.raises(vortex_gym.ConfigError, match="observation"):
        VortexVectorEnv(2, "paper", observation="marginals")
