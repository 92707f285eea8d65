"""Synthetic operators: determinism, limits, smoothness, profile differences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from foreco.data import NIRYO_ONE_LIMITS, PROFILES, OperatorProfile, Trajectory, synthetic_operator
from foreco.data import synthetic as synthetic_module
from foreco.data.synthetic import (
    GENERATOR_VERSION,
    _LIMIT_MARGIN_RAD,
    _operator_setpoint,
    _track_chunks,
    profile_with,
    track_reference,
)
from foreco.errors import ConfigError

LOWER, UPPER = NIRYO_ONE_LIMITS
DT = 0.02


def rests_s(traj: Trajectory) -> np.ndarray:
    """Durations (s) of the runs of samples where no joint moves."""
    moving = np.any(np.diff(traj.q, axis=0) != 0.0, axis=1)
    edges = np.flatnonzero(np.diff(np.concatenate(([1], moving.astype(np.int8), [1]))))
    return (edges[1::2] - edges[0::2]) * traj.period_s


def check_smooth(traj: Trajectory, vmax: float, amax: float) -> None:
    dt = traj.period_s
    step = np.abs(np.diff(traj.q, axis=0))
    assert step.max(initial=0.0) <= vmax * dt * (1 + 1e-9) + 1e-12
    accel = np.abs(np.diff(traj.q, n=2, axis=0))
    assert accel.max(initial=0.0) <= amax * dt * dt * (1 + 1e-6) + 1e-12


def test_shape_gripper_and_metadata():
    traj = synthetic_operator("experienced", n_commands=5000, seed=3)
    assert isinstance(traj, Trajectory)
    assert traj.q.shape == (5000, 6) and traj.gripper.shape == (5000,)
    assert traj.period_s == DT
    assert traj.joint_names == tuple(f"joint_{k}" for k in range(1, 7))
    assert set(np.unique(traj.gripper)) == {0.0, 1.0}
    meta = traj.metadata
    assert meta["profile"] == "experienced" and meta["seed"] == 3
    assert meta["n_commands"] == 5000 and meta["period_s"] == DT
    assert meta["generator"] == GENERATOR_VERSION == "synthetic_operator/2"


@pytest.fixture(scope="module")
def full_streams() -> dict[str, Trajectory]:
    """Both operators at the paper's length (187,109 commands), seed 0."""
    return {name: synthetic_operator(name, seed=0) for name in PROFILES}


def test_full_length_smoke(full_streams):
    for traj in full_streams.values():
        assert len(traj) == 187_109
        assert np.all(traj.q >= LOWER) and np.all(traj.q <= UPPER)
        check_smooth(traj, 1.0, 2.0)
        cycle_s = traj.duration_s / traj.metadata["n_cycles"]
        assert 15.0 < cycle_s < 80.0


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_wrist_joints_5_and_6_barely_move(full_streams, name):
    """As in the real Niryo One log: the reach is done with joints 1-3, joints 5 and 6 barely move."""
    traj = full_streams[name]
    travel = np.abs(np.diff(traj.q, axis=0)).sum(axis=0)
    share = travel / travel.sum()
    assert share[4] + share[5] < 0.05
    assert share[:3].sum() > 0.9
    assert share[3] < 0.05                                # joint 4: occasional adjustments only
    # each of joints 5 and 6 is away from home only now and then, and never far
    home = traj.q[0]
    away = np.abs(traj.q - home) > 1e-9
    assert np.all(away[:, 4:].mean(axis=0) < 0.3)
    offset = traj.metadata["offset_rad"]
    most_steps = 2 + PROFILES[name].overshoot_max_steps    # a two-step adjustment, overshot
    assert np.all(np.abs(traj.q[:, 4:] - home[4:]) <= most_steps * offset + 1e-9)


def test_same_seed_same_bytes_and_differences():
    a = synthetic_operator("inexperienced", n_commands=4000, seed=11)
    b = synthetic_operator("inexperienced", n_commands=4000, seed=11)
    assert a.q.tobytes() == b.q.tobytes() and a.gripper.tobytes() == b.gripper.tobytes()
    c = synthetic_operator("inexperienced", n_commands=4000, seed=12)
    d = synthetic_operator("experienced", n_commands=4000, seed=11)
    assert not np.array_equal(a.q, c.q)
    assert not np.array_equal(a.q, d.q)


def test_prefix_consistency():
    """A shorter stream is the start of the longer one (the plan does not depend on length)."""
    long = synthetic_operator("experienced", n_commands=6000, seed=4)
    short = synthetic_operator("experienced", n_commands=2500, seed=4)
    np.testing.assert_array_equal(short.q, long.q[:2500])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 2500),
       profile=st.sampled_from(sorted(PROFILES)),
       vmax=st.floats(0.1, 3.0), amax=st.floats(0.3, 8.0),
       offset=st.floats(0.01, 0.2), tau=st.floats(0.02, 0.5))
def test_limits_and_smoothness_hold(seed, n, profile, vmax, amax, offset, tau):
    # the generator does not clip: the limits hold because of how the stream is built
    traj = synthetic_operator(profile, n_commands=n, seed=seed, offset_rad=offset,
                              max_velocity=vmax, max_acceleration=amax, tracking_time_s=tau)
    assert traj.q.shape == (n, 6)
    assert np.all(traj.q >= LOWER) and np.all(traj.q <= UPPER)
    check_smooth(traj, vmax, amax)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4000),
       profile=st.sampled_from(sorted(PROFILES)),
       vmax=st.floats(0.1, 3.0), amax=st.floats(0.3, 8.0),
       offset=st.floats(0.01, 0.2), tau=st.floats(0.02, 0.5))
def test_why_the_limits_hold(seed, n, profile, vmax, amax, offset, tau):
    """The set-point keeps its margin inside the limits and the filter barely overshoots it."""
    ref, *_ = _operator_setpoint(PROFILES[profile], np.random.default_rng(seed), n, DT, offset, 0.15)
    assert np.all(ref >= LOWER + _LIMIT_MARGIN_RAD - 1e-9)
    assert np.all(ref <= UPPER - _LIMIT_MARGIN_RAD + 1e-9)
    q = track_reference(ref, DT, vmax, amax, tau)
    overshoot = max(float(np.max(q - ref.max(axis=0))), float(np.max(ref.min(axis=0) - q)))
    assert overshoot <= amax * DT * DT                  # a few mrad at most, << the margin
    assert amax * DT * DT < 0.1 * _LIMIT_MARGIN_RAD


def test_leaving_the_limits_raises_instead_of_clipping(monkeypatch):
    def runaway(ref, *args, **kwargs):
        out = track_reference(ref, *args, **kwargs)
        out[7, 1] = UPPER[1] + 0.01
        return out

    monkeypatch.setattr(synthetic_module, "track_reference", runaway)
    with pytest.raises(ConfigError, match=r"command 7: joint_2 = 0\.638319 rad outside "
                                          r"\[-1\.570796, 0\.628319\] with 'max_velocity' = 1\.0"):
        synthetic_operator("experienced", n_commands=50, seed=0)


def test_per_joint_limits():
    vmax = np.array([0.3, 0.2, 0.2, 0.1, 0.2, 0.1])
    traj = synthetic_operator("experienced", n_commands=4000, seed=0, max_velocity=vmax,
                              max_acceleration=[1, 1, 1, 0.5, 1, 0.5])
    step = np.abs(np.diff(traj.q, axis=0)).max(axis=0)
    assert np.all(step <= vmax * DT * (1 + 1e-9) + 1e-12)


def test_split_filter_equals_sequential_filter():
    rng = np.random.default_rng(0)
    # a staircase reference with rests of varying length, like the jog set-point
    moves = rng.choice([0.0, 0.0, 0.0, 0.04, -0.04], size=(3000, 2))
    moves[rng.random(3000) < 0.7] = 0.0
    ref = np.cumsum(moves, axis=0)
    split = track_reference(ref, DT, 1.0, 2.0, 0.1)
    whole, _, _ = _track_chunks(ref, np.array([0]), np.array([len(ref)]), DT,
                                np.full(2, 1.0), np.full(2, 2.0), 0.1)
    assert split.tobytes() == whole.tobytes()


def test_tracking_settles_on_the_reference():
    ref = np.zeros((400, 1))
    ref[50:] = 0.3
    out = track_reference(ref, DT, 1.0, 2.0, 0.1)
    assert out[-1, 0] == 0.3                      # exactly, thanks to the dead-beat last step
    assert out.max() <= 0.3 + 1e-12               # no overshoot on a step


def test_motion_repeats_and_gripper_toggles():
    traj = synthetic_operator("experienced", n_commands=20_000, seed=1)
    closes = np.flatnonzero(np.diff(traj.gripper) == 1.0)
    assert closes.size >= 8
    cycle_s = np.diff(closes) * DT
    assert 15 < np.median(cycle_s) < 60
    # joint 1 swings between the pick and the place side every cycle
    assert traj.q[:, 0].max() > 0.4 and traj.q[:, 0].min() < -0.4
    # the wrist (joints 4, 5 and 6) barely moves compared with the base
    for joint in (3, 4, 5):
        assert np.ptp(traj.q[:, joint]) < 0.3 * np.ptp(traj.q[:, 0])


def _stats(profile: str, seed: int) -> dict[str, float]:
    traj = synthetic_operator(profile, n_commands=20_000, seed=seed)
    moving_joints = np.sum(np.diff(traj.q, axis=0) != 0.0, axis=1)
    rests = rests_s(traj)
    closes = np.flatnonzero(np.diff(traj.gripper) == 1.0) + 1
    return {
        "joints_per_moving_step": float(moving_joints[moving_joints > 0].mean()),
        "multi_joint_fraction": float(np.mean(moving_joints[moving_joints > 0] > 1)),
        "mean_long_rest_s": float(rests[rests > 0.5].mean()),
        "longest_rest_s": float(rests.max()),
        "pick_spread_rad": float(np.std(traj.q[closes, 0])),
        "cycles": float(closes.size),
    }


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_profiles_differ_measurably(seed):
    exp, inexp = _stats("experienced", seed), _stats("inexperienced", seed)
    # experienced moves several joints at once, the inexperienced one mostly one
    assert exp["joints_per_moving_step"] > inexp["joints_per_moving_step"] + 0.2
    assert exp["multi_joint_fraction"] > 2 * inexp["multi_joint_fraction"]
    # the inexperienced operator pauses longer and varies the pick spot more
    assert inexp["mean_long_rest_s"] > 1.2 * exp["mean_long_rest_s"]
    assert inexp["pick_spread_rad"] > 1.5 * exp["pick_spread_rad"]
    # and so completes fewer cycles in the same number of commands
    assert inexp["cycles"] < exp["cycles"]


def test_var_beats_hold_on_smooth_stream():
    """A least-squares VAR trained on one operator forecasts the other better than holding."""
    train = synthetic_operator("experienced", n_commands=15_000, seed=0).q
    test = synthetic_operator("inexperienced", n_commands=6_000, seed=1).q
    lags = 5

    def design(y):
        rows = [y[lags - l - 1:len(y) - l - 1] for l in range(lags)]
        return np.hstack([np.ones((len(y) - lags, 1)), *rows]), y[lags:]

    z, target = design(train)
    params = np.linalg.lstsq(z, target, rcond=None)[0]
    origins = np.arange(lags, len(test) - 25, 7)
    window = np.stack([test[o - lags:o] for o in origins])        # (N, R, d) oldest first
    for h in range(25):
        z_now = np.hstack([np.ones((len(origins), 1))] + [window[:, -l - 1] for l in range(lags)])
        pred = z_now @ params
        window = np.concatenate([window[:, 1:], pred[:, None]], axis=1)
        if h in (0, 9, 24):
            truth = test[origins + h]
            var_err = np.linalg.norm(pred - truth, axis=1).mean()
            hold_err = np.linalg.norm(test[origins - 1] - truth, axis=1).mean()
            assert var_err < hold_err


def test_unknown_profile_lists_valid_names():
    with pytest.raises(ConfigError, match="experienced.*inexperienced.*'expert'"):
        synthetic_operator("expert", n_commands=10)


@pytest.mark.parametrize("kwargs, name", [
    ({"n_commands": 0}, "n_commands"), ({"n_commands": 2.5}, "n_commands"),
    ({"period_s": -0.02}, "period_s"), ({"offset_rad": 0.0}, "offset_rad"),
    ({"jog_interval_s": float("nan")}, "jog_interval_s"), ({"max_velocity": [1, 2]}, "max_velocity"),
    ({"max_acceleration": 0}, "max_acceleration"), ({"tracking_time_s": 0.001}, "tracking_time_s"),
    ({"seed": "a"}, "seed"),
])
def test_invalid_arguments_raise_config_error(kwargs, name):
    with pytest.raises(ConfigError, match=name):
        synthetic_operator("experienced", **{"n_commands": 100, **kwargs})


def test_custom_profile_and_validation():
    calm = profile_with("inexperienced", name="calm", overshoot_prob=0.0)
    assert isinstance(calm, OperatorProfile) and calm.max_axes == 1
    traj = synthetic_operator(calm, n_commands=3000, seed=0)
    assert traj.metadata["profile"] == "calm"
    with pytest.raises(ConfigError, match="overshoot_prob"):
        profile_with("experienced", overshoot_prob=1.5)
    with pytest.raises(ConfigError, match="max_axes"):
        profile_with("experienced", max_axes=0)


def test_seed_sequence_and_generator_are_accepted():
    a = synthetic_operator("experienced", n_commands=500, seed=np.random.SeedSequence(5))
    b = synthetic_operator("experienced", n_commands=500, seed=np.random.default_rng(5))
    c = synthetic_operator("experienced", n_commands=500, seed=5)
    np.testing.assert_array_equal(a.q, c.q)
    np.testing.assert_array_equal(b.q, c.q)
