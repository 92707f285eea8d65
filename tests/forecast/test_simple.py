"""ConstantVelocity: the UR servoj rule, its linear form and persistence."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.errors import DataError
from foreco.forecast import load_forecaster, registered_forecasters
from foreco.forecast.simple import ConstantVelocity
from foreco.recovery.compiled import lag_sum_rows, linear_form, linear_recovery

from ..conftest import smooth_stream


def test_registered_as_cv_with_two_lags():
    assert registered_forecasters()["cv"] is ConstantVelocity
    model = ConstantVelocity().fit(smooth_stream(100))
    assert model.history_length == 2
    assert model.get_params() == {}


def test_keeps_the_last_speed():
    model = ConstantVelocity().fit(smooth_stream(100, d=3))
    history = np.array([[9.0, 9.0, 9.0], [1.0, 2.0, 3.0], [1.5, 1.0, 3.0]])
    np.testing.assert_array_equal(model.predict(history)[0], [2.0, 0.0, 3.0])
    # fed back over a burst: linear extrapolation with the last speed
    burst = model.predict(history, steps=5)
    k = np.arange(1, 6)[:, None]
    np.testing.assert_allclose(burst, history[-1] + k * (history[-1] - history[-2]),
                               rtol=0, atol=1e-14)


def test_exact_on_linear_motion():
    t = np.arange(50)[:, None] * 0.02
    y = 0.3 + np.array([[0.5, -1.0]]) * t
    model = ConstantVelocity().fit(y)
    np.testing.assert_allclose(model.predict(y[:20], steps=30), y[20:], rtol=0, atol=1e-13)


def test_batch_equals_single_bit_for_bit():
    y = smooth_stream(500)
    model = ConstantVelocity().fit(y)
    windows = np.stack([y[s - 2:s] for s in range(2, 500, 7)])
    batch = model.predict_batch(windows, steps=4)
    for window, row in zip(windows, batch):
        np.testing.assert_array_equal(row, model.predict(window, 4))


def test_linear_form_reproduces_predict_next_bit_for_bit():
    model = ConstantVelocity().fit(smooth_stream(200))
    weights, intercept = linear_form(model)
    assert weights.shape == (6, 12)
    np.testing.assert_array_equal(intercept, np.zeros(6))
    windows = np.random.default_rng(0).normal(size=(300, 2, 6)) * 2.0
    expected = np.stack([model._predict_next(w) for w in windows])
    np.testing.assert_array_equal(lag_sum_rows(windows, weights, intercept), expected)
    np.testing.assert_allclose(windows.reshape(300, -1) @ weights.T + intercept, expected,
                               rtol=0, atol=1e-14)


def test_compiled_rule_runs_it_during_a_burst():
    y = smooth_stream(60, d=3)
    model = ConstantVelocity().fit(y)
    missed = np.zeros(60, dtype=bool)
    missed[20:30] = True
    weights, intercept = linear_form(model)
    executed, status = linear_recovery(y, missed, y[0], weights, intercept, 2, 1,
                                       engine="python")
    np.testing.assert_array_equal(executed[:20], y[:20])
    np.testing.assert_array_equal(executed[30:], y[30:])
    np.testing.assert_allclose(executed[20:30], model.predict(y[:20], 10), rtol=0, atol=1e-14)
    assert np.all(status[20:30] == 1)


def test_save_load_round_trip(tmp_path):
    y = smooth_stream(300)
    model = ConstantVelocity().fit(y)
    loaded = load_forecaster(model.save(tmp_path / "cv.npz"))
    assert isinstance(loaded, ConstantVelocity)
    np.testing.assert_array_equal(loaded.predict(y[:40], 6), model.predict(y[:40], 6))


def test_needs_two_commands_of_history():
    model = ConstantVelocity().fit(smooth_stream(100))
    with pytest.raises(DataError, match="at least 2 rows"):
        model.predict(np.zeros((1, 6)))
