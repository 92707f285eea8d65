"""Accuracy and controlled experiments on small data; the quick demo end to end."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from foreco.data import Trajectory
from foreco.errors import ConfigError
from foreco.experiments.accuracy import AccuracyConfig, run_accuracy
from foreco.experiments.controlled import ControlledConfig, plan_runs, run_controlled
from foreco.forecast import VAR, Hold

from ..conftest import smooth_stream


def identity_fk(q: np.ndarray) -> np.ndarray:
    """A 'robot' whose end effector sits at its first three joint values (metres)."""
    return np.asarray(q)[:, :3]


def test_accuracy_picks_lags_and_var_beats_hold():
    train = Trajectory(smooth_stream(5000, seed=1), 0.02)
    test = Trajectory(smooth_stream(3000, seed=2), 0.02)
    config = AccuracyConfig(lags=(1, 3, 6), max_horizon=10, n_origins=300,
                            model_lags={"kalman": (4, 8), "es": (5,)})
    result = run_accuracy(train, test, identity_fk, config, show_progress=False)
    assert set(result.best_lags) == {"hold", "ma", "var", "cv", "kalman", "es"}
    assert result.best_lags["hold"] == 1 and result.best_lags["var"] in (1, 3, 6)
    assert result.best_lags["cv"] == 2 and result.best_lags["kalman"] in (4, 8)
    assert result.best_lags["es"] == 5
    for model in ("cv", "kalman", "es"):  # every model extrapolates motion better than Hold
        assert np.all(result.best_curve(model) < result.best_curve("hold"))
    var, hold = result.best_curve("var"), result.best_curve("hold")
    assert var.shape == (10,) and np.all(np.diff(hold) > 0)  # holding gets worse with the window
    assert np.all(var < hold)
    again = run_accuracy(train, test, identity_fk, config, show_progress=False)
    np.testing.assert_array_equal(again.best_curve("var"), var)


def test_accuracy_config_errors():
    with pytest.raises(ConfigError, match="model_lags.kalman"):
        AccuracyConfig(model_lags={"kalman": [0]})
    with pytest.raises(ConfigError, match="unknown forecaster 'lstm9'"):
        AccuracyConfig(models=("lstm9",))
    with pytest.raises(ConfigError, match="alpha"):
        AccuracyConfig(alpha=1.5)


def _plan_key(plan):
    return (plan.burst_len, plan.run, plan.segment, plan.start, plan.n_bursts,
            plan.delays_s.tobytes())


def test_controlled_runs_are_reproducible_and_independent_of_order():
    config = ControlledConfig(burst_lengths=(5, 25), runs=3, run_duration_s=10.0)
    both = plan_runs(5000, 500, config, margin=10)
    alone = plan_runs(5000, 500, dataclasses.replace(config, burst_lengths=(25,)), margin=10)
    swapped = plan_runs(5000, 500, dataclasses.replace(config, burst_lengths=(25, 5)), margin=10)
    # reproducible: the same config plans the same runs
    assert [_plan_key(p) for p in both] == [_plan_key(p)
                                            for p in plan_runs(5000, 500, config, margin=10)]
    # the K = 25 runs (windows and lost commands) are the same planned alone, with K = 5, and
    # after or before it; the K = 5 runs likewise in either order
    k25 = [_plan_key(p) for p in both if p.burst_len == 25]
    assert len(k25) == 3 == len(alone)
    assert k25 == [_plan_key(p) for p in alone]
    assert k25 == [_plan_key(p) for p in swapped if p.burst_len == 25]
    assert ([_plan_key(p) for p in both if p.burst_len == 5]
            == [_plan_key(p) for p in swapped if p.burst_len == 5])
    # and more runs of another K do not shift them either
    more5 = plan_runs(5000, 500, dataclasses.replace(config, burst_lengths=(5,), runs=7), margin=10)
    assert [_plan_key(p) for p in more5[:3]] == [_plan_key(p) for p in both if p.burst_len == 5]
    for plan in both:
        assert np.isinf(plan.delays_s).sum() == plan.burst_len * config.bursts_per_run
        assert np.all(np.isfinite(plan.delays_s[:10]))
    # distinct (K, run) get distinct runs; a repeated K (which would repeat its runs) is refused
    assert len({p.delays_s.tobytes() for p in both}) == len(both)
    with pytest.raises(ConfigError, match="distinct"):
        ControlledConfig(burst_lengths=(5, 25, 5))


def test_controlled_results_of_one_k_do_not_depend_on_the_other_ks():
    q = Trajectory(smooth_stream(6000, seed=3), 0.02)
    policies = {"hold": Hold().fit(q), "var": VAR(lags=4).fit(smooth_stream(4000, seed=4))}
    config = ControlledConfig(burst_lengths=(5, 25), runs=3, run_duration_s=10.0)

    def k25(burst_lengths):
        result = run_controlled(q, policies, identity_fk,
                                dataclasses.replace(config, burst_lengths=burst_lengths),
                                show_progress=False)
        return [r for r in result.rows if r["burst_len"] == 25]

    with_5, alone, first = k25((5, 25)), k25((25,)), k25((25, 5))
    assert len(alone) == 6
    assert with_5 == alone == first     # losses, windows and every metric, row for row


def test_controlled_var_below_hold_on_smooth_motion():
    q = Trajectory(smooth_stream(6000, seed=3), 0.02)
    policies = {"hold": Hold().fit(q), "var": VAR(lags=4).fit(smooth_stream(4000, seed=4))}
    config = ControlledConfig(burst_lengths=(10,), runs=4, run_duration_s=20.0)
    result = run_controlled(q, policies, identity_fk, config, show_progress=False)
    assert len(result.rows) == 8
    mean = {p: np.mean([r["rmse_mm"] for r in result.rows if r["policy"] == p]) for p in policies}
    assert mean["var"] < mean["hold"]
    assert all(r["lost"] == 50 for r in result.rows)
    # every run keeps R delivered commands first, so every miss of VAR is a real forecast
    assert all(r["forecast"] == 50 and r["hold"] == 0 for r in result.rows if r["policy"] == "var")
    for plan in result.plans:
        lost = np.isinf(plan.delays_s)
        assert not lost[:4].any()
        starts = np.flatnonzero(np.diff(lost.astype(int)) == 1) + 1
        ends = np.flatnonzero(np.diff(lost.astype(int)) == -1) + 1
        assert np.all(starts[1:] - ends[:len(starts) - 1] >= config.min_gap)


ARM = ("arm_rmse_mm", "arm_max_dev_mm", "arm_peak_accel", "command_peak_accel")


def test_controlled_reports_the_arm_error_next_to_the_command_error():
    from foreco.experiments.controlled import summarise_controlled
    from foreco.experiments.variants import as_variant
    from foreco.robot import load_robot
    from foreco.robot.arm import ReferenceArm, arm_metrics

    robot = load_robot("niryo_one")
    q = Trajectory(0.3 * smooth_stream(4000, seed=5), 0.02)
    policies = {"hold": Hold().fit(q), "var": VAR(lags=4).fit(smooth_stream(4000, seed=6))}
    config = ControlledConfig(burst_lengths=(10,), runs=3, run_duration_s=20.0)
    result = run_controlled(q, policies, robot, config, show_progress=False)
    for row in result.rows:
        assert set(ARM) <= set(row) and all(np.isfinite(row[k]) for k in ARM)
        assert row["command_peak_accel"] == pytest.approx(row["peak_accel"], rel=1e-12)
        assert row["arm_peak_accel"] <= 2.0 * (1 + 1e-9)      # the servo's acceleration limit
    holds = [r for r in result.rows if r["policy"] == "hold"]
    assert all(r["arm_rmse_mm"] > 0 for r in holds)           # bursts move the arm off its path
    # the same numbers as a reference arm built by hand over the run's segment
    plan, row = result.plans[0], holds[0]
    executed = as_variant(policies["hold"]).simulate(
        q.q[plan.start:plan.start + plan.n_commands], plan.delays_s, 0.02, 0.02).executed
    m = arm_metrics(ReferenceArm.from_commands(q, robot), executed, plan.start)
    assert m.arm_rmse_mm == row["arm_rmse_mm"] and m.arm_max_dev_mm == row["arm_max_dev_mm"]
    # a perfect link (the sent commands executed) gives exactly 0
    perfect = arm_metrics(ReferenceArm.from_commands(q, robot),
                          q.q[plan.start:plan.start + plan.n_commands], plan.start)
    assert perfect.arm_rmse_mm == 0.0 and perfect.arm_max_dev_mm == 0.0
    summary = summarise_controlled(result.rows)
    for row in summary:
        for key in ("arm_rmse_mm_mean", "arm_max_dev_mm_max", "arm_peak_accel",
                    "command_peak_accel"):
            assert np.isfinite(row[key])
    assert all(r["arm_rmse_mm_mean"] > 0 for r in summary)


def test_quick_demo_writes_a_complete_report(tmp_path):
    pytest.importorskip("matplotlib")
    from foreco.experiments.demo import DemoConfig, quick_config, run_demo

    base = DemoConfig(output_dir=str(tmp_path / "results"))
    config = quick_config(dataclasses.replace(
        base, data=dataclasses.replace(base.data, cache_dir=str(tmp_path / "cache"))))
    report = run_demo(config, show_progress=False)
    text = report.read_text()
    assert "foreco demo report" in text and "config hash" in text and "seed 0" in text
    for name in ("accuracy.png", "controlled.png", "burst_25.png", "results.json",
                 "sweep/report.md", "sweep/heatmaps.png"):
        assert (report.parent / name).stat().st_size > 1000
    assert "sweep/report.md" in text
    assert "Forecasters and policies at K = 25" in text
    payload = json.loads((report.parent / "results.json").read_text())
    summary = payload["controlled"]["summary"]
    assert {r["policy"] for r in summary} == set(config.policies)
    for row in summary:  # every variant with the limits switch stays inside the limits
        if "limits" in row["policy"]:
            assert row["violations"] == 0 and row["peak_accel"] <= 5.0 + 1e-6
    assert any(r["violations"] > 0 for r in summary if r["policy"] == "var")
    assert payload["config"]["data"]["n_commands"] == 12_000
    # the quick sweep's worst cells, with the sentence saying why hold/var can be far below 1
    assert "hold/var+auto" in text and "Worst cell per robot count" in text
    if "is not a bug" in text:
        assert "plain VAR feeds its own forecasts back" in text
    assert "Reading the tables:" in text
    # same seed, same numbers (second run reads the cached data), on one process or several
    again = run_demo(config, show_progress=False, workers=1)
    payload2 = json.loads((again.parent / "results.json").read_text())
    assert payload2["controlled"] == payload["controlled"]
    assert payload2["accuracy"] == payload["accuracy"]


def test_accuracy_and_controlled_do_not_depend_on_the_workers():
    train = Trajectory(smooth_stream(3000, seed=1), 0.02)
    test = Trajectory(smooth_stream(3000, seed=2), 0.02)
    config = AccuracyConfig(models=("hold", "ma", "var", "cv"), lags=(1, 2, 4), n_origins=200,
                            max_horizon=10)
    fitted: dict = {}
    one = run_accuracy(train, test, identity_fk, config, show_progress=False, fitted=fitted)
    two = run_accuracy(train, test, identity_fk, config, show_progress=False, workers=2)
    assert list(one.rmse_mm) == list(two.rmse_mm)        # same keys, same order
    for key in one.rmse_mm:
        assert np.array_equal(one.rmse_mm[key], two.rmse_mm[key])
        assert np.array_equal(one.rmse_rad[key], two.rmse_rad[key])
    assert one.best_lags == two.best_lags
    assert set(fitted) == set(one.rmse_mm) and fitted[("var", 4)].history_length == 4
    policies = {"hold": fitted[("hold", 1)], "var": fitted[("var", 4)]}
    cfg = ControlledConfig(burst_lengths=(5, 10), runs=3, run_duration_s=10.0)
    a = run_controlled(test, policies, identity_fk, cfg, show_progress=False)
    b = run_controlled(test, policies, identity_fk, cfg, show_progress=False, workers=2)
    assert a.rows == b.rows
