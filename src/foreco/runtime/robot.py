"""Emulated Niryo One driver: executed commands in, joint states recorded, nothing answered.

The robot runs its own periodic loop (``period_s``, drift-free). It starts when the first
command arrives, half a period after it, so that a command stream arriving once per period
with up to half a period of jitter is applied one command per robot period. At every period
it takes the newest command received since the last period (none: it keeps the set-point, as
the Niryo's trajectory controller holds its last point) and advances the
:class:`~foreco.runtime.servo.ServoModel` by one period. Each period is recorded: time since
the first period, the sequence number of the command applied (-1 if none was new), the
joint positions and velocities at the end of the period. Each command received is recorded
too (``arrivals``: its sequence number and receive time on CLOCK_MONOTONIC), which is how the
live runs measure the latency the agent adds.

The commands arrive on any transport (:mod:`foreco.runtime.transport`): UDP datagrams, Zenoh
samples, or ROS 1 ``trajectory_msgs/JointTrajectory`` messages on the Niryo One's command topic.

With ``output`` the record is written while the robot runs (:class:`JointStateWriter`), so a
crash, SIGKILL or power cut loses at most the last ``flush_s`` (1 s): a ``.csv`` gets the new rows
appended and flushed every ``flush_s``, a ``.npz`` is rewritten atomically every ``flush_s`` (or
less often, when a rewrite takes more than a tenth of that). However :meth:`RobotEmulator.run`
ends (its end, :meth:`~RobotEmulator.stop` on SIGTERM/Ctrl-C, an exception), the complete record
then replaces the file atomically.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from foreco.runtime.clock import Schedule, monotonic_ns
from foreco.runtime.protocol import Decoder
from foreco.runtime.transport import as_transport, bound_address
from foreco.runtime.servo import ServoConfig, ServoModel

__all__ = ["JointStateWriter", "RobotEmulator", "save_joint_states"]


class RobotEmulator:
    """Servo emulator behind an inbox (or fed in-process with :meth:`command`).

    Parameters
    ----------
    listen : str or (host, port), optional
        Where the agent sends executed commands (``HOST:PORT``, key expression or topic);
        None: in-process only.
    servo : ServoConfig, optional
    key : bytes, optional
        Key the agent tags its datagrams with (see ``robot_key_file``).
    initial : array_like of shape (d,), optional
        Pose at rest; default: the first command received.
    idle_timeout_s : float
        Stop after this long without a command (once started).
    transport : Transport, TransportConfig or str, optional
        Default UDP; a Transport instance is used and left open.
    output : path-like, optional
        Joint-state file (``.npz`` or ``.csv``) written while :meth:`run` runs and completed
        atomically when it returns (see :class:`JointStateWriter`).
    flush_s : float
        With ``output``: the most recording a crash may lose (s).
    """

    def __init__(self, listen="127.0.0.1:0", servo: ServoConfig | None = None,
                 key: bytes | None = None, initial=None, idle_timeout_s: float = 2.0,
                 transport=None, output=None, flush_s: float = 1.0) -> None:
        self.output = None if output is None else Path(output)
        self.flush_s = float(flush_s)
        if self.output is not None and not self.flush_s > 0:
            raise ValueError(f"'flush_s' must be > 0, got {flush_s!r}")
        self.servo = ServoModel(servo or ServoConfig())
        self.period_s = self.servo.period_s
        d = self.servo.n_joints
        self.decoder = Decoder(d, key=key)
        self.initial = None if initial is None else np.asarray(initial, dtype=np.float64)
        self.idle_timeout_s = float(idle_timeout_s)
        self.inbox = None
        self.address = self.endpoint = None
        self.transport, self._owns_transport = None, False
        if listen is not None:
            self.transport, self._owns_transport = as_transport(transport)
            try:
                self.inbox = self.transport.inbox(listen, "executed", self.period_s,
                                                  "robot.listen")
            except BaseException:
                if self._owns_transport:
                    self.transport.close()
                raise
            self.address = bound_address(self.inbox)
            self.endpoint = self.inbox.address
        self._lock = threading.Lock()
        self._latest: tuple[int, np.ndarray] | None = None
        self._first_ns: int | None = None
        self._last_ns = 0
        self._stop = threading.Event()
        self.received = 0
        self.arrivals: list[tuple[int, int]] = []
        self.times: list[float] = []
        self.seqs: list[int] = []
        self.positions: list[np.ndarray] = []
        self.velocities: list[np.ndarray] = []

    def stop(self) -> None:
        """Ask :meth:`run` to return."""
        self._stop.set()

    def command(self, seq: int, q, received_ns: int | None = None) -> None:
        """Hand a command over in-process (what a received datagram does)."""
        now = monotonic_ns() if received_ns is None else received_ns
        with self._lock:
            self.received += 1
            self.arrivals.append((int(seq), now))
            self._latest = (int(seq), np.array(q, dtype=np.float64))
            self._last_ns = now
            if self._first_ns is None:
                self._first_ns = now

    def run(self, duration_s: float | None = None) -> dict:
        """Emulate until :meth:`stop`, ``duration_s`` or the idle timeout; returns the record.

        With ``output`` the file is written as the robot goes and, however this returns
        (an exception included), completed atomically with every period recorded."""
        writer = None if self.output is None else \
            JointStateWriter(self, self.output, self.flush_s).start()
        try:
            self._run(duration_s)
        finally:
            try:
                if writer is not None:
                    writer.close()
            finally:
                if self.inbox is not None:
                    self.inbox.close()
                    if self._owns_transport:
                        self.transport.close()
                        self._owns_transport = False
        return self.record()

    def _run(self, duration_s: float | None) -> None:
        end = None if duration_s is None else monotonic_ns() + int(duration_s * 1e9)
        schedule, k = None, 0
        idle_ns = int(self.idle_timeout_s * 1e9)
        while not self._stop.is_set():
            now = monotonic_ns()
            if end is not None and now >= end:
                break
            if schedule is None and self._first_ns is not None:
                schedule = Schedule(self._first_ns, self.period_s, int(self.period_s * 5e8))
                if self.initial is None:
                    self.servo.reset(self._latest[1])
                else:
                    self.servo.reset(self.initial)
            if schedule is not None:
                due = schedule.time_ns(k)
                if now >= due:
                    self._step(k)
                    k += 1
                    continue
                if now - self._last_ns > idle_ns:
                    break
                timeout = min(due - now, 100_000_000) / 1e9
            else:
                timeout = 0.1
            self._wait(timeout)

    def _wait(self, timeout: float) -> None:
        if self.inbox is None:
            self._stop.wait(timeout)
            return
        if not self.inbox.wait(timeout):
            return
        for data, received_ns in self.inbox.drain(256):
            command = self.decoder.decode(data)
            if command is not None:
                self.command(command.seq, command.joints, received_ns)

    def _step(self, k: int) -> None:
        with self._lock:
            latest, self._latest = self._latest, None
        seq, q = (-1, None) if latest is None else latest
        state = self.servo.step(self.servo.setpoint if q is None else q)
        self.times.append(k * self.period_s)
        self.seqs.append(seq)
        self.positions.append(state.positions)
        self.velocities.append(state.velocities)

    def record(self, start: int = 0) -> dict:
        """``{"t_s", "seq", "q", "v"}`` arrays of the recorded periods (from period ``start``),
        and ``arrivals`` (n, 2): sequence number and monotonic receive time of every command
        received. Safe to call while :meth:`run` runs (a consistent snapshot)."""
        with self._lock:
            arrivals, received = list(self.arrivals), self.received
        return {**self._periods(start),
                "arrivals": np.array(arrivals, dtype=np.int64).reshape(-1, 2),
                "received": received, "rejected": self.decoder.rejected}

    def _periods(self, start: int = 0) -> dict:
        """``t_s``, ``seq``, ``q`` and ``v`` of the periods from ``start`` recorded so far."""
        d = self.servo.n_joints
        n = len(self.velocities)            # appended last in _step: every list has n rows
        start = min(int(start), n)
        return {"t_s": np.array(self.times[start:n], dtype=np.float64),
                "seq": np.array(self.seqs[start:n], dtype=np.int64),
                "q": np.array(self.positions[start:n], dtype=np.float64).reshape(-1, d),
                "v": np.array(self.velocities[start:n], dtype=np.float64).reshape(-1, d)}


class JointStateWriter:
    """Writes a running :class:`RobotEmulator`'s record to ``path`` as it grows.

    A background thread wakes every ``flush_s``: for a ``.csv`` it appends the periods
    recorded since and flushes them to the operating system (whole lines, one write), for a
    ``.npz`` it rewrites the file atomically with everything so far (waiting at least ten
    times as long as the last rewrite took, so a long recording costs the robot's loop little).
    The file exists from :meth:`start` on (the header, or an empty record). :meth:`close`
    replaces it atomically with the complete record (:func:`save_joint_states`).
    """

    def __init__(self, robot: RobotEmulator, path, flush_s: float = 1.0) -> None:
        self.robot, self.path, self.flush_s = robot, Path(path), float(flush_s)
        self._csv = self.path.suffix == ".csv"
        self._written = 0
        self._handle = None
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="joint-state-writer",
                                        daemon=True)

    def start(self) -> "JointStateWriter":
        if self._csv:
            self._handle = open(self.path, "w", encoding="utf-8", newline="")
            self._handle.write(_csv_head(self.robot.servo.n_joints) + "\n")
            self._handle.flush()
        else:
            save_joint_states(self.robot.record(), self.path)
        self._thread.start()
        return self

    def flush(self) -> None:
        """Write what was recorded since the last flush (``.csv``) or everything (``.npz``)."""
        if self._csv:
            part = self.robot._periods(self._written)
            if len(part["t_s"]):
                self._handle.write("".join(line + "\n" for line in _csv_rows(part)))
                self._handle.flush()
                self._written += len(part["t_s"])
        else:
            save_joint_states(self.robot.record(), self.path)

    def _loop(self) -> None:
        wait = self.flush_s
        while not self._done.wait(wait):
            began = time.monotonic()
            self.flush()
            wait = max(self.flush_s, 10.0 * (time.monotonic() - began))

    def close(self) -> Path:
        """Stop the thread and write the complete record atomically."""
        self._done.set()
        if self._thread.is_alive():
            self._thread.join()
        if self._handle is not None:
            self._handle.close()
            self._handle = None
        return save_joint_states(self.robot.record(), self.path)


def _csv_head(d: int) -> str:
    return ",".join(["t_s", "seq"] + [f"q{j}" for j in range(d)] + [f"v{j}" for j in range(d)])


def _csv_rows(record: dict) -> list[str]:
    return [",".join([f"{t:.6f}", str(s)] + [repr(x) for x in q] + [repr(x) for x in v])
            for t, s, q, v in zip(record["t_s"].tolist(), record["seq"].tolist(),
                                  record["q"].tolist(), record["v"].tolist())]


def save_joint_states(record: dict, path) -> Path:
    """Write a robot record to ``.npz`` (or ``.csv``) atomically."""
    import io

    from foreco.fileio import atomic_write_bytes, atomic_write_text

    path = Path(path)
    if path.suffix == ".csv":
        record = {k: np.asarray(record[k]) for k in ("t_s", "seq", "q", "v")}
        head = _csv_head(record["q"].shape[1])
        return atomic_write_text(path, "\n".join([head] + _csv_rows(record)) + "\n")
    buffer = io.BytesIO()
    np.savez(buffer, **{k: np.asarray(v) for k, v in record.items()})
    return atomic_write_bytes(path, buffer.getvalue())
