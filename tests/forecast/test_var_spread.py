"""VAR's forecast spread: the residual covariance propagated along the chain (issue 16)."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.errors import ConfigError
from foreco.forecast import VAR
from foreco.forecast.base import load_forecaster


def _series(n: int = 3000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a1 = np.array([[0.5, 0.1, 0.0], [0.0, 0.4, 0.2], [0.1, 0.0, 0.3]])
    a2 = np.array([[0.2, 0.0, 0.05], [0.05, 0.2, 0.0], [0.0, 0.1, 0.2]])
    y = np.zeros((n, 3))
    for t in range(2, n):
        y[t] = 0.1 + a1 @ y[t - 1] + a2 @ y[t - 2] + rng.normal(0, [0.1, 0.2, 0.05])
    return y


def test_the_chain_spread_is_statsmodels_forecast_mse():
    from statsmodels.tsa.api import VAR as StatsVAR

    y = _series()
    ours = VAR(lags=2).fit(y)
    theirs = StatsVAR(y).fit(2, trend="c")
    np.testing.assert_allclose(ours.sigma_u_, theirs.sigma_u, rtol=1e-9, atol=1e-12)
    want = np.sqrt(np.diagonal(theirs.mse(12), axis1=1, axis2=2))
    np.testing.assert_allclose(ours.chain_spread(12), want, rtol=1e-9)
    # one step: the residuals' standard deviations; the spread grows along the chain
    np.testing.assert_allclose(ours.forecast_spread(y[-2:]), np.sqrt(np.diag(ours.sigma_u_)))
    assert np.all(np.diff(ours.chain_spread(12), axis=0) >= 0)


def test_the_residual_covariance_survives_a_model_file_and_old_files_load(tmp_path):
    model = VAR(lags=2).fit(_series())
    path = model.save(tmp_path / "var.npz")
    back = load_forecaster(path)
    np.testing.assert_array_equal(back.sigma_u_, model.sigma_u_)
    # a file written before the covariance was stored: loads, says it has no spread
    with np.load(path) as archive:
        arrays = {k: archive[k] for k in archive.files if k != "state_sigma_u_"}
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    legacy = load_forecaster(old)
    assert legacy.forecast_spread(None) is None and legacy.chain_spread(3) is None
    np.testing.assert_array_equal(legacy.coef_, model.coef_)


@pytest.mark.parametrize("steps", [0, -1, 2.5, True])
def test_bad_steps_are_named(steps):
    model = VAR(lags=2).fit(_series(500))
    with pytest.raises(ConfigError, match="'steps'"):
        model.chain_spread(steps)
