"""Trajectory metrics: end-effector RMSE and max deviation (mm), joint RMSE, miss runs."""

from __future__ import annotations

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
