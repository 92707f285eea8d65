"""Figures and report of an interference sweep, redrawn from its results folder alone.

A results folder holds ``spec.json`` (the sweep spec, with its seed and config hash) and
``chunks/*.parquet``, one row per (robots, t_if_s, p_if, repetition, policy).
:func:`write_report` reads both and writes, beside them, ``heatmaps.png`` (the paper's figure:
rows = policies, columns = robot counts, each panel a heatmap of mean end-effector RMSE over
interference duration x probability on one shared log colour scale) and ``report.md``
(provenance, the worst-cell table with the Hold/FoReCo ratio, the figure), and, for every
policy other than Hold, ``ratio_<policy>.png`` (policy / Hold mean RMSE per cell, command and
arm space) with a "never worse than Hold" table per band of the longest run of misses.
This is what ``foreco sweep report RESULTS`` runs.

pyarrow and matplotlib are imported inside the functions that need them.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from foreco.errors import DataError
from foreco.fileio import atomic_write_bytes, atomic_write_text
from foreco.experiments.report import markdown_table

__all__ = ["ARM_COLUMNS", "MISS_RUN_BANDS", "REQUIRED_COLUMNS", "RatioGrid", "arm_table",
           "band_table", "has_column", "policy_display_name", "ratio_filename", "ratio_grid",
           "ratio_summary_line", "read_results", "read_spec", "cell_means", "plot_heatmaps",
           "plot_ratio_heatmaps", "worst_cell_table", "write_report"]

#: Columns a results chunk must have (name -> kind), as the sweep writes them.
REQUIRED_COLUMNS: dict[str, str] = {
    "robots": "int", "t_if_s": "float", "p_if": "float", "repetition": "int", "policy": "str",
    "rmse_mm": "float", "max_dev_mm": "float", "joint_rmse_rad": "float",
    "on_time_fraction": "float", "late_fraction": "float", "lost_fraction": "float",
    "longest_miss_run": "int", "run_seed": "int", "seed": "int", "config_hash": "str",
    "foreco_version": "str",
}
CELL_KEYS = ("policy", "robots", "t_if_s", "p_if")
#: the arm error's columns (foreco.robot.arm), averaged per cell when a chunk has them
ARM_COLUMNS = ("arm_rmse_mm", "arm_max_dev_mm", "arm_peak_accel", "command_peak_accel")
_DISPLAY = {"hold": "no forecasting (Hold)", "var": "FoReCo (VAR)"}
_ORDER = ("hold", "var")


def policy_display_name(policy: str) -> str:
    """``hold`` -> "no forecasting (Hold)", ``var`` -> "FoReCo (VAR)", others as they are."""
    return _DISPLAY.get(policy, policy)


def _ordered_policies(policies: Sequence[str]) -> list[str]:
    unique = list(dict.fromkeys(policies))
    return [p for p in _ORDER if p in unique] + sorted(p for p in unique if p not in _ORDER)


# ---------------------------------------------------------------------------------------------
# reading


def _chunk_files(folder: Path) -> list[Path]:
    chunks = folder / "chunks"
    if not chunks.is_dir():
        return []
    return sorted(p for p in chunks.glob("*.parquet") if p.is_file() and not p.name.startswith("."))


def read_results(folder: str | Path) -> Any:
    """All result rows of a sweep folder as one ``pyarrow.Table``.

    Parameters
    ----------
    folder : path
        A sweep results folder with ``chunks/*.parquet``.

    Returns
    -------
    pyarrow.Table
        The chunks concatenated in file-name order.

    Raises
    ------
    DataError
        If ``folder`` is not a folder, holds no chunk, a chunk cannot be read or lacks a
        required column (the message names the file and the columns).
    """
    from foreco.experiments.sweep import require_pyarrow

    require_pyarrow()
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"sweep results folder {str(folder)!r} does not exist or is not a folder")
    files = _chunk_files(folder)
    if not files:
        raise DataError(f"sweep results folder {str(folder)!r} holds no results "
                        f"(no {str(folder / 'chunks' / '*.parquet')!r}); run the sweep first")
    tables = []
    for file in files:
        try:
            table = pq.read_table(file)
        except Exception as exc:  # pyarrow raises several types for a damaged file
            raise DataError(f"cannot read results chunk {str(file)!r}: {exc}") from exc
        missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
        if missing:
            raise DataError(f"results chunk {str(file)!r} lacks the columns {missing} "
                            f"(it has {table.column_names})")
        tables.append(table)
    try:
        return pa.concat_tables(tables, promote_options="permissive")
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise DataError(f"the results chunks in {str(folder / 'chunks')!r} have incompatible "
                        f"schemas: {exc}") from exc


def read_spec(folder: str | Path) -> dict[str, Any] | None:
    """The sweep spec stored in ``folder/spec.json``, or ``None`` if there is none.

    Raises
    ------
    DataError
        If ``spec.json`` exists but is not a JSON object.
    """
    path = Path(folder) / "spec.json"
    if not path.is_file():
        return None
    try:
        spec = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DataError(f"cannot read the sweep spec {str(path)!r}: {exc}") from exc
    if not isinstance(spec, dict):
        raise DataError(f"the sweep spec {str(path)!r} must be a JSON object, "
                        f"got {type(spec).__name__}")
    return spec


# ---------------------------------------------------------------------------------------------
# aggregation


def cell_means(table: Any) -> Any:
    """Mean end-effector RMSE per cell, over its repetitions.

    Parameters
    ----------
    table : pyarrow.Table
        Result rows (see :data:`REQUIRED_COLUMNS`; only the cell keys and ``rmse_mm`` are used,
        plus ``max_dev_mm`` and the :data:`ARM_COLUMNS` when present).

    Returns
    -------
    pyarrow.Table
        Columns ``policy, robots, t_if_s, p_if, rmse_mm_mean, n`` (and ``max_dev_mm_mean``,
        ``arm_rmse_mm_mean`` ...), one row per (policy, robots, t_if_s, p_if), sorted by those
        keys.
    """
    missing = [c for c in (*CELL_KEYS, "rmse_mm") if c not in table.column_names]
    if missing:
        raise DataError(f"result table lacks the columns {missing} (it has {table.column_names})")
    aggregations = [("rmse_mm", "mean"), ("rmse_mm", "count")]
    optional = [c for c in ("max_dev_mm", *ARM_COLUMNS) if c in table.column_names]
    aggregations += [(c, "mean") for c in optional]
    grouped = table.group_by(list(CELL_KEYS), use_threads=False).aggregate(aggregations)
    grouped = grouped.rename_columns(["n" if name == "rmse_mm_count" else name
                                      for name in grouped.column_names])
    grouped = grouped.sort_by([(key, "ascending") for key in CELL_KEYS])
    columns = [*CELL_KEYS, "rmse_mm_mean", "n", *(f"{c}_mean" for c in optional)]
    return grouped.select(columns)


def arm_table(means: Any) -> list[dict[str, Any]]:
    """Per policy and robot count: the command and the arm error over the cells.

    Parameters
    ----------
    means : pyarrow.Table
        Output of :func:`cell_means` with the arm columns.

    Returns
    -------
    list of dict
        ``policy, robots``, the mean over cells of the cell means of the command RMSE and the
        arm RMSE (mm), the worst cell's arm RMSE and arm max dev (mm), and the largest cell
        means of the arm's and the commands' peak acceleration (rad/s^2); empty when the
        results have no arm columns (written before they existed).
    """
    names = means.column_names if hasattr(means, "column_names") else list(means)
    if "arm_rmse_mm_mean" not in names:
        return []
    data = {n: (means.column(n).to_pylist() if hasattr(means, "column") else list(means[n]))
            for n in names}

    def column(name: str) -> np.ndarray:
        if name not in data:  # results with the arm RMSE but not all the arm columns
            return np.full(len(data["policy"]), np.nan)
        return np.array([np.nan if v is None else v for v in data[name]], dtype=float)

    policy = np.asarray(data["policy"], dtype=object)
    robots = np.asarray(data["robots"], dtype=np.int64)
    cols = {n: column(f"{n}_mean") for n in ("rmse_mm", *ARM_COLUMNS)}
    if not np.isfinite(cols["arm_rmse_mm"]).any():
        return []
    rows = []
    for p in _ordered_policies(policy.tolist()):
        for r in np.unique(robots):
            sel = (policy == p) & (robots == r)

            def stat(fn: Any, name: str) -> float:
                values = cols[name][sel]
                values = values[np.isfinite(values)]
                return float(fn(values)) if values.size else math.nan

            rows.append({"policy": p, "robots": int(r),
                         "RMSE mm": stat(np.mean, "rmse_mm"),
                         "arm RMSE mm": stat(np.mean, "arm_rmse_mm"),
                         "worst arm RMSE mm": stat(np.max, "arm_rmse_mm"),
                         "worst arm max dev mm": stat(np.max, "arm_max_dev_mm"),
                         "arm peak accel": stat(np.max, "arm_peak_accel"),
                         "cmd peak accel": stat(np.max, "command_peak_accel")})
    return rows


def _as_columns(means: Any) -> dict[str, np.ndarray]:
    """``means`` (pyarrow.Table or dict of sequences) as numpy columns."""
    if hasattr(means, "column_names"):
        data = {name: means.column(name).to_pylist() for name in means.column_names}
    elif isinstance(means, dict):
        data = dict(means)
    else:
        raise DataError(f"'means' must be a pyarrow.Table from cell_means(), got {type(means).__name__}")
    missing = [c for c in (*CELL_KEYS, "rmse_mm_mean") if c not in data]
    if missing:
        raise DataError(f"'means' lacks the columns {missing}; pass the output of cell_means()")
    return {
        "policy": np.asarray(data["policy"], dtype=object),
        "robots": np.asarray(data["robots"], dtype=np.int64),
        "t_if_s": np.asarray(data["t_if_s"], dtype=float),
        "p_if": np.asarray(data["p_if"], dtype=float),
        "rmse_mm_mean": np.asarray(data["rmse_mm_mean"], dtype=float),
        "n": np.asarray(data.get("n", np.ones(len(data["policy"]))), dtype=np.int64),
    }


def _grid(cols: dict[str, np.ndarray], policy: str, robots: int, t_if: np.ndarray,
          p_if: np.ndarray) -> np.ndarray:
    """Matrix of mean RMSE of shape (len(p_if), len(t_if)); NaN where a cell has no rows."""
    out = np.full((p_if.size, t_if.size), np.nan)
    sel = (cols["policy"] == policy) & (cols["robots"] == robots)
    rows = np.searchsorted(p_if, cols["p_if"][sel])
    columns = np.searchsorted(t_if, cols["t_if_s"][sel])
    out[rows, columns] = cols["rmse_mm_mean"][sel]
    return out


def _format_ms(t_s: float) -> str:
    ms = t_s * 1e3
    return f"{ms:.3g}" if ms < 1000 else f"{ms:.0f}"


def _format_value(value: float) -> str:
    if not np.isfinite(value):
        return "n/a"
    return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"


# ---------------------------------------------------------------------------------------------
# figure


def _panel_grid(plt: Any, n_rows: int, robots: np.ndarray, t_if: np.ndarray, p_if: np.ndarray,
                margin_in: tuple[float, float]) -> tuple[Any, Any, int]:
    """Figure and axes of a heatmap grid (rows x robot counts), sized to the cells, and the
    font size of the cell labels; ``margin_in``: extra width and height (colour bar, titles)."""
    cell_in = 0.52 if max(t_if.size, p_if.size) > 6 else 0.8
    panel_w = max(3.2, cell_in * t_if.size + 1.1)
    panel_h = max(2.8, cell_in * p_if.size + 0.9)
    fig, axes = plt.subplots(n_rows, robots.size,
                             figsize=(panel_w * robots.size + margin_in[0],
                                      panel_h * n_rows + margin_in[1]),
                             squeeze=False, layout="constrained")
    n_cells = t_if.size * p_if.size
    return fig, axes, 8 if n_cells <= 36 else 7 if n_cells <= 120 else 6


def plot_heatmaps(means: Any, path: str | Path, caption: str = "") -> Path:
    """The paper's sweep figure: mean RMSE heatmaps, rows = policies, columns = robot counts.

    Each panel spans interference duration (x, in ms, the grid's log-spaced values as labels)
    by interference probability (y); every cell shows its mean RMSE in mm, and all panels
    share one logarithmic colour scale and one colour bar.

    Parameters
    ----------
    means : pyarrow.Table
        Output of :func:`cell_means`.
    path : path
        Where the PNG goes (written atomically).
    caption : str
        An extra line under the title (e.g. seed and config hash).

    Returns
    -------
    Path
        ``path``.
    """
    import io

    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    cols = _as_columns(means)
    if cols["policy"].size == 0:
        raise DataError("'means' has no rows; nothing to plot")
    policies = _ordered_policies(cols["policy"].tolist())
    robots = np.unique(cols["robots"])
    t_if = np.unique(cols["t_if_s"])
    p_if = np.unique(cols["p_if"])
    grids = {(p, int(r)): _grid(cols, p, int(r), t_if, p_if) for p in policies for r in robots}

    values = cols["rmse_mm_mean"]
    positive = values[np.isfinite(values) & (values > 0)]
    vmax = float(positive.max()) if positive.size else 1.0
    # a floor 6 decades below the worst cell: rounding-level errors (1e-16 mm) would
    # otherwise stretch the scale over 18 decades and leave every real difference in one hue
    vmin = max(float(positive.min()), vmax * 1e-6) if positive.size else 1e-3
    if vmax <= vmin:
        vmin, vmax = vmin / 2, vmax * 2
    norm = LogNorm(vmin=vmin, vmax=vmax)
    cmap = plt.get_cmap("viridis").with_extremes(bad="lightgrey")

    fig, axes, font = _panel_grid(plt, len(policies), robots, t_if, p_if, (1.2, 0.8))
    image = None
    for i, policy in enumerate(policies):
        for j, r in enumerate(robots):
            ax = axes[i, j]
            grid = grids[(policy, int(r))]
            # LogNorm cannot show 0 (no command missed): such cells take the lowest colour
            shown = np.where(grid > 0, grid, np.where(grid == 0, vmin, np.nan))
            image = ax.imshow(np.ma.masked_invalid(shown), origin="lower", aspect="auto",
                              cmap=cmap, norm=norm, interpolation="nearest")
            for y in range(p_if.size):
                for x in range(t_if.size):
                    value = grid[y, x]
                    if np.isfinite(value):
                        r_, g_, b_, _ = cmap(norm(max(value, vmin)))
                        dark = 0.299 * r_ + 0.587 * g_ + 0.114 * b_ < 0.5
                        colour = "white" if dark else "black"
                    else:
                        colour = "black"
                    ax.text(x, y, _format_value(value), ha="center", va="center",
                            fontsize=font, color=colour)
            ax.set_xticks(np.arange(t_if.size), [_format_ms(t) for t in t_if],
                          rotation=45 if t_if.size > 5 else 0, fontsize=7)
            ax.set_yticks(np.arange(p_if.size), [f"{p:.3g}" for p in p_if], fontsize=7)
            ax.set_title(f"{policy_display_name(policy)} - {int(r)} robots", fontsize=9)
            if i == axes.shape[0] - 1:
                ax.set_xlabel("interference duration $t_{if}$ [ms]", fontsize=8)
            if j == 0:
                ax.set_ylabel("interference probability $p_{if}$", fontsize=8)
    bar = fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.9, pad=0.01)
    bar.set_label("mean end-effector RMSE [mm] (log scale)", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    fig.suptitle("Trajectory RMSE under 802.11 interference" + (f"\n{caption}" if caption else ""),
                 fontsize=10)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=130)
    plt.close(fig)
    return atomic_write_bytes(path, buffer.getvalue())


# ---------------------------------------------------------------------------------------------
# worst-cell table


def worst_cell_table(means: Any, baseline: str = "hold", candidate: str = "var") -> list[dict[str, Any]]:
    """Per robot count, the worst cell's mean RMSE per policy and the Hold/FoReCo ratio.

    Parameters
    ----------
    means : pyarrow.Table
        Output of :func:`cell_means`.
    baseline, candidate : str
        The policies of the ratio (default Hold over VAR).

    Returns
    -------
    list of dict
        One dict per robot count (ascending) with ``robots``; for each policy ``P``:
        ``worst_P_mm`` (the largest cell mean) and ``worst_P_cell`` (``(t_if_s, p_if)`` of
        that cell); and, when both policies are present, ``ratio_worst`` (worst baseline /
        worst candidate) and ``ratio_at_baseline_worst`` (baseline / candidate in the cell
        where the baseline is worst). Cells without data are ignored.
    """
    cols = _as_columns(means)
    policies = _ordered_policies(cols["policy"].tolist())
    rows: list[dict[str, Any]] = []
    for r in np.unique(cols["robots"]):
        row: dict[str, Any] = {"robots": int(r)}
        for policy in policies:
            sel = (cols["policy"] == policy) & (cols["robots"] == r) & np.isfinite(cols["rmse_mm_mean"])
            if not sel.any():
                row[f"worst_{policy}_mm"] = math.nan
                row[f"worst_{policy}_cell"] = None
                continue
            idx = np.flatnonzero(sel)[int(np.argmax(cols["rmse_mm_mean"][sel]))]
            row[f"worst_{policy}_mm"] = float(cols["rmse_mm_mean"][idx])
            row[f"worst_{policy}_cell"] = (float(cols["t_if_s"][idx]), float(cols["p_if"][idx]))
        if baseline in policies and candidate in policies:
            worst_b, worst_c = row[f"worst_{baseline}_mm"], row[f"worst_{candidate}_mm"]
            row["ratio_worst"] = worst_b / worst_c if worst_c > 0 else math.inf
            cell = row[f"worst_{baseline}_cell"]
            at = math.nan
            if cell is not None:
                sel = ((cols["policy"] == candidate) & (cols["robots"] == r)
                       & (cols["t_if_s"] == cell[0]) & (cols["p_if"] == cell[1]))
                if sel.any():
                    value = float(cols["rmse_mm_mean"][sel][0])
                    at = worst_b / value if value > 0 else math.inf
            row["ratio_at_baseline_worst"] = at
        rows.append(row)
    return rows


def _format_ratio(value: float) -> str:
    if not np.isfinite(value):
        return str(value)
    return f"x{value:.1f}" if value >= 1 else f"x{value:.2g}"


def _worst_markdown(rows: list[dict[str, Any]], policies: list[str], baseline: str,
                    candidate: str) -> str:
    out = []
    for row in rows:
        md: dict[str, Any] = {"robots": row["robots"]}
        for policy in policies:
            md[f"worst {policy_display_name(policy)} [mm]"] = f"{row[f'worst_{policy}_mm']:.2f}"
            cell = row[f"worst_{policy}_cell"]
            md[f"{policy} worst cell (t_if ms, p_if)"] = (
                "-" if cell is None else f"({_format_ms(cell[0])}, {cell[1]:.3g})")
        if "ratio_worst" in row:
            md[f"{baseline}/{candidate} worst"] = _format_ratio(row["ratio_worst"])
            md[f"{baseline}/{candidate} in {baseline}'s worst cell"] = _format_ratio(
                row["ratio_at_baseline_worst"])
        out.append(md)
    return markdown_table(out)


# ---------------------------------------------------------------------------------------------
# policy / Hold ratios: "never worse than Hold"

#: Bands of a cell's median longest run of missed commands: ``(label, upper bound)``; a cell
#: goes to the first band whose upper bound its median reaches (a median of 2.5 over an even
#: number of repetitions is in "3-5").
MISS_RUN_BANDS: tuple[tuple[str, float], ...] = (
    ("0-2", 2), ("3-5", 5), ("6-10", 10), ("11-25", 25), ("26-100", 100), (">100", math.inf))
#: The ratio policy / baseline above which a cell counts as clearly worse (besides > 1).
WORSE_MARGIN = 1.05
_SPACES = {"rmse_mm": "command space", "arm_rmse_mm": "arm space"}


@dataclass(frozen=True)
class RatioGrid:
    """Per-cell ratio of two policies' mean RMSE, on the grid's axes.

    All arrays have shape ``(robots.size, p_if.size, t_if_s.size)`` (rows = probabilities,
    columns = durations, as the heatmaps draw them).

    Attributes
    ----------
    policy, baseline, column : str
        ``ratio = policy mean / baseline mean`` of ``column`` (``"rmse_mm"``: the command
        error, ``"arm_rmse_mm"``: the servo-driven arm's error).
    robots, t_if_s, p_if : numpy.ndarray
        The grid's robot counts, interference durations (s) and probabilities, ascending.
    policy_mean, baseline_mean : numpy.ndarray
        The cell means (over the repetitions); NaN where a policy has no row for the cell.
    ratio : numpy.ndarray
        ``policy_mean / baseline_mean``; NaN where the baseline's mean is 0 (no ratio) or a
        cell lacks either policy.
    """

    policy: str
    baseline: str
    column: str
    robots: np.ndarray
    t_if_s: np.ndarray
    p_if: np.ndarray
    policy_mean: np.ndarray
    baseline_mean: np.ndarray
    ratio: np.ndarray

    @property
    def present(self) -> np.ndarray:
        """Cells where both policies have a (finite) mean."""
        return np.isfinite(self.policy_mean) & np.isfinite(self.baseline_mean)

    @property
    def baseline_zero(self) -> np.ndarray:
        """Present cells where the baseline's mean is 0: they have no ratio ("n/a")."""
        return self.present & (self.baseline_mean == 0)

    @property
    def defined(self) -> np.ndarray:
        """Cells with a ratio (present, baseline mean > 0)."""
        return self.present & (self.baseline_mean > 0)

    def worse(self, threshold: float = 1.0) -> np.ndarray:
        """Cells where the policy is worse than the baseline: ``ratio > threshold``."""
        return self.defined & (np.where(self.defined, self.ratio, -np.inf) > threshold)

    def worst(self) -> tuple[float, tuple[int, float, float] | None]:
        """The largest ratio and its cell ``(robots, t_if_s, p_if)``; ``(nan, None)`` if none."""
        if not self.defined.any():
            return math.nan, None
        k, y, x = np.unravel_index(int(np.argmax(np.where(self.defined, self.ratio, -np.inf))),
                                   self.ratio.shape)
        return (float(self.ratio[k, y, x]),
                (int(self.robots[k]), float(self.t_if_s[x]), float(self.p_if[y])))


def _means_data(means: Any) -> dict[str, Any]:
    if hasattr(means, "column_names"):
        return {name: means.column(name).to_pylist() for name in means.column_names}
    if isinstance(means, dict):
        return dict(means)
    raise DataError(f"'means' must be a pyarrow.Table from cell_means(), got {type(means).__name__}")


def _float_array(values: Sequence[Any]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def has_column(means: Any, column: str) -> bool:
    """Whether ``means`` has finite cell means of ``column`` (e.g. the arm error)."""
    data = _means_data(means)
    name = column if column.endswith("_mean") else f"{column}_mean"
    return name in data and bool(np.isfinite(_float_array(data[name])).any())


def ratio_grid(means: Any, policy: str, column: str = "rmse_mm",
               baseline: str = "hold") -> RatioGrid:
    """The ratio ``policy mean / baseline mean`` of ``column`` in every cell of the grid.

    Parameters
    ----------
    means : pyarrow.Table
        Output of :func:`cell_means` (or a dict of its columns).
    policy : str
        The policy over the baseline (e.g. ``"var+auto"``).
    column : str
        ``"rmse_mm"`` (command space) or ``"arm_rmse_mm"`` (arm space); any column whose cell
        means ``cell_means`` writes (``<column>_mean``).
    baseline : str
        The policy under the ratio (default Hold, the stock robot).

    Returns
    -------
    RatioGrid
        The ratios on the axes of all cells of ``means``: above 1 the policy is worse than the
        baseline; NaN where the baseline's mean is 0 (``RatioGrid.baseline_zero``) or where a
        cell lacks one of the two policies.

    Raises
    ------
    DataError
        If ``policy`` or ``baseline`` has no row, or ``means`` lacks ``column``.
    """
    data = _means_data(means)
    cols = _as_columns(data)
    name = column if column.endswith("_mean") else f"{column}_mean"
    column = name[: -len("_mean")]
    if name not in data:
        raise DataError(f"'means' has no column {name!r} (it has {sorted(data)}); "
                        f"these results lack {column!r}")
    present = set(cols["policy"].tolist())
    for role, label in (("policy", policy), ("baseline", baseline)):
        if label not in present:
            raise DataError(f"the {role} {label!r} has no results; the results hold the "
                            f"policies {_ordered_policies(list(present))}")
    cols = {**cols, "rmse_mm_mean": _float_array(data[name])}
    robots = np.unique(cols["robots"])
    t_if = np.unique(cols["t_if_s"])
    p_if = np.unique(cols["p_if"])
    pol = np.stack([_grid(cols, policy, int(r), t_if, p_if) for r in robots])
    base = np.stack([_grid(cols, baseline, int(r), t_if, p_if) for r in robots])
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.isfinite(pol) & (base > 0), pol / np.where(base > 0, base, 1.0),
                         np.nan)
    return RatioGrid(policy=policy, baseline=baseline, column=column, robots=robots,
                     t_if_s=t_if, p_if=p_if, policy_mean=pol, baseline_mean=base, ratio=ratio)


def _as_table(table: Any) -> Any:
    """``table`` as a ``pyarrow.Table`` (a dict of columns is converted)."""
    if isinstance(table, dict):
        import pyarrow as pa

        table = pa.table(table)
    return table


def _cell_reduce(table: Any, grid: RatioGrid, policy: str, column: str,
                 reduce: Any) -> np.ndarray:
    """``reduce`` of ``column`` over each cell's rows of ``policy``, on ``grid``'s axes."""
    out = np.full(grid.ratio.shape, np.nan)
    if column not in table.column_names:
        return out
    policies = np.asarray(table.column("policy").to_pylist(), dtype=object)
    sel = policies == policy
    values = _float_array(table.column(column).to_pylist())[sel]
    keys = np.stack([np.searchsorted(axis, _float_array(table.column(name).to_pylist())[sel])
                     for axis, name in ((grid.robots, "robots"), (grid.p_if, "p_if"),
                                        (grid.t_if_s, "t_if_s"))], axis=1)
    for key in np.unique(keys, axis=0):
        cell = values[(keys == key).all(axis=1)]
        cell = cell[np.isfinite(cell)]
        if cell.size and all(0 <= k < n for k, n in zip(key, out.shape)):
            out[tuple(key)] = reduce(cell)
    return out


def _band_stats(grid: RatioGrid | None, cells: np.ndarray, prefix: str) -> dict[str, Any]:
    keys = ("baseline_zero", "baseline_over_policy_min", "baseline_over_policy_median",
            "baseline_over_policy_max", "cells_worse", "cells_worse_margin")
    if grid is None:
        return {f"{prefix}{k}": None for k in keys}
    defined = cells & grid.defined
    ratios = grid.ratio[defined]
    with np.errstate(divide="ignore"):
        inverse = np.where(ratios > 0, 1.0 / np.where(ratios > 0, ratios, 1.0), np.inf)
    stats = ((float(np.min(inverse)), float(np.median(inverse)), float(np.max(inverse)))
             if inverse.size else (math.nan, math.nan, math.nan))
    values = (int((cells & grid.baseline_zero).sum()), *stats,
              int((cells & grid.worse(1.0)).sum()), int((cells & grid.worse(WORSE_MARGIN)).sum()))
    return {f"{prefix}{k}": v for k, v in zip(keys, values)}


def band_table(table: Any, policy: str, baseline: str = "hold",
               bands: Sequence[tuple[str, float]] = MISS_RUN_BANDS) -> list[dict[str, Any]]:
    """"Never worse than the baseline": the cells of the grid by their longest run of misses.

    Each cell (robots, t_if, p_if) goes to a band of its median, over the baseline's
    repetitions, of ``longest_miss_run`` (the policies share the delay draws, so it is every
    policy's). The ratios are those of :func:`ratio_grid` (per-cell means over the
    repetitions); cells where the baseline's mean is 0 have none and are counted apart.

    Parameters
    ----------
    table : pyarrow.Table
        Result rows (:func:`read_results`; a dict of columns works too) with
        ``longest_miss_run``; ``arm_rmse_mm`` and ``limit_violations`` are used when present.
    policy : str
        The policy judged (e.g. ``"var+auto"``).
    baseline : str
        The policy it must never be worse than (default Hold).
    bands : sequence of (label, upper bound)
        Default :data:`MISS_RUN_BANDS` (0-2, 3-5, 6-10, 11-25, 26-100, >100).

    Returns
    -------
    list of dict
        One dict per band, every band listed, then one for ``band = "all"``, with
        ``band``; ``cells`` (cells where both policies have results); ``baseline_zero`` (of
        those, cells where the baseline's mean is 0, without a ratio);
        ``baseline_over_policy_min`` / ``_median`` / ``_max`` (baseline / policy over the
        cells with a ratio: below 1 the policy is worse; NaN when there is none);
        ``cells_worse`` (policy / baseline > 1.0) and ``cells_worse_margin`` (> 1.05,
        :data:`WORSE_MARGIN`); the same keys prefixed ``arm_`` in arm space (None when the
        results have no arm error); ``limit_violations``: the policy's total over the runs of
        the band's cells (None when the results lack the column).

    Raises
    ------
    DataError
        If ``policy`` or ``baseline`` has no row, or the rows lack ``longest_miss_run``.
    """
    table = _as_table(table)
    if "longest_miss_run" not in table.column_names:
        raise DataError(f"the result rows lack 'longest_miss_run' (they have "
                        f"{table.column_names})")
    means = cell_means(table)
    command = ratio_grid(means, policy, "rmse_mm", baseline)
    arm = ratio_grid(means, policy, "arm_rmse_mm", baseline) \
        if has_column(means, "arm_rmse_mm") else None
    run = _cell_reduce(table, command, baseline, "longest_miss_run", np.median)
    has_violations = "limit_violations" in table.column_names
    violations = _cell_reduce(table, command, policy, "limit_violations", np.sum)
    band_of = np.full(run.shape, -1)
    for k, (_, upper) in reversed(list(enumerate(bands))):
        band_of[np.isfinite(run) & (run <= upper)] = k
    rows = []
    for k, label in [*enumerate(label for label, _ in bands), (None, "all")]:
        cells = command.present & ((band_of >= 0) if k is None else (band_of == k))
        row: dict[str, Any] = {"band": label, "cells": int(cells.sum())}
        row.update(_band_stats(command, cells, ""))
        row.update(_band_stats(arm, cells, "arm_"))
        picked = violations[cells]
        row["limit_violations"] = (int(np.nansum(picked)) if has_violations else None)
        rows.append(row)
    return rows


def _format_ratio_value(value: float | None) -> str:
    """A ratio in 3-4 significant characters; one just above 1 never reads as "1.000"."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if math.isinf(value):
        return "inf"
    if value == 0:
        return "0"
    if value >= 1000:
        return f"{value:.0f}"
    if value >= 10:
        return f"{value:.3g}"
    if value >= 0.01:
        text = f"{value:.3f}"
        if value > 1 and text == "1.000":
            return ">1.000"
        if value < 1 and text == "1.000":
            return "<1.000"
        return text
    return f"{value:.1e}"


def _format_cell(cell: tuple[int, float, float] | None) -> str:
    if cell is None:
        return "no cell"
    return f"cell {cell[0]} robots, t_if {_format_ms(cell[1])} ms, p_if {cell[2]:.3g}"


def ratio_summary_line(means: Any, policy: str, baseline: str = "hold") -> str:
    """One line: the policy's worst cell (policy / baseline) in command and arm space.

    E.g. ``"var+auto: worst cell policy/Hold = 1.42 (cell 5 robots, t_if 50 ms, p_if 0.6) in
    command space, 1.13 (...) in arm space; 2 of 6 cells above 1.05 (arm space: 1 of 6);
    2 cells with Hold = 0 excluded"``. Arm space reads "n/a" for results without the arm error.
    """
    name = "Hold" if baseline == "hold" else baseline
    command = ratio_grid(means, policy, "rmse_mm", baseline)
    arm = ratio_grid(means, policy, "arm_rmse_mm", baseline) \
        if has_column(means, "arm_rmse_mm") else None
    value, cell = command.worst()
    text = (f"{policy}: worst cell policy/{name} = {_format_ratio_value(value)} "
            f"({_format_cell(cell)}) in command space, ")
    if arm is None:
        text += "n/a in arm space"
    else:
        arm_value, arm_cell = arm.worst()
        text += f"{_format_ratio_value(arm_value)} ({_format_cell(arm_cell)}) in arm space"
    text += (f"; {int(command.worse(WORSE_MARGIN).sum())} of {int(command.defined.sum())} cells "
             f"above {WORSE_MARGIN:g}")
    if arm is not None:
        text += (f" (arm space: {int(arm.worse(WORSE_MARGIN).sum())} of "
                 f"{int(arm.defined.sum())})")
    zero = int(command.baseline_zero.sum())
    if zero:
        positive = int((command.baseline_zero & (command.policy_mean > 0)).sum())
        text += (f"; {zero} cell{'s' if zero != 1 else ''} with {name} = 0 excluded"
                 + (f" ({positive} of them with {policy} > 0)" if positive else ""))
    return text


def ratio_filename(policy: str) -> str:
    """``ratio_<policy>.png`` with the policy's name made file-safe: ``var+auto`` ->
    ``ratio_var_auto.png``."""
    return "ratio_" + (re.sub(r"[^A-Za-z0-9_.-]+", "_", policy).strip("._") or "policy") + ".png"


def _ratio_ticks(limit: float) -> list[float]:
    """Colour-bar ticks of a log scale from 1/limit to limit, 1 in the middle."""
    if limit >= 10:
        top = int(math.floor(math.log10(limit)))
        step = max(1, math.ceil(top / 3))
        ups = [10.0 ** k for k in range(step, top + 1, step)]
    else:
        ups = [u for u in (1.05, 1.1, 1.25, 1.5, 2, 3, 5) if u <= limit * 1.0001]
        ups = ups[-3:] if len(ups) > 3 else ups
    return sorted([1 / u for u in ups] + [1.0] + ups)


def plot_ratio_heatmaps(means: Any, policy: str, path: str | Path, baseline: str = "hold",
                        caption: str = "") -> Path:
    """Heatmaps of ``policy mean / baseline mean`` RMSE per cell (see :func:`ratio_grid`).

    Rows: command space (``rmse_mm``) and, when the results have it, arm space
    (``arm_rmse_mm``); columns: robot counts; each panel spans interference duration (x, ms)
    by probability (y). The colour scale is logarithmic and symmetric about 1 (blue: better
    than the baseline, red: worse), shared by all panels; every cell shows its ratio, a cell
    above 1 is outlined and hatched, a cell where the baseline's mean is 0 is grey "n/a" and
    a cell without results grey "-".

    Returns
    -------
    Path
        ``path`` (written atomically).
    """
    import io

    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Rectangle

    grids = [ratio_grid(means, policy, "rmse_mm", baseline)]
    if has_column(means, "arm_rmse_mm"):
        grids.append(ratio_grid(means, policy, "arm_rmse_mm", baseline))
    first = grids[0]
    robots, t_if, p_if = first.robots, first.t_if_s, first.p_if
    ratios = np.concatenate([g.ratio[g.defined] for g in grids])
    positive = ratios[np.isfinite(ratios) & (ratios > 0)]
    spread = float(np.max(np.abs(np.log10(positive)))) if positive.size else 0.0
    limit = min(max(10.0 ** spread * 1.02, 1.25), 1e4)
    norm = LogNorm(vmin=1 / limit, vmax=limit)
    cmap = plt.get_cmap("RdBu_r").with_extremes(bad="0.62")
    name = "Hold" if baseline == "hold" else baseline

    fig, axes, font = _panel_grid(plt, len(grids), robots, t_if, p_if, (1.4, 1.1))
    image = None
    for i, grid in enumerate(grids):
        for j, r in enumerate(robots):
            ax = axes[i, j]
            ratio = grid.ratio[j]
            shown = np.where(ratio > 0, np.clip(ratio, 1 / limit, limit),
                             np.where(ratio == 0, 1 / limit, np.nan))
            image = ax.imshow(np.ma.masked_invalid(shown), origin="lower", aspect="auto",
                              cmap=cmap, norm=norm, interpolation="nearest")
            worse = grid.worse(1.0)[j]
            for y in range(p_if.size):
                for x in range(t_if.size):
                    value = ratio[y, x]
                    if grid.baseline_zero[j, y, x]:
                        ax.text(x, y, "n/a", ha="center", va="center", fontsize=font,
                                color="black")
                        continue
                    if not grid.present[j, y, x]:
                        ax.text(x, y, "-", ha="center", va="center", fontsize=font,
                                color="black")
                        continue
                    r_, g_, b_, _ = cmap(norm(shown[y, x]))
                    dark = 0.299 * r_ + 0.587 * g_ + 0.114 * b_ < 0.5
                    if worse[y, x]:
                        ax.add_patch(Rectangle((x - 0.5, y - 0.5), 1, 1, fill=False, hatch="///",
                                               edgecolor=(0, 0, 0, 0.35), linewidth=0))
                        ax.add_patch(Rectangle((x - 0.46, y - 0.46), 0.92, 0.92, fill=False,
                                               edgecolor="black", linewidth=1.8))
                        ax.text(x, y, _format_ratio_value(value), ha="center", va="center",
                                fontsize=font, color="black", fontweight="bold",
                                bbox={"boxstyle": "round,pad=0.15", "facecolor": "white",
                                      "edgecolor": "none", "alpha": 0.8})
                    else:
                        ax.text(x, y, _format_ratio_value(value), ha="center", va="center",
                                fontsize=font, color="white" if dark else "black")
            ax.set_xticks(np.arange(t_if.size), [_format_ms(t) for t in t_if],
                          rotation=45 if t_if.size > 5 else 0, fontsize=7)
            ax.set_yticks(np.arange(p_if.size), [f"{p:.3g}" for p in p_if], fontsize=7)
            ax.set_title(f"{_SPACES.get(grid.column, grid.column)} - {int(r)} robots", fontsize=9)
            if i == axes.shape[0] - 1:
                ax.set_xlabel("interference duration $t_{if}$ [ms]", fontsize=8)
            if j == 0:
                ax.set_ylabel("interference probability $p_{if}$", fontsize=8)
    bar = fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.9, pad=0.01)
    ticks = _ratio_ticks(limit)
    bar.set_ticks(ticks, labels=[f"{t:.3g}" for t in ticks])
    bar.ax.minorticks_off()
    bar.set_label(f"policy / {name} (mean RMSE), log scale; > 1: worse than {name}", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    worst = ", ".join(f"{_SPACES.get(g.column, g.column)} {int(g.worse(1.0).sum())} of "
                      f"{int(g.defined.sum())}" for g in grids)
    fig.suptitle(f"{policy_display_name(policy)} / {policy_display_name(baseline)}: mean RMSE "
                 f"ratio per cell\nboxed, hatched: worse than {name} (ratio > 1; {worst}); "
                 f"n/a: {name}'s error is 0" + (f"\n{caption}" if caption else ""), fontsize=10)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=130)
    plt.close(fig)
    return atomic_write_bytes(path, buffer.getvalue())


def _band_markdown(rows: list[dict[str, Any]], baseline: str) -> str:
    name = "Hold" if baseline == "hold" else baseline
    arm = any(r.get("arm_cells_worse") is not None for r in rows)
    out = []
    for row in rows:
        md: dict[str, Any] = {
            "median longest miss run": row["band"], "cells": row["cells"],
            f"{name} = 0": row["baseline_zero"],
            f"{name}/policy min": _format_ratio_value(row["baseline_over_policy_min"]),
            "median": _format_ratio_value(row["baseline_over_policy_median"]),
            "max": _format_ratio_value(row["baseline_over_policy_max"]),
            "worse (> 1.0)": row["cells_worse"],
            f"> {WORSE_MARGIN:g}": row["cells_worse_margin"]}
        if arm:
            md.update({
                f"arm {name}/policy min": _format_ratio_value(row["arm_baseline_over_policy_min"]),
                "arm median": _format_ratio_value(row["arm_baseline_over_policy_median"]),
                "arm max": _format_ratio_value(row["arm_baseline_over_policy_max"]),
                "arm worse (> 1.0)": row["arm_cells_worse"],
                f"arm > {WORSE_MARGIN:g}": row["arm_cells_worse_margin"]})
        md["limit violations"] = ("n/a" if row["limit_violations"] is None
                                  else row["limit_violations"])
        if row["band"] == "all":
            md = {k: f"**{v}**" for k, v in md.items()}
        out.append(md)
    return markdown_table(out)


def _ratio_lines(folder: Path, table: Any, means: Any, policies: list[str], baseline: str,
                 caption: str) -> list[str]:
    """The "Never worse than Hold" section; writes the ``ratio_<policy>.png`` figures."""
    name = "Hold" if baseline == "hold" else baseline
    others = [p for p in policies if p != baseline]
    if not others:
        return []
    title = f"## Never worse than {name}"
    if baseline not in policies:
        return [title, "", f"(no {baseline} results: no ratios)", ""]
    arm = has_column(means, "arm_rmse_mm")
    lines = [title, "",
             f"Per cell, the policy's mean RMSE over {name}'s (means over the repetitions): "
             f"above 1 the policy is worse than {name}, the stock robot. Cells where "
             f"{name}'s mean is 0 (nothing missed) have no ratio and are counted apart. "
             + ("Command space is the executed commands' error, arm space the servo-driven "
                "arm's (see Arm error)." if arm else "These results have no arm error."), ""]
    lines += [f"- {ratio_summary_line(means, p, baseline)}" for p in others]
    lines.append("")
    bands = "longest_miss_run" in table.column_names
    if bands:
        lines += [f"Per policy: the cells by the band of their median longest run of missed "
                  f"commands (over the repetitions); `{name}/policy` min / median / max over the "
                  f"band's cells with a ratio (below 1: worse than {name}); `worse` counts the "
                  f"cells with policy/{name} > 1.0 and > {WORSE_MARGIN:g}; `limit violations`: "
                  f"the policy's total over the band's runs. The figure shows policy/{name} per "
                  f"cell (red, boxed: worse than {name}).", ""]
    files: set[str] = set()
    for policy in others:
        file = ratio_filename(policy)
        stem, k = file[: -len(".png")], 2
        while file in files:
            file, k = f"{stem}_{k}.png", k + 1
        files.add(file)
        plot_ratio_heatmaps(means, policy, folder / file, baseline=baseline, caption=caption)
        display = policy_display_name(policy)
        lines += [f"### {policy}" + (f" ({display})" if display != policy else ""), ""]
        if bands:
            lines.append(_band_markdown(band_table(table, policy, baseline), baseline))
        lines += [f"![{policy} / {name}]({file})", ""]
    return lines


# ---------------------------------------------------------------------------------------------
# report


def _distinct(table: Any, column: str) -> list[Any]:
    if column not in table.column_names:
        return []
    return sorted({v for v in table.column(column).to_pylist() if v is not None}, key=str)


def _data_lines(folder: Path) -> list[str]:
    """The "Data" section from ``data.json`` (period, segments used, notes); empty if absent."""
    path = folder / "data.json"
    if not path.is_file():
        return []
    try:
        data = json.loads(path.read_text())
    except ValueError:
        return ["", "## Data", "", f"- **warning**: {path.name} is not valid JSON"]
    lines = ["", "## Data", "", f"- period: {float(data.get('period_s', 0)) * 1e3:.4g} ms "
                                f"(the 802.11 model, the queue, the deadline and the policies "
                                f"all run at it)"]
    for role in ("test", "train"):
        part = data.get(role)
        if isinstance(part, dict):
            source = f" from `{part['source']}`" if part.get("source") else ""
            lines.append(f"- {role} data used: {part.get('description', '?')}{source}")
    lines += [f"- note: {note}" for note in data.get("notes", [])]
    return lines


def _arm_lines(means: Any) -> list[str]:
    """The "Arm error" section (empty for results without the arm columns)."""
    rows = arm_table(means)
    if not rows:
        return []
    return ["## Arm error", "",
            "The RMSE above is the executed *commands'* error through forward kinematics. The "
            "arm error drives the servo model (`foreco.robot.servo`: a PID with the robot's "
            "URDF velocity limits and 2 rad/s^2) with the executed commands and compares its "
            "end effector with the servo-driven arm that follows the sent commands "
            "(`foreco.robot.arm`). Per policy and robot count, over the cells of the grid: the "
            "mean of the cell means of both RMSEs, the worst cell's mean arm RMSE and arm max "
            "deviation (mm), and the largest cell mean of the arm's and of the commands' peak "
            "joint acceleration (rad/s^2).", "",
            markdown_table(rows, digits=3), ""]


def write_report(folder: str | Path, baseline: str = "hold", candidate: str = "var") -> Path:
    """Write ``heatmaps.png``, ``ratio_<policy>.png`` and ``report.md`` into a results folder.

    Works from ``chunks/*.parquet`` and ``spec.json`` alone (``foreco sweep report RESULTS``).

    Parameters
    ----------
    folder : path
        The sweep results folder.
    baseline, candidate : str
        The policies of the worst-cell ratio; ``baseline`` is also the policy of the "never
        worse than Hold" section, which has a ratio figure (:func:`plot_ratio_heatmaps`,
        ``ratio_<policy>.png``, see :func:`ratio_filename`) and a :func:`band_table` for every
        other policy.

    Returns
    -------
    Path
        The path of ``report.md``.
    """
    from foreco import __version__

    folder = Path(folder)
    table = read_results(folder)
    spec = read_spec(folder)
    means = cell_means(table)
    cols = _as_columns(means)
    policies = _ordered_policies(cols["policy"].tolist())
    robots = np.unique(cols["robots"])
    t_if = np.unique(cols["t_if_s"])
    p_if = np.unique(cols["p_if"])

    versions = _distinct(table, "foreco_version")
    seeds = _distinct(table, "seed")
    hashes = _distinct(table, "config_hash")
    inner = spec.get("spec") if spec and isinstance(spec.get("spec"), dict) else {}
    spec_seed = (spec.get("seed", inner.get("seed")) if spec else None)
    spec_hash = (spec.get("config_hash", inner.get("config_hash")) if spec else None)
    seed_text = str(spec_seed) if spec_seed is not None else ", ".join(map(str, seeds)) or "?"
    hash_text = str(spec_hash) if spec_hash is not None else ", ".join(map(str, hashes)) or "?"
    caption = f"seed {seed_text}, config {hash_text[:12]}, mean of {int(cols['n'].min())}"
    caption += "" if cols["n"].min() == cols["n"].max() else f"-{int(cols['n'].max())}"
    caption += " runs per cell"
    plot_heatmaps(means, folder / "heatmaps.png", caption=caption)

    rows = worst_cell_table(means, baseline=baseline, candidate=candidate)
    n_chunks = len(_chunk_files(folder))
    lines = [
        "# Interference sweep",
        "",
        "## Provenance",
        "",
        f"- results: {table.num_rows} runs in {n_chunks} Parquet chunk(s) under `chunks/`",
        f"- foreco version that produced the results: {', '.join(versions) or '?'}",
        f"- foreco version that wrote this report: {__version__}",
        f"- seed: {seed_text}",
        f"- config hash: {hash_text}",
    ]
    if spec_hash is not None and hashes and hashes != [spec_hash]:
        lines.append(f"- **warning**: the rows carry config hash(es) {hashes}, "
                     f"not the spec's {spec_hash!r}")
    if len(hashes) > 1:
        lines.append(f"- **warning**: the rows mix {len(hashes)} config hashes")
    lines += _data_lines(folder)
    repetitions = (f"{int(cols['n'].min())}" if cols["n"].min() == cols["n"].max()
                   else f"{int(cols['n'].min())} to {int(cols['n'].max())}")
    lines += [
        "",
        "## Grid",
        "",
        f"{len(policies)} policies x {robots.size} robot counts x {t_if.size} interference "
        f"durations x {p_if.size} interference probabilities = {means.num_rows} cells, "
        f"{repetitions} repetitions per cell.",
        "",
        f"- policies: {', '.join(f'{p} ({policy_display_name(p)})' for p in policies)}",
        f"- robots sharing the channel: {', '.join(str(int(r)) for r in robots)}",
        f"- interference duration t_if [ms]: {', '.join(_format_ms(t) for t in t_if)}",
        f"- interference probability p_if: {', '.join(f'{p:.3g}' for p in p_if)}",
        "",
        "Each cell is the mean end-effector trajectory RMSE [mm] over its repetitions.",
        "",
        "## Worst cell per robot count",
        "",
        f"The largest cell mean RMSE of each policy; `{baseline}/{candidate} worst` divides the "
        f"worst {baseline} cell by the worst {candidate} cell, the last column divides the two "
        f"policies in the cell where {baseline} is worst.",
        "",
        _worst_markdown(rows, policies, baseline, candidate),
        "## Figure",
        "",
        "Rows: policies; columns: robot counts; x: interference duration, y: interference "
        "probability; colour: mean RMSE [mm] on one shared log scale.",
        "",
        "![mean RMSE heatmaps](heatmaps.png)",
        "",
        *_ratio_lines(folder, table, means, policies, baseline, caption),
        *_arm_lines(means),
        "## Spec",
        "",
        "```json",
        json.dumps(spec, indent=2, sort_keys=True) if spec is not None else "(no spec.json found)",
        "```",
        "",
    ]
    return atomic_write_text(folder / "report.md", "\n".join(lines))
