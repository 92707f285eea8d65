"""Per-joint additive damped-trend Holt exponential smoothing, run over the last R commands.

For each joint, with level ``l``, trend ``b``, smoothing parameters ``alpha`` (level), ``beta``
(trend) and damping ``phi`` (statsmodels' ``holtwinters`` component form):

    ``l_t = alpha * y_t + (1 - alpha) * (l_{t-1} + phi * b_{t-1})``
    ``b_t = beta * (l_t - l_{t-1}) + (1 - beta) * phi * b_{t-1}``
    one-step forecast ``y_hat_{t+1} = l_t + phi * b_t``.

Inference. A forecast uses only the R window ``y_0 .. y_{R-1}`` (oldest first): the level starts
at the first command and the trend at the first difference, ``l_0 = y_0``, ``b_0 = y_1 - y_0``
(the state at the time of ``y_0``), the recursion runs over ``y_1 .. y_{R-1}`` and the forecast is
``l_{R-1} + phi * b_{R-1}``. This is statsmodels' ``ExponentialSmoothing`` on ``y_1 .. y_{R-1}``
with ``initialization_method="known"``, ``initial_level=y_0``, ``initial_trend=y_1 - y_0``.
Every step is linear, so the forecast is ``w_j @ window[:, j]`` for fixed per-joint weights
(summing to 1), computed once by running the recursion on the R unit impulses and used by
``_predict_next``, ``_predict_next_batch`` and :meth:`ExponentialSmoothing._linear_form`
(block-diagonal across joints) for the compiled recovery kernel.

Fit. ``fit`` estimates ``(alpha, beta, phi)`` per joint by least squares (statsmodels minimises
the SSE of the one-step forecasts) with
``statsmodels.tsa.holtwinters.ExponentialSmoothing(trend="add", damped_trend=True)`` (its
default estimated initial state and its bounds: ``0 <= beta <= alpha <= 1``,
``0.8 <= phi <= 0.995``) on the first ``max_train`` training commands (about 2 s per joint at
20000; the whole series is not needed to pin down three smoothing parameters). The optimiser
starts from statsmodels' default starting values (``use_brute=False``): its brute-force grid of
starting points tripled the fit time at 20000 commands and found the same optimum on every smooth
and noisy test series. statsmodels is imported only there (``pip install 'foreco[stats]'``).
A joint that never moves in the training data fits every parameter value exactly; it gets
:data:`CONSTANT_JOINT_PARAMS`.

Fit on several segments. statsmodels fits one series, and the series made by joining the
segments would teach it the jump at every join, so on a recording of several segments ``fit``
estimates ``(alpha, beta, phi)`` per joint itself, by least squares of the forecast the model
makes: the one-step error of the R-window forecast ``w(alpha, beta, phi) @ window`` over every
window inside the segments, pooled (as :class:`~foreco.forecast.kalman.Kalman` does), within
the same bounds (``beta = alpha * ratio``, ``0 <= ratio <= 1``), by ``scipy.optimize.minimize``
(L-BFGS-B) from the best point of a small grid (:data:`START_GRID`). The segments are used in
time order up to ``max_train`` commands; when those lie inside the first segment, the fit is
statsmodels' on them, as for one stream. The pooled fit needs no statsmodels. The two estimates
differ: statsmodels' scores the recursion over the whole series from an estimated initial
state, the pooled one the model's own R-window forecast. Measured on the Piper recording (R = 6,
43 training episodes, one-step RMSE over the 12 test episodes): pooled 0.01243 rad,
statsmodels on the longest episode alone 0.01242, statsmodels on the episodes joined 0.01270.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from foreco.errors import ConfigError, DataError
from foreco.forecast.base import Forecaster, window_starts
from foreco.forecast.perjoint import PerJointLinear

#: (alpha, beta, phi) of a joint that is constant in the training data: statsmodels' upper
#: bounds, what it estimates on smooth noise-free motion
CONSTANT_JOINT_PARAMS = (1.0, 1.0, 0.995)
#: bounds of the damping phi (statsmodels')
PHI_BOUNDS = (0.8, 0.995)
#: starting grid of the multi-segment fit: alpha, beta / alpha, phi
START_GRID = ((0.1, 0.5, 0.9, 1.0), (0.05, 0.5, 1.0), (0.8, 0.9, 0.98))


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(f"'{name}' must be an int >= {minimum}, got {value!r}")
    return int(value)


def holt_damped_filter(y: np.ndarray, alpha: float, beta: float, phi: float, level0: float,
                       trend0: float) -> tuple[np.ndarray, float]:
    """Run the damped-trend recursion over a 1-D series from a known initial state.

    Parameters
    ----------
    y : ndarray of shape (n,)
    alpha, beta, phi : float
    level0, trend0 : float
        State before ``y[0]``.

    Returns
    -------
    fitted : ndarray of shape (n,)
        One-step forecasts, ``fitted[t]`` predicts ``y[t]`` from ``y[:t]`` and the initial state
        (statsmodels' ``fittedvalues``).
    forecast : float
        Forecast of the value after ``y[-1]``.
    """
    level, trend = float(level0), float(trend0)
    fitted = np.empty(len(y))
    for t, value in enumerate(np.asarray(y, dtype=np.float64)):
        fitted[t] = level + phi * trend
        new_level = alpha * value + (1.0 - alpha) * (level + phi * trend)
        trend = beta * (new_level - level) + (1.0 - beta) * phi * trend
        level = new_level
    return fitted, level + phi * trend


def holt_weights(lags: int, alpha: float, beta: float, phi: float) -> np.ndarray:
    """Weights w of shape (R,) with ``forecast = w @ window`` for one joint's (R,) window.

    The level and trend are kept as coefficient vectors over the window (the recursion run on
    all R unit impulses at once), starting from ``l_0 = y_0``, ``b_0 = y_1 - y_0``.
    """
    level = np.zeros(lags)
    level[0] = 1.0
    trend = np.zeros(lags)
    trend[0], trend[1] = -1.0, 1.0
    for t in range(1, lags):
        new_level = (1.0 - alpha) * (level + phi * trend)
        new_level[t] += alpha
        trend = beta * (new_level - level) + (1.0 - beta) * phi * trend
        level = new_level
    return level + phi * trend


def fit_window_forecast(rows: np.ndarray, lags: int) -> tuple[float, float, float]:
    """``(alpha, beta, phi)`` minimising the squared one-step error of the R-window forecast.

    Parameters
    ----------
    rows : ndarray of shape (N, R + 1)
        One joint's windows (R commands) followed by the command to forecast.
    lags : int
        R.
    """
    from scipy.optimize import minimize

    # the weights sum to 1: forecasting the change from the last command is the same forecast
    # with less cancellation
    rows = rows - rows[:, lags - 1:lags]
    windows, target = rows[:, :lags], rows[:, lags]
    unit = float(target @ target) or 1.0  # scale the loss to O(1) for the optimiser

    def loss(x: np.ndarray) -> float:
        alpha, ratio, phi = x
        err = windows @ holt_weights(lags, alpha, alpha * ratio, phi) - target
        return float(err @ err) / unit

    grid = [np.array(point) for point in
            np.stack(np.meshgrid(*START_GRID, indexing="ij"), -1).reshape(-1, 3)]
    start = min(grid, key=loss)
    best = minimize(loss, start, method="L-BFGS-B", bounds=[(0.0, 1.0), (0.0, 1.0), PHI_BOUNDS])
    alpha, ratio, phi = best.x if best.fun <= loss(start) else start
    return float(alpha), float(alpha * ratio), float(phi)


class ExponentialSmoothing(PerJointLinear, Forecaster):
    """Per-joint additive damped-trend Holt smoothing over the last R commands.

    See the module docstring for the recursion, the initial state and the fit.

    Parameters
    ----------
    lags : int
        History length R (>= 2: the initial trend is the first difference).
    max_train : int
        ``fit`` estimates the parameters on the first ``max_train`` training commands (in
        time order over the segments).

    Attributes
    ----------
    alpha_, beta_, phi_ : ndarray of shape (d,)
        Level smoothing, trend smoothing and damping of each joint.
    weights_ : ndarray of shape (R, d)
        Cached forecast weights, ``forecast[j] = weights_[:, j] @ window[:, j]``.
    """

    name = "es"
    _param_names = ("lags", "max_train")
    _state_names = ("alpha_", "beta_", "phi_")

    def __init__(self, lags: int = 10, max_train: int = 20000) -> None:
        self.lags = lags
        self.max_train = max_train

    def _validate_params(self) -> None:
        _check_int("lags", self.lags, 2)
        _check_int("max_train", self.max_train, 10)

    def _expected_state_shapes(self) -> dict[str, tuple[int, ...]]:
        d = self.n_features_
        return {"alpha_": (d,), "beta_": (d,), "phi_": (d,)}

    # -- fit --------------------------------------------------------------------------------
    def _fit(self, y: np.ndarray) -> None:
        try:
            from statsmodels.tsa.holtwinters import ExponentialSmoothing as HoltWinters
        except ImportError as exc:
            raise ConfigError("ExponentialSmoothing.fit needs statsmodels, which is not "
                              "installed: pip install 'foreco[stats]'") from exc
        train = y[:int(self.max_train)]
        if len(y) > len(train):
            self._note_fit(f"parameters estimated on the first {len(train):,} commands "
                           f"(max_train)")
        params = np.empty((y.shape[1], 3))
        for j in range(y.shape[1]):
            series = train[:, j]
            if np.ptp(series) == 0:
                params[j] = CONSTANT_JOINT_PARAMS
                continue
            result = HoltWinters(series, trend="add", damped_trend=True).fit(use_brute=False)
            params[j] = (result.params["smoothing_level"], result.params["smoothing_trend"],
                         result.params["damping_trend"])
        self._set_params(params)

    def _fit_segments(self, segments: list[np.ndarray]) -> None:
        lags, budget = int(self.lags), int(self.max_train)
        used = []
        for seg in segments:  # in time order, up to max_train commands
            if budget < lags + 1:
                break
            used.append(seg[:budget])
            budget -= len(used[-1])
        if len(used) == 1:  # the first max_train commands lie inside one segment
            self._fit(segments[0])
            return
        n_used = sum(len(s) for s in used)
        if n_used < sum(len(s) for s in segments):
            self._note_fit(f"parameters estimated on the first {n_used:,} commands "
                           f"(max_train), in {len(used)} segments")
        y, starts = window_starts(used, lags)
        offsets = np.arange(lags + 1)
        params = np.empty((y.shape[1], 3))
        for j in range(y.shape[1]):
            rows = y[starts[:, None] + offsets, j]
            if np.all(rows == rows[:, :1]):  # never moves inside a segment
                params[j] = CONSTANT_JOINT_PARAMS
            else:
                params[j] = fit_window_forecast(rows, lags)
        self._set_params(params)

    def _set_params(self, params: np.ndarray) -> None:
        # statsmodels' optimiser keeps to its bounds; clip only its last-ulp excursions
        self.alpha_ = np.clip(params[:, 0], 0.0, 1.0)
        self.beta_ = np.clip(params[:, 1], 0.0, 1.0)
        self.phi_ = np.clip(params[:, 2], np.finfo(float).tiny, 1.0)
        self._after_load()

    def _after_load(self) -> None:
        self.alpha_, self.beta_, self.phi_ = (np.asarray(a, dtype=np.float64)
                                              for a in (self.alpha_, self.beta_, self.phi_))
        ranges = {"alpha_": (self.alpha_ >= 0) & (self.alpha_ <= 1),
                  "beta_": (self.beta_ >= 0) & (self.beta_ <= 1),
                  "phi_": (self.phi_ > 0) & (self.phi_ <= 1)}
        for key, ok in ranges.items():
            if not np.all(ok):
                bound = "in (0, 1]" if key == "phi_" else "in [0, 1]"
                raise DataError(f"'{key}' must be {bound}, got {getattr(self, key).tolist()}")
        self.weights_ = np.stack([holt_weights(int(self.lags), a, b, p)
                                  for a, b, p in zip(self.alpha_, self.beta_, self.phi_)], axis=1)

    # the forecast methods and _linear_form come from PerJointLinear
