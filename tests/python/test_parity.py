"""Python equals Rust: the same seed gives the same decisions through the Python env, the
native vector env and the SB3 adapter as through the Rust rollout example, bit for bit."""

import json
import pathlib
import subprocess

import gymnasium as gym
import numpy as np
import pytest

from vortex_gym.baselines import FixedPolicy, ObservabilityPlanner

ROOT = pathlib.Path(__file__).resolve().parents[2]
SEEDS = (0, 1)


def rust_rollout(policy, tmp_path):
    out = tmp_path / "rollout.jsonl"
    subprocess.run(
        ["cargo", "run", "--release", "--locked", "--quiet", "-p", "baselines", "--example", "rollout", "--",
         "--scenario", "paper", "--policy", policy, "--seeds", ",".join(map(str, SEEDS)), "--out", str(out)],
        cwd=ROOT, check=True, capture_output=True, text=True,
    )
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    return {s: [r for r in rows if r["seed"] == s] for s in SEEDS}


def assert_decision_equal(row, info, reward):
    assert info["time"] == row["t"]
    assert info["rho"] == row["action"]["rho"] and info["radius"] == row["action"]["radius"]
    assert info["map"].tolist() == row["map"]
    assert info["truth"].tolist() == row["truth"]
    assert info["estimate_error"] == row["error"]
    assert reward == row["reward"]
    xi = info["xi_true"]
    assert (row["xi_true"] is None and not np.isfinite(xi)) or xi == row["xi_true"]


@pytest.mark.parametrize("spec", ["planner", "fixed:30,10"])
def test_single_env_equals_the_rust_rollout(spec, tmp_path):
    expected = rust_rollout(spec, tmp_path)
    for seed in SEEDS:
        env = gym.make("vortex_gym/VortexSamplingPaper-v0")
        policy = ObservabilityPlanner(env) if spec == "planner" else FixedPolicy(env, 30.0, 10.0)
        obs, _ = env.reset(seed=seed)
        for row in expected[seed]:
            action, _ = policy.predict(obs)
            obs, reward, terminated, _, info = env.step(action)
            assert_decision_equal(row, info, reward)
        assert terminated


def test_vector_env_and_sb3_adapter_equal_the_rust_rollout(tmp_path):
    from vortex_gym.sb3 import VortexVecEnv

    expected = rust_rollout("planner", tmp_path)
    n = len(SEEDS)
    venv = gym.make_vec("vortex_gym/VortexSamplingPaper-v0", n, vectorization_mode="vector_entry_point")
    planner = ObservabilityPlanner(venv)
    obs, _ = venv.reset(seed=SEEDS[0])
    for t in range(8):
        actions, _ = planner.predict(obs)
        obs, rewards, _, _, infos = venv.step(actions)
        for i, seed in enumerate(SEEDS):
            row = expected[seed][t]
            info = {k: infos[k][i] for k in ("time", "rho", "radius", "map", "truth", "estimate_error", "xi_true")}
            assert_decision_equal(row, info, rewards[i])
    sb3_env = VortexVecEnv(num_envs=n, scenario="paper")
    sb3_env.seed(SEEDS[0])
    planner = ObservabilityPlanner(sb3_env)
    obs = sb3_env.reset()
    for t in range(8):
        actions, _ = planner.predict(obs)
        obs, rewards, dones, infos = sb3_env.step(actions)
        for i, seed in enumerate(SEEDS):
            row = expected[seed][t]
            assert infos[i]["rho"] == row["action"]["rho"]
            assert infos[i]["estimate_error"] == row["error"]
            assert rewards[i] == np.float32(row["reward"])
            assert dones[i] == (t == 7)
