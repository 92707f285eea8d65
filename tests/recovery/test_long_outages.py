"""Long outages: plans, the forecast spread, fade.spread_limit and the calibration among models."""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest

from foreco.data import Trajectory
from foreco.errors import ConfigError
from foreco.forecast import VAR, Hold, MotionMatch
from foreco.recovery import Fade, RecoveryCore, RecoveryPolicy, Status, simulate_detailed
from foreco.recovery.calibrate import calibrate, calibrate_among

from ..conftest import smooth_stream
from ..forecast.test_motion_match import pick_and_place

PERIOD = 0.02


@pytest.fixture(scope="module")
def var():
    return VAR(lags=5).fit(smooth_stream(3000, seed=1))


@pytest.mark.parametrize("bad", [0, -0.1, float("inf"), float("nan"), True, "x"])
def test_spread_limit_must_be_a_positive_number(bad):
    with pytest.raises(ConfigError, match="fade.spread_limit"):
        Fade(spread_limit=bad)


def test_plan_of_a_chaining_model_is_its_chain_with_the_chain_spread(var):
    history = smooth_stream(200, seed=2)
    plan, spread = var.plan_with_spread(history, 12)
    np.testing.assert_array_equal(plan, var.predict(history, 12))
    np.testing.assert_array_equal(spread, var.chain_spread(12))
    assert Hold().fit(history).plan_with_spread(history, 3)[1] is None


def test_a_var_spread_limit_is_an_earlier_fade_start(var):
    """VAR's spread grows with the depth alone, so a spread limit starts fade at the depth
    where it passes the limit: the same bits as that ``after``."""
    q = smooth_stream(600, seed=3)
    delays = np.zeros(len(q))
    delays[200:260] = np.inf
    spread = np.max(var.chain_spread(50), axis=1)
    limit = float(spread[6]) * 0.999           # passed at the 7th miss: fade after 6
    fade = Fade(after=20, factor=0.8, hold_after=40, stop_after=50, coast=True)
    limited = simulate_detailed(q, delays, var, 0.0, period_s=PERIOD,
                                policy=RecoveryPolicy(fade=dataclasses.replace(
                                    fade, spread_limit=limit)))
    earlier = simulate_detailed(q, delays, var, 0.0, period_s=PERIOD,
                                policy=RecoveryPolicy(fade=dataclasses.replace(fade, after=6)))
    plain = simulate_detailed(q, delays, var, 0.0, period_s=PERIOD,
                              policy=RecoveryPolicy(fade=fade))
    np.testing.assert_array_equal(limited.executed, earlier.executed)
    assert not np.array_equal(limited.executed, plain.executed)


def test_a_motion_match_spread_limit_fades_the_uncertain_bursts_only():
    segments = pick_and_place(7, seed=6)
    model = MotionMatch(k=8, lead=0).fit(segments[:6])
    q = segments[6]
    _, spread = model.plan_with_spread(q[:100], 50)
    widest = np.max(spread, axis=1)
    limit = float(np.median(widest))
    first_wide = int(np.argmax(widest > limit))
    fade = Fade(after=50, factor=0.0, hold_after=50, stop_after=50, coast=True,
                spread_limit=limit, guard_acceleration=1e6)    # the guard out of the way
    delays = np.zeros(len(q))
    delays[100:150] = np.inf
    result = simulate_detailed(q, delays, model, 0.0, period_s=PERIOD,
                               policy=RecoveryPolicy(fade=fade))
    plan = model.plan(q[:100], 50)
    # the plan up to the first wide miss, then (factor 0) the arm stops where it is
    np.testing.assert_array_equal(result.executed[100:100 + first_wide], plan[:first_wide])
    held = result.executed[100 + first_wide - 1]
    np.testing.assert_array_equal(result.executed[100 + first_wide:150],
                                  np.repeat(held[None], 50 - first_wide, axis=0))


@pytest.mark.parametrize("engine", ["stream"] + (["numba"] if importlib.util.find_spec("numba")
                                                 else []))
def test_core_reports_the_var_chain_spread_on_forecast_slots(var, engine):
    q = smooth_stream(300, seed=4)
    core = RecoveryCore(var, PERIOD, initial=q[0], engine=engine,
                        policy=RecoveryPolicy(fade=Fade(after=10, coast=True)))
    table = var.chain_spread(50)
    for i in range(len(q)):
        if not 100 <= i < 130:
            core.on_command(i, q[i], i * PERIOD)
        _, status = core.tick(i)
        spread = core.forecast_spread
        if i < 100 or i >= 130:
            assert status is Status.ON_TIME and spread is None
        elif i < 110:                                   # the chain's slots
            np.testing.assert_array_equal(spread, table[i - 100])
        else:                                           # coasting: no forecast to report
            assert spread is None


@pytest.fixture(scope="module")
def repeated():
    segments = [Trajectory(s, PERIOD) for s in pick_and_place(12, seed=8)]
    return segments[:8], segments[8:]


def test_motion_match_calibration_is_nowhere_above_hold_and_plans_long(repeated):
    train, validation = repeated
    model = MotionMatch(k=8, lead=0).fit(train)
    policy = calibrate(model, validation, limits=None, robot=_free_robot(3), horizon_s=2.0)
    c = policy.calibration
    chosen, hold = np.asarray(c.chosen), np.asarray(c.hold)
    assert len(chosen) == policy.fade.stop_after == 100
    assert np.all(chosen <= hold * (1 + 1e-12))
    assert "plan for" in c.note and c.score == pytest.approx(
        np.mean(chosen / hold), rel=1e-9)
    # the repeated motion is predictable far ahead: the plan runs for many misses
    assert policy.fade.after >= 20 and c.score < 0.5, c.note


def test_calibrate_among_keeps_the_lowest_score(repeated):
    train, validation = repeated
    models = {"hold": Hold().fit(train), "var": VAR(lags=5).fit(train),
              "motionmatch": MotionMatch(k=8, lead=0).fit(train)}
    options = dict(limits=None, robot=_free_robot(3), horizon_s=1.0)
    scores = {name: calibrate(m, validation, **options).calibration.score
              for name, m in models.items()}
    name, policy = calibrate_among(models, validation, **options)
    # measured: hold (coasting only) 0.38, var 0.35, motionmatch 0.014
    assert name == min(scores, key=scores.get) == "motionmatch"
    assert policy.calibration.score == scores[name] < 0.5 * scores["var"]
    with pytest.raises(ConfigError, match="forecasters"):
        calibrate_among({}, validation)


def _free_robot(d: int):
    from foreco.recovery.policy import JointLimits

    return JointLimits((-10.0,) * d, (10.0,) * d, (5.0,) * d, (50.0,) * d)


def _drifting(n: int, seed: int) -> list[Trajectory]:
    """The repeated motion, its reach growing 12 % a segment (an operator who drifts)."""
    out = []
    for k, s in enumerate(pick_and_place(n, seed=seed)):
        out.append(Trajectory(s * (1.0 + 0.12 * k), PERIOD))
    return out


def test_grow_plans_each_validation_segment_with_the_earlier_ones_indexed():
    from foreco.recovery.calibrate import _Growth, _owned_windows

    segments = _drifting(9, seed=21)
    train, validation = segments[:5], segments[5:]
    model = MotionMatch(k=6, lead=0).fit(train)
    past, _, owner = _owned_windows(validation, model.lags, 30, 200)
    models = _Growth(validation, owner).models(model)
    for i in (0, 2, 3):
        window = past[np.flatnonzero(owner == i)[0]][-model.lags:]
        by_hand = MotionMatch(k=6, lead=0).fit(train)
        for earlier in validation[:i]:
            by_hand.extend(earlier.q)
        got = models[int(np.flatnonzero(owner == i)[0])]
        assert len(got.indexed_segments()) == 5 + i
        np.testing.assert_array_equal(got._plan(window, 30)[0], by_hand._plan(window, 30)[0])
    assert len(model.indexed_segments()) == 5          # the caller's model is not touched


def test_grow_calibration_sees_the_grown_index_and_scores_better_on_a_drift():
    segments = _drifting(10, seed=22)
    train, validation = segments[:5], segments[5:]
    options = dict(limits=None, robot=_free_robot(3), horizon_s=1.0)
    fixed = calibrate(MotionMatch(k=6, lead=0).fit(train), validation, **options)
    grown = calibrate(MotionMatch(k=6, lead=0).fit(train), validation, grow=True, **options)
    assert "index grown segment by segment" in grown.calibration.note
    assert "grown" not in fixed.calibration.note
    assert grown.calibration.score < 0.8 * fixed.calibration.score, (
        grown.calibration.note, fixed.calibration.note)
    with pytest.raises(ConfigError, match="'grow' is True but VAR has no growing index"):
        calibrate(VAR(lags=5).fit(train), validation, grow=True, **options)


def test_the_stream_makes_a_long_plan_a_part_at_a_time():
    from foreco.recovery.stream import PLAN_PARTS

    segments = pick_and_place(7, seed=23)
    model = MotionMatch(k=8, lead=2).fit(segments[:6])
    made = []
    original = model._plan_part
    model._plan_part = lambda window, start, count: (made.append((start, count)),
                                                     original(window, start, count))[1]
    q = segments[6]
    delays = np.zeros(len(q))
    delays[100:190] = np.inf
    fade = Fade(after=150, hold_after=160, stop_after=200, factor=0.5, coast=True,
                guard_acceleration=1e6)
    result = simulate_detailed(q, delays, model, 0.0, period_s=PERIOD, engine="python",
                               policy=RecoveryPolicy(fade=fade))
    # 90 misses of a 200-row plan: parts of 8, 16, 32, 32, 32 rows as the burst reaches them
    # (rows 0 .. 119 made, not 200)
    assert made == [(0, PLAN_PARTS[0]), (8, 16), (24, 32), (56, 32), (88, 32)]
    model._plan_part = original
    np.testing.assert_array_equal(result.executed[100:190], model.plan(q[:100], 200)[:90])


def _core_run(model, q, policy, missed, prepare: bool, late: dict | None = None,
              engine: str = "auto"):
    """A RecoveryCore fed ``q`` on time except ``missed``, calling ``prepare()`` between
    ticks as the agent does; ``late``: slot -> arrival time of a command that comes late.
    Returns the executed commands and the prepare() results."""
    core = RecoveryCore(model, PERIOD, PERIOD, initial=q[0], policy=policy, engine=engine)
    executed, prepared = [], []
    for slot in range(len(q)):
        if not missed[slot]:
            core.on_command(slot, q[slot], slot * PERIOD + 0.5 * PERIOD)
        for seq, when in (late or {}).items():
            if slot * PERIOD < when <= (slot + 1) * PERIOD:
                core.on_command(seq, q[seq], when)
        executed.append(core.tick(slot)[0])
        if prepare:
            prepared.append((core.prepare(), core.prepare()))
    return np.array(executed), prepared


def test_a_plan_prepared_between_ticks_is_the_one_the_first_miss_executes():
    segments = pick_and_place(7, seed=24)
    model = MotionMatch(k=8, lead=2).fit(segments[:6])
    q = segments[6][:200]
    missed = np.zeros(len(q), dtype=bool)
    missed[120:160] = True
    fade = Fade(after=30, hold_after=35, stop_after=50, factor=0.8, coast=True,
                guard_acceleration=1e6, spread_limit=0.02)
    policy = RecoveryPolicy(fade=fade)
    plain, _ = _core_run(model, q, policy, missed, prepare=False)
    made = []
    original = model._plan_part
    model._plan_part = lambda w, start, count: (made.append(start), original(w, start, count))[1]
    try:   # the stream's plan parts (the fast tick's: tests/recovery/test_fast_tick.py)
        ahead, prepared = _core_run(model, q, policy, missed, prepare=True, engine="stream")
    finally:
        model._plan_part = original
    np.testing.assert_array_equal(ahead, plain)          # the same commands, bit for bit
    # once per on-time slot from R on (a second call does nothing), none inside the burst
    assert [p for p, _ in prepared[:5]] == [False] * 4 + [True]
    assert all(p for p, _ in prepared[4:120]) and not any(again for _, again in prepared)
    assert not any(p for p, _ in prepared[120:159])
    # the first miss made no plan rows of its own: only the prepared ones (116 slots x the
    # first part, starting at row 0) and the burst's later parts
    assert made.count(0) == len(range(4, 120)) + sum(p for p, _ in prepared[160:])


def test_a_prepared_plan_is_not_used_when_a_late_command_changed_the_window():
    segments = pick_and_place(7, seed=25)
    # lead: its VAR reads every row of the window (the matches' key only the first and last)
    model = MotionMatch(k=8, lead=3).fit(segments[:6])
    q = segments[6][:160]
    missed = np.zeros(len(q), dtype=bool)
    missed[98] = True                      # lost, then arrives late (resync rewrites it)...
    missed[100:130] = True                 # ...after the plan for slot 100 was prepared
    late = {98: 100.5 * PERIOD}   # after slot 99 ticked (and the plan was prepared)
    policy = RecoveryPolicy(resync=True)
    plain, _ = _core_run(model, q, policy, missed, prepare=False, late=late)
    ahead, _ = _core_run(model, q, policy, missed, prepare=True, late=late)
    np.testing.assert_array_equal(ahead, plain)
