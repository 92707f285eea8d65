"""The zero-loss invariant: on a perfect link every policy executes exactly the commands sent.

Every switch combination :func:`parse_variant` accepts, in the step-wise core and in the batch
form (the compiled kernel for the plain rule), on synthetic streams that respect the limits and
on ones that break them (the limits would clamp the operator's own motion: they must not), and
on the real Piper recording when it is present.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from foreco.forecast import VAR, Hold
from foreco.recovery import JointLimits, Status, parse_variant, simulate_detailed
from foreco.recovery.policy import _SWITCHES

from ..conftest import smooth_stream
from .test_policy import PERIOD, Quadratic, run_stepwise

#: every label parse_variant accepts for one model: each subset of the switches
SWITCH_SETS = [combo for r in range(len(_SWITCHES) + 1)
               for combo in itertools.combinations(_SWITCHES, r)]
PIPER = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real" / \
    "piper-leader-follower" / "dataset"


def variants(model: str, limits: JointLimits) -> dict[str, object]:
    """Every distinct policy of ``model`` (rejoin brings limits, so some labels coincide)."""
    out = {}
    for combo in SWITCH_SETS:
        label = "+".join((model, *combo))
        _, policy = parse_variant(label, limits=limits)
        out.setdefault(policy.label(), policy)
    return out


def on_time_delays(rng: np.random.Generator, n: int, deadline: float) -> np.ndarray:
    """A perfect link: every command arrives within its deadline (a tenth of them with no
    delay). Not exactly at it: the step-wise harness rebuilds the arrival time as
    ``seq * period + delay`` and the core subtracts ``seq * period`` again, which can round
    past the deadline (the batch form compares the delay itself)."""
    delays = rng.uniform(0.0, 0.999 * deadline, size=n)
    delays[rng.random(n) < 0.1] = 0.0
    return delays


def check_exact(q, delays, model, policy, deadline=PERIOD, period=PERIOD, stepwise=True):
    """Both forms execute ``q`` exactly, every slot ON_TIME; returns the batch counters."""
    batch = simulate_detailed(q, delays, model, deadline, policy=policy, period_s=period)
    np.testing.assert_array_equal(batch.executed, q)
    assert np.all(batch.status == Status.ON_TIME)
    if stepwise:
        executed, status, core = run_stepwise(q, delays, model, deadline, policy, period)
        np.testing.assert_array_equal(executed, q)
        assert np.all(status == Status.ON_TIME)
        c = core.counters
        if batch.counters is not None:
            assert (c.beyond_limits, c.limited, c.on_time) == (
                batch.counters.beyond_limits, batch.counters.limited, batch.counters.on_time)
        return c
    return batch.counters


def test_every_label_is_covered():
    policies = variants("var", JointLimits.from_robot())
    assert len(SWITCH_SETS) == 2 ** len(_SWITCHES) and len(policies) == 48  # rejoin implies limits
    assert "plain" in policies and "fade+limits+resync+rejoin+piggyback" in policies


@pytest.fixture(scope="module")
def models():
    train = smooth_stream(2000, seed=21) * 0.3
    return {"var": VAR(lags=5).fit(train), "hold": Hold().fit(train),
            "quadratic": Quadratic().fit(train)}


@pytest.mark.parametrize("model", ["var", "hold", "quadratic"])
def test_synthetic_stream_inside_the_limits(models, model):
    rng = np.random.default_rng(1)
    q = smooth_stream(400, seed=3) * 0.3   # inside the Niryo One's limits, from rest at q[0]
    limits = JointLimits.from_robot("niryo_one", acceleration=40.0)
    for label, policy in variants(model, limits).items():
        c = check_exact(q, on_time_delays(rng, len(q), PERIOD), models[model], policy)
        assert c.beyond_limits == 0 and c.limited == 0, label


@pytest.mark.parametrize("model", ["var", "quadratic"])
def test_synthetic_stream_that_breaks_the_limits_is_executed_as_sent_and_reported(models, model):
    """The operator outruns the limits (4x the motion: position, 1 rad/s and 5 rad/s^2) and
    leaves joint 2's position range: nothing is clamped, and the limits variants say how often
    they would have clamped."""
    from foreco.experiments.variants import limit_violations

    rng = np.random.default_rng(2)
    q = smooth_stream(400, seed=4) * 4.0
    q[150:170, 1] = 1.5                     # above joint_2's upper limit 0.628 rad
    limits = JointLimits.from_robot("niryo_one", acceleration=5.0)
    own = limit_violations(q, q[0], limits, PERIOD)
    assert own > 100                        # the operator's own stream breaks the limits
    for label, policy in variants(model, limits).items():
        c = check_exact(q, on_time_delays(rng, len(q), PERIOD), models[model], policy)
        if policy.limits is None:
            assert c.beyond_limits == 0, label
        else:
            assert c.beyond_limits >= own and c.limited == 0, label


def test_compiled_and_python_engines_on_a_perfect_link(models):
    q = smooth_stream(500, seed=5)
    at_deadline = np.full(len(q), PERIOD)  # the deadline is inclusive
    for engine in ("auto", "numba", "python"):
        for delays in (np.zeros(len(q)), at_deadline):
            result = simulate_detailed(q, delays, models["var"], PERIOD, engine=engine)
            np.testing.assert_array_equal(result.executed, q)


def test_a_recorded_command_outside_the_position_limits_is_not_clamped(models):
    """The operator's data is the truth: a command beyond the URDF position limits that
    arrived on time after on-time commands runs as sent, and is reported."""
    q = smooth_stream(200, seed=6) * 0.1
    q[100:104, 2] = 1.2                      # joint_3's upper limit is 0.994838 rad
    q[102, 2] = 1.25
    limits = JointLimits.from_robot("niryo_one", acceleration=1e4, velocity=1e3)
    _, policy = parse_variant("var+limits", limits=limits)
    c = check_exact(q, np.zeros(len(q)), models["var"], policy)
    assert c.beyond_limits == 4 and c.limited == 0


# -- the real Piper recording -------------------------------------------------------------------
@pytest.fixture(scope="module")
def piper_recording():
    if not (PIPER / "meta" / "info.json").is_file():
        pytest.skip(f"the Piper recording is not at {PIPER} (a shared data set, not in the repo)")
    from foreco.data.lerobot import load_lerobot
    from foreco.robot import load_robot

    robot = load_robot("piper")
    return robot, robot.map_recording(load_lerobot(PIPER))


@pytest.mark.parametrize("limits_kind", ["data", "tight"])
def test_real_piper_recording_every_variant(piper_recording, limits_kind):
    """All 55 episodes, each its own stream, every policy variant, both forms. With limits from
    the data nothing is beyond them; with limits far below the operator (0.5 rad/s, 1 rad/s^2;
    every fifth episode, to keep the suite short) the limits variants would clamp hundreds of
    slots, and still execute every command as sent."""
    robot, segments = piper_recording
    period = segments[0].period_s
    if limits_kind == "data":
        limits = JointLimits.for_data(robot, segments)
    else:
        limits = JointLimits.for_data(robot, segments)
        limits = JointLimits(limits.lower, limits.upper, 0.5, 1.0)
    model = VAR(lags=5).fit(segments[0].q)
    rng = np.random.default_rng(7)
    stepwise = {0, 17, 54}                   # the step-wise core on three episodes (time)
    if limits_kind == "tight":
        segments = segments[::5]
        stepwise = {0, 5}
    for label, policy in variants("var", limits).items():
        beyond = 0
        for k, segment in enumerate(segments):
            q = np.asarray(segment.q)
            c = check_exact(q, on_time_delays(rng, len(q), period), model, policy,
                            deadline=period, period=period, stepwise=k in stepwise)
            beyond += 0 if c is None else c.beyond_limits
        if policy.limits is not None and limits_kind == "tight":
            assert beyond > 100, label
        else:
            assert beyond == 0, label
