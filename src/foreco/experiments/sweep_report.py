"""Figures and report of an interference sweep, redrawn from its results folder alone.

A results folder holds ``spec.json`` (the sweep spec, with its seed and config hash) and
``chunks/*.parquet``, one row per (robots, t_if_s, p_if, repetition, policy).
:func:`write_report` reads both and writes, beside them, ``heatmaps.png`` (the paper's figure:
rows = policies, columns = robot counts, each panel a heatmap of mean end-effector RMSE over
interference duration x probability on one shared log colour scale) and ``report.md``
(provenance, the worst-cell table with the Hold/FoReCo ratio, the figure).
This is what ``foreco sweep report RESULTS`` runs.

pyarrow and matplotlib are imported inside the functions that need them.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from foreco.errors import DataError
from foreco.fileio import atomic_write_bytes, atomic_write_text
from foreco.experiments.report import markdown_table

__all__ = ["ARM_COLUMNS", "REQUIRED_COLUMNS", "arm_table", "policy_display_name", "read_results",
           "read_spec", "cell_means", "plot_heatmaps", "worst_cell_table", "write_report"]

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

    n_rows, n_cols = len(policies), robots.size
    cell_in = 0.52 if max(t_if.size, p_if.size) > 6 else 0.8
    panel_w = max(3.2, cell_in * t_if.size + 1.1)
    panel_h = max(2.8, cell_in * p_if.size + 0.9)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(panel_w * n_cols + 1.2, panel_h * n_rows + 0.8),
                             squeeze=False, layout="constrained")
    n_cells = t_if.size * p_if.size
    font = 8 if n_cells <= 36 else 7 if n_cells <= 120 else 6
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
            if i == n_rows - 1:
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
    """Write ``heatmaps.png`` and ``report.md`` into a sweep results folder.

    Works from ``chunks/*.parquet`` and ``spec.json`` alone (``foreco sweep report RESULTS``).

    Parameters
    ----------
    folder : path
        The sweep results folder.
    baseline, candidate : str
        The policies of the worst-cell ratio.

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
        *_arm_lines(means),
        "## Spec",
        "",
        "```json",
        json.dumps(spec, indent=2, sort_keys=True) if spec is not None else "(no spec.json found)",
        "```",
        "",
    ]
    return atomic_write_text(folder / "report.md", "\n".join(lines))
