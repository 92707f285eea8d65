"""Fixtures of the runtime tests. ``ros_master`` lives here, defined once: a session fixture
imported into several modules would start one master per module, and rospy's one node per
process can only talk to the first."""

from tests.runtime.ros_helpers import ros_master  # noqa: F401
