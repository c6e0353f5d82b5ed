"""Draws Fig. 3(a) of the paper from `out/fig3.json` (written by `examples/fig3.rs`, which
computes it through the observability planner's code path).

log10 of the unobservability index xi = 1/sigma_min versus the distance rho of the circle
centre from the vortex centre, for both perturbation sizes; infinite xi (singular gramian)
is marked along the top edge. Dashed lines: r_max and r_max - R.

    cargo run --release -p baselines --example fig3
    .venv/bin/python examples/plot_fig3.py [--json out/fig3.json] [--out out/fig3.png]

Needs matplotlib (`make venv` creates `.venv` with it).
"""

import argparse
import json
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default="out/fig3.json")
    parser.add_argument("--out", default="out/fig3.png")
    args = parser.parse_args()
    with open(args.json) as f:
        data = json.load(f)
    settings = data["settings"]
    r_max = settings["omega"]["r_max"]
    radius = settings["radius"]

    curves = [(k, v) for k, v in data.items() if k.startswith("eps_")]
    finite = [math.log10(x) for _, c in curves for x in c["xi"] if x is not None]
    top = max(finite) + 0.5 if finite else 1.0

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for n, ((key, c), colour) in enumerate(zip(curves, ["tab:blue", "tab:orange", "tab:green"])):
        eps = key.split("_", 1)[1]
        rho = c["rho"]
        pts = [(r, math.log10(x)) for r, x in zip(rho, c["xi"]) if x is not None]
        inf = [r for r, x in zip(rho, c["xi"]) if x is None]
        label = f"ε = {float(eps):g} |Ω_i|"
        if c["rho_star"] is not None:
            label += f", planner's ρ* = {c['rho_star']:g}"
        ax.plot([p[0] for p in pts], [p[1] for p in pts], ".-", color=colour, ms=4, label=label)
        if inf:
            ax.plot(inf, [top - 0.25 * n] * len(inf), "^", color=colour, ms=4, alpha=0.7)
        if c["rho_star"] is not None:
            k = rho.index(c["rho_star"])
            ax.plot([c["rho_star"]], [math.log10(c["xi"][k])], "o", color="red", ms=7, zorder=5)
    ax.axvline(r_max, color="k", ls="--", lw=1)
    ax.axvline(r_max - radius, color="grey", ls="--", lw=1)
    ax.text(r_max, top, " r_max", va="top", fontsize=8)
    ax.text(r_max - radius, top, " r_max − R", va="top", fontsize=8, color="grey")
    ax.set_xlabel("ρ (distance of the circle centre from the vortex centre)")
    ax.set_ylabel("log10 ξ")
    ax.set_title(
        f"Fig. 3(a): Ω = ({r_max:g}, {settings['omega']['v_max']:g}, {settings['omega']['mu']:g}), "
        f"R = {radius:g}, T = {settings['horizon']:.1f}  (▲ = ξ infinite)",
        fontsize=9,
    )
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
