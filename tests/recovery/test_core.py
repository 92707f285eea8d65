"""The recovery rule: batch and step-wise forms agree; the deadline and policy behave."""

from __future__ import annotations

import heapq

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from foreco.errors import ConfigError, DataError, NotFittedError
from foreco.forecast import VAR, Hold, MovingAverage, make_forecaster
from foreco.recovery import RecoveryCore, Status, simulate, simulate_detailed

from ..conftest import smooth_stream
from ..forecast.test_contract import FORECASTERS

PERIOD = 0.02


def run_stepwise(q, delays, forecaster, deadline_s, period_s=PERIOD):
    """Feed arrivals and ticks to a RecoveryCore in time order, as a live agent would."""
    core = RecoveryCore(forecaster, period_s, deadline_s, initial=q[0])
    events = []  # (time, kind, seq): kind 0 = arrival before kind 1 = tick at equal times
    for i, delay in enumerate(delays):
        if np.isfinite(delay):
            events.append((i * period_s + delay, 0, i))
        events.append((i * period_s + deadline_s, 1, i))
    heapq.heapify(events)
    executed = np.empty_like(q)
    status = np.empty(len(q), dtype=np.int8)
    while events:
        t, kind, seq = heapq.heappop(events)
        if kind == 0:
            core.on_command(seq, q[seq], t)
        else:
            executed[seq], status[seq] = core.tick(seq, t)
    return executed, status, core


def random_delays(rng, n, deadline):
    """A mix of on-time, late and lost commands with bursts."""
    delays = rng.exponential(deadline * 0.6, size=n)
    delays[rng.random(n) < 0.1] = np.inf
    for start in rng.integers(0, n - 30, size=4):
        delays[start:start + rng.integers(1, 30)] = np.inf
    return delays


OFFLINE = sorted(n for n in FORECASTERS if not make_forecaster(n, **FORECASTERS[n]).online)


@pytest.mark.parametrize("name", OFFLINE)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batch_and_stepwise_execute_the_same_trajectory(name, seed):
    rng = np.random.default_rng(seed)
    q = smooth_stream(1200, seed=seed)
    model = make_forecaster(name, **FORECASTERS[name]).fit(smooth_stream(2000, seed=99))
    deadline = PERIOD
    delays = random_delays(rng, len(q), deadline)
    batch = simulate_detailed(q, delays, model, deadline)
    executed, status, core = run_stepwise(q, delays, model, deadline)
    np.testing.assert_allclose(executed, batch.executed, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(status, batch.status)
    assert core.counters.on_time == batch.count(Status.ON_TIME)
    assert core.counters.forecast == batch.count(Status.FORECAST)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), deadline=st.sampled_from([0.0, 0.01, 0.02, 0.05]))
def test_equivalence_for_random_delays_and_deadlines(seed, deadline):
    rng = np.random.default_rng(seed)
    q = smooth_stream(300, seed=seed % 1000)
    model = VAR(lags=3).fit(smooth_stream(1000, seed=5))
    delays = random_delays(rng, len(q), max(deadline, 0.01))
    executed, _, _ = run_stepwise(q, delays, model, deadline)
    np.testing.assert_allclose(executed, simulate(q, delays, model, deadline), rtol=0, atol=1e-12)


def test_on_time_commands_execute_unchanged_and_deadline_is_inclusive():
    q = smooth_stream(200)
    delays = np.full(200, 0.02)
    delays[50] = 0.0200001
    model = VAR(lags=4).fit(smooth_stream(1000))
    result = simulate_detailed(q, delays, model, deadline_s=0.02)
    on = result.status == Status.ON_TIME
    np.testing.assert_array_equal(result.executed[on], q[on])
    assert result.status[50] == Status.FORECAST and on.sum() == 199


def test_forecasts_use_executed_history_including_forecasts():
    q = smooth_stream(300)
    delays = np.zeros(300)
    delays[100:110] = np.inf
    model = VAR(lags=4).fit(smooth_stream(1000))
    executed = simulate(q, delays, model, 0.02)
    # the whole burst equals one 10-step iterated forecast from the true history
    np.testing.assert_allclose(executed[100:110], model.predict(q[96:100], 10), rtol=0, atol=1e-12)


def test_hold_repeats_and_short_history_holds():
    q = smooth_stream(100)
    delays = np.zeros(100)
    delays[[0, 1, 2, 40, 41]] = np.inf
    result = simulate_detailed(q, delays, MovingAverage(lags=5).fit(q), 0.02)
    np.testing.assert_array_equal(result.executed[0], q[0])  # rests at the initial pose
    np.testing.assert_array_equal(result.executed[2], q[0])
    assert list(result.status[:3]) == [Status.HOLD] * 3
    assert result.status[40] == Status.FORECAST
    held = simulate_detailed(q, delays, Hold().fit(q), 0.02)
    np.testing.assert_array_equal(held.executed[41], q[39])
    np.testing.assert_array_equal(held.executed[:3], np.repeat(q[:1], 3, axis=0))
    assert held.status[41] == Status.HOLD and held.count(Status.HOLD) == 5


def test_stepwise_refuses_stale_duplicate_and_late_commands():
    q = smooth_stream(50)
    core = RecoveryCore(Hold().fit(q), PERIOD, initial=q[0])
    assert core.on_command(0, q[0], 0.001)
    assert not core.on_command(0, q[0], 0.002)          # duplicate
    assert not core.on_command(1, q[1], 0.02 + 0.021)   # later than the deadline
    core.tick(0)
    assert not core.on_command(0, q[0], 0.003)          # slot already executed
    assert not core.on_command(5000, q[5], 0.0)         # far ahead
    c = core.counters
    assert (c.duplicate, c.late, c.out_of_window) == (1, 2, 1)
    _, status = core.tick(3)  # skipped slots count as misses
    assert status is Status.HOLD and core.counters.longest_burst == 3 and core.next_slot == 4


def test_stepwise_counts_malformed_commands_and_copies_buffers():
    q = smooth_stream(50)
    core = RecoveryCore(Hold().fit(q), PERIOD, initial=q[0])
    assert not core.on_command(0, q[0][:3], 0.0)            # wrong joint count
    assert not core.on_command(0, np.full(6, np.nan), 0.0)  # non-finite
    assert not core.on_command(0, "garbage", 0.0)
    assert core.counters.malformed == 3
    buffer = q[0].copy()
    assert core.on_command(0, buffer, 0.0)
    buffer[:] = 99.0  # the receiver reuses its buffer
    executed, status = core.tick(0)
    np.testing.assert_array_equal(executed, q[0])
    assert status is Status.ON_TIME
    # asking again for a slot that already ran reports what it executed
    again, status = core.tick(0)
    np.testing.assert_array_equal(again, q[0])
    assert status is Status.ON_TIME


def test_stepwise_burst_counters_reset_on_a_real_command():
    q = smooth_stream(60)
    core = RecoveryCore(VAR(lags=2).fit(q), PERIOD, initial=q[0])
    lost = {3, 4, 5, 10, 11}
    for i in range(20):
        if i not in lost:
            core.on_command(i, q[i], i * PERIOD)
        core.tick(i)
    c = core.counters
    assert (c.on_time, c.forecast, c.hold) == (15, 5, 0)
    assert c.longest_burst == 3 and c.current_burst == 0


def test_stepwise_needs_a_valid_initial_pose():
    q = smooth_stream(50)
    with pytest.raises(TypeError, match="initial"):
        RecoveryCore(Hold().fit(q), PERIOD)  # type: ignore[call-arg]
    with pytest.raises(ConfigError, match="initial"):
        RecoveryCore(Hold().fit(q), PERIOD, initial=[0.0, 1.0])
    core = RecoveryCore(Hold().fit(q), PERIOD, initial=q[5])
    executed, status = core.tick(0)  # a miss before anything ran keeps the initial pose
    np.testing.assert_array_equal(executed, q[5])
    assert status is Status.HOLD


def test_setup_errors_are_readable():
    q = smooth_stream(50)
    with pytest.raises(NotFittedError, match="VAR"):
        simulate(q, np.zeros(50), VAR(lags=2), 0.02)
    with pytest.raises(ConfigError, match="deadline_s"):
        simulate(q, np.zeros(50), Hold().fit(q), -1.0)
    with pytest.raises(DataError, match="delays_s"):
        simulate(q, np.zeros(49), Hold().fit(q), 0.02)
    with pytest.raises(DataError, match="delays_s"):
        simulate(q, np.full(50, np.nan), Hold().fit(q), 0.02)
    with pytest.raises(ConfigError, match="period_s"):
        RecoveryCore(Hold().fit(q), 0.0, initial=q[0])
    with pytest.raises(DataError, match="3 joints but the VAR was fitted on 6"):
        simulate(q[:, :3], np.zeros(50), VAR(lags=2).fit(q), 0.02)
    with pytest.raises(ConfigError, match="initial"):
        simulate(q, np.zeros(50), Hold().fit(q), 0.02, initial=[1.0])
