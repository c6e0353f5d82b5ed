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


def _jsonable(value):
    """``value`` as the JSON fig78.rs writes: lists, and null for non-finite numbers."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def _draw(data):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from vortex_gym.render import draw_panels

    fig = Figure(figsize=(8, 7), dpi=60)
    canvas = FigureCanvasAgg(fig)
    axes = draw_panels(fig, data)
    canvas.draw()
    return fig, axes, np.asarray(canvas.buffer_rgba())[:, :, :3].copy()


def test_draw_panels_draws_a_json_snapshot_as_the_live_env():
    import json

    from vortex_gym.render import mission_data

    env = gym.make("vortex_gym/VortexSamplingPaper-v0", render_mode="rgb_array")
    planner = ObservabilityPlanner(env)
    obs, _ = env.reset(seed=1)
    action, _ = planner.predict(obs)
    env.step(action)
    data = mission_data(env.unwrapped.core, planner.last_plan())
    snapshot = json.loads(json.dumps(_jsonable(data), allow_nan=False))
    fig, axes, live = _draw(data)
    _, _, from_json = _draw(snapshot)
    # Four panels plus the two colour bars of (a), (b); the same picture from plain JSON.
    assert axes.shape == (2, 2) and len(fig.axes) == 6
    np.testing.assert_array_equal(live, from_json)
    assert all(ink > 0.02 for ink in quadrant_ink(live)), quadrant_ink(live)
    assert snapshot["plan"]["t"] == 0.0 and data["t"] == 50.0
