"""Load (issue 12): 4 clients x 16 envs on two env_server processes, stepping at the same
time for a bounded number of steps. Every reply arrives, every client's results equal the
in-process rollout with the same seeds and actions, and after the clients close, each
server's memory (RSS, from /proc via psutil) returns to within the stated tolerance of its
baseline (measured after a warm-up round, which grows the allocator's arenas and Zenoh's
buffers once)."""

from __future__ import annotations

import threading
import time

import numpy as np
import psutil
import pytest
from server_util import Server

import vortex_gym
from vortex_gym.remote import RemoteVectorEnv

CLIENTS, ENVS, STEPS = 4, 16, 12
# A 24x16x16 grid: ~6k cells per env, so that 32 envs per server are visible in its RSS.
CONFIG = {
    "t_opt": 10.0,
    "t_final": 60.0,
    "filter": {"grid": {"axes": [
        {"lower": 2.0, "upper": 100.0, "n": 24},
        {"lower": 0.02, "upper": 1.0, "n": 16},
        {"lower": 0.02, "upper": 1.0, "n": 16},
    ]}},
}  # fmt: skip
#: After close, RSS may exceed its baseline by at most this (allocator slack, Zenoh caches).
TOLERANCE_MB = 16.0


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
    a = Server(id="load-a")
    b = Server(namespace=a.namespace, id="load-b")
    try:
        endpoints = [a.endpoint, b.endpoint]

        def client(seed):
            return RemoteVectorEnv(ENVS, endpoints=endpoints, namespace=a.namespace, timeout=120.0, **CONFIG)

        warm = client(0)  # the warm-up round: as large as one client's share of the load
        rollout(warm, 0, 3)
        warm.close()
        baseline = settle([a, b], [float("inf")] * 2, 0.0)
        results: dict[int, list] = {}
        errors: list[BaseException] = []
        peak = list(baseline)

        def run(k):
            try:
                env = client(k)
                try:
                    results[k] = rollout(env, 100 * k, STEPS)
                finally:
                    env.close()
            except BaseException as e:  # reported below
                errors.append(e)

        threads = [threading.Thread(target=run, args=(k,)) for k in range(CLIENTS)]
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
            # Every env was freed (the servers host none now): asked through a fresh client.
            probe = RemoteVectorEnv(1, endpoints=[s.endpoint], namespace=a.namespace, **CONFIG)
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
