"""Helpers shared by the Python benchmarks (``benches/numpy_reference.py`` and
``examples/bench_python.py``): timing, medians and the machine's load.

Imported by path: both scripts put ``benches/`` on ``sys.path``.
"""

from __future__ import annotations

import os
import statistics
import time
from typing import Any, Callable, Sequence

import psutil

__all__ = ["cpu_busy", "loadavg", "time_ms", "median", "half_range"]


def cpu_busy(seconds: float = 0.5) -> float:
    """Fraction of the machine's CPU time spent busy over ``seconds`` while the caller sleeps
    (other work competing with the benchmark), from ``psutil``; NaN where unavailable."""
    try:
        return psutil.cpu_percent(interval=seconds) / 100.0
    except (OSError, RuntimeError):
        return float("nan")


def loadavg() -> str:
    """The 1, 5 and 15 minute load averages as text (``"n/a"`` where unavailable)."""
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except (OSError, AttributeError):
        return "n/a"


def time_ms(fn: Callable[[], Any], repeats: int) -> list[float]:
    """Wall time of ``repeats`` calls of ``fn``, one figure per call, in milliseconds."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def median(xs: Sequence[float]) -> float:
    """The median of ``xs`` (NaN when empty)."""
    return statistics.median(xs) if len(xs) else float("nan")


def half_range(xs: Sequence[float]) -> float:
    """Half of ``max(xs) - min(xs)``: the ± of repeated measurements (NaN when empty)."""
    return (max(xs) - min(xs)) / 2 if len(xs) else float("nan")
