"""MotionMatch: k-nearest motion matching over training windows."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from foreco.errors import ConfigError, DataError
from foreco.forecast import VAR, Hold, MotionMatch, load_forecaster, make_forecaster
from foreco.recovery.core import simulate_detailed

from ..conftest import smooth_stream

ENGINES = ["scipy"] + (["numba"] if importlib.util.find_spec("numba") else [])


def pick_and_place(n_segments: int, noise: float = 2e-3, seed: int = 0,
                   dwell: int = 15) -> list[np.ndarray]:
    """One pick-and-place-like motion of 3 joints (reach, pause, lift and carry, pause, return;
    the pauses ``dwell`` steps long, 0: none), repeated in ``n_segments`` segments with a small
    random time stretch and sensor noise."""
    rng = np.random.default_rng(seed)
    poses = np.array([[0.0, 0.2, -0.3], [0.9, -0.4, 0.5], [0.9, -0.4, 0.5], [-0.6, 0.6, 0.1],
                      [-0.6, 0.6, 0.1], [0.0, 0.2, -0.3]])
    durations = [60, dwell, 80, dwell, 70]
    out = []
    for _ in range(n_segments):
        parts = []
        for a, b, steps in zip(poses[:-1], poses[1:], durations):
            if steps == 0:
                continue
            steps = int(round(steps * rng.uniform(0.95, 1.05)))
            s = np.linspace(0.0, 1.0, steps, endpoint=False)
            blend = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5  # minimum jerk
            parts.append(a + blend[:, None] * (b - a))
        out.append(np.vstack(parts) + noise * rng.normal(size=(sum(map(len, parts)), 3)))
    return out


def chained_error(model, segment: np.ndarray, start: int, misses: int) -> float:
    forecast = model.predict(segment[:start], misses)
    return float(np.sqrt(np.mean((forecast - segment[start:start + misses]) ** 2)))


def test_registered_and_made_by_name():
    model = make_forecaster("motionmatch", k=3)
    assert isinstance(model, MotionMatch) and model.get_params() == {
        "lags": 5, "k": 3, "eps": 1e-9, "recent": None, "lead": 4}


def planned_error(model, segment: np.ndarray, start: int, misses: int) -> float:
    forecast = model.plan(segment[:start], misses)
    return float(np.sqrt(np.mean((forecast - segment[start:start + misses]) ** 2)))


@pytest.mark.parametrize("misses", [50, 100])
def test_plan_over_a_long_burst_beats_hold_var_and_its_own_chain(misses):
    # the motion without pauses: from inside a pause, a window of 5 still commands cannot say
    # when the operator moves on
    segments = pick_and_place(7, dwell=0)
    train, test = segments[:6], segments[6]
    models = {"mm": MotionMatch(lead=0).fit(train), "hold": Hold().fit(train),
              "var": VAR(lags=5).fit(train)}
    errors = {name: [] for name in (*models, "mm chain")}
    for start in (20, 50, 80, 110):  # inside the held-out segment's motions
        if start + misses > len(test):
            continue
        for name, model in models.items():
            errors[name].append(planned_error(model, test, start, misses))
        errors["mm chain"].append(chained_error(models["mm"], test, start, misses))
    mean = {name: float(np.mean(e)) for name, e in errors.items()}
    # measured (seed 0): plan 0.0104 / 0.0111 RMSE, its chain 0.0136 / 0.042, VAR(5) 0.059 /
    # 0.048, Hold 0.39 / 0.63 over 50 / 100 misses (VAR's plan is its chain)
    assert mean["mm"] < 0.5 * mean["var"], mean
    assert mean["mm"] < 0.9 * mean["mm chain"], mean
    assert mean["mm"] < 0.1 * mean["hold"], mean


def test_never_reads_across_a_segment_end():
    # segment A ramps up at 0.01 a step and ends at 1; segment B holds at 5: a window that
    # read across A's end would forecast a jump of about 4
    ramp = np.linspace(0.0, 1.0, 101)[:, None] * np.ones((1, 2))
    held = np.full((40, 2), 5.0)
    for k in (1, 4):
        model = MotionMatch(lags=3, k=k, lead=0).fit([ramp, held])
        assert np.all(model.last_ + 1 < model.stop_)
        assert model.stop_.max() <= len(model.commands_)
        # A's last window (rows 98..100) has no future in A: it is not indexed
        assert 100 not in set(model.last_.tolist())
        forecast = model.predict(ramp, 5)
        expected = ramp[-1] + 0.01 * np.arange(1, 6)[:, None]
        np.testing.assert_allclose(forecast, expected, rtol=0, atol=1e-6)


@pytest.mark.parametrize("engine", ENGINES)
def test_one_step_form_equals_the_batch_form(engine):
    segments = pick_and_place(6, seed=3)
    model = MotionMatch(lead=0).fit(segments[:5])
    model.query_engine = engine
    q = np.vstack([segments[5]] * 3)
    n = len(q)
    rng = np.random.default_rng(11)
    delays = np.full(n, 0.001)
    for start in rng.choice(np.arange(10, n - 60), size=12, replace=False):
        delays[start:start + rng.integers(1, 50)] = np.inf
    delays[rng.random(n) < 0.05] = np.inf  # and scattered single misses
    # the one-step form and its batch form: the same bits
    windows = np.stack([q[i - model.lags:i] for i in range(model.lags, n, 3)])
    np.testing.assert_array_equal(model._predict_next_batch(windows),
                                  np.stack([model._predict_next(w) for w in windows]))
    # the recovery rule executes each burst's plan, made at its first miss from the window of
    # executed commands before it (real ones here: every burst follows an on-time slot)
    batch = simulate_detailed(q, delays, model, 0.01, engine="python")
    executed, missed = q.copy(), delays > 0.01
    for i in np.flatnonzero(missed):
        if i < model.lags:
            executed[i] = executed[i - 1] if i else q[0]
        elif not missed[i - 1] or i - 1 < model.lags:
            origin, plan = i, model.plan(executed[:i], 256)
            executed[i] = plan[0]
        else:
            executed[i] = plan[i - origin]
    np.testing.assert_array_equal(batch.executed, executed)
    # a plan's first command is the one-step forecast
    start = int(np.flatnonzero(missed[100:])[0]) + 100
    np.testing.assert_array_equal(model.plan(q[:start], 3)[0], model.predict(q[:start], 1)[0])


def test_step_wise_core_executes_the_batch_form_plans():
    from foreco.recovery.core import RecoveryCore

    segments = pick_and_place(6, seed=4)
    model = MotionMatch(lead=0).fit(segments[:5])
    q = segments[5]
    rng = np.random.default_rng(2)
    delays = np.where(rng.random(len(q)) < 0.3, np.inf, 0.001)
    delays[60:140] = np.inf                       # and one long burst
    batch = simulate_detailed(q, delays, model, 0.01, period_s=0.01)
    core = RecoveryCore(model, 0.01, initial=q[0])
    rows, spreads = [], []
    for i in range(len(q)):
        if np.isfinite(delays[i]):
            core.on_command(i, q[i], i * 0.01 + delays[i])
        rows.append(core.tick(i)[0])
        spreads.append(core.forecast_spread)
    # the fast tick plans in compiled code when the plan is compiled, else the stream
    assert core.engine == ("numba" if model._plan_arrays() is not None else "stream")
    np.testing.assert_array_equal(np.array(rows), batch.executed)
    # the telemetry's spread: the plan's, on forecast slots only, growing along the burst
    assert all(s is None for s, d in zip(spreads, delays) if np.isfinite(d))
    burst = np.array([np.max(s) for s in spreads[61:140]])
    assert burst[-1] > burst[0] >= 0


@pytest.mark.skipif(len(ENGINES) < 2, reason="numba is not installed: one engine only")
@pytest.mark.skipif("numba" not in ENGINES, reason="numba is not installed")
def test_query_engines_agree():
    # the compiled search, exhaustive (the default for a small index) and by the tree, and
    # scipy's cKDTree: the same neighbours (no ties in this noisy data), so the same forecasts
    segments = pick_and_place(6, seed=5)
    windows = np.stack([segments[5][s - 5:s] for s in range(5, len(segments[5]))])
    out = {}
    for engine, entries in (("scipy", None), ("numba", None), ("numba", 0)):
        model = MotionMatch(lead=0).fit(segments[:5])
        model.query_engine = engine
        if entries is not None:
            model.brute_force_entries = entries
        flat = model._kernel_arrays()
        label = engine if flat is None else ("scan" if flat[5].shape[0] else "tree")
        out[label] = (model.predict_batch(windows, 3),
                      np.stack([model.forecast_spread(w) for w in windows[::7]]),
                      np.stack([model.plan(w, 30) for w in windows[::11]]))
    assert set(out) == {"scipy", "scan", "tree"}
    for label in ("scan", "tree"):
        for got, want in zip(out[label], out["scipy"]):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # the scan and the tree sum each distance in the same order: the same bits
    for got, want in zip(out["scan"], out["tree"]):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("engine", ENGINES)
def test_spread(engine):
    segments = pick_and_place(6, seed=2)
    model = MotionMatch(k=6, lead=0).fit(segments[:5])
    model.query_engine = engine
    history = segments[5][:100]
    forecast, spread = model.predict_with_spread(history)
    np.testing.assert_array_equal(forecast, model.predict(history)[0])
    np.testing.assert_array_equal(spread, model.forecast_spread(history))
    assert spread.shape == (3,) and np.all(spread >= 0) and np.all(np.isfinite(spread))
    # by hand: the weighted standard deviation of the k neighbours' moves
    key = model._keys(history[None, -5:])
    dist, index = model._tree.query(key, k=6)
    weight = 1.0 / (dist[0] + model.eps)
    weight /= weight.sum()
    moves = model._moves[index[0]]
    mean = weight @ moves
    np.testing.assert_allclose(forecast, history[-1] + mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(spread, np.sqrt(weight @ (moves - mean) ** 2), rtol=0, atol=1e-12)
    # one motion repeated without noise: every neighbour agrees on a held pose
    still = MotionMatch(k=3, lead=0).fit(np.zeros((50, 2)))
    np.testing.assert_array_equal(still.forecast_spread(np.zeros((5, 2))), np.zeros(2))
    # models without a spread say None
    from foreco.forecast import MovingAverage

    # a model with no notion of its uncertainty says so; VAR has one (its residuals)
    assert MovingAverage(lags=3).fit(smooth_stream(300)).forecast_spread(
        smooth_stream(300)[:10]) is None
    assert VAR(lags=3).fit(smooth_stream(300)).forecast_spread(smooth_stream(300)[:10]).shape == (6,)


def test_exact_match_dominates():
    y = smooth_stream(600, d=3)
    model = MotionMatch(k=8, lead=0).fit(y)
    # a training window's forecast is its own next command (up to the other weights' 1e-9)
    np.testing.assert_allclose(model.predict(y[:300])[0], y[300], rtol=0, atol=1e-8)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"k": 0}, "'k' must be an int >= 1, got 0"),
    ({"k": True}, "'k' must be an int >= 1, got True"),
    ({"k": 2.5}, "'k' must be an int >= 1, got 2.5"),
    ({"lags": 0}, "'lags' must be an int >= 1, got 0"),
    ({"eps": 0.0}, "'eps' must be a finite number > 0, got 0.0"),
    ({"eps": float("inf")}, "'eps' must be a finite number > 0, got inf"),
    ({"recent": 0}, "'recent' must be None or an int >= 1, got 0"),
    ({"recent": 2.0}, "'recent' must be None or an int >= 1, got 2.0"),
    ({"lead": -1}, "'lead' must be an int >= 0, got -1"),
])
def test_bad_parameters_name_field_and_value(kwargs, message):
    with pytest.raises(ConfigError) as info:
        MotionMatch(**kwargs).fit(smooth_stream(200))
    assert str(info.value) == message


def test_too_little_training_data_names_k():
    with pytest.raises(ConfigError, match=r"'k' is 8 but the training data give only 3 windows"):
        MotionMatch(lags=5, k=8, lead=0).fit(smooth_stream(8))
    model = MotionMatch(lags=5, k=3, lead=0).fit(smooth_stream(8))  # 3 windows: k = 3 fits
    assert len(model.last_) == 3
    with pytest.raises(DataError, match="at least 7 rows"):  # the contract's own check
        MotionMatch(lags=5, k=1, lead=0).fit(smooth_stream(6))


def test_bad_query_engine():
    model = MotionMatch(k=2, lead=0).fit(smooth_stream(100))
    model.query_engine = "faiss"
    with pytest.raises(ConfigError, match="'query_engine' must be one of"):
        model.predict(smooth_stream(100)[:10])


def test_lags_one_has_no_velocity_key():
    y = smooth_stream(300, d=2)
    model = MotionMatch(lags=1, k=2, lead=0).fit(y)
    assert model.scale_.shape == (2,)
    assert model.predict(y[:40], 3).shape == (3, 2)


def test_saved_model_rebuilds_the_tree_and_refuses_a_crossing_future(tmp_path):
    segments = pick_and_place(4, seed=9)
    model = MotionMatch(k=4, lead=0).fit(segments[:3])
    path = model.save(tmp_path / "mm.npz")
    with np.load(path, allow_pickle=False) as archive:
        arrays = dict(archive)
    assert {"state_commands_", "state_last_", "state_stop_", "state_scale_"} <= set(arrays)
    loaded = load_forecaster(path)
    for engine in ENGINES:
        loaded.query_engine = model.query_engine = engine
        np.testing.assert_array_equal(loaded.predict(segments[3][:80], 30),
                                      model.predict(segments[3][:80], 30))
    # a window whose future would leave its segment is refused
    stop = arrays["state_stop_"].copy()
    stop[0] = arrays["state_last_"][0] + 1
    np.savez(tmp_path / "bad.npz", **{**arrays, "state_stop_": stop})
    with pytest.raises(DataError, match="future would leave its segment"):
        load_forecaster(tmp_path / "bad.npz")


def _indexing(model: MotionMatch, segments: list[np.ndarray]) -> MotionMatch:
    """A copy of ``model`` (its scale) that indexes exactly ``segments``."""
    import copy

    other = copy.deepcopy(model)
    other._index(segments)
    return other


@pytest.mark.parametrize("engine", ENGINES)
def test_extend_indexes_new_segments_as_a_fit_on_all_would_with_the_fits_scale(engine):
    segments = pick_and_place(8, seed=12)
    model = MotionMatch(k=6, lead=0).fit(segments[:5])
    scale = model.scale_.copy()
    assert model.extend(segments[5:7]) is model and model.segments_added_ == 2
    np.testing.assert_array_equal(model.scale_, scale)      # keys stay comparable
    assert len(model.indexed_segments()) == 7
    for got, sent in zip(model.indexed_segments(), segments[:7]):
        np.testing.assert_array_equal(got, sent)
    reference = _indexing(model, segments[:7])
    model.query_engine = reference.query_engine = engine
    history = segments[7][:90]
    np.testing.assert_array_equal(model.plan_with_spread(history, 60)[0],
                                  reference.plan_with_spread(history, 60)[0])
    np.testing.assert_array_equal(model.predict(history, 5), reference.predict(history, 5))
    # the new segments' windows are found: an exact copy of segment 6 matches itself
    plan = model.plan(segments[6][:100], 40)
    np.testing.assert_allclose(plan, segments[6][100:140], atol=1e-9)


def test_recent_indexes_only_the_newest_segments_at_fit_and_after_extend():
    segments = pick_and_place(7, seed=13)
    model = MotionMatch(k=4, recent=3, lead=0).fit(segments[:5])
    assert [len(s) for s in model.indexed_segments()] == [len(s) for s in segments[2:5]]
    model.extend(segments[5:7])
    kept = model.indexed_segments()
    assert len(kept) == 3
    for got, sent in zip(kept, segments[4:7]):
        np.testing.assert_array_equal(got, sent)
    assert model.last_.min() >= 0 and model.stop_.max() == len(model.commands_)


def test_recent_follows_the_operators_newest_habit():
    # the operator drifts: in old segments joint 0 rises after the pose, in new ones it falls
    rng = np.random.default_rng(14)
    def segment(sign: float) -> np.ndarray:
        t = np.arange(120)[:, None]
        base = np.concatenate([np.zeros((60, 1)), sign * 0.01 * (t[60:] - 60)])
        return np.hstack([base, 0.01 * t]) + 1e-4 * rng.normal(size=(120, 2))
    old, new = [segment(+1.0) for _ in range(6)], [segment(-1.0) for _ in range(2)]
    history = segment(-1.0)[:61]   # ends on the last common pose (t = 60)
    everyone = MotionMatch(k=8, lead=0).fit(old + new)
    newest = MotionMatch(k=8, recent=2, lead=0).fit(old + new)
    assert everyone.plan(history, 30)[-1, 0] > 0          # outvoted by the old habit
    assert newest.plan(history, 30)[-1, 0] < -0.2         # follows the new one


def test_extend_checks_its_input():
    segments = pick_and_place(4, seed=15)
    model = MotionMatch(k=4, lead=0).fit(segments[:3])
    with pytest.raises(DataError, match="'y' has 2 joints but MotionMatch was fitted on 3"):
        model.extend(segments[3][:, :2])
    with pytest.raises(DataError, match="NaN|finite"):
        model.extend(np.full((50, 3), np.nan))
    before = len(model.last_)
    model.extend(segments[3][:6])          # shorter than R + 2: adds nothing
    assert len(model.last_) == before and not hasattr(model, "segments_added_")
    with pytest.raises(Exception, match="not fitted|fit"):
        MotionMatch(lead=0).extend(segments[0])


def test_saved_model_keeps_recent_and_extends_after_load(tmp_path):
    segments = pick_and_place(6, seed=16)
    model = MotionMatch(k=4, recent=2, lead=0).fit(segments[:4])
    loaded = load_forecaster(model.save(tmp_path / "mm.npz"))
    assert loaded.recent == 2
    model.extend(segments[4])
    loaded.extend(segments[4])
    np.testing.assert_array_equal(loaded.plan(segments[5][:80], 30), model.plan(segments[5][:80], 30))


@pytest.mark.skipif("numba" not in ENGINES, reason="numba is not installed")
@pytest.mark.parametrize("lead", [0, 3])
def test_compiled_plan_equals_the_numpy_form_bit_for_bit(lead):
    segments = pick_and_place(6, seed=17)
    model = MotionMatch(k=8, lead=lead).fit(segments[:5])
    model.query_engine = "numba"
    numpy_form = _indexing(model, model.indexed_segments())
    numpy_form._plan_arrays = lambda: None        # the numpy arithmetic, same search
    for start in (10, 70, 150, len(segments[5]) - 3):
        window = segments[5][start - 5:start]
        for steps in (1, 2, 3, 4, 40, 300):    # 300: past every neighbour's segment end
            got, want = model._plan(window, steps), numpy_form._plan(window, steps)
            np.testing.assert_array_equal(got[0], want[0])
            np.testing.assert_array_equal(got[1], want[1])


def test_lead_plans_the_first_misses_with_a_var_then_continues_the_matches():
    segments = pick_and_place(7, seed=18)
    plain = MotionMatch(k=8, lead=0).fit(segments[:6])
    led = MotionMatch(k=8, lead=3).fit(segments[:6])
    var = VAR(lags=5).fit(segments[:6])
    history = segments[6][:90]
    plan, spread = led.plan_with_spread(history, 40)
    base, base_spread = plain.plan_with_spread(history, 40)
    # the first 3 misses: the VAR's chain (its lag sum in the kernels' order: equal within
    # rounding to VAR.predict), with the VAR's chain spread
    np.testing.assert_allclose(plan[:3], var.predict(history, 3), rtol=0, atol=1e-12)
    np.testing.assert_allclose(spread[:3], var.chain_spread(3), rtol=1e-12)
    # then the matches' own motion, continued from the VAR's third forecast
    np.testing.assert_allclose(plan[3:] - plan[2], base[3:] - base[2], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(spread[3:], base_spread[3:])
    # a plan shorter than the lead is the chain alone
    np.testing.assert_allclose(led.plan(history, 2), var.predict(history, 2), atol=1e-12)
    # the lead state is saved and checked on load
    import tempfile, pathlib
    with tempfile.TemporaryDirectory() as tmp:
        path = led.save(pathlib.Path(tmp) / "led.npz")
        np.testing.assert_array_equal(load_forecaster(path).plan(history, 40), plan)
        with np.load(path) as archive:
            arrays = {k: v for k, v in archive.items() if k != "state_lead_coef_"}
        np.savez(pathlib.Path(tmp) / "bad.npz", **arrays)
        with pytest.raises(DataError, match="'lead' is 3 but the lead VAR's arrays"):
            load_forecaster(pathlib.Path(tmp) / "bad.npz")
    assert not hasattr(plain, "lead_coef_") or plain.lead_coef_ is None


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("lead", [0, 3])
def test_a_plan_made_in_parts_equals_the_whole_plan_bit_for_bit(engine, lead):
    segments = pick_and_place(6, seed=19)
    model = MotionMatch(k=8, lead=lead).fit(segments[:5])
    model.query_engine = engine
    window = segments[5][95:100]
    whole, whole_spread = model._plan(window, 60)
    for start, count in ((0, 2), (1, 1), (2, 3), (3, 8), (5, 20), (40, 20)):
        part, spread = model._plan_part(window, start, count)
        np.testing.assert_array_equal(part, whole[start:start + count])
        np.testing.assert_array_equal(spread, whole_spread[start:start + count])
