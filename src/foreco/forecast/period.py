"""The one rule for a model file's period: a forecaster runs only at the period it learned.

A VAR's coefficients (and every other model's state) are per command period: run at another
period its forecasts are for another command rate, wrong rather than merely worse. A model fitted
on :class:`~foreco.data.Trajectory` segments records their period (``period_s_``, kept in its
``.npz`` file); :func:`check_model_period` compares it with the period it is about to run at and
refuses a mismatch (relative difference above :data:`PERIOD_RTOL`). Every place a model meets
data uses it: the agent, the controller's forecast piggyback, ``foreco live``, the sweep.
"""

from __future__ import annotations

import math
from typing import Any

from foreco.errors import ConfigError

__all__ = ["PERIOD_RTOL", "check_model_period", "model_period_s"]

#: relative tolerance between a model's training period and the period it runs at
PERIOD_RTOL = 1e-6


def model_period_s(model: Any) -> float | None:
    """The period a fitted or loaded forecaster was trained at (None: not recorded)."""
    value = getattr(model, "period_s_", None)
    return None if value is None else float(value)


def check_model_period(model: Any, period_s: float, source: str = "the model", *,
                       against: str = "the data's period") -> str:
    """Refuse a forecaster trained at another period than ``period_s``.

    Parameters
    ----------
    model : Forecaster
        Fitted or loaded (:func:`~foreco.forecast.load_forecaster`); ``period_s_`` is the period
        it was trained at (None: unknown).
    period_s : float
        The period (s) it is about to run at.
    source : str
        What the model is, for the messages (``"model file 'm.npz'"``).
    against : str
        Where ``period_s`` comes from, for the messages (``"'agent.period_s'"``).

    Returns
    -------
    str
        Empty, or a note when the model does not record its period (fitted on bare arrays, or
        a file written before models recorded it): then it cannot be checked.

    Raises
    ------
    ConfigError
        If the model records a period that differs from ``period_s`` by more than
        :data:`PERIOD_RTOL` (relative); the message names ``source`` and both periods.
    """
    period = float(period_s)
    if not (math.isfinite(period) and period > 0):
        raise ConfigError(f"'period_s' must be a finite number > 0, got {period_s!r}")
    trained = model_period_s(model)
    if trained is None:
        return (f"{source} does not record the period it was trained at; it cannot be checked "
                f"against {period * 1e3:.4g} ms, which must be its training period (train it "
                f"again with 'foreco train' to record it)")
    if not math.isclose(trained, period, rel_tol=PERIOD_RTOL, abs_tol=0.0):
        raise ConfigError(f"{source} was trained at a period of {trained * 1e3:.4g} ms "
                          f"({trained!r} s), but {against} is {period * 1e3:.4g} ms "
                          f"({period!r} s): its forecasts would be for another command rate; "
                          f"train a model at {period * 1e3:.4g} ms ('foreco train DATA "
                          f"--period-ms {period * 1e3:.4g}') or run at {trained * 1e3:.4g} ms "
                          f"(resample the data with --period-ms / period_s)")
    return ""
