"""Seq2Seq LSTM: learns, deterministic, persistence, batch == single, early stopping, errors."""

from __future__ import annotations

import copy
import pickle
import re
import subprocess
import sys

import numpy as np
import pytest

from foreco.errors import ConfigError

from ..conftest import smooth_stream

torch = pytest.importorskip("torch")

# tiny, fast networks; the test module imports the class lazily (see `cls`) so that collecting
# it does not register "seq2seq" before the contract test checks the registry
SMALL = {"lags": 5, "encoder_units": 16, "decoder_units": 8, "epochs": 3, "batch_size": 32,
         "learning_rate": 3e-3, "show_progress": False}


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    # tiny models gain nothing from intra-op threads, and on a busy 2-core machine OpenMP's
    # spinning threads make them up to 10x slower
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def cls():
    from foreco.forecast.seq2seq import Seq2Seq

    return Seq2Seq


@pytest.fixture(scope="module")
def fitted(cls):
    return cls(**SMALL).fit(smooth_stream(1500))


def _windows(y: np.ndarray, lags: int) -> tuple[np.ndarray, np.ndarray]:
    """All (window, next command) pairs of ``y``."""
    windows = np.lib.stride_tricks.sliding_window_view(y, lags, axis=0)[:-1].transpose(0, 2, 1)
    return windows, y[lags:]


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def test_import_foreco_does_not_import_torch():
    code = ("import sys, foreco, foreco.forecast.seq2seq; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_learns_better_than_hold_on_held_out_data(cls, activation):
    y = smooth_stream(4000)
    train, test = y[:3000], y[3000:]
    model = cls(**{**SMALL, "activation": activation}).fit(train)
    windows, target = _windows(test, 5)
    hold = _rmse(windows[:, -1], target)
    ours = _rmse(model.predict_batch(windows)[:, 0], target)
    assert ours < 0.8 * hold, (ours, hold)
    assert model.epochs_run_ == len(model.history_["train_loss"]) == 3
    assert model.history_["val_loss"][-1] < model.history_["val_loss"][0]


def test_paper_inputs_variant_fits(cls):
    model = cls(**{**SMALL, "inputs": "commands", "epochs": 1}).fit(smooth_stream(800))
    y = smooth_stream(800)
    assert model.predict(y[:50], 3).shape == (3, 6)


def test_same_seed_same_weights_other_seed_other_weights(cls):
    y = smooth_stream(1000)
    a = cls(**{**SMALL, "epochs": 2}).fit(y)
    b = cls(**{**SMALL, "epochs": 2}).fit(y)
    c = cls(**{**SMALL, "epochs": 2, "seed": 1}).fit(y)
    np.testing.assert_array_equal(a.weights_, b.weights_)
    assert a.history_ == b.history_
    assert not np.array_equal(a.weights_, c.weights_)


def test_fit_leaves_the_global_torch_rng_alone(cls):
    state = torch.random.get_rng_state()
    cls(**{**SMALL, "epochs": 1}).fit(smooth_stream(500))
    assert torch.equal(state, torch.random.get_rng_state())


def test_predictions_are_float64_and_batch_equals_single(fitted):
    y = smooth_stream(1500, seed=3)
    starts = [5, 100, 333, 700, 1499]
    windows = np.stack([y[s - 5:s] for s in starts])
    single = fitted.predict(y[:100])
    assert single.dtype == np.float64 and single.shape == (1, 6)
    batch = fitted.predict_batch(windows, steps=4)
    for row, s in zip(batch, starts):
        np.testing.assert_allclose(row, fitted.predict(y[:s], 4), rtol=1e-10, atol=1e-12)


def test_save_load_round_trip_predicts_identically(cls, fitted, tmp_path):
    from foreco.forecast.base import load_forecaster

    path = fitted.save(tmp_path / "s2s.npz")
    with np.load(path, allow_pickle=False) as archive:
        assert archive["state_weights_"].dtype == np.float64
    loaded = load_forecaster(path)
    assert type(loaded) is cls
    assert loaded.get_params() == fitted.get_params()
    y = smooth_stream(600, seed=5)
    np.testing.assert_array_equal(loaded.predict(y[:60], 5), fitted.predict(y[:60], 5))
    windows, _ = _windows(y, 5)
    np.testing.assert_array_equal(loaded.predict_batch(windows), fitted.predict_batch(windows))


def test_load_rejects_weights_of_the_wrong_size(fitted, tmp_path):
    from foreco.errors import DataError
    from foreco.forecast.base import load_forecaster

    path = fitted.save(tmp_path / "s2s.npz")
    with np.load(path) as archive:
        arrays = dict(archive)
    arrays["state_weights_"] = arrays["state_weights_"][:-1]
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(DataError, match="'weights_' has shape"):
        load_forecaster(tmp_path / "bad.npz")


@pytest.mark.parametrize("inputs", ["commands+offsets", "commands"])
def test_state_shapes_count_the_network_parameters(cls, inputs):
    model = cls(lags=4, inputs=inputs, encoder_units=7, decoder_units=3)
    model.n_features_ = 5
    net = model._build_network(5)
    expected = sum(p.numel() for p in net.parameters())
    assert model._expected_state_shapes()["weights_"] == (expected,)
    assert cls(inputs=inputs)._build_network(6) is not None  # paper sizes build too


def test_pickle_and_deepcopy_rebuild_the_network(fitted):
    y = smooth_stream(300, seed=2)
    expected = fitted.predict(y[:40], 3)
    for clone in (pickle.loads(pickle.dumps(fitted)), copy.deepcopy(fitted)):
        assert clone._net is not fitted._net
        np.testing.assert_array_equal(clone.predict(y[:40], 3), expected)


def test_manual_cell_with_tanh_equals_torch_fused_lstm(cls, fitted):
    """The step-by-step cell used for ReLU is the LSTM: with tanh it reproduces nn.LSTM."""
    model = cls(**{**SMALL, "activation": "tanh"})
    model.__dict__.update({k: getattr(fitted, k) for k in cls._state_names})
    model.n_features_ = fitted.n_features_
    model._after_load()
    x = torch.from_numpy(model._features(_windows(smooth_stream(400), 5)[0]))
    with torch.inference_mode():
        fused, manual = model._net(x, manual=False), model._net(x, manual=True)
    np.testing.assert_allclose(manual.numpy(), fused.numpy(), rtol=1e-10, atol=1e-12)
    # and the ReLU network (same weights) computes something else
    relu = fitted.predict_batch(_windows(smooth_stream(400), 5)[0])
    assert not np.allclose(relu, model.predict_batch(_windows(smooth_stream(400), 5)[0]))


def test_early_stopping_keeps_the_best_epoch(cls):
    # white noise: the next command is unpredictable, so the validation loss soon stops falling
    y = np.random.default_rng(0).normal(size=(1200, 3))
    model = cls(**{**SMALL, "epochs": 40, "patience": 2, "encoder_units": 32}).fit(y)
    val = model.history_["val_loss"]
    assert model.epochs_run_ == len(val) < 40
    assert model.best_epoch_ == int(np.argmin(val)) + 1
    assert model.epochs_run_ == model.best_epoch_ + 2
    # the kept weights are those of the best epoch: their validation loss is min(val)
    windows, target = _windows(y, 5)
    n_val = int(0.1 * len(windows))
    pred = model.predict_batch(windows[-n_val:])[:, 0]
    delta = (target[-n_val:] - windows[-n_val:, -1]) / model.delta_scale_
    got = np.mean(((pred - windows[-n_val:, -1]) / model.delta_scale_ - delta) ** 2)
    assert got == pytest.approx(min(val), rel=1e-4)


def test_no_validation_split_and_max_windows(cls):
    y = smooth_stream(2000)
    model = cls(**{**SMALL, "epochs": 2, "validation_fraction": 0.0, "max_windows": 300}).fit(y)
    assert model.epochs_run_ == 2
    assert all(np.isnan(model.history_["val_loss"]))
    assert model.predict(y[:10]).shape == (1, 6)


def test_constant_joint_does_not_divide_by_zero(cls):
    y = smooth_stream(600)
    y[:, 2] = 0.7
    model = cls(**{**SMALL, "epochs": 1}).fit(y)
    out = model.predict(y[:20], 5)
    assert np.all(np.isfinite(out))


@pytest.mark.parametrize("field, value", [
    ("lags", 0), ("encoder_units", 0), ("decoder_units", 2.5), ("epochs", True),
    ("batch_size", 0), ("patience", 0), ("seed", -1), ("max_windows", 0),
    ("activation", "sigmoid"), ("inputs", "deltas"), ("validation_fraction", 1.0),
    ("validation_fraction", "0.1"), ("learning_rate", 0.0), ("learning_rate", float("nan")),
    ("show_progress", "yes"),
])
def test_bad_parameters_name_the_field_and_value(cls, field, value):
    with pytest.raises(ConfigError, match=rf"'{field}'.*{re.escape(repr(value))}"):
        cls(**{**SMALL, field: value}).fit(smooth_stream(200))


def test_missing_torch_says_how_to_install(cls, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", None)  # makes `import torch` raise ImportError
    with pytest.raises(ConfigError, match=r"pip install 'foreco\[lstm\]'.*torch==2\.13\.0"):
        cls(**SMALL).fit(smooth_stream(200))
