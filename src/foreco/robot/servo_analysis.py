"""Step-response analysis: :func:`settling_time` (re-exported by :mod:`foreco.robot.servo`).

It measures any sampled response and needs no servo model;
:func:`~foreco.robot.servo.hold_step_response`, which runs a ServoModel, lives next to the model
and uses this module (one import, servo -> servo_analysis)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from foreco.errors import DataError
from foreco.robot.servo_kernels import _number

__all__ = ["settling_time"]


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
