"""Draws Figs. 7 and 8 of the paper from `out/fig7.json` and `out/fig8.json` (written by
`examples/fig78.rs`): snapshots of the observability-based sampling mission.

(a), (b) log10 of the marginal posteriors p(r_max, v_max) and p(r_max, mu) (grid mass,
summed over the third parameter), truth black, estimate magenta. (c) log10 xi versus rho
of the planner's analysis (Fig. 7: the initial one at t = 0; Fig. 8: the one at t = 400 s),
the minimum red, true and estimated r_max dashed black and magenta. (d) The vehicles in the
vortex: true flow black, estimated flow grey, true and estimated r_max circles dashed black
and magenta, the circle of radius rho* (the locus of formation centres) red, the current
formation circle thin red; trajectories light blue, the converged formation (last orbit,
Fig. 8) dark blue, the vehicles with their course. The panels are drawn by
`vortex_gym.render.draw_panels`, the function behind `env.render()`.

    cargo run --release -p baselines --example fig78
    .venv/bin/python examples/plot_fig78.py [--dir out] [--span DECADES]
"""

import argparse
import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from vortex_gym.render import draw_panels  # noqa: E402


def figure(data, number, out, span):
    fig = plt.figure(figsize=(12, 10.5))
    draw_panels(fig, data, span)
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
