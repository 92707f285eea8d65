"""The operator's motion envelope: position range, velocity and acceleration per joint.

Velocities and accelerations are finite differences at the command period, the quantities the
limits policy bounds (:class:`~foreco.recovery.policy.LimitClamp`):
``v_i = (q_i - q_{i-1}) / Omega`` and ``a_i = (q_i - 2 q_{i-1} + q_{i-2}) / Omega**2``, computed
**inside each segment only** (never across the join of two segments, which would count a jump
that nobody commanded) and at each segment's own period.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from foreco.errors import ConfigError, DataError

__all__ = ["Envelope", "operator_envelope"]


@dataclass(frozen=True)
class Envelope:
    """Per-joint extremes of a recording (tuples of length d).

    Attributes
    ----------
    lower, upper : tuple of float
        Smallest and largest position (rad).
    velocity_max, velocity_p99 : tuple of float
        Largest and 99th-percentile ``|v|`` (rad/s); 0 where a segment is too short.
    acceleration_max, acceleration_p99 : tuple of float
        The same for ``|a|`` (rad/s^2).
    samples, segments : int
        Commands and segments the envelope was measured on.
    """

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    velocity_max: tuple[float, ...]
    velocity_p99: tuple[float, ...]
    acceleration_max: tuple[float, ...]
    acceleration_p99: tuple[float, ...]
    samples: int
    segments: int

    @property
    def n_joints(self) -> int:
        """Number of joints d."""
        return len(self.lower)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (for reports)."""
        return {name: (list(value) if isinstance(value, tuple) else value)
                for name, value in self.__dict__.items()}


def _segments(segments: Any, period_s: float | None) -> list[tuple[np.ndarray, float]]:
    """``(q, period)`` per segment from Trajectories or arrays."""
    if hasattr(segments, "q") or isinstance(segments, np.ndarray):
        segments = [segments]
    if not isinstance(segments, Sequence) or len(segments) == 0:
        raise ConfigError(f"'segments' must be a Trajectory, an array or a non-empty list of "
                          f"them, got {type(segments).__name__}")
    out = []
    for k, segment in enumerate(segments):
        if hasattr(segment, "q"):
            q, period = np.asarray(segment.q, dtype=np.float64), float(segment.period_s)
        else:
            if period_s is None:
                raise ConfigError("'period_s' is needed when the segments are plain arrays")
            q, period = np.asarray(segment, dtype=np.float64), float(period_s)
        if q.ndim != 2 or len(q) == 0:
            raise DataError(f"segment {k} must be a non-empty (T, d) array, got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise DataError(f"segment {k} holds non-finite joint values")
        if not (np.isfinite(period) and period > 0):
            raise ConfigError(f"segment {k}: 'period_s' must be a finite number > 0, got {period!r}")
        if out and q.shape[1] != out[0][0].shape[1]:
            raise DataError(f"segment {k} has {q.shape[1]} joints, segment 0 has "
                            f"{out[0][0].shape[1]}")
        out.append((q, period))
    return out


def operator_envelope(segments: Any, period_s: float | None = None) -> Envelope:
    """Measure the envelope of a recording.

    Parameters
    ----------
    segments : Trajectory, ndarray of shape (T, d), or a sequence of them
        The recording, one entry per segment; a Trajectory brings its own ``period_s``.
    period_s : float, optional
        Omega of plain-array segments.

    Returns
    -------
    Envelope
    """
    parts = _segments(segments, period_s)
    d = parts[0][0].shape[1]
    speeds = [np.abs(np.diff(q, axis=0)) / period for q, period in parts if len(q) >= 2]
    accels = [np.abs(np.diff(q, 2, axis=0)) / period ** 2 for q, period in parts if len(q) >= 3]

    def stats(chunks: list[np.ndarray]) -> tuple[tuple[float, ...], tuple[float, ...]]:
        if not chunks:
            return (0.0,) * d, (0.0,) * d
        values = np.vstack(chunks)
        return (tuple(values.max(axis=0).tolist()),
                tuple(np.percentile(values, 99, axis=0).tolist()))

    v_max, v_p99 = stats(speeds)
    a_max, a_p99 = stats(accels)
    return Envelope(lower=tuple(float(min(q[:, j].min() for q, _ in parts)) for j in range(d)),
                    upper=tuple(float(max(q[:, j].max() for q, _ in parts)) for j in range(d)),
                    velocity_max=v_max, velocity_p99=v_p99,
                    acceleration_max=a_max, acceleration_p99=a_p99,
                    samples=int(sum(len(q) for q, _ in parts)), segments=len(parts))
