"""render(): the paper's four panels as an (H, W, 3) uint8 array."""

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("matplotlib")

from vortex_gym.baselines import ObservabilityPlanner  # noqa: E402


def quadrant_ink(img):
    """Fraction of non-white pixels in each quadrant."""
    h, w, _ = img.shape
    quads = [img[: h // 2, : w // 2], img[: h // 2, w // 2 :], img[h // 2 :, : w // 2], img[h // 2 :, w // 2 :]]
    return [float((q.min(axis=2) < 200).mean()) for q in quads]


def test_render_returns_four_drawn_panels(tmp_path):
    env = gym.make("vortex_gym/VortexSamplingPaper-v0", render_mode="rgb_array")
    planner = ObservabilityPlanner(env)
    obs, _ = env.reset(seed=0)
    for _ in range(2):
        action, _ = planner.predict(obs)
        obs, *_ = env.step(action)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.shape[0] >= 400 and img.shape[1] >= 400
    ink = quadrant_ink(img)
    # Panels (a), (b): coloured posteriors fill most of their quadrant; (c), (d): curves and
    # arrows on white — all four must be drawn.
    assert ink[0] > 0.3 and ink[1] > 0.3, ink
    assert ink[2] > 0.02 and ink[3] > 0.05, ink
    # Rendering does not change the episode.
    assert env.unwrapped.core.info()["time"] == 100.0


def test_render_without_render_mode_returns_none():
    env = gym.make("vortex_gym/VortexSamplingPaper-v0")
    env.reset(seed=0)
    assert env.render() is None
