"""The operator's motion envelope as the limits policy needs it (plain arrays accepted).

The envelope is measured once, in the data layer: :func:`foreco.data.envelope.motion_envelope`
(position range, p99 and max of ``|v|`` and ``|a|`` by finite differences **inside each
segment only**, at each segment's own period). :func:`operator_envelope` is a thin wrapper that
also takes plain ``(T, d)`` arrays with their ``period_s``, the form
:meth:`~foreco.recovery.limits.JointLimits.for_data` accepts; :data:`Envelope` is
:class:`~foreco.data.envelope.MotionEnvelope`.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from foreco.data.envelope import MotionEnvelope, motion_envelope
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError, DataError

__all__ = ["Envelope", "operator_envelope"]

#: the envelope type (the data layer's)
Envelope = MotionEnvelope


def _as_trajectories(segments: Any, period_s: float | None) -> list[Trajectory]:
    """Every segment as a Trajectory; plain arrays take ``period_s``."""
    if isinstance(segments, (Trajectory, np.ndarray)):
        segments = [segments]
    if not isinstance(segments, Sequence) or isinstance(segments, str) or len(segments) == 0:
        raise ConfigError(f"'segments' must be a Trajectory, an array or a non-empty list of "
                          f"them, got {type(segments).__name__}")
    if period_s is not None and not (np.isfinite(float(period_s)) and float(period_s) > 0):
        raise ConfigError(f"'period_s' must be a finite number > 0, got {period_s!r}")
    # plain arrays take the joint names of the recording's Trajectory segments, if any
    names = next((s.joint_names for s in segments if isinstance(s, Trajectory)), ())
    out = []
    for k, segment in enumerate(segments):
        if isinstance(segment, Trajectory):
            out.append(segment)
            continue
        if period_s is None:
            raise ConfigError("'period_s' is needed when the segments are plain arrays")
        q = np.asarray(segment, dtype=np.float64)
        if q.ndim != 2 or len(q) == 0:
            raise DataError(f"segment {k} must be a non-empty (T, d) array, got shape {q.shape}")
        try:
            out.append(Trajectory(q, period_s, names if len(names) == q.shape[1] else ()))
        except DataError as exc:
            raise DataError(f"segment {k}: {exc}") from None
    return out


def operator_envelope(segments: Any, period_s: float | None = None) -> MotionEnvelope:
    """Measure the envelope of a recording (:func:`foreco.data.envelope.motion_envelope`).

    Parameters
    ----------
    segments : Trajectory, ndarray of shape (T, d), or a sequence of them
        The recording, one entry per segment; a Trajectory brings its own ``period_s``.
    period_s : float, optional
        Omega of plain-array segments.

    Returns
    -------
    MotionEnvelope
    """
    return motion_envelope(_as_trajectories(segments, period_s))
