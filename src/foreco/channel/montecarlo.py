"""Event-driven slot-level Monte Carlo of IEEE 802.11 DCF with a non-802.11 interferer.

This is the *independent check* of the analytical model: it is written from
``docs/channel_model.md`` only and simulates the system described there, frame by frame.

The system, as simulated
------------------------
- ``n_stations`` stations; station i receives a frame every ``dt = period_s / load`` seconds,
  the first one at a phase uniform in ``[0, dt)``, independent across stations. Each station
  serves its FIFO head-of-line (HOL) frame.
- A frame becomes HOL when it arrives at an empty station, or when its predecessor completes
  (end of the busy period of its last exchange). It draws a counter uniform in
  ``{0, ..., W_0 - 1}`` and is *armed* at the first slot boundary at or after that instant.
- Slot boundaries: ``b, b + slot_s, b + 2 slot_s, ...`` where ``b`` is the end of the last busy
  period (``b = 0`` at the start). At a boundary, the armed stations whose counter is 0
  transmit; if none does, the slot is idle and every armed counter decrements by one at the
  next boundary. Counters freeze during busy periods.
- One transmitter: it fails by interference if its data part ``[t, t + T_data)`` overlaps an
  active interferer window, else succeeds; the medium is busy for ``T_s`` (success) or
  ``T_c`` (failure). Two or more transmitters: all collide, busy for ``T_c`` (a collision is
  counted as a collision even if the interferer is also active).
- Interferer windows ``[w L, (w + 1) L)``, ``L = t_if_slots * slot_s``, each active
  independently with probability ``p_if``; they do not freeze counters.
- A failed attempt moves the frame to stage k + 1 with a fresh counter uniform in
  ``{0, ..., W_{k+1} - 1}``; after ``retry_limit`` failed attempts it is dropped.

Idle stretches are jumped over (to the next counter expiry or the next arrival at an empty
station) instead of being stepped slot by slot. All randomness (phases, every counter of every
(frame, stage), the interferer windows) is drawn up front from the injected generator, so the
compiled kernel (numba, imported lazily) and its pure-Python fallback give the same bytes.

Measurement
-----------
Recorded frames are those that become HOL in ``[warmup_s, duration_s)`` (a contiguous block of
frames per station, so no selection by outcome); the simulation runs past ``duration_s`` until
each of them has completed (at most ``_DRAIN_S`` seconds more; ``n_censored`` counts those
that did not). The kernel counts time in integer nanoseconds (PHY times are rounded to 1 ns,
arrival times too), so the half-open overlap rule is applied exactly. Per-attempt
probabilities are over the attempts of the recorded frames. Channel-level rates
(``tau_per_slot``) use the virtual slots (idle slots and busy periods) that start in
``[warmup_s, duration_s)``.

Phases matter: they stay fixed within a run, and two stations whose frames arrive close
together collide period after period while well-spread phases never collide. One long run
estimates the behaviour *for its phase draw*; use ``replications`` (many short runs) to
estimate phase-averaged quantities, and ``standard_errors("batch")`` for their errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from foreco.channel.montecarlo_kernel import _kernel
from foreco.channel.profiles import PhyProfile, get_profile
from foreco.errors import ConfigError

__all__ = ["ATTEMPT_COLLISION", "ATTEMPT_INTERFERENCE", "ATTEMPT_SUCCESS", "DcfSimulation",
           "binomial_se", "simulate_dcf"]

#: Per-attempt outcome codes in :attr:`DcfSimulation.attempt_outcome` (-1 = no such attempt).
ATTEMPT_SUCCESS = 0
ATTEMPT_COLLISION = 1
ATTEMPT_INTERFERENCE = 2

_DRAIN_S = 1.0          # extra simulated time allowed for recorded frames to complete
_MAX_FRAMES = 20_000_000
_MAX_WINDOWS = 8_000_000_000
_WINDOW_CHUNK = 1 << 22  # interferer windows drawn per chunk (a multiple of 8)

# indices into the kernel's ``stats`` output
_S_SLOTS, _S_ARMED_SLOTS, _S_ATTEMPTS, _S_END, _S_BUSY = range(5)


# ---------------------------------------------------------------------------------------
# result
@dataclass(frozen=True, eq=False, repr=False)
class DcfSimulation:
    """Outcome of :func:`simulate_dcf`: configuration, per-frame records and estimates.

    Attributes
    ----------
    profile : PhyProfile
    n_stations, p_if, t_if_slots, load, period_s, duration_s, warmup_s, replications
        The configuration that produced this result (times are per replication).
    engine : str
        ``"numba"`` or ``"python"`` (same results, different speed).
    version : str
        foreco version.
    replication, station : ndarray of shape (n_frames,)
        Replication and station of each recorded frame.
    arrival_s, hol_s, completion_s : ndarray of shape (n_frames,)
        Arrival, becoming HOL, end of the last exchange (delivery or drop).
    attempts : ndarray of shape (n_frames,)
        Number of transmission attempts of each frame (1 .. retry_limit).
    outcome : ndarray of shape (n_frames,)
        j if delivered after j retransmissions, ``retry_limit`` if dropped.
    attempt_outcome : ndarray of shape (n_frames, retry_limit)
        Outcome of each attempt: ``ATTEMPT_SUCCESS`` (0), ``ATTEMPT_COLLISION`` (1),
        ``ATTEMPT_INTERFERENCE`` (2); -1 after the last attempt.
    service_s : ndarray of shape (n_frames,)
        HOL-to-completion time.
    queue_delay_s : ndarray of shape (n_frames,)
        Arrival-to-completion time (queueing plus service).
    backoff_s, backoff_slots : ndarray of shape (n_frames,)
        Wall-clock time spent counting down (from each arming to the transmission) and the
        number of counter decrements (sum of the drawn counters), per frame.
    n_frames, n_attempts, n_collisions, n_interference, n_censored : int
        Recorded frames, their attempts, attempts lost to collision / to interference, and
        frames that had not completed when the simulation stopped (not in the records).
    p_collision, p_interference, p_fail : float
        Per-attempt probabilities (counts / n_attempts); ``p_fail`` is their sum.
    a : ndarray of shape (retry_limit + 1,)
        Fraction of frames delivered after j retransmissions (j = 0 .. retry_limit - 1);
        last entry: dropped.
    a_counts : ndarray of shape (retry_limit + 1,)
        The counts behind ``a``.
    mean_delay_s, delay_std_s : ndarray of shape (retry_limit,)
        Mean and sample standard deviation of the HOL service time of the frames delivered
        after j retransmissions (nan without samples / with fewer than two).
    mean_hol_wait_s : float
        Mean time from becoming HOL to the first armed slot boundary (alignment to the slot
        grid, or the rest of a busy period); it is part of ``mean_delay_s``.
    mean_queue_delay_s : float
        Mean arrival-to-completion time of delivered frames.
    sigma_avg_s : float
        Mean wall-clock duration of one counter decrement seen by a station in backoff:
        total countdown time / total decrements of the recorded frames.
    n_decrements : int
    tau_per_slot : float
        Attempts per station per virtual slot: attempts starting in the window divided by
        ``n_stations * n_slots``.
    tau_backlogged : float
        Attempts per armed (backlogged) station per virtual slot.
    n_slots : int
        Virtual slots (idle backoff slots + busy periods) starting in
        ``[warmup_s, duration_s)``.
    busy_fraction : float
        Fraction of virtual slots that are busy periods.
    """

    profile: PhyProfile
    n_stations: int
    p_if: float
    t_if_slots: int
    load: float
    period_s: float
    duration_s: float
    warmup_s: float
    replications: int
    engine: str
    version: str
    replication: np.ndarray
    station: np.ndarray
    arrival_s: np.ndarray
    hol_s: np.ndarray
    completion_s: np.ndarray
    attempts: np.ndarray
    outcome: np.ndarray
    attempt_outcome: np.ndarray
    service_s: np.ndarray
    queue_delay_s: np.ndarray
    backoff_s: np.ndarray
    backoff_slots: np.ndarray
    n_frames: int
    n_attempts: int
    n_collisions: int
    n_interference: int
    n_censored: int
    p_collision: float
    p_interference: float
    p_fail: float
    a: np.ndarray
    a_counts: np.ndarray
    mean_delay_s: np.ndarray
    delay_std_s: np.ndarray
    mean_hol_wait_s: float
    mean_queue_delay_s: float
    sigma_avg_s: float
    n_decrements: int
    tau_per_slot: float
    tau_backlogged: float
    n_slots: int
    busy_fraction: float

    def __repr__(self) -> str:
        return (f"DcfSimulation({self.profile.name!r}, n_stations={self.n_stations}, "
                f"p_if={self.p_if}, t_if_slots={self.t_if_slots}, load={self.load}, "
                f"{self.replications} x {self.duration_s} s: n_frames={self.n_frames}, "
                f"p_fail={self.p_fail:.4g}, loss={self.a[-1]:.4g})")

    @property
    def loss_probability(self) -> float:
        """Fraction of frames dropped (``a[-1]``)."""
        return float(self.a[-1])

    def standard_errors(self, method: str = "binomial", n_batches: int = 20) -> dict:
        """Standard errors of the main estimates.

        Parameters
        ----------
        method : {"binomial", "batch"}
            ``"binomial"``: sqrt(p (1 - p) / N) for the probabilities (attempts or frames as
            independent trials) and std / sqrt(count) for the mean delays; it ignores every
            correlation. ``"batch"``: batch means. With ``replications >= 2`` the batches are
            groups of whole replications, so the error covers the spread over station phases
            (use this one to compare with a phase-averaged model); with one replication the
            frames are cut by HOL time into ``n_batches`` equal spans, which covers the
            correlation within the run (interferer bursts, retransmissions of one frame,
            contention) but not the phase draw, which is fixed.
        n_batches : int
            Batches for ``method="batch"`` (>= 2; at most ``replications`` when that is
            >= 2).

        Returns
        -------
        dict
            ``p_fail``, ``p_collision``, ``p_interference``, ``sigma_avg_s`` (batch only, nan
            for binomial) : float; ``a`` : ndarray of shape (retry_limit + 1,);
            ``mean_delay_s`` : ndarray of shape (retry_limit,).
        """
        if method == "binomial":
            n_att = self.n_attempts
            return {
                "p_fail": binomial_se(self.n_collisions + self.n_interference, n_att),
                "p_collision": binomial_se(self.n_collisions, n_att),
                "p_interference": binomial_se(self.n_interference, n_att),
                "a": binomial_se(self.a_counts, self.n_frames),
                "mean_delay_s": _mean_se(self.delay_std_s, self.a_counts[:-1]),
                "sigma_avg_s": float("nan"),
            }
        if method != "batch":
            raise ConfigError(f"'method' must be 'binomial' or 'batch', got {method!r}")
        if isinstance(n_batches, bool) or not isinstance(n_batches, (int, np.integer)) \
                or n_batches < 2:
            raise ConfigError(f"'n_batches' must be an int >= 2, got {n_batches!r}")
        return self._batch_errors(int(n_batches))

    def _batch_errors(self, n_batches: int) -> dict:
        if self.replications >= 2:
            n_batches = min(n_batches, self.replications)
            batch = self.replication * n_batches // self.replications
        else:
            edges = np.linspace(self.warmup_s, self.duration_s, n_batches + 1)
            batch = np.clip(np.searchsorted(edges, self.hol_s, side="right") - 1, 0,
                            n_batches - 1)
        r = self.profile.retry_limit
        stats = np.full((n_batches, 4 + (r + 1) + r), np.nan)
        for b in range(n_batches):
            sel = batch == b
            nf = int(sel.sum())
            if nf == 0:
                continue
            att = self.attempt_outcome[sel]
            n_att = int(self.attempts[sel].sum())
            coll = int((att == ATTEMPT_COLLISION).sum())
            intf = int((att == ATTEMPT_INTERFERENCE).sum())
            slots = int(self.backoff_slots[sel].sum())
            stats[b, 0] = (coll + intf) / n_att
            stats[b, 1] = coll / n_att
            stats[b, 2] = intf / n_att
            stats[b, 3] = self.backoff_s[sel].sum() / slots if slots else np.nan
            stats[b, 4:5 + r] = np.bincount(self.outcome[sel], minlength=r + 1) / nf
            out = self.outcome[sel]
            serv = self.service_s[sel]
            for j in range(r):
                if np.any(out == j):
                    stats[b, 5 + r + j] = serv[out == j].mean()
        se = np.full(stats.shape[1], np.nan)
        for c in range(stats.shape[1]):
            col = stats[:, c][~np.isnan(stats[:, c])]
            if col.size >= 2:
                se[c] = col.std(ddof=1) / np.sqrt(col.size)
        return {"p_fail": float(se[0]), "p_collision": float(se[1]),
                "p_interference": float(se[2]), "sigma_avg_s": float(se[3]),
                "a": se[4:5 + r].copy(), "mean_delay_s": se[5 + r:].copy()}


def binomial_se(count: "int | np.ndarray", total: int) -> "float | np.ndarray":
    """Binomial (CLT) standard error sqrt(p (1 - p) / total) of p = count / total.

    Parameters
    ----------
    count : int or ndarray of shape (k,)
    total : int

    Returns
    -------
    float or ndarray of shape (k,)
        nan where ``total == 0``.
    """
    c = np.asarray(count, dtype=float)
    if total <= 0:
        out = np.full(c.shape, np.nan)
    else:
        p = c / total
        out = np.sqrt(p * (1.0 - p) / total)
    return float(out) if out.ndim == 0 else out


def _mean_se(std: np.ndarray, counts: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts >= 2, std / np.sqrt(np.maximum(counts, 1)), np.nan)


# ---------------------------------------------------------------------------------------
# public entry point
def simulate_dcf(profile: "str | PhyProfile" = "802.11g", n_stations: int = 5, p_if: float = 0.0,
                 t_if_slots: int = 1, load: float = 1.0, period_s: float = 0.02,
                 duration_s: float = 10.0, rng: "np.random.Generator | None" = None,
                 warmup_s: "float | None" = None, replications: int = 1,
                 engine: str = "auto") -> DcfSimulation:
    """Monte Carlo of DCF with n stations, periodic traffic and an on-off interferer.

    Parameters
    ----------
    profile : str or PhyProfile
        PHY/MAC timing (``"802.11g"``, ``"802.11n"`` or a :class:`PhyProfile`).
    n_stations : int
        Contending stations (>= 1).
    p_if : float
        Probability that an interferer window is active, in [0, 1].
    t_if_slots : int
        Interferer window length in backoff slots (>= 1).
    load : float
        Frames per station per ``period_s`` (> 0); inter-arrival time ``period_s / load``.
    period_s : float
        Command period Omega (> 0).
    duration_s : float
        Simulated time whose HOL frames are recorded (> warmup_s).
    rng : numpy.random.Generator
        Source of all randomness (required).
    warmup_s : float, optional
        Initial span of each replication whose frames are not recorded; default two frame
        periods (``2 * period_s / load``), at most ``duration_s / 2``. The system starts
        empty, which is already its usual state at light load; raise it for heavy load.
    replications : int
        Independent runs of ``duration_s`` each (fresh phases, counters and interferer
        windows), pooled. The station phases stay fixed within a run and the collision
        probability depends strongly on them (two stations whose frames arrive close together
        collide period after period), so many short replications estimate phase-averaged
        quantities far better than one long run of the same total length.
    engine : {"auto", "numba", "python"}
        ``"auto"`` uses numba when it is installed.

    Returns
    -------
    DcfSimulation
    """
    prof = get_profile(profile)
    n = _check_int(n_stations, "n_stations", 1)
    p = _check_float(p_if, "p_if", 0.0, 1.0)
    t_if = _check_int(t_if_slots, "t_if_slots", 1)
    load_f = _check_float(load, "load", 0.0, math.inf, open_low=True)
    period = _check_float(period_s, "period_s", 0.0, math.inf, open_low=True)
    duration = _check_float(duration_s, "duration_s", 0.0, math.inf, open_low=True)
    if warmup_s is None:
        warmup = min(2.0 * period / load_f, duration / 2.0)
    else:
        warmup = _check_float(warmup_s, "warmup_s", 0.0, math.inf)
        if warmup >= duration:
            raise ConfigError(f"'warmup_s' must be < 'duration_s' ({duration!r}), "
                              f"got {warmup_s!r}")
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"'rng' must be a numpy.random.Generator, got {type(rng).__name__}")
    reps = _check_int(replications, "replications", 1)
    if engine not in ("auto", "numba", "python"):
        raise ConfigError(f"'engine' must be 'auto', 'numba' or 'python', got {engine!r}")

    stop = duration + _DRAIN_S
    dt = period / load_f
    per_station = int(math.ceil(stop / dt)) + 1
    if n * per_station > _MAX_FRAMES:
        raise ConfigError(f"{n} stations x {per_station} frames exceed {_MAX_FRAMES} frames; "
                          f"lower 'duration_s' ({duration!r}) or 'load' ({load_f!r})")
    win_s = t_if * prof.slot_s
    n_windows = int(math.floor((stop + prof.collision_s + prof.success_s) / win_s)) + 2
    if 0.0 < p < 1.0 and n_windows > _MAX_WINDOWS:
        raise ConfigError(f"{n_windows} interferer windows to draw; raise 't_if_slots' "
                          f"({t_if!r}) or lower 'duration_s' ({duration!r})")

    kernel, used = _kernel(engine)
    times = (prof.slot_s, prof.success_s, prof.collision_s, prof.data_s, t_if)
    runs = [_one_run(kernel, rng, prof, n, p, dt, warmup, duration, stop, n_windows, times)
            for _ in range(reps)]
    return _combine(runs, prof, n, p, t_if, load_f, period, duration, warmup, reps, used)


def _ns(seconds: float) -> int:
    return int(round(seconds * 1e9))


def _one_run(kernel, rng: np.random.Generator, prof: PhyProfile, n: int, p: float, dt: float,
             warmup: float, duration: float, stop: float, n_windows: int,
             times: tuple) -> dict:
    """One replication: draw its randomness (fixed order), run the kernel, keep the records."""
    slot_ns, ts_ns, tc_ns, data_ns = (_ns(x) for x in times[:4])
    win_ns = times[4] * slot_ns
    per_station = int(math.ceil(stop / dt)) + 1
    phases = rng.uniform(0.0, dt, size=n)
    k = np.arange(per_station, dtype=float)
    arr2d = phases[:, None] + k[None, :] * dt
    counts = np.sum(arr2d < stop, axis=1).astype(np.int64)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    last = first + counts
    arrivals = np.rint(np.concatenate([arr2d[i, :counts[i]] for i in range(n)]) * 1e9)
    arrivals = arrivals.astype(np.int64)
    n_total = arrivals.size
    r = prof.retry_limit
    counters = np.empty((n_total, r), dtype=np.int32)
    for stage in range(r):
        counters[:, stage] = rng.integers(0, prof.window(stage), size=n_total, dtype=np.int32)
    if p == 0.0:
        mode, bits = 0, np.zeros(1, dtype=np.uint8)
    elif p == 1.0:
        mode, bits = 1, np.zeros(1, dtype=np.uint8)
    else:
        mode, bits = 2, _draw_windows(rng, n_windows, p)

    hol, armed0, done = np.full((3, n_total), -1, dtype=np.int64)
    n_att = np.zeros(n_total, dtype=np.int32)
    delivered = np.zeros(n_total, dtype=np.bool_)
    att_out = np.full((n_total, r), -1, dtype=np.int8)
    bo_time, bo_slots = np.zeros((2, n_total), dtype=np.int64)
    stats = np.zeros(5, dtype=np.int64)
    kernel(arrivals, first, last, counters, bits, mode, win_ns, slot_ns, ts_ns, tc_ns, data_ns,
           r, _ns(warmup), _ns(duration), _ns(stop),
           hol, armed0, done, n_att, delivered, att_out, bo_time, bo_slots, stats)

    in_win = (hol >= _ns(warmup)) & (hol < _ns(duration))
    rec = in_win & (done >= 0)
    attempts = n_att[rec].astype(np.int64)
    return {
        "station": np.repeat(np.arange(n), counts)[rec], "arrival_ns": arrivals[rec],
        "hol_ns": hol[rec], "armed_ns": armed0[rec], "completion_ns": done[rec],
        "attempts": attempts,
        "outcome": np.where(delivered[rec], attempts - 1, r).astype(np.int64),
        "attempt_outcome": att_out[rec], "backoff_ns": bo_time[rec],
        "backoff_slots": bo_slots[rec],
        "n_censored": int(np.sum(in_win & (done < 0))), "stats": stats,
    }


def _combine(runs: list, prof: PhyProfile, n: int, p: float, t_if: int, load_f: float,
             period: float, duration: float, warmup: float, reps: int,
             used: str) -> DcfSimulation:
    """Pool the replications' records and compute the estimates."""
    cat = {key: np.concatenate([run[key] for run in runs])
           for key in ("station", "arrival_ns", "hol_ns", "armed_ns", "completion_ns",
                       "attempts", "outcome", "attempt_outcome", "backoff_ns", "backoff_slots")}
    replication = np.repeat(np.arange(reps), [run["outcome"].size for run in runs])
    stats = np.sum([run["stats"] for run in runs], axis=0)
    r = prof.retry_limit
    outcome = cat["outcome"]
    att = cat["attempt_outcome"]
    service = (cat["completion_ns"] - cat["hol_ns"]) * 1e-9
    qd = (cat["completion_ns"] - cat["arrival_ns"]) * 1e-9
    nf = int(outcome.size)
    n_attempts = int(cat["attempts"].sum())
    n_coll = int(np.sum(att == ATTEMPT_COLLISION))
    n_intf = int(np.sum(att == ATTEMPT_INTERFERENCE))
    a_counts = np.bincount(outcome, minlength=r + 1)
    mean_delay = np.full(r, np.nan)
    delay_std = np.full(r, np.nan)
    for j in range(r):
        sj = service[outcome == j]
        if sj.size:
            mean_delay[j] = sj.mean()
        if sj.size > 1:
            delay_std[j] = sj.std(ddof=1)
    slots_dec = int(cat["backoff_slots"].sum())
    n_slots = int(stats[_S_SLOTS])
    from foreco._version import __version__

    return DcfSimulation(
        profile=prof, n_stations=n, p_if=p, t_if_slots=t_if, load=load_f, period_s=period,
        duration_s=duration, warmup_s=warmup, replications=reps, engine=used,
        version=__version__, replication=replication, station=cat["station"],
        arrival_s=cat["arrival_ns"] * 1e-9, hol_s=cat["hol_ns"] * 1e-9,
        completion_s=cat["completion_ns"] * 1e-9,
        attempts=cat["attempts"], outcome=outcome, attempt_outcome=att, service_s=service,
        queue_delay_s=qd, backoff_s=cat["backoff_ns"] * 1e-9, backoff_slots=cat["backoff_slots"],
        n_frames=nf, n_attempts=n_attempts, n_collisions=n_coll, n_interference=n_intf,
        n_censored=int(sum(run["n_censored"] for run in runs)),
        p_collision=_ratio(n_coll, n_attempts), p_interference=_ratio(n_intf, n_attempts),
        p_fail=_ratio(n_coll + n_intf, n_attempts),
        a=a_counts / nf if nf else np.full(r + 1, np.nan), a_counts=a_counts,
        mean_delay_s=mean_delay, delay_std_s=delay_std,
        mean_hol_wait_s=float(np.mean(cat["armed_ns"] - cat["hol_ns"]) * 1e-9) if nf
        else float("nan"),
        mean_queue_delay_s=float(qd[outcome < r].mean()) if np.any(outcome < r)
        else float("nan"),
        sigma_avg_s=_ratio(float(cat["backoff_ns"].sum()) * 1e-9, slots_dec),
        n_decrements=slots_dec,
        tau_per_slot=_ratio(stats[_S_ATTEMPTS], n * n_slots),
        tau_backlogged=_ratio(stats[_S_ATTEMPTS], stats[_S_ARMED_SLOTS]),
        n_slots=n_slots, busy_fraction=_ratio(stats[_S_BUSY], n_slots),
    )


# ---------------------------------------------------------------------------------------
# helpers
def _ratio(num: float, den: float) -> float:
    return float(num) / float(den) if den else float("nan")


def _check_int(value: object, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(f"'{name}' must be an int >= {minimum}, got {value!r}")
    return int(value)


def _check_float(value: object, name: str, low: float, high: float,
                 open_low: bool = False) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigError(f"'{name}' must be a number, got {value!r}") from None
    if isinstance(value, bool) or math.isnan(v) or v < low or (open_low and v <= low) \
            or v > high or math.isinf(v):
        bounds = f"{'(' if open_low else '['}{low}, {high}{')' if math.isinf(high) else ']'}"
        raise ConfigError(f"'{name}' must be a finite number in {bounds}, got {value!r}")
    return v


def _draw_windows(rng: np.random.Generator, n_windows: int, p: float) -> np.ndarray:
    """Active flags of ``n_windows`` interferer windows, bit-packed (big-endian bit order).

    Returns
    -------
    ndarray of shape (ceil(n_windows / 8),), dtype uint8
    """
    parts = []
    for start in range(0, n_windows, _WINDOW_CHUNK):
        size = min(_WINDOW_CHUNK, n_windows - start)
        parts.append(np.packbits(rng.random(size) < p))
    return np.concatenate(parts)
