"""Shared fixtures for the robot tests: the bundled Niryo One and small custom arms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from foreco.robot import load_robot

#: A 2-link arm: a y-axis revolute joint, a continuous joint on a general unit axis, a fixed tool.
TWO_LINK_URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="upper"/>
  <link name="lower"/>
  <link name="tool"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper"/>
    <origin xyz="0 0 0.5" rpy="0.1 -0.2 0.3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" velocity="2.0" effort="10"/>
  </joint>
  <joint name="elbow" type="continuous">
    <parent link="upper"/>
    <child link="lower"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0.7071067811865476 0.7071067811865476 0"/>
    <limit velocity="3.0" effort="5"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="lower"/>
    <child link="tool"/>
    <origin xyz="0.3 0 0.05" rpy="0 0.5 0"/>
  </joint>
</robot>
"""

#: Revolute + prismatic, to exercise the prismatic branch.
SLIDER_URDF = """<?xml version="1.0"?>
<robot name="slider">
  <link name="base"/>
  <link name="carriage"/>
  <link name="rod"/>
  <joint name="turn" type="revolute">
    <parent link="base"/>
    <child link="carriage"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="1.0"/>
  </joint>
  <joint name="slide" type="prismatic">
    <parent link="carriage"/>
    <child link="rod"/>
    <origin xyz="0.1 0 0" rpy="0.3 0.2 0.1"/>
    <axis xyz="0.7071067811865476 0 0.7071067811865476"/>
    <limit lower="0" upper="0.5" velocity="0.25"/>
  </joint>
</robot>
"""


def random_within(lower: np.ndarray, upper: np.ndarray, n: int, seed: int) -> np.ndarray:
    """n configurations drawn uniformly inside [lower, upper] (infinite limits -> [-pi, pi])."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(lower), lower, -np.pi)
    hi = np.where(np.isfinite(upper), upper, np.pi)
    return rng.uniform(lo, hi, size=(n, lower.size))


@pytest.fixture(scope="session")
def sample_q():
    """Factory: ``sample_q(robot, n, seed)`` -> (n, d) configurations within limits."""
    return lambda robot, n, seed: random_within(robot.lower, robot.upper, n, seed)


@pytest.fixture(scope="session")
def niryo():
    """The bundled Niryo One, base_link -> tool_link."""
    return load_robot("niryo_one")


@pytest.fixture
def two_link_path(tmp_path: Path) -> Path:
    path = tmp_path / "two_link.urdf"
    path.write_text(TWO_LINK_URDF, encoding="utf-8")
    return path


@pytest.fixture
def slider_path(tmp_path: Path) -> Path:
    path = tmp_path / "slider.urdf"
    path.write_text(SLIDER_URDF, encoding="utf-8")
    return path
