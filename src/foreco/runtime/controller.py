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

What it replays (:func:`load_replay`): a recording at its own period, unless ``period_s``
resamples it (explicitly; :func:`foreco.data.resample`), so the send period is the data's by
construction. A recording of several segments (episodes, runs between pauses) is replayed
whole, in order: at each join the previous segment's last command is held for
``join_hold_s`` (1 s by default: the arm rests, as the stock robot does when nothing arrives),
then the next segment starts where it was recorded to start (the first command of an episode
may be far from the last of the one before: that step is in the data, not made up). With
``pauses = "hold"`` the recorded pauses are filled with the held pose instead (their real
length; :func:`foreco.data.load_recording`). The replay's ``note`` says all of this in numbers.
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

__all__ = ["Controller", "ControllerStats", "Replay", "load_commands", "load_replay"]

#: seconds the last command of a segment is held before the next segment is replayed
JOIN_HOLD_S = 1.0
_BUILT_IN = ("inexperienced", "experienced")


@dataclass(frozen=True)
class Replay:
    """The command stream a controller replays, and where it came from.

    Attributes
    ----------
    commands : ndarray of shape (T, d)
        Every command of every segment, in order, with the held commands at the joins.
    period_s : float
        The send period: the data's own, or the one it was resampled to.
    source : str
    n_segments : int
        Segments replayed.
    segment : ndarray of int, shape (T,)
        The segment of each command; -1 for a command held at a join.
    joint_names : tuple of str
    resampled_from_s : float or None
        The data's own period when it was resampled, else None.
    note : str
        One or two sentences for the user: source, period, segments, joins, resampling.
    """

    commands: np.ndarray
    period_s: float
    source: str
    n_segments: int
    segment: np.ndarray
    joint_names: tuple[str, ...] = ()
    resampled_from_s: float | None = None
    note: str = ""

    def __len__(self) -> int:
        return int(len(self.commands))

    def window(self, start: int = 0, n_commands: int | None = None) -> np.ndarray:
        """Commands ``start .. start + n_commands`` (default: to the end), checked."""
        q = self.commands
        if isinstance(start, bool) or not isinstance(start, (int, np.integer)) \
                or not 0 <= start < len(q):
            raise ConfigError(f"'start' must be in 0..{len(q) - 1} for {self.source!r} "
                              f"({len(q)} commands at {self.period_s * 1e3:.4g} ms), "
                              f"got {start!r}")
        stop = len(q) if n_commands is None else start + int(n_commands)
        if n_commands is not None and (int(n_commands) < 1 or stop > len(q)):
            raise ConfigError(
                f"'n_commands' must be in 1..{len(q) - start} for {self.source!r} from command "
                f"{start} ({len(q)} commands at {self.period_s * 1e3:.4g} ms = "
                f"{len(q) * self.period_s:.1f} s), got {n_commands!r}")
        return np.ascontiguousarray(q[start:stop])


def _source_segments(source: str, period_s: float | None, pauses: str) -> list:
    """The segments of ``source`` at their own period (built-in and synthetic: see below)."""
    from foreco.data import synthetic_operator

    if source in _BUILT_IN:
        from foreco.experiments.datasets import DatasetConfig, operator_at_period

        period = DatasetConfig().period_s if period_s is None else float(period_s)
        return [operator_at_period(source, DatasetConfig(), period)[0]]
    if source.startswith("synthetic:"):
        parts = source.split(":")[1:] + ["", "", ""]
        try:
            n = int(parts[1] or 5000)
            seed = int(parts[2] or 0)
        except ValueError:
            raise ConfigError(f"'source' must be synthetic:PROFILE:N:SEED, got {source!r}") from None
        return [synthetic_operator(profile=parts[0] or "inexperienced", n_commands=n,
                                   period_s=0.02 if period_s is None else float(period_s),
                                   seed=seed)]
    from foreco.data.recording import load_recording

    return load_recording(source, pauses=pauses, array_period_s=period_s)


def load_replay(source: str, period_s: float | None = None, pauses: str = "split",
                join_hold_s: float = JOIN_HOLD_S, robot=None) -> Replay:
    """The command stream of ``source`` for a controller (see the module docstring).

    Parameters
    ----------
    source : str
        ``"inexperienced"`` / ``"experienced"``: the built-in synthetic operators of the
        experiments (cached on disk, built at 20 ms; another ``period_s`` resamples them);
        ``"synthetic:PROFILE:N:SEED"``: a fresh synthetic operator of N commands generated at
        ``period_s`` (20 ms by default); anything else: a recording, a file or a LeRobot folder
        (:func:`foreco.data.load_recording`).
    period_s : float, optional
        Resample the recording to this period (explicit); default its own.
    pauses : {"split", "hold"}
        How a recording's pauses are read (:func:`foreco.data.load_recording`).
    join_hold_s : float
        Seconds the last command of a segment is held before the next one (>= 0).
    robot : Robot, optional
        Map the segments into this robot's joints as they are loaded
        (:meth:`foreco.robot.Robot.map_recording`: its joint map's columns, sign, scale and
        offset; a robot without a map only checks the joint count).
    """
    import math

    from foreco.data.recording import check_same_period, describe_recording
    from foreco.data.resample import resample

    if period_s is not None and (isinstance(period_s, bool) or not float(period_s) > 0):
        raise ConfigError(f"'period_s' must be > 0, got {period_s!r}")
    if not float(join_hold_s) >= 0:
        raise ConfigError(f"'join_hold_s' must be >= 0, got {join_hold_s!r}")
    segments = _source_segments(source, period_s, pauses)
    if robot is not None:
        segments = robot.map_recording(segments)
    own = sorted({round(s.period_s, 12) for s in segments})
    resampled_from = None
    if period_s is not None and not all(math.isclose(p, float(period_s), rel_tol=1e-9)
                                        for p in own):
        resampled_from = own[0] if len(own) == 1 else None
        segments = [resample(s, float(period_s)) for s in segments]
    period = check_same_period(segments, source)
    n_hold = int(round(float(join_hold_s) / period))
    parts, labels = [], []
    for k, seg in enumerate(segments):
        if k and n_hold:
            parts.append(np.repeat(segments[k - 1].q[-1:], n_hold, axis=0))
            labels.append(np.full(n_hold, -1))
        parts.append(seg.q)
        labels.append(np.full(len(seg), k))
    q = np.ascontiguousarray(np.concatenate(parts), dtype=np.float64)
    note = f"replaying {source!r}: {describe_recording(segments)}"
    if segments[0].metadata.get("pauses") == "hold":
        meta = segments[0].metadata
        note += (f" (its {meta.get('pauses_filled', 0)} pause(s) filled with the held pose: "
                 f"{meta.get('held_commands_added', 0):,} commands)")
    if resampled_from is not None or (period_s is not None and len(own) > 1):
        was = " and ".join(f"{p * 1e3:.4g} ms" for p in own)
        note += f", resampled from {was} to {period * 1e3:.4g} ms"
    if robot is not None and getattr(robot, "joint_map", None) is not None:
        note += (f", mapped into the joints {list(robot.joint_names)} of robot {robot.name!r} "
                 f"by its joint map")
    if len(segments) > 1:
        note += (f"; the {len(segments)} segments in order, the last command of each held "
                 f"for {n_hold} period(s) ({n_hold * period:.3g} s) at each of the "
                 f"{len(segments) - 1} joins ({len(q):,} commands in all)")
    return Replay(q, period, source, len(segments), np.concatenate(labels),
                  tuple(segments[0].joint_names), resampled_from, note)


def load_commands(source: str, start: int = 0, n_commands: int | None = None,
                  period_s: float | None = None, pauses: str = "split",
                  join_hold_s: float = JOIN_HOLD_S) -> np.ndarray:
    """Joint commands of shape (T, d) to replay: ``load_replay(...).window(start, n_commands)``.

    ``period_s`` resamples the data (default: its own period; see :func:`load_replay`).
    """
    return load_replay(source, period_s, pauses, join_hold_s).window(start, n_commands)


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
        Fitted model for piggybacked forecasts; needs ``forecast_steps`` >= 1. A model trained
        at another period than ``period_s`` is refused
        (:func:`foreco.forecast.check_model_period`).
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
        if forecaster is not None:  # refuses a model trained at another period
            from foreco.forecast.period import check_model_period

            check_model_period(forecaster, self.period_s,
                               f"the controller's forecaster {type(forecaster).__name__}",
                               against="the controller's 'period_s'")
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
