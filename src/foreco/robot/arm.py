"""The arm's error: where the servo-driven arm goes with the executed commands, against where
it goes with the commands that were sent.

The command error (``rmse_mm`` of the experiments) compares the executed command stream with
the sent one through forward kinematics. A real arm does not jump to its commands: its servo
(:class:`~foreco.robot.servo.ServoModel`, a PID emulating the Niryo One's driver) filters
them. The **arm error** drives the servo once with the sent commands (the *reference arm*) and
once with the executed ones, and compares the two end-effector paths::

    arm_rmse_mm = 1e3 * sqrt(mean_g |FK(q_exec[g]) - FK(q_ref[g])|^2)

over the run's slots ``g``, with ``arm_max_dev_mm`` the largest distance, ``arm_peak_accel``
the largest joint acceleration of the executed arm (rad/s^2, per period,
``max |v[g] - v[g-1]| / period``) and ``command_peak_accel`` the largest joint acceleration
of the executed commands themselves (second difference over ``period**2``), so that a policy
that jumps back to the real commands shows both its command spike and what the arm makes of
it.

Speed: the servo is deterministic, so wherever a run's commands equal the sent ones and the
arm's state equals the reference's, the two arms are the same. :class:`ReferenceArm` runs the
servo over the sent stream once (positions, velocities, PID integrals, end-effector positions
and peak accelerations per slot) and :func:`arm_metrics` integrates the servo only inside
*windows* (:func:`foreco.robot.servo_kernels._arm_windows`): a window opens at the first
command that differs, from the reference state one slot earlier, and closes once the commands
are the sent ones again and the state ``(q, v, I)`` is back within ``tol`` of the reference's
on every joint. Outside the windows the deviation is 0 and the accelerations are the
reference's, so only window slots go through the forward kinematics. The result equals a full
servo run of the executed stream up to the ``tol`` at which windows close (tests compare
both; a perfect link opens no window and gives exactly 0).

>>> from foreco.robot import load_robot
>>> robot = load_robot("niryo_one")
>>> sent = np.linspace(0.0, 0.5, 200)[:, None].repeat(6, axis=1)
>>> reference = ReferenceArm.from_commands(sent, robot)
>>> executed = sent[50:150].copy()
>>> executed[20:30] = executed[19]                    # a burst of 10 held commands
>>> m = arm_metrics(reference, executed, offset=50)
>>> bool(m.arm_rmse_mm > 0), arm_metrics(reference, sent).arm_rmse_mm
(True, 0.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, NamedTuple

import numpy as np

from foreco.errors import ConfigError, DataError
from foreco.robot.servo import ServoConfig, ServoModel, internal_step_s
from foreco.robot.servo_kernels import arm_kernel, resolve_engine

__all__ = ["ARM_COLUMNS", "DEFAULT_TOLERANCE", "ArmMetrics", "ReferenceArm", "arm_metrics",
           "arm_servo_config", "pool_arm_metrics"]

#: the experiments' result columns, in this order (see :meth:`ArmMetrics.columns`)
ARM_COLUMNS = ("arm_rmse_mm", "arm_max_dev_mm", "arm_peak_accel", "command_peak_accel")
#: state tolerance (rad, rad/s, rad s) below which a window closes: far below what a
#: millimetre figure shows (1e-12 rad at the Niryo One's ~0.5 m reach is 5e-10 mm)
DEFAULT_TOLERANCE = 1e-12


def arm_servo_config(robot: Any = None, period_s: float = 0.02, n_joints: int | None = None,
                     max_velocity: Any = None) -> ServoConfig:
    """The servo of an arm at a command period: the servo defaults, with the velocity limits
    of ``robot`` (its URDF's; ``inf`` where the URDF gives none) and an internal step of
    about 1 ms that divides ``period_s`` (:func:`~foreco.robot.servo.internal_step_s`).

    Parameters
    ----------
    robot : Robot or str, optional
        A :class:`~foreco.robot.Robot`, a bundled name or URDF path; None is the Niryo One.
    period_s : float
        Command period Omega (s).
    n_joints : int, optional
        Joints of the commands; must be the robot's (default: the robot's).
    max_velocity : array_like of shape (d,), optional
        Velocity limits (rad/s) instead of the robot's (``robot`` is then not read).
    """
    step = internal_step_s(period_s)
    if max_velocity is None and (robot is None or isinstance(robot, str)):
        name = "niryo_one" if robot is None else robot
        from foreco.robot import load_robot

        robot = load_robot(name)
    vmax = np.atleast_1d(np.asarray(robot.velocity_limits if max_velocity is None
                                    else max_velocity, dtype=np.float64))
    d = vmax.size if n_joints is None else int(n_joints)
    if vmax.size != d:
        raise ConfigError(f"the robot has {vmax.size} joints but the commands have {d}")
    return ServoConfig(n_joints=d, period_s=float(period_s), step_s=step,
                       max_velocity=np.where(vmax > 0, vmax, np.inf))


class ArmMetrics(NamedTuple):
    """The arm error of one run (see the module docstring; lengths mm, accelerations rad/s^2).

    ``sum_squared_m2`` (the sum of squared end-effector distances, m^2) and ``n_commands``
    let :func:`pool_arm_metrics` combine runs (segments) into one.
    """

    arm_rmse_mm: float
    arm_max_dev_mm: float
    arm_peak_accel: float
    command_peak_accel: float
    n_commands: int
    window_slots: int
    n_windows: int
    sum_squared_m2: float

    def columns(self) -> dict[str, float]:
        """The :data:`ARM_COLUMNS` of a result row."""
        return {name: float(getattr(self, name)) for name in ARM_COLUMNS}


@dataclass(frozen=True, eq=False)
class ReferenceArm:
    """The servo-driven arm following the sent commands, slot by slot.

    Build it with :meth:`from_commands`, once per sent stream (one segment of a recording);
    every run over that stream, whatever its policy, is then measured against it by
    :func:`arm_metrics`.

    Attributes
    ----------
    sent : ndarray of shape (T, d)
        The sent commands; the arm rests at ``initial`` (``sent[0]``) before slot 0.
    positions, velocities, integrals : ndarray of shape (T, d)
        The servo's state at the end of each slot (:meth:`ServoModel.run`).
    xyz : ndarray of shape (T, 3)
        End-effector positions of ``positions``, metres.
    accel : ndarray of shape (T,)
        Largest joint acceleration of the arm in each slot, ``max_j |v[g] - v[g-1]| / period``
        (``v[-1] = 0``), rad/s^2.
    command_accel : ndarray of shape (T,)
        Largest joint acceleration of the commands, ``max_j |c[g] - 2 c[g-1] + c[g-2]| /
        period**2`` (``c[-1] = c[-2] = initial``), rad/s^2.
    """

    sent: np.ndarray
    initial: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    integrals: np.ndarray
    xyz: np.ndarray
    accel: np.ndarray
    command_accel: np.ndarray
    config: ServoConfig
    forward_kinematics: Callable[[np.ndarray], np.ndarray]
    engine: str

    @classmethod
    def from_commands(cls, sent: Any, robot: Any = None, *, period_s: float | None = None,
                      config: ServoConfig | None = None, engine: str = "auto",
                      forward_kinematics: Callable[[np.ndarray], np.ndarray] | None = None
                      ) -> "ReferenceArm":
        """Run the servo over ``sent`` from rest at ``sent[0]``.

        Parameters
        ----------
        sent : array_like of shape (T, d) or Trajectory
            The sent commands (a :class:`~foreco.data.Trajectory` gives its period too).
        robot : Robot or str, optional
            Forward kinematics and velocity limits (default the Niryo One; with
            ``forward_kinematics`` and ``config`` both given it is not used).
        period_s : float, optional
            Command period; default the trajectory's, else ``config.period_s``, else 0.02.
        config : ServoConfig, optional
            The servo (default :func:`arm_servo_config` of ``robot`` at the period).
        engine : {"auto", "numba", "numpy"}
            ``"numpy"`` runs the windows as plain Python (slow; bit-identical).
        forward_kinematics : callable, optional
            ``(N, d) -> (N, 3)`` metres, instead of ``robot``'s.
        """
        if period_s is None and hasattr(sent, "period_s"):
            period_s = float(sent.period_s)
        q = getattr(sent, "q", sent)
        try:
            array = np.ascontiguousarray(q, dtype=np.float64)
        except (TypeError, ValueError):
            raise DataError("'sent' must be a numeric (T, d) array") from None
        if array.ndim != 2 or array.shape[0] < 1:
            raise DataError(f"'sent' must have shape (T, d) with T >= 1, got {array.shape}")
        if not np.isfinite(array).all():
            raise DataError("'sent' must be finite")
        if (robot is None and forward_kinematics is None) or isinstance(robot, str):
            from foreco.robot import load_robot

            robot = load_robot("niryo_one" if robot is None else robot)
        if config is None:
            period = 0.02 if period_s is None else float(period_s)
            config = arm_servo_config(robot, period, array.shape[1])
        elif not isinstance(config, ServoConfig):
            raise ConfigError(f"'config' must be a ServoConfig, got {type(config).__name__}")
        elif period_s is not None and not math.isclose(float(period_s), config.period_s,
                                                        rel_tol=1e-9):
            raise ConfigError(f"'period_s' = {period_s!r} but the servo's period is "
                              f"{config.period_s!r}")
        if config.n_joints != array.shape[1]:
            raise ConfigError(f"the servo has {config.n_joints} joints but 'sent' has "
                              f"{array.shape[1]}")
        fk = robot.forward_kinematics if forward_kinematics is None else forward_kinematics
        servo = ServoModel(config, engine=engine)
        initial = array[0].copy()
        servo.reset(initial)
        pos, vel, integ = servo.run(array, return_integral=True)
        period = float(config.period_s)
        v_prev = np.vstack([np.zeros((1, array.shape[1])), vel[:-1]])
        accel = np.max(np.abs(vel - v_prev) / period, axis=1)
        c1 = np.vstack([initial[None], array[:-1]])
        c2 = np.vstack([initial[None], initial[None], array[:-2]])[:len(array)]
        command_accel = np.max(np.abs((array - c1) - (c1 - c2)) / (period * period), axis=1)
        xyz = np.ascontiguousarray(fk(pos), dtype=np.float64)
        return cls(array, initial, pos, vel, integ, xyz, accel, command_accel, config, fk,
                   "numba" if servo.engine == "numba" else "python")

    def __len__(self) -> int:
        return int(self.sent.shape[0])

    @property
    def n_joints(self) -> int:
        return int(self.sent.shape[1])

    @property
    def period_s(self) -> float:
        return float(self.config.period_s)


def arm_metrics(reference: ReferenceArm, executed: Any, offset: int = 0,
                tol: float = DEFAULT_TOLERANCE, clip: tuple[Any, Any] | None = None
                ) -> ArmMetrics:
    """The arm error of a run that executed ``executed`` in slots ``offset ..`` of the sent
    stream (see the module docstring).

    Parameters
    ----------
    reference : ReferenceArm
        The arm following the sent stream (the slots before ``offset`` executed the sent
        commands).
    executed : array_like of shape (n, d)
        The executed commands; ``offset + n <= len(reference)``.
    offset : int
        Slot of the sent stream where the run starts.
    tol : float
        Window-closing tolerance on the servo state (>= 0).
    clip : (lower, upper), optional
        Joint position limits: a slot that differs from the sent command and leaves them (or
        is not finite) executes the command clipped into them, as the arm would (the rule of
        the sweep's command error).

    Returns
    -------
    ArmMetrics
    """
    if not isinstance(reference, ReferenceArm):
        raise ConfigError(f"'reference' must be a ReferenceArm, got {type(reference).__name__}")
    run = np.ascontiguousarray(executed, dtype=np.float64)
    total, d = reference.sent.shape
    if run.ndim != 2 or run.shape[1] != d or run.shape[0] < 1:
        raise DataError(f"'executed' must have shape (n, {d}) with n >= 1, got {run.shape}")
    if isinstance(offset, bool) or not isinstance(offset, (int, np.integer)) or offset < 0 \
            or offset + run.shape[0] > total:
        raise ConfigError(f"'offset' must be an int in [0, {total - run.shape[0]}] for "
                          f"{run.shape[0]} executed commands, got {offset!r}")
    if not (isinstance(tol, (int, float)) and tol >= 0):
        raise ConfigError(f"'tol' must be a number >= 0, got {tol!r}")
    n = run.shape[0]
    sent = reference.sent[offset:offset + n]
    if clip is not None:
        lower, upper = (np.asarray(b, dtype=np.float64) for b in clip)
        differs = np.any(run != sent, axis=1)
        outside = differs & ~np.all((run >= lower) & (run <= upper), axis=1)
        if outside.any():
            run = run.copy()
            run[outside] = np.clip(np.nan_to_num(run[outside], nan=0.0, posinf=np.inf,
                                                 neginf=-np.inf), lower, upper)
    if not np.isfinite(run).all():
        row = int(np.flatnonzero(~np.all(np.isfinite(run), axis=1))[0])
        raise DataError(f"'executed' row {row} is not finite; pass 'clip' (joint limits) "
                        f"to execute it clipped")
    config = reference.config
    p = config._resolved  # type: ignore[attr-defined]
    out_idx = np.empty(n, dtype=np.int64)
    out_q = np.empty((n, d))
    n_out, arm_acc, cmd_acc, n_windows = arm_kernel(reference.engine)(
        reference.sent, run, int(offset), reference.initial, reference.positions,
        reference.velocities, reference.integrals, reference.accel, reference.command_accel,
        int(p.substeps), float(config.step_s), float(config.period_s), p.kp, p.ki, p.kd,
        p.max_acceleration, p.max_velocity, p.integral_limit,
        bool(config.conditional_integration), bool(config.velocity_feedforward), float(tol),
        out_idx, out_q)
    n_out = int(n_out)
    if n_out:
        xyz = np.asarray(reference.forward_kinematics(out_q[:n_out]), dtype=np.float64)
        err2 = np.sum((xyz - reference.xyz[out_idx[:n_out]]) ** 2, axis=1)
        total_sq, max_sq = float(err2.sum()), float(err2.max())
    else:
        total_sq = max_sq = 0.0
    return ArmMetrics(math.sqrt(total_sq / n) * 1e3, math.sqrt(max_sq) * 1e3, float(arm_acc),
                      float(cmd_acc), n, n_out, int(n_windows), total_sq)


def pool_arm_metrics(parts: Iterable[ArmMetrics]) -> ArmMetrics:
    """One run's metrics from its parts (segments): RMSE over all their slots, maxima of the
    rest."""
    parts = list(parts)
    if not parts:
        raise ConfigError("'parts' is empty")
    n = sum(m.n_commands for m in parts)
    total_sq = float(sum(m.sum_squared_m2 for m in parts))
    return ArmMetrics(math.sqrt(total_sq / n) * 1e3, max(m.arm_max_dev_mm for m in parts),
                      max(m.arm_peak_accel for m in parts),
                      max(m.command_peak_accel for m in parts), n,
                      sum(m.window_slots for m in parts), sum(m.n_windows for m in parts),
                      total_sq)
