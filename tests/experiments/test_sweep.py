"""The interference sweep: determinism, resume, the fast RMSE, executors, CLI."""

from __future__ import annotations

import dataclasses
import json
import random

import numpy as np
import pyarrow.parquet as pq
import pytest

from foreco.config import load_toml_config
from foreco.errors import ConfigError
from foreco.experiments import sweep as sw
from foreco.experiments.metrics import joint_rmse_rad, max_deviation_mm, rmse_mm
from foreco.experiments.sweep import (CellTask, LocalExecutor, SweepSpec, chunk_path,
                                      load_results, quick_spec, run_cell, run_sweep)

ARM = ["arm_rmse_mm", "arm_max_dev_mm", "arm_peak_accel", "command_peak_accel"]
METRICS = ["rmse_mm", "max_dev_mm", "joint_rmse_rad", "on_time_fraction", "late_fraction",
           "lost_fraction", "longest_miss_run", *ARM]


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return str(tmp_path_factory.mktemp("data-cache"))


@pytest.fixture(scope="module")
def spec(cache_dir):
    return SweepSpec(robots=(5, 25), t_if_s=(1e-3, 0.05), p_if=(0.05, 0.6), repetitions=2,
                     n_commands=1500, cache_dir=cache_dir)


def _rows(table):
    return sorted(table.to_pylist(), key=lambda r: (r["cell_index"], r["repetition"],
                                                    r["policy"]))


class Counting:
    """In-process executor that counts task calls."""

    def __init__(self):
        self.calls = []

    def map(self, fn, tasks):
        for task in tasks:
            self.calls.append(task.cell_index)
            yield fn(task)


def test_default_grid_is_10_by_10_and_spans_slot_to_50ms():
    spec = SweepSpec()
    assert len(spec.t_if_s) == 10 and len(spec.p_if) == 10 and spec.n_cells == 300
    assert spec.t_if_s[0] == 9e-6 and spec.t_if_s[-1] == 0.05
    assert spec.p_if[0] == 0.01 and spec.p_if[-1] == 0.9
    assert spec.repetitions == 40 and spec.policies == ("hold", "var", "var+fade", "var+auto")
    assert spec.resolved_lags == 5 and spec.period_s is None  # None: the data's own period
    assert spec.deadline == spec.resolved_period_s == 0.02


def test_spec_validates_and_loads_from_toml(tmp_path):
    with pytest.raises(ConfigError, match="robots"):
        SweepSpec(robots=(0,))
    with pytest.raises(ConfigError, match="p_if"):
        SweepSpec(p_if=(1.5,))
    with pytest.raises(ConfigError, match="policies"):
        SweepSpec(policies=("nope",))
    path = tmp_path / "s.toml"
    path.write_text("robots = [5]\np_if = [0.1, 0.2]\nrepetitions = 2\nn_commands = 500\n")
    spec = load_toml_config(SweepSpec, path)
    assert spec.robots == (5,) and spec.p_if == (0.1, 0.2) and spec.n_cells == 20
    path.write_text("robotz = [5]\n")
    with pytest.raises(ConfigError, match="robotz"):
        load_toml_config(SweepSpec, path)


def test_run_seeds_are_the_spawned_children(spec):
    children = np.random.SeedSequence(spec.seed).spawn(spec.total_runs)
    for k in (0, 3, spec.total_runs - 1):
        assert (sw.run_seed_sequence(spec, k).generate_state(4).tolist()
                == children[k].generate_state(4).tolist())
    assert sw.run_index(spec, 3, 1) == 3 * spec.repetitions + 1


def test_missed_rows_rmse_equals_full_fk(spec):
    """Also for a variant whose rejoin and limits shape on-time slots."""
    from foreco.channel import command_delays

    spec = dataclasses.replace(spec, policies=("hold", "var", "var+fade+limits+rejoin"))

    ctx = sw.sweep_context(spec)
    model = sw.cell_model(spec, 25, 0.05, 0.6)
    delays = command_delays(model, len(ctx.q), ctx.period_s, spec.queue_size, 0.0,
                            np.random.default_rng(1))
    assert np.any(delays > spec.deadline)
    for policy in ctx.policies.values():
        executed = policy.simulate(ctx.q, delays, spec.deadline, ctx.period_s).executed
        fast = sw.run_metrics(ctx.q, ctx.ideal_xyz, executed, delays, spec.deadline,
                              ctx.forward_kinematics)
        full_xyz = ctx.forward_kinematics(executed)
        np.testing.assert_allclose(fast["rmse_mm"], rmse_mm(ctx.ideal_xyz, full_xyz),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fast["max_dev_mm"], max_deviation_mm(ctx.ideal_xyz, full_xyz),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fast["joint_rmse_rad"], joint_rmse_rad(ctx.q, executed),
                                   rtol=1e-12, atol=1e-15)


def test_diverged_forecasts_are_clipped_into_joint_limits(spec):
    ctx = sw.sweep_context(spec)
    delays = np.zeros(len(ctx.q))
    delays[10:13] = np.inf
    executed = ctx.q.copy()
    executed[10] = np.inf
    executed[11] = np.nan
    m = sw.run_metrics(ctx.q, ctx.ideal_xyz, executed, delays, spec.deadline,
                       ctx.forward_kinematics, ctx.limits)
    assert np.isfinite(m["rmse_mm"]) and m["rmse_mm"] > 0
    assert m["clipped_fraction"] == pytest.approx(2 / len(ctx.q))


def test_run_metrics_without_misses_are_zero(spec):
    ctx = sw.sweep_context(spec)
    delays = np.zeros(len(ctx.q))
    m = sw.run_metrics(ctx.q, ctx.ideal_xyz, ctx.q, delays, spec.deadline,
                       ctx.forward_kinematics)
    assert m["rmse_mm"] == 0.0 and m["on_time_fraction"] == 1.0 and m["longest_miss_run"] == 0


def test_cell_rows_fractions_and_common_random_numbers(spec):
    ci, rows = run_cell(CellTask(spec, spec.n_cells - 1))  # 25 robots, 50 ms, p = 0.6
    assert ci == spec.n_cells - 1 and len(rows) == spec.repetitions * len(spec.policies)
    for row in rows:
        total = row["on_time_fraction"] + row["late_fraction"] + row["lost_fraction"]
        assert total == pytest.approx(1.0, abs=1e-12)
        assert row["longest_miss_run"] >= 1 and row["config_hash"] == sw.spec_hash(spec)
    for rep in range(spec.repetitions):
        runs = {r["policy"]: r for r in rows if r["repetition"] == rep}
        assert list(runs) == list(spec.policies)
        hold, var = runs["hold"], runs["var"]
        for other in runs.values():
            assert other["run_seed"] == hold["run_seed"]
        for key in ("on_time_fraction", "late_fraction", "lost_fraction", "longest_miss_run",
                    "run_seed"):
            assert hold[key] == var[key]  # the same delays for every policy
        for row in (hold, var):           # the arm error next to the command error
            assert all(np.isfinite(row[k]) for k in ARM)
        assert hold["arm_rmse_mm"] > 0 and hold["command_peak_accel"] > hold["arm_peak_accel"]


def test_the_arm_error_is_a_full_servo_run_shared_by_every_policy(spec):
    """One reference arm per segment, built once per context; a run's arm error equals the
    servo run from scratch over its executed commands; a perfect link gives exactly 0."""
    from foreco.channel import command_delays
    from foreco.experiments.metrics import arm_error
    from foreco.robot.servo import ServoModel

    ctx = sw.sweep_context(spec)
    assert len(ctx.arms) == len(ctx.segment_bounds)
    assert sw.sweep_context(spec).arms[0] is ctx.arms[0]
    perfect = arm_error([(arm, ctx.q[a:b], 0) for arm, (a, b) in zip(ctx.arms,
                                                                     ctx.segment_bounds)])
    assert perfect["arm_rmse_mm"] == 0.0 and perfect["arm_max_dev_mm"] == 0.0
    model = sw.cell_model(spec, 25, 0.05, 0.6)
    delays = command_delays(model, len(ctx.q), ctx.period_s, spec.queue_size, 0.0,
                            np.random.default_rng(2))
    executed = ctx.policies["hold"].simulate(ctx.q, delays, spec.deadline, ctx.period_s).executed
    got = arm_error([(ctx.arms[0], executed, 0)], clip=ctx.limits)
    servo = ServoModel(ctx.arms[0].config)
    servo.reset(ctx.q[0])
    q, _ = servo.run(executed)
    dist = np.linalg.norm(ctx.forward_kinematics(q) - ctx.arms[0].xyz, axis=1)
    assert got["arm_rmse_mm"] > 0
    assert abs(got["arm_rmse_mm"] - np.sqrt(np.mean(dist ** 2)) * 1e3) <= 1e-9
    assert abs(got["arm_max_dev_mm"] - dist.max() * 1e3) <= 1e-9


def test_forecasting_beats_hold_in_a_moderately_interfered_cell(spec):
    assert spec.cell(1) == (5, 1e-3, 0.6)  # ~8 % of commands missed, short miss runs
    _, rows = run_cell(CellTask(spec, 1))
    hold = np.mean([r["rmse_mm"] for r in rows if r["policy"] == "hold"])
    # the guarded policies; plain VAR (the paper's rule, no guard) is not asserted: on these
    # 1,500 commands one of its chained forecasts runs off (measured 0.258 mm against Hold's
    # 0.223 over 10 repetitions; 0.017 against 0.219 on 6,000 commands)
    for policy in ("var+fade", "var+auto"):
        error = np.mean([r["rmse_mm"] for r in rows if r["policy"] == policy])
        assert error < 0.5 * hold, policy


def test_sweep_is_order_and_split_independent(spec, tmp_path):
    full = run_sweep(spec, tmp_path / "full", executor=LocalExecutor(1), show_progress=False,
                     report=False)
    order = list(range(spec.n_cells))
    random.Random(3).shuffle(order)
    part = tmp_path / "part"
    run_sweep(spec, part, executor=LocalExecutor(1), cells=order[:3], show_progress=False,
              report=False)
    part_rows = _rows(load_results(part))
    assert {r["cell_index"] for r in part_rows} == set(order[:3])
    run_sweep(spec, part, executor=LocalExecutor(1), cells=order[3:], show_progress=False,
              report=False)
    assert _rows(load_results(part)) == _rows(load_results(full))
    table = load_results(full)
    assert table.num_rows == spec.n_cells * spec.repetitions * len(spec.policies)
    meta = json.loads(table.schema.metadata[sw.SPEC_METADATA_KEY])
    assert meta["config_hash"] == sw.spec_hash(spec)
    assert sw.load_spec(full) == spec


def test_resume_recomputes_only_missing_cells_and_refuses_other_spec(spec, tmp_path):
    out = tmp_path / "out"
    first = Counting()
    run_sweep(spec, out, executor=first, show_progress=False, report=False)
    assert sorted(first.calls) == list(range(spec.n_cells))
    before = _rows(load_results(out))
    chunk_path(out, 2).unlink()
    again = Counting()
    run_sweep(spec, out, executor=again, show_progress=False, report=False)
    assert again.calls == [2]
    assert _rows(load_results(out)) == before
    other = dataclasses.replace(spec, seed=1)
    with pytest.raises(ConfigError, match="config hash"):
        run_sweep(other, out, executor=Counting(), show_progress=False, report=False)
    # fields that do not change numbers do not change the hash
    assert sw.spec_hash(dataclasses.replace(spec, chunk_size=1)) == sw.spec_hash(spec)


def test_two_local_workers_equal_in_process(spec, tmp_path):
    small = dataclasses.replace(spec, robots=(5,))
    one = run_sweep(small, tmp_path / "one", executor=LocalExecutor(1), show_progress=False,
                    report=False)
    two = run_sweep(small, tmp_path / "two", executor=LocalExecutor(2), show_progress=False,
                    report=False)
    assert _rows(load_results(two)) == _rows(load_results(one))


def test_chunks_are_one_file_per_cell_with_spec_metadata(spec, tmp_path):
    small = dataclasses.replace(spec, robots=(5,), t_if_s=(0.05,), p_if=(0.6,))
    out = run_sweep(small, tmp_path / "o", executor=LocalExecutor(1), show_progress=False,
                    report=False)
    files = sorted((out / "chunks").glob("*.parquet"))
    assert [f.name for f in files] == ["cell-0000.parquet"]
    schema = pq.read_schema(files[0])
    assert sw.SPEC_METADATA_KEY in schema.metadata
    assert set(schema.names) >= {"robots", "t_if_s", "p_if", "repetition", "policy", "run_seed",
                                 "seed", "config_hash", "foreco_version", *METRICS}
    assert not list((out / "chunks").glob(".*.tmp"))


def test_cli_sweep_quick_writes_chunks(tmp_path, monkeypatch, cache_dir):
    from foreco.cli import main

    tiny = SweepSpec(robots=(5,), t_if_s=(0.05,), p_if=(0.1, 0.6), repetitions=1,
                     n_commands=600, cache_dir=cache_dir)
    monkeypatch.setattr(sw, "quick_spec", lambda base=None: tiny)
    out = tmp_path / "cli"
    assert main(["sweep", "--quick", "--output-dir", str(out), "--workers", "1",
                 "--no-progress"]) == 0
    assert len(list((out / "chunks").glob("cell-*.parquet"))) == 2
    assert (out / "spec.json").is_file()


def test_quick_spec_is_small():
    spec = quick_spec()
    assert len(spec.robots) == 2 and spec.n_cells == 8 and spec.repetitions == 3
    assert spec.n_commands == 3000


def test_a_killed_sweep_resumes_and_loses_only_the_cell_in_flight(tmp_path, cache_dir):
    """Kill a real `foreco sweep` process mid-run, rerun it, compare with a clean run."""
    import signal
    import subprocess
    import sys
    import time

    config = tmp_path / "spec.toml"
    config.write_text(
        "robots = [5, 15, 25]\nt_if_s = [0.001, 0.01, 0.05]\np_if = [0.1, 0.6]\n"
        f"repetitions = 2\nn_commands = 4000\ncache_dir = {cache_dir!r}\n")
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "foreco.cli", "sweep", "--config", str(config),
               "--output-dir", str(out), "--workers", "1", "--no-progress"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    chunks = out / "chunks"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(chunks.glob("cell-*.parquet"))) < 3:
        if process.poll() is not None:
            break
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    done_before = len(list(chunks.glob("cell-*.parquet")))
    assert 0 < done_before < 18, "the sweep should have been killed part-way"
    assert subprocess.run(command, capture_output=True).returncode == 0
    assert len(list(chunks.glob("cell-*.parquet"))) == 18
    # a SIGKILL can leave a hidden temporary file behind, never a half-written chunk
    clean = tmp_path / "clean"
    assert subprocess.run([*command[:-5], "--output-dir", str(clean), "--workers", "1",
                           "--no-progress"], capture_output=True).returncode == 0
    assert _rows(sw.load_results(out)) == _rows(sw.load_results(clean))


def test_trained_model_and_test_trajectory_files(tmp_path, cache_dir):
    from foreco.data import save_trajectory, synthetic_operator
    from foreco.forecast import VAR

    traj = synthetic_operator("inexperienced", n_commands=1500, seed=7)
    traj_path = save_trajectory(traj, tmp_path / "test.npz")
    model_path = VAR(lags=3).fit(synthetic_operator("experienced", n_commands=5000, seed=8)).save(
        tmp_path / "var.npz")
    spec = SweepSpec(robots=(5,), t_if_s=(0.001,), p_if=(0.6,), repetitions=1, n_commands=1500,
                     cache_dir=cache_dir, test_trajectory=str(traj_path),
                     models=(str(model_path),))
    context = sw.sweep_context(spec)
    np.testing.assert_array_equal(context.q, traj.q)
    assert context.policies["var"].forecaster.history_length == 3
    # the hash follows the file contents
    before = sw.spec_hash(spec)
    VAR(lags=4).fit(synthetic_operator("experienced", n_commands=5000, seed=8)).save(model_path)
    assert sw.spec_hash(spec) != before
    with pytest.raises(ConfigError, match="not in sweep.policies"):
        sw._load_models(SweepSpec(policies=("hold",), models=(str(model_path),)))


def test_missing_pyarrow_is_a_readable_setup_error(monkeypatch, tmp_path):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "pyarrow" else real(name, *a))
    with pytest.raises(ConfigError, match=r"pip install 'foreco\[sweep\]'"):
        sw.run_sweep(quick_spec(), tmp_path / "out", show_progress=False)
