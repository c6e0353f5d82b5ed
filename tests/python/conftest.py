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


def cheap(t_opt, t_final, n=8, **extra):
    """Config overrides of a cheap mission: an ``n``³ grid over the default prior box,
    decisions of ``t_opt`` seconds, ``t_final`` seconds in all, plus ``extra``."""
    axes = [
        {"lower": 2.0, "upper": 100.0, "n": n},
        {"lower": 0.02, "upper": 1.0, "n": n},
        {"lower": 0.02, "upper": 1.0, "n": n},
    ]
    return {"t_opt": t_opt, "t_final": t_final, "filter": {"grid": {"axes": axes}}, **extra}
