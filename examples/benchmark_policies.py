"""The planner benchmark: every policy on the same held-out seeds of each scenario.

    .venv/bin/python examples/benchmark_policies.py [--scenarios paper,random,hard] [--seeds 50]
        [--models models] [--policies planner,hysteresis:1,...] [--out out/benchmark.json]

Policies (``--policies``, comma-separated): ``planner`` (the paper's Table 1, ρ ∈ {0, 2, …, 80},
R = 10), ``planner_rho_R`` (the planner over ρ × R ∈ {5, 10, 20, 40} and the radius bounds,
within the bounds), ``hysteresis:M`` (the
planner that leaves its formation only for an optimum ``M`` decades of ξ better),
``fixed:RHO,R``, ``fixed_best`` (the scenario's best single fixed formation found by
``examples/scenario_study.rs`` on seeds 0..50), ``random:SEED``, the policies that read the
posterior — ``ce`` (certainty equivalence on the scenario's formation table), ``bayes`` (the
table under the posterior, QMDP-style), ``eig[:K]`` (greedy expected information gain),
``planner_avg[:K]`` (the planner's log ξ averaged over K posterior draws); ``ce`` and ``bayes``
only where a table is shipped (``vortex_gym.baselines.formation_tables()``) — and every trained agent under ``--models`` (a folder with
``run.json`` and ``model.zip``, see ``vortex_gym.train``) whose scenario matches — or all of
them with ``--agents-everywhere`` (how a policy trained on one scenario does on the others with
as many vehicles: the observation's length depends on N) —
twice: ``agent:<run>`` (the final model) and ``agent_best:<run>`` (the best model on the
training-time held-out evaluation seeds 1 000 000 + k, disjoint from these). An agent trained with
``--observation dict`` or ``--turn agent`` flies envs with its spaces (read from its
``run.json``); a recurrent agent (``recurrent_ppo``) carries its LSTM state through the episode.
With ``--oracle SCENARIO=PATH`` (a JSON of ``examples/scenario_study.rs`` run on the same seeds,
``--seeds 2000000..2000050``), the row ``oracle:K`` flies, per seed, the fixed formation the
study's truth-aware oracle chose on K *other* noise seeds with that seed's truth: a diagnostic
that reads the truth, never a policy; its mission-mean errors are checked against the study's.

**The selected agent.** Before the benchmark's seeds are flown, every agent row of a scenario
flies ``--validation-seeds`` episodes on seeds 1 500 000 + k (disjoint from the training-time
evaluation, 1 000 000 + k, and from the benchmark's); the agent row with the least mean
mission-mean error there is the scenario's *selected agent*, the one that stands for "learned".
The strongest classical baseline is the classical row (fixed formations included) with the
least mean on the benchmark's own seeds: a choice among many rows on the scored seeds, which
favours the classical side (the agent gets no such choice), kept on purpose.

Every policy flies one episode per seed, the same seeds for every policy (the same truth,
start, initial estimate and measurement noise): the comparison is paired. The seeds start at
``--seed-base`` (default 2 000 000), disjoint from training (small integers) and from the
training-time evaluation (1 000 000 + k).

Per policy and scenario:
- final normalised error ‖(Ω̂ − Ω)/span‖ at T_final; mission-mean error, the mean of the error
  after each decision;
- time until the error stays below 5 % (decision resolution): the fraction of episodes that
  reach it, its Kaplan–Meier median (censoring happens only at T_final, so this is the
  median when at least half reach it, else "not reached") and the restricted mean
  E[min(T, T_final)] (an episode that never stays below 5 % counts T_final — a lower bound,
  said so);
- mean log10 ξ about the truth of the segments flown (capped at 12 where singular);
- wall time per decision of the policy alone (the env's step excluded), per env: the time of
  one batch decision divided by the number of envs (the planner sweeps in parallel);
- 95 % BCa bootstrap intervals of the means (``scipy.stats.bootstrap``, 9999 resamples,
  seeded); paired differences against the planner with BCa intervals, win / tie / loss
  counts (|difference| ≤ 1e-9 is a tie) and the probability of improvement
  P(policy < planner) + ½ P(tie).

Writes ``out/benchmark.json`` (``{"<scenario>": {"<policy>": {"final_error": [...],
"mean_error": [...], "time_to_5pct": [...], "mean_log10_xi": [...], "seeds": [...],
"error_curve": [[...]], "wall_s_per_decision": x}}, "summary": {...}}``), ``out/benchmark.md``
(the tables, also printed) and ``out/benchmark.png`` (error versus mission time per policy,
mean with a 95 % band, one panel per scenario).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

import vortex_gym
from vortex_gym.baselines import (
    AveragedPlanner,
    BayesTablePolicy,
    CertaintyEquivalentPolicy,
    FixedPolicy,
    HysteresisPlanner,
    InformationGainPolicy,
    ObservabilityPlanner,
    RandomPolicy,
    formation_tables,
)

IDS = {"paper": "vortex_gym/VortexSamplingPaper-v0", "random": "vortex_gym/VortexSampling-v0"}
for _name, _id in (("hard", "vortex_gym/VortexSamplingHard-v0"), ("adaptive", "vortex_gym/VortexSamplingAdaptive-v0")):
    if _id in vortex_gym.ENV_IDS:
        IDS[_name] = _id
DEFAULT_POLICIES = (
    "planner,hysteresis:1,planner_rho_R,planner_avg,ce,bayes,eig,fixed_best,fixed:0,10,fixed:40,10,fixed:80,10,random:0"
)
#: First validation seed of the agent selection (disjoint from training's evaluation and the benchmark's).
VALIDATION_BASE = 1_500_000
#: The best single fixed formation (ρ, R) of each scenario by mission-mean error, chosen by
#: the scenario study (examples/scenario_study.rs, seeds 0..50 — disjoint from the seeds here).
BEST_FIXED = {"paper": (50.0, 40.0), "random": (50.0, 40.0), "hard": (40.0, 10.0), "adaptive": (80.0, 10.0)}
TOL = 1e-9
BAR = 0.05


def split_policies(text: str) -> list[str]:
    """``fixed:30,10`` carries a comma: a piece that starts with a digit joins the previous."""
    out: list[str] = []
    for piece in text.split(","):
        if out and piece[:1].isdigit() or (out and piece.startswith("-")):
            out[-1] += "," + piece
        elif piece:
            out.append(piece)
    return out


class PerSeedFixed:
    """A fixed formation per env (the oracle's choice for each seed), each env's action the
    one :class:`FixedPolicy` gives for its formation."""

    def __init__(self, venv: Any, formations: list[tuple[float, float]]) -> None:
        self.policies = [FixedPolicy(venv, rho, radius) for rho, radius in formations]

    def predict(self, obs: np.ndarray, **_: Any) -> tuple[np.ndarray, None]:
        return np.stack([p.predict(obs)[0][i] for i, p in enumerate(self.policies)]), None


#: Per scenario, the scenario study's JSON behind the ``oracle`` row (``--oracle``).
ORACLES: dict[str, dict[str, Any]] = {}


def make_policy(spec: str, venv: Any, scenario: str) -> Any:
    if spec == "oracle":
        return PerSeedFixed(venv, [tuple(c) for c in ORACLES[scenario]["oracle_choice"]])
    if spec == "fixed_best":
        return FixedPolicy(venv, *BEST_FIXED[scenario])
    if spec == "planner":
        return ObservabilityPlanner(venv)
    if spec == "planner_rho_R":
        lo, hi = venv.config["action"]["radius"]
        radii = sorted({r for r in (lo, 5.0, 10.0, 20.0, 40.0, hi) if lo <= r <= hi})
        return ObservabilityPlanner(venv, radius=radii)
    kind, _, arg = spec.partition(":")
    if kind == "ce":
        return CertaintyEquivalentPolicy(venv, arg or scenario)
    if kind == "bayes":
        return BayesTablePolicy(venv, arg or scenario)
    if kind == "eig":
        return InformationGainPolicy(venv, int(arg)) if arg else InformationGainPolicy(venv)
    if kind == "planner_avg":
        return AveragedPlanner(venv, int(arg)) if arg else AveragedPlanner(venv)
    if kind == "hysteresis":
        return PerEnv(venv, lambda: HysteresisPlanner(venv, float(arg or 1.0)))
    if kind == "fixed":
        rho, radius = (float(x) for x in arg.split(","))
        return FixedPolicy(venv, rho, radius)
    if kind == "random":
        return RandomPolicy(venv, int(arg or 0))
    if kind in ("agent", "agent_best"):
        from vortex_gym.train import AgentPolicy

        return AgentPolicy.load(arg, best=kind == "agent_best")
    raise SystemExit(f"unknown policy {spec!r}")


class PerEnv:
    """One instance of a stateful baseline per env of a batch (hysteresis holds a formation
    per env), each acting on its own row."""

    def __init__(self, venv: Any, make: Callable[[], Any]) -> None:
        self.n = venv.num_envs
        self.policies = [make() for _ in range(self.n)]

    def predict(self, obs: np.ndarray, **_: Any) -> tuple[np.ndarray, None]:
        rows = []
        for i, p in enumerate(self.policies):
            rows.append(np.asarray(p.core_policy.act_batch(p._core, i, np.ascontiguousarray(obs[i])), dtype=np.float32))
        return np.stack(rows), None


def run_policy(scenario: str, spec: str, seeds: list[int], env_kwargs: dict[str, Any]) -> dict[str, Any]:
    env_id = IDS[scenario]
    kind, _, arg = spec.partition(":")
    agent = None
    if kind in ("agent", "agent_best"):
        from vortex_gym.train import AgentPolicy

        # An agent trained with the dict observation or the turn option acts in envs with
        # the same spaces (its run.json says which); a recurrent agent's LSTM state is
        # carried below (state, episode_start).
        agent = AgentPolicy.load(arg, best=kind == "agent_best")
        opts = agent.env_kwargs
        env_kwargs = {**env_kwargs, **opts}
        if "action" in opts:
            env_kwargs["action"] = {**dict(env_kwargs.get("action") or {}), **opts["action"]}
    venv = gym.make_vec(
        env_id, len(seeds), vectorization_mode="vector_entry_point", autoreset_mode=AutoresetMode.DISABLED,
        compute_xi_true=True, **env_kwargs,
    )  # fmt: skip
    policy = agent if agent is not None else make_policy(spec, venv, scenario)
    obs, info = venv.reset(seed=seeds)
    errors, xis, times = [info["estimate_error"].copy()], [], [info["time"].copy()]
    state, start = None, np.ones(len(seeds), dtype=bool)
    spent, decisions = 0.0, 0
    terminated = np.zeros(len(seeds), dtype=bool)
    while not terminated.all():
        t0 = time.perf_counter()
        actions, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
        spent += time.perf_counter() - t0
        decisions += 1
        obs, _, terminated, _, info = venv.step(actions)
        start = np.zeros(len(seeds), dtype=bool)
        errors.append(info["estimate_error"].copy())
        xis.append(np.minimum(np.log10(info["xi_true"]), 12.0))
        times.append(info["time"].copy())
    venv.close()
    err = np.array(errors).T  # (seeds, decisions + 1)
    t = np.array(times)[:, 0]
    below = err < BAR
    tt: list[float | None] = []
    for row in below:
        stays = np.flatnonzero(~row)
        k = 0 if stays.size == 0 else stays[-1] + 1
        tt.append(float(t[k]) if k < len(t) else None)
    return {
        "seeds": seeds,
        "t": t.tolist(),
        "error_curve": err.tolist(),
        "final_error": err[:, -1].tolist(),
        "mean_error": err[:, 1:].mean(axis=1).tolist(),
        "time_to_5pct": tt,
        "mean_log10_xi": np.array(xis).T.mean(axis=1).tolist(),
        "wall_s_per_decision": spent / max(decisions * len(seeds), 1),
    }


def bca(x: np.ndarray, seed: int = 0) -> tuple[float, float]:
    """95 % BCa interval of the mean (the mean itself when the sample has no spread)."""
    from scipy.stats import bootstrap

    x = np.asarray(x, dtype=float)
    if np.ptp(x) == 0:
        return float(x[0]), float(x[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = bootstrap((x,), np.mean, method="BCa", confidence_level=0.95, n_resamples=9999, random_state=seed)
    lo, hi = r.confidence_interval
    if not (np.isfinite(lo) and np.isfinite(hi)):
        r = bootstrap((x,), np.mean, method="percentile", confidence_level=0.95, n_resamples=9999, random_state=seed)
        lo, hi = r.confidence_interval
    return float(lo), float(hi)


def time_summary(tt: list[float | None], t_final: float) -> dict[str, Any]:
    reached = sorted(x for x in tt if x is not None)
    n = len(tt)
    # Censoring only at T_final, after every event: KM equals the empirical survival curve.
    median = reached[(n + 1) // 2 - 1] if len(reached) >= (n + 1) // 2 else None
    restricted = [x if x is not None else t_final for x in tt]
    return {"reached": len(reached), "n": n, "km_median": median, "restricted_mean": float(np.mean(restricted)),
            "restricted_mean_ci": bca(np.array(restricted))}  # fmt: skip


def summarise(results: dict[str, dict[str, Any]], reference: str = "planner") -> dict[str, Any]:
    out: dict[str, Any] = {}
    ref = results.get(reference)
    for name, r in results.items():
        t_final = r["t"][-1]
        s: dict[str, Any] = {"wall_ms_per_decision": 1e3 * r["wall_s_per_decision"]}
        for key in ("final_error", "mean_error", "mean_log10_xi"):
            x = np.array(r[key])
            s[key] = {"mean": float(x.mean()), "ci": bca(x)}
        s["time_to_5pct"] = time_summary(r["time_to_5pct"], t_final)
        if ref is not None and name != reference:
            for key in ("final_error", "mean_error"):
                d = np.array(r[key]) - np.array(ref[key])
                wins, ties = int((d < -TOL).sum()), int((np.abs(d) <= TOL).sum())
                s[f"{key}_vs_{reference}"] = {
                    "mean_diff": float(d.mean()), "ci": bca(d), "wins": wins, "ties": ties,
                    "losses": len(d) - wins - ties, "p_improvement": (wins + 0.5 * ties) / len(d),
                }  # fmt: skip
        out[name] = s
    return out


def is_classical(name: str) -> bool:
    """A baseline policy (not a trained agent, not the truth-aware diagnostic)."""
    return not name.startswith(("agent", "oracle"))


def strongest_classical(results: dict[str, dict[str, Any]]) -> str | None:
    """The classical row (fixed formations included) of least mean mission-mean error."""
    classical = {k: float(np.mean(r["mean_error"])) for k, r in results.items() if is_classical(k)}
    return min(classical, key=classical.__getitem__) if classical else None


def versus(results: dict[str, dict[str, Any]], selected: str | None = None) -> dict[str, Any]:
    """Every agent's mission-mean error against the strongest classical baseline of the
    scenario (the lowest mean among the baselines flown) and against the oracle row, paired
    per seed: mean difference with its BCa interval, relative gain 1 − agent / reference,
    win / tie / loss. The selected agent (chosen on the validation seeds) is marked."""
    best = strongest_classical(results)
    refs = {"strongest classical": best} if best else {}
    oracle = [k for k in results if k.startswith("oracle")]
    if oracle:
        refs["oracle"] = oracle[0]
    out: dict[str, Any] = {}
    for name, r in results.items():
        if not name.startswith("agent"):
            continue
        for label, ref in refs.items():
            a, b = np.array(r["mean_error"]), np.array(results[ref]["mean_error"])
            d = a - b
            wins, ties = int((d < -TOL).sum()), int((np.abs(d) <= TOL).sum())
            out.setdefault(name, {})[label] = {
                "reference": ref, "mean_diff": float(d.mean()), "ci": bca(d), "gain": float(1 - a.mean() / b.mean()),
                "wins": wins, "ties": ties, "losses": len(d) - wins - ties, "selected": name == selected,
            }  # fmt: skip
    return out


def headline_of(scenario: str, results: dict[str, dict[str, Any]], vs: dict[str, Any], selection: dict[str, Any]) -> dict[str, Any]:
    """What the README states per scenario: the strongest classical row, the selected agent
    and how they compare, and the best row overall (the diagnostic oracle excluded)."""
    def row(name: str) -> dict[str, Any]:
        x = np.array(results[name]["mean_error"])
        return {"name": name, "mission_mean": float(x.mean()), "ci": bca(x)}

    means = {k: float(np.mean(r["mean_error"])) for k, r in results.items() if not k.startswith("oracle")}
    best = strongest_classical(results)
    out: dict[str, Any] = {
        "strongest_classical": row(best) if best else None,
        "best_overall": min(means, key=means.__getitem__) if means else None,
        "selected_agent": None,
    }
    chosen = selection.get("selected") if selection else None
    if chosen and chosen in results:
        out["selected_agent"] = {**row(chosen), "validation_mission_mean": selection["scores"][chosen],
                                 "validation": selection, **vs.get(chosen, {})}  # fmt: skip
    oracle = [k for k in results if k.startswith("oracle")]
    if oracle:
        out["oracle"] = row(oracle[0])
    return out


def source_fingerprint() -> str:
    """SHA-256 over the sources that decide a classical row's episodes (``env_core/src``,
    ``baselines/src``, ``baselines/tables``) and the package version: ``--reuse`` takes rows
    only from a run with the same fingerprint."""
    import hashlib

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256(vortex_gym.__version__.encode())
    for folder in ("env_core/src", "baselines/src", "baselines/tables"):
        for f in sorted((root / folder).rglob("*")):
            if f.is_file():
                h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def table_for(spec: str, scenario: str) -> bool:
    """Whether a ``ce`` / ``bayes`` row has its table (the scenario's, or the one named)."""
    return (spec.partition(":")[2] or scenario) in formation_tables()


def row_name(spec: str, scenario: str) -> str:
    """The row's name: the policy with its settings spelled out (``ce`` → ``ce:adaptive``)."""
    import inspect

    kind, _, arg = spec.partition(":")
    if kind in ("agent", "agent_best"):
        return f"{kind}:{Path(arg).name}"
    if spec == "fixed_best":
        return "fixed_best:{:g},{:g}".format(*BEST_FIXED[scenario])
    if spec == "oracle":
        return f"oracle:{ORACLES[scenario]['oracle_seeds']} (diagnostic)"
    if kind in ("ce", "bayes") and not arg:
        return f"{kind}:{scenario}"
    defaults = {"eig": InformationGainPolicy, "planner_avg": AveragedPlanner}
    if kind in defaults and not arg:
        return f"{kind}:{inspect.signature(defaults[kind]).parameters['draws'].default}"
    return spec


def progress(items: list[str], scenario: str) -> Any:
    """A tqdm bar over the rows when stderr is a terminal; the plain list otherwise (each
    row then prints its one-line summary)."""
    if not sys.stderr.isatty():
        return items
    from tqdm import tqdm

    return tqdm(items, desc=scenario, unit="row", file=sys.stderr)


def validation_seeds(args: argparse.Namespace) -> list[int]:
    return list(range(VALIDATION_BASE, VALIDATION_BASE + args.validation_seeds))


def select_agent(scenario: str, specs: list[str], args: argparse.Namespace, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """Flies every agent row on the validation seeds and names the one of least mean
    mission-mean error (module docs); ``{}`` without agents or validation seeds."""
    seeds = validation_seeds(args)
    if not specs or not seeds:
        return {}
    scores = {}
    for spec in specs:
        scores[row_name(spec, scenario)] = float(np.mean(run_policy(scenario, spec, seeds, env_kwargs)["mean_error"]))
    selected = min(scores, key=scores.__getitem__)
    print(f"[{scenario}] selected agent (validation seeds {seeds[0]}..{seeds[-1] + 1}): {selected} "
          f"({scores[selected]:.4f})", file=sys.stderr, flush=True)  # fmt: skip
    return {"selected": selected, "scores": scores, "seeds": f"{seeds[0]}..{seeds[-1] + 1}"}


def versus_table(scenario: str, vs: dict[str, Any]) -> str:
    if not vs:
        return ""
    lines = [
        f"Agents against the strongest classical baseline and the oracle ({scenario}, paired per seed):",
        "",
        "| agent | reference | gain in mission-mean error | Δ [95 % BCa] | W/T/L |",
        "|---|---|---|---|---|",
    ]
    for name, rows in vs.items():
        for label, v in rows.items():
            mark = " (selected)" if v.get("selected") else ""
            lines.append(
                f"| {name}{mark} | {label}: {v['reference']} | {100 * v['gain']:+.1f} % | {v['mean_diff']:+.4f} "
                f"[{v['ci'][0]:+.4f}, {v['ci'][1]:+.4f}] | {v['wins']}/{v['ties']}/{v['losses']} |"
            )
    return "\n".join(lines)


def table(scenario: str, summary: dict[str, Any], n: int) -> str:
    lines = [
        f"### {scenario} ({n} seeds)",
        "",
        "| policy | mission-mean error [95 % BCa] | final error [95 % BCa] | reach 5 % | KM median / restricted mean time to 5 % (s) | mean log10 ξ | Δ mission-mean vs planner [95 % BCa] | W/T/L | P(improve) | ms / decision |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for name, s in summary.items():
        me, fe, tt, xi = s["mean_error"], s["final_error"], s["time_to_5pct"], s["mean_log10_xi"]
        vs = s.get("mean_error_vs_planner")
        med = "not reached" if tt["km_median"] is None else f"{tt['km_median']:.0f}"
        cmp_ = (f"{vs['mean_diff']:+.4f} [{vs['ci'][0]:+.4f}, {vs['ci'][1]:+.4f}] | {vs['wins']}/{vs['ties']}/{vs['losses']} | "
                f"{vs['p_improvement']:.2f}") if vs else "— | — | —"  # fmt: skip
        lines.append(
            f"| {name} | {me['mean']:.4f} [{me['ci'][0]:.4f}, {me['ci'][1]:.4f}] | {fe['mean']:.4f} "
            f"[{fe['ci'][0]:.4f}, {fe['ci'][1]:.4f}] | {tt['reached']}/{tt['n']} | {med} / ≥ {tt['restricted_mean']:.0f} | "
            f"{xi['mean']:.2f} | {cmp_} | {s['wall_ms_per_decision']:.1f} |"
        )
    return "\n".join(lines)


def family(name: str) -> str:
    """The family of a row, for the plot's selection: the planner and its variants, fixed
    formations, the table policies, information gain, random, agents, the oracle."""
    kind = name.partition(":")[0]
    return {
        "planner": "planner", "hysteresis": "planner", "planner_rho_R": "planner", "planner_avg": "planner",
        "fixed": "fixed", "fixed_best": "fixed", "ce": "table", "bayes": "table", "eig": "eig",
        "random": "random", "agent": "agent", "agent_best": "agent",
    }.get(kind, "oracle" if kind.startswith("oracle") else kind)  # fmt: skip


#: Rows drawn per family and panel (the best by mean mission-mean error); the table has all.
PER_FAMILY = {"planner": 2, "fixed": 1, "table": 2, "eig": 1, "random": 1, "agent": 2, "oracle": 1}


def plot_rows(res: dict[str, Any], head: dict[str, Any] | None = None) -> list[str]:
    """The rows a panel draws: the strongest classical row and the selected agent (from the
    scenario's headline), then the best few of each family (``PER_FAMILY``), one row per
    trained run (its final model or its best checkpoint, whichever scores better)."""
    must = [r["name"] for r in ((head or {}).get("strongest_classical"), (head or {}).get("selected_agent")) if r]
    by: dict[str, list[str]] = {}
    runs = set()
    for name in must + sorted(res, key=lambda k: float(np.mean(res[k]["mean_error"]))):
        run = name.partition(":")[2] if family(name) == "agent" else name
        if run in runs:
            continue
        runs.add(run)
        by.setdefault(family(name), []).append(name)
    return [n for fam, names in by.items() for n in names[: max(PER_FAMILY.get(fam, 1), sum(m in names for m in must))]]


def colour_key(name: str) -> str:
    """One colour per policy across the panels: ``ce:adaptive`` and ``ce:hard`` are one."""
    kind = name.partition(":")[0]
    return kind if kind in ("ce", "bayes") else name


def plot(
    results: dict[str, dict[str, dict[str, Any]]], path: Path, select: bool = True, headline: dict[str, Any] | None = None
) -> None:
    """Error versus mission time, one panel per scenario: the best few rows per family
    (every row with ``select=False``), one colour per policy across the panels, the legend
    below the panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    drawn = {sc: (plot_rows(res, (headline or {}).get(sc)) if select else list(res)) for sc, res in results.items()}
    names = sorted({n for rows in drawn.values() for n in rows}, key=lambda n: (family(n), n))
    keys = sorted({colour_key(n) for n in names}, key=lambda k: (family(k), k))
    cmap = plt.get_cmap("tab20" if len(keys) > 10 else "tab10")
    colour = {n: cmap(keys.index(colour_key(n)) % cmap.N) for n in names}
    style = {"agent": "-", "oracle": ":", "table": "-", "eig": "-."}
    fig, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 4.6), squeeze=False)
    for ax, (scenario, res) in zip(axes[0], results.items()):
        for name in drawn[scenario]:
            r = res[name]
            err = np.array(r["error_curve"])
            t = np.array(r["t"])
            m = err.mean(axis=0)
            half = 1.96 * err.std(axis=0, ddof=1) / np.sqrt(len(err)) if len(err) > 1 else 0 * m
            lw = 2.0 if family(name) in ("agent", "table", "eig") else 1.3
            ax.plot(t, m, label=name, lw=lw, color=colour[name], ls=style.get(family(name), "--"))
            ax.fill_between(t, np.maximum(m - half, 1e-6), m + half, color=colour[name], alpha=0.10)
        ax.set_yscale("log")
        ax.set_xlabel("mission time (s)")
        ax.set_ylabel("normalised error ‖(Ω̂ − Ω)/span‖")
        ax.set_title(f"{scenario}: mean over seeds, 95 % band")
        ax.axhline(BAR, color="k", lw=0.6, ls=":")
    handles = {}
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    order = [n for n in names if n in handles]
    fig.legend([handles[n] for n in order], order, loc="lower center", ncol=min(4, len(order)), fontsize=8, frameon=False)
    rows = (len(order) + 3) // 4
    fig.tight_layout(rect=(0, 0.012 + 0.042 * rows, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def agents(models: Path, scenario: str, everywhere: bool) -> list[str]:
    if not models.is_dir():
        return []
    out = []
    for run in sorted(models.glob("*/run.json")):
        trained_on = json.loads(run.read_text())["settings"]["scenario"]
        # Elsewhere only where it can act: the observation's length depends on N.
        if trained_on == scenario or (everywhere and n_vehicles(trained_on) == n_vehicles(scenario)):
            out += [f"agent:{run.parent}", f"agent_best:{run.parent}"]
    return out


def n_vehicles(scenario: str) -> int:
    env = gym.make(IDS[scenario])
    try:
        return int(env.unwrapped.config["n_vehicles"])
    finally:
        env.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", default="adaptive,hard", help="comma-separated, or `all` (paper, random, hard, adaptive)")
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--seed-base", type=int, default=2_000_000)
    p.add_argument("--policies", default=DEFAULT_POLICIES)
    p.add_argument("--models", default="models")
    p.add_argument("--agents-everywhere", action="store_true", help="run every agent on every scenario")
    p.add_argument("--env-kwargs", default="{}", help="JSON of EnvConfig overrides for every scenario (e.g. a cheap grid)")
    p.add_argument("--oracle", action="append", default=[], metavar="SCENARIO=PATH",
                   help="add the truth-aware oracle row (a diagnostic) from a scenario_study JSON on the same seeds")  # fmt: skip
    p.add_argument("--validation-seeds", type=int, default=50,
                   help="episodes per agent row for the agent selection (seeds 1 500 000 + k; 0: no selection)")  # fmt: skip
    p.add_argument("--summary", default="", help="also write the headline per scenario (strongest classical, selected agent) here")  # fmt: skip
    p.add_argument("--reuse", default="", metavar="JSON",
                   help="take the classical rows of an earlier benchmark JSON on the same seeds instead of flying them again")  # fmt: skip
    p.add_argument("--out", default="out/benchmark.json")
    p.add_argument("--replot", metavar="JSON", help="only draw the error-versus-time plot of a written benchmark JSON to --out (a .png)")  # fmt: skip
    p.add_argument("--rows", default="", help="with --replot: `scenario=policy,policy;scenario=...` (default every row)")  # fmt: skip
    args = p.parse_args(argv)
    if args.replot:
        doc = json.loads(Path(args.replot).read_text())
        keep = dict(item.split("=", 1) for item in args.rows.split(";") if item)
        scenarios = [k for k in keep] or list(doc["summary"])
        rows = {sc: {k: doc[sc][k] for k in (split_policies(keep[sc]) if sc in keep else doc[sc])} for sc in scenarios}
        plot(rows, Path(args.out), select=not keep, headline=doc.get("headline"))
        return 0
    seeds = list(range(args.seed_base, args.seed_base + args.seeds))
    for item in args.oracle:
        scenario, _, path = item.partition("=")
        study = json.loads(Path(path).read_text())
        if study.get("scenario") != scenario or list(study.get("seeds", [])) != seeds:
            raise SystemExit(f"--oracle {item}: the study must be of scenario {scenario!r} on seeds {seeds[0]}..{seeds[-1] + 1}")
        if not study.get("oracle_choice"):
            raise SystemExit(f"--oracle {item}: the study has no oracle (run it with --oracle-seeds K > 0)")
        ORACLES[scenario] = study
    env_kwargs = json.loads(args.env_kwargs)
    reuse: dict[str, Any] = json.loads(Path(args.reuse).read_text()) if args.reuse else {}
    if reuse:
        meta = reuse.get("meta") or {}
        if meta.get("env_kwargs") != env_kwargs:
            raise SystemExit(f"--reuse {args.reuse}: written with other --env-kwargs (or without a record of them)")
        if meta.get("source") != source_fingerprint():
            raise SystemExit(f"--reuse {args.reuse}: written by other sources of env_core / baselines / their tables")
    results: dict[str, dict[str, Any]] = {}
    summaries: dict[str, Any] = {}
    comparisons: dict[str, Any] = {}
    headline: dict[str, Any] = {}
    md = []
    started = time.perf_counter()
    scenario_list = list(IDS) if args.scenarios == "all" else args.scenarios.split(",")
    for scenario in scenario_list:
        if scenario not in IDS:
            raise SystemExit(f"unknown scenario {scenario!r}: allowed {', '.join(IDS)}")
        specs = split_policies(args.policies) + agents(Path(args.models), scenario, args.agents_everywhere)
        if scenario in ORACLES:
            specs.append("oracle")
        specs = [sp for sp in specs if sp.partition(":")[0] not in ("ce", "bayes") or table_for(sp, scenario)]
        selection = select_agent(scenario, [sp for sp in specs if sp.startswith("agent")], args, env_kwargs)
        res = {}
        bar = progress(specs, scenario)
        for spec in bar:
            t0 = time.perf_counter()
            name = row_name(spec, scenario)
            old = reuse.get(scenario, {}).get(name)
            if old is not None and is_classical(name) and old.get("seeds") == seeds:
                res[name] = old  # the same sources fly the same episodes (checked): reused (--reuse)
            else:
                res[name] = run_policy(scenario, spec, seeds, env_kwargs)
            if spec == "oracle":
                # The same episodes as the Rust study's: its oracle errors (up to the order of
                # the 8-term mean's sum).
                gap = np.max(np.abs(np.array(res[name]["mean_error"]) - ORACLES[scenario]["oracle_mission_mean"]))
                if gap > 1e-12:
                    raise SystemExit(f"[{scenario}] the oracle's errors differ from the study's by up to {gap:.3g}")
            line = f"[{scenario}] {name}: mission-mean error {np.mean(res[name]['mean_error']):.4f} ({time.perf_counter() - t0:.0f} s)"
            if hasattr(bar, "write"):
                bar.write(line, file=sys.stderr)
            else:
                print(line, file=sys.stderr, flush=True)
        results[scenario] = res
        summaries[scenario] = summarise(res)
        comparisons[scenario] = versus(res, selection.get("selected") if selection else None)
        headline[scenario] = headline_of(scenario, res, comparisons[scenario], selection)
        md.append((table(scenario, summaries[scenario], len(seeds)) + "\n\n" + versus_table(scenario, comparisons[scenario])).strip())
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"seeds": seeds, "validation_seeds": validation_seeds(args), "wall_s": time.perf_counter() - started,
            "command": " ".join(sys.argv), "env_kwargs": env_kwargs, "source": source_fingerprint()}  # fmt: skip
    doc = {**results, "summary": summaries, "versus": comparisons, "headline": headline, "meta": meta}
    out.write_text(json.dumps(doc))
    if args.summary:
        summary_path = Path(args.summary)
        summary_path.parent.mkdir(parents=True, exist_ok=True)
        summary_path.write_text(json.dumps({**headline, "meta": meta}, indent=1) + "\n")
    text = "\n\n".join(md)
    out.with_suffix(".md").write_text(text + "\n")
    plot(results, out.with_suffix(".png"), headline=headline)
    print(text)
    print(f"\nwrote {out}, {out.with_suffix('.md')}, {out.with_suffix('.png')} in {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
