"""The Robot object and load_robot: bundled model, custom URDFs, limits helpers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from foreco.errors import ConfigError, DataError
from foreco.robot import Robot, available_robots, load_robot, parse_urdf


def test_load_bundled_niryo_one(niryo):
    assert isinstance(niryo, Robot)
    assert "niryo_one" in available_robots()
    assert niryo.name == "niryo_one"
    assert niryo.n_joints == 6
    assert niryo.joint_names == tuple(f"joint_{k}" for k in range(1, 7))
    for values in (niryo.lower, niryo.upper, niryo.velocity_limits):
        assert isinstance(values, np.ndarray) and values.shape == (6,)
    assert np.all(niryo.lower < niryo.upper)
    assert np.all(niryo.velocity_limits > 0)
    assert "niryo_one" in repr(niryo)


def test_load_robot_by_path_equals_bundled(niryo, tmp_path: Path, sample_q):
    import foreco.robot

    bundled = Path(foreco.robot.__file__).parent / "models" / "niryo_one.urdf"
    by_path = load_robot(bundled)
    q = sample_q(niryo, 20, seed=9)
    np.testing.assert_array_equal(by_path.forward_kinematics(q), niryo.forward_kinematics(q))


def test_load_custom_two_link_urdf(two_link_path: Path):
    # Any arm: pass its URDF and its tip link (or None for the only leaf).
    robot = load_robot(two_link_path, tip_link="tool")
    assert robot.name == "two_link"
    assert robot.joint_names == ("shoulder", "elbow")
    np.testing.assert_array_equal(robot.lower, [-1.5, -np.inf])
    np.testing.assert_array_equal(robot.upper, [1.5, np.inf])
    np.testing.assert_array_equal(robot.velocity_limits, [2.0, 3.0])
    assert load_robot(str(two_link_path), tip_link=None).chain.tip_link == "tool"
    # At q = 0: base -> shoulder (0, 0, 0.5) rotated by rpy (0.1, -0.2, 0.3), then 0.4 along
    # that frame's x and the tool origin (0.3, 0, 0.05) in the same (unrotated) frame.
    from foreco.robot import rpy_matrix

    expected = np.array([0, 0, 0.5]) + rpy_matrix([0.1, -0.2, 0.3]) @ np.array([0.7, 0.0, 0.05])
    np.testing.assert_allclose(robot.forward_kinematics([0.0, 0.0]), expected, atol=1e-15)
    assert robot.forward_kinematics(np.zeros((5, 2))).shape == (5, 3)


def test_a_file_without_tool_link_ends_at_its_only_leaf(two_link_path: Path):
    # "auto": tool_link if the file has one (the Niryo One's), else the only leaf
    assert load_robot(two_link_path).chain.tip_link == "tool"
    with pytest.raises(ConfigError, match=r"'tip_link' 'tool_link' is not a link .*leaf links: \['tool'\]"):
        load_robot(two_link_path, tip_link="tool_link")


def test_robot_wraps_a_parsed_chain(two_link_path: Path):
    chain = parse_urdf(two_link_path, tip_link="tool")
    assert Robot(chain).chain is chain
    with pytest.raises(ConfigError, match="'chain' must be a KinematicChain, got str"):
        Robot("niryo_one")


@pytest.mark.parametrize("name", ["ur5", "niryo_two.urdf", "/no/such/arm.urdf"])
def test_unknown_model_names_the_bundled_ones(name):
    with pytest.raises(ConfigError, match=r"'name_or_path' must name a bundled robot \('niryo_one'"):
        load_robot(name)


def test_malformed_custom_file_raises_data_error(tmp_path: Path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='x'>", encoding="utf-8")
    with pytest.raises(DataError, match="broken.urdf"):
        load_robot(path)


def test_clip_and_within_limits(niryo):
    q = np.zeros((3, 6))
    q[1, 1] = 2.0  # above joint_2's upper limit 0.628319
    q[2, 5] = -3.0  # below joint_6's lower limit -2.57
    np.testing.assert_array_equal(niryo.within_limits(q), [True, False, False])
    clipped = niryo.clip(q)
    assert clipped[1, 1] == niryo.upper[1] and clipped[2, 5] == niryo.lower[5]
    assert np.all(niryo.within_limits(clipped))
    assert niryo.within_limits(np.zeros(6)) is True
    assert niryo.clip(q[1]).shape == (6,)
    edge = niryo.upper + 1e-9
    assert not niryo.within_limits(edge) and niryo.within_limits(edge, atol=1e-8)
    with pytest.raises(ConfigError, match="'atol' must be a finite number >= 0, got -1.0"):
        niryo.within_limits(q, atol=-1.0)


def test_limit_helpers_validate_q(niryo):
    with pytest.raises(DataError, match=r"shape \(T, 6\) or \(6,\) .*got shape \(2, 5\)"):
        niryo.clip(np.zeros((2, 5)))
    with pytest.raises(DataError, match=r"6 active joints"):
        niryo.within_limits(np.zeros(4))
