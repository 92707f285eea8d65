"""The recovery rule for one command stream, one slot at a time, with the policy switches.

:class:`RecoveryStream` is the single definition of what a slot executes once the policy
switches of :mod:`foreco.recovery.policy` are on. The step-wise :class:`~foreco.recovery.core.
RecoveryCore` (packets, clocks) and the batch form (:func:`~foreco.recovery.core.
simulate_detailed` with a policy) both drive one, so they execute the same commands by
construction.

On-time commands: an on-time command that follows two slots which executed their own real
commands verbatim is the operator's own motion and is executed as sent, whatever the switches
(limits, fade and rejoin act on injected forecasts and on the way back to the real commands
only); if the limits would have changed it, :attr:`RecoveryCounters.beyond_limits` counts it.
So on a perfect link every policy executes exactly the commands that were sent. Before the
first slot the arm rests at ``initial``, which counts as two such slots (the operator's stream
starts where the arm is).

Two histories are kept. The *executed* commands (the last three) are what the arm did; limits
and rejoin act on them. The *history* the forecaster reads (the last R slots) holds the real
command of every on-time slot (even if limits or rejoin shaped what was executed), the raw
proposal (forecast or piggybacked forecast, before fade and limits shape it) of
every missed slot, and, with resync, the real command of a missed slot once it has arrived late.
With every switch off both histories are the executed stream: the paper's rule.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Callable

import numpy as np

from foreco.forecast.base import Forecaster
from foreco.forecast.simple import Hold
from foreco.recovery.compiled import lag_sum_step, linear_form
from foreco.recovery.limits import brake_speed
from foreco.errors import ConfigError
from foreco.recovery.policy import LimitClamp, RecoveryPolicy, RejoinPlanner
from foreco.recovery.stability import stabilised_form

#: plan length of a planning forecaster without fade's horizon to bound the burst (slots)
PLAN_STEPS = 256
#: rows of a plan made at a time: the first at the burst's first miss, the next as the burst
#: reaches them (so no slot pays for a whole long plan; a row does not depend on how many are
#: made, so the executed commands are those of the whole plan)
PLAN_PARTS = (8, 16, 32)


class _Plan:
    """A planning forecaster's plan from one window, ``steps`` rows long, made a part at a
    time (:data:`PLAN_PARTS`, then the last size again) as :meth:`row` asks for them."""

    def __init__(self, forecaster: Any, window: np.ndarray, steps: int) -> None:
        self._forecaster, self.window, self.steps = forecaster, window, steps
        self._rows = np.empty((steps, window.shape[1]))
        self._spread: np.ndarray | None = None
        self._made = 0
        self._part = 0

    def row(self, h: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Row ``h`` (0: the first miss) and its spread (None: the forecaster gives none)."""
        while h >= self._made:
            count = min(PLAN_PARTS[min(self._part, len(PLAN_PARTS) - 1)], self.steps - self._made)
            rows, spread = self._forecaster._plan_part(self.window, self._made, count)
            self._rows[self._made:self._made + count] = rows
            if spread is not None:
                if self._spread is None:
                    self._spread = np.empty_like(self._rows)
                self._spread[self._made:self._made + count] = spread
            self._made += count
            self._part += 1
        return self._rows[h], None if self._spread is None else self._spread[h]


class Status(IntEnum):
    """What the robot executed in a slot."""

    ON_TIME = 0   #: the real command arrived within the deadline
    FORECAST = 1  #: a forecast was injected
    HOLD = 2      #: the previous command was repeated
    STOPPED = 3   #: the policy stopped the arm (fade's horizon passed): hold, and tell the driver
    REJOIN = 4    #: a jerk-limited step toward the resumed real commands


@dataclass
class RecoveryCounters:
    """Telemetry of a stream: what arrived, and what each slot executed."""

    on_time: int = 0        #: slots that executed the real command
    forecast: int = 0       #: slots that executed a forecast
    hold: int = 0           #: slots that repeated the previous command
    stopped: int = 0        #: slots held with status STOPPED
    rejoin: int = 0         #: slots on a rejoin transition
    late: int = 0           #: commands refused: past the deadline or their slot already ran
    duplicate: int = 0      #: commands refused: the same sequence number was already pending
    out_of_window: int = 0  #: commands refused: more than ``max_ahead`` slots ahead
    malformed: int = 0      #: commands refused: wrong shape or non-finite values
    limited: int = 0        #: slots whose command the limits changed
    beyond_limits: int = 0  #: on-time commands executed as sent although the limits would have
    #: changed them (the operator's own motion, after on-time commands: reported, not clamped)
    resynced: int = 0       #: late commands written into the forecaster's history
    piggybacked: int = 0    #: missed slots that executed the sender's piggybacked forecast
    guarded: int = 0        #: missed slots where fade's guard replaced a runaway forecast
    current_burst: int = 0  #: consecutive slots without a real command, up to now
    longest_burst: int = 0  #: longest such run so far


_COUNTER_OF_STATUS = {Status.ON_TIME: "on_time", Status.FORECAST: "forecast",
                      Status.HOLD: "hold", Status.STOPPED: "stopped", Status.REJOIN: "rejoin"}


class RecoveryStream:
    """Slot-by-slot recovery of one stream; slots are executed in order from 0.

    Parameters
    ----------
    forecaster : Forecaster
        Fitted model. An online model (``online = True``) is copied, so the caller's model is
        not changed and two streams from one model give the same numbers.
    initial : ndarray of shape (d,)
        Pose before the first command.
    period_s : float
        Omega (limits and rejoin measure velocities at this period).
    policy : RecoveryPolicy
    """

    def __init__(self, forecaster: Forecaster, initial: np.ndarray, period_s: float,
                 policy: RecoveryPolicy) -> None:
        self.forecaster = copy.deepcopy(forecaster) if forecaster.online else forecaster
        self.policy = policy
        self.period_s = period_s
        self._lags = forecaster.history_length
        self._d = forecaster.n_features_
        policy.check_joints(self._d)
        if policy.pending:
            raise ConfigError("an 'auto' policy must be calibrated first: "
                              "foreco.recovery.calibrate(forecaster, validation, period_s)")
        form = None if forecaster.online else linear_form(forecaster)
        if form is not None and policy.stabilise is not None:
            form = stabilised_form(*form, self._lags, policy.stabilise.max_radius)
        self._anchor = form is None and policy.stabilise is not None
        # a linear forecaster forecasts with the batch kernel's lag sum, so both round alike
        self._linear = None if form is None else (np.ascontiguousarray(form[0].T), form[1])
        self._is_hold = isinstance(forecaster, Hold)
        self._clamp = None if policy.limits is None else LimitClamp(policy.limits, period_s)
        self._planner = (None if policy.rejoin is None
                         else RejoinPlanner(policy.rejoin, policy.limits, period_s))
        # a pose outside the position limits is accepted: the arm is where it is (the operator's
        # stream starts there); what the policy injects from there goes no further out
        start = np.array(initial, dtype=np.float64)
        # doubled ring of the last 2R history entries: any R consecutive ones are one contiguous
        # slice; 2R so that resync can re-forecast the window of a slot up to R slots back
        self._span = 2 * self._lags
        self._history = np.tile(start, (2 * self._span, 1))
        self._own = np.zeros(self._span, dtype=bool)  # entry is this stream's own forecast
        self._executed = np.tile(start, (3, 1))  # last, before, earlier
        self._count = 0
        # consecutive latest slots that executed exactly their real command; the rest pose
        # before slot 0 counts as two (the operator's stream starts where the arm is)
        self._verbatim = 2
        self._rejoining = False
        self._diverged = False  # fade's guard rejected this burst's forecast chain
        self._last_real: tuple[int, np.ndarray] | None = None
        # the latest real command was not reached (the limits shaped its slot): with fade's
        # coast, the misses that follow keep approaching it instead of coasting or holding
        self._unreached = False
        # where the operator is believed to be while approaching (the last real command moved
        # on at its velocity, decayed by fade's factor per slot), and that velocity
        self._virtual: np.ndarray | None = None
        self._virtual_velocity: np.ndarray | None = None
        self._target_velocity: np.ndarray | None = None  # the operator's, this slot (if known)
        self._piggy_seq = -1
        self._piggy: np.ndarray | None = None
        self._piggy_used = -1  # the last slot that executed a piggybacked forecast
        # a planning forecaster (MotionMatch) forecasts the whole burst once, from the real
        # window before its first miss; the plan covers fade's horizon (or PLAN_STEPS) and is
        # made again from the window if a burst outlasts it
        self._plans = bool(forecaster.plans) and not forecaster.online
        self._plan_steps = PLAN_STEPS if policy.fade is None else policy.fade.stop_after
        self._plan: _Plan | None = None
        self._plan_origin = 0
        # the burst's first plan, whose spread is read up to the burst's depth for
        # fade.spread_limit (None: not reading), and the rows read so far
        self._scanned_plan: _Plan | None = None
        self._scanned = 0
        # (slot count, plan) made ahead of a miss by prepare_plan, while the agent waits
        self._prepared: tuple[int, _Plan] | None = None
        # a chain whose spread does not depend on the history (VAR): its table, once
        self._chain_spread = (None if self._plans or self._is_hold or forecaster.online
                              else forecaster.burst_spread(self._plan_steps))
        self._spread_after: int | None = None  # fade's start moved earlier by the spread
        self._slot_spread: np.ndarray | None = None
        #: per joint, the spread of the forecast the latest slot executed (None: the slot was
        #: not a forecast, or the forecaster reports no spread); the agent's telemetry
        self.forecast_spread: np.ndarray | None = None
        #: called with a sequence number when a piggybacked forecast is needed but was offered
        #: without its values (the batch form computes them lazily)
        self.piggy_source: Callable[[int], np.ndarray | None] | None = None
        self.counters = RecoveryCounters()

    # -- state ---------------------------------------------------------------------------
    @property
    def slot(self) -> int:
        """Index of the next slot :meth:`execute` runs."""
        return self._count

    @property
    def last_executed(self) -> np.ndarray:
        """The latest executed command (a copy)."""
        return self._executed[0].copy()

    @property
    def settled(self) -> bool:
        """True when an on-time command would simply pass through (the last two slots executed
        their real commands, no rejoin is under way, the forecaster does not adapt)."""
        return (self._verbatim >= 2 and not self._rejoining and not self.forecaster.online
                and self.counters.current_burst == 0)

    def _window(self, slot: int | None = None) -> np.ndarray:
        """The R history entries before ``slot`` (default: the next slot), oldest first."""
        start = ((self._count if slot is None else slot) - self._lags) % self._span
        return self._history[start:start + self._lags]

    def _put(self, slot: int, value: np.ndarray, own: bool) -> None:
        position = slot % self._span
        self._history[position] = value
        self._history[position + self._span] = value
        self._own[position] = own

    # -- inputs besides the slot's own command ---------------------------------------------
    def resync(self, seq: int, command: np.ndarray) -> None:
        """A late command ``seq`` arrived: with resync on, it replaces the history entry."""
        if self.policy.resync and self._count - self._lags <= seq < self._count:
            self._put(seq, command, own=False)
            self.counters.resynced += 1
            self._plan = None   # a plan is made again from the corrected window
            # the forecasts made after it were fed a guess for this slot: redo them from the
            # truth, so the window stays one consistent chain (a VAR fitted on smooth motion
            # amplifies the kink of a true command spliced between stale forecasts)
            for slot in range(max(seq + 1, self._lags), self._count):
                if self._own[slot % self._span]:
                    self._put(slot, self._forecast(self._window(slot)), own=True)

    def offer_piggyback(self, seq: int, forecast: np.ndarray | None = None) -> None:
        """Packet ``seq`` (received) carried ``forecast`` (steps, d) for slots seq+1, seq+2, ...

        Only the newest packet's forecast is kept. ``forecast=None`` defers to
        :attr:`piggy_source`.
        """
        if self.policy.piggyback is not None and seq > self._piggy_seq:
            self._piggy_seq, self._piggy = seq, forecast

    def _piggyback_for(self, slot: int) -> np.ndarray | None:
        ahead = slot - self._piggy_seq - 1
        if self.policy.piggyback is None or self._piggy_seq < 0 or ahead < 0:
            return None
        if self._piggy is None and self.piggy_source is not None:
            self._piggy = self.piggy_source(self._piggy_seq)
        if self._piggy is None or ahead >= len(self._piggy):
            return None
        return self._piggy[ahead]

    # -- one slot --------------------------------------------------------------------------
    def execute(self, command: np.ndarray | None) -> tuple[np.ndarray, Status]:
        """Execute the next slot: ``command`` is its real command if it arrived in time."""
        own_motion = command is not None and self._verbatim >= 2
        self._slot_spread = None
        if command is None:
            q, status, history = self._on_miss()
        else:
            self._plan = None   # the burst is over: the next one plans from the truth
            q, status = self._on_time(command)
            history = command
            own_motion = own_motion and q is command
        if self._clamp is not None:
            if command is not None and status is Status.ON_TIME and not own_motion:
                q = self._catch_up(command)         # back to the operator after a miss
            limited = self._clamp(q, self._executed[0], self._executed[1])
            if own_motion:  # the operator's own motion: executed as sent, reported
                if not self._clamp.allows(q, self._executed[0], self._executed[1]):
                    self.counters.beyond_limits += 1
            elif not np.array_equal(limited, q):
                self.counters.limited += 1
                if self._planner is not None and np.max(np.abs(limited - q)) > 1e-9:
                    self._planner.stop()  # its state no longer matches the executed one
                q = limited
        verbatim = command is not None and q is command
        if command is not None:
            self._unreached = not verbatim
        self.forecast_spread = self._slot_spread if status is Status.FORECAST else None
        self._record(q, history, status, verbatim=verbatim)
        return q, status

    def _catch_up(self, command: np.ndarray) -> np.ndarray:
        """The slot that closes the gap to ``command`` as fast as the limits allow without
        overshooting it (the limits without rejoin, when the real commands resume away from
        the executed pose).

        In the frame of the operator's motion (velocity ``v_c``, zero when the command before
        was missed) the error ``e = x - c`` closes at the braking speed of the acceleration
        limit (:func:`~foreco.recovery.limits.brake_speed`, the exact slot-by-slot bound), so
        it reaches 0 and stays there instead of swinging past the command as a plain projection
        onto the limits does. ``command`` itself (the same object) once the gap is closed.
        """
        period = self.period_s
        v_c = self._target_velocity
        if v_c is None:
            v_c = self._forecast_velocity(command)
        self._virtual, self._virtual_velocity = command, v_c
        last = self._executed[0]
        error = last - (command - v_c * period)
        close = brake_speed(np.abs(error), self._clamp.brake_step, period)
        proposal = last + (v_c - np.sign(error) * close) * period
        # landed on the command (up to rounding): the command itself, so the slot is verbatim
        return command if np.max(np.abs(proposal - command)) <= 1e-12 else proposal

    def _forecast_velocity(self, command: np.ndarray) -> np.ndarray:
        """The operator's velocity when the command before ``command`` was missed: the slope
        of the forecast chain at its last slot, if that slot executed a forecast and coast
        is on (the chain's estimate of the operator's motion), else 0 (as if the operator
        had stopped: the return brakes onto the command)."""
        fade = self.policy.fade
        previous = (self._count - 1) % self._span
        if fade is None or not fade.coast or self._count < 2 or not self._own[previous]:
            return np.zeros_like(command)
        return (self._history[previous] - self._history[(self._count - 2) % self._span]) \
            / self.period_s

    def _on_time(self, command: np.ndarray) -> tuple[np.ndarray, Status]:
        resumed = self.counters.current_burst > 0
        self._diverged = False
        if self.forecaster.online and self._count >= self._lags:
            self.forecaster.observe(self._window(), command)
        target_velocity = self._real_velocity(command)
        self._target_velocity = target_velocity
        self._last_real = (self._count, command)
        if self._planner is None:
            return command, Status.ON_TIME
        last = self._executed[0]
        if not self._rejoining and not (
                resumed and np.max(np.abs(command - last)) > self._planner.threshold):
            return command, Status.ON_TIME
        if not self._planner.active:
            self._planner.start(self._executed, command, target_velocity)
        q, reached = self._planner.step(command, target_velocity)
        if not reached and np.max(np.abs(q - command)) <= self.policy.rejoin.settle:
            reached = np.array_equal(self._clamp(command, last, self._executed[1]), command)
            if reached:
                self._planner.stop()
        self._rejoining = not reached
        return (command, Status.ON_TIME) if reached else (q, Status.REJOIN)

    def _real_velocity(self, command: np.ndarray) -> np.ndarray | None:
        """The operator's velocity, if the command before this one is known (else None)."""
        if self._last_real is not None and self._last_real[0] == self._count - 1:
            return (command - self._last_real[1]) / self.period_s
        return None

    def _on_miss(self) -> tuple[np.ndarray, Status, np.ndarray]:
        """Executed command, status and history entry of a missed slot.

        The history keeps the raw proposal (the forecaster's own chain, as in the paper), and
        fade scales each of its steps for the executed command: ``x_i = x_{i-1} + factor**m *
        (p_i - p_{i-1})`` on the m-th faded slot. Fading the chain itself would feed the
        forecaster a kinked window it never saw in training (a VAR fitted on smooth motion
        amplifies it).
        """
        last = self._executed[0]
        burst = self.counters.current_burst + 1
        fade = self.policy.fade
        if burst == 1:
            self._start_burst()
        if self._scanned_plan is not None:
            self._scan_spread(burst)
        after = self._fade_after(fade)
        if fade is not None and fade.coast and self._approaching() \
                and (burst > after or self._diverged):
            return self._approach(fade, burst)
        if fade is not None and burst > fade.hold_after:
            status = Status.STOPPED if burst > fade.stop_after else Status.HOLD
            return last.copy(), status, last.copy()
        if fade is not None and fade.coast and burst > after:
            return self._coast(fade, burst, after)  # the chain is not read past 'after'
        proposal, status = self._proposal()
        if fade is None or status is not Status.FORECAST:
            return proposal, status, proposal
        if self._diverged or self._implausible(proposal, fade):
            # the chain is running away: keep the executed velocity (fading it), as UR does
            self._diverged = True
            self._slot_spread = None
            self.counters.guarded += 1
            if fade.coast and self._approaching():
                return self._approach(fade, burst)
            return self._coast(fade, burst, after)
        if burst <= after:
            return proposal, status, proposal
        previous = self._history[(self._count - 1) % self._span]
        gain = fade.factor ** (burst - after)
        return last + gain * (proposal - previous), status, proposal

    def _start_burst(self) -> None:
        """At a burst's first miss: make the plan of a planning forecaster, and find the
        depth at which the spread passes ``fade.spread_limit`` (None: it does not)."""
        self._plan, self._spread_after, self._scanned_plan = None, None, None
        fade = self.policy.fade
        limit = None if fade is None else fade.spread_limit
        if self._plans and not self._is_hold and self._count >= self._lags \
                and self._piggyback_for(self._count) is None:
            self._make_plan()
            if limit is not None:      # read its spread as the burst deepens (_scan_spread)
                self._scanned_plan, self._scanned = self._plan, 0
        elif limit is not None and self._chain_spread is not None:
            wide = np.flatnonzero(np.max(self._chain_spread, axis=1) > limit)
            if len(wide):
                self._spread_after = int(wide[0])  # misses before the first wide one

    def _scan_spread(self, burst: int) -> None:
        """Find the first row of the burst's first plan whose spread (largest joint) passes
        ``fade.spread_limit``, among its rows 0 .. burst - 1: what decides the burst-th miss
        (fade starts there, as if the whole plan had been read at the first miss)."""
        plan, limit = self._scanned_plan, self.policy.fade.spread_limit
        while self._scanned < min(burst, plan.steps):
            spread = plan.row(self._scanned)[1]
            if spread is None:              # a plan without a spread: no limit applies
                self._scanned_plan = None
                return
            if np.max(spread) > limit:
                self._spread_after = self._scanned  # misses before the first wide one
                self._scanned_plan = None
                return
            self._scanned += 1
        if self._scanned >= plan.steps:
            self._scanned_plan = None

    def prepare_plan(self) -> bool:
        """Make now the first part of the plan that the next slot would start if it is missed
        (a planning forecaster, after an on-time slot, once per slot); True if one was made.

        The agent calls this while it waits for the next slot, so a burst's first miss finds
        its plan made: the same plan (it is used only if the window is still the same at the
        miss), off the tick's critical path."""
        if not self._plans or self._is_hold or self.counters.current_burst \
                or self._count < self._lags:
            return False
        if self._prepared is not None and self._prepared[0] == self._count:
            return False
        plan = _Plan(self.forecaster, self._window().copy(), self._plan_steps)
        plan.row(0)
        self._prepared = (self._count, plan)
        return True

    def _make_plan(self) -> None:
        window, prepared, self._prepared = self._window(), self._prepared, None
        if prepared is not None and prepared[0] == self._count \
                and np.array_equal(prepared[1].window, window):
            self._plan = prepared[1]
        else:   # a copy: the window is a view of the history ring, which the burst overwrites
            self._plan = _Plan(self.forecaster, window.copy(), self._plan_steps)
        self._plan_origin = self._count

    def _fade_after(self, fade) -> int:  # noqa: ANN001
        """Misses before fade starts: ``fade.after``, or earlier where the spread says so."""
        if fade is None:
            return 0
        return fade.after if self._spread_after is None else min(fade.after, self._spread_after)

    def _approaching(self) -> bool:
        """The latest real command was not reached and the catch-up left a virtual operator
        to approach (not after a rejoin transition, which plans its own way back)."""
        return self._unreached and self._clamp is not None and self._virtual is not None \
            and not self._rejoining

    def _approach(self, fade, burst: int) -> tuple[np.ndarray, Status, np.ndarray]:  # noqa: ANN001
        """Keep closing the gap to the operator, whom the limits kept the arm from reaching:
        the latest real command moved on at the velocity the catch-up assumed, decayed by
        ``factor`` per slot, approached as fast as the limits allow without overshooting (the
        catch-up's rule); past ``stop_after`` misses the status is STOPPED."""
        period = self.period_s
        velocity = self._virtual_velocity * fade.factor
        target = self._virtual + velocity * period
        self._virtual, self._virtual_velocity = target, velocity
        last = self._executed[0]
        error = last - (target - velocity * period)
        close = brake_speed(np.abs(error), self._clamp.brake_step, period)
        q = last + (velocity - np.sign(error) * close) * period
        if np.max(np.abs(q - target)) <= 1e-12:
            q = target.copy()
        status = Status.STOPPED if burst > fade.stop_after else Status.HOLD
        return q, status, q

    def _coast(self, fade, burst: int, after: int) -> tuple[np.ndarray, Status, np.ndarray]:  # noqa: ANN001
        """Keep the executed velocity, decayed by ``factor`` past ``after`` misses; hold when
        that velocity is above ``guard_velocity`` (the executed motion was itself a jump)."""
        last = self._executed[0]
        step = last - self._executed[1]
        if np.any(np.abs(step) > fade.guard_velocity * self.period_s):
            return last.copy(), Status.HOLD, last.copy()  # not a speed to keep: hold
        gain = fade.factor if burst > after else 1.0
        q = last + gain * step
        return q, Status.FORECAST, q

    def _implausible(self, proposal: np.ndarray, fade) -> bool:  # noqa: ANN001
        """True when the forecast chain's acceleration exceeds ``fade.guard_acceleration``
        rad/s^2 on a joint: the proposal's, and with ``guard_window`` every one along the
        window too (the same ``|a - 2 b + c| / Omega^2 > guard`` test, entry by entry)."""
        if not np.all(np.isfinite(proposal)):
            return True
        limit = fade.guard_acceleration * self.period_s * self.period_s
        h1 = self._history[(self._count - 1) % self._span]
        h2 = self._history[(self._count - 2) % self._span]
        if np.any(np.abs(proposal - 2.0 * h1 + h2) > limit):
            return True
        if fade.guard_window and self._count >= 3:
            start = (self._count - min(self._lags, self._count)) % self._span
            window = self._history[start:start + min(self._lags, self._count)]
            return bool(np.any(np.abs(window[2:] - 2.0 * window[1:-1] + window[:-2]) > limit))
        return False

    def _proposal(self) -> tuple[np.ndarray, Status]:
        piggy = self._piggyback_for(self._count)
        if piggy is not None:
            self.counters.piggybacked += 1
            self._piggy_used = self._count
            return np.array(piggy, dtype=np.float64), Status.FORECAST
        if self._is_hold or self._count < self._lags:
            return self._executed[0].copy(), Status.HOLD
        if self._plans:
            ahead = self._count - self._plan_origin
            if self._plan is None or ahead >= self._plan.steps:
                self._make_plan()   # a burst that began before R commands, or outlasted it
                ahead = 0
            row, spread = self._plan.row(ahead)
            if spread is not None:
                self._slot_spread = spread
            return row.copy(), Status.FORECAST
        if self._chain_spread is not None:
            depth = self.counters.current_burst
            if depth < len(self._chain_spread):
                self._slot_spread = self._chain_spread[depth]
        return self._forecast(self._window()), Status.FORECAST

    def _forecast(self, window: np.ndarray) -> np.ndarray:
        if self._linear is None:
            p = np.asarray(self.forecaster._predict_next(window), dtype=np.float64)
            if self._anchor:  # stabilise without a linear form: forecast the step from the pose
                rest = np.tile(window[-1], (len(window), 1))
                p = window[-1] + (p - np.asarray(self.forecaster._predict_next(rest)))
            return p
        return lag_sum_step(window, *self._linear)

    def _record(self, q: np.ndarray, history: np.ndarray, status: Status, verbatim: bool) -> None:
        own = status is Status.FORECAST and self._piggy_used != self._count
        self._put(self._count, history, own)
        self._executed[2] = self._executed[1]
        self._executed[1] = self._executed[0]
        self._executed[0] = q
        self._verbatim = self._verbatim + 1 if verbatim else 0
        self._count += 1
        self._count_status(status)

    def pass_through(self, commands: np.ndarray, beyond_limits: int = 0) -> None:
        """Record a block of on-time commands executed exactly as sent.

        Only valid while :attr:`settled`; ``beyond_limits`` is how many of them the limits would
        have changed given the two commands before each (the batch form counts them); it equals
        calling :meth:`execute` on each.
        """
        n = len(commands)
        if n == 0:
            return
        slots = np.arange(self._count, self._count + n)
        tail = slice(max(0, n - self._span), n)  # later entries would overwrite earlier ones
        positions = slots[tail] % self._span
        self._history[positions] = commands[tail]
        self._history[positions + self._span] = commands[tail]
        self._own[positions] = False
        self._plan, self.forecast_spread = None, None
        recent = np.concatenate([commands[::-1][:3], self._executed])[:3]
        self._executed[:] = recent
        self._verbatim += n
        self._last_real = (self._count + n - 1, commands[-1].copy())
        self._count += n
        self.counters.on_time += n
        self.counters.beyond_limits += int(beyond_limits)
        self.counters.current_burst = 0

    def _count_status(self, status: Status) -> None:
        c = self.counters
        name = _COUNTER_OF_STATUS[status]
        setattr(c, name, getattr(c, name) + 1)
        if status is Status.ON_TIME or status is Status.REJOIN:
            c.current_burst = 0
            return
        c.current_burst += 1
        c.longest_burst = max(c.longest_burst, c.current_burst)


def miss_status(forecaster: Forecaster, executed_count: int) -> Status:
    """Status of a plain-rule miss after ``executed_count`` slots."""
    if isinstance(forecaster, Hold) or executed_count < forecaster.history_length:
        return Status.HOLD
    return Status.FORECAST
