"""Python equals Rust: the same seed gives the same decisions through the Python env, the
native vector env and the SB3 adapter as through the Rust rollout example, bit for bit.

The Rust side is read from golden rollouts committed under ``tests/python/fixtures/``
(so this suite needs no Rust toolchain); ``make fixtures`` regenerates them with the Rust
``rollout`` example. A key is compared only when the fixture row has it (and, for
``xi_true``, a non-null value and the info carries it), so optional fields can come and go.
"""

import json
import pathlib

import gymnasium as gym
import numpy as np
import pytest

from vortex_gym.baselines import FixedPolicy, ObservabilityPlanner

FIXTURES = pathlib.Path(__file__).resolve().parent / "fixtures"
SEEDS = (0, 1)
#: Policy spec of the rollout example -> fixture file (written by `make fixtures`).
FILES = {"planner": "rollout_paper_planner.jsonl", "fixed:30,10": "rollout_paper_fixed_30_10.jsonl"}


def rust_rollout(spec):
    rows = [json.loads(line) for line in (FIXTURES / FILES[spec]).read_text().splitlines() if line.strip()]
    by_seed = {s: [r for r in rows if r["seed"] == s and r.get("episode", 0) == 0] for s in SEEDS}
    for seed, seq in by_seed.items():
        assert len(seq) == 8, f"fixture {FILES[spec]}: seed {seed} has {len(seq)} decisions, 8 expected"
    return by_seed


def assert_decision_equal(row, info, reward):
    """Every key of ``row`` that the info can carry equals it exactly."""
    assert info["time"] == row["t"]
    if "action" in row:
        assert info["rho"] == row["action"]["rho"] and info["radius"] == row["action"]["radius"]
    for key, name in (("map", "map"), ("truth", "truth")):
        if key in row:
            assert np.asarray(info[name]).tolist() == row[key], key
    if "error" in row:
        assert info["estimate_error"] == row["error"]
    if "reward" in row:
        assert reward == row["reward"]
    if row.get("xi_true") is not None and "xi_true" in info:
        assert info["xi_true"] == row["xi_true"]


def test_fixtures_are_present_and_well_formed():
    for spec in FILES:
        rows = rust_rollout(spec)
        for seq in rows.values():
            assert [r["t"] for r in seq] == [50.0 * (k + 1) for k in range(8)]
            assert all(r["policy"] for r in seq)


@pytest.mark.parametrize("spec", list(FILES))
def test_single_env_equals_the_rust_rollout(spec):
    expected = rust_rollout(spec)
    for seed in SEEDS:
        env = gym.make("vortex_gym/VortexSamplingPaper-v0")
        policy = ObservabilityPlanner(env) if spec == "planner" else FixedPolicy(env, 30.0, 10.0)
        obs, _ = env.reset(seed=seed)
        for row in expected[seed]:
            action, _ = policy.predict(obs)
            obs, reward, terminated, _, info = env.step(action)
            assert_decision_equal(row, info, reward)
        assert terminated


def test_vector_env_and_sb3_adapter_equal_the_rust_rollout():
    from vortex_gym.sb3 import VortexVecEnv

    expected = rust_rollout("planner")
    n = len(SEEDS)
    venv = gym.make_vec("vortex_gym/VortexSamplingPaper-v0", n, vectorization_mode="vector_entry_point")
    planner = ObservabilityPlanner(venv)
    obs, _ = venv.reset(seed=SEEDS[0])
    for t in range(8):
        actions, _ = planner.predict(obs)
        obs, rewards, _, _, infos = venv.step(actions)
        for i, seed in enumerate(SEEDS):
            row = expected[seed][t]
            keys = ("time", "rho", "radius", "map", "truth", "estimate_error", "xi_true")
            info = {k: infos[k][i] for k in keys if k in infos}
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
