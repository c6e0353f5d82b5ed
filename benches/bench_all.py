"""`make bench`: every speed target of issue 11 in one invocation, one table of ratios.

In order: criterion for the Rust kernels (one env decision, the planner sweep), the NumPy
comparison (``benches/numpy_reference.py``: agreement checked first, then timing), Python
through Gymnasium and ``make_vec`` scaling (``examples/bench_python.py``), and how the cost
of a decision grows with the grid and with N (``examples/bench_env.rs`` with overrides).
Prints one Markdown table against the targets and writes ``bench/results.json``
(``{"<case>": {"rust_s", "numpy_s", "ratio", "target", ...}, "machine": {...}}``).

Figures are min / median / max over repeats: the development machine is shared, so the
median on a busy run can sit far from the quiet figure; the load is recorded with them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benches"))
from benchutil import cpu_busy, loadavg  # noqa: E402

PY = sys.executable
OUT = ROOT / "bench"

#: Targets of issue 11.
T_PLANNER = 20.0  # × the NumPy planner
T_STEP_MS = 2.0  # one decision, paper defaults, one core
T_SEG_ACC = 100.0  # × NumPy two-accumulator segment
T_SEG_BRUTE = 1000.0  # × NumPy brute-force segment
T_VEC = 1.8  # 4 envs on 2 cores over one env
T_OVERHEAD_US = 5.0  # Python per step


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run(cmd: list[str], **kw: Any) -> subprocess.CompletedProcess[str]:
    log(f"$ {shlex.join(cmd)}")
    return subprocess.run(cmd, cwd=ROOT, check=True, text=True, **kw)


def mmm(xs: list[float]) -> tuple[float, float, float]:
    return min(xs), statistics.median(xs), max(xs)


def criterion_samples(bench_dir: str) -> list[float]:
    """Per-iteration seconds of every criterion sample of the last run."""
    doc = json.loads((ROOT / "target" / "criterion" / bench_dir / "new" / "sample.json").read_text())
    return [t / i * 1e-9 for t, i in zip(doc["times"], doc["iters"])]


def bench_env(overrides: dict[str, Any], steps: int, repeats: int) -> dict[str, Any]:
    exe = ROOT / "target" / "release" / "examples" / "bench_env"
    cmd = [str(exe), "--steps", str(steps), "--warmup", "1", "--repeats", str(repeats),
           "--overrides", json.dumps(overrides, separators=(",", ":"))]  # fmt: skip
    return json.loads(run(cmd, capture_output=True).stdout)


def shown(path: Path) -> str:
    """``path`` relative to the checkout where it lies inside it, else as given."""
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def probe() -> dict[str, Any]:
    """The host's state (``examples/host_probe.rs``): one thread's and two threads' time of an
    arithmetic loop, a cache-bound one, a streaming one and an L2-resident one, and their
    speed-ups, over six alternating rounds; and the pool-placement probe."""
    exe = ROOT / "target" / "release" / "examples" / "host_probe"
    return json.loads(run([str(exe), "--rounds", "6", "--iters", "10000000"], capture_output=True).stdout)


def grid(n: int) -> dict[str, Any]:
    return {"filter": {"grid": {"axes": [{"lower": 2, "upper": 100, "n": n}, {"lower": 0.02, "upper": 1, "n": n},
                                         {"lower": 0.02, "upper": 1, "n": n}]}}}  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats everywhere (a smoke run)")
    ap.add_argument("--out", type=Path, default=OUT / "results.json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    busy0, load0 = cpu_busy(), loadavg()
    OUT.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYO3_PYTHON=os.environ.get("PYO3_PYTHON", PY))
    quick = ["--warm-up-time", "1", "--measurement-time", "3"] if args.quick else []
    run(["cargo", "build", "--release", "--locked", "-q", "-p", "env_core", "--example", "host_probe"], env=env)
    probe0 = probe()

    # 1. criterion: the Rust kernels.
    run(["cargo", "bench", "--locked", "-p", "env_core", "--bench", "env", "--", "--noplot", *quick,
         "^env/step_paper_50cubed$"], env=env)  # fmt: skip
    step_s = criterion_samples("env/step_paper_50cubed")
    run(["cargo", "bench", "--locked", "-p", "baselines", "--bench", "planner", "--", "--noplot", *quick,
         "^planner_sweep_41_n5_50s"], env=env)  # fmt: skip
    plan2_s = criterion_samples("planner_sweep_41_n5_50s")
    plan1_s = criterion_samples("planner_sweep_41_n5_50s_1thread")

    # 2. NumPy: agreement first (the script fails on a mismatch), then timing.
    npj = ROOT / "target" / "bench_all" / "numpy_reference.json"
    np_args = ["--rust-repeats", "5", "--planner-repeats", "2", "--repeats", "2"] if args.quick else []
    run([PY, "benches/numpy_reference.py", "--json", str(npj), *np_args], env=env, stdout=sys.stderr)
    npd = json.loads(npj.read_text())
    if not all(c["ok"] for c in npd["checks"]):
        log("NumPy agreement FAILED: no ratios")
        return 1
    med = statistics.median
    np_acc, np_brute, np_plan = (med(npd["numpy_ms"][k]) * 1e-3 for k in ("segment_acc", "segment_brute_scaled",
                                                                          "planner"))  # fmt: skip
    seg_s = [x * 1e-3 for x in npd["rust_ms"]["segment_predrawn"]]
    seg_plan2_s = [x * 1e-3 for x in npd["rust_ms"]["planner_2"]]

    # 3. Python through Gymnasium, make_vec.
    pyj = ROOT / "target" / "bench_all" / "python.json"
    py_args = ["--rounds", "2", "--vec-rounds", "1", "--scale", "0.5", "--pairs", "4"] if args.quick else ["--rounds", "3"]
    run([PY, "examples/bench_python.py", "--json", str(pyj), *py_args], env=env, stdout=sys.stderr)
    pyd = json.loads(pyj.read_text())
    gym_paper_s = pyd["one_env"]["paper"]["gym"]["py_us"] * 1e-6
    overhead_us = pyd["one_env"]["cheap"]["gym"]["overhead_us"]
    vp = pyd["vector"]["paper"]
    # The paired figure (bench_python section 3): Batch(4) and Batch(1), make_vec(4) and
    # make_vec(1), timed in alternation; the median of the per-pair ratios.
    pr = pyd["paired"]
    vec_rust_mmm = pr["rust"]["speedup_min_median_max"]
    vec_py_mmm = pr["py"]["speedup_min_median_max"]
    vec_rust, vec_py = vec_rust_mmm[1], vec_py_mmm[1]

    # 4. Cost growth: decisions/s against the grid size and N.
    reps = 2 if args.quick else 3
    by_grid = {n: bench_env(grid(n), 4 if n > 60 else 8, reps) for n in (20, 50, 80)}
    by_n = {n: bench_env({"n_vehicles": n}, 8, reps) for n in (1, 5, 20)}

    busy1, load1 = cpu_busy(), loadavg()
    probe1 = probe()
    res: dict[str, Any] = {}

    def case(name: str, rust: list[float], numpy_s: float | None, target: float, kind: str) -> None:
        lo, mid, hi = mmm(rust)
        if numpy_s is None:
            ratio = None
            ok = mid <= target if kind == "max_s" else False
        else:
            ratio = [numpy_s / hi, numpy_s / mid, numpy_s / lo]
            ok = ratio[1] >= target
        res[name] = {"rust_s": mid, "rust_s_min_median_max": [lo, mid, hi], "numpy_s": numpy_s,
                     "ratio": None if ratio is None else ratio[1], "ratio_min_median_max": ratio,
                     "target": target, "target_kind": kind, "met_at_median": ok}  # fmt: skip

    case("planner_sweep_41_n5_50s_2threads", plan2_s, np_plan, T_PLANNER, "min_ratio")
    case("planner_sweep_41_n5_50s_1thread", plan1_s, np_plan, T_PLANNER, "min_ratio")
    case("planner_sweep_in_numpy_script_2threads", seg_plan2_s, np_plan, T_PLANNER, "min_ratio")
    case("env_step_paper_rust", step_s, None, T_STEP_MS * 1e-3, "max_s")
    case("env_step_paper_gymnasium_make", [gym_paper_s], None, T_STEP_MS * 1e-3, "max_s")
    case("segment_50s_vs_numpy_two_accumulator", seg_s, np_acc, T_SEG_ACC, "min_ratio")
    case("segment_50s_vs_numpy_brute_force", seg_s, np_brute, T_SEG_BRUTE, "min_ratio")
    res["vector_4_envs_2_cores_speedup"] = {"rust_s": pr["rust"]["us_per_step"][1] * 1e-6, "numpy_s": None,
                                            "ratio": vec_rust, "ratio_gymnasium_make_vec": vec_py,
                                            "ratio_min_median_max": vec_rust_mmm,
                                            "ratio_gymnasium_make_vec_min_median_max": vec_py_mmm,
                                            "ratio_of_fastest_blocks": pr["rust"]["speedup_of_minima"],
                                            "ratio_gymnasium_make_vec_of_fastest_blocks": pr["py"]["speedup_of_minima"],
                                            "unpaired_ratio": vp["1"]["rust_us"] / vp["4"]["rust_us"],
                                            "unpaired_ratio_gymnasium_make_vec": vp["1"]["py_us"] / vp["4"]["py_us"],
                                            "pinned_ratio_min_median_max": pr.get("rust_pinned", {}).get("speedup_min_median_max"),
                                            "pinned_threads": pr.get("rust_pinned", {}).get("pinned_threads"),
                                            "target": T_VEC, "met_at_median": min(vec_rust, vec_py) >= T_VEC}  # fmt: skip
    res["python_overhead_per_step"] = {"rust_s": overhead_us * 1e-6, "numpy_s": None, "ratio": None,
                                       "target": T_OVERHEAD_US * 1e-6, "met_at_median": overhead_us <= T_OVERHEAD_US}  # fmt: skip
    res["decisions_per_s_by_grid"] = {f"{n}^3": d["steps_per_s"] for n, d in by_grid.items()}
    res["decisions_per_s_by_n"] = {str(n): d["steps_per_s"] for n, d in by_n.items()}
    res["machine"] = {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
                      "python": platform.python_version(), "busy_before_after": [busy0, busy1],
                      "load_before_after": [load0, load1], "seconds": time.perf_counter() - t0,
                      "host_probe_before_after": [probe0, probe1]}  # fmt: skip
    args.out.write_text(json.dumps(res, indent=2) + "\n")

    def f3(xs: list[float] | None, unit: float, fmt: str) -> str:
        return "–" if xs is None else "–".join(format(x / unit, fmt) for x in xs)

    yes = lambda ok: "PASS" if ok else "**MISS**"  # noqa: E731
    print("| case | Rust, min–median–max | NumPy (median) | ratio, min–median–max | target | |")
    print("|---|---|---|---|---|---|")
    for name, unit, u in (("planner_sweep_41_n5_50s_2threads", 1e-3, "ms"), ("planner_sweep_41_n5_50s_1thread", 1e-3, "ms"),
                          ("planner_sweep_in_numpy_script_2threads", 1e-3, "ms"),
                          ("segment_50s_vs_numpy_two_accumulator", 1e-3, "ms"), ("segment_50s_vs_numpy_brute_force", 1e-3, "ms"),
                          ("env_step_paper_rust", 1e-3, "ms"), ("env_step_paper_gymnasium_make", 1e-3, "ms")):  # fmt: skip
        r = res[name]
        npy = "–" if r["numpy_s"] is None else f"{r['numpy_s'] / unit:.0f} {u}"
        tgt = f"≥ {r['target']:g}×" if r["target_kind"] == "min_ratio" else f"≤ {r['target'] / unit:g} {u}"
        print(f"| {name} | {f3(r['rust_s_min_median_max'], unit, '.2f')} {u} | {npy} "
              f"| {f3(r['ratio_min_median_max'], 1, '.1f')} | {tgt} | {yes(r['met_at_median'])} |")  # fmt: skip
    v = res["vector_4_envs_2_cores_speedup"]
    print(f"| vector_4_envs_2_cores_speedup (paired) | – | – | Batch {f3(v['ratio_min_median_max'], 1, '.2f')}, "
          f"make_vec {f3(v['ratio_gymnasium_make_vec_min_median_max'], 1, '.2f')} (fastest blocks: "
          f"{v['ratio_of_fastest_blocks']:.2f}, {v['ratio_gymnasium_make_vec_of_fastest_blocks']:.2f}) "
          f"| ≥ {T_VEC}× | {yes(v['met_at_median'])} |")  # fmt: skip
    if v["pinned_ratio_min_median_max"]:
        pin_ok = v["pinned_ratio_min_median_max"][1] >= T_VEC
        print(f"| vector_4_envs_2_cores_speedup, Batch pinned (`pin_threads=\"auto\"`, {v['pinned_threads']} pinned; "
              f"diagnostic) | – | – | {f3(v['pinned_ratio_min_median_max'], 1, '.2f')} | ≥ {T_VEC}× "
              f"| {yes(pin_ok)} |")  # fmt: skip
    print(f"| python_overhead_per_step (cheap config) | {overhead_us:.1f} µs | – | – | ≤ {T_OVERHEAD_US} µs "
          f"| {yes(res['python_overhead_per_step']['met_at_median'])} |")  # fmt: skip
    print()
    print("| grid (N = 5) | " + " | ".join(res["decisions_per_s_by_grid"]) + " |")
    print("|---|" + "---|" * len(by_grid))
    print("| decisions/s | " + " | ".join(f"{x:.0f}" for x in res["decisions_per_s_by_grid"].values()) + " |")
    print()
    print("| N (50³ grid) | " + " | ".join(res["decisions_per_s_by_n"]) + " |")
    print("|---|" + "---|" * len(by_n))
    print("| decisions/s | " + " | ".join(f"{x:.0f}" for x in res["decisions_per_s_by_n"].values()) + " |")
    print()
    m = res["machine"]
    for when, pr in (("before", probe0), ("after", probe1)):
        parts = []
        loops = (("arithmetic", pr), ("cache-bound", pr["cache"]), ("streaming 64 MB", pr.get("stream")),
                 ("L2-resident 384 KB", pr.get("l2")))  # fmt: skip
        for label, p in (x for x in loops if x[1]):
            one, two, sp = (p[k] for k in ("one_thread_ms_min_median_max", "two_threads_ms_min_median_max",
                                            "speedup_min_median_max"))  # fmt: skip
            parts.append(f"{label}: one thread {f3(one, 1, '.0f')} ms, two threads {f3(two, 1, '.0f')} ms, "
                         f"speed-up {f3(sp, 1, '.2f')}×")  # fmt: skip
        for side, pl in pr.get("placement", {}).items():
            parts.append(f"two-worker job after the caller worked alone, {side}: {f3(pl['after_lone_work_ms_min_median_max'], 1, '.1f')} ms "
                         f"(after a job {f3(pl['after_job_ms_min_median_max'], 1, '.1f')} ms), all on one CPU in "
                         f"{pl['trials_on_one_cpu']} of {pl['trials']} trials ({pl.get('of_which_both_workers', '?')} "
                         f"with both workers)")  # fmt: skip
        print(f"Host probe {when} (`examples/host_probe.rs`; a steady one-thread time and 2× on quiet "
              f"dedicated cores): {'; '.join(parts)}.")  # fmt: skip
    print()
    print(f"Machine: {m['cpus']} CPUs ({m['processor']}), Python {m['python']}; CPU busy before / after "
          f"{100 * busy0:.0f} % / {100 * busy1:.0f} %, load average {load0} / {load1}; {m['seconds']:.0f} s. "
          f"`make bench` (= `.venv/bin/python benches/bench_all.py`); figures in {shown(args.out)}.")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
