"""The FoReCo agent: between the network and the robot driver, one tick per period.

The agent receives commands on an inbox of its transport (UDP socket, Zenoh subscriber or ROS 1
topic: :mod:`foreco.runtime.transport`), validates each with the
:class:`~foreco.runtime.protocol.Decoder` (authentication, limits, replay window), offers the
valid ones to a :class:`~foreco.recovery.RecoveryCore` with their arrival time on the core's
clock, and once per period, at slot time + deadline, ticks the core and sends the executed
command to the robot (an outbox of the same transport, and/or a Python callback), the tick's
status to the status address and, every ``telemetry_interval_s``, a JSON telemetry line. Forged, tampered, replayed or malformed
datagrams never reach the core: they are counted by reason and dropped.

One thread runs everything: it waits on the inbox until the next slot time, draining
datagrams (a bounded batch at a time, so a flood cannot delay a tick by more than one batch),
and ticks every slot whose time has come, in order, logging each one. Ahead of a slot it calls
``RecoveryCore.prepare()`` once: a planning model's plan for a burst that the slot would start
is made then, not at the miss. A tick that runs more
than one period after its slot time is a *deadline miss* of the agent
(``agent_deadline_misses``): the robot would have missed a period whatever the network did.
Such a miss has two possible causes, told apart per tick: the agent's own processing (its
thread's CPU time from the tick's due time to its start: draining, decoding, a session opening,
earlier overdue ticks, garbage collection; read as the CPU time since the latest sample at or
before the due time, the samples being taken when the loop is ahead of schedule and at every
tick) or the host (the wait on the inbox woke late, or the thread was runnable but not
running). ``processing_misses`` counts the misses that the processing made:
the tick would have been within a period without it (lateness minus that CPU time <= one
period); ``processing`` gives its p50 / p99 / max per tick.

A growing index (``grow_index``): the on-time commands of a session, in their unbroken runs,
are kept while it runs; when it ends, a background thread copies the forecaster, adds the runs
(``extend``) and builds its search arrays; the next session to open takes that copy. So no tick
ever waits for the rebuild, and a session never changes model in the middle of a burst.

Sessions and the clock: see :mod:`foreco.runtime.clock`. The first valid command opens a
session: its send time, minus ``seq * period``, fixes the session's slot schedule; slots count
from that command's sequence number. A controller restart (the decoder's replay guard accepts
a sequence restart with a later send time) opens a new session. After ``idle_timeout_s``
without a valid command the session ends: the agent stops ticking, the robot keeps its last
set-point, and the summary records an ``idle`` event; with a fade policy the arm has already
faded, held and reported STOPPED (``fade.stop_after`` periods) before that.
"""

from __future__ import annotations

import collections
import json
import threading
import time
from time import thread_time_ns
from typing import Callable

import numpy as np

from foreco.errors import ConfigError
from foreco.runtime.agent_config import AgentConfig, AgentSetup, prepare_agent
from foreco.runtime.clock import (RecentSamples, Schedule, lateness_percentiles_us,
                                  monotonic_ns, wall_minus_monotonic_ns)
from foreco.runtime.protocol import Command, encode
from foreco.runtime.telemetry import TickLog, write_json_atomic
from foreco.runtime.transport import as_transport, bound_address

__all__ = ["Agent"]

_BATCH = 256  # datagrams drained between two clock checks
_STATUS_NAMES = ("ON_TIME", "FORECAST", "HOLD", "STOPPED", "REJOIN")  # by Status value
_CORE_COUNTERS = ("late", "duplicate", "out_of_window", "malformed", "limited", "resynced",
                  "piggybacked")
_FORECAST = _STATUS_NAMES.index("FORECAST")
#: forecast slots whose spread the summary keeps (the newest; an agent may tick for days)
SPREAD_SLOTS_KEPT = 10_000


class Agent:
    """A running FoReCo agent (build it, then call :meth:`run`; :meth:`stop` from anywhere).

    Parameters
    ----------
    config : AgentConfig or AgentSetup
        Settings, or what :func:`~foreco.runtime.agent_config.prepare_agent` already loaded.
    sink : callable, optional
        ``sink(slot, q_exec, status)`` called on every tick (embedding without a robot).
    transport : Transport, optional
        An open transport to use (and leave open); default: open ``config.transport``.

    Attributes
    ----------
    address : (str, int) or str
        The bound ``(host, port)`` on UDP, the key expression or topic otherwise.
    endpoint : str
        ``address`` as text.
    """

    def __init__(self, config: AgentConfig | AgentSetup,
                 sink: Callable[[int, np.ndarray, object], None] | None = None,
                 transport=None) -> None:
        from foreco.recovery import RecoveryCore
        from foreco.recovery.fast_tick import warm_up

        # imported now, not at the first command: an import holds the GIL for tens of ms
        self._core_class = RecoveryCore
        # every start-up check (model file, its period and joints, keys, policy) before any work
        setup = config if isinstance(config, AgentSetup) else prepare_agent(config)
        if setup.config.period_s is None:
            raise ConfigError("'agent.period_s' is not set: build the AgentSetup with "
                              "prepare_agent, which takes it from the model file")
        self.setup = setup
        self.config = cfg = setup.config
        # compile (or load from numba's cache) the core's fast tick now, not on the first tick
        self.fast_tick = warm_up(setup.forecaster, setup.policy, cfg.period_s)
        self.decoder = setup.decoder
        self.sink = sink
        self._period_ns = int(round(cfg.period_s * 1e9))
        deadline = cfg.period_s if cfg.deadline_s is None else cfg.deadline_s
        self._deadline_s = deadline
        self._deadline_ns = int(round(deadline * 1e9))
        self._offset_ns = wall_minus_monotonic_ns()
        # last: config errors come first
        self.transport, self._owns_transport = as_transport(
            cfg.transport if transport is None else transport)
        try:
            self._open_boxes(cfg)
        except BaseException:
            self._close_boxes()
            raise
        self._stop = threading.Event()
        try:
            self.log = TickLog(cfg.log_file, cfg.joint_count, cfg.flush_interval_s)
        except BaseException:
            self._close_boxes()
            raise
        self.received = 0
        self.ticks = 0
        self.status_counts: dict[str, int] = {}
        self.lateness_ns = RecentSamples()  # bounded: an agent may tick for days
        self.agent_deadline_misses = 0
        self.processing_misses = 0  # deadline misses the agent's own processing made
        self.processing_ns = RecentSamples()  # per tick: CPU time from its due time to its start
        # (monotonic ns, thread CPU ns) samples since the loop was last ahead of schedule
        self._cpu_marks: collections.deque = collections.deque()
        self.robot_sent = 0
        self.sessions = 0
        self.events: list[dict] = []
        self.core_totals = dict.fromkeys(_CORE_COUNTERS, 0)
        self.longest_burst = 0
        self.before_session = 0
        self._core = None
        self._gripper = 0.0
        self._accepted: set[int] = set()
        self._slot_base = 0  # agent slot number of the session's slot 0
        self.arrival_delay_ns: collections.deque = collections.deque(maxlen=10_000)
        self.text_send_errors = 0
        self.inbox_errors = 0
        self._next_telemetry_ns = 0
        # forecast spread (commands' unit, rad): per forecast slot with one, (slot, per joint)
        self.spread_slots: collections.deque = collections.deque(maxlen=SPREAD_SLOTS_KEPT)
        self.spread_slots_total = 0
        self.spread_max_rad: float | None = None  # the largest over the run
        self._line_spread: tuple[int, float] | None = None  # latest since the last line
        self.forecaster = setup.forecaster  # the index may grow: the next session's model
        self.index = IndexGrowth(self.forecaster) if cfg.grow_index else None
        if getattr(self.forecaster, "plans", False):
            warm_plans(self.forecaster)  # compile or load the plan now, not at a first miss

    def _open_boxes(self, cfg) -> None:
        transport, period = self.transport, cfg.period_s
        self._out = self._status = self._telemetry = None
        self.inbox = transport.inbox(cfg.listen_address, "commands", period, "agent.listen")
        self.address = bound_address(self.inbox)
        self.endpoint = self.inbox.address
        if cfg.robot:
            self._out = transport.outbox(cfg.robot, "executed", period, "agent.robot")
        if cfg.status:
            self._status = transport.outbox(cfg.status, "text", period, "agent.status")
        if cfg.telemetry:
            self._telemetry = transport.outbox(cfg.telemetry, "text", period, "agent.telemetry")

    def _close_boxes(self) -> None:
        for name in ("inbox", "_out", "_status", "_telemetry"):
            box = getattr(self, name, None)
            if box is not None:
                box.close()
        if self._owns_transport:
            self.transport.close()

    def wait_ready(self, timeout_s: float = 5.0) -> bool:
        """Wait until the robot's subscriber is connected (pub/sub transports)."""
        return self._out is None or self._out.wait_ready(timeout_s)

    # ------------------------------------------------------------------ control
    def stop(self) -> None:
        """Ask :meth:`run` to return (thread- and signal-safe)."""
        self._stop.set()

    def run(self, duration_s: float | None = None) -> dict:
        """Serve until :meth:`stop` (or ``duration_s``, or idle with ``exit_on_idle``); write the
        summary file and return the summary."""
        end = None if duration_s is None else monotonic_ns() + int(duration_s * 1e9)
        if self.config.freeze_gc:
            import gc

            gc.collect()
            gc.freeze()
        try:
            self._loop(end)
        finally:
            try:
                if self._core is not None:
                    self._end_session("stopped")
                self.log.close()
                summary = self.summary()
            finally:
                self._close_boxes()
            if self.config.summary_file:
                write_json_atomic(self.config.summary_file, summary)
        return summary

    # ------------------------------------------------------------------ loop
    def _loop(self, end_ns: int | None) -> None:
        inbox, idle_ns = self.inbox, int(self.config.idle_timeout_s * 1e9)
        marks = self._cpu_marks  # CPU time is per thread: sampled in the one that runs
        marks.clear()
        marks.append((monotonic_ns(), thread_time_ns()))
        while not self._stop.is_set():
            now = monotonic_ns()
            if end_ns is not None and now >= end_ns:
                return
            if self._core is not None:
                due = self._schedule.time_ns(self._next)
                if now >= due:
                    self._tick(now, due)
                    continue
                if now - self._last_valid_ns > idle_ns:
                    self._end_session("idle")
                    if self.config.exit_on_idle:
                        return
                    continue
                timeout = min(due - now, 100_000_000) / 1e9
            else:
                timeout = 0.1
            if self._core is not None and self._core.prepare():
                continue  # a plan made ahead of a miss: read the clock again before waiting
            # ahead of the next slot: the next tick's processing delay counts from here
            marks.clear()
            marks.append((now, thread_time_ns()))
            self.log.maybe_flush(now)
            if self._telemetry is not None and now >= self._next_telemetry_ns:
                self._send_telemetry(now)
            try:
                ready = inbox.wait(timeout)
            except (OSError, ValueError):  # e.g. a socket closed under us: keep ticking
                self.inbox_errors += 1
                self._stop.wait(timeout)
                continue
            if ready:
                self._drain(inbox)

    def _drain(self, inbox) -> None:
        decode = self.decoder.decode
        for data, received_ns in inbox.drain(_BATCH):
            self.received += 1
            command = decode(data)
            if command is not None:
                self._accept(command, received_ns)

    def _accept(self, command: Command, now_ns: int) -> None:
        restarts = self.decoder.guard.restarts
        if self._core is not None and restarts != self._restarts:
            self._end_session("restart")
        if self._core is None:
            self._open_session(command)
        self._last_valid_ns = now_ns
        self.arrival_delay_ns.append(now_ns + self._offset_ns - command.sent_ns)
        self._gripper = command.gripper
        slot = command.seq - self._seq0
        if slot < 0:
            self.before_session += 1
            return
        t_s = (now_ns - self._schedule.t0_ns) / 1e9
        if self._core.on_command(slot, command.joints, t_s, command.forecast):
            self._accepted.add(slot)
            if self.index is not None:
                self.index.arrived(slot, command.joints)

    def _open_session(self, command: Command) -> None:
        setup = self.setup
        if self.index is not None:
            grown = self.index.take()
            if grown is not None:
                self.forecaster = grown
                self.events.append({"event": "index grown", "slot": self.ticks,
                                    "windows": len(grown.last_)})
        self._core = self._core_class(self.forecaster, self.config.period_s, self._deadline_s,
                                      initial=np.array(command.joints), policy=setup.policy)
        self._seq0 = command.seq
        epoch_wall = command.sent_ns - self.config.clock_offset_ns  # send time of this command
        epoch_mono = epoch_wall - self._offset_ns
        self._schedule = Schedule(epoch_mono, self.config.period_s, self._deadline_ns)
        self._next = 0
        self._restarts = self.decoder.guard.restarts
        self._accepted.clear()
        self.sessions += 1
        self.events.append({"event": "session", "slot": self.ticks, "seq": int(command.seq),
                            "wall_ns": time.time_ns(), "due0_ns": self._schedule.time_ns(0)})

    def _end_session(self, reason: str) -> None:
        counters = self._core.counters
        for name in _CORE_COUNTERS:
            self.core_totals[name] += getattr(counters, name)
        self.longest_burst = max(self.longest_burst, counters.longest_burst)
        self.events.append({"event": reason, "slot": self.ticks, "wall_ns": time.time_ns(),
                            "session_ticks": self._next})
        self._core = None
        if self.index is not None:
            self.index.session_ended(self.forecaster)
        self.log.maybe_flush(1 << 62)

    def _tick(self, now_ns: int, due_ns: int) -> None:
        slot = self._next
        received = slot in self._accepted
        self._accepted.discard(slot)
        q, status = self._core.tick(slot)
        spread = self._core.forecast_spread if status == _FORECAST else None
        if self.index is not None:
            self.index.ticked(slot, received)
        self._next = slot + 1
        lateness = now_ns - due_ns
        self.lateness_ns.append(lateness)
        cpu = thread_time_ns()
        marks = self._cpu_marks  # the latest sample at or before the due time: CPU from there
        while len(marks) > 1 and marks[1][0] <= due_ns:
            marks.popleft()
        processing = cpu - marks[0][1]
        marks.append((now_ns, cpu))
        self.processing_ns.append(processing)
        if lateness > self._period_ns:
            self.agent_deadline_misses += 1
            if lateness - processing <= self._period_ns:
                self.processing_misses += 1
        name = _STATUS_NAMES[status]
        self.status_counts[name] = self.status_counts.get(name, 0) + 1
        if self._out is not None:
            try:
                self._out.send(encode(Command(seq=self.ticks, sent_ns=time.time_ns(), joints=q,
                                              gripper=self._gripper), key=self.setup.robot_key))
                self.robot_sent += 1
            except OSError:
                pass
        if self._status is not None:
            self._send_text(self._status, name)
        if self.sink is not None:
            self.sink(self.ticks, q, status)
        if spread is not None:
            self._note_spread(spread)
        self.log.write(self.ticks, self._seq0 + slot, name, received, lateness, q, spread)
        self.ticks += 1

    def _note_spread(self, spread: np.ndarray) -> None:
        """Keep the forecast spread of the slot now ticking (``self.ticks``)."""
        largest = float(np.max(spread))
        self.spread_slots.append((self.ticks, spread.tolist()))
        self.spread_slots_total += 1
        self._line_spread = (self.ticks, largest)
        if self.spread_max_rad is None or largest > self.spread_max_rad:
            self.spread_max_rad = largest

    # ------------------------------------------------------------------ telemetry
    def _send_text(self, box, text: str) -> None:
        try:
            box.send_text(text)
        except OSError:
            self.text_send_errors += 1

    def _send_telemetry(self, now_ns: int) -> None:
        """A short JSON line: counts only, so that building it never delays a tick."""
        self._next_telemetry_ns = now_ns + int(self.config.telemetry_interval_s * 1e9)
        counts = {name.lower(): n for name, n in self.status_counts.items()}
        line = {"wall_ns": time.time_ns(), "ticks": self.ticks, "sessions": self.sessions,
                "received": self.received, "accepted": self.decoder.accepted,
                "rejected": self.decoder.rejected, "robot_sent": self.robot_sent,
                "agent_deadline_misses": self.agent_deadline_misses, **counts}
        # the latest forecast slot with a spread since the previous line: its largest joint
        latest, self._line_spread = self._line_spread, None
        line["spread_max_rad"] = None if latest is None else latest[1]
        line["spread_slot"] = None if latest is None else latest[0]
        self._send_text(self._telemetry, json.dumps(line))

    def spread_record(self) -> dict:
        """The summary's ``forecast_spread``: the newest :data:`SPREAD_SLOTS_KEPT` forecast
        slots with a spread, as columns (``slot``: agent slot numbers; ``spread_rad``: per
        joint; ``spread_max_rad``: the largest joint), ``total`` of them over the run."""
        slots = [slot for slot, _ in self.spread_slots]
        per_joint = [values for _, values in self.spread_slots]
        return {"slot": slots, "spread_rad": per_joint,
                "spread_max_rad": [max(values) for values in per_joint],
                "total": self.spread_slots_total, "kept": len(slots)}

    def summary(self) -> dict:
        """Telemetry: counts (every tick has exactly one status), rejections, jitter."""
        from foreco._version import __version__

        totals = dict(self.core_totals)
        longest = self.longest_burst
        if self._core is not None:
            for name in _CORE_COUNTERS:
                totals[name] += getattr(self._core.counters, name)
            longest = max(longest, self._core.counters.longest_burst)
        statuses = {name.lower(): self.status_counts.get(name, 0)
                    for name in ("ON_TIME", "FORECAST", "HOLD", "STOPPED", "REJOIN")}
        missed = self.ticks - statuses["on_time"] - statuses["rejoin"]
        return {
            "foreco_version": __version__,
            "config": self.config.to_dict(),
            "transport": self.transport.kind,
            "endpoint": self.endpoint,
            "policy": self.setup.policy.label(),
            "forecaster": repr(self.forecaster),
            "warnings": list(self.setup.warnings),
            "authenticated": self.setup.key is not None,
            "ticks": self.ticks,
            **statuses,
            "missed_slots": missed,
            "lost": max(0, missed - totals["late"]),
            **totals,
            "longest_burst": longest,
            "received": self.received,
            "accepted": self.decoder.accepted,
            "rejected": self.decoder.rejected,
            "rejections": {k: v for k, v in self.decoder.rejections.items() if v},
            "before_session": self.before_session,
            "robot_sent": self.robot_sent,
            "agent_deadline_misses": self.agent_deadline_misses,
            "processing_misses": self.processing_misses,
            "tick_lateness": lateness_percentiles_us(self.lateness_ns),
            "processing": lateness_percentiles_us(self.processing_ns),
            "fast_tick": self.fast_tick,
            "arrival_delay": lateness_percentiles_us(list(self.arrival_delay_ns)),
            "transport_drops": {k: v for k, v in self.inbox.counters.items() if v},
            "text_send_errors": self.text_send_errors,
            "inbox_errors": self.inbox_errors,
            "sessions": self.sessions,
            "events": self.events,
            "log_rows": self.log.rows,
            "spread_max_rad": self.spread_max_rad,
            "forecast_spread": self.spread_record(),
            "index": None if self.index is None else self.index.record(self.forecaster),
        }


def warm_plans(forecaster) -> None:
    """Make one short plan, so that the compiled search is loaded and its arrays are built
    before any tick needs them (the first plan otherwise costs milliseconds at a miss)."""
    d, lags = forecaster.n_features_, forecaster.history_length
    forecaster._plan(np.zeros((lags, d)), 2)


class IndexGrowth:
    """The agent's growing index: the runs of on-time commands of the running session, and the
    grown copy of the forecaster a background thread makes when the session ends."""

    def __init__(self, forecaster) -> None:
        self._min_run = forecaster.history_length + 2   # what extend() can index
        self._arrived: dict[int, np.ndarray] = {}
        self._run: list[np.ndarray] = []
        self._runs: list[np.ndarray] = []
        self._lock = threading.Lock()
        self._pending: list[np.ndarray] = []
        self._grown = None
        self._worker: threading.Thread | None = None
        self.segments_added = 0
        self.commands_added = 0
        self.growths = 0
        self.errors: list[str] = []

    def arrived(self, slot: int, joints: np.ndarray) -> None:
        self._arrived[slot] = np.array(joints, dtype=np.float64)

    def ticked(self, slot: int, on_time: bool) -> None:
        """Slot ``slot`` was ticked: its command extends the current run, or a miss ends it."""
        joints = self._arrived.pop(slot, None)
        if on_time and joints is not None:
            self._run.append(joints)
        else:
            self._end_run()

    def _end_run(self) -> None:
        if len(self._run) >= self._min_run:
            self._runs.append(np.vstack(self._run))
        self._run = []

    def session_ended(self, forecaster) -> None:
        """Hand the session's runs to the background thread (started if none runs)."""
        self._end_run()
        self._arrived.clear()
        runs, self._runs = self._runs, []
        if not runs:
            return
        with self._lock:
            self._pending += runs
            if self._worker is None or not self._worker.is_alive():
                self._worker = threading.Thread(target=self._grow, args=(forecaster,),
                                                name="foreco-index", daemon=True)
                self._worker.start()

    def _grow(self, forecaster) -> None:
        import copy

        while True:
            with self._lock:
                runs, self._pending = self._pending, []
                base = self._grown if self._grown is not None else forecaster
            if not runs:
                return
            try:
                grown = copy.deepcopy(base).extend(runs)
                warm_plans(grown)
            except Exception as exc:  # noqa: BLE001 - the agent keeps its current index
                self.errors.append(f"{type(exc).__name__}: {exc}")
                continue
            with self._lock:
                self._grown = grown
                self.growths += 1
                self.segments_added += len(runs)
                self.commands_added += sum(len(r) for r in runs)

    def take(self):
        """The grown forecaster if one is ready (then forgotten here), else None."""
        with self._lock:
            grown, self._grown = self._grown, None
        return grown

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait for the background growth (tests, shutdown); True if none is running."""
        worker = self._worker
        if worker is not None:
            worker.join(timeout_s)
        return worker is None or not worker.is_alive()

    def record(self, forecaster) -> dict:
        """The summary's ``index``."""
        return {"grow": True, "growths": self.growths, "segments_added": self.segments_added,
                "commands_added": self.commands_added,
                "windows_in_use": int(len(forecaster.last_)),
                "pending": self._grown is not None or bool(self._pending)
                or (self._worker is not None and self._worker.is_alive()),
                "errors": list(self.errors)}
