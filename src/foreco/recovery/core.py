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
        Pose before the first command; defaults to ``q[0]``.

    Returns
    -------
    SimulationResult
    """
    deadline = _check_setup(forecaster, deadline_s)
    commands = as_trajectory_array(q, "q")
    delays = np.asarray(delays_s, dtype=np.float64)
    if delays.shape != (commands.shape[0],):
        raise DataError(f"'delays_s' must have shape ({commands.shape[0]},), got {delays.shape}")
    if np.any(np.isnan(delays)) or np.any(delays < 0):
        raise DataError("'delays_s' must be >= 0 (inf for lost), found NaN or a negative delay")
    start = commands[0] if initial is None else np.asarray(initial, dtype=np.float64)
    executed = commands.copy()
    status = np.zeros(commands.shape[0], dtype=np.int8)
    lags = forecaster.history_length
    is_hold = isinstance(forecaster, Hold)
    # on-time slots simply copy; only the misses need the sequential forecast loop
    for i in np.flatnonzero(delays > deadline):
        if i == 0:
            executed[0] = start
            status[0] = Status.HOLD
        elif is_hold or i < lags:
            executed[i] = executed[i - 1]
            status[i] = Status.HOLD
        else:
            executed[i] = forecaster._predict_next(executed[i - lags:i])
            status[i] = Status.FORECAST
    return SimulationResult(executed, status)


def simulate(q: Any, delays_s: Any, forecaster: Forecaster, deadline_s: float,
             initial: np.ndarray | None = None) -> np.ndarray:
    """Executed commands, ndarray of shape (T, d); see :func:`simulate_detailed`."""
    return simulate_detailed(q, delays_s, forecaster, deadline_s, initial).executed


# ---------------------------------------------------------------------------------------------
# step-wise form
# ---------------------------------------------------------------------------------------------
@dataclass
class RecoveryCounters:
    """Telemetry of a :class:`RecoveryCore`."""

    on_time: int = 0
    late: int = 0
    duplicate: int = 0
    out_of_window: int = 0
    forecast: int = 0
    hold: int = 0
    current_burst: int = 0
    longest_burst: int = 0
    by_status: dict[str, int] = field(default_factory=dict)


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
    initial : ndarray of shape (d,), optional
        Pose before the first command; defaults to the first command received.
    max_ahead : int
        Commands more than this many slots ahead of the next slot are refused (bounds memory).
    """

    def __init__(self, forecaster: Forecaster, period_s: float, deadline_s: float | None = None,
                 initial: np.ndarray | None = None, max_ahead: int = 1000) -> None:
        period = float(period_s)
        if not np.isfinite(period) or period <= 0:
            raise ConfigError(f"'period_s' must be a finite number > 0, got {period_s!r}")
        self.deadline_s = _check_setup(forecaster, period if deadline_s is None else deadline_s)
        self.forecaster = forecaster
        self.period_s = period
        self.max_ahead = int(max_ahead)
        self._lags = forecaster.history_length
        self._d = forecaster.n_features_
        self._history = np.zeros((self._lags, self._d))
        self._executed_count = 0
        self._next_slot = 0
        self._pending: dict[int, np.ndarray] = {}
        self._last: np.ndarray | None = None
        if initial is not None:
            self._last = np.array(initial, dtype=np.float64).reshape(self._d)
        self.counters = RecoveryCounters()

    @property
    def next_slot(self) -> int:
        """Index of the next slot ``tick`` will execute."""
        return self._next_slot

    def on_command(self, seq: int, q: np.ndarray, t_s: float) -> bool:
        """Offer command ``seq`` that arrived at ``t_s``; True if it will be executed.

        Never raises on the hot path: stale, duplicate or far-ahead commands are counted and
        refused.
        """
        if seq < self._next_slot:
            self.counters.late += 1
            return False
        if t_s - seq * self.period_s > self.deadline_s:
            self.counters.late += 1
            return False
        if seq in self._pending:
            self.counters.duplicate += 1
            return False
        if seq - self._next_slot > self.max_ahead:
            self.counters.out_of_window += 1
            return False
        self._pending[seq] = np.asarray(q, dtype=np.float64)
        if self._last is None:
            self._last = self._pending[seq].copy()
        return True

    def tick(self, i: int, now_s: float | None = None) -> tuple[np.ndarray, Status]:
        """Execute slot ``i`` (slots skipped since the last tick count as misses).

        Returns
        -------
        q_exec : ndarray of shape (d,)
        status : Status
        """
        if i < self._next_slot:  # the slot already ran: repeat what it executed
            return self._last_executed(), Status.HOLD
        q_exec, status = self._last_executed(), Status.HOLD
        while self._next_slot <= i:
            q_exec, status = self._execute_slot(self._next_slot)
        return q_exec, status

    def _last_executed(self) -> np.ndarray:
        if self._executed_count:
            return self._history[(self._executed_count - 1) % self._lags].copy()
        return np.zeros(self._d) if self._last is None else self._last.copy()

    def _window(self) -> np.ndarray:
        idx = np.arange(self._executed_count - self._lags, self._executed_count) % self._lags
        return self._history[idx]

    def _execute_slot(self, slot: int) -> tuple[np.ndarray, Status]:
        command = self._pending.pop(slot, None)
        if command is not None:
            status = Status.ON_TIME
            q_exec = command
        else:
            status = _miss_status(self.forecaster, self._executed_count)
            if status is Status.FORECAST:
                q_exec = self.forecaster._predict_next(self._window())
            else:
                q_exec = self._last_executed()
        self._record(q_exec, status)
        self._next_slot = slot + 1
        return q_exec.copy(), status

    def _record(self, q_exec: np.ndarray, status: Status) -> None:
        self._history[self._executed_count % self._lags] = q_exec
        self._executed_count += 1
        c = self.counters
        c.by_status[status.name] = c.by_status.get(status.name, 0) + 1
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
