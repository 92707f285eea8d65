"""Reading a sweep's results folder and reducing it to per-cell means (the tables the sweep's
figures and report are drawn from). Part of :mod:`foreco.experiments.sweep_report`, which
re-exports every public name; pyarrow is imported inside the functions that need it."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from foreco.errors import DataError

__all__ = ["ARM_COLUMNS", "CELL_KEYS", "REQUIRED_COLUMNS", "arm_table", "cell_means",
           "policy_display_name", "read_results", "read_spec"]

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
    from foreco.experiments.sweep_store import require_pyarrow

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
