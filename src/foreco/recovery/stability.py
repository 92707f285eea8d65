"""A stability guard for any linear one-step forecast: anchor it at the pose, damp its velocity.

A fitted VAR forecasts ``q_hat = c + sum_m A_m w_m`` from the window ``w_0 .. w_{R-1}`` (oldest
first). Two properties make its fed-back chain unsafe on long bursts, and neither depends on
the data being noise-free (a VAR(5) fitted on a real 20 ms log has a companion spectral radius
of 0.9994, one on the synthetic operators 0.9991):

* **Drift at rest.** A constant window ``w_m = x`` forecasts ``c + (sum A_m) x``, which is not
  ``x`` unless ``x`` is the model's mean: the chain moves a resting arm.
* **Slow modes.** The position dynamics have a root near 1 (positions are integrated
  velocities), so errors that enter the chain decay slowly or grow.

:func:`anchored_form` removes the first exactly: it replaces the intercept by ``(I - sum A_m)
x_last``, i.e. it forecasts the *step* ``sum_m A_m (w_m - w_{R-1})`` from the newest pose. A
constant window then forecasts itself (to rounding), whatever pose it rests at. The anchored
model is a VAR on velocities ``v_j = w_j - w_{j-1}`` of order R - 1,

    ``q_hat - w_{R-1} = sum_{j=1}^{R-1} B_j v_j``,   ``B_j = -sum_{m<j} A_m``,

and :func:`damped_form` projects the spectral radius of that velocity VAR's companion matrix
to at most ``max_radius`` by scaling lag ``l``'s coefficient by ``lambda**l`` (which scales
every companion eigenvalue by ``lambda``), so the chain's velocity decays: the forecast comes
to rest instead of running away. Both are exact transforms of the weights, so the result is
still a linear forecast that every form of the recovery rule runs the same way.
"""

from __future__ import annotations

import numpy as np

# companion_radius moved to the forecast layer (load_forecaster refuses exploding model files);
# re-exported here
from foreco.forecast.linear_form import companion_radius
from foreco.forecast.linear_form import lag_radius as _radius
from foreco.forecast.linear_form import weight_blocks as _blocks

__all__ = ["anchored_form", "companion_radius", "damped_form", "stabilised_form",
           "velocity_blocks", "velocity_radius"]


def _weights(blocks: np.ndarray) -> np.ndarray:
    lags, d, _ = blocks.shape
    return np.ascontiguousarray(blocks.transpose(1, 0, 2).reshape(d, lags * d))


def anchored_form(weights: np.ndarray, intercept: np.ndarray,
                  lags: int) -> tuple[np.ndarray, np.ndarray]:
    """The forecast anchored at the newest pose: a constant window forecasts itself.

    Returns weights with ``sum_m A_m = I`` and a zero intercept (see the module docstring).
    """
    blocks = _blocks(weights, lags).copy()
    d = blocks.shape[1]
    blocks[lags - 1] += np.eye(d) - blocks.sum(axis=0)
    return _weights(blocks), np.zeros(len(intercept))


def velocity_blocks(weights: np.ndarray, lags: int) -> list[np.ndarray]:
    """The velocity VAR ``B_1 .. B_{R-1}`` of an anchored form (``B_j`` multiplies ``v_j``)."""
    blocks = _blocks(weights, lags)
    return [-blocks[:j].sum(axis=0) for j in range(1, lags)]


def velocity_radius(weights: np.ndarray, lags: int) -> float:
    """Spectral radius of the anchored form's velocity companion matrix (0 for R <= 1)."""
    b = velocity_blocks(weights, lags)
    return _radius(b[::-1]) if b else 0.0         # lag 1 = the newest velocity, B_{R-1}


def damped_form(weights: np.ndarray, lags: int, max_radius: float) -> np.ndarray:
    """Anchored ``weights`` with the velocity companion's spectral radius at most
    ``max_radius`` (unchanged when it already is)."""
    b = velocity_blocks(weights, lags)
    radius = _radius(b[::-1]) if b else 0.0
    if radius <= max_radius:
        return np.ascontiguousarray(weights, dtype=np.float64)
    scale = max_radius / radius
    d = weights.shape[0]
    # B_j is the coefficient of lag R - j; scaling lag l by scale**l scales the eigenvalues
    damped = [bj * scale ** (lags - j) for j, bj in enumerate(b, start=1)]
    blocks = np.empty((lags, d, d))
    blocks[0] = -damped[0]
    for m in range(1, lags - 1):
        blocks[m] = damped[m - 1] - damped[m]
    blocks[lags - 1] = np.eye(d) + damped[-1]
    return _weights(blocks)


def stabilised_form(weights: np.ndarray, intercept: np.ndarray, lags: int,
                    max_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`anchored_form`, then :func:`damped_form`: the ``stabilise`` switch's forecast."""
    anchored, zero = anchored_form(weights, intercept, lags)
    return damped_form(anchored, lags, max_radius), zero

