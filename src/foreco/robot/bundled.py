"""The robot models bundled with foreco and their defaults (tip link, tool point, joint map).

``robot/models/<name>.urdf`` holds each description; :data:`MODELS` says how
:func:`foreco.robot.load_robot` reads it when called by name. How the Piper's joint map was
derived, and how sure it is: ``docs/robots.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from foreco.robot.joint_map import JointMap

__all__ = ["MODELS", "ModelDefaults", "PIPER_JOINT_MAP"]


@dataclass(frozen=True)
class ModelDefaults:
    """How a bundled model is loaded when :func:`~foreco.robot.load_robot` gets only its name.

    Parameters
    ----------
    tip_link : str
        Last link of the chain.
    tool_offset : tuple of 3 floats, optional
        The tool point in the tip frame, metres.
    joint_map : JointMap, optional
        The map from the recordings this model is used with to its URDF joints.
    """

    tip_link: str
    tool_offset: tuple[float, float, float] | None = None
    joint_map: JointMap | None = None


#: The AgileX Piper driven by LeRobot's ``piper`` follower with ``use_degrees=false``: each joint
#: is recorded as -100 .. 100 of its range (``[lo, hi]`` of the arm's firmware limits, the range
#: turned round for a joint whose sign is -1), clipped, and LeRobot calls the unit degrees, so a
#: loader reads ``p * pi / 180``. Then ``joint = sign * (lo' + (p + 100) / 200 * (hi' - lo'))``
#: degrees, an affine map with ``scale = (hi - lo) / 200``. Firmware limits (the SDK defaults):
#: joint1 +-150, joint2 0..180, joint3 -170..0, joint4 +-100, joint5 +-70, joint6 +-120 deg;
#: signs: the driver's defaults (-1, 1, 1, -1, 1, -1).
PIPER_JOINT_MAP = JointMap(
    names=tuple(f"joint_{k}.pos" for k in range(1, 7)),
    urdf_joints=tuple(f"joint{k}" for k in range(1, 7)),
    sign=(-1, 1, 1, -1, 1, -1),
    scale=(1.5, 0.9, 0.85, 1.0, 0.7, 1.2),
    offset_rad=(0.0, math.radians(90.0), math.radians(-85.0), 0.0, 0.0, 0.0),
    note=("Piper recorded by LeRobot's 'piper' follower with use_degrees=false: -100..100 of "
          "each joint's firmware range (SDK defaults), read as degrees; form and ranges: high "
          "confidence (values clip at exactly -100/+100, every sample maps inside the limits, "
          "the rest pose maps to the Piper's folded zero); joint1/joint4/joint6 signs: the "
          "driver's defaults, not verifiable from the data (a mirror of joint1 leaves "
          "end-effector distances unchanged; joint6 does not move the tool point). "
          "See docs/robots.md"),
)

MODELS: dict[str, ModelDefaults] = {
    "niryo_one": ModelDefaults(tip_link="tool_link"),
    # link6 is the flange; the fingers' joints sit 0.13503 m along its axis, which is the
    # joint6 axis, so the tool point does not move with joint6.
    "piper": ModelDefaults(tip_link="link6", tool_offset=(0.0, 0.0, 0.13503),
                           joint_map=PIPER_JOINT_MAP),
}
