"""The pieces every transport shares: its configuration, the inbox/outbox/transport interfaces,
and the callback-fed :class:`QueueInbox`.

:mod:`foreco.runtime.transport` (UDP and :func:`~foreco.runtime.transport.open_transport`) and
the optional transports (:mod:`foreco.runtime.zenoh_transport`, :mod:`foreco.runtime.ros1`)
all build on this module, which imports none of them: ``open_transport`` imports an optional
transport lazily, and that one imports only this base, so there is no import circle. Every
name here is re-exported by :mod:`foreco.runtime.transport`.

An :class:`Inbox` is polled by the component's own loop: ``wait(timeout)`` then ``drain()``,
which returns ``(datagram, receive time on CLOCK_MONOTONIC in ns)`` pairs. Transports that
deliver on their own threads (Zenoh, rospy) stamp the receive time in their callback and
queue the datagram in a bounded queue; a full queue drops the oldest datagram and counts it
(``counters["overflow"]``), so a flood cannot grow memory or delay a tick.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass

from foreco.errors import ConfigError
from foreco.runtime.clock import monotonic_ns

__all__ = ["NIRYO_JOINT_NAMES", "TRANSPORTS", "Inbox", "Outbox", "QueueInbox", "Transport",
           "TransportConfig", "default_address", "linger", "wait_until"]


TRANSPORTS = ("udp", "zenoh", "ros1")

#: Joint names of the Niryo One (niryo_one_ros), the ROS adapter's default.
NIRYO_JOINT_NAMES = ("joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6")

#: Where each role talks when no address is given, per transport.
_DEFAULTS = {
    "zenoh": {"commands": "foreco/robot0/cmd", "executed": "foreco/robot0/exec",
              "status": "foreco/robot0/status", "telemetry": "foreco/robot0/telemetry"},
    "ros1": {"commands": "/foreco/cmd",
             "executed": "/niryo_one_follow_joint_trajectory_controller/command",
             "status": "/foreco/status", "telemetry": "/foreco/telemetry"},
}

_INBOX_CAPACITY = 4096  # datagrams queued by a callback transport before the oldest is dropped


def default_address(kind: str, role: str) -> str | None:
    """The default address of ``role`` (commands, executed, status, telemetry) on ``kind``."""
    return _DEFAULTS.get(kind, {}).get(role)


@dataclass(frozen=True)
class TransportConfig:
    """Which transport, and how to reach its peers.

    Parameters
    ----------
    kind : str
        ``udp``, ``zenoh`` or ``ros1``.
    zenoh_mode : str
        ``peer`` (default: no router needed) or ``client`` (through the routers in
        ``zenoh_connect``).
    zenoh_listen, zenoh_connect : tuple of str
        Zenoh endpoints, e.g. ``("tcp/127.0.0.1:7447",)``: where this process accepts peers,
        and which peers (or routers) it connects to.
    zenoh_multicast : bool
        Multicast scouting (off: only the explicit endpoints are used, which keeps tests and
        deployments on the addresses they name).
    ros_node : str
        ROS node name (made unique with a suffix).
    ros_joint_names : tuple of str
        Joint names of the ROS messages, in the order of the command vector.
    ros_input_type : str
        ``JointState`` or ``JointTrajectory``: what the operator publishes.
    ros_queue_size : int
        rospy publisher/subscriber queue size.
    """

    kind: str = "udp"
    zenoh_mode: str = "peer"
    zenoh_listen: tuple = ()
    zenoh_connect: tuple = ()
    zenoh_multicast: bool = False
    ros_node: str = "foreco"
    ros_joint_names: tuple = NIRYO_JOINT_NAMES
    ros_input_type: str = "JointState"
    ros_queue_size: int = 100

    def __post_init__(self) -> None:
        if self.kind not in TRANSPORTS:
            raise ConfigError(f"'transport' must be one of {list(TRANSPORTS)}, got {self.kind!r}")
        if self.zenoh_mode not in ("peer", "client"):
            raise ConfigError(f"'zenoh_mode' must be 'peer' or 'client', got {self.zenoh_mode!r}")
        for name in ("zenoh_listen", "zenoh_connect", "ros_joint_names"):
            value = getattr(self, name)
            if isinstance(value, str) or not all(isinstance(v, str) and v for v in value):
                raise ConfigError(f"'{name}' must be a list of non-empty strings, got {value!r}")
        if self.kind == "zenoh" and self.zenoh_mode == "client" and not self.zenoh_connect:
            raise ConfigError("'zenoh_mode' is 'client' but 'zenoh_connect' names no router")
        if not self.ros_joint_names or len(set(self.ros_joint_names)) != len(self.ros_joint_names):
            raise ConfigError(f"'ros_joint_names' must be distinct names, got "
                              f"{self.ros_joint_names!r}")
        if self.ros_input_type not in ("JointState", "JointTrajectory"):
            raise ConfigError(f"'ros_input_type' must be 'JointState' or 'JointTrajectory', "
                              f"got {self.ros_input_type!r}")
        if isinstance(self.ros_queue_size, bool) or not isinstance(self.ros_queue_size, int) \
                or self.ros_queue_size < 1:
            raise ConfigError(f"'ros_queue_size' must be an int >= 1, got {self.ros_queue_size!r}")

    def to_dict(self) -> dict:
        """Plain data for summaries."""
        import dataclasses

        return dataclasses.asdict(self)


# ------------------------------------------------------------------------------ interfaces
class Inbox:
    """Datagrams arriving at one address; polled by its owner's loop.

    Attributes
    ----------
    address : str
        Printable address (``HOST:PORT``, key expression or topic).
    counters : dict of str to int
        Transport-level drops: ``overflow`` (queue full); Zenoh ``too_long`` (a payload larger
        than any datagram); for ROS the messages that could not be turned into a datagram
        (``missing_joints``, ``no_points``, ``bad_message``, ``bad_stamp``, ``slot_conflict``),
        and ``unstamped`` (delivered, numbered from the receipt time).
    seq_origin : int
        Sequence number of the first command of a stream on this transport (ROS numbers
        commands from their stamps, from ``seq_origin`` up; see :mod:`foreco.runtime.ros1`).
    """

    address: str = ""
    seq_origin: int = 0

    def __init__(self) -> None:
        self.counters: dict[str, int] = {"overflow": 0}

    def wait(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` until something can be drained; True if so."""
        raise NotImplementedError

    def drain(self, limit: int = 256) -> list[tuple[bytes, int]]:
        """Up to ``limit`` ``(datagram, receive monotonic ns)`` pairs, oldest first."""
        raise NotImplementedError

    def close(self) -> None:
        """Stop receiving."""


def wait_until(condition, timeout_s: float, interval_s: float = 0.01) -> bool:
    """Poll ``condition()`` until it is true (True) or ``timeout_s`` has passed (False)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(interval_s)
    return False


def linger(last_send_s: float, linger_s: float) -> None:
    """Sleep until ``linger_s`` after ``last_send_s`` (time.monotonic): pub/sub libraries send
    from their own threads, and closing a publisher at once loses what is still queued."""
    left = last_send_s + linger_s - time.monotonic()
    if left > 0:
        time.sleep(left)


class Outbox:
    """Where one component sends: ``send(datagram)`` raises ``OSError`` when it cannot."""

    address: str = ""

    def send(self, datagram: bytes) -> None:
        raise NotImplementedError

    def send_text(self, text: str) -> None:
        """Status and telemetry lines (UTF-8 payload; ``std_msgs/String`` on ROS)."""
        self.send(text.encode())

    def wait_ready(self, timeout_s: float = 5.0) -> bool:
        """Wait until a subscriber is connected (pub/sub transports lose earlier messages)."""
        return True

    def close(self) -> None:
        """Stop sending."""


class QueueInbox(Inbox):
    """An inbox fed by callbacks on another thread: a bounded deque plus a wake-up event."""

    def __init__(self, address: str, capacity: int = _INBOX_CAPACITY) -> None:
        super().__init__()
        self.address = address
        self._items: collections.deque = collections.deque()
        self._capacity = int(capacity)
        self._event = threading.Event()
        self._lock = threading.Lock()

    def put(self, datagram: bytes, received_ns: int | None = None) -> None:
        """Queue one datagram (called from the transport's thread)."""
        stamp = monotonic_ns() if received_ns is None else received_ns
        with self._lock:
            if len(self._items) >= self._capacity:
                self._items.popleft()
                self.counters["overflow"] += 1
            self._items.append((datagram, stamp))
        self._event.set()

    def wait(self, timeout_s: float) -> bool:
        if self._items:
            return True
        self._event.clear()
        if self._items:  # a put between the check and the clear
            return True
        return self._event.wait(max(0.0, timeout_s))

    def drain(self, limit: int = 256) -> list[tuple[bytes, int]]:
        out = []
        with self._lock:
            items = self._items
            while items and len(out) < limit:
                out.append(items.popleft())
        return out


class Transport:
    """Opens inboxes and outboxes on one transport; ``close()`` releases its session."""

    kind = ""

    def __init__(self, config: TransportConfig) -> None:
        self.config = config

    def inbox(self, address, channel: str = "commands", period_s: float = 0.02,
              name: str = "listen") -> Inbox:
        """Receive on ``address`` (``channel``: commands or executed)."""
        raise NotImplementedError

    def outbox(self, address, channel: str = "commands", period_s: float = 0.02,
               name: str = "target") -> Outbox:
        """Send to ``address`` (``channel``: commands, executed or text)."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the session (Zenoh session, ROS publishers and subscribers)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
