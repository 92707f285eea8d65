"""Resampling onto a uniform time grid: linear interpolation of joints, gripper held."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from foreco.data._show import positive_number, show
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError, DataError

__all__ = ["resample", "resample_times", "uniform_grid"]


def _check_period(period_s: Any) -> float:
    return positive_number(period_s, "period_s")


def uniform_grid(start_s: float, stop_s: float, period_s: float,
                 include_end: bool = False) -> np.ndarray:
    """Times ``start_s + k * period_s`` that do not pass ``stop_s`` (1e-9 periods of slack).

    With ``include_end`` the grid goes on to the first time at or after ``stop_s`` instead, so
    a sample taken at ``stop_s`` is not cut off.

    Returns
    -------
    ndarray of shape (n,)
        At least one time (``start_s``).
    """
    period = _check_period(period_s)
    steps = (stop_s - start_s) / period
    count = int(math.ceil(steps - 1e-9) if include_end else math.floor(steps + 1e-9)) + 1
    return start_s + np.arange(max(count, 1)) * period


def resample_times(times_s: np.ndarray, q: np.ndarray, period_s: float,
                   gripper: np.ndarray | None = None, include_end: bool = False
                   ) -> tuple[np.ndarray, np.ndarray | None]:
    """Resample samples taken at increasing ``times_s`` to a uniform grid from ``times_s[0]``.

    Parameters
    ----------
    times_s : ndarray of shape (T,)
        Strictly increasing sample times (s).
    q : ndarray of shape (T, d)
        Joint values, linearly interpolated.
    period_s : float
        Grid step (s).
    gripper : ndarray of shape (T,), optional
        Gripper state, held from the last sample at or before each grid time.
    include_end : bool
        End the grid at the first grid time at or after the last sample (which then holds the
        last sample's values) instead of the last one at or before it, so the last sample is
        never cut off.

    Returns
    -------
    q : ndarray of shape (n, d)
    gripper : ndarray of shape (n,) or None
    """
    times = np.asarray(times_s, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if times.ndim != 1 or q.ndim != 2 or q.shape[0] != times.shape[0] or times.size == 0:
        raise DataError(f"'times_s' of shape {times.shape} does not match 'q' of shape {q.shape}")
    if times.size > 1 and not np.all(np.diff(times) > 0):
        row = int(np.flatnonzero(np.diff(times) <= 0)[0]) + 1
        raise DataError(f"'times_s' must be strictly increasing; row {row} is at "
                        f"{show(times[row])} after {show(times[row - 1])}")
    grid = uniform_grid(float(times[0]), float(times[-1]), period_s, include_end)
    out = np.empty((grid.size, q.shape[1]))
    for j in range(q.shape[1]):
        out[:, j] = np.interp(grid, times, q[:, j])
    held = None
    if gripper is not None:
        gripper = np.asarray(gripper, dtype=np.float64)
        index = np.searchsorted(times, grid + 1e-9 * _check_period(period_s), side="right") - 1
        held = gripper[np.clip(index, 0, times.size - 1)]
    return out, held


def resample(traj: Trajectory, period_s: float) -> Trajectory:
    """The same motion sampled every ``period_s`` seconds.

    Joints are interpolated linearly between the original samples; the gripper keeps the value
    of the last original sample at or before each new sample. The new stream starts at the
    first sample and ends at or before the last one.

    Parameters
    ----------
    traj : Trajectory
    period_s : float
        New period (s).

    Returns
    -------
    Trajectory
        With metadata ``resampled_from_period_s`` added.
    """
    if not isinstance(traj, Trajectory):
        raise DataError(f"'traj' must be a Trajectory, got {type(traj).__name__}")
    period = _check_period(period_s)
    q, gripper = resample_times(traj.times_s, traj.q, period, traj.gripper)
    metadata = {**traj.metadata, "resampled_from_period_s": traj.period_s}
    return Trajectory(q, period, traj.joint_names, gripper, metadata)
