"""vortex_gym.remote.RemoteVectorEnv against a live env_server: the same seeds give the
same observations, rewards, flags and infos as the in-process VortexVectorEnv (NEXT_STEP and
SAME_STEP), planner actions come from the server, error replies raise the package's
exceptions, and a killed server raises ServerError within the timeout."""

from __future__ import annotations

import json
import os
import threading
import time

import numpy as np
import pytest
import zenoh
from gymnasium.vector import AutoresetMode
from server_util import CHEAP, Server, free_port

import vortex_gym
from vortex_gym.baselines import AveragedPlanner, BayesTablePolicy, CertaintyEquivalentPolicy, InformationGainPolicy
from vortex_gym.remote import RemoteVectorEnv


@pytest.fixture(scope="module")
def server():
    s = Server()
    yield s
    s.stop()


def remote(server, n, mode=AutoresetMode.NEXT_STEP, **kw):
    return RemoteVectorEnv(n, autoreset_mode=mode, connect=server.endpoint, namespace=server.namespace, **CHEAP, **kw)


def assert_infos_equal(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], dict):
            assert_infos_equal(a[k], b[k])
        elif a[k].dtype == object:
            for x, y in zip(a[k], b[k]):
                np.testing.assert_array_equal(x, y)
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_remote_rollout_equals_in_process(server, mode):
    n = 3
    env = remote(server, n, mode)
    local = vortex_gym.VortexVectorEnv(n, autoreset_mode=mode, **CHEAP)
    try:
        assert env.single_observation_space == local.single_observation_space
        assert env.metadata["autoreset_mode"] == mode
        (o1, i1), (o2, i2) = env.reset(seed=5), local.reset(seed=5)
        np.testing.assert_array_equal(o1, o2)
        assert_infos_equal(i1, i2)
        rng = np.random.default_rng(0)
        ends = 0
        for _ in range(8):
            a = rng.uniform(-1.2, 1.2, size=(n, 2))
            r1, r2 = env.step(a), local.step(a)
            for x, y in zip(r1[:4], r2[:4]):
                np.testing.assert_array_equal(x, y)
            assert_infos_equal(r1[4], r2[4])
            ends += int((r1[2] | r1[3]).sum())
        assert ends > 0
        # A masked reset with options.
        mask = np.array([False, True, False])
        (o1, i1) = env.reset(seed=[None, 9, None], options={"reset_mask": mask, "truth": [30.0, 0.5, 0.8]})
        (o2, i2) = local.reset(seed=[None, 9, None], options={"reset_mask": mask, "truth": [30.0, 0.5, 0.8]})
        np.testing.assert_array_equal(o1, o2)
        assert_infos_equal(i1, i2)
    finally:
        env.close()
        local.close()


def test_plan_and_errors(server):
    env = remote(server, 2)
    try:
        env.reset(seed=0)
        a = env.plan("fixed:30,10")
        np.testing.assert_allclose(a, [[-0.25, 2 * 5 / 35 - 1]] * 2)
        env.step(env.plan("planner", timeout=60))
        with pytest.raises(vortex_gym.ActionError, match="env 1"):
            env.step([[0.0, 0.0], [np.nan, 0.0]])
        with pytest.raises(vortex_gym.ActionError, match="shape"):
            env.step([0.0, 0.0])
        with pytest.raises(vortex_gym.ConfigError, match="policy"):
            env.plan("oracle")
    finally:
        env.close()
    with pytest.raises(vortex_gym.ConfigError, match="t_final"):
        RemoteVectorEnv(1, connect=server.endpoint, namespace=server.namespace, t_final=-1.0)
    with pytest.raises(vortex_gym.ServerError):
        env.step([[0.0, 0.0]] * 2)  # closed


@pytest.mark.parametrize(
    "make",
    [
        lambda env: CertaintyEquivalentPolicy(env, "adaptive"),
        lambda env: BayesTablePolicy(env, "adaptive"),
        lambda env: InformationGainPolicy(env, draws=3),
        lambda env: AveragedPlanner(env, draws=2),
    ],
    ids=["ce", "bayes", "eig", "planner_avg"],
)
def test_posterior_policies_act_on_the_server_as_in_process(server, make):
    """The policies that read the posterior run next to the remote envs (``plan``) and give
    the in-process actions bit for bit over an episode end and its autoreset (their draws
    come from the episode's key, not from state of their own)."""
    n = 2
    env = remote(server, n)
    local = vortex_gym.VortexVectorEnv(n, **CHEAP)
    try:
        (o1, _), (o2, _) = env.reset(seed=21), local.reset(seed=21)
        on_server, here = make(env), make(local)
        assert on_server.name == here.name
        ends, live = 0, np.ones(n, dtype=bool)
        for _ in range(5):
            a1, a2 = on_server.predict(o1)[0], here.predict(o2)[0]
            # An env that ended is reset by this step (NEXT_STEP): its action is ignored and
            # the server does not plan for it.
            np.testing.assert_array_equal(a1[live], a2[live])
            r1, r2 = env.step(a2), local.step(a2)
            o1, o2 = r1[0], r2[0]
            np.testing.assert_array_equal(o1, o2)
            live = ~(r1[2] | r1[3])
            ends += int(r1[2].sum())
        assert ends > 0
    finally:
        env.close()
        local.close()


def test_a_killed_server_raises_server_error_within_the_timeout():
    s = Server()
    try:
        env = RemoteVectorEnv(1, connect=s.endpoint, namespace=s.namespace, timeout=3.0, **CHEAP)
        env.reset(seed=0)
        s.stop()
        t0 = time.monotonic()
        with pytest.raises(vortex_gym.ServerError):
            env.step([[0.0, 0.0]])
        assert time.monotonic() - t0 < 4.0
        env.close()
    finally:
        if s.proc.poll() is None:
            s.stop()


def test_a_step_failing_for_some_envs_reports_them_and_the_others_results(server):
    """Fault injection (the server built with the `fault-injection` feature, as `make
    py-test` builds it): env 1 fails mid-segment; NumericalError names it in `failed_envs`
    and `partial` holds the other envs' results, equal to the in-process env's."""
    env = remote(server, 3)
    local = vortex_gym.VortexVectorEnv(3, **CHEAP)
    try:
        env.reset(seed=2)
        local.reset(seed=2)
        try:
            env._call("__fault", {"v": 1, "env_id": env.env_id, "env": 1, "step": 2})
        except vortex_gym.ServerError as err:
            pytest.skip(f"the server has no fault-injection hook: {err}")
        a = np.array([[0.2, 0.1], [0.0, -0.3], [-0.5, 0.5]])
        with pytest.raises(vortex_gym.NumericalError, match="env 1") as info:
            env.step(a)
        np.testing.assert_array_equal(info.value.failed_envs, [1])
        obs, rewards, terminated, truncated, _ = info.value.partial
        want = local.step(a)
        for i in (0, 2):
            np.testing.assert_array_equal(obs[i], want[0][i])
            assert rewards[i] == want[1][i] and terminated[i] == want[2][i] and truncated[i] == want[3][i]
        assert (obs[1] == 0).all() and rewards[1] == 0.0
        # Env 1 resets itself on the next step (NEXT_STEP), the others go on.
        obs, rewards, *_ = env.step(a)
        assert rewards[1] == 0.0
        np.testing.assert_array_equal(obs[[0, 2]], local.step(a)[0][[0, 2]])
    finally:
        env.close()
        local.close()


def test_sigterm_stops_the_server_cleanly_and_the_client_sees_it_gone():
    import signal

    s = Server()
    try:
        env = RemoteVectorEnv(1, connect=s.endpoint, namespace=s.namespace, timeout=5.0, **CHEAP)
        env.reset(seed=0)
        t0 = time.monotonic()
        s.proc.send_signal(signal.SIGTERM)
        assert s.proc.wait(timeout=10) == 0
        deadline = time.monotonic() + 2.0
        while not env.parts[0].lost and time.monotonic() < deadline:
            time.sleep(0.005)
        assert env.parts[0].lost, "the server's liveliness token did not vanish"
        assert time.monotonic() - t0 < 3.0
        with pytest.raises(vortex_gym.ServerError, match="gone"):
            env.step([[0.0, 0.0]])
        env.close()
    finally:
        if s.proc.poll() is None:
            s.stop()


def test_remote_turn_option_has_three_action_components(server):
    """`action.turn = "agent"`: the spec's action_dim is 3, steps equal the in-process env
    and the server's planner returns 3 components (the paper's sign, +1)."""
    n = 2
    env = remote(server, n, action={"turn": "agent"})
    local = vortex_gym.VortexVectorEnv(n, action={"turn": "agent"}, **CHEAP)
    try:
        assert env.spec_reply["action_dim"] == 3 and env.single_action_space.shape == (3,)
        (o1, _), (o2, _) = env.reset(seed=2), local.reset(seed=2)
        np.testing.assert_array_equal(o1, o2)
        plan = env.plan("planner")
        assert plan.shape == (n, 3) and np.all(plan[:, 2] == 1.0)
        a = np.array([[0.0, -0.5, -1.0], [0.3, 0.2, 1.0]])
        for x, y in zip(env.step(a)[:4], local.step(a)[:4]):
            np.testing.assert_array_equal(x, y)
        with pytest.raises(vortex_gym.ActionError):
            env.step(np.zeros((n, 2)))
    finally:
        env.close()
        local.close()


def test_a_token_seen_before_its_queryable_does_not_lose_the_first_request():
    """Regression: Zenoh may deliver a server's liveliness token before the queryable behind
    it (eclipse-zenoh/zenoh#588), and a request sent then matches no queryable: no reply. The
    client took the token for a serving server and its first request was lost. Here a router
    holds the server's token 0.4 s before the server starts: the client must wait for the
    queryable (its ``ping``) and its ``make`` must succeed."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    namespace = f"early{os.getpid()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(conf)
    token = router.liveliness().declare_token(f"vortex/{namespace}/late/alive")
    started: dict[str, Server] = {}

    def start_late() -> None:
        time.sleep(0.4)
        started["server"] = Server("--mode", "client", "--connect", endpoint, namespace=namespace, id="late", listen=False)

    late = threading.Thread(target=start_late)
    late.start()
    try:
        t0 = time.monotonic()
        venv = RemoteVectorEnv(1, connect=endpoint, namespace=namespace, server_ids=["late"], timeout=20.0, **CHEAP)
        waited = time.monotonic() - t0
        obs, _ = venv.reset(seed=0)
        assert obs.shape[0] == 1
        assert waited >= 0.3, f"made after {waited:.3f} s, before the server's queryable existed"
        venv.close()
    finally:
        late.join()
        if "server" in started:
            started["server"].stop()
        token.undeclare()
        router.close()
