"""Environments on an ``env_server`` over Eclipse Zenoh: :class:`RemoteVectorEnv`.

A pure-Python client of protocol v1 (``docs/protocol.md``) with ``eclipse-zenoh`` and
``msgpack``; the envs, and the baseline policies (:meth:`RemoteVectorEnv.plan`), run on the
server. Start one with ``cargo run -p env_server --release -- serve`` (it listens on
``tcp/127.0.0.1:7447``)::

    env = RemoteVectorEnv(4, connect="tcp/127.0.0.1:7447", t_final=600.0)
    obs, infos = env.reset(seed=0)
    obs, rewards, terminated, truncated, infos = env.step(env.plan("planner"))

Same semantics as :class:`vortex_gym.VortexVectorEnv` (seeding ``s + i``, ``reset_mask``,
autoreset modes, the infos layout): the same seeds give bit-identical observations.
Every request has a timeout (``timeout`` seconds): a server that does not answer, or is
gone, raises :class:`vortex_gym.ServerError`; error replies raise the matching exception
(``ConfigError``, ``ActionError``, ``EpisodeError``, ``NumericalError``, else
``ServerError``). A step that fails for some envs only raises ``NumericalError`` with
``failed_envs`` (their indices; they reset on the next step, or need a masked reset under
``DISABLED``) and ``partial`` (the step's five results, valid for the other envs).

TLS (``tls/HOST:PORT`` endpoints): ``tls={"root_ca": "ca.pem", "cert": "client.pem",
"key": "client.key"}`` (``cert`` and ``key`` only for a server that requires client
certificates); a refused handshake raises ``ServerError`` at once.
"""

from __future__ import annotations

import json
import time
import uuid
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import msgpack
import numpy as np
import zenoh
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from .envs import _plain, options_json
from .exceptions import ActionError, ConfigError, EpisodeError, NumericalError, ServerError
from .vector import _MODES, _mode_of, _with_masks, reset_arguments

__all__ = ["RemoteVectorEnv", "PROTOCOL_VERSION"]

#: The protocol version this client speaks.
PROTOCOL_VERSION = 1

_ERRORS = {"config": ConfigError, "action": ActionError, "episode": EpisodeError, "numerical": NumericalError}


_TLS_KEYS = {"root_ca": "root_ca_certificate", "cert": "connect_certificate", "key": "connect_private_key"}


def _zenoh_config(connect: Sequence[str], mode: str = "client", tls: dict[str, Any] | None = None) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if tls is not None:
        if not isinstance(tls, dict) or set(tls) - set(_TLS_KEYS):
            raise ConfigError(f"invalid `tls` = {tls!r}: allowed a dict with keys {sorted(_TLS_KEYS)} (PEM file paths)")
        if ("cert" in tls) != ("key" in tls):
            raise ConfigError("invalid `tls`: `cert` and `key` go together (give both or neither)")
        for name, key in _TLS_KEYS.items():
            if name in tls:
                path = Path(tls[name])
                if not path.is_file():
                    raise ConfigError(f"invalid `tls[{name!r}]` = {str(path)!r}: no such file (a PEM file)")
                conf.insert_json5(f"transport/link/tls/{key}", json.dumps(str(path.resolve())))
        conf.insert_json5("transport/link/tls/enable_mtls", "true" if "cert" in tls else "false")
    return conf


def _infos(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Per-env info maps as one array per key, as the native vector env has them: a key
    computed only on request (``xi_true``) is absent when no env has it, NaN where one lacks it."""
    out: dict[str, np.ndarray] = {}
    for key in rows[0]:
        if all(r[key] is None for r in rows):
            continue
        values = [np.nan if r[key] is None else r[key] for r in rows]
        out[key] = np.asarray(values, dtype=np.float64 if key in ("xi_true", "rho", "radius") else None)
    return out


class RemoteVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` vortex-sampling envs hosted by an ``env_server`` (module docs).

    Arguments: ``num_envs``; ``scenario`` (``paper``, ``random``) or ``config`` (a TOML file,
    sent as text); ``autoreset_mode``; ``connect`` (a Zenoh endpoint or a list of them);
    ``namespace``; ``server_id`` (None: the first server alive in the namespace);
    ``timeout`` (seconds per request); ``threads`` (the server's threads for this batch;
    None: its choice); ``tls`` (PEM paths ``root_ca``, ``cert``, ``key``; module docs); any
    ``EnvConfig`` field as a keyword argument (sent as overrides).
    """

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str = "paper",
        autoreset_mode: Any = AutoresetMode.NEXT_STEP,
        *,
        connect: str | Sequence[str] = "tcp/127.0.0.1:7447",
        namespace: str = "vortex",
        server_id: str | None = None,
        timeout: float = 10.0,
        threads: int | None = None,
        config: str | Path | None = None,
        copy: bool = True,
        tls: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        mode = _mode_of(autoreset_mode)
        if not (isinstance(timeout, (int, float)) and timeout > 0):
            raise ConfigError(f"invalid `timeout` = {timeout!r}: allowed a number of seconds > 0")
        self.timeout = float(timeout)
        self.namespace = namespace
        self.copy = copy
        self._session: zenoh.Session | None = None
        self._lost = False
        endpoints = [connect] if isinstance(connect, str) else list(connect)
        conf = _zenoh_config(endpoints, tls=tls)
        try:
            self._session = zenoh.open(conf)
        except zenoh.ZError as err:
            raise ServerError(
                f"cannot connect to {endpoints}: {err} (is the server running there? a `tls/` endpoint needs "
                "`tls={'root_ca': ...}` and, if it requires client auth, a `cert` and `key` its CA signed)"
            ) from None
        try:
            self.server_id = server_id or self._discover()
            self.client_id = f"py-{uuid.uuid4().hex}"
            live = self._session.liveliness()
            self._token = live.declare_token(f"vortex/{namespace}/clients/{self.client_id}")
            self._watch = live.declare_subscriber(
                f"vortex/{namespace}/{self.server_id}/alive", self._on_alive, history=True
            )
            request: dict[str, Any] = {
                "v": PROTOCOL_VERSION,
                "num_envs": num_envs,
                "autoreset": _MODES[mode],
                "client_id": self.client_id,
            }
            if config is not None:
                try:
                    request["toml"] = Path(config).read_text()
                except OSError as err:
                    raise ConfigError(f"cannot read config file `{config}`: {err.strerror}") from None
            else:
                request["scenario"] = scenario
            if kwargs:
                request["overrides"] = _plain(kwargs, "kwargs")
            if threads is not None:
                request["threads"] = threads
            self.spec_reply = self._call("make", request)
        except BaseException:
            self._session.close()
            self._session = None
            raise
        s = self.spec_reply
        self.env_id = s["env_id"]
        self.num_envs = s["num_envs"]
        self.obs_dim = s["obs_dim"]
        self.metadata = {"autoreset_mode": mode, "render_modes": []}
        self.render_mode = None
        low, high = np.frombuffer(s["obs_low"], "<f4"), np.frombuffer(s["obs_high"], "<f4")
        self.single_observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._all_true = np.ones(self.num_envs, dtype=np.bool_)
        self._all_true.flags.writeable = False

    # -- transport --------------------------------------------------------------------
    def _on_alive(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self._lost = True

    def _discover(self) -> str:
        assert self._session is not None
        pattern = f"vortex/{self.namespace}/*/alive"
        deadline = time.monotonic() + self.timeout
        while True:
            for reply in self._session.liveliness().get(pattern, timeout=0.5):
                if reply.ok is not None:
                    return str(reply.ok.key_expr).split("/")[-2]
            if time.monotonic() >= deadline:
                raise ServerError(f"no env_server alive under `{pattern}` within {self.timeout} s")
            time.sleep(0.02)

    def _call(self, op: str, request: dict[str, Any], timeout: float | None = None) -> dict[str, Any]:
        if self._session is None:
            raise ServerError(f"`{op}` on a closed RemoteVectorEnv")
        if self._lost:
            raise ServerError(f"server `{self.server_id}` is gone (its liveliness token vanished)")
        timeout = self.timeout if timeout is None else timeout
        key = f"vortex/{self.namespace}/{self.server_id}/{op}"
        start = time.monotonic()
        for reply in self._session.get(key, payload=msgpack.packb(request), timeout=timeout):
            if reply.ok is None:
                raise ServerError(f"`{op}`: a Zenoh error reply: {reply.err.payload.to_bytes()!r}")
            out = msgpack.unpackb(reply.ok.payload.to_bytes())
            if out.get("v") != PROTOCOL_VERSION:
                raise ServerError(f"`{op}`: a reply of protocol version {out.get('v')!r}, expected 1")
            if "error" in out:
                e = out["error"]
                exc = _ERRORS.get(e["kind"], ServerError)(f"{e['cause']} (server: {e['kind']}; {e['remedy']})")
                if "partial" in e and "failed" in e:
                    exc.failed_envs = np.array([f["env"] for f in e["failed"]], dtype=np.int64)
                    exc.partial = self._step_result(e["partial"])
                raise exc
            return out
        if self._lost:
            raise ServerError(f"server `{self.server_id}` is gone (its liveliness token vanished)")
        if time.monotonic() - start >= 0.9 * timeout:
            raise ServerError(f"`{op}`: no reply from server `{self.server_id}` within {timeout} s")
        raise ServerError(f"`{key}`: no server answered (not running, or another id or namespace)")

    # -- gymnasium --------------------------------------------------------------------
    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        seeds, mask, options = reset_arguments(self, seed, options)
        request: dict[str, Any] = {"v": PROTOCOL_VERSION, "env_id": self.env_id, "seeds": seeds}
        if mask is not None:
            request["mask"] = mask.astype(np.uint8).tobytes()
        if options:
            request["options"] = json.loads(options_json(options) or "{}")
        r = self._call("reset", request)
        obs = np.frombuffer(r["obs"], "<f4").reshape(self.num_envs, self.obs_dim).copy()
        return obs, _with_masks(_infos(r["infos"]), self._all_true, mask)

    def step(self, actions: Any):
        try:
            a = np.ascontiguousarray(np.asarray(actions, dtype="<f8"))
        except (TypeError, ValueError) as err:
            raise ActionError(f"invalid `actions`: {err}: allowed a float array of shape ({self.num_envs}, 2)") from None
        if a.shape != (self.num_envs, 2):
            raise ActionError(f"invalid `actions`: shape {a.shape}: allowed shape ({self.num_envs}, 2)")
        r = self._call("step", {"v": PROTOCOL_VERSION, "env_id": self.env_id, "actions": a.tobytes()})
        return self._step_result(r)

    def _step_result(self, r: dict[str, Any]):
        """A step reply as Gymnasium's five results."""
        n, d = self.num_envs, self.obs_dim
        obs = np.frombuffer(r["obs"], "<f4").reshape(n, d).copy()
        rewards = np.frombuffer(r["rewards"], "<f8").copy()
        terminated = np.frombuffer(r["terminated"], np.uint8).astype(bool)
        truncated = np.frombuffer(r["truncated"], np.uint8).astype(bool)
        infos = _with_masks(_infos(r["infos"]), self._all_true)
        if "has_final" in r:
            ended = np.frombuffer(r["has_final"], np.uint8).astype(bool)
            if ended.any():
                final_rows = np.frombuffer(r["final_obs"], "<f4").reshape(n, d)
                final_obs = np.empty(n, dtype=object)
                for i in np.flatnonzero(ended):
                    final_obs[i] = final_rows[i].copy()
                infos["final_obs"] = final_obs
                infos["_final_obs"] = ended.copy()
                finals = r["final_infos"]
                proto = next(f for f in finals if f is not None)
                rows = [f if f is not None else proto for f in finals]
                final_info: dict[str, Any] = {}
                for key, arr in _infos(rows).items():
                    final_info[key] = arr
                    final_info[f"_{key}"] = ended.copy()
                infos["final_info"] = final_info
                infos["_final_info"] = ended.copy()
        return obs, rewards, terminated, truncated, infos

    def plan(self, policy: str = "planner", timeout: float | None = None) -> np.ndarray:
        """The actions of a baseline policy (``planner``, ``hysteresis:1``, ``fixed:30,10``,
        ``random:SEED``, ...) for every env, computed on the server: ``(num_envs, 2)``."""
        r = self._call("plan", {"v": PROTOCOL_VERSION, "env_id": self.env_id, "policy": policy}, timeout)
        return np.frombuffer(r["actions"], "<f8").reshape(self.num_envs, 2).copy()

    def close_extras(self, **kwargs: Any) -> None:
        if self._session is None:
            return
        try:
            if not self._lost:
                self._call("close", {"v": PROTOCOL_VERSION, "env_id": self.env_id}, timeout=min(self.timeout, 2.0))
        except ServerError:
            pass  # gone already: its lease frees the envs
        finally:
            self._session.close()
            self._session = None

    def __repr__(self) -> str:
        return f"<RemoteVectorEnv env_id={getattr(self, 'env_id', None)} server={getattr(self, 'server_id', None)}>"
