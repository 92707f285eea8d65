"""Forecasters: one contract (:class:`Forecaster`), baselines and VAR."""

from foreco.forecast.base import (
    FitSummary,
    Forecaster,
    ForecastStream,
    check_is_fitted,
    load_forecaster,
    make_forecaster,
    registered_forecasters,
)
from foreco.forecast.kalman import Kalman
from foreco.forecast.motion_match import MotionMatch
from foreco.forecast.online import OnlineVAR
from foreco.forecast.period import PERIOD_RTOL, check_model_period, model_period_s
from foreco.forecast.seq2seq import Seq2Seq
from foreco.forecast.simple import ConstantVelocity, Hold, MovingAverage
from foreco.forecast.smoothing import ExponentialSmoothing
from foreco.forecast.var import VAR, companion_matrix, fit_var_ols, var_forecast

__all__ = [
    "ConstantVelocity", "ExponentialSmoothing", "FitSummary", "Forecaster", "ForecastStream",
    "Hold", "Kalman", "MotionMatch", "MovingAverage", "OnlineVAR", "PERIOD_RTOL", "Seq2Seq", "VAR",
    "check_is_fitted", "check_model_period", "companion_matrix", "fit_var_ols", "load_forecaster",
    "make_forecaster", "model_period_s", "registered_forecasters", "var_forecast",
]
