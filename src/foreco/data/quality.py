"""The paper's "check quality" step: size, gaps, duplicates, limits, envelope and VAR lag order.

:func:`check_quality` summarises a recording (one trajectory or a list of segments) before it
is used for training: how many commands at which period, its motion time and its span, the
gaps between segments, exact duplicate consecutive commands, values outside the joint limits,
the operator's own velocity and acceleration envelope (:func:`motion_envelope`) and where
configured limits would clamp it (:func:`clamp_warnings`), the VAR lag order R selected by AIC
and BIC over ``R = 1 .. max_lags`` and the stability of the VAR fitted at that order.

The envelope (:mod:`foreco.data.envelope`, re-exported here) uses finite differences
**inside each segment** at its own period, never across the join of two segments.

The lag order is chosen on the **pooled** lagged rows of every segment longer than
``max_lags`` (one common sample; lags never reach across a join), and the report says how many
segments that is.

The information criteria follow statsmodels' ``VAR(y).select_order(maxlags)`` exactly: every
order is fitted on the same sample (the first ``max_lags`` rows of each segment serve only as
history), ``Sigma = SSE / n`` (maximum likelihood), ``k = p * d**2 + d`` free parameters
(intercept included) and

* ``AIC  = log det Sigma + 2 k / n``
* ``BIC  = log det Sigma + log(n) k / n``
* ``HQIC = log det Sigma + 2 log(log(n)) k / n``.

statsmodels also evaluates ``p = 0``; here the orders start at 1 because a VAR(0) cannot
forecast. All orders come from one pass over the data: the lagged design of the largest order
augmented with the targets, ``[Z | Y]``, is reduced block by block to its triangular QR factor
``R``; the residual cross-product of order ``p`` is then ``R[k:, K:].T @ R[k:, K:]`` with
``k = 1 + p d`` (a sum of squares, so no cancellation on nearly collinear smooth data) and the
coefficients a triangular solve on ``R[:k, :k]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from foreco.data._show import show
from foreco.data.envelope import MotionEnvelope, _per_joint, clamp_warnings, motion_envelope
from foreco.data.recording import as_segments, recording_summary
from foreco.data.synthetic import NIRYO_ONE_JOINT_NAMES, NIRYO_ONE_LIMITS
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError, DataError

__all__ = ["MotionEnvelope", "QualityReport", "check_quality", "clamp_warnings",
           "motion_envelope", "select_var_order"]

_BLOCK_ROWS = 16_384


@dataclass(frozen=True)
class QualityReport:
    """Result of :func:`check_quality`.

    Attributes
    ----------
    n_commands : int
        Commands over all segments.
    n_segments : int
    period_s : float
    duration_s : float
        Motion time: ``n_commands * period_s`` (gaps between segments excluded; gaps a loader
        interpolated over are inside the commands).
    n_gaps : int
        Gaps between segments (``metadata["gap_before_s"]``) plus gaps inside a segment that
        its loader recorded (``metadata["gaps"]``, e.g. :func:`foreco.data.load_csv` bridging
        a pause by interpolation). A stream without recorded gaps has none.
    longest_gap_s, total_gap_s : float
    n_duplicates : int
        Commands identical (all joints) to the previous command of the same segment.
    duplicate_fraction : float
        ``n_duplicates / n_commands``.
    longest_duplicate_run : int
        Most consecutive duplicates (a pause of that many periods after a move).
    joint_names : tuple of str
    out_of_limits : tuple of int or None
        Values outside ``[lower, upper]`` per joint; None when no limits were known.
    max_lags : int
    lags : tuple of int
        ``1 .. max_lags``.
    aic, bic, hqic : tuple of float
        Criteria per lag order (same length as ``lags``).
    selected_aic, selected_bic : int
        Lag orders minimising AIC and BIC.
    var_joints : tuple of str
        Joints used for the VAR (joints that never move are left out).
    spectral_radius_aic, spectral_radius_bic : float
        Largest companion-matrix eigenvalue modulus of the VAR at the selected order.
    notes : tuple of str
        Anything skipped or suspicious.
    span_s : float or None
        First command to the end of the last, pauses between segments included (from the
        segments' ``start_time_s``; equal to ``duration_s`` when they have none).
    shortest_segment, longest_segment : int
        Commands in the shortest and the longest segment.
    envelope : MotionEnvelope or None
        The operator's own position range, velocity and acceleration per joint.
    limits_source : str
        Where the position limits came from (given, the Niryo One default, none).
    limit_warnings : tuple of str
        Where the limits would clamp the recording (:func:`clamp_warnings`).
    var_sample : str
        Which segments the lag order was chosen on.
    source : str
        The recording's source (file or folder), when its metadata say.
    """

    n_commands: int
    n_segments: int
    period_s: float
    duration_s: float
    n_gaps: int
    longest_gap_s: float
    total_gap_s: float
    n_duplicates: int
    duplicate_fraction: float
    longest_duplicate_run: int
    joint_names: tuple[str, ...]
    out_of_limits: tuple[int, ...] | None
    max_lags: int
    lags: tuple[int, ...] = ()
    aic: tuple[float, ...] = ()
    bic: tuple[float, ...] = ()
    hqic: tuple[float, ...] = ()
    selected_aic: int | None = None
    selected_bic: int | None = None
    var_joints: tuple[str, ...] = ()
    spectral_radius_aic: float | None = None
    spectral_radius_bic: float | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)
    span_s: float | None = None
    shortest_segment: int = 0
    longest_segment: int = 0
    envelope: MotionEnvelope | None = None
    limits_source: str = ""
    limit_warnings: tuple[str, ...] = ()
    var_sample: str = ""
    source: str = ""

    @property
    def stable(self) -> bool | None:
        """Whether the VAR at the AIC-selected order is stable (spectral radius < 1)."""
        return None if self.spectral_radius_aic is None else bool(self.spectral_radius_aic < 1.0)

    @property
    def within_limits(self) -> bool | None:
        """Whether every value lies inside the joint limits (None when limits are unknown)."""
        return None if self.out_of_limits is None else not any(self.out_of_limits)

    def to_text(self) -> str:
        """A readable multi-line report."""
        span = self.duration_s if self.span_s is None else self.span_s
        lines = ["Recording quality"]
        if self.source:
            lines.append(f"  source           {self.source}")
        lines += [
            f"  commands         {self.n_commands} in {self.n_segments} segment(s), "
            f"period {self.period_s * 1e3:.3g} ms",
            f"  time             motion {self.duration_s:.1f} s (commands x period), span "
            f"{span:.1f} s (first command to last, pauses included)",
        ]
        if self.n_segments > 1:
            lines.append(f"  segments         shortest {self.shortest_segment}, longest "
                         f"{self.longest_segment} commands")
        lines += [
            f"  gaps             {self.n_gaps}"
            + (f" (longest {self.longest_gap_s:.3g} s, total {self.total_gap_s:.3g} s)"
               if self.n_gaps else "")
            + (" (the joins between episodes, one period apart: not pauses)"
               if self.n_segments > 1 and self.n_gaps
               and self.longest_gap_s <= 1.5 * self.period_s else ""),
            f"  duplicates       {self.n_duplicates} ({100 * self.duplicate_fraction:.1f} %), "
            f"longest run {self.longest_duplicate_run} ({self.longest_duplicate_run * self.period_s:.3g} s)",
        ]
        lines += self._limit_lines()
        lines += self._var_lines()
        lines.extend(f"  note: {note}" for note in self.notes)
        return "\n".join(lines)

    def _limit_lines(self) -> list[str]:
        lines = []
        if self.out_of_limits is None:
            lines.append("  joint limits     not checked (no limits given)")
        else:
            bad = [f"{n}: {c}" for n, c in zip(self.joint_names, self.out_of_limits) if c]
            lines.append("  joint limits     " + ("all values inside" if not bad
                                                   else "outside in " + ", ".join(bad))
                         + (f" ({self.limits_source})" if self.limits_source else ""))
        if self.envelope is not None:
            lines.append(self.envelope.to_text())
        lines.extend(f"  warning: {w}" for w in self.limit_warnings)
        return lines

    def _var_lines(self) -> list[str]:
        if not self.lags:
            return ["  VAR lag order    not computed"]
        lines = [f"  VAR lag order    AIC -> R = {self.selected_aic}, BIC -> R = "
                 f"{self.selected_bic} (R = 1..{self.max_lags}, joints "
                 f"{', '.join(self.var_joints)})"]
        if self.var_sample:
            lines.append(f"  VAR sample       {self.var_sample}")
        for name, radius in (("AIC", self.spectral_radius_aic), ("BIC", self.spectral_radius_bic)):
            verdict = "stable" if radius < 1.0 else "NOT stable"
            lines.append(f"  VAR stability    at {name} order: max |eigenvalue| = "
                         f"{radius:.6f} ({verdict})")
        lines.append("     R          AIC          BIC")
        for lag, a, b in zip(self.lags, self.aic, self.bic):
            marks = ("*" if lag == self.selected_aic else " ") + ("*" if lag == self.selected_bic else " ")
            lines.append(f"  {lag:4d} {a:12.4f} {b:12.4f} {marks}")
        return lines

    def __str__(self) -> str:
        return self.to_text()


# -- lag-order selection --------------------------------------------------------------------
def _augmented_rows(y: np.ndarray, max_lags: int, start: int, stop: int) -> np.ndarray:
    """Rows ``t in [start, stop)`` of ``[1, y_{t-1}, ..., y_{t-M}, y_t]``, shape (stop-start, 1+M d+d)."""
    d = y.shape[1]
    windows = sliding_window_view(y[start - max_lags:stop], max_lags + 1, axis=0)  # (n, d, M+1)
    lagged = windows[:, :, max_lags - 1::-1].transpose(0, 2, 1).reshape(-1, max_lags * d)
    return np.hstack([np.ones((stop - start, 1)), lagged, y[start:stop]])


def _triangular_factor(segments: Sequence[np.ndarray], max_lags: int) -> tuple[np.ndarray, int]:
    """R factor of the stacked augmented design of all segments, and the number of rows n."""
    width = 1 + (max_lags + 1) * segments[0].shape[1]
    factor = np.zeros((0, width))
    n = 0
    for y in segments:
        for start in range(max_lags, y.shape[0], _BLOCK_ROWS):
            stop = min(start + _BLOCK_ROWS, y.shape[0])
            block = np.vstack([factor, _augmented_rows(y, max_lags, start, stop)])
            factor = np.linalg.qr(block, mode="r")
            n += stop - start
    if factor.shape[0] < width:
        factor = np.vstack([factor, np.zeros((width - factor.shape[0], width))])
    return factor, n


def select_var_order(segments: Sequence[np.ndarray], max_lags: int
                     ) -> tuple[dict[str, np.ndarray], np.ndarray, int]:
    """Information criteria of VAR(1..max_lags) on a common sample.

    Parameters
    ----------
    segments : sequence of ndarray of shape (T_i, d)
        Contiguous pieces; lags never reach across pieces. Pieces with ``T_i <= max_lags`` are
        ignored.
    max_lags : int
        Largest order M.

    Returns
    -------
    criteria : dict of str to ndarray of shape (M,)
        ``"aic"``, ``"bic"``, ``"hqic"`` for ``p = 1 .. M``.
    factor : ndarray of shape (1 + (M+1) d, 1 + (M+1) d)
        Triangular factor of ``[Z | Y]`` (see :func:`var_from_factor`).
    n : int
        Rows in the common sample.
    """
    usable = [s for s in segments if s.shape[0] > max_lags]
    if not usable:
        raise DataError(f"no segment is longer than 'max_lags' = {max_lags} commands")
    d = usable[0].shape[1]
    factor, n = _triangular_factor(usable, max_lags)
    big_k = 1 + max_lags * d
    if n <= big_k:
        raise DataError(f"VAR({max_lags}) on {d} joints needs more than {big_k + max_lags} "
                        f"commands per segment in total, got {n + max_lags * len(usable)}")
    criteria = {name: np.empty(max_lags) for name in ("aic", "bic", "hqic")}
    for p in range(1, max_lags + 1):
        tail = factor[1 + p * d:, big_k:]
        sigma = tail.T @ tail / n
        sign, logdet = np.linalg.slogdet(sigma)
        logdet = logdet if sign > 0 else -np.inf
        free = p * d * d + d
        criteria["aic"][p - 1] = logdet + 2.0 * free / n
        criteria["bic"][p - 1] = logdet + np.log(n) * free / n
        criteria["hqic"][p - 1] = logdet + 2.0 * np.log(np.log(n)) * free / n
    return criteria, factor, n


def var_from_factor(factor: np.ndarray, lags: int, d: int, max_lags: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """VAR(lags) coefficients on the common sample from the factor of :func:`select_var_order`.

    Returns
    -------
    coef : ndarray of shape (lags, d, d)
    intercept : ndarray of shape (d,)
    """
    from scipy import linalg

    k = 1 + lags * d
    big_k = 1 + max_lags * d
    params = linalg.solve_triangular(factor[:k, :k], factor[:k, big_k:], check_finite=False)
    return params[1:].reshape(lags, d, d).transpose(0, 2, 1).copy(), params[0].copy()


# -- the check ------------------------------------------------------------------------------
def _limits(lower: Any, upper: Any, names: Sequence[str]
            ) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
    """Position limits and where they come from: given, the Niryo One's by name, or none."""
    d = len(names)
    if lower is None and upper is None:
        if tuple(names) == NIRYO_ONE_JOINT_NAMES:
            return NIRYO_ONE_LIMITS, "Niryo One limits: the default for joints joint_1 .. joint_6"
        return None, ""
    lo, hi = _per_joint(lower, "lower", d), _per_joint(upper, "upper", d)
    return (np.full(d, -np.inf) if lo is None else lo,
            np.full(d, np.inf) if hi is None else hi), "limits given"


def _runs(flags: np.ndarray) -> int:
    """Length of the longest run of True in a 1-D bool array."""
    if not flags.any():
        return 0
    edges = np.flatnonzero(np.diff(np.concatenate(([0], flags.view(np.int8), [0]))))
    return int((edges[1::2] - edges[0::2]).max())


def check_quality(traj_or_segments: Trajectory | Sequence[Trajectory], lower: Any = None,
                  upper: Any = None, max_lags: int = 20, *, velocity: Any = None,
                  acceleration: Any = None) -> QualityReport:
    """Check a recording (one trajectory or its segments) before training.

    Parameters
    ----------
    traj_or_segments : Trajectory or list of Trajectory
        One stream, or every segment of a recording (:func:`foreco.data.load_recording`; all
        with the same period and joints; ``metadata["gap_before_s"]`` gives the gap before
        each, ``metadata["start_time_s"]`` its start, for the span). Gaps a loader bridged
        inside a stream are read from its metadata (``gaps``, ``longest_gap_s``,
        ``total_gap_s``).
    lower, upper : float or array_like of shape (d,), optional
        Joint limits (rad). Default: the Niryo One limits when the joints are named
        ``joint_1`` .. ``joint_6`` (the Niryo loaders and the synthetic operators), else
        unchecked.
    max_lags : int
        Largest VAR order R tried.
    velocity, acceleration : float or array_like of shape (d,), optional
        Speed (rad/s) and acceleration (rad/s^2) limits to compare with the operator's own
        envelope (:func:`clamp_warnings`); default: not compared.

    Returns
    -------
    QualityReport

    Raises
    ------
    DataError
        If the segments disagree on period or joints, or no segment is long enough for
        ``max_lags``.
    """
    from foreco.forecast.var import companion_matrix, fit_var_ols

    segments = as_segments(traj_or_segments, "traj_or_segments")
    if isinstance(max_lags, bool) or not isinstance(max_lags, (int, np.integer)) or max_lags < 1:
        raise ConfigError(f"'max_lags' must be an int >= 1, got {show(max_lags)}")
    max_lags = int(max_lags)
    first = segments[0]
    for index, seg in enumerate(segments[1:], start=1):
        if seg.n_joints != first.n_joints or seg.joint_names != first.joint_names:
            raise DataError(f"segment {index} has joints {seg.joint_names}, segment 0 has "
                            f"{first.joint_names}")
        if not np.isclose(seg.period_s, first.period_s, rtol=1e-9, atol=0.0):
            raise DataError(f"segment {index} has period_s {seg.period_s}, segment 0 has "
                            f"{first.period_s}")
    d = first.n_joints
    notes: list[str] = []
    n_commands = sum(len(s) for s in segments)
    gaps = np.array([float(s.metadata.get("gap_before_s", 0.0)) for s in segments[1:]])
    inner = [s.metadata for s in segments if int(s.metadata.get("gaps", 0)) > 0]
    n_inner = sum(int(m["gaps"]) for m in inner)
    if n_inner:
        notes.append(f"{n_inner} gap(s) inside a stream were bridged by interpolation when it was "
                     f"loaded (VAR lags reach across them); load with split_gaps=True to cut there")
    n_gaps = int(gaps.size) + n_inner
    longest_gap = max([float(gaps.max(initial=0.0))]
                      + [float(m.get("longest_gap_s", 0.0)) for m in inner])
    total_gap = float(gaps.sum()) + sum(float(m.get("total_gap_s", 0.0)) for m in inner)
    duplicate_flags = [np.all(s.q[1:] == s.q[:-1], axis=1) for s in segments]
    n_duplicates = int(sum(int(f.sum()) for f in duplicate_flags))
    bounds, limits_source = _limits(lower, upper, first.joint_names)
    out_of_limits = None
    if bounds is None:
        notes.append(f"joint limits not checked: no limits given for joints "
                     f"{', '.join(first.joint_names)}")
    else:
        lo, hi = bounds
        out_of_limits = tuple(int(sum(int(np.count_nonzero((s.q[:, j] < lo[j]) | (s.q[:, j] > hi[j])))
                                      for s in segments)) for j in range(d))
    envelope = motion_envelope(segments)
    warnings = clamp_warnings(envelope, *(bounds or (None, None)), velocity, acceleration)
    summary = recording_summary(segments)
    base = dict(
        n_commands=n_commands, n_segments=len(segments), period_s=first.period_s,
        duration_s=n_commands * first.period_s, n_gaps=n_gaps,
        longest_gap_s=longest_gap, total_gap_s=total_gap,
        n_duplicates=n_duplicates, duplicate_fraction=n_duplicates / n_commands,
        longest_duplicate_run=max(_runs(f) for f in duplicate_flags),
        joint_names=first.joint_names, out_of_limits=out_of_limits, max_lags=max_lags,
        span_s=summary["span_s"], shortest_segment=summary["shortest_segment"],
        longest_segment=summary["longest_segment"], envelope=envelope,
        limits_source=limits_source, limit_warnings=tuple(warnings), source=summary["source"],
    )

    # VAR lag order on the joints that move (a constant column duplicates the intercept)
    moving = np.zeros(d, dtype=bool)
    for s in segments:
        moving |= np.ptp(s.q, axis=0) > 0
    if not moving.all():
        notes.append("left out of the VAR (never move): "
                     + ", ".join(n for n, m in zip(first.joint_names, moving) if not m))
    usable = [s.q[:, moving] for s in segments if len(s) > max_lags]
    if len(usable) < len(segments):
        notes.append(f"{len(segments) - len(usable)} segment(s) not longer than max_lags = "
                     f"{max_lags} left out of the VAR")
    if not moving.any() or not usable:
        notes.append("VAR lag order not computed")
        return QualityReport(**base, notes=tuple(notes))
    base["var_sample"] = (f"pooled lagged rows of {len(usable)} of {len(segments)} segment(s) "
                          f"({sum(u.shape[0] - max_lags for u in usable)} rows; lags never "
                          "cross a join)")
    criteria, factor, _ = select_var_order(usable, max_lags)
    dv = int(moving.sum())
    selected = {name: int(np.argmin(criteria[name])) + 1 for name in ("aic", "bic")}
    by_lag: dict[int, float] = {}
    for lag in sorted(set(selected.values())):
        if len(usable) == 1 and usable[0].shape[0] - lag >= 2 + lag * dv:
            coef, _ = fit_var_ols(usable[0], lag)
        else:  # lags must not reach across segments: use the common-sample fit
            coef, _ = var_from_factor(factor, lag, dv, max_lags)
        by_lag[lag] = float(np.max(np.abs(np.linalg.eigvals(companion_matrix(coef)))))
    radius = {name: by_lag[lag] for name, lag in selected.items()}
    for name in ("aic", "bic"):
        if radius[name] >= 1.0:
            notes.append(f"VAR({selected[name]}) selected by {name.upper()} is not stable "
                         f"(max |eigenvalue| = {radius[name]:.6f})")
    if not np.all(np.isfinite(criteria["aic"])):
        notes.append("residual covariance singular at some orders (criteria = -inf)")
    return QualityReport(
        **base, lags=tuple(range(1, max_lags + 1)),
        aic=tuple(float(v) for v in criteria["aic"]), bic=tuple(float(v) for v in criteria["bic"]),
        hqic=tuple(float(v) for v in criteria["hqic"]),
        selected_aic=selected["aic"], selected_bic=selected["bic"],
        var_joints=tuple(n for n, m in zip(first.joint_names, moving) if m),
        spectral_radius_aic=radius["aic"], spectral_radius_bic=radius["bic"], notes=tuple(notes),
    )
