"""stable-baselines3: PPO trains on the adapter (parameters move, the step count is exact),
and evaluate_policy runs the trained model and the baselines through the same call with
returns equal to a hand-written rollout on the same seeds. (Whether PPO *learns* is checked
elsewhere: here only that training ran and evaluation measures what it claims.)"""

import numpy as np
import pytest
import torch

sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor  # noqa: E402

from vortex_gym.sb3 import VortexVecEnv  # noqa: E402


def manual_returns(policy, venv, seed):
    """One episode per env from ``venv.seed(seed)``, acting with ``policy.predict``
    (deterministic): the per-env sums of rewards, in env order."""
    venv.seed(seed)
    obs = venv.reset()
    returns = np.zeros(venv.num_envs)
    finished = np.zeros(venv.num_envs, dtype=bool)
    for _ in range(100):
        actions, _ = policy.predict(obs, deterministic=True)
        obs, rewards, dones, _ = venv.step(actions)
        returns += np.where(finished, 0.0, rewards)
        finished |= dones
        if finished.all():
            return returns.tolist()
    raise AssertionError("episodes did not end")


def test_ppo_trains_and_evaluate_policy_runs():
    venv = VecMonitor(VortexVecEnv(num_envs=4, scenario="random"))
    venv.seed(0)
    # 512 steps per env × 4 envs = one rollout of 2048 transitions, then one update.
    model = PPO("MlpPolicy", venv, n_steps=512, batch_size=256, n_epochs=2, seed=0, device="cpu", verbose=0)
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    model.learn(total_timesteps=2048)
    assert model.num_timesteps == 2048
    after = model.policy.state_dict()
    changed = [k for k in before if not torch.equal(before[k], after[k])]
    assert changed, "the update did not change any parameter"
    assert any("action_net" in k for k in changed) and any("value_net" in k for k in changed), changed
    # 2048 / 8 = 256 episodes of 8 decisions ended while training, monitored (SB3 keeps the last 100).
    assert len(model.ep_info_buffer) == min(model.ep_info_buffer.maxlen, 2048 // 8)
    assert all(ep["l"] == 8 for ep in model.ep_info_buffer)

    venv.seed(5)
    episode_returns, lengths = evaluate_policy(model, venv, n_eval_episodes=4, deterministic=True, return_episode_rewards=True)
    assert lengths == [8, 8, 8, 8]
    venv.seed(5)
    mean, std = evaluate_policy(model, venv, n_eval_episodes=4, deterministic=True)
    assert mean == np.mean(episode_returns) and std == np.std(episode_returns)
    assert episode_returns == pytest.approx(manual_returns(model, venv, 5), rel=1e-6)


def test_evaluate_policy_returns_of_the_baselines_equal_a_manual_rollout():
    from vortex_gym.baselines import FixedPolicy, ObservabilityPlanner, RandomPolicy

    venv = VecMonitor(VortexVecEnv(num_envs=2, scenario="paper"))
    makers = {
        "planner": lambda: ObservabilityPlanner(venv),
        "fixed": lambda: FixedPolicy(venv, 30.0, 10.0),
        "random": lambda: RandomPolicy(venv, seed=3),
    }
    results = {}
    for name, make in makers.items():
        venv.seed(0)
        returns, lengths = evaluate_policy(make(), venv, n_eval_episodes=2, deterministic=True, return_episode_rewards=True)
        assert lengths == [8, 8], name
        assert returns == pytest.approx(manual_returns(make(), venv, 0), rel=1e-6), name
        results[name] = tuple(returns)
    assert len(set(results.values())) == 3, results


def test_planner_settings_are_validated():
    import vortex_gym
    from vortex_gym.baselines import ObservabilityPlanner

    venv = VortexVecEnv(num_envs=1)
    with pytest.raises(vortex_gym.ConfigError, match="metric"):
        ObservabilityPlanner(venv, metric="entropy")
    with pytest.raises(vortex_gym.ConfigError, match="unknown field `rhos`"):
        ObservabilityPlanner(venv, rhos=[1.0])
    with pytest.raises(vortex_gym.UnknownArgumentError, match=r"^VortexVecEnv\.__init__\(\) got an unexpected keyword argument 'frameskip'$"):
        VortexVecEnv(num_envs=1, frameskip=4)


def test_posterior_policies_run_through_evaluate_policy_and_validate_their_settings():
    """The classical policies that read the posterior have SB3's predict signature (one
    episode per env through evaluate_policy, a single env too), act inside the action space,
    and refuse bad settings with errors that name the field."""
    import gymnasium as gym

    import vortex_gym
    from conftest import cheap
    from vortex_gym.baselines import (
        AveragedPlanner,
        BayesTablePolicy,
        CertaintyEquivalentPolicy,
        InformationGainPolicy,
        formation_tables,
    )

    assert formation_tables() == ["adaptive", "hard", "random"]
    kw = cheap(10.0, 20.0, n=8)
    venv = VecMonitor(VortexVecEnv(num_envs=2, scenario="adaptive", **kw))
    makers = {
        "ce:adaptive": lambda: CertaintyEquivalentPolicy(venv, "adaptive"),
        "bayes:hard": lambda: BayesTablePolicy(venv, "hard"),
        "eig:2": lambda: InformationGainPolicy(venv, draws=2),
        "planner_avg:1": lambda: AveragedPlanner(venv, draws=1),
    }
    for name, make in makers.items():
        policy = make()
        assert policy.name == name
        venv.seed(0)
        returns, lengths = evaluate_policy(policy, venv, n_eval_episodes=2, return_episode_rewards=True)
        assert lengths == [2, 2] and np.all(np.isfinite(returns)), name
    env = gym.make("vortex_gym/VortexSamplingAdaptive-v0", **kw)
    obs, _ = env.reset(seed=1)
    action, _ = CertaintyEquivalentPolicy(env, "adaptive").predict(obs)
    assert env.action_space.contains(action)
    with pytest.raises(vortex_gym.ConfigError, match="`table` = 'paper'.*adaptive"):
        CertaintyEquivalentPolicy(env, "paper")
    with pytest.raises(vortex_gym.ConfigError, match="`draws` = 0"):
        InformationGainPolicy(env, draws=0)
    with pytest.raises(vortex_gym.ConfigError, match="`draws`"):
        AveragedPlanner(env, draws=1.5)
    env.close()
