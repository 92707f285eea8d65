"""Timing helpers shared by the benchmarks (run them as ``python benchmarks/NAME.py``)."""

from __future__ import annotations

import time
from typing import Any, Callable


def timed(fn: Callable[[], Any]) -> float:
    """Wall time of one call, in seconds."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def best_of(fn: Callable[[], Any], repeats: int) -> float:
    """Shortest wall time of ``repeats`` calls, in seconds."""
    return min(timed(fn) for _ in range(repeats))
