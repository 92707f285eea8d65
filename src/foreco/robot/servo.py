"""Emulated robot driver: a per-joint PID servo with velocity and acceleration limits.

(The model lives in the robot layer so that the experiments can drive an arm with it; the
runtime imports it from here, and :mod:`foreco.runtime.servo` re-exports it.)

The robot receives one joint-position command every ``period_s`` (the paper's Omega = 20 ms)
and its joint trajectory controller drives each joint towards the latest command with a PID.
:class:`ServoModel` emulates that loop so that the runtime and the experiments can execute a
command stream the way the Niryo One does, including the transient the FoReCo paper reports
(sec. "Jammed experimental evaluation"): after the commands were repeated for about a second
and then resume far away, "the Niryo One ROS MoveIt PID controller takes around 400 ms to
stabilize the trajectory".

Model (per joint, all joints independent)
-----------------------------------------
* **Set-point.** Zero-order hold: command ``c_k`` is the set-point ``r`` for the whole period
  ``k``, as a trajectory controller that receives one point per period holds it. Its desired
  velocity is the slope of the stream, ``rd = clip((c_k - c_{k-1}) / period_s, +-v_max)``
  (what a joint trajectory controller interpolating between the points computes), or 0 with
  ``velocity_feedforward=False``.
* **PID -> acceleration demand** on a unit-inertia joint (a double integrator, i.e. a
  computed-torque loop), in the form of ROS' ``control_toolbox::Pid`` called with
  ``error = r - q`` and ``error_dot = rd - v``::

      u = kp * (r - q) + ki * I + kd * (rd - v),      dI/dt = r - q

  A held set-point (``rd = 0``) makes the D term a derivative on the measurement: no
  derivative kick when the set-point jumps.
* **Actuator saturation.** ``u`` is clipped to ``+-max_acceleration``, the new velocity to
  ``+-max_velocity``, and the position integrates the new velocity (semi-implicit Euler,
  internal step ``h = step_s``, default 1 ms; ``period_s`` must be a multiple of it)::

      a = clip(u, -a_max, a_max);  v' = clip(v + a h, -v_max, v_max);  q' = q + v' h

  so every internal step obeys ``|v'| <= v_max`` and ``|v' - v| <= a_max h`` exactly.
* **Anti-windup**, two standard mechanisms. *Clamping* (conditional integration, as in
  MATLAB's PID block): while the actuator saturates (``u`` or the velocity clipped) and the
  error pushes further in the same direction, the integral is frozen. *Integral clamp*
  (``i_clamp`` of ``control_toolbox::Pid``): ``|ki * I| <= integral_clamp`` (default
  ``max_acceleration``: the integral alone never asks for more than the actuator can give).

Default gains: pole placement
-----------------------------
Unsaturated and with a held set-point, the loop from ``r`` to ``q`` is
``(kp s + ki) / (s^3 + kd s^2 + kp s + ki)``. The defaults (:func:`pid_gains`) put the three
closed-loop poles on one real pole ``-w_n``, ``(s + w_n)^3``: the critically damped
third-order loop, the fastest placement without oscillatory poles::

    kp = 3 w_n^2,  ki = w_n^3,  kd = 3 w_n

with ``w_n = 2 pi * 1 Hz`` (:data:`DEFAULT_NATURAL_FREQUENCY`). Why 1 Hz: a position loop must
be faster than the motion it follows (foreco's synthetic operator moves at <= 0.5 Hz), and a
sampled loop is kept below a tenth of its rate (the Niryo One's ros_control hardware loop
runs at 25 Hz, ``niryo_one_driver/config/niryo_one_controllers.yaml`` in niryo_one_ros), so
1-2.5 Hz; 1 Hz is the conservative end, typical of a geared hobby-grade arm. The gains were
chosen by this rule, not tuned to the paper's 400 ms. For a held set-point the linear loop
settles a step (2 %) in ``7.9 / w_n`` = 1.26 s with 25 % overshoot (a PID on a double
integrator must overshoot a step: the integral of its error is zero); with the one-period
velocity feed-forward of the jump, measured: 0.98 s and 24 % for a 1 mrad step, 1.24 s and
19 % for a 0.04 rad jog step. A ramp is followed without steady-state error. Large steps
saturate the actuator: the linear law brakes later than ``a_max`` allows, so it overshoots,
by an amount that, thanks to the anti-windup, no longer grows with the step size (0.105 rad
with the defaults).

Default limits
--------------
* ``max_velocity``: the URDF ``<limit velocity>`` of ``robot`` (Niryo One: 1.0 rad/s on every
  joint, :func:`foreco.robot.load_robot`).
* ``max_acceleration``: 2.0 rad/s^2 on every joint (:data:`DEFAULT_MAX_ACCELERATION`), the arm
  model of :func:`foreco.data.synthetic.synthetic_operator`, so that the streams generated
  there are feasible for the servo (it follows them with about 2 mrad RMS error). For
  reference, Niryo's MoveIt planning limits for the Niryo One are 1.0-1.5 rad/s^2
  (``ned_ros``, ``config/one/joint_limits.yaml``) and the original ``niryo_one_ros`` MoveIt
  configuration sets none; a planning limit is a lower bound on what the motors can do.

Settling after a hold (measured with the defaults)
--------------------------------------------------
:func:`hold_step_response` holds the command for ``hold_s``, then steps it. A 0.5 rad step
after a 1 s hold settles into the 2 % band (10 mrad) 1.52 s after the step, with 0.105 rad
of overshoot; a 0.04 rad jog step settles in 1.24 s. The motion alone takes >= 1 s (0.5 rad
at <= 1 rad/s and 2 rad/s^2), so no controller within these limits settles a 0.5 rad jump
in the paper's ~400 ms: either the paper's jump was smaller, or the arm is faster than its
URDF says, or its loop is faster than 1 Hz (a 3 Hz loop settles a 0.04 rad step in 0.46 s).

Examples
--------
>>> servo = ServoModel()
>>> q, v = servo.run(np.full((150, 6), 0.1))       # 3 s of a held 0.1 rad command
>>> q.shape, bool(abs(q[-1, 0] - 0.1) < 0.002)
((150, 6), True)
"""


from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from foreco.errors import ConfigError, DataError
from foreco.robot.servo_analysis import settling_time
from foreco.robot.servo_kernels import (_bounds, _number, _show, command_rate, resolve_engine,
                                        servo_kernel)

__all__ = [
    "DEFAULT_MAX_ACCELERATION",
    "DEFAULT_NATURAL_FREQUENCY",
    "HoldStepResponse",
    "JointState",
    "ServoConfig",
    "ServoModel",
    "hold_step_response",
    "internal_step_s",
    "pid_gains",
    "settling_time",
]

#: Natural frequency of the default closed loop, rad/s (1 Hz); see the module docstring.
DEFAULT_NATURAL_FREQUENCY = 2.0 * math.pi
#: Default acceleration limit of every joint, rad/s^2 (foreco's synthetic arm model).
DEFAULT_MAX_ACCELERATION = 2.0


def internal_step_s(period_s: float, target_s: float = 0.001) -> float:
    """The internal step closest to ``target_s`` that divides ``period_s`` into whole steps.

    ``target_s`` itself when it divides the period (20 ms: 20 steps of 1 ms), else
    ``period_s / round(period_s / target_s)`` (15 fps: 66.7 ms = 67 steps of 0.995 ms): the
    ``step_s`` to give :class:`ServoConfig` for a recording's own period.
    """
    period = _number(period_s, "period_s")
    target = _number(target_s, "target_s")
    substeps = max(1, round(period / target))
    return target if math.isclose(substeps * target, period, rel_tol=1e-9) else period / substeps


def pid_gains(natural_frequency: float) -> tuple[float, float, float]:
    """Gains that place the three closed-loop poles at ``-natural_frequency``.

    Parameters
    ----------
    natural_frequency : float
        ``w_n`` in rad/s, > 0.

    Returns
    -------
    (kp, ki, kd) : tuple of float
        ``(3 w_n^2, w_n^3, 3 w_n)``: ``s^3 + kd s^2 + kp s + ki = (s + w_n)^3``.
    """
    w = _number(natural_frequency, "natural_frequency")
    return 3.0 * w * w, w ** 3, 3.0 * w


class JointState(NamedTuple):
    """Joint positions (rad) and velocities (rad/s), each an ndarray of shape (d,)."""

    positions: np.ndarray
    velocities: np.ndarray


class _Resolved(NamedTuple):
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    max_velocity: np.ndarray
    max_acceleration: np.ndarray
    integral_limit: np.ndarray       # bound on |I| (not on ki * I); 0 where ki == 0
    initial_position: np.ndarray
    substeps: int


@dataclass(frozen=True)
class ServoConfig:
    """Parameters of :class:`ServoModel`; validated on construction.

    Every per-joint field takes a number (the same for all joints) or a sequence of
    ``n_joints`` numbers.

    Parameters
    ----------
    n_joints : int
        Number of joints d, >= 1.
    period_s : float
        Command period Omega in seconds (default 0.02).
    step_s : float
        Internal integration step in seconds (default 0.001); ``period_s`` must be a whole
        multiple of it.
    natural_frequency : float
        ``w_n`` (rad/s) of the pole-placement rule :func:`pid_gains`, used for every gain
        left ``None``.
    kp, ki, kd : float or sequence of float, optional
        PID gains (1/s^2, 1/s^3, 1/s) of the acceleration demand; ``kp > 0``, ``ki >= 0``,
        ``kd > 0`` and ``kd * kp > ki`` (Routh-Hurwitz), and the loop discretised at
        ``step_s`` must be stable.
    max_velocity : float or sequence of float, optional
        Velocity limits (rad/s, > 0, ``inf`` allowed); default: the URDF limits of ``robot``.
    max_acceleration : float or sequence of float
        Acceleration limits (rad/s^2, finite, > 0).
    integral_clamp : float or sequence of float, optional
        Bound on the integral term ``|ki * I|`` (rad/s^2, >= 0, ``inf`` disables it);
        default: ``max_acceleration``.
    conditional_integration : bool
        Freeze the integral while the actuator saturates in the direction of the error.
    velocity_feedforward : bool
        Desired velocity of the D term: the slope of the last two commands, clipped to
        ``max_velocity`` (True), or zero, i.e. pure derivative on the measurement (False).
    initial_position : float or sequence of float
        Pose at rest before the first command (rad).
    robot : str
        Bundled model or URDF path whose velocity limits are the default ``max_velocity``
        (read only when ``max_velocity`` is None; its joint count must be ``n_joints``).
    """

    n_joints: int = 6
    period_s: float = 0.02
    step_s: float = 0.001
    natural_frequency: float = DEFAULT_NATURAL_FREQUENCY
    kp: Any = None
    ki: Any = None
    kd: Any = None
    max_velocity: Any = None
    max_acceleration: Any = DEFAULT_MAX_ACCELERATION
    integral_clamp: Any = None
    conditional_integration: bool = True
    velocity_feedforward: bool = True
    initial_position: Any = 0.0
    robot: str = "niryo_one"

    def __post_init__(self) -> None:
        object.__setattr__(self, "_resolved", self._resolve())

    # ------------------------------------------------------------------ validation
    def _per_joint(self, value: Any, name: str, **kwargs: Any) -> np.ndarray:
        d = self.n_joints
        if np.ndim(value) == 0:
            return np.full(d, _number(value, name, **kwargs))
        items = list(np.asarray(value, dtype=object).ravel()) if np.ndim(value) == 1 else None
        if items is None or len(items) != d:
            raise ConfigError(f"'{name}' must be a number or {d} numbers (one per joint), "
                              f"got {_show(value)}")
        try:
            return np.array([_number(v, name, **kwargs) for v in items])
        except ConfigError:
            each = _bounds(kwargs.get("positive", True), kwargs.get("allow_inf", False))
            raise ConfigError(f"'{name}' must hold {d} values, each a {each}, "
                              f"got {_show(value)}") from None

    def _resolve(self) -> _Resolved:
        if isinstance(self.n_joints, bool) or not isinstance(self.n_joints, (int, np.integer)) \
                or self.n_joints < 1:
            raise ConfigError(f"'n_joints' must be an int >= 1, got {_show(self.n_joints)}")
        period = _number(self.period_s, "period_s")
        step = _number(self.step_s, "step_s")
        if step > period:
            raise ConfigError(f"'step_s' must be <= 'period_s' ({period!r}), got {self.step_s!r}")
        substeps = round(period / step)
        if abs(substeps * step - period) > 1e-9 * period:
            raise ConfigError(f"'step_s' must divide 'period_s' ({period!r}) into whole "
                              f"steps, got {self.step_s!r}")
        rule = pid_gains(self.natural_frequency)
        gains = []
        for name, default in zip(("kp", "ki", "kd"), rule):
            value = getattr(self, name)
            gains.append(self._per_joint(default if value is None else value, name,
                                         positive=(name != "ki")))
        kp, ki, kd = gains
        unstable = kd * kp <= ki
        if unstable.any():
            j = int(np.flatnonzero(unstable)[0])
            raise ConfigError(f"'ki' must be < kd * kp (Routh-Hurwitz) for a stable loop; joint "
                              f"{j} has kp={kp[j]:.6g}, ki={ki[j]:.6g}, kd={kd[j]:.6g}")
        for j in range(self.n_joints):
            radius = _spectral_radius(kp[j], ki[j], kd[j], step)
            if not radius < 1.0:
                raise ConfigError(f"'step_s' = {step!r} is too coarse for the gains of joint "
                                  f"{j} (kp={kp[j]:.6g}, ki={ki[j]:.6g}, kd={kd[j]:.6g}): the "
                                  f"discretised loop is unstable (spectral radius {radius:.4g})")
        if self.max_velocity is None:
            vmax = self._urdf_velocity_limits()
        else:
            vmax = self._per_joint(self.max_velocity, "max_velocity", allow_inf=True)
        amax = self._per_joint(self.max_acceleration, "max_acceleration")
        if self.integral_clamp is None:
            clamp = amax
        else:
            clamp = self._per_joint(self.integral_clamp, "integral_clamp", positive=False,
                                    allow_inf=True)
        for name in ("conditional_integration", "velocity_feedforward"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ConfigError(f"'{name}' must be a bool, got {_show(getattr(self, name))}")
        initial = self._per_joint(self.initial_position, "initial_position", positive=None)
        with np.errstate(divide="ignore", invalid="ignore"):
            limit = np.where(ki > 0, clamp / np.where(ki > 0, ki, 1.0), 0.0)
        return _Resolved(kp, ki, kd, vmax, amax, limit, initial, int(substeps))

    def _urdf_velocity_limits(self) -> np.ndarray:
        from foreco.robot import load_robot

        try:
            robot = load_robot(self.robot)
        except ConfigError as exc:
            raise ConfigError(f"'robot' = {self.robot!r} gives no velocity limits: {exc}") from exc
        if robot.n_joints != self.n_joints:
            raise ConfigError(f"'max_velocity' is None, so the velocity limits come from "
                              f"'robot' = {self.robot!r}, which has {robot.n_joints} joints, "
                              f"but 'n_joints' is {self.n_joints!r}; give 'max_velocity'")
        return np.array(robot.velocity_limits, dtype=np.float64)

    # ------------------------------------------------------------------ resolved values
    @property
    def gains(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(kp, ki, kd)``, each an ndarray of shape (d,)."""
        r = self._resolved
        return r.kp.copy(), r.ki.copy(), r.kd.copy()

    @property
    def velocity_limits(self) -> np.ndarray:
        """Resolved velocity limits (rad/s), ndarray of shape (d,)."""
        return self._resolved.max_velocity.copy()

    @property
    def acceleration_limits(self) -> np.ndarray:
        """Resolved acceleration limits (rad/s^2), ndarray of shape (d,)."""
        return self._resolved.max_acceleration.copy()

    @property
    def substeps(self) -> int:
        """Internal steps per command period, ``period_s / step_s``."""
        return self._resolved.substeps


def _spectral_radius(kp: float, ki: float, kd: float, h: float) -> float:
    """Spectral radius of one unsaturated internal step on the state ``(q, v, I)``.

    With ``ki == 0`` the integral does not act and only ``(q, v)`` count.
    """
    a = np.array([[1.0 - h * h * kp, h * (1.0 - h * kd), h * h * ki],
                  [-h * kp, 1.0 - h * kd, h * ki],
                  [-h, 0.0, 1.0]])
    if ki == 0:
        a = a[:2, :2]
    return float(np.max(np.abs(np.linalg.eigvals(a))))


class ServoModel:
    """Per-joint PID servo that executes one joint-position command per period.

    See the module docstring for the model. The state (positions, velocities, PID integrals,
    set-point) persists across :meth:`step` and :meth:`run` calls; :meth:`reset` restores the
    initial pose at rest.

    Parameters
    ----------
    config : ServoConfig, optional
        Defaults to ``ServoConfig()`` (Niryo One, 6 joints, 20 ms commands, 1 ms steps).
    engine : {"auto", "numba", "numpy"}
        ``"numpy"`` loops over internal steps in Python, vectorised across joints (about
        0.5 s for 30 s of 50 Hz commands at 1 ms steps); ``"numba"`` runs a compiled scalar
        kernel with the same operations (bit-identical results); ``"auto"`` picks numba when
        it is installed.

    Attributes
    ----------
    n_rejected : int
        Commands :meth:`step` rejected (wrong shape or non-finite) since the last reset.
    """

    def __init__(self, config: ServoConfig | None = None, *, engine: str = "auto") -> None:
        if config is None:
            config = ServoConfig()
        if not isinstance(config, ServoConfig):
            raise ConfigError(f"'config' must be a ServoConfig, got {type(config).__name__}")
        self.config = config
        self.engine = resolve_engine(engine)
        self._p: _Resolved = config._resolved  # type: ignore[attr-defined]
        self.reset()
        if self.engine == "numba":      # compile (or load the cache) now, not in the hot path
            self._advance(np.empty((0, self.n_joints)), np.empty((0, self.n_joints)), 1)

    def __repr__(self) -> str:
        return (f"ServoModel(n_joints={self.n_joints}, period_s={self.config.period_s!r}, "
                f"engine={self.engine!r})")

    @property
    def n_joints(self) -> int:
        """Number of joints d."""
        return self.config.n_joints

    @property
    def period_s(self) -> float:
        """Command period Omega (s)."""
        return float(self.config.period_s)

    @property
    def state(self) -> JointState:
        """Current positions and velocities (copies)."""
        return JointState(self._q.copy(), self._v.copy())

    @property
    def setpoint(self) -> np.ndarray:
        """The set-point being held (the last accepted command), ndarray of shape (d,)."""
        return self._r.copy()

    @property
    def integral(self) -> np.ndarray:
        """PID integral states ``I`` (rad s), ndarray of shape (d,)."""
        return self._i.copy()

    def reset(self, position: Any = None) -> None:
        """Rest at ``position`` (default: the configured initial pose), integrals cleared.

        Parameters
        ----------
        position : array_like of shape (d,), optional
            Pose to rest at; it also becomes the held set-point.
        """
        if position is None:
            q = self._p.initial_position.copy()
        else:
            q = np.array(position, dtype=np.float64)
            if q.shape != (self.n_joints,) or not np.isfinite(q).all():
                raise ConfigError(f"'position' must be {self.n_joints} finite joint values, "
                                  f"got {_show(position)}")
        self._q = q
        self._v = np.zeros(self.n_joints)
        self._i = np.zeros(self.n_joints)
        self._r = q.copy()
        self.n_rejected = 0

    def step(self, command: Any, dt: float | None = None) -> JointState:
        """Hold ``command`` as the set-point for ``dt`` and return the state at its end.

        The hot path: a command of the wrong shape or with non-finite values is rejected and
        counted in :attr:`n_rejected`, and the servo keeps its last set-point; it never raises
        for a bad command.

        Parameters
        ----------
        command : array_like of shape (d,) or None
            Commanded joint positions (rad); ``None`` keeps the last set-point (not counted).
        dt : float, optional
            Duration in seconds, a whole multiple of ``step_s``; default ``period_s``.

        Returns
        -------
        JointState
            Positions and velocities after ``dt``.
        """
        substeps = self._p.substeps if dt is None else self._substeps(dt)
        if command is not None:
            try:
                target = np.asarray(command, dtype=np.float64)
                ok = target.shape == (self.n_joints,) and bool(np.isfinite(target).all())
            except (TypeError, ValueError):
                ok = False
            if ok:
                rate = self._command_rate(target[None, :], self._r[None, :])
                self._r = target.copy()
            else:
                self.n_rejected += 1
                rate = np.zeros((1, self.n_joints))
        else:
            rate = np.zeros((1, self.n_joints))
        if substeps:
            q, v = self._advance(self._r[None, :], rate, substeps)
            return JointState(q[0], v[0])
        return self.state

    def run(self, commands: Any, *, return_integral: bool = False) -> tuple[np.ndarray, ...]:
        """Execute a command stream, one command per period.

        Parameters
        ----------
        commands : array_like of shape (T, d)
            Command ``k`` is the set-point during period ``k`` (zero-order hold).
        return_integral : bool
            Also return the PID integral states (the third component of the servo's state,
            which :class:`foreco.robot.arm.ReferenceArm` restarts windows from).

        Returns
        -------
        positions, velocities : ndarray of shape (T, d)
            Row ``k`` is the state at the end of period ``k``, i.e. ``(k + 1) * period_s``
            after the first command took effect. The servo's state advances accordingly.
        integrals : ndarray of shape (T, d)
            Only with ``return_integral``: the integrals ``I`` at the same instants.

        Raises
        ------
        DataError
            ``commands`` is not a non-empty (T, d) array of finite numbers.
        """
        try:
            array = np.asarray(commands, dtype=np.float64)
        except (TypeError, ValueError):
            raise DataError(f"'commands' must be a numeric array of shape (T, {self.n_joints})"
                            ) from None
        if array.ndim != 2 or array.shape[1] != self.n_joints or array.shape[0] < 1:
            raise DataError(f"'commands' must have shape (T, {self.n_joints}) with T >= 1, "
                            f"got shape {array.shape}")
        bad = ~np.isfinite(array)
        if bad.any():
            row, col = (int(x) for x in np.argwhere(bad)[0])
            raise DataError(f"'commands' row {row}, column {col} is not finite: "
                            f"{array[row, col]!r}")
        previous = np.vstack([self._r[None, :], array[:-1]])
        states = self._advance(array, self._command_rate(array, previous), self._p.substeps,
                               record_integral=bool(return_integral))
        self._r = array[-1].copy()
        return states if return_integral else states[:2]

    # ------------------------------------------------------------------ internals
    def _command_rate(self, command: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Desired velocity of the D term: the slope between successive commands, clipped."""
        return command_rate(command, previous, self.period_s, self._p.max_velocity,
                            self.config.velocity_feedforward)

    def _substeps(self, dt: Any) -> int:
        seconds = _number(dt, "dt", positive=False)
        h = float(self.config.step_s)
        n = round(seconds / h)
        if abs(n * h - seconds) > 1e-9 * max(seconds, h):
            raise ConfigError(f"'dt' must be a whole multiple of 'step_s' ({h!r}), got {dt!r}")
        return int(n)

    def _advance(self, setpoints: np.ndarray, rates: np.ndarray, substeps: int,
                 record_integral: bool = False) -> tuple[np.ndarray, ...]:
        """Integrate ``substeps`` internal steps per row of ``setpoints``; updates the state.
        Returns ``(positions, velocities)``, and the integrals with ``record_integral``."""
        p = self._p
        args = (np.ascontiguousarray(setpoints), np.ascontiguousarray(rates), int(substeps),
                float(self.config.step_s),
                p.kp, p.ki, p.kd, p.max_acceleration, p.max_velocity, p.integral_limit,
                bool(self.config.conditional_integration))
        q, v, integ = self._q.copy(), self._v.copy(), self._i.copy()
        out_q = np.empty(setpoints.shape)
        out_v = np.empty(setpoints.shape)
        out_i = np.empty(setpoints.shape if record_integral else (0, self.n_joints))
        servo_kernel(self.engine)(*args, q, v, integ, out_q, out_v, out_i)
        self._q, self._v, self._i = q, v, integ
        return (out_q, out_v, out_i) if record_integral else (out_q, out_v)


# ---------------------------------------------------------------------------------------------
# settling after a hold (next to ServoModel, which it runs; settling_time: servo_analysis)
# ---------------------------------------------------------------------------------------------
class HoldStepResponse(NamedTuple):
    """Result of :func:`hold_step_response` (joint 0 of the servo)."""

    settling_time_s: float   #: 2 % (``band``) settling time after the step
    overshoot_rad: float     #: largest excursion beyond the target, >= 0
    positions: np.ndarray    #: (T,) positions of joint 0 after the step, one per period


def hold_step_response(config: ServoConfig | None = None, step_rad: float = 0.5,
                       hold_s: float = 1.0, after_s: float = 4.0,
                       band: float = 0.02) -> HoldStepResponse:
    """Settling of a step that follows a held command (the paper's channel-recovery case).

    The servo rests at its initial pose, the command is held there for ``hold_s`` and then
    jumps by ``step_rad`` on every joint, held for ``after_s``.

    Returns
    -------
    HoldStepResponse
        Measured on joint 0; the step starts at the first sample of ``positions``.
    """
    servo = ServoModel(config)
    period = servo.period_s
    n_hold = round(_number(hold_s, "hold_s", positive=False) / period)
    n_after = max(1, round(_number(after_s, "after_s") / period))
    start = servo.state.positions
    target = start + float(step_rad)
    commands = np.vstack([np.repeat(start[None], n_hold, axis=0),
                          np.repeat(target[None], n_after, axis=0)])
    q, _ = servo.run(commands)
    after = q[n_hold:, 0]
    sign = 1.0 if step_rad >= 0 else -1.0
    overshoot = max(0.0, float(np.max(sign * (after - target[0]))))
    ts = settling_time(after, target[0], period, band=band, initial=start[0])
    return HoldStepResponse(ts, overshoot, after)
