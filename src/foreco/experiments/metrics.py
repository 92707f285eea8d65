"""Trajectory metrics: end-effector RMSE and max deviation (mm), joint RMSE, miss runs, and
the arm error through the servo model (:func:`arm_error`)."""

from __future__ import annotations

from typing import Any, Iterable

import numpy as np


def position_errors_m(ideal_xyz: np.ndarray, executed_xyz: np.ndarray) -> np.ndarray:
    """Euclidean distance per pose, ndarray of shape (T,), metres."""
    return np.linalg.norm(np.asarray(executed_xyz) - np.asarray(ideal_xyz), axis=-1)


def rmse_mm(ideal_xyz: np.ndarray, executed_xyz: np.ndarray) -> float:
    """Root mean squared end-effector distance over the trajectory, in millimetres."""
    errors = position_errors_m(ideal_xyz, executed_xyz)
    return float(np.sqrt(np.mean(errors ** 2)) * 1e3)


def max_deviation_mm(ideal_xyz: np.ndarray, executed_xyz: np.ndarray) -> float:
    """Largest end-effector distance, in millimetres."""
    return float(np.max(position_errors_m(ideal_xyz, executed_xyz)) * 1e3)


def joint_rmse_rad(ideal_q: np.ndarray, executed_q: np.ndarray) -> float:
    """Root mean squared joint error over all joints and commands, in radians."""
    return float(np.sqrt(np.mean((np.asarray(executed_q) - np.asarray(ideal_q)) ** 2)))


def longest_run(mask: np.ndarray) -> int:
    """Length of the longest run of True values."""
    padded = np.concatenate([[0], np.asarray(mask, dtype=np.int8), [0]])
    edges = np.flatnonzero(np.diff(padded))
    return int((edges[1::2] - edges[::2]).max()) if edges.size else 0


def arm_error(parts: Iterable[tuple[Any, np.ndarray, int]],
              clip: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, float]:
    """The arm-error columns of one run (:data:`foreco.robot.arm.ARM_COLUMNS`).

    Parameters
    ----------
    parts : iterable of (ReferenceArm, ndarray of shape (n, d), int)
        Each part of the run (a segment): the arm following its sent stream, the commands
        executed there and the slot of the sent stream where they start. The RMSE pools
        every part's slots; the maxima are over all of them.
    clip : (lower, upper), optional
        Joint position limits the arm executes a differing command clipped into.

    Returns
    -------
    dict
        ``arm_rmse_mm``, ``arm_max_dev_mm`` (the servo-driven arm's end effector against the
        one following the sent commands, mm), ``arm_peak_accel`` (rad/s^2, the executed
        arm's joints) and ``command_peak_accel`` (rad/s^2, the executed commands').
    """
    from foreco.robot.arm import arm_metrics, pool_arm_metrics

    return pool_arm_metrics(arm_metrics(reference, executed, offset, clip=clip)
                            for reference, executed, offset in parts).columns()
