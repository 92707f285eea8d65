"""The operator's own motion envelope, and where limits would clamp it.

:func:`motion_envelope` measures, per joint, the position range and the p99 and max of
``|v|`` and ``|a|``, from finite differences **inside each segment** at its own period, never
across the join of two segments: ``v_i = (q_i - q_{i-1}) / Omega`` and
``a_i = (q_i - 2 q_{i-1} + q_{i-2}) / Omega**2``, pooled over segments; p99 is NumPy's default
(linear) percentile. :func:`clamp_warnings` compares it with limits given as plain arrays (the
data layer does not import the recovery layer; pass ``JointLimits(...).arrays()``).
Both are re-exported by :mod:`foreco.data.quality`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from foreco.data._show import show
from foreco.data.recording import as_segments
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError, DataError

__all__ = ["MotionEnvelope", "clamp_warnings", "motion_envelope"]


@dataclass(frozen=True)
class MotionEnvelope:
    """Per-joint extremes of a recording (tuples of length d); see :func:`motion_envelope`.

    Attributes
    ----------
    joint_names : tuple of str
    lower, upper : tuple of float
        Smallest and largest position (rad).
    velocity_p99, velocity_max : tuple of float
        99th percentile and largest ``|v|`` (rad/s); 0 when no segment has 2 commands.
    acceleration_p99, acceleration_max : tuple of float
        The same for ``|a|`` (rad/s^2); 0 when no segment has 3 commands.
    samples, segments : int
        Commands and segments measured.
    n_velocity, n_acceleration : int
        Finite differences behind the velocity and acceleration figures.
    abs_velocity, abs_acceleration : tuple of ndarray
        Every ``|v|`` and ``|a|`` per joint, sorted (for :meth:`exceeding`).
    """

    joint_names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    velocity_p99: tuple[float, ...]
    velocity_max: tuple[float, ...]
    acceleration_p99: tuple[float, ...]
    acceleration_max: tuple[float, ...]
    samples: int
    segments: int
    n_velocity: int
    n_acceleration: int
    abs_velocity: tuple[np.ndarray, ...] = field(default=(), repr=False, compare=False)
    abs_acceleration: tuple[np.ndarray, ...] = field(default=(), repr=False, compare=False)

    @property
    def n_joints(self) -> int:
        """Number of joints d."""
        return len(self.joint_names)

    def exceeding(self, kind: str, joint: int, limit: float) -> int:
        """How many ``|v|`` (``kind="velocity"``) or ``|a|`` values of ``joint`` exceed ``limit``."""
        if kind not in ("velocity", "acceleration"):
            raise ConfigError(f"'kind' must be 'velocity' or 'acceleration', got {show(kind)}")
        values = (self.abs_velocity if kind == "velocity" else self.abs_acceleration)[joint]
        return int(values.size - np.searchsorted(values, limit, side="right"))

    def to_dict(self) -> dict[str, Any]:
        """Plain data (for reports), without the sorted samples."""
        return {name: list(getattr(self, name)) if isinstance(getattr(self, name), tuple)
                else getattr(self, name) for name in
                ("joint_names", "lower", "upper", "velocity_p99", "velocity_max",
                 "acceleration_p99", "acceleration_max", "samples", "segments",
                 "n_velocity", "n_acceleration")}

    def to_text(self) -> str:
        """A table: one row per joint, position range, ``|v|`` and ``|a|`` p99 and max."""
        lines = [f"  operator envelope (finite differences inside {self.segments} segment(s): "
                 f"{self.n_velocity} velocity, {self.n_acceleration} acceleration steps)",
                 f"    {'joint':<14}{'min rad':>9}{'max rad':>9}{'|v| p99':>10}{'|v| max':>10}"
                 f"{'|a| p99':>10}{'|a| max':>10}",
                 f"    {'':<14}{'':>9}{'':>9}{'rad/s':>10}{'rad/s':>10}{'rad/s^2':>10}"
                 f"{'rad/s^2':>10}"]
        for j, name in enumerate(self.joint_names):
            lines.append(f"    {name:<14}{self.lower[j]:>9.3f}{self.upper[j]:>9.3f}"
                         f"{self.velocity_p99[j]:>10.3f}{self.velocity_max[j]:>10.3f}"
                         f"{self.acceleration_p99[j]:>10.2f}{self.acceleration_max[j]:>10.2f}")
        return "\n".join(lines)


def _pooled(chunks: list[np.ndarray], d: int) -> tuple[tuple[float, ...], tuple[float, ...],
                                                       tuple[np.ndarray, ...]]:
    """p99, max and the sorted values per column of the stacked ``chunks`` (zeros if none)."""
    if not chunks:
        return (0.0,) * d, (0.0,) * d, tuple(np.zeros(0) for _ in range(d))
    values = np.vstack(chunks)
    return (tuple(np.percentile(values, 99, axis=0).tolist()),
            tuple(values.max(axis=0).tolist()),
            tuple(np.sort(values[:, j]) for j in range(d)))


def motion_envelope(segments: Trajectory | Sequence[Trajectory]) -> MotionEnvelope:
    """The operator's own position range, velocity and acceleration per joint.

    Parameters
    ----------
    segments : Trajectory or sequence of Trajectory
        The recording; every segment at its own period, all with the same joints.

    Returns
    -------
    MotionEnvelope
        Finite differences inside each segment only (see the module documentation).

    Raises
    ------
    DataError
        If ``segments`` is not a Trajectory or a non-empty list of them, or they disagree on
        the joints.
    """
    parts = as_segments(list(segments) if isinstance(segments, tuple) else segments,
                        "segments")
    names = parts[0].joint_names
    for k, seg in enumerate(parts[1:], start=1):
        if seg.joint_names != names:
            raise DataError(f"segment {k} has joints {seg.joint_names}, segment 0 has {names}")
    d = len(names)
    speeds = [np.abs(np.diff(s.q, axis=0)) / s.period_s for s in parts if len(s) >= 2]
    accels = [np.abs(np.diff(s.q, 2, axis=0)) / s.period_s ** 2 for s in parts if len(s) >= 3]
    v_p99, v_max, v_all = _pooled(speeds, d)
    a_p99, a_max, a_all = _pooled(accels, d)
    return MotionEnvelope(
        joint_names=names,
        lower=tuple(float(min(s.q[:, j].min() for s in parts)) for j in range(d)),
        upper=tuple(float(max(s.q[:, j].max() for s in parts)) for j in range(d)),
        velocity_p99=v_p99, velocity_max=v_max, acceleration_p99=a_p99, acceleration_max=a_max,
        samples=int(sum(len(s) for s in parts)), segments=len(parts),
        n_velocity=int(sum(len(v) for v in speeds)), n_acceleration=int(sum(len(a) for a in accels)),
        abs_velocity=v_all, abs_acceleration=a_all)


def _per_joint(values: Any, name: str, d: int) -> np.ndarray | None:
    """``values`` (scalar or d numbers, NaN-free; inf = no limit) as float64 (d,), or None."""
    if values is None:
        return None
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"'{name}' must be numbers, got {show(values)}") from None
    if array.ndim > 1 or (array.ndim == 1 and array.size not in (1, d)):
        raise ConfigError(f"'{name}' must have {d} values (one per joint of the recording), "
                          f"got {array.size}: {show(array)}")
    if np.any(np.isnan(array)):
        raise ConfigError(f"'{name}' holds NaN: {show(array)}")
    return np.broadcast_to(array.reshape(-1) if array.ndim else array, (d,)).copy()


def clamp_warnings(envelope: MotionEnvelope, lower: Any = None, upper: Any = None,
                   velocity: Any = None, acceleration: Any = None) -> list[str]:
    """Where limits would clamp the operator's own commands.

    Parameters
    ----------
    envelope : MotionEnvelope
        From :func:`motion_envelope`.
    lower, upper : float or array_like of shape (d,), optional
        Position limits (rad).
    velocity, acceleration : float or array_like of shape (d,), optional
        Speed (rad/s) and acceleration (rad/s^2) limits; ``inf`` means none.

    Returns
    -------
    list of str
        One line per joint and limit that the recording goes past, naming the joint, what the
        operator reached (max and p99), the limit and how many steps exceed it; empty when no
        limit clamps.
    """
    if not isinstance(envelope, MotionEnvelope):
        raise ConfigError(f"'envelope' must be a MotionEnvelope, got {type(envelope).__name__}")
    d, names = envelope.n_joints, envelope.joint_names
    lo, hi, vel, acc = (_per_joint(v, n, d) for v, n in ((lower, "lower"), (upper, "upper"),
                                                         (velocity, "velocity"),
                                                         (acceleration, "acceleration")))
    warnings = []
    for j, name in enumerate(names):
        if lo is not None and envelope.lower[j] < lo[j]:
            warnings.append(f"{name}: the recording reaches {envelope.lower[j]:.4g} rad, below "
                            f"the lower limit {lo[j]:.4g} rad")
        if hi is not None and envelope.upper[j] > hi[j]:
            warnings.append(f"{name}: the recording reaches {envelope.upper[j]:.4g} rad, above "
                            f"the upper limit {hi[j]:.4g} rad")
        for kind, limits, unit, peak, p99, total in (
                ("velocity", vel, "rad/s", envelope.velocity_max, envelope.velocity_p99,
                 envelope.n_velocity),
                ("acceleration", acc, "rad/s^2", envelope.acceleration_max,
                 envelope.acceleration_p99, envelope.n_acceleration)):
            if limits is not None and peak[j] > limits[j]:
                count = envelope.exceeding(kind, j, float(limits[j]))
                warnings.append(f"{name}: the operator reaches {peak[j]:.4g} {unit} (p99 "
                                f"{p99[j]:.4g}), above the {kind} limit {limits[j]:.4g} {unit} "
                                f"in {count} of {total} steps: the limit would clamp the "
                                "operator's own commands (foreco's policies never do: they "
                                "widen it to the recording, JointLimits.for_data; check that "
                                "the arm itself can follow)")
    return warnings
