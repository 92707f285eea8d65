"""Experiments on recordings made of segments, at the recording's own period.

Every controlled run and accuracy origin lies inside one segment, short segments are reported
(never dropped silently), and the sweep runs every segment of a test file at the file's period
(the silent-drop cases of issue 12: the longest segment only, at 20 ms).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from foreco.data import Trajectory
from foreco.errors import ConfigError
from foreco.experiments import sweep as sw
from foreco.experiments.accuracy import AccuracyConfig, origin_candidates, run_accuracy
from foreco.experiments.controlled import (ControlledConfig, plan_controlled, plan_runs,
                                           run_controlled)
from foreco.forecast import VAR, Hold
from foreco.recovery.policy import JointLimits

from .recordings import segments, write_csv


def identity_fk(q: np.ndarray) -> np.ndarray:
    return np.asarray(q)[:, :3]


WIDE = JointLimits((-100.0,) * 6, (100.0,) * 6, (1e3,), (1e6,))


def offset_segments(lengths, period_s, jump=10.0, seed=0):
    """Segments each ``jump`` rad away from the one before: a window across a join would show
    as an error of ~``jump`` rad, far above anything inside a segment."""
    return [Trajectory(s.q + k * jump, period_s, metadata=dict(s.metadata))
            for k, s in enumerate(segments(lengths, period_s, seed))]


# ---------------------------------------------------------------------------------------------
# controlled experiment
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("period_s", [1 / 15, 0.15])
def test_controlled_runs_lie_inside_one_segment_at_the_data_period(period_s):
    lengths = [400, 90, 260, 30, 700]
    test = offset_segments(lengths, period_s)
    policies = {"hold": Hold().fit(test), "var": VAR(lags=3).fit(test)}
    config = ControlledConfig(burst_lengths=(5, 10), runs=12, run_duration_s=30.0, min_gap=20)
    result = run_controlled(test, policies, identity_fk, config, show_progress=False,
                            limits=WIDE)
    n_run = int(round(30.0 / period_s))
    assert result.period_s == period_s and result.n_segments == len(lengths)
    assert len(result.plans) == 2 * 12 and len(result.rows) == 2 * 12 * 2
    for plan in result.plans:
        seg_len = lengths[plan.segment]
        assert plan.n_commands == min(n_run, seg_len)
        assert 0 <= plan.start and plan.start + plan.n_commands <= seg_len
        lost = np.isinf(plan.delays_s)
        assert lost.sum() == plan.burst_len * plan.n_bursts and 1 <= plan.n_bursts <= 5
        assert not lost[:3].any()
    assert len({p.segment for p in result.plans}) > 1       # runs come from several segments
    assert 3 not in {p.segment for p in result.plans}       # 30 commands hold no burst
    for row in result.rows:  # a window across a join would cost ~10 rad
        assert row["joint_rmse_rad"] < 1.0
        assert row["lost"] == row["burst_len"] * row["bursts"]
    text = " ".join(result.notes)
    assert "1 of 5 segment(s) (30 of 1480 commands)" in text and "left out" in text
    if n_run > 400:  # at 66.7 ms a run is 450 commands: the shorter segments are used whole
        assert "use the whole segment" in text
    again = run_controlled(test, policies, identity_fk, config, show_progress=False,
                           limits=WIDE)
    assert again.rows == result.rows and again.notes == result.notes


def test_controlled_one_long_segment_draws_what_it_always_drew():
    """An independent re-implementation of the single-stream plan: start, then bursts."""
    from foreco.channel.losses import burst_losses

    config = ControlledConfig(burst_lengths=(5, 25), runs=3, run_duration_s=10.0)
    plans, notes = plan_controlled(5000, 500, config, margin=10)
    assert notes == ()
    # each (K, run) draws from SeedSequence(seed, spawn_key=(K, run)) (issue 14)
    children = [np.random.SeedSequence(config.seed, spawn_key=(k, r))
                for k in config.burst_lengths for r in range(config.runs)]
    assert len(plans) == len(children) == 6
    for plan, child in zip(plans, children):
        rng = np.random.default_rng(child)
        start = int(rng.integers(0, 5000 - 500 + 1))
        delays = burst_losses(500, plan.burst_len, 5, rng, margin=10, min_gap=config.min_gap)
        assert plan.start == start and plan.segment == 0
        np.testing.assert_array_equal(plan.delays_s, delays)


def test_controlled_fails_clearly_when_no_segment_holds_a_burst():
    config = ControlledConfig(burst_lengths=(25,), runs=2, min_gap=50)
    with pytest.raises(ConfigError, match=r"no segment holds a burst of 25 .* = 80 "
                                          r"commands, the longest of the 3 segment\(s\) has 60"):
        plan_runs([40, 60, 20], 1500, config, margin=5)


def test_controlled_checks_limits_against_the_joints():
    test = segments([300], 0.02)
    with pytest.raises(ConfigError, match="limits are for 2 joints"):
        run_controlled(test, {"hold": Hold().fit(test)}, identity_fk, ControlledConfig(runs=1),
                       show_progress=False, limits=JointLimits((-1, -1), (1, 1), (1,), (1,)))


# ---------------------------------------------------------------------------------------------
# accuracy experiment
# ---------------------------------------------------------------------------------------------
def test_origin_candidates_stay_inside_segments():
    origins, per = origin_candidates([10, 3, 8], history=2, horizon=3)
    # segment 0: o in 2..7; segment 1 (3 commands) none; segment 2 (at 13): 15..18
    assert origins.tolist() == [2, 3, 4, 5, 6, 7, 15, 16, 17, 18] and per.tolist() == [6, 0, 4]


def test_accuracy_origins_inside_segments_and_a_multi_segment_train():
    period = 1 / 15
    train = offset_segments([500, 300, 400], period, seed=1)
    test = offset_segments([200, 10, 350, 150], period, seed=2)
    config = AccuracyConfig(models=("hold", "var"), lags=(2, 4), max_horizon=8, n_origins=5000)
    result = run_accuracy(train, test, identity_fk, config, show_progress=False)
    lags, h = 4, 8
    eligible = sum(max(0, n - lags - h + 1) for n in (200, 10, 350, 150))
    assert result.eligible_origins == eligible and result.n_origins == eligible  # all of them
    assert result.n_segments == 4 and result.eligible_segments == 3
    assert len(result.notes) == 1 and "1 of 4 test segment(s) (10 commands)" in result.notes[0]
    # no history or window crosses a join (that would cost ~10 rad)
    assert result.best_curve("hold", "rad").max() < 1.0
    assert result.best_curve("var", "rad").max() < 1.0
    with pytest.raises(ConfigError, match="no segment of the test recording"):
        run_accuracy(train, segments([10, 11], period), identity_fk, config,
                     show_progress=False)


# ---------------------------------------------------------------------------------------------
# sweep
# ---------------------------------------------------------------------------------------------
def test_default_sweep_hash_is_unchanged():
    """The hashes of the default spec and the quick preset (also with the policies of the
    first release, hold and var) are what docs/results.md cites; they changed with the
    channel model's revision 2 (issue 15), which changes every delay."""
    old = sw.SweepSpec(policies=("hold", "var"))
    assert sw.spec_hash(old) == "de735a981f0f"
    assert sw.spec_hash(sw.quick_spec(old)) == "8245c29815d8"
    assert sw.spec_hash(sw.SweepSpec()) == "e55d188064d2"
    assert sw.spec_hash(sw.quick_spec()) == "6b44a08b6c9d"
    assert sw.spec_hash(sw.SweepSpec(period_s=0.02)) == sw.spec_hash(sw.SweepSpec())


def _tiny(**kw):
    return sw.SweepSpec(robots=(5,), t_if_s=(0.05,), p_if=(0.6,), repetitions=1,
                        policies=("hold", "var"), **kw)


def test_sweep_uses_every_segment_of_a_test_file_at_its_period(tmp_path, monkeypatch):
    """Silent-drop case: ``test_trajectory = LOG`` used the longest segment, at 20 ms."""
    lengths = [300, 120, 400, 30]
    test_path = write_csv(tmp_path / "test.csv", lengths, 0.15, seed=1)
    train_path = write_csv(tmp_path / "train.csv", [500, 600], 0.15, seed=2)
    import foreco.experiments.datasets as datasets

    def no_synthetic(*a, **k):
        raise AssertionError("the synthetic operators must not be built")

    monkeypatch.setattr(datasets, "operator_datasets", no_synthetic)
    monkeypatch.setattr(datasets, "operator_at_period", no_synthetic)
    spec = _tiny(test_trajectory=str(test_path), train_trajectory=str(train_path),
                 alpha=1.0, cache_dir=str(tmp_path / "cache"))
    assert spec.resolved_period_s == pytest.approx(0.15) and spec.deadline == spec.resolved_period_s
    data = sw.sweep_data(spec)
    assert [len(s) for s in data.test] == lengths and [len(s) for s in data.train] == [500, 600]
    ctx = sw.sweep_context(spec)
    assert ctx.period_s == pytest.approx(0.15) and len(ctx.q) == sum(lengths)
    assert ctx.segment_bounds == [(0, 300), (300, 420), (420, 820), (820, 850)]
    assert ctx.policies["var"].forecaster.period_s_ == pytest.approx(0.15)
    assert ctx.policies["var"].forecaster.fit_summary_.segments_used == 2
    model = sw.cell_model(spec, 5, 0.05, 0.6)
    assert model.period_s == pytest.approx(0.15)
    out = sw.run_sweep(spec, tmp_path / "out", executor=sw.LocalExecutor(1),
                       show_progress=False, report=False, out=open(tmp_path / "log", "w"))
    described = json.loads((out / "data.json").read_text())
    assert described["period_s"] == pytest.approx(0.15)
    assert described["test"]["segment_lengths"] == lengths
    assert described["train"]["n_commands"] == 1100
    rows = sw.load_results(out).to_pylist()
    assert {r["policy"] for r in rows} == {"hold", "var"}
    assert "test_trajectory" in (tmp_path / "log").read_text()


def test_sweep_synthetic_training_follows_a_150ms_test_file(tmp_path):
    """The sweep used to build the operators at 20 ms only ('tracking_time_s' at 150 ms)."""
    test_path = write_csv(tmp_path / "t.csv", [250, 260], 0.15)
    spec = _tiny(test_trajectory=str(test_path), n_commands=1000,
                 cache_dir=str(tmp_path / "cache"))
    data = sw.sweep_data(spec)
    assert data.period_s == pytest.approx(0.15) and [len(s) for s in data.test] == [250, 260]
    assert data.train[0].period_s == pytest.approx(0.15)
    assert any("resampled to 150 ms" in n for n in data.notes)
    _, rows = sw.run_cell(sw.CellTask(spec, 0))
    assert len(rows) == 2 and all(np.isfinite(r["rmse_mm"]) for r in rows)


def test_sweep_same_file_splits_by_segment_and_cuts_are_reported(tmp_path):
    path = write_csv(tmp_path / "r.csv", [200, 200, 300, 300], 1 / 15)
    spec = _tiny(test_trajectory=str(path), train_trajectory=str(path), alpha=0.5,
                 n_commands=450, cache_dir=str(tmp_path / "cache"))
    data = sw.sweep_data(spec)
    assert [len(s) for s in data.train] == [200, 200]
    assert [len(s) for s in data.test] == [300, 150]
    text = " ".join(data.notes)
    assert "tested on the other 2" in text and "the last of them cut" in text
    other = write_csv(tmp_path / "o.csv", [300], 0.02)
    with pytest.raises(ConfigError, match="set sweep.period_s to resample"):
        sw.sweep_data(_tiny(test_trajectory=str(path), train_trajectory=str(other)))
    resampled = sw.sweep_data(_tiny(test_trajectory=str(path), train_trajectory=str(other),
                                    period_s=0.05))
    assert resampled.period_s == 0.05 and resampled.train[0].period_s == 0.05


def test_sweep_recovery_restarts_at_each_segment(monkeypatch):
    """A lost first command of a segment is held at that segment's own first pose."""
    import foreco.channel as channel

    test = offset_segments([100, 100], 0.15)

    def lost_at_join(model, n, *args, **kw):
        delays = np.zeros(n)
        delays[100:103] = np.inf
        return delays

    monkeypatch.setattr(channel, "command_delays", lost_at_join)
    result = sw.sweep_in_memory(_tiny(), test, {"hold": Hold().fit(test)}, identity_fk,
                                limits=WIDE, show_progress=False)
    (row,) = result.rows
    assert result.period_s == 0.15 and result.data["test"]["segment_lengths"] == [100, 100]
    assert row["longest_miss_run"] == 3 and row["lost_fraction"] == 3 / 200
    assert row["joint_rmse_rad"] < 0.05  # held across the join it would be ~10 rad / sqrt(200)


def test_controlled_limits_are_measured_from_the_motion_before_the_window():
    """A window in mid-motion does not start from rest: a ramp forecast exactly (constant
    velocity) breaks no limit and has no acceleration, although the window starts moving."""
    from foreco.forecast import ConstantVelocity

    t = np.arange(3000)[:, None] * 0.02
    ramp = Trajectory(np.hstack([0.5 * t - 1.0] * 6), 0.02)  # 0.5 rad/s on every joint
    limits = JointLimits((-50.0,) * 6, (50.0,) * 6, (2.0,), (5.0,))
    config = ControlledConfig(burst_lengths=(10,), runs=3, run_duration_s=10.0)
    result = run_controlled(ramp, {"cv": ConstantVelocity().fit(ramp)}, identity_fk, config,
                            show_progress=False, limits=limits)
    assert all(p.start >= 2 for p in result.plans)
    for row in result.rows:
        assert row["violations"] == 0 and row["peak_accel"] < 1e-6
        assert row["rmse_mm"] < 1e-6
