"""Policy / Hold ratios per sweep cell and the "never worse than Hold" tables, by band of the
longest run of missed commands. Part of :mod:`foreco.experiments.sweep_report`, which
re-exports every public name."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from foreco.errors import DataError
from foreco.experiments.report import markdown_table
from foreco.experiments.sweep_means import (_as_columns, _format_ms, _grid, _ordered_policies,
                                            cell_means)

__all__ = ["MISS_RUN_BANDS", "WORSE_MARGIN", "RatioGrid", "band_table", "has_column", "ratio_filename",
           "ratio_grid", "ratio_summary_line"]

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


#: Errors below this (a nanometre, in mm) are the floating-point rounding of a pose that did
#: not move, not an error: a cell whose baseline mean is below it has no ratio ("Hold = 0"),
#: and a policy below it there is not counted as worse (measured: one lost command in 3.7
#: million gave Hold 1.6e-18 mm and var+auto 8.2e-18 mm, a "ratio" of 5.1)
MEASURABLE_MM = 1e-9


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
        """Present cells where the baseline's mean is 0 (below :data:`MEASURABLE_MM`): they
        have no ratio ("n/a")."""
        return self.present & (self.baseline_mean < MEASURABLE_MM)

    @property
    def defined(self) -> np.ndarray:
        """Cells with a ratio (present, baseline mean >= :data:`MEASURABLE_MM`)."""
        return self.present & (self.baseline_mean >= MEASURABLE_MM)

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
        ok = base >= MEASURABLE_MM
        ratio = np.where(np.isfinite(pol) & ok, pol / np.where(ok, base, 1.0), np.nan)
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
        positive = int((command.baseline_zero & (command.policy_mean >= MEASURABLE_MM)).sum())
        text += (f"; {zero} cell{'s' if zero != 1 else ''} with {name} = 0 excluded"
                 + (f" ({positive} of them with {policy} > 0)" if positive else ""))
    return text


def ratio_filename(policy: str) -> str:
    """``ratio_<policy>.png`` with the policy's name made file-safe: ``var+auto`` ->
    ``ratio_var_auto.png``."""
    return "ratio_" + (re.sub(r"[^A-Za-z0-9_.-]+", "_", policy).strip("._") or "policy") + ".png"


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
