"""Limits from the data: the operator's envelope, JointLimits.for_data, the discrete brake, and
the variants built on them."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.data import Trajectory
from foreco.errors import ConfigError
from foreco.forecast import Hold
from foreco.recovery import JointLimits, RecoveryPolicy, parse_variant, policy_from_mapping
from foreco.recovery.envelope import operator_envelope
from foreco.recovery.limits import LimitClamp, brake_speed
from foreco.robot import load_robot

from ..conftest import smooth_stream

PERIOD = 0.02


def test_envelope_is_measured_inside_each_segment_only():
    a = np.zeros((50, 2))
    a[:, 0] = np.arange(50) * 0.001           # 0.05 rad/s, no acceleration
    b = np.full((40, 2), 3.0)                 # far away: the join is a 3 rad jump
    env = operator_envelope([Trajectory(a, PERIOD), Trajectory(b, PERIOD)])
    np.testing.assert_allclose(env.velocity_max, [0.05, 0.0], atol=1e-12)
    np.testing.assert_allclose(env.acceleration_max, [0.0, 0.0], atol=1e-9)
    assert (env.lower, env.upper) == ((0.0, 0.0), (3.0, 3.0))
    assert env.samples == 90 and env.segments == 2
    joined = operator_envelope(np.vstack([a, b]), period_s=PERIOD)  # one segment: the jump counts
    assert joined.velocity_max[1] == pytest.approx(150.0)


def test_envelope_uses_each_segments_own_period_and_reports_p99():
    q = np.zeros((101, 1))
    q[:, 0] = np.linspace(0, 1, 101)          # 0.01 rad per command
    slow, fast = Trajectory(q, 0.1), Trajectory(q, 0.01)
    assert operator_envelope([slow]).velocity_max[0] == pytest.approx(0.1)
    assert operator_envelope([slow, fast]).velocity_max[0] == pytest.approx(1.0)
    assert operator_envelope([slow]).velocity_p99[0] == pytest.approx(0.1)
    with pytest.raises(ConfigError, match="'period_s' is needed"):
        operator_envelope(q)


def test_for_data_never_falls_below_the_recording(niryo_stream):
    q, limits = niryo_stream
    env = operator_envelope(q, period_s=PERIOD)
    lower, upper, velocity, acceleration = limits.arrays()
    assert np.all(lower <= env.lower) and np.all(upper >= env.upper)
    assert np.all(velocity >= 1.25 * np.array(env.velocity_max) - 1e-12)
    np.testing.assert_allclose(acceleration, 1.25 * np.array(env.acceleration_max))
    # what the URDF allows and the data does not exceed stays the URDF's
    urdf = JointLimits.from_robot("niryo_one", acceleration=1.0)
    inside = (np.array(env.lower) >= urdf.lower)
    np.testing.assert_array_equal(lower[inside], np.array(urdf.lower)[inside])
    np.testing.assert_array_equal(velocity, np.maximum(1.0, 1.25 * np.array(env.velocity_max)))


@pytest.fixture
def niryo_stream():
    q = smooth_stream(800, seed=3) * 0.4
    q[:, 1] += 0.4                            # joint_2 goes above its 0.628 rad upper limit
    return q, JointLimits.for_data("niryo_one", q, period_s=PERIOD)


def test_for_data_widens_a_position_limit_by_the_margin_times_the_excess(niryo_stream):
    q, limits = niryo_stream
    urdf_upper = load_robot("niryo_one").upper[1]
    excess = q[:, 1].max() - urdf_upper
    assert excess > 0
    assert limits.upper[1] == pytest.approx(urdf_upper + 1.25 * excess)
    tight = JointLimits.for_data("niryo_one", q, margin=1.0, period_s=PERIOD)
    assert tight.upper[1] == pytest.approx(q[:, 1].max())


def test_the_clamp_allows_every_command_of_the_data_the_limits_came_from(niryo_stream):
    q, limits = niryo_stream
    clamp = LimitClamp(limits, PERIOD)
    padded = np.vstack([q[:1], q[:1], q])
    assert np.all(clamp.allows(q[2:], padded[3:-1], padded[2:-2]))


def test_for_data_from_limits_a_continuous_joint_and_a_still_one(two_link_urdf):
    q = np.zeros((30, 2))
    q[:, 1] = np.linspace(-4.0, 6.0, 30)      # "elbow" is continuous: no position limits
    robot = load_robot(two_link_urdf)
    limits = JointLimits.for_data(robot, q, period_s=PERIOD)
    assert limits.lower[0] == -1.5 and limits.upper[0] == 1.5
    assert (limits.lower[1], limits.upper[1]) == pytest.approx((-5.25, 7.25))
    assert limits.acceleration[0] == 1e-6 and limits.velocity[0] == 2.0  # still: URDF, floor
    base = JointLimits((-1.0, -1.0), (1.0, 1.0), 10.0, 50.0)
    widened = JointLimits.for_data(base, q, period_s=PERIOD)
    assert widened.acceleration == (50.0, 50.0)
    assert widened.velocity[0] == 10.0 and widened.velocity[1] == pytest.approx(1.25 * 10 / 29 / PERIOD)
    assert widened.upper[1] == pytest.approx(1.0 + 1.25 * 5.0)
    with pytest.raises(ConfigError, match="'margin' must be a finite number >= 1"):
        JointLimits.for_data(base, q, margin=0.9, period_s=PERIOD)
    with pytest.raises(ConfigError, match="'segments' have 3 joints, the limits 2"):
        JointLimits.for_data(base, np.zeros((5, 3)), period_s=PERIOD)


@pytest.fixture
def two_link_urdf(tmp_path):
    from ..robot.conftest import TWO_LINK_URDF

    path = tmp_path / "two_link.urdf"
    path.write_text(TWO_LINK_URDF, encoding="utf-8")
    return path


def test_for_data_refuses_a_recording_that_was_not_mapped():
    piper = load_robot("piper")
    raw = Trajectory(np.zeros((10, 6)), 1 / 15, tuple(f"joint_{k}.pos" for k in range(1, 7)))
    with pytest.raises(ConfigError, match=r"apply the robot's joint map first "
                                          r"\(robot.map_recording\(segments\)\)"):
        JointLimits.for_data(piper, [raw])
    assert JointLimits.for_data(piper, piper.map_recording([raw])).n_joints == 6


def test_from_robot_names_joints_without_limits(two_link_urdf):
    with pytest.raises(ConfigError, match=r"joints \['joint1'\] have no velocity limit in the URDF"):
        JointLimits.from_robot("piper")
    assert JointLimits.from_robot("piper", velocity=2.0).velocity == (2.0,) * 6
    with pytest.raises(ConfigError, match=r"joints \['elbow'\] have no position limits"):
        JointLimits.from_robot(two_link_urdf)


def test_limits_round_trip_through_policy_config(niryo_stream):
    _, limits = niryo_stream
    assert policy_from_mapping({"limits": limits.to_mapping()}).limits == limits
    assert policy_from_mapping({"limits": limits}).limits is limits
    # a base from the data, with options that replace parts of it
    policy = policy_from_mapping({"limits": {"acceleration": 7.0}}, limits=limits)
    assert policy.limits.acceleration == (7.0,) * 6 and policy.limits.lower == limits.lower
    assert policy_from_mapping({"limits": True}, limits=limits).limits is limits
    _, with_rejoin = parse_variant("var+rejoin", limits=limits)
    assert with_rejoin.limits is limits
    with pytest.raises(ConfigError, match="needs 'velocity' and 'acceleration'"):
        policy_from_mapping({"limits": {"lower": [0] * 6, "upper": [1] * 6}})


def test_brake_speed_is_the_exact_discrete_stopping_bound():
    rng = np.random.default_rng(0)

    def distance_to_stop(v, a, period):     # slot by slot, shedding a * T per slot
        total, w = 0.0, v
        while w > 0:
            w -= a * period
            total += max(w, 0.0) * period
        return total

    for _ in range(300):
        a, period = rng.uniform(0.1, 50.0), rng.choice([0.02, 1 / 15, 0.15])
        room = rng.uniform(0.0, 3.0) * rng.choice([1.0, 1e-3])
        v = float(brake_speed(np.array(room), np.array(a * period ** 2), period))
        assert v * period + distance_to_stop(v, a, period) <= room * (1 + 1e-9) + 1e-15
        faster = v * (1 + 1e-6) + 1e-12
        assert faster * period + distance_to_stop(faster, a, period) > room
    # reaching the limit at a speed that can be shed in one slot is allowed (a hard stop):
    # 0.1 rad/s = a T, where the continuous v T + v^2 / (2 a) <= room allows only 0.073
    u = 5.0 * PERIOD ** 2
    assert brake_speed(np.array(u), np.array(u), PERIOD) == pytest.approx(0.1)


def test_a_forecast_still_stops_at_the_position_limit():
    limits = JointLimits((-1.0,), (1.0,), 2.0, 5.0)
    clamp = LimitClamp(limits, PERIOD)
    x = [np.array([0.0]), np.array([0.0])]
    for _ in range(300):
        x.append(clamp(x[-1] + 1.0, x[-1], x[-2]))
    path = np.array(x)[:, 0]
    assert path.max() <= 1.0 and path[-1] == pytest.approx(1.0)
    assert np.all(np.abs(np.diff(path, 2)) <= 5.0 * PERIOD ** 2 + 1e-12)


# -- experiments.variants on these limits ------------------------------------------------------
def test_build_variants_takes_a_robot_a_urdf_path_and_data_limits(tmp_path, niryo_stream):
    from importlib import resources

    from foreco.experiments.variants import build_variants, variant_limits

    q, limits = niryo_stream
    fit = lambda name: Hold().fit(q)  # noqa: E731
    labels = ("hold", "hold+limits", "hold+fade+rejoin")
    old = build_variants(labels, fit)                       # the existing call: URDF + 5 rad/s^2
    assert old["hold+limits"].policy.limits == JointLimits.from_robot("niryo_one")
    segments = [Trajectory(q, PERIOD)]
    data = build_variants(labels, fit, "niryo_one", data=segments, margin=1.25)
    assert data["hold+limits"].policy.limits == limits     # the fixture's: the same data
    assert data["hold+fade+rejoin"].policy.limits == data["hold+limits"].policy.limits
    assert data["hold"].policy == RecoveryPolicy()
    path = tmp_path / "piper.urdf"
    path.write_text(resources.files("foreco.robot").joinpath("models", "piper.urdf")
                    .read_text("utf-8"), encoding="utf-8")
    piper = load_robot("piper")
    mapped = piper.map_recording(Trajectory(np.tile(np.linspace(-50, 50, 40)[:, None], (1, 6))
                                            * np.pi / 180, 1 / 15,
                                            tuple(f"joint_{k}.pos" for k in range(1, 7))))
    with pytest.warns(UserWarning):
        by_path = build_variants(("hold+limits",), fit, path, data=mapped)
    by_robot = build_variants(("hold+limits",), fit, piper, data=mapped)
    assert by_path["hold+limits"].policy.limits == by_robot["hold+limits"].policy.limits
    assert by_robot["hold+limits"].policy.limits == variant_limits(piper, data=mapped)
    explicit = build_variants(("hold+limits",), fit, piper,
                              limits=JointLimits((-1,) * 6, (1,) * 6, 1.0, 1.0))
    assert explicit["hold+limits"].policy.limits.acceleration == (1.0,) * 6
    with pytest.raises(ConfigError, match="'limits' must be a JointLimits"):
        variant_limits(piper, limits={"lower": 0})
