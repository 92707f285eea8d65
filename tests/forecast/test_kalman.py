"""Kalman: linear weights against a direct filter recursion and statsmodels, fit, persistence."""

from __future__ import annotations

import importlib.util
from fractions import Fraction

import numpy as np
import pytest

from foreco.errors import ConfigError, DataError
from foreco.forecast import load_forecaster, registered_forecasters
from foreco.forecast.kalman import PRIOR_SCALE, Kalman, dwpa_matrices, kalman_weights
from foreco.recovery.compiled import lag_sum_rows, linear_form

from ..conftest import smooth_stream

PERIOD = 0.02


def model_matrices(period: float, ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The documented model in float64, written out independently of the module."""
    T = period
    F = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    G = np.array([[T * T / 2], [T], [1.0]])
    P0 = np.diag([1.0, PRIOR_SCALE / T**2, PRIOR_SCALE / T**4])
    return F, ratio * (G @ G.T), P0


def direct_filter(y: np.ndarray, period: float, ratio: float) -> float:
    """Textbook Kalman filter over one joint's window, in exact rational arithmetic (float64
    loses ~log10(PRIOR_SCALE) digits in the covariance of this diffuse prior, which would blur a
    1e-10 comparison): x0 = (y0, 0, 0), P0 = diag(1, kappa/T^2, kappa/T^4), predict/update on
    y[1:] with r = 1 and P <- (I - K H) P, then predict one step."""
    T, q, kappa = Fraction(period), Fraction(ratio), Fraction(PRIOR_SCALE)
    F = [[Fraction(1), T, T * T / 2], [Fraction(0), Fraction(1), T],
         [Fraction(0), Fraction(0), Fraction(1)]]
    G = [T * T / 2, T, Fraction(1)]
    P = [[Fraction(1), Fraction(0), Fraction(0)], [Fraction(0), kappa / T**2, Fraction(0)],
         [Fraction(0), Fraction(0), kappa / T**4]]
    x = [Fraction(float(y[0])), Fraction(0), Fraction(0)]
    for value in y[1:]:
        x = [sum(F[i][k] * x[k] for k in range(3)) for i in range(3)]
        FP = [[sum(F[i][k] * P[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
        P = [[sum(FP[i][k] * F[j][k] for k in range(3)) + q * G[i] * G[j] for j in range(3)]
             for i in range(3)]
        gain = [P[i][0] / (P[0][0] + 1) for i in range(3)]
        innovation = Fraction(float(value)) - x[0]
        x = [x[i] + gain[i] * innovation for i in range(3)]
        P = [[P[i][j] - gain[i] * P[0][j] for j in range(3)] for i in range(3)]
    return float(sum(F[0][k] * x[k] for k in range(3)))


def ratio_of(log_scaled: float) -> float:
    return 10.0**log_scaled / PERIOD**4


@pytest.mark.parametrize("lags", [3, 5, 10, 20])
@pytest.mark.parametrize("log_scaled", [-10.0, -3.0, 0.0, 3.7, 7.0])
def test_weights_reproduce_direct_recursion(lags, log_scaled):
    ratio = ratio_of(log_scaled)
    weights = kalman_weights(lags, PERIOD, ratio)
    rng = np.random.default_rng(lags)
    for _ in range(3):
        y = 0.4 + np.cumsum(rng.normal(scale=0.01, size=lags))
        assert abs(weights @ y - direct_filter(y, PERIOD, ratio)) < 1e-10
    assert abs(weights.sum() - 1.0) < 1e-10


@pytest.mark.parametrize("lags", [3, 6, 10])
@pytest.mark.parametrize("log_scaled", [-10.0, 0.0, 5.0])
def test_weights_are_the_filters_impulse_response(lags, log_scaled):
    ratio = ratio_of(log_scaled)
    impulses = np.array([direct_filter(e, PERIOD, ratio) for e in np.eye(lags)])
    np.testing.assert_allclose(kalman_weights(lags, PERIOD, ratio), impulses, rtol=0, atol=1e-11)


@pytest.mark.parametrize("lags", [3, 10, 20])
@pytest.mark.parametrize("log_scaled", [-8.0, 0.0, 4.0, 7.0])
def test_forecast_equals_statsmodels_kalman_filter(lags, log_scaled):
    kalman_filter = pytest.importorskip("statsmodels.tsa.statespace.kalman_filter")
    ratio = ratio_of(log_scaled)
    F, Q, P0 = model_matrices(PERIOD, ratio)
    for ours, theirs in zip(dwpa_matrices(PERIOD, ratio), (F, Q, P0)):
        np.testing.assert_allclose(ours, theirs, rtol=1e-15, atol=0)
    weights = kalman_weights(lags, PERIOD, ratio)
    rng = np.random.default_rng(100 + lags)
    for _ in range(3):
        y = 0.4 + np.cumsum(rng.normal(scale=0.01, size=lags))
        kf = kalman_filter.KalmanFilter(k_endog=1, k_states=3)
        kf["design"] = np.array([[1.0, 0.0, 0.0]])
        kf["obs_cov"] = np.array([[1.0]])
        kf["transition"] = F
        kf["selection"] = np.eye(3)
        kf["state_cov"] = Q
        # statsmodels' initial state is the prediction for the first observation it sees (y_1)
        kf.initialize_known(F @ np.array([y[0], 0.0, 0.0]), F @ P0 @ F.T + Q)
        kf.bind(np.ascontiguousarray(y[1:]))
        reference = kf.filter().predicted_state[0, -1]
        assert abs(weights @ y - reference) < 1e-8


def test_model_forecast_is_the_per_joint_filter():
    y = smooth_stream(3000) + 1e-4 * np.random.default_rng(0).normal(size=(3000, 6))
    model = Kalman(lags=8).fit(y)
    assert model.weights_.shape == (8, 6)
    rng = np.random.default_rng(1)
    for start in rng.integers(8, 3000, size=10):
        window = y[start - 8:start]
        expected = [direct_filter(window[:, j], PERIOD, model.noise_ratio_[j]) for j in range(6)]
        np.testing.assert_allclose(model.predict(window)[0], expected, rtol=0, atol=1e-10)


def test_linear_form_reproduces_predict_next():
    y = smooth_stream(2000)
    model = Kalman(lags=7).fit(y)
    weights, intercept = linear_form(model)
    assert weights.shape == (6, 42)
    np.testing.assert_array_equal(intercept, np.zeros(6))
    # block diagonal: joint j only reads column j of the window
    mask = np.tile(np.eye(6, dtype=bool), (1, 7))
    assert np.all(weights[~mask] == 0)
    windows = np.random.default_rng(2).normal(size=(200, 7, 6))
    expected = np.stack([model._predict_next(w) for w in windows])
    np.testing.assert_allclose(windows.reshape(200, -1) @ weights.T + intercept, expected,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(lag_sum_rows(windows, weights, intercept), expected,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(model._predict_next_batch(windows), expected, rtol=0, atol=1e-12)


def test_constant_and_steady_motion():
    y = smooth_stream(1000, d=2)
    model = Kalman(lags=10).fit(y)
    np.testing.assert_allclose(model.predict(np.full((10, 2), 0.7), steps=5), 0.7,
                               rtol=0, atol=1e-12)
    t = np.arange(10)[:, None] * PERIOD
    ramp = 0.2 + np.array([[0.5, -0.3]]) * t
    # the prior's zero velocity biases a steady motion by O(1 / PRIOR_SCALE) only
    np.testing.assert_allclose(model.predict(ramp)[0], 0.2 + np.array([0.5, -0.3]) * 0.2,
                               rtol=0, atol=1e-6)


def test_fit_minimises_one_step_error():
    y = smooth_stream(4000, seed=3) + 3e-4 * np.random.default_rng(3).normal(size=(4000, 6))
    model = Kalman(lags=10).fit(y)
    windows = np.lib.stride_tricks.sliding_window_view(y, 10, axis=0)[:-1].transpose(0, 2, 1)
    target = y[10:]

    def loss(j: int, ratio: float) -> float:
        return float(np.mean((windows[:, :, j] @ kalman_weights(10, PERIOD, ratio)
                              - target[:, j]) ** 2))

    for j in range(6):
        best = loss(j, model.noise_ratio_[j])
        for factor in (0.1, 0.5, 2.0, 10.0):
            assert best <= loss(j, model.noise_ratio_[j] * factor) * (1 + 1e-9)


def test_noisier_commands_get_smaller_ratios():
    clean = smooth_stream(4000, d=2, seed=5)
    noise = np.random.default_rng(5).normal(size=clean.shape)
    ratios = [Kalman().fit(clean + scale * noise).noise_ratio_ for scale in (1e-5, 1e-4, 1e-3)]
    assert np.all(ratios[0] > ratios[1]) and np.all(ratios[1] > ratios[2])


def test_max_windows_subsamples_evenly():
    y = smooth_stream(3000) + 1e-4 * np.random.default_rng(0).normal(size=(3000, 6))
    full = Kalman(max_windows=10**6).fit(y)
    sub = Kalman(max_windows=500).fit(y)
    assert not np.array_equal(full.noise_ratio_, sub.noise_ratio_)
    # evenly spaced windows cover the whole series, so the choice barely changes
    np.testing.assert_allclose(np.log10(sub.noise_ratio_), np.log10(full.noise_ratio_), atol=0.5)
    # and a joint that never moves still gets a valid model
    y[:, 2] = 0.25
    model = Kalman(lags=5, max_windows=100).fit(y)
    assert np.all(model.noise_ratio_ > 0)
    np.testing.assert_allclose(model.predict(y[:30], 4)[:, 2], 0.25, rtol=0, atol=1e-12)


def test_beats_constant_velocity_on_noisy_motion():
    from foreco.forecast.simple import ConstantVelocity

    y = smooth_stream(6000) + 1e-4 * np.random.default_rng(1).normal(size=(6000, 6))
    train, test = y[:4000], y[4000:]
    kalman, cv = Kalman().fit(train), ConstantVelocity().fit(train)
    err = {}
    for m in (kalman, cv):
        r = m.history_length
        windows = np.stack([test[i - r:i] for i in range(10, 2000)])
        err[m.name] = np.mean((m.predict_batch(windows)[:, 0] - test[10:2000]) ** 2)
    assert err["kalman"] < 0.5 * err["cv"]


def test_save_load_round_trip(tmp_path):
    y = smooth_stream(1500)
    model = Kalman(lags=6, period_s=0.01, max_windows=300).fit(y)
    loaded = load_forecaster(model.save(tmp_path / "k.npz"))
    assert isinstance(loaded, Kalman)
    assert loaded.get_params() == {"lags": 6, "period_s": 0.01, "max_windows": 300}
    np.testing.assert_array_equal(loaded.noise_ratio_, model.noise_ratio_)
    np.testing.assert_array_equal(loaded.predict(y[:50], 8), model.predict(y[:50], 8))
    np.testing.assert_array_equal(loaded.predict_batch(y[None, :6], 3),
                                  model.predict_batch(y[None, :6], 3))


def test_load_rejects_bad_state(tmp_path):
    path = Kalman(lags=4).fit(smooth_stream(500)).save(tmp_path / "k.npz")
    with np.load(path) as archive:
        arrays = dict(archive)
    np.savez(tmp_path / "shape.npz", **{**arrays, "state_noise_ratio_": np.ones(5)})
    with pytest.raises(DataError, match=r"'noise_ratio_' has shape \(5,\), expected \(6,\)"):
        load_forecaster(tmp_path / "shape.npz")
    np.savez(tmp_path / "sign.npz", **{**arrays, "state_noise_ratio_": -np.ones(6)})
    with pytest.raises(DataError, match="noise_ratio_"):
        load_forecaster(tmp_path / "sign.npz")


def test_registered():
    assert registered_forecasters()["kalman"] is Kalman


@pytest.mark.parametrize("kwargs, message", [
    ({"lags": 1}, "'lags' must be an int >= 3, got 1"),
    ({"lags": 2}, "'lags' must be an int >= 3, got 2"),
    ({"lags": 4.0}, "'lags' must be an int >= 3, got 4.0"),
    ({"lags": True}, "'lags' must be an int >= 3, got True"),
    ({"period_s": 0}, "'period_s' must be a finite number > 0, got 0"),
    ({"period_s": -0.02}, "'period_s' must be a finite number > 0, got -0.02"),
    ({"period_s": float("nan")}, "'period_s' must be a finite number > 0, got nan"),
    ({"period_s": "0.02"}, "'period_s' must be a finite number > 0, got '0.02'"),
    ({"max_windows": 0}, "'max_windows' must be an int >= 1, got 0"),
])
def test_bad_parameters_name_field_and_value(kwargs, message):
    with pytest.raises(ConfigError) as info:
        Kalman(**kwargs).fit(smooth_stream(200))
    assert str(info.value) == message


def test_recovery_engines_run_the_forecast_during_a_burst():
    from foreco.recovery.core import simulate_detailed

    y = smooth_stream(200) + 1e-4 * np.random.default_rng(7).normal(size=(200, 6))
    model = Kalman().fit(y)
    delays = np.full(200, 0.001)
    delays[60:72] = np.inf
    python = simulate_detailed(y, delays, model, 0.01, engine="python")
    np.testing.assert_allclose(python.executed[60:72], model.predict(y[:60], 12),
                               rtol=0, atol=1e-12)
    np.testing.assert_array_equal(python.executed[72:], y[72:])
    if importlib.util.find_spec("numba") is not None:
        compiled = simulate_detailed(y, delays, model, 0.01, engine="numba")
        np.testing.assert_array_equal(compiled.executed, python.executed)
