"""Robot models: URDF -> kinematic chain, batch forward kinematics, bundled Niryo One.

>>> from foreco.robot import load_robot
>>> robot = load_robot("niryo_one")            # bundled URDF, chain base_link -> tool_link
>>> robot.forward_kinematics(q)                # (T, 6) radians -> (T, 3) metres  # doctest: +SKIP
>>> piper = load_robot("piper")                # chain base_link -> link6, with its joint map
>>> segments = piper.map_recording(segments)   # a LeRobot recording -> the URDF's joints  # doctest: +SKIP
"""

from __future__ import annotations

from foreco.robot.joint_map import JointMap
from foreco.robot.kinematics import axis_angle_matrices, forward_kinematics, forward_kinematics_poses
from foreco.robot.robot import Robot, available_robots, load_robot
from foreco.robot.urdf import (Joint, KinematicChain, URDFWarning, parse_urdf, parse_urdf_string,
                               rpy_matrix)

__all__ = [
    "Joint",
    "JointMap",
    "KinematicChain",
    "Robot",
    "available_robots",
    "axis_angle_matrices",
    "forward_kinematics",
    "forward_kinematics_poses",
    "load_robot",
    "parse_urdf",
    "parse_urdf_string",
    "rpy_matrix",
    "URDFWarning",
]
