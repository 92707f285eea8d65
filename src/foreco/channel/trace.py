"""Recorded delay traces: replay a capture of a real link as per-command delays.

A trace is a CSV with one row per packet: its send time and its receive time, as a capture at
both ends of a link gives (for example two synchronised tcpdump/tshark captures joined on a
sequence number). An empty receive time (or ``nan``/``inf``) means the packet never arrived.
Optional column ``seq`` orders the packets; without it rows are taken in file order.

A folder of traces, one per cell of an interference sweep, has a ``manifest.json``
(:func:`write_trace_manifest`, :func:`read_trace_manifest`)::

    {"format": "foreco-delay-traces", "version": 1,
     "traces": [{"robots": 5, "t_if_s": 0.001, "p_if": 0.1, "file": "r5-t1ms-p0.1.csv"}, ...]}

``file`` is relative to the folder; a cell's ``t_if_s`` and ``p_if`` are matched to a relative
:data:`CELL_RTOL` (1e-9). ``foreco sweep`` replays them with ``SweepSpec.delay_traces``.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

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


# ---------------------------------------------------------------------------------------------
# a folder of traces, one per sweep cell: manifest.json
# ---------------------------------------------------------------------------------------------
#: name of the manifest inside a trace folder
MANIFEST_NAME = "manifest.json"
#: ``format`` value of a trace manifest
MANIFEST_FORMAT = "foreco-delay-traces"
MANIFEST_VERSION = 1
#: relative tolerance of matching a cell's t_if_s / p_if with the manifest's
CELL_RTOL = 1e-9

TraceCell = tuple[int, float, float]


def _cell_key(robots: object, t_if_s: object, p_if: object, where: str) -> TraceCell:
    if isinstance(robots, bool) or not isinstance(robots, int) or robots < 1:
        raise DataError(f"{where}: 'robots' must be an int >= 1, got {robots!r}")
    values = []
    for name, value in (("t_if_s", t_if_s), ("p_if", p_if)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise DataError(f"{where}: {name!r} must be a finite number, got {value!r}")
        values.append(float(value))
    if not values[0] > 0:
        raise DataError(f"{where}: 't_if_s' must be > 0, got {t_if_s!r}")
    if not 0.0 <= values[1] <= 1.0:
        raise DataError(f"{where}: 'p_if' must be in [0, 1], got {p_if!r}")
    return int(robots), values[0], values[1]


def _check_file_name(name: object, where: str) -> str:
    if not isinstance(name, str) or not name.strip():
        raise DataError(f"{where}: 'file' must be a file name in the trace folder, got {name!r}")
    path = Path(name)
    if path.is_absolute() or ".." in path.parts:
        raise DataError(f"{where}: 'file' = {name!r} must be a path inside the trace folder "
                        f"(relative, without '..')")
    return name


def same_cell(a: TraceCell, b: TraceCell, rtol: float = CELL_RTOL) -> bool:
    """Whether two ``(robots, t_if_s, p_if)`` cells are the same (floats to ``rtol``)."""
    return a[0] == b[0] and math.isclose(a[1], b[1], rel_tol=rtol, abs_tol=0.0) \
        and math.isclose(a[2], b[2], rel_tol=rtol, abs_tol=0.0)


def find_cell_trace(manifest: dict[TraceCell, Path], robots: int, t_if_s: float, p_if: float,
                    rtol: float = CELL_RTOL) -> Path | None:
    """The trace of cell ``(robots, t_if_s, p_if)`` in a :func:`read_trace_manifest` mapping
    (``t_if_s`` and ``p_if`` matched to a relative ``rtol``), or None."""
    cell = (int(robots), float(t_if_s), float(p_if))
    exact = manifest.get(cell)
    if exact is not None:
        return exact
    return next((path for key, path in manifest.items() if same_cell(key, cell, rtol)), None)


def write_trace_manifest(folder: str | os.PathLike[str],
                         entries: Iterable[tuple[int, float, float, str]],
                         check_files: bool = True) -> Path:
    """Write ``folder/manifest.json``, mapping sweep cells to the trace CSVs in ``folder``.

    Parameters
    ----------
    folder : path-like
        The trace folder (created if needed).
    entries : iterable of (robots, t_if_s, p_if, filename)
        One per cell; ``filename`` relative to ``folder``. Two entries of the same cell
        (floats to :data:`CELL_RTOL`) are refused.
    check_files : bool
        Refuse an entry whose file is not (yet) in ``folder``.

    Returns
    -------
    Path
        The manifest, written atomically (:func:`foreco.fileio.atomic_write_text`).
    """
    import json

    from foreco.fileio import atomic_write_text

    root = Path(folder)
    if root.exists() and not root.is_dir():
        raise ConfigError(f"trace folder {str(root)!r} is a file, not a folder")
    traces: list[dict[str, object]] = []
    seen: list[TraceCell] = []
    for k, entry in enumerate(entries):
        where = f"trace manifest entry {k}"
        try:
            robots, t_if_s, p_if, name = entry
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: expected (robots, t_if_s, p_if, filename), "
                              f"got {entry!r}") from None
        try:
            cell = _cell_key(robots, t_if_s, p_if, where)
            _check_file_name(name, where)
        except DataError as exc:
            raise ConfigError(str(exc)) from None
        twin = next((i for i, c in enumerate(seen) if same_cell(c, cell)), None)
        if twin is not None:
            raise ConfigError(f"{where}: cell {cell} is already entry {twin}")
        if check_files and not (root / name).is_file():
            raise ConfigError(f"{where}: trace file {str(root / name)!r} does not exist")
        seen.append(cell)
        traces.append({"robots": cell[0], "t_if_s": cell[1], "p_if": cell[2], "file": name})
    if not traces:
        raise ConfigError("a trace manifest needs at least one entry")
    text = json.dumps({"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION,
                       "traces": traces}, indent=2) + "\n"
    return atomic_write_text(root / MANIFEST_NAME, text)


def read_trace_manifest(folder: str | os.PathLike[str]) -> dict[TraceCell, Path]:
    """The cells of ``folder/manifest.json`` (:func:`write_trace_manifest`) and their files.

    Returns
    -------
    dict of (robots, t_if_s, p_if) to Path
        Each file as ``folder / file`` (its existence is not checked here).

    Raises
    ------
    ConfigError
        ``folder`` does not exist, is not a folder or has no manifest.
    DataError
        The manifest is not JSON, not of this format or version, or an entry is malformed or
        repeats a cell; the message names the manifest and the entry.
    """
    import json

    root = Path(folder)
    if not root.exists():
        raise ConfigError(f"trace folder {str(root)!r} does not exist")
    if not root.is_dir():
        raise ConfigError(f"trace folder {str(root)!r} is a file, not a folder")
    path = root / MANIFEST_NAME
    if not path.is_file():
        raise ConfigError(f"trace folder {str(root)!r} has no {MANIFEST_NAME} "
                          f"(write one with foreco.channel.trace.write_trace_manifest)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DataError(f"{path}: not a valid JSON trace manifest: {exc}") from None
    if not isinstance(data, dict):
        raise DataError(f"{path}: a trace manifest is a JSON object, got {type(data).__name__}")
    if data.get("format") != MANIFEST_FORMAT:
        raise DataError(f"{path}: 'format' must be {MANIFEST_FORMAT!r}, "
                        f"got {data.get('format')!r}")
    if data.get("version") != MANIFEST_VERSION:
        raise DataError(f"{path}: unsupported 'version' {data.get('version')!r} "
                        f"(this foreco reads version {MANIFEST_VERSION})")
    traces = data.get("traces")
    if not isinstance(traces, list) or not traces:
        raise DataError(f"{path}: 'traces' must be a non-empty list of "
                        f"{{robots, t_if_s, p_if, file}} objects, got {traces!r}")
    out: dict[TraceCell, Path] = {}
    for k, item in enumerate(traces):
        where = f"{path}: traces[{k}]"
        if not isinstance(item, dict):
            raise DataError(f"{where} must be an object, got {item!r}")
        missing = [key for key in ("robots", "t_if_s", "p_if", "file") if key not in item]
        if missing:
            raise DataError(f"{where}: missing key(s) {missing}")
        cell = _cell_key(item["robots"], item["t_if_s"], item["p_if"], where)
        name = _check_file_name(item["file"], where)
        twin = next((c for c in out if same_cell(c, cell)), None)
        if twin is not None:
            raise DataError(f"{where}: cell {cell} is listed twice (also {twin})")
        out[cell] = root / name
    return out
