"""How an operator moves: statistics that compare a recording with the synthetic operators.

Every statistic is computed inside segments (finite differences never cross a join) at the
recording's own period, so compare recordings at one period (:func:`operator_statistics`
takes ``period_s`` to resample first). A command step is *moving* when some joint moves faster
than ``still_speed`` rad/s; a joint *moves* in a step when its own speed is above it.

Statistics (all per recording, joints pooled unless said otherwise)

* ``step_rad_per_150ms``: median displacement of a moving joint over 0.15 s (the jog interval
  of a Niryo One joystick), from its speed: what "jogs at 0.04 rad / 0.15 s" means.
* ``speed_p50`` / ``speed_p99``: speed of moving joints, rad/s.
* ``accel_p99`` / ``accel_max``: joint acceleration, rad/s^2, over all steps.
* ``moving_share``: share of command steps that move.
* ``multi_joint_share``: among moving steps, the share where two or more joints move.
* ``pause_*``: still runs inside segments lasting at least ``min_pause_s`` (count per minute
  of recording, median and p90 length in s), and the gaps between segments.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from foreco.data.recording import as_segments, check_same_period
from foreco.data.resample import resample
from foreco.data.trajectory import Trajectory

__all__ = ["operator_statistics", "STATISTIC_NAMES"]

STATISTIC_NAMES = ("step_rad_per_150ms", "speed_p50", "speed_p99", "accel_p99", "accel_max",
                   "moving_share", "multi_joint_share", "pauses_per_min", "pause_p50_s",
                   "pause_p90_s", "segment_gap_p50_s")


def _still_runs(moving: np.ndarray) -> np.ndarray:
    """Lengths (in steps) of the runs of False in ``moving``."""
    padded = np.concatenate(([True], moving, [True]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    starts, stops = edges[0::2], edges[1::2]
    return stops - starts


def operator_statistics(data: Trajectory | Sequence[Trajectory], *,
                        period_s: float | None = None, still_speed: float = 0.02,
                        min_pause_s: float = 0.3) -> dict[str, Any]:
    """Movement statistics of a recording (see the module docstring).

    Parameters
    ----------
    data : Trajectory or list of Trajectory
    period_s : float, optional
        Resample every segment to this period first (to compare recordings at one period).
    still_speed : float
        Joint speed (rad/s) below which a joint counts as still.
    min_pause_s : float
        Shortest still run counted as a pause.

    Returns
    -------
    dict
        The statistics named in :data:`STATISTIC_NAMES`, plus ``period_s``, ``n_segments``
        and ``n_commands``.
    """
    segments = as_segments(data)
    if period_s is not None:
        segments = [resample(s, period_s) for s in segments]
    period = check_same_period(segments)
    speeds, accels, moving_steps, multi_steps, pauses = [], [], 0, 0, []
    n_steps = 0
    for seg in segments:
        if len(seg) < 3:
            continue
        speed = np.abs(np.diff(seg.q, axis=0)) / period             # (T-1, d)
        accels.append(np.abs(np.diff(seg.q, 2, axis=0)).ravel() / period ** 2)
        joint_moves = speed > still_speed
        moving = joint_moves.any(axis=1)
        n_steps += moving.size
        moving_steps += int(moving.sum())
        multi_steps += int((joint_moves.sum(axis=1) >= 2).sum())
        speeds.append(speed[joint_moves])
        runs = _still_runs(moving) * period
        pauses.append(runs[runs >= min_pause_s])
    speed_all = np.concatenate(speeds) if speeds else np.zeros(0)
    accel_all = np.concatenate(accels) if accels else np.zeros(0)
    pause_all = np.concatenate(pauses) if pauses else np.zeros(0)
    gaps = np.array([float(s.metadata.get("gap_before_s", 0.0)) for s in segments[1:]])
    minutes = n_steps * period / 60.0

    def pct(values: np.ndarray, q: float) -> float:
        return float(np.percentile(values, q)) if values.size else float("nan")

    return {
        "period_s": period, "n_segments": len(segments),
        "n_commands": int(sum(len(s) for s in segments)),
        "step_rad_per_150ms": pct(speed_all, 50) * 0.15,
        "speed_p50": pct(speed_all, 50), "speed_p99": pct(speed_all, 99),
        "accel_p99": pct(accel_all, 99),
        "accel_max": float(accel_all.max()) if accel_all.size else float("nan"),
        "moving_share": moving_steps / n_steps if n_steps else float("nan"),
        "multi_joint_share": multi_steps / moving_steps if moving_steps else float("nan"),
        "pauses_per_min": pause_all.size / minutes if minutes else float("nan"),
        "pause_p50_s": pct(pause_all, 50), "pause_p90_s": pct(pause_all, 90),
        "segment_gap_p50_s": pct(gaps, 50),
    }
