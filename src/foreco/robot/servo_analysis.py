"""Step-response analysis of the servo model: :func:`settling_time` and
:func:`hold_step_response` (re-exported by :mod:`foreco.robot.servo`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from foreco.errors import DataError
from foreco.robot.servo_kernels import _number

if TYPE_CHECKING:
    from foreco.robot.servo import ServoConfig

__all__ = ["HoldStepResponse", "hold_step_response", "settling_time"]


def settling_time(positions: Any, target: Any, period_s: float, band: float = 0.02,
                  initial: Any = None, atol: float | None = None) -> float:
    """Time after which every joint stays within a band around its target.

    Parameters
    ----------
    positions : array_like of shape (T,) or (T, d)
        Samples after a set-point change; sample ``k`` lies ``(k + 1) * period_s`` after the
        change (the convention of :meth:`ServoModel.run` when the step is ``commands[0]``).
    target : float or array_like of shape (d,)
        Final value of each joint.
    period_s : float
        Sampling period (s).
    band : float
        Half-width of the band as a fraction of the step size ``|target - initial|``
        (default 0.02, the 2 % settling time).
    initial : float or array_like of shape (d,), optional
        Value before the step, for the step size; default: the first sample.
    atol : float, optional
        Absolute half-width (rad); overrides ``band``.

    Returns
    -------
    float
        ``(j + 1) * period_s`` for the first sample ``j`` from which every joint stays in its
        band (0.0 if the first sample is already in and stays); ``inf`` if the last sample is
        outside (not settled within the record).
    """
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 1:
        raise DataError(f"'positions' must have shape (T,) or (T, d) with T >= 1, got {x.shape}")
    dt = _number(period_s, "period_s")
    goal = np.broadcast_to(np.asarray(target, dtype=np.float64), x.shape[1:])
    if atol is None:
        start = x[0] if initial is None else np.broadcast_to(
            np.asarray(initial, dtype=np.float64), x.shape[1:])
        half = _number(band, "band") * np.abs(goal - start)
    else:
        half = np.full(x.shape[1], _number(atol, "atol"))
    outside = np.any(np.abs(x - goal) > half, axis=1)
    if not outside.any():
        return 0.0
    last = int(np.flatnonzero(outside)[-1])
    if last == x.shape[0] - 1:
        return math.inf
    return (last + 2) * dt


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
    from foreco.robot.servo import ServoModel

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
