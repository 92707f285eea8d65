"""The event-driven DCF kernel of :mod:`foreco.channel.montecarlo`: one run over all stations
and interferer windows, in plain Python or compiled with numba (imported on first use, not at
import). :func:`foreco.channel.montecarlo.simulate_dcf` prepares its arrays and reads its
``stats`` (slots, armed slots, attempts, end time, busy slots, in that order)."""

from __future__ import annotations

import numpy as np

from foreco.errors import ConfigError

_JIT = None


def _kernel(engine: str):
    """The kernel to run and the engine's name; numba is imported here, not at import."""
    global _JIT
    if engine in ("auto", "numba"):
        if _JIT is None:
            try:
                import numba
            except ImportError:
                if engine == "numba":
                    raise ConfigError("'engine'='numba' but numba is not installed") from None
                return _dcf_kernel, "python"
            _JIT = numba.njit(cache=True, nogil=True)(_dcf_kernel)
        return _JIT, "numba"
    return _dcf_kernel, "python"


def _dcf_kernel(arrivals, first, last, counters, bits, mode, win_ns, slot_ns, ts_ns, tc_ns,
                data_ns, retry_limit, warmup_ns, duration_ns, stop_ns,
                hol, armed0, done, n_att, delivered, att_out, bo_time, bo_slots, stats):
    """The event loop, in integer nanoseconds; fills the output arrays and ``stats`` in place.

    Written in the subset of Python that numba compiles; it runs unchanged without numba.
    ``arrivals[first[i]:last[i]]`` are station i's frames; ``counters[f, k]`` the counter
    frame f draws at stage k; ``bits`` the packed interferer windows (``mode`` 0: never
    active, 1: always, 2: read ``bits``). Integer time keeps the half-open overlap rule
    exact: with whole-microsecond PHY times, frame ends fall exactly on window edges often.
    """
    n = first.shape[0]
    cur = first.copy()                      # frame served (or awaited) by each station
    active = np.zeros(n, dtype=np.bool_)   # has an armed HOL frame
    rec = np.zeros(n, dtype=np.bool_)      # that frame became HOL before duration_ns
    cnt = np.zeros(n, dtype=np.int64)
    drawn = np.zeros(n, dtype=np.int64)
    armed = np.zeros(n, dtype=np.int64)
    free_at = np.zeros(n, dtype=np.int64)
    pending = 0
    t = np.int64(0)
    big = np.int64(1) << 62
    while True:
        # frames that are HOL by this boundary get armed at it
        for i in range(n):
            if not active[i] and cur[i] < last[i]:
                f = cur[i]
                if arrivals[f] <= t:
                    h = arrivals[f] if arrivals[f] > free_at[i] else free_at[i]
                    hol[f] = h
                    armed0[f] = t
                    active[i] = True
                    cnt[i] = counters[f, 0]
                    drawn[i] = cnt[i]
                    armed[i] = t
                    if h < duration_ns:
                        rec[i] = True
                        pending += 1
                    else:
                        rec[i] = False
        if (t >= duration_ns and pending == 0) or t >= stop_ns:
            break
        n_tx = 0
        n_act = 0
        cmin = big
        amin = big
        for i in range(n):
            if active[i]:
                n_act += 1
                if cnt[i] == 0:
                    n_tx += 1
                elif cnt[i] < cmin:
                    cmin = cnt[i]
            elif cur[i] < last[i] and arrivals[cur[i]] < amin:
                amin = arrivals[cur[i]]
        if n_tx == 0:
            # idle: jump to the next counter expiry or the boundary after the next arrival
            if n_act == 0 and amin == big:
                break
            m = cmin
            if amin < big:
                m2 = (amin - t + slot_ns - 1) // slot_ns
                if m2 < m:
                    m = m2
            # idle slots starting at t + j slot (0 <= j < m) that start in the window
            j_lo = np.int64(0)
            if t < warmup_ns:
                j_lo = (warmup_ns - t + slot_ns - 1) // slot_ns
            j_hi = m
            if t + (m - 1) * slot_ns >= duration_ns:
                j_hi = (duration_ns - t + slot_ns - 1) // slot_ns
                if j_hi > m:
                    j_hi = m
            if j_hi > j_lo:
                stats[0] += j_hi - j_lo
                stats[1] += (j_hi - j_lo) * n_act
            for i in range(n):
                if active[i]:
                    cnt[i] -= m
            t = t + m * slot_ns
            continue
        # a transmission (or a collision) starts at this boundary
        outcome = 0
        if n_tx > 1:
            outcome = 1
        elif mode == 1:
            outcome = 2
        elif mode == 2:
            w = t // win_ns
            w_end = (t + data_ns + win_ns - 1) // win_ns   # windows w with w L < t + D
            while w < w_end:
                if (bits[w >> 3] >> (7 - (w & 7))) & 1:
                    outcome = 2
                    break
                w += 1
        end = t + (ts_ns if outcome == 0 else tc_ns)
        if warmup_ns <= t < duration_ns:
            stats[0] += 1
            stats[1] += n_act
            stats[2] += n_tx
            stats[4] += 1
        for i in range(n):
            if not (active[i] and cnt[i] == 0):
                continue
            f = cur[i]
            a = n_att[f]
            att_out[f, a] = outcome
            n_att[f] = a + 1
            bo_time[f] += t - armed[i]
            bo_slots[f] += drawn[i]
            if outcome == 0 or a + 1 >= retry_limit:
                delivered[f] = outcome == 0
                done[f] = end
                active[i] = False
                cur[i] = f + 1
                free_at[i] = end
                if rec[i]:
                    pending -= 1
            else:
                cnt[i] = counters[f, a + 1]
                drawn[i] = cnt[i]
                armed[i] = end
        t = end
    stats[3] = t
