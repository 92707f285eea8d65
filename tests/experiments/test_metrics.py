"""Trajectory metrics against hand-computed values."""

from __future__ import annotations

import numpy as np

from foreco.experiments.accuracy import window_rmse
from foreco.experiments.metrics import joint_rmse_rad, longest_run, max_deviation_mm, rmse_mm


def test_rmse_and_max_deviation_in_mm():
    ideal = np.zeros((4, 3))
    executed = np.array([[0.003, 0.004, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0.01]])  # 5 mm, 10 mm
    assert np.isclose(rmse_mm(ideal, executed), np.sqrt((25 + 100) / 4))
    assert np.isclose(max_deviation_mm(ideal, executed), 10.0)


def test_joint_rmse_and_longest_run():
    assert np.isclose(joint_rmse_rad(np.zeros((2, 2)), np.array([[1.0, 0], [0, 1.0]])), np.sqrt(0.5))
    assert longest_run(np.array([0, 1, 1, 0, 1, 1, 1, 0], bool)) == 3
    assert longest_run(np.zeros(5, bool)) == 0


def test_window_rmse_is_cumulative_over_the_window():
    pred = np.zeros((2, 3, 1))
    truth = np.array([[[1.0], [2.0], [3.0]], [[1.0], [0.0], [3.0]]])
    per_step = np.array([1.0, 2.0, 9.0])  # mean over origins of squared errors
    expected = np.sqrt(np.cumsum(per_step) / np.arange(1, 4))
    np.testing.assert_allclose(window_rmse(pred, truth), expected)
