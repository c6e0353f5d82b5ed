"""Plot the paper's Fig. 2 from ``out/fig2.json`` (written by ``examples/fig2.rs``).

Usage: ``python examples/plot_fig2.py [out/fig2.json] [out/fig2.png]``

Top row: the trajectories under Theorem 1 (a) and Theorem 2 (b), with r_max and the circle
of radius rho the centres must reach (dashed). Bottom row: every |c_k| and the Lyapunov
function (29) / (32) against time.
"""

import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def main(src="out/fig2.json", dst="out/fig2.png"):
    with open(src) as fh:
        data = json.load(fh)
    fig, axes = plt.subplots(2, 2, figsize=(11, 10))
    for col, key, title in [(0, "theorem1", "(a) Theorem 1, eq. (28)"), (1, "theorem2", "(b) Theorem 2, eq. (33)")]:
        run = data[key]
        cfg = run["config"]
        r_max = cfg["flow"]["r_max"]
        rho = cfg["formation"]["rho"]
        ax = axes[0, col]
        phi = np.linspace(0, 2 * np.pi, 400)
        ax.plot(r_max * np.cos(phi), r_max * np.sin(phi), "k--", lw=1, label="$r_{max}$")
        ax.plot(rho * np.cos(phi), rho * np.sin(phi), "r:", lw=1, label=r"$\rho$")
        for k, (xs, ys) in enumerate(zip(run["x"], run["y"])):
            ax.plot(xs, ys, lw=0.8)
            ax.plot(xs[0], ys[0], "ko", ms=3)
            ax.plot(xs[-1], ys[-1], "b>", ms=4)
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[1, col]
        t = np.asarray(run["t"])
        for k, d in enumerate(run["centre_distance"]):
            ax.plot(t, d, lw=0.8, label=f"$|c_{k + 1}|$")
        ax.axhline(rho, color="r", ls=":", lw=1)
        ax.set_ylim(0, 2.2 * rho)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(r"$\|c_k\|$")
        conv = run["converged_at"]
        ax.set_title("converged (0.1) from t = %s s" % ("%.0f" % conv if conv is not None else "never"))
        twin = ax.twinx()
        lyap = np.maximum(np.asarray(run["lyapunov"]), 1e-12)
        twin.semilogy(t, lyap, "k-", lw=1.2, label="V")
        twin.set_ylabel("Lyapunov V")
        ax.legend(loc="upper right", fontsize=7, ncol=2)
    fig.suptitle("Fig. 2: N = 6 in a Rankine vortex, Ω = (30, 0.7, 0.6), R = 10, K = 0.1, ρ = 30 (seed %d)" % data["seed"])
    fig.tight_layout()
    fig.savefig(dst, dpi=110)
    print(f"wrote {dst}")


if __name__ == "__main__":
    main(*sys.argv[1:])
