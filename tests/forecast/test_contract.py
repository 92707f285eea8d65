"""The one contract every registered forecaster follows."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.data import Trajectory
from foreco.errors import DataError, NotFittedError
from foreco.forecast import (Forecaster, ForecastStream, load_forecaster, make_forecaster,
                             registered_forecasters)

from ..conftest import smooth_stream

FORECASTERS = {
    "hold": {},
    "ma": {"lags": 4},
    "var": {"lags": 5},
    "cv": {},
    "kalman": {"lags": 8},
    "es": {"lags": 6, "max_train": 500},
    "online_var": {"lags": 4},
    "motionmatch": {"lags": 5, "k": 8},
    # tiny and short: the contract, not the accuracy (tests/forecast/test_seq2seq.py)
    "seq2seq": {"lags": 4, "encoder_units": 8, "decoder_units": 4, "activation": "tanh",
                "epochs": 2, "show_progress": False},
}


def test_every_registered_forecaster_is_in_the_contract_test():
    assert set(registered_forecasters()) == set(FORECASTERS)


@pytest.fixture(params=sorted(FORECASTERS))
def model(request) -> Forecaster:
    return make_forecaster(request.param, **FORECASTERS[request.param])


def test_fit_returns_self(model):
    assert model.fit(smooth_stream(800)) is model
    assert model.n_features_ == 6


def test_fit_accepts_a_trajectory(model):
    y = smooth_stream(800)
    a = model.fit(Trajectory(y, 0.02)).predict(y[:50], 3)
    b = make_forecaster(model.name, **FORECASTERS[model.name]).fit(y).predict(y[:50], 3)
    np.testing.assert_array_equal(a, b)


def segments_of(y: np.ndarray, period_s: float = 0.05) -> list[Trajectory]:
    """Three segments of a recording: two long ones and one too short for any window."""
    return [Trajectory(y[:450], period_s), Trajectory(y[450:800] + 0.07, period_s),
            Trajectory(y[800:802], period_s)]


def test_fit_accepts_a_list_of_segments(model, tmp_path):
    y = smooth_stream(802)
    assert model.fit(segments_of(y)) is model
    assert model.n_features_ == 6 and model.period_s_ == 0.05
    assert model.joint_names_ == tuple(f"joint_{k}" for k in range(1, 7))
    summary = model.fit_summary_
    assert (summary.n_segments, summary.segments_used, summary.left_out) == (3, 2, (2,))
    assert (summary.commands_used, summary.commands_left_out) == (800, 2)
    out = model.predict(y[:60], 4)
    assert out.shape == (4, 6) and np.all(np.isfinite(out))
    loaded = load_forecaster(model.save(tmp_path / "m.npz"))
    assert loaded.period_s_ == 0.05 and loaded.fit_summary_ == summary
    np.testing.assert_array_equal(loaded.predict(y[:60], 4), out)


def test_fit_on_a_list_of_one_segment_equals_the_fit_on_the_stream(model):
    y = smooth_stream(800)
    a = model.fit([y]).predict(y[:50], 3)
    b = make_forecaster(model.name, **FORECASTERS[model.name]).fit(y).predict(y[:50], 3)
    np.testing.assert_array_equal(a, b)


def test_fit_on_segments_sees_no_join(model):
    if model.name == "seq2seq":
        pytest.skip("seq2seq validates on the last windows in time order, so the order of "
                    "the segments matters by design")
    y = smooth_stream(440)
    first, second = y[:220], y[220:] + 0.3   # the join is a jump of 0.3 rad on every joint
    forward = model.fit([first, second]).predict(y[:60], 3)
    other = make_forecaster(model.name, **FORECASTERS[model.name])
    # a model that learnt from windows across the join would see another jump in this order
    np.testing.assert_allclose(other.fit([second, first]).predict(y[:60], 3), forward,
                               rtol=0, atol=1e-9)


def test_unfitted_predict_raises_naming_the_class(model):
    with pytest.raises(NotFittedError, match=type(model).__name__):
        model.predict(np.zeros((10, 6)))


def test_predict_shapes_and_determinism(model):
    y = smooth_stream(800)
    model.fit(y)
    out = model.predict(y[:100], steps=7)
    assert out.shape == (7, 6)
    np.testing.assert_array_equal(out, model.predict(y[:100], steps=7))
    assert np.all(np.isfinite(out))


def test_multi_step_feeds_forecasts_back(model):
    y = smooth_stream(800)
    model.fit(y)
    history = y[:100]
    two = model.predict(history, steps=2)
    first = model.predict(history, steps=1)[0]
    second = model.predict(np.vstack([history, first]), steps=1)[0]
    np.testing.assert_allclose(two[0], first, rtol=0, atol=1e-15)
    np.testing.assert_allclose(two[1], second, rtol=0, atol=1e-12)


def test_save_load_round_trip(model, tmp_path):
    y = smooth_stream(800)
    model.fit(y)
    path = model.save(tmp_path / "m.npz")
    loaded = load_forecaster(path)
    assert type(loaded) is type(model)
    assert loaded.get_params() == model.get_params()
    np.testing.assert_array_equal(loaded.predict(y[:60], 5), model.predict(y[:60], 5))
    # the file holds no pickled objects
    with np.load(path, allow_pickle=False) as archive:
        assert "header" in archive.files


def test_history_checks(model):
    model.fit(smooth_stream(800))
    with pytest.raises(DataError, match="joints"):
        model.predict(np.zeros((20, 3)))
    with pytest.raises(DataError, match="rows"):
        model.predict(np.zeros((0, 6)))
    bad = np.zeros((20, 6))
    bad[3, 2] = np.nan
    with pytest.raises(DataError, match="row 3, column 2"):
        model.predict(bad)
    with pytest.raises(ValueError, match="steps"):
        model.predict(np.zeros((20, 6)), steps=0)


def test_stream_matches_predict(model):
    y = smooth_stream(800)
    model.fit(y)
    stream = ForecastStream(model)
    assert not stream.ready
    for row in y[:90]:
        stream.push(row)
    assert stream.ready
    np.testing.assert_allclose(stream.forecast(4), model.predict(y[:90], 4), rtol=0, atol=1e-14)


def test_load_rejects_foreign_files(tmp_path):
    path = tmp_path / "x.npz"
    np.savez(path, a=np.zeros(3))
    with pytest.raises(DataError, match="not a foreco model"):
        load_forecaster(path)
    with pytest.raises(DataError, match="does not exist"):
        load_forecaster(tmp_path / "missing.npz")


def test_batch_prediction_matches_single(model):
    y = smooth_stream(800)
    model.fit(y)
    lags = model.history_length
    starts = [lags, 100, 333, 700]
    windows = np.stack([y[s - lags:s] for s in starts])
    batch = model.predict_batch(windows, steps=6)
    assert batch.shape == (4, 6, 6)
    for row, s in zip(batch, starts):
        np.testing.assert_allclose(row, model.predict(y[:s], 6), rtol=0, atol=1e-12)
    with pytest.raises(DataError, match="windows"):
        model.predict_batch(windows[:, :, :3])


def test_numpy_integer_parameters_save_as_plain_json(tmp_path):
    from foreco.forecast import VAR

    model = VAR(lags=np.int64(3)).fit(smooth_stream(500))
    loaded = load_forecaster(model.save(tmp_path / "m.npz"))
    assert loaded.get_params() == {"lags": 3, "trend": "c"}


def test_load_rejects_tampered_state(tmp_path):
    from foreco.forecast import VAR

    path = VAR(lags=3).fit(smooth_stream(500)).save(tmp_path / "m.npz")
    with np.load(path) as archive:
        arrays = dict(archive)
    bad = {**arrays, "state_coef_": arrays["state_coef_"][:2]}
    np.savez(tmp_path / "shape.npz", **bad)
    with pytest.raises(DataError, match=r"'coef_' has shape \(2, 6, 6\), expected \(3, 6, 6\)"):
        load_forecaster(tmp_path / "shape.npz")
    np.savez(tmp_path / "missing.npz", **{k: v for k, v in arrays.items() if k != "state_intercept_"})
    with pytest.raises(DataError, match="lacks the learned arrays"):
        load_forecaster(tmp_path / "missing.npz")


def test_stream_rejects_zero_steps():
    model = make_forecaster("hold").fit(smooth_stream(100))
    stream = ForecastStream(model)
    stream.push(np.zeros(6))
    with pytest.raises(ValueError, match="steps"):
        stream.forecast(0)
