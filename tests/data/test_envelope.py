"""The operator's envelope (inside segments only), clamp warnings and the recording report."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.data import (MotionEnvelope, Trajectory, check_quality, clamp_warnings,
                         motion_envelope, synthetic_operator)
from foreco.errors import ConfigError, DataError


def ramps() -> list[Trajectory]:
    """Two segments moving at 1 and 2 rad/s (20 ms), the second starting 3 rad away."""
    t = np.arange(50) * 0.02
    a = Trajectory(np.column_stack([t, np.zeros(50)]), 0.02, ("x", "y"),
                   metadata={"start_time_s": 0.0})
    b = Trajectory(np.column_stack([3.0 + 2 * t, 0.5 * t ** 2]), 0.02, ("x", "y"),
                   metadata={"start_time_s": 10.0, "gap_before_s": 9.02})
    return [a, b]


def test_envelope_never_differentiates_across_a_join():
    segments = ramps()
    env = motion_envelope(segments)
    assert env.velocity_max[0] == pytest.approx(2.0) and env.velocity_p99[0] <= 2.0 + 1e-9
    assert env.acceleration_max[0] == pytest.approx(0.0, abs=1e-9)
    assert env.acceleration_max[1] == pytest.approx(1.0)          # y = t^2 / 2
    assert env.lower == (0.0, 0.0) and env.upper[0] == pytest.approx(3.0 + 2 * 0.98)
    assert (env.samples, env.segments, env.n_velocity, env.n_acceleration) == (100, 2, 98, 96)
    joined = motion_envelope(Trajectory(np.vstack([s.q for s in segments]), 0.02, ("x", "y")))
    assert joined.velocity_max[0] > 100                            # what a join would add
    speeds = np.abs(np.concatenate([np.diff(s.q[:, 0]) for s in segments])) / 0.02
    assert env.velocity_p99[0] == pytest.approx(np.percentile(speeds, 99))


def test_envelope_of_short_segments_and_rejections():
    env = motion_envelope([Trajectory(np.zeros((1, 2)), 0.1)])
    assert env.velocity_max == (0.0, 0.0) and env.n_velocity == 0 and env.n_acceleration == 0
    with pytest.raises(DataError, match="segment 1 has joints"):
        motion_envelope([Trajectory(np.zeros((3, 2)), 0.1), Trajectory(np.zeros((3, 2)), 0.1,
                                                                       ("a", "b"))])
    with pytest.raises(DataError, match="Trajectory"):
        motion_envelope(np.zeros((3, 2)))
    assert set(env.to_dict()) >= {"velocity_p99", "acceleration_max", "lower"}


def test_clamp_warnings_name_joint_peak_limit_and_count():
    env = motion_envelope(ramps())
    assert clamp_warnings(env, velocity=2.5, acceleration=[1e3, 1e3]) == []
    warnings = clamp_warnings(env, lower=[-1, 0.1], upper=[4.0, np.inf], velocity=[1.5, np.inf],
                              acceleration=0.5)
    assert len(warnings) == 4
    assert warnings[0] == "x: the recording reaches 4.96 rad, above the upper limit 4 rad"
    assert warnings[1].startswith("x: the operator reaches 2 rad/s (p99 2), above the velocity "
                                  "limit 1.5 rad/s in 49 of 98 steps")
    assert "the limit would clamp the operator's own commands" in warnings[1]
    assert warnings[2] == "y: the recording reaches 0 rad, below the lower limit 0.1 rad"
    assert "above the acceleration limit 0.5 rad/s^2 in 48 of 96 steps" in warnings[3]
    with pytest.raises(ConfigError, match=r"'velocity' must have 2 values.*got 3"):
        clamp_warnings(env, velocity=[1, 2, 3])
    with pytest.raises(ConfigError, match="'acceleration' holds NaN"):
        clamp_warnings(env, acceleration=np.nan)
    with pytest.raises(ConfigError, match="'envelope' must be a MotionEnvelope"):
        clamp_warnings({"velocity_max": 1})
    assert env.exceeding("velocity", 0, 1.5) == 49
    assert isinstance(env, MotionEnvelope)


def test_report_on_segments_says_motion_span_envelope_and_var_sample():
    segments = ramps()
    report = check_quality(segments, max_lags=2, velocity=1.5, acceleration=10.0)
    assert report.duration_s == pytest.approx(2.0) and report.span_s == pytest.approx(11.0)
    assert report.shortest_segment == report.longest_segment == 50
    assert report.envelope.velocity_max[0] == pytest.approx(2.0)
    assert len(report.limit_warnings) == 1 and report.limit_warnings[0].startswith("x:")
    assert report.var_sample.startswith("pooled lagged rows of 2 of 2 segment(s) (96 rows")
    text = report.to_text()
    for fragment in ("100 in 2 segment(s)", "motion 2.0 s", "span 11.0 s", "|v| p99",
                     "warning: x: the operator reaches 2 rad/s", "VAR sample       pooled"):
        assert fragment in text


def test_niryo_limits_are_the_default_only_for_niryo_joint_names():
    traj = synthetic_operator("inexperienced", n_commands=500, seed=0)
    assert check_quality(traj, max_lags=2).limits_source.startswith("Niryo One limits")
    other = Trajectory(traj.q, traj.period_s, tuple(f"j{k}" for k in range(6)))
    report = check_quality(other, max_lags=2)
    assert report.out_of_limits is None and report.limits_source == ""
    assert check_quality(other, lower=-10, upper=10, max_lags=2).out_of_limits == (0,) * 6
