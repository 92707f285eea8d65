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
from pathlib import Path
from typing import Any

import numpy as np

from foreco.fileio import atomic_write_text
from foreco.experiments.report import markdown_table
# the pieces, re-exported: ``from foreco.experiments.sweep_report import ratio_grid`` etc.
from foreco.experiments.sweep_figures import plot_heatmaps, plot_ratio_heatmaps
from foreco.experiments.sweep_means import (ARM_COLUMNS, CELL_KEYS, REQUIRED_COLUMNS,  # noqa: F401
                                            _as_columns, _chunk_files, _format_ms,
                                            _ordered_policies, arm_table, cell_means,
                                            policy_display_name, read_results, read_spec)
from foreco.experiments.sweep_ratios import (MISS_RUN_BANDS, WORSE_MARGIN,  # noqa: F401
                                             RatioGrid, _band_markdown, band_table, has_column,
                                             ratio_filename, ratio_grid, ratio_summary_line)

__all__ = ["ARM_COLUMNS", "MISS_RUN_BANDS", "REQUIRED_COLUMNS", "RatioGrid", "arm_table",
           "band_table", "has_column", "policy_display_name", "ratio_filename", "ratio_grid",
           "ratio_summary_line", "read_results", "read_spec", "cell_means", "plot_heatmaps",
           "plot_ratio_heatmaps", "worst_cell_table", "write_report"]


# ---------------------------------------------------------------------------------------------
# worst-cell table
def _below_one_lines(rows: list[dict[str, Any]], policies: list[str], baseline: str,
                     candidate: str) -> list[str]:
    """One sentence for a ratio that looks wrong: below 1 the candidate is further from the
    operator than the baseline, and the reader should be told why and where to look next."""
    ratios = [r.get(k, math.inf) for r in rows
              for k in ("ratio_worst", "ratio_at_baseline_worst")]
    low = min((x for x in ratios if not math.isnan(x)), default=math.inf)
    if low >= 1.0:
        return []
    text = (f"A ratio below 1 (lowest here {_format_ratio(low)}) means {candidate} left the "
            f"end effector further from the operator than {baseline} in that cell.")
    if "+" not in candidate:
        text += (f" {candidate} is the paper's plain rule: in long runs of misses it chains "
                 "its own forecasts with no bound, and the chain drifts away (a VAR's "
                 "companion radius is just under 1); fading, limits and the calibrated "
                 "policy exist for this.")
    bounded = [p for p in policies if p.endswith("+auto")]
    if bounded:
        text += (f" The calibrated default ({', '.join(bounded)}) is in the ratio heatmaps "
                 "below, cell by cell against the same baseline.")
    return [text, ""]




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
             f"{name}'s mean is 0 (below 1e-9 mm: nothing measurable missed) have no ratio and are counted apart. "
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


def _delay_line(inner: dict[str, Any]) -> str:
    """Where the delays came from: the 802.11 model and the AP queue, or recorded traces."""
    folder = inner.get("delay_traces")
    if folder:
        return (f"- delays: recorded traces, one per cell, from `{folder}` (manifest "
                f"`{Path(str(folder)) / 'manifest.json'}`), each repetition replaying its cell's "
                f"trace from a random start drawn from its run seed; the 802.11 model and the AP "
                f"queue were not used (their settings in the spec are ignored)")
    service = inner.get("service", "hexp")
    return (f"- delays: the analytical 802.11 model ({inner.get('profile', '802.11g')}) and the "
            f"AP queue (Q = {inner.get('queue_size', '?')}, D = "
            f"{float(inner.get('transport_delay_s', 0) or 0) * 1e3:g} ms, service `{service}`), "
            f"one delay draw per repetition")


def _data_lines(folder: Path, inner: dict[str, Any] | None = None) -> list[str]:
    """The "Data" section from ``data.json`` (period, segments used, notes) and where the
    delays came from (``inner``: the spec's fields); empty if ``data.json`` is absent."""
    inner = {} if inner is None else inner
    path = folder / "data.json"
    if not path.is_file():
        return ["", "## Data", "", _delay_line(inner)] if inner else []
    try:
        data = json.loads(path.read_text())
    except ValueError:
        return ["", "## Data", "", f"- **warning**: {path.name} is not valid JSON",
                _delay_line(inner)]
    runs_at = ("the traces were recorded at it; the deadline and the policies run at it"
               if inner.get("delay_traces") else
               "the 802.11 model, the queue, the deadline and the policies all run at it")
    lines = ["", "## Data", "", f"- period: {float(data.get('period_s', 0)) * 1e3:.4g} ms "
                                f"({runs_at})", _delay_line(inner)]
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
    from foreco._version import __version__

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
    if inner.get("delay_traces"):
        caption += "; delays from recorded traces"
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
    lines += _data_lines(folder, inner)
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
        *_below_one_lines(rows, policies, baseline, candidate),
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
