"""Writing trajectories and recordings (lists of segments) to ``.npz``, ``.parquet`` or ``.csv``.

Every write is atomic (:func:`foreco.fileio.atomic_open`): the data go to a temporary file
beside the target that is fsynced and renamed into place, so readers never see a half-written
file and a failed write leaves an existing file as it was. Missing parent folders are created.

A recording file (:func:`save_recording`) holds every segment, one row per command, with a
``segment`` column (0, 1, ...) and a ``time`` column of absolute times: each segment's
``start_time_s`` plus its own ``k * period_s``, so the pauses between segments are in the file.
:func:`foreco.data.load_recording` (and the loaders under it) read the ``segment`` column as
the segment boundaries and give the same segments back; ``.npz`` and ``.parquet`` also keep each
segment's metadata, ``.csv`` only the columns.
"""

from __future__ import annotations

import io
import json
import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from foreco.data.trajectory import Trajectory
from foreco.errors import DataError
from foreco.fileio import atomic_open

__all__ = ["save_trajectory", "save_recording", "SEGMENT_COLUMN"]

#: name of the column that numbers the segments of a recording file
SEGMENT_COLUMN = "segment"
_GRIPPER_COLUMNS = ("gripper", "gripper_state")
_META_KEY = b"foreco"
_SUFFIXES = (".npz", ".parquet", ".csv")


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


def _check_target(path: Path, what: str, names: Sequence[str], reserved: Sequence[str]) -> str:
    suffix = path.suffix.lower()
    if suffix not in _SUFFIXES:
        raise DataError(f"{path}: {what} writes .npz, .parquet or .csv, got {path.suffix!r}")
    if set(names) & set(reserved):
        raise DataError(f"{path}: joint names {tuple(names)} clash with the "
                        f"{'/'.join(repr(r) for r in reserved)} columns")
    if path.parent.exists() and not path.parent.is_dir():
        raise DataError(f"{path}: {path.parent} exists and is not a folder")
    return suffix


def _pyarrow(path: Path) -> tuple[Any, Any]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as error:  # pragma: no cover
        raise ImportError(f"writing Parquet needs pyarrow: pip install 'foreco[io]' ({path})") from error
    return pa, pq


def _write(path: Path, suffix: str, columns: dict[str, np.ndarray], npz: dict[str, Any],
           stored: dict[str, Any]) -> Path:
    """Write named ``columns`` (Parquet with ``stored`` as JSON metadata, CSV) or ``npz``."""
    if suffix == ".parquet":
        pa, pq = _pyarrow(path)
        table = pa.table(columns).replace_schema_metadata(
            {_META_KEY: json.dumps(stored, default=_jsonable).encode()})
    with atomic_open(path) as handle:
        if suffix == ".npz":
            np.savez(handle, **npz)
        elif suffix == ".parquet":
            pq.write_table(table, handle)
        else:
            text = io.TextIOWrapper(handle, encoding="utf-8", newline="")
            try:
                text.write(",".join(columns) + "\n")
                np.savetxt(text, np.column_stack(list(columns.values())), delimiter=",",
                           fmt="%.17g")
                text.flush()
            finally:
                text.detach()                  # atomic_open closes the handle itself
    return path


def save_trajectory(traj: Trajectory, path: str | os.PathLike) -> Path:
    """Write ``traj`` to ``.npz``, ``.parquet`` or ``.csv``, atomically.

    ``.npz`` and ``.parquet`` keep the period, joint names and metadata (JSON); ``.csv`` holds
    ``time``, one column per joint and ``gripper`` when present. For a recording of several
    segments use :func:`save_recording`.

    Returns
    -------
    Path
        The written path.
    """
    if not isinstance(traj, Trajectory):
        raise DataError(f"'traj' must be a Trajectory, got {type(traj).__name__}")
    path = Path(path)
    suffix = _check_target(path, "save_trajectory", traj.joint_names, ("time", *_GRIPPER_COLUMNS))
    columns = {"time": traj.times_s, **{n: traj.q[:, k] for k, n in enumerate(traj.joint_names)}}
    npz: dict[str, Any] = {"q": traj.q, "period_s": np.float64(traj.period_s),
                           "joint_names": np.array(traj.joint_names),
                           "metadata": np.array(_metadata_json(traj))}
    if traj.gripper is not None:
        columns["gripper"] = npz["gripper"] = traj.gripper
    stored = {"period_s": traj.period_s, "joint_names": list(traj.joint_names),
              "metadata": json.loads(_metadata_json(traj))}
    return _write(path, suffix, columns, npz, stored)


# -- recordings -----------------------------------------------------------------------------
def _check_recording(segments: Any) -> list[Trajectory]:
    if isinstance(segments, Trajectory):
        segments = [segments]
    if not isinstance(segments, (list, tuple)) or not segments or \
            not all(isinstance(s, Trajectory) for s in segments):
        raise DataError(f"'segments' must be a Trajectory or a non-empty list of Trajectory, "
                        f"got {type(segments).__name__}")
    first = segments[0]
    for k, seg in enumerate(segments[1:], start=1):
        if not math.isclose(seg.period_s, first.period_s, rel_tol=1e-12):
            raise DataError(f"segment {k} has period_s {seg.period_s}, segment 0 has "
                            f"{first.period_s}; resample them to one period first")
        if seg.joint_names != first.joint_names:
            raise DataError(f"segment {k} has joints {seg.joint_names}, segment 0 has "
                            f"{first.joint_names}")
        if (seg.gripper is None) != (first.gripper is None):
            raise DataError(f"segment {k} {'has no' if seg.gripper is None else 'has a'} "
                            f"gripper, segment 0 {'has one' if seg.gripper is None else 'has none'}")
    return list(segments)


def _start_times(segments: Sequence[Trajectory]) -> list[float]:
    """Each segment's absolute start: its ``start_time_s``, or laid out after the previous.

    Segments without any ``start_time_s`` follow each other with ``gap_before_s`` (one period
    when absent) between the last command of one and the first of the next.
    """
    starts = [s.metadata.get("start_time_s") for s in segments]
    known = [isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)
             for t in starts]
    if not any(known):
        times, end = [], None
        for seg in segments:
            gap = seg.metadata.get("gap_before_s")
            gap = float(gap) if isinstance(gap, (int, float)) and gap > 0 else seg.period_s
            times.append(0.0 if end is None else end + gap)
            end = times[-1] + (len(seg) - 1) * seg.period_s
        return times
    if not all(known):
        k = known.index(False)
        raise DataError(f"segment {k} has no 'start_time_s' in its metadata, other segments "
                        "have one: cannot place it in time")
    for k in range(1, len(segments)):
        end = starts[k - 1] + (len(segments[k - 1]) - 1) * segments[k - 1].period_s
        if not starts[k] > end:
            raise DataError(f"segment {k} starts at {starts[k]:.9g} s, not after segment {k - 1} "
                            f"ends at {end:.9g} s: segments must be in time order")
    return [float(t) for t in starts]


def save_recording(segments: Trajectory | Sequence[Trajectory], path: str | os.PathLike) -> Path:
    """Write every segment of a recording to one ``.npz``, ``.parquet`` or ``.csv``, atomically.

    Parameters
    ----------
    segments : Trajectory or sequence of Trajectory
        In time order, with one period, the same joints, and a gripper in all or none.
    path : path-like

    Returns
    -------
    Path
        The written path. The file has the columns ``time`` (absolute, s: ``start_time_s`` of
        the segment plus ``k * period_s``; segments without ``start_time_s`` are laid end to
        end, ``gap_before_s`` apart), ``segment``, one per joint, and ``gripper`` when present;
        ``.npz`` stores ``q``, ``time``, ``segment``, ``period_s``, ``joint_names``,
        ``gripper`` and ``segments_metadata`` (JSON), ``.parquet`` the period, joint names and
        each segment's metadata in its schema metadata.

    Raises
    ------
    DataError
        Segments that disagree on period, joints or gripper, are out of time order, or joint
        names that clash with ``time``, ``segment`` or ``gripper``.
    """
    segments = _check_recording(segments)
    path = Path(path)
    first = segments[0]
    suffix = _check_target(path, "save_recording", first.joint_names,
                           ("time", SEGMENT_COLUMN, *_GRIPPER_COLUMNS))
    starts = _start_times(segments)
    time = np.concatenate([t + s.times_s for t, s in zip(starts, segments)])
    number = np.repeat(np.arange(len(segments), dtype=np.int64), [len(s) for s in segments])
    q = np.vstack([s.q for s in segments])
    columns = {"time": time, SEGMENT_COLUMN: number,
               **{n: q[:, k] for k, n in enumerate(first.joint_names)}}
    metadata = [json.loads(_metadata_json(s)) for s in segments]
    npz: dict[str, Any] = {"q": q, "time": time, SEGMENT_COLUMN: number,
                           "period_s": np.float64(first.period_s),
                           "joint_names": np.array(first.joint_names),
                           "segments_metadata": np.array(json.dumps(metadata))}
    if first.gripper is not None:
        columns["gripper"] = npz["gripper"] = np.concatenate([s.gripper for s in segments])
    stored = {"format": "recording", "period_s": first.period_s,
              "joint_names": list(first.joint_names), "segments": metadata}
    return _write(path, suffix, columns, npz, stored)
