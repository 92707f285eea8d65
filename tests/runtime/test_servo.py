"""Tests of the emulated robot servo (foreco.runtime.servo)."""

from __future__ import annotations

import importlib.util
import math
import time

import numpy as np
import pytest

from foreco.errors import ConfigError, DataError
from foreco.robot import load_robot
from foreco.runtime.servo import (DEFAULT_MAX_ACCELERATION, ServoConfig, ServoModel,
                                  hold_step_response, pid_gains, settling_time)

PERIOD = 0.02
HAS_NUMBA = importlib.util.find_spec("numba") is not None
ENGINES = ["numpy"] + (["numba"] if HAS_NUMBA else [])


def one_joint(**kwargs) -> ServoConfig:
    return ServoConfig(n_joints=1, max_velocity=1.0, **kwargs)


def fine_step_response(step: float, seconds: float, config: ServoConfig | None = None):
    """Internal (1 ms) states of a step response, via ``step(dt=step_s)``."""
    servo = ServoModel(config)
    h = servo.config.step_s
    target = servo.state.positions + step
    q, v = [servo.state.positions], [servo.state.velocities]
    for _ in range(round(seconds / h)):
        state = servo.step(target, dt=h)
        q.append(state.positions)
        v.append(state.velocities)
    return servo, target, np.array(q), np.array(v)


# ---------------------------------------------------------------------- defaults
def test_defaults_come_from_the_urdf_and_the_pole_placement_rule():
    config = ServoConfig()
    np.testing.assert_array_equal(config.velocity_limits, load_robot("niryo_one").velocity_limits)
    np.testing.assert_array_equal(config.acceleration_limits, np.full(6, DEFAULT_MAX_ACCELERATION))
    kp, ki, kd = config.gains
    w = config.natural_frequency
    np.testing.assert_allclose(kp, 3 * w**2)
    np.testing.assert_allclose(ki, w**3)
    np.testing.assert_allclose(kd, 3 * w)
    # the closed-loop characteristic polynomial s^3 + kd s^2 + kp s + ki has a triple root -w
    np.testing.assert_allclose(np.roots([1.0, kd[0], kp[0], ki[0]]).real, -w, rtol=1e-4)
    assert config.substeps == 20
    assert pid_gains(2.0) == (12.0, 8.0, 6.0)


# ---------------------------------------------------------------------- step response
@pytest.mark.parametrize("step", [0.04, 0.5, -1.2])
def test_step_response_converges_within_the_limits(step):
    servo, target, q, v = fine_step_response(step, 6.0)
    vmax, amax = servo.config.velocity_limits, servo.config.acceleration_limits
    h = servo.config.step_s
    np.testing.assert_allclose(q[-1], target, atol=1e-4)
    np.testing.assert_allclose(v[-1], 0.0, atol=1e-3)
    assert np.all(np.abs(v) <= vmax * (1 + 1e-12))                           # velocity limit
    assert np.all(np.abs(np.diff(v, axis=0)) <= amax * h * (1 + 1e-9))       # acceleration limit
    assert np.all(np.abs(np.diff(q, axis=0)) <= vmax * h * (1 + 1e-9))       # positions agree
    if abs(step) >= 0.5:                                   # a large step reaches both limits
        assert np.isclose(np.abs(v).max(), vmax[0])
        assert np.isclose(np.abs(np.diff(v, axis=0)).max(), amax[0] * h)


def test_run_respects_the_limits_on_a_rough_stream():
    rng = np.random.default_rng(3)
    commands = np.cumsum(rng.normal(0.0, 0.05, size=(1500, 6)), axis=0)     # jumpy random walk
    commands[400:460] = commands[400]
    servo = ServoModel()
    q, v = servo.run(commands)
    vmax, amax = servo.config.velocity_limits, servo.config.acceleration_limits
    assert np.all(np.abs(v) <= vmax * (1 + 1e-12))
    assert np.all(np.abs(np.diff(v, axis=0)) <= amax * PERIOD * (1 + 1e-9))
    assert np.all(np.abs(np.diff(q, axis=0)) <= vmax * PERIOD * (1 + 1e-9))
    assert np.all(np.abs(np.diff(q, 2, axis=0)) <= amax * PERIOD**2 * (1 + 1e-9))


# ---------------------------------------------------------------------- hold still, track
def test_constant_command_holds_still():
    start = np.array([0.1, -0.2, 0.3, 0.0, 0.5, -0.6])
    servo = ServoModel(ServoConfig(initial_position=tuple(start)))
    q, v = servo.run(np.tile(start, (500, 1)))
    np.testing.assert_array_equal(q, np.tile(start, (500, 1)))
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(servo.integral, 0.0)


def test_settles_and_stays_still_after_a_move():
    servo = ServoModel()
    servo.run(np.full((300, 6), 0.3))
    q, v = servo.run(np.full((200, 6), 0.3))
    np.testing.assert_allclose(q, 0.3, atol=1e-6)
    np.testing.assert_allclose(v, 0.0, atol=1e-6)


def test_tracks_a_smooth_sinusoid_with_bounded_lag():
    amplitude, freq = 0.3, 0.25          # peak 0.47 rad/s and 0.74 rad/s^2, inside the limits
    t = np.arange(1, 1501) * PERIOD
    commands = np.tile((amplitude * np.sin(2 * np.pi * freq * t))[:, None], (1, 6))
    q, _ = ServoModel().run(commands)
    after = slice(100, None)                                   # after a 2 s start-up transient
    assert np.abs(q[after] - commands[after]).max() < 0.02
    lags = np.arange(0, 26)                                    # best-fitting delay, in periods
    sse = [np.sum((q[after, 0] - np.roll(commands[:, 0], lag)[after]) ** 2) for lag in lags]
    assert lags[int(np.argmin(sse))] <= 2                      # <= 40 ms


def test_follows_a_ramp_without_steady_state_error():
    t = np.arange(1, 301) * PERIOD
    commands = np.tile((0.27 * t)[:, None], (1, 6))            # the jog speed of the dataset
    q, v = ServoModel().run(commands)
    np.testing.assert_allclose(np.diff(q[-50:], axis=0) / PERIOD, 0.27, atol=1e-6)
    np.testing.assert_allclose(v[-50:], 0.27, atol=2e-3)
    # ZOH: the command is a staircase and the servo runs through the middle of each stair, so
    # at the end of period k (where row k is sampled) it is half a stair past command k
    np.testing.assert_allclose(q[-50:] - commands[-50:], 0.27 * PERIOD / 2, atol=5e-4)


# ---------------------------------------------------------------------- hold, then resume
def test_step_after_a_one_second_hold_settles_in_finite_time():
    response = hold_step_response(step_rad=0.5, hold_s=1.0)
    # measured, not tuned: see the module docstring (1.52 s with the defaults)
    assert 0.0 < response.settling_time_s < 2.0
    assert abs(response.positions[-1] - 0.5) < 1e-3
    # the motion alone needs 2*sqrt(0.5 / 2 rad/s^2) = 1 s at the default limits
    assert response.settling_time_s >= 1.0
    assert response.overshoot_rad > 0                         # a PID transient, as in the paper


@pytest.mark.parametrize("step, seconds, overshoot_mrad", [(0.04, 1.24, 7.6), (0.1, 1.28, 13.7),
                                                           (0.5, 1.52, 105.0)])
def test_the_settling_times_the_docs_report(step, seconds, overshoot_mrad):
    """docs/robots.md ("The servo model and the arm error") reports these next to the paper's
    ~400 ms; a change to the servo's defaults must update that table."""
    response = hold_step_response(step_rad=step, hold_s=1.0)
    assert response.settling_time_s == pytest.approx(seconds, abs=1e-9)
    assert response.overshoot_rad * 1e3 == pytest.approx(overshoot_mrad, rel=0.005)


def test_hold_step_matches_an_explicit_run():
    servo = ServoModel()
    commands = np.zeros((250, 6))
    commands[50:] = 0.5
    q, _ = servo.run(commands)
    response = hold_step_response(step_rad=0.5, hold_s=1.0, after_s=4.0)
    np.testing.assert_array_equal(response.positions, q[50:, 0])
    assert response.settling_time_s == settling_time(q[50:], 0.5, PERIOD, initial=0.0)


# ---------------------------------------------------------------------- anti-windup
def test_integrator_does_not_wind_up_under_saturation():
    """Overshoot does not grow with the time spent saturated.

    During a large step the velocity saturates, the error keeps its sign and the integral is
    frozen (conditional integration) and bounded by the clamp, so the approach to the target
    starts from the same state (v = v_max, I as before the step) whatever the step size:
    the overshoot is that of braking from v_max, the same for a 1 rad and a 2 rad step.
    Without anti-windup the integral grows with the saturated time and so does the overshoot.
    """
    on = [hold_step_response(step_rad=s, after_s=8.0) for s in (1.0, 2.0)]
    assert on[0].overshoot_rad == pytest.approx(on[1].overshoot_rad, abs=1e-6)
    assert on[1].overshoot_rad < 0.15
    assert all(math.isfinite(r.settling_time_s) for r in on)
    off_cfg = ServoConfig(conditional_integration=False, integral_clamp=math.inf)
    off = [hold_step_response(off_cfg, step_rad=s, after_s=8.0) for s in (1.0, 2.0)]
    assert off[1].overshoot_rad > off[0].overshoot_rad > 5 * on[0].overshoot_rad
    # each mechanism alone already bounds it
    for cfg in (ServoConfig(conditional_integration=False), ServoConfig(integral_clamp=math.inf)):
        alone = [hold_step_response(cfg, step_rad=s, after_s=8.0) for s in (1.0, 2.0)]
        assert alone[0].overshoot_rad == pytest.approx(alone[1].overshoot_rad, abs=1e-6)
        assert alone[1].overshoot_rad < 0.15


def test_integral_term_stays_within_its_clamp():
    config = ServoConfig(integral_clamp=0.5)
    servo = ServoModel(config)
    ki = config.gains[1]
    rng = np.random.default_rng(0)
    for command in np.cumsum(rng.normal(0, 0.05, (400, 6)), axis=0):
        servo.step(command)
        assert np.all(np.abs(ki * servo.integral) <= 0.5 * (1 + 1e-12))


# ---------------------------------------------------------------------- safety
def test_run_rejects_bad_commands():
    servo = ServoModel()
    with pytest.raises(DataError, match="shape"):
        servo.run(np.zeros((10, 5)))
    with pytest.raises(DataError, match="shape"):
        servo.run(np.zeros(6))
    with pytest.raises(DataError, match="shape"):
        servo.run(np.zeros((0, 6)))
    bad = np.zeros((10, 6))
    bad[4, 2] = np.nan
    with pytest.raises(DataError, match="row 4, column 2"):
        servo.run(bad)
    bad[4, 2] = np.inf
    with pytest.raises(DataError, match="not finite"):
        servo.run(bad)
    with pytest.raises(DataError):
        servo.run([["a"] * 6])


@pytest.mark.parametrize("bad", [np.full(6, np.nan), [0.1] * 5, np.zeros((2, 6)), "junk",
                                 [0.1, None, 0, 0, 0, 0], np.array([0, 0, np.inf, 0, 0, 0])])
def test_step_rejects_bad_commands_and_keeps_the_last_setpoint(bad):
    servo = ServoModel()
    servo.step(np.full(6, 0.2))
    state = servo.step(bad)                                   # does not raise
    assert servo.n_rejected == 1
    np.testing.assert_array_equal(servo.setpoint, 0.2)
    assert np.all(np.isfinite(state.positions)) and np.all(np.isfinite(state.velocities))
    reference = ServoModel()
    reference.step(np.full(6, 0.2))
    reference.step(None)                                      # None: hold, not counted
    assert reference.n_rejected == 0
    np.testing.assert_array_equal(state.positions, reference.state.positions)


def test_reset_restores_the_initial_pose():
    servo = ServoModel()
    servo.run(np.full((50, 6), 0.4))
    servo.step([np.nan] * 6)
    servo.reset()
    assert servo.n_rejected == 0
    np.testing.assert_array_equal(servo.state.positions, 0.0)
    np.testing.assert_array_equal(servo.state.velocities, 0.0)
    servo.reset(np.full(6, 0.1))
    np.testing.assert_array_equal(servo.setpoint, 0.1)
    with pytest.raises(ConfigError, match="'position'"):
        servo.reset([0.0] * 3)


# ---------------------------------------------------------------------- equivalences, speed
@pytest.mark.parametrize("engine", ENGINES)
def test_step_loop_equals_run(engine):
    rng = np.random.default_rng(1)
    commands = np.cumsum(rng.normal(0, 0.03, (300, 6)), axis=0)
    q_run, v_run = ServoModel(engine=engine).run(commands)
    servo = ServoModel(engine=engine)
    states, integrals = [], []
    for c in commands:
        states.append(servo.step(c))
        integrals.append(servo.integral)
    np.testing.assert_array_equal(np.array([s.positions for s in states]), q_run)
    np.testing.assert_array_equal(np.array([s.velocities for s in states]), v_run)
    # the batch run's integral states (what the arm error restarts its windows from)
    batch = ServoModel(engine=engine)
    q_i, v_i, i_run = batch.run(commands, return_integral=True)
    np.testing.assert_array_equal(q_i, q_run)
    np.testing.assert_array_equal(v_i, v_run)
    np.testing.assert_array_equal(np.array(integrals), i_run)
    np.testing.assert_array_equal(batch.integral, servo.integral)
    # split runs continue where the previous one stopped
    split = ServoModel(engine=engine)
    parts = [split.run(commands[:120], return_integral=True),
             split.run(commands[120:], return_integral=True)]
    np.testing.assert_array_equal(np.vstack([p[2] for p in parts]), i_run)
    np.testing.assert_array_equal(np.vstack([p[0] for p in parts]), q_run)


@pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")
def test_numba_and_numpy_engines_agree_bit_for_bit():
    rng = np.random.default_rng(2)
    commands = np.cumsum(rng.normal(0, 0.05, (500, 6)), axis=0)
    for config in (ServoConfig(), ServoConfig(velocity_feedforward=False, integral_clamp=0.3),
                   ServoConfig(conditional_integration=False, ki=0.0)):
        a = ServoModel(config, engine="numpy").run(commands, return_integral=True)
        b = ServoModel(config, engine="numba").run(commands, return_integral=True)
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_thirty_seconds_run_quickly():
    commands = np.zeros((1500, 6))                  # 30 s at 50 Hz, 1 ms internal steps
    commands[50:] = 0.5
    servo = ServoModel(engine="numpy")
    start = time.perf_counter()
    servo.run(commands)
    elapsed = time.perf_counter() - start
    assert elapsed < 5.0                            # ~0.3-0.6 s here; loose for busy machines


# ---------------------------------------------------------------------- settling_time
def test_settling_time_helper():
    x = np.array([0.0, 0.5, 1.2, 0.97, 1.01, 0.99, 1.0])
    assert settling_time(x, 1.0, 0.1, band=0.02) == pytest.approx(0.5)    # in from index 4
    assert settling_time(x, 1.0, 0.1, atol=0.05) == pytest.approx(0.4)    # in from index 3
    assert settling_time(np.ones(5), 1.0, 0.1, atol=0.01) == 0.0
    assert settling_time(np.array([0.0, 0.5, 0.8]), 1.0, 0.1, initial=0.0) == math.inf
    two = np.stack([x, np.full(7, 2.0)], axis=1)
    assert settling_time(two, [1.0, 2.0], 0.1, initial=[0.0, 1.0]) == pytest.approx(0.5)
    with pytest.raises(ConfigError, match="'period_s'"):
        settling_time(x, 1.0, 0.0)
    with pytest.raises(DataError):
        settling_time(np.zeros((0, 2)), 1.0, 0.1)


# ---------------------------------------------------------------------- configuration errors
@pytest.mark.parametrize("kwargs, field", [
    ({"n_joints": 0}, "n_joints"),
    ({"n_joints": 2.5}, "n_joints"),
    ({"n_joints": True}, "n_joints"),
    ({"period_s": -0.02}, "period_s"),
    ({"period_s": math.nan}, "period_s"),
    ({"step_s": 0.003}, "step_s"),
    ({"step_s": 0.05}, "step_s"),
    ({"natural_frequency": 0.0}, "natural_frequency"),
    ({"kp": -1.0}, "kp"),
    ({"kd": 0.0}, "kd"),
    ({"ki": -1.0}, "ki"),
    ({"kp": 1.0, "kd": 1.0, "ki": 2.0}, "ki"),
    ({"kp": (1.0, 2.0)}, "kp"),
    ({"kp": 4e6, "ki": 0.0, "kd": 10.0}, "step_s"),
    ({"max_velocity": 0.0}, "max_velocity"),
    ({"max_velocity": [1.0] * 5}, "max_velocity"),
    ({"max_velocity": [1.0] * 5 + [math.nan]}, "max_velocity"),
    ({"max_acceleration": math.inf}, "max_acceleration"),
    ({"max_acceleration": "fast"}, "max_acceleration"),
    ({"integral_clamp": -1.0}, "integral_clamp"),
    ({"conditional_integration": "yes"}, "conditional_integration"),
    ({"velocity_feedforward": 1}, "velocity_feedforward"),
    ({"initial_position": [0.0] * 4}, "initial_position"),
    ({"initial_position": math.inf}, "initial_position"),
    ({"n_joints": 3}, "max_velocity"),
    ({"robot": "no_such_robot"}, "robot"),
])
def test_bad_config_raises_config_error_naming_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=f"'{field}'"):
        ServoConfig(**kwargs)


def test_bad_model_arguments():
    with pytest.raises(ConfigError, match="'config'"):
        ServoModel({"n_joints": 6})
    with pytest.raises(ConfigError, match="'engine'"):
        ServoModel(engine="gpu")
    servo = ServoModel()
    with pytest.raises(ConfigError, match="'dt'"):
        servo.step(np.zeros(6), dt=0.0105)


def test_config_accepts_per_joint_values_and_is_frozen():
    config = ServoConfig(n_joints=2, max_velocity=(1.0, math.inf), max_acceleration=[2.0, 3.0],
                         kp=(50.0, 60.0), integral_clamp=math.inf)
    np.testing.assert_array_equal(config.acceleration_limits, [2.0, 3.0])
    assert config.gains[0].tolist() == [50.0, 60.0]
    with pytest.raises(AttributeError):
        config.period_s = 0.01  # type: ignore[misc]
    q, v = ServoModel(config).run(np.full((200, 2), 0.2))
    np.testing.assert_allclose(q[-1], 0.2, atol=1e-3)
