"""Recovery for forecasters whose one-step forecast is linear in the window, compiled or not.

Hold, MovingAverage and VAR all forecast ``q_hat = intercept + W @ window.ravel()`` with
``window`` the last R executed commands, oldest first, and ``W`` of shape (d, R*d). For them the
recovery rule of :mod:`foreco.recovery.core` computes that lag sum in one fixed order,

    ``acc = intercept[j]; for m in 0 .. R*d - 1: acc += W[j, m] * window.ravel()[m]``,

in every form: the numba kernel :func:`_linear_recovery` (numba imported lazily, so ``import
foreco`` stays light; the same source runs as plain Python), the numpy batch path
(:func:`lag_sum_rows`, vectorised over windows) and the one-window step (:func:`lag_sum_step`)
that the step-wise core and the batch path's sequential tail use. Each addition and product is one
IEEE double operation in the same order, so all of them round alike and execute the same
trajectory bit for bit. (A BLAS ``W @ x`` sums in its own order; on the nearly collinear VARs that
smooth trajectories give, rounding differences grow by orders of magnitude over a burst, so
agreement to 1e-12 needs one order, not just one formula.) The forecast equals the forecaster's
own ``_predict_next`` up to that rounding.

A forecaster declares its linear form with an optional method ``_linear_form() -> (weights,
intercept) | None`` (read and checked by :func:`foreco.forecast.linear_form.declared_linear_form`,
which ``load_forecaster`` uses too); Hold and MovingAverage are recognised here without one (by
their ``_predict_next``, so a subclass that changes the forecast is not mistaken for its parent;
VAR's hook makes the same check).
"""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np

from foreco.errors import ConfigError
from foreco.forecast.base import Forecaster
from foreco.forecast.linear_form import checked_linear_form, declared_linear_form
# the one-window step lives with the linear form (a forecaster's own plan uses it too)
from foreco.forecast.linear_form import lag_sum_step  # noqa: F401 - re-exported
from foreco.forecast.simple import Hold, MovingAverage

ENGINES = ("auto", "numba", "python")


def linear_form(forecaster: Forecaster) -> tuple[np.ndarray, np.ndarray] | None:
    """Weights and intercept of a fitted forecaster's one-step forecast, if it is linear.

    Parameters
    ----------
    forecaster : Forecaster
        Fitted model.

    Returns
    -------
    (weights, intercept) or None
        ``weights`` : ndarray of shape (d, R*d) and ``intercept`` : ndarray of shape (d,), with
        ``forecaster._predict_next(window) == intercept + weights @ window.ravel()`` up to
        rounding for every (R, d) ``window``; None when the forecast is not linear (or unknown).
    """
    form = declared_linear_form(forecaster)
    if form is not None:
        return form
    stock = _stock_linear_form(forecaster)
    return None if stock is None else checked_linear_form(forecaster, stock)


def _stock_linear_form(forecaster: Forecaster) -> tuple[np.ndarray, np.ndarray] | None:
    """Hold's and MovingAverage's form (they declare no hook); VAR declares its own."""
    predict = type(forecaster)._predict_next
    d, lags = forecaster.n_features_, forecaster.history_length
    if predict is Hold._predict_next:
        return np.eye(d), np.zeros(d)
    if predict is MovingAverage._predict_next:
        return np.tile(np.eye(d) / lags, (1, lags)), np.zeros(d)
    return None


def _linear_recovery(q, missed, start, weights, intercept, lags, miss_status,  # noqa: ANN001
                     executed, status):
    """The recovery rule for a linear forecaster; one source for numba and for plain Python.

    Fills ``executed`` (T, d) and ``status`` (T,) in one pass: an on-time slot copies its
    command; a miss before R commands were executed holds the previous one (``start`` for slot
    0); any other miss executes ``intercept + weights @ executed[i - R:i].ravel()`` with status
    ``miss_status``. The lag sum runs in a fixed order, so both forms round alike.
    """
    n, d = q.shape
    width = lags * d
    flat = executed.reshape(-1)  # row-major: the window of slot i is flat[(i - R) d : i d]
    for i in range(n):
        if not missed[i]:
            for j in range(d):
                executed[i, j] = q[i, j]
            status[i] = 0
        elif i < lags:
            for j in range(d):
                executed[i, j] = executed[i - 1, j] if i > 0 else start[j]
            status[i] = 2
        else:
            base = (i - lags) * d
            for j in range(d):
                acc = intercept[j]
                for m in range(width):
                    acc += weights[j, m] * flat[base + m]
                executed[i, j] = acc
            status[i] = miss_status


def lag_sum_rows(windows: np.ndarray, weights: np.ndarray, intercept: np.ndarray) -> np.ndarray:
    """Linear one-step forecasts for many windows, in the kernel's summation order.

    Parameters
    ----------
    windows : ndarray of shape (N, R, d)
    weights : ndarray of shape (d, R*d)
    intercept : ndarray of shape (d,)

    Returns
    -------
    ndarray of shape (N, d)
    """
    # one contiguous row per window entry, so each step is a (d, N) broadcast over long rows
    columns = np.ascontiguousarray(windows.reshape(len(windows), -1).T)
    acc = np.empty((weights.shape[0], len(windows)))
    acc[:] = intercept[:, None]
    term = np.empty_like(acc)
    for m in range(weights.shape[1]):
        np.multiply(weights[:, m, None], columns[m], out=term)
        acc += term
    return acc.T


def _numba_kernel() -> Any:
    from foreco.jit import njit_cached

    return njit_cached(_linear_recovery)


def have_numba() -> bool:
    """True when numba can be imported."""
    return importlib.util.find_spec("numba") is not None


def resolve_engine(engine: object, forecaster: Forecaster,
                   form: tuple[np.ndarray, np.ndarray] | None) -> str:
    """``"numba"`` or ``"python"`` for ``engine`` in :data:`ENGINES`; raises ConfigError."""
    if not isinstance(engine, str) or engine not in ENGINES:
        raise ConfigError(f"'engine' must be one of {ENGINES}, got {engine!r}")
    if engine == "python":
        return engine
    if engine == "auto":
        return "numba" if form is not None and have_numba() else "python"
    if not have_numba():
        raise ConfigError("'engine' is 'numba' but numba is not installed (pip install numba)")
    if form is None:
        raise ConfigError(f"'engine' is 'numba' but the {type(forecaster).__name__} has no linear "
                          "one-step forecast (_linear_form); use engine='auto' or 'python'")
    return engine


def linear_recovery(q: np.ndarray, missed: np.ndarray, start: np.ndarray, weights: np.ndarray,
                    intercept: np.ndarray, lags: int, miss_status: int,
                    engine: str = "numba") -> tuple[np.ndarray, np.ndarray]:
    """Run :func:`_linear_recovery` compiled (``"numba"``) or as plain Python (``"python"``,
    slow: for tests); inputs are validated by the caller.

    Returns
    -------
    executed : ndarray of shape (T, d)
    status : ndarray of shape (T,), dtype int8
    """
    q = np.ascontiguousarray(q, dtype=np.float64)
    executed = np.empty_like(q)
    status = np.empty(len(q), dtype=np.int8)
    kernel = _numba_kernel() if engine == "numba" else _linear_recovery
    kernel(q, np.ascontiguousarray(missed, dtype=np.bool_),
           np.ascontiguousarray(start, dtype=np.float64), np.ascontiguousarray(weights),
           np.ascontiguousarray(intercept), int(lags), int(miss_status), executed, status)
    return executed, status
