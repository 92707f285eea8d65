"""The agent's tick log (CSV, flushed often) and its telemetry summary (JSON, atomic).

Tick log
--------
One CSV row per executed slot, header first::

    slot,seq,status,received,lateness_us,q0,...,q{d-1}

``slot`` counts the agent's slots from 0 over the whole run (sessions included); ``seq`` is the
controller sequence number the slot stands for; ``status`` the
:class:`~foreco.recovery.Status` name; ``received`` 1 iff the slot's own command was accepted
before its tick; ``lateness_us`` how late the tick ran after its slot time; ``q*`` the executed
joint positions (``repr`` precision). Rows are buffered and flushed at least every
``flush_interval_s`` (default 0.25 s), so a SIGKILL loses at most that much of the log.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

from foreco.runtime.clock import monotonic_ns

__all__ = ["TickLog", "read_tick_log", "write_json_atomic"]


class TickLog:
    """Append-only CSV of ticks, flushed every ``flush_interval_s``.

    Parameters
    ----------
    path : str or PathLike or None
        None: keep nothing (the rows are not written).
    joint_count : int
    flush_interval_s : float
    """

    def __init__(self, path, joint_count: int, flush_interval_s: float = 0.25) -> None:
        self.path = None if path is None else Path(path)
        self._interval_ns = int(flush_interval_s * 1e9)
        self._last_flush = monotonic_ns()
        self.rows = 0
        self._file: io.TextIOBase | None = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "w", encoding="ascii", buffering=1 << 16)
            joints = ",".join(f"q{j}" for j in range(joint_count))
            self._file.write(f"slot,seq,status,received,lateness_us,{joints}\n")
            self._file.flush()

    def write(self, slot: int, seq: int, status: str, received: bool, lateness_ns: int,
              q) -> None:
        """Append one row (buffered)."""
        self.rows += 1
        if self._file is None:
            return
        values = ",".join(map(repr, q.tolist()))
        self._file.write(f"{slot},{seq},{status},{int(received)},{lateness_ns / 1e3:.1f},{values}\n")

    def maybe_flush(self, now_ns: int) -> None:
        """Flush to the OS when the interval has passed."""
        if self._file is not None and now_ns - self._last_flush >= self._interval_ns:
            self._file.flush()
            self._last_flush = now_ns

    def close(self) -> None:
        """Flush and close."""
        if self._file is not None:
            self._file.flush()
            self._file.close()
            self._file = None


def read_tick_log(path) -> dict:
    """Read a tick log back: ``{"slot", "seq", "status", "received", "lateness_us", "q"}``
    (numpy arrays; ``q`` of shape (ticks, d)). A torn last line (process killed mid-write)
    is skipped."""
    import numpy as np

    lines = Path(path).read_text(encoding="ascii").splitlines()
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    rows = [r for r in rows if len(r) == len(header)]
    if rows and not rows[-1][-1]:
        rows = rows[:-1]
    d = len(header) - 5
    return {
        "slot": np.array([int(r[0]) for r in rows], dtype=np.int64),
        "seq": np.array([int(r[1]) for r in rows], dtype=np.int64),
        "status": np.array([r[2] for r in rows]),
        "received": np.array([r[3] == "1" for r in rows]),
        "lateness_us": np.array([float(r[4]) for r in rows]),
        "q": np.array([[float(x) for x in r[5:]] for r in rows]).reshape(len(rows), d),
    }


def write_json_atomic(path, data: dict) -> Path:
    """Write ``data`` as indented JSON, atomically (:mod:`foreco.fileio`)."""
    from foreco.fileio import atomic_write_text

    return atomic_write_text(os.fspath(path), json.dumps(data, indent=2, sort_keys=True) + "\n")
