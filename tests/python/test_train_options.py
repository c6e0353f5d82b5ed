"""``vortex-gym-train`` with every algorithm × observation option (and the turn option): each
trains a few hundred decisions on a cheap configuration, saves, loads back through
``AgentPolicy.load`` (which rebuilds matching envs from run.json) and evaluates on held-out
seeds — a recurrent agent carrying its LSTM state through the episode."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")

from conftest import cheap  # noqa: E402
from vortex_gym.train import AgentPolicy, make_env, mission_mean_errors, parse_args, policy_name, train  # noqa: E402

KW = cheap(25.0, 50.0, n=6, n_vehicles=2)  # 2 decisions per episode, a 6³ grid
HELD_OUT = [7000, 7001]


@pytest.mark.parametrize(
    "algo,observation,turn",
    [
        ("ppo", "vector", "agent"),
        ("ppo", "dict", "fixed"),
        ("sac", "vector", "fixed"),
        ("sac", "dict", "agent"),
        ("recurrent_ppo", "vector", "fixed"),
        ("recurrent_ppo", "dict", "agent"),
    ],
)
def test_each_algo_and_option_trains_saves_and_loads(tmp_path, algo, observation, turn):
    out = tmp_path / algo
    argv = ["--algo", algo, "--scenario", "random", "--total-timesteps", "256", "--num-envs", "2", "--n-steps", "32",
            "--batch-size", "32", "--net", "16", "--lstm-hidden", "16", "--eval-freq", "128", "--eval-episodes", "2",
            "--checkpoint-freq", "0", "--seed", "0", "--out", str(out), "--env-kwargs", json.dumps(KW),
            "--observation", observation, "--turn", turn, "--no-progress"]  # fmt: skip
    args = parse_args(argv)
    if algo == "sac":
        args.total_timesteps = 1100  # SAC learns from decision 1000 on (the trainer's default)
    record = train(args, argv)
    assert record["settings"]["observation"] == observation and record["settings"]["turn"] == turn
    assert record["final_eval_mission_mean_error"] is not None and record["eval_curve"]
    assert (out / "model.zip").exists() and (out / "best_model.zip").exists()

    agent = AgentPolicy.load(out)
    assert agent.model.policy.__class__.__name__ == {
        "MlpPolicy": {"ppo": "ActorCriticPolicy", "sac": "SACPolicy"}.get(algo, "RecurrentActorCriticPolicy"),
        "MultiInputPolicy": {"ppo": "MultiInputActorCriticPolicy", "sac": "MultiInputPolicy"}.get(algo),
        "MlpLstmPolicy": "RecurrentActorCriticPolicy",
        "MultiInputLstmPolicy": "RecurrentMultiInputActorCriticPolicy",
    }[policy_name(algo, observation)]
    expected = {**({"observation": "dict"} if observation == "dict" else {}),
                **({"action": {"turn": "agent"}} if turn == "agent" else {})}  # fmt: skip
    assert agent.env_kwargs == expected
    ev = make_env("random", len(HELD_OUT), "estimate_error", **KW, **agent.env_kwargs)
    assert ev.action_space.shape == ((3,) if turn == "agent" else (2,))
    errors = mission_mean_errors(agent, ev, HELD_OUT)
    assert errors.shape == (2,) and np.all(np.isfinite(errors))
    # Deterministic: the same agent on the same seeds gives the same errors (the LSTM state
    # restarts with every episode).
    np.testing.assert_array_equal(errors, mission_mean_errors(AgentPolicy.load(out), ev, HELD_OUT))
    if algo == "recurrent_ppo":
        obs = ev.reset()
        _, state = agent.predict(obs, state=None, episode_start=np.ones(2, dtype=bool))
        assert state is not None and state[0].shape[-1] == 16  # the LSTM state is carried


def test_benchmark_runs_a_recurrent_dict_turn_agent(tmp_path):
    """benchmark_policies.py builds envs with the agent's spaces (from its run.json) and
    carries the LSTM state: an agent trained with every option runs end to end."""
    import importlib.util
    from pathlib import Path

    models = tmp_path / "models"
    argv = ["--algo", "recurrent_ppo", "--scenario", "random", "--total-timesteps", "128", "--num-envs", "2",
            "--n-steps", "32", "--batch-size", "32", "--net", "16", "--lstm-hidden", "16", "--eval-freq", "128",
            "--eval-episodes", "2", "--checkpoint-freq", "0", "--out", str(models / "rppo"), "--env-kwargs", json.dumps(KW),
            "--observation", "dict", "--turn", "agent", "--no-progress"]  # fmt: skip
    train(parse_args(argv), argv)
    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "bench.json"
    spec = importlib.util.spec_from_file_location("benchmark_policies", root / "examples" / "benchmark_policies.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)  # in this process: no second torch import
    bench.main(["--scenarios", "random", "--seeds", "2", "--policies", "random:0", "--models", str(models),
                "--env-kwargs", json.dumps(KW), "--out", str(out)])  # fmt: skip
    doc = json.loads(out.read_text())
    for name in ("agent:rppo", "agent_best:rppo"):
        r = doc["random"][name]
        assert len(r["mean_error"]) == 2 and np.all(np.isfinite(r["mean_error"]))


def test_wall_cap_stops_training_and_is_recorded(tmp_path):
    argv = ["--algo", "ppo", "--scenario", "random", "--total-timesteps", "100000", "--num-envs", "2", "--n-steps", "32",
            "--batch-size", "32", "--net", "16", "--eval-freq", "0", "--checkpoint-freq", "0", "--max-wall-s", "0.5",
            "--out", str(tmp_path / "capped"), "--env-kwargs", json.dumps(KW), "--no-progress"]  # fmt: skip
    record = train(parse_args(argv), argv)
    b = record["budget"]
    assert b["stopped_by_wall_cap"] and 0 < b["trained_timesteps"] < 100_000 and b["max_wall_s"] == 0.5
    assert (tmp_path / "capped" / "model.zip").exists()


def test_warm_start_clones_the_classical_policy_before_rl(tmp_path):
    """``--warm-start SPEC``: the policy net is fitted to the classical policy's actions
    before PPO; after it (and a single PPO update) the agent flies nearly the teacher's
    actions on held-out states, an untrained net does not, and run.json records the
    cloning."""
    from stable_baselines3 import PPO
    from vortex_gym.baselines import CertaintyEquivalentPolicy

    kw = cheap(25.0, 100.0, n=8)
    out = tmp_path / "bc"
    argv = ["--algo", "ppo", "--scenario", "adaptive", "--total-timesteps", "1", "--num-envs", "4", "--n-steps", "8",
            "--batch-size", "32", "--eval-freq", "0", "--checkpoint-freq", "0", "--seed", "0", "--out", str(out),
            "--env-kwargs", json.dumps(kw), "--warm-start", "ce:adaptive", "--warm-start-episodes", "200",
            "--warm-start-epochs", "200", "--no-progress"]  # fmt: skip
    args = parse_args(argv)
    # RL barely runs: one rollout of 4 × 8 decisions and one PPO update, then learn() stops.
    record = train(args, argv)
    ws = record["warm_start"]
    assert ws["policy"] == "ce:adaptive" and ws["episodes"] >= 200 and ws["final_nll"] < ws["first_nll"]
    ev = make_env("adaptive", 8, "estimate_error", **kw)
    teacher = CertaintyEquivalentPolicy(ev, "adaptive")
    agent = AgentPolicy.load(out)
    ev.seed(9000)
    obs = ev.reset()
    untrained = AgentPolicy(PPO("MlpPolicy", ev, seed=0, device="cpu", policy_kwargs={"net_arch": [64, 64]}))
    gaps, untrained_gaps = [], []
    for _ in range(4):
        a, _ = teacher.predict(obs)
        gaps.append(np.abs(a - agent.predict(obs)[0]).mean())
        untrained_gaps.append(np.abs(a - untrained.predict(obs)[0]).mean())
        obs, *_ = ev.step(a)
    assert np.mean(gaps) < 0.25 < np.mean(untrained_gaps), (gaps, untrained_gaps)
    with pytest.raises(SystemExit):
        parse_args(argv + ["--algo", "sac"])
