"""Compatibility module: the servo model moved to :mod:`foreco.robot.servo` (the robot layer,
so that the experiments can drive an arm with it). Every name is re-exported from there; there
is one definition only."""

from __future__ import annotations

from foreco.robot.servo import (DEFAULT_MAX_ACCELERATION, DEFAULT_NATURAL_FREQUENCY,
                                HoldStepResponse, JointState, ServoConfig, ServoModel,
                                hold_step_response, internal_step_s, pid_gains, settling_time)

__all__ = [
    "DEFAULT_MAX_ACCELERATION",
    "DEFAULT_NATURAL_FREQUENCY",
    "HoldStepResponse",
    "JointState",
    "ServoConfig",
    "ServoModel",
    "hold_step_response",
    "internal_step_s",
    "pid_gains",
    "settling_time",
]
