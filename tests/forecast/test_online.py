"""OnlineVAR: RLS continuation equals OLS, adaptation, robustness, persistence, parameters."""

from __future__ import annotations

import re

import numpy as np
import pytest

from foreco.errors import ConfigError, DataError, NotFittedError
from foreco.forecast.base import load_forecaster, make_forecaster
from foreco.forecast.online import OnlineVAR
from foreco.forecast.var import VAR, lagged_design

from ..conftest import smooth_stream


def noisy_stream(n: int, seed: int = 0, noise: float = 1e-3) -> np.ndarray:
    return smooth_stream(n, seed=seed) + noise * np.random.default_rng(seed).normal(size=(n, 6))


def switching_stream(n: int, seed_a: int = 0, seed_b: int = 1, noise: float = 1e-3) -> np.ndarray:
    """``n`` rows of one motion, then ``n`` rows of another (other frequencies and amplitudes),
    continuous in position at the switch."""
    a, b = smooth_stream(n, seed=seed_a), smooth_stream(n, seed=seed_b)
    b = b - b[0] + a[-1] + (a[-1] - a[-2])
    y = np.vstack([a, b])
    return y + noise * np.random.default_rng(seed_a + 100).normal(size=y.shape)


def stream_through(model: OnlineVAR, y: np.ndarray, start: int) -> None:
    lags = model.history_length
    for t in range(start, len(y)):
        model.observe(y[t - lags:t], y[t])


def test_registered_and_online():
    model = make_forecaster("online_var")
    assert isinstance(model, OnlineVAR) and OnlineVAR.online
    assert model.get_params() == {"lags": 5, "forgetting": 0.999, "regularisation": 1e-10}


@pytest.mark.parametrize("lags", [1, 5, 10])
def test_forgetting_one_continues_exactly_as_ols_on_all_data(lags):
    y = noisy_stream(4000, seed=lags)
    half = len(y) // 2
    online = OnlineVAR(lags=lags, forgetting=1.0, regularisation=0.0).fit(y[:half])
    stream_through(online, y, half)
    assert online.updates_ == len(y) - half and online.skipped_updates_ == 0
    ols = VAR(lags=lags).fit(y)
    scale = np.abs(ols.coef_).max()
    np.testing.assert_allclose(online.coef_, ols.coef_, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(online.intercept_, ols.intercept_, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(online.predict(y[-lags:], 10), ols.predict(y[-lags:], 10),
                               rtol=0, atol=1e-8)
    sm_var = pytest.importorskip("statsmodels.tsa.api").VAR
    ref = sm_var(y).fit(lags, trend="c")
    np.testing.assert_allclose(online.coef_, ref.coefs, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(online.intercept_, ref.intercept, rtol=0, atol=1e-8 * scale)


def test_default_ridge_only_nudges_the_ols_continuation():
    y = noisy_stream(4000, seed=3)
    online = OnlineVAR(lags=5, forgetting=1.0).fit(y[:2000])
    stream_through(online, y, 2000)
    ols = VAR(lags=5).fit(y)
    windows = np.stack([y[t - 5:t] for t in range(5, len(y), 7)])
    np.testing.assert_allclose(online.predict_batch(windows, 3), ols.predict_batch(windows, 3),
                               rtol=0, atol=1e-7)


def test_forgetting_equals_exponentially_weighted_least_squares():
    y, lags, lam, half = noisy_stream(3000, seed=5), 4, 0.995, 2000
    online = OnlineVAR(lags=lags, forgetting=lam, regularisation=0.0).fit(y[:half])
    stream_through(online, y, half)
    Z, Y = lagged_design(y, lags)
    target_row = np.arange(lags, len(y))
    n_new = len(y) - half
    # RLS decays the training prior and each new row by lam per later update
    weights = np.where(target_row < half, lam ** n_new, lam ** (len(y) - 1 - target_row))
    root = np.sqrt(weights)[:, None]
    theta = np.linalg.lstsq(Z * root, Y * root, rcond=None)[0]
    scale = np.abs(theta).max()
    np.testing.assert_allclose(online.intercept_, theta[0], rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(online.coef_, theta[1:].reshape(lags, 6, 6).transpose(0, 2, 1),
                               rtol=0, atol=1e-8 * scale)


def one_step_mse(model, y: np.ndarray, start: int, learn: bool) -> np.ndarray:
    lags = model.history_length
    errors = np.empty(len(y) - start)
    for i, t in enumerate(range(start, len(y))):
        window = y[t - lags:t]
        errors[i] = np.mean((model.predict(window)[0] - y[t]) ** 2)
        if learn:
            model.observe(window, y[t])
    return errors


def test_adapts_when_the_operator_changes_motion():
    # train on 3000 commands of one motion, then 1000 more of it, then 4000 of another motion
    y = switching_stream(4000, seed_a=0, seed_b=1)
    online = OnlineVAR(lags=5).fit(y[:3000])
    frozen = VAR(lags=5).fit(y[:3000])
    adaptive = one_step_mse(online, y, 3000, learn=True)
    fixed = one_step_mse(frozen, y, 3000, learn=False)
    # measured: same motion 3.2e-6 vs 3.5e-6, changed motion 3.9e-6 vs 1.55e-5 (0.25x)
    assert adaptive[:1000].mean() <= 1.05 * fixed[:1000].mean()
    assert adaptive[1000:].mean() < 0.5 * fixed[1000:].mean()
    assert online.skipped_updates_ == 0


def test_non_finite_observations_are_skipped_and_counted():
    y = noisy_stream(1000)
    model = OnlineVAR(lags=5).fit(y)
    coef, P = model.coef_.copy(), model.P_.copy()
    window = y[-5:].copy()
    window[2, 1] = np.nan
    model.observe(window, y[-1])
    model.observe(y[-5:], np.array([0.0, np.inf, 0, 0, 0, 0]))
    model.observe(np.full((5, 6), 1e200), np.zeros(6))  # finite, but x' P x overflows
    assert model.skipped_updates_ == 3 and model.updates_ == 0
    np.testing.assert_array_equal(model.coef_, coef)
    np.testing.assert_array_equal(model.P_, P)
    model.observe(y[-6:-1], y[-1])
    assert model.updates_ == 1 and model.skipped_updates_ == 3
    assert np.all(np.isfinite(model.predict(y[-5:], 4)))


def test_non_positive_denominator_is_skipped():
    y = noisy_stream(1000)
    model = OnlineVAR(lags=3, forgetting=0.9).fit(y)
    model.P_ = -np.eye(model.P_.shape[0])  # as if P had lost positive definiteness
    before = model.predict(y[-3:])
    model.observe(y[-4:-1], y[-1])
    assert model.skipped_updates_ == 1
    np.testing.assert_array_equal(model.predict(y[-3:]), before)


def test_wind_up_guard_while_the_robot_stands_still():
    train = noisy_stream(4000, seed=3)
    resume = noisy_stream(1500, seed=4)[500:]
    resume = resume - resume[0] + train[-1]
    idle = np.repeat(train[-1:], 10000, axis=0)
    y = np.vstack([train, idle, resume])
    online = OnlineVAR(lags=5, forgetting=0.99).fit(train)
    frozen = VAR(lags=5).fit(train)
    stream_through(online, y[:4000 + len(idle)], 4000)
    # without the guard P grows ~1/0.99 per idle update (e^100 here) and the model diverges
    assert np.all(np.isfinite(online.P_))
    assert np.trace(online.P_) <= float(online.trace_cap_) * (1 + 1e-9)
    start = 4000 + len(idle)
    adaptive = one_step_mse(online, y, start, learn=True)
    fixed = one_step_mse(frozen, y, start, learn=False)
    assert adaptive.mean() < 3 * fixed.mean()
    assert online.skipped_updates_ == 0


def test_save_load_keeps_P_and_resumes_adapting(tmp_path):
    y = switching_stream(2000)
    model = OnlineVAR(lags=5, forgetting=0.995).fit(y[:1500])
    stream_through(model, y[:2500], 1500)
    loaded = load_forecaster(model.save(tmp_path / "online.npz"))
    assert isinstance(loaded, OnlineVAR) and loaded.get_params() == model.get_params()
    np.testing.assert_array_equal(loaded.P_, model.P_)
    np.testing.assert_array_equal(loaded.coef_, model.coef_)
    np.testing.assert_array_equal(loaded.intercept_, model.intercept_)
    stream_through(model, y[:3000], 2500)
    stream_through(loaded, y[:3000], 2500)
    np.testing.assert_array_equal(loaded.coef_, model.coef_)
    np.testing.assert_array_equal(loaded.P_, model.P_)
    np.testing.assert_array_equal(loaded.predict(y[-5:], 5), model.predict(y[-5:], 5))
    with np.load(tmp_path / "online.npz", allow_pickle=False) as archive:
        assert archive["state_P_"].shape == (31, 31)


def test_load_rejects_a_P_of_the_wrong_shape(tmp_path):
    path = OnlineVAR(lags=2).fit(noisy_stream(500)).save(tmp_path / "m.npz")
    with np.load(path) as archive:
        arrays = dict(archive)
    np.savez(tmp_path / "bad.npz", **{**arrays, "state_P_": np.eye(5)})
    with pytest.raises(DataError, match=r"'P_' has shape \(5, 5\), expected \(13, 13\)"):
        load_forecaster(tmp_path / "bad.npz")


def test_observe_checks_its_input():
    with pytest.raises(NotFittedError, match="OnlineVAR"):
        OnlineVAR().observe(np.zeros((5, 6)), np.zeros(6))
    model = OnlineVAR(lags=5).fit(noisy_stream(500))
    with pytest.raises(DataError, match="window"):
        model.observe(np.zeros((4, 6)), np.zeros(6))
    with pytest.raises(DataError, match="window"):
        model.observe(np.zeros((5, 3)), np.zeros(6))
    with pytest.raises(DataError, match="actual"):
        model.observe(np.zeros((5, 6)), np.zeros(5))


@pytest.mark.parametrize("kwargs, field, value", [
    ({"forgetting": 0.0}, "forgetting", 0.0),
    ({"forgetting": 1.5}, "forgetting", 1.5),
    ({"forgetting": -0.2}, "forgetting", -0.2),
    ({"forgetting": float("nan")}, "forgetting", float("nan")),
    ({"forgetting": "0.99"}, "forgetting", "0.99"),
    ({"forgetting": True}, "forgetting", True),
    ({"regularisation": -1e-3}, "regularisation", -1e-3),
    ({"regularisation": float("inf")}, "regularisation", float("inf")),
    ({"lags": 0}, "lags", 0),
])
def test_bad_parameters_name_field_and_value(kwargs, field, value):
    with pytest.raises(ConfigError, match=rf"'{field}'.*{re.escape(repr(value))}"):
        OnlineVAR(**kwargs).fit(noisy_stream(300))


def test_degenerate_training_data_stays_usable():
    # a joint parked during training makes Z'Z singular; the ridge keeps P meaningful
    y = noisy_stream(6000, seed=3)
    y[:3000, 0] = 0.2
    online = OnlineVAR(lags=5).fit(y[:3000])
    errors = one_step_mse(online, y, 3000, learn=True)
    assert online.skipped_updates_ == 0
    assert errors[-1000:].mean() < 1e-5


def test_a_deep_copy_learns_on_its_own():
    import copy

    y = switching_stream(1000)
    model = OnlineVAR(lags=5, forgetting=0.99).fit(y[:1000])
    coef, P = model.coef_.copy(), model.P_.copy()
    twin = copy.deepcopy(model)
    stream_through(twin, y, 1000)
    np.testing.assert_array_equal(model.coef_, coef)
    np.testing.assert_array_equal(model.P_, P)
    assert twin.updates_ == 1000 and model.updates_ == 0
    assert not np.array_equal(twin.predict(y[-5:]), model.predict(y[-5:]))
