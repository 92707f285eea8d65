"""Vector autoregression fitted by ordinary least squares (the paper's FoReCo model).

``y_t = intercept + sum_{l=1..R} coef[l-1] @ y_{t-l}``, statsmodels' convention. On a recording
of several segments the fit is the least squares on the lagged rows inside each segment, pooled
(:func:`pooled_lagged_design`), never on a row that spans a join. The fit solves
the normal equations by Cholesky with one step of iterative refinement, which keeps the
coefficients equal to statsmodels' QR/pinv solution to ~1e-10 while being several times faster.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from scipy import linalg

from foreco.trajectory import as_trajectory_array
from foreco.errors import ConfigError, DataError
from foreco.forecast.base import Forecaster, check_lags

_TRENDS = ("c", "n")


def lagged_design(y: np.ndarray, lags: int, trend: str = "c") -> tuple[np.ndarray, np.ndarray]:
    """Design matrix and targets of a VAR(R).

    Parameters
    ----------
    y : ndarray of shape (T, d)
    lags : int
        R.
    trend : {"c", "n"}
        With or without intercept column.

    Returns
    -------
    Z : ndarray of shape (T - R, [1 +] R * d)
        Row t holds ``[1, y_{t-1}, y_{t-2}, ..., y_{t-R}]`` (lag 1 first, statsmodels' order).
    Y : ndarray of shape (T - R, d)
        Targets ``y_t``.
    """
    n, d = y.shape
    k = 0 if trend == "n" else 1
    Z = np.empty((n - lags, k + lags * d))
    if k:
        Z[:, 0] = 1.0
    # filling column blocks directly is ~3x faster than reshaping a strided window view
    for lag in range(1, lags + 1):
        Z[:, k + (lag - 1) * d:k + lag * d] = y[lags - lag:n - lag]
    return Z, y[lags:]


def pooled_lagged_design(segments: Sequence[np.ndarray], lags: int, trend: str = "c"
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Design matrix and targets of a VAR(R) fitted on several segments: the lagged rows of
    each segment (:func:`lagged_design`), stacked. No row spans the join of two segments;
    a segment of R commands or fewer gives no row.

    Parameters
    ----------
    segments : sequence of ndarray of shape (T_k, d)
    lags : int
    trend : {"c", "n"}

    Returns
    -------
    Z : ndarray of shape (sum_k max(T_k - R, 0), [1 +] R * d)
    Y : ndarray of shape (sum_k max(T_k - R, 0), d)
    """
    if len(segments) == 1:
        return lagged_design(segments[0], lags, trend)
    d = segments[0].shape[1]
    k = 0 if trend == "n" else 1
    n_rows = sum(max(len(s) - lags, 0) for s in segments)
    Z, Y = np.empty((n_rows, k + lags * d)), np.empty((n_rows, d))
    row = 0
    for seg in segments:
        if len(seg) <= lags:
            continue
        z, y = lagged_design(seg, lags, trend)
        Z[row:row + len(z)], Y[row:row + len(z)] = z, y
        row += len(z)
    return Z, Y


def fit_var_ols(y: np.ndarray | Sequence[np.ndarray], lags: int, trend: str = "c",
                residual_cov: bool = False) -> tuple[np.ndarray, ...]:
    """Least-squares VAR(R) coefficients.

    Parameters
    ----------
    y : ndarray of shape (T, d), or a sequence of such segments (T_k, d)
        With segments, the fit is the least squares on the lagged rows inside each segment,
        pooled (:func:`pooled_lagged_design`): the model never learns the jump at a join.
    lags : int
    trend : {"c", "n"}
    residual_cov : bool
        Also return the residual covariance.

    Returns
    -------
    coef : ndarray of shape (R, d, d)
        ``coef[l]`` multiplies ``y_{t-l-1}``.
    intercept : ndarray of shape (d,)
        Zero when ``trend="n"``.
    sigma_u : ndarray of shape (d, d), with ``residual_cov=True``
        ``U'U / (T - R d - k)`` over the T lagged rows (k = 1 with the constant), the
        degrees-of-freedom correction of statsmodels' ``VARResults.sigma_u``.
    """
    lags = check_lags(lags)
    if trend not in _TRENDS:
        raise ConfigError(f"'trend' must be one of {_TRENDS}, got {trend!r}")
    if isinstance(y, (list, tuple)) and y and all(np.ndim(s) == 2 for s in y):
        segments = [as_trajectory_array(s, f"y[{k}]") for k, s in enumerate(y)]
        if len({s.shape[1] for s in segments}) != 1:
            raise DataError(f"'y': segments have different numbers of joints "
                            f"{sorted({s.shape[1] for s in segments})}")
    else:
        segments = [as_trajectory_array(y, "y", min_rows=lags + 2)]
    d = segments[0].shape[1]
    Z, Y = pooled_lagged_design(segments, lags, trend)
    if Z.shape[0] < Z.shape[1]:
        if len(segments) == 1:
            raise DataError(f"VAR({lags}) needs more than {Z.shape[1] + lags} commands, "
                            f"got {len(segments[0])}")
        raise DataError(f"VAR({lags}) needs at least {Z.shape[1]} lagged rows, got {Z.shape[0]} "
                        f"from {len(segments)} segments (a segment of T commands gives "
                        f"T - {lags})")
    params = _solve_least_squares(Z, Y)
    k = 0 if trend == "n" else 1
    intercept = params[0].copy() if k else np.zeros(d)
    coef = params[k:].reshape(lags, d, d).transpose(0, 2, 1).copy()
    if not residual_cov:
        return coef, intercept
    resid = Y - Z @ params
    dof = max(Z.shape[0] - Z.shape[1], 1)
    return coef, intercept, resid.T @ resid / dof


_MAX_REFINEMENTS = 4


def _solve_least_squares(Z: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Solve min ||Y - Z B|| by Cholesky of Z'Z with iterative refinement.

    Smooth joint trajectories make the lagged columns nearly collinear (cond(Z) ~ 1e6), so the
    normal equations alone lose about twice the digits of a QR solve; a few refinement steps on
    the residual recover them at the cost of one pass over Z each.
    """
    gram = Z.T @ Z
    try:
        factor = linalg.cho_factor(gram, lower=False, check_finite=False)
    except linalg.LinAlgError:
        # rank deficient (e.g. a joint that never moves): fall back to the minimum-norm solution
        return np.linalg.lstsq(Z, Y, rcond=None)[0]
    params = linalg.cho_solve(factor, Z.T @ Y, check_finite=False)
    scale = np.abs(params).max() or 1.0
    previous = np.inf
    for _ in range(_MAX_REFINEMENTS):
        correction = linalg.cho_solve(factor, Z.T @ (Y - Z @ params), check_finite=False)
        params += correction
        size = np.abs(correction).max()
        # stop once converged, or once rounding noise stops the corrections from shrinking
        if size <= 1e-12 * scale or size > 0.5 * previous:
            break
        previous = size
    return params


def companion_matrix(coef: np.ndarray) -> np.ndarray:
    """Companion matrix of a VAR, ndarray of shape (R*d, R*d); stable iff spectral radius < 1."""
    lags, d, _ = coef.shape
    top = np.hstack(list(coef))
    if lags == 1:
        return top
    bottom = np.hstack([np.eye(d * (lags - 1)), np.zeros((d * (lags - 1), d))])
    return np.vstack([top, bottom])


def var_forecast(history: np.ndarray, coef: np.ndarray, intercept: np.ndarray,
                 steps: int = 1) -> np.ndarray:
    """Iterated VAR forecast.

    Parameters
    ----------
    history : ndarray of shape (R, d)
        Last R commands, oldest first.
    coef : ndarray of shape (R, d, d)
    intercept : ndarray of shape (d,)
    steps : int

    Returns
    -------
    ndarray of shape (steps, d)
    """
    weights = stacked_weights(coef)
    buffer = np.array(history[-coef.shape[0]:], dtype=np.float64)
    out = np.empty((steps, coef.shape[1]))
    for k in range(steps):
        out[k] = intercept + weights @ buffer.ravel()
        buffer = np.vstack([buffer[1:], out[k]])
    return out


def stacked_weights(coef: np.ndarray) -> np.ndarray:
    """Weights W of shape (d, R*d) such that ``W @ window.ravel()`` is the lag sum, where
    ``window`` is (R, d) oldest first."""
    return np.hstack(list(coef[::-1]))


class VAR(Forecaster):
    """Vector autoregression VAR(R), OLS fit (the paper's FoReCo forecaster).

    Parameters
    ----------
    lags : int
        History length R.
    trend : {"c", "n"}
        ``"c"`` fits an intercept (statsmodels' default), ``"n"`` none.

    Attributes
    ----------
    coef_ : ndarray of shape (R, d, d)
    intercept_ : ndarray of shape (d,)
    """

    name = "var"
    _param_names = ("lags", "trend")
    _state_names = ("coef_", "intercept_")
    _optional_state_names = ("sigma_u_",)

    def __init__(self, lags: int = 10, trend: str = "c") -> None:
        self.lags = lags
        self.trend = trend

    def _validate_params(self) -> None:
        check_lags(self.lags)
        if self.trend not in _TRENDS:
            raise ConfigError(f"'trend' must be one of {_TRENDS}, got {self.trend!r}")

    def _fit(self, y: np.ndarray) -> None:
        self._fit_segments([y])

    def _fit_segments(self, segments: list[np.ndarray]) -> None:
        self.coef_, self.intercept_, self.sigma_u_ = fit_var_ols(
            segments, self.lags, self.trend, residual_cov=True)
        self._after_load()

    def _after_load(self) -> None:
        self._weights = stacked_weights(self.coef_)

    def _expected_state_shapes(self) -> dict[str, tuple[int, ...]]:
        d = self.n_features_
        return {"coef_": (self.lags, d, d), "intercept_": (d,), "sigma_u_": (d, d)}

    def forecast_spread(self, history: Any) -> np.ndarray | None:
        """Standard deviation of the one-step forecast error per joint (the residuals'); None
        for a model file written before the residual covariance was stored."""
        spread = self.chain_spread(1)
        return None if spread is None else spread[0]

    def burst_spread(self, steps: int) -> np.ndarray | None:
        """:meth:`chain_spread` (the spread of a chain does not depend on its history)."""
        return self.chain_spread(steps)

    def chain_spread(self, steps: int) -> np.ndarray | None:
        """Standard deviation per joint of the forecast error after 1 .. ``steps`` chained
        forecasts, shape (steps, d): the residual covariance propagated along the chain,
        ``MSE(h) = sum_{i<h} Psi_i Sigma_u Psi_i'`` with ``Psi_i`` the moving-average weights
        of the fitted VAR (``J A^i J'``, A the companion matrix; as statsmodels'
        ``VARResults.mse``). None without a stored residual covariance."""
        if getattr(self, "sigma_u_", None) is None:
            return None
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ConfigError(f"'steps' must be an int >= 1, got {steps!r}")
        check_steps = int(steps)
        d = self.coef_.shape[1]
        companion = companion_matrix(self.coef_)
        power = np.eye(companion.shape[0])
        total = np.zeros((d, d))
        out = np.empty((check_steps, d))
        for h in range(check_steps):
            psi = power[:d, :d]
            total = total + psi @ self.sigma_u_ @ psi.T
            out[h] = np.sqrt(np.maximum(np.diag(total), 0.0))
            power = companion @ power
        return out

    @property
    def spectral_radius_(self) -> float:
        """Largest eigenvalue modulus of the companion matrix (< 1: stable)."""
        return float(np.max(np.abs(np.linalg.eigvals(companion_matrix(self.coef_)))))

    def _predict_next(self, window: np.ndarray) -> np.ndarray:
        return self.intercept_ + self._weights @ window.ravel()

    def _linear_form(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Stacked weights (d, R*d) and the intercept; None for a subclass that changes
        :meth:`_predict_next` (its forecast need not be linear)."""
        if type(self)._predict_next is not VAR._predict_next:
            return None
        return stacked_weights(self.coef_), np.asarray(self.intercept_)

    def _predict_next_batch(self, windows: np.ndarray) -> np.ndarray:
        return self.intercept_ + windows.reshape(len(windows), -1) @ self._weights.T
