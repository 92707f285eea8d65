"""Time stamps of a segment: the grid rule and the record of gaps (shared by the loaders).

The grid rule
-------------
A segment's commands are kept as they are, one per period, when its stamps lie on a uniform
grid: every interval between consecutive stamps within ``grid_tolerance`` periods of the
period. Otherwise the segment is resampled **on its real stamps** to the period (joints
linear, gripper held, :func:`~foreco.data.resample.resample_times` with ``include_end``: the grid
runs from the first stamp to the first grid time at or after the last one, so the segment's
last command is kept), and its metadata say so: ``resampled_on_stamps = True``,
``off_grid_intervals`` (how many intervals were off the grid) and ``n_source_rows``. A
segment on the grid gets ``off_grid_intervals = 0`` and keeps its commands. Timestamps are
thus never rewritten to a uniform grid they were not on.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from foreco.data._show import show
from foreco.data.resample import resample_times
from foreco.errors import ConfigError

#: intervals within this share of a period are "on the grid" for files with a time column
EXACT_GRID_TOLERANCE = 1e-6
#: ... and for Niryo One lab logs, stamped by the sender's clock when each command leaves
NIRYO_GRID_TOLERANCE = 0.25


def check_grid_tolerance(value: Any) -> float:
    """``value`` as a float in [0, 1), or a ConfigError naming ``grid_tolerance``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if isinstance(value, bool) or not 0.0 <= number < 1.0:
        raise ConfigError(f"'grid_tolerance' must be a number in [0, 1), got {show(value)}")
    return number


def off_grid(intervals: np.ndarray, period: float, tolerance: float) -> int:
    """How many ``intervals`` are more than ``tolerance`` periods away from ``period``."""
    return int(np.count_nonzero(np.abs(intervals - period) > tolerance * period))


def on_stamps(times: np.ndarray, q: np.ndarray, gripper: np.ndarray | None, period: float,
              tolerance: float, data_period: float | None = None
              ) -> tuple[np.ndarray, np.ndarray | None, dict[str, Any]]:
    """The grid rule on one segment sampled at ``times`` (s, increasing).

    Parameters
    ----------
    times : ndarray of shape (T,)
    q : ndarray of shape (T, d)
    gripper : ndarray of shape (T,) or None
    period : float
        Period of the result (s).
    tolerance : float
        Share of the data's period an interval may be off and still count as on the grid.
    data_period : float, optional
        The data's own period (default ``period``); when ``period`` differs, the segment is
        resampled whether or not it is on the grid.

    Returns
    -------
    q, gripper
        Kept, or resampled on ``times``.
    info : dict
        ``off_grid_intervals`` and ``grid_tolerance``; plus ``resampled_on_stamps`` and
        ``n_source_rows`` when resampled.
    """
    data_period = period if data_period is None else data_period
    count = off_grid(np.diff(times), data_period, tolerance)
    info: dict[str, Any] = {"off_grid_intervals": count, "grid_tolerance": tolerance}
    if count or not math.isclose(period, data_period, rel_tol=1e-12):
        q, gripper = resample_times(times, q, period, gripper, include_end=True)
        info.update(resampled_on_stamps=True, n_source_rows=int(times.size))
    return q, gripper, info


def gap_record(intervals: np.ndarray, after_gap: np.ndarray, first_row: int = 0
               ) -> dict[str, Any]:
    """Metadata of the gaps a stream bridges: ``gaps``, ``longest_gap_s``, ``total_gap_s``, ...

    ``after_gap`` holds the 0-based rows (of the stream) that follow a gap; ``gap_rows`` gives
    them 1-based in the file (``first_row`` is the stream's first row in the file, 0-based).
    """
    gaps = intervals[after_gap - 1]
    record: dict[str, Any] = {"gaps": int(gaps.size), "longest_gap_s": float(gaps.max(initial=0.0)),
                              "total_gap_s": float(gaps.sum()),
                              "gap_rows": [int(r) + 1 + first_row for r in after_gap]}
    if gaps.size:
        record["gaps_interpolated"] = True
    return record
