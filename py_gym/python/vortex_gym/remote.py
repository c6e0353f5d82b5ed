"""Environments on one or more ``env_server`` processes over Eclipse Zenoh: :class:`RemoteVectorEnv`.

A pure-Python client of protocol v1 (``docs/protocol.md``) with ``eclipse-zenoh`` and
``msgpack``; the envs, and the baseline policies (:meth:`RemoteVectorEnv.plan`), run on the
servers. Start servers with ``vortex-gym serve`` (or ``cargo run -p env_server --release --
serve``; both listen on ``tcp/127.0.0.1:7447`` by default) and spread envs over them::

    env = RemoteVectorEnv(num_envs=8, endpoints=["tcp/hostA:7447", "tcp/hostB:7447"], t_final=600.0)
    obs, infos = env.reset(seed=0)
    obs, rewards, terminated, truncated, infos = env.step(env.plan("planner"))

``endpoints`` are Zenoh endpoints: servers, or a router (one endpoint) behind which several
servers serve. The envs are split into contiguous blocks, one batch per server (servers in
the order of ``endpoints``, then by id), as evenly as possible; every request goes to all of
them at once and the replies are joined in env order, so one step costs one round trip to
the slowest server.

Same semantics as :class:`vortex_gym.VortexVectorEnv` (seeding ``s + i`` over the whole
vector, ``reset_mask``, autoreset modes, the infos layout): the same seeds give
bit-identical observations, rewards and infos however the envs are split. Every request has
a timeout (``timeout`` seconds): a server that does not answer, or is gone, raises
:class:`vortex_gym.ServerError` naming the server and the envs it held (its ``lost``
attribute maps server id -> env indices); the other servers keep their envs. Error replies
raise the matching exception (``ConfigError``, ``ActionError``, ``EpisodeError``,
``NumericalError``, else ``ServerError``). A step that fails for some envs only raises
``NumericalError`` with ``failed_envs`` (their indices in the whole vector, over every
server; they reset on the next step, or need a masked reset under ``DISABLED``) and
``partial`` (the step's five results joined over the servers, valid for the other envs: the
servers where no env failed contribute their whole rows).

TLS (``tls/HOST:PORT`` endpoints): ``tls={"root_ca": "ca.pem", "cert": "client.pem",
"key": "client.key"}`` (``cert`` and ``key`` only for a server that requires client
certificates) applies to the session of every endpoint; a refused handshake raises
``ServerError`` at once.
"""

from __future__ import annotations

import json
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import msgpack
import numpy as np
import zenoh
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from .envs import _plain, options_json
from .exceptions import ActionError, ConfigError, EpisodeError, NumericalError, ServerError, VortexGymError
from .vector import _MODES, _mode_of, _with_masks, reset_arguments

__all__ = ["RemoteVectorEnv", "PROTOCOL_VERSION", "discover"]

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


def _span(start: int, stop: int) -> str:
    return f"env {start}" if stop - start == 1 else f"envs {start}..{stop - 1}"


def discover(session: zenoh.Session, namespace: str, wait: float = 0.5) -> list[str]:
    """The ids of the servers alive in ``namespace`` that ``session`` reaches (sorted)."""
    ids = set()
    for reply in session.liveliness().get(f"vortex/{namespace}/*/alive", timeout=wait):
        if reply.ok is not None:
            ids.add(str(reply.ok.key_expr).split("/")[-2])
    return sorted(ids)


@dataclass
class _Part:
    """The block ``[start, stop)`` of the vector's envs: one batch on one server."""

    session: zenoh.Session
    server_id: str
    client_id: str
    start: int
    stop: int
    env_id: int = -1
    lost: bool = False
    watch: Any = field(default=None, repr=False)

    @property
    def n(self) -> int:
        return self.stop - self.start

    def where(self) -> str:
        return f"server `{self.server_id}` ({_span(self.start, self.stop)})"


class RemoteVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` vortex-sampling envs hosted by one or more ``env_server`` processes (module docs).

    Arguments: ``num_envs``; ``scenario`` (``paper``, ``random``, ``hard``) or ``config`` (a
    TOML file, sent as text); ``autoreset_mode``; ``endpoints`` (Zenoh endpoints: servers,
    or a router; ``connect`` is the same argument under its first name, a string or a list);
    ``namespace``; ``server_ids`` (the servers to use, in this order; default every server
    alive through the endpoints, at least one per endpoint); ``num_servers`` (wait, up to
    ``timeout``, until this many servers are alive: for servers behind a router);
    ``server_id`` (one server: ``server_ids=[server_id]``); ``timeout`` (seconds per
    request); ``threads`` (each server's threads for its batch; None: its choice); ``tls``
    (PEM paths ``root_ca``, ``cert``, ``key``, for every endpoint; module docs); any
    ``EnvConfig`` field as a keyword argument (sent as overrides).
    """

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str = "paper",
        autoreset_mode: Any = AutoresetMode.NEXT_STEP,
        *,
        endpoints: str | Sequence[str] | None = None,
        connect: str | Sequence[str] | None = None,
        namespace: str = "vortex",
        server_ids: Sequence[str] | None = None,
        num_servers: int | None = None,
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
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or not 1 <= num_envs <= 100_000:
            raise ConfigError(f"invalid `num_envs` = {num_envs!r}: allowed an integer in [1, 100000]")
        if endpoints is not None and connect is not None:
            raise ConfigError("`endpoints` and `connect` are the same argument: give one")
        if server_id is not None and server_ids is not None:
            raise ConfigError("`server_id` and `server_ids` both given: give one (server_ids=[...] for several)")
        if num_servers is not None and (isinstance(num_servers, bool) or not isinstance(num_servers, int) or num_servers < 1):
            raise ConfigError(f"invalid `num_servers` = {num_servers!r}: allowed an integer >= 1 or None")
        given = endpoints if endpoints is not None else connect
        if given is None:
            given = "tcp/127.0.0.1:7447"
        self.endpoints = [given] if isinstance(given, str) else list(given)
        if not self.endpoints or not all(isinstance(e, str) and e for e in self.endpoints):
            raise ConfigError(f"invalid `endpoints` = {given!r}: allowed a non-empty list of Zenoh endpoints like 'tcp/HOST:7447'")
        self.timeout = float(timeout)
        self.namespace = namespace
        self.copy = copy
        self.parts: list[_Part] = []
        self._sessions: list[zenoh.Session] = []
        self._tokens: list[Any] = []
        self._tls = tls
        _zenoh_config(self.endpoints, tls=tls)  # a bad `tls` is a ConfigError before any connection
        want = [server_id] if server_id is not None else (list(server_ids) if server_ids is not None else None)
        try:
            servers = self._connect(want, num_servers)
            self.num_envs = int(num_envs)
            used = servers[: self.num_envs]
            base, extra = divmod(self.num_envs, len(used))
            start = 0
            for k, (session, sid, cid) in enumerate(used):
                n = base + (k < extra)
                self.parts.append(_Part(session, sid, cid, start, start + n))
                start += n
            for part in self.parts:
                part.watch = part.session.liveliness().declare_subscriber(
                    f"vortex/{namespace}/{part.server_id}/alive", self._on_alive(part), history=True
                )
            request: dict[str, Any] = {"v": PROTOCOL_VERSION, "autoreset": _MODES[mode]}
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
            made: list[dict[str, Any] | None] = []
            try:
                specs = self._call_all(
                    "make", [{**request, "num_envs": p.n, "client_id": p.client_id} for p in self.parts], replies=made
                )
            finally:  # parts made when another failed are closed below (else their lease frees them)
                for p, reply in zip(self.parts, made):
                    p.env_id = reply["env_id"] if reply is not None and "env_id" in reply else -1
        except BaseException:
            self._close_all()
            raise
        s = self.spec_reply = specs[0]
        for p, other in zip(self.parts[1:], specs[1:]):
            if (other["obs_dim"], other["obs_low"], other["obs_high"]) != (s["obs_dim"], s["obs_low"], s["obs_high"]):
                self._close_all()
                raise ServerError(f"{p.where()} made envs with other observation bounds than server `{self.parts[0].server_id}`: mixed server versions?")
        #: The specs of the batches, one per part (server).
        self.specs = specs
        self.obs_dim = s["obs_dim"]
        self.action_dim = int(s["action_dim"])
        self.metadata = {"autoreset_mode": mode, "render_modes": []}
        self.render_mode = None
        low, high = np.frombuffer(s["obs_low"], "<f4"), np.frombuffer(s["obs_high"], "<f4")
        self.single_observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (self.action_dim,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._all_true = np.ones(self.num_envs, dtype=np.bool_)
        self._all_true.flags.writeable = False

    # -- compatibility with the one-server client ------------------------------------
    @property
    def env_id(self) -> int:
        """The batch id on the first server (one-server use)."""
        return self.parts[0].env_id

    @property
    def server_id(self) -> str:
        """The first server's id (one-server use; ``parts`` lists them all)."""
        return self.parts[0].server_id

    @property
    def server_ids(self) -> list[str]:
        """The servers hosting the envs, in env order."""
        return [p.server_id for p in self.parts]

    # -- transport --------------------------------------------------------------------
    def _connect(self, want: list[str] | None, num_servers: int | None) -> list[tuple[zenoh.Session, str, str]]:
        """One client session per endpoint; the servers to use, with the session reaching
        each and the client id (lease token) of that session."""
        tag = uuid.uuid4().hex
        for k, endpoint in enumerate(self.endpoints):
            conf = _zenoh_config([endpoint], tls=self._tls)
            try:
                self._sessions.append(zenoh.open(conf))
            except Exception as err:  # zenoh.ZError: unreachable, not an endpoint, or a refused TLS handshake
                hint = (
                    " (a `tls/` endpoint needs `tls={'root_ca': ...}` and, if the server requires client auth, "
                    "a `cert` and `key` its CA signed)"
                    if endpoint.startswith("tls/")
                    else ""
                )
                raise ServerError(f"cannot connect to `{endpoint}` (endpoints[{k}]): {err}{hint}") from None
            cid = f"py-{tag}-{k}"
            self._tokens.append(self._sessions[-1].liveliness().declare_token(f"vortex/{self.namespace}/clients/{cid}"))
        deadline = time.monotonic() + self.timeout
        while True:
            found: dict[str, tuple[zenoh.Session, str, str]] = {}
            order: list[str] = []
            per_endpoint = []
            for k, session in enumerate(self._sessions):
                ids = discover(session, self.namespace, wait=0.5)
                per_endpoint.append(ids)
                for sid in ids:
                    if sid not in found:
                        found[sid] = (session, sid, f"py-{tag}-{k}")
                        order.append(sid)
            if want is not None:
                missing = [s for s in want if s not in found]
                if not missing:
                    return self._await_queryables([found[s] for s in want], deadline)
            else:
                enough = all(per_endpoint) and (num_servers is None or len(order) >= num_servers)
                if enough:
                    return self._await_queryables([found[s] for s in order], deadline)
            if time.monotonic() >= deadline:
                pattern = f"vortex/{self.namespace}/*/alive"
                if want is not None:
                    raise ServerError(f"servers {missing} not alive under `{pattern}` within {self.timeout} s (alive: {order})")
                silent = [e for e, ids in zip(self.endpoints, per_endpoint) if not ids]
                if silent:
                    raise ServerError(f"no env_server alive under `{pattern}` through {silent} within {self.timeout} s")
                raise ServerError(f"{len(order)} env_server(s) alive under `{pattern}` within {self.timeout} s, `num_servers` = {num_servers} asked")
            time.sleep(0.02)

    def _await_queryables(
        self, servers: list[tuple[zenoh.Session, str, str]], deadline: float
    ) -> list[tuple[zenoh.Session, str, str]]:
        """``servers``, once each answers a ``ping`` (any reply: a server without ``ping``
        answers ``not_found``), or ServerError at ``deadline``. Zenoh may deliver a server's
        liveliness token before the queryable behind it (eclipse-zenoh/zenoh#588); a request
        sent then matches no queryable and its query ends at once with no reply."""
        ping = msgpack.packb({"v": PROTOCOL_VERSION})
        waiting = list(servers)
        while True:
            silent = []
            for session, sid, cid in waiting:
                wait = max(0.05, min(0.5, deadline - time.monotonic()))
                if not list(session.get(f"vortex/{self.namespace}/{sid}/ping", payload=ping, timeout=wait)):
                    silent.append((session, sid, cid))
            if not silent:
                return servers
            if time.monotonic() >= deadline:
                ids = [sid for _, sid, _ in silent]
                raise ServerError(f"servers {ids} are alive but not serving: no queryable answered `ping` within {self.timeout} s")
            waiting = silent
            time.sleep(0.02)

    @staticmethod
    def _on_alive(part: _Part):
        def on_alive(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                part.lost = True

        return on_alive

    def _lost_error(self, lost: list[_Part], op: str, why: str) -> ServerError:
        alive = [p for p in self.parts if p not in lost]
        kept = "; ".join(p.where() for p in alive) or "none"
        err = ServerError(
            f"`{op}`: " + "; ".join(p.where() for p in lost) + f" {why}: those envs are lost (still served: {kept}); "
            "make a new RemoteVectorEnv on running servers"
        )
        err.lost = {p.server_id: list(range(p.start, p.stop)) for p in lost}  # type: ignore[attr-defined]
        return err

    def _call_all(
        self,
        op: str,
        requests: list[dict[str, Any]],
        timeout: float | None = None,
        replies: list[dict[str, Any] | None] | None = None,
    ) -> list[dict[str, Any]]:
        """Sends ``requests[k]`` to part ``k``, all at once, and returns the replies in part
        order; a part that does not answer, or is gone, raises ServerError naming every such
        part (after every reply has arrived or timed out), an error reply the matching
        exception. ``replies``: filled with every part's reply (None if none) even when this
        raises."""
        if not self._sessions:
            raise ServerError(f"`{op}` on a closed RemoteVectorEnv")
        gone = [p for p in self.parts if p.lost]
        if gone:
            raise self._lost_error(gone, op, "is gone (its liveliness token vanished)")
        timeout = self.timeout if timeout is None else timeout
        start = time.monotonic()
        pending = [
            p.session.get(
                f"vortex/{self.namespace}/{p.server_id}/{op}", payload=msgpack.packb(r), timeout=timeout
            )
            for p, r in zip(self.parts, requests)
        ]
        if replies is None:
            replies = []
        failure: Exception | None = None
        for p, handler in zip(self.parts, pending):
            out = None
            for reply in handler:
                if reply.ok is None:
                    failure = failure or ServerError(f"`{op}` on {p.where()}: a Zenoh error reply: {reply.err.payload.to_bytes()!r}")
                    break
                out = msgpack.unpackb(reply.ok.payload.to_bytes())
                break
            if out is not None and out.get("v") != PROTOCOL_VERSION:
                failure = failure or ServerError(f"`{op}` on {p.where()}: a reply of protocol version {out.get('v')!r}, expected 1")
            elif out is not None and "error" in out:
                e = out["error"]
                where = "" if len(self.parts) == 1 else f" [on {p.where()}: its env i is env {p.start}+i here]"
                failure = failure or _ERRORS.get(e["kind"], ServerError)(f"{e['cause']} (server: {e['kind']}; {e['remedy']}){where}")
            replies.append(out)
        missing = [p for p, r in zip(self.parts, replies) if r is None]
        if missing:
            if time.monotonic() - start < 0.9 * timeout:
                time.sleep(0.05)  # a vanished token may trail the closed link by a moment
            late = [p for p in missing if not p.lost]
            if late and time.monotonic() - start >= 0.9 * timeout:
                raise self._lost_error(missing, op, f"sent no reply within {timeout} s (overloaded, hung or gone)")
            if late:
                raise self._lost_error(missing, op, "is not serving (no queryable answered: stopped, or another id or namespace)")
            raise self._lost_error(missing, op, "is gone (its liveliness token vanished)")
        if failure is not None:
            raise failure
        return replies  # type: ignore[return-value]

    def _call(self, op: str, request: dict[str, Any], timeout: float | None = None) -> list[dict[str, Any]]:
        """``request`` (with each part's ``env_id``) to every part."""
        return self._call_all(op, [{**request, "env_id": p.env_id} for p in self.parts], timeout)

    # -- gymnasium --------------------------------------------------------------------
    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        obs, rows, mask = self.reset_raw(seed=seed, options=options)
        return obs, _with_masks(_infos(rows), self._all_true, mask)

    def reset_raw(self, *, seed: Any = None, options: dict[str, Any] | None = None):
        """``reset`` with the per-env info maps as sent (a list of dicts): ``(obs, rows,
        reset_mask or None)``. For adapters (``vortex_gym.sb3``)."""
        seeds, mask, options = reset_arguments(self, seed, options)
        requests = []
        opts = json.loads(options_json(options) or "{}") if options else None
        for p in self.parts:
            r: dict[str, Any] = {"v": PROTOCOL_VERSION, "env_id": p.env_id, "seeds": seeds[p.start : p.stop]}
            if mask is not None:
                r["mask"] = mask[p.start : p.stop].astype(np.uint8).tobytes()
            if opts:
                r["options"] = opts
            requests.append(r)
        replies = self._call_all("reset", requests)
        obs = np.concatenate([np.frombuffer(r["obs"], "<f4") for r in replies]).reshape(self.num_envs, self.obs_dim)
        return obs, [row for r in replies for row in r["infos"]], mask

    def _actions(self, actions: Any) -> np.ndarray:
        """``actions`` as a C-contiguous little-endian float64 ``(num_envs, action_dim)`` array with
        finite components (checked here, so that no server steps when one would refuse)."""
        try:
            a = np.ascontiguousarray(np.asarray(actions, dtype="<f8"))
        except (TypeError, ValueError) as err:
            raise ActionError(f"invalid `actions`: {err}: allowed a float array of shape ({self.num_envs}, {self.action_dim})") from None
        if a.shape != (self.num_envs, self.action_dim):
            raise ActionError(f"invalid `actions`: shape {a.shape}: allowed shape ({self.num_envs}, {self.action_dim})")
        bad = np.argwhere(~np.isfinite(a))
        if len(bad):
            i, j = bad[0]
            raise ActionError(
                f"invalid action of env {i}: component {j} = {a[i, j]}: allowed a finite number "
                "(values outside [-1, 1] are clipped); no env stepped"
            )
        return a

    def step_raw(self, actions: Any, infos: bool = True) -> dict[str, Any]:
        """One step of every env; the decoded reply joined over the servers: ``obs``,
        ``rewards``, ``terminated``, ``truncated``, ``was_reset`` arrays, ``infos`` (a list of
        per-env dicts, or None), and under SAME_STEP ``has_final``, ``final_obs``,
        ``final_infos`` (a list of dicts or None). For adapters (``vortex_gym.sb3``). A step
        that failed for some envs only raises ``NumericalError`` with ``failed_envs``,
        ``partial`` (five results) and ``partial_raw`` (this layout)."""
        a = self._actions(actions)
        seen: list[dict[str, Any] | None] = []
        try:
            replies = self._call_all(
                "step",
                [
                    {"v": PROTOCOL_VERSION, "env_id": p.env_id, "actions": a[p.start : p.stop].tobytes(), "infos": infos}
                    for p in self.parts
                ],
                replies=seen,
            )
        except VortexGymError as exc:
            raise self._partial_error(exc, seen, infos) from None
        return self._join_step(replies, infos)

    def _partial_error(self, exc: VortexGymError, replies: list[dict[str, Any] | None], infos: bool) -> VortexGymError:
        """``exc`` with ``failed_envs`` (global indices) and ``partial`` (the step's five
        results joined over the parts) when every part answered and each failing part failed
        for some of its envs only (its error carries ``failed`` and ``partial``); else ``exc``."""
        if len(replies) != len(self.parts) or any(r is None for r in replies):
            return exc
        rows: list[dict[str, Any]] = []
        failed: list[int] = []
        for p, r in zip(self.parts, replies):
            assert r is not None
            e = r.get("error")
            if e is None:
                rows.append(r)
            elif "partial" in e and "failed" in e:
                rows.append(e["partial"])
                failed.extend(p.start + int(f["env"]) for f in e["failed"])
            else:
                return exc  # a part refused the whole step: no partial result
        if not failed:
            return exc
        if len(self.parts) > 1:
            exc = type(exc)(f"{exc} [envs that failed, over all servers: {failed}; the others stepped]")
        raw = self._join_step(rows, infos)
        exc.failed_envs = np.array(failed, dtype=np.int64)  # type: ignore[attr-defined]
        exc.partial_raw = raw  # type: ignore[attr-defined]
        exc.partial = self._gym_step(raw)  # type: ignore[attr-defined]
        return exc

    def _join_step(self, replies: list[dict[str, Any]], infos: bool) -> dict[str, Any]:
        """The step replies of the parts joined in env order (``step_raw``'s layout)."""
        n, d = self.num_envs, self.obs_dim

        def join(key: str, dtype: Any) -> np.ndarray:
            return np.concatenate([np.frombuffer(r[key], dtype) for r in replies])

        out: dict[str, Any] = {
            "obs": join("obs", "<f4").reshape(n, d),
            "rewards": join("rewards", "<f8"),
            "terminated": join("terminated", np.uint8).astype(bool),
            "truncated": join("truncated", np.uint8).astype(bool),
            "was_reset": join("was_reset", np.uint8).astype(bool),
            "infos": [row for r in replies for row in r["infos"]] if infos else None,
        }
        if "has_final" in replies[0]:
            out["has_final"] = join("has_final", np.uint8).astype(bool)
            out["final_obs"] = join("final_obs", "<f4").reshape(n, d)
            out["final_infos"] = [f for r in replies for f in r["final_infos"]]
        return out

    def step(self, actions: Any):
        return self._gym_step(self.step_raw(actions))

    def _gym_step(self, r: dict[str, Any]):
        """A joined step (``step_raw``'s layout) as Gymnasium's five results."""
        n = self.num_envs
        infos = _with_masks(_infos(r["infos"]) if r["infos"] is not None else {}, self._all_true)
        if "has_final" in r:
            ended = r["has_final"]
            if ended.any():
                final_obs = np.empty(n, dtype=object)
                for i in np.flatnonzero(ended):
                    final_obs[i] = r["final_obs"][i].copy()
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
        return r["obs"], r["rewards"], r["terminated"], r["truncated"], infos

    def plan(self, policy: str = "planner", timeout: float | None = None) -> np.ndarray:
        """The actions of a baseline policy (``planner``, ``hysteresis:1``, ``fixed:30,10``,
        ``random:SEED``, ...) for every env, computed on the servers (all at once):
        ``(num_envs, action_dim)``."""
        replies = self._call("plan", {"v": PROTOCOL_VERSION, "policy": policy}, timeout)
        return np.concatenate([np.frombuffer(r["actions"], "<f8") for r in replies]).reshape(self.num_envs, self.action_dim)

    def _close_all(self) -> None:
        """Closes every batch made (best effort, all at once) and the sessions."""
        made = [p for p in self.parts if p.env_id >= 0 and not p.lost]
        try:
            pending = [
                p.session.get(
                    f"vortex/{self.namespace}/{p.server_id}/close",
                    payload=msgpack.packb({"v": PROTOCOL_VERSION, "env_id": p.env_id}),
                    timeout=min(self.timeout, 2.0),
                )
                for p in made
            ]
            for handler in pending:
                for _ in handler:
                    break
        except Exception:
            pass  # gone already: the leases free the envs
        finally:
            for s in self._sessions:
                s.close()
            self._sessions = []

    def close_extras(self, **kwargs: Any) -> None:
        if self._sessions:
            self._close_all()

    def __repr__(self) -> str:
        where = ", ".join(p.where() for p in getattr(self, "parts", []))
        return f"<RemoteVectorEnv num_envs={getattr(self, 'num_envs', None)} on {where}>"
