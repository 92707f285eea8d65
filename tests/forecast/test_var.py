"""VAR: golden test against statsmodels, bad parameters, stability."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.errors import ConfigError, DataError
from foreco.forecast import VAR, MovingAverage, companion_matrix, var_forecast

from ..conftest import smooth_stream

sm_var = pytest.importorskip("statsmodels.tsa.api").VAR


@pytest.mark.parametrize("lags", [1, 3, 10, 20])
def test_coefficients_equal_statsmodels(lags):
    y = smooth_stream(4000, seed=lags) + 0.001 * np.random.default_rng(lags).normal(size=(4000, 6))
    ours = VAR(lags=lags).fit(y)
    ref = sm_var(y).fit(lags, trend="c")
    np.testing.assert_allclose(ours.coef_, ref.coefs, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ours.intercept_, ref.intercept, rtol=0, atol=1e-8)
    history = y[-lags:]
    np.testing.assert_allclose(ours.predict(history, 10), ref.forecast(history, 10),
                               rtol=0, atol=1e-8)


def test_no_trend_equals_statsmodels():
    y = smooth_stream(3000, seed=7)
    ours = VAR(lags=4, trend="n").fit(y)
    ref = sm_var(y).fit(4, trend="n")
    np.testing.assert_allclose(ours.coef_, ref.coefs, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(ours.intercept_, np.zeros(6))


def test_var_forecast_pure_function_matches_class():
    y = smooth_stream(2000)
    model = VAR(lags=6).fit(y)
    np.testing.assert_allclose(var_forecast(y[-6:], model.coef_, model.intercept_, 5),
                               model.predict(y[-6:], 5), rtol=0, atol=1e-13)


def test_var_beats_moving_average_on_smooth_motion():
    y = smooth_stream(6000)
    train, test = y[:4000], y[4000:]
    var, ma = VAR(lags=5).fit(train), MovingAverage(lags=5).fit(train)
    err = {m.name: np.mean([(m.predict(test[i - 5:i])[0] - test[i]) ** 2
                            for i in range(5, 1500)]) for m in (var, ma)}
    assert err["var"] < 0.01 * err["ma"]


def test_companion_matrix_spectral_radius_of_known_ar1():
    coef = np.array([[[0.5, 0.0], [0.0, 0.9]]])
    assert np.isclose(np.max(np.abs(np.linalg.eigvals(companion_matrix(coef)))), 0.9)
    model = VAR(lags=1).fit(smooth_stream(2000, d=2))
    assert model.spectral_radius_ > 0


@pytest.mark.parametrize("kwargs, match", [({"lags": 0}, "lags"), ({"lags": 2.5}, "lags"),
                                           ({"trend": "ct"}, "trend")])
def test_bad_parameters_raise_at_fit(kwargs, match):
    model = VAR(**kwargs)  # constructors only store
    with pytest.raises(ConfigError, match=match):
        model.fit(smooth_stream(500))


def test_too_short_data():
    with pytest.raises(DataError, match="rows"):
        VAR(lags=20).fit(smooth_stream(10))
