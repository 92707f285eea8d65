"""The :class:`Trajectory` type: an immutable stream of joint-position commands.

A bottom-layer module (DESIGN.md "Layers"): forecast and data both use it, so it lives below
both; :mod:`foreco.data.trajectory` and :mod:`foreco.data` re-export it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from foreco._show import show
from foreco.errors import DataError


def _frozen_array(values: Any, name: str, ndim: int) -> np.ndarray:
    array = np.array(values, dtype=np.float64, copy=True)
    if array.ndim != ndim:
        raise DataError(f"'{name}' must be a {ndim}-D array, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        raise DataError(f"'{name}' holds a non-finite value at index {tuple(int(i) for i in bad)}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Joint-position commands sent every ``period_s`` seconds.

    Parameters
    ----------
    q : array_like of shape (T, d)
        Joint commands in radians, one row per command.
    period_s : float
        Time between commands (the paper's Omega), in seconds.
    joint_names : sequence of str, optional
        One name per column; defaults to ``joint_1`` .. ``joint_d``.
    gripper : array_like of shape (T,), optional
        Gripper per command: 0.0 open / 1.0 closed from the Niryo loaders and the synthetic
        operators; the recorded gripper position in its own unit from a LeRobot dataset
        (``metadata["gripper_unit"]``). Resampling holds it.
    metadata : mapping, optional
        Free-form provenance (generator, seed, source file, ...).
    """

    q: np.ndarray
    period_s: float
    joint_names: tuple[str, ...] = ()
    gripper: np.ndarray | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        q = _frozen_array(self.q, "q", 2)
        object.__setattr__(self, "q", q)
        period = float(self.period_s)
        if not np.isfinite(period) or period <= 0:
            raise DataError(f"'period_s' must be a finite number > 0, got {show(self.period_s)}")
        object.__setattr__(self, "period_s", period)
        names = tuple(self.joint_names) or tuple(f"joint_{k + 1}" for k in range(q.shape[1]))
        if len(names) != q.shape[1]:
            raise DataError(
                f"'joint_names' has {len(names)} names but 'q' has {q.shape[1]} columns"
            )
        object.__setattr__(self, "joint_names", names)
        if self.gripper is not None:
            gripper = _frozen_array(self.gripper, "gripper", 1)
            if gripper.shape[0] != q.shape[0]:
                raise DataError(
                    f"'gripper' has {gripper.shape[0]} values but 'q' has {q.shape[0]} rows"
                )
            object.__setattr__(self, "gripper", gripper)
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    # -- shape --------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.q.shape[0])

    @property
    def n_joints(self) -> int:
        """Number of joints d."""
        return int(self.q.shape[1])

    @property
    def duration_s(self) -> float:
        """Length of the stream in seconds (``len(self) * period_s``)."""
        return len(self) * self.period_s

    @property
    def times_s(self) -> np.ndarray:
        """Send time of each command, ndarray of shape (T,), starting at 0."""
        return np.arange(len(self)) * self.period_s

    # -- slicing ------------------------------------------------------------------------
    def __getitem__(self, index: slice) -> "Trajectory":
        if not isinstance(index, slice):
            raise TypeError(f"Trajectory indices must be slices, got {type(index).__name__}")
        if index.step not in (None, 1):
            raise ValueError(f"slice step must be 1 (use resample to change the period), got {show(index.step)}")
        gripper = None if self.gripper is None else self.gripper[index]
        return Trajectory(self.q[index], self.period_s, self.joint_names, gripper, self.metadata)

    def head(self, n: int) -> "Trajectory":
        """The first ``n`` commands."""
        return self[:n]

    def window(self, start_s: float, duration_s: float) -> "Trajectory":
        """The commands sent in ``[start_s, start_s + duration_s)``."""
        start = int(round(start_s / self.period_s))
        stop = start + int(round(duration_s / self.period_s))
        return self[start:stop]

    def split(self, alpha: float) -> tuple["Trajectory", "Trajectory"]:
        """Split into the first ``alpha`` fraction (training) and the rest (test).

        Parameters
        ----------
        alpha : float in (0, 1)
            Fraction of commands in the first part (the paper's alpha; beta = 1 - alpha).
        """
        if not 0.0 < float(alpha) < 1.0:
            raise ValueError(f"'alpha' must be in (0, 1), got {show(alpha)}")
        cut = int(round(len(self) * float(alpha)))
        return self[:cut], self[cut:]

    def with_metadata(self, **items: Any) -> "Trajectory":
        """A copy whose metadata has ``items`` added."""
        return Trajectory(self.q, self.period_s, self.joint_names, self.gripper,
                          {**self.metadata, **items})

    def __repr__(self) -> str:
        return (f"Trajectory(T={len(self)}, d={self.n_joints}, period_s={self.period_s}, "
                f"duration={self.duration_s:.1f} s)")


def as_trajectory_array(y: Any, name: str = "y", min_rows: int = 1) -> np.ndarray:
    """Validate ``y`` (a :class:`Trajectory` or array_like of shape (T, d)) as float64 (T, d).

    Raises
    ------
    DataError
        If ``y`` is not 2-D, holds NaN/inf, or has fewer than ``min_rows`` rows.
    """
    values = y.q if isinstance(y, Trajectory) else y
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 2:
        raise DataError(f"'{name}' must have shape (T, d), got shape {array.shape}")
    if array.shape[0] < min_rows:
        raise DataError(f"'{name}' needs at least {min_rows} rows, got {array.shape[0]}")
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        raise DataError(f"'{name}' holds a non-finite value at row {int(bad[0])}, column {int(bad[1])}")
    return array


def commands_sha256(arrays: Any, period_s: float) -> str:
    """A short SHA-256 (16 hex digits) of joint commands and their period: which data a model
    was trained on or a calibration measured, so a file can say what produced it.

    Parameters
    ----------
    arrays : sequence of ndarray of shape (n_k, d)
        The segments' commands, in order.
    period_s : float
        Their period.
    """
    import hashlib

    digest = hashlib.sha256()
    for q in arrays:
        digest.update(np.ascontiguousarray(q, dtype=np.float64).tobytes())
        digest.update(repr(float(period_s)).encode())
    return digest.hexdigest()[:16]

