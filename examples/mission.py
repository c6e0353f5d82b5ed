"""The paper's Section IV mission with the observability planner, through the Python package.

Runs ``vortex_gym/VortexSamplingPaper-v0`` (truth Ω = (30, 0.5, 0.8), N = 5, 50³ grid,
σ = 0.1) with :class:`vortex_gym.baselines.ObservabilityPlanner` deciding every 50 s, prints
the plan, the estimate and the error at every decision and a final table, and writes the
Fig. 8 picture to ``out/mission.png``; then, on one ``adaptive`` episode, flies the planner,
the strongest classical policy and the selected trained agent of the benchmark side by side
(both named in ``bench/benchmark_summary.json``, written by ``make study``, with their
50-seed figures).

    python examples/mission.py [--seed S] [--out out/mission.png]      (or: make demo)
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

import vortex_gym  # noqa: F401  (registers the ids)
from vortex_gym.baselines import BaselinePolicy, ObservabilityPlanner


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="out/mission.png")
    parser.add_argument("--summary", default="bench/benchmark_summary.json", help="the benchmark's headline (make study)")
    parser.add_argument("--scenario", default="adaptive", help="the benchmark scenario of the side-by-side episode")
    args = parser.parse_args()

    # xi_true (the gramian about the truth, shown in the table) is computed on request only.
    env = gym.make("vortex_gym/VortexSamplingPaper-v0", render_mode="rgb_array", compute_xi_true=True)
    planner = ObservabilityPlanner(env)
    obs, info = env.reset(seed=args.seed)
    truth = info["truth"]
    fmt = lambda om: f"({om[0]:5.1f}, {om[1]:4.2f}, {om[2]:4.2f})"  # noqa: E731
    print(f"Paper mission, seed {args.seed}: truth Ω = {fmt(truth)}, initial estimate {fmt(info['map'])}")
    print(f"{'t [s]':>6}  {'plan ρ*':>7}  {'log10 ξ*':>8}  {'estimate (r_max, v_max, μ)':>28}  {'error':>7}  {'ξ true':>9}")
    rows = []
    started = time.perf_counter()
    terminated = False
    while not terminated:
        t0 = info["time"]
        action, _ = planner.predict(obs)
        plan = planner.last_plan()
        k = plan["chosen"]
        obs, reward, terminated, truncated, info = env.step(action)
        xi_star = plan["xi"][k]
        rows.append((t0, plan["rho"][k], xi_star, info["map"].copy(), info["estimate_error"], info["xi_true"]))
        print(
            f"{info['time']:6.0f}  {plan['rho'][k]:7.0f}  {np.log10(xi_star):8.2f}  {fmt(info['map']):>28}  "
            f"{info['estimate_error']:7.4f}  {info['xi_true']:9.3g}"
        )
    wall = time.perf_counter() - started
    final = rows[-1]
    print()
    print("| quantity | value |")
    print("|---|---|")
    print(f"| truth Ω | {fmt(truth)} |")
    print(f"| final estimate (MAP) | {fmt(final[3])} |")
    print(f"| final normalised error | {final[4]:.4f} |")
    below = [r[0] + 50 for r in rows if r[4] < 0.05]
    stays = next((rows[i][0] + 50 for i in range(len(rows)) if all(r[4] < 0.05 for r in rows[i:])), None)
    print(f"| first decision end with error < 5 % | {below[0]:.0f} s |" if below else "| error < 5 % | never |")
    print(f"| error stays < 5 % from | {stays:.0f} s |" if stays is not None else "| error stays < 5 % | never |")
    print(f"| planned ρ* per decision | {', '.join(f'{r[1]:.0f}' for r in rows)} |")
    print(f"| wall time (8 decisions + planning) | {wall:.1f} s |")
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    from PIL import Image  # matplotlib's own dependency

    planner.predict(obs)  # the analysis at t = T_final, drawn in panel (c) as in Fig. 8
    Image.fromarray(env.render()).save(args.out)
    print(f"\nwrote {args.out}")
    if os.path.exists(args.summary):
        side_by_side(args.summary, args.scenario, args.seed)


#: Registered id of each named scenario an agent may be trained on.
SCENARIO_IDS = {
    "paper": "vortex_gym/VortexSamplingPaper-v0",
    "random": "vortex_gym/VortexSampling-v0",
    "hard": "vortex_gym/VortexSamplingHard-v0",
    "adaptive": "vortex_gym/VortexSamplingAdaptive-v0",
}


def classical(name: str, env: gym.Env) -> BaselinePolicy:
    """The classical policy of a benchmark row (``fixed_best:RHO,R`` is ``fixed:RHO,R``)."""
    spec = name.replace("fixed_best:", "fixed:")
    if spec == "planner_rho_R":
        lo, hi = env.unwrapped.config["action"]["radius"]
        return ObservabilityPlanner(env, radius=sorted({r for r in (lo, 5.0, 10.0, 20.0, 40.0, hi) if lo <= r <= hi}))
    return BaselinePolicy(env, vortex_gym._core.Policy.parse(spec), spec)


def side_by_side(path: str, scenario: str, seed: int) -> None:
    """One episode of ``scenario`` from ``seed`` for the planner, the strongest classical
    row and the selected agent of the benchmark summary (``make study`` compares them on 50
    seeds with intervals)."""
    import json

    from vortex_gym.train import AgentPolicy

    head = json.loads(open(path).read()).get(scenario)
    if not head:
        return
    env_id = SCENARIO_IDS[scenario]
    best, agent_row = head["strongest_classical"], head.get("selected_agent")
    rows = [("planner", None), (best["name"], best)] + ([(agent_row["name"], agent_row)] if agent_row else [])
    print(f"\n{scenario} scenario ({env_id}), seed {seed}: the planner, the strongest classical policy and the selected agent")
    print(f"{'policy':>28}  " + "  ".join(f"{50 * (k + 1):>6}" for k in range(8)) + "   (error after each 50 s decision; benchmark: 50 held-out seeds)")
    for name, row in rows:
        kwargs: dict = {}
        if name.startswith("agent"):
            kind, _, run = name.partition(":")
            policy: object = AgentPolicy.load(os.path.join("models", run), best=kind == "agent_best")
            kwargs = policy.env_kwargs  # type: ignore[attr-defined]
        env = gym.make(env_id, **kwargs)
        if not name.startswith("agent"):
            policy = ObservabilityPlanner(env) if name == "planner" else classical(name, env)
        obs, _ = env.reset(seed=seed)
        errors, terminated = [], False
        while not terminated:
            action, _ = policy.predict(obs, deterministic=True)  # type: ignore[attr-defined]
            obs, _, terminated, _, info = env.step(action)
            errors.append(info["estimate_error"])
        bench = f", benchmark {row['mission_mean']:.4f} [{row['ci'][0]:.4f}, {row['ci'][1]:.4f}]" if row else ""
        print(f"{name:>28}  " + "  ".join(f"{e:6.3f}" for e in errors) + f"   mission-mean {np.mean(errors):.3f}{bench}")
        env.close()


if __name__ == "__main__":
    main()
