"""The exception tree: every class is a VortexGymError and the matching built-in, the Rust
core raises these very classes, and each raise path that exists today raises its class."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded

import vortex_gym
from vortex_gym import _core, exceptions

TREE = [
    ("ConfigError", (ValueError,)),
    ("UnknownArgumentError", (vortex_gym.ConfigError, ValueError, TypeError)),
    ("ConfigFileError", (vortex_gym.ConfigError, ValueError, OSError)),
    ("ActionError", (ValueError,)),
    ("EpisodeError", (ResetNeeded,)),
    ("NumericalError", (RuntimeError,)),
    ("ServerError", (ConnectionError, OSError)),
]


@pytest.mark.parametrize("name, bases", TREE)
def test_each_class_is_a_vortex_gym_error_and_its_builtin(name, bases):
    cls = getattr(vortex_gym, name)
    assert issubclass(cls, vortex_gym.VortexGymError)
    for base in bases:
        assert issubclass(cls, base), (name, base)
    # One class, whichever module it is reached through; documented.
    assert getattr(_core, name) is cls is getattr(exceptions, name)
    assert cls.__doc__ and cls.__doc__.strip()


def test_classes_that_must_stay_apart():
    assert not issubclass(vortex_gym.ActionError, vortex_gym.ConfigError)
    assert not issubclass(vortex_gym.ConfigError, TypeError)
    assert not issubclass(vortex_gym.NumericalError, ValueError)
    assert not issubclass(vortex_gym.EpisodeError, ValueError)


def test_bad_config_value_from_rust_is_a_value_error():
    with pytest.raises(ValueError, match="n_vehicles") as err:
        vortex_gym.VortexSamplingEnv(n_vehicles=0)
    assert type(err.value) is vortex_gym.ConfigError
    # Parse errors of nested keys (serde) too.
    with pytest.raises(ValueError, match="unknown field `dtt`"):
        vortex_gym.VortexSamplingEnv(dynamics={"dtt": 0.1})


def test_nan_action_is_a_value_error():
    env = vortex_gym.VortexSamplingEnv(t_final=50.0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="component 0 = NaN") as err:
        env.step(np.array([np.nan, 0.0]))
    assert type(err.value) is vortex_gym.ActionError
    # Shape errors raised by the Rust core directly (bypassing the Python check).
    with pytest.raises(vortex_gym.ActionError, match=r"shape \(3,\)"):
        env.core.step(np.zeros(3))


def test_step_after_the_end_is_reset_needed():
    env = vortex_gym.VortexSamplingEnv(t_final=50.0)
    with pytest.raises(ResetNeeded, match="reset"):
        env.step([0.0, 0.0])
    env.reset(seed=0)
    *_, term, _, _ = env.step([0.0, 0.0])
    assert term
    with pytest.raises(ResetNeeded) as err:
        env.step([0.0, 0.0])
    assert type(err.value) is vortex_gym.EpisodeError


def test_missing_config_file_is_an_os_error_with_the_path(tmp_path):
    path = str(tmp_path / "missing.toml")
    with pytest.raises(OSError) as err:
        gym.make("vortex_gym/VortexSampling-v0", config=path)
    e = err.value
    assert type(e) is vortex_gym.ConfigFileError
    assert isinstance(e, vortex_gym.ConfigError)
    assert e.filename == path
    assert path in str(e) and "cannot read config file" in str(e)
    copy = pickle.loads(pickle.dumps(e))
    assert (type(copy), str(copy), copy.filename) == (type(e), str(e), path)


def test_unparsable_config_file_is_a_config_error_not_an_os_error(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("n_vehicles = [\n")
    with pytest.raises(vortex_gym.ConfigError, match="TOML") as err:
        vortex_gym.VortexSamplingEnv(config=str(path))
    assert not isinstance(err.value, OSError)


def test_unknown_keyword_argument_is_a_type_error_worded_like_python():
    with pytest.raises(TypeError) as err:
        vortex_gym.VortexSamplingEnv(frameskip=4)
    assert type(err.value) is vortex_gym.UnknownArgumentError
    assert str(err.value) == "VortexSamplingEnv.__init__() got an unexpected keyword argument 'frameskip'"
    # gym.make re-raises a creator's TypeError as the same class with its id appended.
    with pytest.raises(vortex_gym.UnknownArgumentError) as err:
        gym.make("vortex_gym/VortexSamplingPaper-v0", frameskip=4)
    assert str(err.value).startswith("VortexSamplingEnv.__init__() got an unexpected keyword argument 'frameskip'")
    with pytest.raises(vortex_gym.UnknownArgumentError) as err:
        vortex_gym.VortexVectorEnv(2, frameskip=4)
    assert str(err.value) == "VortexVectorEnv.__init__() got an unexpected keyword argument 'frameskip'"


def test_allowed_keywords_are_the_rust_config_fields():
    from vortex_gym.envs import PYTHON_ARGUMENTS, config_fields

    fields = config_fields()
    assert fields == set(vortex_gym.VortexSamplingEnv().config)
    assert {"n_vehicles", "t_opt", "t_final", "reward", "dynamics", "filter"} <= fields
    assert not fields & PYTHON_ARGUMENTS
    # Every config field is accepted as a keyword (with its own default value).
    defaults = vortex_gym.VortexSamplingEnv().config
    env = vortex_gym.VortexSamplingEnv(**defaults)
    assert env.config == defaults
