"""Loading and saving trajectories: Niryo lab logs, generic CSV, NumPy and Parquet files.

Every loader validates what it reads and raises :class:`~foreco.errors.DataError` naming the
file, the row (1-based data row, header excluded, with the file line for CSV) and the column:
empty files, missing columns, wrong joint counts, cells that are not numbers, NaN/inf and time
stamps that do not increase are all rejected.

A period inferred from time stamps (median interval) is rounded to 12 significant digits, so a
stream written as ``0.00, 0.02, 0.04, ...`` gets ``period_s == 0.02`` exactly.

Gaps (two consecutive time stamps more than ``max_gap_periods`` periods apart) are never
bridged silently: :func:`load_niryo_log` splits the log at them, :func:`load_csv` and
:func:`load_parquet` split at them on request (``split_gaps=True``) and otherwise record them
in the metadata (``gaps``, ``longest_gap_s``, ...), which :func:`~foreco.data.check_quality`
reports.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any, Callable, Literal, Mapping, Sequence, overload

import numpy as np

from foreco.data._show import show
from foreco.data.resample import resample_times
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError, DataError
from foreco.fileio import atomic_open

__all__ = [
    "load_array",
    "load_csv",
    "load_niryo_log",
    "load_parquet",
    "load_trajectory",
    "save_trajectory",
]

_TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_GRIPPER_COLUMNS = ("gripper", "gripper_state")
_GRIPPER_WORDS = {"open": 0.0, "opened": 0.0, "close": 1.0, "closed": 1.0}
_NIRYO_JOINTS = tuple(f"joint_{k}" for k in range(1, 7))
_META_KEY = b"foreco"


# -- column access --------------------------------------------------------------------------
class _Columns:
    """Named columns of one file; ``numbers(name)`` validates and converts one column."""

    def __init__(self, path: Path, names: Sequence[str], n_rows: int,
                 raw: Callable[[str], Any], line_of: Callable[[int], str]) -> None:
        self.path, self.names, self.n_rows = path, list(names), n_rows
        self._raw, self._line_of = raw, line_of

    def where(self, row: int, name: str) -> str:
        """``"file: row r (line l), column 'c'"`` for 0-based data row ``row``."""
        return f"{self.path}: row {row + 1}{self._line_of(row)}, column '{name}'"

    def require(self, names: Sequence[str]) -> None:
        for name in names:
            if name not in self.names:
                raise DataError(f"{self.path}: missing column '{name}' (columns: {self.names})")

    def cells(self, name: str) -> Any:
        self.require([name])
        return self._raw(name)

    def numbers(self, name: str, integer: bool = False) -> np.ndarray:
        cells = self.cells(name)
        if isinstance(cells, np.ndarray) and cells.dtype.kind in "fiub":
            values = cells.astype(np.int64 if integer and cells.dtype.kind in "iub" else np.float64)
        else:
            values = None
            if integer:
                try:
                    values = np.array(cells, dtype=np.int64)
                except (TypeError, ValueError, OverflowError):
                    values = None
            if values is None:
                try:
                    values = np.array(cells, dtype=np.float64)
                except (TypeError, ValueError):
                    for row, cell in enumerate(cells):
                        try:
                            float(cell)
                        except (TypeError, ValueError):
                            raise DataError(f"{self.where(row, name)}: {cell!r} is not a number") from None
                    raise
        if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
            row = int(np.flatnonzero(~np.isfinite(values))[0])
            raise DataError(f"{self.where(row, name)}: value {show(values[row])} is not finite")
        return values


def _csv_columns(path: Path) -> _Columns:
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        header: list[str] | None = None
        rows: list[list[str]] = []
        lines: list[int] = []
        for fields in reader:
            if not fields or all(not f.strip() for f in fields):
                continue
            if header is None:
                header = [f.strip() for f in fields]
                continue
            if len(fields) != len(header):
                raise DataError(f"{path}: row {len(rows) + 1} (line {reader.line_num}) has "
                                f"{len(fields)} fields, the header has {len(header)}")
            rows.append(fields)
            lines.append(reader.line_num)
    if header is None:
        raise DataError(f"{path}: the file is empty (no header, no data rows)")
    if not rows:
        raise DataError(f"{path}: no data rows after the header")
    duplicated = sorted({n for n in header if header.count(n) > 1})
    if duplicated:
        raise DataError(f"{path}: duplicated column name(s) {duplicated} in the header")
    index = {name: k for k, name in enumerate(header)}
    return _Columns(path, header, len(rows),
                    lambda name: [r[index[name]].strip() for r in rows],
                    lambda row: f" (line {lines[row]})")


def _parquet_columns(path: Path) -> tuple[_Columns, dict[str, Any] | None]:
    try:
        import pyarrow.parquet as pq
    except ImportError as error:  # pragma: no cover - pyarrow is a test dependency
        raise ImportError("reading Parquet needs pyarrow: pip install 'foreco[io]' "
                          f"(or pyarrow) to load {path}") from error
    try:
        table = pq.read_table(path)
    except OSError as error:
        raise DataError(f"{path}: not a readable Parquet file ({error})") from None
    if table.num_rows == 0:
        raise DataError(f"{path}: no data rows")

    def raw(name: str) -> np.ndarray:
        column = table.column(name)
        if column.null_count:
            row = int(np.flatnonzero(np.asarray(column.is_null()))[0])
            raise DataError(f"{path}: row {row + 1}, column '{name}': missing value (null)")
        values = column.to_numpy()
        if values.dtype.kind not in "fiub":
            raise DataError(f"{path}: column '{name}' has type {column.type}, expected numbers")
        return values

    stored = None
    meta = table.schema.metadata or {}
    if _META_KEY in meta:
        stored = json.loads(meta[_META_KEY].decode())
    return _Columns(path, table.column_names, table.num_rows, raw, lambda row: ""), stored


# -- shared helpers -------------------------------------------------------------------------
def _times_s(columns: _Columns, name: str, unit: str) -> tuple[np.ndarray, np.ndarray]:
    """Time column in seconds from its first value (strictly increasing), and its intervals.

    Intervals are taken before the conversion to seconds, so integer nanosecond stamps give
    exact intervals.
    """
    if unit not in _TIME_UNITS:
        raise ConfigError(f"'time_unit' must be one of {sorted(_TIME_UNITS)}, got {show(unit)}")
    raw = columns.numbers(name, integer=True)
    steps = np.diff(raw)
    if np.any(steps <= 0):
        row = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise DataError(f"{columns.where(row, name)}: time {show(raw[row])} is not after the "
                        f"previous row's {show(raw[row - 1])} (time must increase)")
    scale = _TIME_UNITS[unit]
    return (raw - raw[0]).astype(np.float64) * scale, steps.astype(np.float64) * scale


def _infer_period(intervals: np.ndarray, columns: _Columns, name: str) -> float:
    if intervals.size < 1:
        raise DataError(f"{columns.path}: column '{name}' has a single row; at least 2 rows are "
                        "needed to infer the period")
    return float(f"{float(np.median(intervals)):.12g}")


def _gripper(columns: _Columns, name: str) -> tuple[np.ndarray, dict[str, float] | None]:
    """Gripper column as 0.0 (open) / 1.0 (closed), and the mapping used when not 0/1."""
    cells = columns.cells(name)
    if not isinstance(cells, np.ndarray):
        words = [str(c).lower() for c in cells]
        if all(w in _GRIPPER_WORDS for w in words):
            return np.array([_GRIPPER_WORDS[w] for w in words]), None
    values = columns.numbers(name)
    states = np.unique(values)
    if np.all(np.isin(states, (0.0, 1.0))):
        return values, None
    if states.size > 2:
        raise DataError(f"{columns.path}: column '{name}' must hold two gripper states, found "
                        f"{states.size}: {states[:5].tolist()}")
    mapping = {repr(float(s)): float(k) for k, s in enumerate(states)}
    return (values == states[-1]).astype(np.float64) if states.size == 2 else np.zeros_like(values), mapping


def _joint_matrix(columns: _Columns, names: Sequence[str]) -> np.ndarray:
    return np.column_stack([columns.numbers(n) for n in names]) if names else \
        np.zeros((columns.n_rows, 0))


def _uniform(times: np.ndarray, intervals: np.ndarray, q: np.ndarray, gripper: np.ndarray | None,
             period: float, names: Sequence[str], metadata: dict[str, Any]) -> Trajectory:
    """Rows at ``times`` (from 0) as a Trajectory, resampled to ``period`` when not uniform."""
    if intervals.size and np.max(np.abs(intervals - period)) > 1e-6 * period:
        q, gripper = resample_times(times, q, period, gripper)
        metadata["resampled_to_median_period"] = True
        metadata["n_source_rows"] = int(times.size)
    return Trajectory(q, period, tuple(names), gripper, metadata)


def _table_trajectory(columns: _Columns, time_column: str, joint_columns: Sequence[str] | None,
                      time_unit: str, n_joints: int | None, source_format: str,
                      max_gap_periods: float, split_gaps: bool) -> Trajectory | list[Trajectory]:
    columns.require([time_column])
    if joint_columns is None:
        joint_columns = [c for c in columns.names if c != time_column and c not in _GRIPPER_COLUMNS]
    else:
        joint_columns = list(joint_columns)
        columns.require(joint_columns)
    if not joint_columns:
        raise DataError(f"{columns.path}: no joint columns besides '{time_column}' "
                        f"(columns: {columns.names})")
    if n_joints is not None and len(joint_columns) != n_joints:
        raise DataError(f"{columns.path}: expected {n_joints} joint columns, found "
                        f"{len(joint_columns)}: {joint_columns}")
    times, intervals = _times_s(columns, time_column, time_unit)
    q = _joint_matrix(columns, joint_columns)
    gripper_name = next((c for c in _GRIPPER_COLUMNS if c in columns.names), None)
    gripper, mapping = _gripper(columns, gripper_name) if gripper_name else (None, None)
    period = _infer_period(intervals, columns, time_column)
    after_gap = np.flatnonzero(intervals > max_gap_periods * period) + 1   # rows that follow a gap
    metadata: dict[str, Any] = {"source": str(columns.path), "format": source_format,
                                "max_gap_periods": max_gap_periods}
    if mapping:
        metadata["gripper_mapping"] = mapping
    if not split_gaps:
        gaps = intervals[after_gap - 1]
        metadata.update(gaps=int(gaps.size), longest_gap_s=float(gaps.max(initial=0.0)),
                        total_gap_s=float(gaps.sum()), gap_rows=[int(r) + 1 for r in after_gap])
        if gaps.size:
            metadata["gaps_interpolated"] = True
        return _uniform(times, intervals, q, gripper, period, joint_columns, metadata)
    bounds = np.concatenate(([0], after_gap, [times.size]))
    segments = []
    for k, (start, stop) in enumerate(zip(bounds[:-1], bounds[1:])):
        seg_meta = {**metadata, "segment": k, "n_segments": int(bounds.size - 1),
                    "start_time_s": float(times[start]),
                    "gap_before_s": float(intervals[start - 1]) if start else 0.0,
                    "first_row": int(start) + 1}
        segments.append(_uniform(times[start:stop] - times[start], intervals[start:stop - 1],
                                 q[start:stop], None if gripper is None else gripper[start:stop],
                                 period, joint_columns, seg_meta))
    return segments


def _check_gap_args(max_gap_periods: Any, split_gaps: Any = False) -> float:
    try:
        threshold = float(max_gap_periods)
    except (TypeError, ValueError):
        threshold = math.nan
    if isinstance(max_gap_periods, bool) or not math.isfinite(threshold) or threshold <= 0:
        raise ConfigError(f"'max_gap_periods' must be a finite number > 0, got {show(max_gap_periods)}")
    if not isinstance(split_gaps, (bool, np.bool_)):
        raise ConfigError(f"'split_gaps' must be True or False, got {show(split_gaps)}")
    return threshold


def _check_joint_args(n_joints: Any) -> int | None:
    if n_joints is None:
        return None
    if isinstance(n_joints, bool) or not isinstance(n_joints, (int, np.integer)) or n_joints < 1:
        raise ConfigError(f"'n_joints' must be an int >= 1 or None, got {show(n_joints)}")
    return int(n_joints)


# -- public loaders -------------------------------------------------------------------------
def load_niryo_log(path: str | os.PathLike, period_s: float | None = None,
                   max_gap_periods: float = 5.0, n_joints: int | None = None) -> list[Trajectory]:
    """Load a Niryo One lab log (joystick commands) as contiguous segments.

    The CSV has columns ``timestamp`` (ns), ``event``, ``hw_timestamp`` (ns), ``cmd_speed(s)``,
    ``joint_1`` .. ``joint_6`` (rad) and ``gripper_state``; only ``timestamp``, the joints and
    ``gripper_state`` are used. Commands are sent only while the stick moves, so the log is
    split wherever two consecutive time stamps are more than ``max_gap_periods`` periods apart.

    Parameters
    ----------
    path : path-like
    period_s : float, optional
        Resample every segment to this period (joints linear, gripper held). By default each
        segment keeps its commands as they are, at the log's own period (the median interval
        between consecutive time stamps).
    max_gap_periods : float
        Gap threshold in periods.
    n_joints : int, optional
        Expected number of joints; a Niryo One log has 6, any other value is rejected.

    Returns
    -------
    list of Trajectory
        Segments in time order, each with ``q`` of shape (T_i, 6) and a 0/1 gripper; metadata
        ``source``, ``segment``, ``start_time_s`` (from the first command), ``gap_before_s`` and
        ``log_period_s``.
    """
    path = Path(path)
    threshold = _check_gap_args(max_gap_periods)
    n_joints = _check_joint_args(n_joints)
    if n_joints is not None and n_joints != len(_NIRYO_JOINTS):
        raise DataError(f"{path}: expected {n_joints} joint columns, but a Niryo One log has "
                        f"{len(_NIRYO_JOINTS)}: {list(_NIRYO_JOINTS)}")
    columns = _csv_columns(path)
    columns.require(["timestamp", *_NIRYO_JOINTS, "gripper_state"])
    times, intervals = _times_s(columns, "timestamp", "ns")
    log_period = _infer_period(intervals, columns, "timestamp")
    q = _joint_matrix(columns, _NIRYO_JOINTS)
    gripper, mapping = _gripper(columns, "gripper_state")
    cuts = np.flatnonzero(intervals > threshold * log_period) + 1
    bounds = np.concatenate(([0], cuts, [times.size]))
    segments = []
    for k, (start, stop) in enumerate(zip(bounds[:-1], bounds[1:])):
        seg_t = times[start:stop] - times[start]
        seg_q, seg_g = q[start:stop], gripper[start:stop]
        period = log_period
        if period_s is not None:
            seg_q, seg_g = resample_times(seg_t, seg_q, period_s, seg_g)
            period = float(period_s)
        metadata = {
            "source": str(path), "format": "niryo_log", "segment": k,
            "n_segments": int(bounds.size - 1), "start_time_s": float(times[start]),
            "gap_before_s": float(intervals[start - 1]) if start else 0.0,
            "log_period_s": log_period, "first_row": int(start) + 1,
        }
        if mapping:
            metadata["gripper_mapping"] = mapping
        segments.append(Trajectory(seg_q, period, _NIRYO_JOINTS, seg_g, metadata))
    return segments


@overload
def load_csv(path: str | os.PathLike, time_column: str = ..., joint_columns: Sequence[str] | None = ...,
             time_unit: str = ..., n_joints: int | None = ..., *, max_gap_periods: float = ...,
             split_gaps: Literal[False] = ...) -> Trajectory: ...
@overload
def load_csv(path: str | os.PathLike, time_column: str = ..., joint_columns: Sequence[str] | None = ...,
             time_unit: str = ..., n_joints: int | None = ..., *, max_gap_periods: float = ...,
             split_gaps: Literal[True]) -> list[Trajectory]: ...
def load_csv(path: str | os.PathLike, time_column: str = "time",
             joint_columns: Sequence[str] | None = None, time_unit: str = "s",
             n_joints: int | None = None, *, max_gap_periods: float = 5.0,
             split_gaps: bool = False) -> Trajectory | list[Trajectory]:
    """Load a CSV with a time column and one column per joint.

    Parameters
    ----------
    path : path-like
    time_column : str
        Name of the time column.
    joint_columns : sequence of str, optional
        Joint columns in order; default every column except the time column and a ``gripper``
        or ``gripper_state`` column (read as the gripper, 0.0 open / 1.0 closed).
    time_unit : {"s", "ms", "us", "ns"}
    n_joints : int, optional
        Expected number of joint columns.
    max_gap_periods : float
        Two consecutive rows more than this many periods (the median interval) apart enclose a
        gap.
    split_gaps : bool
        Return the contiguous pieces between gaps instead of one stream.

    Returns
    -------
    Trajectory
        By default: one stream at the median sampling interval; non-uniform sampling is
        resampled to it (joints linear, gripper held), so gaps are bridged by interpolation.
        They are recorded in the metadata: ``gaps`` (count), ``longest_gap_s``,
        ``total_gap_s``, ``gap_rows`` (1-based data rows that follow a gap) and
        ``gaps_interpolated`` (True when there is any); :func:`~foreco.data.check_quality`
        reports them.
    list of Trajectory
        With ``split_gaps=True``: the pieces in time order (one when there is no gap), each at
        the median interval of the whole file, with metadata ``segment``, ``n_segments``,
        ``start_time_s``, ``gap_before_s`` and ``first_row`` like :func:`load_niryo_log`.
    """
    n_joints = _check_joint_args(n_joints)
    threshold = _check_gap_args(max_gap_periods, split_gaps)
    return _table_trajectory(_csv_columns(Path(path)), time_column, joint_columns, time_unit,
                             n_joints, "csv", threshold, bool(split_gaps))


def _restore(traj: Trajectory, stored: Mapping[str, Any], path: Path) -> Trajectory:
    """``traj`` with the period and metadata that :func:`save_trajectory` stored."""
    period = float(stored.get("period_s", traj.period_s))
    if not math.isclose(period, traj.period_s, rel_tol=1e-9):
        return traj
    saved = dict(stored.get("metadata", {}))
    fresh = dict(traj.metadata)
    if fresh.get("gaps") == 0 and not fresh.get("resampled_to_median_period"):
        metadata = {**fresh, **saved, "source": str(path)}      # the file as it was written
    else:
        metadata = {**saved, **fresh}                            # changed since: what it holds now
    return Trajectory(traj.q, period, traj.joint_names, traj.gripper, metadata)


@overload
def load_parquet(path: str | os.PathLike, time_column: str = ...,
                 joint_columns: Sequence[str] | None = ..., time_unit: str = ...,
                 n_joints: int | None = ..., *, max_gap_periods: float = ...,
                 split_gaps: Literal[False] = ...) -> Trajectory: ...
@overload
def load_parquet(path: str | os.PathLike, time_column: str = ...,
                 joint_columns: Sequence[str] | None = ..., time_unit: str = ...,
                 n_joints: int | None = ..., *, max_gap_periods: float = ...,
                 split_gaps: Literal[True]) -> list[Trajectory]: ...
def load_parquet(path: str | os.PathLike, time_column: str = "time",
                 joint_columns: Sequence[str] | None = None, time_unit: str = "s",
                 n_joints: int | None = None, *, max_gap_periods: float = 5.0,
                 split_gaps: bool = False) -> Trajectory | list[Trajectory]:
    """Load a Parquet file laid out like :func:`load_csv` (pyarrow is imported lazily).

    Parameters and gap handling are those of :func:`load_csv`. A file written by
    :func:`save_trajectory` gets its period, joint names and metadata back.
    """
    n_joints = _check_joint_args(n_joints)
    threshold = _check_gap_args(max_gap_periods, split_gaps)
    path = Path(path)
    columns, stored = _parquet_columns(path)
    loaded = _table_trajectory(columns, time_column, joint_columns, time_unit, n_joints,
                               "parquet", threshold, bool(split_gaps))
    if stored is None:
        return loaded
    if isinstance(loaded, list):
        return [_restore(seg, stored, path) for seg in loaded]
    return _restore(loaded, stored, path)


def load_array(path: str | os.PathLike, period_s: float | None = None,
               n_joints: int | None = None) -> Trajectory:
    """Load a ``.npy`` array of shape (T, d) or an ``.npz`` archive.

    Parameters
    ----------
    path : path-like
        ``.npz`` keys: ``q`` (T, d), optional ``period_s``, ``gripper`` (T,), ``joint_names``
        (d,) and ``metadata`` (a JSON string), as written by :func:`save_trajectory`.
    period_s : float, optional
        Required for ``.npy``; for ``.npz`` it overrides the stored period.
    n_joints : int, optional
        Expected number of joints d (columns of ``q``).
    """
    n_joints = _check_joint_args(n_joints)
    path = Path(path)
    if path.suffix == ".npy":
        if period_s is None:
            raise ConfigError(f"{path}: a .npy file holds no period; pass 'period_s'")
        arrays: Mapping[str, Any] = {"q": np.load(path, allow_pickle=False)}
    elif path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as archive:
            arrays = {key: archive[key] for key in archive.files}
        if "q" not in arrays:
            raise DataError(f"{path}: missing key 'q' (keys: {sorted(arrays)})")
    else:
        raise DataError(f"{path}: load_array reads .npy or .npz files, got suffix {path.suffix!r}")
    q = np.asarray(arrays["q"])
    if q.ndim != 2 or q.shape[0] == 0 or q.shape[1] == 0:
        raise DataError(f"{path}: 'q' must have shape (T, d) with T, d >= 1, got shape {q.shape}")
    if q.dtype.kind not in "fiub":
        raise DataError(f"{path}: 'q' must hold numbers, got dtype {q.dtype}")
    if n_joints is not None and q.shape[1] != n_joints:
        raise DataError(f"{path}: expected {n_joints} joint columns, found {q.shape[1]} "
                        f"('q' has shape {q.shape})")
    bad = np.argwhere(~np.isfinite(q.astype(np.float64)))
    if bad.size:
        row, col = (int(i) for i in bad[0])
        raise DataError(f"{path}: row {row + 1}, column {col + 1} of 'q' is {show(q[row, col])} (not finite)")
    if period_s is None:
        if "period_s" not in arrays:
            raise DataError(f"{path}: missing key 'period_s'; pass 'period_s'")
        period_s = float(arrays["period_s"])
    gripper = arrays.get("gripper")
    if gripper is not None and np.asarray(gripper).shape != (q.shape[0],):
        raise DataError(f"{path}: 'gripper' has shape {np.asarray(gripper).shape}, expected ({q.shape[0]},)")
    names = tuple(str(n) for n in arrays["joint_names"]) if "joint_names" in arrays else ()
    if names and len(names) != q.shape[1]:
        raise DataError(f"{path}: 'joint_names' has {len(names)} names but 'q' has {q.shape[1]} columns")
    metadata = json.loads(str(arrays["metadata"])) if "metadata" in arrays else {}
    metadata["source"] = str(path)
    return Trajectory(q, float(period_s), names, gripper, metadata)


_LOADERS = {".csv": "csv", ".npy": "array", ".npz": "array", ".parquet": "parquet", ".pq": "parquet"}


_CSV_ONLY_ARGS = frozenset({"time_column", "joint_columns", "time_unit", "split_gaps"})


def _is_niryo_log(path: Path) -> bool:
    """Whether the first non-blank row of a CSV is a Niryo lab log header."""
    try:
        with open(path, newline="") as handle:
            header = next((row for row in csv.reader(handle) if any(f.strip() for f in row)), [])
    except (OSError, UnicodeDecodeError, csv.Error):
        return False                           # let load_csv report what is wrong
    names = {field.strip() for field in header}
    return "timestamp" in names and set(_NIRYO_JOINTS) <= names and "time" not in names


def load_trajectory(path: str | os.PathLike, **kwargs: Any) -> Trajectory | list[Trajectory]:
    """Load a trajectory, choosing the loader by suffix (.csv, .npy/.npz, .parquet/.pq).

    A ``.csv`` whose header is a Niryo One lab log's (``timestamp`` and ``joint_1`` ..
    ``joint_6``, no ``time`` column) goes to :func:`load_niryo_log`, unless a keyword that only
    :func:`load_csv` takes (``time_column``, ``joint_columns``, ``time_unit``, ``split_gaps``)
    is given. Other ``.csv`` files go to :func:`load_csv`, ``.npy``/``.npz`` to
    :func:`load_array` and ``.parquet``/``.pq`` to :func:`load_parquet`; keyword arguments go
    to the chosen loader (``n_joints`` is accepted by all of them).

    Returns
    -------
    Trajectory or list of Trajectory
        A list of contiguous segments for a Niryo log (see :func:`load_niryo_log`) or with
        ``split_gaps=True``; a single Trajectory otherwise.
    """
    path = Path(path)
    kind = _LOADERS.get(path.suffix.lower())
    if kind is None:
        raise DataError(f"{path}: unknown trajectory format {path.suffix!r}; expected one of "
                        f"{sorted(_LOADERS)}")
    if kind == "csv" and not _CSV_ONLY_ARGS & set(kwargs) and _is_niryo_log(path):
        return load_niryo_log(path, **kwargs)
    loader: Callable[..., Trajectory | list[Trajectory]] = {
        "csv": load_csv, "array": load_array, "parquet": load_parquet}[kind]
    return loader(path, **kwargs)


# -- saving ---------------------------------------------------------------------------------
def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return dict(value)
    return str(value)


def _metadata_json(traj: Trajectory) -> str:
    return json.dumps(dict(traj.metadata), default=_jsonable, sort_keys=True)


def save_trajectory(traj: Trajectory, path: str | os.PathLike) -> Path:
    """Write ``traj`` to ``.npz``, ``.parquet`` or ``.csv``, atomically.

    The data go to a temporary file beside ``path`` that is fsynced and renamed into place
    (:func:`foreco.fileio.atomic_open`), so readers never see a half-written file and a failed
    write leaves an existing file as it was. Missing parent folders are created. ``.npz`` and
    ``.parquet`` keep the period, joint names and metadata (JSON); ``.csv`` holds ``time``, one
    column per joint and ``gripper`` when present.

    Returns
    -------
    Path
        The written path.
    """
    if not isinstance(traj, Trajectory):
        raise DataError(f"'traj' must be a Trajectory, got {type(traj).__name__}")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".parquet", ".csv"):
        raise DataError(f"{path}: save_trajectory writes .npz, .parquet or .csv, got {path.suffix!r}")
    if set(traj.joint_names) & {"time", *_GRIPPER_COLUMNS}:
        raise DataError(f"{path}: joint names {traj.joint_names} clash with the 'time'/'gripper' columns")
    if path.parent.exists() and not path.parent.is_dir():
        raise DataError(f"{path}: {path.parent} exists and is not a folder")

    if suffix == ".parquet":
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError as error:  # pragma: no cover
            raise ImportError(f"writing Parquet needs pyarrow: pip install 'foreco[io]' ({path})") from error
        data = {"time": traj.times_s, **{n: traj.q[:, k] for k, n in enumerate(traj.joint_names)}}
        if traj.gripper is not None:
            data["gripper"] = traj.gripper
        stored = json.dumps({"period_s": traj.period_s, "joint_names": list(traj.joint_names),
                             "metadata": json.loads(_metadata_json(traj))})
        table = pa.table(data).replace_schema_metadata({_META_KEY: stored.encode()})
    with atomic_open(path) as handle:
        if suffix == ".npz":
            items = {"q": traj.q, "period_s": np.float64(traj.period_s),
                     "joint_names": np.array(traj.joint_names), "metadata": np.array(_metadata_json(traj))}
            if traj.gripper is not None:
                items["gripper"] = traj.gripper
            np.savez(handle, **items)
        elif suffix == ".parquet":
            pq.write_table(table, handle)
        else:
            header = ["time", *traj.joint_names] + (["gripper"] if traj.gripper is not None else [])
            parts = [traj.times_s[:, None], traj.q]
            if traj.gripper is not None:
                parts.append(traj.gripper[:, None])
            text = io.TextIOWrapper(handle, encoding="utf-8", newline="")
            try:
                text.write(",".join(header) + "\n")
                np.savetxt(text, np.hstack(parts), delimiter=",", fmt="%.17g")
                text.flush()
            finally:
                text.detach()                  # atomic_open closes the handle itself
    return path
