"""The policy rule of :class:`~foreco.recovery.stream.RecoveryStream` as one compiled pass.

:func:`~foreco.recovery.core.simulate_detailed` with an active policy drives a
:class:`~foreco.recovery.stream.RecoveryStream` slot by slot in Python (10,000 to 20,000 slots per
second). For the policies and forecasters below, :func:`_policy_recovery` executes the same rule
over the whole stream in one loop (some 5 million slots per second with fade, limits and
stabilise on: ``benchmarks/bench_recovery.py``), compiled by numba (imported lazily: ``import
foreco`` never imports numba; the same source runs as plain Python, which the tests compare):

* forecasters with a linear one-step forecast (:func:`~foreco.recovery.compiled.linear_form`:
  Hold, MovingAverage, VAR, or one with ``_linear_form``), offline (``online = False``); with
  ``stabilise`` the forecast is :func:`~foreco.recovery.stability.stabilised_form` of it, as the
  stream builds it;
* planning forecasters (``plans = True``: :class:`~foreco.forecast.MotionMatch`) whose plan is
  compiled (``_plan_arrays()`` is not None: numba installed, ``query_engine`` not
  ``"scipy"``). As in the stream, a burst's first miss plans the burst from the R history
  entries before it (``fade.stop_after`` steps, or :data:`~foreco.recovery.stream.PLAN_STEPS`
  without fade), a burst that began before R slots plans at its first miss from slot R on,
  and one that outlasts its plan plans again; the plan is made by
  :func:`foreco.forecast.motion_match._follow`, the compiled function ``MotionMatch._plan``
  itself calls (the plain-Python engine calls its source), so the plans are the stream's bits.
  Only the plan rows a burst reads are made (a row does not depend on how many are), all of
  them with a spread limit. ``stabilise`` changes nothing here, as in the stream (a plan is
  not a linear chain);
* any combination of the switches ``fade`` (with ``coast``, the guard and ``guard_window``,
  ``hold_after``, ``stop_after`` and ``spread_limit``: fade starts at the first step whose
  largest spread passes the limit if that is earlier than ``after``, read from the burst's
  plan, or from the chain's ``burst_spread`` table of a linear forecaster, VAR's), ``limits``
  (the clamp of :class:`~foreco.recovery.limits.LimitClamp`, the catch-up after a miss, the
  ``limited`` and ``beyond_limits`` counters) and ``stabilise``, and a calibrated (``auto``)
  policy made of them.

Not here, so on the Python stream: ``rejoin`` (its transitions are planned by ruckig, a C++
library called through Python, which compiled code cannot call), ``resync`` (late commands
rewrite the history and re-forecast the window behind them) and ``piggyback`` (the sender's
forecasts are made lazily, by the sender's model in Python), online or non-linear forecasters
(their ``_predict_next`` is Python), and a planning forecaster whose plan is made in Python
(the scipy query engine). :func:`kernel_refusal` says which applies. The agent's one-slot step
(:mod:`foreco.recovery.fast_tick`) shares the helpers and runs the same rule, plans and spread
limit included.

Bit for bit
-----------
The result (executed commands, status per slot, :class:`~foreco.recovery.stream.
RecoveryCounters`) is the stream's exactly, not within a tolerance: every value comes from the
same IEEE double operations in the same order as in :mod:`foreco.recovery.stream`,
:mod:`foreco.recovery.limits` and :mod:`foreco.recovery.compiled`:

* the forecast is the fixed-order lag sum of :func:`~foreco.recovery.compiled.lag_sum_step`
  (``acc = intercept[j]; acc += W[j, m] * window[m]`` for m in order);
* numpy's ``maximum``/``minimum``/``clip`` are spelt out with their tie and NaN rules (a tie
  returns the second operand, a NaN operand propagates; see :func:`_max`), ``sign`` returns +0.0
  for either zero, and each expression keeps the stream's association (``proposal - 2.0 * h1 +
  h2``, ``step * n * (n + 1.0) / 2.0``, ...);
* fade's gains ``factor ** (burst - after)`` are computed by Python, the stream's own
  expression, into a table indexed by the exponent (so a spread's earlier start reads it
  too): numba's ``float ** int`` multiplies repeatedly (it differs from C's ``pow`` in the
  last bits for most exponents), so the kernel never raises to a power;
* one value is skipped, not computed differently: a joint farther than :func:`_far_rooms`
  from a position limit has a brake speed above its speed limit, so the clamp's speed window
  is capped by the speed limit there whatever the brake speed's exact value (which the clamp
  computes only nearer the limits).

The stream's state maps onto arrays: the history the forecaster reads is one row per slot
(the raw proposal on a miss, the real command on an on-time slot; the initial pose before slot
0), the executed ring is the executed array itself (the initial pose twice before slot 0), the
operator's velocity is known exactly when the previous slot was on time (the stream's
``_last_real`` is always the latest on-time command), ``_verbatim``, ``_diverged``, the burst
counters, the plan's origin and the burst's fade start are scalars updated where the stream
updates them, and the plan and its spread are arrays made at the stream's ``_make_plan``
(every on-time slot drops the stream's plan; here the next burst's first miss does, the only
point that could read it). The batch form's block copy
of settled on-time stretches is not needed: the kernel executes each slot as the stream's
``execute`` would, which the block copy equals.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from foreco.errors import ConfigError
from foreco.forecast.base import Forecaster
from foreco.forecast.motion_match import _follow
from foreco.forecast.simple import Hold
from foreco.jit import rebind
from foreco.recovery.compiled import linear_form
from foreco.recovery.limits import LimitClamp
from foreco.recovery.policy import RecoveryPolicy
from foreco.recovery.stability import stabilised_form
from foreco.recovery.stream import PLAN_STEPS, RecoveryCounters

__all__ = ["kernel_refusal", "policy_recovery"]

#: the order of the kernel's counter array
_COUNTERS = ("on_time", "forecast", "hold", "stopped", "limited", "beyond_limits", "guarded",
             "current_burst", "longest_burst")


def kernel_refusal(forecaster: Forecaster, policy: RecoveryPolicy) -> str | None:
    """Why the compiled policy kernel cannot run ``policy`` with ``forecaster`` (None if it can).

    Parameters
    ----------
    forecaster : Forecaster
        Fitted model.
    policy : RecoveryPolicy

    Returns
    -------
    str or None
        A phrase naming the reason, e.g. ``"'rejoin' plans with ruckig, which compiled code
        cannot call"``.
    """
    name = type(forecaster).__name__
    if forecaster.online:
        return f"the {name} adapts online (its update runs in Python)"
    if policy.rejoin is not None:
        return "'rejoin' plans with ruckig, which compiled code cannot call"
    if policy.resync:
        return "'resync' rewrites the history with late commands (Python stream only)"
    if policy.piggyback is not None:
        return "'piggyback' uses the sender's forecasts, made in Python"
    if getattr(forecaster, "plans", False):
        if _plan_arrays(forecaster) is None:
            return (f"the {name} plans each burst in Python (query_engine "
                    f"{getattr(forecaster, 'query_engine', None)!r}, or numba missing: no "
                    "compiled plan, _plan_arrays() is None)")
        return None
    if linear_form(forecaster) is None:
        return f"the {name} has no linear one-step forecast (_linear_form)"
    return None


def _plan_arrays(forecaster: Forecaster) -> tuple | None:
    """The compiled plan's arguments of a planning forecaster (``_plan_arrays()``), or None."""
    method = getattr(forecaster, "_plan_arrays", None)
    return None if method is None else method()


# ---------------------------------------------------------------------------------------------
# scalar rules (numpy's elementwise semantics, one double at a time)
# ---------------------------------------------------------------------------------------------
def _max(a, b):  # noqa: ANN001, ANN202
    """``np.maximum`` on doubles: a NaN operand propagates, a tie (also -0.0 vs 0.0) gives b."""
    return a if (a > b or a != a) else b


def _min(a, b):  # noqa: ANN001, ANN202
    """``np.minimum`` on doubles: a NaN operand propagates, a tie gives b."""
    return a if (a < b or a != a) else b


def _clip(x, low, high):  # noqa: ANN001, ANN202
    """``np.clip`` on doubles (``min(max(x, low), high)`` with numpy's clip rules)."""
    m = x if (x > low or x != x) else low
    return m if (m < high or m != m) else high


def _sign(x):  # noqa: ANN001, ANN202
    """``np.sign`` on a double: +1.0, -1.0, +0.0 for either zero, NaN for NaN."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    if x == 0.0:
        return 0.0
    return x


def _brake_speed(room, step, period):  # noqa: ANN001, ANN202
    """:func:`foreco.recovery.limits.brake_speed` for one joint, the same operations."""
    n = np.floor((np.sqrt(1.0 + 8.0 * room / step) - 1.0) / 2.0)
    if step * n * (n + 1.0) / 2.0 > room:
        n = n - 1.0
    if step * (n + 1.0) * (n + 2.0) / 2.0 <= room:
        n = n + 1.0
    return (room + step * n * (n + 1.0) / 2.0) / (period * (n + 1.0))


def _clamp_joint(proposal, last, before, lower, upper, vmax, a_step, u, far,  # noqa: ANN001, ANN202
                 period):
    """:meth:`foreco.recovery.limits.LimitClamp.__call__` for one joint, the same operations.

    One shortcut, exact: ``room >= far`` (finite) implies ``brake_speed(room) > vmax`` (see
    :func:`_far_rooms`), and then ``min(vmax, brake_up)`` is ``vmax`` and ``max(-vmax,
    brake_down)`` is ``-vmax`` whatever the brake speed's value, so it is not computed.
    """
    v_last = (last - before) / period
    room_up = _max(upper - last, 0.0)
    room_down = _max(last - lower, 0.0)
    if room_up >= far and room_up < np.inf:
        cap_up = vmax
    else:
        cap_up = _min(vmax, _brake_speed(room_up, u, period))
    if room_down >= far and room_down < np.inf:
        cap_down = -vmax
    else:
        cap_down = _max(-vmax, -_brake_speed(room_down, u, period))
    v_high = _min(cap_up, v_last + a_step)
    v_low = _max(cap_down, v_last - a_step)
    v_low = _min(v_low, v_high)
    velocity = (proposal - last) / period
    if velocity >= v_low and velocity <= v_high:
        moved = proposal
    else:
        moved = last + _clip(velocity, v_low, v_high) * period
    return _clip(moved, _min(lower, last), _max(upper, last))


def _far_rooms(velocity: np.ndarray, acceleration: np.ndarray, period: float) -> np.ndarray:
    """Per joint, a distance to a position limit beyond which the brake speed exceeds the
    speed limit: ``brake_speed(room) > vmax`` for every finite ``room >= far``.

    With ``k = n + 1`` in :func:`~foreco.recovery.limits.brake_speed` (``u = a T^2``),
    ``u (k - 1) k / 2 <= room < u k (k + 1) / 2``, so the speed ``(room + u (k - 1) k / 2) /
    (T k) >= a T (k - 1) > sqrt(2 a room) - 1.5 a T``, which is ``>= 2 vmax`` from ``room =
    (2 vmax + 1.5 a T)^2 / (2 a)`` on: twice the speed limit, a margin no rounding of the
    formula (relative 1e-15) comes near. 1 % more, for the rounding of ``far`` itself.
    """
    return 1.01 * (2.0 * velocity + 1.5 * acceleration * period) ** 2 / (2.0 * acceleration)


def _coast(executed, e, burst, after, factor, speed_limit, q_out, raw):  # noqa: ANN001, ANN202
    """``RecoveryStream._coast``: the executed velocity, decayed past ``after``; hold (status 2)
    when it is above the guard's speed. Writes the slot's command and history entry (both the
    same values) and returns the status."""
    d = q_out.shape[0]
    for j in range(d):
        if abs(executed[e - 1, j] - executed[e - 2, j]) > speed_limit:
            for k in range(d):
                q_out[k] = executed[e - 1, k]
                raw[k] = executed[e - 1, k]
            return 2
    gain = factor if burst > after else 1.0
    for j in range(d):
        last = executed[e - 1, j]
        q_out[j] = last + gain * (last - executed[e - 2, j])
        raw[j] = q_out[j]
    return 1


def _clamp_slot(q_out, executed, e, lower, upper, vmax, a_step, u, far, period,  # noqa: ANN001, ANN202
                limited_q):
    """The limits on one slot's command (``LimitClamp``): writes ``limited_q``; returns whether
    it differs from ``q_out`` and whether ``q_out`` lies inside the position limits."""
    changed = False
    inside = True
    for j in range(q_out.shape[0]):
        limited_q[j] = _clamp_joint(q_out[j], executed[e - 1, j], executed[e - 2, j], lower[j],
                                    upper[j], vmax[j], a_step[j], u[j], far[j], period)
        if limited_q[j] != q_out[j]:
            changed = True
        if not (q_out[j] >= lower[j] and q_out[j] <= upper[j]):
            inside = False
    return changed, inside


def _approach(executed, e, vt, vv, factor, burst, stop_after, u, period, q_out,  # noqa: ANN001, ANN202
              raw):
    """``RecoveryStream._approach``: the virtual operator ``vt`` moves on at ``vv`` decayed by
    ``factor``; close the gap to it by the catch-up's rule; HOLD (2), or STOPPED (3) past
    ``stop_after``."""
    d = q_out.shape[0]
    landed = True
    for j in range(d):
        velocity = vv[j] * factor
        target = vt[j] + velocity * period
        vt[j] = target
        vv[j] = velocity
        last = executed[e - 1, j]
        error = last - (target - velocity * period)
        close = _brake_speed(abs(error), u[j], period)
        q_out[j] = last + (velocity - _sign(error) * close) * period
        if not abs(q_out[j] - target) <= 1e-12:
            landed = False
    for j in range(d):
        if landed:
            q_out[j] = vt[j]
        raw[j] = q_out[j]
    return 3 if burst > stop_after else 2


def _chain_proposal(executed, e, history, h, slot, lags, is_hold,  # noqa: ANN001, ANN202
                    weights, intercept, raw):
    """RecoveryStream._proposal for a missed slot: hold the last executed command (Hold, or
    fewer than R slots so far: status 2) or chain the linear forecaster on the last R of
    ``history`` (status 1), into ``raw``; lag_sum_step's order, m = r * d + c ascending."""
    d = raw.shape[0]
    if is_hold or slot < lags:
        for j in range(d):
            raw[j] = executed[e - 1, j]
        return 2
    base = h - lags
    for j in range(d):
        acc = intercept[j]
        for r in range(lags):
            for c in range(d):
                acc += weights[j, r * d + c] * history[base + r, c]
        raw[j] = acc
    return 1


def _implausible(proposal, history, h, slot, lags, limit, guard_window):  # noqa: ANN001, ANN202
    """``RecoveryStream._implausible``: a non-finite proposal, or a second difference above
    ``limit`` (the proposal's, and with ``guard_window`` the window's)."""
    d = proposal.shape[0]
    for j in range(d):
        if not math.isfinite(proposal[j]):
            return True
    for j in range(d):
        if abs(proposal[j] - 2.0 * history[h - 1, j] + history[h - 2, j]) > limit:
            return True
    if guard_window and slot >= 3:
        width = min(lags, slot)
        for k in range(h - width, h - 2):
            for j in range(d):
                if abs(history[k + 2, j] - 2.0 * history[k + 1, j] + history[k, j]) > limit:
                    return True
    return False


def _make_plan(history, h, window, inverse, lags, k, eps, keys, keys_t,  # noqa: ANN001, ANN202
               dims, splits, lesser, greater, start, end, order, last, stop, commands, lead,
               lead_weights_t, lead_intercept, lead_spread, plan, spread):
    """``RecoveryStream._make_plan``: the planning forecaster's plan and spread (``plan``,
    ``spread``: (steps, d)) from the window of the R history entries before row ``h``, by
    :func:`foreco.forecast.motion_match._follow` (the function ``MotionMatch._plan`` calls)."""
    for r in range(lags):
        for j in range(window.shape[2]):
            window[0, r, j] = history[h - lags + r, j]
    _follow(window, inverse, lags, k, eps, keys, keys_t, dims, splits, lesser, greater, start,
            end, order, last, stop, commands, lead, lead_weights_t, lead_intercept, lead_spread,
            0, plan, spread)


def _misses_ahead(missed, i, steps):  # noqa: ANN001, ANN202
    """Consecutive misses from slot ``i`` on, at most ``steps``: the plan rows a burst reads.
    Row h of a plan does not depend on how many rows are made, so making only these gives the
    stream's values (the stream's plan keeps its full length for the re-plan test)."""
    m = 0
    while m < steps and i + m < missed.shape[0] and missed[i + m]:
        m += 1
    return m


def _first_wide(spread, limit):  # noqa: ANN001, ANN202
    """``RecoveryStream._start_burst``'s spread test: the first row whose largest entry
    (``np.max``: NaN if any entry is NaN, and NaN is never wide) is above ``limit``; -1: none."""
    for row in range(spread.shape[0]):
        wide = False
        nan = False
        for j in range(spread.shape[1]):
            v = spread[row, j]
            if v != v:
                nan = True
            elif v > limit:
                wide = True
        if wide and not nan:
            return row
    return -1


# ---------------------------------------------------------------------------------------------
# the kernel
# ---------------------------------------------------------------------------------------------
def _policy_recovery(q, missed, weights, intercept, lags, is_hold,  # noqa: ANN001, ANN202, C901
                     fade, after, hold_after, stop_after, factor, gains, accel_limit,
                     speed_limit, coast, guard_window,
                     limits, lower, upper, vmax, a_step, u, far, period,
                     plans, plan_steps, spread_limit, chain_after,
                     p_inverse, p_lags, p_k, p_eps, p_keys, p_keys_t, p_dims, p_splits, p_lesser,
                     p_greater, p_start, p_end, p_order, p_last, p_stop, p_train,
                     p_lead, p_lead_w, p_lead_b, p_lead_spread,
                     executed, history, status, counters):
    """The stream's rule over the whole stream; one source for numba and for plain Python.

    ``executed`` (T + 2, d) and ``history`` (T + P, d) come with the initial pose in their
    first 2 and P >= 2 rows (the pose before slot 0); slot i writes ``executed[i + 2]`` (what
    the arm did) and ``history[i + P]`` (what the forecaster reads), ``status[i]``, and the
    counters (in the order of :data:`_COUNTERS`) are written at the end. ``gains[k]`` is
    ``factor ** k`` as Python computes it, for k up to ``hold_after`` (or T).

    With ``plans`` the forecast is the planning forecaster's plan (``weights`` and
    ``intercept`` are not read): made at a burst's first miss from the R history entries
    before it (R = ``lags`` slots in), ``plan_steps`` long, made again when a burst outlasts
    it; ``p_inverse`` .. ``p_lead_spread`` are :func:`~foreco.forecast.motion_match._follow`'s
    arguments (``_plan_arrays()``; ``p_train`` the training commands, ``p_lead`` .. the lead
    chain's). ``spread_limit`` > 0
    (fade's, 0: off) moves a burst's fade start to the plan's first wide step;
    ``chain_after`` (>= 0) is that step for a chain whose spread does not depend on the
    history (VAR's ``burst_spread``; -1: none).
    """
    n, d = q.shape
    pad = history.shape[0] - n
    q_out = np.empty(d)
    raw = np.empty(d)
    limited_q = np.empty(d)
    steps = plan_steps if plans else 1   # the plan's length in the stream (re-plan test)
    window = np.empty((1, lags, d))
    plan = np.empty((1, d))              # its rows this burst reads (all with a spread limit)
    plan_spread = np.empty((1, d))
    planned = False       # RecoveryStream._plan is not None
    origin = 0            # RecoveryStream._plan_origin
    burst_after = after   # RecoveryStream._fade_after: after, or the spread's earlier start
    verbatim = 2          # consecutive latest slots that executed their real command verbatim
    burst = 0             # current_burst
    longest = 0
    diverged = False      # fade's guard rejected this burst's chain
    unreached = False     # the latest real command's slot was shaped by the limits
    vt = np.zeros(d)      # the virtual operator of RecoveryStream._approach, and its velocity
    vv = np.zeros(d)
    on_time = 0
    n_forecast = 0
    n_hold = 0
    n_stopped = 0
    n_limited = 0
    beyond = 0
    guarded = 0
    for i in range(n):
        e = i + 2
        h = i + pad
        if not missed[i]:
            # -- on time: RecoveryStream._on_time (no planner), then the limits
            diverged = False
            own = verbatim >= 2
            is_command = True      # q is command
            for j in range(d):
                q_out[j] = q[i, j]
                raw[j] = q[i, j]
            st = 0
            if limits:
                if not own:        # _catch_up: back to the operator after a miss
                    known = i > 0 and not missed[i - 1]
                    chained = (not known and fade and coast and i >= 2 and status[i - 1] == 1)
                    landed = True
                    for j in range(d):
                        if known:
                            v_c = (q[i, j] - q[i - 1, j]) / period
                        elif chained:   # RecoveryStream._forecast_velocity
                            v_c = (history[h - 1, j] - history[h - 2, j]) / period
                        else:
                            v_c = 0.0
                        vt[j] = q[i, j]
                        vv[j] = v_c
                        last = executed[e - 1, j]
                        error = last - (q[i, j] - v_c * period)
                        close = _brake_speed(abs(error), u[j], period)
                        q_out[j] = last + (v_c - _sign(error) * close) * period
                        if not abs(q_out[j] - q[i, j]) <= 1e-12:
                            landed = False
                    if landed:
                        for j in range(d):
                            q_out[j] = q[i, j]
                    else:
                        is_command = False
                changed, inside = _clamp_slot(q_out, executed, e, lower, upper, vmax, a_step, u,
                                              far, period, limited_q)
                if own:            # the operator's own motion: executed as sent, reported
                    if changed or not inside:
                        beyond += 1
                elif changed:
                    n_limited += 1
                    is_command = False
                    for j in range(d):
                        q_out[j] = limited_q[j]
            on_time += 1
            burst = 0
            verbatim = verbatim + 1 if is_command else 0
            unreached = not is_command
        else:
            # -- missed: RecoveryStream._on_miss, then the limits
            b = burst + 1
            if b == 1:            # RecoveryStream._start_burst
                planned = False
                wide = chain_after
                if plans and i >= lags:
                    rows = steps if spread_limit > 0.0 else _misses_ahead(missed, i, steps)
                    plan = np.empty((rows, d))
                    plan_spread = np.empty((rows, d))
                    _make_plan(history, h, window, p_inverse, p_lags, p_k, p_eps, p_keys,
                               p_keys_t, p_dims, p_splits, p_lesser, p_greater, p_start, p_end, p_order,
                               p_last, p_stop, p_train, p_lead, p_lead_w, p_lead_b,
                               p_lead_spread, plan, plan_spread)
                    planned = True
                    origin = i
                    if spread_limit > 0.0:
                        wide = _first_wide(plan_spread, spread_limit)
                burst_after = after if wide < 0 else min(after, wide)
            if fade and coast and unreached and limits and (b > burst_after or diverged):
                st = _approach(executed, e, vt, vv, factor, b, stop_after, u, period, q_out, raw)
            elif fade and b > hold_after:
                st = 3 if b > stop_after else 2
                for j in range(d):
                    q_out[j] = executed[e - 1, j]
                    raw[j] = executed[e - 1, j]
            elif fade and coast and b > burst_after:
                st = _coast(executed, e, b, burst_after, factor, speed_limit, q_out, raw)
            else:
                if plans:         # RecoveryStream._proposal with a plan
                    if i < lags:
                        st = 2
                        for j in range(d):
                            raw[j] = executed[e - 1, j]
                    else:
                        ahead = i - origin
                        if not planned or ahead >= steps:   # none yet, or outlasted
                            rows = _misses_ahead(missed, i, steps)
                            plan = np.empty((rows, d))
                            plan_spread = np.empty((rows, d))
                            _make_plan(history, h, window, p_inverse, p_lags, p_k, p_eps,
                                       p_keys, p_keys_t, p_dims, p_splits, p_lesser,
                                       p_greater, p_start, p_end, p_order, p_last, p_stop,
                                       p_train, p_lead, p_lead_w, p_lead_b, p_lead_spread,
                                       plan, plan_spread)
                            planned = True
                            origin = i
                            ahead = 0
                        st = 1
                        for j in range(d):
                            raw[j] = plan[ahead, j]
                else:
                    st = _chain_proposal(executed, e, history, h, i, lags, is_hold, weights,
                                         intercept, raw)
                if not fade or st != 1:
                    for j in range(d):
                        q_out[j] = raw[j]
                elif diverged or _implausible(raw, history, h, i, lags, accel_limit,
                                              guard_window):
                    diverged = True
                    guarded += 1
                    if coast and unreached and limits:
                        st = _approach(executed, e, vt, vv, factor, b, stop_after, u, period,
                                       q_out, raw)
                    else:
                        st = _coast(executed, e, b, burst_after, factor, speed_limit, q_out,
                                    raw)
                elif b <= burst_after:
                    for j in range(d):
                        q_out[j] = raw[j]
                else:
                    gain = gains[b - burst_after]
                    for j in range(d):
                        q_out[j] = executed[e - 1, j] + gain * (raw[j] - history[h - 1, j])
            if limits:
                changed, _ = _clamp_slot(q_out, executed, e, lower, upper, vmax, a_step, u, far,
                                         period, limited_q)
                if changed:
                    n_limited += 1
                    for j in range(d):
                        q_out[j] = limited_q[j]
            if st == 1:
                n_forecast += 1
            elif st == 2:
                n_hold += 1
            else:
                n_stopped += 1
            burst = b
            if burst > longest:
                longest = burst
            verbatim = 0
        for j in range(d):
            executed[e, j] = q_out[j]
            history[h, j] = raw[j]
        status[i] = st
    counters[0] = on_time
    counters[1] = n_forecast
    counters[2] = n_hold
    counters[3] = n_stopped
    counters[4] = n_limited
    counters[5] = beyond
    counters[6] = guarded
    counters[7] = burst
    counters[8] = longest


# ---------------------------------------------------------------------------------------------
# engines
# ---------------------------------------------------------------------------------------------
_COMPILED: dict[str, Any] = {}


def compiled_helpers() -> dict[str, Any]:
    """The kernel's helpers compiled (once; numba imported lazily), by name, for
    :func:`foreco.jit.rebind`: the batch kernel and the agent's one-slot step
    (:mod:`foreco.recovery.fast_tick`) call the same compiled code."""
    if "helpers" not in _COMPILED:
        import numba  # lazy: `import foreco` must not import numba

        jit = numba.njit(cache=True, nogil=True)
        helpers: dict[str, Any] = {}
        for helper in (_max, _min, _clip, _sign):
            helpers[helper.__name__] = jit(helper)
        helpers["_brake_speed"] = jit(_brake_speed)
        helpers["_clamp_joint"] = jit(rebind(_clamp_joint, **helpers))
        helpers["_clamp_slot"] = jit(rebind(_clamp_slot, **helpers))
        helpers["_coast"] = jit(_coast)
        helpers["_approach"] = jit(rebind(_approach, **helpers))
        helpers["_implausible"] = jit(_implausible)
        helpers["_chain_proposal"] = jit(_chain_proposal)
        _COMPILED["helpers"] = helpers
    return _COMPILED["helpers"]


def _numba_kernel() -> Any:
    """:func:`_policy_recovery` compiled, calling compiled helpers (on first use, or loaded
    from numba's on-disk cache)."""
    if "kernel" not in _COMPILED:
        import numba  # lazy: `import foreco` must not import numba

        from foreco.forecast.motion_match import _numba_follow

        jit = numba.njit(cache=True, nogil=True)
        # the plan is the compiled _follow that MotionMatch._plan itself calls: the same bits.
        # numba's on-disk cache of this kernel holds _follow's code but is checked against
        # this file's stamp only: after an edit of motion_match.py, touch this file (or clear
        # __pycache__'s .nbi/.nbc) so the kernel does not keep the old plan
        make_plan = jit(rebind(_make_plan, _follow=_numba_follow()))
        _COMPILED["kernel"] = jit(rebind(_policy_recovery, **compiled_helpers(),
                                         _make_plan=make_plan, _first_wide=jit(_first_wide),
                                         _misses_ahead=jit(_misses_ahead)))
    return _COMPILED["kernel"]


#: :func:`_follow`'s argument types, in order (after the window): see ``_plan_arrays()``
_FOLLOW_TYPES = (np.float64, int, int, float, np.float64, np.float64, np.int64, np.float64, np.int64,
                 np.int64, np.int64, np.int64, np.int64, np.int64, np.int64, np.float64,
                 int, np.float64, np.float64, np.float64)
#: stand-ins of the same types for a forecaster that does not plan (never read)
_NO_PLAN = (np.ones(1), 1, 1, 1.0, np.zeros((1, 1)), np.zeros((0, 0)), np.zeros(1, np.int64), np.zeros(1),
            *(np.zeros(1, np.int64) for _ in range(7)), np.zeros((1, 1)),
            0, np.zeros((1, 1)), np.zeros(1), np.zeros((0, 1)))


def _follow_arguments(arrays: tuple) -> tuple:
    """``_plan_arrays()`` with each entry of the type the kernel is compiled for (contiguous
    float64 and int64 arrays, Python int and float): the same values, so the same plan."""
    return tuple(kind(a) if kind in (int, float) else np.ascontiguousarray(a, dtype=kind)
                 for kind, a in zip(_FOLLOW_TYPES, arrays, strict=True))


def policy_recovery(commands: np.ndarray, missed: np.ndarray, start: np.ndarray,
                    forecaster: Forecaster, policy: RecoveryPolicy, period_s: float,
                    engine: str = "numba") -> tuple[np.ndarray, np.ndarray, RecoveryCounters]:
    """Run the policy rule over a stream: compiled (``"numba"``) or the same source as plain
    Python (``"python"``, slow: for tests). Inputs are validated by the caller
    (:func:`~foreco.recovery.core.simulate_detailed`), except what the stream itself checks.

    Parameters
    ----------
    commands : ndarray of shape (T, d)
    missed : ndarray of shape (T,), bool
        The slot's command did not arrive within the deadline.
    start : ndarray of shape (d,)
        Pose before slot 0.
    forecaster : Forecaster
        Fitted, offline, with a linear one-step forecast or a compiled plan.
    policy : RecoveryPolicy
        Without rejoin, resync and piggyback (:func:`kernel_refusal`).
    period_s : float
        Omega.
    engine : {"numba", "python"}

    Returns
    -------
    executed : ndarray of shape (T, d)
    status : ndarray of shape (T,), dtype int8
    counters : RecoveryCounters
        As the stream's (the packet counters, ``rejoin``, ``resynced`` and ``piggybacked``
        stay 0).

    Raises
    ------
    ConfigError
        :func:`kernel_refusal` gives a reason; the limits are for another number of joints;
        the policy is an uncalibrated ``auto`` one.
    """
    reason = kernel_refusal(forecaster, policy)
    if reason is not None:
        raise ConfigError(f"the compiled policy kernel cannot run this policy: {reason}")
    commands = np.ascontiguousarray(commands, dtype=np.float64)
    n, d = commands.shape
    policy.check_joints(d)
    if policy.pending:  # as RecoveryStream refuses it
        raise ConfigError("an 'auto' policy must be calibrated first: "
                          "foreco.recovery.calibrate(forecaster, validation, period_s)")
    lags = forecaster.history_length
    period = float(period_s)
    fade = policy.fade
    plans = bool(forecaster.plans)
    plan_steps = PLAN_STEPS if fade is None else int(fade.stop_after)   # RecoveryStream's
    if plans:   # the plan is the forecast (RecoveryStream never reads a linear form then)
        weights, intercept = np.zeros((d, 1)), np.zeros(d)
        follow = _follow_arguments(_plan_arrays(forecaster))
        chain_spread = None
    else:
        weights, intercept = linear_form(forecaster)
        if policy.stabilise is not None:  # as RecoveryStream builds its forecast
            weights, intercept = stabilised_form(weights, intercept, lags,
                                                 policy.stabilise.max_radius)
        follow = _NO_PLAN
        chain_spread = None   # RecoveryStream._chain_spread, read only for a spread limit
        if fade is not None and fade.spread_limit is not None and not isinstance(forecaster,
                                                                                 Hold):
            chain_spread = forecaster.burst_spread(plan_steps)
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    intercept = np.ascontiguousarray(intercept, dtype=np.float64)

    gains = np.ones(1)
    after = hold_after = stop_after = 0
    factor = accel_limit = speed_limit = spread_limit = 0.0
    chain_after = -1
    coast = guard_window = False
    if fade is not None:
        after, hold_after, stop_after = int(fade.after), int(fade.hold_after), int(fade.stop_after)
        # the stream's own expression (Python's pow) for every exponent burst - after, with
        # the spread's earlier start too (after >= 0), of a burst that can fade: burst <= T
        top = min(hold_after, n)
        gains = np.array([1.0] + [fade.factor ** m for m in range(1, top + 1)],
                         dtype=np.float64)
        factor = float(fade.factor)
        if fade.spread_limit is not None:
            spread_limit = float(fade.spread_limit)
            if chain_spread is not None:   # RecoveryStream._start_burst on the chain's table
                wide = np.flatnonzero(np.max(chain_spread, axis=1) > fade.spread_limit)
                chain_after = int(wide[0]) if len(wide) else -1
        accel_limit = float(fade.guard_acceleration * period * period)
        speed_limit = float(fade.guard_velocity * period)
        coast, guard_window = bool(fade.coast), bool(fade.guard_window)

    if policy.limits is not None:
        lower, upper, vmax, a_step, u = LimitClamp(policy.limits, period)._arrays
        far = _far_rooms(vmax, policy.limits.arrays()[3], period)
    else:
        lower = upper = vmax = a_step = u = far = np.zeros(d)

    start = np.asarray(start, dtype=np.float64)
    pad = max(lags, 2)
    executed = np.empty((n + 2, d))
    executed[:2] = start
    history = np.empty((n + pad, d))
    history[:pad] = start
    status = np.empty(n, dtype=np.int8)
    counters = np.zeros(len(_COUNTERS), dtype=np.int64)
    bounds = tuple(np.ascontiguousarray(a, dtype=np.float64)
                   for a in (lower, upper, vmax, a_step, u, far))
    kernel = _numba_kernel() if engine == "numba" else _policy_recovery
    kernel(commands, np.ascontiguousarray(missed, dtype=np.bool_), weights, intercept, int(lags),
           isinstance(forecaster, Hold), fade is not None, after, hold_after, stop_after, factor,
           gains, accel_limit, speed_limit, coast, guard_window, policy.limits is not None,
           *bounds, period, plans, plan_steps, spread_limit, chain_after, *follow,
           executed, history, status, counters)
    result = RecoveryCounters(**{name: int(value) for name, value in zip(_COUNTERS, counters)})
    return executed[2:], status, result
