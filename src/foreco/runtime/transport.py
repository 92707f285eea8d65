"""Transports of the live runtime: how datagrams travel between controller, link, agent, robot.

Every component of the runtime speaks the wire protocol of :mod:`foreco.runtime.protocol`
(one command = one datagram, authenticated or not). A *transport* carries those datagrams; the
components never see which one:

``udp``    one datagram per UDP packet; addresses are ``HOST:PORT``.
``zenoh``  one datagram per Zenoh sample (:mod:`foreco.runtime.zenoh_transport`, the ``zenoh``
           extra); addresses are key expressions such as ``foreco/robot0/cmd``; peer mode
           with explicit endpoints, or a router.
``ros1``   ROS 1 topics (:mod:`foreco.runtime.ros1`, rospy from Debian); addresses are topic
           names. ROS messages are translated at the edges: an inbox turns each
           ``sensor_msgs/JointState`` (or ``trajectory_msgs/JointTrajectory``) into a datagram,
           an outbox turns each datagram back into a message.

Two *channels* exist, because ROS gives them different message types: ``commands`` (operator
-> link -> agent: JointState by default) and ``executed`` (agent -> robot: a one-point
JointTrajectory, what the Niryo One's follow-joint-trajectory controller accepts). UDP and Zenoh
carry the same datagrams on both.

An :class:`Inbox` is polled by the component's own loop: ``wait(timeout)`` then ``drain()``,
which returns ``(datagram, receive time on CLOCK_MONOTONIC in ns)`` pairs. Transports that
deliver on their own threads (Zenoh, rospy) stamp the receive time in their callback and
queue the datagram in a bounded queue; a full queue drops the oldest datagram and counts it
(``counters["overflow"]``), so a flood cannot grow memory or delay a tick.
"""

from __future__ import annotations

import select
import socket

from foreco.runtime.clock import monotonic_ns
from foreco.runtime.net import bind_udp, format_endpoint, parse_endpoint, udp_sender
# the shared base, re-exported: ``from foreco.runtime.transport import TransportConfig`` etc.
from foreco.runtime.transport_base import (NIRYO_JOINT_NAMES, TRANSPORTS,  # noqa: F401
                                           Inbox, Outbox, QueueInbox, Transport,
                                           TransportConfig, default_address, linger,
                                           wait_until)

__all__ = ["NIRYO_JOINT_NAMES", "TRANSPORTS", "Inbox", "Outbox", "QueueInbox",
           "Transport", "TransportConfig", "UdpTransport", "as_transport", "bound_address",
           "default_address", "open_transport"]


# ------------------------------------------------------------------------------ UDP
class _UdpInbox(Inbox):
    def __init__(self, address, name: str) -> None:
        super().__init__()
        self.sock = bind_udp(address, name=name)
        self.sock.setblocking(False)
        self.bound = self.sock.getsockname()
        self.address = format_endpoint(self.bound)

    def wait(self, timeout_s: float) -> bool:
        readable, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        return bool(readable)

    def drain(self, limit: int = 256) -> list[tuple[bytes, int]]:
        out, recv = [], self.sock.recv
        for _ in range(limit):
            try:
                data = recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            out.append((data, monotonic_ns()))
        return out

    def close(self) -> None:
        self.sock.close()


class _UdpOutbox(Outbox):
    def __init__(self, address, name: str) -> None:
        self.target = parse_endpoint(address, name)
        self.address = format_endpoint(self.target)
        self._sock: socket.socket = udp_sender()

    def send(self, datagram: bytes) -> None:
        self._sock.sendto(datagram, self.target)

    def close(self) -> None:
        self._sock.close()


class UdpTransport(Transport):
    """Plain UDP: an inbox is a bound socket, an outbox an unbound one aimed at a target."""

    kind = "udp"

    def inbox(self, address, channel="commands", period_s=0.02, name="listen") -> Inbox:
        return _UdpInbox(address if address is not None else "127.0.0.1:0", name)

    def outbox(self, address, channel="commands", period_s=0.02, name="target") -> Outbox:
        return _UdpOutbox(address, name)


def open_transport(config: TransportConfig | str | None = None) -> Transport:
    """A transport for ``config`` (or its kind name); Zenoh and ROS are imported only here."""
    if config is None:
        config = TransportConfig()
    elif isinstance(config, str):
        config = TransportConfig(kind=config)
    if config.kind == "udp":
        return UdpTransport(config)
    if config.kind == "zenoh":
        from foreco.runtime.zenoh_transport import ZenohTransport

        return ZenohTransport(config)
    from foreco.runtime.ros1 import Ros1Transport

    return Ros1Transport(config)


def as_transport(transport) -> tuple[Transport, bool]:
    """``(transport, owned)``: a Transport is used as given (the caller closes it); a
    TransportConfig, a kind name or None opens a new one that the component owns and closes."""
    if isinstance(transport, Transport):
        return transport, False
    return open_transport(transport), True


def bound_address(inbox: Inbox):
    """What a component reports as its address: ``(host, port)`` on UDP, else the string."""
    return getattr(inbox, "bound", inbox.address)
