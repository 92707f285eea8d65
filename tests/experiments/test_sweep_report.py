"""Sweep report: reading the Parquet chunks, cell means, the heatmap figure, the worst-cell table."""

from __future__ import annotations

import json
import math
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


# ---------------------------------------------------------------------------------------------
# policy / Hold ratios: "never worse than Hold"

from foreco.experiments.sweep_report import (MISS_RUN_BANDS, band_table,  # noqa: E402
                                             plot_ratio_heatmaps, ratio_filename, ratio_grid,
                                             ratio_summary_line)

R_T_IF = (0.001, 0.01, 0.1)
R_P_IF = (0.1, 0.5)
#: (t_if, p_if) -> (hold's mean RMSE, var+auto / hold, longest miss runs of the 2 repetitions)
#: var+auto's arm error is 0.9 x hold's everywhere; var is 3 x hold's (command and arm)
R_CELLS = {
    (0.001, 0.1): (0.0, 0.0, (0, 0)),       # nothing missed: Hold 0 -> no ratio, band 0-2
    (0.001, 0.5): (2.0, 0.5, (2, 3)),       # median 2.5 -> band 3-5
    (0.01, 0.1): (4.0, 1.02, (4, 6)),       # 3-5, worse than Hold but within 5 %
    (0.01, 0.5): (10.0, 1.2, (8, 8)),       # 6-10, worse by more than 5 %
    (0.1, 0.1): (5.0, 0.25, (30, 40)),      # 26-100
    (0.1, 0.5): (8.0, 2.0, (150, 250)),     # >100, the worst cell
}


def ratio_rows(policies=("hold", "var", "var+auto"), skip=()) -> dict[str, list]:
    """Result rows of one robot count (5) on the 3 x 2 grid of R_CELLS; ``skip``: (policy,
    t_if, p_if) left out. Each mean over the two repetitions (x0.9, x1.1) is the cell's."""
    cols: dict[str, list] = {k: [] for k in (
        "robots", "t_if_s", "p_if", "repetition", "policy", "rmse_mm", "arm_rmse_mm",
        "longest_miss_run", "limit_violations")}
    for k, ((t, p), (hold, auto, runs)) in enumerate(R_CELLS.items()):
        for policy in policies:
            if (policy, t, p) in skip:
                continue
            mean, arm = {"hold": (hold, 2 * hold), "var": (3 * hold, 6 * hold),
                         "var+auto": (auto * hold, 0.9 * 2 * hold)}[policy]
            for rep, factor in enumerate((0.9, 1.1)):
                cols["robots"].append(5)
                cols["t_if_s"].append(t)
                cols["p_if"].append(p)
                cols["repetition"].append(rep)
                cols["policy"].append(policy)
                cols["rmse_mm"].append(mean * factor)
                cols["arm_rmse_mm"].append(arm * factor)
                cols["longest_miss_run"].append(runs[rep])
                cols["limit_violations"].append(k if policy == "var+auto" else 100)
    return cols


def test_ratio_grid_known_ratios_marked_cells_and_hold_zero():
    means = cell_means(pa.table(ratio_rows()))
    grid = ratio_grid(means, "var+auto")
    assert grid.ratio.shape == (1, 2, 3)          # (robots, p_if, t_if)
    assert grid.robots.tolist() == [5]
    assert grid.t_if_s.tolist() == list(R_T_IF) and grid.p_if.tolist() == list(R_P_IF)
    for (t, p), (_, auto, _) in R_CELLS.items():
        y, x = R_P_IF.index(p), R_T_IF.index(t)
        if (t, p) == (0.001, 0.1):
            assert np.isnan(grid.ratio[0, y, x]) and grid.baseline_zero[0, y, x]
        else:
            assert grid.ratio[0, y, x] == pytest.approx(auto)
    # marked cells (> 1): (10 ms, 0.1) 1.02, (10 ms, 0.5) 1.2, (100 ms, 0.5) 2.0
    assert grid.worse(1.0)[0].tolist() == [[False, True, False], [False, True, True]]
    assert grid.worse(1.05)[0].tolist() == [[False, False, False], [False, True, True]]
    assert int(grid.baseline_zero.sum()) == 1 and int(grid.defined.sum()) == 5
    value, cell = grid.worst()
    assert value == pytest.approx(2.0) and cell == (5, 0.1, 0.5)
    arm = ratio_grid(means, "var+auto", "arm_rmse_mm")
    assert np.nanmax(arm.ratio) == pytest.approx(0.9) and not arm.worse(1.0).any()
    assert ratio_grid(means, "var").worst()[0] == pytest.approx(3.0)


def test_ratio_grid_hold_zero_with_error_missing_cell_and_missing_policy():
    means = {"policy": ["hold", "var+auto", "hold", "var+auto", "hold"],
             "robots": [5, 5, 5, 5, 5], "t_if_s": [0.01, 0.01, 0.1, 0.1, 0.01],
             "p_if": [0.5, 0.5, 0.5, 0.5, 0.9], "rmse_mm_mean": [0.0, 0.3, 2.0, 1.0, 4.0],
             "n": [3, 3, 3, 3, 3]}
    grid = ratio_grid(means, "var+auto")
    # (10 ms, 0.5): Hold 0, the policy 0.3 -> n/a; (10 ms, 0.9): no var+auto row -> missing
    assert grid.baseline_zero[0].tolist() == [[True, False], [False, False]]
    assert grid.present[0].tolist() == [[True, True], [False, False]]
    assert np.isnan(grid.ratio[0, 0, 0]) and grid.ratio[0, 0, 1] == pytest.approx(0.5)
    assert np.isnan(grid.ratio[0, 1, 0]) and np.isnan(grid.ratio[0, 1, 1])
    assert not grid.worse(1.0).any()
    line = ratio_summary_line(means, "var+auto")
    assert "worst cell policy/Hold = 0.500 (cell 5 robots, t_if 100 ms, p_if 0.5)" in line
    assert "n/a in arm space" in line and "0 of 1 cells above 1.05" in line
    assert "1 cell with Hold = 0 excluded (1 of them with var+auto > 0)" in line
    with pytest.raises(DataError, match=r"policy 'var\+fade' has no results"):
        ratio_grid(means, "var+fade")
    with pytest.raises(DataError, match="baseline 'hold' has no results"):
        ratio_grid({**means, "policy": ["var"] * 5}, "var")
    with pytest.raises(DataError, match="arm_rmse_mm"):
        ratio_grid(means, "var+auto", "arm_rmse_mm")


def test_band_table_known_rows():
    rows = band_table(pa.table(ratio_rows()), "var+auto")
    assert [r["band"] for r in rows] == [label for label, _ in MISS_RUN_BANDS] + ["all"]
    by = {r["band"]: r for r in rows}
    nan = float("nan")
    expected = {  # band: cells, Hold 0, Hold/policy min, median, max, worse, > 1.05, violations
        "0-2": (1, 1, nan, nan, nan, 0, 0, 0),
        "3-5": (2, 0, 1 / 1.02, (2 + 1 / 1.02) / 2, 2.0, 1, 0, 2 * 1 + 2 * 2),
        "6-10": (1, 0, 1 / 1.2, 1 / 1.2, 1 / 1.2, 1, 1, 2 * 3),
        "11-25": (0, 0, nan, nan, nan, 0, 0, 0),
        "26-100": (1, 0, 4.0, 4.0, 4.0, 0, 0, 2 * 4),
        ">100": (1, 0, 0.5, 0.5, 0.5, 1, 1, 2 * 5),
        "all": (6, 1, 0.5, 1 / 1.02, 4.0, 3, 2, 30),
    }
    for band, (cells, zero, lo, mid, hi, worse, margin, violations) in expected.items():
        row = by[band]
        assert (row["cells"], row["baseline_zero"]) == (cells, zero), band
        got = [row[f"baseline_over_policy_{s}"] for s in ("min", "median", "max")]
        np.testing.assert_allclose(got, [lo, mid, hi], rtol=1e-9, err_msg=band)
        assert (row["cells_worse"], row["cells_worse_margin"]) == (worse, margin), band
        assert row["limit_violations"] == violations, band
        if cells - zero:  # arm space: 0.9 x Hold everywhere, never worse
            assert row["arm_baseline_over_policy_min"] == pytest.approx(1 / 0.9)
        assert (row["arm_baseline_zero"], row["arm_cells_worse"]) == (zero, 0)
    # var is 3 x Hold in every cell with a ratio
    assert band_table(pa.table(ratio_rows()), "var")[-1]["cells_worse_margin"] == 5


def test_band_table_missing_policy_cells_and_columns():
    table = pa.table(ratio_rows(skip={("var+auto", 0.1, 0.5)}))   # an unfinished sweep
    rows = {r["band"]: r for r in band_table(table, "var+auto")}
    assert rows[">100"]["cells"] == 0 and rows["all"]["cells"] == 5
    assert rows["all"]["cells_worse"] == 2
    with pytest.raises(DataError, match=r"var\+fade"):
        band_table(table, "var+fade")
    old = pa.table(ratio_rows(policies=("hold", "var"))).drop_columns(
        ["arm_rmse_mm", "limit_violations"])
    all_row = band_table(old, "var")[-1]
    assert all_row["limit_violations"] is None and all_row["arm_cells_worse"] is None
    assert all_row["cells_worse"] == 5
    with pytest.raises(DataError, match="longest_miss_run"):
        band_table(old.drop_columns(["longest_miss_run"]), "var")


def test_ratio_filename_and_plot(tmp_path):
    assert ratio_filename("var+auto") == "ratio_var_auto.png"
    assert ratio_filename("var") == "ratio_var.png"
    means = cell_means(pa.table(ratio_rows()))
    out = plot_ratio_heatmaps(means, "var+auto", tmp_path / "r.png", caption="synthetic")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def _write_chunks(folder, cols):
    (folder / "chunks").mkdir(parents=True)
    (folder / "spec.json").write_text(json.dumps(SPEC))
    n = len(cols["policy"])
    full = {"max_dev_mm": [1.0] * n, "joint_rmse_rad": [0.0] * n, "on_time_fraction": [1.0] * n,
            "late_fraction": [0.0] * n, "lost_fraction": [0.0] * n, "run_seed": list(range(n)),
            "seed": [SPEC["seed"]] * n, "config_hash": [SPEC["config_hash"]] * n,
            "foreco_version": ["9.9.9"] * n, **cols}
    pq.write_table(pa.table(full), folder / "chunks" / "chunk-0000.parquet")
    return folder


def test_write_report_writes_ratio_figures_and_band_tables(tmp_path):
    folder = _write_chunks(tmp_path / "res", ratio_rows())
    text = write_report(folder).read_text()
    for name in ("ratio_var.png", "ratio_var_auto.png"):
        data = (folder / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
        assert f"]({name})" in text
    assert "## Never worse than Hold" in text and "### var+auto" in text
    assert ("- var+auto: worst cell policy/Hold = 2.000 (cell 5 robots, t_if 100 ms, p_if 0.5) "
            "in command space, 0.900 (") in text
    assert "2 of 5 cells above 1.05 (arm space: 0 of 5); 1 cell with Hold = 0 excluded" in text
    section = text[text.index("### var+auto"):]
    assert "| 3-5 | 2 | 0 | 0.980 | 1.490 | 2.000 | 1 | 0 | 1.111 |" in section
    assert "| >100 | 1 | 0 | 0.500 | 0.500 | 0.500 | 1 | 1 |" in section
    assert "| 0-2 | 1 | 1 | n/a | n/a | n/a | 0 | 0 | n/a |" in section
    assert not [p for p in folder.iterdir() if p.name.endswith(".tmp")]


def test_write_report_ratios_with_only_hold_and_var(tmp_path):
    folder = make_results(tmp_path / "res")   # no arm error, no limit_violations
    text = write_report(folder).read_text()
    assert (folder / "ratio_var.png").stat().st_size > 10_000
    assert not (folder / "ratio_var_auto.png").exists()
    assert "## Never worse than Hold" in text and "- var: worst cell policy/Hold =" in text
    assert "n/a in arm space" in text and "arm Hold/policy" not in text
    # var / hold = (3 - i + j/2) / (2 (i+1)(j+1)): 1.5 at (1 ms, 0.1) only, in both robot counts
    assert "policy/Hold = 1.500 (cell 5 robots, t_if 1 ms, p_if 0.1)" in text
    assert "2 of 18 cells above 1.05" in text


def test_a_ratio_below_one_is_explained_in_a_sentence(tmp_path):
    from foreco.experiments.sweep_report import _below_one_lines

    rows = [{"ratio_worst": 0.0076, "ratio_at_baseline_worst": 0.5},
            {"ratio_worst": 3.0, "ratio_at_baseline_worst": math.nan}]
    text = " ".join(_below_one_lines(rows, ["hold", "var", "var+auto"], "hold", "var"))
    assert "lowest here x0.0076" in text and "further from the operator than hold" in text
    assert "plain rule" in text and "var+auto" in text
    assert _below_one_lines([{"ratio_worst": 1.2, "ratio_at_baseline_worst": 4.0}],
                            ["hold", "var"], "hold", "var") == []
    # the report on the hand-made means, where var beats hold in every worst cell: no sentence
    folder = make_results(tmp_path / "res")
    assert "A ratio below 1" not in write_report(folder).read_text()


def test_rounding_noise_is_not_a_ratio():
    # one lost command at rest: Hold 1.6e-18 mm, the policy 8.2e-18 mm (measured in the sweep
    # of issue 15) is no "5x worse"; a policy with a real error there is still reported
    from foreco.experiments.sweep_ratios import MEASURABLE_MM

    means = {"policy": ["hold", "var+auto", "hold", "var+auto"], "robots": [5, 5, 5, 5],
             "t_if_s": [0.01, 0.01, 0.1, 0.1], "p_if": [0.5, 0.5, 0.5, 0.5],
             "rmse_mm_mean": [1.6e-18, 8.2e-18, 1.6e-18, 1e-3], "n": [3, 3, 3, 3]}
    grid = ratio_grid(means, "var+auto")
    assert MEASURABLE_MM == 1e-9
    assert grid.baseline_zero[0].tolist() == [[True, True]] and np.all(np.isnan(grid.ratio))
    assert not grid.worse(1.0).any()
    line = ratio_summary_line(means, "var+auto")
    assert "2 cells with Hold = 0 excluded (1 of them with var+auto > 0)" in line
