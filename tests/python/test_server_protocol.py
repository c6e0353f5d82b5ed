"""Compliance of ``env_server`` with docs/protocol.md, driven only with eclipse-zenoh,
msgpack and numpy (no vortex_gym): every operation as the document writes it, error
replies, the client lease and the server's liveliness token.

The server is the release binary ``target/release/env_server`` (``make py-test`` builds it),
started per module on a free port with multicast scouting off, and killed afterwards."""

from __future__ import annotations

import os
import time

import msgpack
import numpy as np
import pytest
from server_util import CHEAP, Server, open_session

@pytest.fixture(scope="module")
def server():
    s = Server()
    yield s
    s.stop()


@pytest.fixture()
def session(server):
    s = open_session(server.endpoint)
    yield s
    s.close()


def call(session, server, op, msg, timeout=10.0):
    """One request: the decoded reply map (error replies included)."""
    key = f"vortex/{server.namespace}/{server.id}/{op}"
    payload = msg if isinstance(msg, bytes) else msgpack.packb(msg)
    for reply in session.get(key, payload=payload, timeout=timeout):
        assert reply.ok is not None, reply.err
        out = msgpack.unpackb(reply.ok.payload.to_bytes())
        assert out["v"] == 1
        return out
    raise TimeoutError(f"no reply to {op}")


def ok(out):
    assert "error" not in out, out
    return out


def error(out, kind):
    err = out["error"]
    assert err["kind"] == kind, err
    assert err["cause"] and err["remedy"]
    return err["cause"]


def f32(b, *shape):
    return np.frombuffer(b, "<f4").reshape(shape)


def f64(b, *shape):
    return np.frombuffer(b, "<f8").reshape(shape)


def flags(b):
    return np.frombuffer(b, np.uint8).astype(bool)


def test_liveliness_token_lists_the_server(session, server):
    keys = [str(r.ok.key_expr) for r in session.liveliness().get(f"vortex/{server.namespace}/*/alive", timeout=5)]
    assert keys == [f"vortex/{server.namespace}/{server.id}/alive"]


def test_every_operation_as_documented(session, server):
    n = 3
    spec = ok(call(session, server, "make", {
        "v": 1, "scenario": "paper", "overrides": CHEAP, "num_envs": n, "autoreset": "same_step",
    }))  # fmt: skip
    env_id, d = spec["env_id"], spec["obs_dim"]
    assert spec["num_envs"] == n and spec["action_dim"] == 2 and spec["server_id"] == server.id
    assert spec["autoreset"] == "same_step" and spec["max_episode_steps"] == 3
    assert f32(spec["obs_low"], d).shape == (d,) and (f32(spec["obs_high"], d) >= f32(spec["obs_low"], d)).all()
    assert list(f64(spec["action_low"], 2)) == [-1, -1] and list(f64(spec["action_high"], 2)) == [1, 1]
    assert spec["formation"] == {"rho": [0.0, 80.0], "radius": [5.0, 40.0]}
    assert spec["config"]["t_final"] == 30.0
    again = ok(call(session, server, "spec", {"v": 1, "env_id": env_id}))
    assert again == spec

    r = ok(call(session, server, "reset", {"v": 1, "env_id": env_id, "seed": 4}))
    obs = f32(r["obs"], n, d)
    assert len(r["infos"]) == n and r["infos"][0]["time"] == 0.0 and r["infos"][0]["xi_true"] is None
    # Per-env seeds equal the base seed form; a mask leaves other rows alone; options apply.
    r2 = ok(call(session, server, "reset", {"v": 1, "env_id": env_id, "seeds": [4, 5, 6], "infos": False}))
    assert "infos" not in r2 and (f32(r2["obs"], n, d) == obs).all()
    r3 = ok(call(session, server, "reset", {
        "v": 1, "env_id": env_id, "seeds": [None, 9, None], "mask": bytes([0, 1, 0]),
        "options": [None, {"truth": [30.0, 0.5, 0.8]}, None],
    }))  # fmt: skip
    assert r3["infos"][1]["truth"] == [30.0, 0.5, 0.8]
    assert (f32(r3["obs"], n, d)[[0, 2]] == obs[[0, 2]]).all()
    ok(call(session, server, "reset", {"v": 1, "env_id": env_id, "seed": 4}))

    actions = np.zeros((n, 2), "<f8")
    ended = False
    for t in range(4):
        s = ok(call(session, server, "step", {"v": 1, "env_id": env_id, "actions": actions.tobytes()}))
        assert f32(s["obs"], n, d).shape == (n, d) and f64(s["rewards"], n).shape == (n,)
        term, trunc, has = flags(s["terminated"]), flags(s["truncated"]), flags(s["has_final"])
        assert f32(s["final_obs"], n, d).shape == (n, d) and len(s["final_infos"]) == n
        assert list(has) == list(term | trunc)
        if has.any():
            ended = True
            i = int(np.flatnonzero(has)[0])
            assert s["final_infos"][i]["time"] == 30.0 and s["infos"][i]["time"] == 0.0
            assert flags(s["was_reset"])[i]
    assert ended, "3 decisions end the episode within 4 steps"

    p = ok(call(session, server, "plan", {"v": 1, "env_id": env_id, "policy": "fixed:30,10"}))
    assert p["policy"] == "fixed:30,10"
    planned = f64(p["actions"], n, 2)
    np.testing.assert_allclose(planned, [[30 / 40 - 1, 2 * 5 / 35 - 1]] * n)
    planner = ok(call(session, server, "plan", {"v": 1, "env_id": env_id, "policy": "planner"}, timeout=60))
    assert np.abs(f64(planner["actions"], n, 2)).max() <= 1

    other = ok(call(session, server, "make", {"v": 1, "overrides": CHEAP}))["env_id"]
    ok(call(session, server, "reset", {"v": 1, "env_id": other, "seed": 0}))
    b = ok(call(session, server, "step_batch", {"v": 1, "steps": [
        {"env_id": env_id, "actions": planned.tobytes(), "infos": False},
        {"env_id": other, "actions": np.full(3, 0.5).tobytes()},
    ]}))  # fmt: skip
    assert b["results"][0]["env_id"] == env_id and "infos" not in b["results"][0]
    assert "3 values" in error(b["results"][1], "action")

    for i in (env_id, other):
        assert ok(call(session, server, "close", {"v": 1, "env_id": i})) == {"v": 1, "env_id": i, "closed": True}
    error(call(session, server, "spec", {"v": 1, "env_id": env_id}), "not_found")


def test_error_replies_name_the_cause(session, server):
    assert "MessagePack" in error(call(session, server, "make", b"\xc1"), "protocol")
    assert "v = 2" in error(call(session, server, "make", {"v": 2}), "protocol")
    assert "`v`" in error(call(session, server, "make", {"scenario": "paper"}), "protocol")
    assert "num_env" in error(call(session, server, "make", {"v": 1, "num_env": 2}), "protocol")
    assert "t_final" in error(call(session, server, "make", {"v": 1, "overrides": {"t_final": -5.0}}), "config")
    assert "scenario" in error(call(session, server, "make", {"v": 1, "scenario": "moon"}), "config")
    assert "nope" in error(call(session, server, "nope", {"v": 1}), "not_found")
    env_id = ok(call(session, server, "make", {"v": 1, "overrides": CHEAP, "num_envs": 2}))["env_id"]
    error(call(session, server, "step", {"v": 1, "env_id": env_id, "actions": np.zeros(4).tobytes()}), "episode")
    ok(call(session, server, "reset", {"v": 1, "env_id": env_id}))
    nan = np.array([0.0, 0.0, np.nan, 0.0]).tobytes()
    assert "env 1" in error(call(session, server, "step", {"v": 1, "env_id": env_id, "actions": nan}), "action")
    assert "f64" in error(call(session, server, "step", {"v": 1, "env_id": env_id, "actions": b"\0" * 9}), "action")
    assert "policy" in error(call(session, server, "plan", {"v": 1, "env_id": env_id, "policy": "x"}), "config")
    ok(call(session, server, "close", {"v": 1, "env_id": env_id}))


def test_client_lease_frees_envs_when_the_token_vanishes(server):
    a, b = open_session(server.endpoint), open_session(server.endpoint)
    try:
        client_id = f"pyclient{os.getpid()}"
        token = a.liveliness().declare_token(f"vortex/{server.namespace}/clients/{client_id}")
        env_id = ok(call(a, server, "make", {"v": 1, "overrides": CHEAP, "client_id": client_id}))["env_id"]
        ok(call(b, server, "spec", {"v": 1, "env_id": env_id}))
        token.undeclare()
        deadline = time.monotonic() + 10
        while "error" not in call(b, server, "spec", {"v": 1, "env_id": env_id}):
            assert time.monotonic() < deadline, "env not freed after its client's token vanished"
            time.sleep(0.02)
    finally:
        a.close()
        b.close()


def test_an_oversized_request_gets_a_capacity_error(session, server):
    """Over the default --max-request-bytes (4 MiB = 4194304 bytes, docs/protocol.md)."""
    big = msgpack.packb({"v": 1, "toml": "#" * (4 * 2**20)})
    cause = error(call(session, server, "make", big), "capacity")
    assert f"{len(big)} bytes" in cause and "4194304" in cause, cause
    env_id = ok(call(session, server, "make", {"v": 1, "overrides": CHEAP}))["env_id"]
    ok(call(session, server, "close", {"v": 1, "env_id": env_id}))
