"""The calibrated default policy (``auto``): never worse than Hold on its validation data, at
rest stays at rest, stored in model files, refused when a model's chain explodes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from foreco.data import Trajectory
from foreco.data.synthetic import synthetic_operator
from foreco.errors import ConfigError, DataError
from foreco.forecast import VAR, Hold, load_forecaster
from foreco.recovery import Status, parse_variant, simulate_detailed
from foreco.recovery.calibrate import calibrate, data_hash, error_curves
from foreco.recovery.policy import policy_from_mapping, policy_to_mapping

PIPER = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real" / \
    "piper-leader-follower" / "dataset"


@pytest.fixture(scope="module")
def synthetic():
    train = synthetic_operator("experienced", 12000, seed=11)
    validation = synthetic_operator("experienced", 6000, seed=12)
    return VAR(lags=5).fit(train), validation


@pytest.fixture(scope="module")
def piper():
    if not PIPER.is_dir():
        pytest.skip("the Piper recording is not in ../shared")
    from foreco.data.recording import load_recording, split_segments
    from foreco.robot import load_robot

    robot = load_robot("piper")
    segments = robot.map_recording(load_recording(PIPER))
    train, test = split_segments(segments, 0.8)
    fit, validation = split_segments(train, 0.8)
    return robot, VAR(lags=5).fit(fit), validation, test


def test_the_chosen_curve_is_nowhere_above_hold(synthetic):
    model, validation = synthetic
    policy = calibrate(model, validation)
    c = policy.calibration
    assert policy.label() == "auto" and not c.pending
    assert c.period_s == validation.period_s and c.data_hash == data_hash(validation)
    chosen, hold, chain = map(np.asarray, (c.chosen, c.hold, c.chain))
    assert len(chosen) == len(hold) == policy.fade.stop_after == 50   # 1 s at 20 ms
    assert np.all(chosen <= hold * (1 + 1e-12))
    # on isolated bursts the forecast pays: far below Hold in the first misses
    assert chosen[0] < 0.05 * hold[0] and chosen[4] < 0.1 * hold[4]
    assert policy.fade.coast and policy.fade.guard_window and policy.limits is not None
    assert policy.stabilise is not None and c.max_radius == policy.stabilise.max_radius
    curves = error_curves(model, validation, max_radius=c.max_radius)
    np.testing.assert_allclose(curves["chain"], chain)
    np.testing.assert_allclose(curves["hold"], hold)


def test_hold_only_validation_calibrates_to_hold():
    """A model no better than Hold (a random walk it cannot predict) gets Hold's curve."""
    rng = np.random.default_rng(3)
    walk = np.cumsum(rng.normal(0.0, 0.01, size=(4000, 3)), axis=0)
    model = VAR(lags=3).fit(walk[:3000])
    policy = calibrate(model, Trajectory(walk[3000:], 0.02), limits=None, robot=_free_robot(3))
    assert np.all(np.asarray(policy.calibration.chosen)
                  <= np.asarray(policy.calibration.hold) * (1 + 1e-12))


def _free_robot(d: int):
    from foreco.recovery.policy import JointLimits

    return JointLimits((-10.0,) * d, (10.0,) * d, (5.0,) * d, (50.0,) * d)


def test_bad_validation_is_refused(synthetic):
    model, validation = synthetic
    with pytest.raises(DataError, match="period_s"):
        calibrate(model, validation, period_s=0.05)
    with pytest.raises(DataError, match="joints"):
        calibrate(model, Trajectory(validation.q[:, :3], 0.02))
    with pytest.raises(DataError, match="at least"):
        calibrate(model, Trajectory(validation.q[:30], 0.02))
    with pytest.raises(DataError, match="validation"):
        calibrate(model, validation.q)


def test_a_pending_auto_policy_cannot_run(synthetic):
    model, validation = synthetic
    _, pending = parse_variant("var+auto")
    assert pending.pending
    with pytest.raises(ConfigError, match="calibrate"):
        simulate_detailed(validation.q[:200], np.zeros(200), model, 0.02, policy=pending,
                          period_s=0.02)
    with pytest.raises(ConfigError, match="alone|auto"):
        parse_variant("var+auto+fade")


def test_build_variants_needs_validation_for_auto(synthetic):
    from foreco.experiments.variants import build_variants

    model, validation = synthetic
    with pytest.raises(ConfigError, match="validation"):
        build_variants(("var+auto",), lambda name: model)
    built = build_variants(("hold", "var+auto"),
                           lambda name: model if name == "var" else Hold().fit(validation),
                           validation=validation)
    assert built["var+auto"].policy.label() == "auto"


def _rest_stream(q: np.ndarray, rest_at: int, rest_len: int) -> np.ndarray:
    """``q`` with the operator resting at ``q[rest_at]`` for ``rest_len`` commands."""
    out = q.copy()
    out[rest_at:rest_at + rest_len] = q[rest_at]
    out[rest_at + rest_len:] += q[rest_at] - q[rest_at + rest_len]   # continue from the rest
    return out


def _bursts_in_rest(q, model, policy, fk, rest_at=600, rest_len=300):
    stream = _rest_stream(q, rest_at, rest_len)
    delays = np.zeros(len(stream))
    for start in range(rest_at + 20, rest_at + rest_len - 40, 60):   # bursts of 25 at rest
        delays[start:start + 25] = np.inf
    result = simulate_detailed(stream, delays, model, 0.02 if policy is None else
                               policy.calibration.period_s, policy=policy,
                               period_s=policy.calibration.period_s)
    rest = slice(rest_at, rest_at + rest_len)
    moved = np.linalg.norm(fk(result.executed[rest]) - fk(stream[rest]), axis=1)
    assert np.any(result.status[rest] != Status.ON_TIME)
    return float(moved.max()) * 1e3


def test_at_rest_stays_at_rest_synthetic(synthetic):
    from foreco.robot import load_robot

    model, validation = synthetic
    policy = calibrate(model, validation)
    fk = load_robot("niryo_one").forward_kinematics
    assert _bursts_in_rest(validation.q, model, policy, fk) < 0.1
    # the plain VAR with its intercept drifts from a pose that is not its mean
    plain = simulate_detailed(_rest_stream(validation.q, 600, 300),
                              _rest_delays(len(validation.q)), model, 0.02)
    assert np.max(np.abs(plain.executed[600:900] - validation.q[600])) > 1e-4


def _rest_delays(n):
    delays = np.zeros(n)
    for start in range(620, 860, 60):
        delays[start:start + 25] = np.inf
    return delays


def test_at_rest_stays_at_rest_piper(piper):
    robot, model, validation, test = piper
    policy = calibrate(model, validation, robot=robot)
    q = max(test, key=len).q
    assert _bursts_in_rest(q, model, policy, robot.forward_kinematics, rest_at=40,
                           rest_len=min(200, len(q) - 80)) < 0.1


def test_piper_calibration_is_nowhere_above_hold(piper):
    robot, model, validation, _ = piper
    policy = calibrate(model, validation, robot=robot)
    c = policy.calibration
    assert abs(c.period_s - 1 / 15) < 1e-9 and policy.fade.stop_after == 15
    assert np.all(np.asarray(c.chosen) <= np.asarray(c.hold) * (1 + 1e-12))
    assert c.chosen[0] < 0.2 * c.hold[0]


def test_policy_mapping_round_trip(synthetic):
    model, validation = synthetic
    policy = calibrate(model, validation)
    rebuilt = policy_from_mapping(policy_to_mapping(policy))
    assert rebuilt == policy


def test_model_file_keeps_the_policy_and_the_agent_runs_it(synthetic, tmp_path):
    from foreco.runtime.agent_config import AgentConfig, prepare_agent

    model, validation = synthetic
    policy = calibrate(model, validation)
    model.recovery_policy_ = policy_to_mapping(policy)
    try:
        path = model.save(tmp_path / "var.npz")
    finally:
        model.recovery_policy_ = None
    loaded = load_forecaster(path)
    assert policy_from_mapping(loaded.recovery_policy_) == policy
    setup = prepare_agent(AgentConfig(model_file=str(path), joint_count=6))
    assert setup.policy == policy
    plain = prepare_agent(AgentConfig(model_file=str(path), joint_count=6, policy={}))
    assert plain.policy.is_plain


def test_an_exploding_model_file_is_refused(synthetic, tmp_path):
    model, _ = synthetic
    exploding = VAR(lags=5).fit(synthetic_operator("experienced", 3000, seed=5))
    exploding.coef_ = exploding.coef_ * 1e6
    path = exploding.save(tmp_path / "exploding.npz")
    with pytest.raises(DataError, match=r"exploding\.npz.*spectral radius"):
        load_forecaster(path)
    fine = model.save(tmp_path / "fine.npz")
    assert load_forecaster(fine).n_features_ == 6


def test_cli_train_stores_a_calibrated_policy(tmp_path, capsys):
    from foreco.cli import main

    out = tmp_path / "m.npz"
    assert main(["train", "synthetic:experienced", "--lags", "3", "-o", str(out)]) == 0
    stored = load_forecaster(out).recovery_policy_
    assert stored is not None and stored["calibration"]["data_hash"]
    assert "calibrated" in capsys.readouterr().out
    bare = tmp_path / "bare.npz"
    assert main(["train", "synthetic:experienced", "--lags", "3", "--no-calibrate",
                 "-o", str(bare)]) == 0
    assert load_forecaster(bare).recovery_policy_ is None


def test_calibration_figure(synthetic, tmp_path):
    from foreco.experiments.plots import plot_calibration

    model, validation = synthetic
    c = calibrate(model, validation).calibration
    path = plot_calibration({"synthetic": c}, tmp_path / "calibration.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_policy_argument_of_the_agent(synthetic, tmp_path):
    from foreco.cli import _policy_arg

    model, validation = synthetic
    bare = model.save(tmp_path / "bare.npz")
    assert _policy_arg(None, str(bare)) is None and _policy_arg("plain", str(bare)) == {}
    assert _policy_arg('{"fade": {"after": 3}}', None) == {"fade": {"after": 3}}
    with pytest.raises(ValueError, match="has none"):
        _policy_arg("auto", str(bare))
    with pytest.raises(ValueError, match="needs --model-file"):
        _policy_arg("auto", None)
    with pytest.raises(ValueError, match="auto, plain or a JSON"):
        _policy_arg("{fade", None)
    model.recovery_policy_ = policy_to_mapping(calibrate(model, validation))
    try:
        stored = model.save(tmp_path / "auto.npz")
    finally:
        model.recovery_policy_ = None
    assert _policy_arg("auto", str(stored)) is None
