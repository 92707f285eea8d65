"""Forecasts that are a fixed weighted sum of each joint's own window (Kalman, smoothing)."""

from __future__ import annotations

import numpy as np


class PerJointLinear:
    """Mixin for forecasters whose learned ``weights_`` (R, d) give, per joint j,
    ``q_hat[j] = sum_r weights_[r, j] * window[r, j]``; supplies the forecast methods and the
    block-diagonal ``_linear_form`` the compiled recovery kernel runs."""

    weights_: np.ndarray

    def _predict_next(self, window: np.ndarray) -> np.ndarray:
        return np.einsum("rd,rd->d", self.weights_, window)

    def _predict_next_batch(self, windows: np.ndarray) -> np.ndarray:
        return np.einsum("nrd,rd->nd", windows, self.weights_)

    def _linear_form(self) -> tuple[np.ndarray, np.ndarray]:
        """Block-diagonal weights of shape (d, R*d) on the flattened window, zero intercept."""
        lags, d = self.weights_.shape
        weights = np.zeros((d, lags, d))
        joints = np.arange(d)
        weights[joints, :, joints] = self.weights_.T
        return weights.reshape(d, lags * d), np.zeros(d)
