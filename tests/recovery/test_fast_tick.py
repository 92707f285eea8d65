"""The fast tick of RecoveryCore executes what the stream path executes, bit for bit.

Each case feeds one arrival/tick sequence (on-time, late and lost commands, bursts close
together) to three cores: ``engine="stream"`` (the :class:`RecoveryStream` path, as before the
fast tick), ``engine="numba"`` (the compiled step of :mod:`foreco.recovery.fast_tick`) and
``engine="python"`` (that step's source as plain Python), and requires equal executed commands
(``np.array_equal``), statuses and counters. The buffer window is shrunk so that its wrap-around
runs many times.
"""

from __future__ import annotations

import heapq
from importlib.util import find_spec

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import foreco.recovery.fast_tick as fast_tick
from foreco.errors import ConfigError
from foreco.recovery import Fade, JointLimits, RecoveryCore, RecoveryPolicy
from foreco.recovery.policy import Stabilise

from .test_policy_kernel import PERIOD, fades, limit_sets, lossy_delays, model, models, streams

HAVE_NUMBA = find_spec("numba") is not None
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")


def run_core(q, delays, forecaster, deadline_s, policy, engine, malformed=()):
    """Arrivals and ticks in time order, as a live agent would see them."""
    core = RecoveryCore(forecaster, PERIOD, deadline_s, initial=q[0], policy=policy,
                        engine=engine)
    events = []  # (time, kind, seq): arrivals (kind 0) before ticks (kind 1) at equal times
    for i, delay in enumerate(delays):
        if np.isfinite(delay):
            events.append((i * PERIOD + delay, 0, i))
        events.append((i * PERIOD + deadline_s, 1, i))
    heapq.heapify(events)
    executed = np.empty_like(q)
    status = np.empty(len(q), dtype=np.int8)
    while events:
        t, kind, seq = heapq.heappop(events)
        if kind == 0:
            core.on_command(seq, [np.nan] * q.shape[1] if seq in malformed else q[seq], t)
            if seq % 7 == 0:
                core.on_command(seq, q[seq], t)  # a duplicate (or a late copy)
        else:
            executed[seq], status[seq] = core.tick(seq, t)
    return executed, status, core


def assert_same(q, delays, forecaster, deadline, policy, equal_nan=False, engines=None):
    reference = run_core(q, delays, forecaster, deadline, policy, "stream", malformed={5, 40})
    assert reference[2].engine == "stream"
    for engine in engines or (["numba", "python"] if HAVE_NUMBA else ["python"]):
        executed, status, core = run_core(q, delays, forecaster, deadline, policy, engine,
                                          malformed={5, 40})
        assert core.engine == engine
        assert np.array_equal(executed, reference[0], equal_nan=equal_nan), engine
        assert np.array_equal(status, reference[1]), engine
        assert core.counters == reference[2].counters, (engine, core.counters,
                                                        reference[2].counters)
        assert core.next_slot == reference[2].next_slot == len(q)
    return reference[2].counters


@pytest.fixture(autouse=True)
def small_window(monkeypatch):
    monkeypatch.setattr(fast_tick, "CAPACITY", 9)


@settings(max_examples=25, deadline=None, suppress_health_check=[
    HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), fade=fades, limits=limit_sets,
       stabilise=st.one_of(st.none(), st.builds(Stabilise, st.sampled_from([0.8, 1.0]))),
       which=models, kind=st.sampled_from(["inside", "beyond"]),
       deadline=st.sampled_from([0.0, 0.01, 0.02, 0.05]), p_loss=st.sampled_from([0.05, 0.3]),
       longest=st.sampled_from([3, 15, 60]), gap=st.integers(1, 4))
def test_the_fast_tick_equals_the_stream_over_random_delays(
        seed, fade, limits, stabilise, which, kind, deadline, p_loss, longest, gap):
    rng = np.random.default_rng(seed)
    q = streams(kind, 160, seed % 5)
    delays = lossy_delays(rng, len(q), max(deadline, 0.005), p_loss, bursts=3, longest=longest,
                          gap=gap)
    policy = RecoveryPolicy(fade=fade, limits=limits, stabilise=stabilise)
    assert_same(q, delays, model(*which), deadline, policy)


@needs_numba
@pytest.mark.parametrize("lags", [1, 5])
def test_long_streams_plain_and_with_every_kernel_switch(lags):
    rng = np.random.default_rng(lags)
    q = streams("beyond", 1500, 2)
    delays = lossy_delays(rng, len(q), PERIOD, 0.2, bursts=8, longest=70, gap=2)
    limits = JointLimits.from_robot("niryo_one", acceleration=5.0)
    totals = dict.fromkeys(("forecast", "hold", "stopped", "limited", "beyond_limits",
                            "guarded", "late", "duplicate", "malformed"), 0)
    for policy in (RecoveryPolicy(),
                   RecoveryPolicy(fade=Fade(after=3, hold_after=25, stop_after=40,
                                            guard_acceleration=2.0), limits=limits),
                   RecoveryPolicy(fade=Fade(coast=True, guard_window=True), limits=limits,
                                  stabilise=Stabilise(0.9))):
        c = assert_same(q, delays, model("var", lags), PERIOD, policy, engines=["numba"])
        for name in totals:
            totals[name] += getattr(c, name)
    assert all(totals.values()), totals


@needs_numba
@pytest.mark.filterwarnings("ignore::RuntimeWarning")   # numpy's overflow and NaN warnings
def test_a_chain_that_overflows_agrees_too():
    q = streams("inside", 300, 2)
    delays = np.zeros(len(q))
    delays[50:250] = np.inf
    for policy in (RecoveryPolicy(), RecoveryPolicy(limits=JointLimits.from_robot("niryo_one")),
                   RecoveryPolicy(fade=Fade(after=2, hold_after=200, stop_after=250))):
        assert_same(q, delays, model("runaway", 2), PERIOD, policy, equal_nan=True,
                    engines=["numba"])


def test_a_calibrated_auto_policy_takes_the_fast_tick():
    calibrate = pytest.importorskip("foreco.recovery.calibrate").calibrate
    from foreco.data.synthetic import synthetic_operator
    from foreco.forecast import VAR

    forecaster = VAR(lags=5).fit(synthetic_operator("experienced", 6000, seed=11))
    policy = calibrate(forecaster, synthetic_operator("experienced", 3000, seed=12))
    assert policy.label() == "auto"
    rng = np.random.default_rng(9)
    q = np.asarray(synthetic_operator("inexperienced", 500, seed=13).q)
    c = assert_same(q, lossy_delays(rng, len(q), PERIOD, 0.2, 4, 70, 2), forecaster, PERIOD,
                    policy)
    assert c.forecast and c.stopped


@needs_numba
def test_auto_takes_numba_where_it_can_and_the_stream_elsewhere():
    var = model("var", 3)
    q0 = np.zeros(6)
    assert RecoveryCore(var, PERIOD, initial=q0).engine == "numba"
    assert RecoveryCore(var, PERIOD, initial=q0, policy=RecoveryPolicy(resync=True)).engine \
        == "stream"
    assert RecoveryCore(var, PERIOD, initial=q0, engine="stream").engine == "stream"
    with pytest.raises(ConfigError, match="resync"):
        RecoveryCore(var, PERIOD, initial=q0, policy=RecoveryPolicy(resync=True), engine="numba")
    with pytest.raises(ConfigError, match="engine"):
        RecoveryCore(var, PERIOD, initial=q0, engine="fast")
    long_fade = Fade(after=0, hold_after=fast_tick.MAX_GAINS, stop_after=fast_tick.MAX_GAINS)
    assert RecoveryCore(var, PERIOD, initial=q0, policy=RecoveryPolicy(fade=long_fade)).engine \
        == "stream"
    assert fast_tick.warm_up(var, RecoveryPolicy()) is True
    assert fast_tick.warm_up(var, RecoveryPolicy(resync=True)) is False


@needs_numba
def test_a_missed_tick_allocates_only_its_result_and_copies_it():
    q = streams("inside", 50, 0)
    core = RecoveryCore(model("var", 3), PERIOD, initial=q[0])
    for i in range(10):
        core.on_command(i, q[i], i * PERIOD)
        core.tick(i)
    first, _ = core.tick(10)
    kept = first.copy()
    core.tick(11)
    assert np.array_equal(first, kept)  # the caller's array is its own
    assert core.tick(11)[0] is not core.tick(11)[0]
