"""JointMap: a recording's columns -> a URDF's joints (names, sign, scale, zero offset)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from foreco.data import Trajectory
from foreco.errors import ConfigError, DataError
from foreco.robot import JointMap, Robot, load_robot

MAP = JointMap(("a.pos", "b.pos"), ("j1", "j2"), sign=(1, -1), offset_rad=(0.0, 0.5),
               scale=(1.0, 2.0))


def test_apply_is_sign_scale_offset_and_invert_undoes_it():
    q = np.array([[0.1, 0.2], [-0.3, 0.4]])
    np.testing.assert_allclose(MAP.apply(q), [[0.1, 0.1], [-0.3, -0.3]], atol=1e-15)
    np.testing.assert_allclose(MAP.invert(MAP.apply(q)), q, atol=1e-15)
    np.testing.assert_array_equal(MAP.gain, [1.0, -2.0])
    assert MAP.apply(q[0]).shape == (2,)
    assert "b.pos -> j2: -2.000 q + 28.648 deg" in MAP.describe()


def test_defaults_are_the_identity():
    m = JointMap(("x", "y"), ("x", "y"))
    assert (m.sign, m.scale, m.offset_rad) == ((1.0, 1.0), (1.0, 1.0), (0.0, 0.0))
    q = np.random.default_rng(0).normal(size=(4, 2))
    np.testing.assert_array_equal(m.apply(q), q)
    assert JointMap.identity(("x", "y")).urdf_joints == ("x", "y")


def test_apply_to_a_trajectory_picks_columns_by_name_and_says_what_it_left_out():
    traj = Trajectory(np.array([[9.0, 0.2, 0.1], [9.0, 0.4, 0.3]]), 0.05,
                      ("gripper_aux", "b", "a"), metadata={"source": "x"})
    mapped = MAP.apply(traj)          # "a.pos"/"b.pos" match "a"/"b" without the suffix
    assert isinstance(mapped, Trajectory) and mapped.joint_names == ("j1", "j2")
    np.testing.assert_allclose(mapped.q, [[0.1, 0.1], [0.3, -0.3]], atol=1e-15)
    assert mapped.period_s == 0.05 and mapped.metadata["source"] == "x"
    assert mapped.metadata["joint_map"]["left_out"] == ["gripper_aux"]


def test_missing_columns_and_double_application_are_named():
    traj = Trajectory(np.zeros((3, 2)), 0.05, ("a.pos", "c.pos"))
    with pytest.raises(DataError, match=r"needs columns \['b.pos'\], which the data lacks; it has "
                                        r"\['a.pos', 'c.pos'\]"):
        MAP.apply(traj)
    twice = Trajectory(np.zeros((3, 2)), 0.05, ("j1", "j2"))
    with pytest.raises(DataError, match="was the map applied twice"):
        MAP.apply(twice)
    with pytest.raises(DataError, match=r"shape \(T, 2\) or \(2,\)"):
        MAP.apply(np.zeros((3, 3)))


@pytest.mark.parametrize("kwargs, match", [
    ({"names": ("a",), "urdf_joints": ("j1", "j2")}, "'names' has 1 columns but 'urdf_joints' has 2"),
    ({"names": ("a", "a"), "urdf_joints": ("j1", "j2")}, r"'names' names \['a'\] more than once"),
    ({"names": "ab", "urdf_joints": ("j1", "j2")}, "'names' must be a sequence of names"),
    ({"names": ("a", "b"), "urdf_joints": ("j1", "j2"), "sign": (1, 0.5)}, "'sign' must be"),
    ({"names": ("a", "b"), "urdf_joints": ("j1", "j2"), "scale": (1, 0)}, "'scale' must be > 0"),
    ({"names": ("a", "b"), "urdf_joints": ("j1", "j2"), "offset_rad": (0, math.inf)},
     "'offset_rad' must be 1 or 2 finite numbers"),
])
def test_bad_maps_name_the_field(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        JointMap(**kwargs)


def test_a_robot_accepts_only_a_map_onto_its_own_joints(niryo):
    names = niryo.joint_names
    good = JointMap(tuple(f"c{k}" for k in range(6)), names)
    assert Robot(niryo.chain, joint_map=good).joint_map is good
    with pytest.raises(ConfigError, match="same names, same order"):
        Robot(niryo.chain, joint_map=JointMap(tuple(f"c{k}" for k in range(6)), names[::-1]))
    with pytest.raises(ConfigError, match="'joint_map' must be a JointMap"):
        Robot(niryo.chain, joint_map={"c0": "joint_1"})


def test_map_recording_without_a_map_checks_the_joint_count(niryo):
    segs = [Trajectory(np.zeros((3, 6)), 0.1), Trajectory(np.zeros((3, 6)), 0.1)]
    assert niryo.map_recording(segs) == segs
    with pytest.raises(DataError, match=r"segment 0 has 7 joints, 'niryo_one' has 6"):
        niryo.map_recording(Trajectory(np.zeros((3, 7)), 0.1))
    robot = load_robot("niryo_one", joint_map=JointMap(tuple(f"c{k}" for k in range(6)),
                                                      niryo.joint_names, sign=-1))
    mapped = robot.map_recording(Trajectory(np.ones((2, 6)), 0.1, tuple(f"c{k}" for k in range(6))))
    np.testing.assert_array_equal(mapped.q, -np.ones((2, 6)))


def test_outside_limits_reports_rows_and_worst_excess(niryo):
    q = np.zeros((5, 6))
    q[1, 1] = niryo.upper[1] + 0.1
    q[3, 5] = niryo.lower[5] - 0.2
    report = niryo.outside_limits(q)
    assert report["samples"] == 5 and report["outside"] == 2
    assert report["joints"]["joint_2"] == {"count": 1, "below": 0, "above": 1,
                                           "worst_rad": pytest.approx(0.1), "first_rows": [1]}
    assert report["joints"]["joint_6"]["below"] == 1 and set(report["joints"]) == {"joint_2", "joint_6"}
    assert niryo.outside_limits(q, atol=0.5)["outside"] == 0
