"""The paper's Fig. 7/8 picture of a mission, drawn with matplotlib (imported only here).

Panels: (a) log10 p(r_max, v_max) and (b) log10 p(r_max, μ) — the 2-D marginal posteriors
with the truth (black) and the estimate (magenta); (c) the unobservability index ξ versus
the formation distance ρ of the planner's analysis, its minimum in red; (d) the vehicles in
the vortex: true flow black, estimated flow grey, true and estimated r_max circles dashed
black and magenta, the circle of radius ρ* (the locus of formation centres) red, the current
formation circle thin red; trajectories light blue, the last orbit dark blue, the vehicles
with their course.

The panels are drawn once, by :func:`draw_panels`, from plain data (lists, arrays, dicts:
the snapshot format written by ``examples/fig78.rs``). :func:`mission_data` builds that data
from a live env, so ``env.render()`` and ``examples/plot_fig78.py`` draw the same picture.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["render_mission", "draw_mission", "draw_panels", "mission_data"]

#: Axis labels of the parameters.
_LABELS = {"r_max": "r_max", "v_max": "v_max", "mu": "μ"}


def _floats(values: Any) -> np.ndarray:
    """``values`` as a float array, JSON ``null`` (None) as NaN."""
    return np.array([np.nan if v is None else v for v in np.ravel(np.asarray(values, dtype=object))], dtype=float).reshape(
        np.shape(values)
    )


def mission_data(core: Any, plan: Any = None) -> dict[str, Any]:
    """The snapshot of a live env in the format of ``examples/fig78.rs`` (see
    :func:`draw_panels`).

    Parameters
    ----------
    core : vortex_gym._core.Env
        The env (``env.unwrapped.core``).
    plan : tuple of arrays, dict, optional
        The planner's analysis: ``(rho, xi)`` arrays, or the dict of
        ``Policy.last_plan()``. When None, the planner analyses the current state (the env
        is not changed).

    Returns
    -------
    dict
        ``t``, ``truth``, ``map``, ``axes``, ``log10_marginal_r_v``, ``log10_marginal_r_mu``,
        ``plan``, ``trajectories``, ``trajectory_dt``, ``states``, ``formation``, ``flow``,
        ``converged_from``, ``span``.
    """
    from . import _core

    info = core.info()
    truth, est = np.asarray(info["truth"], dtype=float), np.asarray(info["map"], dtype=float)
    names = core.param_names()
    axes = {name: core.grid_nodes(i) for i, name in enumerate(names)}
    ln10 = math.log(10.0)
    t = float(info["time"])

    if plan is None:
        planner = _core.Policy.planner()
        planner.act_env(core, np.zeros(core.obs_dim, dtype=np.float32))
        plan = planner.last_plan()
    if isinstance(plan, dict):
        rho, xi = np.asarray(plan["rho"], dtype=float), np.asarray(plan["xi"], dtype=float)
        chosen, fallback = int(plan["chosen"]), bool(plan["fallback"])
        radius_star = float(np.asarray(plan["radius"])[chosen])
        plan_t, plan_est = float(plan["time"]), np.asarray(plan["estimate"], dtype=float)
    else:
        rho, xi = (np.asarray(a, dtype=float) for a in plan)
        finite = np.isfinite(xi) & (xi > 0)
        fallback = not finite.any()
        chosen = 0 if fallback else int(np.argmin(np.where(finite, xi, np.inf)))
        radius_star, plan_t, plan_est = float(info["radius"]), t, est
    xi_list = [float(x) if np.isfinite(x) and x > 0 else None for x in xi]

    states = core.states()
    positions = np.ascontiguousarray(states[:, :2])
    flow_here = core.flow_at(truth, positions)
    course = np.arctan2(np.sin(states[:, 2]) + flow_here[:, 1], np.cos(states[:, 2]) + flow_here[:, 0])
    traj = core.trajectory()
    span = max(85.0, float(np.abs(positions).max()) + 15.0)
    if traj is not None and len(traj):
        span = max(span, float(np.abs(traj).max()) + 10.0)
    grid = np.linspace(-span, span, 17)
    gx, gy = np.meshgrid(grid, grid)
    points = np.column_stack([gx.ravel(), gy.ravel()])

    rho_now, radius_now = float(info["rho"]), float(info["radius"])
    c = positions.mean(axis=0)
    ang = math.atan2(c[1], c[0]) if np.hypot(*c) > 0 else math.pi / 2
    centres = [[rho_now * math.cos(ang), rho_now * math.sin(ang)]] if math.isfinite(rho_now) else []
    orbit = 2 * math.pi * radius_now if math.isfinite(radius_now) else 0.0
    return {
        "t": t,
        "truth": truth.tolist(),
        "map": est.tolist(),
        "axes": {k: np.asarray(v).tolist() for k, v in axes.items()},
        "log10_marginal_r_v": core.log_marginal_2d(0, 1) / ln10,
        "log10_marginal_r_mu": core.log_marginal_2d(0, 2) / ln10,
        "plan": {"t": plan_t, "rho": rho.tolist(), "xi": xi_list, "chosen": chosen, "fallback": fallback,
                 "rho_star": float(rho[chosen]) if len(rho) else float("nan"), "radius_star": radius_star,
                 "estimate": plan_est.tolist()},
        "trajectories": [] if traj is None else [traj[:, k, :] for k in range(traj.shape[1])],
        "trajectory_dt": float(json.loads(core.config_json())["dynamics"]["dt"]),
        "states": [{"x": float(s[0]), "y": float(s[1]), "course": float(g)} for s, g in zip(states, course)],
        "formation": {"rho": rho_now, "radius": radius_now, "centres": centres},
        "flow": {"x": grid.tolist(), "y": grid.tolist(), "truth": core.flow_at(truth, points),
                 "estimate": core.flow_at(est, points)},
        "converged_from": t - orbit if 0 < orbit < t else 0.0,
        "span": span,
    }


def _marginal(ax: Any, fig: Any, data: dict[str, Any], key: str, yaxis: str, j: int, title: str, span: float | None) -> None:
    import matplotlib

    m = _floats(data[key])
    r = np.asarray(data["axes"]["r_max"], dtype=float)
    y = np.asarray(data["axes"][yaxis], dtype=float)
    top = np.nanmax(m)
    # Default scale: from the median node's mass to the peak (the lower half of the grid,
    # many hundreds of decades down late in a mission, shares the bottom colour).
    low = np.nanmedian(m) if span is None else top - span
    if not low < top:
        low = top - 1.0
    jet = matplotlib.colormaps["jet"]
    cm = jet.with_extremes(bad=jet(0.0))
    mesh = ax.pcolormesh(r, y, np.ma.masked_invalid(m).T, cmap=cm, vmin=low, vmax=top, shading="nearest")
    fig.colorbar(mesh, ax=ax, label="log10 mass")
    ax.plot([data["truth"][0]], [data["truth"][j]], "o", mfc="none", mec="k", mew=2, ms=10, label="truth")
    ax.plot([data["map"][0]], [data["map"][j]], "o", color="m", mec="w", ms=5, label="estimate (MAP)")
    ax.set_xlabel("r_max")
    ax.set_ylabel(_LABELS.get(yaxis, yaxis))
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper right")


def _curve(ax: Any, data: dict[str, Any]) -> None:
    p = data["plan"]
    rho = np.asarray(p["rho"], dtype=float)
    xi = np.log10(_floats(p["xi"]))
    if len(rho):
        ax.plot(rho, xi, ".-", color="tab:blue", ms=4)
        inf = rho[np.isnan(xi)]
        if len(inf):
            top = np.nanmax(xi) if np.isfinite(xi).any() else 1.0
            ax.plot(inf, [top + 0.2] * len(inf), "^", color="tab:blue", ms=4, label="ξ = ∞")
        k = p["chosen"]
        if not p["fallback"]:
            ax.plot([rho[k]], [xi[k]], "o", color="r", ms=8, zorder=5, label=f"ρ* = {rho[k]:g}")
    else:
        ax.text(0.5, 0.5, "no plan yet\n(run the planner)", ha="center", va="center", transform=ax.transAxes)
    ax.axvline(data["truth"][0], color="k", ls="--", lw=1, label="true r_max")
    ax.axvline(p["estimate"][0], color="m", ls="--", lw=1, label=f"estimated r_max (at t = {p['t']:g} s)")
    ax.set_xlabel("ρ")
    ax.set_ylabel("log10 ξ")
    ax.set_title(f"(c) planner analysis at t = {p['t']:g} s (R = {p['radius_star']:g})", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)


def _vortex(ax: Any, data: dict[str, Any]) -> None:
    f = data["flow"]
    x, y = np.meshgrid(f["x"], f["y"])
    span = float(data.get("span", 85.0))
    for key, colour in [("truth", "k"), ("estimate", "0.6")]:
        uv = np.asarray(f[key], dtype=float).reshape(len(f["y"]), len(f["x"]), 2)
        ax.quiver(x, y, uv[..., 0], uv[..., 1], color=colour, scale=12, width=0.0025, alpha=0.8)
    t = np.linspace(0, 2 * np.pi, 300)
    for r, style in [(data["truth"][0], "k--"), (data["map"][0], "m--")]:
        ax.plot(r * np.cos(t), r * np.sin(t), style, lw=1.2)
    rho = data["plan"]["rho_star"]
    if np.isfinite(rho):
        ax.plot(rho * np.cos(t), rho * np.sin(t), "r-", lw=1.5, label=f"ρ* = {rho:g} (centre locus)")
    form = data["formation"]
    if len(form["centres"]) and np.isfinite(form["radius"]):
        c = np.mean(np.asarray(form["centres"], dtype=float), axis=0)
        ax.plot(c[0] + form["radius"] * np.cos(t), c[1] + form["radius"] * np.sin(t), "r-", lw=0.7, alpha=0.7,
                label=f"current formation ρ = {form['rho']:.0f}, R = {form['radius']:.0f}")
    late = data["t"] - data["converged_from"] if data["converged_from"] > 0 else None
    dt = float(data.get("trajectory_dt", 1.0))
    for k, tr in enumerate(data["trajectories"]):
        tr = np.asarray(tr, dtype=float)
        ax.plot(tr[:, 0], tr[:, 1], "-", color="#8ec5ff", lw=1.0, label="trajectory" if k == 0 else None)
        if late:
            n = int(round(late / dt))
            ax.plot(tr[-n:, 0], tr[-n:, 1], "-", color="#08306b", lw=1.4, label=f"last {late:.0f} s" if k == 0 else None)
    for s in data["states"]:
        ax.plot([s["x"]], [s["y"]], "o", color="#08306b", ms=4)
        ax.arrow(s["x"], s["y"], 6 * math.cos(s["course"]), 6 * math.sin(s["course"]), color="#08306b",
                 head_width=2, length_includes_head=True)
    ax.set_aspect("equal")
    ax.set_xlim(-span, span)
    ax.set_ylim(-span, span)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(f"(d) vehicles at t = {data['t']:g} s (flow: true black, estimated grey)", fontsize=9)
    ax.legend(fontsize=7, loc="lower right", framealpha=0.85)


def draw_panels(fig: Any, data: dict[str, Any], span: float | None = None) -> Any:
    """Draws the four panels of the snapshot ``data`` into the matplotlib figure ``fig``.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        An empty figure.
    data : dict
        A snapshot in the format of ``examples/fig78.rs`` (JSON ``null`` allowed for
        non-finite values), or :func:`mission_data` of a live env: ``t``, ``truth``, ``map``,
        ``axes`` (``r_max``, ``v_max``, ``mu``: grid nodes), ``log10_marginal_r_v``
        (``[r_max][v_max]``), ``log10_marginal_r_mu`` (``[r_max][μ]``), ``plan`` (``t``,
        ``rho``, ``xi``, ``chosen``, ``fallback``, ``rho_star``, ``radius_star``,
        ``estimate``), ``trajectories`` (per vehicle, ``(steps, 2)``), ``states`` (``x``,
        ``y``, ``course``), ``formation`` (``rho``, ``radius``, ``centres``), ``flow``
        (``x``, ``y``, ``truth``, ``estimate``: ``(len(y) * len(x), 2)``, row-major over y
        then x), ``converged_from``; optional ``trajectory_dt`` (s between trajectory points,
        default 1) and ``span`` (half-width of panel (d), default 85).
    span : float, optional
        Decades of mass shown below the peak in (a), (b) (default: down to the median node).

    Returns
    -------
    numpy.ndarray
        The ``(2, 2)`` array of axes.
    """
    axes = fig.subplots(2, 2)
    _marginal(axes[0, 0], fig, data, "log10_marginal_r_v", "v_max", 1, "(a) log10 p(r_max, v_max)", span)
    _marginal(axes[0, 1], fig, data, "log10_marginal_r_mu", "mu", 2, "(b) log10 p(r_max, μ)", span)
    _curve(axes[1, 0], data)
    _vortex(axes[1, 1], data)
    return axes


def draw_mission(fig: Any, core: Any, plan: Any = None) -> Any:
    """Draws the four panels of the live env ``core`` (a ``vortex_gym._core.Env``) into ``fig``
    (:func:`draw_panels` of :func:`mission_data`)."""
    return draw_panels(fig, mission_data(core, plan))


def render_mission(core: Any, plan: Any = None, size: tuple[float, float] = (11.0, 9.0), dpi: int = 80) -> np.ndarray:
    """The four panels of ``core`` as an ``(H, W, 3)`` uint8 RGB array."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=dpi, layout="constrained")
    canvas = FigureCanvasAgg(fig)
    draw_mission(fig, core, plan)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[:, :, :3])
