"""Recorded delay traces: replay a capture of a real link as per-command delays.

A trace is a CSV with one row per packet: its send time and its receive time, as a capture at
both ends of a link gives (for example two synchronised tcpdump/tshark captures joined on a
sequence number). An empty receive time (or ``nan``/``inf``) means the packet never arrived.
Optional column ``seq`` orders the packets; without it rows are taken in file order.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from foreco.errors import ConfigError, DataError

_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_MISSING = {"", "nan", "inf", "lost", "none", "null"}


@dataclass(frozen=True)
class DelayTrace:
    """Per-packet delays of a recorded link.

    Attributes
    ----------
    delays_s : ndarray of shape (N,)
        Receive minus send time; ``inf`` for lost packets.
    period_s : float
        Median interval between send times.
    source : str
        Where it was read from.
    """

    delays_s: np.ndarray
    period_s: float
    source: str = ""

    @property
    def loss_fraction(self) -> float:
        """Fraction of packets that never arrived."""
        return float(np.mean(np.isinf(self.delays_s)))


def _number(text: str | None, path: Path, row: int, column: str) -> float:
    if text is None:  # csv.DictReader fills missing trailing fields with None
        raise DataError(f"{path}: row {row}, column {column!r}: the row has too few fields")
    try:
        return float(text)
    except ValueError:
        raise DataError(f"{path}: row {row}, column {column!r}: {text!r} is not a number") from None


def load_delay_trace(path: str | os.PathLike[str], send_column: str = "send_time",
                     recv_column: str = "recv_time", time_unit: str = "s") -> DelayTrace:
    """Read a send/receive trace (see the module docstring).

    Parameters
    ----------
    path : path-like
    send_column, recv_column : str
        Column names of the send and receive times.
    time_unit : {"s", "ms", "us", "ns"}
        Unit of both columns.

    Raises
    ------
    DataError
        Missing file or column, non-numeric cell, non-finite or non-increasing send time,
        receive before send, fewer than two packets. The message names file, row and column.
    """
    if time_unit not in _UNITS:
        raise ConfigError(f"'time_unit' must be one of {sorted(_UNITS)}, got {time_unit!r}")
    source = Path(path)
    if not source.is_file():
        raise DataError(f"trace file {str(source)!r} does not exist")
    scale = _UNITS[time_unit]
    with source.open(newline="") as handle:
        reader = csv.DictReader(handle)
        header = reader.fieldnames or []
        for column in (send_column, recv_column):
            if column not in header:
                raise DataError(f"{source}: missing column {column!r} (columns: {header})")
        rows = list(reader)
    if len(rows) < 2:
        raise DataError(f"{source}: needs at least 2 packets, got {len(rows)}")
    if "seq" in header:
        keys = [_number(r["seq"], source, i + 2, "seq") for i, r in enumerate(rows)]
        order = np.argsort(np.asarray(keys), kind="stable")
        rows = [rows[i] for i in order]
        lines = [int(i) + 2 for i in order]
    else:
        lines = list(range(2, len(rows) + 2))
    send = np.empty(len(rows))
    delay = np.empty(len(rows))
    for k, (row, line) in enumerate(zip(rows, lines)):
        sent = _number(row[send_column], source, line, send_column)
        if not math.isfinite(sent):
            raise DataError(f"{source}: row {line}, column {send_column!r}: send time must be "
                            f"finite, got {row[send_column]!r}")
        if row[recv_column] is None:
            raise DataError(f"{source}: row {line}, column {recv_column!r}: the row has too few "
                            f"fields")
        text = row[recv_column].strip()
        received = math.inf if text.lower() in _MISSING else _number(text, source, line, recv_column)
        if received < sent:
            raise DataError(f"{source}: row {line}: received at {received} before it was sent "
                            f"at {sent} (column {recv_column!r})")
        send[k] = sent * scale
        delay[k] = (received - sent) * scale if math.isfinite(received) else math.inf
    steps = np.diff(send)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise DataError(f"{source}: row {lines[k]}, column {send_column!r}: send times must "
                        f"increase, got {send[k] / scale} after {send[k - 1] / scale}")
    return DelayTrace(delay, float(np.median(steps)), str(source))


def trace_delays(trace: DelayTrace, n_commands: int, rng: np.random.Generator | None = None,
                 start: int | None = None, period_s: float | None = None,
                 period_rtol: float = 0.05) -> np.ndarray:
    """Per-command delays replayed from ``trace``, wrapping around when it is shorter.

    Parameters
    ----------
    trace : DelayTrace
    n_commands : int
    rng : numpy.random.Generator, optional
        Draws a random starting packet (so repetitions see different stretches of the trace).
    start : int, optional
        Starting packet; default 0, or random with ``rng``.
    period_s : float, optional
        The command period the delays are for; a trace recorded at another period
        (beyond ``period_rtol``) is refused, since its delays and losses would not transfer.

    Returns
    -------
    ndarray of shape (n_commands,)
        Seconds; ``inf`` = lost.
    """
    if isinstance(n_commands, bool) or not isinstance(n_commands, (int, np.integer)) or n_commands < 0:
        raise ConfigError(f"'n_commands' must be an int >= 0, got {n_commands!r}")
    if period_s is not None and abs(trace.period_s / period_s - 1) > period_rtol:
        raise ConfigError(f"the trace {trace.source!r} was recorded every {trace.period_s * 1e3:g} ms, "
                          f"not every {period_s * 1e3:g} ms ('period_s')")
    size = trace.delays_s.size
    if start is None:
        start = int(rng.integers(size)) if rng is not None else 0
    if isinstance(start, bool) or not isinstance(start, (int, np.integer)) or not 0 <= start < size:
        raise ConfigError(f"'start' must be in [0, {size}), got {start!r}")
    return trace.delays_s[(start + np.arange(n_commands)) % size].copy()
