"""The Markov pieces of the 802.11 model (:mod:`foreco.channel.ieee80211`): the contention
environment a station sees at a given per-station attempt probability, and the chain that
follows a frame's attempts across the phases of the interferer's windows. The equations are
derived in ``docs/channel_model.md`` ("The analytical model"); the fixed point that ties them
together, and the public entry points, are in :mod:`foreco.channel.ieee80211`."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from foreco.channel.profiles import PhyProfile

#: Phase bins per backoff slot inside an interferer window, and the most bins per window.
_BINS_PER_SLOT = 4
_MAX_BINS = 1024


# -- contention -------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Env:
    """Contention in one interferer state, for a given per-station tau."""

    tau: float
    p_tr: float         # P(one of the other n - 1 transmits in a slot): the collision prob.
    busy_s: float       # mean busy period of the others
    sigma_s: float      # mean duration of one backoff decrement (others only)
    sigma_sys_s: float  # mean spacing of slot boundaries (all n stations)
    idle: float         # 1 - q: P(a station holds no frame at a slot), q = tau / tau_b
    partners: float     # extra retransmissions a collision brings: (1 - q) E[#partners]
    wait_s: float       # mean wait for the first slot boundary of a frame arriving to an idle
                        # station, times P(it arrives to an idle station) ~ 1 - q


def _busy(k: int, tau: float, prof: PhyProfile) -> tuple[float, float]:
    """(P(some of k stations transmit), mean busy period given that)."""
    if k <= 0 or tau <= 0.0:
        return 0.0, prof.success_s
    p_tr = 1.0 - (1.0 - tau) ** k
    p_s = k * tau * (1.0 - tau) ** (k - 1) / p_tr
    return p_tr, p_s * prof.success_s + (1.0 - p_s) * prof.collision_s


def _env(tau: float, n: int, prof: PhyProfile) -> _Env:
    tau = min(max(float(tau), 0.0), 1.0)
    slot = prof.slot_s
    p_tr, busy = _busy(n - 1, tau, prof)
    sigma = (1.0 - p_tr) * slot + p_tr * busy
    p_all, busy_all = _busy(n, tau, prof)
    sigma_sys = (1.0 - p_all) * slot + p_all * busy_all
    # a station that always holds a frame would transmit with tau_b at this collision level;
    # q = tau / tau_b is how often it does hold one
    stages = np.arange(prof.retry_limit)
    windows = np.array([prof.window(k) for k in stages], dtype=float)
    idle = 1.0 - min(1.0, tau / _backlogged_tau(p_tr ** stages, windows))
    partners = idle * ((n - 1) * tau / p_tr if p_tr > 0.0 else 1.0)
    frac_busy = p_tr * busy / sigma
    wait = idle * (frac_busy * busy / 2.0 + (1.0 - frac_busy) * slot / 2.0)
    return _Env(tau, p_tr, busy, sigma, sigma_sys, idle, partners, wait)


def _backlogged_tau(reach: np.ndarray, windows: np.ndarray) -> float:
    """Bianchi's finite-retry attempt probability of a station holding a frame, ``N / G``."""
    return float(np.sum(reach) / np.sum(reach * (windows + 1) / 2.0))


# -- the interference chain -------------------------------------------------------------------
@dataclass(frozen=True)
class _Grid:
    """Phase grid inside one interferer window (``bins`` bins of ``dt`` seconds)."""

    bins: int
    dt: float
    data_bins: int       # integer part of T_data / dt
    data_frac: float     # fractional part


def _grid(prof: PhyProfile, t_if_slots: int) -> _Grid:
    bins = int(min(max(_BINS_PER_SLOT * t_if_slots, _BINS_PER_SLOT), _MAX_BINS))
    dt = t_if_slots * prof.slot_s / bins
    x = prof.data_s / dt
    xi = math.floor(x + 1e-9)
    return _Grid(bins, dt, xi, max(x - xi, 0.0))


@dataclass(frozen=True)
class _Gap:
    """Law of the gap from the end of one data frame to the start of the next, on the grid.

    ``head[i]``: probability of a gap in bin i < bins; ``tail``: longer gaps folded modulo the
    window; ``*_t``: the same masses times the elapsed time between the two attempts' slot
    boundaries (``T_c`` + backoff).
    """

    head: np.ndarray
    tail: np.ndarray
    head_t: np.ndarray
    tail_t: np.ndarray
    pmf: "np.ndarray | None" = None    # the whole law, unfolded (bins from the end of data)


def _split(x: float, n: int) -> np.ndarray:
    """A unit mass at ``x`` (in bins) split linearly between its two neighbouring bins."""
    out = np.zeros(n)
    lo = int(math.floor(x))
    fr = x - lo
    out[lo] += 1.0 - fr
    out[lo + 1] += fr
    return out


def _power(x: np.ndarray, k: int) -> np.ndarray:
    """``x ** k`` for an int k >= 0 by repeated squaring (faster than complex ``**``)."""
    out = np.ones_like(x)
    base = x.copy()
    while k:
        if k & 1:
            out *= base
        k >>= 1
        if k:
            base *= base
    return out


def _gap(prof: PhyProfile, grid: _Grid, window: int, env: _Env) -> _Gap:
    """Tabulate the gap law of a stage with ``window`` backoff values on the grid.

    The backoff is ``c ~ U{0..W-1}`` decrements, each an idle slot (probability ``1 - P_tr``)
    or a busy period of the others (``P_tr``); its law, the mixture over c of c-fold
    convolutions of one decrement, is summed in the Fourier domain:
    ``(1/W) sum_c D^c = (1 - D^W) / (W (1 - D))``.
    """
    dt, m = grid.dt, grid.bins
    s, b = prof.slot_s / dt, env.busy_s / dt
    h = (prof.collision_s - prof.data_s) / dt
    p = env.p_tr
    k_up = (window - 1) * p + 12.0 * math.sqrt((window - 1) * p * (1 - p)) + 5.0
    top = h + (window - 1) * s + min(k_up, window - 1) * max(b - s, 0.0) + b + 4.0
    n = 1 << int(math.ceil(math.log2(max(top, m) + 2.0)))
    dec = (1.0 - p) * _split(s, n) + p * _split(b, n)
    d = np.fft.rfft(dec)
    one_minus = 1.0 - d
    small = np.abs(one_minus) < 1e-9
    safe = np.where(small, 1.0, one_minus)
    mix = np.where(small, 1.0 - (window - 1) / 2.0 * one_minus,
                   (1.0 - _power(d, window)) / (window * safe))
    pmf = np.fft.irfft(mix * np.fft.rfft(_split(h, n)), n)
    pmf = np.maximum(pmf, 0.0)
    pmf[pmf < 1e-17] = 0.0
    pmf /= pmf.sum()
    pmf_t = pmf * (np.arange(n) * dt + prof.data_s)   # slot boundary to slot boundary
    head, head_t = pmf[:m].copy(), pmf_t[:m].copy()
    pad = (-n) % m if n > m else 0
    tail = np.concatenate([pmf[m:], np.zeros(pad)]).reshape(-1, m).sum(axis=0)
    tail_t = np.concatenate([pmf_t[m:], np.zeros(pad)]).reshape(-1, m).sum(axis=0)
    return _Gap(head, tail, head_t, tail_t, pmf)


def _lin_conv(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = len(a) + len(b) - 1
    if n <= 128:
        return np.convolve(a, b)
    nfft = 1 << (n - 1).bit_length()
    return np.fft.irfft(np.fft.rfft(a, nfft) * np.fft.rfft(b, nfft), nfft)[:n]


def _circ_conv(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    m = len(a)
    if m <= 64:
        full = np.convolve(a, b)
        out = full[:m].copy()
        out[: m - 1] += full[m:]
        return out
    return np.fft.irfft(np.fft.rfft(a) * np.fft.rfft(b), m)


def _advance(mu: np.ndarray, nu: np.ndarray, gap: _Gap) -> tuple[np.ndarray, ...]:
    """Push end-of-data phases through one gap, every later window fresh and timed like the
    first (the interferer's state does not change the decrement rate).

    Returns the starts in the same window and in fresh windows (by phase), masses and time
    moments: ``(same_mu, fresh_mu, same_nu, fresh_nu)``.
    """
    m = len(mu)

    def lin(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        full = _lin_conv(x, y)
        fresh = np.zeros(m)
        fresh[: m - 1] = full[m:]
        return full[:m], fresh

    s_mu, f_mu = lin(mu, gap.head)
    f_mu = f_mu + _circ_conv(mu, gap.tail)
    s1, f1 = lin(nu, gap.head)
    s2, f2 = lin(mu, gap.head_t)
    s_nu = s1 + s2
    f_nu = f1 + f2 + _circ_conv(nu, gap.tail) + _circ_conv(mu, gap.tail_t)
    return tuple(np.maximum(v, 0.0) for v in (s_mu, f_mu, s_nu, f_nu))


# -- a backoff that outlasts its window: fresh windows counted in decrements ------------------
#: window lengths (in bins of one window) followed exactly before the renewal density is
#: taken at its limit; a fixed span, so that the model stays a smooth function of tau
_RENEWAL_SPAN = 128


@dataclass(frozen=True)
class _Renewal:
    """Window starts of the fresh windows a long backoff crosses (:func:`_renewal`): followed
    exactly over the first ``len(h)`` bins, at their limits beyond (``h = rate``,
    ``h1 = slope u + c``)."""

    h: np.ndarray
    h1: np.ndarray
    rate: float
    slope: float
    c: float


def _renewal(lengths: tuple[float, float], p_if: float, size: int, m: int) -> _Renewal:
    """The renewal density of fresh-window starts on a grid of ``size`` bins.

    Measured in the decrements of the backoff (bins of the start window's time), an active
    window is ``lengths[0]`` bins long and an inactive one ``lengths[1]``; each is active with
    probability ``p_if``. ``h[u]``: expected number of window starts at bin u (one at u = 0);
    ``h1[u]``: the same, weighted by the number of windows before that start. Followed exactly
    over the first ``_RENEWAL_SPAN * m`` bins (``m`` the bins of one window), at their renewal
    limits beyond (``1 / E[L]`` and ``u / E[L]^2 + c``).
    """
    la, li = lengths
    weights = ((p_if, la), (1.0 - p_if, li))
    mean_len = p_if * la + (1.0 - p_if) * li
    exact = int(max(1, min(size, _RENEWAL_SPAN * m)))
    h = np.zeros(exact + int(math.ceil(max(la, li))) + 2)
    h1 = np.zeros_like(h)
    h[0] = 1.0
    step = max(1, int(math.floor(min(la, li))))
    for lo in range(0, exact, step):
        hi = min(lo + step, exact)
        for share, length in weights:
            if share <= 0.0:
                continue
            whole = int(math.floor(length))
            frac = length - whole
            for off, w in ((whole, 1.0 - frac), (whole + 1, frac)):
                if w <= 0.0:
                    continue
                h[lo + off:hi + off] += share * w * h[lo:hi]
                h1[lo + off:hi + off] += share * w * (h1[lo:hi] + h[lo:hi])
    h, h1 = h[:exact], h1[:exact]
    # h1 ~ u / E[L]^2 + c beyond; c from the last windows followed (h may still be a comb
    # there: averaged over a fixed span of several windows)
    tail = int(min(exact, 8 * m))
    u_tail = np.arange(exact - tail, exact, dtype=float)
    c = float(h1[-tail:].mean() - u_tail.mean() / mean_len ** 2)
    return _Renewal(h, h1, 1.0 / mean_len, 1.0 / mean_len ** 2, c)


#: windows of at most this many phase bins are convolved directly (np.convolve), not by FFT
_DIRECT_BINS = 64


def _correlations(ren: _Renewal, x: np.ndarray, x_t: np.ndarray, width: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``sum_u g[u] v[u + y]`` for y < ``width`` for (g, v) = (h, x), (h, x_t), (h1, x): the
    exact head by one batched FFT, the renewal limit beyond by suffix sums."""
    n = len(x)
    if n == 0:
        return np.zeros(width), np.zeros(width), np.zeros(width)
    head = min(len(ren.h), n)
    size = 1 << int(math.ceil(math.log2(2 * head + width)))
    seg = np.zeros((2, head + width))
    take = min(n, head + width)
    seg[0, :take], seg[1, :take] = x[:take], x_t[:take]
    g = np.conj(np.fft.rfft(np.stack([ren.h[:head], ren.h1[:head]]), size, axis=-1))
    v = np.fft.rfft(seg, size, axis=-1)
    full = np.fft.irfft(np.stack([g[0] * v[0], g[0] * v[1], g[1] * v[0]]), size, axis=-1)
    out = [full[i, :width].copy() for i in range(3)]
    if n > len(ren.h):                 # u >= len(h): the renewal limit
        k = np.minimum(len(ren.h) + np.arange(width), n)
        j = np.arange(n, dtype=float)
        pad = np.zeros(1)

        def suffix(values: np.ndarray) -> np.ndarray:
            return np.concatenate([np.cumsum(values[::-1])[::-1], pad])[k]

        s_x, s_xt, s_jx = suffix(x), suffix(x_t), suffix(j * x)
        y = np.arange(width, dtype=float)
        out[0] += ren.rate * s_x
        out[1] += ren.rate * s_xt
        out[2] += ren.slope * (s_jx - y * s_x) + ren.c * s_x   # (slope u + c), u = j - y
    return out[0], out[1], out[2]


def _to_phase(values: np.ndarray, length: float, m: int) -> np.ndarray:
    """Offsets ``y`` (bins of decrement time, ``0 <= y < length``) into a window of ``length``
    such bins, as phase bins of that window (``m`` of them): ``y m / length``, split linearly
    between neighbours; the last offset bin holds only its fraction inside the window."""
    y = np.arange(len(values), dtype=float)
    inside = np.clip(length - y, 0.0, 1.0)
    pos = np.clip((y + 0.5 * inside) * m / length - 0.5, 0.0, m - 1.0)
    lo = np.floor(pos).astype(int)
    fr = pos - lo
    out = np.zeros(m + 1)
    np.add.at(out, lo, values * inside * (1.0 - fr))
    np.add.at(out, lo + 1, values * inside * fr)
    out[m - 1] += out[m]
    return out[:m]


def _advance_walk(mu: np.ndarray, nu: np.ndarray, gap: _Gap, dt: float, data_s: float,
                  p_if: float, ratio: tuple[float, float]) -> tuple[np.ndarray, ...]:
    """:func:`_advance` where the fresh windows a backoff runs into decrement at their own
    rate: an active window holds ``m / ratio[0]`` of the start window's decrement-time bins,
    an inactive one ``m / ratio[1]`` (``ratio[e] = sigma_e / sigma_start``), so a long backoff
    ends in an active window less often than ``p_if`` when active windows decrement slowly.

    Returns ``(same_mu, same_nu, (fresh_mu_active, fresh_mu_inactive),
    (fresh_nu_active, fresh_nu_inactive))``: the fresh starts by phase and by window state,
    with the wall-clock elapsed time in their moments.
    """
    m = len(mu)
    idx = np.arange(m)
    pmf = gap.pmf
    n_full = m + len(pmf) - 1
    size = 1 << int(math.ceil(math.log2(n_full)))
    lag = np.arange(len(pmf)) * dt + data_s              # slot boundary to slot boundary
    pairs = ((mu, pmf), (nu, pmf), (mu, pmf * lag), (mu * (m - idx), pmf))
    if m <= _DIRECT_BINS:   # a few phase bins against a long gap law: direct is cheaper
        conv = np.stack([np.convolve(a, k) for a, k in pairs])
    else:
        kernels = np.fft.rfft(np.stack([pmf, pmf * lag]), size, axis=-1)
        starts = np.fft.rfft(np.stack([mu, nu, mu * (m - idx)]), size, axis=-1)
        conv = np.fft.irfft(np.stack([starts[0] * kernels[0], starts[1] * kernels[0],
                                      starts[0] * kernels[1], starts[2] * kernels[0]]),
                            size, axis=-1)[:, :n_full]
    s_mu = conv[0, :m]
    s_nu = conv[1, :m] + conv[2, :m]
    excess = np.maximum(conv[0, m:], 0.0)                    # bins past the window's end
    # + the time inside the start window
    excess_t = np.maximum(conv[1, m:] + dt * conv[3, m:] + data_s * excess, 0.0)
    lengths = (m / ratio[0], m / ratio[1])
    ren = _renewal(lengths, p_if, len(excess), m)
    widths = [int(math.ceil(length)) for length in lengths]
    c_x, c_xt, c1_x = _correlations(ren, excess, excess_t, max(widths))
    f_mu, f_nu = [], []
    for share, length, width in zip((p_if, 1.0 - p_if), lengths, widths):
        land = share * np.maximum(c_x[:width], 0.0)
        land_t = share * np.maximum(c_xt[:width] + m * dt * c1_x[:width], 0.0)
        mass = _to_phase(land, length, m)
        f_mu.append(mass)
        f_nu.append(_to_phase(land_t, length, m) + mass * idx * dt)
    total = float(f_mu[0].sum() + f_mu[1].sum())
    if total > 0.0:      # the grid's splits: every path lands once
        scale = float(excess.sum()) / total
        f_mu = [x * scale for x in f_mu]
        f_nu = [x * scale for x in f_nu]
    clip = lambda v: np.maximum(v, 0.0)  # noqa: E731
    return (clip(s_mu), clip(s_nu), tuple(clip(v) for v in f_mu),
            tuple(clip(v) for v in f_nu))


@dataclass
class _Chain:
    """What one frame's attempts give (all per frame)."""

    reach: np.ndarray          # (R,) P(attempt k happens)
    success: np.ndarray        # (R,) P(delivered at attempt k)
    success_t: np.ndarray      # (R,) E[boundary time of attempt k ; delivered at k]
    interfered: np.ndarray     # (R,) P(attempt k happens and is hit by the interferer)
    att_env: np.ndarray        # (2, R) P(attempt k happens in an active / inactive window)
    dec_env: np.ndarray        # (2,) mean backoff decrements spent in active / inactive windows
    loss: float                # P(dropped)
    loss_t: float              # E[boundary time of the last attempt ; dropped]
    collided: "np.ndarray | None" = None   # (R,) P(attempt k happens and collides)

    def service_s(self, prof: PhyProfile) -> float:
        """Mean MAC service time of a frame."""
        return float(self.success_t.sum() + prof.success_s * self.success.sum()
                     + self.loss_t + prof.collision_s * self.loss)


def _bumps(prof: PhyProfile, env: _Env) -> np.ndarray:
    """Extra backoff time of stage k after a collision: the partners' own retransmissions,
    each before ours with probability (W_k - 1) / (2 W_k)."""
    w = np.array([prof.window(k) for k in range(prof.retry_limit)], dtype=float)
    out = env.partners * env.busy_s * (w - 1) / (2 * w)
    out[0] = 0.0
    return out


def _chain_closed(prof: PhyProfile, p_if: float, envs: tuple[_Env, _Env]) -> _Chain:
    """p_if in {0, 1}: no interferer, or one that is always on."""
    r = prof.retry_limit
    windows = np.array([prof.window(k) for k in range(r)], dtype=float)
    e = 0 if p_if >= 1.0 else 1
    env = envs[e]
    fail = 1.0 if e == 0 else env.p_tr
    reach = fail ** np.arange(r)
    success = reach * (1.0 - fail)
    collided = env.p_tr / fail if fail > 0 else 0.0     # P(collision | failed)
    steps = (windows - 1) / 2 * env.sigma_s + collided * _bumps(prof, env)
    steps[1:] += prof.collision_s
    boundary = env.wait_s + np.cumsum(steps)
    att_env = np.zeros((2, r))
    att_env[e] = reach
    dec_env = np.zeros(2)
    dec_env[e] = float(np.sum(reach * (windows - 1) / 2))
    interfered = reach.copy() if e == 0 else np.zeros(r)
    loss = float(fail ** r)
    return _Chain(reach, success, success * boundary, interfered, att_env, dec_env, loss,
                  loss * boundary[-1], reach * env.p_tr)


def _chain(prof: PhyProfile, p_if: float, grid: _Grid, envs: tuple[_Env, _Env],
           active: "list[_Env] | None" = None, crossing: str = "decrements") -> _Chain:
    """Follow one frame's attempts on the phase grid (0 < p_if < 1).

    State between attempts: joint masses ``mu_A[v]``, ``mu_I[v]`` of "every attempt so far
    failed and the last data ended at phase bin v of a window that is active / inactive", and
    their time moments (mass times the elapsed time at the last attempt's slot boundary). An
    attempt that starts in that window inherits its state; every later window is fresh.

    ``active[k]``: the contention that the backoff and attempt of stage k see inside an active
    burst (:func:`_burst_ramp`); ``envs[0]`` at every stage when not given.
    """
    r, m = prof.retry_limit, grid.bins
    P, Q = p_if, 1.0 - p_if
    act = list(active) if active is not None else [envs[0]] * r
    pc = (envs[0].p_tr, envs[1].p_tr)
    bumps_a = np.array([_bumps(prof, act[k])[k] for k in range(r)])
    bumps = (bumps_a, _bumps(prof, envs[1]))
    idx = np.arange(m)
    offsets = [(grid.data_bins, 1.0 - grid.data_frac), (grid.data_bins + 1, grid.data_frac)]
    windows = [prof.window(k) for k in range(r)]

    out = _Chain(np.zeros(r), np.zeros(r), np.zeros(r), np.zeros(r), np.zeros((2, r)),
                 np.zeros(2), 0.0, 0.0, np.zeros(r))
    # attempt 0 starts at a uniform phase of a fresh window; its wait and stage-0 backoff run
    # in the environment of that window
    fresh = [np.full(m, P / m), np.full(m, Q / m)]   # starts in fresh windows, by their state
    fresh_t = [np.zeros(m), np.zeros(m)]
    same = [np.zeros(m), np.zeros(m)]     # starts in the last window, which was active / not
    same_t = [np.zeros(m), np.zeros(m)]
    half0 = (windows[0] - 1) / 2
    t0 = [env.wait_s + half0 * env.sigma_s for env in (act[0], envs[1])]
    out.dec_env[:] = [P * half0, Q * half0]

    for k in range(r):
        new = [np.zeros(m), np.zeros(m)]
        new_t = [np.zeros(m), np.zeros(m)]
        succ = succ_t = interf = 0.0
        extra = t0 if k == 0 else (0.0, 0.0)
        bump = (bumps[0][k + 1], bumps[1][k + 1]) if k + 1 < r else (0.0, 0.0)
        pc_k = (act[k].p_tr, pc[1])

        def move(ph: np.ndarray, mass: np.ndarray, time: np.ndarray, to_a: np.ndarray,
                 fail: np.ndarray, e: int) -> None:
            """Failed mass ``mass * fail`` of attempts in environment e moves on: to an active
            last window with ``mass * to_a``, to an inactive one with the rest."""
            to_i = fail - to_a
            col = mass * (pc_k[e] * bump[e])   # collided attempts wait for their partners
            new[0][:] += np.bincount(ph, mass * to_a, minlength=m)
            new[1][:] += np.bincount(ph, mass * to_i, minlength=m)
            new_t[0][:] += np.bincount(ph, time * to_a + col * to_a, minlength=m)
            new_t[1][:] += np.bincount(ph, time * to_i + col * (1.0 - to_a), minlength=m)

        for off, w in offsets:
            if w <= 0.0:
                continue
            end = idx + off
            ph = end % m
            ones = np.ones(m)
            # (1) fresh start window (and, if the data spans N windows, N - 1 more)
            n_win = end // m + 1
            single = n_win == 1
            for e in (0, 1):
                mass = fresh[e] * w
                time = (fresh_t[e] + fresh[e] * extra[e]) * w
                if e == 0:   # start window active: fails; last window is it or a fresh one
                    to_a = np.where(single, 1.0, P)
                    interf += mass.sum()
                    move(ph, mass, time, to_a, ones, 0)
                else:        # start window inactive
                    clean = Q ** (n_win - 1)
                    ok = clean * (1.0 - pc[1])
                    succ += float(np.dot(mass, ok))
                    succ_t += float(np.dot(time, ok))
                    interf += float(np.dot(mass, 1.0 - clean))
                    move(ph, mass, time, np.where(single, 0.0, P), 1.0 - ok, 1)
            # (2) start in the last window of the previous attempt
            inside = end < m
            n_fresh = end // m
            mass, time = same[0] * w, same_t[0] * w            # it was active: fails
            interf += mass.sum()
            move(ph, mass, time, np.where(inside, 1.0, P), ones, 0)
            mass, time = same[1] * w, same_t[1] * w            # it was inactive
            clean = np.where(inside, 1.0, Q ** n_fresh)
            ok = clean * (1.0 - pc[1])
            succ += float(np.dot(mass, ok))
            succ_t += float(np.dot(time, ok))
            interf += float(np.dot(mass, 1.0 - clean))
            move(ph, mass, time, np.where(inside, 0.0, P), 1.0 - ok, 1)

        att = (fresh[0].sum() + same[0].sum(), fresh[1].sum() + same[1].sum())
        out.reach[k] = att[0] + att[1]
        out.att_env[:, k] = att
        out.collided[k] = att[0] * act[k].p_tr + att[1] * pc[1]
        out.success[k] = succ
        out.success_t[k] = succ_t
        out.interfered[k] = interf
        if k == r - 1:
            out.loss = float(new[0].sum() + new[1].sum())
            out.loss_t = float(new_t[0].sum() + new_t[1].sum())
            break
        # the backoff of stage k + 1 runs in the environment of the window it starts in
        half = (windows[k + 1] - 1) / 2
        out.dec_env += (half * new[0].sum(), half * new[1].sum())
        starts = (act[k + 1], envs[1])
        gaps = [_gap(prof, grid, windows[k + 1], env) for env in starts]
        if crossing == "time":
            sa, fa, sa_t, fa_t = _advance(new[0], new_t[0], gaps[0])
            si, fi, si_t, fi_t = _advance(new[1], new_t[1], gaps[1])
            same, same_t = [sa, si], [sa_t, si_t]
            fresh = [P * (fa + fi), Q * (fa + fi)]
            fresh_t = [P * (fa_t + fi_t), Q * (fa_t + fi_t)]
            continue
        fresh = [np.zeros(m), np.zeros(m)]
        fresh_t = [np.zeros(m), np.zeros(m)]
        for e, env in enumerate(starts):
            ratio = (act[k + 1].sigma_s / env.sigma_s, envs[1].sigma_s / env.sigma_s)
            s_mu, s_nu, f_mu, f_nu = _advance_walk(new[e], new_t[e], gaps[e], grid.dt,
                                                   prof.data_s, P, ratio)
            same[e], same_t[e] = s_mu, s_nu
            for x in (0, 1):
                fresh[x] = fresh[x] + f_mu[x]
                fresh_t[x] = fresh_t[x] + f_nu[x]
    return out


# -- the others' retries pile up during an active burst ----------------------------------------
_RAMP_GRID = 4096


def _burst_ramp(prof: PhyProfile, p_if: float, window_s: float, env_a: _Env,
                att_active: np.ndarray) -> np.ndarray:
    """Attempt rate of the others that a tagged frame's stage-k backoff sees inside an active
    burst, relative to the burst average ``tau_active`` of the mean field.

    A burst is a run of consecutive active windows: its length is ``g * window_s`` with ``g``
    geometric (``P(g > j) = p_if^j``), so a random active instant has burst age ``S`` of
    density ``f(s) ∝ p_if^floor(s / window_s)``. Every frame that becomes head-of-line during
    the burst fails and retries; with the mean attempt epochs of such a frame (``t_k``, its
    stage-k backoff running over ``[e_k, t_k)``) it has made ``A(u) = #{k : t_k <= u}``
    attempts by age u, so the others' attempt rate at burst age s is ``(n - 1) lambda A(s)``:
    it ramps up from the quiet start of the burst. The mean field uses its average
    ``E_f[A(S)]``. A tagged frame that has been failing in the burst since it arrived is in
    its stage-k backoff at burst ages weighted by ``f(s) (min(s, t_k) - min(s, e_k))``, later
    in the burst than average, and sees ``E_w[A(S)]``. The share ``pi_k`` of the stage-k
    attempts in active windows that are such frames is ``p_if E_f[min(S, t_k) - min(S, e_k)]``
    over the stage-k backoff population in active time, ``att_active[k] (t_k - e_k)``; the
    others (frames that failed earlier bursts or collided) see the average. Returns
    ``rho_k = pi_k E_w[A] / E_f[A] + 1 - pi_k``, shape (retry_limit,).
    """
    r = prof.retry_limit
    rho = np.ones(r)
    if not 0.0 < p_if < 1.0:
        return rho
    windows = np.array([prof.window(k) for k in range(r)], dtype=float)
    back = (windows - 1) / 2 * env_a.sigma_s
    back[0] += env_a.wait_s
    e = np.zeros(r)
    t = np.zeros(r)
    for k in range(r):
        e[k] = 0.0 if k == 0 else t[k - 1] + prof.collision_s
        t[k] = e[k] + back[k]
    top = float(t[-1])
    s = (np.arange(_RAMP_GRID) + 0.5) * (top / _RAMP_GRID)
    ds = top / _RAMP_GRID
    f = p_if ** np.floor(s / window_s)
    g0 = math.floor(top / window_s)          # f beyond ``top``, where A = r: its integral
    tail = ((g0 + 1) * window_s - top) * p_if ** g0 + window_s * p_if ** (g0 + 1) / (1 - p_if)
    a = np.searchsorted(t, s, side="right").astype(float)
    mass = f.sum() * ds + tail
    mean_a = (np.dot(a, f) * ds + r * tail) / mass
    if mean_a <= 0.0:
        return rho
    for k in range(r):
        g = np.minimum(s, t[k]) - np.minimum(s, e[k])
        gw = float(np.dot(g, f) * ds + (t[k] - e[k]) * tail)
        if gw <= 0.0 or att_active[k] <= 0.0:
            continue
        seen = (np.dot(a * g, f) * ds + r * (t[k] - e[k]) * tail) / gw
        share = min(1.0, p_if * (gw / mass) / (att_active[k] * (t[k] - e[k])))
        rho[k] = share * seen / mean_a + 1.0 - share
    return rho
