"""Recovery policy switches beyond the paper: fade, limits, resync, rejoin and piggyback.

The paper's rule executes the raw forecast on every miss. On long bursts a fed-back VAR drifts
(and diverges past ~40 misses on smooth data), and when the channel comes back the arm jumps to
the real command. Each switch below fixes one of those; every one is off by default, so
``RecoveryPolicy()`` is exactly the paper's rule, and each can be turned on alone so a sweep can
compare them. The rules themselves are applied, slot by slot, by
:class:`foreco.recovery.core.RecoveryStream`, which both the step-wise core and the batch form use.

Fade
    After ``after`` consecutive misses each step of the forecast chain is scaled down before it
    is executed: ``x_i = x_{i-1} + factor**m * (p_i - p_{i-1})`` on the m-th faded slot, with
    ``p`` the raw forecasts (which the forecaster keeps reading). The executed velocity is the
    forecast's, decayed geometrically, so the arm comes to a smooth stop instead of drifting.
    A guard drops a runaway forecast chain for the executed velocity (see :class:`Fade`). Past ``hold_after`` misses the slot holds (status HOLD); past
    ``stop_after`` misses it holds with status STOPPED, which a driver can act on (brake, alarm).
Limits
    Every executed command respects joint position, velocity and acceleration limits, measured as
    finite differences at the command period: ``|x_i - x_{i-1}| <= v_max * Omega`` and
    ``|x_i - 2 x_{i-1} + x_{i-2}| <= a_max * Omega**2``. The velocity bound also keeps the braking
    distance inside the position limits, so the set of allowed commands is never empty.
Resync
    A command that arrives after its deadline replaces the executed forecast in the history the
    forecaster reads, so the next forecasts start from the truth (the paper's future work).
Rejoin
    When real commands resume more than ``threshold`` rad from the executed pose, the arm reaches
    them along a jerk-limited trajectory (ruckig, replanned every period toward the newest command
    and its velocity) instead of jumping; status REJOIN until it has caught up.
Piggyback
    Each packet may carry the sender's own ``steps``-step forecast made from the true commands;
    on a miss the newest one that covers the slot is used before the robot's own forecast.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

import numpy as np

from foreco.errors import ConfigError

_SWITCHES = ("fade", "limits", "resync", "rejoin", "piggyback")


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
class Fade:
    """Decay the forecast's velocity after ``after`` misses, hold, then stop.

    Defaults: VAR(5) on the synthetic operators stays within ~1 mm for 10 fed-back forecasts, so
    fading starts there; ``factor`` 0.85 leaves 0.85**30 < 1 % of the speed 30 slots later,
    when the slot starts holding (the arm has stopped); after 1 s without a real command
    (``stop_after`` = 50 slots at 20 ms) the link is treated as gone.

    The guard: a forecast chain whose acceleration exceeds ``guard_acceleration`` (default
    10 rad/s^2, five times the synthetic operators' peak of 2) is running away (a VAR fitted on
    smooth motion diverges on long bursts and on windows that splice held and real commands);
    for the rest of the burst the slot keeps the executed velocity instead, faded the same way,
    or holds if that velocity is above ``guard_velocity`` (default 1 rad/s, the Niryo One's
    URDF limit: the executed motion was itself a jump).
    """

    after: int = 10
    factor: float = 0.85
    hold_after: int = 40
    stop_after: int = 50
    guard_acceleration: float = 10.0
    guard_velocity: float = 1.0

    def __post_init__(self) -> None:
        _positive_int("fade", "after", self.after)
        _positive_int("fade", "hold_after", self.hold_after)
        _positive_int("fade", "stop_after", self.stop_after)
        if isinstance(self.factor, bool) or not (0.0 <= float(self.factor) < 1.0):
            raise ConfigError(f"'fade.factor' must be a number in [0, 1), got {self.factor!r}")
        if isinstance(self.guard_velocity, bool) or not (
                float(self.guard_velocity) > 0 and math.isfinite(float(self.guard_velocity))):
            raise ConfigError(f"'fade.guard_velocity' must be a finite number > 0, got "
                              f"{self.guard_velocity!r}")
        if isinstance(self.guard_acceleration, bool) or not (
                float(self.guard_acceleration) > 0 and math.isfinite(float(self.guard_acceleration))):
            raise ConfigError(f"'fade.guard_acceleration' must be a finite number > 0, got "
                              f"{self.guard_acceleration!r}")
        if not self.after <= self.hold_after <= self.stop_after:
            raise ConfigError("'fade' needs after <= hold_after <= stop_after, got "
                              f"{self.after}, {self.hold_after}, {self.stop_after}")


@dataclass(frozen=True)
class JointLimits:
    """Joint position, velocity and acceleration limits (rad, rad/s, rad/s^2).

    Build it with :meth:`from_robot` to take positions and velocities from the URDF; URDFs carry
    no acceleration limit, so that one comes from the config (default 5 rad/s^2, 2.5 times the
    synthetic operators' peak of 2 rad/s^2, so a perfect link is never clamped).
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

    @classmethod
    def from_robot(cls, robot: Any = "niryo_one", acceleration: Any = 5.0,
                   velocity: Any = None) -> "JointLimits":
        """Limits of a robot model (name, URDF path or :class:`foreco.robot.Robot`)."""
        if not hasattr(robot, "velocity_limits"):
            from foreco.robot import load_robot

            robot = load_robot(robot)
        speed = robot.velocity_limits if velocity is None else velocity
        return cls(tuple(robot.lower), tuple(robot.upper), tuple(np.broadcast_to(speed, robot.n_joints)),
                   acceleration)


@dataclass(frozen=True)
class Rejoin:
    """Jerk-limited transition back to the real commands (ruckig).

    ``threshold`` is the largest joint distance (rad) at which the resumed command is executed
    directly; ``max_jerk`` (rad/s^3) bounds the transition's jerk; velocity and acceleration come
    from the policy's :class:`JointLimits`, which rejoin therefore needs: the transition may use
    ``share`` of them, the rest is left to the operator's own motion (see
    :class:`RejoinPlanner`). The transition ends when ruckig reports the error at zero, or once
    it is within ``settle`` rad on every joint and the limits allow executing the real command
    directly (the operator's acceleration keeps perturbing the error, so ruckig alone may never
    report zero).
    """

    threshold: float = 0.005
    max_jerk: tuple[float, ...] | float = 100.0
    share: float = 0.5
    settle: float = 1e-4

    def __post_init__(self) -> None:
        if isinstance(self.threshold, bool) or not (float(self.threshold) >= 0.0
                                                    and math.isfinite(float(self.threshold))):
            raise ConfigError(f"'rejoin.threshold' must be a finite number >= 0, got "
                              f"{self.threshold!r}")
        object.__setattr__(self, "max_jerk", _positive_floats("rejoin", "max_jerk", self.max_jerk))
        if isinstance(self.settle, bool) or not (math.isfinite(float(self.settle))
                                                 and float(self.settle) > 0.0):
            raise ConfigError(f"'rejoin.settle' must be a finite number > 0, got {self.settle!r}")
        if isinstance(self.share, bool) or not (0.0 < float(self.share) <= 1.0):
            raise ConfigError(f"'rejoin.share' must be a number in (0, 1], got {self.share!r}")


@dataclass(frozen=True)
class Piggyback:
    """Use the sender's own forecasts carried in each packet (``steps`` commands ahead)."""

    steps: int = 10

    def __post_init__(self) -> None:
        _positive_int("piggyback", "steps", self.steps)


@dataclass(frozen=True)
class RecoveryPolicy:
    """Which policy switches are on; ``RecoveryPolicy()`` is the paper's rule."""

    fade: Fade | None = None
    limits: JointLimits | None = None
    resync: bool = False
    rejoin: Rejoin | None = None
    piggyback: Piggyback | None = None

    def __post_init__(self) -> None:
        for name, kind in (("fade", Fade), ("limits", JointLimits), ("rejoin", Rejoin),
                           ("piggyback", Piggyback)):
            value = getattr(self, name)
            if value is not None and not isinstance(value, kind):
                raise ConfigError(f"'policy.{name}' must be a {kind.__name__} or None, "
                                  f"got {value!r}")
        if not isinstance(self.resync, bool):
            raise ConfigError(f"'policy.resync' must be true or false, got {self.resync!r}")
        if self.rejoin is not None and self.limits is None:
            raise ConfigError("'policy.rejoin' needs 'policy.limits' (the transition's velocity "
                              "and acceleration limits)")

    @property
    def is_plain(self) -> bool:
        """True when every switch is off (the paper's rule)."""
        return not (self.fade or self.limits or self.resync or self.rejoin or self.piggyback)

    def switches(self) -> tuple[str, ...]:
        """Names of the switches that are on."""
        return tuple(name for name in _SWITCHES if getattr(self, name))

    def label(self) -> str:
        """Short name, e.g. ``"plain"`` or ``"fade+limits+rejoin"``."""
        return "+".join(self.switches()) or "plain"

    def check_joints(self, d: int) -> None:
        """Raise ConfigError if the limits are for another number of joints."""
        if self.limits is not None and self.limits.n_joints != d:
            raise ConfigError(f"'policy.limits' are for {self.limits.n_joints} joints, the "
                              f"forecaster has {d}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (for config hashes and reports)."""
        return {name: (asdict(value) if hasattr(value, "__dataclass_fields__") else value)
                for name, value in ((n, getattr(self, n)) for n in _SWITCHES)}


def policy_from_mapping(mapping: Mapping[str, Any] | None, robot: Any = "niryo_one") -> RecoveryPolicy:
    """Build a policy from config data such as ``{"fade": {"after": 10}, "limits": {}}``.

    A switch is on when its key is present (``true`` or a table of options) and off when absent
    or ``false``. ``limits`` options: ``acceleration`` (rad/s^2), ``velocity`` (rad/s, default
    from the URDF) and ``robot`` (name or URDF path, default ``robot``).
    """
    if mapping is None:
        return RecoveryPolicy()
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"'policy' must be a table of switches, got {mapping!r}")
    unknown = sorted(set(mapping) - set(_SWITCHES))
    if unknown:
        raise ConfigError(f"unknown 'policy' switches {unknown}; choose from {list(_SWITCHES)}")
    parts: dict[str, Any] = {}
    for name, kind in (("fade", Fade), ("rejoin", Rejoin), ("piggyback", Piggyback)):
        options = _options(name, mapping.get(name, False))
        if options is not None:
            parts[name] = _build(name, kind, options)
    limit_options = _options("limits", mapping.get("limits", False))
    if limit_options is not None:
        limit_options = dict(limit_options)
        source = limit_options.pop("robot", robot)
        unknown = sorted(set(limit_options) - {"acceleration", "velocity"})
        if unknown:
            raise ConfigError(f"unknown 'policy.limits' options {unknown}")
        parts["limits"] = JointLimits.from_robot(source, **limit_options)
    resync = mapping.get("resync", False)
    if not isinstance(resync, bool):
        raise ConfigError(f"'policy.resync' must be true or false, got {resync!r}")
    return RecoveryPolicy(resync=resync, **parts)


def _options(name: str, value: Any) -> Mapping[str, Any] | None:
    if value is False or value is None:
        return None
    if value is True:
        return {}
    if isinstance(value, Mapping):
        return value
    raise ConfigError(f"'policy.{name}' must be true, false or a table of options, got {value!r}")


def _build(name: str, kind: type, options: Mapping[str, Any]) -> Any:
    known = set(kind.__dataclass_fields__)
    unknown = sorted(set(options) - known)
    if unknown:
        raise ConfigError(f"unknown 'policy.{name}' options {unknown}; choose from {sorted(known)}")
    return kind(**options)


# ---------------------------------------------------------------------------------------------
# the per-slot rules (numpy on one (d,) command; shared by every form)
# ---------------------------------------------------------------------------------------------
@dataclass
class LimitClamp:
    """Project a proposed command onto the set the limits allow, given the last two executed."""

    limits: JointLimits
    period_s: float
    _arrays: tuple[np.ndarray, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        lower, upper, velocity, acceleration = self.limits.arrays()
        step = acceleration * self.period_s
        self._arrays = (lower, upper, velocity, acceleration, step, step * step)

    def __call__(self, proposal: np.ndarray, last: np.ndarray, before: np.ndarray) -> np.ndarray:
        """The allowed command nearest to ``proposal`` (per joint).

        The velocity window is the intersection of the speed limit, the acceleration limit
        around the last velocity, and the speed from which the joint can still brake (at the
        acceleration limit) before its position limit: ``x + v T + v^2 / (2 a) <= upper``. If
        the previous state satisfied that bound the window is never empty (decelerating by
        ``a T`` keeps it); rounding is absorbed by preferring the brake and speed bounds.
        """
        lower, upper, vmax, amax, a_step, a_step2 = self._arrays
        period = self.period_s
        v_last = (last - before) / period
        room_up = np.maximum(upper - last, 0.0)
        room_down = np.maximum(last - lower, 0.0)
        brake_up = -a_step + np.sqrt(a_step2 + 2.0 * amax * room_up)
        brake_down = a_step - np.sqrt(a_step2 + 2.0 * amax * room_down)
        v_high = np.minimum(np.minimum(vmax, brake_up), v_last + a_step)
        v_low = np.maximum(np.maximum(-vmax, brake_down), v_last - a_step)
        v_low = np.minimum(v_low, v_high)  # empty window (rounding): the hard bounds win
        velocity = (proposal - last) / period
        inside = (velocity >= v_low) & (velocity <= v_high)
        # an allowed proposal passes bit for bit (last + v * T would round it)
        moved = np.where(inside, proposal, last + np.clip(velocity, v_low, v_high) * period)
        return np.clip(moved, lower, upper)


class RejoinPlanner:
    """A jerk-limited transition back to the real commands, one period at a time (ruckig,
    imported lazily).

    The transition is planned on the *error* ``e = x - c`` between the executed command and the
    operator's moving command: ruckig takes ``e`` (with its velocity and acceleration) to zero,
    time-optimally under ``share`` of the joint limits, and the slot executes ``c_i + e_i``.
    Chasing the moving command itself does not converge (aiming at its current position lags
    by ``v T``; extrapolating it over a long transition overshoots when the operator
    accelerates). With the rest of the limits left to the operator's own motion (peaks of
    0.34 rad/s and 2 rad/s^2 on the synthetic operators against 1 rad/s and 5 rad/s^2), the sum
    stays inside the limits; the limit clamp after it guarantees it. The error state starts
    from finite differences of the executed commands and then follows ruckig's own trajectory,
    so the step-wise and batch forms (which share the stream) plan the same transition.
    """

    def __init__(self, rejoin: Rejoin, limits: JointLimits, period_s: float) -> None:
        try:
            import ruckig
        except ImportError:
            raise ConfigError("'policy.rejoin' needs ruckig: pip install 'foreco[rejoin]'") from None
        d = limits.n_joints
        _, _, velocity, acceleration = limits.arrays()
        jerk = np.broadcast_to(np.asarray(rejoin.max_jerk), (d,))
        self._ruckig = ruckig
        self._otg = ruckig.Ruckig(d, period_s)
        self._input = ruckig.InputParameter(d)
        self._output = ruckig.OutputParameter(d)
        self._velocity = velocity * rejoin.share
        self._acceleration = acceleration * rejoin.share
        self._input.max_velocity = self._velocity.tolist()
        self._input.max_acceleration = self._acceleration.tolist()
        self._input.max_jerk = jerk.tolist()
        self._input.target_position = [0.0] * d
        self._input.target_velocity = [0.0] * d
        self._input.target_acceleration = [0.0] * d
        # each joint's error decays on its own, time-optimally
        self._input.synchronization = ruckig.Synchronization.No
        self._state: tuple[list, list, list] | None = None
        self._frame_known = False
        self.period_s = period_s
        self.threshold = rejoin.threshold

    @property
    def active(self) -> bool:
        """True between :meth:`start` and the end of the transition (or :meth:`stop`)."""
        return self._state is not None

    def stop(self) -> None:
        """Forget the transition (the next one starts from the executed commands again)."""
        self._state = None

    def start(self, executed: np.ndarray, command: np.ndarray,
              command_velocity: np.ndarray | None) -> None:
        """Begin from the last three executed commands (newest first) and the resumed command.

        ``command_velocity`` is None when the command before it was missed (then it counts as
        zero until it is known). The error at the previous slot is measured against where the
        command was then (``c - v_c * Omega``).
        """
        period = self.period_s
        known = np.zeros(len(command)) if command_velocity is None else command_velocity
        last, before, earlier = executed
        velocity = (last - before) / period - known
        accel = (last - 2.0 * before + earlier) / (period * period)
        error = last - (command - known * period)
        self._state = (error.tolist(), velocity.tolist(),
                       np.clip(accel, -self._acceleration, self._acceleration).tolist())
        self._frame_known = command_velocity is not None

    def step(self, command: np.ndarray,
             command_velocity: np.ndarray | None) -> tuple[np.ndarray, bool]:
        """The slot's command ``command + e`` and whether the error has reached zero.

        The first time the command's velocity becomes known (the slot after a resumed command
        that followed a miss), the error's velocity absorbs it, so the executed velocity
        ``v_c + de/dt`` stays continuous; ruckig brings an error velocity above its share of the
        limit back down. After that the executed command simply carries the operator's own
        motion plus the decaying error.
        """
        inp = self._input
        position, velocity, accel = self._state
        if not self._frame_known and command_velocity is not None:
            velocity = (np.asarray(velocity) - command_velocity).tolist()
            self._frame_known = True
        inp.current_position, inp.current_velocity = position, velocity
        inp.current_acceleration = accel
        result = self._otg.update(inp, self._output)
        if result == self._ruckig.Result.Finished:
            self._state = None
            return command.copy(), True
        if result != self._ruckig.Result.Working:  # cannot plan (not seen): restart next period
            self._state = None
            return command + np.array(inp.current_position), False
        out = self._output
        self._state = (list(out.new_position), list(out.new_velocity), list(out.new_acceleration))
        return command + np.array(out.new_position), False


def sender_forecasts(forecaster: Any, commands: np.ndarray, seq: int, steps: int) -> np.ndarray | None:
    """The ``steps`` forecasts the sender piggybacks on packet ``seq``, made from the true
    commands up to and including ``seq``; None before it has R commands."""
    lags = forecaster.history_length
    if seq + 1 < lags:
        return None
    return forecaster._predict_steps(np.array(commands[seq + 1 - lags:seq + 1]), steps)


def parse_variant(label: str, robot: Any = "niryo_one",
                  options: Mapping[str, Any] | None = None) -> tuple[str, RecoveryPolicy]:
    """Split a variant label ``"<model>[+switch...]"`` into a forecaster name and a policy.

    ``"var"`` is VAR with the paper's rule, ``"var+fade+limits+rejoin"`` turns three switches on
    with their options from ``options`` (a mapping like :func:`policy_from_mapping`'s; default
    options otherwise). ``rejoin`` brings ``limits`` with it, which it needs.
    """
    if not isinstance(label, str) or not label.strip("+"):
        raise ConfigError(f"a policy variant must be '<model>[+switch...]', got {label!r}")
    model, *switches = label.lower().split("+")
    unknown = sorted(set(switches) - set(_SWITCHES))
    if unknown:
        raise ConfigError(f"variant {label!r}: unknown switches {unknown}; choose from "
                          f"{list(_SWITCHES)}")
    options = dict(options or {})
    wanted = set(switches) | ({"limits"} if "rejoin" in switches else set())
    mapping = {name: options.get(name, True) for name in _SWITCHES if name in wanted}
    if "resync" in mapping:
        mapping["resync"] = True
    return model, policy_from_mapping(mapping, robot)
