"""The paper's Fig. 7/8 picture of a mission, drawn with matplotlib (imported only here).

Panels: (a) log p(r_max, v_max) and (b) log p(r_max, μ) — the 2-D marginal posteriors with
the truth (black) and the estimate (magenta); (c) the unobservability index ξ versus the
formation distance ρ for the current plan, its minimum in red; (d) the vehicles'
trajectories in the vortex, the true (black) and estimated (magenta) r_max circles, the true
flow (black arrows) and the estimated one (grey), and the commanded circle (red).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["render_mission", "draw_mission"]


def draw_mission(fig: Any, core: Any, plan: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """Draws the four panels of ``core`` (a ``vortex_gym._core.Env``) into ``fig``."""
    info = core.info()
    truth, est = np.asarray(info["truth"]), np.asarray(info["map"])
    names = core.param_names()
    nodes = [core.grid_nodes(i) for i in range(len(names))]
    axes = fig.subplots(2, 2)
    labels = {"r_max": r"$r_{max}$", "v_max": r"$v_{max}$", "mu": r"$\mu$"}
    for ax, (i, j), tag in [(axes[0, 0], (0, 1), "(a)"), (axes[0, 1], (0, 2), "(b)")]:
        logm = core.log_marginal_2d(i, j) / np.log(10.0)
        # Colour range: from the 5th percentile up, so the far tails do not wash out the rest.
        floor = float(np.percentile(logm, 5.0))
        im = ax.pcolormesh(nodes[i], nodes[j], np.maximum(logm, floor).T, shading="nearest", cmap="viridis")
        fig.colorbar(im, ax=ax, label="log10 p")
        ax.plot(truth[i], truth[j], "o", mfc="none", mec="k", mew=1.5, ms=9, label="truth")
        ax.plot(est[i], est[j], "o", color="magenta", ms=4, label="estimate")
        ax.set_xlabel(labels.get(names[i], names[i]))
        ax.set_ylabel(labels.get(names[j], names[j]))
        ax.set_title(f"{tag} log marginal posterior")
        ax.legend(loc="upper right", fontsize=7)

    ax = axes[1, 0]
    if plan is None:
        # No plan recorded (a policy other than the planner flew): analyse the current state.
        from . import _core

        planner = _core.Policy.planner()
        obs = np.zeros(core.obs_dim, dtype=np.float32)
        planner.act_env(core, obs)
        p = planner.last_plan()
        plan = (p["rho"], p["xi"])
    if plan is not None and len(plan[0]):
        rho, xi = plan
        finite = np.isfinite(xi) & (xi > 0)
        ax.plot(rho[finite], np.log10(xi[finite]), "b.-", lw=1)
        if (~finite).any():
            top = np.log10(xi[finite]).max() if finite.any() else 1.0
            ax.plot(rho[~finite], np.full((~finite).sum(), top + 0.5), "b^", ms=3, label="ξ = ∞")
        if finite.any():
            k = int(np.argmin(np.where(finite, xi, np.inf)))
            ax.plot(rho[k], np.log10(xi[k]), "ro", ms=7, label=f"ρ* = {rho[k]:.0f}")
        ax.axvline(truth[0], color="k", ls="--", lw=1)
        ax.axvline(est[0], color="magenta", ls="--", lw=1)
        ax.legend(loc="upper right", fontsize=7)
    else:
        ax.text(0.5, 0.5, "no plan yet\n(run the planner)", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel(r"$\rho$")
    ax.set_ylabel(r"log10 $\xi$")
    ax.set_title("(c) unobservability index of the plan")

    ax = axes[1, 1]
    states = core.states()
    traj = core.trajectory()
    span = max(80.0, float(np.abs(states[:, :2]).max()) + 15.0)
    if traj is not None and len(traj):
        span = max(span, float(np.abs(traj).max()) + 10.0)
    g = np.linspace(-span, span, 17)
    gx, gy = np.meshgrid(g, g)
    for omega, colour in [(est, "0.65"), (truth, "k")]:
        f = core.flow_at(np.asarray(omega, dtype=np.float64), np.column_stack([gx.ravel(), gy.ravel()]))
        u, v = f[:, 0].reshape(gx.shape), f[:, 1].reshape(gx.shape)
        ax.quiver(gx, gy, u, v, color=colour, scale=6, width=0.003, alpha=0.8)
    phi = np.linspace(0.0, 2 * np.pi, 300)
    ax.plot(truth[0] * np.cos(phi), truth[0] * np.sin(phi), "k--", lw=1, label=r"true $r_{max}$")
    ax.plot(est[0] * np.cos(phi), est[0] * np.sin(phi), "--", color="magenta", lw=1, label=r"estimated $r_{max}$")
    if traj is not None and len(traj):
        for k in range(traj.shape[1]):
            ax.plot(traj[:, k, 0], traj[:, k, 1], color="lightskyblue", lw=0.8)
        tail = traj[-min(len(traj), 630) :]
        for k in range(traj.shape[1]):
            ax.plot(tail[:, k, 0], tail[:, k, 1], color="navy", lw=1.0)
    rho, radius = info["rho"], info["radius"]
    if np.isfinite(rho) and np.isfinite(radius):
        ax.plot(rho * np.cos(phi), rho * np.sin(phi), ":", color="red", lw=0.8)
        c = np.mean(states[:, :2], axis=0)
        ang = np.arctan2(c[1], c[0]) if np.hypot(*c) > 0 else np.pi / 2
        cx, cy = rho * np.cos(ang), rho * np.sin(ang)
        ax.plot(cx + radius * np.cos(phi), cy + radius * np.sin(phi), "r-", lw=1.2, label="commanded circle")
    ax.quiver(states[:, 0], states[:, 1], np.cos(states[:, 2]), np.sin(states[:, 2]), color="b", scale=25, width=0.006)
    ax.set_xlim(-span, span)
    ax.set_ylim(-span, span)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(f"(d) vehicles at t = {info['time']:.0f} s")
    ax.legend(loc="lower left", fontsize=7)


def render_mission(core: Any, plan: tuple[np.ndarray, np.ndarray] | None = None, size: tuple[float, float] = (11.0, 9.0), dpi: int = 80) -> np.ndarray:
    """The four panels as an ``(H, W, 3)`` uint8 RGB array."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=size, dpi=dpi, layout="constrained")
    canvas = FigureCanvasAgg(fig)
    draw_mission(fig, core, plan)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[:, :, :3])
