"""The native vector env (make_vec) and the stable-baselines3 adapter: equal to single envs."""

import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import vortex_gym
from conftest import actions

ID = "vortex_gym/VortexSampling-v0"
SHORT = {"t_final": 100.0}  # 2 decisions per episode: autoresets every other step


def single_traces(n, seed, acts, mode):
    """What n single envs seeded seed + i give under the vector env's autoreset `mode`."""
    traces = []
    for i in range(n):
        env = gym.make(ID, **SHORT)
        obs, _ = env.reset(seed=seed + i)
        rows, pending = [], False
        for t in range(len(acts)):
            if pending:
                obs, _ = env.reset()
                rows.append((obs, 0.0, False))
                pending = False
                continue
            obs, r, term, trunc, _ = env.step(acts[t][i])
            if term and mode == AutoresetMode.NEXT_STEP:
                pending = True
            elif term:
                obs, _ = env.reset()
            rows.append((obs, r, term))
        traces.append(rows)
    return traces


@pytest.mark.parametrize(
    ("mode", "pin"), [(AutoresetMode.NEXT_STEP, "auto"), (AutoresetMode.SAME_STEP, "on"), (AutoresetMode.NEXT_STEP, "off")]
)
def test_make_vec_equals_single_envs(mode, pin):
    n, steps, seed = 3, 5, 40
    acts = [actions(n, seed=t) for t in range(steps)]
    venv = gym.make_vec(
        ID, n, vectorization_mode="vector_entry_point", autoreset_mode=mode, threads=2, pin_threads=pin, **SHORT
    )
    assert isinstance(venv, vortex_gym.VortexVectorEnv)
    # "auto" depends on the machine's CPUs (tested in Rust); pinning is attempted on Linux.
    if pin == "off" or (pin == "on" and sys.platform.startswith("linux")):
        assert venv.core.pinned_threads == (2 if pin == "on" else 0)
    assert venv.metadata["autoreset_mode"] == mode
    obs, infos = venv.reset(seed=seed)
    assert obs.shape == (n, 33) and obs.dtype == np.float32
    assert infos["_map"].all() and infos["map"].shape == (n, 3)
    expect = single_traces(n, seed, acts, mode)
    for t in range(steps):
        obs, rew, term, trunc, infos = venv.step(acts[t])
        assert not trunc.any()
        for i in range(n):
            eo, er, et = expect[i][t]
            np.testing.assert_array_equal(obs[i], eo)
            assert rew[i] == er and term[i] == et
        if mode == AutoresetMode.SAME_STEP and term.any():
            assert infos["_final_obs"].tolist() == term.tolist()
            for i in np.flatnonzero(term):
                assert infos["final_obs"][i].shape == (33,)
                assert infos["final_info"]["decision"][i] == 2
    venv.close()


def test_vector_bad_actions_name_the_problem():
    venv = gym.make_vec(ID, 2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    with pytest.raises(vortex_gym.ActionError, match=r"shape \(3, 2\)"):
        venv.step(np.zeros((3, 2)))
    with pytest.raises(vortex_gym.ActionError, match="env 1"):
        venv.step(np.array([[0.0, 0.0], [np.nan, 0.0]]))


def test_sb3_adapter_equals_single_envs_and_marks_terminal_observations():
    sb3 = pytest.importorskip("vortex_gym.sb3")
    n, steps, seed = 2, 4, 7
    acts = [actions(n, seed=100 + t) for t in range(steps)]
    venv = sb3.VortexVecEnv(num_envs=n, scenario="random", **SHORT)
    venv.seed(seed)
    obs = venv.reset()
    expect = single_traces(n, seed, acts, AutoresetMode.SAME_STEP)
    for t in range(steps):
        obs, rew, dones, infos = venv.step(acts[t])
        for i in range(n):
            eo, er, et = expect[i][t]
            np.testing.assert_array_equal(obs[i], eo)
            assert rew[i] == np.float32(er) and dones[i] == et
            if dones[i]:
                assert infos[i]["terminal_observation"].shape == (33,)
                assert infos[i]["terminal_observation"][-1] == 1.0
                assert infos[i]["TimeLimit.truncated"] is False
    assert venv.get_attr("render_mode") == [None, None]
    assert venv.env_is_wrapped(gym.Wrapper) == [False, False]


def test_the_gil_is_released_while_rust_steps():
    # With a 1 s switch interval a second Python thread can only run while the main thread
    # has released the GIL itself: it runs during step() if and only if Rust released it.
    import sys
    import threading

    venv = gym.make_vec(ID, 2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    counter = {"n": 0}
    stop = threading.Event()
    started = threading.Event()

    def spin():
        started.set()
        while not stop.is_set():
            counter["n"] += 1

    old = sys.getswitchinterval()
    sys.setswitchinterval(1.0)
    try:
        thread = threading.Thread(target=spin, daemon=True)
        thread.start()
        started.wait()
        before = counter["n"]
        venv.step(np.zeros((2, 2)))
        during = counter["n"] - before
    finally:
        stop.set()
        sys.setswitchinterval(old)
        thread.join()
    assert during > 0, "no Python thread ran while Rust stepped: the GIL was held"
