"""The FoReCo recovery rule, defined once, in a step-wise form and a batch form.

Deadline rule
-------------
Command ``i`` is sent at ``g_i = i * period_s`` and executed by the robot at slot time
``g_i + deadline_s``. It is *on time* iff its delay ``Delta(c_i) <= deadline_s``; otherwise
(late, or lost: ``inf``) the slot executes the policy's command. The paper writes the rule as
``a(c_{i+1}) <= a(c_i) + Omega + tau`` with the Niryo One's ``tau = 0``: the robot expects one
command per period. We anchor the deadline to the send schedule instead of the previous
arrival (which would let the deadline drift with every late packet), so
``deadline_s = Omega + tau``; the default ``deadline_s = period_s`` is the paper's tau = 0.

Policy on a miss
----------------
Forecast from the last R *executed* commands (forecasts included, as in the paper's eq. 2);
with fewer than R executed commands yet, hold the previous one. Before the first command the
robot rests at ``initial`` (default: the first command of the stream).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from foreco.data.trajectory import as_trajectory_array
from foreco.errors import ConfigError, DataError
from foreco.forecast.base import Forecaster, check_is_fitted
from foreco.forecast.simple import Hold


class Status(IntEnum):
    """What the robot executed in a slot."""

    ON_TIME = 0   #: the real command arrived within the deadline
    FORECAST = 1  #: a forecast was injected
    HOLD = 2      #: the previous command was repeated
    STOPPED = 3   #: the policy stopped the arm (reserved for bounded-horizon policies)


def _check_setup(forecaster: Forecaster, deadline_s: float) -> float:
    if not isinstance(forecaster, Forecaster):
        raise ConfigError(f"'forecaster' must be a foreco Forecaster, got {type(forecaster).__name__}")
    check_is_fitted(forecaster)
    deadline = float(deadline_s)
    if not np.isfinite(deadline) or deadline < 0:
        raise ConfigError(f"'deadline_s' must be a finite number >= 0, got {deadline_s!r}")
    return deadline


def _check_initial(initial: Any, d: int) -> np.ndarray:
    try:
        start = np.array(initial, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"'initial' must be {d} joint values, got {initial!r}") from None
    if start.shape != (d,) or not np.all(np.isfinite(start)):
        raise ConfigError(f"'initial' must be {d} finite joint values, got {initial!r}")
    return start


def _miss_status(forecaster: Forecaster, executed_count: int) -> Status:
    if isinstance(forecaster, Hold) or executed_count < forecaster.history_length:
        return Status.HOLD
    return Status.FORECAST


# ---------------------------------------------------------------------------------------------
# batch form
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SimulationResult:
    """Outcome of :func:`simulate_detailed`.

    Attributes
    ----------
    executed : ndarray of shape (T, d)
        Commands the robot executed.
    status : ndarray of shape (T,), dtype int8
        :class:`Status` per slot.
    """

    executed: np.ndarray
    status: np.ndarray

    def count(self, status: Status) -> int:
        """Number of slots with ``status``."""
        return int(np.count_nonzero(self.status == status))


def simulate_detailed(q: Any, delays_s: Any, forecaster: Forecaster, deadline_s: float,
                      initial: np.ndarray | None = None) -> SimulationResult:
    """Run the recovery rule over a whole command stream.

    Parameters
    ----------
    q : Trajectory or array_like of shape (T, d)
        Commands the controller sent.
    delays_s : array_like of shape (T,)
        Delay of each command in seconds; ``inf`` means lost.
    forecaster : Forecaster
        Fitted policy model (``Hold`` is the stock robot behaviour).
    deadline_s : float
        A command is on time iff its delay is ``<= deadline_s``.
    initial : ndarray of shape (d,), optional
        Pose before the first command; defaults to ``q[0]`` (the arm rests where the
        operator's stream starts). :class:`RecoveryCore` needs it explicitly.

    Returns
    -------
    SimulationResult
    """
    deadline = _check_setup(forecaster, deadline_s)
    commands = as_trajectory_array(q, "q")
    n, d = commands.shape
    if d != forecaster.n_features_:
        raise DataError(f"'q' has {d} joints but the {type(forecaster).__name__} was fitted on "
                        f"{forecaster.n_features_}")
    delays = np.asarray(delays_s, dtype=np.float64)
    if delays.shape != (n,):
        raise DataError(f"'delays_s' must have shape ({n},), got {delays.shape}")
    if np.any(np.isnan(delays)) or np.any(delays < 0):
        raise DataError("'delays_s' must be >= 0 (inf for lost), found NaN or a negative delay")
    start = commands[0] if initial is None else _check_initial(initial, d)
    missed = delays > deadline
    if isinstance(forecaster, Hold):
        executed = _forward_fill(commands, missed, start)
        status = np.where(missed, Status.HOLD, Status.ON_TIME).astype(np.int8)
        return SimulationResult(executed, status)
    executed = commands.copy()
    status = np.zeros(n, dtype=np.int8)
    lags = forecaster.history_length
    # on-time slots simply copy; only the misses need the sequential forecast loop
    for i in np.flatnonzero(missed):
        if i < lags:
            executed[i] = executed[i - 1] if i else start
            status[i] = Status.HOLD
        else:
            executed[i] = forecaster._predict_next(executed[i - lags:i])
            status[i] = Status.FORECAST
    return SimulationResult(executed, status)


def _forward_fill(commands: np.ndarray, missed: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Hold policy in one pass: each missed slot repeats the latest on-time command."""
    source = np.where(missed, -1, np.arange(len(commands)))
    latest = np.maximum.accumulate(source)
    executed = commands[np.maximum(latest, 0)]
    executed[latest < 0] = start
    return executed


def simulate(q: Any, delays_s: Any, forecaster: Forecaster, deadline_s: float,
             initial: np.ndarray | None = None) -> np.ndarray:
    """Executed commands, ndarray of shape (T, d); see :func:`simulate_detailed`."""
    return simulate_detailed(q, delays_s, forecaster, deadline_s, initial).executed


# ---------------------------------------------------------------------------------------------
# step-wise form
# ---------------------------------------------------------------------------------------------
@dataclass
class RecoveryCounters:
    """Telemetry of a :class:`RecoveryCore`: what arrived, and what each slot executed."""

    on_time: int = 0        #: slots that executed the real command
    forecast: int = 0       #: slots that executed a forecast
    hold: int = 0           #: slots that repeated the previous command
    late: int = 0           #: commands refused: past the deadline or their slot already ran
    duplicate: int = 0      #: commands refused: the same sequence number was already pending
    out_of_window: int = 0  #: commands refused: more than ``max_ahead`` slots ahead
    malformed: int = 0      #: commands refused: wrong shape or non-finite values
    current_burst: int = 0  #: consecutive slots without a real command, up to now
    longest_burst: int = 0  #: longest such run so far


class RecoveryCore:
    """Step-wise FoReCo: ``on_command`` when a packet arrives, ``tick`` once per period.

    Times are seconds on a clock whose zero is the send time of command 0, so command ``seq``
    was sent at ``seq * period_s`` and slot ``i`` runs at ``i * period_s + deadline_s``.

    Parameters
    ----------
    forecaster : Forecaster
        Fitted model.
    period_s : float
        Omega.
    deadline_s : float, optional
        Defaults to ``period_s`` (the paper's tau = 0).
    initial : array_like of shape (d,)
        The robot's pose before the first command (read it from the driver): what a miss
        executes before anything else has been executed. Required, so the core never invents a
        pose for a real arm.
    max_ahead : int
        Commands more than this many slots ahead of the next slot are refused (bounds memory).
    """

    def __init__(self, forecaster: Forecaster, period_s: float, deadline_s: float | None = None,
                 *, initial: Any, max_ahead: int = 1000) -> None:
        period = float(period_s)
        if not np.isfinite(period) or period <= 0:
            raise ConfigError(f"'period_s' must be a finite number > 0, got {period_s!r}")
        self.deadline_s = _check_setup(forecaster, period if deadline_s is None else deadline_s)
        self.forecaster = forecaster
        self.period_s = period
        self.max_ahead = int(max_ahead)
        self._lags = forecaster.history_length
        self._d = forecaster.n_features_
        start = _check_initial(initial, self._d)
        # doubled ring buffer: the last R executed commands are always one contiguous slice
        self._ring = np.zeros((2 * self._lags, self._d))
        self._ring[:] = start
        self._executed_count = 0
        self._next_slot = 0
        self._pending: dict[int, np.ndarray] = {}
        self._last_status = Status.HOLD
        self.counters = RecoveryCounters()

    @property
    def next_slot(self) -> int:
        """Index of the next slot ``tick`` will execute."""
        return self._next_slot

    def on_command(self, seq: int, q: Any, t_s: float) -> bool:
        """Offer command ``seq`` that arrived at ``t_s``; True if it will be executed.

        Never raises on the hot path: stale, late, duplicate, far-ahead and malformed commands
        are counted (see :class:`RecoveryCounters`) and refused. The command is copied, so the
        caller may reuse its buffer.
        """
        c = self.counters
        if seq < self._next_slot or t_s - seq * self.period_s > self.deadline_s:
            c.late += 1
            return False
        if seq in self._pending:
            c.duplicate += 1
            return False
        if seq - self._next_slot > self.max_ahead:
            c.out_of_window += 1
            return False
        try:
            command = np.array(q, dtype=np.float64)
        except (TypeError, ValueError):
            c.malformed += 1
            return False
        if command.shape != (self._d,) or not np.all(np.isfinite(command)):
            c.malformed += 1
            return False
        self._pending[seq] = command
        return True

    def tick(self, i: int, now_s: float | None = None) -> tuple[np.ndarray, Status]:
        """Execute slot ``i``; slots skipped since the last tick run first, as misses.

        Returns
        -------
        q_exec : ndarray of shape (d,)
        status : Status
            For a slot that already ran, what the latest slot executed and its status.
        """
        while self._next_slot <= i:
            self._execute_slot(self._next_slot)
        return self._last_executed(), self._last_status

    def _last_executed(self) -> np.ndarray:
        return self._ring[(self._executed_count - 1) % self._lags].copy()

    def _execute_slot(self, slot: int) -> None:
        command = self._pending.pop(slot, None)
        if command is not None:
            status, q_exec = Status.ON_TIME, command
        else:
            status = _miss_status(self.forecaster, self._executed_count)
            if status is Status.FORECAST:
                start = self._executed_count % self._lags
                q_exec = self.forecaster._predict_next(self._ring[start:start + self._lags])
            else:
                q_exec = self._ring[(self._executed_count - 1) % self._lags]
        position = self._executed_count % self._lags
        self._ring[position] = q_exec
        self._ring[position + self._lags] = q_exec
        self._executed_count += 1
        self._next_slot = slot + 1
        self._last_status = status
        self._count(status)

    def _count(self, status: Status) -> None:
        c = self.counters
        if status is Status.ON_TIME:
            c.on_time += 1
            c.current_burst = 0
            return
        if status is Status.FORECAST:
            c.forecast += 1
        else:
            c.hold += 1
        c.current_burst += 1
        c.longest_burst = max(c.longest_burst, c.current_burst)
