"""IEEE 802.11 DCF with a non-802.11 interferer: the analytical model.

The system is the one fixed in ``docs/channel_model.md`` (n stations with periodic traffic,
basic-access DCF with a finite retry limit, an on-off interferer in windows of ``t_if_slots``
slots that the stations do not sense); the equations are derived there ("The analytical
model"). In short:

* **Contention** (Bianchi 2000; finite retries after Wu et al. 2002 and Pham et al.): a
  station holding a frame transmits at a generic slot with ``tau_b = N / G``, ``N`` the mean
  attempts of a frame and ``G = N + sum_k r_k (W_k - 1) / 2`` the slots it spends on it;
  ``p_c = 1 - (1 - tau)^(n - 1)``.
* **Unsaturated correction**: ``tau = lambda N sigma_sys = q tau_b`` with
  ``q = lambda G sigma_sys`` the fraction of generic slots at which the station holds a frame
  (not the time fraction ``lambda E[S]``, which counts a station's own exchange as ~12 slots
  and doubles tau at 50 Hz). At ``lambda E[S] >= 1`` it becomes Bianchi's saturated chain.
* **Interference across retransmissions**: the attempts of a frame are followed on a grid of
  phases inside the interferer's window, carrying the joint probability of "all failed so far,
  the last data ended at phase v of an active / inactive window"; a retransmission in the same
  window inherits its state, later windows are fresh. Exact for the interferer given the
  backoff law.
* **Two contention environments**: ``tau_active`` and ``tau_inactive``,
  ``tau_e = lambda N_e sigma_sys,e / P(e)``, since with long windows everyone retries inside
  active ones.
* **Service times**: ``E_j`` is the chain's conditional mean; it is the paper's
  ``T_s + j T_c + sigma_avg sum_{k<=j} (W_k - 1) / 2`` (:attr:`Ieee80211Solution.paper_delay_s`)
  with per-environment backoffs, the wait for the first slot boundary and, after a collision,
  the partners' retransmissions.

The fixed point is solved with :func:`scipy.optimize.brentq` (one environment) and
:func:`scipy.optimize.root` (two).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np

from foreco.channel.profiles import PhyProfile, get_profile
from foreco.errors import ConfigError, ForecoError

__all__ = [
    "CapacityError",
    "ConvergenceError",
    "Ieee80211Solution",
    "ieee80211_model",
    "saturated_collision_probability",
]

#: Phase bins per backoff slot inside an interferer window, and the most bins per window.
_BINS_PER_SLOT = 4
_MAX_BINS = 1024


class ConvergenceError(ForecoError, RuntimeError):
    """The fixed point of the 802.11 model did not converge; the message gives the numbers."""


class CapacityError(ConfigError):
    """The offered load exceeds what a station can serve (utilisation >= 1)."""


# -- validation -------------------------------------------------------------------------------
def _check_int(value: object, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral) or value < minimum:
        raise ConfigError(f"'{name}' must be an int >= {minimum}, got {value!r}")
    return int(value)


def _check_real(value: object, name: str, *, positive: bool = False,
                probability: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        raise ConfigError(f"'{name}' must be a finite number, got {value!r}")
    x = float(value)
    if probability and not 0.0 <= x <= 1.0:
        raise ConfigError(f"'{name}' must be a probability in [0, 1], got {value!r}")
    if positive and not x > 0.0:
        raise ConfigError(f"'{name}' must be a number > 0, got {value!r}")
    return x


# -- the solution -----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Ieee80211Solution:
    """Solution of :func:`ieee80211_model`: the inputs, then what the model gives.

    Attributes
    ----------
    profile : PhyProfile
    n_stations, p_if, t_if_slots, load, period_s
        The inputs (the window in seconds is :attr:`t_if_s`).
    tau : float
        Attempt probability of a station per generic slot (idle slot or busy period),
        averaged over time.
    tau_active, tau_inactive : float
        The same inside active / inactive interferer windows (equal without interferer).
    p_collision : float
        Per attempt, the probability that another station transmits in the same slot
        (averaged over attempts as they occur).
    p_interference : float
        Per attempt, the probability that the data overlaps an active interferer window
        (averaged over attempts as they occur: retransmissions inside long active windows
        weigh in).
    p_fail : float
        Per attempt, the probability that it fails (collision or interference);
        ``1 - p_fail = (1 - loss_probability) / mean_attempts``.
    p_fail_by_attempt : ndarray of shape (retry_limit,)
        P(attempt k fails | the frame reached attempt k). Rises after the first attempt when
        the interferer's windows are long: failures cluster.
    a : ndarray of shape (retry_limit + 1,)
        ``a[j]`` = P(delivered after exactly j retransmissions), ``a[-1]`` = P(dropped);
        non-negative, sums to 1.
    mean_delay_s : ndarray of shape (retry_limit,)
        ``E_j``: mean MAC service time, from head-of-line to the end of the successful
        exchange, of a frame delivered after j retransmissions.
    loss_service_s : float
        Mean time the MAC spends on a frame that it finally drops.
    sigma_avg_s : float
        Mean wall-clock duration of one backoff decrement, over the decrements of a frame.
    sigma_active_s, sigma_inactive_s : float
        The same inside active / inactive windows.
    loss_probability : float
        ``a[-1]``.
    mean_attempts : float
        Mean number of transmissions per frame.
    mean_service_s : float
        Mean MAC service time over all frames (``sum_j a_j E_j + a_loss * loss_service_s``).
    utilisation : float
        ``load / period_s * mean_service_s``, the fraction of time a station holds a frame
        (>= 1 only with ``allow_overload``: the station is saturated, its queue grows).
    backlog_probability : float
        ``q``: fraction of generic slots at which a station holds a frame (``tau = q tau_b``).
    saturated : bool
        True when ``utilisation >= 1`` (stations always hold a frame).
    iterations : int
        Evaluations of the fixed-point map by the solvers.
    residual : float
        Max absolute residual of the fixed point in tau at the solution.
    version : str
        foreco version that produced the solution.
    """

    profile: PhyProfile
    n_stations: int
    p_if: float
    t_if_slots: int
    load: float
    period_s: float
    tau: float
    tau_active: float
    tau_inactive: float
    p_collision: float
    p_interference: float
    p_fail: float
    p_fail_by_attempt: np.ndarray
    a: np.ndarray
    mean_delay_s: np.ndarray
    loss_service_s: float
    sigma_avg_s: float
    sigma_active_s: float
    sigma_inactive_s: float
    loss_probability: float
    mean_attempts: float
    mean_service_s: float
    utilisation: float
    backlog_probability: float
    saturated: bool
    iterations: int
    residual: float
    version: str

    def __post_init__(self) -> None:
        r = self.profile.retry_limit
        for name, shape in (("a", (r + 1,)), ("mean_delay_s", (r,)),
                            ("p_fail_by_attempt", (r,))):
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != shape or not np.all(np.isfinite(arr)):
                raise ValueError(f"'{name}' must be a finite array of shape {shape}, "
                                 f"got shape {arr.shape}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def t_if_s(self) -> float:
        """Interferer window in seconds."""
        return self.t_if_slots * self.profile.slot_s

    @property
    def retry_limit(self) -> int:
        """Attempts per frame before it is dropped (``len(a) - 1``)."""
        return self.profile.retry_limit

    @property
    def paper_delay_s(self) -> np.ndarray:
        """The paper's formula ``E_j = T_s + j T_c + sigma_avg sum_{k<=j} (W_k - 1) / 2``.

        Returns
        -------
        ndarray of shape (retry_limit,)
        """
        p = self.profile
        half = np.array([(p.window(k) - 1) / 2 for k in range(p.retry_limit)])
        out = p.success_s + np.arange(p.retry_limit) * p.collision_s + \
            self.sigma_avg_s * np.cumsum(half)
        out.setflags(write=False)
        return out

    @property
    def mean_delivered_delay_s(self) -> float:
        """Mean service time of delivered frames, ``sum_j a_j E_j / (1 - a_loss)``."""
        delivered = 1.0 - self.loss_probability
        if delivered <= 0.0:
            return math.inf
        return float(np.dot(self.a[:-1], self.mean_delay_s) / delivered)

    def summary(self) -> str:
        """A readable multi-line table: the inputs, tau and the per-attempt probabilities,
        then a_j, E_j (ms) and P(fail | attempt j) for each number of retransmissions j, and
        the loss."""
        p = self.profile
        lines = [
            f"IEEE 802.11 DCF model: {p.name}, {self.n_stations} station(s), "
            f"{self.load / self.period_s:g} frames/s each",
            f"interferer: p_if = {self.p_if:g}, t_if = {self.t_if_slots} slots "
            f"({self.t_if_s * 1e3:.4g} ms)",
            f"T_s = {p.success_s * 1e6:.1f} us, T_c = {p.collision_s * 1e6:.1f} us, "
            f"slot = {p.slot_s * 1e6:.1f} us, retry limit {p.retry_limit}",
            "",
            f"  tau (attempt prob. per slot)  {self.tau:.6g}"
            f"   (active {self.tau_active:.4g}, inactive {self.tau_inactive:.4g})",
            f"  p_collision (per attempt)     {self.p_collision:.6f}",
            f"  p_interference (per attempt)  {self.p_interference:.6f}",
            f"  p_fail (per attempt)          {self.p_fail:.6f}",
            f"  sigma_avg                     {self.sigma_avg_s * 1e6:.3f} us",
            f"  mean attempts per frame       {self.mean_attempts:.4f}",
            f"  utilisation per station       {self.utilisation:.4f}"
            + ("   SATURATED: queues grow" if self.saturated else ""),
            "",
            "    j         a_j    E_j (ms)   P(fail | attempt j)",
        ]
        for j in range(p.retry_limit):
            lines.append(f"  {j:3d}  {self.a[j]:10.6f}  {self.mean_delay_s[j] * 1e3:10.4f}"
                         f"   {self.p_fail_by_attempt[j]:10.6f}")
        lines.append(f"  loss {self.loss_probability:10.6f}  {self.loss_service_s * 1e3:10.4f}"
                     "   (time spent on a dropped frame)")
        lines.append("")
        lines.append(f"solved in {self.iterations} evaluations, residual {self.residual:.2g}")
        return "\n".join(lines)

    to_text = summary

    def __str__(self) -> str:
        return self.summary()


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


def saturated_collision_probability(profile: "str | PhyProfile" = "802.11g",
                                    n_stations: int = 5) -> float:
    """Collision probability of the *saturated* finite-retry Bianchi model (no interferer).

    Every station always holds a frame: ``tau = sum_k p^k / sum_k p^k (W_k + 1) / 2`` over
    the stages k = 0 .. retry_limit - 1, and ``p = 1 - (1 - tau)^(n - 1)``, solved with
    :func:`scipy.optimize.brentq`. For comparison with :func:`ieee80211_model`: periodic 50 Hz
    traffic is far from saturation, and this value overstates its collisions badly.

    Parameters
    ----------
    profile : str or PhyProfile
    n_stations : int >= 1

    Returns
    -------
    float
        The per-attempt collision probability ``p`` (0 for one station).
    """
    from scipy.optimize import brentq

    prof = get_profile(profile)
    n = _check_int(n_stations, "n_stations", 1)
    if n == 1:
        return 0.0
    stages = np.arange(prof.retry_limit)
    windows = np.array([prof.window(k) for k in stages], dtype=float)

    def residual(p: float) -> float:
        tau = _backlogged_tau(p ** stages, windows)
        return 1.0 - (1.0 - tau) ** (n - 1) - p

    return float(brentq(residual, 0.0, 1.0, xtol=1e-15, rtol=1e-15, maxiter=500))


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
    return _Gap(head, tail, head_t, tail_t)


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
    """Push end-of-data phases through one gap.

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
                  loss * boundary[-1])


def _chain(prof: PhyProfile, p_if: float, grid: _Grid, envs: tuple[_Env, _Env]) -> _Chain:
    """Follow one frame's attempts on the phase grid (0 < p_if < 1).

    State between attempts: joint masses ``mu_A[v]``, ``mu_I[v]`` of "every attempt so far
    failed and the last data ended at phase bin v of a window that is active / inactive", and
    their time moments (mass times the elapsed time at the last attempt's slot boundary). An
    attempt that starts in that window inherits its state; every later window is fresh.
    """
    r, m = prof.retry_limit, grid.bins
    P, Q = p_if, 1.0 - p_if
    pc = (envs[0].p_tr, envs[1].p_tr)
    bumps = (_bumps(prof, envs[0]), _bumps(prof, envs[1]))
    idx = np.arange(m)
    offsets = [(grid.data_bins, 1.0 - grid.data_frac), (grid.data_bins + 1, grid.data_frac)]
    windows = [prof.window(k) for k in range(r)]

    out = _Chain(np.zeros(r), np.zeros(r), np.zeros(r), np.zeros(r), np.zeros((2, r)),
                 np.zeros(2), 0.0, 0.0)
    # attempt 0 starts at a uniform phase of a fresh window; its wait and stage-0 backoff run
    # in the environment of that window
    fresh_mu, fresh_nu = np.full(m, 1.0 / m), np.zeros(m)
    same = [np.zeros(m), np.zeros(m)]     # starts in the last window, which was active / not
    same_t = [np.zeros(m), np.zeros(m)]
    half0 = (windows[0] - 1) / 2
    t0 = [env.wait_s + half0 * env.sigma_s for env in envs]
    out.dec_env[:] = [P * half0, Q * half0]

    for k in range(r):
        new = [np.zeros(m), np.zeros(m)]
        new_t = [np.zeros(m), np.zeros(m)]
        succ = succ_t = interf = 0.0
        extra = t0 if k == 0 else (0.0, 0.0)
        bump = (bumps[0][k + 1], bumps[1][k + 1]) if k + 1 < r else (0.0, 0.0)

        def move(ph: np.ndarray, mass: np.ndarray, time: np.ndarray, to_a: np.ndarray,
                 fail: np.ndarray, e: int) -> None:
            """Failed mass ``mass * fail`` of attempts in environment e moves on: to an active
            last window with ``mass * to_a``, to an inactive one with the rest."""
            to_i = fail - to_a
            col = mass * (pc[e] * bump[e])     # collided attempts wait for their partners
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
            for e, share in ((0, P), (1, Q)):
                mass = fresh_mu * (w * share)
                time = (fresh_nu + fresh_mu * extra[e]) * (w * share)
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

        att = (P * fresh_mu.sum() + same[0].sum(), Q * fresh_mu.sum() + same[1].sum())
        out.reach[k] = att[0] + att[1]
        out.att_env[:, k] = att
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
        sa, fa, sa_t, fa_t = _advance(new[0], new_t[0], _gap(prof, grid, windows[k + 1],
                                                             envs[0]))
        si, fi, si_t, fi_t = _advance(new[1], new_t[1], _gap(prof, grid, windows[k + 1],
                                                             envs[1]))
        same, same_t = [sa, si], [sa_t, si_t]
        fresh_mu, fresh_nu = fa + fi, fa_t + fi_t
    return out


# -- the model ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Problem:
    prof: PhyProfile
    n: int
    p_if: float
    t_if_slots: int
    rate: float       # offered frames per second per station
    grid: _Grid

    def chain(self, envs: tuple[_Env, _Env]) -> _Chain:
        if self.p_if <= 0.0 or self.p_if >= 1.0:
            return _chain_closed(self.prof, self.p_if, envs)
        return _chain(self.prof, self.p_if, self.grid, envs)

    def served_rate(self, ch: _Chain) -> float:
        """Frames per second a station gets through: the offered rate, or 1 / E[S]."""
        return min(self.rate, 1.0 / ch.service_s(self.prof))

    def new_taus(self, ch: _Chain, envs: tuple[_Env, _Env],
                 old: tuple[float, float]) -> tuple[float, float]:
        """``tau_e = lambda N_e sigma_sys,e / P(e)``, at most ``N_e / G_e``."""
        share = (self.p_if, 1.0 - self.p_if)
        rate = self.served_rate(ch)
        out = []
        for e in (0, 1):
            attempts = float(ch.att_env[e].sum())
            if share[e] <= 0.0 or attempts <= 0.0:
                out.append(old[e])
                continue
            slots = ch.dec_env[e] + attempts
            out.append(min(rate * attempts * envs[e].sigma_sys_s / share[e], attempts / slots))
        return out[0], out[1]

    def update(self, taus: tuple[float, float]) -> tuple[tuple[float, float], _Chain,
                                                           tuple[_Env, _Env]]:
        """One application of the fixed-point map (tau_active, tau_inactive) -> new ones."""
        envs = (_env(taus[0], self.n, self.prof), _env(taus[1], self.n, self.prof))
        ch = self.chain(envs)
        return self.new_taus(ch, envs, taus), ch, envs

    def pooled(self, tau: float) -> float:
        """Residual of the one-environment equation (tau_active = tau_inactive = tau)."""
        env = _env(tau, self.n, self.prof)
        ch = self.chain((env, env))
        attempts = float(ch.reach.sum())
        slots = float(ch.dec_env.sum()) + attempts
        return min(self.served_rate(ch) * attempts * env.sigma_sys_s, attempts / slots) - tau


_MIN_ENV_SHARE = 1e-9


def _solve(pb: _Problem, tol: float, max_iter: int) -> tuple[tuple[float, float], int, float]:
    from scipy.optimize import brentq, root

    # two contention environments (interferer active / inactive) only when both carry weight:
    # below 1e-9 the minor one holds under 1e-9 of the attempts and its fixed point is
    # numerically meaningless (tau_e divides by P(e)), so it is merged into the pooled one
    two = _MIN_ENV_SHARE < pb.p_if < 1.0 - _MIN_ENV_SHARE
    tau0, info = brentq(pb.pooled, 0.0, 1.0, xtol=max(tol, 1e-10) if two else tol,
                        rtol=4 * np.finfo(float).eps, maxiter=max_iter, full_output=True,
                        disp=False)
    evals = info.function_calls
    where = (f"n_stations={pb.n}, p_if={pb.p_if:g}, t_if_slots={pb.t_if_slots}, "
             f"rate={pb.rate:g}/s")
    if not info.converged:
        raise ConvergenceError(f"802.11 model: the attempt probability did not converge in "
                               f"{max_iter} iterations ({where}); raise 'max_iter' or 'tol'")
    taus = (tau0, tau0)
    if two:  # two environments, from the pooled solution
        scale = max(tau0, 1e-15)

        def residual(x: np.ndarray) -> np.ndarray:
            t = (float(x[0]) * scale, float(x[1]) * scale)
            return (np.array(pb.update(t)[0]) - np.array(t)) / scale

        sol = root(residual, np.array([1.0, 1.0]), method="hybr",
                   options={"xtol": 1e-13, "maxfev": 20 * max_iter})
        evals += int(sol.nfev)
        taus = (float(sol.x[0]) * scale, float(sol.x[1]) * scale)
    if two:
        new = pb.update(taus)[0]
        res = max(abs(new[0] - taus[0]), abs(new[1] - taus[1]))
    else:
        res = abs(pb.pooled(tau0))
    evals += 1
    if not (res <= 10.0 * tol + 1e-10 * max(taus) and min(taus) >= 0.0):
        raise ConvergenceError(f"802.11 model: the fixed point in tau did not converge "
                               f"(residual {res:.3g} after {evals} evaluations; {where}); "
                               f"raise 'max_iter' or 'tol'")
    return taus, evals, res


def ieee80211_model(profile: "str | PhyProfile" = "802.11g", n_stations: int = 5,
                    p_if: float = 0.0, t_if_slots: int = 1, load: float = 1.0,
                    period_s: float = 0.02, *, t_if_s: float | None = None,
                    tol: float = 1e-12, max_iter: int = 200,
                    allow_overload: bool = False) -> Ieee80211Solution:
    """Solve the 802.11 DCF model with periodic traffic and an on-off interferer.

    Each of ``n_stations`` stations sends ``load`` frames per ``period_s`` (50 Hz by default)
    over basic-access DCF with the profile's windows and retry limit. An interferer that the
    stations do not sense is active in windows of ``t_if_slots`` slots, each independently with
    probability ``p_if``. An attempt fails if another station transmits in the same slot or if
    its data overlaps an active window. Equations: module docstring and
    ``docs/channel_model.md``.

    Parameters
    ----------
    profile : str or PhyProfile
        ``"802.11g"``, ``"802.11n"`` (also ``"g"``/``"n"``) or a :class:`PhyProfile`.
    n_stations : int >= 1
    p_if : float in [0, 1]
        Probability that an interferer window is active (the fraction of time it emits).
    t_if_slots : int >= 1
        Interferer window in backoff slots.
    load : float > 0
        Frames per station per period.
    period_s : float > 0
        Omega, 20 ms by default.
    t_if_s : float > 0, optional
        The window in seconds instead of ``t_if_slots`` (rounded to whole slots).
    tol : float > 0
        Absolute tolerance on tau.
    max_iter : int >= 1
        Most iterations of the scalar solver.
    allow_overload : bool
        If the offered load exceeds what a station can serve, return the saturated solution
        (``saturated=True``, stations always hold a frame) instead of raising.

    Returns
    -------
    Ieee80211Solution

    Raises
    ------
    ConfigError
        A parameter is out of range; the message names it.
    CapacityError
        The offered load exceeds what a station can serve (utilisation >= 1), unless
        ``allow_overload``.
    ConvergenceError
        The fixed point did not converge.
    """
    prof = get_profile(profile)
    n = _check_int(n_stations, "n_stations", 1)
    pif = _check_real(p_if, "p_if", probability=True)
    if t_if_s is not None:
        if t_if_slots != 1:
            raise ConfigError(f"give either 't_if_slots' or 't_if_s', not both (got "
                              f"t_if_slots={t_if_slots!r}, t_if_s={t_if_s!r})")
        seconds = _check_real(t_if_s, "t_if_s", positive=True)
        t_if_slots = max(1, round(seconds / prof.slot_s))
    slots = _check_int(t_if_slots, "t_if_slots", 1)
    ld = _check_real(load, "load", positive=True)
    period = _check_real(period_s, "period_s", positive=True)
    tol_ = _check_real(tol, "tol", positive=True)
    iters = _check_int(max_iter, "max_iter", 1)
    if not isinstance(allow_overload, bool):
        raise ConfigError(f"'allow_overload' must be a bool, got {allow_overload!r}")

    pb = _Problem(prof, n, pif, slots, ld / period, _grid(prof, slots))
    taus, evals, res = _solve(pb, tol_, iters)
    _, ch, envs = pb.update(taus)
    service = ch.service_s(prof)
    util = pb.rate * service
    if util >= 1.0 and not allow_overload:
        raise CapacityError(
            f"offered load exceeds capacity: each station offers {pb.rate:g} frames/s "
            f"(load={ld:g} per period_s={period:g}) but needs {service * 1e3:.4g} ms per frame "
            f"on average (n_stations={n}, p_if={pif:g}, t_if_slots={slots}), a utilisation of "
            f"{util:.3g} >= 1; lower them, or pass allow_overload=True for the saturated "
            f"solution")
    return _solution(pb, taus, ch, envs, evals, res, ld, period, service, util)


def _prob(x: float) -> float:
    """A probability computed in floating point, clipped to [0, 1] (rounding only)."""
    return float(min(max(x, 0.0), 1.0))


def _solution(pb: _Problem, taus: tuple[float, float], ch: _Chain, envs: tuple[_Env, _Env],
              evals: int, res: float, load: float, period: float, service: float,
              util: float) -> Ieee80211Solution:
    from foreco import __version__

    prof, r = pb.prof, pb.prof.retry_limit
    windows = np.array([prof.window(k) for k in range(r)], dtype=float)
    a = np.clip(np.concatenate([ch.success, [ch.loss]]), 0.0, None)
    a = a / a.sum()
    attempts = float(ch.reach.sum())
    dec = float(ch.dec_env.sum())
    sigmas = np.array([envs[0].sigma_s, envs[1].sigma_s])
    sigma_avg = float(np.dot(ch.dec_env, sigmas) / dec) if dec > 0 else envs[1].sigma_s
    # E_j from the chain's time moments; the paper's formula where a_j vanishes
    formula = (prof.success_s + np.arange(r) * prof.collision_s
               + sigma_avg * np.cumsum((windows - 1) / 2))
    tiny = 1e-300
    e_j = np.where(ch.success > tiny, ch.success_t / np.maximum(ch.success, tiny)
                   + prof.success_s, formula)
    last = formula[-1] - prof.success_s + prof.collision_s
    loss_service = ch.loss_t / ch.loss + prof.collision_s if ch.loss > tiny else last
    share = np.array([pb.p_if, 1.0 - pb.p_if])
    boundary_rate = float(sum(s / env.sigma_sys_s for s, env in zip(share, envs)))
    tau = pb.served_rate(ch) * attempts / boundary_rate
    p_coll = float(np.dot(ch.att_env.sum(axis=1), [envs[0].p_tr, envs[1].p_tr]) / attempts)
    by_attempt = np.where(ch.reach > tiny, 1.0 - ch.success / np.maximum(ch.reach, tiny),
                          1.0 if pb.p_if >= 1.0 else envs[1].p_tr)
    backlog = min(1.0, tau * (dec + attempts) / attempts)
    return Ieee80211Solution(
        profile=prof, n_stations=pb.n, p_if=pb.p_if, t_if_slots=pb.t_if_slots, load=load,
        period_s=period, tau=_prob(tau), tau_active=_prob(taus[0]),
        tau_inactive=_prob(taus[1]), p_collision=_prob(p_coll),
        p_interference=_prob(ch.interfered.sum() / attempts),
        p_fail=_prob(1.0 - (1.0 - a[-1]) / attempts),
        p_fail_by_attempt=np.clip(by_attempt, 0.0, 1.0), a=a, mean_delay_s=e_j,
        loss_service_s=float(loss_service), sigma_avg_s=sigma_avg,
        sigma_active_s=envs[0].sigma_s, sigma_inactive_s=envs[1].sigma_s,
        loss_probability=float(a[-1]), mean_attempts=attempts, mean_service_s=service,
        utilisation=float(util), backlog_probability=float(backlog), saturated=util >= 1.0,
        iterations=int(evals), residual=float(res), version=__version__)
