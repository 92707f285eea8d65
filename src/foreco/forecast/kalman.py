"""Per-joint constant-acceleration Kalman filter, run over the last R commands.

Each joint is an independent state ``x = (position, velocity, acceleration)`` evolving as the
*discrete Wiener process acceleration* model (Bar-Shalom, Li & Kirubarajan,
*Estimation with Applications to Tracking and Navigation*, 2001, ch. 6),

    ``x_{t+1} = F x_t + G v_t``,  ``F = [[1, T, T^2/2], [0, 1, T], [0, 0, 1]]``,
    ``G = (T^2/2, T, 1)'``,  ``v_t ~ N(0, q)``,

i.e. the acceleration changes by an independent (white-jerk) increment every period ``T =
period_s``, so the process noise covariance is ``Q = q G G'``. The command is the position seen
with white noise of variance ``r``: ``y_t = (1, 0, 0) x_t + w_t``. Only the ratio
``noise_ratio = q / r`` changes the forecast (the filter's mean is invariant to scaling q, r and
the prior covariance together), so the filter works with ``r = 1``.

Prior. The filter starts at the window's first command as if it had just observed it from a
diffuse prior: mean ``(y_0, 0, 0)``, covariance ``diag(1, kappa / T^2, kappa / T^4)`` (in units of
``r``) with ``kappa =`` :data:`PRIOR_SCALE` ``= 1e8``: the position is known to one measurement's
accuracy, while the prior standard deviations of one period's motion due to velocity (``v T``)
and to acceleration (``a T^2``) are 1e4 times the measurement noise, i.e. almost no prior
information. It then predicts and updates on ``y_1 .. y_{R-1}`` and predicts one step ahead. A
forecast therefore depends only on the R window (no state carried between forecasts), which is
what FoReCo's recovery needs. The zero prior mean of velocity and acceleration biases the forecast
of a steady motion by O(1/kappa), more so at large ratios (R = 10, 0.5 rad/s: 4e-12 rad at
``q T^4 / r = 1``, 1e-8 at 1e4, 2e-6 at 1e6); a larger kappa costs digits in the covariance
recursion (the first update cancels about ``log10(kappa)`` of them).

Linearity. With a fixed prior covariance, gains and ratio the filtered mean is a fixed linear
function of the window, ``forecast_j = sum_t w_j[t] * window[t, j]`` (the weights sum to 1: a
constant window is forecast exactly). The weights are computed once per joint by running the
filter's mean recursion on the R unit impulses at once, cached, and used by ``_predict_next``,
``_predict_next_batch`` and :meth:`Kalman._linear_form` (block-diagonal across joints) for the
compiled recovery kernel.

Fit. ``fit`` chooses each joint's ``noise_ratio`` minimising the one-step-ahead mean squared
error of that forecast over at most ``max_windows`` evenly spaced windows of the training data
(windows inside each segment, pooled: :func:`~foreco.forecast.base.window_starts`),
by a bounded 1-D search in ``log10`` of the dimensionless ratio ``q T^4 / r`` over
:data:`RATIO_SEARCH_BOUNDS` (scipy.optimize.minimize_scalar, method ``"bounded"``). Small ratios
make the filter a least-squares quadratic fit over the whole window, extrapolated one step;
large ones follow the latest commands ever more closely, with large alternating weights that
amplify command noise (the model's noise is rank one, along ``G``), so noisy data pick smaller
ratios than smooth data.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from foreco.errors import ConfigError, DataError
from foreco.forecast.base import Forecaster, window_starts
from foreco.forecast.perjoint import PerJointLinear

#: prior variance scale of velocity (times T^2) and acceleration (times T^4), in units of r
PRIOR_SCALE = 1e8
#: bounds of the fit's search in log10 of the dimensionless ratio ``q T^4 / r``
RATIO_SEARCH_BOUNDS = (-12.0, 8.0)
#: absolute tolerance of the search in log10 units
_SEARCH_XATOL = 1e-4


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(f"'{name}' must be an int >= {minimum}, got {value!r}")
    return int(value)


def _check_positive_float(name: str, value: Any) -> float:
    if (isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating))
            or not math.isfinite(value) or value <= 0):
        raise ConfigError(f"'{name}' must be a finite number > 0, got {value!r}")
    return float(value)


def dwpa_matrices(period_s: float, noise_ratio: float) -> tuple[np.ndarray, np.ndarray,
                                                                 np.ndarray]:
    """Transition, process noise covariance (``r = 1``) and prior covariance of the model, in
    physical units, e.g. for a generic Kalman filter such as statsmodels'.

    Parameters
    ----------
    period_s : float
        Command period T in seconds.
    noise_ratio : float
        ``q / r``.

    Returns
    -------
    F : ndarray of shape (3, 3)
    Q : ndarray of shape (3, 3)
        ``noise_ratio * G G'`` with ``G = (T^2/2, T, 1)'``.
    P0 : ndarray of shape (3, 3)
        Covariance of the state after the first command, ``diag(1, kappa/T^2, kappa/T^4)``.
    """
    T = float(period_s)
    F = np.array([[1.0, T, 0.5 * T * T], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    G = np.array([0.5 * T * T, T, 1.0])
    Q = float(noise_ratio) * np.outer(G, G)
    P0 = np.diag([1.0, PRIOR_SCALE / T**2, PRIOR_SCALE / T**4])
    return F, Q, P0


def kalman_weights(lags: int, period_s: float, noise_ratio: float) -> np.ndarray:
    """Weights w of shape (R,) with ``forecast = w @ window`` for one joint's (R,) window.

    Runs the filter's mean recursion on all R unit impulses at once: the state mean is kept as a
    (3, R) matrix ``A`` with ``x = A @ window``; the covariance recursion does not depend on the
    data. For accuracy the filter runs in per-period units, state ``(p, v T, a T^2)`` (where the
    model reads ``F = [[1, 1, 1/2], [0, 1, 1], [0, 0, 1]]``, ``G = T^2 (1/2, 1, 1)'`` and the prior
    ``diag(1, kappa, kappa)``; the forecast depends on T only through ``q T^4 / r``), and as a
    square-root filter (orthogonal triangularisations of the covariance factors): the diffuse
    prior's first updates cancel about ``log10(kappa)`` digits of a covariance but only half as
    many of its square root, which keeps the weights within ~1e-12 of exact arithmetic.
    """
    scaled = float(noise_ratio) * float(period_s) ** 4
    F = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    noise = math.sqrt(scaled) * np.array([[0.5], [1.0], [1.0]])
    root = np.diag([1.0, math.sqrt(PRIOR_SCALE), math.sqrt(PRIOR_SCALE)])  # P = root @ root.T
    A = np.zeros((3, lags))
    A[0, 0] = 1.0  # x_0 = (y_0, 0, 0)
    pre = np.zeros((4, 4))
    pre[0, 0] = 1.0  # square root of the measurement variance r = 1
    for t in range(1, lags):
        A = F @ A
        root = _lower_factor(np.hstack([F @ root, noise]))  # predicted: F P F' + Q
        pre[0, 1:] = root[0]
        pre[1:, 1:] = root
        post = _lower_factor(pre)  # [[sqrt(S), 0], [P H' / sqrt(S), sqrt(P_post)]]
        gain = post[1:, 0] / post[0, 0]
        root = post[1:, 1:]
        A -= np.outer(gain, A[0])  # x += K (y_t - H x)
        A[:, t] += gain
    return (F[0] @ A).copy()


def _lower_factor(M: np.ndarray) -> np.ndarray:
    """A lower-triangular L with ``L @ L.T == M @ M.T`` (QR of ``M.T``)."""
    return np.linalg.qr(M.T, mode="r").T


def _best_scaled_ratio(windows: np.ndarray, target: np.ndarray) -> float:
    """The ``q T^4 / r`` with the least squared one-step error of (N, R) windows on targets."""
    from scipy.optimize import minimize_scalar

    lags = windows.shape[1]

    def loss(log_scaled: float) -> float:
        # kalman_weights depends on T only through q T^4, so any period with q = s / T^4 will do
        err = windows @ kalman_weights(lags, 1.0, 10.0**log_scaled) - target
        return float(err @ err)

    best = minimize_scalar(loss, bounds=RATIO_SEARCH_BOUNDS, method="bounded",
                           options={"xatol": _SEARCH_XATOL})
    return 10.0 ** float(best.x)


class Kalman(PerJointLinear, Forecaster):
    """Independent per-joint constant-acceleration Kalman filter over the last R commands.

    See the module docstring for the model, the prior and the fit.

    Parameters
    ----------
    lags : int
        History length R the filter runs over (>= 3: one command per state component).
    period_s : float
        Command period T in seconds (0.02 for FoReCo's 50 Hz commands). The forecast depends on
        it only through the dimensionless ``q T^4 / r``, so it sets the units of
        ``noise_ratio_``.
    max_windows : int
        ``fit`` scores each candidate ratio on at most this many evenly spaced training windows.

    Attributes
    ----------
    noise_ratio_ : ndarray of shape (d,)
        Learned process-to-measurement noise ratio ``q / r`` of each joint, in s^-4 (q is the
        variance of the per-period acceleration increment, r that of the command noise).
    weights_ : ndarray of shape (R, d)
        Cached forecast weights, ``forecast[j] = weights_[:, j] @ window[:, j]``.
    """

    name = "kalman"
    _param_names = ("lags", "period_s", "max_windows")
    _state_names = ("noise_ratio_",)

    def __init__(self, lags: int = 10, period_s: float = 0.02, max_windows: int = 20000) -> None:
        self.lags = lags
        self.period_s = period_s
        self.max_windows = max_windows

    def _validate_params(self) -> None:
        _check_int("lags", self.lags, 3)
        _check_positive_float("period_s", self.period_s)
        _check_int("max_windows", self.max_windows, 1)

    def _expected_state_shapes(self) -> dict[str, tuple[int, ...]]:
        return {"noise_ratio_": (self.n_features_,)}

    # -- fit --------------------------------------------------------------------------------
    def _fit(self, y: np.ndarray) -> None:
        self._fit_segments([y])

    def _fit_segments(self, segments: list[np.ndarray]) -> None:
        lags = int(self.lags)
        y, starts = window_starts(segments, lags, int(self.max_windows))
        offsets = np.arange(lags + 1)
        scaled = np.empty(y.shape[1])
        for j in range(y.shape[1]):
            rows = y[starts[:, None] + offsets, j]  # (N, R + 1): window then target
            # the weights sum to 1, so forecasting the change from the last command is the same
            # forecast with less cancellation
            rows = rows - rows[:, lags - 1:lags]
            scaled[j] = _best_scaled_ratio(rows[:, :lags], rows[:, lags])
        self.noise_ratio_ = scaled / float(self.period_s) ** 4
        self._after_load()

    def _after_load(self) -> None:
        ratios = np.asarray(self.noise_ratio_, dtype=np.float64)
        if np.any(ratios <= 0):
            raise DataError(f"'noise_ratio_' must be > 0, got {ratios.tolist()}")
        self.noise_ratio_ = ratios
        lags, period = int(self.lags), float(self.period_s)
        self.weights_ = np.stack([kalman_weights(lags, period, r) for r in ratios], axis=1)

    # the forecast methods and _linear_form come from PerJointLinear
