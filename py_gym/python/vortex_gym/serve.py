"""``python -m vortex_gym.serve`` / ``vortex-gym serve``: the environment server, from the wheel.

The server is the ``env_server`` crate's (one implementation, compiled into
``vortex_gym._core``): the same options as ``cargo run -p env_server --release -- serve``
(``--listen``, ``--connect``, ``--mode peer|client|router``, ``--namespace``, ``--id``,
``--max-envs``, ``--lease-secs``, ``--workers``, ``--multicast``, ``--max-request-bytes``,
``--tls-root-ca``, ``--tls-cert``, ``--tls-key``, ``--tls-client-auth``; ``--help`` lists them),
the same ready line on stdout, the same logs on stderr (``RUST_LOG``). It serves until
interrupted: Ctrl-C (SIGINT) or SIGTERM stop it cleanly (its liveliness token is withdrawn,
so clients see it go at once). ``--mode router --max-envs 0`` is a Zenoh router hosting no
envs, where servers and trainers on several machines meet.
"""

from __future__ import annotations

import signal
import sys
from typing import Sequence

from . import _core

__all__ = ["serve", "main"]


class _Stop(Exception):
    """Raised by the SIGTERM handler inside the serving loop."""


def _on_sigterm(signum, frame):  # noqa: ARG001
    raise _Stop


def serve(argv: Sequence[str] = (), stop_after: float | None = None) -> None:
    """Serves with the options ``argv`` (as on the command line) until interrupted or, with
    ``stop_after``, for that many seconds. Bad options raise :class:`vortex_gym.ConfigError`."""
    _core.serve(list(argv), stop_after)


def main(argv: Sequence[str] | None = None) -> int:
    """The console script: ``vortex-gym serve [OPTIONS]`` (or ``vortex-gym-serve``)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ["serve"]:  # `vortex-gym serve ...`
        args = args[1:]
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        serve(args)
    except (KeyboardInterrupt, _Stop):
        pass
    except _core.ConfigError as err:
        print(f"vortex-gym serve: {err}", file=sys.stderr)
        return 2
    except _core.ServerError as err:
        print(f"vortex-gym serve: {err}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


if __name__ == "__main__":
    sys.exit(main())
