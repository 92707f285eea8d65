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

Forms and engines
-----------------
:class:`RecoveryCore` is the step-wise form; :func:`simulate_detailed` the batch form, with two
engines: ``"numba"`` compiles the whole rule for forecasters whose forecast is linear in the
window (Hold, MovingAverage, VAR; see :mod:`foreco.recovery.compiled`), ``"python"`` batches the
forecasts of independent misses in numpy and works for every forecaster. For a linear
forecaster every form computes the lag sum in one fixed order, so the step-wise core and both
engines execute bit-identical trajectories; the forecast equals the forecaster's own
``_predict_next`` up to rounding. Other forecasters are called through ``_predict_next`` (and
``_predict_next_batch``, which must agree with it).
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
from foreco.recovery.compiled import (lag_sum_rows, lag_sum_step, linear_form, linear_recovery,
                                      resolve_engine)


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
                      initial: np.ndarray | None = None, *,
                      engine: str = "auto") -> SimulationResult:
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
    engine : {"auto", "numba", "python"}
        ``"numba"`` runs the compiled kernel of :mod:`foreco.recovery.compiled`; it needs numba
        and a forecaster with a linear one-step forecast (Hold, MovingAverage, VAR, or any
        forecaster with ``_linear_form``). ``"python"`` is the numpy path for every forecaster.
        ``"auto"`` picks ``"numba"`` when it can. For a linear forecaster the engines (and
        :class:`RecoveryCore`) give bit-identical results.

    Returns
    -------
    SimulationResult
    """
    deadline = _check_setup(forecaster, deadline_s)
    form = linear_form(forecaster)
    kind = resolve_engine(engine, forecaster, form)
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
    miss_status = Status.HOLD if isinstance(forecaster, Hold) else Status.FORECAST
    if kind == "numba" and form is not None:  # resolve_engine: numba implies a linear form
        executed, status = linear_recovery(commands, missed, start, form[0], form[1],
                                           forecaster.history_length, miss_status)
        return SimulationResult(executed, status)
    if isinstance(forecaster, Hold):
        executed = _forward_fill(commands, missed, start)
        status = np.where(missed, Status.HOLD, Status.ON_TIME).astype(np.int8)
        return SimulationResult(executed, status)
    return SimulationResult(*_recover_by_depth(commands, missed, start, forecaster, form))


def _recover_by_depth(commands: np.ndarray, missed: np.ndarray, start: np.ndarray,
                      forecaster: Forecaster,
                      form: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
    """The recovery rule in numpy: forecasts batched over misses that do not depend on each other.

    A forecast for missed slot i reads executed[i - R:i], so it depends on the misses at most R
    slots before it. Split the misses (from slot R on) into clusters wherever two consecutive
    misses are more than R slots apart: a miss then depends only on earlier misses of its own
    cluster, and the one just before it is always among them, so its *depth* (rank in its
    cluster) orders the work exactly. All misses of one depth are forecast in one batched call;
    once a single cluster is left, its remaining misses run one by one. Linear forecasters use
    the fixed-order lag sum of :mod:`foreco.recovery.compiled` (bit-identical to the kernel);
    others their ``_predict_next_batch`` and ``_predict_next``.
    """
    executed = commands.copy()
    lags = forecaster.history_length
    status = np.where(missed, Status.FORECAST, Status.ON_TIME).astype(np.int8)
    for i in np.flatnonzero(missed[:lags]):  # fewer than R commands executed yet: hold
        executed[i] = executed[i - 1] if i else start
        status[i] = Status.HOLD
    slots = np.flatnonzero(missed[lags:]) + lags
    if slots.size == 0:
        return executed, status
    if form is None:
        predict_batch, predict_one = _batch_predictor(forecaster), forecaster._predict_next
    else:
        weights, intercept = form
        weights_t = np.ascontiguousarray(weights.T)

        def predict_batch(windows: np.ndarray) -> np.ndarray:
            return lag_sum_rows(windows, weights, intercept)

        def predict_one(window: np.ndarray) -> np.ndarray:
            return lag_sum_step(window, weights_t, intercept)

    rank = np.arange(slots.size)
    first = np.empty(slots.size, dtype=bool)
    first[0] = True
    np.greater(np.diff(slots), lags, out=first[1:])
    depth = rank - np.maximum.accumulate(np.where(first, rank, 0))
    order = np.argsort(depth, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(np.bincount(depth))])
    offsets = np.arange(-lags, 0)
    for level in range(len(bounds) - 1):
        chosen = slots[order[bounds[level]:bounds[level + 1]]]
        if chosen.size == 1:  # one cluster left: its remaining misses, in slot order
            for i in slots[order[bounds[level]:]].tolist():
                executed[i] = predict_one(executed[i - lags:i])
            break
        executed[chosen] = predict_batch(executed[chosen[:, None] + offsets])
    return executed, status


def _defining_class(cls: type, attribute: str) -> type:
    return next(k for k in cls.__mro__ if attribute in vars(k))


def _batch_predictor(forecaster: Forecaster) -> Any:
    """``_predict_next_batch`` if it belongs with ``_predict_next``, else one call per window.

    A subclass that overrides only ``_predict_next`` inherits a batch method that no longer
    agrees with it; then stack ``_predict_next`` per window, as the base class does.
    """
    cls = type(forecaster)
    if issubclass(_defining_class(cls, "_predict_next_batch"),
                  _defining_class(cls, "_predict_next")):
        return forecaster._predict_next_batch
    return lambda windows: Forecaster._predict_next_batch(forecaster, windows)


def _forward_fill(commands: np.ndarray, missed: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Hold policy in one pass: each missed slot repeats the latest on-time command."""
    source = np.where(missed, -1, np.arange(len(commands)))
    latest = np.maximum.accumulate(source)
    executed = commands[np.maximum(latest, 0)]
    executed[latest < 0] = start
    return executed


def simulate(q: Any, delays_s: Any, forecaster: Forecaster, deadline_s: float,
             initial: np.ndarray | None = None, *, engine: str = "auto") -> np.ndarray:
    """Executed commands, ndarray of shape (T, d); see :func:`simulate_detailed`."""
    return simulate_detailed(q, delays_s, forecaster, deadline_s, initial, engine=engine).executed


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

    Notes
    -----
    A linear forecaster's weights are read once, here (see
    :func:`foreco.recovery.compiled.linear_form`); refit it, and build a new core.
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
        form = linear_form(forecaster)
        # a linear forecaster forecasts with the batch kernel's lag sum, so both round alike
        self._linear = None if form is None else (np.ascontiguousarray(form[0].T), form[1])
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
                window = self._ring[start:start + self._lags]
                if self._linear is None:
                    q_exec = self.forecaster._predict_next(window)
                else:
                    q_exec = lag_sum_step(window, *self._linear)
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
