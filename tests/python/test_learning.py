"""Learning that can fail: a short PPO run on a cheap configuration, with fixed seeds, must
beat the untrained policy and the random policy on held-out seeds by a stated margin; and the
benchmark script runs end to end on a tiny budget.

The configuration (2 vehicles, σ = 0.3, a 12³ grid, 4 decisions of 10 s, truth drawn per
episode) widens the ρ bound to [0, 300] so the untrained policy (actions near 0: ρ ≈ 150, far
outside the vortex) samples badly; the agent must learn to fly closer. CPU torch with one
thread and fixed seeds is deterministic, so the outcome is reproducible here; the margin
(10 %) leaves room for other torch builds.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402

from conftest import cheap  # noqa: E402
from vortex_gym.baselines import RandomPolicy  # noqa: E402
from vortex_gym.train import AgentPolicy, make_env, mission_mean_errors, parse_args, train  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
KW = cheap(10.0, 40.0, n=12, n_vehicles=2, action={"rho": [0.0, 300.0], "radius": [5.0, 40.0]})
KW["filter"]["sigma"] = [0.3, 0.3]
HELD_OUT = list(range(5000, 5016))
MARGIN = 0.9


def test_short_ppo_beats_the_untrained_and_the_random_policy(tmp_path):
    argv = ["--scenario", "random", "--total-timesteps", "8192", "--num-envs", "4", "--eval-freq", "0",
            "--checkpoint-freq", "0", "--seed", "0", "--out", str(tmp_path / "ppo"), "--env-kwargs", json.dumps(KW),
            "--no-progress"]  # fmt: skip
    record = train(parse_args(argv), argv)
    assert record["budget"]["total_timesteps"] == 8192
    ev = make_env("random", len(HELD_OUT), "estimate_error", **KW)
    trained = mission_mean_errors(AgentPolicy.load(tmp_path / "ppo"), ev, HELD_OUT).mean()
    untrained_model = PPO("MlpPolicy", ev, seed=0, device="cpu", policy_kwargs={"net_arch": [64, 64]})
    untrained = mission_mean_errors(AgentPolicy(untrained_model), ev, HELD_OUT).mean()
    random = mission_mean_errors(RandomPolicy(ev, 1), ev, HELD_OUT).mean()
    print(f"held-out mission-mean error: trained {trained:.4f}, untrained {untrained:.4f}, random {random:.4f}")
    assert trained < MARGIN * untrained, (trained, untrained)
    assert trained < MARGIN * random, (trained, random)
    run = json.loads((tmp_path / "ppo" / "run.json").read_text())
    assert run["command"].startswith("vortex-gym-train ") and run["settings"]["algo"] == "ppo"


def test_benchmark_script_runs_end_to_end_on_a_tiny_budget(tmp_path):
    out = tmp_path / "bench.json"
    cmd = [sys.executable, str(ROOT / "examples" / "benchmark_policies.py"), "--scenarios", "paper,random",
           "--seeds", "3", "--policies", "planner,hysteresis:1,fixed:30,10,random:0", "--models", str(tmp_path / "none"),
           "--env-kwargs", json.dumps(cheap(10.0, 30.0, n=10)), "--out", str(out)]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=300)
    doc = json.loads(out.read_text())
    for scenario in ("paper", "random"):
        for policy in ("planner", "hysteresis:1", "fixed:30,10", "random:0"):
            r = doc[scenario][policy]
            assert len(r["final_error"]) == len(r["mean_error"]) == len(r["time_to_5pct"]) == 3
            assert np.all(np.isfinite(r["mean_error"]))
        s = doc["summary"][scenario]["fixed:30,10"]["mean_error_vs_planner"]
        assert s["wins"] + s["ties"] + s["losses"] == 3 and 0.0 <= s["p_improvement"] <= 1.0
    assert out.with_suffix(".png").stat().st_size > 10_000 and "| planner |" in out.with_suffix(".md").read_text()


def test_benchmark_oracle_row_replays_the_scenario_studys_oracle(tmp_path):
    """`--oracle`: the benchmark flies, per seed, the formation the Rust scenario study's
    oracle chose, and its mission-mean errors equal the study's (the same episodes through
    the Python vector env); a study on other seeds is refused."""
    kwargs = cheap(10.0, 40.0, n=8)
    study = tmp_path / "study.json"
    cargo = ["cargo", "run", "--release", "--locked", "--quiet", "-p", "baselines", "--example", "scenario_study", "--"]
    args = ["--scenario", "adaptive", "--overrides", json.dumps(kwargs), "--seeds", "2000000..2000003",
            "--rho-grid", "0:80:40", "--radius-grid", "5,10", "--oracle-seeds", "2", "--no-planner", "--out", str(study)]  # fmt: skip
    subprocess.run(cargo + args, check=True, capture_output=True, text=True, timeout=600, cwd=ROOT)
    out = tmp_path / "bench.json"
    cmd = [sys.executable, str(ROOT / "examples" / "benchmark_policies.py"), "--scenarios", "adaptive", "--seeds", "3",
           "--policies", "fixed:0,5", "--models", str(tmp_path / "none"), "--env-kwargs", json.dumps(kwargs),
           "--oracle", f"adaptive={study}", "--out", str(out)]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=300)
    row = json.loads(out.read_text())["adaptive"]["oracle:2 (diagnostic)"]
    np.testing.assert_allclose(row["mean_error"], json.loads(study.read_text())["oracle_mission_mean"], rtol=0, atol=1e-12)
    bad = subprocess.run(cmd[:-4] + ["--seeds", "2", "--oracle", f"adaptive={study}", "--out", str(out)],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert bad.returncode != 0 and "must be of scenario 'adaptive' on seeds" in bad.stderr


def test_benchmark_flies_the_posterior_policies_selects_an_agent_and_writes_the_summary(tmp_path):
    """The classical rows that read the posterior (``ce``, ``bayes``, ``eig``,
    ``planner_avg``) fly in the benchmark; the agent is selected on the validation seeds
    before the benchmark's; the summary names the strongest classical row and the selected
    agent."""
    import shutil

    models = tmp_path / "models"
    shutil.copytree(ROOT / "models" / "ppo_adaptive_0", models / "ppo_adaptive_0")
    out, summary = tmp_path / "bench.json", tmp_path / "summary.json"
    cmd = [sys.executable, str(ROOT / "examples" / "benchmark_policies.py"), "--scenarios", "adaptive", "--seeds", "3",
           "--policies", "planner,ce,bayes,eig:2,planner_avg:1,fixed:80,10", "--models", str(models),
           "--validation-seeds", "2", "--summary", str(summary),
           "--env-kwargs", json.dumps(cheap(10.0, 30.0, n=10)), "--out", str(out)]  # fmt: skip
    run = subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=600)
    doc = json.loads(out.read_text())
    rows = doc["adaptive"]
    for name in ("ce:adaptive", "bayes:adaptive", "eig:2", "planner_avg:1", "agent:ppo_adaptive_0"):
        assert np.all(np.isfinite(rows[name]["mean_error"])) and len(rows[name]["mean_error"]) == 3, name
    head = json.loads(summary.read_text())["adaptive"]
    classical = {k: np.mean(r["mean_error"]) for k, r in rows.items() if not k.startswith(("agent", "oracle"))}
    assert head["strongest_classical"]["name"] == min(classical, key=classical.get)
    assert head["selected_agent"]["name"] in ("agent:ppo_adaptive_0", "agent_best:ppo_adaptive_0")
    assert head["selected_agent"]["validation"]["seeds"] == "1500000..1500002"
    assert "selected agent (validation seeds 1500000..1500002)" in run.stderr
    assert "(selected)" in out.with_suffix(".md").read_text()
    # --reuse takes the classical rows of a run with the same sources and env kwargs...
    again = tmp_path / "again.json"
    fast = cmd[: cmd.index("--out")] + ["--reuse", str(out), "--validation-seeds", "0", "--out", str(again)]
    subprocess.run(fast, check=True, capture_output=True, text=True, timeout=600)
    assert json.loads(again.read_text())["adaptive"]["eig:2"] == rows["eig:2"]
    # ...and refuses one written with other env kwargs.
    other = [x if x != json.dumps(cheap(10.0, 30.0, n=10)) else json.dumps(cheap(10.0, 30.0, n=8)) for x in fast]
    bad = subprocess.run(other, capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "other --env-kwargs" in bad.stderr
