"""The calibrated default policy (label switch ``auto``): forecast while forecasting pays.

:func:`calibrate` measures, on held-out real commands, what each number k of consecutive
misses costs under each candidate policy and under Hold, and picks the policy that is never
worse than Hold at any k.

Measurement
-----------
From each validation segment, windows start every few commands (at most ``max_windows`` in
all, spread evenly over the segments by their length). A window is an isolated burst: the R
real commands before slot ``t`` are the history, and slots ``t .. t + K - 1`` are missed
(``K`` = the stop horizon in slots). For each window and k the squared joint error (rad^2,
summed over joints) of

* **Hold**: the last real command ``q[t - 1]``;
* the **stabilised chain** (the ``stabilise`` switch's forecast, anchored at the pose and
  damped to velocity radius ``r``; :mod:`foreco.recovery.stability`), fed back k times;
* every **candidate**: the chain for the first ``a`` misses, then coasting on the executed
  velocity decayed by ``f`` per slot (``Fade(coast=True)``), holding once the velocity is
  below 1 % of where it started (``hold_after``), STOPPED at the horizon. For a forecaster
  that plans its bursts (MotionMatch) the "chain" is its plan from the real window, and the
  candidates also try ``fade.spread_limit`` (the plan's own spread, largest over joints, at
  the 50th, 75th and 90th percentile of the validation plans' spreads, or none): a window
  whose plan becomes uncertain coasts from the first miss where the spread passes the limit,
  if that is before ``a``. (A VAR's spread depends on the depth alone, so for it a spread
  limit is only an earlier ``a``, which the search already tries.)

The curves are the means over windows. ``a = 0, f = 0`` is Hold itself, so a candidate that
is nowhere worse than Hold always exists. Among the candidates whose curve is at or below
Hold's at **every** k (the constraint, so no burst length makes the policy worse than Hold on
data like the validation data), the one with the lowest mean ratio to Hold over k = 1 .. K
wins (each burst depth counts alike; the ratio makes the depths comparable).

The policy also turns on the joint limits (from the robot's URDF widened to the validation
data, :meth:`JointLimits.for_data`), so the way back to the real commands after a burst obeys
them, and fade's guard with its window check at ``guard_margin`` times the data's peak
acceleration: a window that splices forecasts and real commands (bursts close together) is not
extrapolated; the arm coasts instead.

:func:`calibrate_among` calibrates several forecasters on the same validation windows
(e.g. VAR and MotionMatch) and keeps the one whose chosen curve has the lowest mean ratio to
Hold: per number of misses each one's own chain or plan, fade, hold and STOPPED, the one
model that does best over all depths.

What the measurement does not see: bursts that land close together (the history is then part
forecast), and the cost of the limited return after a burst in command space. The guard and
the limits bound both; the experiments measure them (docs/recovery.md).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from foreco.data.recording import as_segments, check_same_period
from foreco.errors import ConfigError, DataError
from foreco.forecast.base import Forecaster, check_is_fitted
from foreco.recovery.compiled import lag_sum_rows, linear_form
from foreco.recovery.limits import JointLimits
from foreco.recovery.policy import Calibration, Fade, RecoveryPolicy, Stabilise
from foreco.recovery.stability import stabilised_form, velocity_radius
from foreco.trajectory import commands_sha256

__all__ = ["calibrate", "calibrate_among", "data_hash", "error_curves"]

#: velocity radii the search tries for the stabilised chain (1.0: anchoring only)
RADII = (1.0, 0.99, 0.98, 0.95, 0.9)
#: coasting decay factors per slot (0: hold as soon as the chain stops)
FACTORS = (0.0, 0.5, 0.7, 0.8, 0.85, 0.9, 0.95)
#: how long the chain may run before coasting, in misses
AFTERS = (0, 1, 2, 3, 4, 5, 7, 10, 15, 20, 25, 30, 40, 60, 80, 100, 150)
#: percentiles of the validation plans' spreads that the search tries as ``fade.spread_limit``
SPREAD_PERCENTILES = (50.0, 75.0, 90.0)


def data_hash(segments: Any) -> str:
    """A short SHA-256 of the commands and period of ``segments`` (what a calibration saw)."""
    items = as_segments(segments, "validation")
    return commands_sha256([s.q for s in items], items[0].period_s)


def _windows(segments: list, lags: int, horizon: int, max_windows: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """History windows (N, max(R, 2), d) and the true future (N, horizon, d), evenly strided."""
    past, future, _ = _owned_windows(segments, lags, horizon, max_windows)
    return past, future


def _owned_windows(segments: list, lags: int, horizon: int, max_windows: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_windows` and, per window, the number of the segment it comes from."""
    need = max(lags, 2)
    usable = [s.q for s in segments if len(s) >= need + horizon]
    if not usable:
        longest = max(len(s) for s in segments)
        raise DataError(f"'validation' has no segment of at least {need + horizon} commands "
                        f"(R = {lags} history + {horizon} horizon); the longest has {longest}")
    total = sum(len(q) - need - horizon + 1 for q in usable)
    stride = max(1, math.ceil(total / max_windows))
    past, future, owner = [], [], []
    for number, s in enumerate(segments):
        q = s.q
        if len(q) < need + horizon:
            continue
        starts = np.arange(need, len(q) - horizon + 1, stride)
        past.append(np.stack([q[t - need:t] for t in starts]))
        future.append(np.stack([q[t:t + horizon] for t in starts]))
        owner.append(np.full(len(starts), number))
    return np.concatenate(past), np.concatenate(future), np.concatenate(owner)


def _chain(forecaster: Forecaster, form: tuple | None, past: np.ndarray, horizon: int,
           grow: "_Growth | None" = None) -> np.ndarray:
    """The fed-back forecasts (N, horizon, d) from each window (no real command arrives);
    a planning forecaster's plans (see :func:`_plans`)."""
    lags = forecaster.history_length
    if forecaster.plans:
        return _plans(forecaster, past, horizon, grow)[0]
    window = past[:, -lags:].copy()
    out = np.empty((len(past), horizon, past.shape[2]))
    for k in range(horizon):
        if form is not None:
            p = lag_sum_rows(window, *form)
        else:   # anchored by forecasting twice, as the stream does without a linear form
            from foreco.recovery.core import _batch_predictor
            predict = _batch_predictor(forecaster)
            rest = np.repeat(window[:, -1:], lags, axis=1)
            p = window[:, -1] + (np.asarray(predict(window)) - np.asarray(predict(rest)))
        out[:, k] = p
        window = np.concatenate([window[:, 1:], p[:, None]], axis=1)
    return out


class _Growth:
    """The validation segments and each window's segment number, for ``grow``: a window of
    segment i is planned by the forecaster extended with segments 0 .. i - 1 (its index grows
    as a deployed agent's does, episode by episode)."""

    def __init__(self, segments: list, owner: np.ndarray) -> None:
        self.segments, self.owner = segments, owner

    def models(self, forecaster: Forecaster) -> list[Forecaster]:
        """Per window, the model that plans it (one copy per segment, extended in order)."""
        import copy

        model, per_segment = copy.deepcopy(forecaster), []
        for segment in self.segments:
            per_segment.append(model)
            model = copy.deepcopy(model).extend(segment.q)
        return [per_segment[i] for i in self.owner]


def _plans(forecaster: Forecaster, past: np.ndarray, horizon: int,
           grow: _Growth | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Plans (N, horizon, d) of a planning forecaster from each window, and their spreads
    (N, horizon, d), None if it reports none; remembered for the last call (the search asks
    for the same windows once per radius)."""
    key = (id(forecaster), past.shape, horizon, hash(past.tobytes()), grow is not None)
    if _PLAN_MEMO.get("key") != key:
        lags = forecaster.history_length
        models = [forecaster] * len(past) if grow is None else grow.models(forecaster)
        made = [m._plan(np.ascontiguousarray(w[-lags:]), horizon) for m, w in zip(models, past)]
        plans = np.stack([m[0] for m in made])
        spreads = None if made[0][1] is None else np.stack([m[1] for m in made])
        _PLAN_MEMO.clear()
        _PLAN_MEMO.update(key=key, value=(plans, spreads))
    return _PLAN_MEMO["value"]


_PLAN_MEMO: dict = {}


def _spread_limits(forecaster: Forecaster, past: np.ndarray, horizon: int,
                   grow: _Growth | None = None
                   ) -> tuple[tuple[float | None, ...], np.ndarray | None]:
    """The ``fade.spread_limit`` values the search tries, and the plans' largest spread over
    joints (N, horizon); (None,) and None for a forecaster without a plan spread."""
    if not forecaster.plans:
        return (None,), None
    spreads = _plans(forecaster, past, horizon, grow)[1]
    if spreads is None:
        return (None,), None
    widest = np.max(spreads, axis=2)
    limits = sorted({float(np.percentile(widest, p)) for p in SPREAD_PERCENTILES} - {0.0})
    return (None, *limits), widest


def _spread_afters(widest: np.ndarray | None, limit: float | None, after: int) -> np.ndarray | int:
    """Per window, misses before fade starts: ``after``, or the first miss whose spread is
    above ``limit`` if earlier (the stream's rule, decided at the burst's start)."""
    if limit is None or widest is None:
        return after
    wide = widest > limit
    first = np.where(wide.any(axis=1), np.argmax(wide, axis=1), widest.shape[1])
    return np.minimum(after, first)


def _squared(x: np.ndarray, future: np.ndarray) -> np.ndarray:
    """Mean over windows of the squared joint error per k: (horizon,)."""
    return np.mean(np.sum((x - future) ** 2, axis=2), axis=0)


def _hold_after(after: int, factor: float, stop_after: int) -> int:
    """Coast until the velocity is below 1 % of the coasting start (``factor`` per slot)."""
    if factor <= 0.0:
        return after
    return min(stop_after, after + math.ceil(math.log(0.01) / math.log(factor)))


def _candidate(chain: np.ndarray, past: np.ndarray, after: np.ndarray | int, factor: float,
               hold_after: int) -> np.ndarray:
    """Executed positions (N, horizon, d) of chain-for-``after``-then-coast-then-hold
    (``after`` one number, or one per window)."""
    n, horizon, d = chain.shape
    after = np.broadcast_to(np.asarray(after), (n,))[:, None]
    x = np.empty_like(chain)
    prev2, prev1 = past[:, -2], past[:, -1]
    for k in range(horizon):
        burst = k + 1
        if burst > hold_after:
            x[:, k] = prev1
        else:
            coast = prev1 + factor * (prev1 - prev2)
            x[:, k] = np.where(burst <= after, chain[:, k], coast)
        prev2, prev1 = prev1, x[:, k]
    return x


def error_curves(forecaster: Forecaster, validation: Any, period_s: float | None = None, *,
                 horizon_s: float = 1.0, max_radius: float = 1.0, max_windows: int = 2000
                 ) -> dict[str, np.ndarray]:
    """Mean squared joint error after k = 1 .. K consecutive misses, of Hold and of the
    stabilised chain (rad^2, summed over joints); for plots and checks."""
    segments, period, horizon = _setup(forecaster, validation, period_s, horizon_s)
    past, future = _windows(segments, forecaster.history_length, horizon, max_windows)
    form = _stable_form(forecaster, max_radius)
    return {"k": np.arange(1, horizon + 1),
            "hold": _squared(np.repeat(past[:, -1:], horizon, axis=1), future),
            "chain": _squared(_chain(forecaster, form, past, horizon), future)}


def _setup(forecaster: Forecaster, validation: Any, period_s: float | None,
           horizon_s: float) -> tuple[list, float, int]:
    check_is_fitted(forecaster)
    segments = as_segments(validation, "validation")
    period = check_same_period(segments, "validation")
    if period_s is not None and not math.isclose(float(period_s), period, rel_tol=1e-9):
        raise DataError(f"'period_s' is {period_s} s but the validation data's period is "
                        f"{period} s")
    if segments[0].n_joints != forecaster.n_features_:
        raise DataError(f"'validation' has {segments[0].n_joints} joints but the forecaster "
                        f"was fitted on {forecaster.n_features_}")
    if isinstance(horizon_s, bool) or not (math.isfinite(float(horizon_s))
                                           and float(horizon_s) > 0):
        raise ConfigError(f"'horizon_s' must be a finite number > 0, got {horizon_s!r}")
    horizon = max(1, round(float(horizon_s) / period))
    return segments, period, horizon


def _stable_form(forecaster: Forecaster, max_radius: float) -> tuple | None:
    if forecaster.online:
        return None
    form = linear_form(forecaster)
    if form is None:
        return None
    weights, intercept = stabilised_form(*form, forecaster.history_length, max_radius)
    return weights, intercept


def calibrate(forecaster: Forecaster, validation: Any, period_s: float | None = None, *,
              robot: Any = "niryo_one", limits: JointLimits | None = None,
              horizon_s: float = 1.0, guard_margin: float = 2.0, limit_margin: float = 1.25,
              max_windows: int = 2000, grow: bool = False) -> RecoveryPolicy:
    """The ``auto`` policy of ``forecaster`` for data like ``validation``.

    Parameters
    ----------
    forecaster : Forecaster
        Fitted model.
    validation : Trajectory or list of Trajectory
        Held-out real commands (not the training data), in the robot's joints.
    period_s : float, optional
        Omega; must match the validation data's own period (checked).
    robot : str, os.PathLike or Robot
        Whose URDF limits the policy's limits start from (:meth:`JointLimits.for_data`).
    limits : JointLimits, optional
        Use these limits instead.
    horizon_s : float
        After this long without a real command the arm is STOPPED (``fade.stop_after``).
    guard_margin : float
        Fade's guard fires at this multiple of the data's peak joint acceleration.
    limit_margin : float
        Margin of :meth:`JointLimits.for_data`.
    max_windows : int
        At most this many validation windows are measured.
    grow : bool
        For a forecaster whose index grows (one with ``extend``: MotionMatch), measure it as
        it will be deployed: a window of validation segment i is planned with segments
        0 .. i - 1 added to its index (segments in their recorded order). False: the index
        stays the fit's.

    Returns
    -------
    RecoveryPolicy
        Fade (coast, window guard), limits and stabilise on, with :class:`Calibration` holding
        the curves, the data's hash and what was chosen; its label is ``"auto"``.
    """
    segments, period, horizon = _setup(forecaster, validation, period_s, horizon_s)
    past, future, owner = _owned_windows(segments, forecaster.history_length, horizon,
                                         max_windows)
    growth = None
    if grow:
        if not (forecaster.plans and callable(getattr(forecaster, "extend", None))):
            raise ConfigError(f"'grow' is True but {type(forecaster).__name__} has no growing "
                              f"index (a planning forecaster with extend(), e.g. MotionMatch)")
        growth = _Growth(segments, owner)
    hold = _squared(np.repeat(past[:, -1:], horizon, axis=1), future)
    scale = np.where(hold > 0, hold, np.inf)       # a depth where Hold is exact counts 0
    # score, radius, after, factor, spread limit, chain curve, chosen curve
    best = (math.inf, 1.0, 0, 0.0, None, hold, hold)
    radii = RADII if _stable_form(forecaster, 1.0) is not None else (1.0,)
    spread_limits, widest = _spread_limits(forecaster, past, horizon, growth)
    for radius in radii:
        chain = _chain(forecaster, _stable_form(forecaster, radius), past, horizon, growth)
        chain_curve = _squared(chain, future)
        for after in (a for a in AFTERS if a <= horizon):
            for factor in FACTORS:
                for limit in spread_limits:
                    starts = _spread_afters(widest, limit, after)
                    curve = _squared(_candidate(chain, past, starts, factor,
                                                _hold_after(after, factor, horizon)), future)
                    if np.any(curve > hold * (1.0 + 1e-12)):
                        continue                    # worse than Hold at some depth
                    score = float(np.mean(np.where(np.isfinite(scale), curve / scale, 0.0)))
                    if score < best[0] - 1e-12:
                        best = (score, radius, after, factor, limit, chain_curve, curve)
    score, radius, after, factor, spread_limit, chain_curve, chosen = best
    if limits is None:
        limits = JointLimits.for_data(robot, segments, limit_margin)
    accel = _peak_acceleration(segments)
    fade = Fade(after=after, factor=factor, hold_after=_hold_after(after, factor, horizon),
                stop_after=horizon, guard_acceleration=max(guard_margin * accel, 1e-6),
                guard_velocity=float(max(limits.velocity)), coast=True, guard_window=True,
                spread_limit=spread_limit)
    form = _stable_form(forecaster, radius)
    vradius = None if form is None else velocity_radius(form[0], forecaster.history_length)
    calibration = Calibration(
        period_s=period, data_hash=data_hash(segments), windows=len(past),
        chain=tuple(chain_curve.tolist()), hold=tuple(hold.tolist()),
        chosen=tuple(chosen.tolist()), max_radius=radius, velocity_radius=vradius,
        score=score,
        note=(f"{len(past)} windows from {len(segments)} segment(s)"
              + (", index grown segment by segment" if grow else "") + "; "
              f"{'plan' if forecaster.plans else 'chain'} for {after} miss(es)"
              + ("" if spread_limit is None else
                 f" (fewer where its spread passes {spread_limit:.3g})")
              + f", then coast x{factor}, hold after {fade.hold_after}, stop after "
              f"{horizon}; mean error ratio to Hold {score:.3f}"))
    return RecoveryPolicy(fade=fade, limits=limits, stabilise=Stabilise(radius),
                          calibration=calibration)


def calibrate_among(forecasters: Any, validation: Any, period_s: float | None = None,
                    **options: Any) -> tuple[str, RecoveryPolicy]:
    """Calibrate each of ``forecasters`` (a mapping of name to fitted model) on the same
    ``validation`` data (:func:`calibrate`'s ``options``) and return the name and policy of
    the one with the lowest mean error ratio to Hold (the first on a tie)."""
    if not hasattr(forecasters, "items") or not forecasters:
        raise ConfigError(f"'forecasters' must be a non-empty mapping of name to fitted "
                          f"forecaster, got {forecasters!r}")
    best: tuple[str, RecoveryPolicy] | None = None
    for name, forecaster in forecasters.items():
        policy = calibrate(forecaster, validation, period_s, **options)
        if best is None or policy.calibration.score < best[1].calibration.score - 1e-12:
            best = (name, policy)
    return best


def _peak_acceleration(segments: list) -> float:
    """The largest joint acceleration of the data (rad/s^2, inside each segment)."""
    peak = 0.0
    for s in segments:
        if len(s) >= 3:
            peak = max(peak, float(np.max(np.abs(np.diff(s.q, 2, axis=0)))) / s.period_s ** 2)
    return peak
