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

import dataclasses
import math
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np

from foreco.channel.ieee80211_chain import (_Chain, _Env, _Grid, _backlogged_tau,
                                           _burst_ramp, _chain, _chain_closed, _env, _grid)
from foreco.channel.profiles import PhyProfile, get_profile
from foreco.errors import ConfigError, ForecoError

__all__ = [
    "MAX_UTILISATION",
    "CapacityError",
    "ConvergenceError",
    "Ieee80211Solution",
    "ieee80211_model",
    "saturated_collision_probability",
]


#: how a backoff that outlasts its interferer window is timed in the windows after it
CROSSINGS = ("decrements", "time")
#: the defaults' revision, in every sweep's config hash: 1 = before issue 15 (time crossing,
#: no burst ramp, no signal extension); 2 = decrements crossing, burst ramp, the 2.4 GHz
#: signal extension (docs/channel_model.md)
MODEL_REVISION = 2


class ConvergenceError(ForecoError, RuntimeError):
    """The fixed point of the 802.11 model did not converge; the message gives the numbers."""


class CapacityError(ConfigError):
    """The offered load is beyond what the model describes: utilisation above
    :data:`MAX_UTILISATION` (queues grow; the model no longer holds), or >= 1."""


#: Utilisation (``lambda E[S]``) above which the model is refused without ``allow_overload``.
#: Measured against ns-3 (forced backoff, docs/channel_model.md, "Model, Monte Carlo and
#: ns-3"): at 0.41 (5 stations, p_if 0.9, 1 ms) loss, P(delay > 20 ms) and p99 are within
#: 0.85 to 0.95 of ns-3; at 0.63 (15 stations) the p99 is 0.47 of ns-3's and the mean delay
#: 0.55 (ns-3's queues couple successive frames, which the model leaves out; its a_0 is 0.147
#: against the model's 0.091). Not measured in between: 0.5 is the midpoint.
MAX_UTILISATION = 0.5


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
    crossing, burst_ramp : str, bool
        The model options it was solved with (:func:`ieee80211_model`); both at their
        defaults: :data:`MODEL_REVISION`.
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
    crossing: str = "decrements"
    burst_ramp: bool = True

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
            f"model: {self.crossing} crossing, burst ramp {'on' if self.burst_ramp else 'off'}"
            f"{f' (revision {MODEL_REVISION})' if self.crossing == 'decrements' and self.burst_ramp else ''}"
            f", foreco {self.version}",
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


# -- saturation (no interferer) ------------------------------------------------------------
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


# -- the model ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Problem:
    prof: PhyProfile
    n: int
    p_if: float
    t_if_slots: int
    rate: float       # offered frames per second per station
    grid: _Grid
    ramp: "tuple[float, ...] | None" = None   # per-stage active-burst rate (_burst_ramp)
    crossing: str = "decrements"   # how a backoff crosses into fresh windows (_chain)
    burst_ramp: bool = True        # as asked (the ramp itself is ``ramp``, once computed)

    def chain(self, envs: tuple[_Env, _Env]) -> _Chain:
        if self.p_if <= 0.0 or self.p_if >= 1.0:
            return _chain_closed(self.prof, self.p_if, envs)
        active = None
        if self.ramp is not None:
            active = [_env(envs[0].tau * x, self.n, self.prof) for x in self.ramp]
        return _chain(self.prof, self.p_if, self.grid, envs, active, self.crossing)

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
                    allow_overload: bool = False,
                    burst_ramp: bool = True, crossing: str = "decrements") -> Ieee80211Solution:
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
    burst_ramp : bool
        Let a frame's later backoff stages inside an active burst see the others' retries
        pile up (the rate at the burst age where that stage runs, not the burst average;
        docs/channel_model.md, "The others' retries pile up in a burst"). True (default):
        the loss with 10 ms windows within 10 % of the Monte Carlo; it is too strong for 1 ms
        windows (13 to 23 % too few losses at p_if 0.5). ``False`` gives the plain mean field.
    crossing : {"decrements", "time"}
        How a backoff that outlasts its interferer window is followed into the next windows:
        counted in decrements, each window at its own decrement duration (default), or timed
        at the start window's (revision 1; docs/channel_model.md, "The interferer, followed
        across retransmissions").

    Returns
    -------
    Ieee80211Solution

    Raises
    ------
    ConfigError
        A parameter is out of range; the message names it.
    CapacityError
        The utilisation exceeds :data:`MAX_UTILISATION` (0.5, where the model stops
        holding against ns-3) or 1 (the station cannot keep up), unless ``allow_overload``.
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
    if not isinstance(burst_ramp, bool):
        raise ConfigError(f"'burst_ramp' must be a bool, got {burst_ramp!r}")

    if crossing not in CROSSINGS:
        raise ConfigError(f"'crossing' must be one of {CROSSINGS}, got {crossing!r}")
    pb = _Problem(prof, n, pif, slots, ld / period, _grid(prof, slots), crossing=crossing,
                  burst_ramp=burst_ramp)
    taus, evals, res = _solve(pb, tol_, iters)
    if burst_ramp and 0.0 < pif < 1.0:
        # the ramp from the mean-field solution, then the fixed point again with it
        _, ch0, envs0 = pb.update(taus)
        rho = _burst_ramp(prof, pif, slots * prof.slot_s, envs0[0], ch0.att_env[0])
        pb = dataclasses.replace(pb, ramp=tuple(float(x) for x in rho))
        taus, more, res = _solve(pb, tol_, iters)
        evals += more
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
    if util > MAX_UTILISATION and not allow_overload:
        raise CapacityError(
            f"utilisation {util:.3g} is above {MAX_UTILISATION:g}, where the model stops "
            f"holding (measured against ns-3: queues couple successive frames; at 0.63 the "
            f"model's p99 delay is half of ns-3's; docs/channel_model.md, 'Near capacity'): "
            f"each station offers {pb.rate:g} "
            f"frames/s and needs {service * 1e3:.4g} ms per frame (n_stations={n}, "
            f"p_if={pif:g}, t_if_slots={slots}); lower them, or pass allow_overload=True "
            f"to get the model's numbers anyway")
    return _solution(pb, taus, ch, envs, evals, res, ld, period, service, util)


def _prob(x: float) -> float:
    """A probability computed in floating point, clipped to [0, 1] (rounding only)."""
    return float(min(max(x, 0.0), 1.0))


def _solution(pb: _Problem, taus: tuple[float, float], ch: _Chain, envs: tuple[_Env, _Env],
              evals: int, res: float, load: float, period: float, service: float,
              util: float) -> Ieee80211Solution:
    from foreco._version import __version__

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
    p_coll = float(ch.collided.sum() / attempts)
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
        iterations=int(evals), residual=float(res), version=__version__,
        crossing=pb.crossing, burst_ramp=pb.burst_ramp)
