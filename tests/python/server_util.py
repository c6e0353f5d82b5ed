"""Helpers of the remote tests: an ``env_server`` child process on a free port (multicast
off, its own namespace), a Zenoh client session, a cheap mission config."""

from __future__ import annotations

import os
import queue
import socket
import subprocess
import threading
from pathlib import Path

import pytest
import zenoh
from conftest import cheap

ROOT = Path(__file__).resolve().parents[2]
BINARY = ROOT / "target" / "release" / "env_server"
CHEAP = cheap(10.0, 30.0)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``env_server serve`` as a child process; ``stop()`` kills it.

    ``namespace``: shared with other servers (default a fresh one); ``id``: the server id;
    ``listen``: False for a server that only connects (``--mode client --connect ...``);
    ``command``: the program (default the env_server binary; e.g. ``[python, -m,
    vortex_gym.serve]``); ``env``: more environment variables; ``extra``: more options
    (``--mode router --max-envs 0``, ``--tls-*``...); ``scheme``: the Zenoh scheme of its
    listen endpoint (``tcp``, or ``tls`` with the ``--tls-*`` options in ``extra``).
    """

    def __init__(
        self,
        *extra: str,
        namespace: str | None = None,
        id: str = "pysrv",
        listen: bool = True,
        command: list[str] | None = None,
        env: dict[str, str] | None = None,
        scheme: str = "tcp",
    ):
        if command is None and not BINARY.exists():
            pytest.fail(f"{BINARY} missing: build it with `cargo build --release -p env_server`")
        self.namespace = namespace or f"py{os.getpid()}x{free_port()}"
        self.id = id
        for _ in range(4):
            self.endpoint = f"{scheme}/127.0.0.1:{free_port()}"
            args = ["serve", "--namespace", self.namespace, "--id", self.id]
            if listen:
                args += ["--listen", self.endpoint]
            prog = [str(BINARY)] if command is None else [*command]
            if command is not None:
                args = args[1:]  # python -m vortex_gym.serve takes the options only
            environ = None if env is None else {**os.environ, **env}
            self.proc = subprocess.Popen([*prog, *args, *extra], stdout=subprocess.PIPE, text=True, env=environ)
            lines: queue.Queue[str] = queue.Queue()
            self._reader = threading.Thread(target=lambda: [lines.put(x) for x in self.proc.stdout], daemon=True)
            self._reader.start()
            try:
                line = lines.get(timeout=30)
            except queue.Empty:
                self.stop()
                pytest.fail("no ready line from env_server within 30 s")
            if line.startswith("env_server ready: routing on "):
                assert line.split()[-1] == self.endpoint, line
                return
            if line.startswith("env_server ready: listening on "):
                assert not listen or line.split()[4] == self.endpoint, line
                assert line.split()[-1] == self.id, line
                return
            self.stop()  # the port was taken meanwhile: try another
        pytest.fail("env_server did not start")

    def stop(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)
        # The reader ends at the pipe's EOF; then close the pipe (no ResourceWarning later).
        self._reader.join(timeout=5)
        if not self._reader.is_alive() and self.proc.stdout is not None:
            self.proc.stdout.close()


def open_session(endpoint: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


