"""Resampling onto a uniform grid."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.data import Trajectory, resample
from foreco.data.resample import resample_times, uniform_grid
from foreco.errors import ConfigError, DataError


def test_resample_finer_is_linear_and_holds_gripper():
    q = np.array([[0.0, 1.0], [1.0, 3.0], [2.0, 2.0]])
    traj = Trajectory(q, 0.1, gripper=[0.0, 1.0, 0.0], metadata={"k": 1})
    fine = resample(traj, 0.025)
    assert len(fine) == 9 and fine.period_s == 0.025
    np.testing.assert_allclose(fine.q[:, 0], np.arange(9) * 0.25, atol=1e-12)
    np.testing.assert_allclose(fine.q[:, 1], [1, 1.5, 2, 2.5, 3, 2.75, 2.5, 2.25, 2], atol=1e-12)
    np.testing.assert_array_equal(fine.gripper, [0, 0, 0, 0, 1, 1, 1, 1, 0])
    assert fine.metadata["resampled_from_period_s"] == 0.1 and fine.metadata["k"] == 1


def test_resample_coarser_and_identity():
    rng = np.random.default_rng(0)
    traj = Trajectory(rng.normal(size=(101, 3)), 0.02)
    coarse = resample(traj, 0.1)
    assert len(coarse) == 21
    np.testing.assert_allclose(coarse.q, traj.q[::5], atol=1e-12)
    np.testing.assert_allclose(resample(traj, 0.02).q, traj.q, atol=1e-12)


def test_resample_rejections():
    traj = Trajectory(np.zeros((3, 1)), 0.1)
    with pytest.raises(ConfigError, match="'period_s'.*-1"):
        resample(traj, -1)
    with pytest.raises(DataError, match="'traj' must be a Trajectory"):
        resample(np.zeros((3, 1)), 0.1)
    with pytest.raises(DataError, match="row 2"):
        resample_times(np.array([0.0, 0.2, 0.1]), np.zeros((3, 1)), 0.1)


def test_uniform_grid_includes_the_end():
    np.testing.assert_allclose(uniform_grid(0.0, 0.3, 0.1), [0.0, 0.1, 0.2, 0.3])
    assert uniform_grid(1.0, 1.0, 0.1).tolist() == [1.0]
