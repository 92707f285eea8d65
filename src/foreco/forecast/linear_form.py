"""The linear one-step forecast a forecaster declares, and the spectral radius of its chain.

Hold, MovingAverage, VAR, ConstantVelocity, Kalman and ExponentialSmoothing all forecast
``q_hat = intercept + W @ window.ravel()`` with ``window`` the last R commands, oldest first, and
``W`` of shape (d, R*d). A forecaster declares that form with an optional method
``_linear_form() -> (weights, intercept) | None``; :func:`declared_linear_form` reads and checks
it, and :func:`companion_radius` measures how fast the fed-back forecast chain can grow, which
:func:`~foreco.forecast.load_forecaster` uses to refuse a model file whose chain explodes.

This module imports no forecaster (the forecasters import :mod:`foreco.forecast.base`, which
uses it). :func:`foreco.recovery.compiled.linear_form` adds the stock forecasters that declare
no hook (Hold, MovingAverage); :mod:`foreco.recovery.stability` re-exports
:func:`companion_radius`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from foreco.errors import ConfigError

__all__ = ["checked_linear_form", "companion_radius", "declared_linear_form", "lag_radius",
           "lag_sum_step", "weight_blocks"]


def declared_linear_form(forecaster: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """The form a fitted forecaster's ``_linear_form()`` hook declares, checked; None without
    a hook or when the hook returns None (see :func:`checked_linear_form`)."""
    hook = getattr(forecaster, "_linear_form", None)
    form = hook() if callable(hook) else None
    return None if form is None else checked_linear_form(forecaster, form)


def checked_linear_form(forecaster: Any, form: tuple[Any, Any]) -> tuple[np.ndarray, np.ndarray]:
    """``form`` = (weights, intercept) as C-contiguous float64 arrays of shapes (d, R*d) and
    (d,) for the fitted ``forecaster`` (d = ``n_features_``, R = ``history_length``).

    Raises
    ------
    ConfigError
        If the shapes are wrong or a value is not finite.
    """
    d, lags = forecaster.n_features_, forecaster.history_length
    weights = np.ascontiguousarray(form[0], dtype=np.float64)
    intercept = np.ascontiguousarray(form[1], dtype=np.float64)
    name = type(forecaster).__name__
    if weights.shape != (d, lags * d) or intercept.shape != (d,):
        raise ConfigError(f"{name}._linear_form() must return weights of shape {(d, lags * d)} "
                          f"and an intercept of shape {(d,)}, got {weights.shape} and "
                          f"{intercept.shape}")
    if not (np.all(np.isfinite(weights)) and np.all(np.isfinite(intercept))):
        raise ConfigError(f"{name}._linear_form() returned non-finite weights or intercept")
    return weights, intercept


def weight_blocks(weights: np.ndarray, lags: int) -> np.ndarray:
    """``weights`` (d, R*d) as R blocks (R, d, d): ``blocks[m]`` multiplies ``window[m]``,
    oldest first."""
    d = weights.shape[0]
    return np.asarray(weights, dtype=np.float64).reshape(d, lags, d).transpose(1, 0, 2)


def companion_radius(weights: np.ndarray, lags: int) -> float:
    """Spectral radius of the position companion matrix of ``weights`` (d, R*d).

    Above 1 the fed-back chain grows geometrically from a window excited on that mode.
    """
    blocks = weight_blocks(weights, lags)
    return lag_radius([blocks[lags - 1 - k] for k in range(lags)])   # lag 1 = newest


def lag_radius(lag_blocks: list[np.ndarray]) -> float:
    """Spectral radius of the companion matrix of ``y_t = sum_l C_l y_{t-l}`` (C_1 first)."""
    p = len(lag_blocks)
    if p == 0:
        return 0.0
    d = lag_blocks[0].shape[0]
    companion = np.zeros((p * d, p * d))
    companion[:d] = np.hstack(lag_blocks)
    companion[d:, :-d] = np.eye((p - 1) * d)
    if not np.all(np.isfinite(companion)):
        return float("inf")
    return float(np.max(np.abs(np.linalg.eigvals(companion))))


def lag_sum_step(window: np.ndarray, weights_t: np.ndarray, intercept: np.ndarray) -> np.ndarray:
    """One linear forecast, in the kernel's summation order (``np.add.accumulate`` is
    sequential, so it cannot reorder the sum).

    Parameters
    ----------
    window : ndarray of shape (R, d), C-contiguous
    weights_t : ndarray of shape (R*d, d)
        The weights transposed, C-contiguous.
    intercept : ndarray of shape (d,)

    Returns
    -------
    ndarray of shape (d,)
    """
    terms = np.empty((weights_t.shape[0] + 1, weights_t.shape[1]))
    terms[0] = intercept
    np.multiply(weights_t, window.reshape(-1, 1), out=terms[1:])
    return np.add.accumulate(terms, axis=0)[-1]
