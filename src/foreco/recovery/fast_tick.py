"""One slot of the compiled policy kernel: the fast tick of
:class:`~foreco.recovery.core.RecoveryCore`.

The step-wise core executes a slot through :class:`~foreco.recovery.stream.RecoveryStream`, tens
of numpy calls on (d,) vectors (13 to 25 us for a plain VAR(5) miss, over 100 us with the
limits' brake bound on a slow host, 80 to 450 us at a MotionMatch burst's first miss). For the
forecasters and policies that the compiled policy kernel covers
(:func:`foreco.recovery.policy_kernel.kernel_refusal` is None: an offline linear forecaster, or
a planning one whose plan is compiled, MotionMatch without the scipy query engine; with any of
fade, its spread limit, limits, stabilise, or none), :class:`TickKernel` executes one slot with
the batch kernel's own rule and helpers, compiled by numba: one call per slot, no validation,
no dict or attribute lookups inside (and no allocation, but the plan search's scratch).

State. Everything the slot reads or writes lives in two preallocated 1-D buffers: ``f``
(float64: the forecast's weights and intercept, the limit arrays, fade's gain table, the
virtual operator of the catch-up, the previous real command, scratch rows, the linear
buffers of executed commands and forecaster history, and a plan: its window, its neighbours'
weights and poses, its rows and spreads) and ``s`` (int64: the slot index, the write positions,
the burst and verbatim counters, the flags and counters of
:func:`~foreco.recovery.policy_kernel._policy_recovery`, the plan's state, the static layout,
and the plan's neighbour rows). The executed and history buffers are the batch kernel's arrays
for a window of ``capacity`` slots: when a buffer is full its last rows (2 executed, ``max(R,
2)`` history: everything a slot reads) are moved to its front, so the kernel's indexing
(``executed[e - 1]``, ``history[h - R:h]``) is unchanged. A planning forecaster's index (its
``_plan_arrays()``: keys, tree, training commands, lead chain) is not copied: it is passed to
the compiled step as separate arguments (:attr:`TickKernel.args`).

Plans. As in the stream, a burst's first miss plans the burst from the R history entries before
it (``fade.stop_after`` rows, :data:`~foreco.recovery.stream.PLAN_STEPS` without fade), a burst
that began before R slots plans at its first miss from slot R on, one that outlasts its plan
plans again, and with ``fade.spread_limit`` the plan's spread is read row by row as the burst
deepens (up to ``fade.after``: a wider row later would not move fade's start). The plan is
:func:`foreco.forecast.motion_match._follow` in two halves, its own helpers in its order: the
neighbour search once per plan (:func:`_plan_search`), then the rows as the burst reaches them
(:func:`_plan_rows`: :data:`FIRST_PART` rows, then :data:`PART` at a time; a row does not
depend on how many are made), so a slot pays for a search at most at a plan's start, and for
at most one part. :meth:`TickKernel.prepare` (:meth:`RecoveryCore.prepare
<foreco.recovery.core.RecoveryCore.prepare>`, which the agent calls between ticks) makes the
next slot's plan ahead, search and :data:`PREPARED_PART` rows, once per on-time slot; the
first miss takes it if its window is the miss's window (the stream's test), so it changes no
executed bit. The slot's forecast spread (the plan row's, or a linear chain's
``burst_spread`` row at the burst's depth; none where fade's guard or coast replaced the
forecast) is kept for :attr:`RecoveryCore.forecast_spread
<foreco.recovery.core.RecoveryCore.forecast_spread>`, as the stream reports it.

Bit for bit. The step is :func:`~foreco.recovery.policy_kernel._policy_recovery`'s loop body for
slot ``i``, with the same helpers (``_coast``, ``_approach``, ``_clamp_slot``, ``_implausible``,
``_first_wide``, and motion_match's ``_nearest_rows``, ``_follow_row``, ``_hand_over``) and the
same operations in the same order; the batch kernel's reads of the previous slot
(``missed[i - 1]``, ``q[i - 1]``, ``status[i - 1]``) come from the state. So the fast path
executes what the stream executes (tests/recovery/test_fast_tick.py compares both, and the
step's source run as plain Python, over random delay patterns, with and without prepare()).
numba is imported lazily (on the first compiled kernel); ``engine="python"`` runs the same
source without it. A linear forecaster's step is compiled with the plan's helpers stubbed out
(its call stays at four arguments).
"""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np

from foreco.errors import ConfigError
from foreco.forecast import motion_match as _mm
from foreco.forecast.base import Forecaster
from foreco.forecast.simple import Hold
from foreco.jit import rebind
from foreco.recovery import policy_kernel as _pk
from foreco.recovery.compiled import linear_form
from foreco.recovery.limits import LimitClamp
from foreco.recovery.policy import RecoveryPolicy
from foreco.recovery.stability import stabilised_form
from foreco.recovery.stream import PLAN_STEPS, RecoveryCounters

__all__ = ["TickKernel", "fast_refusal", "warm_up"]

#: slots per buffer window before the last rows are moved to the front
CAPACITY = 256
#: the largest fade gain table (hold_after - after + 1 entries) the fast path builds
MAX_GAINS = 1 << 16

# int state ``s``: dynamic entries
_SLOT, _E, _H, _VERBATIM, _BURST, _LONGEST, _DIVERGED, _UNREACHED, _PREV_ON, _PREV_ST = range(10)
# counters, in this order (the batch kernel's, less current_burst and longest_burst)
_C0 = 10
_COUNTER_NAMES = ("on_time", "forecast", "hold", "stopped", "limited", "beyond_limits",
                  "guarded")
# static layout
(_D, _LAGS, _IS_HOLD, _FADE, _AFTER, _HOLD_AFTER, _STOP_AFTER, _COAST, _GUARD_WINDOW, _LIMITS,
 _ECAP, _HCAP, _PAD, _OW, _OI, _OB, _OG, _NG, _OVT, _OVV, _OPREV, _OOUT, _OSCR, _OEX, _OHI,
 _OPAR) = range(17, 43)
# the plan (dynamic): RecoveryStream._plan is not None, its rows made, its origin, the burst's
# fade start, the spread scan (on, rows read), the slot whose plan prepare() made (-1: none),
# and the latest slot's spread (kind 0 none, 1 the plan's: ``spr`` in f, 2 the chain's: row)
(_PLANNED, _MADE, _ORIGIN, _BAFTER, _SCANNING, _SCANNED, _PREP_SLOT, _SKIND, _SROW) = range(43, 52)
# the plan (static): plans, its length, the chain's spread table length (0: none), the chain's
# first wide step (fade.spread_limit; -1: none), k,
# and the offsets of the plan's window, search (weights, distances, base poses, moves), rows,
# spreads and the slot's spread in f, of its neighbours' rows (first, final, which) in s
(_PLANS, _STEPS, _TLEN, _CHAIN_AFTER, _K, _OWIN, _OPW, _OPD, _OPBASE, _OPMOVE, _OPLAN,
 _OPSPR, _OSPR, _SFIRST, _SFINAL, _SWHICH) = range(52, 68)
_STATE_SIZE = 68
#: plan rows made at a burst's first miss (when prepare() did not make them), by prepare(),
#: and later, as the burst reaches them (the neighbours are searched once per plan: a later
#: part only follows them, a few microseconds)
FIRST_PART, PREPARED_PART, PART = 8, 32, 16


def _tick_step(f, s, command, has_command, p):  # noqa: ANN001, ANN202, C901
    """Execute the next slot; ``command`` is its real command when ``has_command``. Returns the
    slot's status (0 on time, 1 forecast, 2 hold, 3 stopped). One source for numba and plain
    Python: ``_policy_recovery``'s loop body, state in ``f`` and ``s``; ``p`` is a planning
    forecaster's plan arguments (``_plan_arrays()``, read only by the plan helpers)."""
    d = s[_D]
    lags = s[_LAGS]
    width = lags * d
    weights = f[s[_OW]:s[_OW] + d * width].reshape((d, width))
    intercept = f[s[_OI]:s[_OI] + d]
    bounds = f[s[_OB]:s[_OB] + 6 * d].reshape((6, d))
    lower = bounds[0]
    upper = bounds[1]
    vmax = bounds[2]
    a_step = bounds[3]
    u = bounds[4]
    far = bounds[5]
    gains = f[s[_OG]:s[_OG] + s[_NG]]
    vt = f[s[_OVT]:s[_OVT] + d]
    vv = f[s[_OVV]:s[_OVV] + d]
    prev = f[s[_OPREV]:s[_OPREV] + d]
    out = f[s[_OOUT]:s[_OOUT] + d]
    scratch = f[s[_OSCR]:s[_OSCR] + 3 * d]
    q_out = scratch[0:d]
    raw = scratch[d:2 * d]
    limited_q = scratch[2 * d:3 * d]
    ecap = s[_ECAP]
    hcap = s[_HCAP]
    pad = s[_PAD]
    executed = f[s[_OEX]:s[_OEX] + ecap * d].reshape((ecap, d))
    history = f[s[_OHI]:s[_OHI] + hcap * d].reshape((hcap, d))
    factor = f[s[_OPAR]]
    accel_limit = f[s[_OPAR] + 1]
    speed_limit = f[s[_OPAR] + 2]
    period = f[s[_OPAR] + 3]
    spread_limit = f[s[_OPAR] + 4]
    is_hold = s[_IS_HOLD] != 0
    fade = s[_FADE] != 0
    after = s[_AFTER]
    hold_after = s[_HOLD_AFTER]
    stop_after = s[_STOP_AFTER]
    coast = s[_COAST] != 0
    guard_window = s[_GUARD_WINDOW] != 0
    limits = s[_LIMITS] != 0
    plans = s[_PLANS] != 0
    steps = s[_STEPS]

    i = s[_SLOT]
    e = s[_E]
    h = s[_H]
    if e == ecap:       # full: keep the rows a slot reads, at the front
        for r in range(2):
            for j in range(d):
                executed[r, j] = executed[ecap - 2 + r, j]
        e = 2
    if h == hcap:
        for r in range(pad):
            for j in range(d):
                history[r, j] = history[hcap - pad + r, j]
        h = pad
    verbatim = s[_VERBATIM]
    burst = s[_BURST]
    diverged = s[_DIVERGED] != 0
    unreached = s[_UNREACHED] != 0
    spread_kind = 0
    if has_command:
        # -- on time: RecoveryStream._on_time (no planner), then the limits
        diverged = False
        own = verbatim >= 2
        is_command = True      # q is command
        for j in range(d):
            q_out[j] = command[j]
            raw[j] = command[j]
        st = 0
        if limits:
            if not own:        # _catch_up: back to the operator after a miss
                known = i > 0 and s[_PREV_ON] != 0
                chained = (not known and fade and coast and i >= 2 and s[_PREV_ST] == 1)
                landed = True
                for j in range(d):
                    if known:
                        v_c = (command[j] - prev[j]) / period
                    elif chained:   # RecoveryStream._forecast_velocity
                        v_c = (history[h - 1, j] - history[h - 2, j]) / period
                    else:
                        v_c = 0.0
                    vt[j] = command[j]
                    vv[j] = v_c
                    last = executed[e - 1, j]
                    error = last - (command[j] - v_c * period)
                    close = _brake_speed(abs(error), u[j], period)
                    q_out[j] = last + (v_c - _sign(error) * close) * period
                    if not abs(q_out[j] - command[j]) <= 1e-12:
                        landed = False
                if landed:
                    for j in range(d):
                        q_out[j] = command[j]
                else:
                    is_command = False
            changed, inside = _clamp_slot(q_out, executed, e, lower, upper, vmax, a_step, u,
                                          far, period, limited_q)
            if own:            # the operator's own motion: executed as sent, reported
                if changed or not inside:
                    s[_C0 + 5] += 1
            elif changed:
                s[_C0 + 4] += 1
                is_command = False
                for j in range(d):
                    q_out[j] = limited_q[j]
        s[_C0] += 1
        burst = 0
        verbatim = verbatim + 1 if is_command else 0
        unreached = not is_command
        for j in range(d):
            prev[j] = command[j]
        s[_PREV_ON] = 1
    else:
        # -- missed: RecoveryStream._on_miss, then the limits
        b = burst + 1
        if b == 1:            # RecoveryStream._start_burst
            s[_PLANNED] = 0
            s[_SCANNING] = 0
            wide = s[_CHAIN_AFTER]
            if plans and i >= lags:
                _start_plan(f, s, history, h, i, p)
                s[_ORIGIN] = i
                if spread_limit > 0.0:     # read its spread as the burst deepens
                    s[_SCANNING] = 1
                    s[_SCANNED] = 0
            s[_BAFTER] = after if wide < 0 else min(after, wide)
        if s[_SCANNING] != 0:  # RecoveryStream._scan_spread: rows 0 .. b - 1 (a wide row at
            # or past 'after' does not move fade's start: those are not read)
            top = min(b, steps, after)
            while s[_SCANNED] < top:
                row = s[_SCANNED]
                _need_rows(f, s, row + 1, p)
                if _first_wide(f[s[_OPSPR] + row * d:s[_OPSPR] + (row + 1) * d].reshape((1, d)),
                               spread_limit) == 0:
                    s[_BAFTER] = min(after, row)
                    s[_SCANNING] = 0
                    break
                s[_SCANNED] = row + 1
            if s[_SCANNED] >= top and top < b:
                s[_SCANNING] = 0
        burst_after = s[_BAFTER]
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
                    ahead = i - s[_ORIGIN]
                    if s[_PLANNED] == 0 or ahead >= steps:   # none yet, or outlasted
                        _start_plan(f, s, history, h, i, p)
                        s[_ORIGIN] = i
                        ahead = 0
                    _need_rows(f, s, ahead + 1, p)
                    st = 1
                    spread_kind = 1
                    row_at = s[_OPLAN] + ahead * d
                    spread_at = s[_OPSPR] + ahead * d
                    for j in range(d):
                        raw[j] = f[row_at + j]
                        f[s[_OSPR] + j] = f[spread_at + j]
            else:
                st = _chain_proposal(executed, e, history, h, i, lags, is_hold, weights,
                                     intercept, raw)
                if st == 1 and b - 1 < s[_TLEN]:   # RecoveryStream._chain_spread's row
                    spread_kind = 2
            if not fade or st != 1:
                for j in range(d):
                    q_out[j] = raw[j]
            elif diverged or _implausible(raw, history, h, i, lags, accel_limit, guard_window):
                diverged = True
                spread_kind = 0
                s[_C0 + 6] += 1
                if coast and unreached and limits:
                    st = _approach(executed, e, vt, vv, factor, b, stop_after, u, period,
                                   q_out, raw)
                else:
                    st = _coast(executed, e, b, burst_after, factor, speed_limit, q_out, raw)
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
                s[_C0 + 4] += 1
                for j in range(d):
                    q_out[j] = limited_q[j]
        if st == 1:
            s[_C0 + 1] += 1
        elif st == 2:
            s[_C0 + 2] += 1
        else:
            s[_C0 + 3] += 1
        s[_SROW] = b - 1
        burst = b
        if burst > s[_LONGEST]:
            s[_LONGEST] = burst
        verbatim = 0
        s[_PREV_ON] = 0
    for j in range(d):
        executed[e, j] = q_out[j]
        history[h, j] = raw[j]
        out[j] = q_out[j]
    s[_SKIND] = spread_kind if st == 1 else 0
    s[_PREV_ST] = st
    s[_SLOT] = i + 1
    s[_E] = e + 1
    s[_H] = h + 1
    s[_VERBATIM] = verbatim
    s[_BURST] = burst
    s[_DIVERGED] = 1 if diverged else 0
    s[_UNREACHED] = 1 if unreached else 0
    return st


def _start_plan(f, s, history, h, i, p):  # noqa: ANN001, ANN202
    """``RecoveryStream._make_plan`` at slot ``i``: the plan of the R history entries before
    row ``h``. The one prepare() made for this slot is kept if its window is this one (the
    stream's test), else the neighbours are searched again and no row is made yet."""
    d = s[_D]
    lags = s[_LAGS]
    window = f[s[_OWIN]:s[_OWIN] + lags * d].reshape((lags, d))
    s[_PLANNED] = 1
    if s[_PREP_SLOT] == i:
        s[_PREP_SLOT] = -1
        same = True
        for r in range(lags):
            for j in range(d):
                if not window[r, j] == history[h - lags + r, j]:
                    same = False
        if same:
            return
    s[_PREP_SLOT] = -1
    for r in range(lags):
        for j in range(d):
            window[r, j] = history[h - lags + r, j]
    _plan_search(f, s, p)
    s[_MADE] = 0


def _need_rows(f, s, rows, p):  # noqa: ANN001, ANN202
    """Make the current plan's rows up to ``rows - 1``, a part at a time (:data:`FIRST_PART`,
    then :data:`PART` rows; a burst asks for one more row per slot, so a slot makes at most
    one part)."""
    while s[_MADE] < rows:
        made = s[_MADE]
        count = min(FIRST_PART if made == 0 else PART, s[_STEPS] - made)
        _plan_rows(f, s, made, count, p)
        s[_MADE] = made + count


def _plan_search(f, s, p):  # noqa: ANN001, ANN202
    """The first half of :func:`foreco.forecast.motion_match._follow` on the plan's window:
    the k nearest keys, their inverse-distance weights, each neighbour's last row, segment
    end and pose (the same operations in the same order), kept for :func:`_plan_rows`."""
    (inverse, lags, k, eps, keys, keys_t, dims, splits, lesser, greater, start, end, order,
     last, stop, commands, lead, lead_w, lead_b, lead_spread) = p
    d = s[_D]
    windows = f[s[_OWIN]:s[_OWIN] + lags * d].reshape((1, lags, d))
    dist = f[s[_OPD]:s[_OPD] + k].reshape((1, k))
    which = s[s[_SWHICH]:s[_SWHICH] + k].reshape((1, k))
    weight = f[s[_OPW]:s[_OPW] + k]
    base = f[s[_OPBASE]:s[_OPBASE] + k * d].reshape((k, d))
    first = s[s[_SFIRST]:s[_SFIRST] + k]
    final = s[s[_SFINAL]:s[_SFINAL] + k]
    _nearest_rows(windows, inverse, lags, k, keys, keys_t, dims, splits, lesser, greater, start,
                  end, dist, which)
    _inverse_weights(dist, 0, eps, weight)
    for m in range(k):
        w = order[which[0, m]]
        first[m], final[m] = last[w], stop[w] - 1
        for j in range(d):
            base[m, j] = commands[last[w], j]


def _plan_rows(f, s, first_step, count, p):  # noqa: ANN001, ANN202
    """The second half of ``_follow``: plan rows ``first_step .. first_step + count - 1`` and
    their spreads from the kept search (``_follow_row`` per row, then ``_hand_over`` for a
    lead chain), into the plan's buffers."""
    (inverse, lags, k, eps, keys, keys_t, dims, splits, lesser, greater, start, end, order,
     last, stop, commands, lead, lead_w, lead_b, lead_spread) = p
    d = s[_D]
    steps = s[_STEPS]
    windows = f[s[_OWIN]:s[_OWIN] + lags * d].reshape((1, lags, d))
    weight = f[s[_OPW]:s[_OPW] + k]
    base = f[s[_OPBASE]:s[_OPBASE] + k * d].reshape((k, d))
    move = f[s[_OPMOVE]:s[_OPMOVE] + k * d].reshape((k, d))
    first = s[s[_SFIRST]:s[_SFIRST] + k]
    final = s[s[_SFINAL]:s[_SFINAL] + k]
    plan = f[s[_OPLAN]:s[_OPLAN] + steps * d].reshape((steps, d))[first_step:first_step + count]
    spread = f[s[_OPSPR]:s[_OPSPR] + steps * d].reshape((steps, d))[
        first_step:first_step + count]
    for r in range(count):
        _follow_row(windows, lags, commands, weight, first, final, base, move, first_step + r,
                    plan[r], spread[r])
    if lead > 0:
        _hand_over(windows, lags, lead, lead_w, lead_b, lead_spread, first_step, plan, spread,
                   weight, first, final, base, move, commands)


def _prepare(f, s, p):  # noqa: ANN001, ANN202
    """``RecoveryStream.prepare_plan``: after an on-time slot (R slots in, once per slot), the
    plan the next slot would start if it is missed, its first :data:`PREPARED_PART` rows made
    (into the plan's buffers: no plan is live between bursts). True if one was made."""
    i = s[_SLOT]
    if s[_PLANS] == 0 or s[_BURST] != 0 or i < s[_LAGS] or s[_PREP_SLOT] == i:
        return False
    d = s[_D]
    lags = s[_LAGS]
    hcap = s[_HCAP]
    history = f[s[_OHI]:s[_OHI] + hcap * d].reshape((hcap, d))
    h = s[_H]
    window = f[s[_OWIN]:s[_OWIN] + lags * d].reshape((lags, d))
    for r in range(lags):
        for j in range(d):
            window[r, j] = history[h - lags + r, j]
    _plan_search(f, s, p)
    count = min(PREPARED_PART, s[_STEPS])
    _plan_rows(f, s, 0, count, p)
    s[_MADE] = count
    s[_PREP_SLOT] = i
    return True


def _plan_entry(f, s, command, has_command, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9,  # noqa: ANN001, ANN202, PLR0913
                a10, a11, a12, a13, a14, a15, a16, a17, a18, a19):
    """The compiled step of a planning forecaster: its plan arguments one by one (numba reads
    separate arrays much faster than a tuple from Python), packed for the helpers."""
    return _tick_step(f, s, command, has_command, (a0, a1, a2, a3, a4, a5, a6, a7, a8, a9,
                                                   a10, a11, a12, a13, a14, a15, a16, a17,
                                                   a18, a19))


def _prepare_entry(f, s, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9,  # noqa: ANN001, ANN202, PLR0913
                   a10, a11, a12, a13, a14, a15, a16, a17, a18, a19):
    """:func:`_prepare`, compiled, with the plan arguments one by one."""
    return _prepare(f, s, (a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14,
                           a15, a16, a17, a18, a19))


def _linear_entry(f, s, command, has_command):  # noqa: ANN001, ANN202
    """The compiled step of a linear forecaster (no plan: its helpers are stubs)."""
    return _tick_step(f, s, command, has_command, ())


def _no_start(f, s, history, h, i, p):  # noqa: ANN001, ANN202
    """Stub of :func:`_start_plan` for the linear step (never called there)."""


def _no_rows(f, s, rows, p):  # noqa: ANN001, ANN202
    """Stub of :func:`_need_rows` for the linear step (never called there)."""


def _python_step(f, s, command, has_command, *p):  # noqa: ANN001, ANN002, ANN202
    """The step's source as plain Python, called as the compiled steps are."""
    return _tick_step(f, s, command, has_command, p)


def _python_prepare(f, s, *p):  # noqa: ANN001, ANN002, ANN202
    """:func:`_prepare` as plain Python, called as the compiled one is."""
    return _prepare(f, s, p)


# the batch kernel's helpers, under the names the step calls (plain Python here; the compiled
# step is rebound to their compiled copies), and the plan's (motion_match's own sources)
_brake_speed = _pk._brake_speed
_sign = _pk._sign
_clamp_slot = _pk._clamp_slot
_coast = _pk._coast
_approach = _pk._approach
_implausible = _pk._implausible
_chain_proposal = _pk._chain_proposal
_first_wide = _pk._first_wide
_nearest_rows = _mm._nearest_rows
_inverse_weights = _mm._inverse_weights
_follow_row = _mm._follow_row
_hand_over = _mm._hand_over

_COMPILED: dict[str, Any] = {}


def _compiled(which: str) -> Any:
    """The compiled step (``"linear"``, ``"plan"``) or ``"prepare"``, with the batch kernel's
    helpers and motion_match's plan functions compiled (on first use, or loaded from numba's
    on-disk cache). After an edit of motion_match.py, touch this file (or clear
    __pycache__'s .nbi/.nbc): numba checks a cached kernel against this file's stamp only."""
    if which not in _COMPILED:
        import numba  # lazy: `import foreco` must not import numba

        from foreco.jit import njit_cached

        jit = numba.njit(cache=True, nogil=True)
        helpers = dict(_pk.compiled_helpers(), _first_wide=njit_cached(_pk._first_wide))
        if which == "linear":
            step = jit(rebind(_tick_step, **helpers, _start_plan=jit(_no_start),
                              _need_rows=jit(_no_rows)))
            _COMPILED[which] = jit(rebind(_linear_entry, _tick_step=step))
        else:
            _mm._numba_match()   # motion_match's compiled search (njit_cached: shared)
            row = njit_cached(_mm._follow_row)
            plan = {"_nearest_rows": _mm._numba_nearest(), "_follow_row": row,
                    "_inverse_weights": _mm._numba_inverse_weights(),
                    "_hand_over": jit(rebind(_mm._hand_over, _follow_row=row))}
            search = jit(rebind(_plan_search, **plan))
            rows = jit(rebind(_plan_rows, **plan))
            need = jit(rebind(_need_rows, _plan_rows=rows))
            if which == "plan":
                start = jit(rebind(_start_plan, _plan_search=search))
                step = jit(rebind(_tick_step, **helpers, _start_plan=start, _need_rows=need))
                _COMPILED[which] = jit(rebind(_plan_entry, _tick_step=step))
            else:
                prepare = jit(rebind(_prepare, _plan_search=search, _plan_rows=rows))
                _COMPILED[which] = jit(rebind(_prepare_entry, _prepare=prepare))
    return _COMPILED[which]


def have_numba() -> bool:
    """True when numba can be imported."""
    return importlib.util.find_spec("numba") is not None


def _plan_steps(policy: RecoveryPolicy) -> int:
    """The plan's length in the stream (RecoveryStream._plan_steps)."""
    return PLAN_STEPS if policy.fade is None else int(policy.fade.stop_after)


def fast_refusal(forecaster: Forecaster, policy: RecoveryPolicy) -> str | None:
    """Why :class:`TickKernel` cannot run ``policy`` with ``forecaster`` (None if it can): the
    compiled policy kernel's reasons (among them a planning forecaster whose plan is made in
    Python: the scipy query engine, or numba missing), or a fade whose gain table (or a
    planning forecaster's plan) would be too long."""
    reason = _pk.kernel_refusal(forecaster, policy)
    fade = policy.fade
    if reason is None and fade is not None:
        reach = fade.hold_after - (0 if fade.spread_limit is not None else fade.after)
        if reach >= MAX_GAINS:
            reason = (f"'fade.hold_after' is more than {MAX_GAINS} slots after "
                      + ("the burst's start (with 'fade.spread_limit')"
                         if fade.spread_limit is not None else "'fade.after'"))
    if reason is None and getattr(forecaster, "plans", False) \
            and _plan_steps(policy) > MAX_GAINS:
        reason = f"'fade.stop_after' is more than {MAX_GAINS} slots (the plan's length)"
    return reason


_STABILISED: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _stabilised(weights: np.ndarray, intercept: np.ndarray, lags: int,
                max_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~foreco.recovery.stability.stabilised_form`, remembered by the exact input values
    (an eigenvalue search: most of a session's start-up otherwise; an agent opens a session
    with the weights it warmed up with)."""
    key = (weights.shape, weights.tobytes(), intercept.tobytes(), lags, max_radius)
    form = _STABILISED.get(key)
    if form is None:
        if len(_STABILISED) >= 8:
            _STABILISED.clear()
        form = stabilised_form(weights, intercept, lags, max_radius)
        _STABILISED[key] = form
    return form


class TickKernel:
    """The compiled step's state for one stream (validated inputs; see :class:`RecoveryCore`).

    Parameters
    ----------
    forecaster : Forecaster
        Fitted, offline, linear or planning with a compiled plan (:func:`fast_refusal` is
        None).
    policy : RecoveryPolicy
        Calibrated, with the forecaster's number of joints.
    start : ndarray of shape (d,)
        Pose before slot 0.
    period_s : float
    engine : {"numba", "python"}
        The compiled step, or its source as plain Python (slow: for tests).
    capacity : int
        Slots per buffer window (default :data:`CAPACITY`).

    Attributes
    ----------
    step : callable
        ``step(f, s, command, has_command, *args) -> status``, one slot.
    args : tuple
        The plan's arguments (``_plan_arrays()``, normalised), () for a linear forecaster.
    spread_table : ndarray of shape (steps, d) or None
        A linear chain's spread per burst depth (``burst_spread``), as the stream reads it.
    """

    def __init__(self, forecaster: Forecaster, policy: RecoveryPolicy, start: np.ndarray,
                 period_s: float, engine: str = "numba", capacity: int | None = None) -> None:
        if engine not in ("numba", "python"):
            raise ConfigError(f"'engine' must be 'numba' or 'python', got {engine!r}")
        d, lags = forecaster.n_features_, forecaster.history_length
        period = float(period_s)
        fade = policy.fade
        plans = bool(getattr(forecaster, "plans", False))
        steps = _plan_steps(policy)
        is_hold = isinstance(forecaster, Hold)
        self.args: tuple = ()
        self.spread_table: np.ndarray | None = None
        k = 0
        chain_after = -1
        if plans:    # the plan is the forecast (the stream never reads a linear form then)
            weights, intercept = np.zeros(d * lags * d), np.zeros(d)
            self.args = _pk._follow_arguments(_pk._plan_arrays(forecaster))
            k = int(self.args[2])
        else:
            weights, intercept = linear_form(forecaster)
            if policy.stabilise is not None:  # as RecoveryStream builds its forecast
                weights, intercept = _stabilised(weights, intercept, lags,
                                                 float(policy.stabilise.max_radius))
            if not is_hold:     # RecoveryStream._chain_spread
                table = forecaster.burst_spread(steps)
                self.spread_table = None if table is None else np.asarray(table,
                                                                           dtype=np.float64)
            if fade is not None and fade.spread_limit is not None \
                    and self.spread_table is not None:   # RecoveryStream._start_burst
                wide = np.flatnonzero(np.max(self.spread_table, axis=1) > fade.spread_limit)
                chain_after = int(wide[0]) if len(wide) else -1
        gains = np.ones(1)
        after = hold_after = stop_after = 0
        factor = accel_limit = speed_limit = spread_limit = 0.0
        coast = guard_window = False
        if fade is not None:
            after, hold_after, stop_after = (int(fade.after), int(fade.hold_after),
                                             int(fade.stop_after))
            # the stream's own expression (Python's pow), for every exponent burst - after
            # of a burst that can fade (from 0 with a spread limit: it moves 'after' earlier)
            low = 0 if fade.spread_limit is not None else after
            gains = np.array([1.0] + [fade.factor ** m for m in range(1, hold_after - low + 1)],
                             dtype=np.float64)
            factor = float(fade.factor)
            accel_limit = float(fade.guard_acceleration * period * period)
            speed_limit = float(fade.guard_velocity * period)
            coast, guard_window = bool(fade.coast), bool(fade.guard_window)
            if fade.spread_limit is not None:
                spread_limit = float(fade.spread_limit)
        if policy.limits is not None:
            lower, upper, vmax, a_step, u = LimitClamp(policy.limits, period)._arrays
            far = _pk._far_rooms(vmax, policy.limits.arrays()[3], period)
        else:
            lower = upper = vmax = a_step = u = far = np.zeros(d)
        cap = CAPACITY if capacity is None else int(capacity)
        pad = max(lags, 2)
        ecap, hcap = cap + 2, cap + pad
        rows = steps if plans else 0
        parts = [("w", np.asarray(weights, dtype=np.float64).ravel()),
                 ("i", np.asarray(intercept, dtype=np.float64)),
                 ("b", np.concatenate([np.asarray(a, dtype=np.float64)
                                       for a in (lower, upper, vmax, a_step, u, far)])),
                 ("g", gains), ("vt", np.zeros(d)), ("vv", np.zeros(d)), ("prev", np.zeros(d)),
                 ("out", np.array(start, dtype=np.float64)), ("scr", np.zeros(3 * d)),
                 ("ex", np.tile(start, ecap)), ("hi", np.tile(start, hcap)),
                 ("par", np.array([factor, accel_limit, speed_limit, period, spread_limit])),
                 ("win", np.zeros(lags * d if plans else 0)), ("pw", np.zeros(k)),
                 ("pd", np.zeros(k)), ("pbase", np.zeros(k * d)), ("pmove", np.zeros(k * d)),
                 ("spr", np.zeros(d)), ("plan", None), ("pspr", None)]
        sizes = {"plan": rows * d, "pspr": rows * d}
        offsets, total = {}, 0
        for name, values in parts:
            offsets[name] = total
            total += sizes[name] if values is None else values.size
        self.f = np.empty(total, dtype=np.float64)
        for name, values in parts:
            if values is not None:
                self.f[offsets[name]:offsets[name] + values.size] = values
        s = np.zeros(_STATE_SIZE + 3 * k, dtype=np.int64)
        s[_E], s[_H], s[_VERBATIM], s[_PREP_SLOT] = 2, pad, 2, -1
        table_length = 0 if self.spread_table is None else len(self.spread_table)
        static = {_D: d, _LAGS: lags, _IS_HOLD: is_hold, _FADE: fade is not None,
                  _AFTER: after, _HOLD_AFTER: hold_after, _STOP_AFTER: stop_after, _COAST: coast,
                  _GUARD_WINDOW: guard_window, _LIMITS: policy.limits is not None,
                  _ECAP: ecap, _HCAP: hcap, _PAD: pad, _OW: offsets["w"], _OI: offsets["i"],
                  _OB: offsets["b"], _OG: offsets["g"], _NG: gains.size, _OVT: offsets["vt"],
                  _OVV: offsets["vv"], _OPREV: offsets["prev"], _OOUT: offsets["out"],
                  _OSCR: offsets["scr"], _OEX: offsets["ex"], _OHI: offsets["hi"],
                  _OPAR: offsets["par"], _PLANS: plans, _STEPS: rows, _TLEN: table_length,
                  _CHAIN_AFTER: chain_after, _K: k, _OWIN: offsets["win"], _OPW: offsets["pw"],
                  _OPD: offsets["pd"], _OPBASE: offsets["pbase"], _OPMOVE: offsets["pmove"],
                  _OPLAN: offsets["plan"], _OPSPR: offsets["pspr"], _OSPR: offsets["spr"],
                  _SFIRST: _STATE_SIZE, _SFINAL: _STATE_SIZE + k, _SWHICH: _STATE_SIZE + 2 * k}
        for index, value in static.items():
            s[index] = int(value)
        self.s = s
        self.plans = plans
        #: the latest slot's executed command (a view into ``f``, rewritten every slot)
        self.out = self.f[offsets["out"]:offsets["out"] + d]
        self._spread = self.f[offsets["spr"]:offsets["spr"] + d]
        self.dummy = np.zeros(d)
        if engine == "numba":
            self.step = _compiled("plan" if plans else "linear")
            self._prepare = _compiled("prepare") if plans else None
        else:
            self.step, self._prepare = _python_step, _python_prepare

    @property
    def slot(self) -> int:
        """Index of the next slot."""
        return int(self.s[_SLOT])

    def prepare(self) -> bool:
        """Make now the plan the next slot would start if it is missed (a planning
        forecaster, after an on-time slot, once per slot: ``RecoveryStream.prepare_plan``);
        True if one was made."""
        return self.plans and bool(self._prepare(self.f, self.s, *self.args))

    def forecast_spread(self) -> np.ndarray | None:
        """The spread of the forecast the latest slot executed (a copy; None: none), as
        :attr:`RecoveryStream.forecast_spread` reports it."""
        kind = self.s[_SKIND]
        if kind == 1:
            return self._spread.copy()
        if kind == 2 and self.spread_table is not None:
            return self.spread_table[self.s[_SROW]].copy()
        return None

    def update_counters(self, counters: RecoveryCounters) -> None:
        """Write the slot counters (status counts, limited, beyond_limits, guarded, bursts)
        into ``counters``; the packet counters are the caller's."""
        s = self.s
        for k, name in enumerate(_COUNTER_NAMES):
            setattr(counters, name, int(s[_C0 + k]))
        counters.current_burst = int(s[_BURST])
        counters.longest_burst = int(s[_LONGEST])


def warm_up(forecaster: Forecaster, policy: RecoveryPolicy | None = None,
            period_s: float = 0.02) -> bool:
    """Compile (or load from numba's cache) the step that a core for ``forecaster`` and
    ``policy`` would use, and run it once on a scratch state, so that the first session of an
    agent does not pay for it on its first tick. True if the fast path applies (and numba is
    installed); never raises on a model or policy it cannot run (the core reports those)."""
    policy = policy or RecoveryPolicy()
    try:
        if not have_numba() or policy.pending or fast_refusal(forecaster, policy) is not None:
            return False
        policy.check_joints(forecaster.n_features_)
        kernel = TickKernel(forecaster, policy, np.zeros(forecaster.n_features_), period_s)
    except ConfigError:
        return False
    args = kernel.args
    for _ in range(forecaster.history_length):
        kernel.step(kernel.f, kernel.s, kernel.dummy, True, *args)
    kernel.prepare()
    kernel.step(kernel.f, kernel.s, kernel.dummy, False, *args)
    kernel.step(kernel.f, kernel.s, kernel.dummy, False, *args)
    kernel.step(kernel.f, kernel.s, kernel.dummy, True, *args)
    return True
