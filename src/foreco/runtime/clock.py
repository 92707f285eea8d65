"""Clocks and drift-free schedules for the runtime processes.

Every periodic loop of the runtime (controller sends, agent ticks, robot periods) computes the
time of event ``i`` as ``t0 + i * period`` on ``CLOCK_MONOTONIC`` and sleeps until it, so errors
never accumulate: a late event makes only that event late.

Clock and sync assumption
-------------------------
``sent_ns`` on the wire is the controller's wall clock (``time.time_ns()``, see
``docs/protocol.md``). The agent maps it onto its own monotonic clock once, when the first
valid packet of a session arrives: ``epoch = sent_ns - seq * period`` is the send time of
command 0, and the core's time ``t`` of an arrival is ``monotonic - epoch`` (with
``epoch`` converted through :func:`wall_minus_monotonic_ns`, sampled at start-up). This assumes
the controller's and the agent's wall clocks agree (same host, or NTP/PTP-synchronised hosts);
any offset between them adds to (or hides) every measured delay. ``clock_offset_ns`` in the
agent config corrects a known offset. After the mapping, only the monotonic clock is read,
so a wall-clock step on the agent's host does not disturb the tick schedule.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["RecentSamples", "Schedule", "lateness_percentiles_us", "sleep_until_ns",
           "wall_minus_monotonic_ns"]

monotonic_ns = time.monotonic_ns


def wall_minus_monotonic_ns(samples: int = 5) -> int:
    """``time.time_ns() - time.monotonic_ns()``, the sample with the tightest bracket."""
    best, offset = None, 0
    for _ in range(max(1, samples)):
        a = time.monotonic_ns()
        wall = time.time_ns()
        b = time.monotonic_ns()
        if best is None or b - a < best:
            best, offset = b - a, wall - (a + b) // 2
    return offset


def sleep_until_ns(target_ns: int, spin_ns: int = 0) -> int:
    """Sleep until ``monotonic_ns() >= target_ns``; return the monotonic time on waking.

    ``spin_ns`` > 0 busy-waits the last nanoseconds (less jitter, one core spent).
    """
    while True:
        now = monotonic_ns()
        left = target_ns - now
        if left <= 0:
            return now
        if left > spin_ns:
            time.sleep((left - spin_ns) / 1e9)


class Schedule:
    """Event ``i`` at ``t0_ns + offset_ns + i * period_ns`` on the monotonic clock.

    Parameters
    ----------
    t0_ns : int
        Monotonic time of event 0 (before ``offset_ns``).
    period_s : float
        Period, > 0.
    offset_ns : int
        Added to every event (the agent's deadline).
    """

    def __init__(self, t0_ns: int, period_s: float, offset_ns: int = 0) -> None:
        self.t0_ns = int(t0_ns)
        self.period_ns = int(round(float(period_s) * 1e9))
        self.offset_ns = int(offset_ns)

    def time_ns(self, i: int) -> int:
        """Monotonic time of event ``i``."""
        return self.t0_ns + self.offset_ns + i * self.period_ns

    def wait(self, i: int, spin_ns: int = 0) -> int:
        """Sleep until event ``i``; return its lateness in ns (>= 0)."""
        target = self.time_ns(i)
        return sleep_until_ns(target, spin_ns) - target

    def due(self, now_ns: int) -> int:
        """Index of the latest event at or before ``now_ns`` (-1 before event 0)."""
        return (now_ns - self.t0_ns - self.offset_ns) // self.period_ns


def lateness_percentiles_us(lateness_ns) -> dict[str, float | None]:
    """p50, p99 and max of tick lateness, in microseconds (None without ticks).

    ``lateness_ns`` is a sequence of ns, or a :class:`RecentSamples` (percentiles over the kept
    samples, max over all).
    """
    overall_max = None
    if isinstance(lateness_ns, RecentSamples):
        overall_max, lateness_ns = lateness_ns.max, lateness_ns.values()
    values = np.asarray(lateness_ns, dtype=np.float64)
    if values.size == 0:
        return {"p50_us": None, "p99_us": None, "max_us": None}
    p50, p99 = np.percentile(values, [50, 99]) / 1e3
    top = values.max() if overall_max is None else overall_max
    return {"p50_us": float(p50), "p99_us": float(p99), "max_us": float(top / 1e3)}


class RecentSamples:
    """The newest ``capacity`` integer samples in a fixed ring, plus the count and the maximum
    of all of them: bounded memory for an agent that ticks for days (2**20 samples, 8 MiB, are
    5.8 hours at 50 Hz; a Python list of every tick grew by about 36 bytes a tick).

    Parameters
    ----------
    capacity : int
        Samples kept, >= 1.
    """

    def __init__(self, capacity: int = 1 << 20) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"'capacity' must be an int >= 1, got {capacity!r}")
        self._buffer = np.zeros(capacity, dtype=np.int64)
        self.count = 0
        self.max: int | None = None

    def append(self, value: int) -> None:
        """Record one sample."""
        self._buffer[self.count % self._buffer.size] = value
        self.count += 1
        if self.max is None or value > self.max:
            self.max = int(value)

    def values(self) -> np.ndarray:
        """The kept samples, oldest first, ndarray of shape (min(count, capacity),)."""
        n, size = self.count, self._buffer.size
        if n <= size:
            return self._buffer[:n].copy()
        start = n % size
        return np.concatenate([self._buffer[start:], self._buffer[:start]])

    def __len__(self) -> int:
        return min(self.count, self._buffer.size)

    def __iter__(self):
        return iter(self.values().tolist())
