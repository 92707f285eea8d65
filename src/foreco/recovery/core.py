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

from dataclasses import dataclass
from typing import Any

import numpy as np

from foreco.data.trajectory import as_trajectory_array
from foreco.errors import ConfigError, DataError
from foreco.forecast.base import Forecaster, check_is_fitted
from foreco.forecast.simple import Hold
from foreco.recovery.compiled import (have_numba, lag_sum_rows, lag_sum_step, linear_form,
                                      linear_recovery, resolve_engine)
from foreco.recovery.policy import LimitClamp, RecoveryPolicy, sender_forecasts
from foreco.recovery.stream import RecoveryCounters, RecoveryStream, Status, miss_status

#: the paths of :class:`RecoveryCore` (see its ``engine``)
CORE_ENGINES = ("auto", "numba", "python", "stream")
_STATUSES = tuple(Status)  # by value: ON_TIME, FORECAST, HOLD, STOPPED, REJOIN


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
    counters : RecoveryCounters or None
        With an active policy (or an online forecaster): the stream's telemetry, e.g.
        ``beyond_limits`` (on-time commands executed as sent that the limits would have
        changed) and ``limited``; the packet counters (``late``, ``duplicate``, ...) stay 0,
        the batch form sees no packets. None for the plain rule.
    """

    executed: np.ndarray
    status: np.ndarray
    counters: RecoveryCounters | None = None

    def count(self, status: Status) -> int:
        """Number of slots with ``status``."""
        return int(np.count_nonzero(self.status == status))


def simulate_detailed(q: Any, delays_s: Any, forecaster: Forecaster, deadline_s: float,
                      initial: np.ndarray | None = None, *, engine: str = "auto",
                      policy: RecoveryPolicy | None = None,
                      period_s: float | None = None,
                      sender: Forecaster | None = None) -> SimulationResult:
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
        :class:`RecoveryCore`) give bit-identical results. With an active ``policy``,
        ``"numba"`` runs the compiled policy kernel of :mod:`foreco.recovery.policy_kernel`
        (fade, limits and stabilise, also for a planning forecaster, MotionMatch, whose plan
        is compiled; ConfigError for rejoin, resync, piggyback, an online forecaster or a plan
        made in Python), ``"python"`` drives a :class:`~foreco.recovery.stream.RecoveryStream`
        slot by slot (undisturbed on-time stretches are copied in blocks), and ``"auto"`` takes
        the kernel when it can; both give bit-identical results.
    policy : RecoveryPolicy, optional
        Policy switches (:mod:`foreco.recovery.policy`); default: the paper's rule.
    period_s : float, optional
        Omega; needed with an active policy (arrival slots of late commands, velocities).
    sender : Forecaster, optional
        The sender's model for piggybacked forecasts (default: ``forecaster``).

    Returns
    -------
    SimulationResult
    """
    deadline = _check_setup(forecaster, deadline_s)
    form = None if forecaster.online else linear_form(forecaster)
    kind = _resolve_kind(engine, forecaster, form)
    if policy is not None and not isinstance(policy, RecoveryPolicy):
        raise ConfigError(f"'policy' must be a RecoveryPolicy, got {policy!r}")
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
    if (policy is not None and not policy.is_plain) or forecaster.online or forecaster.plans:
        return _simulate_policy(commands, delays, forecaster, deadline, start,
                                policy or RecoveryPolicy(), period_s, sender, engine, kind)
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


def _resolve_kind(engine: object, forecaster: Forecaster,
                  form: tuple[np.ndarray, np.ndarray] | None) -> str:
    """:func:`~foreco.recovery.compiled.resolve_engine`, and for a planning forecaster
    (offline) ``"numba"`` too when numba is installed: the compiled policy kernel plans its
    bursts (:func:`~foreco.recovery.policy_kernel.kernel_refusal` says when it cannot)."""
    if isinstance(engine, str) and engine in ("auto", "numba") and forecaster.plans \
            and not forecaster.online:
        if have_numba():
            return "numba"
        if engine == "numba":
            raise ConfigError("'engine' is 'numba' but numba is not installed (pip install numba)")
        return "python"
    return resolve_engine(engine, forecaster, form)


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
             initial: np.ndarray | None = None, **options: Any) -> np.ndarray:
    """Executed commands, ndarray of shape (T, d); see :func:`simulate_detailed` for
    ``options`` (engine, policy, period_s, sender)."""
    return simulate_detailed(q, delays_s, forecaster, deadline_s, initial, **options).executed


def _check_period(period_s: Any) -> float:
    if period_s is None:
        raise ConfigError("'period_s' is needed with an active policy or an online forecaster")
    period = float(period_s)
    if not np.isfinite(period) or period <= 0:
        raise ConfigError(f"'period_s' must be a finite number > 0, got {period_s!r}")
    return period


def arrival_slots(delays: np.ndarray, deadline: float, period: float) -> np.ndarray:
    """First slot by whose time each command has arrived: ``min i >= j`` with
    ``j * period + delay_j <= i * period + deadline`` (the comparison the step-wise core makes);
    ``-1`` for lost commands (``inf``). An on-time command's slot is its own."""
    n = len(delays)
    sent = np.arange(n) * period
    arrival = sent + delays
    finite = np.isfinite(arrival)
    guess = np.zeros(n)
    guess[finite] = np.ceil((arrival[finite] - deadline) / period)
    slots = np.where(finite, guess, -1).astype(np.int64)
    # the division rounds; settle each slot on the exact comparison, one step either way
    for _ in range(2):
        early = finite & (arrival > slots * period + deadline)
        slots[early] += 1
        late = finite & (arrival <= (slots - 1) * period + deadline)
        slots[late] -= 1
    return np.where(finite, np.maximum(slots, np.arange(n)), -1)


def _simulate_policy(commands: np.ndarray, delays: np.ndarray, forecaster: Forecaster,
                     deadline: float, start: np.ndarray, policy: RecoveryPolicy, period_s: Any,
                     sender: Forecaster | None, engine: str = "python",
                     kind: str = "python") -> SimulationResult:
    """The batch form of the policy rule.

    With ``kind`` "numba" (``engine`` "numba", or "auto" with numba installed and a linear
    forecaster) and a policy the compiled kernel covers (fade, limits, stabilise; see
    :func:`foreco.recovery.policy_kernel.kernel_refusal`), the compiled kernel of
    :mod:`foreco.recovery.policy_kernel`, bit-identical to the stream; ``engine`` "numba"
    with one it does not cover raises ConfigError naming why. Otherwise a
    :class:`RecoveryStream` fed slot by slot, in the order the step-wise core sees events (late
    arrivals due by a slot, then the slot, then the slot's own piggybacked forecast); stretches
    of on-time commands that need no policy action (the stream is settled and no late command
    lands) are copied in one block."""
    if period_s is None and policy.is_plain and not forecaster.online:
        # a planning forecaster under the paper's rule: nothing the rule does reads the
        # period (no limits, no late command is used); it only places late arrivals, which
        # then merely end the block copies early
        period_s = max(deadline, 1e-3)
    if kind == "numba":  # _resolve_kind: "numba" asked for, or "auto" with numba and a linear
        # form or a planning forecaster
        from foreco.recovery.policy_kernel import kernel_refusal, policy_recovery

        reason = kernel_refusal(forecaster, policy)
        if reason is not None and engine == "numba":
            raise ConfigError(f"'engine' is 'numba' but the compiled policy kernel cannot run "
                              f"policy {policy.label()!r}: {reason}; use engine='auto' or "
                              "'python'")
        if reason is None:
            period = _check_period(period_s)
            missed = delays > deadline
            return SimulationResult(*policy_recovery(commands, missed, start, forecaster, policy,
                                                     period, "numba"))
    period = _check_period(period_s)
    n, d = commands.shape
    stream = RecoveryStream(forecaster, start, period, policy)
    if policy.piggyback is not None:
        model, steps = sender or forecaster, policy.piggyback.steps
        stream.piggy_source = lambda seq: sender_forecasts(model, commands, seq, steps)
    missed = delays > deadline
    arrivals = arrival_slots(delays, deadline, period)
    late = np.flatnonzero(missed & (arrivals >= 0))
    late = late[np.argsort(arrivals[late], kind="stable")]
    late_slots = arrivals[late]
    blocked = missed.copy()
    blocked[late_slots[late_slots < n]] = True  # slots where a late command lands
    # on-time commands after on-time commands pass as sent; count those the limits would change
    beyond = (np.zeros(n, dtype=bool) if policy.limits is None
              else ~_within_limits(commands, start, policy, period))
    executed = np.empty_like(commands)
    status = np.empty(n, dtype=np.int8)
    next_stop = _next_true(blocked)
    cursor, i = 0, 0
    while i < n:
        while cursor < len(late) and late_slots[cursor] <= i:
            seq = int(late[cursor])
            stream.resync(seq, commands[seq])
            stream.offer_piggyback(seq)
            cursor += 1
        if not blocked[i] and stream.settled:
            end = next_stop[i]
            stream.pass_through(commands[i:end], int(np.count_nonzero(beyond[i:end])))
            executed[i:end] = commands[i:end]
            status[i:end] = Status.ON_TIME
            stream.offer_piggyback(end - 1)
            i = end
            continue
        q_exec, slot_status = stream.execute(None if missed[i] else commands[i])
        executed[i] = q_exec
        status[i] = slot_status
        if not missed[i]:
            stream.offer_piggyback(i)
        i += 1
    return SimulationResult(executed, status, stream.counters)


def _next_true(flags: np.ndarray) -> np.ndarray:
    """``out[i]`` = smallest ``j >= i`` with ``flags[j]`` (``len(flags)`` if none)."""
    n = len(flags)
    index = np.where(flags, np.arange(n), n)
    return np.minimum.accumulate(index[::-1])[::-1]


def _within_limits(commands: np.ndarray, start: np.ndarray, policy: RecoveryPolicy,
                   period: float) -> np.ndarray:
    """Per slot: would the limits leave this command unchanged after the two commands before
    it (the state of a stream that executed them verbatim)? Same arithmetic as the stream;
    a block copied while settled counts the others as ``beyond_limits``."""
    clamp = LimitClamp(policy.limits, period)
    padded = np.vstack([start, start, commands])
    return clamp.allows(commands, padded[1:-1], padded[:-2])




# ---------------------------------------------------------------------------------------------
# step-wise form
# ---------------------------------------------------------------------------------------------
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
    policy : RecoveryPolicy, optional
        Policy switches (:mod:`foreco.recovery.policy`); default: the paper's rule.
    engine : {"auto", "numba", "python", "stream"}
        How a slot is executed. ``"numba"``: the compiled step of
        :mod:`foreco.recovery.fast_tick` (one call per slot, no allocation: a missed tick costs
        a few microseconds), for the forecasters and policies the compiled policy kernel covers
        (offline linear forecasters, and planning ones with a compiled plan: MotionMatch
        without the scipy query engine; fade with its spread limit, limits, stabilise; not
        rejoin, resync, piggyback: ConfigError naming why); ``"python"``: the same step's source as plain Python (slow:
        for tests); ``"stream"``: :class:`~foreco.recovery.stream.RecoveryStream`, every
        policy. ``"auto"`` (default) takes ``"numba"`` when numba is installed and the policy
        is covered, else ``"stream"``. All of them execute the same commands bit for bit; the
        attribute ``engine`` says which one runs.

    Notes
    -----
    A linear forecaster's weights are read once, here (see
    :func:`foreco.recovery.compiled.linear_form`); refit it, and build a new core.
    """

    def __init__(self, forecaster: Forecaster, period_s: float, deadline_s: float | None = None,
                 *, initial: Any, max_ahead: int = 1000,
                 policy: RecoveryPolicy | None = None, engine: str = "auto") -> None:
        period = _check_period(period_s)
        self.deadline_s = _check_setup(forecaster, period if deadline_s is None else deadline_s)
        if policy is not None and not isinstance(policy, RecoveryPolicy):
            raise ConfigError(f"'policy' must be a RecoveryPolicy, got {policy!r}")
        if not isinstance(engine, str) or engine not in CORE_ENGINES:
            raise ConfigError(f"'engine' must be one of {CORE_ENGINES}, got {engine!r}")
        self.policy = policy or RecoveryPolicy()
        self.period_s = period
        self.max_ahead = int(max_ahead)
        self._d = forecaster.n_features_
        start = _check_initial(initial, self._d)
        self.policy.check_joints(self._d)  # as the stream checks it, whichever path runs
        if self.policy.pending:
            raise ConfigError("an 'auto' policy must be calibrated first: "
                              "foreco.recovery.calibrate(forecaster, validation, period_s)")
        self._lags = forecaster.history_length
        self._fast = self._fast_kernel(forecaster, start, period, engine)
        stream = None if self._fast is not None else RecoveryStream(forecaster, start, period,
                                                                    self.policy)
        self._stream = stream
        self.forecaster = forecaster if stream is None else stream.forecaster
        #: the path that executes the slots: "numba" or "python" (the compiled step of
        #: :mod:`foreco.recovery.fast_tick`, or its source), or "stream"
        self.engine = "stream" if self._fast is None else self._fast_engine
        self._counters = RecoveryCounters() if stream is None else stream.counters
        self._slot = 0
        self._pending: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
        # late commands kept for resync and piggyback: (arrival time, seq, command, forecast)
        self._late: list[tuple[float, int, np.ndarray, np.ndarray | None]] = []
        self._keep_late = self.policy.resync or self.policy.piggyback is not None
        self._last_status = Status.HOLD

    def _fast_kernel(self, forecaster: Forecaster, start: np.ndarray, period: float,
                     engine: str) -> Any:
        """The compiled step's state, or None for the stream (see ``engine``)."""
        if engine == "stream":
            return None
        from foreco.recovery.fast_tick import TickKernel, fast_refusal, have_numba

        reason = fast_refusal(forecaster, self.policy)
        if engine == "auto":
            if reason is not None or not have_numba():
                return None
            engine = "numba"
        elif reason is not None:
            raise ConfigError(f"'engine' is {engine!r} but the fast tick cannot run policy "
                              f"{self.policy.label()!r}: {reason}; use engine='auto' or "
                              "'stream'")
        elif engine == "numba" and not have_numba():
            raise ConfigError("'engine' is 'numba' but numba is not installed (pip install numba)")
        self._fast_engine = engine
        return TickKernel(forecaster, self.policy, start, period, engine)

    @property
    def counters(self) -> RecoveryCounters:
        """Telemetry (:class:`~foreco.recovery.stream.RecoveryCounters`)."""
        if self._fast is not None:
            self._fast.update_counters(self._counters)
        return self._counters

    @property
    def forecast_spread(self) -> np.ndarray | None:
        """Per joint, the spread of the forecast the latest slot executed, in the commands'
        unit (None: the slot was not a forecast, or the forecaster reports no spread): a
        MotionMatch plan's, or a VAR chain's at the burst's depth
        (:meth:`~foreco.forecast.base.Forecaster.plan_with_spread`). Coasting slots, and those
        where fade's guard replaced the forecast, report none; every path reports the same."""
        if self._stream is not None:
            return self._stream.forecast_spread
        return self._fast.forecast_spread()

    @property
    def next_slot(self) -> int:
        """Index of the next slot ``tick`` will execute."""
        return self._slot

    def on_command(self, seq: int, q: Any, t_s: float, forecast: Any = None) -> bool:
        """Offer command ``seq`` that arrived at ``t_s``; True if it will be executed.

        ``forecast`` (steps, d) is the sender's piggybacked forecast for ``seq + 1, ...``.
        Never raises on the hot path: stale, late, duplicate, far-ahead and malformed commands
        are counted (see :class:`RecoveryCounters`) and refused (a late one is still kept for
        resync and piggyback when those switches are on). The command is copied, so the caller
        may reuse its buffer.
        """
        c = self._counters  # the packet counters (the slot counters are the path's)
        command = self._valid(q)
        if command is None:
            c.malformed += 1
            return False
        extra = self._valid_forecast(forecast)
        next_slot = self._slot
        if seq < next_slot or t_s - seq * self.period_s > self.deadline_s:
            c.late += 1
            if self._keep_late and seq >= next_slot - self._lags - self.max_ahead:
                self._late.append((float(t_s), int(seq), command, extra))
            return False
        if seq in self._pending:
            c.duplicate += 1
            return False
        if seq - next_slot > self.max_ahead:
            c.out_of_window += 1
            return False
        self._pending[seq] = (command, extra)
        return True

    def _valid(self, q: Any) -> np.ndarray | None:
        try:
            command = np.array(q, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if command.shape != (self._d,) or not np.isfinite(command).all():
            return None
        return command

    def _valid_forecast(self, forecast: Any) -> np.ndarray | None:
        if forecast is None or self.policy.piggyback is None:
            return None
        try:
            values = np.array(forecast, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if values.ndim != 2 or values.shape[1] != self._d or not np.all(np.isfinite(values)):
            return None
        return values

    def tick(self, i: int, now_s: float | None = None) -> tuple[np.ndarray, Status]:
        """Execute slot ``i``; slots skipped since the last tick run first, as misses.

        Returns
        -------
        q_exec : ndarray of shape (d,)
        status : Status
            For a slot that already ran, what the latest slot executed and its status.
        """
        fast = self._fast
        if fast is None:
            while self._slot <= i:
                self._execute_slot(self._slot)
                self._slot += 1
            return self._stream.last_executed, self._last_status
        slot = self._slot
        if slot <= i:  # the hot path: one compiled call per slot, no validation
            pending, step, f, s, args = self._pending, fast.step, fast.f, fast.s, fast.args
            while slot <= i:
                entry = pending.pop(slot, None)
                if entry is None:
                    code = step(f, s, fast.dummy, False, *args)
                else:
                    code = step(f, s, entry[0], True, *args)
                slot += 1
            self._slot = slot
            self._last_status = _STATUSES[code]
        return fast.out.copy(), self._last_status

    def prepare(self) -> bool:
        """Work that the next slot may need, done now (call it between ticks, while waiting):
        a planning forecaster's plan for a burst that the next slot would start
        (:meth:`~foreco.recovery.stream.RecoveryStream.prepare_plan`; on the compiled path
        :meth:`~foreco.recovery.fast_tick.TickKernel.prepare`, compiled). It changes nothing
        that a tick executes: a prepared plan is used only if the window is still the same
        at the miss. True if anything was done; False when there is nothing to do (cheap to
        call)."""
        if self._stream is not None:
            return self._stream.prepare_plan()
        return self._fast.prepare()

    def _execute_slot(self, slot: int) -> None:
        if self._late:
            self._apply_late(slot)
        entry = self._pending.pop(slot, None)
        command = None if entry is None else entry[0]
        _, self._last_status = self._stream.execute(command)
        if entry is not None:
            self._stream.offer_piggyback(slot, entry[1])

    def _apply_late(self, slot: int) -> None:
        """Late commands that have arrived by this slot's time, in arrival order."""
        slot_time = slot * self.period_s + self.deadline_s
        due = sorted((item for item in self._late if item[0] <= slot_time),
                     key=lambda item: item[0])
        if not due:
            return
        self._late = [item for item in self._late if item[0] > slot_time]
        for _, seq, command, forecast in due:
            self._stream.resync(seq, command)
            self._stream.offer_piggyback(seq, forecast)
