"""The compiled policy kernel executes the Python stream's trajectory, bit for bit.

Three runs of each case must agree exactly (``np.array_equal`` of the executed commands and the
status per slot, equal :class:`RecoveryCounters`): the Python :class:`RecoveryStream` path
(``simulate_detailed(engine="python")``), the compiled kernel (``engine="numba"``) and the
kernel's source run as plain Python (:func:`policy_recovery` with ``engine="python"``).
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from functools import lru_cache
from importlib.util import find_spec

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import foreco.recovery.policy_kernel as policy_kernel
from foreco.errors import ConfigError
from foreco.forecast import VAR, Forecaster, Hold, MovingAverage
from foreco.recovery import (Fade, JointLimits, Piggyback, RecoveryPolicy, Rejoin, Status,
                             simulate_detailed)
from foreco.recovery.policy import Stabilise
from foreco.recovery.policy_kernel import kernel_refusal, policy_recovery

from ..conftest import smooth_stream
from .test_policy import Quadratic

HAVE_NUMBA = find_spec("numba") is not None
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
PERIOD = 0.02
TRAIN = smooth_stream(2000, seed=99)


@lru_cache(maxsize=None)
def model(kind: str, lags: int) -> Forecaster:
    """Fitted once per (kind, lags): VAR on smooth sinusoids is nearly collinear, the hardest
    case for agreement (rounding differences grow over every burst)."""
    if kind == "var":
        return VAR(lags=lags).fit(TRAIN)
    if kind == "ma":
        return MovingAverage(lags=lags).fit(TRAIN)
    if kind == "runaway":
        return Runaway().fit(TRAIN)
    return Hold().fit(TRAIN)


class Runaway(Forecaster):
    """A linear forecaster (declared by ``_linear_form``) whose chain grows 40x a slot: long
    bursts overflow to inf and then NaN, the non-finite paths of the guard and the clamp."""

    name = ""

    def __init__(self) -> None:
        self.lags = 2

    def _predict_next(self, window):
        return 41.0 * window[-1] - 40.0 * window[-2]

    def _linear_form(self):
        d = self.n_features_
        return np.hstack([-40.0 * np.eye(d), 41.0 * np.eye(d)]), np.zeros(d)


def streams(kind: str, n: int, seed: int) -> np.ndarray:
    q = smooth_stream(n, seed=seed)
    if kind == "inside":
        return q * 0.3                  # inside the Niryo One's limits
    q = q * 4.0                         # beyond them: position, 1 rad/s and 5 rad/s^2
    q[n // 3:n // 3 + 15, 1] = 1.5      # above joint_2's upper limit 0.628 rad
    return q


def lossy_delays(rng: np.random.Generator, n: int, deadline: float, p_loss: float,
                 bursts: int, longest: int, gap: int) -> np.ndarray:
    """On-time, late (finite, past the deadline) and lost commands, with long bursts and
    bursts close together (``gap`` slots apart)."""
    delays = rng.uniform(0.0, deadline, size=n)
    late = rng.random(n) < p_loss
    delays[late] = deadline + rng.exponential(2 * PERIOD, size=int(late.sum())) + 1e-9
    delays[rng.random(n) < p_loss / 2] = np.inf
    for start in rng.integers(0, n, size=bursts):
        length = int(rng.integers(1, longest + 1))
        delays[start:start + length] = np.inf
        second = start + length + gap   # a second burst right after
        delays[second:second + int(rng.integers(1, longest + 1))] = np.inf
    return delays


def run_three(q, delays, forecaster, deadline, policy, equal_nan=False):
    """The stream, the compiled kernel and the kernel as plain Python: all the same."""
    stream = simulate_detailed(q, delays, forecaster, deadline, policy=policy, period_s=PERIOD,
                               engine="python")
    runs = {"kernel as Python": policy_recovery(q, delays > deadline, q[0], forecaster, policy,
                                                PERIOD, engine="python")}
    if HAVE_NUMBA:
        compiled = simulate_detailed(q, delays, forecaster, deadline, policy=policy,
                                     period_s=PERIOD, engine="numba")
        runs["compiled"] = (compiled.executed, compiled.status, compiled.counters)
    for name, (executed, status, counters) in runs.items():
        assert np.array_equal(executed, stream.executed, equal_nan=equal_nan), name
        assert np.array_equal(status, stream.status), name
        # (a plain policy runs the plain rule, which keeps no counters)
        assert stream.counters is None or counters == stream.counters, (name, counters,
                                                                        stream.counters)
    return stream


fades = st.one_of(st.none(), st.builds(
    lambda after, extra_hold, extra_stop, factor, guard, coast, window: Fade(
        after=after, hold_after=max(after + extra_hold, 1),
        stop_after=max(after + extra_hold, 1) + extra_stop,
        factor=factor, guard_acceleration=guard, coast=coast, guard_window=window),
    after=st.integers(0, 12), extra_hold=st.integers(0, 30), extra_stop=st.integers(0, 20),
    factor=st.sampled_from([0.0, 0.5, 0.85, 0.97]),
    guard=st.sampled_from([0.5, 2.0, 10.0, 1e3]), coast=st.booleans(), window=st.booleans()))
limit_sets = st.one_of(st.none(), st.sampled_from([
    JointLimits.from_robot("niryo_one", acceleration=5.0),
    JointLimits.from_robot("niryo_one", acceleration=40.0),
    JointLimits.from_robot("niryo_one", acceleration=1.0, velocity=0.3)]))
stabilisers = st.one_of(st.none(), st.builds(Stabilise, st.sampled_from([0.8, 0.95, 1.0])))
models = st.one_of(st.tuples(st.just("var"), st.integers(1, 8)),
                   st.tuples(st.just("ma"), st.integers(1, 6)),
                   st.tuples(st.just("hold"), st.just(1)))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), fade=fades, limits=limit_sets, stabilise=stabilisers,
       which=models, kind=st.sampled_from(["inside", "beyond"]),
       deadline=st.sampled_from([0.01, 0.02, 0.05]), p_loss=st.sampled_from([0.05, 0.2, 0.4]),
       longest=st.sampled_from([3, 15, 70]), gap=st.integers(1, 4))
def test_kernel_equals_the_stream_for_random_switches_models_and_delays(
        seed, fade, limits, stabilise, which, kind, deadline, p_loss, longest, gap):
    rng = np.random.default_rng(seed)
    q = streams(kind, 300, seed % 5)
    delays = lossy_delays(rng, len(q), deadline, p_loss, bursts=3, longest=longest, gap=gap)
    policy = RecoveryPolicy(fade=fade, limits=limits, stabilise=stabilise)
    run_three(q, delays, model(*which), deadline, policy)


def test_every_counter_and_status_is_exercised():
    """Cases that reach each branch: guarded chains, coasting, HOLD and STOPPED, the catch-up
    and the clamp on a miss, beyond-limits on-time commands."""
    rng = np.random.default_rng(4)
    q = streams("beyond", 900, 1)
    delays = lossy_delays(rng, len(q), PERIOD, 0.2, bursts=6, longest=70, gap=2)
    limits = JointLimits.from_robot("niryo_one", acceleration=5.0)
    totals = dict.fromkeys(("forecast", "hold", "stopped", "limited", "beyond_limits",
                            "guarded"), 0)
    for fade in (Fade(after=3, hold_after=25, stop_after=40, guard_acceleration=2.0),
                 Fade(coast=True, guard_window=True), Fade(after=0, coast=True)):
        for stabilise in (None, Stabilise(0.9)):
            policy = RecoveryPolicy(fade=fade, limits=limits, stabilise=stabilise)
            c = run_three(q, delays, model("var", 5), PERIOD, policy).counters
            for name in totals:
                totals[name] += getattr(c, name)
            assert c.on_time + c.forecast + c.hold + c.stopped == len(q)
            assert c.longest_burst >= 70
    assert all(totals.values()), totals


@pytest.mark.filterwarnings("ignore::RuntimeWarning")   # numpy's overflow and NaN warnings
@pytest.mark.parametrize("policy", [
    RecoveryPolicy(), RecoveryPolicy(limits=JointLimits.from_robot("niryo_one")),
    RecoveryPolicy(fade=Fade(after=2, hold_after=300, stop_after=400)),
    RecoveryPolicy(fade=Fade(after=2, hold_after=300, stop_after=400),
                   limits=JointLimits.from_robot("niryo_one"))], ids=["plain", "limits",
                                                                     "fade", "fade+limits"])
def test_a_chain_that_overflows_agrees_too(policy):
    """A runaway forecast reaches inf and NaN on a 300-slot burst; the guard, the clamp and
    the catch-up treat non-finite values as numpy does."""
    q = streams("inside", 500, 2)
    delays = np.zeros(len(q))
    delays[100:400] = np.inf
    stream = run_three(q, delays, model("runaway", 2), PERIOD, policy, equal_nan=True)
    if policy.fade is None:
        assert not np.all(np.isfinite(stream.executed))   # the non-finite paths ran
    else:
        assert stream.counters.guarded > 0 and np.all(np.isfinite(stream.executed))


def test_a_calibrated_auto_policy_runs_in_the_kernel():
    calibrate = pytest.importorskip("foreco.recovery.calibrate").calibrate
    from foreco.data.synthetic import synthetic_operator

    forecaster = VAR(lags=5).fit(synthetic_operator("experienced", 6000, seed=11))
    policy = calibrate(forecaster, synthetic_operator("experienced", 3000, seed=12))
    assert policy.label() == "auto" and kernel_refusal(forecaster, policy) is None
    rng = np.random.default_rng(9)
    q = np.asarray(synthetic_operator("inexperienced", 600, seed=13).q)
    run_three(q, lossy_delays(rng, len(q), PERIOD, 0.2, 4, 70, 2), forecaster, PERIOD, policy)


def test_a_jammed_link_approaches_the_commands_that_get_through():
    """With 95 % of the commands lost the limits cannot reach a real command in its slot; the
    misses after it keep closing the gap (``_approach``), in both forms."""
    calibrate = pytest.importorskip("foreco.recovery.calibrate").calibrate
    from foreco.data.synthetic import synthetic_operator

    forecaster = VAR(lags=5).fit(synthetic_operator("experienced", 6000, seed=11))
    policy = calibrate(forecaster, synthetic_operator("experienced", 3000, seed=12))
    q = np.asarray(synthetic_operator("inexperienced", 3000, seed=14).q)
    rng = np.random.default_rng(4)
    delays = np.where(rng.random(len(q)) < 0.95, np.inf, 0.0)
    executed = run_three(q, delays, forecaster, PERIOD, policy).executed
    # a miss right after an unreached real command closes the gap to it (largest joint
    # error; a joint already there may drift by what the acceleration limit cannot stop)
    real = np.flatnonzero(np.isfinite(delays))
    closer = farther = 0
    for i in real[:-1]:
        if i + 2 < len(q) and np.isinf(delays[i + 1]) and not np.array_equal(executed[i], q[i]):
            before = np.max(np.abs(executed[i] - q[i]))
            after = np.max(np.abs(executed[i + 1] - q[i]))
            closer += int(after < before)
            farther += int(after > before + 1e-6)
    assert closer > 10 and farther <= closer // 10
    hold = simulate_detailed(q, delays, Hold().fit(TRAIN), PERIOD).executed
    auto_err = np.sqrt(np.mean((executed - q) ** 2))
    hold_err = np.sqrt(np.mean((hold - q) ** 2))
    # in command space a stream that keeps the limits lags Hold's jumps (1.66x here; it was
    # 4x before the approach); the arm, whose servo cannot jump either, is scored in
    # tests/experiments
    assert auto_err <= 2.0 * hold_err


def test_zero_loss_in_the_kernel():
    """A perfect link executes every command as sent, whatever the switches."""
    q = streams("beyond", 400, 4)
    limits = JointLimits.from_robot("niryo_one", acceleration=5.0)
    policy = RecoveryPolicy(fade=Fade(coast=True, guard_window=True), limits=limits,
                            stabilise=Stabilise())
    executed, status, c = policy_recovery(q, np.zeros(len(q), bool), q[0], model("var", 5),
                                          policy, PERIOD, engine="python")
    assert np.array_equal(executed, q) and np.all(status == Status.ON_TIME)
    assert c.on_time == len(q) and c.limited == 0 and c.beyond_limits > 100


# -- dispatch ----------------------------------------------------------------------------------
@pytest.fixture
def spy(monkeypatch):
    calls = []
    original = policy_kernel.policy_recovery

    def recording(*args, **kwargs):
        calls.append(args)
        return original(*args, **kwargs)

    monkeypatch.setattr(policy_kernel, "policy_recovery", recording)
    return calls


@needs_numba
def test_auto_runs_the_kernel_when_it_can_and_python_forces_the_stream(spy):
    q = streams("inside", 200, 0)
    delays = np.where(np.arange(len(q)) % 7 == 3, np.inf, 0.0)
    policy = RecoveryPolicy(fade=Fade(after=1), limits=JointLimits.from_robot("niryo_one"))
    auto = simulate_detailed(q, delays, model("var", 3), PERIOD, policy=policy, period_s=PERIOD)
    assert len(spy) == 1
    python = simulate_detailed(q, delays, model("var", 3), PERIOD, policy=policy,
                               period_s=PERIOD, engine="python")
    assert len(spy) == 1
    assert np.array_equal(auto.executed, python.executed) and auto.counters == python.counters
    # not eligible: auto falls back to the stream
    simulate_detailed(q, delays, model("var", 3), PERIOD,
                      policy=RecoveryPolicy(resync=True), period_s=PERIOD)
    simulate_detailed(q, delays, Quadratic().fit(q), PERIOD, policy=policy, period_s=PERIOD)
    assert len(spy) == 1


@needs_numba
@pytest.mark.parametrize("policy, match", [
    (RecoveryPolicy(resync=True), "resync"),
    (RecoveryPolicy(limits=JointLimits.from_robot("niryo_one"), rejoin=Rejoin()), "ruckig"),
    (RecoveryPolicy(piggyback=Piggyback()), "piggyback")])
def test_engine_numba_names_why_a_policy_cannot_be_compiled(policy, match):
    q = streams("inside", 100, 0)
    with pytest.raises(ConfigError, match=f"'engine' is 'numba'.*{match}"):
        simulate_detailed(q, np.zeros(len(q)), model("var", 3), PERIOD, policy=policy,
                          period_s=PERIOD, engine="numba")
    with pytest.raises(ConfigError, match=match):
        policy_recovery(q, np.zeros(len(q), bool), q[0], model("var", 3), policy, PERIOD)


def test_refusals_for_forecasters():
    from foreco.forecast import OnlineVAR

    policy = RecoveryPolicy(fade=Fade())
    assert "online" in kernel_refusal(OnlineVAR(lags=2).fit(TRAIN), policy)
    assert "linear" in kernel_refusal(Quadratic().fit(TRAIN), policy)
    assert kernel_refusal(model("hold", 1), policy) is None


def test_an_online_forecaster_without_a_policy_runs_the_stream():
    from foreco.forecast import OnlineVAR

    q = streams("inside", 200, 1)
    delays = np.where(np.arange(len(q)) % 5 == 0, np.inf, 0.0)
    online = OnlineVAR(lags=3).fit(TRAIN * 0.3)
    plain = simulate_detailed(q, delays, online, PERIOD, period_s=PERIOD)
    explicit = simulate_detailed(q, delays, online, PERIOD, policy=RecoveryPolicy(),
                                 period_s=PERIOD)
    assert np.array_equal(plain.executed, explicit.executed)


def test_the_kernel_checks_what_the_stream_checks():
    q = streams("inside", 50, 0)
    three = JointLimits((-1,) * 3, (1,) * 3, 1.0, 1.0)
    with pytest.raises(ConfigError, match="3 joints"):
        policy_recovery(q, np.zeros(len(q), bool), q[0], model("var", 2),
                        RecoveryPolicy(limits=three), PERIOD)


def test_import_foreco_and_the_kernel_module_do_not_import_numba():
    code = ("import sys, foreco, foreco.recovery.policy_kernel, foreco.recovery.core; "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"



@settings(max_examples=200, deadline=None)
@given(vmax=st.floats(1e-3, 1e3), acceleration=st.floats(1e-3, 1e5),
       period=st.floats(1e-4, 1.0), scale=st.floats(1.0, 1e6))
def test_far_from_a_limit_the_brake_speed_exceeds_the_speed_limit(vmax, acceleration, period,
                                                                    scale):
    """The clamp's shortcut: from ``far`` on, ``brake_speed`` is above ``vmax``, so the speed
    window's cap is ``vmax`` without computing it."""
    from foreco.recovery.limits import brake_speed

    far = policy_kernel._far_rooms(np.array([vmax]), np.array([acceleration]), period)
    room = far * scale
    step = np.array([acceleration * period * period])
    assert brake_speed(room, step, period)[0] > vmax
    assert brake_speed(far, step, period)[0] > vmax


# -- planning forecasters (MotionMatch) and fade.spread_limit -----------------------------------
def _pick_and_place(n: int, seed: int) -> list[np.ndarray]:
    from ..forecast.test_motion_match import pick_and_place

    return pick_and_place(n, seed=seed)


@lru_cache(maxsize=None)
def motion_match(query_engine: str = "auto", lead: int = 0):
    """MotionMatch(k=8) on 8 repetitions of a 3-joint pick and place (~250 commands each);
    with ``lead``, its first misses a VAR's chain."""
    from foreco.forecast import MotionMatch

    forecaster = MotionMatch(k=8, lead=lead).fit(_pick_and_place(8, seed=6))
    forecaster.query_engine = query_engine
    return forecaster


#: the same task, repeated twice, not in the training data (491 commands)
MOTION = np.vstack(_pick_and_place(10, seed=6)[8:])
#: 3-joint limits: inside (velocity and acceleration bind), and tighter than the motion
MOTION_LIMITS = [JointLimits((-1.0,) * 3, (1.0,) * 3, 1.5, 8.0),
                 JointLimits((-0.5,) * 3, (0.7,) * 3, 0.6, 3.0)]


def plan_window_spreads(forecaster, q: np.ndarray, steps: int) -> np.ndarray:
    """The largest-joint spread of plans made along ``q`` (rows: origins, columns: steps)."""
    return np.array([np.max(forecaster.plan_with_spread(q[:o], steps)[1], axis=1)
                     for o in range(10, len(q), 25)])


motion_fades = st.one_of(st.none(), st.builds(
    lambda after, extra_hold, extra_stop, factor, guard, coast, window, spread: Fade(
        after=after, hold_after=max(after + extra_hold, 1),
        stop_after=max(after + extra_hold, 1) + extra_stop, factor=factor,
        guard_acceleration=guard, coast=coast, guard_window=window, spread_limit=spread),
    after=st.integers(0, 40), extra_hold=st.integers(0, 30), extra_stop=st.integers(0, 20),
    factor=st.sampled_from([0.0, 0.5, 0.9]), guard=st.sampled_from([2.0, 20.0, 1e3]),
    coast=st.booleans(), window=st.booleans(),
    # the plans' widest spread: ~0.003 at the first step, 0.006 to 0.05 after 20 (median 0.013)
    spread=st.sampled_from([None, 0.003, 0.006, 0.013, 0.05])))


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), fade=motion_fades,
       limits=st.one_of(st.none(), st.sampled_from(MOTION_LIMITS)),
       stabilise=st.one_of(st.none(), st.just(Stabilise(0.9))),
       p_loss=st.sampled_from([0.05, 0.2, 0.4]), longest=st.sampled_from([3, 30, 90]),
       gap=st.integers(1, 4), head=st.integers(0, 8), lead=st.sampled_from([0, 0, 1, 4]))
def test_a_planning_forecaster_in_the_kernel_equals_the_stream(seed, fade, limits, stabilise,
                                                               p_loss, longest, gap, head,
                                                               lead):
    """MotionMatch's plans under random switches and delays, with a burst of ``head`` misses
    from slot 0 (fewer than R commands before it for ``head`` < 5: planned mid-burst)."""
    rng = np.random.default_rng(seed)
    delays = lossy_delays(rng, len(MOTION), PERIOD, p_loss, bursts=3, longest=longest, gap=gap)
    delays[:head] = np.inf
    policy = RecoveryPolicy(fade=fade, limits=limits, stabilise=stabilise)
    run_three(MOTION, delays, motion_match(lead=lead), PERIOD, policy)


@pytest.mark.parametrize("policy", [
    RecoveryPolicy(), RecoveryPolicy(limits=MOTION_LIMITS[0]),
    RecoveryPolicy(fade=Fade(after=300, hold_after=350, stop_after=400, factor=0.9,
                             guard_acceleration=1e3), limits=MOTION_LIMITS[1])],
    ids=["plain", "limits", "fade+tight-limits"])
def test_a_burst_longer_than_the_plan_is_planned_again(policy):
    """Without fade a plan is PLAN_STEPS (256) long: a 300-miss burst plans again from the
    window at its 257th miss; a burst from slot 0 plans once R slots have passed."""
    from foreco.recovery.stream import PLAN_STEPS

    q = np.vstack(_pick_and_place(12, seed=7)[9:])
    delays = np.zeros(len(q))
    delays[:3] = np.inf            # before R = 5 commands: hold, no plan
    delays[7:12] = np.inf          # a burst right after R: planned from the start pose rows
    delays[100:400] = np.inf
    forecaster = motion_match()
    stream = run_three(q, delays, forecaster, PERIOD, policy)
    assert stream.counters.longest_burst == 300
    assert np.all(stream.status[:3] == Status.HOLD)
    if policy.is_plain:   # the history is what was executed: the plans by hand
        replan = 100 + PLAN_STEPS
        first = forecaster._plan(stream.executed[95:100], PLAN_STEPS)[0]
        again = forecaster._plan(stream.executed[replan - 5:replan], PLAN_STEPS)[0]
        np.testing.assert_array_equal(stream.executed[100:replan], first)
        np.testing.assert_array_equal(stream.executed[replan:400], again[:400 - replan])
        assert not np.array_equal(again[0], first[-1])


def test_a_spread_limit_starts_fade_earlier_in_the_kernel():
    """MotionMatch's plan spread and VAR's chain spread move fade's start; the kernel moves it
    where the stream does (and the runs without the limit differ)."""
    forecaster = motion_match()
    widest = plan_window_spreads(forecaster, MOTION, 60)
    limit = float(np.median(widest[:, 20]))
    rng = np.random.default_rng(3)
    delays = lossy_delays(rng, len(MOTION), PERIOD, 0.1, bursts=4, longest=60, gap=3)
    for coast in (False, True):
        fade = Fade(after=45, hold_after=55, stop_after=60, factor=0.5, coast=coast,
                    guard_acceleration=1e3)
        for limits in (None, MOTION_LIMITS[0]):
            without = run_three(MOTION, delays, forecaster, PERIOD,
                                RecoveryPolicy(fade=fade, limits=limits))
            limited = run_three(MOTION, delays, forecaster, PERIOD, RecoveryPolicy(
                fade=dataclasses.replace(fade, spread_limit=limit), limits=limits))
            assert not np.array_equal(without.executed, limited.executed)
    # a burst from slot R = 5 exactly: its first miss plans (and reads the spread) at once
    early = np.zeros(len(MOTION))
    early[:2] = np.inf
    early[5:45] = np.inf
    fade = Fade(after=45, hold_after=55, stop_after=60, factor=0.0, guard_acceleration=1e3)
    without = run_three(MOTION, early, forecaster, PERIOD, RecoveryPolicy(fade=fade))
    limited = run_three(MOTION, early, forecaster, PERIOD, RecoveryPolicy(
        fade=dataclasses.replace(fade, spread_limit=float(np.min(widest)))))
    assert not np.array_equal(without.executed[5:45], limited.executed[5:45])
    var = model("var", 5)
    q = streams("inside", 400, 3)
    wide = np.max(var.chain_spread(60), axis=1)
    delays = lossy_delays(np.random.default_rng(5), len(q), PERIOD, 0.1, bursts=4, longest=60,
                          gap=3)
    fade = Fade(after=30, hold_after=50, stop_after=60, factor=0.8, coast=True)
    for limit in (float(wide[0]) * 0.5, float(wide[6]) * 0.999, float(wide[-1]) * 2.0):
        for limits in (None, JointLimits.from_robot("niryo_one", acceleration=5.0)):
            run_three(q, delays, var, PERIOD, RecoveryPolicy(
                fade=dataclasses.replace(fade, spread_limit=limit), limits=limits))
    # VAR's spread limit is the fade start at the depth where it is passed
    at_six = run_three(q, delays, var, PERIOD, RecoveryPolicy(
        fade=dataclasses.replace(fade, spread_limit=float(wide[6]) * 0.999)))
    after_six = run_three(q, delays, var, PERIOD, RecoveryPolicy(
        fade=dataclasses.replace(fade, after=6)))
    np.testing.assert_array_equal(at_six.executed, after_six.executed)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), fade=fades,
       limits=st.one_of(st.none(), st.just(JointLimits.from_robot("niryo_one",
                                                                    acceleration=5.0))),
       lags=st.integers(1, 8), quantile=st.sampled_from([0, 3, 10, 40]),
       longest=st.sampled_from([3, 15, 70]))
def test_a_var_spread_limit_in_the_kernel_equals_the_stream(seed, fade, limits, lags,
                                                            quantile, longest):
    var, fade = var_with_spread_limit(lags, fade, quantile)
    rng = np.random.default_rng(seed)
    q = streams("beyond", 300, seed % 5)
    delays = lossy_delays(rng, len(q), PERIOD, 0.2, bursts=3, longest=longest, gap=2)
    run_three(q, delays, var, PERIOD, RecoveryPolicy(fade=fade, limits=limits))


def var_with_spread_limit(lags: int, fade: Fade | None, quantile: int):
    """VAR(lags) and ``fade`` (default Fade()) with a spread limit just below the chain's
    spread at depth ``quantile`` (capped at the horizon): fade starts there."""
    fade = fade or Fade()
    var = model("var", lags)
    wide = np.max(var.chain_spread(fade.stop_after), axis=1)
    limit = float(wide[min(quantile, len(wide) - 1)]) * 0.999
    return var, dataclasses.replace(fade, spread_limit=limit)


def test_calibrated_motion_match_policies_run_in_the_kernel():
    from foreco.data import Trajectory
    from foreco.recovery.calibrate import calibrate

    forecaster = motion_match()
    validation = [Trajectory(s, PERIOD) for s in _pick_and_place(12, seed=8)[8:]]
    free = JointLimits((-10.0,) * 3, (10.0,) * 3, (5.0,) * 3, (50.0,) * 3)
    policies = [calibrate(forecaster, validation, limits=None, robot=free, horizon_s=1.0),
                calibrate(forecaster, validation, limits=MOTION_LIMITS[0], horizon_s=1.0)]
    widest = plan_window_spreads(forecaster, MOTION, policies[0].fade.stop_after)
    policies.append(dataclasses.replace(policies[1], fade=dataclasses.replace(
        policies[1].fade, spread_limit=float(np.median(widest[:, 10])))))
    rng = np.random.default_rng(9)
    for policy in policies:
        assert policy.label() == "auto" and kernel_refusal(forecaster, policy) is None
        for p_loss, longest in ((0.2, 70), (0.6, 10)):
            run_three(MOTION, lossy_delays(rng, len(MOTION), PERIOD, p_loss, 4, longest, 2),
                      forecaster, PERIOD, policy)


@needs_numba
def test_auto_runs_the_kernel_for_a_planning_forecaster(spy):
    forecaster = motion_match()
    delays = np.where(np.arange(len(MOTION)) % 40 < 12, np.inf, 0.0)
    policy = RecoveryPolicy(fade=Fade(after=8, spread_limit=0.01), limits=MOTION_LIMITS[0])
    auto = simulate_detailed(MOTION, delays, forecaster, PERIOD, policy=policy, period_s=PERIOD)
    assert len(spy) == 1
    # the paper's rule, without a period (the kernel does not read it then)
    plain = simulate_detailed(MOTION, delays, forecaster, PERIOD)
    assert len(spy) == 2
    python = simulate_detailed(MOTION, delays, forecaster, PERIOD, policy=policy,
                               period_s=PERIOD, engine="python")
    assert len(spy) == 2
    assert np.array_equal(auto.executed, python.executed) and auto.counters == python.counters
    plain_stream = simulate_detailed(MOTION, delays, forecaster, PERIOD, engine="python")
    assert np.array_equal(plain.executed, plain_stream.executed)
    # the scipy query engine plans in Python: auto takes the stream
    scipy = simulate_detailed(MOTION, delays, motion_match("scipy"), PERIOD, policy=policy,
                              period_s=PERIOD)
    assert len(spy) == 2 and scipy.counters.forecast > 0


def test_a_motion_match_without_a_compiled_plan_is_refused_with_its_reason():
    policy = RecoveryPolicy(fade=Fade())
    reason = kernel_refusal(motion_match("scipy"), policy)
    assert reason is not None and "plans each burst in Python" in reason and "scipy" in reason
    with pytest.raises(ConfigError, match="scipy"):
        policy_recovery(MOTION, np.zeros(len(MOTION), bool), MOTION[0], motion_match("scipy"),
                        policy, PERIOD)
    if HAVE_NUMBA:
        assert kernel_refusal(motion_match(), policy) is None
        with pytest.raises(ConfigError, match="'engine' is 'numba'.*scipy"):
            simulate_detailed(MOTION, np.zeros(len(MOTION)), motion_match("scipy"), PERIOD,
                              policy=policy, period_s=PERIOD, engine="numba")


def test_the_fast_tick_takes_what_the_kernel_takes_for_plans_and_spread_limits():
    """The agent's one-slot step (fast_tick) plans and reads the spread as this kernel does
    (tests/recovery/test_fast_tick.py compares it with the stream); a plan made in Python
    stays on the stream."""
    from foreco.recovery import RecoveryCore
    from foreco.recovery.fast_tick import fast_refusal

    policy = RecoveryPolicy(fade=Fade(spread_limit=0.01))
    for forecaster in (motion_match(), model("var", 3)):
        assert fast_refusal(forecaster, policy) == kernel_refusal(forecaster, policy)
    assert "scipy" in fast_refusal(motion_match("scipy"), policy)
    core = RecoveryCore(motion_match(), PERIOD, initial=MOTION[0], policy=policy)
    assert core.engine == ("numba" if HAVE_NUMBA else "stream")


@pytest.mark.parametrize("search", ["scan", "tree"])
def test_the_kernel_plans_with_either_compiled_search(search):
    """The compiled search scans every key for a small index and walks the tree for a large
    one (``brute_force_entries``): the kernel passes either to the plan, as the stream does."""
    from foreco.forecast import MotionMatch

    forecaster = MotionMatch(k=8, lead=2).fit(_pick_and_place(8, seed=6))
    if search == "tree":
        forecaster.brute_force_entries = 0
    assert (forecaster._plan_arrays()[5].shape[0] > 0) == (search == "scan")
    rng = np.random.default_rng(3)
    delays = lossy_delays(rng, len(MOTION), PERIOD, 0.2, bursts=3, longest=40, gap=2)
    fade = Fade(after=30, hold_after=40, stop_after=60, factor=0.9, coast=True,
                guard_acceleration=20.0, spread_limit=0.013)
    run_three(MOTION, delays, forecaster, PERIOD,
              RecoveryPolicy(fade=fade, limits=MOTION_LIMITS[0]))
