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
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from foreco.runtime.clock import Schedule, monotonic_ns
from foreco.runtime.protocol import Decoder
from foreco.runtime.transport import as_transport, bound_address
from foreco.runtime.servo import ServoConfig, ServoModel

__all__ = ["RobotEmulator", "save_joint_states"]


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
    """

    def __init__(self, listen="127.0.0.1:0", servo: ServoConfig | None = None,
                 key: bytes | None = None, initial=None, idle_timeout_s: float = 2.0,
                 transport=None) -> None:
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
        """Emulate until :meth:`stop`, ``duration_s`` or the idle timeout; returns the record."""
        try:
            self._run(duration_s)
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

    def record(self) -> dict:
        """``{"t_s", "seq", "q", "v"}`` arrays of the recorded periods, and ``arrivals``
        (n, 2): sequence number and monotonic receive time of every command received."""
        d = self.servo.n_joints
        return {"t_s": np.array(self.times), "seq": np.array(self.seqs, dtype=np.int64),
                "q": np.array(self.positions).reshape(-1, d),
                "v": np.array(self.velocities).reshape(-1, d),
                "arrivals": np.array(self.arrivals, dtype=np.int64).reshape(-1, 2),
                "received": self.received, "rejected": self.decoder.rejected}


def save_joint_states(record: dict, path) -> Path:
    """Write a robot record to ``.npz`` (or ``.csv``) atomically."""
    import io

    from foreco.fileio import atomic_write_bytes, atomic_write_text

    path = Path(path)
    if path.suffix == ".csv":
        d = record["q"].shape[1]
        head = ",".join(["t_s", "seq"] + [f"q{j}" for j in range(d)] + [f"v{j}" for j in range(d)])
        rows = [",".join([f"{t:.6f}", str(s)] + [repr(x) for x in q] + [repr(x) for x in v])
                for t, s, q, v in zip(record["t_s"], record["seq"], record["q"].tolist(),
                                      record["v"].tolist())]
        return atomic_write_text(path, "\n".join([head] + rows) + "\n")
    buffer = io.BytesIO()
    np.savez(buffer, **{k: np.asarray(v) for k, v in record.items()})
    return atomic_write_bytes(path, buffer.getvalue())
