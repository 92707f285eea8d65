"""ROS 1 transport: the agent between a teleoperation node and the Niryo One's driver.

The paper's prototype ran in ROS 1 beside the Niryo One's stack. With ``--transport ros1``:

* the agent subscribes to the operator's command topic (``/foreco/cmd`` by default):
  ``sensor_msgs/JointState`` (positions by joint name) or ``trajectory_msgs/JointTrajectory``
  (its first point), ``ros_input_type``;
* once per period it publishes the executed command to the robot's command topic
  (``/niryo_one_follow_joint_trajectory_controller/command`` by default) as a one-point
  ``trajectory_msgs/JointTrajectory`` with ``time_from_start`` = one period and a zero stamp
  ("start now"), which the follow-joint-trajectory controller executes at once;
* it publishes each tick's status (``ON_TIME``, ``FORECAST``, ``HOLD``, ``STOPPED``,
  ``REJOIN``) on ``/foreco/status`` and a JSON telemetry summary on ``/foreco/telemetry``
  (both ``std_msgs/String``).

Inside, every message becomes a protocol datagram (:mod:`foreco.runtime.protocol`) at the inbox
and every datagram a message at the outbox, so the decoder's checks (joint count, finite values,
joint limits, replay window) and the recovery core are exactly those of the UDP path.

Sequence numbers come from stamps
---------------------------------
rospy overwrites ``header.seq`` with its own per-publisher counter, and every relay (a link
emulator, ``topic_tools relay``) renumbers again, so ``header.seq`` cannot say which command is
missing. ``header.stamp`` (the operator's send time, kept by relays) can: a command inbox numbers
each message from its stamp on the sender's grid of periods (:class:`StampSequencer`: up to
three quarters of a period of send lateness keeps a command's number). This needs a publisher
that stamps its messages with the send time (or the period's scheduled time) at a steady
rate; the grid follows a phase that moves (``rospy.Rate`` re-anchors after an overrun). A
message without a stamp is numbered from its receipt time instead (``counters["unstamped"]``),
which keeps a wholly unstamped stream usable but hides its network delay from the deadline
rule; mixing stamped and unstamped messages on one topic is not supported (the unstamped ones
mostly land on a taken slot and are dropped as ``slot_conflict``). A stamp more than 10 s from
the receiver's clock is refused (``bad_stamp``). ROS 1 has no
authentication: a key file cannot be used with this transport.

rospy is a Debian package (``python3-rospy``), not a PyPI one: when ``import rospy`` fails, the
adapter appends the system's ``dist-packages`` (or the paths in ``FORECO_ROS_PYTHONPATH``) to
``sys.path``, after the virtualenv's own packages, and tries again. One ROS node serves every
inbox and outbox of a process (rospy allows one per process).
"""

from __future__ import annotations

import collections
import os
import sys
import threading
import time

import numpy as np

from foreco.errors import ConfigError
from foreco.runtime.clock import monotonic_ns
from foreco.runtime.protocol import Command, encode, peek
from foreco.runtime.transport_base import (Outbox, QueueInbox, Transport, TransportConfig,
                                           linger, wait_until)

__all__ = ["ROS_PYTHON_PATHS", "Ros1Transport", "StampSequencer", "import_rospy"]

#: Where Debian (and a ROS Noetic install) put rospy, tried in order when it is not importable.
ROS_PYTHON_PATHS = ("/usr/lib/python3/dist-packages", "/opt/ros/noetic/lib/python3/dist-packages")
_INSTALL_HINT = ("apt-get install ros-core python3-rospy python3-sensor-msgs "
                 "python3-trajectory-msgs python3-std-msgs")
_NODE_LOCK = threading.Lock()
_CLOSE_LINGER_S = 0.25
#: A stamp farther than this from the receiver's clock is refused (``bad_stamp``) before it is
#: numbered: one wild stamp must not move the grid. Hosts need clocks synchronised this well.
_MAX_STAMP_SKEW_NS = 10 * 10**9
_MAX_NAME_LISTS = 64  # name lists remembered by a joint picker


def import_rospy():
    """``rospy``, from the environment or the system's ROS Python path; ConfigError if absent."""
    try:
        import rospy
        return rospy
    except ImportError:
        pass
    extra = os.environ.get("FORECO_ROS_PYTHONPATH")
    paths = extra.split(os.pathsep) if extra else ROS_PYTHON_PATHS
    for path in paths:
        if path and os.path.isdir(path) and path not in sys.path:
            sys.path.append(path)  # after the venv: its numpy etc. keep precedence
    try:
        import rospy
        return rospy
    except ImportError as exc:
        raise ConfigError(f"transport 'ros1' needs rospy ({exc}); on Debian/Ubuntu: "
                          f"{_INSTALL_HINT}") from None


def _messages():
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    return JointState, JointTrajectory, JointTrajectoryPoint, String


def ensure_node(rospy, name: str) -> None:
    """Start this process's ROS node once (anonymous, rospy's signal handlers off)."""
    with _NODE_LOCK:
        if rospy.core.is_initialized():
            return
        import rosgraph

        uri = rosgraph.get_master_uri()
        if not rosgraph.is_master_online(uri):
            raise ConfigError(f"no ROS master answers at ROS_MASTER_URI={uri!r}: start one "
                              f"with 'roscore -p PORT' and set ROS_MASTER_URI (and "
                              f"ROS_HOSTNAME=127.0.0.1 on a single host)")
        rospy.init_node(name, anonymous=True, disable_signals=True)


def _check_topic(address, name: str) -> str:
    from rosgraph.names import is_legal_name

    text = str(address or "")
    if not text or not is_legal_name(text) or text.endswith("/"):
        raise ConfigError(f"'{name}' must be a ROS topic name such as '/foreco/cmd', "
                          f"got {address!r}")
    return text


class StampSequencer:
    """Sequence numbers from send stamps, on the sender's own grid of periods.

    The first stamp anchors the grid and numbers ``origin`` (2**20, which leaves room below for
    commands sent before it). A command numbers ``origin + floor((stamp - anchor - phase +
    early) / period)``: ``phase`` is the earliest offset within its period among the last
    ``window`` commands (so the grid follows a sender whose phase moves, as ``rospy.Rate`` does
    when it re-anchors after an overrun), and ``early`` (a quarter period) how much earlier than
    that a command may come. Senders publish on their schedule or late, so a command sent up
    to three quarters of a period late keeps its number.

    When a newer stamp yields a number that is not higher than the newest one, two cases:
    at least a quarter period after the newest stamp, it is the next command (numbered one higher,
    and the grid's phase follows it: a late first command, a phase shift); less than that, the
    newest command came so late that it took this one's slot: :meth:`seq` returns None
    (dropped, counted ``slot_conflict``), because a lower number with a later send time would
    read as a controller restart to the decoder. Numbers never decrease with later stamps.
    """

    origin = 1 << 20
    window = 50

    def __init__(self, period_s: float) -> None:
        self.period_ns = int(round(period_s * 1e9))
        self.early_ns = self.period_ns // 4
        self.anchor_ns: int | None = None
        self._phases: collections.deque = collections.deque(maxlen=self.window)
        self._highest: tuple[int, int] | None = None  # (seq, stamp) of the newest numbered

    def seq(self, stamp_ns: int) -> int | None:
        """The number of a command sent at ``stamp_ns``; None when it cannot have one."""
        period = self.period_ns
        if self.anchor_ns is None:
            self.anchor_ns = stamp_ns
        offset = stamp_ns - self.anchor_ns
        phase = min(self._phases) if self._phases else 0
        steps = (offset - phase + self.early_ns) // period
        seq = self.origin + steps
        if self._highest is not None:
            top, top_stamp = self._highest
            if stamp_ns <= top_stamp:  # sent before the newest (delayed on the way)
                return seq if 0 <= seq < top else None
            if seq <= top:
                if stamp_ns - top_stamp < self.early_ns:
                    return None
                seq, steps = top + 1, top + 1 - self.origin
        self._phases.append(offset - steps * period)
        self._highest = (seq, stamp_ns)
        return seq


class _JointPicker:
    """Positions in the configured joint order from a message's name list (cached per list)."""

    def __init__(self, joint_names) -> None:
        self.joint_names = tuple(joint_names)
        self._cache: dict[tuple, np.ndarray | None] = {}

    def pick(self, names, positions) -> np.ndarray | None:
        values = np.asarray(positions, dtype=np.float64)
        d = len(self.joint_names)
        if not names:  # unnamed: taken in order when the length matches
            return values if values.shape == (d,) else None
        key = tuple(names)
        index = self._cache.get(key, False)
        if index is False:
            if len(self._cache) >= _MAX_NAME_LISTS:
                self._cache.clear()
            where = {n: i for i, n in enumerate(key)}
            index = None if not all(n in where for n in self.joint_names) \
                else np.array([where[n] for n in self.joint_names])
            self._cache[key] = index
        if index is None or values.shape != (len(key),):
            return None
        return values[index]


class _RosInbox(QueueInbox):
    """Messages -> datagrams, on rospy's receive thread."""

    def __init__(self, rospy, topic: str, message_type, picker: _JointPicker, queue_size: int,
                 sequencer: StampSequencer | None) -> None:
        super().__init__(topic)
        self.counters.update(missing_joints=0, no_points=0, bad_message=0, unstamped=0,
                             slot_conflict=0, bad_stamp=0)
        self._convert_lock = threading.Lock()  # rospy calls back on one thread per publisher
        self._picker = picker
        self._sequencer = sequencer
        self._count = 0
        self.seq_origin = StampSequencer.origin if sequencer is not None else 0
        self._trajectory = message_type.__name__ == "JointTrajectory"
        self._subscriber = rospy.Subscriber(topic, message_type, self._on_message,
                                            queue_size=queue_size, tcp_nodelay=True)

    def _on_message(self, message) -> None:
        received = monotonic_ns()
        try:
            with self._convert_lock:
                datagram = self._datagram(message)
        except Exception:  # a message rospy deserialised but we cannot read: counted, dropped
            self.counters["bad_message"] += 1
            return
        if datagram is not None:
            self.put(datagram, received)

    def _datagram(self, message) -> bytes | None:
        if self._trajectory:
            if not message.points:
                self.counters["no_points"] += 1
                return None
            # commands: the first point is the operator's next set-point; executed: the last
            point = message.points[0 if self._sequencer is not None else -1]
            joints = self._picker.pick(message.joint_names, point.positions)
        else:
            joints = self._picker.pick(message.name, message.position)
        if joints is None:
            self.counters["missing_joints"] += 1
            return None
        stamp, now = message.header.stamp.to_nsec(), time.time_ns()
        if stamp <= 0:
            if self._sequencer is not None:  # executed commands are unstamped by design
                self.counters["unstamped"] += 1
            stamp = now
        elif abs(stamp - now) > _MAX_STAMP_SKEW_NS:
            self.counters["bad_stamp"] += 1
            return None
        if self._sequencer is not None:
            seq = self._sequencer.seq(stamp)
            if seq is None:
                self.counters["slot_conflict"] += 1
                return None
        else:  # executed commands: TCPROS delivers in order, so arrival order is tick order
            seq, self._count = self._count, self._count + 1
        return encode(Command(seq=seq, sent_ns=stamp, joints=joints, gripper=0.0))

    def close(self) -> None:
        self._subscriber.unregister()


class _RosOutbox(Outbox):
    """Datagrams -> JointState (commands), JointTrajectory (executed) or String (text)."""

    def __init__(self, rospy, topic: str, channel: str, joint_names, period_s: float,
                 queue_size: int) -> None:
        self.address = topic
        self._rospy = rospy
        JointState, JointTrajectory, JointTrajectoryPoint, String = _messages()
        self._types = (JointState, JointTrajectory, JointTrajectoryPoint, String)
        self._channel = channel
        self._names = list(joint_names)
        self._time_from_start = rospy.Duration.from_sec(period_s)
        message_type = {"commands": JointState, "executed": JointTrajectory,
                        "text": String}[channel]
        self._publisher = rospy.Publisher(topic, message_type, queue_size=queue_size,
                                          tcp_nodelay=True)
        self._last_publish = 0.0

    def _message(self, datagram: bytes):
        JointState, JointTrajectory, JointTrajectoryPoint, _ = self._types
        command = peek(datagram)
        positions = command.joints.tolist()
        if self._channel == "commands":
            message = JointState(name=self._names, position=positions)
            message.header.stamp = self._rospy.Time(nsecs=int(command.sent_ns))
            return message
        point = JointTrajectoryPoint(positions=positions, time_from_start=self._time_from_start)
        return JointTrajectory(joint_names=self._names, points=[point])  # stamp 0: start now

    def send(self, datagram: bytes) -> None:
        try:  # the Outbox contract: OSError, whatever rospy or the translation raised
            self._publisher.publish(self._message(datagram))
        except Exception as exc:
            raise OSError(f"ROS publish on {self.address!r} failed: {exc}") from None
        self._last_publish = time.monotonic()

    def send_text(self, text: str) -> None:
        try:
            self._publisher.publish(self._types[3](data=text))
        except Exception as exc:
            raise OSError(f"ROS publish on {self.address!r} failed: {exc}") from None

    def wait_ready(self, timeout_s: float = 5.0) -> bool:
        return wait_until(lambda: self._publisher.get_num_connections() > 0, timeout_s)

    def close(self) -> None:
        linger(self._last_publish, _CLOSE_LINGER_S)  # rospy publishes from its own queue
        self._publisher.unregister()


class Ros1Transport(Transport):
    """Topics of this process's ROS node (started on first use)."""

    kind = "ros1"

    def __init__(self, config: TransportConfig) -> None:
        super().__init__(config)
        self.rospy = import_rospy()
        ensure_node(self.rospy, config.ros_node)
        self._boxes: list = []

    def inbox(self, address, channel="commands", period_s=0.02, name="listen"):
        JointState, JointTrajectory, _, _ = _messages()
        cfg = self.config
        if channel == "commands":
            message_type = JointState if cfg.ros_input_type == "JointState" else JointTrajectory
            sequencer = StampSequencer(period_s)
        else:
            message_type, sequencer = JointTrajectory, None
        box = _RosInbox(self.rospy, _check_topic(address, name), message_type,
                        _JointPicker(cfg.ros_joint_names), cfg.ros_queue_size, sequencer)
        self._boxes.append(box)
        return box

    def outbox(self, address, channel="commands", period_s=0.02, name="target"):
        box = _RosOutbox(self.rospy, _check_topic(address, name), channel,
                         self.config.ros_joint_names, period_s, self.config.ros_queue_size)
        self._boxes.append(box)
        return box

    def close(self) -> None:
        for box in self._boxes:
            try:
                box.close()
            except Exception:
                pass
        self._boxes.clear()
