"""The agent's tick log (CSV, flushed often) and its telemetry summary (JSON, atomic).

Tick log
--------
One CSV row per executed slot, header first::

    slot,seq,status,received,lateness_us,q0,...,q{d-1},spread_max_rad,spread0_rad,...,spread{d-1}_rad

``slot`` counts the agent's slots from 0 over the whole run (sessions included); ``seq`` is the
controller sequence number the slot stands for; ``status`` the
:class:`~foreco.recovery.Status` name; ``received`` 1 iff the slot's own command was accepted
before its tick; ``lateness_us`` how late the tick ran after its slot time; ``q*`` the executed
joint positions (``repr`` precision); ``spread*_rad`` the spread (one standard deviation, in
the commands' unit: rad) of the forecast the slot executed
(:attr:`~foreco.recovery.RecoveryCore.forecast_spread`), per joint and its largest joint
(``spread_max_rad``), empty on every slot without one (not a forecast, or a forecaster that
reports none). Logs written before the spread columns existed read back with the spread
missing (NaN). Rows are buffered and flushed at least every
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
            spreads = ",".join(f"spread{j}_rad" for j in range(joint_count))
            self._file.write(f"slot,seq,status,received,lateness_us,{joints},spread_max_rad,"
                             f"{spreads}\n")
            self._file.flush()
        self._no_spread = "," * (joint_count + 1)  # the empty spread fields

    def write(self, slot: int, seq: int, status: str, received: bool, lateness_ns: int,
              q, spread=None) -> None:
        """Append one row (buffered); ``spread``: the slot's forecast spread per joint (rad),
        or None."""
        self.rows += 1
        if self._file is None:
            return
        values = ",".join(map(repr, q.tolist()))
        if spread is None:
            spreads = self._no_spread
        else:
            per_joint = spread.tolist()
            spreads = "," + ",".join(map(repr, [max(per_joint)] + per_joint))
        self._file.write(f"{slot},{seq},{status},{int(received)},{lateness_ns / 1e3:.1f},"
                         f"{values}{spreads}\n")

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
    """Read a tick log back: ``{"slot", "seq", "status", "received", "lateness_us", "q",
    "spread_max_rad", "spread_rad"}`` (numpy arrays; ``q`` and ``spread_rad`` of shape
    (ticks, d), ``spread_max_rad`` of shape (ticks,); the spread NaN on slots without one, and
    everywhere in a log written before the spread columns existed). A torn last line (process
    killed mid-write) is skipped."""
    import numpy as np

    text = Path(path).read_text(encoding="ascii")
    lines = text.splitlines()
    if lines and not text.endswith("\n"):
        lines = lines[:-1]  # torn: every complete row ends with its newline
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    rows = [r for r in rows if len(r) == len(header)]
    if rows and not rows[-1][-1] and "spread_max_rad" not in header:
        rows = rows[:-1]  # an old log's torn row (empty fields are missing spreads now)
    d = sum(1 for name in header if name[:1] == "q" and name[1:].isdigit())
    joint_cols = [header.index(f"q{j}") for j in range(d)]

    def floats(cols):
        return np.array([[float(r[c]) if r[c] else np.nan for c in cols] for r in rows],
                        dtype=np.float64).reshape(len(rows), len(cols))

    if "spread_max_rad" in header:
        spread_max = floats([header.index("spread_max_rad")])[:, 0]
        spread = floats([header.index(f"spread{j}_rad") for j in range(d)])
    else:
        spread_max, spread = np.full(len(rows), np.nan), np.full((len(rows), d), np.nan)
    return {
        "slot": np.array([int(r[0]) for r in rows], dtype=np.int64),
        "seq": np.array([int(r[1]) for r in rows], dtype=np.int64),
        "status": np.array([r[2] for r in rows]),
        "received": np.array([r[3] == "1" for r in rows]),
        "lateness_us": np.array([float(r[4]) for r in rows]),
        "q": floats(joint_cols),
        "spread_max_rad": spread_max,
        "spread_rad": spread,
    }


def write_json_atomic(path, data: dict) -> Path:
    """Write ``data`` as indented JSON, atomically (:mod:`foreco.fileio`)."""
    from foreco.fileio import atomic_write_text

    return atomic_write_text(os.fspath(path), json.dumps(data, indent=2, sort_keys=True) + "\n")
