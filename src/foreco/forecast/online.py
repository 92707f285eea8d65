"""VAR whose coefficients keep adapting to the operator: recursive least squares (RLS).

The paper trains FoReCo's VAR offline and freezes it. :class:`OnlineVAR` starts from the same
OLS fit and then, on every real command that arrives on time, does one RLS update with an
exponential forgetting factor, so the coefficients track an operator whose motion changes.

Equation and conventions are those of :class:`~foreco.forecast.var.VAR` with intercept:
``y_t = intercept + sum_{l=1..R} coef[l-1] @ y_{t-l}``, regressor
``x_t = [1, y_{t-1}, y_{t-2}, ..., y_{t-R}]`` (lag 1 first, as in
:func:`~foreco.forecast.var.lagged_design`), parameters ``theta`` of shape (1 + R d, d) with
``theta[0] = intercept`` and ``theta[1 + l d : 1 + (l + 1) d] = coef[l].T``.

RLS with forgetting ``lam`` minimises ``sum_i lam^(n-i) ||y_i - theta' x_i||^2`` (plus the
decayed prior). One update, with ``P`` the inverse of the weighted Gram matrix::

    e = y - theta' x;  Px = P x;  den = lam + x' Px;  k = Px / den
    theta += outer(k, e);  P = (P - outer(k, Px)) / lam;  P = (P + P') / 2

which costs O((1 + R d)^2). With ``lam = 1`` and ``P`` initialised to ``(Z'Z)^-1`` of the
training design ``Z`` (and ``regularisation = 0``), continuing RLS on new data gives exactly the
OLS fit on all the data seen.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import linalg

from foreco.errors import ConfigError, DataError
from foreco.forecast.base import Forecaster, check_is_fitted, check_lags
from foreco.forecast.var import fit_var_ols, pooled_lagged_design

#: with forgetting < 1, ``P`` grows by ``1 / lam`` per update along directions the commands do
#: not excite (a robot standing still): "covariance wind-up", which ends in huge gains or
#: overflow. The trace of ``P`` is kept below ``_WINDUP_FACTOR`` times what the forgetting
#: window of the training motion implies (``trace(P0) * max(1, n_train * (1 - lam))``) by
#: forgetting less once it gets there; ordinary motion stays far below the cap.
_WINDUP_FACTOR = 100.0


def _check_real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"'{name}' must be a real number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(f"'{name}' must be finite, got {value!r}")
    return number


class OnlineVAR(Forecaster):
    """VAR(R) with intercept, fitted by OLS and then adapted online by RLS with forgetting.

    Parameters
    ----------
    lags : int
        History length R.
    forgetting : float in (0, 1]
        Forgetting factor ``lam``: an observation ``n`` updates old is weighted ``lam^n``, so the
        model remembers about ``1 / (1 - lam)`` commands (0.999: ~1000 commands, 20 s at 50 Hz).
        1 never forgets (growing-window OLS).
    regularisation : float >= 0
        Relative ridge for the initial inverse Gram matrix:
        ``P0 = (Z'Z + regularisation * mean(diag(Z'Z)) * I)^-1`` with ``Z`` the training design.
        It only conditions ``P0`` (the starting coefficients are the plain OLS ones): with
        ``forgetting=1`` RLS then equals OLS on all data seen up to a ridge of that size pulling
        towards the training fit (predictions differ by ~1e-8 rad at the default 1e-10).
        0 makes the continuation exactly OLS, but when ``Z'Z`` is numerically singular (a
        joint parked during training) the inverse is garbage, ``P`` turns indefinite and the
        updates are skipped; ridges of 1e-13 and up keep such a model adapting.

    Attributes
    ----------
    coef_ : ndarray of shape (R, d, d)
        Current coefficients, ``coef_[l]`` multiplies ``y_{t-l-1}``.
    intercept_ : ndarray of shape (d,)
    P_ : ndarray of shape (1 + R d, 1 + R d)
        Current inverse (forgetting-weighted) Gram matrix, in regressor order
        ``[1, lag 1, ..., lag R]``; saved, so a loaded model resumes adapting.
    trace_cap_ : ndarray of shape ()
        Wind-up guard: the bound kept on ``trace(P_)`` (see the module notes).
    updates_ : int
        RLS updates applied since fit or load.
    skipped_updates_ : int
        Observations skipped since fit or load because they held non-finite values, the
        update denominator was not positive or the update would have produced non-finite
        state.
    """

    name = "online_var"
    online = True
    _param_names = ("lags", "forgetting", "regularisation")
    _state_names = ("coef_", "intercept_", "P_", "trace_cap_")

    def __init__(self, lags: int = 5, forgetting: float = 0.999,
                 regularisation: float = 1e-10) -> None:
        self.lags = lags
        self.forgetting = forgetting
        self.regularisation = regularisation
        self.updates_ = 0
        self.skipped_updates_ = 0

    def _validate_params(self) -> None:
        check_lags(self.lags)
        forgetting = _check_real("forgetting", self.forgetting)
        if not 0.0 < forgetting <= 1.0:
            raise ConfigError(f"'forgetting' must be in (0, 1], got {self.forgetting!r}")
        if _check_real("regularisation", self.regularisation) < 0.0:
            raise ConfigError(f"'regularisation' must be >= 0, got {self.regularisation!r}")

    # -- fit / load ------------------------------------------------------------------------
    def _fit(self, y: np.ndarray) -> None:
        self._fit_segments([y])

    def _fit_segments(self, segments: list[np.ndarray]) -> None:
        """OLS on the lagged rows inside each segment, pooled; ``P_`` from the same rows."""
        lags, d = int(self.lags), segments[0].shape[1]
        self.coef_, self.intercept_ = fit_var_ols(segments, lags, "c")
        Z, _ = pooled_lagged_design(segments, lags, "c")
        gram = Z.T @ Z
        ridge = float(self.regularisation) * float(np.mean(np.diag(gram)))
        self.P_ = _inverse_gram(gram, ridge)
        window = max(1.0, Z.shape[0] * (1.0 - float(self.forgetting)))
        self.trace_cap_ = np.array(_WINDUP_FACTOR * window * float(np.trace(self.P_)))
        self.n_features_ = d
        self._after_load()

    def _after_load(self) -> None:
        lags, d = int(self.lags), int(self.intercept_.shape[0])
        theta = np.empty((1 + lags * d, d))
        theta[0] = self.intercept_
        theta[1:] = np.asarray(self.coef_, dtype=np.float64).transpose(0, 2, 1).reshape(lags * d, d)
        self._theta = theta
        self.coef_ = np.array(self.coef_, dtype=np.float64)
        self.intercept_ = np.array(self.intercept_, dtype=np.float64)
        self.P_ = np.array(self.P_, dtype=np.float64)
        self.trace_cap_ = np.array(float(self.trace_cap_))
        self._lam = float(self.forgetting)
        self._cap = float(self.trace_cap_)
        self._x = np.empty(1 + lags * d)
        self._x[0] = 1.0
        self.updates_ = 0
        self.skipped_updates_ = 0

    def _expected_state_shapes(self) -> dict[str, tuple[int, ...]]:
        d, lags = self.n_features_, int(self.lags)
        k = 1 + lags * d
        return {"coef_": (lags, d, d), "intercept_": (d,), "P_": (k, k), "trace_cap_": ()}

    # -- forecasting -----------------------------------------------------------------------
    def _predict_next(self, window: np.ndarray) -> np.ndarray:
        theta = self._theta
        return theta[0] + window[::-1].ravel() @ theta[1:]

    def _predict_next_batch(self, windows: np.ndarray) -> np.ndarray:
        theta = self._theta
        return theta[0] + windows[:, ::-1].reshape(len(windows), -1) @ theta[1:]

    # -- online learning -------------------------------------------------------------------
    def observe(self, window: np.ndarray, actual: np.ndarray) -> None:
        """One RLS update from the real command ``actual`` (d,) that followed ``window``.

        ``window`` holds at least R commands, oldest first (only the last R are used).
        Observations with non-finite values, or whose update is numerically unusable, leave
        the model unchanged and are counted in :attr:`skipped_updates_`.
        """
        check_is_fitted(self)
        lags, d = int(self.lags), self.n_features_
        window = np.asarray(window, dtype=np.float64)
        actual = np.asarray(actual, dtype=np.float64)
        if window.ndim != 2 or window.shape[0] < lags or window.shape[1] != d:
            raise DataError(f"'window' must have shape ({lags}, {d}), got {window.shape}")
        if actual.shape != (d,):
            raise DataError(f"'actual' must have shape ({d},), got {actual.shape}")
        x = self._x
        x[1:] = window[-lags:][::-1].ravel()
        if not (np.isfinite(x).all() and np.isfinite(actual).all()):
            self.skipped_updates_ += 1
            return
        with np.errstate(over="ignore", invalid="ignore"):
            new = self._update(x, actual)
        if new is None:
            self.skipped_updates_ += 1
            return
        new_theta, new_P = new
        self._theta = new_theta
        self.P_ = new_P
        self.intercept_ = new_theta[0].copy()
        self.coef_ = new_theta[1:].reshape(lags, d, d).transpose(0, 2, 1).copy()
        self.updates_ += 1

    def _update(self, x: np.ndarray, actual: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """New (theta, P) after one RLS step, or None when the step is unusable."""
        P, theta = self.P_, self._theta
        px = P @ x
        den_unit = float(x @ px)
        # forget less when P nears the wind-up cap (never more than ``forgetting``)
        lam = self._lam
        if lam < 1.0:
            lam = min(1.0, max(lam, float(np.trace(P)) / self._cap))
        den = lam + den_unit
        if not (math.isfinite(den) and den > 0.0):
            return None
        gain = px / den
        error = actual - (theta[0] + x[1:] @ theta[1:])
        new_theta = theta + np.outer(gain, error)
        new_P = P - np.outer(gain, px)
        if lam != 1.0:
            new_P /= lam
        new_P = 0.5 * (new_P + new_P.T)
        if not (np.isfinite(new_theta).all() and np.isfinite(new_P).all()):
            return None
        return new_theta, new_P


def _inverse_gram(gram: np.ndarray, ridge: float) -> np.ndarray:
    """Symmetric ``(gram + ridge I)^-1`` by Cholesky; pseudo-inverse if not positive definite."""
    k = gram.shape[0]
    matrix = gram + ridge * np.eye(k)
    try:
        factor = linalg.cho_factor(matrix, lower=False, check_finite=False)
        inverse = linalg.cho_solve(factor, np.eye(k), check_finite=False)
    except linalg.LinAlgError:
        inverse = np.linalg.pinv(matrix, hermitian=True)
    return 0.5 * (inverse + inverse.T)
