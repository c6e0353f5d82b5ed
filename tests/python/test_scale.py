"""Envs spread over several env_server processes (issue 12, scale-out): one
RemoteVectorEnv with 8 envs over two servers on loopback, and the same through a Zenoh
router, bit-identical to the in-process make_vec rollout (NEXT_STEP and SAME_STEP); a server
that dies raises ServerError naming it and its envs within the timeout while the other keeps
its envs; gymnasium.make_vec reaches the remote env; SB3 trains on remote envs and the
baselines evaluate on them exactly as on local ones; `python -m vortex_gym.serve` serves."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import gymnasium as gym
import msgpack
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from server_util import CHEAP, Server, free_port, open_session
from test_remote import assert_infos_equal

import vortex_gym
from vortex_gym.remote import RemoteVectorEnv

PAPER = "vortex_gym/VortexSamplingPaper-v0"


@pytest.fixture(scope="module")
def pair():
    """Two servers in one namespace, each on its own port."""
    a = Server(id="srv-a")
    try:
        b = Server(namespace=a.namespace, id="srv-b")
    except BaseException:
        a.stop()
        raise
    yield a, b
    a.stop()
    b.stop()


def local_vec(n, mode=AutoresetMode.NEXT_STEP, **kw):
    return gym.make_vec(PAPER, n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **CHEAP, **kw)


def assert_same_rollout(remote, local, steps, seed=3, mask_reset=True):
    """Reset both with ``seed`` and step both with the same random actions (some outside
    the box): every output equal, bit for bit; episodes end on the way."""
    n = remote.num_envs
    (o1, i1), (o2, i2) = remote.reset(seed=seed), local.reset(seed=seed)
    np.testing.assert_array_equal(o1, o2)
    assert_infos_equal(i1, i2)
    rng = np.random.default_rng(seed)
    ends = 0
    for _ in range(steps):
        a = rng.uniform(-1.2, 1.2, size=(n, 2))
        r1, r2 = remote.step(a), local.step(a)
        for x, y in zip(r1[:4], r2[:4]):
            np.testing.assert_array_equal(x, y)
        assert_infos_equal(r1[4], r2[4])
        ends += int((r1[2] | r1[3]).sum())
    assert ends > 0
    if mask_reset:  # a masked reset of one env on each side of the split
        mask = np.zeros(n, dtype=bool)
        mask[[1, n - 2]] = True
        seeds = [None] * n
        seeds[1], seeds[n - 2] = 40, 41
        opts = {"reset_mask": mask, "truth": [30.0, 0.5, 0.8]}
        (o1, i1), (o2, i2) = remote.reset(seed=seeds, options=dict(opts)), local.reset(seed=seeds, options=dict(opts))
        np.testing.assert_array_equal(o1, o2)
        assert_infos_equal(i1, i2)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_eight_envs_over_two_servers_equal_the_in_process_rollout(pair, mode):
    a, b = pair
    env = RemoteVectorEnv(num_envs=8, autoreset_mode=mode, endpoints=[a.endpoint, b.endpoint], namespace=a.namespace, **CHEAP)
    local = local_vec(8, mode)
    try:
        assert env.server_ids == ["srv-a", "srv-b"]
        assert [(p.start, p.stop) for p in env.parts] == [(0, 4), (4, 8)]
        assert env.single_observation_space == local.single_observation_space
        assert_same_rollout(env, local, steps=10)
    finally:
        env.close()
        local.close()


def test_uneven_split_and_the_old_signature(pair):
    """7 envs over two servers split 4 + 3; the one-server `connect=` form still works."""
    a, b = pair
    env = RemoteVectorEnv(7, endpoints=[b.endpoint, a.endpoint], namespace=a.namespace, **CHEAP)
    one = RemoteVectorEnv(7, connect=a.endpoint, namespace=a.namespace, server_id="srv-a", **CHEAP)
    local = local_vec(7)
    try:
        assert env.server_ids == ["srv-b", "srv-a"]  # the endpoints' order
        assert [p.n for p in env.parts] == [4, 3]
        assert one.server_ids == ["srv-a"] and one.server_id == "srv-a"
        assert_same_rollout(env, local, steps=6, mask_reset=False)
        assert_same_rollout(one, local, steps=6, mask_reset=False)
    finally:
        for e in (env, one, local):
            e.close()


def test_through_a_router():
    """A router hosting no envs (`env_server serve --mode router --max-envs 0`), two servers
    connected to it as Zenoh clients, a trainer that knows only the router's endpoint."""
    router = Server("--mode", "router", "--max-envs", "0", id="router")
    servers = []
    try:
        for sid in ("srv-a", "srv-b"):
            servers.append(Server("--mode", "client", "--connect", router.endpoint, namespace=router.namespace, id=sid, listen=False))
        env = RemoteVectorEnv(8, endpoints=[router.endpoint], num_servers=2, namespace=router.namespace, **CHEAP)
        local = local_vec(8)
        try:
            assert env.server_ids == ["srv-a", "srv-b"]  # sorted ids behind one endpoint
            assert_same_rollout(env, local, steps=8)
        finally:
            env.close()
            local.close()
        with pytest.raises(vortex_gym.ServerError, match="num_servers"):
            RemoteVectorEnv(2, endpoints=[router.endpoint], num_servers=3, namespace=router.namespace, timeout=1.5, **CHEAP)
    finally:
        for s in servers:
            s.stop()
        router.stop()


def test_a_dead_server_loses_only_its_envs_and_is_named():
    a = Server(id="srv-a")
    b = Server(namespace=a.namespace, id="srv-b")
    try:
        env = RemoteVectorEnv(8, endpoints=[a.endpoint, b.endpoint], namespace=a.namespace, timeout=3.0, **CHEAP)
        env.reset(seed=0)
        env.step(np.zeros((8, 2)))
        b.stop()
        t0 = time.monotonic()
        with pytest.raises(vortex_gym.ServerError, match=r"server `srv-b` \(envs 4\.\.7\)") as info:
            env.step(np.zeros((8, 2)))
        assert time.monotonic() - t0 < 4.0
        assert info.value.lost == {"srv-b": [4, 5, 6, 7]}
        assert "still served: server `srv-a` (envs 0..3)" in str(info.value)
        # The survivor still hosts its batch (asked directly, outside the env).
        with open_session(a.endpoint) as s:
            key = f"vortex/{a.namespace}/srv-a/spec"
            req = msgpack.packb({"v": 1, "env_id": env.parts[0].env_id})
            replies = [msgpack.unpackb(r.ok.payload.to_bytes()) for r in s.get(key, payload=req, timeout=3.0)]
        assert replies and replies[0]["num_envs"] == 4, replies
        # Later calls fail at once, naming the lost server again.
        t0 = time.monotonic()
        with pytest.raises(vortex_gym.ServerError, match="srv-b"):
            env.reset(seed=1)
        assert time.monotonic() - t0 < 0.5
        env.close()
    finally:
        a.stop()
        b.stop()


def test_make_vec_reaches_remote_envs(pair):
    a, b = pair
    env = gym.make_vec(
        "vortex_gym/VortexSampling-v0", 4, vectorization_mode="vector_entry_point",
        endpoints=[a.endpoint, b.endpoint], namespace=a.namespace, **CHEAP,
    )  # fmt: skip
    local = gym.make_vec("vortex_gym/VortexSampling-v0", 4, vectorization_mode="vector_entry_point", **CHEAP)
    try:
        assert isinstance(env.unwrapped, RemoteVectorEnv) and env.unwrapped.server_ids == ["srv-a", "srv-b"]
        assert env.spec.kwargs["endpoints"] == [a.endpoint, b.endpoint]
        assert_same_rollout(env, local, steps=6, mask_reset=False)
    finally:
        env.close()
        local.close()


def test_baselines_on_remote_envs_equal_local(pair):
    """ObservabilityPlanner (and FixedPolicy) on a remote vector env: the same actions and
    rollout as on the local one, bit for bit (the planner runs on the servers)."""
    from vortex_gym.baselines import FixedPolicy, ObservabilityPlanner

    a, b = pair
    env = RemoteVectorEnv(4, endpoints=[a.endpoint, b.endpoint], namespace=a.namespace, timeout=60.0, **CHEAP)
    local = vortex_gym.VortexVectorEnv(4, **CHEAP)
    try:
        for make in (ObservabilityPlanner, lambda e: FixedPolicy(e, 20.0, 8.0)):
            p1, p2 = make(env), make(local)
            (o1, _), (o2, _) = env.reset(seed=11), local.reset(seed=11)
            for _ in range(3):
                a1, a2 = p1.predict(o1)[0], p2.predict(o2)[0]
                np.testing.assert_array_equal(a1, a2)
                r1, r2 = env.step(a1), local.step(a2)
                for x, y in zip(r1[:4], r2[:4]):
                    np.testing.assert_array_equal(x, y)
                o1, o2 = r1[0], r2[0]
        with pytest.raises(vortex_gym.ConfigError, match="spec"):
            ObservabilityPlanner(env, radius=[8.0, 10.0])
    finally:
        env.close()
        local.close()


def test_sb3_on_remote_envs(pair):
    """RemoteVecEnv equals VortexVecEnv step for step (autoresets included); PPO learns on
    it unchanged; evaluate_policy of the planner gives the same returns as on local envs."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecMonitor

    from vortex_gym.baselines import ObservabilityPlanner
    from vortex_gym.sb3 import RemoteVecEnv, VortexVecEnv

    a, b = pair
    kw = dict(endpoints=[a.endpoint, b.endpoint], namespace=a.namespace, timeout=60.0)
    remote, local = RemoteVecEnv(4, "random", **kw, **CHEAP), VortexVecEnv(4, "random", **CHEAP)
    try:
        remote.seed(7)
        local.seed(7)
        np.testing.assert_array_equal(remote.reset(), local.reset())
        rng = np.random.default_rng(1)
        for _ in range(7):
            act = rng.uniform(-1, 1, size=(4, 2)).astype(np.float32)
            (o1, r1, d1, i1), (o2, r2, d2, i2) = remote.step(act), local.step(act)
            np.testing.assert_array_equal(o1, o2)
            np.testing.assert_array_equal(r1, r2)
            np.testing.assert_array_equal(d1, d2)
            for x, y in zip(i1, i2):
                assert x.keys() == y.keys()
                for k in x:
                    np.testing.assert_array_equal(x[k], y[k], err_msg=k)
        assert d1.dtype == d2.dtype and r1.dtype == r2.dtype

        venv = VecMonitor(remote)
        model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu", verbose=0)
        model.learn(total_timesteps=128)
        assert model.num_timesteps == 128
        assert len(model.ep_info_buffer) == 4 * (128 // 4 // 3)  # 32 steps per env, 3 decisions per CHEAP episode

        returns = []
        for v in (VecMonitor(remote), VecMonitor(local)):
            v.seed(21)
            returns.append(evaluate_policy(ObservabilityPlanner(v), v, n_eval_episodes=4, return_episode_rewards=True))
        assert returns[0] == returns[1]
    finally:
        remote.close()
        local.close()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_python_m_vortex_gym_serve(sig):
    """The server from the wheel: `python -m vortex_gym.serve --listen ...` serves an env
    (the same results as in-process) and stops on the signal, withdrawing its token."""
    s = Server(command=[sys.executable, "-m", "vortex_gym.serve"], id="wheel")
    try:
        env = RemoteVectorEnv(2, endpoints=[s.endpoint], namespace=s.namespace, timeout=5.0, **CHEAP)
        local = local_vec(2)
        assert_same_rollout(env, local, steps=4, mask_reset=False)
        s.proc.send_signal(sig)
        assert s.proc.wait(timeout=10) == 0
        with pytest.raises(vortex_gym.ServerError, match="wheel"):
            env.step(np.zeros((2, 2)))
        env.close()
    finally:
        s.stop()


def test_serve_refuses_bad_options():
    p = subprocess.run(
        [sys.executable, "-m", "vortex_gym.serve", "--listen", f"tcp/127.0.0.1:{free_port()}", "--lease-secs=-1"],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert p.returncode == 2 and "--lease-secs" in p.stderr, p.stderr
    p = subprocess.run([sys.executable, "-m", "vortex_gym.serve", "--mode", "bridge"], capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and "bridge" in p.stderr and "router" in p.stderr, p.stderr


def test_serve_takes_the_tls_and_request_cap_options():
    """`python -m vortex_gym.serve` parses the same options as env_server (cli::ServeArgs):
    the TLS files and --max-request-bytes reach the server, whose refusals name them."""
    p = subprocess.run([sys.executable, "-m", "vortex_gym.serve", "--help"], capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, p.stderr
    for opt in ("--tls-root-ca", "--tls-cert", "--tls-key", "--tls-client-auth", "--max-request-bytes"):
        assert opt in p.stdout, (opt, p.stdout)
    listen = ["--listen", f"tcp/127.0.0.1:{free_port()}"]
    cases = {
        "tls-root-ca": ["--tls-root-ca", "/nonexistent/ca.pem"],
        "max-request-bytes": ["--max-request-bytes", "10"],
        "go together": ["--tls-cert", __file__],
    }
    for what, args in cases.items():
        p = subprocess.run([sys.executable, "-m", "vortex_gym.serve", *listen, *args], capture_output=True, text=True, timeout=30)
        assert p.returncode == 2 and what in p.stderr, (what, p.returncode, p.stderr)
    # The route-only router applies the TLS options too.
    router = ["--mode", "router", "--max-envs", "0", "--tls-root-ca", "/nonexistent/ca.pem"]
    p = subprocess.run([sys.executable, "-m", "vortex_gym.serve", *listen, *router], capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and "tls-root-ca" in p.stderr, p.stderr


def test_a_step_failing_on_one_server_gives_global_indices_and_a_joined_partial(pair):
    """Fault injection (servers built with `fault-injection`, as `make py-test` builds them):
    5 envs over two servers (0..2 on a, 3..4 on b); env 1 of b's batch (env 4 of the vector)
    fails mid-segment. NumericalError.failed_envs == [4]; `partial` holds every other env's
    results (a's whole block included), equal to the in-process rollout."""
    a, b = pair
    env = RemoteVectorEnv(5, endpoints=[a.endpoint, b.endpoint], namespace=a.namespace, timeout=10.0, **CHEAP)
    local = local_vec(5)
    try:
        assert [(p.start, p.stop) for p in env.parts] == [(0, 3), (3, 5)]
        env.reset(seed=4)
        local.reset(seed=4)
        part = env.parts[1]
        fault = {"v": 1, "env_id": part.env_id, "env": 1, "step": 1}
        try:
            reply = part.session.get(
                f"vortex/{env.namespace}/{part.server_id}/__fault", payload=msgpack.packb(fault), timeout=5.0
            )
            out = msgpack.unpackb(next(iter(reply)).ok.payload.to_bytes())
        except Exception as err:  # noqa: BLE001
            pytest.skip(f"no fault-injection hook: {err}")
        if "error" in out:
            pytest.skip(f"the server has no fault-injection hook: {out['error']}")
        actions = np.array([[0.2, 0.1], [0.0, -0.3], [-0.5, 0.5], [0.4, 0.4], [0.1, -0.1]])
        with pytest.raises(vortex_gym.NumericalError, match=r"\[4\]") as info:
            env.step(actions)
        np.testing.assert_array_equal(info.value.failed_envs, [4])
        obs, rewards, terminated, truncated, infos = info.value.partial
        want = local.step(actions)
        for i in range(4):
            np.testing.assert_array_equal(obs[i], want[0][i])
            assert (rewards[i], terminated[i], truncated[i]) == (want[1][i], want[2][i], want[3][i]), i
        assert (obs[4] == 0).all() and rewards[4] == 0.0
        assert obs.shape == (5, env.obs_dim) and infos and all(len(v) == 5 for v in infos.values())
        # Env 4 resets itself on the next step (NEXT_STEP); the others go on as in-process.
        obs, rewards, *_ = env.step(actions)
        assert rewards[4] == 0.0
        np.testing.assert_array_equal(obs[:4], local.step(actions)[0][:4])
    finally:
        env.close()
        local.close()


def test_unreachable_endpoint_and_bad_arguments(pair):
    a, _ = pair
    closed = f"tcp/127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    with pytest.raises(vortex_gym.ServerError, match=rf"endpoints\[1\]|{closed}"):
        RemoteVectorEnv(2, endpoints=[a.endpoint, closed], namespace=a.namespace, timeout=2.0, **CHEAP)
    assert time.monotonic() - t0 < 4.0
    with pytest.raises(vortex_gym.ConfigError, match="endpoints"):
        RemoteVectorEnv(2, endpoints=[], namespace=a.namespace)
    with pytest.raises(vortex_gym.ConfigError, match="same argument"):
        RemoteVectorEnv(2, endpoints=[a.endpoint], connect=a.endpoint)
    with pytest.raises(vortex_gym.ConfigError, match="num_envs"):
        RemoteVectorEnv(0, endpoints=[a.endpoint], namespace=a.namespace)
