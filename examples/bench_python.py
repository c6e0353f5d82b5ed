"""Steps per second of the env through Python against the Rust env alone, in one run.

Not a timed test: a benchmark that prints its figures and a markdown table for the README.

1. **One env** — the same config stepped by the Rust example ``bench_env`` (the Rust env
   alone), through ``vortex_gym._core.Env`` and through ``gymnasium.make(...)``, on the
   ``paper`` scenario (50³ grid, 500 dt steps per decision) and on a *cheap* config
   (8³ grid, ``t_opt = dt``: one dt step per decision) where the Rust work is small enough
   for the Python overhead to show. Overhead = Python µs/step − Rust µs/step, paired per
   round (the sides of a round step the same seeded trajectory), median over the rounds.
2. **Vector env** — ``gymnasium.make_vec(id, n, vectorization_mode="vector_entry_point")``
   for n = 1, 2, 4, 8 against the Rust ``Batch`` of the same n (``bench_env --batch n``),
   on both configs: env-steps/s, speed-up over n = 1, Python µs per call.
3. **Speed-up, paired** — the figure the targets use: ``make_vec(n = 2 × cores)`` against
   ``make_vec(1)``, and the Rust ``Batch`` of the same sizes (``bench_env --batch n --pair 1``),
   each pair built once and timed in alternation, block by block (the side going first
   alternates), every block whole episodes of every env. On a host whose load changes
   within a second, separate runs of the two sizes (section 2) can land in different
   states; a pair shares one. Reported: the min–median–max of the per-pair ratios and the
   ratio of the two sides' fastest blocks.
4. **Where the Python time goes** — the pieces of the Python layer timed without any Rust
   work (``timeit``, stub cores).

Every side is seeded (seed 0; a batch seeds env i with i), warmed up, and times steps only:
resets run with the clock stopped (a vector env's reset-only call after every env ended is
not timed either), exactly as ``bench_env`` does.

    make bench-python                      # = .venv/bin/python examples/bench_python.py
    .venv/bin/python examples/bench_python.py [--rounds R] [--vec-rounds R] [--scale S]
        [--threads T] [--json PATH]

Needs the package built from the current tree (``make develop``; ``make bench-python`` does
it) and cargo on the PATH. About 30 s on 2 quiet cores.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import time
import timeit
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np

import vortex_gym
from vortex_gym import _core

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benches"))
from benchutil import cpu_busy, half_range, median  # noqa: E402
ENV_ID = "vortex_gym/VortexSamplingPaper-v0"
SCENARIO = "paper"
#: ρ = 30, R = 10 under the default action bounds (bench_env's default action).
ACTION = np.array([-0.25, -5.0 / 7.0], dtype=np.float64)
SEED = 0
#: One dt step per decision and an 8³ grid: the Rust work per step is tens of µs, so the
#: Python overhead is resolvable. 10 000 decisions per episode: no reset while timing.
CHEAP: dict[str, Any] = {
    "t_opt": 0.1,
    "t_final": 1000.0,
    "filter": {
        "grid": {
            "axes": [
                {"lower": 2, "upper": 100, "n": 8},
                {"lower": 0.02, "upper": 1, "n": 8},
                {"lower": 0.02, "upper": 1, "n": 8},
            ]
        }
    },
}
CONFIGS: dict[str, dict[str, Any]] = {"paper": {}, "cheap": CHEAP}
LABELS = {
    "paper": "paper (50³ grid, 500 dt/decision)",
    "cheap": "cheap (8³ grid, 1 dt/decision)",
}
#: Per config: (warm-up steps, steps per block, blocks) of the one-env runs.
ONE_ENV_PLAN = {"paper": (1, 8, 3), "cheap": (200, 500, 10)}
#: Per config: (warm-up calls, env steps per block, blocks) of the vector runs.
VEC_PLAN = {"paper": (1, 24, 3), "cheap": (20, 1600, 3)}
VEC_SIZES = (1, 2, 4, 8)
#: Pairs (blocks per side) of the paired speed-up, paper config.
PAIRS = 16

CARGO_BASE = ["cargo", "run", "--release", "--locked", "-q", "-p", "env_core", "--example", "bench_env", "--"]
COMMANDS: list[str] = []


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# Rust side --------------------------------------------------------------------------------


def rust_bench(
    overrides: dict[str, Any], steps: int, warmup: int, repeats: int, batch: int = 0, threads: int = 0,
    pair: int = 0, pin: str = "off",
) -> dict[str, Any]:
    """One run of ``bench_env``: its JSON line."""
    args = [
        "--scenario", SCENARIO,
        "--overrides", json.dumps(overrides, separators=(",", ":")),
        "--steps", str(steps),
        "--warmup", str(warmup),
        "--repeats", str(repeats),
        "--seed", str(SEED),
        "--action", f"{float(ACTION[0])!r},{float(ACTION[1])!r}",
    ]  # fmt: skip
    if batch:
        args += ["--batch", str(batch), "--threads", str(threads)]
    if pair:
        args += ["--pair", str(pair)]
    if pin != "off":
        args += ["--pin", pin]
    cmd = CARGO_BASE + args
    line = shlex.join(cmd)
    if line not in COMMANDS:
        COMMANDS.append(line)
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"bench_python: `{line}` failed ({out.returncode}):\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# Python side ------------------------------------------------------------------------------


class Episodes:
    """Calls ``step`` in timed stretches; every ``ep_len`` calls, ``reset`` with the clock stopped.

    ``step`` returns something whose element 2 is ``terminated`` (an env's tuple or a vector
    env's); the end of every episode is checked against it.
    """

    def __init__(self, step: Callable[[], Any], reset: Callable[[], Any], ep_len: int) -> None:
        self.step, self.reset, self.ep_len, self.pos = step, reset, ep_len, 0

    def run(self, calls: int) -> float:
        """Seconds spent in ``calls`` steps (resets excluded)."""
        elapsed, left, step = 0, calls, self.step
        while left:
            if self.pos == self.ep_len:
                self.reset()
                self.pos = 0
            k = min(left, self.ep_len - self.pos)
            t0 = time.perf_counter_ns()
            for _ in range(k):
                r = step()
            elapsed += time.perf_counter_ns() - t0
            self.pos += k
            left -= k
            if self.pos == self.ep_len and not np.all(r[2]):
                raise RuntimeError(f"episode did not end after {self.ep_len} steps")
        return elapsed * 1e-9


def py_blocks(ep: Episodes, warmup: int, calls_per_block: int, blocks: int, steps_per_call: int = 1) -> list[float]:
    """µs per env step of each block, after ``warmup`` untimed calls."""
    if warmup:
        ep.run(warmup)
    return [ep.run(calls_per_block) * 1e6 / (calls_per_block * steps_per_call) for _ in range(blocks)]


def one_env_python(kind: str, overrides: dict[str, Any], warmup: int, steps: int, blocks: int) -> list[float]:
    if kind == "core":
        core = vortex_gym.envs.make_core_env(SCENARIO, None, **overrides)
        core.reset(SEED)
        ep_len = core.decisions
        ep = Episodes(lambda: core.step(ACTION), lambda: core.reset(None), ep_len)
    else:
        env: Any = gym.make(ENV_ID, **overrides)
        env.reset(seed=SEED)
        ep_len = env.unwrapped.core.decisions
        ep = Episodes(lambda: env.step(ACTION), lambda: env.reset(), ep_len)
    return py_blocks(ep, warmup, steps, blocks)


def vec_python(
    n: int, overrides: dict[str, Any], warmup: int, steps: int, blocks: int, threads: int
) -> tuple[list[float], Any]:
    venv: Any = gym.make_vec(ENV_ID, n, vectorization_mode="vector_entry_point", threads=threads, **overrides)
    venv.reset(seed=SEED)
    actions = np.tile(ACTION, (n, 1))
    decisions = vortex_gym.envs.make_core_env(SCENARIO, None, **overrides).decisions
    # Next-step autoreset: the call after the one where every env ended only resets (untimed).
    ep = Episodes(lambda: venv.step(actions), lambda: venv.step(actions), decisions)
    calls = -(-steps // n)
    return py_blocks(ep, warmup, calls, blocks, steps_per_call=n), venv


def speedup_stats(slow_us: list[float], fast_us: list[float]) -> dict[str, Any]:
    """Per-pair ratios ``slow / fast`` of µs per env step, as min–median–max, and the ratio
    of the two sides' fastest blocks."""
    ratios = [a / b for a, b in zip(slow_us, fast_us)]
    return {
        "speedup_min_median_max": [min(ratios), median(ratios), max(ratios)],
        "speedup_of_minima": min(slow_us) / min(fast_us),
        "speedup_repeats": ratios,
        "us_per_step": [median(slow_us), median(fast_us)],
    }


def vec_pair_python(n: int, overrides: dict[str, Any], pairs: int, threads: int) -> dict[str, Any]:
    """``make_vec(1)`` and ``make_vec(n)`` timed in alternation: one block each per pair, every
    block ``n`` whole episodes of env steps (``n`` episodes of the one env, one of each of the
    ``n``), the side going first alternating."""
    decisions = vortex_gym.envs.make_core_env(SCENARIO, None, **overrides).decisions
    sides = {}
    for k in (1, n):
        venv: Any = gym.make_vec(ENV_ID, k, vectorization_mode="vector_entry_point", threads=threads, **overrides)
        venv.reset(seed=SEED)
        actions = np.tile(ACTION, (k, 1))
        ep = Episodes(lambda v=venv, a=actions: v.step(a), lambda v=venv, a=actions: v.step(a), decisions)
        ep.run(1)  # warm-up
        sides[k] = (venv, ep)
    us: dict[int, list[float]] = {1: [], n: []}
    for p in range(pairs):
        for k in ((1, n) if p % 2 == 0 else (n, 1)):
            calls = decisions * n // k
            us[k].append(sides[k][1].run(calls) * 1e6 / (calls * k))
    out = speedup_stats(us[1], us[n])
    out["py_threads"] = sides[n][0].unwrapped.core.threads
    out["py_pinned_threads"] = sides[n][0].unwrapped.core.pinned_threads
    for venv, _ in sides.values():
        venv.close()
    return out


def pair_section(n: int, pairs: int, threads: int) -> dict[str, Any]:
    """Section 3 (module docs), paper config: Rust first, then Python."""
    ov = CONFIGS["paper"]
    decisions = vortex_gym.envs.make_core_env(SCENARIO, None, **ov).decisions
    log(f"  paired speed-up, paper: Rust Batch({n}) against Batch(1), {pairs} pairs")
    out = rust_bench(ov, decisions * n, 1, pairs, batch=n, threads=threads, pair=1)
    rust = speedup_stats(out["pair"]["us_per_step_repeats"], out["us_per_step_repeats"])
    rust["threads"] = out["threads"]
    log(f"  paired speed-up, paper: make_vec({n}) against make_vec(1), {pairs} pairs")
    py = vec_pair_python(n, ov, pairs, threads)
    log(f"  paired speed-up, paper: Rust Batch({n}) against Batch(1), workers pinned (--pin auto), {pairs} pairs")
    out = rust_bench(ov, decisions * n, 1, pairs, batch=n, threads=threads, pair=1, pin="auto")
    pinned = speedup_stats(out["pair"]["us_per_step_repeats"], out["us_per_step_repeats"])
    pinned["pinned_threads"] = out["pinned_threads"]
    return {"n": n, "rust": rust, "py": py, "rust_pinned": pinned}


# Where the Python time goes ---------------------------------------------------------------


class _StubEnvCore:
    """Stands in for ``_core.Env`` in a ``VortexSamplingEnv``: returns a cached step result."""

    def __init__(self, result: tuple) -> None:
        self.result = result

    def step(self, action: Any) -> tuple:
        return self.result


class _StubBatchCore:
    """Stands in for ``_core.Batch`` in a ``VortexVectorEnv``: no work, cached infos."""

    def __init__(self, infos: dict) -> None:
        self._infos = infos

    def step(self, a: Any, obs: Any, rewards: Any, terminated: Any, truncated: Any) -> Any:
        return None

    def infos(self) -> dict:
        return self._infos


def best_us(fn: Callable[[], Any], number: int = 20000, repeat: int = 7) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def breakdown(overrides: dict[str, Any], n_vec: int = 4) -> dict[str, float]:
    """µs of each piece of the Python layer, no Rust stepping involved."""
    out: dict[str, float] = {}
    env: Any = gym.make(ENV_ID, **overrides)
    env.reset(seed=SEED)
    result = env.unwrapped.core.step(ACTION)
    env.step(ACTION)  # PassiveEnvChecker's one-off checks
    core = env.unwrapped.core
    out["core.info() (the info dict, built in Rust)"] = best_us(core.info)
    out["as_action(a) (np.asarray + checks)"] = best_us(lambda: vortex_gym.envs.as_action(ACTION))
    stub = _StubEnvCore(result)
    env.unwrapped.core = stub
    try:
        t_stub = best_us(lambda: stub.step(ACTION))
        t_body = best_us(lambda: env.unwrapped.step(ACTION))
        t_full = best_us(lambda: env.step(ACTION))
    finally:
        env.unwrapped.core = core
    out["VortexSamplingEnv.step body (as_action, _observe, float/bool)"] = t_body - t_stub
    out["gymnasium wrappers (OrderEnforcing + PassiveEnvChecker)"] = t_full - t_body

    venv: Any = gym.make_vec(ENV_ID, n_vec, vectorization_mode="vector_entry_point", **overrides)
    venv.reset(seed=SEED)
    actions = np.tile(ACTION, (n_vec, 1))
    venv.step(actions)
    vcore = venv.unwrapped.core
    out[f"Batch.infos() (n = {n_vec}: 14 numpy arrays, built in Rust)"] = best_us(vcore.infos, number=5000)
    vstub = _StubBatchCore(vcore.infos())
    # Every attribute holding the batch (the vector env's, and its buffer helper's if any).
    holders = [h for h in (venv.unwrapped, getattr(venv.unwrapped, "_buf", None)) if h is not None and hasattr(h, "core")]
    for h in holders:
        h.core = vstub
    try:
        t_vstub = best_us(lambda: (vstub.step(actions, None, None, None, None), vstub.infos()), number=5000)
        t_vbody = best_us(lambda: venv.step(actions), number=5000)
    finally:
        for h in holders:
            h.core = vcore
    out[f"VortexVectorEnv.step body (n = {n_vec}: actions check, `_with_masks`, 4 copies)"] = t_vbody - t_vstub
    venv.close()
    env.close()
    return out


# Run --------------------------------------------------------------------------------------


def rotated(items: list[str], k: int) -> list[str]:
    """``items`` rotated by ``k``: the sides take turns at going first."""
    k %= len(items)
    return items[k:] + items[:k]


def summarize(rounds_rust: list[list[float]], rounds_py: list[list[float]]) -> dict[str, Any]:
    """Medians and minima of the blocks; overhead paired per round, median over rounds.

    ``noise_us``: half the range of the Rust side's round medians (the same work each round).
    """
    r_all = [x for r in rounds_rust for x in r]
    p_all = [x for r in rounds_py for x in r]
    paired = [median(p) - median(r) for r, p in zip(rounds_rust, rounds_py)]
    medians = [median(r) for r in rounds_rust]
    return {
        "rust_us": median(r_all),
        "py_us": median(p_all),
        "rust_min_us": min(r_all),
        "py_min_us": min(p_all),
        "overhead_us": median(paired),
        "overhead_min_us": min(p_all) - min(r_all),
        "overhead_rounds_us": paired,
        "rust_round_medians": medians,
        "noise_us": half_range(medians),
        "py_noise_us": half_range([median(p) for p in rounds_py]),
    }


def one_env_section(rounds: int, scale: float) -> dict[str, Any]:
    res: dict[str, Any] = {}
    for name, ov in CONFIGS.items():
        warmup, steps, blocks = ONE_ENV_PLAN[name]
        steps = max(1, round(steps * scale))
        runs: dict[str, list[list[float]]] = {"rust": [], "core": [], "gym": []}
        for r in range(rounds):
            log(f"  one env, {name}: round {r + 1}/{rounds}")
            for side in rotated(["rust", "core", "gym"], r):
                if side == "rust":
                    runs[side].append(rust_bench(ov, steps, warmup, blocks)["us_per_step_repeats"])
                else:
                    runs[side].append(one_env_python(side, ov, warmup, steps, blocks))
        res[name] = {kind: summarize(runs["rust"], runs[kind]) for kind in ("core", "gym")}
    return res


def vec_section(rounds: int, scale: float, threads: int) -> dict[str, Any]:
    res: dict[str, Any] = {}
    for name, ov in CONFIGS.items():
        warmup, steps, blocks = VEC_PLAN[name]
        steps = max(1, round(steps * scale))
        runs: dict[int, dict[str, list[list[float]]]] = {n: {"rust": [], "py": []} for n in VEC_SIZES}
        info: dict[int, dict[str, Any]] = {n: {} for n in VEC_SIZES}
        for r in range(rounds):
            log(f"  vector, {name}: round {r + 1}/{rounds}, n = {', '.join(map(str, VEC_SIZES))}")
            for n in VEC_SIZES:
                for side in rotated(["rust", "py"], r):
                    if side == "rust":
                        out = rust_bench(ov, steps, warmup, blocks, batch=n, threads=threads)
                        runs[n]["rust"].append(out["us_per_step_repeats"])
                        info[n]["threads"] = out["threads"]
                        info[n]["resets_in_timing"] = info[n].get("resets_in_timing", 0) + out["resets_in_timing"]
                    else:
                        py, venv = vec_python(n, ov, warmup, steps, blocks, threads)
                        runs[n]["py"].append(py)
                        info[n]["py_threads"] = venv.unwrapped.core.threads
                        venv.close()
        res[name] = {}
        for n in VEC_SIZES:
            row = summarize(runs[n]["rust"], runs[n]["py"])
            row.update(info[n])
            res[name][n] = row
    return res


def fmt_rate(us: float) -> str:
    rate = 1e6 / us
    return f"{rate:,.0f}" if rate >= 100 else f"{rate:.1f}"


def fmt_us(us: float) -> str:
    return f"{us / 1000:.2f} ms" if abs(us) >= 1000 else f"{us:.1f} µs"


def fmt_over(us: float, noise: float) -> str:
    return f"{'+' if us >= 0 else '−'}{fmt_us(abs(us))} (±{fmt_us(noise)})"


def report(one: dict[str, Any], vec: dict[str, Any], parts: dict[str, float], meta: dict[str, Any]) -> str:
    lines: list[str] = []
    add = lines.append
    add(f"### Python against Rust (`make bench-python`: {meta['cores']} cores; {meta['load']})")
    add("")
    add("One env: steps/s (µs per step), seeded, resets untimed. Overhead = Python − Rust µs/step, "
        f"paired per round, median of {meta['rounds']} rounds; ± is half the range of the Rust "
        "round medians (the run-to-run noise of the same work):")  # fmt: skip
    add("")
    add("| config | Rust `Env` alone | `_core.Env` | overhead | `gymnasium.make` | overhead |")
    add("|---|---|---|---|---|---|")
    for name in CONFIGS:
        c, g = one[name]["core"], one[name]["gym"]
        add(
            f"| {LABELS[name]} | {fmt_rate(c['rust_us'])} ({fmt_us(c['rust_us'])}) "
            f"| {fmt_rate(c['py_us'])} ({fmt_us(c['py_us'])}) | {fmt_over(c['overhead_us'], c['noise_us'])} "
            f"| {fmt_rate(g['py_us'])} ({fmt_us(g['py_us'])}) | {fmt_over(g['overhead_us'], g['noise_us'])} |"
        )
    add("")
    for name in CONFIGS:
        rows = vec[name]
        r1, p1 = rows[1]["rust_us"], rows[1]["py_us"]
        add(f"Vector env, {LABELS[name]}: env-steps/s and speed-up over n = 1, Rust `Batch` "
            f"({rows[1]['threads']} threads) against `gymnasium.make_vec(..., "
            f"vectorization_mode=\"vector_entry_point\")`; Python per call = (Python − Rust) × n:")  # fmt: skip
        add("")
        add("| n | Rust per call | Rust `Batch` | speed-up | `make_vec` | speed-up | Python per call |")
        add("|---|---|---|---|---|---|---|")
        for n, row in rows.items():
            add(
                f"| {n} | {fmt_us(row['rust_us'] * n)} | {fmt_rate(row['rust_us'])} | {r1 / row['rust_us']:.2f}× "
                f"| {fmt_rate(row['py_us'])} | {p1 / row['py_us']:.2f}× "
                f"| {fmt_over(row['overhead_us'] * n, row['noise_us'] * n)} |"
            )
        add("")
    pr = meta.get("paired")
    if pr:
        n = pr["n"]
        add(f"Speed-up of {n} envs over one, paper config, **paired** ({len(pr['rust']['speedup_repeats'])} "
            f"pairs of alternating blocks of whole episodes; the ratio per pair, min–median–max, and "
            f"the ratio of the two sides' fastest blocks):")  # fmt: skip
        add("")
        add("| side | per-pair speed-up, min–median–max | of the fastest blocks |")
        add("|---|---|---|")
        for label, side in ((f"Rust `Batch({n})` / `Batch(1)` ({pr['rust']['threads']} threads)", pr["rust"]),
                            (f"`make_vec({n})` / `make_vec(1)`", pr["py"])):  # fmt: skip
            lo, mid, hi = side["speedup_min_median_max"]
            add(f"| {label} | {lo:.2f}–{mid:.2f}–{hi:.2f}× | {side['speedup_of_minima']:.2f}× |")
        add("")
    add("Where the Python time goes (no Rust stepping: `timeit`, best of 7, stub cores; cheap config):")
    add("")
    add("| piece | µs |")
    add("|---|---|")
    for k, v in parts.items():
        add(f"| {k} | {v:.2f} |")
    c = one["cheap"]["core"]
    info = next(v for k, v in parts.items() if k.startswith("core.info()"))
    add(f"| rest of `_core.Env.step` (PyO3 call, array extraction, GIL release, obs array, tuple) "
        f"= its overhead − the info dict | {c['overhead_us'] - info:.2f} |")  # fmt: skip
    if 4 in vec["cheap"]:
        row = vec["cheap"][4]
        py_parts = sum(v for k, v in parts.items() if "n = 4" in k)
        add(f"| rest of a `make_vec` call, n = 4 (PyO3 call of `Batch.step` with 5 arrays, GIL, "
            f"thread hand-off) = Python per call − the two n = 4 rows | "
            f"{row['overhead_us'] * 4 - py_parts:.2f} |")  # fmt: skip
    add("")
    return "\n".join(lines)


def design_checks(one: dict[str, Any], vec: dict[str, Any], cores: int, paired: dict[str, Any] | None = None) -> list[str]:
    """DESIGN.md's two figures on this run: PASS / FAIL, with the noise next to the margin."""
    out = []
    g, c = one["cheap"]["gym"], one["cheap"]["core"]
    verdict = "PASS" if g["overhead_us"] < 10.0 else "FAIL"
    if g["noise_us"] >= abs(10.0 - g["overhead_us"]):
        verdict += " (within the noise: rerun on a quiet machine)"
    out.append(
        f"Python overhead of one in-process step (cheap config, `gymnasium.make`): "
        f"{g['overhead_us']:+.1f} µs ± {g['noise_us']:.1f} (`_core.Env` alone {c['overhead_us']:+.1f} µs) "
        f"beyond {g['rust_us']:.1f} µs of Rust work (round medians "
        f"{', '.join(f'{x:.1f}' for x in g['rust_round_medians'])}): target < 10 µs: {verdict}"
    )
    n = 2 * cores
    paper = vec["paper"]
    if paired is not None and paired["n"] == n:
        # The paired figure (section 3): both sizes timed in alternation.
        vs_vec1 = paired["py"]["speedup_min_median_max"][1]
        vs_make = one["paper"]["gym"]["py_us"] / paired["py"]["us_per_step"][1]
        rust = paired["rust"]["speedup_min_median_max"][1]
        lo, _, hi = paired["py"]["speedup_min_median_max"]
        noisy = lo < 1.7 <= hi
        noise_note = f" (pairs range {lo:.2f}–{hi:.2f}×: a noisy host)"
        label = "paper config, paired"
    elif n in paper:
        vs_vec1 = paper[1]["py_us"] / paper[n]["py_us"]
        vs_make = one["paper"]["gym"]["py_us"] / paper[n]["py_us"]
        rust = paper[1]["rust_us"] / paper[n]["rust_us"]
        rel = sum(r["py_noise_us"] / r["py_us"] for r in (paper[1], paper[n]))
        noisy = abs(min(vs_vec1, vs_make) - 1.7) <= min(vs_vec1, vs_make) * rel
        noise_note = f" (within the noise, ±{100 * rel:.0f} %: rerun on a quiet machine)"
        label = "paper config"
    else:
        out.append(f"`make_vec` of 2 × cores = {n} envs: not among n = {VEC_SIZES}; not checked")
        return out
    worst = min(vs_vec1, vs_make)
    verdict = "PASS" if worst >= 1.7 else "FAIL"
    if noisy:
        verdict += noise_note
    if cores != 2:
        verdict += f" (measured on {cores} cores, not 2)"
    out.append(
        f"`make_vec` of 2 × cores = {n} envs ({label}): {vs_vec1:.2f}× `make_vec(n=1)`, "
        f"{vs_make:.2f}× one `gymnasium.make` env (Rust `Batch` alone: {rust:.2f}×): "
        f"target ≥ 1.7× (the lower of the two): {verdict}"
    )
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds of the one-env runs (default 5)")
    ap.add_argument("--vec-rounds", type=int, default=3, help="interleaved rounds of the vector runs (default 3)")
    ap.add_argument("--scale", type=float, default=1.0, help="multiply every step count (default 1)")
    ap.add_argument("--threads", type=int, default=0, help="Rust threads of the batches (0: one per core)")
    ap.add_argument("--pairs", type=int, default=PAIRS, help=f"pairs of the paired speed-up (default {PAIRS}; 0: skip it)")
    ap.add_argument("--json", type=Path, help="also write every figure to this JSON file")
    args = ap.parse_args()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    t_start = time.perf_counter()
    busy0 = cpu_busy()

    build = ["cargo", "build", "--release", "--locked", "-q", "-p", "env_core", "--example", "bench_env"]
    log(f"building: {shlex.join(build)}")
    subprocess.run(build, cwd=ROOT, check=True)

    log("one env (Rust alone, _core.Env, gymnasium.make):")
    one = one_env_section(args.rounds, args.scale)
    log("vector env (Rust Batch, gymnasium.make_vec):")
    vec = vec_section(args.vec_rounds, args.scale, args.threads)
    paired = pair_section(2 * cores, args.pairs, args.threads) if args.pairs else None
    log("where the Python time goes:")
    parts = breakdown(CHEAP)
    busy1 = cpu_busy()
    meta = {
        "cores": cores,
        "load": f"{100 * busy0:.0f} % / {100 * busy1:.0f} % of the CPUs busy before / after",
        "rounds": args.rounds,
        "python": platform.python_version(),
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
        "vortex_gym": vortex_gym.__version__,
        "seconds": time.perf_counter() - t_start,
        "paired": paired,
    }
    if max(busy0, busy1) > 0.25:
        print(f"**Warning: the machine was busy ({meta['load']}): "
              "the figures below are not reliable; rerun on a quiet machine.**\n")  # fmt: skip
    print(report(one, vec, parts, meta))
    for line in design_checks(one, vec, cores, paired):
        print(f"- {line}")
    print()
    print(f"Run: `make bench-python` (= `.venv/bin/python examples/bench_python.py`), {meta['seconds']:.0f} s. "
          "Rust side:")  # fmt: skip
    for c in COMMANDS:
        print(f"    {c}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        doc: dict[str, Any] = {"meta": meta, "one_env": one, "vector": {k: {str(n): r for n, r in v.items()} for k, v in vec.items()}}
        doc["breakdown_us"] = parts
        doc["paired"] = paired
        doc["commands"] = COMMANDS
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
