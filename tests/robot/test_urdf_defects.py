"""URDF defects foreco copes with or reports, and the automatic tip link."""

from __future__ import annotations

import warnings
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from foreco.errors import ConfigError, DataError
from foreco.robot import URDFWarning, load_robot, parse_urdf, parse_urdf_string


def _joint(name, parent, child, kind="revolute", velocity="1"):
    limit = "" if kind == "fixed" else f'<limit lower="-1" upper="1" velocity="{velocity}"/>'
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>{limit}</joint>')


def _robot(*parts, links=("a", "b", "c", "d")):
    return ('<robot name="r">' + "".join(f'<link name="{n}"/>' for n in links)
            + "".join(parts) + "</robot>")


# -- velocity="0" ---------------------------------------------------------------------------------
def test_zero_velocity_reads_as_no_limit_with_a_warning_naming_the_joint():
    text = _robot(_joint("j1", "a", "b", velocity="0"), _joint("j2", "b", "c"), links="abc")
    with pytest.warns(URDFWarning, match=r"<joint name='j1'> <limit velocity=\"0\">: read as no "
                                         r"velocity limit given \(inf\)"):
        chain = parse_urdf_string(text)
    np.testing.assert_array_equal(chain.velocity_limits, [np.inf, 1.0])
    assert len(chain.notes) == 1 and "'j1'" in chain.notes[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        quiet = parse_urdf_string(text, warn=False)  # the note is kept, nothing is emitted
    assert quiet.notes == chain.notes


def test_negative_velocity_is_still_an_error():
    with pytest.raises(DataError, match=r"'velocity' must be > 0, got -1.0"):
        parse_urdf_string(_robot(_joint("j1", "a", "b", velocity="-1"), links="ab"))


# -- names defined twice --------------------------------------------------------------------------
def test_a_repeated_joint_off_the_chain_is_ignored_with_a_warning():
    # a -> b -> c is the arm; the finger joint "f" under b is defined twice (same child d)
    text = _robot(_joint("j1", "a", "b"), _joint("j2", "b", "c"), _joint("f", "b", "d", "prismatic"),
                  _joint("f", "b", "d", "prismatic"))
    with pytest.warns(URDFWarning, match=r"<joint name='f'> is defined twice .* not on the chain "
                                         r"'a' -> 'c'"):
        chain = parse_urdf_string(text, tip_link="c")
    assert chain.joint_names == ("j1", "j2")


def test_a_repeated_name_for_two_different_off_chain_joints_is_coped_with():
    text = _robot(_joint("j1", "a", "b"), _joint("f", "b", "c"), _joint("f", "b", "d"))
    with pytest.warns(URDFWarning, match=r"<joint name='f'> is defined twice"):
        assert parse_urdf_string(text, tip_link="b").joint_names == ("j1",)


def test_a_repeated_link_off_the_chain_is_ignored_with_a_warning():
    text = _robot(_joint("j1", "a", "b"), _joint("j2", "b", "c"), links=("a", "b", "c", "c"))
    with pytest.warns(URDFWarning, match=r"<link name='c'> is defined twice .* not on the chain"):
        assert parse_urdf_string(text, tip_link="b").n_joints == 1


@pytest.mark.parametrize("text, tip, element", [
    (_robot(_joint("j1", "a", "b"), _joint("j1", "b", "c"), links="abc"), "c", "<joint name='j1'>"),
    (_robot(_joint("j1", "a", "b"), _joint("j2", "b", "c"), links=("a", "b", "c", "b")), "c",
     "<link name='b'>"),
])
def test_a_repeat_on_the_chain_is_an_error(text, tip, element):
    with pytest.raises(DataError, match=f"{element} is defined twice and lies on the chain 'a' -> "
                                        f"'c': which definition is meant cannot be told"):
        parse_urdf_string(text, tip_link=tip)


# -- the automatic tip ---------------------------------------------------------------------------
def test_leaves_that_hang_off_one_link_make_it_the_tip():
    text = _robot(_joint("j1", "a", "b"), _joint("l", "b", "c", "prismatic"),
                  _joint("r", "b", "d", "prismatic"))
    with pytest.warns(URDFWarning, match=r"every leaf below 'a' \(\['c', 'd'\]\) hangs directly "
                                         r"off 'b' \(a gripper's fingers\)"):
        chain = parse_urdf_string(text)
    assert chain.tip_link == "b" and chain.joint_names == ("j1",)


def test_leaves_on_different_branches_still_ask_for_the_tip():
    # a camera hangs off b, the arm goes on to d: the tip cannot be guessed
    text = _robot(_joint("j1", "a", "b"), _joint("cam", "b", "c", "fixed"), _joint("j2", "b", "x"),
                  _joint("j3", "x", "d"), links=("a", "b", "c", "x", "d"))
    with pytest.raises(ConfigError, match=r"2 leaf links below 'a' \(\['c', 'd'\]\); pass "
                                          r"'tip_link' to choose one; the leaves hang off"):
        parse_urdf_string(text)


# -- the Piper's own file ---------------------------------------------------------------------------
def bundled_piper_text() -> str:
    return resources.files("foreco.robot").joinpath("models", "piper.urdf").read_text("utf-8")


def test_the_piper_files_second_joint8_is_a_comment():
    """The file names joint8 twice, but the second one (and its link8) is inside an XML comment,
    so no parser sees it: the only defect read is joint1's velocity 0."""
    text = bundled_piper_text()
    assert text.count('name="joint8"') == 2 and text.count("<!-- <link") == 1
    with pytest.warns(URDFWarning) as record:
        chain = parse_urdf_string(text, tip_link="link6")
    assert [str(w.message) for w in record] == list(chain.notes)
    assert len(chain.notes) == 1 and "<joint name='joint1'> <limit velocity=\"0\">" in chain.notes[0]


def test_the_piper_file_with_its_comment_removed_is_coped_with(tmp_path: Path):
    """Uncommented, joint8 and link8 really are defined twice, off the arm's chain: ignored,
    with a warning naming each."""
    text = bundled_piper_text().replace("<!-- <link", "<link").replace("</joint> -->", "</joint>")
    path = tmp_path / "piper_uncommented.urdf"
    path.write_text(text, encoding="utf-8")
    with pytest.warns(URDFWarning) as record:
        robot = load_robot(path)                     # tip: link6, where the fingers hang off
    messages = [str(w.message) for w in record]
    assert any("<joint name='joint8'> is defined twice" in m for m in messages)
    assert any("<link name='link8'> is defined twice" in m for m in messages)
    assert robot.chain.tip_link == "link6" and robot.n_joints == 6
    with pytest.raises(DataError, match=r"<joint name='joint8'> is defined twice and lies on the "
                                        r"chain 'base_link' -> 'link8'"):
        parse_urdf(path, tip_link="link8")
