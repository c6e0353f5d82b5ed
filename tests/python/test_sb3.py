"""stable-baselines3: PPO trains on the adapter, evaluate_policy runs the trained model and the
baselines through the same call."""

import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor  # noqa: E402

from vortex_gym.sb3 import VortexVecEnv  # noqa: E402


def test_ppo_learns_2048_steps_on_4_envs_and_evaluates():
    venv = VecMonitor(VortexVecEnv(num_envs=4, scenario="random"))
    venv.seed(0)
    # 512 steps per env × 4 envs = one rollout of 2048 transitions, then one update.
    model = PPO("MlpPolicy", venv, n_steps=512, batch_size=256, n_epochs=2, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=2048)
    assert model.num_timesteps == 2048
    mean, std = evaluate_policy(model, venv, n_eval_episodes=4, deterministic=True)
    assert np.isfinite(mean) and np.isfinite(std)
    # An episode return is a sum of 8 rewards in [-sqrt(3), 0].
    assert -8 * np.sqrt(3) <= mean <= 0.0


def test_evaluate_policy_runs_the_baselines_like_agents():
    from vortex_gym.baselines import FixedPolicy, ObservabilityPlanner, RandomPolicy

    venv = VecMonitor(VortexVecEnv(num_envs=2, scenario="paper"))
    results = {}
    for policy in (ObservabilityPlanner(venv), FixedPolicy(venv, 30.0, 10.0), RandomPolicy(venv, seed=3)):
        venv.seed(0)
        mean, _ = evaluate_policy(policy, venv, n_eval_episodes=2, deterministic=True)
        results[policy.name] = mean
        assert -8 * np.sqrt(3) <= mean <= 0.0
    assert len(set(results.values())) == 3, results


def test_planner_settings_are_validated():
    import vortex_gym
    from vortex_gym.baselines import ObservabilityPlanner

    venv = VortexVecEnv(num_envs=1)
    with pytest.raises(vortex_gym.ConfigError, match="metric"):
        ObservabilityPlanner(venv, metric="entropy")
    with pytest.raises(vortex_gym.ConfigError, match="unknown field `rhos`"):
        ObservabilityPlanner(venv, rhos=[1.0])
