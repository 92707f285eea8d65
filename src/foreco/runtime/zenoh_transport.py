"""Zenoh transport: protocol datagrams as Zenoh samples on per-robot key expressions.

The payload of every sample is the exact datagram of :mod:`foreco.runtime.protocol`, so the
HMAC authentication, the limits and the replay window work as over UDP (Zenoh's own TLS and
access control can be added in its config; foreco does not rely on them).

Key expressions, per robot (``robot0`` by default; the CLI's ``--listen``/``--target``/
``--robot`` take any key expression)::

    foreco/<robot>/cmd        operator -> agent (or -> link -> agent)
    foreco/<robot>/exec       agent -> robot driver
    foreco/<robot>/status     agent: one line per tick (ON_TIME, FORECAST, HOLD, ...)
    foreco/<robot>/telemetry  agent: a JSON summary every telemetry_interval_s

Sessions run in *peer* mode with explicit endpoints (``zenoh_listen``: where this process
accepts peers; ``zenoh_connect``: which peers it dials) and multicast scouting off, so two
processes find each other without a router and without reaching any other address; gossip
scouting is off too, so only the named endpoints are used. ``zenoh_mode = "client"`` with
``zenoh_connect = ["tcp/ROUTER:7447"]`` goes through a router instead.

Publishers are declared ``express`` (no batching: a command is sent when it is put, which is
what a 20 ms control loop needs) with the ``DROP`` congestion control (a command that cannot be
sent soon is worth nothing later; the agent's deadline rule covers it): a put waits up to 5 ms
for room in a 16-batch transmission queue (Zenoh's defaults, 2 batches and 1 ms, dropped
commands whenever the sending thread was a millisecond late on this 2-core machine).
"""

from __future__ import annotations

import json
import time

from foreco.errors import ConfigError
from foreco.runtime.clock import monotonic_ns
from foreco.runtime.protocol import MAX_DATAGRAM_SIZE
from foreco.runtime.transport_base import (Outbox, QueueInbox, Transport, TransportConfig,
                                           linger, wait_until)

__all__ = ["ZenohTransport", "zenoh_config"]

_CLOSE_LINGER_S = 0.2
_TX_QUEUE_BATCHES = 16
_DROP_WAIT_US = 5000


def _zenoh():
    try:
        import zenoh
    except ImportError:  # pragma: no cover - the extra is part of the test install
        raise ConfigError("transport 'zenoh' needs the Zenoh Python API: "
                          "pip install 'foreco[zenoh]' (eclipse-zenoh)") from None
    return zenoh


def zenoh_config(config: TransportConfig) -> dict:
    """The Zenoh session configuration (JSON5 mapping) for ``config``."""
    return {
        "mode": config.zenoh_mode,
        "listen": {"endpoints": list(config.zenoh_listen)},
        "connect": {"endpoints": list(config.zenoh_connect)},
        "scouting": {"multicast": {"enabled": bool(config.zenoh_multicast)},
                     "gossip": {"enabled": False}},
        # Zenoh's defaults (2 batches, drop after 1 ms) drop commands when the sending thread
        # is a millisecond late, which a loaded 2-core host is; a put now waits up to a
        # quarter of a 20 ms period for room in 16 batches, then the command is dropped
        "transport": {"link": {"tx": {"queue": {
            "size": {"data": _TX_QUEUE_BATCHES},
            "congestion_control": {"drop": {"wait_before_drop": _DROP_WAIT_US}}}}}},
    }


def _check_key_expr(address, name: str) -> str:
    text = str(address or "")
    if not text or text.startswith("/") or text.endswith("/") or "//" in text:
        raise ConfigError(f"'{name}' must be a Zenoh key expression such as "
                          f"'foreco/robot0/cmd', got {address!r}")
    return text


class _ZenohOutbox(Outbox):
    def __init__(self, session, key: str, zenoh) -> None:
        self.address = key
        self._last_put = 0.0
        self._publisher = session.declare_publisher(
            key, express=True, congestion_control=zenoh.CongestionControl.DROP)

    def send(self, datagram: bytes) -> None:
        try:
            self._publisher.put(datagram)
        except Exception as exc:  # zenoh raises its own ZError on a closed session
            raise OSError(f"zenoh put on {self.address!r} failed: {exc}") from None
        self._last_put = time.monotonic()

    def wait_ready(self, timeout_s: float = 5.0) -> bool:
        def matching() -> bool:
            status = self._publisher.matching_status  # a bool, or an object with .matching
            return bool(getattr(status, "matching", status))

        return wait_until(matching, timeout_s)

    def close(self) -> None:
        linger(self._last_put, _CLOSE_LINGER_S)  # the session sends from its own threads
        try:
            self._publisher.undeclare()
        except Exception:
            pass


class _ZenohInbox(QueueInbox):
    def __init__(self, session, key: str) -> None:
        super().__init__(key)
        self.counters["too_long"] = 0
        self._subscriber = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample) -> None:
        # runs on a Zenoh thread: stamp first; refuse what no datagram can be before copying
        # it, so a peer cannot fill the queue with large payloads
        received = monotonic_ns()
        try:
            payload = sample.payload
            if len(payload) > MAX_DATAGRAM_SIZE:
                self.counters["too_long"] += 1
                return
            self.put(payload.to_bytes(), received)
        except Exception:  # never let a sample take the callback thread down
            self.counters["bad_message"] = self.counters.get("bad_message", 0) + 1

    def close(self) -> None:
        try:
            self._subscriber.undeclare()
        except Exception:
            pass


class ZenohTransport(Transport):
    """One Zenoh session per transport; inboxes subscribe, outboxes publish."""

    kind = "zenoh"

    def __init__(self, config: TransportConfig) -> None:
        super().__init__(config)
        zenoh = self._zenoh = _zenoh()
        try:
            self.session = zenoh.open(zenoh.Config.from_json5(json.dumps(zenoh_config(config))))
        except Exception as exc:
            raise ConfigError(f"cannot open a Zenoh session (listen {list(config.zenoh_listen)}, "
                              f"connect {list(config.zenoh_connect)}): {exc}") from None
        self._boxes: list = []

    def inbox(self, address, channel="commands", period_s=0.02, name="listen"):
        box = _ZenohInbox(self.session, _check_key_expr(address, name))
        self._boxes.append(box)
        return box

    def outbox(self, address, channel="commands", period_s=0.02, name="target"):
        box = _ZenohOutbox(self.session, _check_key_expr(address, name), self._zenoh)
        self._boxes.append(box)
        return box

    def close(self) -> None:
        for box in self._boxes:
            box.close()
        self._boxes.clear()
        try:
            self.session.close()
        except Exception:
            pass
