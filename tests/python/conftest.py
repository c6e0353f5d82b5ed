"""Shared fixtures of the Python suite."""

import numpy as np
import pytest

import vortex_gym

#: The action flying the paper's formation (ρ = 30, R = 10) under the default bounds.
PAPER_ACTION = np.array([2 * 30 / 80 - 1, 2 * (10 - 5) / 35 - 1], dtype=np.float32)


@pytest.fixture(params=vortex_gym.ENV_IDS)
def env_id(request):
    return request.param


def actions(n, seed=0):
    """A reproducible action sequence covering the whole box and beyond (clipped)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.2, 1.2, size=(n, 2)).astype(np.float32)
