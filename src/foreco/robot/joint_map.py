"""Joint maps: from a recording's joint columns to a URDF's joints.

A recording names its joints its own way (``joint_1.pos``), counts them from its own zero and
may turn them the other way round; the URDF's forward kinematics and position limits need the
URDF's joints. A :class:`JointMap` says, per joint, which column drives which URDF joint and
how: ``q_urdf = sign * scale * q_recorded + offset_rad`` (radians in, radians out). ``scale``
is 1 for a recording in real joint angles; a driver that reports a normalised range (LeRobot's
-100 .. 100 of each joint's range) needs it (see ``docs/robots.md`` for the Piper's).

The map is applied once, where the recording enters: everything after it (forecasters, the
recovery policy and its limits, forward kinematics) works in the URDF's joints.

>>> m = JointMap(("a", "b"), ("j1", "j2"), sign=(1, -1), offset_rad=(0.0, 0.5))
>>> m.apply([0.1, 0.2]).tolist()
[0.1, 0.3]
>>> m.invert(m.apply([0.1, 0.2])).round(12).tolist()
[0.1, 0.2]
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from foreco.errors import ConfigError, DataError

__all__ = ["JointMap"]

#: A column suffix some recorders add (LeRobot: ``joint_1.pos``); names match with or without it.
_SUFFIXES = (".pos",)


def _names(value: Any, field: str) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise ConfigError(f"'{field}' must be a sequence of names, got {value!r}")
    names = tuple(value)
    if not names or not all(isinstance(n, str) and n for n in names):
        raise ConfigError(f"'{field}' must be non-empty names, got {value!r}")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ConfigError(f"'{field}' names {repeated} more than once")
    return names


def _numbers(value: Any, field: str, d: int, default: float) -> tuple[float, ...]:
    if value is None or (isinstance(value, Sequence) and len(value) == 0):
        return (float(default),) * d
    try:
        array = np.atleast_1d(np.asarray(value, dtype=np.float64))
    except (TypeError, ValueError):
        raise ConfigError(f"'{field}' must be numbers, got {value!r}") from None
    if array.ndim != 1 or array.size not in (1, d) or not np.all(np.isfinite(array)):
        raise ConfigError(f"'{field}' must be 1 or {d} finite numbers, got {value!r}")
    return tuple(float(v) for v in np.broadcast_to(array, (d,)))


def _bare(name: str) -> str:
    for suffix in _SUFFIXES:
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


@dataclass(frozen=True)
class JointMap:
    """Which recorded column drives which URDF joint, with a sign, a scale and a zero offset.

    Parameters
    ----------
    names : sequence of str
        The recording's joint columns, in the order of the arrays :meth:`apply` takes.
    urdf_joints : sequence of str
        The URDF joint each column drives (same length); :meth:`apply` returns columns in
        this order.
    sign : sequence of {+1, -1}, optional
        Direction per joint (default +1).
    offset_rad : sequence of float, optional
        The URDF angle of the recording's zero, per joint (default 0).
    scale : sequence of float, optional
        URDF radians per recorded radian, > 0 (default 1).
    note : str
        Where the map comes from and how sure it is (reports quote it).

    Notes
    -----
    ``q_urdf = sign * scale * q + offset_rad`` per joint; :meth:`invert` undoes it.
    """

    names: tuple[str, ...]
    urdf_joints: tuple[str, ...]
    sign: tuple[float, ...] = ()
    offset_rad: tuple[float, ...] = ()
    scale: tuple[float, ...] = ()
    note: str = ""

    def __post_init__(self) -> None:
        names = _names(self.names, "names")
        joints = _names(self.urdf_joints, "urdf_joints")
        if len(names) != len(joints):
            raise ConfigError(f"'names' has {len(names)} columns but 'urdf_joints' has "
                              f"{len(joints)} joints")
        d = len(names)
        sign = _numbers(self.sign, "sign", d, 1.0)
        if any(s not in (1.0, -1.0) for s in sign):
            raise ConfigError(f"'sign' must be +1 or -1 per joint, got {self.sign!r}")
        scale = _numbers(self.scale, "scale", d, 1.0)
        if any(s <= 0 for s in scale):
            raise ConfigError(f"'scale' must be > 0 per joint, got {self.scale!r}")
        if not isinstance(self.note, str):
            raise ConfigError(f"'note' must be a string, got {self.note!r}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "urdf_joints", joints)
        object.__setattr__(self, "sign", sign)
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "offset_rad", _numbers(self.offset_rad, "offset_rad", d, 0.0))

    @classmethod
    def identity(cls, names: Sequence[str], urdf_joints: Sequence[str] | None = None) -> "JointMap":
        """Columns taken as they are (renamed to ``urdf_joints`` when given)."""
        return cls(tuple(names), tuple(urdf_joints or names), note="identity")

    # -------------------------------------------------------------- arithmetic
    @property
    def n_joints(self) -> int:
        """Number of joints d."""
        return len(self.names)

    @property
    def gain(self) -> np.ndarray:
        """``sign * scale`` per joint, ndarray of shape (d,)."""
        return np.asarray(self.sign) * np.asarray(self.scale)

    def _array(self, q: Any, name: str) -> tuple[np.ndarray, bool]:
        try:
            array = np.asarray(q, dtype=np.float64)
        except (TypeError, ValueError):
            raise DataError(f"'{name}' must be numbers of shape (T, {self.n_joints}) or "
                            f"({self.n_joints},), got a {type(q).__name__}") from None
        single = array.ndim == 1
        if array.ndim not in (1, 2) or array.shape[-1] != self.n_joints:
            raise DataError(f"'{name}' must have shape (T, {self.n_joints}) or "
                            f"({self.n_joints},) (columns {list(self.names)}), got shape "
                            f"{array.shape}")
        return array, single

    def apply(self, q: Any) -> Any:
        """Recorded joints -> URDF joints.

        Parameters
        ----------
        q : array_like of shape (T, d) or (d,), or Trajectory
            An array has its columns in :attr:`names` order. A
            :class:`~foreco.data.Trajectory` has its columns picked by name (with or without a
            ``.pos`` suffix); columns the map does not name are left out and listed in the
            result's ``metadata["joint_map"]["left_out"]``.

        Returns
        -------
        ndarray of shape (T, d) or (d,), or Trajectory
            URDF joint values in :attr:`urdf_joints` order; a Trajectory comes back as a
            Trajectory with those joint names.
        """
        if dataclasses.is_dataclass(q) and hasattr(q, "joint_names") and hasattr(q, "q"):
            return self._apply_trajectory(q)
        array, _ = self._array(q, "q")
        return array * self.gain + np.asarray(self.offset_rad)

    def invert(self, q_urdf: Any) -> np.ndarray:
        """URDF joints (:attr:`urdf_joints` order) -> recorded joints (:attr:`names` order)."""
        array, _ = self._array(q_urdf, "q_urdf")
        return (array - np.asarray(self.offset_rad)) / self.gain

    def columns(self, joint_names: Sequence[str]) -> list[int]:
        """Index in ``joint_names`` of each of :attr:`names` (exact, else without ``.pos``).

        Raises
        ------
        DataError
            A name the map needs is missing; the message lists what the data has.
        """
        joint_names = list(joint_names)
        exact = {n: k for k, n in enumerate(joint_names)}
        bare = {_bare(n): k for k, n in enumerate(joint_names)}
        found, missing = [], []
        for name in self.names:
            k = exact.get(name, bare.get(_bare(name)))
            (missing.append(name) if k is None else found.append(k))
        if missing:
            hint = (" (its joints already carry the URDF's names: was the map applied twice?)"
                    if set(self.urdf_joints) <= set(joint_names) else "")
            raise DataError(f"the joint map needs columns {missing}, which the data lacks; it has "
                            f"{joint_names}{hint}")
        return found

    def _apply_trajectory(self, trajectory: Any) -> Any:
        picked = self.columns(trajectory.joint_names)
        left_out = [n for k, n in enumerate(trajectory.joint_names) if k not in picked]
        q = np.asarray(trajectory.q)[:, picked] * self.gain + np.asarray(self.offset_rad)
        metadata = dict(trajectory.metadata)
        metadata["joint_map"] = {"names": list(self.names), "urdf_joints": list(self.urdf_joints),
                                 "sign": list(self.sign), "scale": list(self.scale),
                                 "offset_rad": list(self.offset_rad), "left_out": left_out}
        return dataclasses.replace(trajectory, q=q, joint_names=self.urdf_joints,
                                   metadata=metadata)

    def describe(self) -> str:
        """One line per joint: ``joint_2.pos -> joint2: +0.900 q + 90.000 deg``."""
        lines = []
        for name, joint, gain, offset in zip(self.names, self.urdf_joints, self.gain,
                                             self.offset_rad):
            lines.append(f"{name} -> {joint}: {gain:+.3f} q {'+' if offset >= 0 else '-'} "
                         f"{abs(math.degrees(offset)):.3f} deg")
        return "\n".join(lines)
