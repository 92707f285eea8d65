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
    A guard drops a runaway forecast chain for the executed velocity (see :class:`Fade`). Past
    ``hold_after`` misses the slot holds (status HOLD); past
    ``stop_after`` misses it holds with status STOPPED, which a driver can act on (brake, alarm).
Limits
    What the policy executes in place of, or on the way back to, the real commands respects
    joint position, velocity and acceleration limits, measured as finite differences at the
    command period: ``|x_i - x_{i-1}| <= v_max * Omega`` and ``|x_i - 2 x_{i-1} + x_{i-2}| <=
    a_max * Omega**2``. The velocity bound also keeps the braking distance inside the position
    limits, so the set of allowed commands is never empty. An on-time command that follows two
    slots that executed their own real commands is the operator's own motion: it is executed as
    sent, and counted (``beyond_limits``) if the limits would have changed it, so on a perfect
    link every policy executes exactly the commands that were sent (see
    :mod:`foreco.recovery.limits`).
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

import dataclasses
import math
from dataclasses import asdict, dataclass
from typing import Any, Mapping

import numpy as np

from foreco.errors import ConfigError
from foreco.recovery.limits import JointLimits, LimitClamp, _positive_floats, _positive_int

__all__ = ["AUTO", "Calibration", "Fade", "JointLimits", "LimitClamp", "Piggyback",
           "RecoveryPolicy", "Rejoin", "RejoinPlanner", "Stabilise", "parse_variant",
           "policy_from_mapping", "policy_to_mapping", "sender_forecasts"]

_SWITCHES = ("fade", "limits", "resync", "rejoin", "piggyback", "stabilise")
#: the label switch that asks for a calibrated policy (:func:`foreco.recovery.calibrate`)
AUTO = "auto"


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

    ``coast`` (off by default; the calibrated ``auto`` policy turns it on): past ``after``
    misses the slot no longer reads the forecast chain at all; it keeps the velocity the arm
    had after the ``after``-th miss, decayed by ``factor`` each slot (``x_i = x_{i-1} +
    factor * (x_{i-1} - x_{i-2})``), so a chain that would diverge later in the burst is
    never evaluated. With ``after = 0`` the arm coasts from the first miss on the velocity of
    its last two executed commands. ``guard_window`` (off by default): the guard also checks
    every second difference of the window the forecaster reads, not only the proposal's, so
    a window that splices a burst's forecasts and the real commands that ended it (a jump no
    operator made) is never extrapolated.

    ``spread_limit`` (rad, off by default): fade starts earlier, at the first miss whose
    forecast spread (the forecaster's own along the burst, :meth:`~foreco.forecast.base.
    Forecaster.plan_with_spread`: largest over joints) is above it, if that comes before ``after``. The
    spread is known when the burst starts (a VAR's grows with the depth alone; a
    MotionMatch plan's depends on how much its matches disagree), so the rule is decided then.
    A forecaster that reports no spread is unaffected.
    """

    after: int = 10
    factor: float = 0.85
    hold_after: int = 40
    stop_after: int = 50
    guard_acceleration: float = 10.0
    guard_velocity: float = 1.0
    coast: bool = False
    guard_window: bool = False
    spread_limit: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.after, bool) or not isinstance(self.after, (int, np.integer)) \
                or self.after < 0:
            raise ConfigError(f"'fade.after' must be an int >= 0, got {self.after!r}")
        for name in ("coast", "guard_window"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"'fade.{name}' must be true or false, got "
                                  f"{getattr(self, name)!r}")
        if isinstance(self.hold_after, bool) or not isinstance(self.hold_after, (int, np.integer)) \
                or self.hold_after < 0:
            raise ConfigError(f"'fade.hold_after' must be an int >= 0, got {self.hold_after!r}")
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
        if self.spread_limit is not None and (
                isinstance(self.spread_limit, bool)
                or not isinstance(self.spread_limit, (int, float, np.integer, np.floating))
                or not (math.isfinite(float(self.spread_limit)) and float(self.spread_limit) > 0)):
            raise ConfigError(f"'fade.spread_limit' must be a finite number > 0 (rad) or "
                              f"absent, got {self.spread_limit!r}")
        if not self.after <= self.hold_after <= self.stop_after:
            raise ConfigError("'fade' needs after <= hold_after <= stop_after, got "
                              f"{self.after}, {self.hold_after}, {self.stop_after}")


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
class Stabilise:
    """Anchor a linear forecast at the newest pose and damp its velocity dynamics.

    A constant window then forecasts itself (no drift of a resting arm), and the spectral
    radius of the forecast's velocity dynamics is at most ``max_radius`` (1.0: anchoring
    only). See :mod:`foreco.recovery.stability`. A forecaster without a linear form is anchored
    by forecasting twice (``p = x + f(window) - f(x, ..., x)``); it cannot be damped.
    """

    max_radius: float = 1.0

    def __post_init__(self) -> None:
        if isinstance(self.max_radius, bool) or not (0.0 <= float(self.max_radius) <= 1.0):
            raise ConfigError(f"'stabilise.max_radius' must be a number in [0, 1], got "
                              f"{self.max_radius!r}")


@dataclass(frozen=True)
class Calibration:
    """What :func:`foreco.recovery.calibrate` measured and chose (kept with the policy).

    ``pending`` marks a policy a label asked to calibrate (``"var+auto"``) before any data was
    seen; such a policy cannot run. The curves are mean squared joint errors (rad^2, summed over
    joints) after k = 1 .. len consecutive misses, from clean windows of the validation data.
    """

    pending: bool = False
    period_s: float | None = None
    data_hash: str | None = None
    windows: int = 0
    chain: tuple[float, ...] = ()
    hold: tuple[float, ...] = ()
    chosen: tuple[float, ...] = ()
    max_radius: float | None = None
    velocity_radius: float | None = None
    note: str = ""
    #: the chosen curve's mean ratio to Hold's over k = 1 .. len (1.0: Hold itself)
    score: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Calibration":
        """Inverse of :meth:`to_dict`; raises ConfigError on unknown keys."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"'policy.calibration' must be a table, got {data!r}")
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise ConfigError(f"unknown 'policy.calibration' keys {unknown}")
        values = {k: (tuple(float(x) for x in v) if isinstance(v, list) else v)
                  for k, v in data.items()}
        return cls(**values)


@dataclass(frozen=True)
class RecoveryPolicy:
    """Which policy switches are on; ``RecoveryPolicy()`` is the paper's rule.

    ``calibration`` is set on a policy :func:`foreco.recovery.calibrate` built (label
    ``"auto"``), with what it measured.
    """

    fade: Fade | None = None
    limits: JointLimits | None = None
    resync: bool = False
    rejoin: Rejoin | None = None
    piggyback: Piggyback | None = None
    stabilise: Stabilise | None = None
    calibration: Calibration | None = None

    def __post_init__(self) -> None:
        for name, kind in (("fade", Fade), ("limits", JointLimits), ("rejoin", Rejoin),
                           ("piggyback", Piggyback), ("stabilise", Stabilise),
                           ("calibration", Calibration)):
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
        return not (self.fade or self.limits or self.resync or self.rejoin or self.piggyback
                    or self.stabilise or self.calibration)

    @property
    def pending(self) -> bool:
        """True for an ``auto`` policy that still has to be calibrated."""
        return self.calibration is not None and self.calibration.pending

    def switches(self) -> tuple[str, ...]:
        """Names of the switches that are on."""
        return tuple(name for name in _SWITCHES if getattr(self, name))

    def label(self) -> str:
        """Short name, e.g. ``"plain"``, ``"fade+limits+rejoin"`` or ``"auto"``."""
        if self.calibration is not None:
            return AUTO
        return "+".join(self.switches()) or "plain"

    def check_joints(self, d: int) -> None:
        """Raise ConfigError if the limits are for another number of joints."""
        if self.limits is not None and self.limits.n_joints != d:
            raise ConfigError(f"'policy.limits' are for {self.limits.n_joints} joints, the "
                              f"forecaster has {d}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (for config hashes and reports)."""
        out = {name: (asdict(value) if hasattr(value, "__dataclass_fields__") else value)
               for name, value in ((n, getattr(self, n)) for n in _SWITCHES)}
        if self.calibration is not None:
            out["calibration"] = self.calibration.to_dict()
        return out


def policy_to_mapping(policy: RecoveryPolicy) -> dict[str, Any]:
    """The mapping :func:`policy_from_mapping` rebuilds ``policy`` from (JSON/TOML data:
    explicit limits, every option, the calibration record)."""
    out: dict[str, Any] = {}
    for name in ("fade", "rejoin", "piggyback", "stabilise"):
        value = getattr(policy, name)
        if value is not None:
            out[name] = {k: (list(v) if isinstance(v, tuple) else v)
                         for k, v in asdict(value).items()}
    if policy.limits is not None:
        out["limits"] = policy.limits.to_mapping()
    if policy.resync:
        out["resync"] = True
    if policy.calibration is not None:
        out["calibration"] = policy.calibration.to_dict()
    return out


def policy_from_mapping(mapping: Mapping[str, Any] | None, robot: Any = "niryo_one",
                        limits: JointLimits | None = None) -> RecoveryPolicy:
    """Build a policy from config data such as ``{"fade": {"after": 10}, "limits": {}}``.

    A switch is on when its key is present (``true`` or a table of options) and off when absent
    or ``false``. ``limits`` may also be a :class:`JointLimits`. ``limits`` options:
    ``acceleration`` (rad/s^2), ``velocity`` (rad/s, default from the URDF), ``robot`` (name,
    URDF path or Robot, default ``robot``), or the explicit ``lower`` and ``upper`` (with
    ``velocity`` and ``acceleration``: :meth:`JointLimits.to_mapping`). Without explicit
    values the base is ``limits`` when given (e.g. :meth:`JointLimits.for_data`), else
    :meth:`JointLimits.from_robot`; ``acceleration``/``velocity`` replace the base's.
    """
    if mapping is None:
        return RecoveryPolicy()
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"'policy' must be a table of switches, got {mapping!r}")
    unknown = sorted(set(mapping) - set(_SWITCHES) - {"calibration"})
    if unknown:
        raise ConfigError(f"unknown 'policy' switches {unknown}; choose from {list(_SWITCHES)}")
    parts: dict[str, Any] = {}
    if mapping.get("calibration") is not None:
        parts["calibration"] = Calibration.from_dict(mapping["calibration"])
    for name, kind in (("fade", Fade), ("rejoin", Rejoin), ("piggyback", Piggyback),
                       ("stabilise", Stabilise)):
        options = _options(name, mapping.get(name, False))
        if options is not None:
            parts[name] = _build(name, kind, options)
    if limits is not None and not isinstance(limits, JointLimits):
        raise ConfigError(f"'limits' must be a JointLimits or None, got {limits!r}")
    value = mapping.get("limits", False)
    if isinstance(value, JointLimits):
        parts["limits"] = value
    elif (limit_options := _options("limits", value)) is not None:
        parts["limits"] = _limits_from_options(dict(limit_options), robot, limits)
    resync = mapping.get("resync", False)
    if not isinstance(resync, bool):
        raise ConfigError(f"'policy.resync' must be true or false, got {resync!r}")
    return RecoveryPolicy(resync=resync, **parts)


def _limits_from_options(options: dict[str, Any], robot: Any,
                         base: JointLimits | None) -> JointLimits:
    unknown = sorted(set(options) - {"acceleration", "velocity", "robot", "lower", "upper"})
    if unknown:
        raise ConfigError(f"unknown 'policy.limits' options {unknown}")
    if "lower" in options or "upper" in options:
        missing = sorted({"lower", "upper", "velocity", "acceleration"} - set(options))
        if missing or "robot" in options:
            raise ConfigError("'policy.limits' with explicit 'lower'/'upper' needs 'velocity' and "
                              f"'acceleration' and no 'robot' (missing {missing})")
        return JointLimits(**options)
    source = options.pop("robot", None)
    if base is None or source is not None:
        return JointLimits.from_robot(robot if source is None else source, **options)
    if not options:
        return base
    return dataclasses.replace(base, **{k: _positive_floats("limits", k, v, base.n_joints)
                                        for k, v in options.items()})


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
                  options: Mapping[str, Any] | None = None,
                  limits: JointLimits | None = None) -> tuple[str, RecoveryPolicy]:
    """Split a variant label ``"<model>[+switch...]"`` into a forecaster name and a policy.

    ``"var"`` is VAR with the paper's rule, ``"var+fade+limits+rejoin"`` turns three switches on
    with their options from ``options`` (a mapping like :func:`policy_from_mapping`'s; default
    options otherwise). ``rejoin`` brings ``limits`` with it, which it needs. ``limits`` (e.g.
    :meth:`JointLimits.for_data`) is the base of the ``limits`` switch instead of the robot's
    URDF limits (see :func:`policy_from_mapping`).
    """
    if not isinstance(label, str) or not label.strip("+"):
        raise ConfigError(f"a policy variant must be '<model>[+switch...]', got {label!r}")
    model, *switches = label.lower().split("+")
    if AUTO in switches:
        if switches != [AUTO]:
            raise ConfigError(f"variant {label!r}: 'auto' is a whole policy (calibrated fade, "
                              f"limits and stabilise); use '{model}+auto' alone")
        return model, RecoveryPolicy(calibration=Calibration(pending=True))
    unknown = sorted(set(switches) - set(_SWITCHES))
    if unknown:
        raise ConfigError(f"variant {label!r}: unknown switches {unknown}; choose from "
                          f"{list(_SWITCHES) + [AUTO]}")
    options = dict(options or {})
    wanted = set(switches) | ({"limits"} if "rejoin" in switches else set())
    mapping = {name: options.get(name, True) for name in _SWITCHES if name in wanted}
    if "resync" in mapping:
        mapping["resync"] = True
    return model, policy_from_mapping(mapping, robot, limits)
