"""The fast tick of RecoveryCore executes what the stream path executes, bit for bit.

Each case feeds one arrival/tick sequence (on-time, late and lost commands, bursts close
together) to three cores: ``engine="stream"`` (the :class:`RecoveryStream` path, as before the
fast tick), ``engine="numba"`` (the compiled step of :mod:`foreco.recovery.fast_tick`) and
``engine="python"`` (that step's source as plain Python), and requires equal executed commands
(``np.array_equal``), statuses, counters and the forecast's spread per slot. The buffer window is
shrunk so that its wrap-around runs many times. A planning forecaster (MotionMatch) runs its plan
in the fast tick too, with and without ``prepare()`` between ticks.
"""

from __future__ import annotations

import heapq
from functools import lru_cache
from importlib.util import find_spec

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import foreco.recovery.fast_tick as fast_tick
from foreco.errors import ConfigError
from foreco.recovery import Fade, JointLimits, RecoveryCore, RecoveryPolicy
from foreco.recovery.policy import Stabilise

from .test_policy_kernel import (MOTION, MOTION_LIMITS, PERIOD, fades, limit_sets, lossy_delays,
                                 _pick_and_place, model, models, motion_fades, motion_match,
                                 streams, var_with_spread_limit)

HAVE_NUMBA = find_spec("numba") is not None
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")


def run_core(q, delays, forecaster, deadline_s, policy, engine, malformed=(), prepare=False,
             spreads=None):
    """Arrivals and ticks in time order, as a live agent would see them; with ``prepare``,
    ``core.prepare()`` after every tick (twice: the second does nothing), as the agent calls it
    while it waits; ``spreads`` (a list) gets ``core.forecast_spread`` after every slot."""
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
            if spreads is not None:
                spreads.append(core.forecast_spread)
            if prepare:
                made = core.prepare()
                assert not (made and core.prepare())   # once per slot
    return executed, status, core


def assert_same_spreads(spreads, reference, name):
    assert len(spreads) == len(reference)
    for i, (a, b) in enumerate(zip(spreads, reference)):
        assert (a is None) == (b is None), (name, i, a, b)
        assert a is None or np.array_equal(a, b), (name, i, a, b)


def assert_same(q, delays, forecaster, deadline, policy, equal_nan=False, engines=None,
                prepare=(False,)):
    """The stream (without prepare) and each engine (with and without prepare, as asked):
    the same executed commands, statuses, counters and spreads. Returns the counters and the
    stream's spreads."""
    spread = []
    reference = run_core(q, delays, forecaster, deadline, policy, "stream", malformed={5, 40},
                         spreads=spread)
    assert reference[2].engine == "stream"
    for engine in engines or (["numba", "python"] if HAVE_NUMBA else ["python"]):
        for ahead in prepare:
            spreads = []
            executed, status, core = run_core(q, delays, forecaster, deadline, policy, engine,
                                              malformed={5, 40}, prepare=ahead, spreads=spreads)
            name = (engine, ahead)
            assert core.engine == engine
            assert np.array_equal(executed, reference[0], equal_nan=equal_nan), name
            assert np.array_equal(status, reference[1]), name
            assert core.counters == reference[2].counters, (name, core.counters,
                                                            reference[2].counters)
            assert core.next_slot == reference[2].next_slot == len(q)
            assert_same_spreads(spreads, spread, name)
    return reference[2].counters, spread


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
        c, _ = assert_same(q, delays, model("var", lags), PERIOD, policy, engines=["numba"])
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
    c, _ = assert_same(q, lossy_delays(rng, len(q), PERIOD, 0.2, 4, 70, 2), forecaster, PERIOD,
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


# -- planning forecasters (MotionMatch) and fade's spread limit ---------------------------------
@lru_cache(maxsize=None)
def _motion(lead, search):
    """The MotionMatch of test_policy_kernel, its neighbours found by a scan or by the tree
    (fitted apart: ``motion_match`` is shared)."""
    if search == "scan":
        return motion_match(lead=lead)
    from foreco.forecast import MotionMatch

    forecaster = MotionMatch(k=8, lead=lead)
    forecaster.brute_force_entries = 0
    forecaster.fit(_pick_and_place(8, seed=6))
    if HAVE_NUMBA:
        assert (forecaster._plan_arrays()[5].shape[0] > 0) == (search == "scan")
    return forecaster


@settings(max_examples=12, deadline=None, suppress_health_check=[
    HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), fade=motion_fades,
       limits=st.one_of(st.none(), st.sampled_from(MOTION_LIMITS)),
       stabilise=st.one_of(st.none(), st.just(Stabilise(0.9))),
       p_loss=st.sampled_from([0.05, 0.2, 0.4]), longest=st.sampled_from([3, 30, 90]),
       gap=st.integers(1, 4), head=st.integers(0, 8), lead=st.sampled_from([0, 1, 4]),
       search=st.sampled_from(["scan", "tree"]), deadline=st.sampled_from([0.0, 0.02, 0.05]))
def test_a_planning_forecaster_in_the_fast_tick_equals_the_stream(
        seed, fade, limits, stabilise, p_loss, longest, gap, head, lead, search, deadline):
    """MotionMatch's plans under random switches (fade with its spread limit, limits,
    stabilise) and delays, with a burst of ``head`` misses from slot 0 (fewer than R commands
    before it for ``head`` < 5: planned mid-burst); the fast tick with and without prepare()."""
    rng = np.random.default_rng(seed)
    q = MOTION[:300]
    delays = lossy_delays(rng, len(q), max(deadline, 0.005), p_loss, bursts=3,
                          longest=longest, gap=gap)
    delays[:head] = np.inf
    policy = RecoveryPolicy(fade=fade, limits=limits, stabilise=stabilise)
    assert_same(q, delays, _motion(lead, search), deadline, policy, prepare=(False, True))


@pytest.mark.parametrize("lead", [0, 4])
@pytest.mark.parametrize("policy", [
    RecoveryPolicy(), RecoveryPolicy(limits=MOTION_LIMITS[1]),
    RecoveryPolicy(fade=Fade(after=300, hold_after=350, stop_after=400, factor=0.9,
                             guard_acceleration=1e3, spread_limit=0.05),
                   limits=MOTION_LIMITS[0])],
    ids=["plain", "tight-limits", "fade+spread+limits"])
def test_a_burst_longer_than_the_plan_and_one_before_r_commands(policy, lead):
    """Without fade the plan is PLAN_STEPS (256) long: a 300-miss burst plans again at its
    257th miss; a burst from slot 0 holds, then plans once R slots have passed; one right
    after R plans from the start pose rows."""
    q = MOTION
    delays = np.zeros(len(q))
    delays[:3] = np.inf
    delays[7:12] = np.inf
    delays[100:400] = np.inf
    engines = ["numba", "python"] if HAVE_NUMBA else ["python"]
    c, spread = assert_same(q, delays, _motion(lead, "scan"), PERIOD, policy, engines=engines,
                            prepare=(False, True))
    assert c.longest_burst == 300 and c.forecast > 0
    assert sum(s is not None for s in spread) > 200   # the plan's spread, reported


@needs_numba
@pytest.mark.parametrize("search", ["scan", "tree"])
def test_calibrated_like_motion_match_policies_in_the_fast_tick(search):
    """fade + limits + stabilise, with and without a spread limit from the plans' own spreads
    (what a calibrated "auto" policy of MotionMatch is made of), over long lossy runs."""
    forecaster = _motion(4, search)
    rng = np.random.default_rng(17)
    for limit in (None, 0.006, 0.013):
        fade = Fade(after=20, hold_after=30, stop_after=45, factor=0.8, coast=True,
                    guard_acceleration=20.0, spread_limit=limit)
        policy = RecoveryPolicy(fade=fade, limits=MOTION_LIMITS[0], stabilise=Stabilise(0.9))
        for p_loss, longest in ((0.2, 60), (0.5, 10)):
            delays = lossy_delays(rng, len(MOTION), PERIOD, p_loss, 4, longest, 2)
            c, spread = assert_same(MOTION, delays, forecaster, PERIOD, policy,
                                    engines=["numba"], prepare=(False, True))
            assert c.forecast and any(s is not None for s in spread)


@settings(max_examples=20, deadline=None, suppress_health_check=[
    HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), fade=fades, limits=limit_sets,
       lags=st.integers(1, 8), quantile=st.sampled_from([0, 3, 10, 40]),
       longest=st.sampled_from([3, 15, 70]))
def test_a_var_spread_limit_in_the_fast_tick_equals_the_stream(seed, fade, limits, lags,
                                                               quantile, longest):
    var, fade = var_with_spread_limit(lags, fade, quantile)
    rng = np.random.default_rng(seed)
    q = streams("beyond", 200, seed % 5)
    delays = lossy_delays(rng, len(q), PERIOD, 0.2, bursts=3, longest=longest, gap=2)
    policy = RecoveryPolicy(fade=fade, limits=limits)
    _, spread = assert_same(q, delays, var, PERIOD, policy, prepare=(False, True))
    assert len(spread) == len(q)


@needs_numba
def test_auto_takes_the_fast_tick_for_motion_match_and_the_stream_for_scipy():
    policy = RecoveryPolicy(fade=Fade(after=8, spread_limit=0.01), limits=MOTION_LIMITS[0])
    q0 = MOTION[0]
    for lead in (0, 4):
        assert RecoveryCore(motion_match(lead=lead), PERIOD, initial=q0, policy=policy).engine \
            == "numba"
    assert fast_tick.fast_refusal(motion_match(), policy) is None
    assert fast_tick.fast_refusal(model("var", 3), policy) is None
    scipy = motion_match("scipy")
    reason = fast_tick.fast_refusal(scipy, policy)
    assert reason is not None and "scipy" in reason and "_plan_arrays() is None" in reason
    assert RecoveryCore(scipy, PERIOD, initial=q0, policy=policy).engine == "stream"
    with pytest.raises(ConfigError, match="'engine' is 'numba'.*scipy"):
        RecoveryCore(scipy, PERIOD, initial=q0, policy=policy, engine="numba")
    assert fast_tick.warm_up(motion_match(lead=4), policy) is True
    assert fast_tick.warm_up(scipy, policy) is False
    long_plan = Fade(after=0, hold_after=0, stop_after=fast_tick.MAX_GAINS + 1)
    assert "stop_after" in fast_tick.fast_refusal(motion_match(), RecoveryPolicy(fade=long_plan))
    long_spread = Fade(after=10, hold_after=fast_tick.MAX_GAINS, stop_after=fast_tick.MAX_GAINS,
                       spread_limit=0.01)
    assert "spread_limit" in fast_tick.fast_refusal(model("var", 3),
                                                    RecoveryPolicy(fade=long_spread))


def _fed(core, q, slots):
    for i in slots:
        core.on_command(i, q[i], i * PERIOD)
        core.tick(i)


@pytest.mark.parametrize("engine", ["numba", "python"])
def test_prepare_makes_the_first_plan_part_ahead_and_the_first_miss_takes_it(engine):
    if engine == "numba" and not HAVE_NUMBA:
        pytest.skip("numba is not installed")
    policy = RecoveryPolicy(fade=Fade(after=30, hold_after=40, stop_after=60, coast=True,
                                      spread_limit=0.02), limits=MOTION_LIMITS[0])
    forecaster = motion_match(lead=2)
    core = RecoveryCore(forecaster, PERIOD, initial=MOTION[0], policy=policy, engine=engine)
    kernel = core._fast
    assert [core.prepare() for _ in range(2)] == [False, False]   # fewer than R slots
    _fed(core, MOTION, range(5))
    assert core.prepare() and not core.prepare()      # once per slot
    assert kernel.s[fast_tick._MADE] == fast_tick.PREPARED_PART
    core.tick(5)                                      # missed: takes the prepared plan
    assert kernel.s[fast_tick._MADE] == fast_tick.PREPARED_PART
    assert not core.prepare()                         # inside a burst: nothing to do
    assert kernel.s[fast_tick._PREP_SLOT] == -1
    # no prepare: the first miss searches and makes the first part only
    other = RecoveryCore(forecaster, PERIOD, initial=MOTION[0], policy=policy, engine=engine)
    _fed(other, MOTION, range(5))
    other.tick(5)
    assert other._fast.s[fast_tick._MADE] == fast_tick.FIRST_PART
    assert np.array_equal(core.tick(5)[0], other.tick(5)[0])
    assert np.array_equal(core.forecast_spread, other.forecast_spread)


@needs_numba
def test_a_stale_prepared_plan_is_not_used():
    """A prepared plan whose window is not the miss's window (here: its window and rows
    corrupted on purpose) is made again from the window, as the stream's test of the window
    does."""
    policy = RecoveryPolicy(fade=Fade(after=30, hold_after=40, stop_after=60,
                                      guard_acceleration=1e6))   # no guard: the plan executes
    forecaster = motion_match(lead=2)
    q = MOTION
    runs = []
    for corrupt in (False, True):
        core = RecoveryCore(forecaster, PERIOD, initial=q[0], policy=policy)
        _fed(core, q, range(50))
        assert core.prepare()
        if corrupt:
            kernel = core._fast
            kernel.f[kernel.s[fast_tick._OWIN]] += 0.5
            rows = kernel.s[fast_tick._OPLAN]
            kernel.f[rows:rows + fast_tick.PREPARED_PART * 3] = 7.0
        runs.append(np.array([core.tick(i)[0] for i in range(50, 80)]))
    assert np.array_equal(runs[0], runs[1])
    stream = RecoveryCore(forecaster, PERIOD, initial=q[0], policy=policy, engine="stream")
    _fed(stream, q, range(50))
    assert np.array_equal(runs[0], np.array([stream.tick(i)[0] for i in range(50, 80)]))


@needs_numba
def test_a_missed_motion_match_tick_reports_the_plan_spread():
    core = RecoveryCore(motion_match(), PERIOD, initial=MOTION[0],
                        policy=RecoveryPolicy(fade=Fade(after=30, hold_after=40, stop_after=60,
                                                        guard_acceleration=1e6)))
    _fed(core, MOTION, range(40))
    assert core.forecast_spread is None                # on time
    core.prepare()
    _, status = core.tick(40)
    plan, spread = core.forecaster.plan_with_spread(MOTION[:40], 3)
    assert status == 1 and np.array_equal(core.forecast_spread, spread[0])
    assert core.forecast_spread is not core.forecast_spread   # a copy
