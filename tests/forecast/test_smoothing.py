"""ExponentialSmoothing: the recursion against statsmodels, the fit, the linear form."""

from __future__ import annotations

import importlib.util
import sys
import warnings

import numpy as np
import pytest

from foreco.errors import ConfigError, DataError
from foreco.forecast import load_forecaster, registered_forecasters
from foreco.forecast.smoothing import (CONSTANT_JOINT_PARAMS, ExponentialSmoothing,
                                       holt_damped_filter, holt_weights)
from foreco.recovery.compiled import lag_sum_rows, linear_form

from ..conftest import smooth_stream

holtwinters = pytest.importorskip("statsmodels.tsa.holtwinters")

PARAMS = [(0.5, 0.2, 0.9), (0.3, 0.3, 0.85), (1.0, 1.0, 0.995), (0.05, 0.01, 0.999),
          (0.8, 0.1, 1.0)]


def statsmodels_fixed(y, alpha, beta, phi, level0, trend0):
    """statsmodels' damped additive Holt with fixed parameters and a known initial state."""
    model = holtwinters.ExponentialSmoothing(
        y, trend="add", damped_trend=True, initialization_method="known",
        initial_level=level0, initial_trend=trend0)
    return model.fit(smoothing_level=alpha, smoothing_trend=beta, damping_trend=phi,
                     optimized=False)


def noisy(n: int, scale: float, seed: int = 0, d: int = 6) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return smooth_stream(n, d=d, seed=seed) + scale * rng.normal(size=(n, d))


@pytest.mark.parametrize("alpha, beta, phi", PARAMS)
def test_recursion_equals_statsmodels_fitted_values(alpha, beta, phi):
    y = noisy(2000, 0.01)[:, 1]
    result = statsmodels_fixed(y, alpha, beta, phi, y[0] + 0.05, -0.01)
    fitted, forecast = holt_damped_filter(y, alpha, beta, phi, y[0] + 0.05, -0.01)
    np.testing.assert_allclose(fitted, result.fittedvalues, rtol=0, atol=1e-10)
    assert abs(forecast - result.forecast(1)[0]) < 1e-10


@pytest.mark.parametrize("alpha, beta, phi", PARAMS)
@pytest.mark.parametrize("lags", [2, 3, 10, 30])
def test_window_forecast_equals_statsmodels(alpha, beta, phi, lags):
    y = noisy(500, 0.003, seed=lags)[:, 0]
    weights = holt_weights(lags, alpha, beta, phi)
    assert abs(weights.sum() - 1.0) < 1e-12
    for start in (lags, 200, 499):
        window = y[start - lags:start]
        # the documented inference: l_0 = y_0, b_0 = y_1 - y_0, recursion over y_1 .. y_{R-1}
        level0, trend0 = window[0], window[1] - window[0]
        direct = holt_damped_filter(window[1:], alpha, beta, phi, level0, trend0)[1]
        assert abs(weights @ window - direct) < 1e-12
        if lags >= 3:  # statsmodels needs two observations
            result = statsmodels_fixed(window[1:], alpha, beta, phi, level0, trend0)
            assert abs(weights @ window - result.forecast(1)[0]) < 1e-10


def test_model_forecast_uses_each_joints_parameters():
    y = noisy(3000, 0.002)
    model = ExponentialSmoothing(lags=8, max_train=1500).fit(y)
    assert model.weights_.shape == (8, 6)
    window = y[1000:1008]
    expected = [statsmodels_fixed(window[1:, j], model.alpha_[j], model.beta_[j], model.phi_[j],
                                  window[0, j], window[1, j] - window[0, j]).forecast(1)[0]
                for j in range(6)]
    np.testing.assert_allclose(model.predict(window)[0], expected, rtol=0, atol=1e-10)


def test_fit_gives_parameters_in_range():
    for scale in (0.0, 1e-3, 1e-2):
        model = ExponentialSmoothing(max_train=2000).fit(noisy(2500, scale, seed=1))
        for values in (model.alpha_, model.beta_, model.phi_):
            assert values.shape == (6,)
            assert np.all(np.isfinite(values))
        assert np.all((model.alpha_ >= 0) & (model.alpha_ <= 1))
        assert np.all((model.beta_ >= 0) & (model.beta_ <= model.alpha_ + 1e-12))
        assert np.all((model.phi_ >= 0.8) & (model.phi_ <= 0.995))
        if scale == 1e-2:  # noisy commands are smoothed, not followed
            assert np.all(model.alpha_ < 0.9)


def test_fit_equals_statsmodels_estimates():
    """Our fit against statsmodels' own, independently run one: its default optimisation (a
    brute-force grid of starting points, which ``fit`` skips), whose optimum the parameters must
    match, and whose SSE ours must reach (ours scored by statsmodels with them held fixed)."""
    y = noisy(1200, 3e-3, seed=2, d=2)
    model = ExponentialSmoothing().fit(y)
    for j in range(2):
        ref = holtwinters.ExponentialSmoothing(y[:, j], trend="add", damped_trend=True).fit()
        np.testing.assert_allclose(
            [model.alpha_[j], model.beta_[j], model.phi_[j]],
            [ref.params["smoothing_level"], ref.params["smoothing_trend"],
             ref.params["damping_trend"]], rtol=0, atol=1e-4)
        ours = holtwinters.ExponentialSmoothing(y[:, j], trend="add", damped_trend=True).fit(
            smoothing_level=model.alpha_[j], smoothing_trend=model.beta_[j],
            damping_trend=model.phi_[j], use_brute=False)
        assert ours.params["smoothing_level"] == model.alpha_[j]  # held, not re-fitted
        assert ours.sse <= ref.sse * (1 + 1e-6), (ours.sse, ref.sse)


def test_fit_uses_only_the_first_max_train_rows():
    y = noisy(2000, 3e-3, seed=3, d=2)
    head = ExponentialSmoothing(max_train=600).fit(y[:600])
    capped = ExponentialSmoothing(max_train=600).fit(y)
    np.testing.assert_array_equal(capped.alpha_, head.alpha_)
    np.testing.assert_array_equal(capped.phi_, head.phi_)


def test_constant_joint_gets_the_documented_parameters():
    y = noisy(800, 1e-3, d=3)
    y[:, 1] = 0.4
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = ExponentialSmoothing(lags=5).fit(y)
    assert (model.alpha_[1], model.beta_[1], model.phi_[1]) == CONSTANT_JOINT_PARAMS
    np.testing.assert_allclose(model.predict(y[:20], 6)[:, 1], 0.4, rtol=0, atol=1e-14)


def test_missing_statsmodels_is_a_config_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "statsmodels.tsa.holtwinters", None)
    with pytest.raises(ConfigError, match=r"pip install 'foreco\[stats\]'"):
        ExponentialSmoothing().fit(smooth_stream(100))


def test_linear_form_reproduces_predict_next():
    model = ExponentialSmoothing(lags=6, max_train=800).fit(noisy(1000, 1e-3))
    weights, intercept = linear_form(model)
    assert weights.shape == (6, 36)
    np.testing.assert_array_equal(intercept, np.zeros(6))
    mask = np.tile(np.eye(6, dtype=bool), (1, 6))
    assert np.all(weights[~mask] == 0)
    windows = np.random.default_rng(4).normal(size=(200, 6, 6))
    expected = np.stack([model._predict_next(w) for w in windows])
    np.testing.assert_allclose(windows.reshape(200, -1) @ weights.T + intercept, expected,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(lag_sum_rows(windows, weights, intercept), expected,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(model._predict_next_batch(windows), expected, rtol=0, atol=1e-12)


def test_save_load_round_trip(tmp_path):
    y = noisy(1000, 1e-3)
    model = ExponentialSmoothing(lags=7, max_train=700).fit(y)
    loaded = load_forecaster(model.save(tmp_path / "es.npz"))
    assert isinstance(loaded, ExponentialSmoothing)
    assert loaded.get_params() == {"lags": 7, "max_train": 700}
    np.testing.assert_array_equal(loaded.weights_, model.weights_)
    np.testing.assert_array_equal(loaded.predict(y[:50], 8), model.predict(y[:50], 8))


def test_load_rejects_bad_state(tmp_path):
    model = ExponentialSmoothing(lags=4, max_train=300).fit(noisy(400, 1e-3))
    path = model.save(tmp_path / "m.npz")
    with np.load(path) as archive:
        arrays = dict(archive)
    np.savez(tmp_path / "shape.npz", **{**arrays, "state_phi_": np.ones(3)})
    with pytest.raises(DataError, match=r"'phi_' has shape \(3,\), expected \(6,\)"):
        load_forecaster(tmp_path / "shape.npz")
    np.savez(tmp_path / "range.npz", **{**arrays, "state_alpha_": np.full(6, 1.5)})
    with pytest.raises(DataError, match=r"'alpha_' must be in \[0, 1\]"):
        load_forecaster(tmp_path / "range.npz")


def test_registered():
    assert registered_forecasters()["es"] is ExponentialSmoothing


@pytest.mark.parametrize("kwargs, message", [
    ({"lags": 1}, "'lags' must be an int >= 2, got 1"),
    ({"lags": 3.0}, "'lags' must be an int >= 2, got 3.0"),
    ({"lags": False}, "'lags' must be an int >= 2, got False"),
    ({"max_train": 5}, "'max_train' must be an int >= 10, got 5"),
    ({"max_train": "all"}, "'max_train' must be an int >= 10, got 'all'"),
])
def test_bad_parameters_name_field_and_value(kwargs, message):
    with pytest.raises(ConfigError) as info:
        ExponentialSmoothing(**kwargs).fit(smooth_stream(200))
    assert str(info.value) == message


def test_recovery_engines_run_the_forecast_during_a_burst():
    from foreco.recovery.core import simulate_detailed

    y = noisy(400, 1e-3)
    model = ExponentialSmoothing(max_train=300).fit(y)
    delays = np.full(400, 0.001)
    delays[100:112] = np.inf
    python = simulate_detailed(y, delays, model, 0.01, engine="python")
    np.testing.assert_allclose(python.executed[100:112], model.predict(y[:100], 12),
                               rtol=0, atol=1e-12)
    np.testing.assert_array_equal(python.executed[112:], y[112:])
    if importlib.util.find_spec("numba") is not None:
        compiled = simulate_detailed(y, delays, model, 0.01, engine="numba")
        np.testing.assert_array_equal(compiled.executed, python.executed)
