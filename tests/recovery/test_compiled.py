"""The batch engines: compiled (numba) and numpy paths execute the step-wise core's trajectory.

For a linear forecaster every form sums the lag terms in one fixed order, so the comparisons
below are exact (bit for bit), not within a tolerance.
"""

from __future__ import annotations

from importlib.util import find_spec

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import foreco.recovery.compiled as compiled
from foreco.errors import ConfigError
from foreco.forecast import VAR, Forecaster, Hold, MovingAverage, make_forecaster
from foreco.forecast.var import stacked_weights
from foreco.recovery import RecoveryCore, Status, simulate, simulate_detailed
from foreco.recovery.compiled import linear_form, linear_recovery

from ..conftest import smooth_stream
from ..forecast.test_contract import FORECASTERS
from .test_core import PERIOD, random_delays, run_stepwise

HAVE_NUMBA = find_spec("numba") is not None
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
ENGINES = ["python"] + (["numba"] if HAVE_NUMBA else [])

# fitted once: VAR on smooth sinusoids is nearly collinear (cond ~1e6) and slightly unstable, the
# hardest case for agreement, since rounding differences grow over every burst
TRAIN = smooth_stream(2000, seed=99)
# the linear (compilable) models; the online one runs through the policy stream
# (tests/recovery/test_policy.py), Seq2Seq through the python engine (tests/recovery/test_core.py)
# the compiled kernel runs the linear forecasters; seq2seq and MotionMatch (non-linear: a
# nearest-neighbour search) run the Python stream, their own equality tests are elsewhere
# (tests/forecast/test_motion_match.py: one-step form == batch form)
NOT_COMPILED = ("seq2seq", "motionmatch")
MODELS = {name: make_forecaster(name, **FORECASTERS[name]).fit(TRAIN) for name in FORECASTERS
          if name not in NOT_COMPILED and not make_forecaster(name, **FORECASTERS[name]).online}
MODELS["var3"] = VAR(lags=3).fit(smooth_stream(1000, seed=5))
MODELS["var1n"] = VAR(lags=1, trend="n").fit(TRAIN)
MODELS["ma1"] = MovingAverage(lags=1).fit(TRAIN)


class Squash(Forecaster):
    """A non-linear forecaster (unregistered): tanh of the mean, vectorised batch."""

    def __init__(self, lags: int = 3) -> None:
        self.lags = lags

    def _predict_next(self, window: np.ndarray) -> np.ndarray:
        return np.tanh(window.mean(axis=0)) * 1.5

    def _predict_next_batch(self, windows: np.ndarray) -> np.ndarray:
        return np.tanh(windows.mean(axis=1)) * 1.5


def loop_reference(q, delays, forecaster, deadline, start=None):
    """The rule as a plain loop over misses, one ``_predict_next`` call each."""
    executed = np.array(q, dtype=float)
    lags = forecaster.history_length
    start = executed[0] if start is None else start
    for i in np.flatnonzero(np.asarray(delays) > deadline):
        if i < lags:
            executed[i] = executed[i - 1] if i else start
        else:
            executed[i] = forecaster._predict_next(executed[i - lags:i])
    return executed


def delay_streams(seed: int, n: int, deadline: float):
    rng = np.random.default_rng(seed)
    yield "mixed", random_delays(rng, n, max(deadline, 0.01))
    yield "iid", np.where(rng.random(n) < 0.3, np.inf, 0.0)
    yield "all-lost", np.full(n, np.inf)
    yield "none-lost", np.zeros(n)


# --------------------------------------------------------------------------- exact agreement
@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("seed", [0, 1])
def test_engines_and_stepwise_execute_the_same_trajectory_bit_for_bit(name, seed):
    model = MODELS[name]
    q = smooth_stream(700, seed=seed)
    for label, delays in delay_streams(seed, len(q), PERIOD):
        executed, status, _ = run_stepwise(q, delays, model, PERIOD)
        for engine in ENGINES:
            result = simulate_detailed(q, delays, model, PERIOD, engine=engine)
            np.testing.assert_array_equal(result.executed, executed, err_msg=f"{label} {engine}")
            np.testing.assert_array_equal(result.status, status, err_msg=f"{label} {engine}")
        assert simulate_detailed(q, delays, model, PERIOD).executed.flags.c_contiguous


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), name=st.sampled_from(sorted(MODELS)),
       n=st.integers(1, 250), deadline=st.sampled_from([0.0, 0.005, 0.02, 0.05]),
       p_lost=st.sampled_from([0.0, 0.2, 0.5, 0.9, 1.0]), custom_initial=st.booleans())
def test_engines_agree_for_random_delays_and_deadlines(seed, name, n, deadline, p_lost,
                                                       custom_initial):
    rng = np.random.default_rng(seed)
    model = MODELS[name]
    q = smooth_stream(n, seed=seed % 997)
    delays = rng.exponential(0.02, size=n)
    delays[rng.random(n) < p_lost] = np.inf
    initial = rng.normal(size=6) if custom_initial else None
    results = [simulate_detailed(q, delays, model, deadline, initial, engine=e) for e in ENGINES]
    for other in results[1:]:
        np.testing.assert_array_equal(other.executed, results[0].executed)
        np.testing.assert_array_equal(other.status, results[0].status)
    core_initial = q[0] if initial is None else initial
    core = RecoveryCore(model, PERIOD, deadline, initial=core_initial)
    for i in range(n):  # arrivals in slot order suffice here: the deadline decides
        if delays[i] <= deadline:
            core.on_command(i, q[i], i * PERIOD + delays[i])
        executed, status = core.tick(i)
        np.testing.assert_array_equal(executed, results[0].executed[i])
        assert status == results[0].status[i]


@needs_numba
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), lags=st.integers(1, 6), d=st.integers(1, 7),
       n=st.integers(1, 120), p_lost=st.floats(0.0, 1.0), miss_status=st.sampled_from([1, 2]))
def test_numba_and_pure_python_kernels_are_identical(seed, lags, d, n, p_lost, miss_status):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, d))
    missed = rng.random(n) < p_lost
    start = rng.normal(size=d)
    weights = rng.normal(size=(d, lags * d)) / lags
    intercept = rng.normal(size=d) * 1e-3
    args = (q, missed, start, weights, intercept, lags, miss_status)
    fast = linear_recovery(*args, engine="numba")
    slow = linear_recovery(*args, engine="python")
    np.testing.assert_array_equal(fast[0], slow[0])
    np.testing.assert_array_equal(fast[1], slow[1])
    # the numpy batch lag sum and the one-window step round the same way as the kernel
    forecast = np.flatnonzero(missed & (np.arange(n) >= lags))
    if forecast.size:
        windows = np.stack([fast[0][i - lags:i] for i in forecast])
        rows = compiled.lag_sum_rows(windows, weights, intercept)
        np.testing.assert_array_equal(rows, fast[0][forecast])
        weights_t = np.ascontiguousarray(weights.T)
        for k, i in enumerate(forecast):
            one = compiled.lag_sum_step(windows[k], weights_t, intercept)
            np.testing.assert_array_equal(one, fast[0][i])


# --------------------------------------------------------------------------- the semantics
@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("engine", ENGINES)
def test_each_forecast_is_the_forecasters_own_up_to_rounding(name, engine):
    """Slot by slot, what ran is ``_predict_next`` of the executed window, within the rounding
    bound of a (R*d)-term dot product (no amplification across a burst in this check)."""
    model = MODELS[name]
    q = smooth_stream(900, seed=3)
    delays = random_delays(np.random.default_rng(3), len(q), PERIOD)
    result = simulate_detailed(q, delays, model, PERIOD, engine=engine)
    weights, intercept = linear_form(model)
    lags = model.history_length
    for i in np.flatnonzero(result.status != Status.ON_TIME):
        if i < lags:
            continue
        window = result.executed[i - lags:i]
        expected = model._predict_next(window)
        scale = np.abs(weights) @ np.abs(window.ravel()) + np.abs(intercept)
        bound = 4 * (weights.shape[1] + 1) * np.finfo(float).eps * scale
        assert np.all(np.abs(result.executed[i] - expected) <= bound), i


@pytest.mark.parametrize("engine", ENGINES)
def test_well_conditioned_models_match_the_plain_loop(engine):
    q = smooth_stream(800, seed=4)
    for model in (MODELS["ma"], MODELS["hold"], MODELS["ma1"]):
        for _, delays in delay_streams(4, len(q), PERIOD):
            np.testing.assert_allclose(simulate(q, delays, model, PERIOD, engine=engine),
                                       loop_reference(q, delays, model, PERIOD), rtol=0,
                                       atol=1e-12)


def test_nonlinear_forecaster_takes_the_numpy_path_and_matches_the_loop_and_core():
    model = Squash(lags=3).fit(TRAIN)
    assert linear_form(model) is None
    q = smooth_stream(900, seed=6)
    for _, delays in delay_streams(6, len(q), PERIOD):
        auto = simulate_detailed(q, delays, model, PERIOD)
        np.testing.assert_array_equal(auto.executed,
                                      simulate(q, delays, model, PERIOD, engine="python"))
        np.testing.assert_allclose(auto.executed, loop_reference(q, delays, model, PERIOD),
                                   rtol=0, atol=1e-12)
        executed, status, _ = run_stepwise(q, delays, model, PERIOD)
        np.testing.assert_allclose(auto.executed, executed, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(auto.status, status)
    if HAVE_NUMBA:
        with pytest.raises(ConfigError, match="Squash has no linear"):
            simulate(q, delays, model, PERIOD, engine="numba")


# --------------------------------------------------------------------------- the linear form
def test_stock_linear_forms():
    var = MODELS["var"]
    weights, intercept = linear_form(var)
    np.testing.assert_array_equal(weights, stacked_weights(var.coef_))
    np.testing.assert_array_equal(intercept, var.intercept_)
    weights, intercept = linear_form(MODELS["ma"])
    assert weights.shape == (6, 24) and np.all(intercept == 0)
    np.testing.assert_allclose(weights @ TRAIN[:4].ravel(), TRAIN[:4].mean(axis=0), atol=1e-15)
    weights, _ = linear_form(MODELS["hold"])
    np.testing.assert_array_equal(weights, np.eye(6))


def test_a_subclass_that_changes_the_forecast_is_not_taken_for_linear():
    class Clipped(VAR):
        name = ""  # unregistered: an inherited name would replace "var" in the registry

        def _predict_next(self, window):
            return np.clip(super()._predict_next(window), -0.5, 0.5)

    model = Clipped(lags=2).fit(TRAIN)
    assert linear_form(model) is None
    q = smooth_stream(300, seed=8)
    delays = random_delays(np.random.default_rng(8), len(q), PERIOD)
    executed = simulate(q, delays, model, PERIOD)
    np.testing.assert_allclose(executed, loop_reference(q, delays, model, PERIOD), rtol=0,
                               atol=1e-12)
    assert np.all(np.abs(executed[delays > PERIOD][10:]) <= 0.5)


class Drift(Forecaster):
    """Declares its linear form through the hook: last command plus a constant step."""

    def __init__(self, lags: int = 2, step: float = 0.01, bad_shape: bool = False) -> None:
        self.lags, self.step, self.bad_shape = lags, step, bad_shape

    def _predict_next(self, window: np.ndarray) -> np.ndarray:
        return window[-1] + self.step

    def _linear_form(self):
        d = self.n_features_
        weights = np.hstack([np.zeros((d, (self.lags - 1) * d)), np.eye(d)])
        return (weights[:, 1:] if self.bad_shape else weights), np.full(d, self.step)


def test_the_linear_form_hook_is_used_and_checked():
    model = Drift(lags=2).fit(TRAIN)
    q = smooth_stream(400, seed=9)
    delays = random_delays(np.random.default_rng(9), len(q), PERIOD)
    executed, status, _ = run_stepwise(q, delays, model, PERIOD)
    for engine in ENGINES:
        result = simulate_detailed(q, delays, model, PERIOD, engine=engine)
        np.testing.assert_array_equal(result.executed, executed)
        np.testing.assert_array_equal(result.status, status)
    np.testing.assert_allclose(executed, loop_reference(q, delays, model, PERIOD), rtol=0,
                               atol=1e-12)
    with pytest.raises(ConfigError, match=r"Drift._linear_form\(\) must return weights"):
        simulate(q, delays, Drift(lags=2, bad_shape=True).fit(TRAIN), PERIOD)


# --------------------------------------------------------------------------- engine choice
def test_engine_is_validated():
    q = smooth_stream(50)
    with pytest.raises(ConfigError, match="'engine' must be one of"):
        simulate(q, np.zeros(50), MODELS["var"], PERIOD, engine="cuda")


def test_engine_auto_falls_back_without_numba(monkeypatch):
    monkeypatch.setattr(compiled, "have_numba", lambda: False)
    var, form = MODELS["var"], linear_form(MODELS["var"])
    assert compiled.resolve_engine("auto", var, form) == "python"
    with pytest.raises(ConfigError, match="numba is not installed"):
        compiled.resolve_engine("numba", var, form)
    q = smooth_stream(300, seed=2)
    delays = random_delays(np.random.default_rng(2), len(q), PERIOD)
    np.testing.assert_array_equal(simulate(q, delays, var, PERIOD),
                                  simulate(q, delays, var, PERIOD, engine="python"))


@needs_numba
def test_engine_auto_uses_numba_for_linear_forecasters(monkeypatch):
    calls = []
    real = compiled.linear_recovery

    def spy(*args, **kwargs):
        calls.append(kwargs.get("engine", "numba"))
        return real(*args, **kwargs)

    monkeypatch.setattr("foreco.recovery.core.linear_recovery", spy)
    q = smooth_stream(100)
    for name in ("hold", "ma", "var"):
        simulate(q, np.zeros(100), MODELS[name], PERIOD)
    simulate(q, np.zeros(100), MODELS["var"], PERIOD, engine="python")
    simulate(q, np.zeros(100), Squash().fit(TRAIN), PERIOD)
    assert calls == ["numba"] * 3


@pytest.mark.parametrize("engine", ENGINES)
def test_hold_by_hand_in_each_engine(engine):
    result = simulate_detailed(np.arange(12.0).reshape(6, 2), [np.inf, 0, np.inf, np.inf, 0, 0],
                               Hold().fit(np.ones((5, 2))), PERIOD, initial=[-1.0, -2.0],
                               engine=engine)
    np.testing.assert_array_equal(result.executed[:4], [[-1, -2], [2, 3], [2, 3], [2, 3]])
    assert list(result.status) == [Status.HOLD, 0, Status.HOLD, Status.HOLD, 0, 0]
