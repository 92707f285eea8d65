"""Baselines: :class:`Hold` (the Niryo One stock behaviour) and :class:`MovingAverage`."""

from __future__ import annotations

import numpy as np

from foreco.forecast.base import Forecaster


class Hold(Forecaster):
    """Repeat the last executed command: what the Niryo One ROS stack does on a miss."""

    name = "hold"

    def __init__(self) -> None:
        self.lags = 1

    def _predict_next(self, window: np.ndarray) -> np.ndarray:
        return window[-1].copy()

    def _predict_steps(self, window: np.ndarray, steps: int) -> np.ndarray:
        return np.repeat(window[-1:], steps, axis=0)

    def _predict_next_batch(self, windows: np.ndarray) -> np.ndarray:
        return windows[:, -1].copy()


class MovingAverage(Forecaster):
    """Mean of the last ``lags`` commands (the paper's MA benchmark).

    Parameters
    ----------
    lags : int
        History length R.
    """

    name = "ma"
    _param_names = ("lags",)

    def __init__(self, lags: int = 5) -> None:
        self.lags = lags

    def _predict_next(self, window: np.ndarray) -> np.ndarray:
        return window.mean(axis=0)

    def _predict_next_batch(self, windows: np.ndarray) -> np.ndarray:
        return windows.mean(axis=1)
