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

ROOT = Path(__file__).resolve().parents[2]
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


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``env_server serve`` as a child process; ``stop()`` kills it. ``scheme``: the Zenoh
    scheme of its listen endpoint (``tcp``, or ``tls`` with the ``--tls-*`` options in ``extra``)."""

    def __init__(self, *extra: str, scheme: str = "tcp"):
        if not BINARY.exists():
            pytest.fail(f"{BINARY} missing: build it with `cargo build --release -p env_server`")
        self.namespace = f"py{os.getpid()}x{free_port()}"
        self.id = "pysrv"
        for _ in range(4):
            self.endpoint = f"{scheme}/127.0.0.1:{free_port()}"
            args = ["serve", "--listen", self.endpoint, "--namespace", self.namespace, "--id", self.id]
            self.proc = subprocess.Popen([str(BINARY), *args, *extra], stdout=subprocess.PIPE, text=True)
            lines: queue.Queue[str] = queue.Queue()
            threading.Thread(target=lambda: [lines.put(x) for x in self.proc.stdout], daemon=True).start()
            try:
                line = lines.get(timeout=30)
            except queue.Empty:
                self.stop()
                pytest.fail("no ready line from env_server within 30 s")
            if line.startswith("env_server ready: listening on "):
                assert line.split()[4] == self.endpoint and line.split()[-1] == self.id, line
                return
            self.stop()  # the port was taken meanwhile: try another
        pytest.fail("env_server did not start")

    def stop(self):
        self.proc.kill()
        self.proc.wait(timeout=10)


def open_session(endpoint: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


