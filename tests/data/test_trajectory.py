"""The Trajectory type: immutability, validation, slicing and splits."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.data import Trajectory, as_trajectory_array
from foreco.errors import DataError


def make(n: int = 10, d: int = 3) -> Trajectory:
    q = np.arange(n * d, dtype=float).reshape(n, d) / 100
    return Trajectory(q, 0.02, gripper=np.arange(n) % 2, metadata={"source": "test"})


def test_fields_are_read_only_copies():
    q = np.zeros((4, 2))
    traj = Trajectory(q, 0.02)
    q[0, 0] = 9.0  # the caller's array is copied
    assert traj.q[0, 0] == 0.0
    with pytest.raises(ValueError):
        traj.q[0, 0] = 1.0
    with pytest.raises(AttributeError):
        traj.period_s = 0.01  # type: ignore[misc]
    with pytest.raises(TypeError):
        traj.metadata["x"] = 1  # type: ignore[index]


def test_defaults_and_properties():
    traj = make()
    assert traj.joint_names == ("joint_1", "joint_2", "joint_3")
    assert len(traj) == 10 and traj.n_joints == 3
    assert np.isclose(traj.duration_s, 0.2)
    np.testing.assert_allclose(traj.times_s, np.arange(10) * 0.02)


def test_slicing_split_and_window_keep_everything_aligned():
    traj = make(100)
    part = traj[10:20]
    np.testing.assert_array_equal(part.q, traj.q[10:20])
    np.testing.assert_array_equal(part.gripper, traj.gripper[10:20])
    assert part.metadata["source"] == "test" and part.period_s == 0.02
    train, test = traj.split(0.8)
    assert (len(train), len(test)) == (80, 20)
    np.testing.assert_array_equal(np.vstack([train.q, test.q]), traj.q)
    assert len(traj.window(0.1, 0.2)) == 10
    assert traj.with_metadata(seed=3).metadata == {"source": "test", "seed": 3}
    with pytest.raises(ValueError, match="alpha"):
        traj.split(1.0)
    with pytest.raises(ValueError, match="step"):
        traj[::2]
    with pytest.raises(TypeError):
        traj[3]  # type: ignore[index]


@pytest.mark.parametrize("kwargs, match", [
    ({"q": np.zeros(5), "period_s": 0.02}, "2-D"),
    ({"q": np.array([[0.0, np.inf]]), "period_s": 0.02}, r"non-finite value at index \(0, 1\)"),
    ({"q": np.zeros((3, 2)), "period_s": 0.0}, "period_s"),
    ({"q": np.zeros((3, 2)), "period_s": 0.02, "joint_names": ("a",)}, "joint_names"),
    ({"q": np.zeros((3, 2)), "period_s": 0.02, "gripper": np.zeros(4)}, "gripper"),
])
def test_invalid_trajectories_are_rejected(kwargs, match):
    with pytest.raises(DataError, match=match):
        Trajectory(**kwargs)


def test_as_trajectory_array():
    traj = make()
    np.testing.assert_array_equal(as_trajectory_array(traj), traj.q)
    with pytest.raises(DataError, match="'y' must have shape"):
        as_trajectory_array(np.zeros(3))
    with pytest.raises(DataError, match="at least 20 rows"):
        as_trajectory_array(np.zeros((3, 2)), min_rows=20)
