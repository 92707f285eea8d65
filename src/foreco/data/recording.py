"""Recordings: a user's data as a list of segments, each a :class:`Trajectory`.

A real teleoperation recording is not one stream: it is episodes (LeRobot), or runs of commands
between pauses (a joystick log sends nothing while the stick rests). foreco keeps it as a list
of segments, each with its own period and provenance in its metadata (``source``, ``segment``,
``n_segments``, ``start_time_s``, ``gap_before_s``), and every fit, split, experiment and replay
works inside segments, never across the join of two (a join is a jump no operator made).

Rules (docs/data.md says why):

* **Nothing is dropped silently.** Functions that use part of a recording return or raise a
  message that names the file, the segment and the reason.
* **Pauses** longer than ``max_gap_periods`` periods split a stream into segments (``pauses =
  "split"``, the default), or are filled with the held pose so the stream stays one segment
  (``pauses = "hold"``): the robot's stock behaviour while the operator sends nothing.
* **Resampling** happens only on request (``period_s``): joints interpolated linearly on each
  segment's own time stamps, the gripper held. Without it every segment keeps the recording's
  own period.
* **Splits** (alpha / beta) are by segment: the first segments (in time order) whose commands
  make up the ``alpha`` share train, the rest test. A recording of one segment (the built-in
  synthetic operators) is split inside it, as before.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from foreco.data._show import show
from foreco.data.resample import resample
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError, DataError

__all__ = ["as_segments", "check_same_period", "load_recording", "recording_summary",
           "describe_recording", "split_segments", "usable_segments", "PAUSE_RULES"]

#: what to do with a pause longer than ``max_gap_periods`` periods
PAUSE_RULES = ("split", "hold")


def as_segments(data: Any, name: str = "data") -> list[Trajectory]:
    """``data`` (a Trajectory or a sequence of them) as a non-empty list of segments."""
    if isinstance(data, Trajectory):
        return [data]
    if isinstance(data, (list, tuple)) and data and all(isinstance(s, Trajectory) for s in data):
        return list(data)
    raise DataError(f"'{name}' must be a Trajectory or a non-empty list of Trajectory "
                    f"segments, got {type(data).__name__}")


def check_same_period(segments: Sequence[Trajectory], name: str = "data") -> float:
    """The one period of every segment; a clear error when they differ."""
    periods = sorted({round(s.period_s, 12) for s in segments})
    if len(periods) != 1:
        raise DataError(f"'{name}': segments have different periods {periods} s; resample "
                        f"them to one (period_s / --period-ms)")
    return float(segments[0].period_s)


def _fill_pauses(segments: list[Trajectory]) -> list[Trajectory]:
    """One segment: each pause becomes held copies of the pose before it (the stock robot)."""
    period = check_same_period(segments)
    parts_q, parts_g = [], []
    has_gripper = all(s.gripper is not None for s in segments)
    filled = 0
    for k, seg in enumerate(segments):
        if k:
            gap = float(seg.metadata.get("gap_before_s", period))
            n_held = max(int(round(gap / period)) - 1, 0)
            filled += n_held
            parts_q.append(np.repeat(segments[k - 1].q[-1:], n_held, axis=0))
            if has_gripper:
                parts_g.append(np.repeat(segments[k - 1].gripper[-1:], n_held))
        parts_q.append(seg.q)
        if has_gripper:
            parts_g.append(seg.gripper)
    first = segments[0]
    metadata = {**first.metadata, "segment": 0, "n_segments": 1, "pauses": "hold",
                "pauses_filled": len(segments) - 1, "held_commands_added": filled}
    return [Trajectory(np.vstack(parts_q), period, first.joint_names,
                       np.concatenate(parts_g) if has_gripper else None, metadata)]


def load_recording(path: str | os.PathLike, *, period_s: float | None = None,
                   pauses: str = "split", array_period_s: float | None = None,
                   **loader_kwargs: Any) -> list[Trajectory]:
    """Load any supported file or folder as a list of segments.

    Parameters
    ----------
    path : path-like
        A trajectory file (see :func:`~foreco.data.load_trajectory`) or a LeRobot v3.0 dataset
        folder (see :func:`~foreco.data.load_lerobot`).
    period_s : float, optional
        Resample every segment to this period (explicit; the default keeps the data's own).
        A ``.npy`` file, which holds no time stamps, is read at this period (nothing to
        resample then).
    pauses : {"split", "hold"}
        Pauses longer than ``max_gap_periods`` periods split the recording (default) or are
        filled with the held pose, giving one segment. A LeRobot folder's episodes are
        separate recordings, not pauses: ``"hold"`` is refused there.
    array_period_s : float, optional
        The period of a ``.npy`` file (default ``period_s``), for a caller that resamples
        later itself; ignored for files that carry their own time stamps or period.
    **loader_kwargs
        Passed to the loader (``max_gap_periods``, ``joint_columns``, ...).

    Returns
    -------
    list of Trajectory
        Every command of the file, in time order, in one or more segments.
    """
    from foreco.data.loaders import load_trajectory

    if pauses not in PAUSE_RULES:
        raise ConfigError(f"'pauses' must be one of {PAUSE_RULES}, got {show(pauses)}")
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    if path.is_dir():
        from foreco.data.lerobot import load_lerobot

        if pauses == "hold":
            raise ConfigError(f"{path}: pauses='hold' fills the pauses of one stream, but the "
                              "episodes of a LeRobot dataset are separate recordings with no "
                              "pause between them; keep them as segments (pauses='split')")
        loaded: Any = load_lerobot(path, **loader_kwargs)
    else:
        kwargs = dict(loader_kwargs)
        if path.suffix.lower() in (".csv", ".parquet", ".pq") and "split_gaps" not in kwargs \
                and not _niryo(path, kwargs):
            kwargs["split_gaps"] = True
        given = period_s if array_period_s is None else array_period_s
        if path.suffix == ".npy" and given is not None and "period_s" not in kwargs:
            kwargs["period_s"] = given          # no time stamps: the period is the caller's
        loaded = load_trajectory(path, **kwargs)
    segments = as_segments(loaded, str(path))
    if period_s is not None:
        segments = [resample(s, period_s) for s in segments]
    if pauses == "hold" and len(segments) > 1:
        segments = _fill_pauses(segments)
    return segments


def _niryo(path: Path, kwargs: dict[str, Any]) -> bool:
    from foreco.data.loaders import _CSV_ONLY_ARGS, _is_niryo_log

    return path.suffix.lower() == ".csv" and not _CSV_ONLY_ARGS & set(kwargs) \
        and _is_niryo_log(path)


def usable_segments(segments: Sequence[Trajectory], min_len: int, purpose: str
                    ) -> tuple[list[Trajectory], str]:
    """The segments with at least ``min_len`` commands, and a message naming the others.

    Returns
    -------
    kept : list of Trajectory
    note : str
        Empty when every segment is kept; otherwise how many segments and commands are left
        out of ``purpose`` and why (shown to the user, never swallowed).
    """
    kept = [s for s in segments if len(s) >= min_len]
    left = [s for s in segments if len(s) < min_len]
    if not left:
        return kept, ""
    names = ", ".join(str(s.metadata.get("segment", "?")) for s in left[:10])
    more = f" (and {len(left) - 10} more)" if len(left) > 10 else ""
    note = (f"{purpose}: {len(left)} of {len(segments)} segment(s) "
            f"({sum(len(s) for s in left)} commands) are shorter than {min_len} commands and "
            f"are left out: segment(s) {names}{more}")
    return kept, note


def split_segments(segments: Sequence[Trajectory], alpha: float
                   ) -> tuple[list[Trajectory], list[Trajectory]]:
    """Split a recording by segment: the first ``alpha`` share of commands trains.

    Whole segments go to one side: the cut falls at the segment boundary closest to the
    ``alpha`` share of commands, keeping at least one segment on each side. A recording of a
    single segment is split inside it (``Trajectory.split``).
    """
    if isinstance(alpha, bool) or not 0.0 < float(alpha) < 1.0:
        raise ConfigError(f"'alpha' must be in (0, 1), got {show(alpha)}")
    segments = as_segments(list(segments) if not isinstance(segments, Trajectory) else segments)
    if len(segments) == 1:
        train, test = segments[0].split(float(alpha))
        return [train], [test]
    sizes = np.cumsum([len(s) for s in segments])
    target = float(alpha) * sizes[-1]
    cut = int(np.argmin(np.abs(sizes[:-1] - target))) + 1       # segments [0, cut) train
    return list(segments[:cut]), list(segments[cut:])


def recording_summary(segments: Sequence[Trajectory]) -> dict[str, Any]:
    """Counts and durations of a recording (``span_s`` includes its pauses)."""
    segments = as_segments(list(segments))
    period = segments[0].period_s
    starts = [s.metadata.get("start_time_s") for s in segments]
    motion = float(sum(s.duration_s for s in segments))
    if all(isinstance(t, (int, float)) for t in starts):
        span = float(starts[-1] - starts[0] + segments[-1].duration_s)
    else:
        span = motion
    lengths = np.array([len(s) for s in segments])
    return {"n_segments": len(segments), "n_commands": int(lengths.sum()),
            "period_s": float(period), "motion_s": motion, "span_s": max(span, motion),
            "shortest_segment": int(lengths.min()), "longest_segment": int(lengths.max()),
            "source": str(segments[0].metadata.get("source", ""))}


def describe_recording(segments: Sequence[Trajectory]) -> str:
    """One line: ``55 segments, 13,331 commands at 66.7 ms, 885.0 s of motion``."""
    s = recording_summary(segments)
    text = (f"{s['n_segments']} segment{'s' if s['n_segments'] != 1 else ''}, "
            f"{s['n_commands']:,} commands at {s['period_s'] * 1e3:.4g} ms, "
            f"{s['motion_s']:.1f} s of motion")
    if not math.isclose(s["span_s"], s["motion_s"], rel_tol=1e-6):
        text += f" over {s['span_s']:.1f} s"
    return text + "".join(f"; {note}" for note in loading_notes(segments))


def loading_notes(segments: Sequence[Trajectory]) -> list[str]:
    """What loading did to the recording that its user should know: segments resampled on
    their time stamps, units inferred from the values' range."""
    notes = []
    resampled = [s for s in segments if s.metadata.get("resampled_on_stamps")]
    if resampled:
        rows = sum(int(s.metadata.get("n_source_rows", len(s))) for s in resampled)
        off = sum(int(s.metadata.get("off_grid_intervals", 0)) for s in resampled)
        notes.append(f"{len(resampled)} of {len(segments)} segment(s) resampled on their time "
                     f"stamps ({off} intervals off the period's grid; {rows:,} rows -> "
                     f"{sum(len(s) for s in resampled):,} commands)")
    inferred = {s.metadata.get("units") for s in segments
                if s.metadata.get("units_source") == "range"}
    if inferred:
        notes.append(f"units {', '.join(sorted(map(str, inferred)))} inferred from the values' "
                     f"range (give them explicitly if that is wrong)")
    return notes
