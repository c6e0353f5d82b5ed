"""`make bench-remote`: env steps/s through an env_server (remote) against in-process, and
the round trip of one small request (issue 12's benchmark; not a test).

One ``env_server serve`` (the release binary) on a free loopback port, on the same machine:
the server's threads step the envs while the client waits, so "remote" and "in-process" use
the same cores and the ratio is the protocol's cost (encoding, Zenoh, the infos), not more
hardware. For batch sizes 1 and 16, the paper config and a cheap config (a 8x8x8 grid,
3 decisions per episode):

* in-process: ``VortexVectorEnv(n)`` (NEXT_STEP, threads: one per core), ``step`` with
  fixed actions;
* remote: ``RemoteVectorEnv(n)`` on the server (its batch threads: min(n, cores)), the same
  steps (infos included, as a trainer gets them).

Each case runs blocks of ~0.5 s of steps, in-process and remote blocks interleaved, for at
least ``--seconds`` each; min / median / max of the per-block rates are reported. Round trip: the median and p90 of ``--pings`` ``spec``
requests (a ~300-byte reply). Target (issue 12): remote at batch 16 >= 80 % of in-process
on the paper config. The figures depend on the machine's load, which is printed with them.

    .venv/bin/python benches/bench_remote.py [--seconds 3] [--out bench/remote.json]
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benches"))
from benchutil import loadavg  # noqa: E402

import vortex_gym  # noqa: E402
from vortex_gym.remote import RemoteVectorEnv  # noqa: E402

BINARY = ROOT / "target" / "release" / "env_server"
CHEAP = {
    "t_opt": 10.0,
    "t_final": 30.0,
    "filter": {"grid": {"axes": [
        {"lower": 2.0, "upper": 100.0, "n": 8},
        {"lower": 0.02, "upper": 1.0, "n": 8},
        {"lower": 0.02, "upper": 1.0, "n": 8},
    ]}},
}  # fmt: skip
CONFIGS = {"paper": {}, "cheap": CHEAP}
TARGET = 0.8  # remote / in-process at batch 16, paper config


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server() -> tuple[subprocess.Popen[str], str, str]:
    endpoint, ns = f"tcp/127.0.0.1:{free_port()}", f"bench{os.getpid()}"
    proc = subprocess.Popen(
        [str(BINARY), "serve", "--listen", endpoint, "--namespace", ns, "--id", "bench"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stdout], daemon=True).start()
    line = lines.get(timeout=30)
    if not line.startswith("env_server ready"):
        proc.kill()
        raise SystemExit(f"env_server did not start: {line!r}")
    return proc, endpoint, ns


def rates(envs: list, n: int, seconds: float) -> list[list[float]]:
    """Env steps per second of blocks of steps (~0.5 s each), for each of ``envs``, the
    envs' blocks interleaved (A, B, A, B, ...) so that a change in the machine's load over
    the run hits all of them alike; at least ``seconds`` per env."""
    actions = np.tile([[0.2, -0.3]], (n, 1))
    per_block = []
    for env in envs:
        env.reset(seed=0)
        env.step(actions)  # warm-up
        t0 = time.perf_counter()
        env.step(actions)
        per_block.append(max(1, int(0.5 / max(time.perf_counter() - t0, 1e-6))))
    out: list[list[float]] = [[] for _ in envs]
    end = time.perf_counter() + seconds * len(envs)
    while time.perf_counter() < end or len(out[-1]) < 3:
        for env, k, rs in zip(envs, per_block, out):
            t0 = time.perf_counter()
            for _ in range(k):
                env.step(actions)
            rs.append(n * k / (time.perf_counter() - t0))
    return out


def ping(endpoint: str, ns: str, env_id: int, count: int) -> list[float]:
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    payload = msgpack.packb({"v": 1, "env_id": env_id})
    out = []
    with zenoh.open(conf) as s:
        key = f"vortex/{ns}/bench/spec"
        for i in range(count + 20):
            t0 = time.perf_counter()
            got = [r for r in s.get(key, payload=payload, timeout=5.0)]
            dt = time.perf_counter() - t0
            assert got and got[0].ok is not None
            if i >= 20:  # after a warm-up
                out.append(dt * 1e6)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="time per case (default 3)")
    ap.add_argument("--pings", type=int, default=300, help="round trips measured (default 300)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "remote.json")
    args = ap.parse_args()
    if not BINARY.exists():
        raise SystemExit(f"{BINARY} missing: cargo build --release -p env_server")
    proc, endpoint, ns = start_server()
    results: dict[str, dict] = {}
    try:
        load_before = loadavg()
        for name, cfg in CONFIGS.items():
            for n in (1, 16):
                local = vortex_gym.VortexVectorEnv(n, **cfg)
                remote = RemoteVectorEnv(n, connect=endpoint, namespace=ns, timeout=120.0, **cfg)
                try:
                    lr, rr = rates([local, remote], n, args.seconds)
                finally:
                    local.close()
                    remote.close()
                lm, rm = statistics.median(lr), statistics.median(rr)
                results[f"{name}_batch{n}"] = {
                    "in_process_steps_per_s": [min(lr), lm, max(lr)],
                    "remote_steps_per_s": [min(rr), rm, max(rr)],
                    "ratio_median": rm / lm,
                }
                print(f"{name:6s} batch {n:2d}: in-process {lm:9.1f} steps/s, remote {rm:9.1f} steps/s, ratio {rm / lm:.3f}", flush=True)
        probe = RemoteVectorEnv(1, connect=endpoint, namespace=ns, **CHEAP)
        try:
            rtt = ping(endpoint, ns, probe.env_id, args.pings)
        finally:
            probe.close()
        results["round_trip_spec_us"] = {
            "median": statistics.median(rtt),
            "p90": float(np.percentile(rtt, 90)),
            "min": min(rtt),
            "count": len(rtt),
        }
        print(f"round trip (spec): median {statistics.median(rtt):.0f} us, p90 {np.percentile(rtt, 90):.0f} us", flush=True)
        load_after = loadavg()
    finally:
        proc.kill()
        proc.wait(timeout=10)
    ratio = results["paper_batch16"]["ratio_median"]
    results["target"] = {"paper_batch16_ratio_min": TARGET, "met_at_median": ratio >= TARGET}
    results["machine"] = {"cpus": os.cpu_count(), "loadavg_before": load_before, "loadavg_after": load_after, "seconds_per_case": args.seconds}
    print(f"paper, batch 16: remote / in-process = {ratio:.3f} (target >= {TARGET}); load average {load_before} -> {load_after}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
