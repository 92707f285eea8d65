"""Joint limits: the :class:`JointLimits` a policy enforces and the per-slot :class:`LimitClamp`.

Limits are measured as finite differences at the command period: ``|x_i - x_{i-1}| <= v_max *
Omega`` and ``|x_i - 2 x_{i-1} + x_{i-2}| <= a_max * Omega**2``. Where they come from
(:meth:`JointLimits.for_data`: the robot's URDF widened to the operator's own envelope) and what
they act on (injected forecasts and the way back to the real commands, never an on-time command
that follows on-time commands) is documented in ``docs/policies.md`` and ``docs/robots.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from foreco.errors import ConfigError

__all__ = ["JointLimits", "LimitClamp", "brake_speed"]


def _positive_int(section: str, name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ConfigError(f"'{section}.{name}' must be an int >= 1, got {value!r}")
    return int(value)


def _positive_floats(section: str, name: str, value: Any, size: int | None = None) -> tuple:
    try:
        array = np.atleast_1d(np.asarray(value, dtype=np.float64))
    except (TypeError, ValueError):
        raise ConfigError(f"'{section}.{name}' must be numbers > 0, got {value!r}") from None
    if array.ndim != 1 or not np.all(np.isfinite(array)) or np.any(array <= 0):
        raise ConfigError(f"'{section}.{name}' must be finite numbers > 0, got {value!r}")
    if size is not None and array.size not in (1, size):
        raise ConfigError(f"'{section}.{name}' must have 1 or {size} values, got {array.size}")
    return tuple(float(v) for v in array)


@dataclass(frozen=True)
class JointLimits:
    """Joint position, velocity and acceleration limits (rad, rad/s, rad/s^2).

    Two ways to build one from a robot: :meth:`for_data` (the default wherever a recording is
    at hand) takes what the robot can do and what the operator actually did: the URDF's
    position and velocity limits, widened to cover the recording's envelope with a margin, and
    the recording's acceleration with the margin, so the operator's own commands are never
    outside them. :meth:`from_robot` takes the URDF alone, with a configured acceleration
    (default 5 rad/s^2, 2.5 times the synthetic operators' peak of 2 rad/s^2; a real operator
    may exceed it: the Niryo One log reaches 23 rad/s^2).
    """

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    velocity: tuple[float, ...]
    acceleration: tuple[float, ...]

    def __post_init__(self) -> None:
        lower = np.asarray(self.lower, dtype=np.float64)
        upper = np.asarray(self.upper, dtype=np.float64)
        if lower.ndim != 1 or lower.shape != upper.shape or lower.size == 0:
            raise ConfigError(f"'limits.lower' and 'limits.upper' must be equal-length lists, "
                              f"got {self.lower!r} and {self.upper!r}")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))) or np.any(lower >= upper):
            raise ConfigError(f"'limits.lower' must be finite and below 'limits.upper', got "
                              f"{self.lower!r} and {self.upper!r}")
        d = lower.size
        object.__setattr__(self, "lower", tuple(lower.tolist()))
        object.__setattr__(self, "upper", tuple(upper.tolist()))
        for name in ("velocity", "acceleration"):
            values = _positive_floats("limits", name, getattr(self, name), d)
            object.__setattr__(self, name, values * d if len(values) == 1 else values)

    @property
    def n_joints(self) -> int:
        """Number of joints d."""
        return len(self.lower)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(lower, upper, velocity, acceleration)`` as float64 arrays of shape (d,)."""
        return tuple(np.array(v, dtype=np.float64) for v in
                     (self.lower, self.upper, self.velocity, self.acceleration))

    def to_mapping(self) -> dict[str, list[float]]:
        """``{"lower", "upper", "velocity", "acceleration"}`` as lists: the ``limits`` options
        of :func:`policy_from_mapping` (and a TOML ``[policy.limits]`` table) that rebuild it."""
        return {name: list(getattr(self, name))
                for name in ("lower", "upper", "velocity", "acceleration")}

    @classmethod
    def from_robot(cls, robot: Any = "niryo_one", acceleration: Any = 5.0,
                   velocity: Any = None) -> "JointLimits":
        """Limits of a robot model (name, URDF path or :class:`foreco.robot.Robot`).

        Raises
        ------
        ConfigError
            A joint has no finite position limits (continuous), or no velocity limit and
            ``velocity`` is not given: use :meth:`for_data`, or pass ``velocity``.
        """
        robot = _as_robot(robot)
        speed = np.broadcast_to(np.asarray(robot.velocity_limits if velocity is None
                                           else velocity, dtype=np.float64), (robot.n_joints,))
        missing = [n for n, v in zip(robot.joint_names, speed) if not np.isfinite(v)]
        if missing:
            raise ConfigError(f"robot {robot.name!r}: joints {missing} have no velocity limit in "
                              "the URDF; pass 'velocity' or use JointLimits.for_data (limits "
                              "from the recording)")
        unbounded = [n for n, lo, hi in zip(robot.joint_names, robot.lower, robot.upper)
                     if not (np.isfinite(lo) and np.isfinite(hi))]
        if unbounded:
            raise ConfigError(f"robot {robot.name!r}: joints {unbounded} have no position limits "
                              "(continuous); use JointLimits.for_data (limits from the recording)")
        return cls(tuple(robot.lower), tuple(robot.upper), tuple(speed), acceleration)

    @classmethod
    def for_data(cls, robot_or_limits: Any, segments: Any, margin: float = 1.25, *,
                 period_s: float | None = None) -> "JointLimits":
        """What the robot can do and what the operator did: never below the recording.

        Parameters
        ----------
        robot_or_limits : str, os.PathLike, Robot or JointLimits
            Where the base limits come from: a robot (name, URDF path or
            :class:`foreco.robot.Robot`: its URDF position and velocity limits; URDFs have no
            acceleration limit) or a :class:`JointLimits`.
        segments : Trajectory, ndarray of shape (T, d), or a sequence of them
            The operator's recording **in the robot's joints** (apply the robot's joint map
            first: :meth:`foreco.robot.Robot.map_recording`). Finite differences are taken
            inside each segment only, at its own period.
        margin : float
            >= 1: how far beyond the recording's envelope the limits reach.
        period_s : float, optional
            Omega of plain-array segments.

        Returns
        -------
        JointLimits
            Per joint: ``velocity = max(base, margin * max |v|)``, ``acceleration =
            max(base, margin * max |a|)`` (base: the URDF's velocity, none for acceleration; a
            joint the recording never moves and the URDF leaves unbounded gets 1e-6); positions:
            the base limit on each side the recording stays inside, else that limit moved out
            by ``margin`` times the recording's excess over it (``upper + margin * (max q -
            upper)``); a continuous joint (no base limits) takes the recording's range widened
            by ``margin`` about its centre.
        """
        from foreco.recovery.envelope import operator_envelope

        margin = float(margin)
        if not (np.isfinite(margin) and margin >= 1.0):
            raise ConfigError(f"'margin' must be a finite number >= 1, got {margin!r}")
        if isinstance(robot_or_limits, JointLimits):
            lower, upper, velocity, acceleration = robot_or_limits.arrays()
            names: tuple[str, ...] = tuple(f"joint {k + 1}" for k in range(len(lower)))
            mapped_from = None
        else:
            robot = _as_robot(robot_or_limits)
            lower, upper = robot.lower.copy(), robot.upper.copy()
            velocity = robot.velocity_limits.copy()
            acceleration = np.zeros(robot.n_joints)
            names = robot.joint_names
            mapped_from = getattr(robot, "joint_map", None)
        _check_segment_joints(segments, names, mapped_from)
        env = operator_envelope(segments, period_s)
        if env.n_joints != len(lower):
            raise ConfigError(f"'segments' have {env.n_joints} joints, the limits {len(lower)}")
        low, high = np.array(env.lower), np.array(env.upper)
        centre, half = (low + high) / 2.0, (high - low) / 2.0
        with np.errstate(invalid="ignore"):  # inf - inf of a continuous joint: replaced below
            lower = np.where(low < lower, lower - margin * (lower - low), lower)
            upper = np.where(high > upper, upper + margin * (high - upper), upper)
        lower = np.where(np.isfinite(lower), lower, centre - margin * half)
        upper = np.where(np.isfinite(upper), upper, centre + margin * half)
        tiny = 1e-6  # a joint that never moves and has no base limit: a rate > 0 is still needed
        velocity = np.where(np.isfinite(velocity), velocity, 0.0)
        velocity = np.maximum(np.maximum(velocity, margin * np.array(env.velocity_max)), tiny)
        acceleration = np.maximum(np.maximum(acceleration, margin * np.array(env.acceleration_max)),
                                  tiny)
        flat = lower >= upper  # a continuous joint the recording never moves
        lower, upper = np.where(flat, lower - tiny, lower), np.where(flat, upper + tiny, upper)
        return cls(tuple(lower), tuple(upper), tuple(velocity), tuple(acceleration))


def _as_robot(robot: Any) -> Any:
    if hasattr(robot, "velocity_limits"):
        return robot
    from foreco.robot import load_robot

    return load_robot(robot)


def _check_segment_joints(segments: Any, names: tuple[str, ...], joint_map: Any) -> None:
    """Refuse a recording that still carries the columns of the robot's joint map (it was not
    mapped, so its angles are not the robot's)."""
    if joint_map is None:
        return
    items = segments if isinstance(segments, (list, tuple)) else [segments]
    for k, segment in enumerate(items):
        columns = tuple(getattr(segment, "joint_names", ()))
        if columns and columns != tuple(names) and set(joint_map.names) <= set(columns):
            raise ConfigError(f"segment {k} has the recording's joints {list(columns)}, not the "
                              f"robot's {list(names)}: apply the robot's joint map first "
                              "(robot.map_recording(segments))")


# ---------------------------------------------------------------------------------------------
# the per-slot rule (numpy on one (d,) command; shared by every form)
# ---------------------------------------------------------------------------------------------
def brake_speed(room: np.ndarray, step: np.ndarray, period: float) -> np.ndarray:
    """The fastest speed toward a limit ``room`` away from which a joint can still stop there.

    Per slot of length T the speed may drop by ``a T``; moving at ``v`` this slot, the joint
    then covers ``d(v) = T * sum_{i >= 1} max(v - i a T, 0)`` before it stands still, so the
    bound is the largest ``v`` with ``v T + d(v) <= room``: with ``u = a T^2`` and ``n`` the
    largest integer with ``u n (n + 1) / 2 <= room``, ``v = (room + u n (n + 1) / 2) / (T (n +
    1))``. (The continuous-time ``v T + v^2 / (2 a) <= room`` forbids reaching the limit at any
    speed, which an operator stopping at a hard stop does within the acceleration limit.)

    Parameters
    ----------
    room : ndarray of shape (d,) or (N, d)
        Distance to the limit, >= 0.
    step : ndarray of shape (d,)
        ``u = a T^2`` per joint, > 0.
    period : float
        T.

    Returns
    -------
    ndarray like ``room``
        The speed bound, >= 0 (rad/s).
    """
    n = np.floor((np.sqrt(1.0 + 8.0 * room / step) - 1.0) / 2.0)
    n = np.where(step * n * (n + 1.0) / 2.0 > room, n - 1.0, n)        # sqrt rounding, either way
    n = np.where(step * (n + 1.0) * (n + 2.0) / 2.0 <= room, n + 1.0, n)
    return (room + step * n * (n + 1.0) / 2.0) / (period * (n + 1.0))


@dataclass
class LimitClamp:
    """Project a proposed command onto the set the limits allow, given the last two executed."""

    limits: JointLimits
    period_s: float
    _arrays: tuple[np.ndarray, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        lower, upper, velocity, acceleration = self.limits.arrays()
        step = acceleration * self.period_s  # the most the speed may change in one slot
        self._arrays = (lower, upper, velocity, step, step * self.period_s)

    @property
    def brake_step(self) -> np.ndarray:
        """``u = a T^2`` per joint, the argument :func:`brake_speed` takes."""
        return self._arrays[4]

    def __call__(self, proposal: np.ndarray, last: np.ndarray, before: np.ndarray) -> np.ndarray:
        """The allowed command nearest to ``proposal`` (per joint).

        The velocity window is the intersection of the speed limit, the acceleration limit
        around the last velocity, and the speed from which the joint can still brake, slot by
        slot at the acceleration limit, before its position limit (:func:`brake_speed`: the
        exact discrete bound, so a joint may arrive at its limit with a speed it can shed in one
        slot, as an operator stopping at a hard stop does). If the previous state satisfied
        that bound the window is never empty (decelerating by ``a T`` keeps it); rounding is
        absorbed by preferring the brake and speed bounds.
        """
        lower, upper, vmax, a_step, u = self._arrays
        period = self.period_s
        v_last = (last - before) / period
        room_up = np.maximum(upper - last, 0.0)
        room_down = np.maximum(last - lower, 0.0)
        brake_up = brake_speed(room_up, u, period)
        brake_down = -brake_speed(room_down, u, period)
        v_high = np.minimum(np.minimum(vmax, brake_up), v_last + a_step)
        v_low = np.maximum(np.maximum(-vmax, brake_down), v_last - a_step)
        v_low = np.minimum(v_low, v_high)  # empty window (rounding): the hard bounds win
        velocity = (proposal - last) / period
        inside = (velocity >= v_low) & (velocity <= v_high)
        # an allowed proposal passes bit for bit (last + v * T would round it)
        moved = np.where(inside, proposal, last + np.clip(velocity, v_low, v_high) * period)
        # a joint the operator took past a position limit goes no further out (the brake bound
        # there is 0) and is not snapped onto the limit either (a jump)
        return np.clip(moved, np.minimum(lower, last), np.maximum(upper, last))

    def allows(self, commands: np.ndarray, last: np.ndarray, before: np.ndarray) -> np.ndarray:
        """Whether each command is inside the position limits and passes the clamp unchanged
        (rows of ``(N, d)`` arrays, or one ``(d,)`` command): what the operator's own commands
        are checked against (a False is counted as ``beyond_limits``, not clamped)."""
        lower, upper = self._arrays[0], self._arrays[1]
        same = self(commands, last, before) == commands
        inside = (commands >= lower) & (commands <= upper)
        return np.all(same & inside, axis=-1)
