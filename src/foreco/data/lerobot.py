"""Reading LeRobot v3.0 datasets with pyarrow alone (no lerobot, no torch).

A LeRobot v3.0 dataset folder holds ``meta/info.json`` (``fps``, ``features`` with their
``names`` and ``shape``, ``total_episodes``, ``total_frames``) and the frames in
``data/chunk-*/file-*.parquet``: one row per frame with ``episode_index``, ``frame_index``,
``timestamp`` (s from the episode's start) and one column per feature, a vector feature such as
``observation.state`` being a list column. :func:`load_lerobot` turns every episode into one
segment (a :class:`~foreco.data.Trajectory`) at ``period_s = 1 / fps``.

What is checked (each failure is a :class:`~foreco.errors.DataError` naming the file, the
episode and the row, 1-based inside its Parquet file)
----------------------------------------------------------------------------------------------
* ``meta/info.json`` exists, says ``codebase_version`` v3.x (when it says one), and has a
  positive ``fps`` and the requested features with one name per value.
* Every data file has the needed columns, with the feature's number of values in every row,
  no nulls and no NaN/inf.
* The frames of an episode, ordered by ``frame_index``, are contiguous (no frame missing or
  repeated), and each ``timestamp`` is ``t0 + (frame_index - f0) / fps`` within
  ``timestamp_tolerance_s`` (plus 1e-6 of the time, for float32 rounding): a wrong ``fps`` or
  dropped frames are reported, never resampled away.
* The episode and frame counts agree with ``total_episodes`` / ``total_frames``.

No episode is dropped, however short: consumers that need a minimum length say which
segments they leave out (:func:`~foreco.data.recording.usable_segments`).

Columns, gripper and units
--------------------------
The joint columns are the names of ``columns`` (``info.json`` ``features[column].names``,
e.g. ``joint_1.pos`` .. ``joint_6.pos``, kept verbatim as the joint names), except a name that
contains ``gripper`` (any case): that one is the gripper, stored as ``Trajectory.gripper``
**as recorded, in its own unit** (not converted, not 0/1; metadata ``gripper_column`` and
``gripper_unit``). ``joints=`` picks the joint columns explicitly (in that order), and
``gripper=`` the gripper column (``False``: none).

Joint units: ``units="deg"`` or ``"rad"`` when given (``units_source = "argument"``); else a
``unit``/``units`` entry of the feature in ``info.json`` (``"info.json"``); else inferred from the
range over the whole dataset: any joint value with ``|value| > 2 pi`` means degrees, otherwise
radians (``units_source = "range"``, with the largest ``|value|`` in ``units_evidence``). The
inference cannot tell a small motion in degrees (every value within 6.28 deg) from radians, nor
degrees from a normalised range such as LeRobot's -100 .. 100: pass ``units`` when in doubt.
Joints are converted to radians.

Time
----
LeRobot stamps are nominal (``frame_index / fps``) and episodes are separate recordings with no
clock between them. Each segment's ``start_time_s`` is therefore nominal too: the frames of the
episodes before it divided by ``fps``, as if the episodes were played back to back
(``gap_before_s`` is one period, 0 for the first), so a recording's span equals its motion.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from foreco.data._show import show
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError, DataError

__all__ = ["load_lerobot", "read_lerobot_info", "LEROBOT_UNITS"]

#: accepted values of ``units``
LEROBOT_UNITS = ("deg", "rad")
_UNIT_WORDS = {"deg": "deg", "degree": "deg", "degrees": "deg",
               "rad": "rad", "radian": "rad", "radians": "rad"}
_INFO = Path("meta") / "info.json"
_DATA_GLOB = "data/chunk-*/file-*.parquet"
_INDEX_COLUMNS = ("episode_index", "frame_index", "timestamp")
_BOOKKEEPING = (*_INDEX_COLUMNS, "index", "task_index")
_NUMERIC = ("float16", "float32", "float64", "int8", "int16", "int32", "int64",
            "uint8", "uint16", "uint32", "uint64", "bool")
_FLOAT32_SLACK = 1e-6


# -- meta/info.json -------------------------------------------------------------------------
def read_lerobot_info(path: str | os.PathLike) -> dict[str, Any]:
    """``meta/info.json`` of a LeRobot dataset folder, checked for version, fps and features.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    DataError
        If it is not a folder, ``meta/info.json`` is missing or not JSON, the version is not
        v3.x, ``fps`` is not a number > 0 or ``features`` is not a mapping.
    """
    root = Path(path)
    if not root.exists():
        raise FileNotFoundError(f"{root}: no such folder")
    if not root.is_dir():
        raise DataError(f"{root}: a LeRobot dataset is a folder, got a file")
    info_path = root / _INFO
    if not info_path.is_file():
        raise DataError(f"{root}: missing {_INFO.as_posix()} (is this a LeRobot v3.0 dataset "
                        f"folder?)")
    try:
        info = json.loads(info_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DataError(f"{info_path}: not readable JSON ({error})") from None
    if not isinstance(info, dict):
        raise DataError(f"{info_path}: must hold a JSON object, got {type(info).__name__}")
    version = info.get("codebase_version")
    if version is not None and not str(version).startswith("v3."):
        raise DataError(f"{info_path}: 'codebase_version' is {show(version)}; only LeRobot "
                        "v3.x datasets are read (convert it with LeRobot's v2.1 -> v3.0 script)")
    fps = info.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) \
            or fps <= 0:
        raise DataError(f"{info_path}: 'fps' must be a number > 0, got {show(fps)}")
    if not isinstance(info.get("features"), dict):
        raise DataError(f"{info_path}: 'features' must be a mapping of column names, got "
                        f"{show(info.get('features'))}")
    return info


def _feature_names(info: dict[str, Any], key: str, info_path: Path) -> list[str]:
    """The value names of feature ``key``: ``names`` from info.json, or ``key[i]``."""
    features = info["features"]
    if key in _BOOKKEEPING or key not in features:
        usable = [k for k, f in features.items() if isinstance(f, dict)
                  and f.get("dtype") in _NUMERIC and k not in _BOOKKEEPING]
        raise DataError(f"{info_path}: no feature {key!r} to read joints from (numeric "
                        f"features: {usable})")
    feature = features[key]
    dtype = feature.get("dtype") if isinstance(feature, dict) else None
    if dtype not in _NUMERIC:
        raise DataError(f"{info_path}: feature {key!r} has dtype {show(dtype)}, not numbers")
    shape = feature.get("shape", [1])
    if not isinstance(shape, list) or len(shape) != 1 or not isinstance(shape[0], int) \
            or shape[0] < 1:
        raise DataError(f"{info_path}: feature {key!r} must have a 1-D 'shape', got {show(shape)}")
    width = shape[0]
    names = feature.get("names")
    if isinstance(names, dict) and len(names) == 1:          # v2-style {"motors": [...]}
        names = next(iter(names.values()))
    if names is None:
        return [key] if width == 1 else [f"{key}[{i}]" for i in range(width)]
    if not isinstance(names, list) or len(names) != width \
            or not all(isinstance(n, str) and n for n in names):
        raise DataError(f"{info_path}: feature {key!r} must name its {width} values, got "
                        f"names {show(names)}")
    return list(names)


def _info_units(info: dict[str, Any], keys: Sequence[str], info_path: Path) -> str | None:
    """A joint unit that info.json states for every feature in ``keys``, else None."""
    found = set()
    for key in keys:
        feature = info["features"][key]
        value = feature.get("unit", feature.get("units"))
        if value is None:
            return None
        words = value if isinstance(value, list) else [value]
        units = {_UNIT_WORDS.get(str(w).strip().lower()) for w in words}
        if None in units:
            raise DataError(f"{info_path}: feature {key!r} has unit(s) {show(value)}; expected "
                            f"one of {sorted(_UNIT_WORDS)}")
        found |= units
    if len(found) > 1:
        raise DataError(f"{info_path}: features {list(keys)} mix units {sorted(found)}; pass "
                        "'units' and pick joints of one unit")
    return found.pop() if found else None


# -- arguments ------------------------------------------------------------------------------
def _check_columns(columns: Any) -> list[str]:
    keys = [columns] if isinstance(columns, str) else columns
    if not isinstance(keys, (list, tuple)) or not keys or \
            not all(isinstance(k, str) and k.strip() for k in keys):
        raise ConfigError(f"'columns' must be a feature name or a non-empty list of them, got "
                          f"{show(columns)}")
    return [k.strip() for k in keys]


def _check_names(value: Any, name: str) -> list[str] | None:
    if value is None:
        return None
    names = value.split(",") if isinstance(value, str) else value
    if not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"'{name}' must be a list of names or a comma list, got {show(value)}")
    names = [n.strip() for n in names if n.strip()]
    if not names or len(set(names)) != len(names):
        raise ConfigError(f"'{name}' must name distinct columns, got {show(value)}")
    return names


def _check_units(units: Any) -> str | None:
    if units is not None and units not in LEROBOT_UNITS:
        raise ConfigError(f"'units' must be one of {LEROBOT_UNITS} or None, got {show(units)}")
    return units


def _is_gripper(name: str) -> bool:
    return "gripper" in name.lower()


def _select(names: list[str], joints: list[str] | None, gripper: Any, info_path: Path
            ) -> tuple[list[int], int | None, list[str]]:
    """Indices of the joint columns and of the gripper column in ``names``; names left out."""
    def index(name: str, what: str) -> int:
        if name not in names:
            raise DataError(f"{info_path}: no {what} column {name!r} in the chosen features "
                            f"(names: {names})")
        return names.index(name)

    if gripper is not None and gripper is not False and not isinstance(gripper, str):
        raise ConfigError(f"'gripper' must be a column name, False or None, got {show(gripper)}")
    chosen = [index(n, "joint") for n in joints] if joints is not None else None
    if isinstance(gripper, str):
        grip = index(gripper, "gripper")
    elif gripper is False:
        grip = None
    else:
        candidates = [k for k, n in enumerate(names) if _is_gripper(n)
                      and (chosen is None or k not in chosen)]
        if len(candidates) > 1:
            raise DataError(f"{info_path}: several gripper columns "
                            f"{[names[k] for k in candidates]}; pass gripper=NAME or False")
        grip = candidates[0] if candidates else None
    if chosen is None:
        chosen = [k for k, n in enumerate(names) if not _is_gripper(n) and k != grip]
    if grip is not None and grip in chosen:
        raise ConfigError(f"'gripper' column {names[grip]!r} is also one of the 'joints'")
    if not chosen:
        raise DataError(f"{info_path}: no joint columns among {names}")
    left_out = [n for k, n in enumerate(names) if k not in chosen and k != grip]
    return chosen, grip, left_out


# -- the frames -----------------------------------------------------------------------------
@dataclass
class _Frames:
    """Every frame of the dataset, one row each, with the file and row it came from."""

    episode: np.ndarray
    frame: np.ndarray
    timestamp: np.ndarray
    values: np.ndarray
    file_id: np.ndarray
    row: np.ndarray
    files: list[Path]

    def where(self, k: int) -> str:
        """``"FILE: episode e, row r (frame_index f)"`` for frame ``k``."""
        return (f"{self.files[self.file_id[k]]}: episode {int(self.episode[k])}, row "
                f"{int(self.row[k]) + 1} (frame_index {int(self.frame[k])})")


def _vector(table: Any, key: str, width: int, path: Path) -> np.ndarray:
    """Column ``key`` of ``table`` as float64 of shape (n, width)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    column = table.column(key).combine_chunks()
    if column.null_count:
        row = int(np.flatnonzero(np.asarray(column.is_null()))[0])
        raise DataError(f"{path}: row {row + 1}, column {key!r}: missing value (null)")
    if pa.types.is_list(column.type) or pa.types.is_large_list(column.type) \
            or pa.types.is_fixed_size_list(column.type):
        lengths = np.asarray(pc.list_value_length(column))
        if np.any(lengths != width):
            row = int(np.flatnonzero(lengths != width)[0])
            raise DataError(f"{path}: row {row + 1}, column {key!r} has {int(lengths[row])} "
                            f"values, meta/info.json says {width}")
        flat = column.flatten()
        if flat.null_count:
            row = int(np.flatnonzero(np.asarray(flat.is_null()))[0]) // width
            raise DataError(f"{path}: row {row + 1}, column {key!r}: missing value (null)")
        values = flat.to_numpy(zero_copy_only=False)
    elif width == 1:
        values = column.to_numpy(zero_copy_only=False)
    else:
        raise DataError(f"{path}: column {key!r} has type {column.type}, expected a list of "
                        f"{width} numbers")
    if values.dtype.kind not in "fiub":
        raise DataError(f"{path}: column {key!r} has type {column.type}, expected numbers")
    return values.astype(np.float64).reshape(-1, width)


def _read_file(path: Path, keys: Sequence[str], widths: Sequence[int]
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Episode, frame, timestamp and the feature values (n, sum(widths)) of one data file."""
    import pyarrow.parquet as pq

    try:
        present = pq.read_schema(path).names
    except OSError as error:
        raise DataError(f"{path}: not a readable Parquet file ({error})") from None
    for name in (*_INDEX_COLUMNS, *keys):
        if name not in present:
            raise DataError(f"{path}: missing column {name!r} (columns: {present})")
    table = pq.read_table(path, columns=[*_INDEX_COLUMNS, *keys])
    index = [_vector(table, name, 1, path)[:, 0] for name in _INDEX_COLUMNS]
    for name, values in zip(_INDEX_COLUMNS[:2], index[:2]):
        if np.any(values != np.round(values)):
            row = int(np.flatnonzero(values != np.round(values))[0])
            raise DataError(f"{path}: row {row + 1}, column {name!r}: {show(values[row])} is "
                            "not an integer")
    if not np.all(np.isfinite(index[2])):
        row = int(np.flatnonzero(~np.isfinite(index[2]))[0])
        raise DataError(f"{path}: row {row + 1}, column 'timestamp': {show(index[2][row])} is "
                        "not finite")
    values = np.hstack([_vector(table, k, w, path) for k, w in zip(keys, widths)])
    return index[0].astype(np.int64), index[1].astype(np.int64), index[2], values


def _read_frames(root: Path, keys: Sequence[str], widths: Sequence[int]) -> _Frames:
    files = sorted(root.glob(_DATA_GLOB))
    if not files:
        raise DataError(f"{root}: no data files {_DATA_GLOB}")
    parts = [_read_file(path, keys, widths) for path in files]
    sizes = [p[0].size for p in parts]
    return _Frames(
        episode=np.concatenate([p[0] for p in parts]), frame=np.concatenate([p[1] for p in parts]),
        timestamp=np.concatenate([p[2] for p in parts]), values=np.vstack([p[3] for p in parts]),
        file_id=np.repeat(np.arange(len(files)), sizes),
        row=np.concatenate([np.arange(n) for n in sizes]), files=files)


def _check_finite(frames: _Frames, order: np.ndarray, used: Sequence[int],
                  names: Sequence[str]) -> None:
    """The ``used`` value columns hold no NaN/inf (first bad one in episode order)."""
    bad = np.argwhere(~np.isfinite(frames.values[order][:, used]))
    if bad.size:
        k, column = order[bad[0][0]], used[int(bad[0][1])]
        raise DataError(f"{frames.where(k)}, column {names[column]!r}: value "
                        f"{show(frames.values[k, column])} is not finite")


def _check_episode(frames: _Frames, rows: np.ndarray, fps: float, tolerance_s: float) -> None:
    """Frames ``rows`` (one episode, ordered by frame_index) are contiguous and on time."""
    frame = frames.frame[rows]
    steps = np.diff(frame)
    if np.any(steps != 1):
        at = int(np.flatnonzero(steps != 1)[0])
        k = rows[at + 1]
        what = ("appears twice" if steps[at] == 0 else
                f"follows {int(frame[at])}: frame(s) {int(frame[at]) + 1}.."
                f"{int(frame[at + 1]) - 1} are missing")
        raise DataError(f"{frames.where(k)}: frame_index {int(frame[at + 1])} {what} (the frames "
                        "of an episode must be contiguous)")
    times = frames.timestamp[rows]
    expected = times[0] + (frame - frame[0]) / fps
    slack = tolerance_s + _FLOAT32_SLACK * np.abs(expected)
    off = np.abs(times - expected) > slack
    if np.any(off):
        at = int(np.flatnonzero(off)[0])
        raise DataError(f"{frames.where(rows[at])}: timestamp {float(times[at]):.6g} s, but "
                        f"frame_index / fps gives {float(expected[at]):.6g} s at fps {fps:g} "
                        f"(tolerance {tolerance_s:g} s): is 'fps' in meta/info.json right, or "
                        "were frames dropped?")


def _episodes(frames: _Frames, fps: float, tolerance_s: float) -> list[np.ndarray]:
    """Row indices of each episode in episode order, each ordered by frame_index."""
    order = np.lexsort((frames.frame, frames.episode))
    starts = np.flatnonzero(np.diff(frames.episode[order])) + 1
    groups = np.split(order, starts)
    for rows in groups:
        _check_episode(frames, rows, fps, tolerance_s)
    return groups


def _check_totals(info: dict[str, Any], groups: list[np.ndarray], frames: _Frames,
                  info_path: Path) -> None:
    episodes = [int(frames.episode[g[0]]) for g in groups]
    total = info.get("total_episodes")
    if isinstance(total, int) and total != len(episodes):
        missing = sorted(set(range(total)) - set(episodes))[:10]
        raise DataError(f"{info_path}: 'total_episodes' is {total}, but the data files hold "
                        f"{len(episodes)} episode(s)"
                        + (f"; missing episode_index {missing}" if missing else ""))
    frames_total = info.get("total_frames")
    if isinstance(frames_total, int) and frames_total != frames.frame.size:
        raise DataError(f"{info_path}: 'total_frames' is {frames_total}, but the data files "
                        f"hold {frames.frame.size} frames")


def _decide_units(units: str | None, info: dict[str, Any], keys: Sequence[str],
                  joints: np.ndarray, info_path: Path) -> tuple[str, str, str]:
    """``(units, units_source, units_evidence)`` for the joint values ``joints``."""
    if units is not None:
        return units, "argument", "units given by the caller"
    stated = _info_units(info, keys, info_path)
    if stated is not None:
        return stated, "info.json", f"meta/info.json states {stated!r}"
    peak = float(np.max(np.abs(joints))) if joints.size else 0.0
    if peak > 2 * math.pi:
        return "deg", "range", f"max |joint value| = {peak:.6g} > 2 pi, so degrees"
    return "rad", "range", f"max |joint value| = {peak:.6g} <= 2 pi, so radians"


# -- public loader --------------------------------------------------------------------------
def load_lerobot(path: str | os.PathLike, columns: str | Sequence[str] = "observation.state",
                 joints: Sequence[str] | str | None = None, units: str | None = None,
                 gripper: str | bool | None = None, *,
                 timestamp_tolerance_s: float = 1e-4) -> list[Trajectory]:
    """Load a LeRobot v3.0 dataset folder as one segment per episode.

    See the module documentation for the checks, the column, gripper and unit rules and the
    nominal time stamps.

    Parameters
    ----------
    path : path-like
        The dataset folder (with ``meta/info.json`` and ``data/chunk-*/file-*.parquet``).
    columns : str or sequence of str
        Feature(s) holding the joints, e.g. ``"observation.state"`` (the follower's measured
        joints, default) or ``"action"`` (the leader's commands).
    joints : sequence of str or comma-separated str, optional
        Joint columns by name, in this order (default: every name of ``columns`` that does not
        contain ``gripper``).
    units : {"deg", "rad"}, optional
        Unit of the joint values (default: from info.json, else inferred from the range).
    gripper : str or False, optional
        Gripper column (default: the one name containing ``gripper``, if any); ``False`` for
        none. Its values are kept as recorded, in their own unit.
    timestamp_tolerance_s : float
        Largest allowed difference between a ``timestamp`` and ``frame_index / fps``.

    Returns
    -------
    list of Trajectory
        One per episode, in ``episode_index`` order, ``q`` in radians of shape (T_e, d);
        metadata ``source``, ``format`` (``"lerobot"``), ``segment``, ``n_segments``,
        ``episode_index``, ``start_time_s`` and ``gap_before_s`` (nominal), ``fps``,
        ``units`` (of the file), ``units_source``, ``units_evidence``, ``columns``,
        ``joint_columns``, ``gripper_column``, ``gripper_unit``, ``left_out_columns``,
        ``data_files`` and ``first_row`` (1-based in the first of them).

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ConfigError
        An argument is invalid.
    DataError
        The folder or a file breaks one of the checks above.
    """
    root = Path(path)
    keys = _check_columns(columns)
    wanted = _check_names(joints, "joints")
    units = _check_units(units)
    tolerance = float(timestamp_tolerance_s) if not isinstance(timestamp_tolerance_s, bool) \
        and isinstance(timestamp_tolerance_s, (int, float)) else math.nan
    if not math.isfinite(tolerance) or tolerance < 0:
        raise ConfigError(f"'timestamp_tolerance_s' must be a finite number >= 0, got "
                          f"{show(timestamp_tolerance_s)}")
    info = read_lerobot_info(root)
    info_path = root / _INFO
    per_key = [_feature_names(info, k, info_path) for k in keys]
    names = [n for group in per_key for n in group]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise DataError(f"{info_path}: features {keys} share the name(s) {repeated}; read one "
                        "feature at a time")
    chosen, grip, left_out = _select(names, wanted, gripper, info_path)
    fps = float(info["fps"])
    frames = _read_frames(root, keys, [len(g) for g in per_key])
    groups = _episodes(frames, fps, tolerance)
    _check_totals(info, groups, frames, info_path)
    used = chosen + ([grip] if grip is not None else [])
    _check_finite(frames, np.concatenate(groups), used, names)
    source_units, units_source, evidence = _decide_units(
        units, info, keys, frames.values[:, chosen], info_path)
    scale = math.pi / 180.0 if source_units == "deg" else 1.0
    common = {"source": str(root), "format": "lerobot", "n_segments": len(groups), "fps": fps,
              "codebase_version": info.get("codebase_version"), "units": source_units,
              "units_source": units_source, "units_evidence": evidence, "columns": keys,
              "joint_columns": [names[k] for k in chosen],
              "gripper_column": None if grip is None else names[grip],
              "gripper_unit": None if grip is None else "as recorded (not converted)",
              "left_out_columns": left_out}
    segments, before = [], 0
    for k, rows in enumerate(groups):
        files = sorted({frames.files[i].relative_to(root).as_posix()
                        for i in np.unique(frames.file_id[rows])})
        metadata = {**common, "segment": k, "episode_index": int(frames.episode[rows[0]]),
                    "start_time_s": before / fps, "gap_before_s": 1.0 / fps if k else 0.0,
                    "data_files": files, "first_row": int(frames.row[rows[0]]) + 1}
        values = frames.values[rows]
        segments.append(Trajectory(values[:, chosen] * scale, 1.0 / fps,
                                   tuple(names[j] for j in chosen),
                                   None if grip is None else values[:, grip], metadata))
        before += rows.size
    return segments
