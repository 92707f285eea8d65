"""Forward kinematics: against ikpy, against a hand-written scipy reference, invariants."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

import foreco.robot
from foreco.errors import ConfigError, DataError
from foreco.robot import (
    axis_angle_matrices,
    forward_kinematics,
    forward_kinematics_poses,
    load_robot,
    parse_urdf,
)

NIRYO_PATH = Path(foreco.robot.__file__).parent / "models" / "niryo_one.urdf"
HALF_PI = np.pi / 2

# The Niryo One table of the design brief, typed in independently of the URDF file:
# (xyz, rpy, axis) per joint, base to tool; axis None marks the fixed tool joint.
NIRYO_TABLE = [
    ((0, 0, 0.103), (0, 0, 0), (0, 0, 1)),
    ((0, 0, 0.08), (HALF_PI, -HALF_PI, 0), (0, 0, 1)),
    ((0.21004, 0, 0), (0, 0, -HALF_PI), (0, 0, 1)),
    ((0.037, 0.032, 0), (0, HALF_PI, 0), (0, 0, 1)),
    ((0, 0, 0.180), (0, -HALF_PI, 0), (0, 0, 1)),
    ((0.018, 0, 0), (0, HALF_PI, 0), (0, 0, 1)),
    ((0, 0, 0), (-HALF_PI, -HALF_PI, 0), None),
]


def _hom(rotation: Rotation, xyz) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rotation.as_matrix()
    out[:3, 3] = xyz
    return out


def reference_pose(table, q) -> np.ndarray:
    """One configuration, one 4x4 product per joint, scipy rotations (no foreco code).

    URDF rpy is extrinsic x-y-z (R = Rz Ry Rx), which scipy spells ``from_euler("xyz")``.
    """
    pose = np.eye(4)
    k = 0
    for xyz, rpy, axis in table:
        pose = pose @ _hom(Rotation.from_euler("xyz", rpy), xyz)
        if axis is not None:
            unit = np.asarray(axis, float) / np.linalg.norm(axis)
            pose = pose @ _hom(Rotation.from_rotvec(unit * q[k]), (0, 0, 0))
            k += 1
    return pose


def ikpy_chain(path, base: str, n_links: int, active: list[bool]):
    ikpy_chain_module = pytest.importorskip("ikpy.chain")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chain = ikpy_chain_module.Chain.from_urdf_file(
            str(path), base_elements=[base], active_links_mask=active, symbolic=False
        )
    assert len(chain.links) == n_links
    return chain


# ----------------------------------------------------------------- (a) library cross-check
def test_niryo_matches_ikpy_at_random_configurations(niryo, sample_q):
    # ikpy links: [origin "Base link", joint_1 .. joint_6, hand_tool_joint]; its joint
    # vector has one entry per link, fixed links included (ignored), so q sits at [1:7].
    chain = ikpy_chain(NIRYO_PATH, "base_link", 8, [False] + [True] * 6 + [False])
    assert [link.name for link in chain.links[1:]] == list(niryo.joint_names) + ["hand_tool_joint"]
    q = sample_q(niryo, 300, seed=11)
    ours = niryo.forward_kinematics_poses(q)
    theirs = np.empty_like(ours)
    for i, row in enumerate(q):
        full = np.zeros(len(chain.links))
        full[1:7] = row
        theirs[i] = chain.forward_kinematics(full)
    np.testing.assert_allclose(ours[:, :3, 3], theirs[:, :3, 3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours[:, :3, :3], theirs[:, :3, :3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(niryo.forward_kinematics(q), theirs[:, :3, 3], rtol=0, atol=1e-9)


def test_two_link_matches_ikpy(two_link_path, sample_q):
    robot = load_robot(two_link_path, tip_link="tool")
    chain = ikpy_chain(two_link_path, "base", 4, [False, True, True, False])
    q = sample_q(robot, 200, seed=5)
    ours = robot.forward_kinematics_poses(q)
    for i, row in enumerate(q):
        theirs = chain.forward_kinematics(np.r_[0.0, row, 0.0])
        np.testing.assert_allclose(ours[i], theirs, rtol=0, atol=1e-9)


# ----------------------------------------------------------------- (a') scipy reference
def test_niryo_matches_sequential_scipy_reference(niryo, sample_q):
    q = sample_q(niryo, 250, seed=3)
    ours = niryo.forward_kinematics_poses(q)
    for i, row in enumerate(q):
        np.testing.assert_allclose(ours[i], reference_pose(NIRYO_TABLE, row), rtol=0, atol=1e-12)


def test_slider_matches_scipy_reference(slider_path, sample_q):
    # A revolute joint followed by a prismatic joint on a general axis.
    robot = load_robot(slider_path, tip_link="rod")
    q = sample_q(robot, 100, seed=8)
    axis = np.array([1.0, 0.0, 1.0]) / np.sqrt(2)
    for pose, (turn, slide) in zip(robot.forward_kinematics_poses(q), q):
        ref = _hom(Rotation.from_rotvec([0, 0, turn]), (0, 0, 0.2))
        ref = ref @ _hom(Rotation.from_euler("xyz", (0.3, 0.2, 0.1)), (0.1, 0, 0))
        ref = ref @ _hom(Rotation.identity(), axis * slide)
        np.testing.assert_allclose(pose, ref, rtol=0, atol=1e-12)


def test_axis_angle_matrices_match_scipy_rotvec():
    rng = np.random.default_rng(0)
    axis = rng.normal(size=3)
    angles = rng.uniform(-4, 4, size=50)
    expected = Rotation.from_rotvec(np.outer(angles, axis / np.linalg.norm(axis))).as_matrix()
    np.testing.assert_allclose(axis_angle_matrices(axis, angles), expected, atol=1e-14)
    with pytest.raises(ConfigError, match="'axis'"):
        axis_angle_matrices([0, 0, 0], angles)


# ----------------------------------------------------------------- (b) invariant
@settings(max_examples=60, deadline=None)
@given(
    q=arrays(
        np.float64,
        st.tuples(st.integers(1, 20), st.just(6)),
        elements=st.floats(-2 * np.pi, 2 * np.pi, allow_nan=False, allow_infinity=False),
    )
)
def test_pose_rotations_are_orthonormal_with_unit_determinant(q):
    robot = load_robot("niryo_one")
    poses = robot.forward_kinematics_poses(q)
    rot = poses[:, :3, :3]
    np.testing.assert_allclose(rot @ rot.transpose(0, 2, 1), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)
    np.testing.assert_array_equal(poses[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (len(q), 4)))


# ----------------------------------------------------------------- (c) hand derivation
def test_zero_configuration_matches_hand_derivation(niryo):
    # At q = 0 each joint frame is the product of the origins alone (R(rpy) = Rz Ry Rx):
    #   shoulder  (0, 0, 0.103), R = I
    #   arm       + (0, 0, 0.08)                -> (0, 0, 0.183); R2 = Ry(-pi/2) Rx(pi/2)
    #             = [[0,-1,0],[0,0,-1],[1,0,0]]: arm x axis points up (+z_world)
    #   elbow     + 0.21004 * x_arm = (0, 0, 0.21004) -> (0, 0, 0.39304); R3 = R2 Rz(-pi/2)
    #             = [[1,0,0],[0,0,-1],[0,1,0]]: x_elbow = +x, y_elbow = +z
    #   forearm   + 0.037 x_elbow + 0.032 y_elbow = (0.037, 0, 0.032) -> (0.037, 0, 0.42504)
    #             R4 = R3 Ry(pi/2) = [[0,0,1],[1,0,0],[0,1,0]]: z_forearm = +x
    #   wrist     + 0.180 z_forearm = (0.18, 0, 0) -> (0.217, 0, 0.42504); R5 = R4 Ry(-pi/2) = R3
    #   hand      + 0.018 x_wrist = (0.018, 0, 0) -> (0.235, 0, 0.42504); R6 = R5 Ry(pi/2) = R4
    #   tool      + 0;  R = R6 Ry(-pi/2) Rx(-pi/2) = [[0,0,1],[1,0,0],[0,1,0]] [[0,1,0],[0,0,1],[1,0,0]] = I
    # so x = 0.037 + 0.180 + 0.018 = 0.235 m and z = 0.103 + 0.08 + 0.21004 + 0.032 = 0.42504 m.
    pose = niryo.forward_kinematics_poses(np.zeros(6))
    np.testing.assert_allclose(pose[:3, 3], [0.235, 0.0, 0.42504], atol=1e-12)
    np.testing.assert_allclose(pose[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(niryo.forward_kinematics(np.zeros(6)), [0.235, 0.0, 0.42504], atol=1e-12)


def test_joint_1_turns_the_zero_pose_about_the_base_z_axis(niryo):
    q = np.zeros(6)
    q[0] = HALF_PI
    np.testing.assert_allclose(niryo.forward_kinematics(q), [0.0, 0.235, 0.42504], atol=1e-12)


# ----------------------------------------------------------------- (e) single vs batch
def test_single_configuration_equals_batch_row(niryo, sample_q):
    q = sample_q(niryo, 40, seed=21)
    batch_pos = niryo.forward_kinematics(q)
    batch_pose = niryo.forward_kinematics_poses(q)
    for i in (0, 17, 39):
        single_pos = niryo.forward_kinematics(q[i])
        single_pose = niryo.forward_kinematics_poses(q[i])
        assert single_pos.shape == (3,) and single_pose.shape == (4, 4)
        np.testing.assert_allclose(single_pos, batch_pos[i], rtol=0, atol=1e-15)
        np.testing.assert_allclose(single_pose, batch_pose[i], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(batch_pos, batch_pose[:, :3, 3])
    np.testing.assert_allclose(forward_kinematics(niryo.chain, q), batch_pos, rtol=0, atol=0)


def test_batch_is_independent_of_block_boundaries(niryo, sample_q):
    # More rows than one internal block: every row must match its single evaluation.
    q = sample_q(niryo, 20_000, seed=2)
    batch = niryo.forward_kinematics(q)
    for i in (0, 8191, 8192, 16384, 19_999):
        np.testing.assert_allclose(batch[i], niryo.forward_kinematics(q[i]), rtol=0, atol=1e-15)


def test_empty_batch_has_empty_result(niryo):
    assert niryo.forward_kinematics(np.zeros((0, 6))).shape == (0, 3)
    assert niryo.forward_kinematics_poses(np.zeros((0, 6))).shape == (0, 4, 4)


# ----------------------------------------------------------------- tool offset
def test_tool_offset_is_a_point_in_the_tip_frame(niryo, sample_q):
    q = sample_q(niryo, 30, seed=4)
    offset = np.array([0.01, -0.02, 0.05])
    poses = forward_kinematics_poses(niryo.chain, q)
    expected = poses[:, :3, 3] + np.einsum("tij,j->ti", poses[:, :3, :3], offset)
    np.testing.assert_allclose(forward_kinematics(niryo.chain, q, tool_offset=offset), expected, atol=1e-15)
    with_tool = load_robot("niryo_one", tool_offset=offset)
    np.testing.assert_allclose(with_tool.forward_kinematics(q), expected, atol=1e-15)
    np.testing.assert_allclose(with_tool.forward_kinematics_poses(q)[:, :3, :3], poses[:, :3, :3], atol=0)
    with pytest.raises(ConfigError, match="'tool_offset'"):
        forward_kinematics(niryo.chain, q, tool_offset=[0.0, 1.0])


# ----------------------------------------------------------------- (g) bad q
@pytest.mark.parametrize(
    "q",
    [np.zeros(5), np.zeros((4, 7)), np.zeros((2, 3, 6)), np.zeros(()), [[0.0] * 6, [0.0] * 5]],
    ids=["1d-short", "2d-wide", "3d", "scalar", "ragged"],
)
def test_bad_configuration_shape_names_the_expected_joint_count(niryo, q):
    with pytest.raises(DataError, match=r"'q' must .*shape \(T, 6\) or \(6,\)"):
        niryo.forward_kinematics(q)


def test_ragged_or_non_numeric_q_raises(niryo):
    with pytest.raises(DataError, match="'q'"):
        forward_kinematics_poses(niryo.chain, [["a"] * 6])


def test_non_finite_q_raises_naming_the_index(niryo):
    q = np.zeros((3, 6))
    q[2, 4] = np.nan
    with pytest.raises(DataError, match=r"non-finite value at index \(2, 4\)"):
        niryo.forward_kinematics(q)


# ----------------------------------------------------------------- large batches
def test_large_batch_equals_its_pieces(niryo, sample_q):
    # 187,109 is the size of the paper's test trajectory; the batch is processed in blocks,
    # so rows on either side of a block boundary must match a small batch of the same rows.
    # (Speed is measured in benchmarks/bench_fk.py, not asserted here.)
    q = sample_q(niryo, 187_109, seed=0)
    positions = niryo.forward_kinematics(q)
    assert positions.shape == (187_109, 3)
    for lo in (0, 8190, 16383, 187_100):
        np.testing.assert_array_equal(positions[lo:lo + 9], niryo.forward_kinematics(q[lo:lo + 9]))
    np.testing.assert_allclose(positions[::997], niryo.forward_kinematics_poses(q[::997])[:, :3, 3],
                               rtol=0, atol=1e-15)


def test_custom_chain_via_parse_urdf_matches_robot(two_link_path, sample_q):
    chain = parse_urdf(two_link_path, tip_link="tool")
    robot = load_robot(two_link_path, tip_link="tool")
    q = sample_q(robot, 10, seed=1)
    np.testing.assert_array_equal(forward_kinematics(chain, q), robot.forward_kinematics(q))
