"""Link emulator: a proxy that delays or drops each command like a seeded channel model.

It sits on any transport (:mod:`foreco.runtime.transport`): a UDP proxy, a Zenoh subscriber
that republishes on another key, or a ROS 1 relay between two topics.

The impairment of a datagram is decided by its sequence number (read from the header), from a
per-command delay array drawn once from the seed: ``delays[seq]`` seconds, ``inf`` = dropped.
Two runs with the same seed therefore impair the same commands, whatever the timing. A
datagram whose header cannot be read (or whose seq is beyond the array) is forwarded at once,
unchanged, so the agent sees and counts it. Delayed datagrams wait in a heap; a scheduler
thread releases each at ``receive time + delay``.

Modes (:class:`LinkConfig`)
---------------------------
``perfect``   forward everything at once.
``bursts``    ``n_bursts`` bursts of exactly ``burst_len`` consecutive losses, at least
              ``min_gap`` delivered commands apart, none in the first ``margin``
              (:func:`foreco.channel.burst_losses`; the paper's controlled experiment).
``gilbert``   Gilbert-Elliott bursts (``p_good_to_bad``, ``p_bad_to_good``).
``wifi``      the 802.11 model with an interferer (``stations``, ``p_if``, ``t_if_s``) and the
              AP queue (``queue_size``, ``transport_delay_s``): a jammer-like channel.
``trace``     a recorded delay trace (``trace_file``; :func:`foreco.channel.load_delay_trace`).
"""

from __future__ import annotations

import heapq
import itertools
import struct
import threading
from dataclasses import asdict, dataclass

import numpy as np

from foreco.errors import ConfigError
from foreco.runtime.clock import monotonic_ns, sleep_until_ns
from foreco.runtime.protocol import HEADER_SIZE, MAGIC
from foreco.runtime.transport import as_transport, bound_address

__all__ = ["LINK_MODES", "Link", "LinkConfig", "link_delays"]

LINK_MODES = ("perfect", "bursts", "gilbert", "wifi", "trace")
_SEQ = struct.Struct("<Q")


@dataclass(frozen=True)
class LinkConfig:
    """Channel model of the link emulator; see the module docstring for the modes."""

    mode: str = "perfect"
    seed: int = 0
    n_commands: int = 1500
    period_s: float = 0.02
    burst_len: int = 10
    n_bursts: int = 5
    min_gap: int = 25
    margin: int = 25
    p_good_to_bad: float = 0.01
    p_bad_to_good: float = 0.1
    stations: int = 25
    p_if: float = 0.3
    t_if_s: float = 0.01
    queue_size: int = 10
    transport_delay_s: float = 0.0
    profile: str = "802.11g"
    trace_file: str | None = None

    def __post_init__(self) -> None:
        if self.mode not in LINK_MODES:
            raise ConfigError(f"'link.mode' must be one of {list(LINK_MODES)}, got {self.mode!r}")
        if isinstance(self.n_commands, bool) or not isinstance(self.n_commands, int) \
                or self.n_commands < 1:
            raise ConfigError(f"'link.n_commands' must be an int >= 1, got {self.n_commands!r}")
        if not float(self.period_s) > 0:
            raise ConfigError(f"'link.period_s' must be > 0, got {self.period_s!r}")
        if self.mode == "trace" and not self.trace_file:
            raise ConfigError("'link.mode' is 'trace' but no 'link.trace_file' was given")

    def to_dict(self) -> dict:
        """Plain data for reports."""
        return asdict(self)


def link_delays(config: LinkConfig) -> np.ndarray:
    """Per-command delay in seconds (``inf`` = dropped), shape (n_commands,), from the seed."""
    n, rng = config.n_commands, np.random.default_rng(config.seed)
    if config.mode == "perfect":
        return np.zeros(n)
    if config.mode == "bursts":
        from foreco.channel import burst_losses

        return burst_losses(n, config.burst_len, config.n_bursts, rng, margin=config.margin,
                            min_gap=config.min_gap)
    if config.mode == "gilbert":
        from foreco.channel import gilbert_elliott

        return gilbert_elliott(n, config.p_good_to_bad, config.p_bad_to_good, rng)
    if config.mode == "wifi":
        from foreco.channel import command_delays, ieee80211_model

        model = ieee80211_model(config.profile, n_stations=config.stations, p_if=config.p_if,
                                t_if_s=config.t_if_s, period_s=config.period_s)
        return command_delays(model, n, config.period_s, config.queue_size,
                              config.transport_delay_s, rng)
    from foreco.channel import load_delay_trace, trace_delays

    return trace_delays(load_delay_trace(config.trace_file), n, rng, period_s=config.period_s)


def burst_count_for(n_commands: int, burst_len: int, wanted: int = 5, min_gap: int = 25,
                    margin: int = 25) -> int:
    """The most bursts, up to ``wanted``, that fit ``n_commands`` (>= 1 when any fits)."""
    fit = (n_commands - margin) // (burst_len + min_gap)
    return max(0, min(int(wanted), int(fit)))


class Link:
    """Proxy from ``listen`` to ``target``, impairing by sequence number.

    Parameters
    ----------
    config : LinkConfig
    target : str or (host, port)
        The agent.
    listen : str or (host, port)
        Where the controller sends (UDP port 0: a free port, see :attr:`address`).
    delays_s : ndarray, optional
        Precomputed delays (default :func:`link_delays`).
    transport : Transport, TransportConfig or str, optional
        Default UDP; a Transport instance is used and left open.

    Attributes
    ----------
    counts : dict
        ``received``, ``forwarded``, ``delayed``, ``dropped``, ``passthrough`` (unreadable or
        beyond the delay array, forwarded unchanged); :meth:`run` adds the inbox's own drops
        as ``transport_<reason>``.
    """

    def __init__(self, config: LinkConfig, target, listen="127.0.0.1:0", delays_s=None,
                 transport=None) -> None:
        self.config = config
        self.delays_s = link_delays(config) if delays_s is None else np.asarray(delays_s, float)
        self._delay_ns = [None if not np.isfinite(d) else int(round(d * 1e9))
                          for d in self.delays_s]
        self.transport, self._owns_transport = as_transport(transport)
        period = config.period_s
        self.inbox = self.outbox = None
        try:
            self.inbox = self.transport.inbox(listen, "commands", period, "listen")
            self.outbox = self.transport.outbox(target, "commands", period, "target")
        except BaseException:
            self._close()
            raise
        self.address = bound_address(self.inbox)
        self.endpoint = self.inbox.address
        self.target = self.outbox.address
        self.counts = dict.fromkeys(("received", "forwarded", "delayed", "dropped",
                                     "passthrough"), 0)
        self._heap: list = []
        self._order = itertools.count()
        self._wake = threading.Condition()
        self._stop = threading.Event()

    def stop(self) -> None:
        """Ask :meth:`run` to return."""
        self._stop.set()
        with self._wake:
            self._wake.notify()

    def run(self) -> dict:
        """Proxy until :meth:`stop`; returns the counts."""
        releaser = threading.Thread(target=self._release, name="link-release", daemon=True)
        releaser.start()
        inbox = self.inbox
        try:
            while not self._stop.is_set():
                if inbox.wait(0.05):
                    for data, received_ns in inbox.drain(256):
                        self._impair(data, received_ns)
        finally:
            self.stop()
            releaser.join(timeout=1.0)
            self._close()
        # what the transport itself dropped (a ROS slot conflict, a full queue) counts too
        return {**self.counts, **{f"transport_{k}": v for k, v in inbox.counters.items() if v}}

    def _close(self) -> None:
        for box in (self.inbox, self.outbox):
            if box is not None:
                box.close()
        if self._owns_transport:
            self.transport.close()
            self._owns_transport = False

    def _impair(self, data: bytes, now: int) -> None:
        counts = self.counts
        counts["received"] += 1
        seq = -1
        if len(data) >= HEADER_SIZE and data[:2] == MAGIC:
            # the channel model is indexed by command number: ROS numbers from its seq_origin
            seq = _SEQ.unpack_from(data, 8)[0] - self.inbox.seq_origin
        if not 0 <= seq < len(self._delay_ns):
            counts["passthrough"] += 1
            self._send(data)
            return
        delay = self._delay_ns[seq]
        if delay is None:
            counts["dropped"] += 1
        elif delay <= 0:
            self._send(data)
        else:
            counts["delayed"] += 1
            with self._wake:
                heapq.heappush(self._heap, (now + delay, next(self._order), data))
                self._wake.notify()

    def _send(self, data: bytes) -> None:
        try:
            self.outbox.send(data)
            self.counts["forwarded"] += 1
        except OSError:
            pass

    def _release(self) -> None:
        heap = self._heap
        while True:
            with self._wake:
                while not heap and not self._stop.is_set():
                    self._wake.wait(0.1)
                if self._stop.is_set() and not heap:
                    return
                due = heap[0][0] if heap else None
                if due is not None and due - monotonic_ns() > 2_000_000:
                    self._wake.wait((due - monotonic_ns() - 1_000_000) / 1e9)
                    continue
            if due is None:
                continue
            sleep_until_ns(due)
            with self._wake:
                _, _, data = heapq.heappop(heap)
            self._send(data)
            if self._stop.is_set():
                with self._wake:
                    heap.clear()
                return
