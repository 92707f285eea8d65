"""Baselines: :class:`Hold` (the Niryo One stock behaviour), :class:`ConstantVelocity` (what a UR
controller's ``servoj`` does on a missed cycle) and :class:`MovingAverage`."""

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


class ConstantVelocity(Forecaster):
    """Keep the last speed: ``next = last + (last - previous)``.

    What Universal Robots' ``servoj`` does when a cycle's command is missing: it extrapolates
    with the last commanded joint speed. Fed back over a burst this extrapolates linearly,
    ``k`` steps ahead ``last + k * (last - previous)``. No parameters; ``lags`` is fixed at 2.

    The forecast is computed as ``2 * last - previous``, the same two IEEE operations as the
    compiled recovery kernel's lag sum over :meth:`_linear_form`, so both give identical bits.
    """

    name = "cv"

    def __init__(self) -> None:
        self.lags = 2

    def _predict_next(self, window: np.ndarray) -> np.ndarray:
        return 2.0 * window[-1] - window[-2]

    def _predict_next_batch(self, windows: np.ndarray) -> np.ndarray:
        return 2.0 * windows[:, -1] - windows[:, -2]

    def _linear_form(self) -> tuple[np.ndarray, np.ndarray]:
        """Weights ``[-I, 2I]`` of shape (d, 2d) on the (previous, last) window, no intercept."""
        d = self.n_features_
        eye = np.eye(d)
        return np.hstack([-eye, 2.0 * eye]), np.zeros(d)
