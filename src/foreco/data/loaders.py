"""Loading trajectories and recordings: Niryo lab logs, generic CSV, NumPy and Parquet files.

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
reports. A ``segment`` column (a file written by :func:`~foreco.data.save_recording`) gives
the segment boundaries.

Time stamps are never rewritten silently: a stream or segment whose stamps are not on a
uniform grid is resampled on its real stamps (the grid rule, :mod:`foreco.data._stamps`).

Saving lives in :mod:`foreco.data.saving` (``save_trajectory`` is importable from here too).
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from foreco.data._columns import (CSV_ENCODING, _TIME_UNITS, _Columns, _check_gap_args, _check_joint_args,
                                  _csv_columns, _gripper, _infer_period, _joint_matrix,
                                  _parquet_columns, _times_s)
from foreco.data._show import positive_number, show
from foreco.data._stamps import (EXACT_GRID_TOLERANCE, NIRYO_GRID_TOLERANCE,
                                 check_grid_tolerance, gap_record, on_stamps)
from foreco.data.saving import _GRIPPER_COLUMNS, SEGMENT_COLUMN, save_trajectory
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError, DataError

__all__ = [
    "load_array",
    "load_csv",
    "load_niryo_log",
    "load_parquet",
    "load_trajectory",
    "save_trajectory",
]

_NIRYO_JOINTS = tuple(f"joint_{k}" for k in range(1, 7))


# -- segments and the grid rule -------------------------------------------------------------
def _uniform(times: np.ndarray, q: np.ndarray, gripper: np.ndarray | None, period: float,
             names: Sequence[str], metadata: dict[str, Any], tolerance: float) -> Trajectory:
    """Rows at ``times`` (from 0) as a Trajectory at ``period``, by the grid rule (``_stamps``)."""
    q, gripper, info = on_stamps(times, q, gripper, period, tolerance)
    metadata.update(info)
    if info.get("resampled_on_stamps"):
        metadata["resampled_to_median_period"] = True
    return Trajectory(q, period, tuple(names), gripper, metadata)


def _declared_starts(columns: _Columns) -> tuple[np.ndarray, np.ndarray]:
    """The ``segment`` column, and the rows (0-based, row 0 excluded) where a segment begins."""
    values = columns.numbers(SEGMENT_COLUMN, integer=True)
    if values.dtype.kind == "f" and np.any(values != np.round(values)):
        row = int(np.flatnonzero(values != np.round(values))[0])
        raise DataError(f"{columns.where(row, SEGMENT_COLUMN)}: {show(values[row])} is not an "
                        "integer segment number")
    starts = np.flatnonzero(np.diff(values) != 0) + 1
    seen: dict[Any, int] = {}
    for row in np.concatenate(([0], starts)):
        value = values[row].item()
        if value in seen:
            raise DataError(f"{columns.where(int(row), SEGMENT_COLUMN)}: segment {show(value)} "
                            f"starts again (it began at row {seen[value] + 1}); the rows of a "
                            "segment must be contiguous")
        seen[value] = int(row)
    return values, starts


def _joint_names(columns: _Columns, time_column: str, joint_columns: Sequence[str] | None,
                 n_joints: int | None, declared: bool) -> list[str]:
    if joint_columns is None:
        skip = {time_column, *_GRIPPER_COLUMNS, *([SEGMENT_COLUMN] if declared else [])}
        joint_columns = [c for c in columns.names if c not in skip]
    else:
        joint_columns = list(joint_columns)
        columns.require(joint_columns)
    if not joint_columns:
        raise DataError(f"{columns.path}: no joint columns besides '{time_column}' "
                        f"(columns: {columns.names})")
    if n_joints is not None and len(joint_columns) != n_joints:
        raise DataError(f"{columns.path}: expected {n_joints} joint columns, found "
                        f"{len(joint_columns)}: {joint_columns}")
    return joint_columns


def _table_trajectory(columns: _Columns, time_column: str, joint_columns: Sequence[str] | None,
                      time_unit: str, n_joints: int | None, source_format: str,
                      max_gap_periods: float, split_gaps: bool, tolerance: float
                      ) -> Trajectory | list[Trajectory]:
    columns.require([time_column])
    declared = SEGMENT_COLUMN in columns.names and SEGMENT_COLUMN != time_column and \
        (joint_columns is None or SEGMENT_COLUMN not in joint_columns)
    joint_columns = _joint_names(columns, time_column, joint_columns, n_joints, declared)
    times, intervals = _times_s(columns, time_column, time_unit)
    q = _joint_matrix(columns, joint_columns)
    gripper_name = next((c for c in _GRIPPER_COLUMNS if c in columns.names), None)
    gripper, mapping = (_gripper(columns, gripper_name, as_written=declared) if gripper_name
                        else (None, None))
    values, starts = _declared_starts(columns) if declared else (None, np.zeros(0, np.int64))
    inside = np.ones(intervals.size, dtype=bool)           # intervals inside a declared segment
    inside[starts - 1] = False
    period = _infer_period(intervals[inside] if inside.any() else intervals, columns, time_column)
    after_gap = np.flatnonzero(inside & (intervals > max_gap_periods * period)) + 1
    metadata: dict[str, Any] = {"source": str(columns.path), "format": source_format,
                                "max_gap_periods": max_gap_periods}
    if mapping:
        metadata["gripper_mapping"] = mapping
    if not declared and not split_gaps:
        metadata.update(gap_record(intervals, after_gap))
        return _uniform(times, q, gripper, period, joint_columns, metadata, tolerance)
    cuts = np.union1d(starts, after_gap) if split_gaps else starts
    bounds = np.concatenate(([0], cuts, [times.size])).astype(np.int64)
    origin = float(columns.numbers(time_column, integer=True)[0]) * _TIME_UNITS[time_unit] \
        if declared else 0.0
    segments = []
    for k, (start, stop) in enumerate(zip(bounds[:-1], bounds[1:])):
        seg_meta = {**metadata, "segment": k, "n_segments": int(bounds.size - 1),
                    "start_time_s": origin + float(times[start]),
                    "gap_before_s": float(intervals[start - 1]) if start else 0.0,
                    "first_row": int(start) + 1}
        if declared:
            seg_meta["declared_segment"] = values[start].item()
            if not split_gaps:
                inner = after_gap[(after_gap > start) & (after_gap < stop)] - start
                seg_meta.update(gap_record(intervals[start:stop - 1], inner, int(start)))
        segments.append(_uniform(times[start:stop] - times[start], q[start:stop],
                                 None if gripper is None else gripper[start:stop],
                                 period, joint_columns, seg_meta, tolerance))
    return segments



# -- public loaders -------------------------------------------------------------------------
def load_niryo_log(path: str | os.PathLike, period_s: float | None = None,
                   max_gap_periods: float = 5.0, n_joints: int | None = None, *,
                   grid_tolerance: float = NIRYO_GRID_TOLERANCE) -> list[Trajectory]:
    """Load a Niryo One lab log (joystick commands) as contiguous segments.

    The CSV has columns ``timestamp`` (ns), ``event``, ``hw_timestamp`` (ns), ``cmd_speed(s)``,
    ``joint_1`` .. ``joint_6`` (rad) and ``gripper_state``; only ``timestamp``, the joints and
    ``gripper_state`` are used. Commands are sent only while the stick moves, so the log is
    split wherever two consecutive time stamps are more than ``max_gap_periods`` log periods
    (the median interval) apart.

    Inside a segment the real stamps are used, at any period (the grid rule of
    :mod:`foreco.data._stamps`): a segment whose intervals all lie within ``grid_tolerance``
    log periods of the log period keeps its commands as sent, one per period (the spread is the
    sender's clock); a segment with a longer or shorter interval (the stick resting for less
    than the gap threshold) is resampled on its stamps to the log period, so a 0.5 s wait stays
    0.5 s. ``period_s`` resamples every segment on its stamps.

    Parameters
    ----------
    path : path-like
    period_s : float, optional
        Resample every segment to this period (joints linear, gripper held). By default each
        segment is at the log's own period.
    max_gap_periods : float
        Gap threshold in log periods.
    n_joints : int, optional
        Expected number of joints; a Niryo One log has 6, any other value is rejected.
    grid_tolerance : float
        Share of the log period an interval may be off and still count as one period (0.25).

    Returns
    -------
    list of Trajectory
        Segments in time order, each with ``q`` of shape (T_i, 6) and a 0/1 gripper; metadata
        ``source``, ``segment``, ``n_segments``, ``start_time_s`` (from the first command),
        ``gap_before_s``, ``log_period_s``, ``first_row``, ``off_grid_intervals`` (against the
        log period), ``grid_tolerance`` and, when resampled, ``resampled_on_stamps`` and
        ``n_source_rows``.
    """
    path = Path(path)
    threshold = _check_gap_args(max_gap_periods)
    n_joints = _check_joint_args(n_joints)
    tolerance = check_grid_tolerance(grid_tolerance)
    if n_joints is not None and n_joints != len(_NIRYO_JOINTS):
        raise DataError(f"{path}: expected {n_joints} joint columns, but a Niryo One log has "
                        f"{len(_NIRYO_JOINTS)}: {list(_NIRYO_JOINTS)}")
    columns = _csv_columns(path)
    columns.require(["timestamp", *_NIRYO_JOINTS, "gripper_state"])
    times, intervals = _times_s(columns, "timestamp", "ns")
    log_period = _infer_period(intervals, columns, "timestamp")
    period = log_period if period_s is None else positive_number(period_s, "period_s")
    q = _joint_matrix(columns, _NIRYO_JOINTS)
    gripper, mapping = _gripper(columns, "gripper_state")
    cuts = np.flatnonzero(intervals > threshold * log_period) + 1
    bounds = np.concatenate(([0], cuts, [times.size]))
    segments = []
    for k, (start, stop) in enumerate(zip(bounds[:-1], bounds[1:])):
        seg_q, seg_g, info = on_stamps(times[start:stop] - times[start], q[start:stop],
                                       gripper[start:stop], period, tolerance, log_period)
        metadata = {
            "source": str(path), "format": "niryo_log", "segment": k,
            "n_segments": int(bounds.size - 1), "start_time_s": float(times[start]),
            "gap_before_s": float(intervals[start - 1]) if start else 0.0,
            "log_period_s": log_period, "first_row": int(start) + 1, **info,
        }
        if mapping:
            metadata["gripper_mapping"] = mapping
        segments.append(Trajectory(seg_q, period, _NIRYO_JOINTS, seg_g, metadata))
    return segments


_TABLE_RETURNS = """
    Returns
    -------
    Trajectory
        By default: one stream at the median sampling interval. Gaps (intervals over
        ``max_gap_periods`` periods) are bridged by interpolation and recorded in the metadata:
        ``gaps`` (count), ``longest_gap_s``, ``total_gap_s``, ``gap_rows`` (1-based data rows
        that follow a gap) and ``gaps_interpolated`` (True when there is any);
        :func:`~foreco.data.check_quality` reports them.
    list of Trajectory
        With ``split_gaps=True``, or when the file has a ``segment`` column (a recording, see
        :func:`~foreco.data.save_recording`): the segments in time order, all at the median
        interval inside segments, with metadata ``segment``, ``n_segments``, ``start_time_s``,
        ``gap_before_s`` and ``first_row`` like :func:`load_niryo_log`. The ``segment`` column
        gives boundaries (a new value starts a segment; its rows must be contiguous; metadata
        ``declared_segment``), ``start_time_s`` is then the file's own time, and the gripper
        is read as written; ``split_gaps=True`` also splits a declared segment at a gap.

    Every stream or segment follows the grid rule (:mod:`foreco.data._stamps`): kept as it is
    when every interval is within ``grid_tolerance`` periods of the period, otherwise
    resampled on its real time stamps (joints linear, gripper held; metadata
    ``resampled_on_stamps``, ``resampled_to_median_period``, ``off_grid_intervals`` and
    ``n_source_rows``).
"""


def load_csv(path: str | os.PathLike, time_column: str = "time",
             joint_columns: Sequence[str] | None = None, time_unit: str = "s",
             n_joints: int | None = None, *, max_gap_periods: float = 5.0,
             split_gaps: bool = False,
             grid_tolerance: float = EXACT_GRID_TOLERANCE) -> Trajectory | list[Trajectory]:
    """Load a CSV with a time column and one column per joint.

    Parameters
    ----------
    path : path-like
    time_column : str
        Name of the time column.
    joint_columns : sequence of str, optional
        Joint columns in order; default every column except the time column, a ``segment``
        column and a ``gripper`` or ``gripper_state`` column (read as the gripper, 0.0 open /
        1.0 closed).
    time_unit : {"s", "ms", "us", "ns"}
    n_joints : int, optional
        Expected number of joint columns.
    max_gap_periods : float
        Two consecutive rows more than this many periods (the median interval) apart enclose a
        gap.
    split_gaps : bool
        Return the contiguous pieces between gaps instead of one stream.
    grid_tolerance : float
        Share of the period an interval may be off and still count as on the grid (1e-6: a
        written time column is exact).
    """
    n_joints = _check_joint_args(n_joints)
    threshold = _check_gap_args(max_gap_periods, split_gaps)
    tolerance = check_grid_tolerance(grid_tolerance)
    return _table_trajectory(_csv_columns(Path(path)), time_column, joint_columns, time_unit,
                             n_joints, "csv", threshold, bool(split_gaps), tolerance)


load_csv.__doc__ = (load_csv.__doc__ or "").rstrip() + "\n" + _TABLE_RETURNS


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


_PLACE_KEYS = ("segment", "n_segments", "start_time_s", "gap_before_s", "first_row",
               "declared_segment", "source")


def _restored_metadata(fresh: Mapping[str, Any], saved: Mapping[str, Any], path: Path
                       ) -> dict[str, Any]:
    """Saved metadata of a recording's segment, placed as the file holds it now."""
    metadata = {**fresh, **saved, **{k: fresh[k] for k in _PLACE_KEYS if k in fresh}}
    metadata["source"] = str(path)
    if saved.get("source") not in (None, str(path)):
        metadata["imported_from"] = saved["source"]
    return metadata


def _restore_recording(segments: list[Trajectory], stored: Mapping[str, Any], path: Path
                       ) -> list[Trajectory]:
    """Segments of a file written by :func:`~foreco.data.save_recording`, metadata restored.

    Only segments the file gives back unchanged (same count, not resampled, the stored
    period) get their saved metadata; otherwise what was loaded stands.
    """
    saved = stored.get("segments")
    period = float(stored.get("period_s", math.nan))
    if not isinstance(saved, list) or len(saved) != len(segments):
        return segments
    restored = []
    for seg, meta in zip(segments, saved):
        if seg.metadata.get("resampled_on_stamps") or not isinstance(meta, dict) or \
                not math.isclose(period, seg.period_s, rel_tol=1e-9):
            restored.append(seg)
            continue
        restored.append(Trajectory(seg.q, period, seg.joint_names, seg.gripper,
                                   _restored_metadata(seg.metadata, meta, path)))
    return restored


def load_parquet(path: str | os.PathLike, time_column: str = "time",
                 joint_columns: Sequence[str] | None = None, time_unit: str = "s",
                 n_joints: int | None = None, *, max_gap_periods: float = 5.0,
                 split_gaps: bool = False,
                 grid_tolerance: float = EXACT_GRID_TOLERANCE) -> Trajectory | list[Trajectory]:
    """Load a Parquet file laid out like :func:`load_csv` (pyarrow is imported lazily).

    Parameters, gap handling and return values are those of :func:`load_csv`. A file written
    by :func:`~foreco.data.save_trajectory` or :func:`~foreco.data.save_recording` gets its
    period, joint names and metadata back (for a recording: each segment's own, with
    ``source`` the file and ``imported_from`` the original source).
    """
    n_joints = _check_joint_args(n_joints)
    threshold = _check_gap_args(max_gap_periods, split_gaps)
    tolerance = check_grid_tolerance(grid_tolerance)
    path = Path(path)
    columns, stored = _parquet_columns(path)
    loaded = _table_trajectory(columns, time_column, joint_columns, time_unit, n_joints,
                               "parquet", threshold, bool(split_gaps), tolerance)
    if stored is None:
        return loaded
    if isinstance(loaded, list):
        if stored.get("format") == "recording":
            return _restore_recording(loaded, stored, path)
        return [_restore(seg, stored, path) for seg in loaded]
    return _restore(loaded, stored, path)


def _npz_segments(path: Path, arrays: Mapping[str, Any], q: np.ndarray,
                  gripper: np.ndarray | None, names: tuple[str, ...], period: float
                  ) -> list[Trajectory]:
    """The segments of a recording archive written by :func:`~foreco.data.save_recording`."""
    number, time = np.asarray(arrays[SEGMENT_COLUMN]), np.asarray(arrays.get("time", []))
    if number.shape != (q.shape[0],) or time.shape != (q.shape[0],):
        raise DataError(f"{path}: 'segment' and 'time' must have shape ({q.shape[0]},), got "
                        f"{number.shape} and {time.shape}")
    starts = np.flatnonzero(np.diff(number) != 0) + 1
    firsts = number[np.concatenate(([0], starts))]
    if np.unique(firsts).size != firsts.size:
        raise DataError(f"{path}: a segment number appears in two runs of rows "
                        f"({firsts.tolist()[:10]}); the rows of a segment must be contiguous")
    saved = json.loads(str(arrays["segments_metadata"])) if "segments_metadata" in arrays else []
    bounds = np.concatenate(([0], starts, [q.shape[0]]))
    segments = []
    for k, (start, stop) in enumerate(zip(bounds[:-1], bounds[1:])):
        fresh = {"segment": k, "n_segments": int(bounds.size - 1),
                 "start_time_s": float(time[start]), "first_row": int(start) + 1,
                 "gap_before_s": float(time[start] - time[start - 1]) if start else 0.0,
                 "declared_segment": number[start].item(), "source": str(path)}
        meta = saved[k] if len(saved) == bounds.size - 1 and isinstance(saved[k], dict) else {}
        segments.append(Trajectory(q[start:stop], period, names,
                                   None if gripper is None else gripper[start:stop],
                                   _restored_metadata(fresh, meta, path)))
    return segments


_NUMPY_MAGIC = {".npy": b"\x93NUMPY", ".npz": b"PK"}


def _numpy_load(path: Path) -> Any:
    """The array of a ``.npy`` or the arrays of a ``.npz`` (a dict), never unpickling: a file
    that is not one, is damaged or holds Python objects is a DataError naming it."""
    import zipfile

    kind = path.suffix
    try:
        with open(path, "rb") as handle:
            magic = handle.read(len(_NUMPY_MAGIC[kind]))
    except IsADirectoryError:
        raise DataError(f"{path}: a folder, not a {kind} file") from None
    if magic != _NUMPY_MAGIC[kind]:
        what = "NumPy .npy file (no NUMPY header)" if kind == ".npy" else \
            "NumPy .npz archive (not a zip file)"
        raise DataError(f"{path}: not a {what}" + (": the file is empty" if not magic else ""))
    try:
        if kind == ".npy":
            return np.load(path, allow_pickle=False)
        with np.load(path, allow_pickle=False) as archive:
            return {key: archive[key] for key in archive.files}
    except ValueError as exc:
        if "allow_pickle" not in str(exc) and "pickled" not in str(exc):
            raise DataError(f"{path}: not a readable NumPy {kind} file ({exc})") from None
        raise DataError(f"{path}: holds Python objects (pickled), not numeric arrays; foreco "
                        f"reads only plain arrays and never unpickles a file (write q, "
                        f"period_s, ... as numbers, e.g. with foreco.data.save_trajectory)"
                        ) from None
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise DataError(f"{path}: a damaged NumPy {kind} file ({type(exc).__name__}: {exc})"
                        ) from None


def load_array(path: str | os.PathLike, period_s: float | None = None,
               n_joints: int | None = None) -> Trajectory | list[Trajectory]:
    """Load a ``.npy`` array of shape (T, d) or an ``.npz`` archive.

    Parameters
    ----------
    path : path-like
        ``.npz`` keys: ``q`` (T, d), optional ``period_s``, ``gripper`` (T,), ``joint_names``
        (d,) and ``metadata`` (a JSON string), as written by :func:`save_trajectory`; a
        recording written by :func:`~foreco.data.save_recording` also has ``segment`` (T,),
        ``time`` (T,) and ``segments_metadata``.
    period_s : float, optional
        Required for ``.npy``; for ``.npz`` it overrides the stored period.
    n_joints : int, optional
        Expected number of joints d (columns of ``q``).

    Returns
    -------
    Trajectory, or list of Trajectory for a recording (one per segment, saved metadata back)
    """
    n_joints = _check_joint_args(n_joints)
    path = Path(path)
    if path.suffix == ".npy":
        if period_s is None:
            raise ConfigError(f"{path}: a .npy file holds the joint values only, no time "
                              f"stamps or period: give its period (--period-ms on the command "
                              f"line, period_s in Python)")
        arrays: Mapping[str, Any] = {"q": _numpy_load(path)}
    elif path.suffix == ".npz":
        arrays = _numpy_load(path)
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
            raise DataError(f"{path}: missing key 'period_s': give its period (--period-ms "
                            f"on the command line, period_s in Python)")
        period_s = float(arrays["period_s"])
    gripper = arrays.get("gripper")
    if gripper is not None and np.asarray(gripper).shape != (q.shape[0],):
        raise DataError(f"{path}: 'gripper' has shape {np.asarray(gripper).shape}, expected ({q.shape[0]},)")
    names = tuple(str(n) for n in arrays["joint_names"]) if "joint_names" in arrays else ()
    if names and len(names) != q.shape[1]:
        raise DataError(f"{path}: 'joint_names' has {len(names)} names but 'q' has {q.shape[1]} columns")
    if SEGMENT_COLUMN in arrays:
        return _npz_segments(path, arrays, q, gripper, names, float(period_s))
    metadata = json.loads(str(arrays["metadata"])) if "metadata" in arrays else {}
    metadata["source"] = str(path)
    return Trajectory(q, float(period_s), names, gripper, metadata)


_LOADERS = {".csv": "csv", ".npy": "array", ".npz": "array", ".parquet": "parquet", ".pq": "parquet"}


_CSV_ONLY_ARGS = frozenset({"time_column", "joint_columns", "time_unit", "split_gaps"})


def _is_niryo_log(path: Path) -> bool:
    """Whether the first non-blank row of a CSV is a Niryo lab log header."""
    try:
        with open(path, newline="", encoding=CSV_ENCODING) as handle:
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
        A list of contiguous segments for a Niryo log (see :func:`load_niryo_log`), with
        ``split_gaps=True``, or for a recording file (a ``segment`` column or key, see
        :func:`~foreco.data.save_recording`); a single Trajectory otherwise. For every file
        as a list of segments use :func:`~foreco.data.load_recording`.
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
