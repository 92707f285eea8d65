"""The bundled AgileX Piper and its joint map, checked on the real LeRobot recording.

The recording lives outside the repository (``../shared/data/real/piper-leader-follower``);
the tests that need it skip, saying so, where it is absent.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from foreco.robot import available_robots, load_robot
from foreco.robot.bundled import PIPER_JOINT_MAP

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real" / \
    "piper-leader-follower"
DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def piper():
    return load_robot("piper")


def test_bundled_piper_chain_tool_and_map(piper):
    assert "piper" in available_robots()
    assert (piper.chain.base_link, piper.chain.tip_link) == ("base_link", "link6")
    assert piper.joint_names == tuple(f"joint{k}" for k in range(1, 7))
    np.testing.assert_array_equal(piper.tool_offset, [0.0, 0.0, 0.13503])
    assert piper.joint_map is PIPER_JOINT_MAP
    np.testing.assert_array_equal(piper.lower, [-2.618, 0, -2.967, -1.832, -1.22, -3.14])
    np.testing.assert_array_equal(piper.upper, [2.618, 3.14, 0, 1.832, 1.22, 3.14])
    # joint1's velocity="0" means "not given"; the defect is noted, not warned for the bundle
    assert piper.velocity_limits[0] == np.inf and np.all(piper.velocity_limits[1:] == 1.0)
    assert len(piper.notes) == 1 and "joint1" in piper.notes[0]
    # another tip or base: no tool point and no map (they belong to the default chain)
    flange = load_robot("piper", tip_link="link5")
    assert flange.tool_offset is None and flange.joint_map is None


def test_tool_point_is_on_the_joint6_axis(piper):
    q = np.zeros((5, 6))
    q[:, 5] = np.linspace(-3, 3, 5)
    x = piper.forward_kinematics(q)
    np.testing.assert_allclose(x, np.broadcast_to(x[0], x.shape), atol=1e-12)


def test_the_map_sends_each_joints_recorded_range_onto_its_firmware_range(piper):
    """-100 .. 100 of each joint's range (read as degrees) -> the SDK's limits, in radians."""
    ends = np.array([[-100.0] * 6, [100.0] * 6]) * DEG
    mapped = PIPER_JOINT_MAP.apply(ends) / DEG
    firmware = np.array([[150, 0, -170, 100, -70, 120], [-150, 180, 0, -100, 70, -120]])
    np.testing.assert_allclose(mapped, firmware, atol=1e-9)
    rest = PIPER_JOINT_MAP.apply(np.array([-1.23, -100.0, 96.57, 0.0, 51.05, -2.41]) * DEG) / DEG
    np.testing.assert_allclose(rest[:3], [1.8, 0.0, -2.9], atol=0.05)  # folded: the Piper's zero


# -- the real recording ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def recording(piper):
    dataset = SHARED / "dataset"
    if not (dataset / "meta" / "info.json").is_file():
        pytest.skip(f"the Piper recording is not at {dataset} (a shared data set, not in the repo)")
    from foreco.data.lerobot import load_lerobot

    segments = load_lerobot(dataset)
    return segments, piper.map_recording(segments)


def test_the_recording_maps_inside_the_arm(piper, recording):
    raw, mapped = recording
    assert len(mapped) == 55 and mapped[0].joint_names == piper.joint_names
    q = np.vstack([s.q for s in mapped])
    report = piper.outside_limits(q)
    # only joint5 leaves the URDF range, at the driver's +100 % clip (70 deg, and the URDF
    # rounds 70 deg down to 1.22 rad): by 1.7 mrad at most
    assert set(report["joints"]) == {"joint5"}
    assert report["joints"]["joint5"]["below"] == 0
    assert report["joints"]["joint5"]["worst_rad"] < 0.002
    assert report["outside"] < 0.1 * len(q)
    # episodes start folded: joint2 at its 0 stop (51 of 55 exactly, the rest within 10 deg),
    # joint3 within 20 deg of its 0 stop
    starts = np.array([s.q[0] for s in mapped]) / DEG
    assert np.sum(np.abs(starts[:, 1]) < 1e-9) >= 50 and np.all(np.abs(starts[:, 1]) < 10.0)
    assert np.all(starts[:, 2] > -20.0) and np.all(starts[:, 2] <= 0.0)


def test_forward_kinematics_of_the_recording_is_plausible(piper, recording):
    """Above the table, within the Piper's 626 mm reach, reaching down to the table at some
    point of every episode (a pick-and-place task)."""
    _, mapped = recording
    x = np.vstack([piper.forward_kinematics(s.q) for s in mapped])
    assert x[:, 2].min() > -0.015                        # the base stands on the table
    assert np.linalg.norm(x, axis=1).max() < 0.626
    assert x[:, 0].min() > -0.05                          # in front of the arm
    lows = np.array([piper.forward_kinematics(s.q)[:, 2].min() for s in mapped])
    assert np.all(lows < 0.05)


def test_the_raw_file_loads_by_path_with_the_same_kinematics(piper, recording):
    path = SHARED / "urdf" / "piper_description.urdf"
    from foreco.robot import URDFWarning

    with pytest.warns(URDFWarning) as record:
        by_path = load_robot(path, tool_offset=piper.tool_offset, joint_map=piper.joint_map)
    assert by_path.chain.tip_link == "link6"        # where the fingers hang off
    assert [str(w.message) for w in record] == list(by_path.notes)
    assert "joint1" in by_path.notes[0] and "gripper's fingers" in by_path.notes[1]
    q = recording[1][3].q
    np.testing.assert_array_equal(by_path.forward_kinematics(q), piper.forward_kinematics(q))
