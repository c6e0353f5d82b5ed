"""Draws Fig. 5 of the paper from `out/fig5.json` (written by `examples/fig5.rs`).

(a) The four pattern subsets of Fig. 4 over the normalised formation space
(rho / r_max, R / r_max), their analytic boundaries and one example trajectory of each
(the circle, with r_max dotted). (b) log10 of the unobservability index xi over the same
space, singular gramians (xi infinite) in grey, the boundaries, the minimum as a white dot
with a scaled image of the optimal trajectory, and the best rho of every R (white line).

    cargo run --release -p baselines --example fig5
    .venv/bin/python examples/plot_fig5.py [--json out/fig5.json] [--out out/fig5.png]
"""

import argparse
import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402


def subset(x, y):
    """Pattern subset (1..4) of the normalised formation (x = rho/r_max, y = R/r_max)."""
    if x + y < 1:
        return 1
    if abs(x - y) < 1:
        return 2
    return 3 if x - y >= 1 else 4


def boundaries(ax, xmax, ymax, colour):
    xs = np.linspace(0, xmax, 200)
    for f, label in [(1 - xs, "ρ+R = r_max"), (xs - 1, "ρ−R = r_max"), (xs + 1, "R−ρ = r_max")]:
        m = (f >= 0) & (f <= ymax)
        ax.plot(xs[m], f[m], "--", color=colour, lw=1.2)


def sketch(ax, x, y, rho, radius, colour="tab:blue", size=0.28):
    """A small inset at (x, y) (data coordinates): r_max (dotted) and the circle (rho, R)."""
    ins = ax.inset_axes([x - size / 2, y - size / 2, size, size], transform=ax.transData)
    t = np.linspace(0, 2 * np.pi, 200)
    ins.plot(np.cos(t), np.sin(t), ":", color="k", lw=0.8)
    ins.plot(radius * np.cos(t), rho + radius * np.sin(t), color=colour, lw=1.2)
    ins.plot([0], [0], "k+", ms=4)
    lim = max(1.2, rho + radius, radius) * 1.05
    ins.set_xlim(-lim, lim)
    ins.set_ylim(min(-1.2, rho - radius) * 1.05 - 0.05, max(1.2, rho + radius) * 1.05)
    ins.set_aspect("equal")
    ins.set_xticks([])
    ins.set_yticks([])
    ins.patch.set_alpha(0.85)
    return ins


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default="out/fig5.json")
    parser.add_argument("--out", default="out/fig5.png")
    args = parser.parse_args()
    with open(args.json) as f:
        data = json.load(f)
    x = np.array(data["rho_over_rmax"])
    y = np.array(data["r_over_rmax"])
    z = np.array([[np.nan if v is None else v for v in row] for row in data["log10_xi"]])
    s = data["settings"]
    om = s["omega"]
    xmax, ymax = x.max(), y.max()

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 5.6))

    # (a) pattern subsets.
    xx, yy = np.meshgrid(np.linspace(0, xmax, 400), np.linspace(y.min(), ymax, 400))
    ps = np.vectorize(subset)(xx, yy)
    cmap = ListedColormap(["#d9e6f5", "#fbe3c8", "#dcefd6", "#eadcf0"])
    ax0.pcolormesh(xx, yy, ps, cmap=cmap, vmin=0.5, vmax=4.5, shading="auto")
    boundaries(ax0, xmax, ymax, "k")
    examples = {1: (0.4, 0.3), 2: (1.0, 0.5), 3: (2.1, 0.4), 4: (0.25, 1.6)}
    for k, (ex, ey) in examples.items():
        ax0.text(ex, ey + 0.2, f"PS{k}", ha="center", fontsize=11, weight="bold")
        sketch(ax0, ex, ey - 0.05, ex, ey, size=0.3)
    ax0.set_xlim(0, xmax)
    ax0.set_ylim(y.min(), ymax)
    ax0.set_xlabel("ρ / r_max")
    ax0.set_ylabel("R / r_max  (|ω₀|⁻¹ / r_max)")
    ax0.set_title("(a) pattern subsets (insets: r_max dotted, the circle)", fontsize=10)

    # (b) log10 xi.
    finite = z[np.isfinite(z)]
    cm = plt.get_cmap("viridis").copy()
    cm.set_bad("#bbbbbb")
    mesh = ax1.pcolormesh(x, y, np.ma.masked_invalid(z), cmap=cm, shading="nearest",
                          vmin=np.floor(finite.min()), vmax=np.percentile(finite, 99))
    fig.colorbar(mesh, ax=ax1, label="log10 ξ  (grey: ξ = ∞, singular)")
    boundaries(ax1, xmax, ymax, "w")
    best = [r for r in data["rho_star_by_radius"] if r["rho_star_over_rmax"] is not None]
    ax1.plot([r["rho_star_over_rmax"] for r in best], [r["r_over_rmax"] for r in best], "-",
             color="w", lw=0.8, alpha=0.8, label="best ρ for each R")
    m = data["minimum"]
    ax1.plot([m["rho_over_rmax"]], [m["r_over_rmax"]], "o", color="w", mec="k", ms=9, zorder=5,
             label=f"minimum ρ/r_max = {m['rho_over_rmax']:.2f}, R/r_max = {m['r_over_rmax']:.2f}")
    mt = data.get("minimum_per_time")
    if mt:
        ax1.plot([mt["rho_over_rmax"]], [mt["r_over_rmax"]], "x", color="w", ms=8, mew=2, zorder=5,
                 label=f"minimum of ξ·T: ρ/r_max = {mt['rho_over_rmax']:.2f}, R/r_max = {mt['r_over_rmax']:.2f}")
    for r in best:
        if abs(r["r_over_rmax"] * om["r_max"] - 10) < 1e-9:
            ax1.plot([r["rho_star_over_rmax"]], [r["r_over_rmax"]], "s", color="r", mec="w", ms=6, zorder=5,
                     label=f"R = 10 (Fig. 3): ρ*/r_max = {r['rho_star_over_rmax']:.2f}")
    ins = sketch(ax1, 2.3, 0.42, m["rho_over_rmax"], m["r_over_rmax"], colour="r", size=0.6)
    ins.set_title("optimal circle (r_max dotted)", fontsize=7)
    dx, dy = (x[1] - x[0]) / 2, (y[1] - y[0]) / 2
    ax1.set_xlim(x.min() - dx, xmax + dx)
    ax1.set_ylim(y.min() - dy, ymax + dy)
    ax1.set_xlabel("ρ / r_max")
    ax1.set_ylabel("R / r_max")
    ax1.legend(fontsize=7, loc="upper left", framealpha=0.85)
    ax1.set_title(
        f"(b) log10 ξ, Ω = ({om['r_max']:g}, {om['v_max']:g}, {om['mu']:g}), one vehicle on the circle, "
        f"T = one orbit, ε = {s['gramian']['eps_fraction']:g}", fontsize=9)
    fig.suptitle("Fig. 5: observability of a Rankine vortex over circular formations", fontsize=11)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
