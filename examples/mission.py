"""The paper's Section IV mission with the observability planner, through the Python package.

Runs ``vortex_gym/VortexSamplingPaper-v0`` (truth Ω = (30, 0.5, 0.8), N = 5, 50³ grid,
σ = 0.1) with :class:`vortex_gym.baselines.ObservabilityPlanner` deciding every 50 s, prints
the plan, the estimate and the error at every decision and a final table, and writes the
Fig. 8 picture to ``out/mission.png``; then flies the committed trained agent
(``models/ppo_adaptive_0``) beside the planner on one episode of the scenario it was trained
on (``adaptive``, where it beats every classical baseline on 50 held-out seeds).

    python examples/mission.py [--seed S] [--out out/mission.png]      (or: make demo)
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

import vortex_gym  # noqa: F401  (registers the ids)
from vortex_gym.baselines import ObservabilityPlanner


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="out/mission.png")
    parser.add_argument("--agent", default="models/ppo_adaptive_0", help="a trained agent to fly beside the planner")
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
    if args.agent and os.path.exists(os.path.join(args.agent, "run.json")):
        compare_with_agent(args.agent, args.seed)


#: Registered id of each named scenario an agent may be trained on.
SCENARIO_IDS = {
    "paper": "vortex_gym/VortexSamplingPaper-v0",
    "random": "vortex_gym/VortexSampling-v0",
    "hard": "vortex_gym/VortexSamplingHard-v0",
    "adaptive": "vortex_gym/VortexSamplingAdaptive-v0",
}


def compare_with_agent(folder: str, seed: int) -> None:
    """The agent's training scenario, one episode per policy from the same seed: the planner
    beside a trained agent (``make study`` compares them on 50 seeds with intervals)."""
    import json

    from vortex_gym.train import AgentPolicy

    scenario = json.loads(open(os.path.join(folder, "run.json")).read())["settings"]["scenario"]
    env_id = SCENARIO_IDS[scenario]
    print(f"\n{scenario} scenario ({env_id}), seed {seed}: the planner and the agent {folder}")
    print(f"{'policy':>10}  " + "  ".join(f"{50 * (k + 1):>6}" for k in range(8)) + "   (error after each 50 s decision)")
    agent = AgentPolicy.load(folder)
    for name in ("planner", "agent"):
        env = gym.make(env_id, **agent.env_kwargs) if name == "agent" else gym.make(env_id)
        policy = ObservabilityPlanner(env) if name == "planner" else agent
        obs, _ = env.reset(seed=seed)
        errors, terminated = [], False
        while not terminated:
            action, _ = policy.predict(obs, deterministic=True)
            obs, _, terminated, _, info = env.step(action)
            errors.append(info["estimate_error"])
        print(f"{name:>10}  " + "  ".join(f"{e:6.3f}" for e in errors) + f"   mission-mean {np.mean(errors):.3f}")


if __name__ == "__main__":
    main()
