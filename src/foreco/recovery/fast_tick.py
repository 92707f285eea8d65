"""One slot of the compiled policy kernel: the fast tick of
:class:`~foreco.recovery.core.RecoveryCore`.

The step-wise core executes a slot through :class:`~foreco.recovery.stream.RecoveryStream`, tens
of numpy calls on (d,) vectors (13 to 25 us for a plain VAR(5) miss, over 100 us with the
limits' brake bound on a slow host). For the forecasters and policies that the compiled policy
kernel covers (:func:`foreco.recovery.policy_kernel.kernel_refusal` is None: an offline linear
forecaster with any of fade, limits, stabilise, or none), :class:`TickKernel` executes one slot
with the batch kernel's own rule and helpers, compiled by numba: one call per slot, no allocation,
no validation, no dict or attribute lookups inside.

State. Everything the slot reads or writes lives in two preallocated 1-D buffers: ``f``
(float64: the forecast's weights and intercept, the limit arrays, fade's gain table, the
virtual operator of the catch-up, the previous real command, scratch rows, and the linear
buffers of executed commands and forecaster history) and ``s`` (int64: the slot index, the
write positions, the burst and verbatim counters, the flags and counters of
:func:`~foreco.recovery.policy_kernel._policy_recovery`, and the static layout). The executed
and history buffers are the batch kernel's arrays for a window of ``capacity`` slots: when a
buffer is full its last rows (2 executed, ``max(R, 2)`` history: everything a slot reads) are
moved to its front, so the kernel's indexing (``executed[e - 1]``, ``history[h - R:h]``) is
unchanged.

Bit for bit. The step is :func:`~foreco.recovery.policy_kernel._policy_recovery`'s loop body for
slot ``i``, with the same helpers (``_coast``, ``_approach``, ``_clamp_slot``, ``_implausible``)
and the same operations in the same order; the batch kernel's reads of the previous slot
(``missed[i - 1]``, ``q[i - 1]``, ``status[i - 1]``) come from the state. So the fast path
executes what the stream executes (tests/recovery/test_fast_tick.py compares both, and the
step's source run as plain Python, over random delay patterns). numba is imported lazily (on
the first compiled kernel); ``engine="python"`` runs the same source without it.
"""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np

from foreco.errors import ConfigError
from foreco.forecast.base import Forecaster
from foreco.forecast.simple import Hold
from foreco.jit import rebind
from foreco.recovery import policy_kernel as _pk
from foreco.recovery.compiled import linear_form
from foreco.recovery.limits import LimitClamp
from foreco.recovery.policy import RecoveryPolicy
from foreco.recovery.stability import stabilised_form
from foreco.recovery.stream import RecoveryCounters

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
_STATE_SIZE = 43


def _tick_step(f, s, command, has_command):  # noqa: ANN001, ANN202, C901
    """Execute the next slot; ``command`` is its real command when ``has_command``. Returns the
    slot's status (0 on time, 1 forecast, 2 hold, 3 stopped). One source for numba and plain
    Python: ``_policy_recovery``'s loop body, state in ``f`` and ``s``."""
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
    is_hold = s[_IS_HOLD] != 0
    fade = s[_FADE] != 0
    after = s[_AFTER]
    hold_after = s[_HOLD_AFTER]
    stop_after = s[_STOP_AFTER]
    coast = s[_COAST] != 0
    guard_window = s[_GUARD_WINDOW] != 0
    limits = s[_LIMITS] != 0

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
        if fade and coast and unreached and limits and (b > after or diverged):
            st = _approach(executed, e, vt, vv, factor, b, stop_after, u, period, q_out, raw)
        elif fade and b > hold_after:
            st = 3 if b > stop_after else 2
            for j in range(d):
                q_out[j] = executed[e - 1, j]
                raw[j] = executed[e - 1, j]
        elif fade and coast and b > after:
            st = _coast(executed, e, b, after, factor, speed_limit, q_out, raw)
        else:
            st = _chain_proposal(executed, e, history, h, i, lags, is_hold, weights,
                                 intercept, raw)
            if not fade or st != 1:
                for j in range(d):
                    q_out[j] = raw[j]
            elif diverged or _implausible(raw, history, h, i, lags, accel_limit, guard_window):
                diverged = True
                s[_C0 + 6] += 1
                if coast and unreached and limits:
                    st = _approach(executed, e, vt, vv, factor, b, stop_after, u, period,
                                   q_out, raw)
                else:
                    st = _coast(executed, e, b, after, factor, speed_limit, q_out, raw)
            elif b <= after:
                for j in range(d):
                    q_out[j] = raw[j]
            else:
                gain = gains[b - after]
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
        burst = b
        if burst > s[_LONGEST]:
            s[_LONGEST] = burst
        verbatim = 0
        s[_PREV_ON] = 0
    for j in range(d):
        executed[e, j] = q_out[j]
        history[h, j] = raw[j]
        out[j] = q_out[j]
    s[_PREV_ST] = st
    s[_SLOT] = i + 1
    s[_E] = e + 1
    s[_H] = h + 1
    s[_VERBATIM] = verbatim
    s[_BURST] = burst
    s[_DIVERGED] = 1 if diverged else 0
    s[_UNREACHED] = 1 if unreached else 0
    return st


# the batch kernel's helpers, under the names the step calls (plain Python here; the compiled
# step is rebound to their compiled copies)
_brake_speed = _pk._brake_speed
_sign = _pk._sign
_clamp_slot = _pk._clamp_slot
_coast = _pk._coast
_approach = _pk._approach
_implausible = _pk._implausible
_chain_proposal = _pk._chain_proposal

_COMPILED: dict[str, Any] = {}


def _compiled_step() -> Any:
    """:func:`_tick_step` compiled with the batch kernel's helpers compiled (on first use, or
    loaded from numba's on-disk cache)."""
    if "step" not in _COMPILED:
        import numba  # lazy: `import foreco` must not import numba

        jit = numba.njit(cache=True, nogil=True)
        _COMPILED["step"] = jit(rebind(_tick_step, **_pk.compiled_helpers()))
    return _COMPILED["step"]


def have_numba() -> bool:
    """True when numba can be imported."""
    return importlib.util.find_spec("numba") is not None


def fast_refusal(forecaster: Forecaster, policy: RecoveryPolicy) -> str | None:
    """Why :class:`TickKernel` cannot run ``policy`` with ``forecaster`` (None if it can): the
    compiled policy kernel's reasons, a planning forecaster or fade's spread limit (the batch
    kernel runs them, this step does not), or a fade whose gain table would be too long."""
    reason = _pk.kernel_refusal(forecaster, policy)
    if reason is None and getattr(forecaster, "plans", False):
        reason = f"the {type(forecaster).__name__} plans each burst (the fast tick does not)"
    if reason is None and policy.fade is not None and policy.fade.spread_limit is not None:
        reason = "'fade.spread_limit' reads the forecaster's spread (the fast tick does not)"
    if reason is None and policy.fade is not None \
            and policy.fade.hold_after - policy.fade.after >= MAX_GAINS:
        reason = f"'fade.hold_after' is more than {MAX_GAINS} slots after 'fade.after'"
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
        Fitted, offline, linear (:func:`fast_refusal` is None).
    policy : RecoveryPolicy
        Calibrated, with the forecaster's number of joints.
    start : ndarray of shape (d,)
        Pose before slot 0.
    period_s : float
    engine : {"numba", "python"}
        The compiled step, or its source as plain Python (slow: for tests).
    capacity : int
        Slots per buffer window (default :data:`CAPACITY`).
    """

    def __init__(self, forecaster: Forecaster, policy: RecoveryPolicy, start: np.ndarray,
                 period_s: float, engine: str = "numba", capacity: int | None = None) -> None:
        d, lags = forecaster.n_features_, forecaster.history_length
        period = float(period_s)
        weights, intercept = linear_form(forecaster)
        if policy.stabilise is not None:  # as RecoveryStream builds its forecast
            weights, intercept = _stabilised(weights, intercept, lags,
                                             float(policy.stabilise.max_radius))
        fade = policy.fade
        gains = np.ones(1)
        after = hold_after = stop_after = 0
        factor = accel_limit = speed_limit = 0.0
        coast = guard_window = False
        if fade is not None:
            after, hold_after, stop_after = (int(fade.after), int(fade.hold_after),
                                             int(fade.stop_after))
            # the stream's own expression (Python's pow), for every burst that can fade
            gains = np.array([1.0] + [fade.factor ** (b - fade.after)
                                      for b in range(after + 1, hold_after + 1)],
                             dtype=np.float64)
            factor = float(fade.factor)
            accel_limit = float(fade.guard_acceleration * period * period)
            speed_limit = float(fade.guard_velocity * period)
            coast, guard_window = bool(fade.coast), bool(fade.guard_window)
        if policy.limits is not None:
            lower, upper, vmax, a_step, u = LimitClamp(policy.limits, period)._arrays
            far = _pk._far_rooms(vmax, policy.limits.arrays()[3], period)
        else:
            lower = upper = vmax = a_step = u = far = np.zeros(d)
        cap = CAPACITY if capacity is None else int(capacity)
        pad = max(lags, 2)
        ecap, hcap = cap + 2, cap + pad
        parts = [("w", np.asarray(weights, dtype=np.float64).ravel()),
                 ("i", np.asarray(intercept, dtype=np.float64)),
                 ("b", np.concatenate([np.asarray(a, dtype=np.float64)
                                       for a in (lower, upper, vmax, a_step, u, far)])),
                 ("g", gains), ("vt", np.zeros(d)), ("vv", np.zeros(d)), ("prev", np.zeros(d)),
                 ("out", np.array(start, dtype=np.float64)), ("scr", np.zeros(3 * d)),
                 ("ex", np.tile(start, ecap)), ("hi", np.tile(start, hcap)),
                 ("par", np.array([factor, accel_limit, speed_limit, period]))]
        offsets, total = {}, 0
        for name, values in parts:
            offsets[name] = total
            total += values.size
        self.f = np.empty(total, dtype=np.float64)
        for name, values in parts:
            self.f[offsets[name]:offsets[name] + values.size] = values
        s = np.zeros(_STATE_SIZE, dtype=np.int64)
        s[_E], s[_H], s[_VERBATIM] = 2, pad, 2
        static = {_D: d, _LAGS: lags, _IS_HOLD: isinstance(forecaster, Hold),
                  _FADE: fade is not None,
                  _AFTER: after, _HOLD_AFTER: hold_after, _STOP_AFTER: stop_after, _COAST: coast,
                  _GUARD_WINDOW: guard_window, _LIMITS: policy.limits is not None,
                  _ECAP: ecap, _HCAP: hcap, _PAD: pad, _OW: offsets["w"], _OI: offsets["i"],
                  _OB: offsets["b"], _OG: offsets["g"], _NG: gains.size, _OVT: offsets["vt"],
                  _OVV: offsets["vv"], _OPREV: offsets["prev"], _OOUT: offsets["out"],
                  _OSCR: offsets["scr"], _OEX: offsets["ex"], _OHI: offsets["hi"],
                  _OPAR: offsets["par"]}
        for index, value in static.items():
            s[index] = int(value)
        self.s = s
        #: the latest slot's executed command (a view into ``f``, rewritten every slot)
        self.out = self.f[offsets["out"]:offsets["out"] + d]
        self.dummy = np.zeros(d)
        if engine not in ("numba", "python"):
            raise ConfigError(f"'engine' must be 'numba' or 'python', got {engine!r}")
        self.step = _compiled_step() if engine == "numba" else _tick_step

    @property
    def slot(self) -> int:
        """Index of the next slot."""
        return int(self.s[_SLOT])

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
    kernel.step(kernel.f, kernel.s, kernel.dummy, False)
    kernel.step(kernel.f, kernel.s, kernel.dummy, True)
    return True
