"""Draws Figs. 7 and 8 of the paper from `out/fig7.json` and `out/fig8.json` (written by
`examples/fig78.rs`): snapshots of the observability-based sampling mission.

(a), (b) log10 of the marginal posteriors p(r_max, v_max) and p(r_max, mu) (grid mass,
summed over the third parameter), truth black, estimate magenta. (c) log10 xi versus rho
of the planner's analysis (Fig. 7: the initial one at t = 0; Fig. 8: the one at t = 400 s),
the minimum red, true and estimated r_max dashed black and magenta. (d) The vehicles in the
vortex: true flow black, estimated flow grey, true and estimated r_max circles dashed black
and magenta, the circle of radius rho* (the locus of formation centres) red, the current
formation circle thin red; trajectories light blue, the converged formation (last orbit,
Fig. 8) dark blue, the vehicles with their course.

    cargo run --release -p baselines --example fig78
    .venv/bin/python examples/plot_fig78.py [--dir out] [--span DECADES]
"""

import argparse
import json
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

def marginal(ax, fig, data, key, yaxis, ylabel, truth_i, title, span):
    m = np.array([[np.nan if v is None else v for v in row] for row in data[key]], dtype=float)
    r = np.array(data["axes"]["r_max"])
    y = np.array(data["axes"][yaxis])
    top = np.nanmax(m)
    # Default scale: from the median node's mass to the peak (the lower half of the grid,
    # many hundreds of decades down at t = 400 s, shares the bottom colour).
    low = np.nanmedian(m) if span is None else top - span
    cm = plt.get_cmap("jet").copy()
    cm.set_bad(cm(0.0))
    mesh = ax.pcolormesh(r, y, np.ma.masked_invalid(m).T, cmap=cm, vmin=low, vmax=top, shading="nearest")
    fig.colorbar(mesh, ax=ax, label="log10 mass")
    ax.plot([data["truth"][0]], [data["truth"][truth_i]], "o", mfc="none", mec="k", mew=2, ms=10, label="truth")
    ax.plot([data["map"][0]], [data["map"][truth_i]], "o", color="m", mec="w", ms=5, label="estimate (MAP)")
    ax.set_xlabel("r_max")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper right")


def curve(ax, data):
    p = data["plan"]
    rho = np.array(p["rho"])
    xi = np.array([np.nan if x is None else math.log10(x) for x in p["xi"]])
    ax.plot(rho, xi, ".-", color="tab:blue", ms=4)
    inf = rho[np.isnan(xi)]
    if len(inf):
        top = np.nanmax(xi) if np.isfinite(xi).any() else 1.0
        ax.plot(inf, [top + 0.2] * len(inf), "^", color="tab:blue", ms=4, label="ξ = ∞")
    k = p["chosen"]
    if not p["fallback"]:
        ax.plot([rho[k]], [xi[k]], "o", color="r", ms=8, zorder=5, label=f"ρ* = {rho[k]:g}")
    ax.axvline(data["truth"][0], color="k", ls="--", lw=1, label="true r_max")
    ax.axvline(p["estimate"][0], color="m", ls="--", lw=1, label=f"estimated r_max (at t = {p['t']:g} s)")
    est = p["t"]
    ax.set_xlabel("ρ")
    ax.set_ylabel("log10 ξ")
    ax.set_title(f"(c) planner analysis at t = {est:g} s (R = {p['radius_star']:g}, 50 s horizon)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)


def field(ax, data):
    f = data["flow"]
    x, y = np.meshgrid(f["x"], f["y"])
    for key, colour in [("truth", "k"), ("estimate", "0.6")]:
        uv = np.array(f[key]).reshape(len(f["y"]), len(f["x"]), 2)
        ax.quiver(x, y, uv[..., 0], uv[..., 1], color=colour, scale=12, width=0.0025, alpha=0.8)


def vortex(ax, data):
    field(ax, data)
    t = np.linspace(0, 2 * np.pi, 300)
    for r, style in [(data["truth"][0], "k--"), (data["map"][0], "m--")]:
        ax.plot(r * np.cos(t), r * np.sin(t), style, lw=1.2)
    rho = data["plan"]["rho_star"]
    ax.plot(rho * np.cos(t), rho * np.sin(t), "r-", lw=1.5, label=f"ρ* = {rho:g} (centre locus)")
    form = data["formation"]
    c = np.mean(np.array(form["centres"]), axis=0)
    ax.plot(c[0] + form["radius"] * np.cos(t), c[1] + form["radius"] * np.sin(t), "r-", lw=0.7, alpha=0.7,
            label=f"current formation ρ = {form['rho']:.0f}, R = {form['radius']:.0f}")
    late = data["t"] - data["converged_from"] if data["converged_from"] > 0 else None
    for k, tr in enumerate(data["trajectories"]):
        tr = np.array(tr)
        ax.plot(tr[:, 0], tr[:, 1], "-", color="#8ec5ff", lw=1.0, label="trajectory" if k == 0 else None)
        if late:
            n = int(round(late))  # points every 1 s
            ax.plot(tr[-n:, 0], tr[-n:, 1], "-", color="#08306b", lw=1.4,
                    label=f"last {late:.0f} s" if k == 0 else None)
    for s in data["states"]:
        ax.plot([s["x"]], [s["y"]], "o", color="#08306b", ms=4)
        ax.arrow(s["x"], s["y"], 6 * math.cos(s["course"]), 6 * math.sin(s["course"]), color="#08306b",
                 head_width=2, length_includes_head=True)
    ax.set_aspect("equal")
    ax.set_xlim(-85, 85)
    ax.set_ylim(-85, 85)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(f"(d) vehicles at t = {data['t']:g} s (flow: true black, estimated grey)", fontsize=9)
    ax.legend(fontsize=7, loc="lower right", framealpha=0.85)


def figure(data, number, out, span):
    fig, axes = plt.subplots(2, 2, figsize=(12, 10.5))
    marginal(axes[0, 0], fig, data, "log10_marginal_r_v", "v_max", "v_max", 1, "(a) log10 p(r_max, v_max)", span)
    marginal(axes[0, 1], fig, data, "log10_marginal_r_mu", "mu", "μ", 2, "(b) log10 p(r_max, μ)", span)
    curve(axes[1, 0], data)
    vortex(axes[1, 1], data)
    tr, mp = data["truth"], data["map"]
    fig.suptitle(
        f"Fig. {number}: observability-based sampling at t = {data['t']:g} s (seed {data['seed']}); "
        f"truth ({tr[0]:g}, {tr[1]:g}, {tr[2]:g}), estimate ({mp[0]:g}, {mp[1]:.2f}, {mp[2]:.2f})",
        fontsize=11,
    )
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", default="out")
    parser.add_argument("--span", type=float, default=None,
                        help="decades of mass shown below the peak (default: down to the median node)")
    args = parser.parse_args()
    for number in (7, 8):
        with open(f"{args.dir}/fig{number}.json") as f:
            figure(json.load(f), number, f"{args.dir}/fig{number}.png", args.span)


if __name__ == "__main__":
    main()
