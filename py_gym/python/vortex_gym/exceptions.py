"""The exception tree of vortex_gym.

Every error raised by the package is a :class:`VortexGymError`, and each class is also the
Python built-in exception a caller would expect, so generic handlers keep working::

    VortexGymError(Exception)
    ├── ConfigError(VortexGymError, ValueError)
    │   ├── UnknownArgumentError(ConfigError, TypeError)
    │   └── ConfigFileError(ConfigError, OSError)
    ├── ActionError(VortexGymError, ValueError)
    ├── EpisodeError(VortexGymError, gymnasium.error.ResetNeeded)
    ├── NumericalError(VortexGymError, RuntimeError)
    └── ServerError(VortexGymError, ConnectionError)

The classes are defined here, in Python; the Rust core (``vortex_gym._core``) raises these
very classes (one table in ``py_gym/src/error.rs`` maps every ``env_core::Error`` variant)
and re-exports them, so ``vortex_gym._core.ConfigError is vortex_gym.ConfigError``.
"""

from __future__ import annotations

from gymnasium.error import ResetNeeded

__all__ = [
    "VortexGymError",
    "ConfigError",
    "UnknownArgumentError",
    "ConfigFileError",
    "ActionError",
    "EpisodeError",
    "NumericalError",
    "ServerError",
]


class VortexGymError(Exception):
    """Root of every error raised by vortex_gym.

    Raised directly only for internal errors (a panic in the Rust core, a bug to report)
    and for misuse of helpers that fits none of the subclasses.
    """


class ConfigError(VortexGymError, ValueError):
    """An invalid configuration value or an unknown key.

    The message names the field (its dotted path, e.g. ``dynamics.dt``) and the allowed
    range or set.
    """


class UnknownArgumentError(ConfigError, TypeError):
    """A keyword argument that is neither a field of the config nor an argument of the
    constructor, worded like Python's own ``TypeError``:
    ``VortexSamplingEnv.__init__() got an unexpected keyword argument 'frameskip'``.
    """


class ConfigFileError(ConfigError, OSError):
    """A config file that cannot be read.

    Parameters
    ----------
    message : str
        The full message (names the path and the operating system's reason).
    filename : str, optional
        The path given; available as :attr:`filename` like any ``OSError``.
    """

    def __init__(self, message: str, filename: str | None = None) -> None:
        super().__init__(message)
        self.filename = filename

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""

    def __reduce__(self):  # keeps `filename` through pickling (e.g. multiprocessing)
        return (type(self), (str(self), self.filename))


class ActionError(VortexGymError, ValueError):
    """An action that is not a finite array of the action space's shape.

    The message names the component (and the env of a batch). The env's state is unchanged.
    """


class EpisodeError(VortexGymError, ResetNeeded):
    """The env must be reset before it can step: the episode has ended, was never started,
    or a failure in the middle of a segment left the env needing a reset.
    """


class NumericalError(VortexGymError, RuntimeError):
    """A numerical failure at run time, e.g. a non-finite observability gramian or a
    posterior that underflowed. The message names the quantity.
    """


class ServerError(VortexGymError, ConnectionError):
    """A remote environment server failed or is unreachable."""
