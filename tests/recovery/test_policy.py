"""Policy switches: fade, limits, resync, rejoin, piggyback; step-wise and batch agree."""

from __future__ import annotations

import heapq
import itertools

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from foreco.errors import ConfigError
from foreco.forecast import VAR, Forecaster, Hold
from foreco.recovery import (Fade, JointLimits, Piggyback, RecoveryCore, RecoveryPolicy, Rejoin,
                             Status, arrival_slots, policy_from_mapping, simulate_detailed)
from foreco.recovery.policy import LimitClamp, sender_forecasts

from ..conftest import smooth_stream

PERIOD = 0.02
LIMITS = JointLimits.from_robot("niryo_one", acceleration=5.0)


def arm_stream(n, seed=0):
    """A smooth stream that stays inside the Niryo One's joint limits."""
    return smooth_stream(n, seed=seed) * 0.3


def run_stepwise(q, delays, forecaster, deadline_s, policy, period_s=PERIOD, sender=None):
    """Arrivals and ticks in time order, as a live agent would see them, with piggybacked
    forecasts made by the sender from the true commands."""
    core = RecoveryCore(forecaster, period_s, deadline_s, initial=q[0], policy=policy)
    events = []  # (time, kind, seq): arrivals (kind 0) before ticks (kind 1) at equal times
    for i, delay in enumerate(delays):
        if np.isfinite(delay):
            events.append((i * period_s + delay, 0, i))
        events.append((i * period_s + deadline_s, 1, i))
    heapq.heapify(events)
    executed = np.empty_like(q)
    status = np.empty(len(q), dtype=np.int8)
    steps = policy.piggyback.steps if policy.piggyback else 0
    while events:
        t, kind, seq = heapq.heappop(events)
        if kind == 0:
            forecast = sender_forecasts(sender or forecaster, q, seq, steps) if steps else None
            core.on_command(seq, q[seq], t, forecast)
        else:
            executed[seq], status[seq] = core.tick(seq, t)
    return executed, status, core


def bursty_delays(rng, n, deadline, late_share=0.15):
    delays = rng.exponential(deadline * 0.5, size=n)
    late = rng.random(n) < late_share
    delays[late] = deadline + rng.exponential(3 * PERIOD, size=late.sum())
    delays[rng.random(n) < 0.05] = np.inf
    for start in rng.integers(0, n - 90, size=5):
        delays[start:start + rng.integers(5, 90)] = np.inf
    return delays


class Quadratic(Forecaster):
    """A non-linear forecaster (so the stream calls ``_predict_next``)."""

    name = ""

    def __init__(self) -> None:
        self.lags = 3

    def _predict_next(self, window):
        return 3 * window[-1] - 3 * window[-2] + window[-3] + 1e-3 * np.tanh(window[-1])


@pytest.fixture(scope="module")
def var():
    return VAR(lags=5).fit(smooth_stream(3000, seed=99))


ALL = RecoveryPolicy(fade=Fade(), limits=LIMITS, resync=True, rejoin=Rejoin(),
                     piggyback=Piggyback(steps=8))
POLICIES = {
    "fade": RecoveryPolicy(fade=Fade(after=3, hold_after=20, stop_after=30)),
    "limits": RecoveryPolicy(limits=LIMITS),
    "resync": RecoveryPolicy(resync=True),
    "rejoin": RecoveryPolicy(limits=LIMITS, rejoin=Rejoin(threshold=0.001)),
    "piggyback": RecoveryPolicy(piggyback=Piggyback(steps=6)),
    "all": ALL,
}


@pytest.mark.parametrize("name", sorted(POLICIES))
@pytest.mark.parametrize("seed", [0, 1])
def test_stepwise_and_batch_execute_the_same_commands(var, name, seed):
    rng = np.random.default_rng(seed)
    q = arm_stream(900, seed=seed)
    delays = bursty_delays(rng, len(q), PERIOD)
    policy = POLICIES[name]
    batch = simulate_detailed(q, delays, var, PERIOD, policy=policy, period_s=PERIOD)
    executed, status, _ = run_stepwise(q, delays, var, PERIOD, policy)
    np.testing.assert_array_equal(executed, batch.executed)
    np.testing.assert_array_equal(status, batch.status)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), deadline=st.sampled_from([0.01, 0.02, 0.05]),
       switches=st.sets(st.sampled_from(["fade", "limits", "resync", "rejoin", "piggyback"]),
                        min_size=1))
def test_equivalence_for_random_switches_delays_and_deadlines(seed, deadline, switches):
    rng = np.random.default_rng(seed)
    q = arm_stream(400, seed=seed % 7)
    model = Quadratic().fit(q)
    parts = {"fade": Fade(after=2, hold_after=12, stop_after=20) if "fade" in switches else None,
             "limits": LIMITS if {"limits", "rejoin"} & switches else None,
             "resync": "resync" in switches,
             "rejoin": Rejoin(threshold=0.0005) if "rejoin" in switches else None,
             "piggyback": Piggyback(steps=4) if "piggyback" in switches else None}
    policy = RecoveryPolicy(**parts)
    delays = bursty_delays(rng, len(q), deadline, late_share=0.3)
    batch = simulate_detailed(q, delays, model, deadline, policy=policy, period_s=PERIOD)
    executed, status, _ = run_stepwise(q, delays, model, deadline, policy)
    np.testing.assert_array_equal(executed, batch.executed)
    np.testing.assert_array_equal(status, batch.status)


def assert_paper_rule(q, delays, forecaster, deadline_s, start, executed, status, name=""):
    """The paper's rule, stated independently of foreco.recovery, slot by slot: a command on time
    (delay <= deadline) is executed as sent; on a miss the executed command is the forecaster's
    public ``predict`` from the last R *executed* commands (while fewer than R have been
    executed, the arm holds: the previous executed command, or the start pose)."""
    lags = forecaster.history_length
    for i in range(len(q)):
        if delays[i] <= deadline_s:
            want, want_status = q[i], Status.ON_TIME
            np.testing.assert_array_equal(executed[i], want, err_msg=f"{name} slot {i}")
        elif i < lags:
            want, want_status = (executed[i - 1] if i else start), Status.HOLD
            np.testing.assert_array_equal(executed[i], want, err_msg=f"{name} slot {i}")
        else:
            window = executed[i - lags:i]
            want, want_status = forecaster.predict(window)[0], Status.FORECAST
            # one step's rounding only (predict is a matrix product, the recovery a fixed-order
            # lag sum); checked per slot, as chained forecasts of a diverging VAR amplify it
            scale = max(1.0, float(np.abs(window).max()))
            np.testing.assert_allclose(executed[i], want, rtol=0, atol=1e-12 * scale,
                                       err_msg=f"{name} slot {i}")
        assert status[i] == want_status, (name, i, status[i], want_status)


def test_a_plain_policy_is_the_paper_rule(var):
    rng = np.random.default_rng(3)
    q = smooth_stream(800)
    delays = bursty_delays(rng, len(q), PERIOD)
    delays[2] = np.inf  # a miss before R commands were executed: held
    missed = delays > PERIOD
    assert missed[var.history_length:].sum() > 100  # bursts of forecasts, chained
    runs = {"plain": simulate_detailed(q, delays, var, PERIOD, engine="python"),
            "plain, auto engine": simulate_detailed(q, delays, var, PERIOD),
            "RecoveryPolicy()": simulate_detailed(q, delays, var, PERIOD,
                                                  policy=RecoveryPolicy(), period_s=PERIOD)}
    for name, result in runs.items():
        assert not np.allclose(result.executed[missed], q[missed], atol=1e-3)  # not the commands
        assert_paper_rule(q, delays, var, PERIOD, q[0], result.executed, result.status, name)


# -- limits ---------------------------------------------------------------------------------
def assert_within_limits(executed, start, limits, period, tol=1e-9, from_slot=0):
    """Every slot from ``from_slot`` on respects the limits (the arm resting at ``start``
    before slot 0)."""
    lower, upper, vmax, amax = limits.arrays()
    path = np.vstack([start, start, executed])
    assert np.all(path[2 + from_slot:] >= lower - tol) and np.all(path[2 + from_slot:] <= upper + tol)
    velocity = np.abs(np.diff(path, axis=0))[1 + from_slot:]
    assert np.all(velocity <= vmax * period + tol), velocity.max()
    acceleration = np.abs(np.diff(path, 2, axis=0))[from_slot:]
    assert np.all(acceleration <= amax * period ** 2 + tol), acceleration.max()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([0.5, 1.5, 4.0]))
def test_limits_are_never_violated_under_random_bursts(seed, scale):
    """With limits that cover the operator's own motion (from the data, the arm resting at the
    first command before it), nothing the policy executes leaves them, even when a diverging VAR
    (scaled-up motion, long bursts) proposes wild forecasts."""
    rng = np.random.default_rng(seed)
    q = smooth_stream(600, seed=seed % 5) * scale
    model = VAR(lags=5).fit(smooth_stream(2000, seed=seed % 3 + 10) * scale)
    delays = bursty_delays(rng, len(q), PERIOD)
    limits = JointLimits.for_data("niryo_one", np.vstack([q[:1], q[:1], q]), period_s=PERIOD)
    for policy in (RecoveryPolicy(limits=limits),
                   RecoveryPolicy(limits=limits, rejoin=Rejoin(), fade=Fade())):
        result = simulate_detailed(q, delays, model, PERIOD, q[0], policy=policy,
                                   period_s=PERIOD)
        assert_within_limits(result.executed, q[0], limits, PERIOD)
        assert result.counters.beyond_limits == 0


def test_an_initial_pose_outside_the_limits_is_accepted_and_forecasts_go_no_further_out(var):
    """The arm is where it is: a stream that starts outside the position limits runs; its own
    commands pass as sent (reported), and what the policy injects never goes further out (it is
    not pulled back either: that would be motion nobody commanded)."""
    q = smooth_stream(120) * 0.05
    q[:, 1] += 0.8                       # joint_2 starts above its upper limit 0.628319
    q[60:, 1] = np.linspace(q[59, 1], 0.3, 60)
    delays = np.zeros(len(q))
    delays[40:100] = np.inf
    upper = LIMITS.upper[1]
    assert np.all(q[:40, 1] > upper)
    result = simulate_detailed(q, delays, var, PERIOD, policy=RecoveryPolicy(limits=LIMITS),
                               period_s=PERIOD)
    np.testing.assert_array_equal(result.executed[:40], q[:40])
    assert result.counters.beyond_limits == 40
    injected = result.executed[40:100, 1]
    assert np.all(np.diff(np.concatenate([[q[39, 1]], injected])) <= 0.0)  # never further out
    assert injected[0] > upper
    velocity = np.abs(np.diff(result.executed[39:100], axis=0))
    assert np.all(velocity <= LIMITS.velocity[1] * PERIOD + 1e-12)


def test_limit_clamp_passes_feasible_commands_and_brakes_before_the_position_limit():
    clamp = LimitClamp(LIMITS, PERIOD)
    lower, upper, vmax, amax = LIMITS.arrays()
    last = np.zeros(6)
    assert np.array_equal(clamp(last + 0.001, last, last), last + 0.001)
    # drive joint 2 at full speed toward its upper limit: it must stop without crossing it
    x = [upper - 0.2, upper - 0.2]
    for _ in range(200):
        x.append(clamp(x[-1] + 1.0, x[-1], x[-2]))
    path = np.array(x)
    assert np.all(path <= upper + 1e-12)
    assert np.allclose(path[-1], upper, atol=1e-6)
    assert np.all(np.abs(np.diff(path, 2, axis=0)) <= amax * PERIOD ** 2 + 1e-12)


# -- fade -------------------------------------------------------------------------------------
def test_fade_slows_a_long_burst_to_a_hold_then_a_stop(var):
    q = smooth_stream(800, seed=4)
    delays = np.zeros(len(q))
    delays[300:500] = np.inf
    fade = Fade(after=10, factor=0.8, hold_after=40, stop_after=60)
    result = simulate_detailed(q, delays, var, PERIOD, policy=RecoveryPolicy(fade=fade),
                               period_s=PERIOD)
    status = result.status[300:500]
    assert np.all(status[:40] == Status.FORECAST)
    assert np.all(status[40:60] == Status.HOLD)
    assert np.all(status[60:] == Status.STOPPED)
    step = np.abs(np.diff(result.executed[300:500], axis=0)).max(axis=1)
    assert np.all(step[39:] == 0)          # held from the 41st miss on
    assert step[30] < step[5] * 0.8 ** 15  # the velocity decayed geometrically
    plain = simulate_detailed(q, delays, var, PERIOD)
    drift = lambda e: np.abs(e[300:500] - q[300:500]).max()  # noqa: E731
    assert drift(result.executed) < drift(plain.executed)


def test_fade_with_hold_forecaster_is_a_plain_hold():
    q = smooth_stream(300)
    delays = np.zeros(len(q))
    delays[100:200] = np.inf
    hold = Hold().fit(q)
    faded = simulate_detailed(q, delays, hold, PERIOD, policy=RecoveryPolicy(fade=Fade()),
                              period_s=PERIOD)
    plain = simulate_detailed(q, delays, hold, PERIOD)
    np.testing.assert_array_equal(faded.executed, plain.executed)
    assert np.all(faded.status[150:200] == Status.STOPPED)


# -- resync -----------------------------------------------------------------------------------
def test_resync_puts_late_commands_into_the_history(var):
    q = smooth_stream(400, seed=5)
    delays = np.zeros(len(q))
    delays[200:204] = 2.5 * PERIOD   # late: each arrives two slots after its own
    delays[204:210] = np.inf
    synced = simulate_detailed(q, delays, var, PERIOD, policy=RecoveryPolicy(resync=True),
                               period_s=PERIOD)
    plain = simulate_detailed(q, delays, var, PERIOD)
    # slot i runs at (i + 1) Omega: by slot 206 commands 200..203 have arrived, so its
    # forecast continues the chain that starts from the truth after slot 203
    slots = arrival_slots(delays, PERIOD, PERIOD)
    assert list(slots[200:204]) == [202, 203, 204, 205]
    from_truth = var.predict(q[190:204], steps=3)
    np.testing.assert_allclose(synced.executed[206], from_truth[2], rtol=0, atol=1e-9)
    assert not np.allclose(plain.executed[206], from_truth[2], rtol=0, atol=1e-6)
    error = lambda e: np.abs(e[200:210] - q[200:210]).max()  # noqa: E731
    assert error(synced.executed) < error(plain.executed)


def test_arrival_slots_use_the_cores_comparison():
    delays = np.array([0.0, 0.02, 0.021, 0.04, np.inf, 0.0399999])
    slots = arrival_slots(delays, 0.02, 0.02)
    assert slots.tolist() == [0, 1, 3, 4, -1, 6]


# -- rejoin -----------------------------------------------------------------------------------
def test_rejoin_reaches_resumed_commands_within_limits_in_bounded_time():
    q = arm_stream(600, seed=6)
    delays = np.zeros(len(q))
    delays[200:260] = np.inf  # Hold: the arm waits 1.2 s, then the operator is far away
    hold = Hold().fit(q)
    policy = RecoveryPolicy(limits=LIMITS, rejoin=Rejoin(threshold=0.001, max_jerk=50.0))
    result = simulate_detailed(q, delays, hold, PERIOD, policy=policy, period_s=PERIOD)
    status = result.status
    rejoining = np.flatnonzero(status == Status.REJOIN)
    assert rejoining.size > 0 and rejoining[0] == 260
    assert np.all(np.diff(rejoining) == 1)            # one contiguous transition
    end = rejoining[-1] + 1
    assert end - 260 < 75   # 0.44 rad at half the 1 rad/s limit: about 0.9 s plus the ramps
    np.testing.assert_array_equal(result.executed[end:], q[end:])
    # from slot 2 on: the stream's start from rest (slot 1) is the operator's own acceleration
    assert_within_limits(result.executed, q[0], LIMITS, PERIOD, from_slot=2)
    plain = simulate_detailed(q, delays, hold, PERIOD)
    jump = np.abs(np.diff(plain.executed, 2, axis=0)).max() / PERIOD ** 2
    smooth = np.abs(np.diff(result.executed, 2, axis=0)).max() / PERIOD ** 2
    assert jump > 5.0 >= smooth - 1e-6


def test_small_gaps_rejoin_directly():
    q = arm_stream(300, seed=1)
    delays = np.zeros(len(q))
    delays[100] = np.inf
    policy = RecoveryPolicy(limits=LIMITS, rejoin=Rejoin(threshold=0.05))
    result = simulate_detailed(q, delays, VAR(lags=5).fit(q), PERIOD, policy=policy,
                               period_s=PERIOD)
    assert not np.any(result.status == Status.REJOIN)


# -- piggyback --------------------------------------------------------------------------------
def test_piggyback_executes_the_senders_forecast_then_the_robots_own(var):
    q = smooth_stream(500, seed=7)
    delays = np.zeros(len(q))
    delays[300:303] = np.inf
    delays[320:340] = np.inf
    robot_model = Hold().fit(q)
    policy = RecoveryPolicy(piggyback=Piggyback(steps=5))
    result = simulate_detailed(q, delays, robot_model, PERIOD, policy=policy, period_s=PERIOD,
                               sender=var)
    sent = sender_forecasts(var, q, 319, 5)
    np.testing.assert_array_equal(result.executed[320:325], sent)
    assert np.all(result.executed[325:340] == result.executed[324])  # then Hold's own
    assert np.all(result.status[320:325] == Status.FORECAST)
    assert np.all(result.status[325:340] == Status.HOLD)


# -- configuration ----------------------------------------------------------------------------
def test_policy_from_mapping_builds_each_switch():
    policy = policy_from_mapping({"fade": {"after": 5}, "limits": {"acceleration": 4.0},
                                  "resync": True, "rejoin": True, "piggyback": {"steps": 3}})
    assert policy.fade.after == 5 and policy.limits.acceleration == (4.0,) * 6
    assert policy.label() == "fade+limits+resync+rejoin+piggyback"
    assert policy_from_mapping({}).is_plain and policy_from_mapping(None).label() == "plain"


@pytest.mark.parametrize("mapping, match", [
    ({"fade": {"after": -1}}, "fade.after"),
    ({"fade": {"coast": "yes"}}, "fade.coast"),
    ({"fade": {"factor": 1.0}}, "fade.factor"),
    ({"fade": {"after": 30, "hold_after": 10}}, "after <= hold_after"),
    ({"rejoin": True}, "needs 'policy.limits'"),
    ({"limits": {"acceleration": -1}}, "limits.acceleration"),
    ({"limits": {"jerk": 1}}, "unknown 'policy.limits'"),
    ({"piggyback": {"steps": 0}}, "piggyback.steps"),
    ({"resync": "yes"}, "policy.resync"),
    ({"fly": True}, "unknown 'policy' switches"),
    ({"fade": 3}, "policy.fade"),
])
def test_policy_config_errors_name_the_field(mapping, match):
    with pytest.raises(ConfigError, match=match):
        policy_from_mapping(mapping)


def test_policy_needs_a_period_and_matching_joints(var):
    q = smooth_stream(100)
    with pytest.raises(ConfigError, match="period_s"):
        simulate_detailed(q, np.zeros(100), var, PERIOD, policy=RecoveryPolicy(resync=True))
    three = JointLimits((-1,) * 3, (1,) * 3, 1.0, 1.0)
    with pytest.raises(ConfigError, match="3 joints"):
        simulate_detailed(q, np.zeros(100), var, PERIOD, policy=RecoveryPolicy(limits=three),
                          period_s=PERIOD)
    with pytest.raises(ConfigError, match="numba"):
        simulate_detailed(q, np.zeros(100), var, PERIOD, policy=RecoveryPolicy(resync=True),
                          period_s=PERIOD, engine="numba")


def test_stepwise_counters_add_up(var):
    rng = np.random.default_rng(11)
    q = arm_stream(700, seed=2)
    delays = bursty_delays(rng, len(q), PERIOD)
    _, status, core = run_stepwise(q, delays, var, PERIOD, ALL)
    c = core.counters
    assert c.on_time + c.forecast + c.hold + c.stopped + c.rejoin == len(q)
    for value, name in zip(range(5), ("on_time", "forecast", "hold", "stopped", "rejoin")):
        assert getattr(c, name) == np.count_nonzero(status == value)
    assert c.resynced > 0 and c.piggybacked > 0
    assert list(itertools.chain(POLICIES))  # every named policy is exercised above


def test_an_online_forecaster_adapts_on_its_own_copy_in_both_forms():
    from foreco.forecast import OnlineVAR

    rng = np.random.default_rng(5)
    q = arm_stream(600, seed=3)
    model = OnlineVAR(lags=4, forgetting=0.99).fit(arm_stream(2000, seed=8))
    before = model.coef_.copy()
    delays = bursty_delays(rng, len(q), PERIOD)
    policy = RecoveryPolicy()
    batch = simulate_detailed(q, delays, model, PERIOD, policy=policy, period_s=PERIOD)
    executed, status, core = run_stepwise(q, delays, model, PERIOD, policy)
    np.testing.assert_array_equal(executed, batch.executed)
    np.testing.assert_array_equal(model.coef_, before)          # the caller's model is untouched
    assert not np.array_equal(core.forecaster.coef_, before)      # the core's copy adapted
    frozen = simulate_detailed(q, delays, VAR(lags=4).fit(arm_stream(2000, seed=8)), PERIOD)
    assert not np.array_equal(frozen.executed, batch.executed)
