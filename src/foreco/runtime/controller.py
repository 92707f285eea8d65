"""The remote controller: replays an operator's joint commands, one per period, over a transport
(UDP by default; Zenoh or ROS 1 ``sensor_msgs/JointState``, :mod:`foreco.runtime.transport`).

Command ``i`` is sent at ``t0 + i * period_s`` on the monotonic clock (a drift-free schedule,
:class:`foreco.runtime.clock.Schedule`), stamped with that scheduled time on the wall clock
(``t0`` mapped through ``time.time_ns() - time.monotonic_ns()``), sequence numbers from 0. The
stamp is when the command was due, not when a stalled sender got round to it: a controller
that runs late makes its commands late for the robot, and the deadline rule sees it; and a
sender catching up after a stall does not send stamps closer than a period, which would merge
slots on a transport that numbers commands from their stamps (ROS 1). With a key each datagram carries an HMAC tag;
with a forecaster it piggybacks the sender's ``forecast_steps``-step forecast made from the
true commands (:func:`foreco.recovery.policy.sender_forecasts`).
"""

from __future__ import annotations

import threading

from dataclasses import dataclass

import numpy as np

from foreco.errors import ConfigError
from foreco.runtime.clock import (Schedule, lateness_percentiles_us, monotonic_ns,
                                  wall_minus_monotonic_ns)
from foreco.runtime.protocol import Command, encode
from foreco.runtime.transport import as_transport

__all__ = ["Controller", "ControllerStats", "load_commands"]


def load_commands(source: str, start: int = 0, n_commands: int | None = None,
                  period_s: float = 0.02) -> np.ndarray:
    """Joint commands of shape (T, d) to replay.

    Parameters
    ----------
    source : str
        ``"inexperienced"`` / ``"experienced"``: the built-in synthetic operators of the
        experiments (cached on disk); ``"synthetic:PROFILE:N:SEED"``: a fresh synthetic operator
        of N commands; anything else: a trajectory file (:func:`foreco.data.load_trajectory`).
    start : int
        First command to replay.
    n_commands : int, optional
        How many commands (default: to the end).
    period_s : float
        Period of the built-in and synthetic operators.
    """
    from foreco.data import load_trajectory, synthetic_operator

    if source in ("inexperienced", "experienced"):
        from foreco.experiments.datasets import DatasetConfig, operator_dataset

        traj = operator_dataset(source, DatasetConfig(period_s=period_s))
    elif source.startswith("synthetic:"):
        parts = source.split(":")[1:] + ["", "", ""]
        try:
            n = int(parts[1] or 5000)
            seed = int(parts[2] or 0)
        except ValueError:
            raise ConfigError(f"'source' must be synthetic:PROFILE:N:SEED, got {source!r}") from None
        traj = synthetic_operator(profile=parts[0] or "inexperienced", n_commands=n,
                                  period_s=period_s, seed=seed)
    else:
        traj = load_trajectory(source)
        if isinstance(traj, list):
            traj = max(traj, key=len)
    q = np.asarray(traj.q, dtype=np.float64)
    if isinstance(start, bool) or not isinstance(start, (int, np.integer)) or not 0 <= start < len(q):
        raise ConfigError(f"'start' must be in 0..{len(q) - 1}, got {start!r}")
    stop = len(q) if n_commands is None else start + int(n_commands)
    if n_commands is not None and (int(n_commands) < 1 or stop > len(q)):
        raise ConfigError(f"'n_commands' must be in 1..{len(q) - start} for {source!r} from "
                          f"command {start}, got {n_commands!r}")
    return np.ascontiguousarray(q[start:stop])


@dataclass
class ControllerStats:
    """What a controller run sent."""

    sent: int = 0
    send_errors: int = 0
    lateness_ns: list | None = None

    def to_dict(self) -> dict:
        """Plain data for reports."""
        return {"sent": self.sent, "send_errors": self.send_errors,
                "send_lateness": lateness_percentiles_us(self.lateness_ns or [])}


class Controller:
    """Sends ``commands`` to ``target`` at ``period_s``.

    Parameters
    ----------
    commands : ndarray of shape (T, d)
    target : str or (host, port)
        The link's or the agent's address (``HOST:PORT``, key expression or topic).
    period_s : float
        Omega.
    key : bytes, optional
        HMAC key (:func:`foreco.runtime.protocol.load_key`).
    forecaster : Forecaster, optional
        Fitted model for piggybacked forecasts; needs ``forecast_steps`` >= 1.
    forecast_steps : int
        k forecast steps per packet (0: none).
    transport : Transport, TransportConfig or str, optional
        Default UDP; a Transport instance is used and left open.
    """

    def __init__(self, commands, target, period_s: float = 0.02, key: bytes | None = None,
                 forecaster=None, forecast_steps: int = 0, transport=None) -> None:
        self.commands = np.ascontiguousarray(commands, dtype=np.float64)
        if self.commands.ndim != 2 or len(self.commands) == 0:
            raise ConfigError(f"'commands' must have shape (T, d) with T >= 1, got "
                              f"{self.commands.shape}")
        if not float(period_s) > 0:
            raise ConfigError(f"'period_s' must be > 0, got {period_s!r}")
        self.period_s = float(period_s)
        self.key = key
        if forecast_steps and forecaster is None:
            raise ConfigError(f"'forecast_steps' is {forecast_steps} but no forecaster was given")
        self.forecaster = forecaster
        self.forecast_steps = int(forecast_steps)
        self.stats = ControllerStats(lateness_ns=[])
        self.transport, self._owns_transport = as_transport(transport)
        if key is not None and self.transport.kind == "ros1":
            raise ConfigError("a key cannot be used with transport 'ros1': ROS 1 messages "
                              "carry no authentication tag")
        try:
            self.outbox = self.transport.outbox(target, "commands", self.period_s, "target")
        except BaseException:
            self.close()
            raise
        self.target = self.outbox.address

    def close(self) -> None:
        """Release the outbox (and the transport, when this controller opened it)."""
        outbox = getattr(self, "outbox", None)
        if outbox is not None:
            outbox.close()
            self.outbox = None
        if self._owns_transport:
            self.transport.close()
            self._owns_transport = False

    def datagram(self, seq: int, sent_ns: int) -> bytes:
        """The datagram of command ``seq`` sent at ``sent_ns``."""
        forecast = None
        if self.forecast_steps:
            from foreco.recovery.policy import sender_forecasts

            forecast = sender_forecasts(self.forecaster, self.commands, seq, self.forecast_steps)
        return encode(Command(seq=seq, sent_ns=sent_ns, joints=self.commands[seq], gripper=0.0,
                              forecast=forecast), key=self.key)

    def run(self, t0_ns: int | None = None, stop: threading.Event | None = None,
            start_delay_s: float = 0.1, ready_timeout_s: float = 5.0,
            close: bool = True) -> ControllerStats:
        """Send every command on schedule; returns the stats (also in ``self.stats``).

        ``t0_ns`` is the monotonic send time of command 0 (default: ``start_delay_s`` after a
        subscriber is connected, or ``ready_timeout_s`` passed, on pub/sub transports).
        ``close`` releases the outbox at the end.
        """
        outbox = self.outbox
        if t0_ns is None:
            outbox.wait_ready(ready_timeout_s)
        schedule = Schedule(monotonic_ns() + int(start_delay_s * 1e9) if t0_ns is None else t0_ns,
                            self.period_s)
        stats = self.stats
        wall0 = schedule.t0_ns + wall_minus_monotonic_ns()
        period_ns = schedule.period_ns
        try:
            for seq in range(len(self.commands)):
                if stop is not None and stop.is_set():
                    break
                stats.lateness_ns.append(schedule.wait(seq))
                try:
                    outbox.send(self.datagram(seq, wall0 + seq * period_ns))
                    stats.sent += 1
                except OSError:
                    stats.send_errors += 1
        finally:
            if close:
                self.close()
        return stats
