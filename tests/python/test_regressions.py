"""One regression test per bug found in review, named after what broke."""

import gymnasium as gym
import numpy as np
import pytest

import vortex_gym
from vortex_gym import _core
from vortex_gym.baselines import ObservabilityPlanner


def test_fortran_order_buffers_are_rejected_not_scrambled():
    env = vortex_gym.VortexSamplingEnv()
    batch = _core.Batch([env.core.config_json()] * 2, 1, "next_step")
    obs_f = np.zeros((2, 33), dtype=np.float32, order="F")
    with pytest.raises(vortex_gym.ConfigError, match="C-contiguous"):
        batch.reset(obs_f, [0, 1])
    obs = np.zeros((2, 33), dtype=np.float32)
    batch.reset(obs, [0, 1])
    actions_f = np.asfortranarray(np.array([[-1.0, -1.0], [1.0, 1.0]]))
    r, t, u = np.zeros(2), np.zeros(2, dtype=bool), np.zeros(2, dtype=bool)
    with pytest.raises(vortex_gym.ConfigError, match="actions"):
        batch.step(actions_f, obs, r, t, u)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), np.float64("nan")])
def test_non_finite_kwargs_name_their_field(value):
    with pytest.raises(vortex_gym.ConfigError, match=r"`dynamics\.dt`"):
        vortex_gym.VortexSamplingEnv(dynamics={"dt": value})


def test_numpy_kwargs_are_accepted():
    env = vortex_gym.VortexSamplingEnv(n_vehicles=np.int64(3), t_opt=np.float32(50.0), filter={"sigma": np.array([0.1, 0.2])})
    assert env.config["n_vehicles"] == 3 and env.config["filter"]["sigma"] == pytest.approx([0.1, 0.2])
    planner = ObservabilityPlanner(env, rho=np.arange(0.0, 10.0, 2.0))
    env.reset(seed=0)
    planner.predict(env.core.reset(0)[0])
    assert len(planner.last_plan()["rho"]) == 5


@pytest.mark.parametrize("seed", [-1, 2**64, 1.5, "abc", True])
def test_bad_seeds_raise_config_error_naming_seed(seed):
    env = vortex_gym.VortexSamplingEnv()
    with pytest.raises(vortex_gym.ConfigError, match="seed"):
        env.reset(seed=seed)
    venv = vortex_gym.VortexVectorEnv(num_envs=2)
    with pytest.raises(vortex_gym.ConfigError, match="seed"):
        venv.reset(seed=seed)


def test_huge_thread_counts_and_negative_threads_are_config_errors():
    with pytest.raises(vortex_gym.ConfigError, match="threads"):
        vortex_gym.VortexVectorEnv(num_envs=1, threads=-1)
    with pytest.raises(vortex_gym.ConfigError, match="threads"):
        vortex_gym.VortexVectorEnv(num_envs=1, threads=2**40)


@pytest.mark.parametrize("pin", ["yes", "", None, 1])
def test_bad_pin_threads_is_a_config_error_naming_it(pin):
    from vortex_gym.sb3 import VortexVecEnv

    for make in (vortex_gym.VortexVectorEnv, VortexVecEnv):
        with pytest.raises(vortex_gym.ConfigError, match='pin_threads.*allowed "off", "auto" or "on"'):
            make(num_envs=1, pin_threads=pin)


def test_vector_info_masks_are_false_where_values_do_not_exist_yet():
    venv = gym.make_vec(
        "vortex_gym/VortexSampling-v0", 2, vectorization_mode="vector_entry_point", compute_xi_true=True
    )
    _, infos = venv.reset(seed=0)
    assert not infos["_rho"].any() and "xi_true" not in infos
    assert infos["_estimate_error"].all()
    _, _, _, _, infos = venv.step(np.zeros((2, 2)))
    assert infos["_rho"].all() and infos["_xi_true"].all()


def test_sb3_adapter_fills_reset_infos_and_truncation_flags_like_dummy_vec_env():
    from vortex_gym.sb3 import VortexVecEnv

    venv = VortexVecEnv(num_envs=2, t_final=50.0)
    venv.seed(0)
    venv.reset()
    assert all(info["time"] == 0.0 for info in venv.reset_infos)
    _, _, dones, infos = venv.step(np.zeros((2, 2)))
    assert dones.all()
    assert all(info["TimeLimit.truncated"] is False for info in infos)
    assert all(info["time"] == 0.0 for info in venv.reset_infos), "reset info of the new episode"


def test_predict_rejects_an_observation_of_the_wrong_shape():
    env = gym.make("vortex_gym/VortexSamplingPaper-v0")
    planner = ObservabilityPlanner(env)
    obs, _ = env.reset(seed=0)
    with pytest.raises(vortex_gym.VortexGymError, match="observation"):
        planner.predict(np.stack([obs, obs, obs]))


def test_pickled_rendering_env_keeps_recording():
    import pickle

    env = vortex_gym.VortexSamplingEnv(render_mode="rgb_array")
    env.reset(seed=0)
    copy = pickle.loads(pickle.dumps(env))
    copy.reset(seed=1)
    assert copy.core.trajectory() is not None
