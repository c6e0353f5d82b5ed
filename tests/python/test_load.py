"""Load (issue 12): 4 clients x 16 envs on two env_server processes, stepping at the same
time for a bounded number of steps. Every reply arrives, every client's results equal the
in-process rollout with the same seeds and actions, and after the clients close, each
server's memory (RSS, from /proc via psutil) returns to within TOLERANCE_MB of its baseline.

The baseline is taken after one warm-up round of the same load (thread pools, Zenoh's
buffers, the allocator's arenas grow once). The servers run with glibc's
``MALLOC_MMAP_THRESHOLD_=131072``: by default glibc raises its mmap threshold after the first
large block is freed and from then on keeps freed env buffers (~200 KB each) in its heap, so
RSS after close plateaus instead of falling (measured: 18 MB after one round, 35-50 MB after
2-4 rounds, not growing further); with a fixed threshold the buffers go back to the kernel
on close and any leak would show. The README recommends the same setting for long-running
servers."""

from __future__ import annotations

import threading
import time

import numpy as np
import psutil
import pytest
from conftest import cheap
from server_util import CHEAP, Server

import vortex_gym
from vortex_gym.remote import RemoteVectorEnv

CLIENTS, ENVS, STEPS = 4, 16, 12
# A grid of 160 r_max x 8 v_max x 160 mu nodes: the amplitude path's accumulators hold 25,600
# values (200 KB) each, above glibc's mmap threshold (128 KB, fixed below), so the 32 envs per
# server are plainly visible in its RSS and go back to the kernel on close. (On the paper's
# 50^3 grid no per-env array is that large since the posterior summary stopped materialising
# the grid: 32 envs then grew RSS by ~1 MB, from reused heap.)
CONFIG = cheap(10.0, 60.0)
CONFIG["filter"]["grid"]["axes"][0]["n"] = 160
CONFIG["filter"]["grid"]["axes"][1]["n"] = 8
CONFIG["filter"]["grid"]["axes"][2]["n"] = 160
#: After close, RSS may exceed its baseline by at most this (allocator slack, Zenoh caches;
#: measured growth over 3 more rounds: 0.3-1.8 MB).
TOLERANCE_MB = 8.0
SERVER_ENV = {"MALLOC_MMAP_THRESHOLD_": "131072"}


def rss_mb(s: Server) -> float:
    return psutil.Process(s.proc.pid).memory_info().rss / 2**20


def rollout(env, seed: int, steps: int):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs.copy()]
    for _ in range(steps):
        o, r, te, tr, _ = env.step(rng.uniform(-1.1, 1.1, size=(env.num_envs, 2)))
        out += [o.copy(), r.copy(), te.copy(), tr.copy()]
    return out


def settle(servers, baseline, seconds=5.0):
    """RSS of each server once it is within tolerance of its baseline, or at the deadline."""
    end = time.monotonic() + seconds
    while True:
        now = [rss_mb(s) for s in servers]
        if all(n - b <= TOLERANCE_MB for n, b in zip(now, baseline)) or time.monotonic() > end:
            return now
        time.sleep(0.1)


def test_four_clients_sixteen_envs_two_servers():
    cap = ("--max-envs", str(CLIENTS * ENVS // 2))
    a = Server(*cap, id="load-a", env=SERVER_ENV)
    b = Server(*cap, namespace=a.namespace, id="load-b", env=SERVER_ENV)
    try:
        endpoints = [a.endpoint, b.endpoint]

        def client(k):
            return RemoteVectorEnv(ENVS, endpoints=endpoints, namespace=a.namespace, timeout=120.0, **CONFIG)

        def round_(seed0, steps):
            out, errs = {}, []

            def run(k):
                try:
                    env = client(k)
                    try:
                        out[k] = rollout(env, seed0 + 100 * k, steps)
                    finally:
                        env.close()
                except BaseException as e:  # reported by the caller
                    errs.append(e)

            return [threading.Thread(target=run, args=(k,)) for k in range(CLIENTS)], out, errs

        warm, _, warm_errors = round_(7, 3)  # the warm-up round: the same load, fewer steps
        for t in warm:
            t.start()
        for t in warm:
            t.join(timeout=240)
        assert not warm_errors, warm_errors
        time.sleep(0.5)
        baseline = [rss_mb(s) for s in (a, b)]
        peak = list(baseline)
        threads, results, errors = round_(0, STEPS)
        for t in threads:
            t.start()
        deadline = time.monotonic() + 240
        while any(t.is_alive() for t in threads) and time.monotonic() < deadline:
            peak = [max(p, rss_mb(s)) for p, s in zip(peak, (a, b))]
            time.sleep(0.05)
        for t in threads:
            t.join(timeout=max(0.0, deadline - time.monotonic()))
        assert not any(t.is_alive() for t in threads), "a client hung"
        assert not errors, errors
        assert sorted(results) == list(range(CLIENTS))  # every reply arrived
        after = settle([a, b], baseline)
        for s in (a, b):
            # Every env was freed: a server started with --max-envs 32 (the load's share)
            # makes 32 more only if it hosts none.
            probe = RemoteVectorEnv(32, endpoints=[s.endpoint], namespace=a.namespace, **CHEAP)
            probe.close()
        print(f"RSS MB baseline {baseline}, peak {peak}, after close {after} (tolerance {TOLERANCE_MB})")
        for base, top, end in zip(baseline, peak, after):
            assert top - base > 2.0, f"the load did not show in RSS ({base} -> {top} MB): the check would be vacuous"
            assert end - base <= TOLERANCE_MB, f"RSS {end:.1f} MB after close, baseline {base:.1f} MB, peak {top:.1f} MB"
        for k in range(CLIENTS):
            local = vortex_gym.VortexVectorEnv(ENVS, **CONFIG)
            try:
                expected = rollout(local, 100 * k, STEPS)
            finally:
                local.close()
            assert len(expected) == len(results[k])
            for x, y in zip(results[k], expected):
                np.testing.assert_array_equal(x, y)
    finally:
        a.stop()
        b.stop()


if __name__ == "__main__":
    pytest.main([__file__, "-s", "-q"])
