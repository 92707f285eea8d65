"""Fitting on a recording made of segments: windows inside each segment, pooled, never across a
join; short segments left out and reported; the period and joint names recorded and saved."""

from __future__ import annotations

import json

import numpy as np
import pytest

from foreco.data import Trajectory
from foreco.errors import DataError
from foreco.forecast import (VAR, ExponentialSmoothing, Kalman, OnlineVAR, load_forecaster,
                             make_forecaster)
from foreco.forecast.base import window_starts
from foreco.forecast.smoothing import fit_window_forecast, holt_weights

from ..conftest import smooth_stream


def three_segments(seed: int = 0, lengths=(600, 450, 500)) -> list[np.ndarray]:
    """Pieces of different smooth streams: every join is a jump no operator made."""
    return [smooth_stream(n, seed=seed + k) + 0.001 * np.random.default_rng(k).normal(size=(n, 6))
            for k, n in enumerate(lengths)]


def ols_on_rows_inside(segments, lags):
    """Independent reference: the lagged rows of each segment built one by one, then lstsq."""
    rows, targets = [], []
    for seg in segments:
        for t in range(lags, len(seg)):
            rows.append(np.concatenate([[1.0], *[seg[t - lag] for lag in range(1, lags + 1)]]))
            targets.append(seg[t])
    params = np.linalg.lstsq(np.array(rows), np.array(targets), rcond=None)[0]
    d = segments[0].shape[1]
    return params[1:].reshape(lags, d, d).transpose(0, 2, 1), params[0]


@pytest.mark.parametrize("lags", [1, 3, 8])
def test_var_on_segments_is_the_ols_on_the_rows_inside_each_segment(lags):
    segments = three_segments(seed=lags)
    model = VAR(lags=lags).fit(segments)
    coef, intercept = ols_on_rows_inside(segments, lags)
    np.testing.assert_allclose(model.coef_, coef, rtol=0, atol=1e-7)
    np.testing.assert_allclose(model.intercept_, intercept, rtol=0, atol=1e-7)
    assert model.fit_summary_.rows == sum(len(s) - lags for s in segments)


def test_var_on_one_segment_in_a_list_equals_statsmodels():
    sm_var = pytest.importorskip("statsmodels.tsa.api").VAR
    y = three_segments(lengths=(3000,))[0]
    ours = VAR(lags=4).fit([y])
    ref = sm_var(y).fit(4, trend="c")
    np.testing.assert_allclose(ours.coef_, ref.coefs, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ours.intercept_, ref.intercept, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(ours.coef_, VAR(lags=4).fit(y).coef_)


def test_var_on_segments_has_no_knowledge_of_the_joins():
    a, b = three_segments(lengths=(700, 600))
    lags = 5
    split = VAR(lags=lags).fit([a, b])
    joined = np.vstack([a, b])
    concat = VAR(lags=lags).fit(joined)
    # the concatenation learns the jump at the join ...
    assert np.max(np.abs(split.coef_ - concat.coef_)) > 1e-3
    # ... and the segment fit is the concatenation's rows with the R rows across the join removed
    keep = [t for t in range(lags, len(joined)) if not len(a) <= t < len(a) + lags]
    rows = np.array([np.concatenate([[1.0], *[joined[t - g] for g in range(1, lags + 1)]])
                     for t in keep])
    params = np.linalg.lstsq(rows, joined[keep], rcond=None)[0]
    np.testing.assert_allclose(split.intercept_, params[0], rtol=0, atol=1e-7)
    np.testing.assert_allclose(split.coef_, params[1:].reshape(lags, 6, 6).transpose(0, 2, 1),
                               rtol=0, atol=1e-7)
    # and it does not depend on the order of the segments (no join is seen either way)
    np.testing.assert_allclose(VAR(lags=lags).fit([b, a]).coef_, split.coef_, rtol=0, atol=1e-9)


def test_online_var_starts_from_the_pooled_fit_and_continues_it():
    segments = three_segments()
    model = OnlineVAR(lags=3, forgetting=1.0, regularisation=0.0).fit(segments[:2])
    reference = VAR(lags=3).fit(segments[:2])
    np.testing.assert_allclose(model.coef_, reference.coef_, rtol=0, atol=1e-12)
    # RLS on the third segment's rows continues the pooled OLS: it equals the fit on all three
    third = segments[2]
    for t in range(3, len(third)):
        model.observe(third[t - 3:t], third[t])
    np.testing.assert_allclose(model.coef_, VAR(lags=3).fit(segments).coef_, rtol=0, atol=1e-6)


def test_window_starts_never_cross_a_join():
    segments = [np.arange(n * 2, dtype=float).reshape(n, 2) + 1000 * k
                for k, n in enumerate((7, 4, 12))]
    stacked, starts = window_starts(segments, 3)
    assert len(starts) == (7 - 3) + (4 - 3) + (12 - 3)
    for s in starts:  # every window and its target from one segment (same thousand)
        assert len({int(v) // 1000 for v in stacked[s:s + 4, 0]}) == 1
    _, few = window_starts(segments, 3, max_windows=5)
    assert len(few) == 5 and set(few) <= set(starts)
    # one segment: the same evenly spaced choice as before segments existed
    one = np.zeros((100, 2))
    _, chosen = window_starts([one], 4, max_windows=10)
    np.testing.assert_array_equal(chosen, np.unique(np.linspace(0, 95, 10).round().astype(int)))


def test_kalman_on_segments_scores_windows_inside_segments_only():
    a, b = three_segments(lengths=(500, 400))
    model = Kalman(lags=8).fit([a, b])
    # a Kalman window's forecast is unchanged by shifting the window, so moving the second
    # segment (which changes only the join) leaves the fit as it is ...
    shifted = Kalman(lags=8).fit([a, b + 0.5])
    np.testing.assert_allclose(shifted.noise_ratio_, model.noise_ratio_, rtol=1e-6)
    # ... while the concatenation sees the jump
    concat = Kalman(lags=8).fit(np.vstack([a, b + 0.5]))
    assert np.max(np.abs(np.log(concat.noise_ratio_ / model.noise_ratio_))) > 0.1


def test_es_on_segments_minimises_the_pooled_window_error():
    a, b = three_segments(lengths=(300, 250))
    lags = 6
    model = ExponentialSmoothing(lags=lags).fit([a, b])
    assert np.all(model.beta_ <= model.alpha_ + 1e-12)
    assert np.all((model.phi_ >= 0.8) & (model.phi_ <= 0.995))

    def pooled_error(alpha, beta, phi, j):
        w = holt_weights(lags, alpha, beta, phi)
        return sum(float(np.sum((np.array([s[t - lags:t, j] @ w for t in range(lags, len(s))])
                                 - s[lags:, j]) ** 2)) for s in (a, b))

    for j in range(6):
        best = pooled_error(model.alpha_[j], model.beta_[j], model.phi_[j], j)
        # no worse than a grid of parameter values (the fit's own criterion)
        for alpha in (0.2, 0.6, 1.0):
            for phi in (0.8, 0.9, 0.995):
                assert best <= pooled_error(alpha, 0.5 * alpha, phi, j) * (1 + 1e-9)
    # the same numbers from the pure function on the rows of both segments
    rows = np.vstack([np.lib.stride_tricks.sliding_window_view(s[:, 0], lags + 1) for s in (a, b)])
    np.testing.assert_allclose(fit_window_forecast(rows, lags),
                               (model.alpha_[0], model.beta_[0], model.phi_[0]), rtol=1e-12)


def test_es_whose_first_max_train_commands_lie_in_one_segment_fits_them_as_one_stream():
    pytest.importorskip("statsmodels")
    a, b = three_segments(lengths=(400, 300))
    model = ExponentialSmoothing(lags=5, max_train=300).fit([a, b])
    alone = ExponentialSmoothing(lags=5, max_train=300).fit(a)
    np.testing.assert_array_equal(model.alpha_, alone.alpha_)
    np.testing.assert_array_equal(model.phi_, alone.phi_)
    assert "first 300 commands" in model.fit_summary_.describe()


def test_short_segments_are_left_out_and_reported():
    segments = three_segments(lengths=(600, 5, 450, 6, 3))
    trajs = [Trajectory(s, 0.05).with_metadata(segment=k) for k, s in enumerate(segments)]
    model = VAR(lags=5).fit(trajs)  # needs 7 commands per segment
    np.testing.assert_array_equal(model.coef_, VAR(lags=5).fit([trajs[0], trajs[2]]).coef_)
    summary = model.fit_summary_
    assert (summary.n_segments, summary.segments_used, summary.left_out) == (5, 2, (1, 3, 4))
    assert (summary.commands_used, summary.commands_left_out) == (1050, 14)
    assert summary.rows == 1040
    assert summary.describe() == ("2 segments, 1,050 commands (1,040 rows) at 50 ms; "
                                  "3 segments (14 commands) shorter than 7 left out "
                                  "(segment 1, 3, 4)")


def test_no_segment_long_enough_is_a_clear_error():
    with pytest.raises(DataError, match=r"none of the 2 segments is long enough to fit VAR "
                                        r"with R = 5: each needs at least 7 commands \(R \+ 2\), "
                                        r"the longest has 6"):
        VAR(lags=5).fit([np.zeros((6, 2)), np.zeros((3, 2))])
    with pytest.raises(DataError, match="rows"):  # one stream: as before
        VAR(lags=5).fit(np.zeros((6, 2)))


def test_segments_must_agree():
    a, b = three_segments(lengths=(100, 100))
    with pytest.raises(DataError, match=r"segment 1 has 3 joints but segment 0 has 6"):
        VAR(lags=2).fit([a, b[:, :3]])
    with pytest.raises(DataError, match=r"segment 1 has period 0.05 s but segment 0 has 0.02 s"):
        VAR(lags=2).fit([Trajectory(a, 0.02), Trajectory(b, 0.05)])
    with pytest.raises(DataError, match=r"segment 1 has joints"):
        VAR(lags=2).fit([Trajectory(a, 0.02), Trajectory(b, 0.02, [f"j{k}" for k in range(6)])])
    with pytest.raises(DataError, match=r"y\[1\].*non-finite"):
        VAR(lags=2).fit([a, np.full((50, 6), np.nan)])


def test_period_and_joint_names_are_recorded_and_saved(tmp_path):
    names = ("base", "shoulder", "elbow", "roll", "pitch", "wrist")
    segments = [Trajectory(s, 0.15, names) for s in three_segments(lengths=(200, 150))]
    model = VAR(lags=3).fit(segments)
    assert model.period_s_ == 0.15 and model.joint_names_ == names
    loaded = load_forecaster(model.save(tmp_path / "m.npz"))
    assert loaded.period_s_ == 0.15 and loaded.joint_names_ == names
    assert loaded.fit_summary_ == model.fit_summary_
    bare = VAR(lags=3).fit(three_segments(lengths=(200,)))
    assert bare.period_s_ is None and bare.joint_names_ is None
    reloaded = load_forecaster(bare.save(tmp_path / "bare.npz"))
    assert reloaded.period_s_ is None and reloaded.joint_names_ is None


def rewrite_header(path, out, **changes):
    with np.load(path) as archive:
        arrays = dict(archive)
    header = json.loads(bytes(arrays["header"]).decode())
    for key, value in changes.items():
        if value is ...:
            header.pop(key)
        else:
            header[key] = value
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(out, **arrays)
    return out


def test_old_model_files_without_the_record_still_load(tmp_path):
    model = VAR(lags=3).fit(Trajectory(three_segments(lengths=(300,))[0], 0.02))
    path = model.save(tmp_path / "m.npz")
    old = rewrite_header(path, tmp_path / "old.npz", period_s=..., joint_names=...,
                         fit_summary=...)
    loaded = load_forecaster(old)
    assert loaded.period_s_ is None and loaded.joint_names_ is None
    assert loaded.fit_summary_ is None
    np.testing.assert_array_equal(loaded.coef_, model.coef_)


@pytest.mark.parametrize("key, value, match", [
    ("period_s", -1.0, "'period_s' must be a number > 0"),
    ("period_s", "fast", "'period_s' must be a number > 0"),
    ("joint_names", ["a", "b"], "'joint_names' must be 6 names"),
    ("fit_summary", [1, 2], "'fit_summary' is invalid"),
])
def test_bad_training_record_is_rejected(tmp_path, key, value, match):
    path = VAR(lags=2).fit(three_segments(lengths=(100,))[0]).save(tmp_path / "m.npz")
    with pytest.raises(DataError, match=match):
        load_forecaster(rewrite_header(path, tmp_path / "bad.npz", **{key: value}))


def test_a_subclass_that_learns_must_say_how_it_fits_segments():
    from foreco.forecast import Forecaster

    class Learner(Forecaster):
        def _fit(self, y):
            self.mean_ = y.mean(axis=0)

        def _predict_next(self, window):
            return self.mean_

    y = np.zeros((20, 2))
    assert Learner().fit([y]).n_features_ == 2
    with pytest.raises(NotImplementedError, match="Learner cannot fit on several segments"):
        Learner().fit([y, y])
    assert make_forecaster("hold").fit([y, y, y]).n_features_ == 2
