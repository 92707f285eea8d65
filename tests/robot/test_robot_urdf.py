"""URDF parsing: the bundled Niryo One description and malformed files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from foreco.errors import ConfigError, DataError
from foreco.robot import KinematicChain, parse_urdf, parse_urdf_string, rpy_matrix
from foreco.robot.urdf import origin_transform

HALF_PI = 1.5707963267948966


def test_bundled_niryo_chain_structure(niryo):
    chain = niryo.chain
    assert isinstance(chain, KinematicChain)
    assert chain.robot_name == "niryo_one"
    assert (chain.base_link, chain.tip_link) == ("base_link", "tool_link")
    assert [j.name for j in chain.joints] == [f"joint_{k}" for k in range(1, 7)] + ["hand_tool_joint"]
    assert [j.type for j in chain.joints] == ["revolute"] * 6 + ["fixed"]
    assert [j.child for j in chain.joints][-1] == "tool_link"
    for joint in chain.active_joints:
        np.testing.assert_array_equal(joint.axis, [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(chain.lower, [-3.05433, -1.570796, -1.401, -2.61799, -2.26893, -2.57])
    np.testing.assert_array_equal(chain.upper, [3.05433, 0.628319, 0.994838, 2.61799, 2.26893, 2.57])
    np.testing.assert_array_equal(chain.velocity_limits, np.ones(6))
    np.testing.assert_allclose(
        chain.joints[1].origin, origin_transform([0, 0, 0.08], [HALF_PI, -HALF_PI, 0]), atol=0
    )
    np.testing.assert_array_equal(chain.joints[3].origin[:3, 3], [0.037, 0.032, 0.0])


def test_chain_arrays_are_read_only(niryo):
    with pytest.raises(ValueError):
        niryo.chain.joints[0].origin[0, 0] = 2.0


@pytest.mark.parametrize("rpy", [(0.3, -0.2, 1.1), (HALF_PI, -HALF_PI, 0), (-2.0, 0.5, 3.0)])
def test_rpy_matrix_is_fixed_axis_roll_pitch_yaw(rpy):
    # URDF: R = Rz(yaw) Ry(pitch) Rx(roll); scipy lower-case "xyz" is the same extrinsic order.
    np.testing.assert_allclose(rpy_matrix(rpy), Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-15)


def test_axis_is_normalised_and_defaults_are_applied():
    chain = parse_urdf_string(
        """<robot name="r"><link name="a"/><link name="b"/>
        <joint name="j" type="continuous"><parent link="a"/><child link="b"/>
        <axis xyz="0 3 4"/></joint></robot>"""
    )
    joint = chain.joints[0]
    np.testing.assert_allclose(joint.axis, [0.0, 0.6, 0.8])
    np.testing.assert_array_equal(joint.origin, np.eye(4))  # no <origin>: identity
    assert (joint.lower, joint.upper, joint.velocity) == (-np.inf, np.inf, np.inf)
    assert chain.tip_link == "b"  # the only leaf


def test_base_link_selects_a_sub_chain(niryo):
    from foreco.robot import load_robot

    sub = load_robot("niryo_one", base_link="arm_link", tip_link="wrist_link")
    assert sub.joint_names == ("joint_3", "joint_4", "joint_5")


# ----------------------------------------------------------------- (d) malformed files
GOOD_JOINT = """<joint name="j1" type="revolute"><parent link="a"/><child link="b"/>
  <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
  <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>"""


def _robot(body: str, links: str = '<link name="a"/><link name="b"/>') -> str:
    return f'<?xml version="1.0"?>\n<robot name="bad">{links}{body}</robot>'


BAD_FILES = {
    "not-xml": ("<robot name='x'><link name='a'>", DataError, r"not well-formed XML"),
    "root-not-robot": ("<model name='x'/>", DataError, r"root element must be <robot>, got <model>"),
    "robot-no-name": ("<robot><link name='a'/></robot>", DataError, r"<robot> is missing attribute 'name'"),
    "no-links": ("<robot name='x'/>", DataError, r"has no <link> elements"),
    "link-no-name": (_robot("", links="<link/>"), DataError, r"<link> #1 is missing attribute 'name'"),
    "joint-no-name": (_robot(GOOD_JOINT.replace(' name="j1"', "")), DataError,
                      r"<joint> #1 is missing attribute 'name'"),
    "joint-no-type": (_robot(GOOD_JOINT.replace(' type="revolute"', "")), DataError,
                      r"<joint name='j1'> is missing attribute 'type'"),
    "unknown-type": (_robot(GOOD_JOINT.replace("revolute", "hinge")), DataError,
                     r"<joint name='j1'> has unknown or unsupported type 'hinge'"),
    "floating-type": (_robot(GOOD_JOINT.replace("revolute", "floating")), DataError,
                      r"unsupported type 'floating'"),
    "no-parent": (_robot(GOOD_JOINT.replace('<parent link="a"/>', "")), DataError,
                  r"<joint name='j1'> has no <parent> element"),
    "child-no-link-attr": (_robot(GOOD_JOINT.replace('<child link="b"/>', "<child/>")), DataError,
                           r"<joint name='j1'> <child> is missing attribute 'link'"),
    "undefined-link": (_robot(GOOD_JOINT.replace('child link="b"', 'child link="zz"')), DataError,
                       r"<joint name='j1'> <child> names link 'zz', which has no <link> element"),
    "non-numeric-xyz": (_robot(GOOD_JOINT.replace('xyz="0 0 0.1"', 'xyz="0 0 abc"')), DataError,
                        r"<joint name='j1'> <origin> attribute 'xyz' must hold 3 numbers, got non-numeric '0 0 abc'"),
    "short-rpy": (_robot(GOOD_JOINT.replace('rpy="0 0 0"', 'rpy="0 0"')), DataError,
                  r"<origin> attribute 'rpy' must hold 3 numbers, got '0 0'"),
    "nan-xyz": (_robot(GOOD_JOINT.replace('xyz="0 0 0.1"', 'xyz="0 nan 0"')), DataError,
                r"'xyz' must hold finite numbers"),
    "zero-axis": (_robot(GOOD_JOINT.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>')), DataError,
                  r"<axis> attribute 'xyz' must be non-zero"),
    "axis-no-xyz": (_robot(GOOD_JOINT.replace('<axis xyz="0 0 1"/>', "<axis/>")), DataError,
                    r"<axis> attribute 'xyz' is missing"),
    "revolute-no-limit": (_robot(GOOD_JOINT.replace('<limit lower="-1" upper="1" velocity="1" effort="1"/>', "")),
                          DataError, r"<joint name='j1'> of type 'revolute' needs a <limit> element"),
    "limit-no-velocity": (_robot(GOOD_JOINT.replace(' velocity="1"', "")), DataError,
                          r"<joint name='j1'> <limit> attribute 'velocity' is missing"),
    "non-numeric-limit": (_robot(GOOD_JOINT.replace('upper="1"', 'upper="one"')), DataError,
                          r"<limit> attribute 'upper' must hold a number, got non-numeric 'one'"),
    "inverted-limits": (_robot(GOOD_JOINT.replace('lower="-1"', 'lower="2"')), DataError,
                        r"<limit> has lower 2.0 > upper 1.0"),
    "negative-velocity": (_robot(GOOD_JOINT.replace('velocity="1"', 'velocity="-1"')), DataError,
                          r"'velocity' must be > 0, got -1.0"),
    "duplicate-joint": (_robot(GOOD_JOINT + GOOD_JOINT.replace('child link="b"', 'child link="c"'),
                               links='<link name="a"/><link name="b"/><link name="c"/>'),
                        DataError, r"<joint name='j1'> is defined twice"),
    "duplicate-link": (_robot(GOOD_JOINT, links='<link name="a"/><link name="b"/><link name="a"/>'),
                       DataError, r"<link name='a'> is defined twice"),
    "two-parents": (_robot(GOOD_JOINT + GOOD_JOINT.replace('name="j1"', 'name="j2"'), ),
                    DataError, r"<joint name='j2'> gives link 'b' a second parent \(joint 'j1' already does\)"),
    "missing-tip-link": (_robot(GOOD_JOINT), ConfigError, r"'tip_link' 'tool_link' is not a link of URDF .*leaf links: \['b'\]"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_malformed_file_raises_naming_file_and_element(tmp_path: Path, case: str):
    text, error, pattern = BAD_FILES[case]
    path = tmp_path / f"{case}.urdf"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(error, match=pattern) as info:
        parse_urdf(path, tip_link="tool_link" if case == "missing-tip-link" else None)
    assert str(path) in str(info.value)


def test_missing_file_raises_data_error(tmp_path: Path):
    with pytest.raises(DataError, match=r"URDF file '.*nowhere.urdf' does not exist"):
        parse_urdf(tmp_path / "nowhere.urdf")


def test_unknown_base_link_and_unreachable_tip_raise_config_error(two_link_path: Path):
    with pytest.raises(ConfigError, match=r"'base_link' 'ground' is not a link of URDF .*two_link.urdf"):
        parse_urdf(two_link_path, base_link="ground", tip_link="tool")
    with pytest.raises(ConfigError, match=r"'tip_link' 'upper' does not descend from 'base_link' 'lower'"):
        parse_urdf(two_link_path, base_link="lower", tip_link="upper")


def test_ambiguous_tip_asks_for_tip_link():
    text = _robot(GOOD_JOINT + GOOD_JOINT.replace('name="j1"', 'name="j2"').replace('child link="b"', 'child link="c"'),
                  links='<link name="a"/><link name="b"/><link name="c"/>')
    with pytest.raises(ConfigError, match=r"2 leaf links below 'a' \(\['b', 'c'\]\); pass 'tip_link'"):
        parse_urdf_string(text)
    assert parse_urdf_string(text, tip_link="c").joint_names == ("j2",)


def test_several_roots_ask_for_base_link():
    text = _robot(GOOD_JOINT, links='<link name="a"/><link name="b"/><link name="loose"/>')
    with pytest.raises(DataError, match=r"expected one root link, found \['a', 'loose'\]; pass 'base_link'"):
        parse_urdf_string(text, tip_link="b")
    assert parse_urdf_string(text, base_link="a", tip_link="b").n_joints == 1


def test_kinematic_chain_rejects_joints_that_do_not_connect(niryo):
    joints = niryo.chain.joints
    with pytest.raises(ConfigError, match=r"joint 'joint_3' has parent 'arm_link' but follows link 'shoulder_link'"):
        KinematicChain("x", "base_link", "tool_link", (joints[0],) + joints[2:])
    with pytest.raises(ConfigError, match=r"end at link 'hand_link', not at 'tip_link' 'tool_link'"):
        KinematicChain("x", "base_link", "tool_link", joints[:-1])
