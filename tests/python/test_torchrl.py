"""torchrl drives the registered env through its Gymnasium wrapper: the specs it derives
from our spaces hold for real rollouts (``check_env_specs``), and its rollouts are ours."""

import numpy as np
import torch
from torchrl.envs import GymEnv
from torchrl.envs.utils import check_env_specs

import vortex_gym
from conftest import cheap

#: A cheap mission: 8³ grid, 1 s decisions, 4 decisions per episode.
CHEAP = cheap(1.0, 4.0)


def test_torchrl_gym_env_builds_and_passes_check_env_specs():
    env = GymEnv("vortex_gym/VortexSamplingPaper-v0", **CHEAP)
    # The kwargs reach our config through torchrl and gymnasium.make.
    assert env._env.unwrapped.config["t_final"] == 4.0
    assert env.observation_spec["observation"].shape == (13 + 4 * 5,)
    assert env.action_spec.shape == (2,)
    check_env_specs(env, seed=0)  # raises AssertionError on any mismatch


def test_torchrl_rollout_equals_a_direct_rollout():
    env = GymEnv("vortex_gym/VortexSamplingPaper-v0", **CHEAP)
    env.set_seed(3)
    actions = torch.tensor([[0.1, -0.2], [0.5, 0.5], [-0.9, 0.0], [0.0, 1.0]])
    it = iter(actions)

    def policy(td):
        td["action"] = next(it).to(env.action_spec.dtype)
        return td

    td = env.rollout(10, policy=policy)
    assert td.batch_size == (4,)
    done = td["next", "done"].squeeze(-1)
    assert done.tolist() == [False, False, False, True]
    # The same episode stepped directly: same observations and rewards.
    direct = vortex_gym.VortexSamplingEnv(**CHEAP)
    direct.reset(seed=3)  # what torchrl's set_seed does; its rollout then resets without a seed
    obs, _ = direct.reset()
    np.testing.assert_array_equal(td["observation"][0].numpy(), obs)
    for k, a in enumerate(actions.numpy()):
        obs, reward, *_ = direct.step(a)
        np.testing.assert_array_equal(td["next", "observation"][k].numpy(), obs)
        assert td["next", "reward"][k].item() == np.float32(reward)
