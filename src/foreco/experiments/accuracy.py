"""Forecast accuracy against the forecasting window (the paper's Fig. "forecast accuracy for
different forecasting windows").

Train on the first ``alpha`` of the experienced operator, test on the last ``beta`` of the
inexperienced one. From ``n_origins`` random points of the test stream, each model forecasts
``max_horizon`` consecutive commands from the true last R commands, feeding its forecasts back
(what FoReCo does during a burst). The RMSE for window w is over all w forecast commands of the
window, in radians (all joints) and in millimetres (end effector). For every model the best R
in the lag grid is the one with the lowest mean end-effector RMSE over windows 1..max_horizon.
A moving average over R = 1 is Hold, so MA's grid starts at R = 2 to stay a distinct baseline.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError
from foreco.forecast.base import Forecaster, make_forecaster, registered_forecasters
from foreco.experiments.progress import progress_bar

#: models with a fixed history (Hold R = 1, ConstantVelocity R = 2) are evaluated once
_LAG_FREE = {"hold": 1, "cv": 2}
#: smallest R worth evaluating: a moving average over R = 1 is Hold, so MA starts at R = 2
_MIN_LAGS = {"ma": 2}


@dataclass(frozen=True)
class AccuracyConfig:
    """Settings of the accuracy experiment."""

    models: tuple[str, ...] = ("hold", "ma", "var", "cv", "kalman", "es")
    lags: tuple[int, ...] = tuple(range(1, 21))
    #: lag grids that replace ``lags`` for models whose fit is slow (ES fits 6 statsmodels
    #: models; its parameters do not depend on R) or whose window is a filter's run-in
    model_lags: dict[str, tuple[int, ...]] = field(default_factory=lambda: {
        "kalman": (5, 10, 20), "es": (10,), "seq2seq": (5,)})
    max_horizon: int = 25
    alpha: float = 0.8
    beta: float = 0.2
    n_origins: int = 4000
    seed: int = 0

    def __post_init__(self) -> None:
        known = registered_forecasters()
        for name in self.models:
            if name not in known:
                raise ConfigError(f"accuracy.models: unknown forecaster {name!r}; "
                                  f"choose from {sorted(known)}")
        if not self.lags or any(not isinstance(r, int) or r < 1 for r in self.lags):
            raise ConfigError(f"accuracy.lags must be ints >= 1, got {self.lags!r}")
        if not isinstance(self.model_lags, dict):
            raise ConfigError(f"accuracy.model_lags must be a table of model = [R, ...], "
                              f"got {self.model_lags!r}")
        for name, grid in self.model_lags.items():
            if (not isinstance(grid, (list, tuple)) or not grid
                    or any(isinstance(r, bool) or not isinstance(r, int) or r < 1 for r in grid)):
                raise ConfigError(f"accuracy.model_lags.{name} must be ints >= 1, got {grid!r}")
        object.__setattr__(self, "model_lags", {k: tuple(v) for k, v in self.model_lags.items()})
        if not isinstance(self.max_horizon, int) or self.max_horizon < 1:
            raise ConfigError(f"accuracy.max_horizon must be an int >= 1, got {self.max_horizon!r}")
        for name in ("alpha", "beta"):
            value = getattr(self, name)
            if not 0.0 < value < 1.0:
                raise ConfigError(f"accuracy.{name} must be in (0, 1), got {value!r}")
        if not isinstance(self.n_origins, int) or self.n_origins < 1:
            raise ConfigError(f"accuracy.n_origins must be an int >= 1, got {self.n_origins!r}")


@dataclass(frozen=True)
class AccuracyResult:
    """Per (model, R): RMSE for windows 1..H.

    Attributes
    ----------
    rmse_mm : dict mapping (model, R) to ndarray of shape (H,)
    rmse_rad : dict mapping (model, R) to ndarray of shape (H,)
    best_lags : dict mapping model to its best R
    """

    config: AccuracyConfig
    rmse_mm: dict[tuple[str, int], np.ndarray]
    rmse_rad: dict[tuple[str, int], np.ndarray]
    best_lags: dict[str, int] = field(default_factory=dict)

    def best_curve(self, model: str, unit: str = "mm") -> np.ndarray:
        """RMSE against window (shape (H,)) at the model's best R."""
        table = self.rmse_mm if unit == "mm" else self.rmse_rad
        return table[(model, self.best_lags[model])]


def candidate_lags(model: str, lags: tuple[int, ...],
                   model_lags: dict[str, tuple[int, ...]] | None = None) -> tuple[int, ...]:
    """The R values worth evaluating for ``model``."""
    if model in _LAG_FREE:
        return (_LAG_FREE[model],)
    if model_lags and model in model_lags:
        return tuple(model_lags[model])
    useful = tuple(r for r in lags if r >= _MIN_LAGS.get(model, 1))
    if not useful:
        raise ConfigError(f"accuracy.lags {lags!r} has no R >= {_MIN_LAGS[model]} for {model!r}")
    return useful


def build_model(model: str, lags: int) -> Forecaster:
    """An unfitted forecaster of registry name ``model`` with history R = ``lags``."""
    return make_forecaster(model) if model in _LAG_FREE else make_forecaster(model, lags=lags)


def window_rmse(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Cumulative-window RMSE.

    Parameters
    ----------
    pred, truth : ndarray of shape (N, H, k)

    Returns
    -------
    ndarray of shape (H,)
        Entry w-1 is the RMSE over the first w forecast steps of every origin.
    """
    per_step = np.mean(np.sum((pred - truth) ** 2, axis=2), axis=0)  # (H,)
    return np.sqrt(np.cumsum(per_step) / np.arange(1, per_step.size + 1))


def run_accuracy(train: Trajectory, test: Trajectory, forward_kinematics: Callable[[np.ndarray], np.ndarray],
                 config: AccuracyConfig = AccuracyConfig(), show_progress: bool = True) -> AccuracyResult:
    """Evaluate every model and R of ``config`` (see the module docstring).

    Parameters
    ----------
    train : Trajectory
        Training commands (already the alpha share).
    test : Trajectory
        Test commands (already the beta share).
    forward_kinematics : callable
        ``(N, d) -> (N, 3)`` end-effector positions in metres.
    """
    max_lag = max(r for m in config.models
                  for r in candidate_lags(m, config.lags, config.model_lags))
    h = config.max_horizon
    if len(test) < max_lag + h + 1:
        raise ConfigError(f"the test stream has {len(test)} commands; the accuracy experiment "
                          f"needs more than max(lags) + max_horizon = {max_lag + h}")
    rng = np.random.default_rng(config.seed)
    valid = np.arange(max_lag, len(test) - h + 1)  # the window [o, o + h) must fit
    origins = np.sort(rng.choice(valid, size=min(config.n_origins, valid.size), replace=False))
    q = test.q
    truth_q = q[origins[:, None] + np.arange(h)]  # (N, H, d)
    truth_xyz = forward_kinematics(truth_q.reshape(-1, q.shape[1])).reshape(len(origins), h, 3)
    jobs = [(m, r) for m in config.models
            for r in candidate_lags(m, config.lags, config.model_lags)]
    rmse_mm: dict[tuple[str, int], np.ndarray] = {}
    rmse_rad: dict[tuple[str, int], np.ndarray] = {}
    for model_name, lags in progress_bar(jobs, "accuracy: fit + forecast", show_progress):
        model = build_model(model_name, lags).fit(train)
        windows = q[origins[:, None] + np.arange(-model.history_length, 0)]  # (N, R, d)
        pred_q = model.predict_batch(windows, h)
        pred_xyz = forward_kinematics(pred_q.reshape(-1, q.shape[1])).reshape(truth_xyz.shape)
        rmse_rad[(model_name, lags)] = window_rmse(pred_q, truth_q) / np.sqrt(q.shape[1])
        rmse_mm[(model_name, lags)] = window_rmse(pred_xyz, truth_xyz) * 1e3
    best = {m: min(candidate_lags(m, config.lags, config.model_lags),
                   key=lambda r: float(rmse_mm[(m, r)].mean()))
            for m in config.models}
    return AccuracyResult(config, rmse_mm, rmse_rad, best)


def accuracy_table(result: AccuracyResult, windows: tuple[int, ...] = (1, 5, 10, 25)) -> list[dict[str, Any]]:
    """Rows for the report: each model at its best R, RMSE at selected windows."""
    rows = []
    for model in result.config.models:
        mm, rad = result.best_curve(model, "mm"), result.best_curve(model, "rad")
        row: dict[str, Any] = {"model": model, "best R": result.best_lags[model]}
        for w in windows:
            if w <= mm.size:
                row[f"w={w} mm"] = float(mm[w - 1])
                row[f"w={w} rad"] = float(rad[w - 1])
        rows.append(row)
    return rows
