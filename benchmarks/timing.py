"""Timing helpers shared by the benchmarks (run them as ``python benchmarks/NAME.py``).

Every comparison times both sides the same way (:func:`best_of` each, or the same per-call
distribution) and checks that the sides agree (:class:`Checks`): a benchmark whose agreement
checks fail exits non-zero with a message, so a fast wrong answer never reads as a speed-up.
"""

from __future__ import annotations

import sys
import time
from typing import Any, Callable

import numpy as np


def timed(fn: Callable[[], Any]) -> float:
    """Wall time of one call, in seconds."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def best_of(fn: Callable[[], Any], repeats: int) -> float:
    """Shortest wall time of ``repeats`` calls (at least one), in seconds."""
    return min(timed(fn) for _ in range(max(1, int(repeats))))


def per_call_us(fn: Callable[[], Any], n: int) -> np.ndarray:
    """Wall time of each of ``n`` calls, in microseconds (for medians and tails)."""
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn()
        out[i] = time.perf_counter_ns() - t0
    return out / 1e3


class Checks:
    """Agreement checks of one benchmark run: each is printed; :meth:`exit_on_failure` ends the
    process with exit code 1 and the failed checks named when any failed."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.failed: list[str] = []

    def __call__(self, ok: Any, what: str) -> bool:
        ok = bool(ok)
        print(f"check {'ok    ' if ok else 'FAILED'}: {what}", flush=True)
        if not ok:
            self.failed.append(what)
        return ok

    def exit_on_failure(self) -> None:
        if self.failed:
            sys.exit(f"{self.name}: {len(self.failed)} agreement check(s) failed: "
                     + "; ".join(self.failed))
