"""The arm error (foreco.robot.arm): windows of the servo against a full servo run."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from foreco.errors import ConfigError, DataError
from foreco.robot import load_robot
from foreco.robot.arm import (ARM_COLUMNS, ReferenceArm, arm_metrics, arm_servo_config,
                              pool_arm_metrics)
from foreco.robot.servo import ServoConfig, ServoModel

HAS_NUMBA = importlib.util.find_spec("numba") is not None
ENGINES = ["numpy"] + (["numba"] if HAS_NUMBA else [])
ROBOT = load_robot("niryo_one")


def operator(n: int, seed: int) -> np.ndarray:
    """A smooth, servo-feasible stream inside the Niryo One's limits (20 ms)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.02
    phase = rng.uniform(0, 2 * np.pi, 6)
    freq = rng.uniform(0.1, 0.4, 6)
    return 0.3 * np.sin(2 * np.pi * freq * t[:, None] + phase) - np.array([0, 0.5, 0.2, 0, 0, 0])


def hold_bursts(sent: np.ndarray, starts, length: int) -> np.ndarray:
    """``sent`` with every burst of ``length`` commands from ``starts`` holding the last one."""
    executed = sent.copy()
    for s in starts:
        if s >= 1:
            executed[s:s + length] = executed[s - 1]
    return executed


def brute_force(reference: ReferenceArm, executed: np.ndarray, offset: int) -> dict[str, float]:
    """The servo run from rest over the whole sent stream with ``executed`` in its slots."""
    full = reference.sent.copy()
    n = len(executed)
    full[offset:offset + n] = executed
    servo = ServoModel(reference.config)          # numba or numpy: the same bits
    servo.reset(reference.sent[0])
    q, v = servo.run(full)
    xyz = ROBOT.forward_kinematics(q[offset:offset + n])
    dist = np.linalg.norm(xyz - reference.xyz[offset:offset + n], axis=1)
    v_prev = np.vstack([np.zeros((1, 6)), v[:-1]])
    arm_acc = np.abs(v - v_prev)[offset:offset + n].max() / reference.period_s
    path = np.vstack([np.repeat(reference.sent[:1], 2, axis=0), full])
    cmd_acc = np.abs(np.diff(path, 2, axis=0))[offset:offset + n].max() / reference.period_s ** 2
    return {"arm_rmse_mm": float(np.sqrt(np.mean(dist ** 2)) * 1e3),
            "arm_max_dev_mm": float(dist.max() * 1e3),
            "arm_peak_accel": float(arm_acc), "command_peak_accel": float(cmd_acc)}


def assert_agrees(metrics, expected, atol=1e-9):
    for name in ARM_COLUMNS:
        assert abs(getattr(metrics, name) - expected[name]) <= atol, (name, metrics, expected)


@pytest.fixture(scope="module")
def reference():
    return ReferenceArm.from_commands(operator(1200, seed=0), ROBOT)


def test_the_reference_is_the_servo_run_with_its_integrals(reference):
    servo = ServoModel(reference.config)
    servo.reset(reference.sent[0])
    q, v, integ = servo.run(reference.sent, return_integral=True)
    np.testing.assert_array_equal(reference.positions, q)
    np.testing.assert_array_equal(reference.velocities, v)
    np.testing.assert_array_equal(reference.integrals, integ)
    np.testing.assert_array_equal(reference.xyz, ROBOT.forward_kinematics(q))
    assert reference.config.velocity_limits.tolist() == ROBOT.velocity_limits.tolist()
    assert reference.engine in ("numba", "python") and len(reference) == 1200


def test_perfect_link_gives_exactly_zero(reference):
    for offset, n in ((0, 1200), (300, 500)):
        m = arm_metrics(reference, reference.sent[offset:offset + n], offset)
        assert m.arm_rmse_mm == 0.0 and m.arm_max_dev_mm == 0.0
        assert m.window_slots == 0 and m.n_windows == 0
        assert m.arm_peak_accel == reference.accel[offset:offset + n].max()
        assert m.command_peak_accel == reference.command_accel[offset:offset + n].max()
        assert_agrees(m, brute_force(reference, reference.sent[offset:offset + n], offset), 0.0)


def test_hold_under_a_burst_moves_the_arm_off_its_path(reference):
    executed = hold_bursts(reference.sent, [400], 25)
    m = arm_metrics(reference, executed)
    assert m.arm_rmse_mm > 0.1 and m.arm_max_dev_mm > m.arm_rmse_mm
    assert m.n_windows == 1 and 25 < m.window_slots < 1200 - 400  # the window closes again
    assert m.command_peak_accel > 10 * m.arm_peak_accel          # the command jumps, the arm not
    assert m.arm_peak_accel <= 2.0 * (1 + 1e-12)                  # the servo's limit
    assert_agrees(m, brute_force(reference, executed, 0))


@pytest.mark.parametrize("seed", range(4))
def test_windows_agree_with_a_full_servo_run(reference, seed):
    rng = np.random.default_rng(seed)
    offset = int(rng.integers(0, 400))
    n = int(rng.integers(200, 1200 - offset))
    executed = reference.sent[offset:offset + n].copy()
    for start in rng.integers(0, n - 5, 4):            # holds, offsets and noise, some at slot 0
        kind = rng.integers(3)
        stop = start + int(rng.integers(1, 30))
        if kind == 0 and start >= 1:
            executed[start:stop] = executed[start - 1]
        elif kind == 1:
            executed[start:stop] += rng.normal(0, 0.05, 6)
        else:
            executed[start:stop] += rng.normal(0, 0.01, executed[start:stop].shape)
    m = arm_metrics(reference, executed, offset)
    assert m.window_slots > 0
    assert_agrees(m, brute_force(reference, executed, offset))


def test_a_window_from_the_rest_pose(reference):
    executed = reference.sent[:300].copy()
    executed[0] += 0.02                                # slot 0: the window starts at rest
    m = arm_metrics(reference, executed)
    assert m.n_windows == 1 and m.arm_rmse_mm > 0
    assert_agrees(m, brute_force(reference, executed, 0))


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2 ** 32 - 1), burst=st.integers(1, 40), bursts=st.integers(1, 4),
       offset=st.integers(0, 600), tol=st.sampled_from([0.0, 1e-12, 1e-9]))
def test_hypothesis_bursts_of_held_commands(reference, seed, burst, bursts, offset, tol):
    rng = np.random.default_rng(seed)
    n = 1200 - offset
    executed = hold_bursts(reference.sent[offset:], rng.integers(1, n - burst, bursts), burst)
    m = arm_metrics(reference, executed, offset, tol=tol)
    expected = brute_force(reference, executed, offset)
    assert_agrees(m, expected)
    if tol == 0.0:   # windows close only on the reference's exact state: nothing is dropped
        for name in ("arm_peak_accel", "command_peak_accel"):
            assert getattr(m, name) == expected[name]
        for name in ("arm_rmse_mm", "arm_max_dev_mm"):     # summation order only
            assert getattr(m, name) == pytest.approx(expected[name], rel=1e-12, abs=0)


@pytest.mark.parametrize("engine", ENGINES)
def test_engines_agree_bit_for_bit(engine):
    sent = operator(300, seed=5)
    executed = hold_bursts(sent, [50, 180], 12)
    a = arm_metrics(ReferenceArm.from_commands(sent, ROBOT, engine=engine), executed)
    b = arm_metrics(ReferenceArm.from_commands(sent, ROBOT, engine="numpy"), executed)
    assert a == b and a.arm_rmse_mm > 0


def test_other_servo_settings_agree_with_the_full_run():
    sent = operator(400, seed=7)
    executed = hold_bursts(sent, [60, 250], 20)
    for config in (ServoConfig(velocity_feedforward=False, integral_clamp=0.3),
                   ServoConfig(conditional_integration=False, ki=0.0, max_velocity=0.5)):
        reference = ReferenceArm.from_commands(sent, ROBOT, config=config)
        assert_agrees(arm_metrics(reference, executed), brute_force(reference, executed, 0))


def test_pooled_segments_are_one_run(reference):
    executed = hold_bursts(reference.sent, [100, 700], 15)
    first = arm_metrics(reference, executed[:600])
    second = arm_metrics(reference, executed[600:], 600)
    whole = arm_metrics(reference, executed)
    pooled = pool_arm_metrics([first, second])
    assert pooled.n_commands == 1200
    assert pooled.arm_max_dev_mm == whole.arm_max_dev_mm
    assert pooled.command_peak_accel == whole.command_peak_accel
    assert pooled.arm_rmse_mm == pytest.approx(whole.arm_rmse_mm, rel=1e-12)
    assert set(pooled.columns()) == set(ARM_COLUMNS)


def test_other_periods_and_robots():
    piper = load_robot("piper")
    config = arm_servo_config(piper, 1 / 15)
    assert config.substeps == 67 and math.isinf(config.velocity_limits[0])
    sent = operator(200, seed=3) * 0.2 + np.array([0, 1.0, -1.0, 0, 0, 0])
    reference = ReferenceArm.from_commands(sent, piper, period_s=1 / 15)
    executed = hold_bursts(sent, [40], 10)
    m = arm_metrics(reference, executed)
    assert m.arm_rmse_mm > 0 and math.isfinite(m.arm_rmse_mm)
    with pytest.raises(ConfigError, match="joints"):
        arm_servo_config(piper, 0.02, n_joints=5)


def test_bad_inputs_raise(reference):
    with pytest.raises(DataError, match="executed"):
        arm_metrics(reference, np.zeros((10, 5)))
    with pytest.raises(ConfigError, match="offset"):
        arm_metrics(reference, reference.sent[:100], 1150)
    with pytest.raises(ConfigError, match="tol"):
        arm_metrics(reference, reference.sent, tol=-1.0)
    bad = reference.sent[:50].copy()
    bad[10] = np.inf
    bad[11] = np.nan
    with pytest.raises(DataError, match="row 10"):
        arm_metrics(reference, bad)
    m = arm_metrics(reference, bad, clip=(ROBOT.lower, ROBOT.upper))
    assert math.isfinite(m.arm_rmse_mm) and m.arm_rmse_mm > 0
    with pytest.raises(DataError, match="sent"):
        ReferenceArm.from_commands(np.full((5, 6), np.nan), ROBOT)
    with pytest.raises(ConfigError, match="period"):
        ReferenceArm.from_commands(reference.sent, ROBOT, period_s=0.05,
                                   config=ServoConfig())
