"""Sweep report: reading the Parquet chunks, cell means, the heatmap figure, the worst-cell table."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
pytest.importorskip("matplotlib")

from foreco.errors import DataError, ForecoError  # noqa: E402
from foreco.experiments.sweep_report import (arm_table, cell_means, plot_heatmaps,  # noqa: E402
                                             read_results, worst_cell_table, write_report)

ROBOTS = (5, 15)
T_IF = (0.001, 0.01, 0.1)
P_IF = (0.1, 0.5, 0.9)
SPEC = {"robots": list(ROBOTS), "t_if_s": list(T_IF), "p_if": list(P_IF), "repetitions": 2,
        "policies": ["hold", "var"], "seed": 1234, "config_hash": "abc123def4567890"}


def _base(policy: str, robots: int, i: int, j: int) -> float:
    """Hand-made cell means: hold = 2 r (i+1)(j+1), worst at (i, j) = (2, 2): 18 r;
    var = r (3 - i + j/2), worst at (0, 2): 4 r, and 2 r in hold's worst cell."""
    if policy == "hold":
        return 2.0 * robots * (i + 1) * (j + 1)
    return robots * (1 + (2 - i) + j * 0.5)


def _rows(policy: str, robots: int) -> dict[str, list]:
    cols: dict[str, list] = {k: [] for k in (
        "robots", "t_if_s", "p_if", "repetition", "policy", "rmse_mm", "max_dev_mm",
        "joint_rmse_rad", "on_time_fraction", "late_fraction", "lost_fraction",
        "longest_miss_run", "run_seed", "seed", "config_hash", "foreco_version")}
    for i, t in enumerate(T_IF):
        for j, p in enumerate(P_IF):
            base = _base(policy, robots, i, j)
            for rep, factor in enumerate((0.9, 1.1)):  # mean over the two repetitions = base
                cols["robots"].append(robots)
                cols["t_if_s"].append(t)
                cols["p_if"].append(p)
                cols["repetition"].append(rep)
                cols["policy"].append(policy)
                cols["rmse_mm"].append(base * factor)
                cols["max_dev_mm"].append(3 * base * factor)
                cols["joint_rmse_rad"].append(base * 1e-3)
                cols["on_time_fraction"].append(1 - p / 2)
                cols["late_fraction"].append(p / 4)
                cols["lost_fraction"].append(p / 4)
                cols["longest_miss_run"].append(i + j)
                cols["run_seed"].append(1000 * i + 10 * j + rep)
                cols["seed"].append(SPEC["seed"])
                cols["config_hash"].append(SPEC["config_hash"])
                cols["foreco_version"].append("9.9.9")
    return cols


def make_results(folder, drop_column: str | None = None):
    (folder / "chunks").mkdir(parents=True)
    (folder / "spec.json").write_text(json.dumps(SPEC))
    k = 0
    for robots in ROBOTS:
        for policy in ("var", "hold"):  # var first: the report must still put hold in row 1
            table = pa.table(_rows(policy, robots))
            if drop_column:
                table = table.drop_columns([drop_column])
            pq.write_table(table, folder / "chunks" / f"chunk-{k:04d}.parquet")
            k += 1
    return folder


def test_read_results_concatenates_chunks(tmp_path):
    table = read_results(make_results(tmp_path / "res"))
    assert table.num_rows == 2 * 2 * 9 * 2
    assert set(table.column("policy").to_pylist()) == {"hold", "var"}


def test_read_results_errors(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        read_results(tmp_path / "missing")
    (tmp_path / "empty" / "chunks").mkdir(parents=True)
    with pytest.raises(ForecoError, match="no results"):
        read_results(tmp_path / "empty")
    with pytest.raises(DataError, match="lost_fraction"):
        read_results(make_results(tmp_path / "bad", drop_column="lost_fraction"))


def test_cell_means_and_worst_cells(tmp_path):
    means = cell_means(read_results(make_results(tmp_path / "res")))
    assert means.num_rows == 2 * 2 * 9
    assert set(means.column("n").to_pylist()) == {2}
    got = {(p, r, t, q): m for p, r, t, q, m in zip(*(means.column(c).to_pylist() for c in (
        "policy", "robots", "t_if_s", "p_if", "rmse_mm_mean")))}
    for policy in ("hold", "var"):
        for robots in ROBOTS:
            for i, t in enumerate(T_IF):
                for j, p in enumerate(P_IF):
                    assert got[(policy, robots, t, p)] == pytest.approx(_base(policy, robots, i, j))

    rows = worst_cell_table(means)
    assert [r["robots"] for r in rows] == [5, 15]
    for row, r in zip(rows, ROBOTS):
        assert row["worst_hold_mm"] == pytest.approx(18 * r)
        assert row["worst_hold_cell"] == (0.1, 0.9)
        assert row["worst_var_mm"] == pytest.approx(4 * r)
        assert row["worst_var_cell"] == (0.001, 0.9)
        assert row["ratio_worst"] == pytest.approx(4.5)
        assert row["ratio_at_baseline_worst"] == pytest.approx(9.0)


def test_write_report_writes_figure_and_table(tmp_path):
    folder = make_results(tmp_path / "res")
    report = write_report(folder)
    assert report == folder / "report.md"
    png = folder / "heatmaps.png"
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    text = report.read_text()
    assert "![mean RMSE heatmaps](heatmaps.png)" in text
    assert "abc123def4567890" in text and "1234" in text and "9.9.9" in text
    assert '"config_hash": "abc123def4567890"' in text  # the spec JSON
    table_lines = [line for line in text.splitlines() if line.startswith("| 5 |")
                   or line.startswith("| 15 |")]
    assert len(table_lines) == 2
    five, fifteen = table_lines
    assert "| 90.00 |" in five and "| 20.00 |" in five and "| x4.5 |" in five and "| x9.0 |" in five
    assert "| 270.00 |" in fifteen and "| 60.00 |" in fifteen and "| x4.5 |" in fifteen
    assert "(100, 0.9)" in five  # hold's worst cell: t_if = 100 ms, p_if = 0.9
    assert "no forecasting (Hold)" in text and "FoReCo (VAR)" in text
    assert not [p for p in folder.iterdir() if p.name.endswith(".tmp")]


def test_the_arm_error_columns_are_averaged_and_reported(tmp_path):
    folder = make_results(tmp_path / "res")
    assert "## Arm error" not in write_report(folder).read_text()   # older results: no section
    for path in sorted((folder / "chunks").glob("*.parquet")):
        table = pq.read_table(path)
        rmse = np.asarray(table.column("rmse_mm").to_pylist())
        for name, values in (("arm_rmse_mm", 2 * rmse), ("arm_max_dev_mm", 5 * rmse),
                             ("arm_peak_accel", np.full(rmse.size, 2.0)),
                             ("command_peak_accel", 10 * rmse)):
            table = table.append_column(name, pa.array(values))
        pq.write_table(table, path)
    means = cell_means(read_results(folder))
    assert {"arm_rmse_mm_mean", "arm_max_dev_mm_mean", "arm_peak_accel_mean",
            "command_peak_accel_mean"} <= set(means.column_names)
    np.testing.assert_allclose(means.column("arm_rmse_mm_mean").to_numpy(),
                               2 * means.column("rmse_mm_mean").to_numpy())
    rows = arm_table(means)
    assert [(r["policy"], r["robots"]) for r in rows] == [("hold", 5), ("hold", 15),
                                                           ("var", 5), ("var", 15)]
    hold5 = rows[0]
    assert hold5["arm RMSE mm"] == pytest.approx(2 * hold5["RMSE mm"])
    assert hold5["worst arm RMSE mm"] == pytest.approx(2 * 18 * 5)
    assert hold5["arm peak accel"] == pytest.approx(2.0)
    text = write_report(folder).read_text()
    assert "## Arm error" in text and "| hold | 5 |" in text


def test_plot_heatmaps_from_means_alone(tmp_path):
    means = cell_means(read_results(make_results(tmp_path / "res")))
    out = plot_heatmaps(means, tmp_path / "fig.png", caption="synthetic")
    assert out.stat().st_size > 10_000


def test_module_import_is_light():
    code = ("import sys, foreco.experiments.sweep_report; "
            "print(','.join(m for m in ('pyarrow', 'matplotlib', 'dask', 'distributed') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
